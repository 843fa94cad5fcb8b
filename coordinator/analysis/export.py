"""``inflatables export FILE.h5 --format vtk|csv``: a results file's data for other tools.

Two formats:

- ``vtk``: a ParaView time series, ``STEM.pvd`` (a VTK collection: one data set per
  recorded step with its ``timestep``) over ``STEM_<step>.vtu`` files written by meshio.
  Each holds the membrane as a polyline (VTK line cells between consecutive points,
  z = 0) through points of the cubic Hermite curve x(s) (``compare.hermite_curve``) at
  the union of the interface parameters s_i (``/initial/s``) and
  ``SAMPLES_PER_ELEMENT`` equal sub-intervals of every element. Point data: ``s`` (the
  reference arc length), ``velocity`` U and ``traction`` T (3 components, z = 0),
  exact at the interface points where the components exchange them and linear in s
  between them. Field data: ``time``, ``step``, ``pressure`` (the uniform level lambda)
  and ``volume``. meshio writes no VTK PolyData (``.vtp``), so the polylines are
  unstructured grids (``.vtu``) of line cells, which ParaView shows the same way.
- ``csv``: ``STEM_steps.csv``, one row per committed step of every one-dimensional
  ``/steps`` dataset (step, time, dt, pressure, volume, iterations, ...), the header
  naming each column with its unit in brackets (``STEP_UNITS``).

Units are the scene's own: lengths in the geometry's unit L, times in its unit T, the
pressure level lambda and the tractions a force per unit length F / L (a force per unit
depth of the planar model, F), volumes an area L^2; wall-clock times in seconds.
"""

from __future__ import annotations

import csv
import shutil
import tempfile
from pathlib import Path
from xml.sax.saxutils import quoteattr

import numpy as np

from structure_node.geometry import reference_curve

from .compare import hermite_curve

__all__ = ["FORMATS", "SAMPLES_PER_ELEMENT", "STEP_UNITS", "export_results", "frame_points"]

FORMATS = ("vtk", "csv")

SAMPLES_PER_ELEMENT = 8
"""Equal sub-intervals of every Hermite element in the polyline of the ``vtk`` export: on
the pancake's end caps (curvature 3, elements of length 0.1) a chord of 1/8 of an element
departs from the cubic by about 6e-5."""

STEP_UNITS = {
    "step": "index",
    "time": "T",
    "dt": "T",
    "pressure": "F/L",
    "volume": "L^2",
    "target_volume": "L^2",
    "coupling_iterations": "count",
    "newton_iterations": "count",
    "residual": "relative",
    "rejected": "count",
    "wall_time": "s",
    "flux_mismatch": "relative",
    "flux": "L^2/T",
    "error_shape": "L",
    "error_pressure": "relative",
}
"""The unit of every one-dimensional ``/steps`` dataset, in the scene's units (module
docstring); ``relative``: a ratio without unit."""


def frame_points(node_parameters: np.ndarray, interface_s: np.ndarray) -> np.ndarray:
    """The reference parameters of the polyline's points: every interface parameter and
    ``SAMPLES_PER_ELEMENT`` equal sub-intervals of every element, sorted, without
    repeats closer than 1e-12 of the length."""
    nodes = np.asarray(node_parameters, dtype=float)
    fractions = np.arange(SAMPLES_PER_ELEMENT) / SAMPLES_PER_ELEMENT
    dense = (nodes[:-1, None] + np.diff(nodes)[:, None] * fractions).ravel()
    s = np.union1d(np.concatenate((dense, nodes[-1:])), interface_s)
    length = nodes[-1] - nodes[0]
    keep = np.concatenate(([True], np.diff(s) > 1e-12 * length))
    return s[keep]


def export_results(results, fmt: str, out: Path, overwrite: bool = False) -> list[Path]:
    """Write the export of ``results`` (a ``coordinator.run.results.Results``) in format
    ``fmt`` into the directory ``out``; returns the files written, the main one first.

    A new directory is written under a temporary name beside it and renamed when
    complete, so a failed export leaves nothing; an existing one (``overwrite``) keeps
    its other files, and the frames of an earlier export of the same stem are removed.

    Raises
    ------
    ValueError
        For an unknown format, an existing ``out`` without ``overwrite`` (or one that is
        not a directory), a run without a committed step, or a ``vtk`` export of a run
        that did not record the ``dofs`` field.
    """
    if fmt not in FORMATS:
        raise ValueError(f"--format {fmt!r}: expected one of {', '.join(FORMATS)}")
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {str(out)!r} exists and is not a directory")
    if out.exists() and not overwrite:
        raise ValueError(f"--out {str(out)!r} exists; pass --overwrite to write into it")
    if not results.n_steps:
        raise ValueError(f"{results.path}: no committed step to export")
    if fmt == "vtk" and "dofs" not in results.steps:
        raise ValueError(f"{results.path}: the run did not record the 'dofs' field "
                         "([output] fields), which the polylines need")
    write = _write_vtk if fmt == "vtk" else _write_csv
    stem = results.path.stem
    if out.exists():
        for stale in out.glob(f"{stem}_*.vtu"):
            stale.unlink()
        return write(results, out, stem)
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    try:
        files = write(results, partial, stem)
        partial.rename(out)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise
    return [out / path.name for path in files]


def _write_csv(results, out: Path, stem: str) -> list[Path]:
    steps = results.steps
    names = [name for name in STEP_UNITS if name in steps and steps[name].ndim == 1]
    path = out / f"{stem}_steps.csv"
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow([f"{name} [{STEP_UNITS[name]}]" for name in names])
        for row in zip(*(steps[name].tolist() for name in names), strict=True):
            writer.writerow([repr(value) for value in row])
    return [path]


def _write_vtk(results, out: Path, stem: str) -> list[Path]:
    import meshio

    steps = results.steps
    nodes = reference_curve(results.scene.get("geometry", {})).node_parameters
    interface_s = np.asarray(results.initial["s"], dtype=float)
    s = frame_points(nodes, interface_s)
    lines = np.column_stack((np.arange(len(s) - 1), np.arange(1, len(s))))
    written = []
    for row in range(results.n_steps):
        points = np.zeros((len(s), 3))
        points[:, :2] = hermite_curve(nodes, steps["dofs"][row], s)
        point_data = {"s": s}
        for name, field in (("velocity", "U"), ("traction", "traction")):
            if field in steps:
                vectors = np.zeros((len(s), 3))
                for axis in range(2):
                    vectors[:, axis] = np.interp(s, interface_s, steps[field][row][:, axis])
                point_data[name] = vectors
        field_data = {name: steps[name][row] for name in ("time", "step", "pressure", "volume")
                      if name in steps}
        path = out / f"{stem}_{int(steps['step'][row]):06d}.vtu"
        meshio.write(path, meshio.Mesh(points, [("line", lines)], point_data=point_data),
                     file_format="vtu")
        _add_field_data(path, field_data)
        written.append(path)
    collection = out / f"{stem}.pvd"
    datasets = "".join(
        f'    <DataSet timestep="{time!r}" group="" part="0" file={quoteattr(path.name)}/>\n'
        for time, path in zip(steps["time"].tolist(), written, strict=True))
    collection.write_text('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n'
                          f"  <Collection>\n{datasets}  </Collection>\n</VTKFile>\n",
                          encoding="utf-8")
    return [collection, *written]


def _add_field_data(path: Path, values: dict) -> None:
    """Add the scalars ``values`` to the .vtu file ``path`` as VTK field data (meshio
    reads field data but does not write it), in ASCII as the shortest text that reads
    back the same double (``repr``)."""
    arrays = "".join(
        f'<DataArray type="{"Int64" if isinstance(value, int) else "Float64"}" Name="{name}" '
        f'NumberOfTuples="1" format="ascii">{value!r}</DataArray>\n'
        for name, value in ((name, value.item()) for name, value in values.items()))
    text = path.read_text(encoding="utf-8")
    grid = "<UnstructuredGrid>\n"
    path.write_text(text.replace(grid, f"{grid}<FieldData>\n{arrays}</FieldData>\n", 1),
                    encoding="utf-8")

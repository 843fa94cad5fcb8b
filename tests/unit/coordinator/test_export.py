"""`inflatables export`: the ParaView time series and the CSV table read back against the
HDF5 file they came from."""

import csv
import math
import xml.etree.ElementTree as ET

import meshio
import numpy as np
import pytest
from test_cli import run_cli

from coordinator import cli
from coordinator.analysis.export import SAMPLES_PER_ELEMENT, STEP_UNITS
from coordinator.run.results import read_results
from coordinator.run.results.layout import ALWAYS_LAYOUT, SELECTABLE_FIELDS

#: A coarse Stokes pancake with two interface points per element (so that the interface
#: points are not all element end points) over three steps.
SMALL_STOKES = ["--set", "geometry.elements=16", "--set", "structure.interface_points=2",
                "--set", "run.t_end=1.32", "--set", "output.checkpoint_every=0"]


@pytest.fixture(scope="module")
def stokes_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "small.h5"
    code = cli.main(["run", "--in-process", "--quiet", "--out", str(out), *SMALL_STOKES])
    assert code == 0
    return out


def test_vtk_series_holds_every_step_of_the_file(capsys, stokes_run, tmp_path):
    """The .pvd lists every step with its time; each .vtu is the Hermite curve through the
    interface points X, with U and the traction exactly there, and lambda, t as field data."""
    out = tmp_path / "vtk"
    code, printed, err = run_cli(capsys, "export", str(stokes_run), "--format", "vtk",
                                 "--out", str(out))
    assert code == 0, err
    assert f"export: {out / 'small.pvd'}" in printed
    results = read_results(stokes_run)
    steps, s_interface = results.steps, results.initial["s"]
    datasets = ET.parse(out / "small.pvd").getroot().find("Collection").findall("DataSet")
    assert [float(d.get("timestep")) for d in datasets] == steps["time"].tolist()
    elements = len(results.initial["dofs"]) - 1
    for row, dataset in enumerate(datasets):
        mesh = meshio.read(out / dataset.get("file"))
        s = mesh.point_data["s"]
        # the interface points (midpoints of the elements included) and 8 per element
        assert len(s) == elements * SAMPLES_PER_ELEMENT + 1
        at = np.searchsorted(s, s_interface)
        np.testing.assert_array_equal(s[at], s_interface)
        np.testing.assert_allclose(mesh.points[at, :2], steps["X"][row], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(mesh.points[:, 2], 0.0)
        np.testing.assert_array_equal(mesh.point_data["velocity"][at, :2], steps["U"][row])
        np.testing.assert_array_equal(mesh.point_data["traction"][at, :2],
                                      steps["traction"][row])
        for name in ("time", "pressure", "volume", "step"):
            assert mesh.field_data[name].ravel().tolist() == [steps[name][row]]
        lines = mesh.cells_dict["line"]
        np.testing.assert_array_equal(lines, np.column_stack((np.arange(len(s) - 1),
                                                              np.arange(1, len(s)))))
        # the polyline's length is the membrane's: the interface polygon is shorter by
        # at most the chord error, and the denser polyline lies between the two
        polygon = np.hypot(*np.diff(steps["X"][row], axis=0).T).sum()
        dense = np.hypot(*np.diff(mesh.points[:, :2], axis=0).T).sum()
        assert polygon < dense < polygon * (1 + 1e-2)
    assert results.steps["traction"].any()  # a test of something: the fluid pushed


def test_csv_holds_every_history_with_its_unit(capsys, stokes_run, tmp_path):
    """Every 1-D /steps dataset is a column named with its unit; the values read back bit
    for bit (NaN included)."""
    out = tmp_path / "csv"
    code, _, err = run_cli(capsys, "export", str(stokes_run), "--format", "csv",
                           "--out", str(out))
    assert code == 0, err
    with (out / "small_steps.csv").open(newline="") as handle:
        rows = list(csv.reader(handle))
    steps = read_results(stokes_run).steps
    one_dimensional = [name for name in (*ALWAYS_LAYOUT, *SELECTABLE_FIELDS)
                       if not SELECTABLE_FIELDS.get(name, ("", ()))[1]]
    assert rows[0] == [f"{name} [{STEP_UNITS[name]}]" for name in one_dimensional]
    assert len(rows) == 1 + len(steps["time"])
    for column, name in enumerate(one_dimensional):
        values = np.array([float(row[column]) for row in rows[1:]])
        np.testing.assert_array_equal(values, steps[name])
    assert math.isnan(float(rows[1][one_dimensional.index("error_shape")]))


def test_export_refuses_bad_input_in_one_line(capsys, stokes_run, tmp_path):
    """An existing --out without --overwrite, an unreadable file, an unknown format: exit 2,
    one line naming the problem; --overwrite writes into the directory."""
    out = tmp_path / "done"
    assert run_cli(capsys, "export", str(stokes_run), "--format", "csv", "--out", str(out))[0] == 0
    code, _, err = run_cli(capsys, "export", str(stokes_run), "--format", "csv",
                           "--out", str(out))
    assert code == 2
    assert err == f"inflatables: error: --out {str(out)!r} exists; pass --overwrite to write " \
                  "into it\n"
    assert run_cli(capsys, "export", str(stokes_run), "--format", "csv", "--out", str(out),
                   "--overwrite")[0] == 0
    text = tmp_path / "notes.h5"
    text.write_text("not a results file\n")
    code, _, err = run_cli(capsys, "export", str(text), "--format", "vtk",
                           "--out", str(tmp_path / "x"))
    assert code == 2 and err.count("\n") == 1
    assert "not a readable HDF5 file" in err
    assert not (tmp_path / "x").exists()
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["export", str(stokes_run), "--format", "xlsx"])
    assert exit_info.value.code == 2
    assert "invalid choice: 'xlsx'" in capsys.readouterr().err


def test_a_failed_export_leaves_no_directory(stokes_run, tmp_path, monkeypatch):
    """A write that fails half way leaves neither the directory nor its partial copy."""
    from coordinator.analysis import export

    def broken(*_):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(export, "_write_csv", broken)
    with pytest.raises(OSError):
        export.export_results(read_results(stokes_run), "csv", tmp_path / "out")
    assert list(tmp_path.iterdir()) == []


def test_overwrite_replaces_the_frames_of_an_earlier_export_and_keeps_other_files(
        capsys, stokes_run, tmp_path):
    """A frame of a longer earlier export would otherwise sit in the series' directory."""
    out = tmp_path / "vtk"
    out.mkdir()
    (out / "small_999999.vtu").write_text("a frame of an earlier export")
    (out / "notes.txt").write_text("the user's own")
    code, _, err = run_cli(capsys, "export", str(stokes_run), "--format", "vtk", "--out",
                           str(out), "--overwrite")
    assert code == 0, err
    assert not (out / "small_999999.vtu").exists()
    assert (out / "notes.txt").read_text() == "the user's own"
    assert len(list(out.glob("small_*.vtu"))) == read_results(stokes_run).n_steps

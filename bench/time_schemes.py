"""The time schemes' accuracy against their cost, through the whole run (t = 0..500), and
their observed orders.

Runs a shipped scene (``--scene``, default ``pancake``: string membrane, Stokes) in
process, one BLAS thread, for every combination of ``--schemes``, ``--dt`` and
``--elements`` (the inlet panels grow with the elements, 12 per 64), and prints per run its
wall time (median of ``--repeats``) and its errors against a reference converged in time
and space:

- ``d@T``: the symmetric Hausdorff distance between the run's membrane and the
  reference's at the time nearest to T (``coordinator.analysis.compare``);
- ``d max``, ``L2 max``: the largest distance and ||x - x_ref||_{L2(S)} / m(S) over the run;
- ``p max %``: the largest |lambda - lambda_ref| over t > 20, in % of the reference's
  largest lambda;
- ``order``: log(e(dt_prev) / e(dt)) / log(dt_prev / dt) between successive step sizes of
  one scheme and mesh (of d max and of p max).

The default reference is the stored sample ``bench/data/pancake_converged.npz`` (512
elements, BDF2, dt = 0.055; bench/convergence.py), compared at its 116 sample times; a
results file (``--reference ref.h5``, e.g. that run itself, some 500 MB) is compared at
every step of the run. Its own error: at 64 elements BDF2 at dt = 0.055 differs from
generalized-alpha at dt = 0.0275 by 7.2e-3 in shape and 3.7 % of max lambda in pressure,
so it resolves a few 1e-3 in shape and a few % in pressure (docs/measurements/accuracy.md).
For the smooth arc (``--scene arc-uniform``) make the reference a fine run of that scene
(e.g. ``--set run.dt=0.0390625 --set geometry.elements=256 --set
structure.time_scheme=generalized-alpha``) and pass it as ``--reference``.

Usage:

    python bench/time_schemes.py
    python bench/time_schemes.py --schemes generalized-alpha --dt 0.44 0.22 \
        --elements 64 128 --repeats 3
    python bench/time_schemes.py --scene arc-uniform --reference arc_ref.h5 \
        --dt 1.25 0.625 0.3125 --elements 32
"""

from __future__ import annotations

import argparse
import math
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from coordinator.analysis.compare import compare_runs, trajectory
from coordinator.run.results import read_results
from coordinator.run.scene import load_scene
from coordinator.studies.accuracy import errors as study_errors
from coordinator.studies.accuracy import reference_from_file

STORED_REFERENCE = Path(__file__).with_name("data") / "pancake_converged.npz"
"""The paper case's reference converged in time and space (bench/convergence.py)."""

MARKS = (50, 100, 150, 200, 300, 400, 500)
"""The times at which the distance is printed."""

INLET_PANELS_PER_64 = 12
"""Inlet panels per 64 elements (the shipped scene's 12 at 64, as ``study accuracy``)."""


def run(scene: str, scheme: str, dt: float, elements: int, out: Path) -> float:
    """One in-process run of ``scene``; its wall time (s)."""
    panels = max(2, round(INLET_PANELS_PER_64 * elements / 64))
    inlet = ["--set", f"fluid.inlet_panels={panels}"] if "inlet_panels" in load_scene(
        scene)["fluid"] else []
    command = [sys.executable, "-m", "coordinator.cli", "run", scene, "--in-process",
               "--quiet", "--overwrite", "--out", str(out),
               "--set", f"structure.time_scheme={scheme}", "--set", f"run.dt={dt}",
               "--set", f"geometry.elements={elements}", *inlet]
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    return float(read_results(out).attrs["wall_time"])


def errors(path: Path, reference) -> dict:
    """The run's errors against the reference's trajectory (module docstring); against a
    stored sample (.npz) at its sample times only."""
    results = read_results(path)
    run_trajectory = trajectory(results)
    if reference["samples"] is not None:
        times = np.asarray(reference["samples"].sample_times)
        times = times[times <= run_trajectory.times[-1] + 1e-9]
        found = study_errors(run_trajectory, reference["samples"], times, "largest")
        at = {mark: found["distance"][int(np.argmin(np.abs(times - mark)))] for mark in MARKS}
        late = times > 20.0
        return {"steps": results.n_steps, "at": at, "distance": float(found["distance"].max()),
                "l2": float(found["l2"].max()),
                "pressure": float(found["pressure"][late].max() * 100.0),
                "status": results.status}
    comparison = compare_runs(run_trajectory, reference["trajectory"], max_distances=400)
    at = {mark: comparison.distance[int(np.argmin(np.abs(comparison.distance_times - mark)))]
          for mark in MARKS}
    late = comparison.times > 20.0
    pressure = np.nanmax(comparison.pressure[late]) / reference["max_pressure"] * 100.0
    return {"steps": results.n_steps, "at": at, "distance": float(comparison.distance.max()),
            "l2": float(comparison.l2.max()), "pressure": float(pressure),
            "status": results.status}


def order(previous: dict | None, found: dict, key: str) -> str:
    """The observed order log(e(dt_prev) / e(dt)) / log(dt_prev / dt) between successive
    rows of one scheme and mesh, as text ("" for a first row)."""
    if previous is None or not found[key] > 0 or not previous[key] > 0:
        return ""
    return f"{math.log(previous[key] / found[key]) / math.log(previous['dt'] / found['dt']):.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", type=Path, default=STORED_REFERENCE,
                        help="a results file or stored sample (.npz) converged in time and "
                        "space (default: %(default)s)")
    parser.add_argument("--scene", default="pancake")
    parser.add_argument("--schemes", nargs="+",
                        default=["backward-euler", "bdf2", "generalized-alpha"])
    parser.add_argument("--dt", nargs="+", type=float, default=[0.44, 0.22])
    parser.add_argument("--elements", nargs="+", type=int, default=[64])
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    if args.reference.suffix == ".npz":
        samples = reference_from_file(args.reference)
        reference = {"samples": samples}
        print(f"reference {samples.description}: {len(samples.sample_times)} samples")
    else:
        reference_results = read_results(args.reference)
        reference = {"samples": None, "trajectory": trajectory(reference_results),
                     "max_pressure": float(np.max(np.abs(reference_results.steps["pressure"])))}
        print(f"reference {args.reference}: {reference_results.n_steps} steps, "
              f"max lambda {reference['max_pressure']:.4g}")
    header = (f"{'scheme':18s} {'dt':>6s} {'elem':>4s} {'wall s':>7s} {'steps':>6s} "
              + " ".join(f"{'d@' + str(mark):>7s}" for mark in MARKS)
              + f" {'d max':>7s} {'order':>5s} {'L2 max':>7s} {'p max %':>7s} {'order':>5s}")
    print(header)
    with tempfile.TemporaryDirectory() as scratch:
        for elements in args.elements:
            for scheme in args.schemes:
                previous = None
                for dt in sorted(args.dt, reverse=True):
                    out = Path(scratch) / f"{scheme}-{dt}-{elements}.h5"
                    walls = [run(args.scene, scheme, dt, elements, out)
                             for _ in range(args.repeats)]
                    found = {**errors(out, reference), "dt": dt}
                    print(f"{scheme:18s} {dt:6.4g} {elements:4d} {statistics.median(walls):7.1f} "
                          f"{found['steps']:6d} "
                          + " ".join(f"{found['at'][mark]:7.1e}" for mark in MARKS)
                          + f" {found['distance']:7.1e} {order(previous, found, 'distance'):>5s}"
                          f" {found['l2']:7.1e} {found['pressure']:7.2f}"
                          f" {order(previous, found, 'pressure'):>5s}"
                          + ("" if found["status"] == "ok" else f"  ({found['status']})"),
                          flush=True)
                    previous = found


if __name__ == "__main__":
    main()

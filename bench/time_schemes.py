"""The time schemes' accuracy against their cost, through the whole run (t = 0..500).

Runs the shipped ``pancake`` scene (string membrane, Stokes) in process, one BLAS thread,
for every combination of ``--schemes``, ``--dt`` and ``--elements`` (the inlet panels grow
with the elements, 12 per 64), and prints per run its wall time (median of ``--repeats``)
and its errors against a reference results file, at every recorded step of the run:

- ``d@T``: the symmetric Hausdorff distance between the run's membrane and the
  reference's at the step nearest to T (``coordinator.analysis.compare``; the reference
  interpolated linearly in time to the run's steps, compared on the reference parameter);
- ``d max``, ``L2 max``: the largest distance and ||x - x_ref||_{L2(S)} / m(S) over the run;
- ``p max %``: the largest |lambda - lambda_ref| over t > 20, in % of the reference's
  largest lambda.

The reference must be converged in time and space over t = 0..500: it is not stored (a
results file of some 500 MB); make it with

    inflatables run pancake --in-process --quiet --out ref.h5 --set geometry.elements=512 \\
        --set fluid.inlet_panels=96 --set structure.time_scheme=bdf2 --set run.dt=0.055

(26 minutes on the 2-core machine, niced beside other work). Its own error: at 64 elements
BDF2 at dt = 0.055 differs from generalized-alpha at dt = 0.0275 by 7.2e-3 in shape and
3.7 % of max lambda in pressure, so it is converged to a few 1e-3 in shape and a few % in
pressure (docs/measurements/accuracy.md).

Usage:

    python bench/time_schemes.py --reference ref.h5
    python bench/time_schemes.py --reference ref.h5 --schemes generalized-alpha \\
        --dt 0.44 0.22 --elements 64 128 --repeats 3
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from coordinator.analysis.compare import compare_runs, trajectory
from coordinator.run.results import read_results

MARKS = (50, 100, 150, 200, 300, 400, 500)
"""The times at which the distance is printed."""

INLET_PANELS_PER_64 = 12
"""Inlet panels per 64 elements (the shipped scene's 12 at 64, as ``study accuracy``)."""


def run(scheme: str, dt: float, elements: int, out: Path) -> float:
    """One in-process run of the paper's scene; its wall time (s)."""
    panels = max(2, round(INLET_PANELS_PER_64 * elements / 64))
    command = [sys.executable, "-m", "coordinator.cli", "run", "pancake", "--in-process",
               "--quiet", "--overwrite", "--out", str(out),
               "--set", f"structure.time_scheme={scheme}", "--set", f"run.dt={dt}",
               "--set", f"geometry.elements={elements}",
               "--set", f"fluid.inlet_panels={panels}"]
    subprocess.run(command, check=True)
    return float(read_results(out).attrs["wall_time"])


def errors(path: Path, reference) -> dict:
    """The run's errors against the reference's trajectory (module docstring)."""
    results = read_results(path)
    comparison = compare_runs(trajectory(results), reference["trajectory"],
                              max_distances=400)
    at = {mark: comparison.distance[int(np.argmin(np.abs(comparison.distance_times - mark)))]
          for mark in MARKS}
    late = comparison.times > 20.0
    pressure = np.nanmax(comparison.pressure[late]) / reference["max_pressure"] * 100.0
    return {"steps": results.n_steps, "at": at, "distance": float(comparison.distance.max()),
            "l2": float(comparison.l2.max()), "pressure": float(pressure),
            "status": results.status}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", type=Path, required=True)
    parser.add_argument("--schemes", nargs="+",
                        default=["backward-euler", "bdf2", "generalized-alpha"])
    parser.add_argument("--dt", nargs="+", type=float, default=[0.44, 0.22])
    parser.add_argument("--elements", nargs="+", type=int, default=[64])
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    reference_results = read_results(args.reference)
    reference = {"trajectory": trajectory(reference_results),
                 "max_pressure": float(np.max(np.abs(reference_results.steps["pressure"])))}
    print(f"reference {args.reference}: {reference_results.n_steps} steps, "
          f"max lambda {reference['max_pressure']:.4g}")
    header = (f"{'scheme':18s} {'dt':>6s} {'elem':>4s} {'wall s':>7s} {'steps':>6s} "
              + " ".join(f"{'d@' + str(mark):>7s}" for mark in MARKS)
              + f" {'d max':>7s} {'L2 max':>7s} {'p max %':>7s}")
    print(header)
    with tempfile.TemporaryDirectory() as scratch:
        for elements in args.elements:
            for scheme in args.schemes:
                for dt in args.dt:
                    out = Path(scratch) / f"{scheme}-{dt}-{elements}.h5"
                    walls = [run(scheme, dt, elements, out) for _ in range(args.repeats)]
                    found = errors(out, reference)
                    print(f"{scheme:18s} {dt:6.4g} {elements:4d} {statistics.median(walls):7.1f} "
                          f"{found['steps']:6d} "
                          + " ".join(f"{found['at'][mark]:7.1e}" for mark in MARKS)
                          + f" {found['distance']:7.1e} {found['l2']:7.1e} "
                          f"{found['pressure']:7.2f}"
                          + ("" if found["status"] == "ok" else f"  ({found['status']})"),
                          flush=True)


if __name__ == "__main__":
    main()

"""The error estimate of ``run.error_estimate`` against the measured error, and its cost.

For every combination of ``--schemes``, ``--dt`` and ``--elements`` (the inlet panels
grow with the elements, 12 per 64) the scene runs twice as three processes (``inflatables
run``): with ``run.error_estimate = true`` and without, and the table prints

- the wall times (median of ``--repeats``) and their ratio (the estimate's cost: its four
  companion runs go beside the run, on the core it leaves);
- at each of ``--marks``: the estimated error of the shape (a length) and of the pressure
  (in % of the reference's max lambda), the error measured against ``--reference`` (the
  curve distance, ``coordinator.analysis.compare``, and |lambda - lambda_ref|), and their
  ratio estimated / measured. Both are the largest over a window of +-WINDOW time units
  around the mark: the pressure oscillates after the membrane goes taut, and its error
  passes through 0 at single times.

The reference must be converged in time and space over the run (bench/time_schemes.py
says how the paper case's was made; about 26 minutes on the 2-core machine).

Usage:

    python bench/error_estimate.py --reference ref.h5
    python bench/error_estimate.py --reference ref.h5 --schemes generalized-alpha \\
        --dt 0.22 --elements 128 --set geometry.w=6
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from coordinator.analysis.compare import curve_distance, trajectory
from coordinator.analysis.error_estimate import estimate_from
from coordinator.run.results import read_results

WINDOW = 10.0
"""Half width of the window around each mark (time units)."""

INLET_PANELS_PER_64 = 12
"""Inlet panels per 64 elements (the shipped scene's 12 at 64)."""


def run(scene: str, settings: list[str], estimate: bool, out: Path) -> float:
    """One three-process run; its wall time (s), as the command takes it."""
    command = [sys.executable, "-m", "coordinator.cli", "run", scene, "--quiet",
               "--overwrite", "--out", str(out), "--set",
               f"run.error_estimate={'true' if estimate else 'false'}"]
    for setting in settings:
        command += ["--set", setting]
    started = time.perf_counter()
    subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - started


def measured(path: Path, reference, marks) -> dict:
    """Estimated and measured errors around each mark (module docstring)."""
    results = read_results(path)
    found = estimate_from(results.error_estimate)
    mine = trajectory(results)
    rows = {}
    for mark in marks:
        window = np.abs(found.shape_times - mark) <= WINDOW
        times = found.shape_times[window]
        shape = max(curve_distance(mine.node_parameters, mine.at(t)[0],
                                   reference["trajectory"].node_parameters,
                                   reference["trajectory"].at(t)[0]) for t in times)
        window_p = np.abs(found.pressure_times - mark) <= WINDOW
        pressure = max(abs(mine.at(t)[1] - reference["trajectory"].at(t)[1])
                       for t in found.pressure_times[window_p])
        scale = 100.0 / reference["max_pressure"]
        rows[mark] = {"shape": (float(found.shape[window].max()), shape),
                      "pressure": (float(found.pressure[window_p].max()) * scale,
                                   pressure * scale)}
    return {"rows": rows, "orders": found.orders, "notes": found.notes}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", type=Path, required=True)
    parser.add_argument("--scene", default="pancake")
    parser.add_argument("--schemes", nargs="+", default=["backward-euler", "generalized-alpha"])
    parser.add_argument("--dt", nargs="+", type=float, default=[0.44])
    parser.add_argument("--elements", nargs="+", type=int, default=[64])
    parser.add_argument("--marks", nargs="+", type=float, default=[150.0, 300.0, 490.0])
    parser.add_argument("--set", action="append", default=[], dest="settings",
                        help="a further section.key=value of every run")
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    reference_results = read_results(args.reference)
    reference = {"trajectory": trajectory(reference_results),
                 "max_pressure": float(np.max(np.abs(reference_results.steps["pressure"])))}
    print(f"reference {args.reference}: {reference_results.n_steps} steps, "
          f"max lambda {reference['max_pressure']:.4g}; errors: largest over t +- {WINDOW:g}")
    print(f"{'scheme':18s} {'dt':>6s} {'elem':>4s} {'wall s':>7s} {'w/ est':>7s} {'ratio':>5s}"
          f" {'t':>5s} {'shape est':>9s} {'measured':>9s} {'ratio':>5s} {'p est %':>7s} "
          f"{'p meas %':>8s} {'ratio':>5s}")
    with tempfile.TemporaryDirectory() as scratch:
        for elements in args.elements:
            for scheme in args.schemes:
                for dt in args.dt:
                    panels = max(2, round(INLET_PANELS_PER_64 * elements / 64))
                    settings = [f"structure.time_scheme={scheme}", f"run.dt={dt}",
                                f"geometry.elements={elements}",
                                f"fluid.inlet_panels={panels}", *args.settings]
                    out = Path(scratch) / "run.h5"
                    plain = [run(args.scene, settings, False, out)
                             for _ in range(args.repeats)]
                    with_estimate = [run(args.scene, settings, True, out)
                                     for _ in range(args.repeats)]
                    found = measured(out, reference, args.marks)
                    wall, wall_estimate = (statistics.median(plain),
                                           statistics.median(with_estimate))
                    for k, (mark, row) in enumerate(found["rows"].items()):
                        head = (f"{scheme:18s} {dt:6.4g} {elements:4d} {wall:7.1f} "
                                f"{wall_estimate:7.1f} {wall_estimate / wall:5.2f}" if k == 0
                                else " " * 50)
                        (se, sm), (pe, pm) = row["shape"], row["pressure"]
                        print(f"{head} {mark:5g} {se:9.2e} {sm:9.2e} {se / sm:5.2f} "
                              f"{pe:7.2f} {pm:8.2f} {pe / pm:5.2f}", flush=True)
                    orders = ", ".join(f"{key} {value:.2f}" for key, value
                                       in found["orders"].items() if "ratio" not in key)
                    print(f"{'':50s} observed orders: {orders}")
                    for note in found["notes"]:
                        print(f"{'':50s} note: {note}")


if __name__ == "__main__":
    main()

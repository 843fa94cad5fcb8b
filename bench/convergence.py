"""Accuracy of the paper's Stokes case against a converged reference, with its cost.

Runs the shipped ``pancake`` scene (string membrane, Stokes, dt = 0.44) in-process with
one BLAS thread, to t = 200, under a list of settings, and prints per run the wall time
and the errors at t = 100 and t = 150 (the step times 100.32 and 150.04) against the
stored reference
(``bench/data/pancake_reference.npz``) in three measures:

- ``shape``: the symmetric Hausdorff distance between the two membranes
  (``coordinator.analysis.compare.curve_distance``);
- ``L2``: the paper's ||x - x_ref||_{L2(S)} / m(S), exact on the Hermite curves;
- ``pressure``: |lambda - lambda_ref| / |lambda_ref|, the uniform pressure level.

Tables:

1. ``settings``: at the paper's resolution (64 elements), what each accuracy setting
   buys and costs, from the settings of before this study (equal inlet panels, no
   grading, no hinge refinement) to the shipped defaults and beyond;
2. ``space``: the mesh family of the defaults (elements doubled, inlet panels with them),
   with the observed order of each error, log2(e(N) / e(2N));
3. ``time``: dt halved at 64 elements, for backward Euler and BDF2
   (``structure.time_scheme``); the reference is at dt = 0.44, so the table gives the
   differences between successive step sizes and their observed orders.

The reference: the defaults' mesh family at 512 elements (grading 4, the hinge elements
split 8 times, 96 inlet panels whose end panels are split 6 times), dt = 0.44. An
independent fine run (1024 elements, grading 4, 7 splits, 128 inlet panels growing
geometrically by 1.05 towards the middle: another inlet family, 13 minutes) differs from
it by 2.6e-5 / 8.1e-5 / 2.0e-4 in shape and 0.4 / 0.9 / 1.0 % in pressure at
t = 50 / 100 / 150: the pressure level is known to about 1 %, the shape to 1e-4. The
reference took 144 s on the 2-core machine; recompute it with

    python bench/convergence.py --make-reference

or store it from a results file of such a run (``inflatables run --in-process --set ...``):

    python bench/convergence.py --make-reference ref.h5

The runs and the error measures are those of ``coordinator.studies`` (``inflatables study
accuracy`` is the general sweep; ``--reference bench/data/pancake_reference.npz`` measures
it against this reference); this benchmark adds the fixed tables, repeated timings and
the reference itself.

Usage:

    python bench/convergence.py                     # all tables (about 10 minutes)
    python bench/convergence.py --tables settings   # one table
    python bench/convergence.py --repeats 3         # median wall time of 3 runs
"""

from __future__ import annotations

import argparse
import math
import statistics
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from coordinator.analysis import compare
from coordinator.analysis.compare import Trajectory, curve_distance, l2_difference, trajectory
from coordinator.run.results import read_results, software_version
from coordinator.run.scene import load_scene
from coordinator.studies.accuracy import Reference, reference_from_file
from coordinator.studies.accuracy import errors as study_errors
from coordinator.studies.cases import Case, run_cases

REFERENCE = Path(__file__).with_name("data") / "pancake_reference.npz"
REFERENCE_SETTINGS = ("geometry.elements=512", "fluid.inlet_panels=96")
# Comparisons at step times of every dt = 0.44 / 2^k (the pressure lambda carries the
# discrete acceleration and moves by up to 1 % within a step of the breathing phase, so it
# is compared where every run has a step, not interpolated across one): steps 114, 228,
# 341 and 454 of 0.44, t = 50.16, 100.32, 150.04, 199.76.
SAMPLE_TIMES = tuple(0.44 * k for k in (114, 228, 341, 454))
ERROR_TIMES = SAMPLE_TIMES[1:3]
T_END = 200.0

BEFORE = ("geometry.grading=0.0", "geometry.hinge_refinement=0", "fluid.inlet_panels=4",
          "fluid.inlet_refinement=0")
SETTINGS = {
    "before (uniform, 4 equal inlet panels)": BEFORE,
    "+ graded (grading 4)": ("geometry.hinge_refinement=0", "fluid.inlet_panels=4",
                             "fluid.inlet_refinement=0"),
    "+ hinge refinement 8": ("fluid.inlet_panels=4", "fluid.inlet_refinement=0"),
    "+ 12 inlet panels refined 6 (defaults)": (),
    "defaults, 8 inlet panels": ("fluid.inlet_panels=8",),
    "defaults, 16 inlet panels": ("fluid.inlet_panels=16",),
    "defaults, inlet refinement 8": ("fluid.inlet_refinement=8",),
    "defaults, hinge refinement 6": ("geometry.hinge_refinement=6",),
    "defaults, interface_points 2": ("structure.interface_points=2",),
    "defaults, 80 elements": ("geometry.elements=80",),
    "defaults, 96 elements": ("geometry.elements=96", "fluid.inlet_panels=18"),
}
SPACE = {f"{n} elements": (f"geometry.elements={n}", f"fluid.inlet_panels={12 * n // 64}")
         for n in (64, 128, 256)}
TIME = {scheme: {f"{scheme}, dt = {dt:g}": (f"run.dt={dt}", f"structure.time_scheme={scheme}")
                 for dt in (0.44, 0.22, 0.11)}
        for scheme in ("backward-euler", "bdf2")}


def run(overrides: tuple[str, ...], t_end: float = T_END) -> tuple[Trajectory, float, dict]:
    """One in-process run of the pancake scene with ``overrides`` (``coordinator.studies``,
    in this process); its trajectory, wall time (the time loop's) and summary."""
    case = Case("run", None, (*overrides, f"run.t_end={t_end}", "output.checkpoint_every=0"))
    with tempfile.TemporaryDirectory() as directory:
        results = read_results(run_cases([case], directory, workers=1, log=_quiet)["run"])
    if results.status != "ok":
        raise RuntimeError(f"run {overrides} failed: {results.attrs['message']}")
    return trajectory(results), float(results.attrs["wall_time"]), {
        "coupling": float(results.attrs["mean_coupling_iterations"]),
        "steps": results.n_steps}


def _quiet(_message: str) -> None:
    pass


def make_reference(results_file: str | None = None) -> None:
    """Run the reference (or read it from a results file of a run with the reference
    settings) and store its membranes and pressures at SAMPLE_TIMES."""
    if results_file is None:
        trajectory, seconds, summary = run(REFERENCE_SETTINGS)
    else:
        results = read_results(results_file)
        wanted = load_scene(None, [*REFERENCE_SETTINGS, f"run.t_end={T_END}"]).sections
        given = load_scene(results.scene).sections          # with today's defaults filled
        for section in ("geometry", "structure", "fluid", "inflow", "coupling"):
            if given[section] != wanted[section]:
                raise SystemExit(f"{results_file}: [{section}] is not the reference's "
                                 f"({given[section]} != {wanted[section]})")
        if given["run"]["dt"] != wanted["run"]["dt"] or results.status != "ok":
            raise SystemExit(f"{results_file}: not a finished run at dt = {wanted['run']['dt']}")
        trajectory = compare.trajectory(results)
        seconds = float(results.attrs["wall_time"])
        summary = {"coupling": float(results.attrs["mean_coupling_iterations"])}
    states = [trajectory.at(t) for t in SAMPLE_TIMES]
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                cwd=Path(__file__).parent, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    REFERENCE.parent.mkdir(exist_ok=True)
    np.savez_compressed(
        REFERENCE, node_parameters=trajectory.node_parameters, times=np.array(SAMPLE_TIMES),
        dofs=np.array([dofs for dofs, _ in states]),
        pressure=np.array([pressure for _, pressure in states]),
        settings=np.array(REFERENCE_SETTINGS), software_version=software_version(),
        commit=commit, wall_time=seconds,
        command="python bench/convergence.py --make-reference"
                + ("" if results_file is None else f" (read from {results_file})"))
    print(f"reference written to {REFERENCE} ({seconds:.0f} s, "
          f"{summary['coupling']:.2f} coupling iterations per step)")


def load_reference() -> Reference:
    if not REFERENCE.exists():
        raise SystemExit(f"{REFERENCE} is missing: python bench/convergence.py --make-reference")
    return reference_from_file(REFERENCE)


def errors(run_trajectory: Trajectory, reference: Reference, times=ERROR_TIMES) -> list[tuple]:
    """(shape, L2, pressure) at each of ``times`` against the reference (``study.errors``,
    the pressure relative to the reference's at the same time)."""
    measured = study_errors(run_trajectory, reference, times)
    return list(zip(measured["distance"], measured["l2"], measured["pressure"], strict=True))


def _timed(overrides, repeats):
    runs = [run(overrides) for _ in range(repeats)]
    return runs[-1][0], statistics.median(seconds for _, seconds, _ in runs), runs[-1][2]


HEADER = (f"{'run':<38} {'wall s':>7} {'/ first':>7} {'coupl':>5}"
          + "".join(f" | {'shape':>8} {'L2':>8} {'press.':>7} (t={t:.1f})" for t in ERROR_TIMES))


def _row(name, seconds, first, summary, errs):
    text = f"{name:<38} {seconds:7.1f} {seconds / first:7.2f} {summary['coupling']:5.2f}"
    for shape, l2, pressure in errs:
        text += f" | {shape:8.1e} {l2:8.1e} {100 * pressure:6.2f}%        "
    return text


def settings_table(reference, repeats, table=SETTINGS, orders=False):
    print(HEADER)
    print("-" * len(HEADER))
    first, previous = None, None
    for name, overrides in table.items():
        trajectory, seconds, summary = _timed(overrides, repeats)
        errs = errors(trajectory, reference)
        first = first or seconds
        print(_row(name, seconds, first, summary, errs))
        if orders and previous is not None:
            rates = [math.log2(a / b) if b > 0 else math.inf
                     for pair_a, pair_b in zip(previous, errs, strict=True)
                     for a, b in zip(pair_a, pair_b, strict=True)]
            print(f"{'  observed order':<62}"
                  + "".join(f" | {rates[3 * i]:8.2f} {rates[3 * i + 1]:8.2f} "
                            f"{rates[3 * i + 2]:7.2f}        " for i in range(len(ERROR_TIMES))))
        previous = errs


def time_table(repeats, runs):
    """Differences between successive step sizes of one scheme (the reference is at
    dt = 0.44), with their observed orders."""
    print(f"{'run':<38} {'wall s':>7}"
          + "".join(f" | {'shape':>8} {'L2':>8} {'press.':>7} (t={t:.1f})" for t in ERROR_TIMES)
          + "   orders (shape, L2, pressure)")
    previous = previous_differences = None
    for name, overrides in runs.items():
        trajectory, seconds, _ = _timed(overrides, repeats)
        samples = {t: trajectory.at(t) for t in ERROR_TIMES}
        line = f"{name:<38} {seconds:7.1f}"
        if previous is not None:
            nodes = trajectory.node_parameters
            differences = [(curve_distance(nodes, previous[t][0], nodes, samples[t][0]),
                            l2_difference(nodes, previous[t][0], nodes, samples[t][0]),
                            abs(previous[t][1] - samples[t][1]) / abs(samples[t][1]))
                           for t in ERROR_TIMES]
            line += "".join(f" | {d:8.1e} {l2:8.1e} {100 * p:6.2f}%         "
                            for d, l2, p in differences)
            if previous_differences is not None:
                line += "   " + " ".join(
                    f"{math.log2(old / new):.2f}"
                    for old_t, new_t in zip(previous_differences, differences, strict=True)
                    for old, new in zip(old_t, new_t, strict=True))
            previous_differences = differences
        print(line)
        previous = samples


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--make-reference", nargs="?", const="", metavar="RESULTS.h5",
                        help="run the reference (or read it from a results file of a run "
                        "with the reference settings) and store it")
    parser.add_argument("--tables", nargs="+", default=["settings", "space", "time"],
                        choices=["settings", "space", "time"])
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args(argv)
    if args.make_reference is not None:
        make_reference(args.make_reference or None)
        return
    reference = load_reference()
    with np.load(REFERENCE) as stored:
        print(f"reference: {reference.description}, {float(stored['wall_time']):.0f} s, "
              f"commit {stored['commit']}")
    print(f"runs: the pancake scene to t = {T_END:g}, in-process, 1 BLAS thread, "
          f"median wall time of {args.repeats} run(s)\n")
    if "settings" in args.tables:
        print("1. settings at the paper's resolution (64 elements, dt = 0.44)")
        settings_table(reference, args.repeats)
        print()
    if "space" in args.tables:
        print("2. space: the defaults' mesh family (inlet panels with the elements)")
        settings_table(reference, args.repeats, SPACE, orders=True)
        print()
    if "time" in args.tables:
        print("3. time: 64 elements, differences to the previous dt (same scheme)")
        for runs in TIME.values():
            time_table(args.repeats, runs)


if __name__ == "__main__":
    main()

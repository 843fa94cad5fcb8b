"""Accuracy of the paper's Stokes case against a reference converged in time and space
through the whole run (t = 0..500), with its cost.

Runs the shipped ``pancake`` scene (string membrane, Stokes) in-process with one BLAS
thread, to t = 500, under a list of settings, and prints per run the wall time and the
errors at t = 150.04, 300.08 and 499.84 (step times of every dt = 0.44 / 2^k) and the
largest over the reference's samples (every 4.4 time units), against the stored reference
(``bench/data/pancake_converged.npz``), in three measures:

- ``shape``: the symmetric Hausdorff distance between the two membranes
  (``coordinator.analysis.compare.curve_distance``);
- ``L2``: the paper's ||x - x_ref||_{L2(S)} / m(S), exact on the Hermite curves;
- ``pressure``: |lambda - lambda_ref| in % of the reference's largest lambda over the
  samples.

Tables (each run's time scheme and step are those of ``--base``, by default
generalized-alpha at dt = 0.11, whose time error, about 5e-3 in shape at 64 elements, is
below the spatial errors measured; the time schemes' own table is bench/time_schemes.py):

1. ``settings``: at the paper's resolution (64 elements), what each spatial setting buys
   and costs, from the settings of before (equal inlet panels, no grading, no hinge
   refinement) to the shipped defaults and beyond;
2. ``space``: the mesh family of the defaults (elements doubled, inlet panels with them),
   with the observed order of each error, log2(e(N) / e(2N)).

The reference: 512 elements (grading 4, the hinge elements split 8 times, 96 inlet panels
whose end panels are split 6 times), BDF2, dt = 0.055, t = 0..500 (9091 steps, 26 minutes
on the 2-core machine beside other work). Its own error: at 64 elements BDF2 at dt = 0.055
differs from generalized-alpha at dt = 0.0275 by 7.2e-3 in shape and 3.7 % of max lambda
in pressure (docs/measurements/accuracy.md): errors below a few 1e-3 in shape and a few %
in pressure are not resolved by it. Store its samples from a results file of that run with

    inflatables run pancake --in-process --quiet --out ref.h5 --set geometry.elements=512 \
        --set fluid.inlet_panels=96 --set structure.time_scheme=bdf2 --set run.dt=0.055
    python bench/convergence.py --make-reference ref.h5

(the stored file keeps the membrane at SAMPLE_TIMES, in 32-bit floats: 6e-8 relative,
far below the errors measured). ``inflatables study accuracy --reference
bench/data/pancake_converged.npz`` measures any sweep against it.

Usage:

    python bench/convergence.py                     # both tables
    python bench/convergence.py --tables space      # one table
    python bench/convergence.py --base structure.time_scheme=bdf2 run.dt=0.055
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
from coordinator.analysis.compare import Trajectory, trajectory
from coordinator.run.results import read_results, software_version
from coordinator.run.scene import load_scene
from coordinator.studies.accuracy import Reference, reference_from_file
from coordinator.studies.accuracy import errors as study_errors
from coordinator.studies.cases import Case, run_cases

REFERENCE = Path(__file__).with_name("data") / "pancake_converged.npz"
REFERENCE_SETTINGS = ("geometry.elements=512", "fluid.inlet_panels=96",
                      "structure.time_scheme=bdf2", "run.dt=0.055")
T_END = 500.0
# Comparisons at step times of every dt = 0.44 / 2^k (the pressure lambda carries the
# discrete acceleration and moves by up to 1 % within a step of the breathing phase, so it
# is compared where every run has a step, not interpolated across one).
ERROR_TIMES = (0.44 * 341, 0.44 * 682, 0.44 * 1136)  # t = 150.04, 300.08, 499.84
SAMPLE_TIMES = tuple(sorted({*(0.44 * 10 * k for k in range(1, 114)), *ERROR_TIMES}))
BASE = ("structure.time_scheme=generalized-alpha", "run.dt=0.11")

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


def make_reference(results_file: str) -> None:
    """Store the membranes and pressures at SAMPLE_TIMES of a finished results file of a
    run with the reference settings (module docstring)."""
    results = read_results(results_file)
    wanted = load_scene(None, [*REFERENCE_SETTINGS, f"run.t_end={T_END}"]).sections
    given = load_scene(results.scene).sections          # with today's defaults filled
    for section in ("geometry", "structure", "fluid", "inflow", "coupling"):
        if given[section] != wanted[section]:
            raise SystemExit(f"{results_file}: [{section}] is not the reference's "
                             f"({given[section]} != {wanted[section]})")
    if (given["run"]["dt"] != wanted["run"]["dt"] or results.status != "ok"
            or results.steps["time"][-1] < T_END - 1e-9):
        raise SystemExit(f"{results_file}: not a finished run to t = {T_END:g} at "
                         f"dt = {wanted['run']['dt']}")
    reference = compare.trajectory(results)
    states = [reference.at(t) for t in SAMPLE_TIMES]
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                                cwd=Path(__file__).parent, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    REFERENCE.parent.mkdir(exist_ok=True)
    seconds = float(results.attrs["wall_time"])
    np.savez_compressed(
        REFERENCE, node_parameters=reference.node_parameters, times=np.array(SAMPLE_TIMES),
        dofs=np.array([dofs for dofs, _ in states], dtype=np.float32),
        pressure=np.array([pressure for _, pressure in states]),
        settings=np.array(REFERENCE_SETTINGS), software_version=software_version(),
        commit=commit, wall_time=seconds,
        command=f"python bench/convergence.py --make-reference {results_file}")
    print(f"reference written to {REFERENCE} ({len(SAMPLE_TIMES)} samples of a run of "
          f"{seconds:.0f} s)")


def load_reference() -> Reference:
    if not REFERENCE.exists():
        raise SystemExit(f"{REFERENCE} is missing: python bench/convergence.py "
                         "--make-reference ref.h5 (module docstring)")
    return reference_from_file(REFERENCE)


def errors(run_trajectory: Trajectory, reference: Reference) -> dict[str, list[float]]:
    """Shape, L2 and pressure (in % of the reference's largest lambda) at each of
    ERROR_TIMES, then the largest over SAMPLE_TIMES (``study.errors``)."""
    measured = study_errors(run_trajectory, reference, SAMPLE_TIMES, "largest")
    at = [SAMPLE_TIMES.index(t) for t in ERROR_TIMES]
    return {name: [float(values[k]) for k in at] + [float(values.max())]
            for name, values in (("shape", measured["distance"]), ("L2", measured["l2"]),
                                 ("pressure", 100.0 * measured["pressure"]))}


def _timed(overrides, repeats):
    runs = [run(overrides) for _ in range(repeats)]
    return runs[-1][0], statistics.median(seconds for _, seconds, _ in runs), runs[-1][2]


COLUMNS = [f"t={t:.0f}" for t in ERROR_TIMES] + ["max"]
HEADER = (f"{'run':<40} {'wall s':>7} {'/ first':>7} {'coupl':>5} |"
          + "".join(f" {'shape ' + c:>11}" for c in COLUMNS) + " |"
          + "".join(f" {'L2 ' + c:>9}" for c in COLUMNS) + " |"
          + "".join(f" {'p% ' + c:>9}" for c in COLUMNS))


def _cells(values: dict[str, list[float]]) -> str:
    return (" |" + "".join(f" {v:11.2e}" for v in values["shape"])
            + " |" + "".join(f" {v:9.2e}" for v in values["L2"])
            + " |" + "".join(f" {v:9.2f}" for v in values["pressure"]))


def settings_table(reference, repeats, base, table=SETTINGS, orders=False):
    print(HEADER)
    print("-" * len(HEADER))
    first, previous = None, None
    for name, overrides in table.items():
        found, seconds, summary = _timed((*base, *overrides), repeats)
        errs = errors(found, reference)
        first = first or seconds
        print(f"{name:<40} {seconds:7.1f} {seconds / first:7.2f} {summary['coupling']:5.2f}"
              + _cells(errs), flush=True)
        if orders and previous is not None:
            rates = {measure: [math.log2(a / b) if b > 0 else math.inf
                               for a, b in zip(previous[measure], errs[measure], strict=True)]
                     for measure in errs}
            print(f"{'  observed order':<62}"
                  + " |" + "".join(f" {v:11.2f}" for v in rates["shape"])
                  + " |" + "".join(f" {v:9.2f}" for v in rates["L2"])
                  + " |" + "".join(f" {v:9.2f}" for v in rates["pressure"]))
        previous = errs


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--make-reference", metavar="RESULTS.h5",
                        help="store the samples of a finished run with the reference "
                        "settings (module docstring)")
    parser.add_argument("--tables", nargs="+", default=["settings", "space"],
                        choices=["settings", "space"])
    parser.add_argument("--base", nargs="+", default=list(BASE), metavar="KEY=VALUE",
                        help="the time discretisation of every run (default: "
                        + " ".join(BASE) + ")")
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args(argv)
    if args.make_reference is not None:
        make_reference(args.make_reference)
        return
    reference = load_reference()
    with np.load(REFERENCE) as stored:
        print(f"reference: {reference.description}, {float(stored['wall_time']):.0f} s, "
              f"commit {stored['commit']}")
    print(f"runs: the pancake scene to t = {T_END:g} with {' '.join(args.base)}, in-process, "
          f"1 BLAS thread, median wall time of {args.repeats} run(s); errors at t = "
          + ", ".join(f"{t:.2f}" for t in ERROR_TIMES)
          + f" and the largest over {len(SAMPLE_TIMES)} samples\n")
    if "settings" in args.tables:
        print("1. settings at the paper's resolution (64 elements)")
        settings_table(reference, args.repeats, tuple(args.base))
        print()
    if "space" in args.tables:
        print("2. space: the defaults' mesh family (inlet panels with the elements)")
        settings_table(reference, args.repeats, tuple(args.base), SPACE, orders=True)


if __name__ == "__main__":
    main()

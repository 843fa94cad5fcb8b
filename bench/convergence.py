"""Accuracy of the paper's Stokes case against a converged reference, with its cost.

Runs the shipped ``pancake`` scene (string membrane, Stokes, dt = 0.44) in-process with
one BLAS thread, to t = 200, under a list of settings, and prints per run the wall time
and the errors at t = 100 and t = 150 against the stored reference
(``bench/data/pancake_reference.npz``) in three measures:

- ``shape``: the symmetric Hausdorff distance between the two membranes
  (``coordinator.compare.curve_distance``);
- ``L2``: the paper's ||x - x_ref||_{L2(S)} / m(S), exact on the Hermite curves;
- ``pressure``: |lambda - lambda_ref| / |lambda_ref|, the uniform pressure level.

Tables:

1. ``settings``: at the paper's resolution (64 elements), what each accuracy setting
   buys and costs, from the settings of before this study (equal inlet panels, no
   grading, no hinge refinement) to the shipped defaults and beyond;
2. ``space``: the mesh family of the defaults (elements doubled, inlet panels with them),
   with the observed order of each error, log2(e(N) / e(2N));
3. ``time``: dt halved at 64 elements; the reference is at dt = 0.44, so the table gives
   the differences between successive step sizes and their observed order (first for
   backward Euler), at the same times.

The reference: 1024 elements graded towards the curved ends (grading 4), the hinge
elements split 7 times, 128 inlet panels growing by 1.05 towards the middle, dt = 0.44;
it agrees with the same family at 512 elements (6 splits, 64 inlet panels) to
8e-5 / 2e-4 / 4e-4 in shape and 0.3 / 0.6 / 0.7 % in pressure at t = 50 / 100 / 150. It
took 13 minutes on the 2-core machine; recompute it with

    python bench/convergence.py --make-reference

or store it from a results file of such a run (``inflatables run --in-process --set ...``):

    python bench/convergence.py --make-reference ref.h5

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
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from coordinator import compare
from coordinator.compare import Trajectory, curve_distance, l2_difference
from coordinator.results import MemoryRecorder, read_results, software_version
from coordinator.scene import load_scene
from coordinator.timeloop import run_coupled
from fluid_node.component import FluidComponent
from structure_node.component import StructureComponent
from structure_node.geometry import reference_curve

REFERENCE = Path(__file__).with_name("data") / "pancake_reference.npz"
REFERENCE_SETTINGS = ("geometry.elements=512", "fluid.inlet_panels=96")
SAMPLE_TIMES = (50.0, 100.0, 150.0, 200.0)
ERROR_TIMES = (100.0, 150.0)
T_END = 200.0

BEFORE = ("geometry.grading=0.0", "geometry.hinge_refinement=0", "fluid.inlet_panels=4",
          "fluid.inlet_grading=1.0")
SETTINGS = {
    "before (4 equal inlet panels)": BEFORE,
    "+ graded (grading 4)": BEFORE[1:3] + ("geometry.grading=4.0", BEFORE[3]),
    "+ hinge refinement 8": ("geometry.grading=4.0", "geometry.hinge_refinement=8",
                             "fluid.inlet_panels=4", "fluid.inlet_grading=1.0"),
    "+ 24 graded inlet panels (defaults)": (),
    "defaults, 16 inlet panels": ("fluid.inlet_panels=16",),
    "defaults, 32 inlet panels": ("fluid.inlet_panels=32", "fluid.inlet_grading=1.25"),
    "defaults, interface_points 2": ("structure.interface_points=2",),
    "defaults, 80 elements": ("geometry.elements=80",),
    "defaults, 96 elements": ("geometry.elements=96",),
}
SPACE = {f"{n} elements": (f"geometry.elements={n}", f"fluid.inlet_panels={24 * n // 64}")
         for n in (64, 128, 256)}
TIME = {f"dt = {dt:g}": (f"run.dt={dt}",) for dt in (0.44, 0.22, 0.11)}


def run(overrides: tuple[str, ...], t_end: float = T_END) -> tuple[Trajectory, float, dict]:
    """One in-process run of the pancake scene with ``overrides``; its trajectory, wall
    time (the time loop's) and summary."""
    scene = load_scene(None, [*overrides, f"run.t_end={t_end}", "output.checkpoint_every=0"])
    recorder = MemoryRecorder()
    started = time.perf_counter()
    with threadpool_limits(1):
        summary = run_coupled(scene, StructureComponent(), FluidComponent(), recorder)
    seconds = time.perf_counter() - started
    if summary.status != "ok":
        raise RuntimeError(f"run {overrides} failed: {summary.message}")
    curve = reference_curve(scene["geometry"])
    steps = recorder.steps
    trajectory = Trajectory(
        curve.node_parameters,
        np.array([0.0] + [step["time"] for step in steps]),
        np.array([recorder.init["dofs"]] + [step["dofs"] for step in steps]),
        np.array([math.nan] + [step["pressure"] for step in steps]),
    )
    return trajectory, seconds, {"coupling": summary.mean_coupling_iterations,
                                 "steps": summary.steps}


def make_reference(results_file: str | None = None) -> None:
    """Run the reference (or read it from a results file of a run with the reference
    settings) and store its membranes and pressures at SAMPLE_TIMES."""
    if results_file is None:
        trajectory, seconds, summary = run(REFERENCE_SETTINGS)
    else:
        results = read_results(results_file)
        wanted = load_scene(None, [*REFERENCE_SETTINGS, f"run.t_end={T_END}"]).sections
        for section in ("geometry", "structure", "fluid", "inflow", "coupling"):
            if results.scene[section] != wanted[section]:
                raise SystemExit(f"{results_file}: [{section}] is not the reference's "
                                 f"({results.scene[section]} != {wanted[section]})")
        if results.scene["run"]["dt"] != wanted["run"]["dt"] or results.status != "ok":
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


def load_reference() -> dict:
    if not REFERENCE.exists():
        raise SystemExit(f"{REFERENCE} is missing: python bench/convergence.py --make-reference")
    with np.load(REFERENCE) as data:
        return {key: data[key] for key in data.files}


def errors(trajectory: Trajectory, reference: dict, times=ERROR_TIMES) -> list[tuple]:
    """(shape, L2, pressure) at each of ``times`` against the reference."""
    out = []
    for t in times:
        k = int(np.flatnonzero(reference["times"] == t)[0])
        dofs, pressure = trajectory.at(t)
        ref_nodes, ref_dofs = reference["node_parameters"], reference["dofs"][k]
        out.append((curve_distance(trajectory.node_parameters, dofs, ref_nodes, ref_dofs),
                    l2_difference(trajectory.node_parameters, dofs, ref_nodes, ref_dofs),
                    abs(pressure - reference["pressure"][k]) / abs(reference["pressure"][k])))
    return out


def _timed(overrides, repeats):
    runs = [run(overrides) for _ in range(repeats)]
    return runs[-1][0], statistics.median(seconds for _, seconds, _ in runs), runs[-1][2]


HEADER = (f"{'run':<38} {'wall s':>7} {'/ first':>7} {'coupl':>5}"
          + "".join(f" | {'shape':>8} {'L2':>8} {'press.':>7} (t={t:g})" for t in ERROR_TIMES))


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


def time_table(repeats):
    """Differences between successive step sizes (the reference is at dt = 0.44)."""
    print(f"{'run':<38} {'wall s':>7}"
          + "".join(f" | {'shape':>8} {'L2':>8} {'press.':>7} (t={t:g})" for t in ERROR_TIMES))
    results = [(name, *_timed(overrides, repeats)) for name, overrides in TIME.items()]
    previous = None
    for name, trajectory, seconds, _ in results:
        samples = {t: trajectory.at(t) for t in ERROR_TIMES}
        line = f"{name:<38} {seconds:7.1f}"
        if previous is not None:
            differences = []
            for t in ERROR_TIMES:
                (a, pa), (b, pb) = previous[1][t], samples[t]
                nodes = trajectory.node_parameters
                differences.append((curve_distance(nodes, a, nodes, b),
                                    l2_difference(nodes, a, nodes, b), abs(pa - pb) / abs(pb)))
            line += "".join(f" | {d:8.1e} {l2:8.1e} {100 * p:6.2f}%        "
                            for d, l2, p in differences)
            if previous[2] is not None:
                rates = [math.log2(x / y) for old, new in zip(previous[2], differences,
                                                               strict=True)
                         for x, y in zip(old, new, strict=True)]
                line += "   order " + " ".join(f"{r:.2f}" for r in rates)
            previous = (name, samples, differences)
        else:
            previous = (name, samples, None)
        print(line + ("   (difference to the previous dt)" if previous[2] is not None
                      and name == results[1][0] else ""))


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
    print(f"reference: {', '.join(map(str, reference['settings']))} "
          f"({float(reference['wall_time']):.0f} s, commit {reference['commit']})")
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
        print("3. time: backward Euler, 64 elements, differences between successive dt")
        time_table(args.repeats)


if __name__ == "__main__":
    main()

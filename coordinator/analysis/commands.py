"""The bodies of the commands that read results files: ``info``, ``compare``, ``plot``,
``export``.

Each takes the parsed options of its command (``coordinator.cli``), prints what it found
and returns the exit code, or raises ``CommandError`` with a one-line message.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from coordinator.exits import EXIT_BAD_INPUT, EXIT_OK, CommandError
from coordinator.run.results import read_results

from .error_estimate import estimate_from, resolved
from .flow import FlowRun
from .report import describe

__all__ = ["MESH_KEYS", "compare_command", "export_command", "info_command", "plot_command"]


def info_command(args: Any) -> int:
    """``inflatables info FILE``: a few lines summarising a results file."""
    try:
        results = read_results(args.file)
    except ValueError as error:
        raise CommandError(str(error), EXIT_BAD_INPUT) from error
    print(describe(results))
    return EXIT_OK


MESH_KEYS = ("elements", "grading", "hinge_refinement", "nodes_at_joins")
"""Geometry keys that change the mesh, not the shape: runs differing only in them compare."""


def compare_command(args: Any) -> int:
    """``inflatables compare A.h5 B.h5 [--plot FILE.png]``: the difference of two runs'
    membranes over time."""
    from . import plots
    from .compare import compare_runs, trajectory

    runs = []
    for path in (args.first, args.second):
        try:
            results = read_results(path)
            runs.append((results, trajectory(results)))
        except ValueError as error:
            raise CommandError(str(error), EXIT_BAD_INPUT) from error
    shapes = [{key: value for key, value in results.scene.get("geometry", {}).items()
               if key not in MESH_KEYS} for results, _ in runs]
    if shapes[0] != shapes[1]:
        raise CommandError(f"{args.first} and {args.second} are not the same geometry "
                           f"({shapes[0]} and {shapes[1]})", EXIT_BAD_INPUT)
    try:
        comparison = compare_runs(runs[0][1], runs[1][1])
    except ValueError as error:
        raise CommandError(str(error), EXIT_BAD_INPUT) from error
    print(f"compare {args.first} (A) with {args.second} (B): {comparison.mapping}")
    print(f"times: {len(comparison.times)} of A's steps, t = {comparison.times[0]:.6g} .. "
          f"{comparison.times[-1]:.6g}")
    for name, times, values in (
        ("L2(S)/m(S)", comparison.times, comparison.l2),
        ("distance", comparison.distance_times, comparison.distance),
    ):
        k = int(np.argmax(values))
        print(f"{name + ':':<12}max {values[k]:.3e} at t = {times[k]:.6g}, "
              f"final {values[-1]:.3e}")
    pressure = comparison.pressure[np.isfinite(comparison.pressure)]
    if len(pressure):
        print(f"{'pressure:':<12}max |lambda_A - lambda_B| {pressure.max():.3e}, "
              f"final {pressure[-1]:.3e}")
    estimates = [results.error_estimate for results, _ in runs]
    if all(estimates):
        first, second = (estimate_from(found) for found in estimates)
        for measure, times, values in (("shape", comparison.distance_times,
                                        comparison.distance),
                                       ("pressure", comparison.times, comparison.pressure)):
            print(resolved(times, values, first, second, measure).line(measure))
    elif any(estimates):
        print("numerical error: only one of the runs has an error estimate "
              "(run.error_estimate)")
    if args.plot:
        try:
            plots.comparison_figure(comparison, Path(args.plot),
                                    plots.run_labels([args.first, args.second]))
        except OSError as error:
            raise CommandError(f"cannot write the plot {args.plot!r}: {error}",
                               EXIT_BAD_INPUT) from error
        print(f"plot: {args.plot}")
    return EXIT_OK


def plot_command(args: Any) -> int:
    """``inflatables plot FILE.h5 [MORE.h5 ...]``: snapshots, histories, an animation and
    the flow inside the enclosure (``--flow``) of one or more runs."""
    from . import plots

    try:
        runs = [read_results(path) for path in args.files]
    except ValueError as error:
        raise CommandError(str(error), EXIT_BAD_INPUT) from error
    empty = [path for path, run in zip(args.files, runs, strict=True) if not run.n_steps]
    if empty:
        raise CommandError(f"{empty[0]} has no committed step to plot", EXIT_BAD_INPUT)
    if args.frames < 2:
        raise CommandError(f"--frames {args.frames}: expected at least 2", EXIT_BAD_INPUT)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CommandError(f"--out {args.out!r} exists and is not a directory", EXIT_BAD_INPUT)
    try:
        out.mkdir(parents=True, exist_ok=True)  # as `study --out`
    except OSError as error:
        raise CommandError(f"--out {args.out!r}: cannot make the directory ({error.strerror})",
                           EXIT_BAD_INPUT) from error
    labels = plots.run_labels(args.files)
    times = args.times or plots.default_times(runs)
    stem = out / Path(args.files[0]).stem
    if args.flow:
        _check_flow(args, runs, times)
    try:
        if args.flow:
            rows = plots.flow(runs[0], times, Path(f"{stem}_flow.png"))
        plots.snapshots(runs, labels, times, Path(f"{stem}_snapshots.png"))
        plots.histories(runs, labels, Path(f"{stem}_history.png"))
        if args.animate:
            plots.animation(runs, labels, Path(f"{stem}_membrane.gif"), frames=args.frames)
    except ValueError as error:  # a time outside a run, a run without dofs
        raise CommandError(str(error), EXIT_BAD_INPUT) from error
    except OSError as error:
        raise CommandError(f"cannot write the figures in {str(out)!r}: {error}",
                           EXIT_BAD_INPUT) from error
    print(f"snapshots: {stem}_snapshots.png (t = {', '.join(f'{t:.4g}' for t in times)})")
    print(f"history:   {stem}_history.png")
    if args.animate:
        print(f"animation: {stem}_membrane.gif")
    if args.flow:
        seconds = sum(row["seconds"] for row in rows)
        steps = ", ".join(f"{row['step']} (t = {row['time']:.5g})" for row in rows)
        print(f"flow:      {stem}_flow.png (steps {steps}; evaluated in {seconds:.1f} s)")
    return EXIT_OK


def export_command(args: Any) -> int:
    """``inflatables export FILE.h5 --format vtk|csv [--out DIR] [--overwrite]``: the
    run's steps as a ParaView time series or as a CSV table (``coordinator.analysis.export``)."""
    from .export import export_results

    try:
        results = read_results(args.file)
    except ValueError as error:
        raise CommandError(str(error), EXIT_BAD_INPUT) from error
    out = Path(args.out if args.out else f"{Path(args.file).stem}-{args.format}")
    try:
        files = export_results(results, args.format, out, args.overwrite)
    except ValueError as error:
        raise CommandError(str(error), EXIT_BAD_INPUT) from error
    except OSError as error:
        raise CommandError(f"cannot write the export into {str(out)!r}: "
                           f"{error.strerror or error}", EXIT_BAD_INPUT) from error
    more = f" and {len(files) - 1} step files" if len(files) > 1 else ""
    print(f"export: {files[0]}{more} ({results.n_steps} steps)")
    return EXIT_OK


def _check_flow(args: Any, runs: list, times: Sequence[float]) -> None:
    """One-line errors for --flow before any figure is written: one file only, a fluid
    with a flow field, the fields it needs, times inside the run."""
    if len(runs) != 1:
        raise CommandError(f"--flow draws one run: got {len(runs)} results files "
                           f"({', '.join(args.files)})", EXIT_BAD_INPUT)
    try:
        source = FlowRun(runs[0])
        for t in times:
            source.nearest_step(t)
    except ValueError as error:
        raise CommandError(f"--flow: {error}", EXIT_BAD_INPUT) from error

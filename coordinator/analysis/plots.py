"""Figures of results files: membrane snapshots, the run's histories, two runs compared.

``snapshots`` draws the membranes of one or more runs at chosen times, one panel per time
with equal axis scaling (the inlet chord closing each curve), the runs overlaid in every
panel as in the paper's right-hand figures; ``animation`` writes them as a GIF (Pillow,
matplotlib's own dependency). ``histories`` draws enclosed volume and
pressure level against time, and the coupling iterations and the step size per step.
Both read what ``coordinator.run.results.read_results`` returns; the membrane is the Hermite
curve of the recorded dofs (``coordinator.analysis.compare.hermite_curve``), interpolated
linearly in time between steps (``Trajectory.at``). ``flow`` draws the velocity
(streamlines) and the pressure (colour) inside the enclosure at recorded steps, from the
fluid's representation formula on the run's own boundary data (``coordinator.analysis.flow``).
``comparison_figure`` draws the differences of two runs over time
(``coordinator.analysis.compare.compare_runs``).
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from coordinator.analysis.compare import hermite_curve, trajectory
from coordinator.analysis.error_estimate import estimate_from

__all__ = ["animation", "comparison_figure", "default_times", "flow", "histories", "pyplot",
           "run_labels", "save", "snapshots"]

SAMPLES_PER_ELEMENT = 12
"""Points per element where a membrane is drawn (a cubic looks smooth with 12)."""


def pyplot():
    """matplotlib.pyplot on the file-only Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def run_labels(paths: Sequence[str | Path]) -> list[str]:
    """Legend labels of results files: each file's stem, and where two stems are the same
    (``A/pancake.h5``, ``B/pancake.h5``) as many of the parent directories as tell them
    apart (``A/pancake``, ``B/pancake``); the same file twice keeps the same label."""
    resolved = [Path(path).resolve() for path in paths]
    parts = [path.with_suffix("").parts for path in resolved]
    labels = []
    for index, own in enumerate(parts):
        depth = 1
        while depth < len(own) and any(
                other[-depth:] == own[-depth:] and resolved[j] != resolved[index]
                for j, other in enumerate(parts)):
            depth += 1
        labels.append("/".join(own[-depth:]))
    return labels


def default_times(runs: Sequence, count: int = 6) -> list[float]:
    """``count`` times evenly spread from t = 0 to the last time all runs reached."""
    end = min(float(r.steps["time"][-1]) if r.n_steps else 0.0 for r in runs)
    return [float(t) for t in np.linspace(0.0, end, count)]


def snapshots(runs: Sequence, labels: Sequence[str], times: Sequence[float],
              path: Path) -> None:
    """Membranes of every run at each of ``times`` (one panel per time), saved to ``path``.

    Raises ValueError naming a time outside a run's span.
    """
    plt = pyplot()
    trajectories = [trajectory(r) for r in runs]
    columns = 2 if len(times) in (2, 4) else min(3, len(times))  # no empty panel for 4
    rows = math.ceil(len(times) / columns)
    figure, axes = plt.subplots(rows, columns, figsize=(4.6 * columns, 3.4 * rows),
                                squeeze=False)
    styles = ("-", "--", ":", "-.")
    for index, t in enumerate(times):
        axis = axes.flat[index]
        for k, (membrane, label) in enumerate(zip(trajectories, labels, strict=True)):
            closed = _curve(membrane, t)
            axis.plot(closed[:, 0], closed[:, 1], styles[k % len(styles)],
                      color=f"C{k}", lw=1.3, label=label)
        axis.set_aspect("equal", adjustable="datalim")
        axis.set_title(f"t = {t:.4g}", fontsize=10)
        axis.set_xlabel("x [L]", fontsize=8)
        axis.set_ylabel("y [L]", fontsize=8)
        axis.grid(True, alpha=0.3)
    for axis in list(axes.flat)[len(times):]:
        axis.set_visible(False)
    axes.flat[0].legend(fontsize=8, loc="best")
    figure.tight_layout()
    save(figure, path)


def _curve(membrane, t: float) -> np.ndarray:
    """The membrane of a trajectory at time t, closed by the inlet chord, (M, 2)."""
    dofs, _ = membrane.at(t)
    nodes = membrane.node_parameters
    s = np.linspace(nodes[0], nodes[-1], SAMPLES_PER_ELEMENT * (len(nodes) - 1) + 1)
    curve = hermite_curve(nodes, dofs, s)
    return np.vstack((curve, curve[:1]))


def animation(runs: Sequence, labels: Sequence[str], path: Path, frames: int = 100,
              fps: int = 12) -> None:
    """A GIF of the membranes of every run from t = 0 to the last time all reached
    (``frames`` frames, fixed axes around everything the runs cover), with Pillow."""
    plt = pyplot()
    from matplotlib.animation import FuncAnimation, PillowWriter

    trajectories = [trajectory(r) for r in runs]
    times = np.linspace(0.0, default_times(runs, 2)[-1], frames)
    curves = [[_curve(membrane, t) for t in times] for membrane in trajectories]
    everything = np.concatenate([c for run in curves for c in run])
    low, high = everything.min(axis=0), everything.max(axis=0)
    margin = 0.05 * float((high - low).max())
    figure, axis = plt.subplots(figsize=(7, 5))
    axis.set_xlim(low[0] - margin, high[0] + margin)
    axis.set_ylim(low[1] - margin, high[1] + margin)
    axis.set_aspect("equal")
    axis.grid(True, alpha=0.3)
    lines = [axis.plot([], [], color=f"C{k}", lw=1.4, label=label)[0]
             for k, label in enumerate(labels)]
    axis.legend(fontsize=8, loc="upper right")
    title = axis.set_title("")

    def draw(frame: int):
        for line, run in zip(lines, curves, strict=True):
            line.set_data(run[frame][:, 0], run[frame][:, 1])
        title.set_text(f"t = {times[frame]:.4g}")
        return [*lines, title]

    movie = FuncAnimation(figure, draw, frames=frames, blit=False)
    try:
        movie.save(path, writer=PillowWriter(fps=fps))
    finally:
        plt.close(figure)


def histories(runs: Sequence, labels: Sequence[str], path: Path) -> None:
    """Volume and target volume, pressure lambda, coupling iterations and dt against time
    for every run (fields a run did not record are left out), saved to ``path``."""
    plt = pyplot()
    figure, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True)
    panels = (
        (axes[0, 0], "volume", "enclosed volume [L^2]"),
        (axes[0, 1], "pressure", "pressure level lambda [F/L]"),
        (axes[1, 0], "coupling_iterations", "coupling iterations per step"),
        (axes[1, 1], "dt", "step size dt [T]"),
    )
    for k, (run, label) in enumerate(zip(runs, labels, strict=True)):
        steps = run.steps
        for axis, field, _ in panels:
            if field in steps:
                style = "-" if field != "coupling_iterations" else "."
                axis.plot(steps["time"], steps[field], style, color=f"C{k}", ms=2, lw=1.2,
                          label=label)
        if "target_volume" in steps:
            axes[0, 0].plot(steps["time"], steps["target_volume"], ":", color=f"C{k}", lw=1,
                            label=f"{label}: target")
        if run.error_estimate and "pressure" in steps:
            # the estimated error of the run (run.error_estimate) as a band about lambda
            found = estimate_from(run.error_estimate)
            level = np.interp(found.pressure_times, steps["time"], steps["pressure"])
            axes[0, 1].fill_between(found.pressure_times, level - found.pressure,
                                    level + found.pressure, color=f"C{k}", alpha=0.25,
                                    lw=0, label=f"{label}: estimated error")
            axes[0, 1].legend(fontsize=8)
    for axis, _, title in panels:
        axis.set_title(title, fontsize=10)
        axis.set_ylabel(title.split(" per step")[0].replace("pressure level ", ""),
                        fontsize=9)
        axis.grid(True, alpha=0.3)
    for axis in axes[1]:
        axis.set_xlabel("t [T]")
    axes[1, 1].set_yscale("log")
    axes[0, 0].legend(fontsize=8)
    figure.tight_layout()
    save(figure, path)


def comparison_figure(comparison, path: Path, labels: Sequence[str]) -> None:
    """The differences of two runs A and B over time (a
    :class:`coordinator.analysis.compare.Comparison`), saved to ``path``.

    Two panels on log scales, each with its y range from its positive values: the
    membranes' ||x_A - x_B||_{L2(S)} / m(S) at the comparison's times with the largest
    distance between the curves at its distance times, and the pressure difference
    |lambda_A - lambda_B|. Zero differences cannot be drawn on a log scale: they are left
    out and counted in the panel; a panel whose differences are all zero says that the
    runs are identical there. ``labels`` names A and B in the title, with how the runs were
    put on common times and parameters (``comparison.mapping``). Raises OSError when
    ``path`` cannot be written.
    """
    plt = pyplot()
    figure, (shape, pressure) = plt.subplots(2, 1, figsize=(8, 6.4), sharex=True)
    _difference_panel(shape, [
        (comparison.times, comparison.l2, "L2(S) / m(S)  [L^1/2]"),
        (comparison.distance_times, comparison.distance,
         "largest distance between the curves  [L]")], "membrane difference")
    _difference_panel(pressure, [(comparison.times, comparison.pressure,
                                  "|lambda_A - lambda_B|  [F/L]")], "pressure difference [F/L]")
    pressure.set_xlabel("t [T]")
    first, second = labels
    shape.set_title(f"{first} (A) vs {second} (B)\n"
                    + "\n".join(textwrap.wrap(comparison.mapping, 90)), fontsize=9)
    figure.tight_layout()
    save(figure, path)


def _difference_panel(axis, curves: Sequence[tuple[np.ndarray, np.ndarray, str]],
                      ylabel: str) -> None:
    """Differences (times, values, label) on a log scale over their positive values; the
    zeros (and NaN: not recorded) left out and said."""
    positive = np.concatenate([values[np.isfinite(values) & (values > 0)]
                               for _, values, _ in curves])
    axis.set_ylabel(ylabel)
    axis.grid(True, which="both", alpha=0.3)
    if not len(positive):
        recorded = any(np.isfinite(values).any() for _, values, _ in curves)
        times = np.concatenate([times for times, _, _ in curves])
        span = f" over t = {times.min():.4g} .. {times.max():.4g}"
        axis.text(0.5, 0.5, f"identical: every difference is 0{span}" if recorded
                  else "not recorded in both runs", transform=axis.transAxes,
                  ha="center", va="center", fontsize=11)
        if times.max() > times.min():
            axis.set_xlim(times.min(), times.max())
        axis.set_yticks([])
        return
    zeros = []
    for times, values, label in curves:
        shown = np.isfinite(values) & (values > 0)
        axis.semilogy(times[shown], values[shown], ".-" if shown.sum() < 30 else "-", ms=3,
                      label=label)
        zero = int(np.sum(values == 0))
        if zero:
            zeros.append(f"{label.split('  [')[0]}: 0 at {zero} of {len(values)} times")
    low, high = float(positive.min()), float(positive.max())
    axis.set_ylim(low / 2.0, high * 2.0)
    if zeros:
        axis.text(0.01, 0.02, "not drawn (0 on a log scale): " + "; ".join(zeros),
                  transform=axis.transAxes, fontsize=7, color="0.35", va="bottom")
    axis.legend(fontsize=8, loc="best")


FLOW_POINTS = 40000
"""Grid points per flow panel (about 60 x 650 on the flat pancake, 200 x 200 when round)."""

FLOW_ACROSS = 60
"""Least grid points across the enclosure's short side (the thin layers must show)."""

FLOW_WIDTH = 13.0
"""Width of the flow figure in inches (full width: the pancake is a flat strip)."""


def flow(run, times: Sequence[float], path: Path, points: int | None = None) -> list[dict]:
    """Velocity (streamlines) and pressure (colour) inside the enclosure at the recorded
    steps nearest to ``times``, one row per time, equal axis scaling, saved to ``path``.

    The fluid's inputs of each step are rebuilt from the results file and the flow is
    the fluid component's ``flow_field`` (``coordinator.analysis.flow``) on a uniform grid over
    the enclosure (``points`` grid points, default ``FLOW_POINTS``, at least
    ``FLOW_ACROSS`` across), NaN (blank)
    outside. Each row's colour scale is the 1-99 % range of its pressure on the grid (the
    Stokes pressure is singular at the hinges, and the level grows with the inflation).

    Returns one dict per row: step, time, the re-solved coupling residual
    (``residual``) against the recorded one (``recorded_residual``), the largest
    relative difference of the re-solved and the recorded traction, and the seconds the
    evaluation took.

    Raises ValueError for a time outside the run, a run that lacks a needed field, or a
    fluid model without a flow field.
    """
    import time as clock

    from coordinator.analysis.flow import FlowRun

    plt = pyplot()
    source = FlowRun(run)
    nodes = trajectory(run).node_parameters
    rows = []
    for t in times:
        data = source.step(source.nearest_step(t))
        curve = _closed_curve(nodes, run.steps["dofs"][data.index])
        grid = _grid(curve, points or FLOW_POINTS)
        started = clock.perf_counter()
        field = source.field(data, np.column_stack((grid[0].ravel(), grid[1].ravel())))
        elapsed = clock.perf_counter() - started
        traction = field["traction"]
        rows.append({
            "step": data.step, "time": data.time, "requested": float(t),
            "residual": source.residual(data, traction),
            "recorded_residual": data.residual,
            "traction_difference": float(np.abs(traction - data.traction).max()
                                         / np.abs(traction).max()),
            "seconds": elapsed, "curve": curve, "grid": grid, "field": field,
        })
    spans = [np.ptp(row["curve"], axis=0) for row in rows]
    heights = [max(1.2, 0.8 * FLOW_WIDTH * span[1] / span[0]) for span in spans]
    figure, axes = plt.subplots(len(rows), 1, figsize=(FLOW_WIDTH, sum(heights) + 0.7 * len(rows)),
                                squeeze=False, gridspec_kw={"height_ratios": heights},
                                layout="constrained")
    for axis, row in zip(axes[:, 0], rows, strict=True):
        x, y = row["grid"]
        shape = x.shape
        pressure = row["field"]["pressure"].reshape(shape)
        velocity = row["field"]["velocity"]
        u, v = velocity[:, 0].reshape(shape), velocity[:, 1].reshape(shape)
        low, high = np.nanpercentile(pressure, [1.0, 99.0])
        mesh = axis.pcolormesh(x, y, np.ma.masked_invalid(pressure), cmap="coolwarm",
                               vmin=low, vmax=high, shading="auto", rasterized=True)
        # zero outside: the streamlines stop at the wall (masked arrays are 10x slower)
        axis.streamplot(x[0], y[:, 0], np.nan_to_num(u), np.nan_to_num(v),
                        density=_stream_density(x, y), color="k", linewidth=0.5,
                        arrowsize=0.6)
        curve = row["curve"]
        axis.plot(curve[:-1, 0], curve[:-1, 1], color="C0", lw=1.2)
        axis.plot(curve[[-2, -1], 0], curve[[-2, -1], 1], color="C2", lw=1.2)  # inlet chord
        axis.set_aspect("equal")
        axis.set_xlim(x.min(), x.max())
        axis.set_ylim(y.min(), y.max())
        nearest = "" if row["time"] == row["requested"] else f", nearest to {row['requested']:g}"
        axis.set_title(f"t = {row['time']:.5g} (step {row['step']}{nearest})", fontsize=10)
        figure.colorbar(mesh, ax=axis, fraction=0.03, pad=0.01, extend="both",
                        label="pressure")
    figure.suptitle(f"{Path(run.path).stem}: flow inside the enclosure (fluid "
                    f"{run.scene['fluid']['model']}); streamlines of u, colour: pressure "
                    "(gauge: zero mean normal wall traction)", fontsize=10)
    save(figure, path)
    for row in rows:
        for key in ("curve", "grid", "field"):
            del row[key]
    return rows


def _closed_curve(nodes: np.ndarray, dofs: np.ndarray) -> np.ndarray:
    """The Hermite membrane of ``dofs``, then its first point again (the inlet chord)."""
    s = np.linspace(nodes[0], nodes[-1], SAMPLES_PER_ELEMENT * (len(nodes) - 1) + 1)
    curve = hermite_curve(nodes, dofs, s)
    return np.vstack((curve, curve[:1]))


def _grid(curve: np.ndarray, points: int) -> tuple[np.ndarray, np.ndarray]:
    """A uniform grid (about ``points`` points, square cells, at least FLOW_ACROSS across
    the short side) over the bounding box of the closed curve."""
    low, high = curve.min(axis=0), curve.max(axis=0)
    margin = 0.01 * float((high - low).min())
    low, high = low - margin, high + margin
    span = high - low
    spacing = min(np.sqrt(span[0] * span[1] / points), float(span.min()) / FLOW_ACROSS)
    counts = np.maximum(np.ceil(span / spacing).astype(int) + 1, 2)
    return np.meshgrid(np.linspace(low[0], high[0], counts[0]),
                       np.linspace(low[1], high[1], counts[1]))


def _stream_density(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Streamline density (along x, along y) for matplotlib's 30 x 30 base: about one
    streamline per 3 % of the short side, the same spacing along the long side."""
    span_x, span_y = np.ptp(x), np.ptp(y)
    short = min(span_x, span_y)
    return (span_x / short, span_y / short)


def save(figure, path: Path) -> None:
    """Write ``figure`` to ``path`` (110 dpi) and close it, also when writing fails."""
    plt = pyplot()
    try:
        figure.savefig(path, dpi=110)
    finally:
        plt.close(figure)

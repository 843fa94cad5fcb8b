"""Figures of results files: membrane snapshots and the run's histories.

``snapshots`` draws the membranes of one or more runs at chosen times, one panel per time
with equal axis scaling (the inlet chord closing each curve), the runs overlaid in every
panel as in the paper's right-hand figures; ``animation`` writes them as a GIF (Pillow,
matplotlib's own dependency). ``histories`` draws enclosed volume and
pressure level against time, and the coupling iterations and the step size per step.
Both read what ``coordinator.results.read_results`` returns; the membrane is the Hermite
curve of the recorded dofs (``coordinator.compare.hermite_curve``), interpolated
linearly in time between steps (``Trajectory.at``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from coordinator.compare import hermite_curve, trajectory

__all__ = ["animation", "default_times", "histories", "snapshots"]

SAMPLES_PER_ELEMENT = 12
"""Points per element where a membrane is drawn (a cubic looks smooth with 12)."""


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def default_times(runs: Sequence, count: int = 6) -> list[float]:
    """``count`` times evenly spread from t = 0 to the last time all runs reached."""
    end = min(float(r.steps["time"][-1]) if r.n_steps else 0.0 for r in runs)
    return [float(t) for t in np.linspace(0.0, end, count)]


def snapshots(runs: Sequence, labels: Sequence[str], times: Sequence[float],
              path: Path) -> None:
    """Membranes of every run at each of ``times`` (one panel per time), saved to ``path``.

    Raises ValueError naming a time outside a run's span.
    """
    plt = _pyplot()
    trajectories = [trajectory(r) for r in runs]
    columns = min(3, len(times))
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
        axis.grid(True, alpha=0.3)
    for axis in list(axes.flat)[len(times):]:
        axis.set_visible(False)
    axes.flat[0].legend(fontsize=8, loc="best")
    figure.tight_layout()
    _save(figure, path)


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
    plt = _pyplot()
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
    plt = _pyplot()
    figure, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex=True)
    panels = (
        (axes[0, 0], "volume", "enclosed volume"),
        (axes[0, 1], "pressure", "pressure level lambda"),
        (axes[1, 0], "coupling_iterations", "coupling iterations per step"),
        (axes[1, 1], "dt", "step size dt"),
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
    for axis, _, title in panels:
        axis.set_title(title, fontsize=10)
        axis.grid(True, alpha=0.3)
    for axis in axes[1]:
        axis.set_xlabel("t")
    axes[1, 1].set_yscale("log")
    axes[0, 0].legend(fontsize=8)
    figure.tight_layout()
    _save(figure, path)


def _save(figure, path: Path) -> None:
    plt = _pyplot()
    try:
        figure.savefig(path, dpi=110)
    finally:
        plt.close(figure)

"""The figures of the paper's report (``coordinator.studies.paper``), drawn with
``coordinator.analysis.plots``: differences of membranes over time, the Bernoulli suction
against the membrane pressure, the steady states."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from coordinator.analysis import plots
from coordinator.analysis.compare import hermite_curve
from coordinator.run.results import Results
from coordinator.studies.paper_measures import suction

__all__ = ["difference_figure", "steady_figure", "suction_figure"]


def difference_figure(curves: Sequence[tuple[str, dict]], path: Path, title: str,
                      marks: Sequence[tuple[float, str]] = ()) -> None:
    """L2(S)/m(S) differences against time, log scale, one curve per (label,
    ``paper_measures.membrane_difference``), with vertical ``marks`` (time, text)."""
    plt = plots.pyplot()
    figure, axis = plt.subplots(figsize=(8, 4.2))
    for label, difference in curves:
        positive = difference["l2"] > 0
        axis.semilogy(difference["times"][positive], difference["l2"][positive], lw=1.3,
                      label=label)
    for t, text in marks:  # the note inside the axes, just below its top, whatever the range
        axis.axvline(t, color="0.6", lw=0.8, ls=":")
        axis.text(t, 0.97, f" {text}", transform=axis.get_xaxis_transform(), fontsize=8,
                  va="top", color="0.4")
    axis.set_xlabel("t [T]")
    axis.set_ylabel(r"$\|x_a - x_b\|_{L^2(S)}\,/\,m(S)$  [$L^{1/2}$]")
    axis.set_title(title, fontsize=10)
    axis.grid(True, which="both", alpha=0.3)
    axis.legend(fontsize=8)
    figure.tight_layout()
    plots.save(figure, path)


def suction_figure(panels: Sequence[tuple[str, str, Sequence[tuple[str, float, Results]]]],
                   path: Path) -> None:
    """Suction / membrane pressure against time, one panel per series of potential-flow
    runs (title, time axis label, [(label, time scale, run)])."""
    plt = plots.pyplot()
    figure, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4.2),
                                squeeze=False)
    for axis, (title, time_label, series) in zip(axes[0], panels, strict=True):
        for index, (label, scale, run) in enumerate(series):
            pull, pressure = suction(run)
            axis.semilogy(run.steps["time"] / scale, pull / np.max(np.abs(pressure)), lw=1.2,
                          color=f"C{index}", label=label)
        axis.axhline(1.0, color="0.5", lw=0.8, ls=":")
        axis.set_title(f"suction / peak lambda: {title}", fontsize=9)
        axis.set_xlabel(f"{time_label} [T]")
        axis.set_ylabel("largest inward pull of the wall traction / peak |lambda|",
                        fontsize=8)
        axis.grid(True, which="both", alpha=0.3)
        axis.legend(fontsize=7)
    figure.tight_layout()
    plots.save(figure, path)


def steady_figure(steady: dict, path: Path) -> None:
    """The steady states {"string" | "kl": (node parameters, dofs, lambda)} of
    ``paper_measures.steady_state``, each closed by its inlet chord, equal axes."""
    plt = plots.pyplot()
    figure, axis = plt.subplots(figsize=(5.5, 5))
    for (name, (nodes, dofs, pressure)), style in zip(steady.items(), ("-", "--"), strict=True):
        curve = hermite_curve(nodes, dofs, np.linspace(nodes[0], nodes[-1], 40 * len(nodes)))
        curve = np.vstack((curve, curve[:1]))
        label = {"string": "string", "kl": "Kirchhoff-Love"}[name]
        axis.plot(curve[:, 0], curve[:, 1], style, lw=1.4, label=f"{label}, lambda = "
                  f"{pressure:.5f}")
    axis.set_aspect("equal")
    axis.set_xlabel("x [L]")
    axis.set_ylabel("y [L]")
    axis.grid(True, alpha=0.3)
    axis.legend(fontsize=8)
    axis.set_title("steady states at the final volume (lambda in F/L)", fontsize=10)
    figure.tight_layout()
    plots.save(figure, path)

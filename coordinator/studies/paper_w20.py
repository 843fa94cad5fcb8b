"""Part 3 of the paper's report: w = 20 (aspect ratio 30), Stokes against uniform pressure.

The difference of the membranes over time, the local bulging near the inlet (the
enclosure's thickness near the inlet and at the far end, ``NEAR``), and how the run went
with each of the three fluid models (``paper_measures.run_health``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from coordinator.analysis import plots
from coordinator.analysis.compare import trajectory
from coordinator.run.results import Results
from coordinator.studies.paper_figures import difference_figure
from coordinator.studies.paper_measures import (
    GAP_LAST,
    GAP_STEPS,
    membrane_difference,
    run_health,
    thickness,
)

__all__ = ["NEAR", "section"]

NEAR = 0.15
"""Part 3: the thickness is measured at this fraction of the current length from either
end (near the inlet, and at the far end)."""


def section(runs: dict[str, Results], facts: dict, out: Path) -> list[str]:
    """The report's lines of part 3; its numbers go into ``facts["w20"]``, its figures
    (difference, snapshots) into ``out``."""
    stokes, uniform = runs["w20-stokes"], runs["w20-uniform"]
    difference = membrane_difference(uniform, stokes)
    end = min(float(stokes.steps["time"][-1]), float(uniform.steps["time"][-1]))
    times = [float(t) for t in np.linspace(0.0, end, 6)]
    membranes = {"stokes": trajectory(stokes), "uniform": trajectory(uniform)}
    bulge = []
    for t in times[1:]:
        row = {"t": t}
        for name, membrane in membranes.items():
            row[f"{name}_inlet"] = thickness(membrane, t, NEAR)
            row[f"{name}_far"] = thickness(membrane, t, 1.0 - NEAR)
        bulge.append(row)
    facts["w20"] = {"max": difference["max"], "when": difference["when"],
                    "final": difference["final"], "final_time": difference["final_time"],
                    "thickness": bulge, "numerical": difference["numerical"]}
    difference_figure([("Stokes vs uniform (w = 20)", difference)], out / "w20_difference.png",
                      "w = 20: difference of the membranes over time")
    plots.snapshots([stokes, uniform], ["Stokes", "uniform"], times, out / "w20_snapshots.png")
    lines = ["## 3. w = 20 (aspect ratio 30): Stokes against uniform pressure", "",
             f"Largest difference {difference['max']:.3e} (t = {difference['when']:.4g}), "
             f"{difference['final']:.3e} at t = {difference['final_time']:.4g}; beside the runs' "
             f"numerical error: {difference['numerical']['line']}. Thickness of "
             f"the enclosure at {NEAR:.0%} and {1 - NEAR:.0%} of its current length from the "
             "inlet (the local bulging near the inlet: Stokes inflates the inlet end "
             "first):", "",
             "| t | Stokes, near the inlet | Stokes, far end | uniform, near the inlet | "
             "uniform, far end |", "|---|---|---|---|---|"]
    lines += [f"| {row['t']:.4g} | {row['stokes_inlet']:.4f} | {row['stokes_far']:.4f} | "
              f"{row['uniform_inlet']:.4f} | {row['uniform_far']:.4f} |" for row in bulge]
    health = {name: run_health(runs[f"w20-{name}"]) for name in ("stokes", "potential",
                                                                  "uniform")}
    facts["w20"]["health"] = health
    lines += ["", "How each fluid model's run went (the smallest gap between opposite walls "
              f"over {GAP_STEPS} steps spread over the run and its last {GAP_LAST}):", "",
              "| fluid | status | steps | rejected | smallest dt | coupling mean / max | "
              "wall s | smallest gap (t) | largest abs lambda |",
              "|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {name} | {h['status']} | {h['steps']} | {h['rejected_steps']} | "
              f"{h['smallest_dt']:.3g} | {h['mean_coupling']:.2f} / {h['max_coupling']} | "
              f"{h['wall_time']:.1f} | {h['smallest_gap']:.3g} ({h['gap_time']:.4g}) | "
              f"{h['largest_pressure']:.3g} |" for name, h in health.items()]
    lines += [""] + [f"- {name} stopped at t = {h['final_time']:.4g}: {h['message']}"
                     for name, h in health.items() if h["status"] != "ok"]
    return lines + ["", "![difference](w20_difference.png)", "",
                    "![snapshots](w20_snapshots.png)", ""]

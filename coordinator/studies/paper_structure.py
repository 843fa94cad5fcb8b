"""Part 1 of the paper's report: the string against Kirchhoff-Love under Stokes flow, w = 9.

The two runs go to ``LONG_TIME`` times the paper's end, so that the long-time behaviour
shows: the difference of the membranes over time, the breathing of each towards its own
steady state (one quasi-static step at the final volume from each run's last checkpoint,
``paper_measures.steady_state``), and the steady states' difference (the paper: below
1e-6).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from coordinator.analysis import plots
from coordinator.analysis.compare import l2_difference, trajectory
from coordinator.run.results import Results
from coordinator.studies.paper_cases import LONG_TIME
from coordinator.studies.paper_figures import difference_figure, steady_figure
from coordinator.studies.paper_measures import decay_time, membrane_difference, steady_state

__all__ = ["section"]


def section(runs: dict[str, Results], facts: dict, out: Path) -> list[str]:
    """The report's lines of part 1; its numbers go into ``facts["structure_models"]``,
    its figures (difference, snapshots, steady states) into ``out``."""
    string, kl = runs["string-stokes"], runs["kl-stokes"]
    difference = membrane_difference(string, kl)
    paper_end = float(string.scene["run"]["t_end"]) / LONG_TIME
    inflow_end = float(string.scene["inflow"]["t1"] + string.scene["inflow"]["t2"])
    part = {"max": difference["max"], "when": difference["when"],
            "at_paper_end": float(np.interp(paper_end, difference["times"], difference["l2"])),
            "final": difference["final"], "final_time": difference["final_time"],
            "mapping": difference["mapping"]}
    facts["structure_models"] = part
    difference_figure([("string vs Kirchhoff-Love (Stokes, w = 9)", difference)],
                      out / "structure_difference.png",
                      "structure models: difference of the membranes over time",
                      [(inflow_end, "inflow ends"), (paper_end, "paper's T")])
    times_shown = [t for t in (0.0, 50.0, 100.0, 200.0, 300.0, paper_end) if t <= paper_end]
    plots.snapshots([string, kl], ["string", "Kirchhoff-Love"],
                    [*times_shown, difference["final_time"]], out / "structure_snapshots.png")
    lines = ["## 1. String against Kirchhoff-Love (Stokes, w = 9)", "",
             f"The L2(S)/m(S) difference of the two membranes peaks at {part['max']:.3e} at "
             f"t = {part['when']:.4g}; it is {part['at_paper_end']:.3e} at the paper's "
             f"T = {paper_end:g} and {part['final']:.3e} at t = {part['final_time']:.4g} "
             f"({part['mapping']}).", "", f"Beside the runs' numerical error: "
             f"{difference['numerical']['line']}.", ""]
    part["numerical"] = difference["numerical"]
    try:
        lines += _steady_states(string, kl, difference, inflow_end, part, out)
    except RuntimeError as error:  # e.g. a run too short to be taut
        part["steady_error"] = str(error)
        lines += [f"The steady states could not be computed: {error}", ""]
    return lines + ["![difference](structure_difference.png)", "",
                    "![snapshots](structure_snapshots.png)", ""]


def _steady_states(string: Results, kl: Results, difference: dict, inflow_end: float,
                   part: dict, out: Path) -> list[str]:
    """Part 1's long-time lines: the breathing's decay towards each model's steady state
    and the steady states' difference (``steady_state``; RuntimeError if one fails)."""
    steady = {"string": steady_state(string), "kl": steady_state(kl)}
    steady_difference = l2_difference(*steady["string"][:2], *steady["kl"][:2])
    breathing = {}
    for name, run in (("string", string), ("kl", kl)):
        membrane = trajectory(run)
        nodes, dofs, _ = steady[name]
        after = membrane.times > inflow_end
        distance = np.array([l2_difference(membrane.node_parameters, state, nodes, dofs)
                             for state in membrane.dofs[after]])
        breathing[name] = {"final": float(distance[-1]) if len(distance) else math.nan,
                           "decay_time": decay_time(membrane.times[after], distance)}
    tau = max(b["decay_time"] for b in breathing.values())
    # the difference is the two breathings out of phase: it falls with their envelope
    reach = (difference["final_time"] + tau * math.log(difference["final"] / 1e-6)
             if math.isfinite(tau) and difference["final"] > 1e-6 else math.nan)
    part.update({"steady_difference": steady_difference,
                 "steady_pressure": {name: value[2] for name, value in steady.items()},
                 "breathing": breathing, "reaches_1e-6_at": reach})
    steady_figure(steady, out / "structure_steady.png")
    verdict = "below" if steady_difference < 1e-6 else "above"
    scheme = string.scene["structure"]["time_scheme"]
    return ["It is the breathing motion of the two models out of phase: the motion is "
            f"damped slowly (fluid viscosity and the {scheme} scheme's numerical damping), the "
            "distance of each run to its own steady state decays with an e-folding time of "
            f"{breathing['string']['decay_time']:.0f} (string) and "
            f"{breathing['kl']['decay_time']:.0f} (Kirchhoff-Love) and is "
            f"{breathing['string']['final']:.2e} / {breathing['kl']['final']:.2e} at "
            f"t = {part['final_time']:.4g}; at that rate the difference falls below 1e-6 "
            f"at about t = {reach:.3g}.", "",
            "The steady states themselves (one quasi-static step at the final volume from "
            "each run's last checkpoint) differ by "
            f"{steady_difference:.2e}, {verdict} the paper's 1e-6: the same circular arc "
            "through the hinges, carried by different tensions (lambda = "
            f"{steady['string'][2]:.5f} for the string, {steady['kl'][2]:.5f} for "
            "Kirchhoff-Love: the models differ at finite strain, not in the shape).", "",
            "![steady states](structure_steady.png)", ""]

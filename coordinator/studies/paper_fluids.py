"""Part 2 of the paper's report: the fluid models with the string, w = 9.

Stokes, potential flow and uniform pressure against each other; and the potential-flow
question: the Bernoulli suction against the membrane's pressure over time, (a) with the
inflow slowed down by factors k against uniform pressure slowed down alike, and (b) with
lighter fluids (the Bernoulli pressure is proportional to the density), to find where
potential flow and uniform pressure agree (``AGREEMENT``).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from coordinator.analysis import plots
from coordinator.run.results import Results
from coordinator.studies.paper_cases import FLUID_DENSITIES, INFLOW_SLOWDOWNS
from coordinator.studies.paper_figures import difference_figure, suction_figure
from coordinator.studies.paper_measures import membrane_difference, suction

__all__ = ["AGREEMENT", "PROBE_TIME", "section"]

PROBE_TIME = 20.0
"""Part 2: suction and lambda are also compared at this (paper's) time, in the slack phase
before the walls meet."""

AGREEMENT = 1e-3
"""Part 2: potential flow and uniform pressure 'agree' when the largest L2(S)/m(S)
difference of their membranes over the run stays below this: the size of the spatial
error at the paper's resolution (2e-4 to 9e-4 at t = 100-150 against the converged
reference, docs/design.md#accuracy)."""


def section(runs: dict[str, Results], facts: dict, out: Path) -> list[str]:
    """The report's lines of part 2; its numbers go into ``facts["fluid_models"]``, its
    figures (differences, snapshots, the suction) into ``out``."""
    stokes, potential, uniform = (runs[n] for n in ("string-stokes", "string-potential",
                                                    "string-uniform"))
    pairs = {"stokes_vs_potential": membrane_difference(potential, stokes),
             "potential_vs_uniform": membrane_difference(potential, uniform),
             "stokes_vs_uniform": membrane_difference(uniform, stokes)}
    part: dict[str, Any] = {name: {key: value for key, value in d.items()
                                   if key not in ("times", "l2")} for name, d in pairs.items()}
    difference_figure([("Stokes vs potential", pairs["stokes_vs_potential"]),
                       ("potential vs uniform", pairs["potential_vs_uniform"]),
                       ("Stokes vs uniform", pairs["stokes_vs_uniform"])],
                      out / "fluid_difference.png",
                      "fluid models (string, w = 9): difference of the membranes over time")
    potential_end = float(potential.steps["time"][-1])
    stokes_uniform = pairs["stokes_vs_uniform"]
    part["stokes_vs_uniform_early"] = float(np.interp(potential_end, stokes_uniform["times"],
                                                      stokes_uniform["l2"]))
    early = [float(t) for t in np.linspace(0.0, potential_end, 4)]
    plots.snapshots([stokes, potential, uniform], ["Stokes", "potential", "uniform"], early,
                    out / "fluid_snapshots.png")
    end = float(uniform.steps["time"][-1])
    plots.snapshots([stokes, uniform], ["Stokes", "uniform"],
                    [float(t) for t in np.linspace(0.0, end, 6)], out / "fluid_snapshots_late.png")
    slow = [(1.0, potential, uniform)] + [(float(k), runs[f"potential-slow{k}"],
                                             runs[f"uniform-slow{k}"]) for k in INFLOW_SLOWDOWNS]
    dense = [(1.0, potential)] + [(rho, runs[f"potential-density{rho:g}"])
                                  for rho in FLUID_DENSITIES]
    suction_figure([("inflow slowed down by k", "t / k",
                     [(f"k = {k:g}", k, run) for k, run, _ in slow]),
                    ("fluid density rho (inflow of the paper)", "t",
                     [(f"rho = {rho:g}", 1.0, run) for rho, run in dense])],
                   out / "potential_suction.png")
    scales = [{"slowdown": k, **_potential_row(run, partner, k)} for k, run, partner in slow]
    densities = [{"density": rho, **_potential_row(run, uniform, 1.0)} for rho, run in dense]
    part["inflow_scales"], part["densities"] = scales, densities
    agreeing = [d for d in densities if d["status"] == "ok"
                and d["max_l2_vs_uniform"] < AGREEMENT]
    part["agreement_density"] = agreeing[0]["density"] if agreeing else None
    facts["fluid_models"] = part
    sp, pu, su = (part[n] for n in ("stokes_vs_potential", "potential_vs_uniform",
                                    "stokes_vs_uniform"))
    first = scales[0]
    lines = ["## 2. Fluid models with the string (w = 9)", "",
             f"Over the span all three cover (potential flow reaches t = {potential_end:.4g}):",
             "",
             f"- Stokes vs potential: largest difference {sp['max']:.3e} (t = {sp['when']:.4g}),"
             f" {sp['final']:.3e} at t = {sp['final_time']:.4g};",
             f"- potential vs uniform: largest {pu['max']:.3e} (t = {pu['when']:.4g}), "
             f"{pu['final']:.3e} at t = {pu['final_time']:.4g};",
             f"- Stokes vs uniform (the whole run): largest {su['max']:.3e} "
             f"(t = {su['when']:.4g}), {su['final']:.3e} at t = {su['final_time']:.4g}.", "",
             "Beside the runs' numerical error:", "",
             *(f"- {name.replace('_', ' ')}: {part[name]['numerical']['line']};"
               for name in pairs), "",
             "![difference](fluid_difference.png)", "", "![snapshots](fluid_snapshots.png)", "",
             "![snapshots](fluid_snapshots_late.png)", "",
             "### The potential-flow question", "",
             f"At the paper's inflow rate the potential-flow run {_stopped(first)}. Its "
             "Bernoulli suction (the largest inward pull of the traction on the wall, "
             f"max(-T.n)) is {first['probe_suction']:.3g} at t = {PROBE_TIME:g}, against a "
             f"membrane pressure lambda of {first['probe_pressure']:.3g}, and peaks at "
             f"{first['peak_suction']:.3g} as the walls meet (t = {first['when']:.4g}; lambda "
             f"peaks at {first['peak_pressure']:.3g}); over the same span Stokes and "
             f"uniform pressure differ by {part['stokes_vs_uniform_early']:.3e}. Slowing the "
             "inflow down by k (all times and dt times k; t / k is the paper's time):", "",
             f"| k | status | reached t / k | suction at t / k = {PROBE_TIME:g} | lambda there "
             "| peak suction | peak lambda | max L2 vs uniform | final L2 vs uniform |",
             "|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {s['slowdown']:g} | {s['status']} | {s['reached']:.4g} | "
              f"{s['probe_suction']:.3g} | {s['probe_pressure']:.3g} | "
              f"{s['peak_suction']:.3g} | {s['peak_pressure']:.3g} "
              f"| {s['max_l2_vs_uniform']:.3e} | {s['final_l2_vs_uniform']:.3e} |"
              for s in scales]
    lines += ["", "With the paper's inflow and a lighter fluid (the Bernoulli pressure is "
              "proportional to rho; the membrane's is not):", "",
              f"| rho | status | reached t | suction at t = {PROBE_TIME:g} | lambda there "
              "| peak suction | peak lambda | max L2 vs uniform | final L2 vs uniform |",
              "|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {d['density']:g} | {d['status']} | {d['reached']:.4g} | "
              f"{d['probe_suction']:.3g} | {d['probe_pressure']:.3g} | "
              f"{d['peak_suction']:.3g} | {d['peak_pressure']:.3g} "
              f"| {d['max_l2_vs_uniform']:.3e} | {d['final_l2_vs_uniform']:.3e} |"
              for d in densities]
    verdict = (f"Potential flow and uniform pressure agree (largest difference below "
               f"{AGREEMENT:g}, the spatial error of the paper's resolution) from "
               f"rho = {part['agreement_density']:g} down."
               if part["agreement_density"] is not None else
               f"No density tried brings the largest difference below {AGREEMENT:g}.")
    slowed_fail = [s["slowdown"] for s in scales[1:] if s["status"] != "ok"]
    if slowed_fail:
        verdict = (f"Slowing the inflow down does not save potential flow: every slowdown "
                   f"tried ({', '.join(f'{k:g}' for k in slowed_fail)}) stops with the walls "
                   "sucked together, at a similar or an earlier stage of the inflation. In the "
                   "slack phase lambda is inertial and falls with the square of the rate (it "
                   "is even negative early on at the slow rates), while the suction falls "
                   "less, and not at all from k = 8 to 32: what remains does not come from the "
                   "inflow (presumably the membrane's own vibrations, excited at the start "
                   "and undamped while it is slack). A slack membrane resists no suction. "
                   + verdict)
    lines += ["", verdict, "", "![suction](potential_suction.png)", ""]
    return lines


def _potential_row(run: Results, partner: Results, time_scale: float) -> dict[str, Any]:
    """How a potential-flow run went against its uniform-pressure partner: status, time
    reached, the peak suction against the peak membrane pressure over the run, and the
    membranes' difference (times in units of ``time_scale``)."""
    pull, pressure = suction(run)
    difference = membrane_difference(run, partner)
    worst = int(np.argmax(pull))
    times = run.steps["time"] / time_scale
    probe = int(np.argmin(np.abs(times - PROBE_TIME)))
    reached = abs(times[probe] - PROBE_TIME) <= 0.5 * float(run.steps["dt"][probe]) / time_scale
    return {"status": run.status, "reached": float(run.steps["time"][-1]) / time_scale,
            "probe_suction": float(pull[probe]) if reached else math.nan,
            "probe_pressure": float(pressure[probe]) if reached else math.nan,
            "peak_suction": float(pull[worst]),
            "when": float(run.steps["time"][worst]) / time_scale,
            "peak_pressure": float(np.max(np.abs(pressure))),
            "suction_ratio": float(pull[worst] / np.max(np.abs(pressure))),
            "max_l2_vs_uniform": difference["max"], "final_l2_vs_uniform": difference["final"]}


def _stopped(scale: dict) -> str:
    if scale["status"] == "ok":
        return "completes"
    return f"stops at t = {scale['reached']:.4g} (see the runs table for the message)"

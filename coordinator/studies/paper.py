"""The paper's experiments (section 4) as one study: runs, figures, a report with numbers.

Three parts, each a set of independent runs of the shipped scenes
(``coordinator.studies.paper_cases``; ``coordinator.studies.cases`` runs them, in parallel
or on a Dask cluster), each with its section of the report:

1. structure models under Stokes flow, w = 9 (``paper_structure``): string (``pancake``)
   against Kirchhoff-Love (``pancake-kl``), run to three times the paper's end so that the
   long-time behaviour shows, and the steady states themselves (one quasi-static step at
   the final volume from each run's last checkpoint; the paper: the steady difference is
   below 1e-6);
2. fluid models with the string, w = 9 (``paper_fluids``): Stokes, potential flow
   (``pancake-potential``) and uniform pressure (``pancake-uniform``); and the
   potential-flow question: the Bernoulli suction against the membrane's pressure over
   time, (a) with the inflow slowed down by factors k (t1, t2, t_end and dt all times k,
   so the inflow rate is divided by k and the step count stays) against uniform pressure
   slowed down alike, and (b) with lighter fluids (the Bernoulli pressure is proportional
   to the density), to find where potential flow and uniform pressure agree;
3. w = 20 (``pancake-w20``, ``paper_w20``): Stokes against uniform pressure, and the local
   bulging near the inlet: the enclosure's thickness near the inlet and at the far end;
   and how the run went with each of the three fluid models (rejections, smallest dt,
   coupling iterations, the smallest gap between opposite walls, the largest |lambda|).

The measures are ``coordinator.studies.paper_measures``'s, the figures
``coordinator.studies.paper_figures``'s. Every number of ``report.md`` is also in
``paper.json``, computed from the runs' files.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from coordinator.run.results import read_results
from coordinator.studies import paper_fluids, paper_structure, paper_w20
from coordinator.studies.cases import run_cases
from coordinator.studies.paper_cases import paper_cases
from coordinator.studies.paper_measures import run_facts

__all__ = ["paper_study"]


def paper_study(out: str | Path, parts: Sequence[int] = (1, 2, 3),
                overrides: Sequence[str] = (), scheduler: str | None = None,
                workers: int | None = None, log: Callable[[str], None] = print,
                overwrite: bool = False) -> Path:
    """Run the chosen parts, write their figures, ``paper.json`` and ``report.md``;
    return the report's path."""
    out = Path(out)
    cases = paper_cases(parts, overrides)
    log(f"paper study: {len(cases)} runs in {out / 'runs'}")
    files = run_cases(cases, out / "runs", scheduler, workers, log, overwrite)
    runs = {name: read_results(path) for name, path in files.items()}
    facts: dict[str, Any] = {"runs": {name: run_facts(run) for name, run in runs.items()},
                             "overrides": list(overrides)}
    lines = ["# The paper's experiments", "",
             "Made by `inflatables study paper"
             + "".join(f" --set {o}" for o in overrides) + "`; every number here is also "
             "in `paper.json`, computed from the results files in `runs/`.", ""]
    if 1 in parts:
        lines += paper_structure.section(runs, facts, out)
    if 2 in parts:
        lines += paper_fluids.section(runs, facts, out)
    if 3 in parts:
        lines += paper_w20.section(runs, facts, out)
    lines += ["## Runs", "", "Each run's discretisation is its shipped scene's (chosen by the "
              "accuracy-against-cost front, docs/design.md#time-integration) with the "
              "study's --set applied.", "",
              "| run | discretisation | status | steps | rejected | t reached "
              "| coupling / step | wall s |", "|---|---|---|---|---|---|---|---|"]
    for name, run in facts["runs"].items():
        lines.append(f"| {name} | {discretisation(runs[name])} | {run['status']} | "
                     f"{run['steps']} | {run['rejected_steps']} | {run['final_time']:.6g} | "
                     f"{run['mean_coupling_iterations']:.2f} | {run['wall_time']:.1f} |")
    failed = [(n, r["message"]) for n, r in facts["runs"].items() if r["status"] != "ok"]
    lines += [""] + [f"- {name} stopped: {message}" for name, message in failed]
    (out / "paper.json").write_text(json.dumps(_plain(facts), indent=1) + "\n")
    report = out / "report.md"
    report.write_text("\n".join(lines) + "\n")
    return report


def discretisation(results) -> str:
    """A run's discretisation in words, from its stored (complete) scene: elements, inlet
    panels, time scheme and step."""
    scene = results.scene
    panels = (f", {scene['fluid']['inlet_panels']} inlet panels"
              if "inlet_panels" in scene["fluid"] else "")
    run = scene["run"]
    steps = (f"error-controlled steps (tolerance {run['time_tolerance']:g})"
             if run["time_tolerance"] > 0 else f"dt = {run['dt']:g}")
    return (f"{scene['geometry']['elements']} elements{panels}, "
            f"{scene['structure']['time_scheme']}, {steps}")


def _plain(value: Any) -> Any:
    """``value`` as JSON writes it: numpy scalars as Python numbers, tuples as lists."""
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(item) for item in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value

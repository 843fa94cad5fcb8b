"""The runs of the paper's study (``coordinator.studies.paper``), as study cases.

Each part of the study is a set of shipped scenes with overrides
(``coordinator.studies.cases.Case``): part 1 the structure models under Stokes flow, run
to ``LONG_TIME`` times the scene's end; part 2 the fluid models, and potential flow with
the inflow slowed down by the factors ``INFLOW_SLOWDOWNS`` (t1, t2, t_end and dt all times
k: the inflow rate divided by k, the step count the same) and with the lighter fluids
``FLUID_DENSITIES``; part 3 the w = 20 pancake with the three fluid models.
"""

from __future__ import annotations

from collections.abc import Sequence

from coordinator.run.scene import load_scene
from coordinator.studies.cases import Case

__all__ = ["FLUID_DENSITIES", "INFLOW_SLOWDOWNS", "LONG_TIME", "paper_cases"]

LONG_TIME = 3.0
"""Part 1 runs to this multiple of the scene's t_end (the long-time behaviour)."""

INFLOW_SLOWDOWNS = (2, 8, 32, 128)
"""Part 2: the inflow is slowed down by these factors k (the paper's rate is k = 1)."""

FLUID_DENSITIES = (0.1, 0.01, 0.001, 0.0001)
"""Part 2: potential flow with these fluid densities (the paper's is 1): the Bernoulli
pressure is proportional to the density, the membrane's is not."""


def _scaled(scene: str, k: float, overrides: Sequence[str]) -> tuple[str, ...]:
    """Overrides that slow the inflow of ``scene`` down by k (times and dt times k)."""
    base = load_scene(scene, overrides)
    return (f"inflow.t1={base['inflow']['t1'] * k!r}", f"inflow.t2={base['inflow']['t2'] * k!r}",
            f"run.t_end={base['run']['t_end'] * k!r}", f"run.dt={base['run']['dt'] * k!r}")


def paper_cases(parts: Sequence[int], overrides: Sequence[str] = ()) -> list[Case]:
    """The runs of the chosen parts, with ``overrides`` applied to every run first."""
    common = tuple(overrides)
    t_end = load_scene("pancake", common)["run"]["t_end"]
    cases = []
    if 1 in parts or 2 in parts:
        cases.append(Case("string-stokes", "pancake", (*common, f"run.t_end={LONG_TIME * t_end!r}"),
                          "string, Stokes"))
    if 1 in parts:
        cases.append(Case("kl-stokes", "pancake-kl", (*common, f"run.t_end={LONG_TIME * t_end!r}"),
                          "Kirchhoff-Love, Stokes"))
    if 2 in parts:
        cases += [Case("string-potential", "pancake-potential", common, "string, potential"),
                  Case("string-uniform", "pancake-uniform", common, "string, uniform")]
        for k in INFLOW_SLOWDOWNS:
            cases += [Case(f"potential-slow{k}", "pancake-potential",
                           (*common, *_scaled("pancake-potential", k, common)),
                           f"potential, inflow / {k}"),
                      Case(f"uniform-slow{k}", "pancake-uniform",
                           (*common, *_scaled("pancake-uniform", k, common)),
                           f"uniform, inflow / {k}")]
        cases += [Case(f"potential-density{rho:g}", "pancake-potential",
                       (*common, f"fluid.density={rho!r}"), f"potential, density {rho:g}")
                  for rho in FLUID_DENSITIES]
    if 3 in parts:
        cases += [Case("w20-stokes", "pancake-w20", common, "w = 20, Stokes"),
                  Case("w20-potential", "pancake-w20", (*common, "fluid.model=potential"),
                       "w = 20, potential"),
                  Case("w20-uniform", "pancake-w20", (*common, "fluid.model=uniform"),
                       "w = 20, uniform")]
    return cases

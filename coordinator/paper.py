"""Transitional: the old path of :mod:`coordinator.studies.paper` and the modules it is
made of (``paper_cases``, ``paper_measures``, ``paper_fluids``, ``paper_w20``).

Kept for the callers that still import ``coordinator.paper`` until they import the new
paths; it defines nothing of its own.
"""

from coordinator.studies.paper import paper_study
from coordinator.studies.paper_cases import (
    FLUID_DENSITIES,
    INFLOW_SLOWDOWNS,
    LONG_TIME,
    paper_cases,
)
from coordinator.studies.paper_fluids import AGREEMENT, PROBE_TIME
from coordinator.studies.paper_measures import (
    GAP_LAST,
    GAP_STEPS,
    run_health,
    steady_state,
    suction,
    thickness,
)
from coordinator.studies.paper_w20 import NEAR

__all__ = ["AGREEMENT", "FLUID_DENSITIES", "GAP_LAST", "GAP_STEPS", "INFLOW_SLOWDOWNS",
           "LONG_TIME", "NEAR", "PROBE_TIME", "paper_cases", "paper_study", "run_health",
           "steady_state", "suction", "thickness"]

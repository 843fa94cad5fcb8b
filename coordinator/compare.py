"""Transitional: the old path of :mod:`coordinator.analysis.compare`.

Kept for the callers that still import ``coordinator.compare`` until they import the new
path; it defines nothing of its own.
"""

from coordinator.analysis.compare import (
    Comparison,
    Trajectory,
    compare_runs,
    curve_distance,
    hermite_curve,
    l2_difference,
    smallest_gap,
    trajectory,
)

__all__ = ["Comparison", "Trajectory", "compare_runs", "curve_distance", "hermite_curve",
           "l2_difference", "smallest_gap", "trajectory"]

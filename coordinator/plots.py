"""Transitional: the old path of :mod:`coordinator.analysis.plots`.

Kept for the callers that still import ``coordinator.plots`` until they import the new
path; it defines nothing of its own.
"""

from coordinator.analysis.plots import (
    animation,
    comparison_figure,
    default_times,
    flow,
    histories,
    pyplot,
    save,
    snapshots,
)

__all__ = ["animation", "comparison_figure", "default_times", "flow", "histories", "pyplot",
           "save", "snapshots"]

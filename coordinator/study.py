"""Transitional: the old path of :mod:`coordinator.studies.cases` and
:mod:`coordinator.studies.accuracy`.

Kept for the callers that still import ``coordinator.study`` until they import the new
paths; it defines nothing of its own.
"""

from coordinator.studies.accuracy import (
    SWEEPS,
    AccuracyRun,
    AccuracyStudy,
    Reference,
    accuracy_study,
    errors,
    reference_from_file,
)
from coordinator.studies.cases import Case, run_case, run_cases
from coordinator.studies.cases import share_the_cores as _share_the_cores

__all__ = ["AccuracyRun", "AccuracyStudy", "Case", "Reference", "SWEEPS", "_share_the_cores",
           "accuracy_study", "errors", "reference_from_file", "run_case", "run_cases"]

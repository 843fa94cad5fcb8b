"""The results of one coupled run: the file layout, its writer and its reader.

- :mod:`~coordinator.run.results.layout`: what a file holds (the layout, with every
  recorded step field and its shape);
- :mod:`~coordinator.run.results.writer`: :class:`ResultWriter` (HDF5, written while the
  run goes) and :class:`MemoryRecorder`, the recorders of the time loop;
- :mod:`~coordinator.run.results.reader`: :func:`read_results` and :class:`Results`.

A text summary of a file is the analysis wing's (``coordinator.analysis.report``).
"""

from .layout import (
    ALWAYS_RECORDED,
    LAYOUT_VERSION,
    SELECTABLE_FIELDS,
    recorded_fields,
    software_version,
)
from .reader import DAMAGED_AFTER, Results, read_results
from .writer import MemoryRecorder, ResultWriter

__all__ = [
    "ALWAYS_RECORDED",
    "DAMAGED_AFTER",
    "LAYOUT_VERSION",
    "SELECTABLE_FIELDS",
    "MemoryRecorder",
    "ResultWriter",
    "Results",
    "read_results",
    "recorded_fields",
    "software_version",
]

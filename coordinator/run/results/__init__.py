"""The results of one coupled run: the file layout, its writer and its reader.

- :mod:`~coordinator.run.results.layout`: what a file holds (the layout, with every
  recorded step field and its shape);
- :mod:`~coordinator.run.results.writer`: :class:`ResultWriter` (HDF5, written while the
  run goes) and :mod:`~coordinator.run.results.memory`: :class:`MemoryRecorder`, the
  recorders of the time loop;
- :mod:`~coordinator.run.results.reader`: :func:`read_results` and :class:`Results`;
- :mod:`~coordinator.run.results.lock`: the OS lock of the one writer of a file.

A text summary of a file is the analysis wing's (``coordinator.analysis.report``).
"""

from .layout import (
    ALWAYS_RECORDED,
    LAYOUT_VERSION,
    SELECTABLE_FIELDS,
    recorded_fields,
    software_version,
)
from .lock import ResultsFileInUse, writer_pid
from .memory import MemoryRecorder
from .reader import DAMAGED_AFTER, Results, read_results
from .writer import ResultsWriteError, ResultWriter, system_reason

__all__ = [
    "ALWAYS_RECORDED",
    "DAMAGED_AFTER",
    "LAYOUT_VERSION",
    "SELECTABLE_FIELDS",
    "MemoryRecorder",
    "ResultWriter",
    "Results",
    "ResultsFileInUse",
    "ResultsWriteError",
    "read_results",
    "recorded_fields",
    "software_version",
    "system_reason",
    "writer_pid",
]

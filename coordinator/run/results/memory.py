"""The in-memory recorder of a coupled run, the results file's stand-in for scripts and
tests (the time loop records into either, ``coordinator.run.timeloop``)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["MemoryRecorder"]


class MemoryRecorder:
    """Recorder of a coupled run that keeps everything in memory (scripts and tests).

    ``run_coupled(scene, structure, fluid, recorder=MemoryRecorder())`` leaves the
    initial state in ``init`` (with the capabilities in ``caps``), the committed step
    dicts in ``steps``, the checkpoints as ``(step_index, time, states)`` in
    ``checkpoints`` and the run summary in ``summary``.
    """

    def __init__(self) -> None:
        self.init: dict[str, Any] = {}
        self.caps: dict[str, Any] = {}
        self.steps: list[dict[str, Any]] = []
        self.checkpoints: list[tuple[int, float, dict[str, bytes]]] = []
        self.summary: Any = None

    def record_initial(self, init: Mapping[str, Any], caps: Mapping[str, Any]) -> None:
        """Keep the initial interface and the capabilities."""
        self.init, self.caps = dict(init), dict(caps)

    def record_step(self, step: Mapping[str, Any]) -> None:
        """Keep one committed step."""
        self.steps.append(dict(step))

    def record_checkpoint(
        self, step_index: int, time: float, states: Mapping[str, bytes]
    ) -> None:
        """Keep the serialized component states of a checkpoint."""
        self.checkpoints.append((step_index, time, dict(states)))

    def rewind(self, step_index: int) -> None:
        """Forget the steps and checkpoints after committed step ``step_index``."""
        self.steps = [step for step in self.steps if step["step"] <= step_index]
        self.checkpoints = [entry for entry in self.checkpoints if entry[0] <= step_index]

    def close(self, summary: Any = None) -> None:
        """Keep the run summary."""
        self.summary = summary

"""The statuses of the component contract (docs/design.md#components).

A component's ``do_step`` answers with one of :class:`Status`, after FMI 3.0's
``fmi3Status``: ``OK`` (the outputs belong to the inputs), ``DISCARD`` (these inputs
cannot be solved, a shorter step may cure it: the coordinator rolls back and retries) or
``ERROR`` (nothing a step size cures: the run ends). A status is a ``str`` enum, so it
travels over the wire (msgpack) and into results files as its plain text value, and
compares equal to it.
"""

from __future__ import annotations

from enum import Enum

__all__ = ["Status"]


class Status(str, Enum):
    """Outcome of one component call, as FMI 3.0's ``fmi3OK``, ``fmi3Discard``, ``fmi3Error``."""

    OK = "ok"
    DISCARD = "discard"
    ERROR = "error"

    def __str__(self) -> str:
        return self.value

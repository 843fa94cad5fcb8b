"""The exit codes of the ``inflatables`` command, and the one-line error that carries one.

The command bodies (``coordinator.run.command``, ``coordinator.analysis.commands``, ...)
raise :class:`CommandError`; the command line (``coordinator.cli``) prints it as one line
on standard error and exits with its code.
"""

from __future__ import annotations

__all__ = ["EXIT_BAD_INPUT", "EXIT_FAILED", "EXIT_INTERRUPTED", "EXIT_OK", "EXIT_TERMINATED",
           "CommandError"]

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143  # 128 + SIGTERM, what shells and batch schedulers expect


class CommandError(Exception):
    """A failure reported as one line with an exit code."""

    def __init__(self, message: str, exit_code: int) -> None:
        super().__init__(message)
        self.exit_code = exit_code

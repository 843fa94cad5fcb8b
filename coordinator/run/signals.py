"""SIGTERM and SIGINT during a command: both raise an interrupt the run turns into a
closed results file (``run --resume`` continues it).

SIGTERM (``timeout``, batch schedulers, container runtimes) raises :class:`Terminated`, a
``KeyboardInterrupt`` handled like Ctrl-C. A signal handler runs wherever the main thread
is, and an exception raised inside a weakref or ctypes callback is printed and ignored
("Exception ignored in: ..."), so a SIGTERM once reached a run that then finished as if
nothing had happened: the handlers remember the interrupt they raised, and the run raises
it again at its next committed step (:func:`checked_progress`).
"""

from __future__ import annotations

import signal
from collections.abc import Callable
from typing import Any

__all__ = ["Terminated", "checked_progress", "forget_signals", "install_handlers",
           "on_sigint", "on_sigterm", "raise_if_signalled", "restore_handlers"]


class Terminated(KeyboardInterrupt):
    """SIGTERM (``timeout``, batch schedulers, container runtimes), handled like Ctrl-C."""

    def __init__(self) -> None:
        super().__init__("terminated")


_signalled: list[type[KeyboardInterrupt]] = []  # the interrupt a signal raised, once one has


def on_sigterm(signum: int, frame: Any) -> None:
    """SIGTERM: raise :class:`Terminated`, and remember it (:func:`raise_if_signalled`)."""
    _signalled[:] = [Terminated]
    raise Terminated


def on_sigint(signum: int, frame: Any) -> None:
    """SIGINT: raise KeyboardInterrupt, as Python's own handler does, and remember it."""
    _signalled[:] = [KeyboardInterrupt]
    raise KeyboardInterrupt


def install_handlers() -> dict[int, Any]:
    """Handle SIGTERM and SIGINT as above (main thread only); the handlers they had."""
    return {number: signal.signal(number, handler) for number, handler in
            ((signal.SIGTERM, on_sigterm), (signal.SIGINT, on_sigint))}


def restore_handlers(previous: dict[int, Any]) -> None:
    """Put back the handlers :func:`install_handlers` returned."""
    for number, handler in previous.items():
        signal.signal(number, handler)


def forget_signals() -> None:
    """Forget an interrupt raised before (a new command starts)."""
    _signalled.clear()


def raise_if_signalled() -> None:
    """Raise the interrupt of a signal whose exception was dropped (module docstring)."""
    if _signalled:
        raise _signalled[0]()


def checked_progress(progress: Callable[[dict], None] | None) -> Callable[[dict], None]:
    """``progress`` (or None) that first raises a dropped signal's interrupt
    (:func:`raise_if_signalled`): the run checks at every committed step."""

    def checked(info: dict) -> None:
        raise_if_signalled()
        if progress is not None:
            progress(info)

    return checked

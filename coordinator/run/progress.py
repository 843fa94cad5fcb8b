"""Progress of a coupled run over simulated time (the ``progress`` of ``run_coupled``): a
bar on a terminal, a line every ``LOG_EVERY`` seconds into a batch log."""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from time import monotonic
from typing import Any, TextIO

from tqdm import tqdm

__all__ = ["LOG_EVERY", "ProgressBar"]

LOG_EVERY = 10.0
"""Wall-clock seconds between two progress lines to a standard error that is not a
terminal (a batch job's log)."""


class ProgressBar:
    """A tqdm bar whose position is the simulated time t out of ``t_end``.

    Called by the time loop after every committed step with its progress dict (keys
    time, dt, t_end, coupling_iterations, volume_error, step, rejected), and with {"warning": text}
    for a warning of the run (printed above the bar, also when the bar is off); shows t,
    dt, the coupling iterations of the last step, the relative volume error |v - v_target| /
    v_target and tqdm's estimate of the time left (from the simulated time advanced per
    second of wall time so far).

    Parameters
    ----------
    t_end
        End of the simulated interval (the bar's total).
    enabled
        False: the bar prints nothing (``--quiet``, or a ``stream`` that is not a
        terminal).
    stream
        Where the bar is drawn (default: standard error, so standard output keeps only
        the summary).
    log_every
        Instead of the bar (for a stream that is not a terminal): one line every
        ``log_every`` seconds of wall time, at the first committed step after each such
        interval, ``inflatables: t = 120 of 500 (24 %), 273 steps (1 rejected), wall 2.1 s,
        about 6.6 s left``; the time left is the wall time per simulated time so far,
        from the start of the first step reported, times the simulated time still to go.
        None: no lines.
    clock
        The wall clock of the lines, in seconds (``time.monotonic``; a test's fake).
    """

    def __init__(self, t_end: float, enabled: bool = True, stream: TextIO | None = None,
                 log_every: float | None = None,
                 clock: Callable[[], float] = monotonic) -> None:
        self._stream = stream if stream is not None else sys.stderr
        self._t_end = float(t_end)
        self._log_every = log_every
        self._clock = clock
        self._started = clock()
        self._logged = self._started
        self._first_time: float | None = None
        self._rejected = 0
        self._bar = tqdm(
            total=float(t_end),
            disable=not enabled,
            file=stream if stream is not None else sys.stderr,
            unit="t",
            bar_format="{l_bar}{bar}| t={n:.4g}/{total:.4g} [{elapsed}<{remaining}]{postfix}",
            dynamic_ncols=True,
            leave=True,
        )

    def __call__(self, progress: Mapping[str, Any]) -> None:
        if "warning" in progress:  # a warning of the run, printed above the bar
            tqdm.write(f"inflatables: warning: {progress['warning']}", file=self._stream)
            return
        self._bar.set_postfix_str(
            f"dt={progress['dt']:.3g} it={progress['coupling_iterations']} "
            f"vol.err={progress['volume_error']:.1e}",
            refresh=False,
        )
        self._bar.update(float(progress["time"]) - self._bar.n)
        if self._log_every is not None:
            self._log(progress)

    def _log(self, progress: Mapping[str, Any]) -> None:
        """The batch log's line (``log_every``), when one is due."""
        time = float(progress["time"])
        if self._first_time is None:
            self._first_time = time - float(progress["dt"])
        self._rejected += int(progress["rejected"])
        now = self._clock()
        if now - self._logged < self._log_every:
            return
        self._logged = now
        wall = now - self._started
        left = wall * (self._t_end - time) / max(time - self._first_time, 1e-300)
        print(f"inflatables: t = {time:.6g} of {self._t_end:.6g} "
              f"({100.0 * time / self._t_end:.0f} %), {progress['step']} steps "
              f"({self._rejected} rejected), wall {_seconds(wall)}, about {_seconds(left)} "
              "left",
              file=self._stream, flush=True)

    def close(self) -> None:
        """Draw the bar one last time and release the terminal line."""
        self._bar.close()

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def _seconds(value: float) -> str:
    """``3.2 s``, ``18 s``, ``4032 s``: two digits below 10 s, whole seconds above."""
    return f"{value:.2g} s" if value < 10.0 else f"{value:.0f} s"

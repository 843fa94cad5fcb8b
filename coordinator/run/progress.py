"""Progress bar of a coupled run over simulated time (the ``progress`` of ``run_coupled``)."""

from __future__ import annotations

import sys
from collections.abc import Mapping
from typing import Any, TextIO

from tqdm import tqdm


class ProgressBar:
    """A tqdm bar whose position is the simulated time t out of ``t_end``.

    Called by the time loop after every committed step with its progress dict (keys
    time, dt, t_end, coupling_iterations, volume_error, step), and with {"warning": text}
    for a warning of the run (printed above the bar, also when the bar is off); shows t,
    dt, the
    coupling iterations of the last step, the relative volume error |v - v_target| /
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
    """

    def __init__(self, t_end: float, enabled: bool = True, stream: TextIO | None = None) -> None:
        self._stream = stream if stream is not None else sys.stderr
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

    def close(self) -> None:
        """Draw the bar one last time and release the terminal line."""
        self._bar.close()

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

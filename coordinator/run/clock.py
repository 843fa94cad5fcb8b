"""Integer time: the step clock of a run (``StepClock``).

Time is counted in integers: the tick is dt_unit = dt / 2**max_halvings (a power-of-two
scaling, so 2**max_halvings ticks are exactly dt), every step is a power of two of
ticks, and t = ticks * dt_unit is computed afresh for every step, never accumulated.
The run ends exactly at t_end: if t_end is a whole number of ticks (to a relative
1e-12), the last point is t_end itself; otherwise the final step is clipped to end on
t_end (it is then shorter than a power of two of ticks; e.g. t_end = 500, dt = 0.44
gives 1136 full steps and a last one of 0.16).

The clock is the step control's memory too: a rejected step halves the step
(``halve``), and after ``run.grow_after`` accepted steps at a reduced size it doubles
again once the time is a multiple of the doubled step (``accept``), so the run returns to
the nominal time grid.
"""

from __future__ import annotations

import math
from typing import Any

__all__ = ["StepClock"]


class StepClock:
    """Integer time: ticks of dt / 2**max_halvings, steps of 2**(max_halvings - level).

    Parameters
    ----------
    t_end, dt : float
        End time and nominal step (run.t_end, run.dt; :class:`StepClock.of` takes them
        from the typed ``[run]`` section).
    max_halvings : int
        How often a step may be halved (run.max_halvings).
    grow_after : int
        Accepted steps at a reduced size before the step doubles (run.grow_after).
    """

    def __init__(
        self,
        t_end: float,
        dt: float,
        max_halvings: int,
        grow_after: int,
    ) -> None:
        self.t_end = t_end
        self.dt = dt
        self.max_halvings = max_halvings
        self.grow_after = grow_after
        self.unit = self.dt / 2**self.max_halvings
        self.max_level = self.max_halvings
        ratio = self.t_end / self.unit
        whole = round(ratio)
        self.whole = abs(ratio - whole) <= 1e-12 * ratio
        self.end_ticks = whole if self.whole else math.ceil(ratio)
        self.ticks = 0
        self.level = 0
        self.successes = 0

    def state(self) -> dict[str, int]:
        """Where the clock is (a run's checkpoint): ticks, level and successes."""
        return {"ticks": self.ticks, "level": self.level, "successes": self.successes}

    def restore(self, state: dict[str, int]) -> None:
        self.ticks, self.level = int(state["ticks"]), int(state["level"])
        self.successes = int(state["successes"])

    def time(self, ticks: int) -> float:
        """t = ticks * dt_unit, and exactly t_end at the end."""
        return self.t_end if ticks >= self.end_ticks else ticks * self.unit

    @property
    def finished(self) -> bool:
        return self.ticks >= self.end_ticks

    @property
    def now(self) -> float:
        """The time reached."""
        return self.time(self.ticks)

    @property
    def step_ticks(self) -> int:
        """Size of the next step in ticks (clipped at the end)."""
        return min(2 ** (self.max_halvings - self.level), self.end_ticks - self.ticks)

    @property
    def next_time(self) -> float:
        """t_{n+1}: the time at the end of the next step (exactly t_end for the last)."""
        return self.time(self.ticks + self.step_ticks)

    def next_step(self) -> tuple[float, float]:
        """(t, dt) of the next step.

        dt = size * dt_unit (exactly run.dt for a full step), except the final step
        when t_end is not a whole number of ticks: then dt = t_end - t.
        """
        t = self.time(self.ticks)
        size = self.step_ticks
        if not self.whole and self.ticks + size == self.end_ticks:
            return t, self.t_end - t
        return t, size * self.unit

    def accept(self, ratio: float = math.nan) -> None:
        """Advance past the step; double it after ``grow_after`` successes when aligned
        (``ratio``, the step's error estimate over a tolerance, is the error-controlled
        clock's: fixed steps do not read it)."""
        self.ticks += self.step_ticks
        self.successes += 1
        doubled = 2 ** (self.max_halvings - self.level + 1)
        if self.level > 0 and self.successes >= self.grow_after and self.ticks % doubled == 0:
            self.level -= 1
            self.successes = 0

    def halve(self) -> bool:
        """Halve the step for a retry; False when it is already the smallest allowed.

        The retry is always shorter than the step just attempted: the level rises until
        the power-of-two step is below the attempted ticks. (A clipped final step has
        fewer ticks than the power-of-two step, so one level more may change nothing:
        t_end = 1, dt = 0.3 attempts 3 ticks of 0.0375 at t = 0.9, and the retry is 2
        ticks, not min(4, 3) = 3 again.)
        """
        attempted = self.step_ticks
        level = self.level
        while 2 ** (self.max_halvings - level) >= attempted:
            if level >= self.max_level:
                return False
            level += 1
        self.level = level
        self.successes = 0
        return True

    @classmethod
    def of(cls, run: Any) -> StepClock:
        """The clock of a typed ``[run]`` section (``coordinator.run.scene.RunSettings``)."""
        return cls(run.t_end, run.dt, run.max_halvings, run.grow_after)

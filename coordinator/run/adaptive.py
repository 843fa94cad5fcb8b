"""Error-controlled time steps: the local error estimate of every step and the step-size
controller of ``run.time_tolerance > 0``.

**The estimate** (of every step, in either mode; recorded as ``error_shape`` and
``error_pressure``). A step's local error is estimated from the committed history, as the
difference between the new solution and the polynomial through the last q + 1 accepted
solutions extrapolated to the new time (Milne's device), q the scheme's order,

    e = C |y_{n+1} - P_q(t_{n+1})|,

for the membrane's positions (the largest over the element end points, a length) and for
the pressure level lambda, relative to the largest |lambda| of the run so far and at least
to the membrane's own pressure scale c / L (stiffness over length: the pressure of a
floppy start is round-off of the coupling that no step reduces). With the
local error of a scheme of order q being C_{q+1} dt^{q+1} y^{(q+1)} and the extrapolation's
(dt (dt + dt_1) ... (dt + ... + dt_q) / (q + 1)!) y^{(q+1)}, C is their ratio: backward Euler
(q = 1, C_2 = 1/2) dt / (dt + dt_1), BDF2 (q = 2, C_3 = 2/9) (4/3) dt^2 / ((dt + dt_1)
(dt + dt_1 + dt_2)) ... (2/9 at equal steps), generalized-alpha (q = 2) the trapezoidal
rule's 1/12 times 6 dt^3 / (dt (dt + dt_1) (dt + dt_1 + dt_2)) (1/12 at equal steps). The
first q steps of a run have no estimate (NaN).

**The controller** (run.time_tolerance = tol > 0, a length). A step is accepted when
r = e_shape / tol <= 1 (r = max(e_shape / tol, e_pressure / ptol) with
run.pressure_tolerance = ptol > 0), else rolled back and retried with dt r^(-1/(q+1))
times a safety factor 0.9 (at least a fifth of the step); a step already at the smallest
size is accepted with a warning (once), since its estimate may then be the coupling's
round-off rather than the step's error. After an accepted
step the next one is the PI controller's (Gustafsson; Hairer and Wanner's form),

    dt_{n+1} = dt_n 0.9 r_n^(-0.7/(q+1)) r_{n-1}^(0.4/(q+1)),

bounded to [dt_n / 5, 2 dt_n] (1.5 dt_n for BDF2, whose variable-step formula is
zero-stable below a ratio of 1 + sqrt 2) and to [dt_min, dt_max] (run.dt is the largest
step, run.dt / 2**run.max_halvings the smallest; the first step is run.dt / 16). Steps end
on the kinks of the inflow schedule (t1, t2, t1 + t2, where its second derivative jumps)
and on t_end: a step that would pass one is shortened to end on it, and one that would stop
short of it by less than half a step is stretched to end on it (at most 1.5 dt).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

__all__ = ["AT_SMALLEST", "BDF2_GROWTH", "ERROR_CONSTANTS", "GROW", "SAFETY",
           "AdaptiveClock", "LocalErrorEstimate", "at_smallest_step", "end_point_positions",
           "error_ratio", "error_rejection", "roll_back", "rollback_tokens"]

ERROR_CONSTANTS = {"backward-euler": 0.5, "bdf2": 2.0 / 9.0, "generalized-alpha": 1.0 / 12.0}
"""C_{q+1} of each scheme's local error C_{q+1} dt^{q+1} y^{(q+1)} (module docstring)."""

SAFETY = 0.9
"""The controller's safety factor on every new step."""

SHRINK, GROW = 0.2, 2.0
"""The most a step may shrink or grow from the last one."""

BDF2_GROWTH = 1.5
"""BDF2's largest growth (its variable-step formula is zero-stable below 1 + sqrt 2)."""

FIRST_STEP_FRACTION = 1.0 / 16.0
"""The first step of an error-controlled run, as a fraction of run.dt (the largest)."""


class LocalErrorEstimate:
    """Milne's estimate of a step's local error from the committed history (module
    docstring).

    Parameters
    ----------
    scheme : str
        ``structure.time_scheme``.
    order : int
        Its order q.
    pressure_floor : float
        The smallest pressure scale: the membrane's stiffness over its length, c / L, the
        pressure of a stretch of order one over the whole membrane (the pressure of a
        floppy start is round-off of the coupling, which no step size reduces).
    """

    def __init__(self, scheme: str, order: int, pressure_floor: float) -> None:
        self.constant = ERROR_CONSTANTS[scheme]
        self.order = order
        self.history: list[tuple[float, np.ndarray, float]] = []
        self.pressure_scale = float(pressure_floor)

    def estimate(self, t_next: float, positions: np.ndarray,
                 pressure: float) -> tuple[float, float]:
        """(shape, pressure) local error of the step to ``t_next`` with the new element end
        point ``positions`` (m, 2) and pressure level; NaN while the history is short."""
        if len(self.history) < self.order + 1:
            return math.nan, math.nan
        points = self.history[-(self.order + 1):]
        times = np.array([t for t, _, _ in points])
        weights = _extrapolation_weights(times, t_next)
        predicted = sum(w * x for w, (_, x, _) in zip(weights, points, strict=True))
        predicted_pressure = float(sum(w * p for w, (_, _, p) in zip(weights, points,
                                                                      strict=True)))
        dt = t_next - times[-1]
        factor = (self.constant * math.factorial(self.order + 1) * dt ** (self.order + 1)
                  / float(np.prod(t_next - times)))
        shape = factor * float(np.max(np.hypot(*(positions - predicted).T)))
        scale = max(self.pressure_scale, abs(pressure))
        return shape, factor * abs(pressure - predicted_pressure) / scale

    def commit(self, t: float, positions: np.ndarray, pressure: float) -> None:
        """Keep an accepted step's solution (the last q + 1 are kept)."""
        self.history.append((float(t), np.array(positions, dtype=float), float(pressure)))
        del self.history[:-(self.order + 1)]
        self.pressure_scale = max(self.pressure_scale, abs(float(pressure)))

    def state(self) -> dict[str, Any]:
        """What a checkpoint keeps of the estimate."""
        return {"times": [t for t, _, _ in self.history],
                "positions": [x for _, x, _ in self.history],
                "pressures": [p for _, _, p in self.history],
                "pressure_scale": self.pressure_scale}

    def restore(self, state: dict[str, Any]) -> None:
        self.history = [(float(t), np.asarray(x, dtype=float), float(p)) for t, x, p in
                        zip(state["times"], state["positions"], state["pressures"],
                            strict=True)]
        self.pressure_scale = float(state["pressure_scale"])


def _extrapolation_weights(times: np.ndarray, t: float) -> np.ndarray:
    """Lagrange weights of the polynomial through ``times`` evaluated at ``t``."""
    weights = np.ones(len(times))
    for j, tj in enumerate(times):
        for k, tk in enumerate(times):
            if k != j:
                weights[j] *= (t - tk) / (tj - tk)
    return weights


class AdaptiveClock:
    """Continuous time with error-controlled steps (module docstring); the interface of
    ``coordinator.run.clock.StepClock``.

    Parameters
    ----------
    t_end, dt_max, dt_min : float
        End time, largest and smallest step.
    breakpoints : sequence of float
        Times every step sequence must land on (the kinks of the inflow).
    order : int
        The scheme's order q (the controller's exponents).
    growth : float
        The largest ratio of a step to the last one.
    """

    def __init__(self, t_end: float, dt_max: float, dt_min: float,
                 breakpoints: Sequence[float], order: int, growth: float = GROW) -> None:
        self.t_end = float(t_end)
        self.dt_max, self.dt_min = float(dt_max), float(dt_min)
        self.breakpoints = sorted(float(b) for b in breakpoints if 0.0 < b < t_end)
        self.order, self.growth = order, growth
        self.now = 0.0
        self.dt = max(self.dt_min, self.dt_max * FIRST_STEP_FRACTION)
        self.ratio_before = 1.0
        self.retry = False  # a retry is never stretched to a boundary (it must be shorter)

    def state(self) -> dict[str, float]:
        """Where the clock is (a run's checkpoint, taken between steps)."""
        return {"now": self.now, "dt": self.dt, "ratio_before": self.ratio_before}

    def restore(self, state: dict[str, float]) -> None:
        self.now, self.dt = float(state["now"]), float(state["dt"])
        self.ratio_before = float(state["ratio_before"])
        self.retry = False

    @property
    def finished(self) -> bool:
        return self.now >= self.t_end

    def _boundary(self) -> float:
        """The next time a step must end on: a breakpoint after now, or t_end."""
        return next((b for b in self.breakpoints if b > self.now), self.t_end)

    @property
    def next_time(self) -> float:
        """The end of the next step: now + dt, or the boundary it would pass or nearly
        reach (exactly)."""
        boundary = self._boundary()
        end = self.now + self.dt
        stretch = not self.retry and boundary - end < 0.5 * self.dt
        return boundary if end >= boundary or stretch else end

    def next_step(self) -> tuple[float, float]:
        """(t, dt) of the next step."""
        return self.now, self.next_time - self.now

    def accept(self, ratio: float = math.nan) -> None:
        """Advance past the step; the next step from the error ratio r = e / tol of this
        one by the PI controller (NaN: no estimate yet, the step is kept)."""
        dt = self.next_time - self.now
        self.now = float(self.next_time)
        self.retry = False
        ratio = float(ratio)
        exponent = 1.0 / (self.order + 1)
        if math.isnan(ratio):
            factor = 1.0
        else:
            ratio = max(ratio, 1e-10)
            factor = (SAFETY * ratio ** (-0.7 * exponent)
                      * max(self.ratio_before, 1e-10) ** (0.4 * exponent))
            self.ratio_before = ratio
        factor = min(self.growth, max(SHRINK, factor))
        self.dt = min(self.dt_max, max(self.dt_min, dt * factor))

    def reject(self, ratio: float) -> bool:
        """Retry the step shorter by the error ratio r > 1; False when it is already the
        smallest allowed."""
        attempted = self.next_time - self.now
        if attempted <= self.dt_min * (1.0 + 1e-12):
            return False
        factor = max(SHRINK, SAFETY * float(ratio) ** (-1.0 / (self.order + 1)))
        self.dt = max(self.dt_min, attempted * factor)
        self.retry = True
        return True

    def halve(self) -> bool:
        """Halve the step for a retry after a failure that is not the error estimate's;
        False when it is already the smallest allowed."""
        attempted = self.next_time - self.now
        if attempted <= self.dt_min * (1.0 + 1e-12):
            return False
        self.dt = max(self.dt_min, 0.5 * attempted)
        self.retry = True
        return True


def end_point_positions(dofs: Any) -> np.ndarray:
    """The element end points' positions (m, 2) of the structure's ``dofs`` output
    (m, 4): x, y, Dx_x, Dx_y."""
    return np.asarray(dofs, dtype=float)[:, :2]


def rollback_tokens(components: Any, coupled: Any) -> tuple:
    """The components' states before a step, to roll a converged step back to."""
    fluid = None if coupled is None or not coupled.fluid_rolls_back else components.fluid
    return (components.structure, components.structure.get_state(),
            fluid, None if fluid is None else fluid.get_state())


def roll_back(tokens: tuple) -> None:
    """Restore the states of :func:`rollback_tokens`."""
    structure, token, fluid, fluid_token = tokens
    structure.set_state(token)
    if fluid is not None:
        fluid.set_state(fluid_token)


def error_ratio(errors: tuple[float, float], tolerance: float,
                pressure_tolerance: float) -> float:
    """r = max(e_shape / time_tolerance, e_pressure / pressure_tolerance) of a step (the
    pressure term only with pressure_tolerance > 0); NaN without an estimate or with fixed
    steps (tolerance 0)."""
    shape, pressure = errors
    if not tolerance > 0.0 or math.isnan(shape):
        return math.nan
    ratio = shape / tolerance
    if pressure_tolerance > 0.0:
        ratio = max(ratio, pressure / pressure_tolerance)
    return float(ratio)


def error_rejection(errors: tuple[float, float], tolerance: float,
                    pressure_tolerance: float) -> str:
    """Why a converged step was rolled back: its local error estimates."""
    shape, pressure = errors
    return (f"local error estimate above the tolerance: shape {shape:.3g} "
            f"(run.time_tolerance = {tolerance:g}), pressure {pressure:.3g}"
            + (f" (run.pressure_tolerance = {pressure_tolerance:g})"
               if pressure_tolerance > 0.0 else ""))


AT_SMALLEST = "the local error estimate stays above the tolerance at the smallest step"
"""The start of the warning of :func:`at_smallest_step` (given once per run)."""


def at_smallest_step(errors: tuple[float, float], dt: float) -> str:
    """The warning of a step accepted at the smallest step with its error estimate above
    the tolerance (a run goes on rather than stopping on its error control)."""
    return (f"{AT_SMALLEST} dt = {dt:.3g} (shape {errors[0]:.3g}, pressure "
            f"{errors[1]:.3g}): the step is accepted; the estimate may be the coupling's "
            "round-off (coupling.tolerance) rather than the time step's error")

"""When a coupling iteration is done, and when it is stuck.

- :class:`RelativeTractionResidual`: the convergence criterion of a step's coupling
  iteration, on the relative traction residual, with ``coupling.tolerance``
  (:class:`ConvergenceSettings`);
- the stagnation rule (:func:`restart_if_stagnating`): a residual that has not halved over
  ``STAGNATION_WINDOW`` iterations restarts the acceleration, at most
  ``MAX_RESTARTS_PER_STEP`` times per step attempt.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from inflatables.settings import setting

__all__ = [
    "MAX_RESTARTS_PER_STEP",
    "STAGNATION_WINDOW",
    "ConvergenceSettings",
    "RelativeTractionResidual",
    "Restartable",
    "restart_count",
    "restart_if_stagnating",
    "stagnates",
]


@dataclass(frozen=True)
class ConvergenceSettings:
    """The convergence criterion's key of ``[coupling]``."""

    tolerance: float = setting(1e-6, low=0, high=1, low_open=True, high_open=True,
                               doc="relative traction residual")


class RelativeTractionResidual:
    """Convergence of the coupling iteration on the relative traction residual.

        converged  <=>  |x_out - x_in| <= tolerance * max(|x_out|, sqrt(m) * scale)

    with the Euclidean norm over the m entries of the flattened traction, and the
    traction scale

        scale = max(|pressure|, ABSOLUTE_FLOOR).

    Why the floor: the fluid's traction has its mean normal part removed
    (docs/design.md#coupling); the structure carries the uniform pressure level lambda
    itself, so the load it sees is (lambda n + T). When the traction is tiny (the fluid at
    rest, zero flux, a settled structure) a tolerance relative to |T| alone would ask for
    digits below round-off and never converge. Measuring it against the pressure level as
    well asks the traction to be correct to ``tolerance`` of the load the wall actually
    carries.
    ABSOLUTE_FLOOR (1e-12, in the scenes' dimensionless traction units) handles a problem
    with zero pressure and zero traction: there both sides are zero and the test (with
    <=) passes at the first iteration.

    Parameters
    ----------
    tolerance : float
        The scene's ``coupling.tolerance``.
    """

    ABSOLUTE_FLOOR = 1e-12

    def __init__(self, tolerance: float) -> None:
        self.tolerance = tolerance

    def relative_residual(
        self, x_in: np.ndarray, x_out: np.ndarray, pressure: float = 0.0
    ) -> float:
        """|x_out - x_in| / max(|x_out|, sqrt(m) * scale)."""
        scale = np.sqrt(x_out.size) * max(abs(float(pressure)), self.ABSOLUTE_FLOOR)
        reference = max(float(np.linalg.norm(x_out)), scale)
        return float(np.linalg.norm(x_out - x_in)) / reference

    def converged(self, relative_residual: float) -> bool:
        """True when the relative residual is at most the tolerance."""
        return relative_residual <= self.tolerance


STAGNATION_WINDOW = 8
"""A coupling iteration stagnates when its residual has not halved over this many
iterations; the acceleration then starts afresh (``Acceleration.restart``)."""

MAX_RESTARTS_PER_STEP = 2
"""Restarts of the acceleration within one step attempt before the step is rejected."""


class Restartable(Protocol):
    """What the stagnation rule needs of an acceleration (``coupling.accelerations``)."""

    name: str

    def restart(self) -> bool: ...


def stagnates(residuals: list[float]) -> bool:
    """Whether the last residual is not below half of the one STAGNATION_WINDOW back."""
    return (len(residuals) > STAGNATION_WINDOW
            and residuals[-1] > 0.5 * residuals[-1 - STAGNATION_WINDOW])


def restart_count(acceleration: Restartable, adaptations: list[str]) -> int:
    """How often ``acceleration`` was restarted in the attempt whose ``adaptations`` these are."""
    return sum(action.startswith(f"{acceleration.name} restarted") for action in adaptations)


def restart_if_stagnating(acceleration: Restartable, residuals: list[float], iteration: int,
                          residual: float, adaptations: list[str]) -> None:
    """Restart the acceleration (at most MAX_RESTARTS_PER_STEP times per attempt) when the
    residual has not halved over STAGNATION_WINDOW iterations; records the adaptation and
    clears ``residuals``."""
    if (restart_count(acceleration, adaptations) < MAX_RESTARTS_PER_STEP
            and stagnates(residuals) and acceleration.restart()):
        adaptations.append(
            f"{acceleration.name} restarted at coupling iteration {iteration} "
            f"(residual {residual:.2e}, not halved in {STAGNATION_WINDOW} iterations)")
        residuals.clear()

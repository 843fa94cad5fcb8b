"""Predictors: the first traction guess of a new time step.

The time loop keeps the predictor (it learns from the committed steps: ``commit``) and
hands its guess (``predict``) to the coupling scheme as the step's first iterate. Chosen by
``coupling.predictor`` (:class:`PredictorSettings`): the last committed traction, or its
linear or quadratic extrapolation in time through the last committed ones.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from inflatables.settings import setting

from .keys import part_settings

__all__ = [
    "PREDICTORS",
    "ConstantPredictor",
    "LinearPredictor",
    "PredictorSettings",
    "QuadraticPredictor",
    "make_predictor",
]


class ConstantPredictor:
    """First guess of a step: the last committed traction, T_{n+1}^0 = T_n."""

    name = "constant"

    def __init__(self, initial: np.ndarray) -> None:
        self._last = np.array(initial, dtype=float)

    def predict(self, dt: float) -> np.ndarray:
        return self._last.copy()

    def commit(self, traction: np.ndarray, dt: float) -> None:
        """Record the traction of an accepted step of size ``dt``."""
        self._last = np.array(traction, dtype=float)

    def state(self) -> dict[str, Any]:
        """The committed traction it predicts from (a run's checkpoint)."""
        return {"last": self._last}

    def restore(self, state: Mapping[str, Any]) -> None:
        self._last = np.array(state["last"], dtype=float)


class LinearPredictor:
    """First guess by linear extrapolation in time through the last two committed steps.

        T_{n+1}^0 = T_n + (dt_{n+1} / dt_n) (T_n - T_{n-1}),

    with the step sizes taken into account (after a halving or a doubling). Before two
    tractions are committed it is the constant predictor. Its error is O(dt^2) on a
    smooth traction history against O(dt) for the constant one, which is what the first
    coupling iteration of each step pays for.
    """

    name = "linear"

    def __init__(self, initial: np.ndarray) -> None:
        self._last = np.array(initial, dtype=float)
        self._previous: np.ndarray | None = None
        self._last_dt = 0.0

    def predict(self, dt: float) -> np.ndarray:
        if self._previous is None:
            return self._last.copy()
        return self._last + (dt / self._last_dt) * (self._last - self._previous)

    def commit(self, traction: np.ndarray, dt: float) -> None:
        """Record the traction of an accepted step of size ``dt``."""
        self._previous = self._last
        self._last = np.array(traction, dtype=float)
        self._last_dt = float(dt)

    def state(self) -> dict[str, Any]:
        """The last two committed tractions and the last step size (a run's checkpoint)."""
        return {"last": self._last, "previous": self._previous, "last_dt": self._last_dt}

    def restore(self, state: Mapping[str, Any]) -> None:
        self._last = np.array(state["last"], dtype=float)
        previous = state["previous"]
        self._previous = None if previous is None else np.array(previous, dtype=float)
        self._last_dt = float(state["last_dt"])


class QuadraticPredictor(LinearPredictor):
    """First guess by quadratic extrapolation in time through the last three committed steps.

    With the committed tractions T_{n-2}, T_{n-1}, T_n at the times -(h_1 + h_0), -h_0
    and 0 (h_0 the last step, h_1 the one before) the guess at dt is the value of their
    interpolating parabola (Lagrange form):

        T_{n+1}^0 = l_0 T_{n-2} + l_1 T_{n-1} + l_2 T_n,
        l_0 = dt (dt + h_0) / (h_1 (h_1 + h_0)),
        l_1 = -dt (dt + h_0 + h_1) / (h_0 h_1),
        l_2 = (dt + h_0) (dt + h_0 + h_1) / (h_0 (h_0 + h_1)),

    (l_0 + l_1 + l_2 = 1; with equal steps 3 T_n - 3 T_{n-1} + T_{n-2}). Before three
    tractions are committed it is the linear predictor. Its error is O(dt^3) on a smooth
    traction history: on the paper's case the first coupling iteration of 50 of the 1137
    steps converges, on w = 20 (dt = 0.065) of 658 in 2308 (to t = 150), against none
    with the linear guess (docs/design.md#performance).
    """

    name = "quadratic"

    def __init__(self, initial: np.ndarray) -> None:
        super().__init__(initial)
        self._older: np.ndarray | None = None
        self._previous_dt = 0.0

    def predict(self, dt: float) -> np.ndarray:
        if self._older is None:
            return super().predict(dt)
        h0, h1 = self._last_dt, self._previous_dt
        l0 = dt * (dt + h0) / (h1 * (h1 + h0))
        l1 = -dt * (dt + h0 + h1) / (h0 * h1)
        l2 = (dt + h0) * (dt + h0 + h1) / (h0 * (h0 + h1))
        return l0 * self._older + l1 * self._previous + l2 * self._last

    def commit(self, traction: np.ndarray, dt: float) -> None:
        """Record the traction of an accepted step of size ``dt``."""
        self._older = self._previous
        self._previous_dt = self._last_dt
        super().commit(traction, dt)

    def state(self) -> dict[str, Any]:
        """The last three committed tractions and the last two step sizes."""
        return {**super().state(), "older": self._older, "previous_dt": self._previous_dt}

    def restore(self, state: Mapping[str, Any]) -> None:
        super().restore(state)
        older = state.get("older")  # absent in the state of a linear predictor
        self._older = None if older is None else np.array(older, dtype=float)
        self._previous_dt = float(state.get("previous_dt", 0.0))


PREDICTORS: dict[str, type[ConstantPredictor | LinearPredictor]] = {
    "constant": ConstantPredictor, "linear": LinearPredictor, "quadratic": QuadraticPredictor}
"""Predictors by the name used in ``coupling.predictor``."""


@dataclass(frozen=True)
class PredictorSettings:
    """The predictor's key of ``[coupling]``."""

    predictor: str = setting(
        "quadratic", choices=tuple(PREDICTORS),
        doc="first traction guess of a step: the last one, or extrapolation (linear, "
            "quadratic) through the last committed ones")


def make_predictor(
    coupling: PredictorSettings | Mapping[str, Any], initial: np.ndarray
) -> ConstantPredictor | LinearPredictor:
    """Build the predictor named by ``coupling.predictor``.

    Parameters
    ----------
    coupling : PredictorSettings (or a typed ``[coupling]`` section), or a mapping of the
        section (a missing ``predictor`` takes its declared default; ValueError naming
        the key for an unknown one).
    initial : ndarray
        The traction at the initial time (flattened).
    """
    return PREDICTORS[part_settings(PredictorSettings, coupling).predictor](initial)

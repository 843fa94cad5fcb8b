"""The volume budget: the inflow schedule theta(t) and the target volume in closed form.

The coordinator owns the volume budget (docs/design.md#coupling). The paper's schedule (section 4),

    theta(t) = 1/t2 * { (1 - cos(pi t / t1)) / 2          0 < t <= t1
                      { 1                                  t1 < t <= t2
                      { (1 + cos(pi (t - t2) / t1)) / 2    t2 < t <= t1 + t2
                      { 0                                  t > t1 + t2,

integrates to one over time, so the injected area is ``injected * Theta(t)`` with
``Theta(t) = int_0^t theta``, also in closed form. The flux sent to the fluid for a
step is the step average ``(v(t + dt) - v(t)) / dt``, which is what the backward-Euler
wall velocities carry through the wall in that step.

The ``[inflow]`` keys are declared here (:class:`InflowSettings`), and a final volume given
as ``"circle+P%"`` is read here only (:func:`circle_margin`).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from inflatables.settings import build, setting
from structure_node.geometry import reference_curve

__all__ = ["InflowSchedule", "InflowSettings", "circle_margin", "contour_measures"]

_CIRCLE_PLUS = re.compile(r"^circle\+(\d+(?:\.\d*)?)%$")


def circle_margin(final_volume: str | float) -> float | None:
    """P of a final volume given as ``"circle+P%"``; None for a number or other text."""
    if not isinstance(final_volume, str):
        return None
    match = _CIRCLE_PLUS.match(final_volume)
    return None if match is None else float(match.group(1))


def _final_volume_ok(value: str | float) -> bool:
    if isinstance(value, str):
        return circle_margin(value) is not None
    return value > 0 and value < float("inf")


@dataclass(frozen=True)
class InflowSettings:
    """The ``[inflow]`` section: the schedule theta(t) and the final volume.

    ``t2 >= t1``, and a numeric final volume above the initial enclosed area of the
    geometry, are relations the scene checks (``coordinator.run.scene``).
    """

    t1: float = setting(100.0, low=0, low_open=True, doc="length of the ramps of theta(t)")
    t2: float = setting(200.0, low=0, low_open=True, accepted=">= t1",
                        doc="start of the ramp down of theta(t)")
    final_volume: str | float = setting(
        "circle+5%", predicate=_final_volume_ok, accepted="'circle+P%' or a positive number",
        doc="enclosed area at the end of the inflow")


def contour_measures(geometry: Mapping[str, Any]) -> tuple[float, float, float]:
    """Exact structure length, inlet length and enclosed area of the reference shape.

    The closed forms are the reference curve's (``structure_node.geometry``), e.g. for
    the pancake L = 2 w + (5/3) pi r, an inlet of length r.
    """
    curve = reference_curve(dict(geometry))
    inlet = float(np.linalg.norm(curve.hinges[1] - curve.hinges[0]))
    return float(curve.length), inlet, float(curve.exact_area)


class InflowSchedule:
    """Target enclosed area v(t) and inflow rate for a scene.

    Parameters
    ----------
    inflow : InflowSettings or mapping
        The scene's ``[inflow]`` section (t1, t2, final_volume); a mapping is checked here
        (ValueError naming the key).
    geometry : mapping
        The scene's ``[geometry]`` section, for ``final_volume = "circle+P%"``: the area
        of a circle whose circumference is (1 + P/100) times that of the initial closed
        contour (structure plus inlet), (1.05 (L + r))^2 / (4 pi) for the paper.
    initial_volume : float
        The discrete enclosed area of the initial structure (from ``initialize``). The
        injected area is ``final - initial_volume``, so the run ends exactly on the final
        volume whatever the discretisation of the initial shape.
    """

    def __init__(
        self, inflow: InflowSettings | Mapping[str, Any], geometry: Mapping[str, Any],
        initial_volume: float
    ) -> None:
        if not isinstance(inflow, InflowSettings):
            inflow = build(InflowSettings, "inflow", inflow)
        self.t1 = inflow.t1
        self.t2 = inflow.t2
        self.initial_volume = float(initial_volume)
        final = inflow.final_volume
        percent = circle_margin(final)
        if percent is not None:
            length, inlet, _ = contour_measures(geometry)
            final = ((1 + percent / 100) * (length + inlet)) ** 2 / (4 * math.pi)
        self.final_volume = float(final)
        self.injected_volume = self.final_volume - self.initial_volume

    def required_stretch(self, geometry: Mapping[str, Any]) -> float:
        """The smallest mean stretch nu of the membrane that can enclose the final volume:
        a closed contour of area V is at least 2 sqrt(pi V) long (the circle's), of which
        the inlet chord r_in is not membrane, so nu >= (2 sqrt(pi V) - r_in) / L."""
        length, inlet, _ = contour_measures(geometry)
        return (2.0 * math.sqrt(math.pi * self.final_volume) - inlet) / length

    def theta(self, t: float | np.ndarray) -> float | np.ndarray:
        """Normalised inflow rate theta(t); its integral over all time is one."""
        t1, t2 = self.t1, self.t2
        t = np.asarray(t, dtype=float)
        rate = np.select(
            [t <= 0, t <= t1, t <= t2, t <= t1 + t2],
            [0.0, (1 - np.cos(np.pi * t / t1)) / 2, 1.0, (1 + np.cos(np.pi * (t - t2) / t1)) / 2],
            0.0,
        )
        return rate / t2 if rate.ndim else float(rate) / t2

    def _ramp_up(self, t: float | np.ndarray) -> float | np.ndarray:
        """t2 Theta(t) for 0 < t <= t1."""
        return (t - self.t1 / np.pi * np.sin(np.pi * t / self.t1)) / 2

    def _ramp_down(self, t: float | np.ndarray) -> float | np.ndarray:
        """t2 Theta(t) for t2 < t <= t1 + t2."""
        t1, tail = self.t1, t - self.t2
        return self.t2 - t1 / 2 + (tail + t1 / np.pi * np.sin(np.pi * tail / t1)) / 2

    def cumulative(self, t: float | np.ndarray) -> float | np.ndarray:
        """Theta(t) = integral of theta from 0 to t, in closed form (0 -> 1).

        A scalar t (the time loop's, several per step) is evaluated on its own piece only;
        an array with ``np.select`` over all pieces."""
        t1, t2 = self.t1, self.t2
        if np.ndim(t) == 0:
            t = float(t)
            if t <= 0:
                return 0.0
            if t <= t1:
                return float(self._ramp_up(t)) / t2
            if t <= t2:
                return (t - t1 / 2) / t2
            if t <= t1 + t2:
                return float(self._ramp_down(t)) / t2
            return 1.0
        t = np.asarray(t, dtype=float)
        area = np.select(
            [t <= 0, t <= t1, t <= t2, t <= t1 + t2],
            [0.0, self._ramp_up(t), t - t1 / 2, self._ramp_down(t)],
            t2,
        )
        return area / t2

    def volume(self, t: float | np.ndarray) -> float | np.ndarray:
        """Target enclosed area v(t) = initial_volume + injected_volume * Theta(t)."""
        return self.initial_volume + self.injected_volume * self.cumulative(t)

    def flux(self, t: float, dt: float) -> float:
        """Step-average inflow rate (v(t + dt) - v(t)) / dt, area per time into the enclosure."""
        return (self.volume(t + dt) - self.volume(t)) / dt

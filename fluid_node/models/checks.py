"""The checks of what a fluid model is given in a step, and :class:`StepRejected`.

StepRejected (a ValueError) is the error of per-step data that a smaller time step may
cure: the fluid component answers it with a ``discard`` (docs/design.md#components).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["StepRejected", "NOT_FINITE", "nodal_array", "evaluation_points", "inflow_flux",
           "relative_to"]


class StepRejected(ValueError):
    """Per-step data a smaller time step can cure (an FMI ``discard``, docs/design.md#components).

    Non-finite or invalid (self-intersecting, clockwise, ...) interface geometry,
    incompatible boundary flux, non-finite solver results.
    """


NOT_FINITE = "{name} must be finite (found NaN or inf)"
"""The message of a StepRejected (ValueError for points) for an array with a NaN or inf."""


def nodal_array(value: Any, name: str, shape: tuple[int, ...] | None = None,
                 finite: bool = True) -> np.ndarray:
    """``value`` as a float (n, 2) array (of ``shape`` if given; ValueError otherwise),
    checked to be finite (StepRejected, :data:`NOT_FINITE`) unless ``finite`` is False
    (the caller checks)."""
    array = np.asarray(value, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(f"{name} must have shape (n, 2), got {array.shape}")
    if shape is not None and array.shape != shape:
        raise ValueError(f"{name} must have the shape of the nodes {shape}, got {array.shape}")
    if finite and not np.isfinite(array).all():
        raise StepRejected(NOT_FINITE.format(name=name))
    return array


def evaluation_points(points: Any) -> np.ndarray:
    """Evaluation points as a finite (m, 2) float array (ValueError otherwise)."""
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(f"points must have shape (m, 2), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(NOT_FINITE.format(name="points"))
    return array


def inflow_flux(inflow: dict[str, Any]) -> float:
    """Q of ``inflow`` = {"flux": Q}, a finite number (ValueError naming what is wrong)."""
    if not isinstance(inflow, dict):
        raise ValueError(
            "inflow must be a dict with the key 'flux' (area per time), got "
            f"{type(inflow).__name__}"
        )
    if "flux" not in inflow:
        raise ValueError(
            f"inflow lacks the key 'flux' (area per time into the enclosure); got keys "
            f"{sorted(map(str, inflow))}"
        )
    flux = inflow["flux"]
    if isinstance(flux, bool) or not isinstance(flux, (int, float, np.floating)):
        raise ValueError(f"inflow key 'flux' must be a finite number, got {flux!r}")
    if not math.isfinite(flux):
        raise ValueError(f"inflow key 'flux' must be finite, got {flux!r}")
    return float(flux)


def relative_to(mismatch: float, scale: float) -> float:
    """|mismatch| / scale, 0 when the scale is 0 (a fluid at rest)."""
    return 0.0 if scale == 0.0 else abs(mismatch) / scale

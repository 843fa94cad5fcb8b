"""The checks of what a fluid model is given in a step, and :class:`StepRejected`.

StepRejected (a ValueError) is the error of per-step data that a smaller time step may
cure: the fluid component answers it with a ``discard`` (docs/design.md#components).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["StepRejected", "NOT_FINITE", "nodal_array", "evaluation_points", "inflow_flux",
           "relative_to", "closest_panels", "check_minimum_gap"]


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


def _point_segment_distances(points: np.ndarray, start: np.ndarray, end: np.ndarray
                             ) -> np.ndarray:
    """|p - a - t (b - a)| with t = clip((p - a) . (b - a) / |b - a|^2, 0, 1), rowwise."""
    edge = end - start
    along = np.einsum("ij,ij->i", points - start, edge) / np.maximum(
        np.einsum("ij,ij->i", edge, edge), np.finfo(float).tiny)
    return np.hypot(*(points - start - np.clip(along, 0.0, 1.0)[:, None] * edge).T)


def closest_panels(nodes: np.ndarray, minimum_gap: float) -> tuple[int, int, float] | None:
    """The closest pair of panels of the closed polygon ``nodes`` (n, 2) that are less than
    ``minimum_gap`` apart without being neighbours, as (i, j, distance) with i < j (panel k
    from node k to node k + 1 mod n), or None when there is none.

    Neighbours: panels less than pi/2 minimum_gap apart along the polygon (the shorter way
    round, from the end of one to the start of the other; adjacent panels are 0 apart). A
    smooth curve brings its own points within a distance d only across a fold, which is at
    least pi d / 2 long, so the rule excludes a curve's tight bends (the hinge refinement,
    a fold's crease) and keeps every contact. The distance of two segments that do not
    cross is the least of the four distances of an end point to the other segment (the
    polygon is simple: checked before). Candidates: pairs of panel midpoints within
    (largest panel + minimum_gap) of each other (scipy's cKDTree), the only ones that can
    be closer than minimum_gap.
    """
    from scipy.spatial import cKDTree

    start = np.asarray(nodes, dtype=np.float64)
    end = np.roll(start, -1, axis=0)
    lengths = np.hypot(*(end - start).T)
    reach = float(lengths.max()) + minimum_gap
    pairs = cKDTree(0.5 * (start + end)).query_pairs(reach, output_type="ndarray")
    if not len(pairs):
        return None
    i, j = np.sort(pairs, axis=1).T
    along = np.concatenate([[0.0], np.cumsum(lengths)])
    between = np.minimum(along[j] - along[i + 1], along[-1] - along[j + 1] + along[i])
    apart = between >= 0.5 * np.pi * minimum_gap
    i, j = i[apart], j[apart]
    distance = np.min([_point_segment_distances(start[i], start[j], end[j]),
                       _point_segment_distances(end[i], start[j], end[j]),
                       _point_segment_distances(start[j], start[i], end[i]),
                       _point_segment_distances(end[j], start[i], end[i])], axis=0)
    if not len(distance) or distance.min() >= minimum_gap:
        return None
    closest = int(np.argmin(distance))
    return int(i[closest]), int(j[closest]), float(distance[closest])


def check_minimum_gap(nodes: np.ndarray, minimum_gap: float, name: str) -> None:
    """StepRejected when two non-adjacent panels of the closed polygon ``nodes`` (named
    ``name``) are closer than ``minimum_gap`` (:func:`closest_panels`); 0 checks nothing.

    The minimum gap is the one the structure's contact keeps between non-neighbouring
    parts of the membrane (a stated fraction of ``contact.dhat``), so that the fluid never
    solves on walls closer than the contact allows (``FluidModel.minimum_gap``).
    """
    if minimum_gap <= 0.0:
        return
    found = closest_panels(nodes, minimum_gap)
    if found is not None:
        first, second, distance = found
        raise StepRejected(
            f"{name}: panels {first} and {second} are {distance:.3e} apart, closer than the "
            f"minimum gap {minimum_gap:g} (the contact's)")

"""Straight panels of a closed counter-clockwise polygon.

Panel ``j`` runs from node ``P[j]`` to node ``P[(j + 1) % n]``. For a
counter-clockwise contour the outward normal of the enclosed region is the unit
tangent turned clockwise, ``n = (t_y, -t_x)``.

The nodal frame (used for nodal tractions) is the tangent of the parabola
through three consecutive nodes, parametrised by chord length,

    t_i ~ (h_{i-1} t_i^panel + h_i t_{i-1}^panel) / (h_{i-1} + h_i),

normalised, with ``n_i = (t_i,y, -t_i,x)``. On smooth contours it approximates
the curve's tangent to second order in the panel length, also for graded
panels.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import NoReturn

import numpy as np

__all__ = ["Panels", "validate_polygon", "raise_defect", "previous", "following",
           "COLLINEAR_TOLERANCE", "REPEATED_TOLERANCE"]

COLLINEAR_TOLERANCE = 1e-13
"""The polygon check treats orientations |cross| < COLLINEAR_TOLERANCE * diameter^2 as
collinear (the diameter of the polygon's bounding box)."""

REPEATED_TOLERANCE = 1e-14
"""A panel shorter than REPEATED_TOLERANCE * diameter joins two repeated points."""


def previous(values: np.ndarray) -> np.ndarray:
    """``values`` shifted by one along axis 0, cyclic: row i holds row i - 1 (np.roll by 1)."""
    return np.concatenate((values[-1:], values[:-1]))


def following(values: np.ndarray) -> np.ndarray:
    """``values`` shifted by one along axis 0, cyclic: row i holds row i + 1 (np.roll by -1)."""
    return np.concatenate((values[1:], values[:1]))


def _read_only(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class Panels:
    """Geometry of the straight panels of a closed counter-clockwise polygon.

    Attributes
    ----------
    nodes : (n, 2) polygon vertices, counter-clockwise.
    lengths : (n,) panel lengths ``h_j = |P[j+1] - P[j]|``.
    tangents : (n, 2) unit panel tangents.
    normals : (n, 2) unit outward panel normals.
    """

    nodes: np.ndarray
    lengths: np.ndarray
    tangents: np.ndarray
    normals: np.ndarray

    @classmethod
    def from_polygon(cls, polygon: np.ndarray, name: str = "polygon") -> Panels:
        """Validate ``polygon`` (see :func:`validate_polygon`) and build its panels.

        The derived arrays below come with them, from the same compiled pass
        (:func:`fluid_node.kernels.polygon.checked_frame`, the same bits as their numpy
        formulas, which serve panels built from their arrays directly)."""
        frame = _frame(polygon, name)
        return cls.from_frame(frame[0], *frame[2:])

    @classmethod
    def from_frame(cls, nodes: np.ndarray, lengths: np.ndarray, tangents: np.ndarray,
                   normals: np.ndarray, node_weights: np.ndarray, normal_weights: np.ndarray,
                   node_tangents: np.ndarray, node_normals: np.ndarray) -> Panels:
        """The panels of a polygon already validated, with the derived arrays given
        (those of :func:`fluid_node.kernels.polygon.checked_frame`, which must be the
        values of their formulas below: they are taken as they are)."""
        panels = cls(nodes, lengths, tangents, normals)
        panels.__dict__.update(  # the cached_property values (the class is frozen)
            node_weights=_read_only(node_weights), normal_weights=_read_only(normal_weights),
            node_tangents=_read_only(node_tangents), node_normals=_read_only(node_normals))
        return panels

    @property
    def n(self) -> int:
        """Number of nodes (= number of panels)."""
        return self.nodes.shape[0]

    @property
    def perimeter(self) -> float:
        """Total length of the contour."""
        return float(self.lengths.sum())

    # The derived arrays below are computed once per Panels and returned read-only
    # (copy them to modify).
    @cached_property
    def node_weights(self) -> np.ndarray:
        """(n,) P1 integration weights: integral of f = sum_i w_i f_i, w_i = (h_{i-1} + h_i)/2."""
        return _read_only(0.5 * (self.lengths + previous(self.lengths)))

    @cached_property
    def normal_weights(self) -> np.ndarray:
        """(n, 2) weights m_i of the P1 normal flux: integral of f . n = sum_i m_i . f_i.

        With f piecewise linear and n constant per panel,
        m_i = (h_{i-1} n_{i-1} + h_i n_i) / 2.
        """
        weighted = self.lengths[:, None] * self.normals
        return _read_only(0.5 * (weighted + previous(weighted)))

    @cached_property
    def node_tangents(self) -> np.ndarray:
        """(n, 2) unit nodal tangents (second-order parabola tangents, module docstring)."""
        h_prev = previous(self.lengths)[:, None]
        h_next = self.lengths[:, None]
        t = h_prev * self.tangents + h_next * previous(self.tangents)
        return _read_only(t / np.hypot(t[:, 0], t[:, 1])[:, None])

    @cached_property
    def node_normals(self) -> np.ndarray:
        """(n, 2) unit outward nodal normals, the nodal tangents turned clockwise."""
        return _read_only(_turned(self.node_tangents))

    @property
    def corner_angles(self) -> np.ndarray:
        """(n,) interior angle at each node in (0, 2 pi): pi on a straight part."""
        t_in = previous(self.tangents)
        t_out = self.tangents
        cross = t_in[:, 0] * t_out[:, 1] - t_in[:, 1] * t_out[:, 0]
        dot = np.einsum("ij,ij->i", t_in, t_out)
        return np.pi - np.arctan2(cross, dot)

    def normal_flux(self, velocity: np.ndarray) -> float:
        """Outward flux of the P1 velocity field: sum_i m_i . V_i (exact for P1 data)."""
        return float(np.einsum("ij,ij->", self.normal_weights, velocity))

    def absolute_normal_flux(self, velocity: np.ndarray) -> float:
        """Integral of |V . n| with the trapezoid rule per panel (a size of the normal motion)."""
        start = np.einsum("ij,ij->i", velocity, self.normals)
        end = np.einsum("ij,ij->i", following(velocity), self.normals)
        return float(0.5 * np.sum(self.lengths * (np.abs(start) + np.abs(end))))


def _turned(tangents: np.ndarray) -> np.ndarray:
    """The unit vectors ``tangents`` (n, 2) turned clockwise: (t_y, -t_x)."""
    return np.column_stack((tangents[:, 1], -tangents[:, 0]))


def validate_polygon(polygon: np.ndarray, name: str = "polygon") -> np.ndarray:
    """Check that ``polygon`` is a simple closed counter-clockwise polygon.

    Parameters
    ----------
    polygon : array_like, shape (n, 2), n >= 3
        Vertices; the closing panel from the last vertex back to the first is implied.
    name : str
        Argument name used in error messages.

    Returns
    -------
    (n, 2) float64 array of the vertices.

    Raises
    ------
    ValueError
        Wrong shape, non-finite values, repeated points, clockwise orientation or
        self-intersection; the message names ``name`` and the problem.
    """
    return _validated(polygon, name)[0]


def _validated(polygon: np.ndarray, name: str):
    """:func:`validate_polygon`, also returning the panels' edges, lengths and unit tangents."""
    return _frame(polygon, name)[:4]


def _frame(polygon: np.ndarray, name: str):
    """:func:`validate_polygon` and the panels of the polygon: nodes, edges, lengths,
    tangents, normals, node_weights, normal_weights, node_tangents, node_normals
    (:func:`fluid_node.kernels.polygon.checked_frame`; numba is imported on the first call)."""
    from .kernels.polygon import TOO_FEW, checked_frame

    nodes = np.asarray(polygon, dtype=np.float64)
    if nodes.ndim != 2 or nodes.shape[1] != 2:
        raise_defect(TOO_FEW, -1, -1, 0.0, nodes, name)
    nodes = np.ascontiguousarray(nodes)
    defect, first, second, area, *arrays = checked_frame(nodes, REPEATED_TOLERANCE,
                                                         COLLINEAR_TOLERANCE)
    if defect:
        raise_defect(defect, first, second, area, nodes, name)
    return (nodes, *arrays)


def raise_defect(defect: int, first: int, second: int, area: float, nodes: np.ndarray,
                 name: str) -> NoReturn:
    """Raise the ValueError of the ``defect`` that
    :func:`fluid_node.kernels.polygon.checked_frame` found in the polygon ``nodes``
    (its code, nodes or panels and signed area), naming the polygon ``name``.

    The tests, in the order of the codes: shape (n, 2) with n >= 3; finite coordinates;
    no repeated points (a panel shorter than ``REPEATED_TOLERANCE`` times the diameter of the
    bounding box); no node where the panel directions reverse (|cross| < 1e-12, dot <
    0); no two non-adjacent panels whose bounding boxes (widened by sqrt(tol)) overlap
    and whose segments intersect by orientations that count as zero within tol =
    ``COLLINEAR_TOLERANCE`` diameter^2, collinear end points touching the other segment included
    (:func:`fluid_node.kernels.polygon.first_defect`: the first such node, then the first
    pair); counter-clockwise orientation (signed area > 0).
    """
    from .kernels import polygon as codes

    if defect == codes.TOO_FEW:
        problem = f"must have shape (n, 2) with n >= 3, got {nodes.shape}"
    elif defect == codes.NOT_FINITE:
        problem = f"must be finite (NaN or inf at node {first})"
    elif defect == codes.REPEATED:
        problem = f"has repeated points (nodes {first} and {(first + 1) % len(nodes)} coincide)"
    elif defect == codes.DOUBLES_BACK:
        problem = f"is self-intersecting (it doubles back at node {first})"
    elif defect == codes.PANELS_MEET:
        problem = (f"is self-intersecting (panels {first} and {second} meet); a simple closed "
                   "polygon is required")
    else:
        problem = f"must be counter-clockwise (signed area > 0), got area {area:.3e}"
    raise ValueError(f"{name} {problem}")

"""Reference curves of the structure: the `pancake` and the `arc` (docs/design.md#pancake),
the `folded` pancake and a user's `curve` (docs/design.md#geometry-kinds; their
constructions are in :func:`folded_curve` and ``structure_node/fitted_curve.py``).

All curves run from the lower hinge counter-clockwise to the upper hinge; the fixed
straight inlet chord from the upper hinge back to the lower hinge closes the contour.
Every curve is parametrised by its exact arc length s in [0, L], so that the reference
configuration is unstretched (|D chi| = 1) and the initial Hermite dofs (positions and
arc-length derivatives, i.e. unit tangents) are taken from the exact curve.

Pancake (half-thickness r, straight length w): a stadium with bottom edge y = -r and top
edge y = +r on 0 <= x <= w, a semicircle of radius r around (w, 0) on the right, and on
the left the arc of the circle of radius r around the origin that is cut by the inlet
chord x = -r sqrt(3)/2. The hinges are (-r sqrt(3)/2, -+r/2). Pieces in the order of s::

    lower left arc   length pi r / 3   angle 7 pi / 6 -> 3 pi / 2 around (0, 0)
    bottom edge      length w          (0, -r) -> (w, -r)
    right semicircle length pi r       angle -pi / 2 -> pi / 2 around (w, 0)
    top edge         length w          (w, r) -> (0, r)
    upper left arc   length pi r / 3   angle pi / 2 -> 5 pi / 6 around (0, 0)

    L = 2 w + (5/3) pi r,
    area = 2 r w + pi r^2 / 2 + pi r^2 / 2 - (r^2 / 2) (pi / 3 - sin(pi / 3)).

Arc (circle of radius R around the origin, inlet chord of length c on its left): with the
half-angle alpha = arcsin(c / (2 R)) the hinges are R (cos(pi +- alpha), sin(pi +- alpha))
and the structure is the major arc from angle pi + alpha to 3 pi - alpha::

    L = R (2 pi - 2 alpha),   area = pi R^2 - (R^2 / 2) (2 alpha - sin(2 alpha)).

Element grading (pancake only; the arc has uniform curvature and uniform elements): the
nodes equidistribute the mesh density

    m(s) = 1 + g sum_k sech^2((s - c_k) / l_k),

with the centres c_k = 0, L/2, L of the curved ends (the left arc at both hinges, the
right semicircle in the middle) and widths l_k = pi r / 3, pi r / 2, pi r / 3 (the arc
length of the curved piece on each side of the centre). The node s_i solves
G(s_i) = (i / N) G(L) with the closed-form primitive
G(s) = s + g sum_k l_k (tanh((s - c_k) / l_k) + tanh(c_k / l_k)). Element lengths vary
smoothly; where m is largest they are about 1 + g times smaller than on the straight
edges. g = 0 gives uniform elements.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from inflatables.settings import build
from structure_node.config import GeometrySettings
from structure_node.fitted_curve import ArcLengthSpline
from structure_node.points_file import read_points

__all__ = [
    "ReferenceCurve",
    "FOLD_ELEMENTS",
    "arc_curve",
    "fitted_curve",
    "folded_curve",
    "graded_parameters",
    "pancake_curve",
    "reference_curve",
    "refined_at_hinges",
]


FOLD_ELEMENTS = 4
"""Fewest elements on a semicircle of the folded pancake (a quarter turn each at most)."""


@dataclass(frozen=True)
class ReferenceCurve:
    """An exact reference curve parametrised by arc length.

    Attributes
    ----------
    kind : str
        ``"pancake"``, ``"arc"``, ``"folded"`` or ``"curve"`` (geometry.kind).
    length : float
        Exact length L of the structure (hinge to hinge).
    exact_area : float
        Exact area enclosed by the curve and the inlet chord.
    node_parameters : ndarray, shape (n_nodes,)
        Arc-length parameters s_i of the element end points, s_0 = 0, s_N = L.
    hinges : ndarray, shape (2, 2)
        Lower and upper hinge (first and last point of the structure).
    """

    kind: str
    length: float
    exact_area: float
    node_parameters: np.ndarray
    hinges: np.ndarray
    _position: Callable[[np.ndarray], np.ndarray]
    _tangent: Callable[[np.ndarray], np.ndarray]

    def positions(self, s: np.ndarray) -> np.ndarray:
        """Exact points chi(s), shape (len(s), 2)."""
        return self._position(np.asarray(s, dtype=float))

    def tangents(self, s: np.ndarray) -> np.ndarray:
        """Exact unit tangents D chi(s) (arc-length derivative), shape (len(s), 2)."""
        return self._tangent(np.asarray(s, dtype=float))

    @property
    def elements(self) -> int:
        """Number of elements N (n_nodes - 1)."""
        return len(self.node_parameters) - 1

    def initial_dofs(self) -> np.ndarray:
        """Hermite dofs [x, y, Dx_x, Dx_y] per node from the exact curve, shape (n_nodes, 4)."""
        s = self.node_parameters
        dofs = np.hstack([self.positions(s), self.tangents(s)])
        dofs[0, :2] = self.hinges[0]
        dofs[-1, :2] = self.hinges[1]
        return dofs


def graded_parameters(
    length: float,
    elements: int,
    grading: float,
    centres: np.ndarray,
    widths: np.ndarray,
    joins: np.ndarray | None = None,
    least: np.ndarray | None = None,
) -> np.ndarray:
    """Node parameters equidistributing m(s) = 1 + g sum_k sech^2((s - c_k)/l_k).

    Without joins the nodes solve G(s_i) = (i / N) G(L). With joins b_1 < ... < b_J
    (where the curvature of the curve jumps; placed symmetrically about the middle of
    the curve, as the pancake's are) the N elements are first allotted to the J + 1
    pieces in proportion to G(b_{k+1}) - G(b_k), rounded in mirrored pairs with the
    middle piece taking the rest, and each piece equidistributes G on its own. Every
    join is then a node, so no element straddles a curvature jump (which would cost the
    initial Hermite curve an O(1) strain error in that element instead of O(h^4)). A
    mesh too coarse to give every piece an element ignores the joins.

    With ``least`` (the fewest elements of each of the J + 1 pieces; joins need not be
    symmetric then, as the folded pancake's are not) every piece first gets its least
    count and the other elements go to the pieces by the largest remainder of their share
    of G beyond it; a mesh with fewer elements than the least counts sum to ignores the
    joins.

    Parameters
    ----------
    length : float
        Curve length L.
    elements : int
        Number of elements N.
    grading : float
        g >= 0; 0 gives uniform nodes (uniform within each piece with joins).
    centres, widths : ndarray
        Centres c_k and widths l_k of the refined zones.
    joins : ndarray, optional
        Interior parameters where pieces of the curve meet.
    least : ndarray of int, optional
        Fewest elements per piece (len(joins) + 1 of them), for asymmetric joins.

    Returns
    -------
    ndarray, shape (N + 1,)
        Increasing parameters with s_0 = 0 and s_N = L exactly, and the joins exactly.
    """
    centres = np.asarray(centres, dtype=float)
    widths = np.asarray(widths, dtype=float)

    def primitive(s: np.ndarray) -> np.ndarray:
        zones = np.tanh((s[:, None] - centres) / widths) + np.tanh(centres / widths)
        return s + grading * (widths * zones).sum(axis=1)

    ends = np.concatenate([[0.0], np.zeros(0) if joins is None else joins, [length]])
    measure = primitive(ends)
    if least is None:
        half = (len(ends) - 1) // 2
        counts = np.maximum(np.rint(elements * np.diff(measure)[:half] / measure[-1]), 1)
        while half and elements - 2 * counts.sum() < 1 and counts.max() > 1:
            counts[np.argmax(counts)] -= 1  # the middle piece needs an element too
        counts = np.concatenate([counts, [elements - 2 * counts.sum()],
                                 counts[::-1]]).astype(int)
        if len(ends) % 2 == 1:  # an even number of pieces has no middle piece
            counts = np.delete(counts, half)
    else:
        counts = _allotted(np.diff(measure), elements, np.asarray(least, dtype=int))
    if counts.sum() != elements or not (counts > 0).all():
        ends, measure, counts = ends[[0, -1]], measure[[0, -1]], np.array([elements])
    piece = np.repeat(np.arange(len(counts)), counts)
    first = np.repeat(np.cumsum(counts) - counts, counts)
    fraction = (np.arange(elements) - first) / counts[piece]
    goal = np.append(measure[piece] + fraction * np.diff(measure)[piece], measure[-1])
    lower = np.repeat(ends[:-1], counts)
    upper = np.repeat(ends[1:], counts)
    s = ends[piece].copy()
    interior = fraction > 0
    if grading == 0.0:
        s[interior] = goal[:-1][interior]
    else:
        lower, upper, target = lower[interior], upper[interior], goal[:-1][interior]
        # G is strictly increasing (G' = m >= 1): bisection to machine precision.
        for _ in range(64):
            middle = 0.5 * (lower + upper)
            below = primitive(middle) < target
            lower = np.where(below, middle, lower)
            upper = np.where(below, upper, middle)
        s[interior] = 0.5 * (lower + upper)
    return np.append(s, length)


def _allotted(measures: np.ndarray, elements: int, least: np.ndarray) -> np.ndarray:
    """Elements per piece: ``least`` each, the rest by the largest remainder of the shares
    elements * measure / total beyond them (zeros when the least counts exceed elements)."""
    spare = elements - least.sum()
    if spare < 0:
        return np.zeros_like(least)
    share = np.maximum(elements * measures / measures.sum() - least, 0.0)
    share *= spare / share.sum() if share.sum() > 0 else 0.0
    counts = least + np.floor(share).astype(int)
    order = np.argsort(-(share - np.floor(share)), kind="stable")
    counts[order[: elements - counts.sum()]] += 1
    return counts


def refined_at_hinges(nodes: np.ndarray, levels: int) -> np.ndarray:
    """Split the element at each hinge geometrically: nodes added at s_1 / 2^j and
    L - (L - s_{N-1}) / 2^j, j = 1..levels, so the hinge element becomes levels + 1
    elements of lengths h/2^levels, h/2^levels, h/2^(levels-1), ..., h/2.

    Why: the fluid's traction is singular at the hinges (the corners where the moving
    inlet meets the fixed membrane), and the fluid sees the membrane through its
    element end points; docs/design.md#hinges.
    """
    if levels == 0:
        return nodes
    halves = 0.5 ** np.arange(levels, 0, -1)
    lower = nodes[0] + (nodes[1] - nodes[0]) * halves
    upper = nodes[-1] - (nodes[-1] - nodes[-2]) * halves[::-1]
    return np.concatenate(([nodes[0]], lower, nodes[1:-1], upper, [nodes[-1]]))


def pancake_curve(
    r: float, w: float, elements: int, grading: float = 0.0, nodes_at_joins: bool = True,
    hinge_refinement: int = 0,
) -> ReferenceCurve:
    """The pancake of docs/design.md#pancake (see the module docstring for the pieces).

    ``nodes_at_joins`` puts element nodes on the four points where the arcs meet the
    straight edges (see :func:`graded_parameters`); ``hinge_refinement`` splits the
    elements at the hinges (:func:`refined_at_hinges`), so the mesh has
    elements + 2 hinge_refinement elements.
    """
    root3 = np.sqrt(3.0)
    arc = np.pi * r / 3.0
    breaks = np.array([arc, arc + w, arc + w + np.pi * r, arc + 2.0 * w + np.pi * r])
    length = 2.0 * w + 5.0 * np.pi * r / 3.0
    area = 2.0 * r * w + np.pi * r**2 - 0.5 * r**2 * (np.pi / 3.0 - np.sin(np.pi / 3.0))

    def angle_and_piece(s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        piece = np.searchsorted(breaks, s, side="right")
        angle = np.select(
            [piece == 0, piece == 2, piece == 4],
            [
                7.0 * np.pi / 6.0 + s / r,
                -0.5 * np.pi + (s - breaks[1]) / r,
                0.5 * np.pi + (s - breaks[3]) / r,
            ],
            0.0,
        )
        return angle, piece

    def position(s: np.ndarray) -> np.ndarray:
        angle, piece = angle_and_piece(s)
        x = np.select(
            [piece == 1, piece == 2, piece == 3],
            [s - arc, w + r * np.cos(angle), w - (s - breaks[2])],
            r * np.cos(angle),
        )
        y = np.select([piece == 1, piece == 3], [-r + 0.0 * s, r + 0.0 * s], r * np.sin(angle))
        return np.stack([x, y], axis=-1)

    def tangent(s: np.ndarray) -> np.ndarray:
        angle, piece = angle_and_piece(s)
        tx = np.select([piece == 1, piece == 3], [1.0 + 0.0 * s, -1.0 + 0.0 * s], -np.sin(angle))
        ty = np.select([(piece == 1) | (piece == 3)], [0.0 * s], np.cos(angle))
        return np.stack([tx, ty], axis=-1)

    nodes = graded_parameters(
        length,
        elements,
        grading,
        centres=np.array([0.0, 0.5 * length, length]),
        widths=np.array([arc, 0.5 * np.pi * r, arc]),
        joins=breaks if nodes_at_joins and w > 0 else None,
    )
    nodes = refined_at_hinges(nodes, hinge_refinement)
    hinges = np.array([[-0.5 * root3 * r, -0.5 * r], [-0.5 * root3 * r, 0.5 * r]])
    return ReferenceCurve("pancake", length, area, nodes, hinges, position, tangent)


def _lines_and_arcs(start: np.ndarray, heading: float, lengths: np.ndarray,
                    curvatures: np.ndarray) -> tuple[np.ndarray, Callable, Callable]:
    """A curve of straight pieces (curvature 0) and circular arcs (signed curvature k,
    > 0 turning left) joined with a continuous tangent, from ``start`` at the angle
    ``heading``: piece j starts at s = b_j with the point p_j and the angle theta_j, and

        theta(s) = theta_j + k_j (s - b_j),
        chi(s) = p_j + ((sin theta - sin theta_j) / k_j, (cos theta_j - cos theta) / k_j)
                 (k_j != 0),   p_j + (s - b_j) (cos theta_j, sin theta_j)  (k_j = 0).

    Returns the interior joins b_1 .. b_J and the position and unit-tangent functions.
    """
    breaks = np.concatenate([[0.0], np.cumsum(lengths)])
    angles = heading + np.concatenate([[0.0], np.cumsum(curvatures * lengths)])
    turning = curvatures != 0.0
    radii = np.divide(1.0, curvatures, out=np.zeros_like(curvatures), where=turning)
    steps = np.where(
        turning[:, None],
        radii[:, None] * np.stack([np.sin(angles[1:]) - np.sin(angles[:-1]),
                                   np.cos(angles[:-1]) - np.cos(angles[1:])], axis=-1),
        lengths[:, None] * np.stack([np.cos(angles[:-1]), np.sin(angles[:-1])], axis=-1))
    corners = start + np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])

    def local(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        piece = np.clip(np.searchsorted(breaks, s, side="right") - 1, 0, len(lengths) - 1)
        along = s - breaks[piece]
        return piece, along, angles[piece] + curvatures[piece] * along

    def position(s: np.ndarray) -> np.ndarray:
        piece, along, angle = local(s)
        first, radius = angles[piece], radii[piece]
        arc = radius[:, None] * np.stack([np.sin(angle) - np.sin(first),
                                          np.cos(first) - np.cos(angle)], axis=-1)
        line = along[:, None] * np.stack([np.cos(first), np.sin(first)], axis=-1)
        return corners[piece] + np.where(turning[piece][:, None], arc, line)

    def tangent(s: np.ndarray) -> np.ndarray:
        angle = local(s)[2]
        return np.stack([np.cos(angle), np.sin(angle)], axis=-1)

    return breaks[1:-1], position, tangent


def folded_curve(
    r: float, w: float, folds: int, layer_gap: float, elements: int, grading: float = 0.0,
    nodes_at_joins: bool = True, hinge_refinement: int = 0,
) -> ReferenceCurve:
    """The pancake's tube folded ``folds`` times (docs/design.md#geometry-kinds).

    The tube of half-thickness r runs along a centre line of length w: folds + 1 straight
    layers of length a = (w - folds pi rho) / (folds + 1) joined by semicircles of radius
    rho = r + layer_gap / 2, turning left, right, left, ... (a Z for two folds), so layer
    j (j = 0..folds) lies along y = j (2 r + layer_gap) and consecutive layers' walls are
    layer_gap apart. The membrane is the pancake's: the lower left arc, the tube's right
    wall (offset r to the right of the centre line) to the far end, the end semicircle of
    radius r, the left wall back and the upper left arc; the inlet and the hinges are the
    pancake's. At a fold turning d = +-1 the right wall turns with radius rho + d r and the
    left wall back with rho - d r (the inner of the two is layer_gap / 2). Since the two
    walls of each fold together are as long as twice its centre line, and the tube's area
    is 2 r times its centre-line length, length and area are the flat pancake's:

        L = 2 w + (5/3) pi r,   area = 2 r w + pi r^2 - (r^2 / 2) (pi / 3 - sin(pi / 3)),

    and folds = 0 is the pancake itself. The curve is stress-free in its folded shape (its
    arc length is the reference parameter). The nodes are graded as the pancake's, with a
    refined zone centred on every curved piece (half its length wide; the hinge arcs as
    the pancake's), nodes at every join, and at least :data:`FOLD_ELEMENTS` elements on
    each semicircle (its radius may be far below the element length elsewhere).
    """
    rho = r + 0.5 * layer_gap
    straight = (w - folds * np.pi * rho) / (folds + 1)
    turns = np.where(np.arange(folds) % 2 == 0, 1.0, -1.0)
    hinge_arc, cap = np.pi * r / 3.0, np.pi * r
    right_radii, left_radii = rho + turns * r, rho - turns * r
    lengths = [hinge_arc, straight]
    curvatures = [1.0 / r, 0.0]
    for turn, radius in zip(turns, right_radii, strict=True):
        lengths += [np.pi * radius, straight]
        curvatures += [turn / radius, 0.0]
    lengths += [cap, straight]
    curvatures += [1.0 / r, 0.0]
    for turn, radius in zip(turns[::-1], left_radii[::-1], strict=True):
        lengths += [np.pi * radius, straight]
        curvatures += [-turn / radius, 0.0]
    lengths.append(hinge_arc)
    curvatures.append(1.0 / r)
    lengths, curvatures = np.array(lengths), np.array(curvatures)
    root3 = np.sqrt(3.0)
    hinges = np.array([[-0.5 * root3 * r, -0.5 * r], [-0.5 * root3 * r, 0.5 * r]])
    joins, position, tangent = _lines_and_arcs(hinges[0], 5.0 * np.pi / 3.0, lengths,
                                               curvatures)
    length = 2.0 * w + 5.0 * np.pi * r / 3.0
    area = 2.0 * r * w + np.pi * r**2 - 0.5 * r**2 * (np.pi / 3.0 - np.sin(np.pi / 3.0))
    bends = np.flatnonzero(curvatures[1:-1] != 0.0) + 1
    starts = np.concatenate([[0.0], joins])
    centres = np.concatenate([[0.0], starts[bends] + 0.5 * lengths[bends], [length]])
    widths = np.concatenate([[hinge_arc], np.full(len(bends), 0.5 * cap), [hinge_arc]])
    least = np.where(np.isin(np.arange(len(lengths)), bends), FOLD_ELEMENTS, 1)
    nodes = graded_parameters(length, elements, grading, centres, widths,
                              joins=joins if nodes_at_joins else None,
                              least=least if nodes_at_joins else None)
    nodes = refined_at_hinges(nodes, hinge_refinement)
    return ReferenceCurve("folded", length, area, nodes, hinges, position, tangent)


def fitted_curve(points: np.ndarray, elements: int, hinge_refinement: int = 0
                 ) -> ReferenceCurve:
    """A user's membrane through ``points`` (n, 2), hinge to hinge, as the arc-length
    parametrised cubic spline of ``structure_node/fitted_curve.py`` (its area is the
    "exact" one), with uniform elements and ``hinge_refinement`` as for
    :func:`pancake_curve`."""
    spline = ArcLengthSpline(points)
    nodes = refined_at_hinges(
        graded_parameters(spline.length, elements, 0.0, np.zeros(0), np.zeros(0)),
        hinge_refinement)
    return ReferenceCurve("curve", spline.length, spline.area, nodes, spline.hinges,
                          spline.positions, spline.tangents)


def arc_curve(radius: float, chord: float, elements: int,
              hinge_refinement: int = 0) -> ReferenceCurve:
    """The major circular arc of docs/design.md#pancake (see the module docstring);
    ``hinge_refinement`` as for :func:`pancake_curve`."""
    alpha = np.arcsin(0.5 * chord / radius)
    length = radius * (2.0 * np.pi - 2.0 * alpha)
    area = np.pi * radius**2 - 0.5 * radius**2 * (2.0 * alpha - np.sin(2.0 * alpha))
    start = np.pi + alpha

    def position(s: np.ndarray) -> np.ndarray:
        angle = start + s / radius
        return radius * np.stack([np.cos(angle), np.sin(angle)], axis=-1)

    def tangent(s: np.ndarray) -> np.ndarray:
        angle = start + s / radius
        return np.stack([-np.sin(angle), np.cos(angle)], axis=-1)

    nodes = refined_at_hinges(
        graded_parameters(length, elements, 0.0, np.zeros(0), np.zeros(0)), hinge_refinement)
    half_gap = np.sqrt(radius**2 - 0.25 * chord**2)
    hinges = np.array([[-half_gap, -0.5 * chord], [-half_gap, 0.5 * chord]])
    return ReferenceCurve("arc", length, area, nodes, hinges, position, tangent)


def reference_curve(geometry: GeometrySettings | Mapping[str, Any] | None = None
                    ) -> ReferenceCurve:
    """The reference curve of a geometry section (default: the default geometry).

    ``geometry``: the typed section, or (for the coordinator's callers that still pass the
    scene's dict) a mapping, checked once here (SettingError naming a bad key).
    """
    if not isinstance(geometry, GeometrySettings):
        geometry = build(GeometrySettings, "geometry", geometry)
    if geometry.kind == "pancake":
        return pancake_curve(geometry.r, geometry.w, geometry.elements, geometry.grading,
                             geometry.nodes_at_joins, geometry.hinge_refinement)
    if geometry.kind == "folded":
        return folded_curve(geometry.r, geometry.w, geometry.folds, geometry.layer_gap,
                            geometry.elements, geometry.grading, geometry.nodes_at_joins,
                            geometry.hinge_refinement)
    if geometry.kind == "curve":
        return fitted_curve(read_points(geometry.points_file), geometry.elements,
                            geometry.hinge_refinement)
    return arc_curve(geometry.radius, geometry.chord, geometry.elements,
                     geometry.hinge_refinement)

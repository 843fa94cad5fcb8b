"""Frictionless contact of the membrane with itself and with rigid obstacles: an IPC barrier
(docs/design.md#contact).

The Hermite curve is sampled at the points xi = j/S, j = 0..S-1, of every element plus the
last end point (S = ``contact.samples``), p = B x (B linear in the dofs, built once); the
polyline through them is the contact surface. Its points are the membrane samples then the
vertices of the rigid obstacles (the ``[[contact.obstacles]]`` polylines); the inlet chord,
from the upper hinge to the lower, is an obstacle segment too, and the hinges are samples.

Energy (Li et al. 2020, incremental potential contact)::

    E_c(x) = kappa sum_i w_i b(d_i),   b(d) = -(d - dhat)^2 ln(d / dhat) for d < dhat, else 0

with kappa = k / dhat (k = ``contact.stiffness``, a pressure): the contact pressure
-kappa b'(d) is k (dhat - d)(dhat / d - 1 - 2 ln(d / dhat)) / dhat, 1.19 k at d = dhat / 2,
so at a given pressure the gap is a fixed fraction of dhat and the solution converges as
dhat -> 0 at fixed k.

d_i the distance of point i to the nearest segment it may touch: for a membrane sample,
the membrane segments that are not its neighbours (the same or the adjacent element, or
within ``NEIGHBOUR_ARC`` dhat of reference arc length) and every obstacle segment (the
chord but near the hinges); for an obstacle vertex, the membrane segments. w_i is the
reference arc length the sample stands for (half its two segments; for an obstacle vertex,
the length of the membrane segment it is nearest to), so E_c is a quadrature of
kappa int b(dist(x(s), other parts)) ds and converges under refinement. In the plane a
polyline crosses another only through a vertex passing a segment, and b -> infinity as
d -> 0, so a finite E_c is a state that has not crossed. The nearest segment of a point
changes along a bisector, where E_c is continuous with a kink in its derivative when the
other part is concave towards the point (a small one on a finely sampled curve); elsewhere
the gradient and Hessian below are exact.

Distances are point-segment (p, a, b): z = |p - c|^2 with c = a + t (b - a) the nearest
point, t clamped to [0, 1]; with W = [I, -(1 - t) I, -t I] (2 x 6) and r = p - c,
grad z = 2 W^T r and, t inside (0, 1) (the envelope of the minimum over t),
Hess z = 2 W^T W - g g^T / (2 |b - a|^2), g = -2 (W^T e + E^T r), e = b - a, E = [0, -I, I];
at a clamped t, Hess z = 2 W^T W. The barrier of z, phi(z) = kappa b(sqrt z), has
phi' = kappa b'(d) / (2 d) and phi'' = kappa (b''(d) - b'(d) / d) / (4 d^2).

Continuous collision check: along a Newton increment every point moves linearly,
p(t) = p + t dp, so a point meets a segment where cross(b(t) - a(t), p(t) - a(t)) = 0, a
quadratic in t, with the projection parameter in [0, 1]; ``step_bound`` takes
(1 - ``CCD_MARGIN``) times the earliest such t in [0, 1] over the candidate pairs.

Candidate pairs of the membrane come from ``scipy.spatial.cKDTree.query_pairs`` over the
samples (radius dhat + half the longest segment for the barrier, twice the largest motion
plus that for the collision check), membrane-obstacle pairs from all of them at once (the
obstacles have few segments).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from structure_node.config import ContactSettings
from structure_node.hermite import HermiteMesh
from structure_node.kernels import banded, contact_pairs
from structure_node.kernels.banded import BANDWIDTH

__all__ = ["CANDIDATE_MARGIN", "CCD_MARGIN", "ContactModel", "ContactTerms", "NEIGHBOUR_ARC",
           "band_to_sparse", "barrier", "bordered_sparse_direction", "contact_roundoff",
           "first_contact", "point_segment"]

NEIGHBOUR_ARC = 2.0
"""Membrane parts closer than this many dhat in reference arc length are neighbours and
never in contact (a straight stretch above 3/4 keeps them 1.5 dhat apart, farther than the
candidates' reach (1 + CANDIDATE_MARGIN) dhat, so a membrane that is not folded has no
candidate pairs). Measured on the deflated pancake (tests/unit/structure/test_contact_self.py,
dhat = 0.05 against ends of radius 1/3): 2 runs through, 3 and 4 exclude parts of the
tightly folded ends that touch and Newton fails there (line search at a relative residual
of 3e-3 to 9e-3)."""

CANDIDATE_MARGIN = 0.5
"""The candidate pairs are those within dhat + this many dhat (delta), kept while no sample
has moved by delta / 2 since they were found: a pair within dhat then, or meeting along a
Newton increment that keeps every sample within delta / 2 of where the pairs were found,
is among them, so the tree is searched again only after such a motion."""

CCD_MARGIN = 0.2
"""A Newton step stops short of the earliest contact by this fraction of the way there
(IPC's conservative step), so no iterate reaches distance 0."""


def barrier(d: np.ndarray, dhat: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """b(d) = -(d - dhat)^2 ln(d / dhat) and its first two derivatives, for 0 < d < dhat
    (the callers pass only those)::

        b'(d) = (dhat - d) (2 ln(d / dhat) - dhat / d + 1)
        b''(d) = (dhat / d + 2) dhat / d - 2 ln(d / dhat) - 3
    """
    log = np.log(d / dhat)
    ratio = dhat / d
    return (-(d - dhat) ** 2 * log, (dhat - d) * (2.0 * log - ratio + 1.0),
            (ratio + 2.0) * ratio - 2.0 * log - 3.0)


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def point_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray, derivatives: int = 2):
    """Squared distance z of points p to segments [a, b], all (P, 2), with its gradient
    (P, 6) and Hessian (P, 6, 6) in the coordinates (p, a, b) (module docstring).

    Returns z, or (z, grad) for ``derivatives = 1``, or (z, grad, hess) for 2.
    """
    e = b - a
    length2 = np.einsum("pk,pk->p", e, e)
    t = np.clip(np.einsum("pk,pk->p", p - a, e) / np.where(length2 > 0, length2, 1.0),
                0.0, 1.0)
    r = p - a - t[:, None] * e
    z = np.einsum("pk,pk->p", r, r)
    if derivatives == 0:
        return z
    coefficients = np.stack([np.ones_like(t), t - 1.0, -t], axis=1)     # W = coeff (x) I
    grad = 2.0 * (coefficients[:, :, None] * r[:, None, :]).reshape(-1, 6)
    if derivatives == 1:
        return z, grad
    eye = np.eye(2)
    hess = 2.0 * np.einsum("pa,pb,km->pakbm", coefficients, coefficients,
                           eye).reshape(-1, 6, 6)
    inside = (t > 0.0) & (t < 1.0)
    if inside.any():
        ci, ei, ri = coefficients[inside], e[inside], r[inside]
        # g = -2 (W^T e + E^T r), E = [0, -I, I]
        g = -2.0 * (ci[:, :, None] * ei[:, None, :]
                    + np.array([0.0, -1.0, 1.0])[None, :, None] * ri[:, None, :])
        g = g.reshape(-1, 6)
        hess[inside] -= g[:, :, None] * g[:, None, :] / (2.0 * length2[inside])[:, None, None]
    return z, grad, hess


def first_contact(p: np.ndarray, dp: np.ndarray, a: np.ndarray, da: np.ndarray,
                  b: np.ndarray, db: np.ndarray) -> np.ndarray:
    """The earliest t in [0, 1] at which the moving point p + t dp lies on the moving
    segment [a + t da, b + t db] (all (P, 2)), inf where it does not.

    cross(e(t), r(t)) = c0 + c1 t + c2 t^2 with e = b - a, r = p - a; at each real root the
    projection parameter (r . e) / (e . e) must be in [0, 1].
    """
    e0, de = b - a, db - da
    r0, dr = p - a, dp - da
    c0 = _cross(e0, r0)
    c1 = _cross(e0, dr) + _cross(de, r0)
    c2 = _cross(de, dr)
    scale = np.abs(c0) + np.abs(c1) + np.abs(c2)
    quadratic = np.abs(c2) > 1e-12 * scale
    with np.errstate(divide="ignore", invalid="ignore"):
        discriminant = c1 * c1 - 4.0 * c2 * c0
        root = np.sqrt(np.maximum(discriminant, 0.0))
        # the stable pair of roots, q = -(c1 + sign(c1) root) / 2: t = q / c2 and c0 / q
        q = -0.5 * (c1 + np.where(c1 >= 0.0, root, -root))
        first = np.where(quadratic, q / c2, -c0 / c1)
        second = np.where(quadratic, c0 / q, np.inf)
        real = np.where(quadratic, discriminant >= -1e-14 * c1 * c1, c1 != 0.0)
    best = np.full(len(p), np.inf)
    for t in (first, second):
        t = np.where(real & np.isfinite(t), t, np.inf)
        inside = (t >= 0.0) & (t <= 1.0)
        tt = np.where(inside, t, 0.0)[:, None]
        e, r = e0 + tt * de, r0 + tt * dr
        length2 = np.einsum("pk,pk->p", e, e)
        with np.errstate(divide="ignore", invalid="ignore"):
            along = np.einsum("pk,pk->p", r, e) / length2
        on = inside & (length2 > 0.0) & (along >= 0.0) & (along <= 1.0)
        best = np.where(on & (t < best), t, best)
    return best


@dataclass
class ContactTerms:
    """The contact part of one evaluation: energy, its gradient on all dofs and its
    Hessian on the free dofs (scipy sparse CSC), and the active pairs' count and smallest
    distance."""

    energy: float
    gradient: np.ndarray
    hessian: object
    pairs: int
    smallest: float


class ContactModel:
    """The barrier and the collision check of one mesh, its hinges and obstacles.

    Parameters
    ----------
    mesh : HermiteMesh
    hinges : (2, 2) the lower and upper hinge.
    contact : ContactSettings
    every_element : bool
        False (the solver's): min(contact.samples, ceil(h / dhat)) samples per element; True
        (the checks of no crossing): contact.samples on every element.
    """

    def __init__(self, mesh: HermiteMesh, hinges: np.ndarray, contact: ContactSettings,
                 every_element: bool = False) -> None:
        from scipy import sparse
        from scipy.spatial import cKDTree

        self._sparse, self._tree = sparse, cKDTree
        self.dhat = float(contact.dhat)
        self.stiffness = float(contact.stiffness) / self.dhat   # kappa
        elements, h = mesh.elements, mesh.lengths
        # samples per element: at most contact.samples, spaced by about dhat at most
        counts = np.clip(np.full(elements, np.inf) if every_element else np.ceil(h / self.dhat),
                         1, int(contact.samples)).astype(np.int64)
        self.element = np.append(np.repeat(np.arange(elements), counts),
                                 elements - 1).astype(np.int64)
        first = np.concatenate([[0], np.cumsum(counts)])
        xi = (np.arange(first[-1]) - first[self.element[:-1]]) / counts[self.element[:-1]]
        xi = np.append(xi, 1.0)
        values = np.stack([1 - 3 * xi**2 + 2 * xi**3, xi - 2 * xi**2 + xi**3,
                           3 * xi**2 - 2 * xi**3, -(xi**2) + xi**3], axis=1)     # (n, 4)
        scale = np.stack([np.ones(elements), h, np.ones(elements), h])          # (4, E)
        n = len(xi)
        sample, a, k = np.meshgrid(np.arange(n), np.arange(4), np.arange(2), indexing="ij")
        owner = self.element[sample]
        self._coefficients = np.ascontiguousarray(values * scale[:, self.element].T)
        self._first_dof = 4 * self.element
        self.sampling = sparse.csr_matrix(
            ((values[sample, a] * scale[a, owner]).ravel(),
             ((2 * sample + k).ravel(), (4 * owner + 2 * a + k).ravel())),
            shape=(2 * n, mesh.n_dofs))
        self.n_samples = n
        s_nodes = np.concatenate([[0.0], np.cumsum(h)])
        self.arc = s_nodes[self.element] + xi * h[self.element]
        spacing = np.diff(self.arc)
        self.weight = 0.5 * (np.append(spacing, 0.0) + np.append(0.0, spacing))
        self.segment_length = spacing
        self.free = mesh.free
        obstacle_points = [np.asarray(line, dtype=float) for line in contact.obstacles]
        self.obstacle_vertices = (np.concatenate(obstacle_points) if obstacle_points
                                  else np.empty((0, 2)))
        ends, start = [], n
        for line in obstacle_points:
            ends.append(start + np.stack([np.arange(len(line) - 1), np.arange(1, len(line))], 1))
            start += len(line)
        ends.append(np.array([[n - 1, 0]]))  # the inlet chord, upper hinge to lower
        self.obstacle_segments = np.concatenate(ends)
        self.hinges = np.asarray(hinges, dtype=float)
        self._found: tuple[np.ndarray, tuple[np.ndarray, ...]] | None = None

    # -- geometry ------------------------------------------------------------------

    def points(self, dofs: np.ndarray) -> np.ndarray:
        """The membrane samples then the obstacle vertices, (n + m, 2)."""
        samples = contact_pairs.sample_points(self._coefficients, self._first_dof,
                                              np.ascontiguousarray(dofs, dtype=float))
        if not len(self.obstacle_vertices):
            return samples
        return np.concatenate([samples, self.obstacle_vertices])

    def _membrane_pairs(self, points: np.ndarray, radius: float) -> tuple[np.ndarray, ...]:
        """(point, segment start) of the membrane pairs whose sample is within ``radius``
        of a segment end, neighbours excluded (some pairs twice)."""
        n = self.n_samples
        close = self._tree(points[:n]).query_pairs(radius, output_type="ndarray")
        if not len(close):
            return np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
        return contact_pairs.membrane_pairs(close.astype(np.int64), self.arc, self.element,
                                            NEIGHBOUR_ARC * self.dhat)

    def _pairs(self, points: np.ndarray, radius: float) -> tuple[np.ndarray, ...]:
        """Every candidate (point, segment end a, segment end b, weight) within reach."""
        n = self.n_samples
        point, segment = self._membrane_pairs(points, radius)
        members = [(point, segment, segment + 1, self.weight[point])]
        reach = NEIGHBOUR_ARC * self.dhat
        samples = np.arange(n)
        ends = self.obstacle_segments
        near_hinge = ((self.arc < self.arc[0] + reach) | (self.arc > self.arc[-1] - reach)
                      | (self.element == 0) | (self.element == self.element[-1]))
        for index, (a, b) in enumerate(ends):
            chord = index == len(ends) - 1
            chosen = samples[~near_hinge] if chord else samples
            members.append((chosen, np.full(len(chosen), a), np.full(len(chosen), b),
                            self.weight[chosen]))
        vertices = np.arange(n, len(points))
        if len(vertices):
            segment = np.arange(n - 1)
            v, s = (grid.ravel() for grid in np.meshgrid(vertices, segment, indexing="ij"))
            members.append((v, s, s + 1, self.segment_length[s]))
        return tuple(np.concatenate(column) for column in zip(*members, strict=True))

    def _candidates(self, points: np.ndarray) -> tuple[tuple[np.ndarray, ...], float]:
        """The candidate pairs (``_pairs``) within dhat + delta (``CANDIDATE_MARGIN``) of
        where the samples were when they were found, and the largest motion of a sample
        since; searched again at ``points`` when that motion exceeds delta / 2."""
        n, margin = self.n_samples, CANDIDATE_MARGIN * self.dhat
        if self._found is not None:
            motion = _largest_length(points[:n] - self._found[0])
            if motion <= 0.5 * margin:
                return self._found[1], motion
        reach = self.dhat + margin
        radius = reach + 0.5 * _largest_length(np.diff(points[:n], axis=0))
        pairs = self._pairs(points, radius)
        z = point_segment(points[pairs[0]], points[pairs[1]], points[pairs[2]], derivatives=0)
        near = z <= reach * reach
        self._found = (points[:n].copy(), tuple(column[near] for column in pairs))
        return self._found[1], 0.0

    def forget(self) -> None:
        """Drop the candidate pairs: the next evaluation searches again (benchmarks)."""
        self._found = None

    # -- barrier -------------------------------------------------------------------

    def evaluate(self, dofs: np.ndarray) -> ContactTerms | None:
        """The barrier's energy, gradient and Hessian at ``dofs``, None when no point is
        within dhat of a segment it may touch (then the Newton system is the one without
        contact, bit for bit)."""
        points = self.points(dofs)
        dhat = self.dhat
        (point, a, b, weight), _ = self._candidates(points)
        if not len(point):
            return None
        z = point_segment(points[point], points[a], points[b], derivatives=0)
        active = z < dhat * dhat
        if not active.any():
            return None
        point, a, b, weight, z = point[active], a[active], b[active], weight[active], z[active]
        order = np.lexsort((z, point))
        first = np.ones(len(order), dtype=bool)
        first[1:] = point[order][1:] != point[order][:-1]
        chosen = order[first]                     # the nearest segment of every point
        point, a, b, weight = point[chosen], a[chosen], b[chosen], weight[chosen]
        z, grad, hess = point_segment(points[point], points[a], points[b])
        d = np.sqrt(z)
        if not (d > 0.0).all():
            return ContactTerms(np.inf, np.full(len(dofs), np.nan), None, len(d), 0.0)
        value, first_derivative, second_derivative = barrier(d, dhat)
        kappa = self.stiffness * weight
        slope = kappa * first_derivative / (2.0 * d)
        curvature = kappa * (second_derivative - first_derivative / d) / (4.0 * d * d)
        grad_z = grad
        grad = slope[:, None] * grad_z
        hess = (slope[:, None, None] * hess
                + curvature[:, None, None] * grad_z[:, :, None] * grad_z[:, None, :])
        index = (2 * np.stack([point, a, b], axis=1)[:, :, None] + np.arange(2)).reshape(-1, 6)
        size = 2 * self.n_samples
        member = index < size                     # obstacle coordinates are fixed
        flat = np.where(member, index, size)
        point_gradient = np.bincount(flat.ravel(), weights=grad.ravel(), minlength=size + 1)
        gradient = self.sampling.T @ point_gradient[:size]
        rows = np.broadcast_to(flat[:, :, None], hess.shape)
        cols = np.broadcast_to(flat[:, None, :], hess.shape)
        keep = (rows < size) & (cols < size)
        point_hessian = self._sparse.coo_matrix((hess[keep], (rows[keep], cols[keep])),
                                                shape=(size, size)).tocsr()
        sampling = self.sampling[:, self.free]
        hessian = (sampling.T @ point_hessian @ sampling).tocsc()
        return ContactTerms(float(np.sum(kappa * value)), gradient, hessian, len(d),
                            float(d.min()))

    # -- collision check -----------------------------------------------------------

    def step_bound(self, dofs: np.ndarray, increment: np.ndarray) -> float:
        """The largest fraction alpha <= 1 of ``increment`` from ``dofs`` that stays
        (1 - CCD_MARGIN) short of the first contact of any point with a segment it may
        touch (1.0 when none is met on the way)."""
        points = self.points(dofs)
        motion = contact_pairs.sample_points(self._coefficients, self._first_dof,
                                             np.ascontiguousarray(increment, dtype=float))
        n = self.n_samples
        largest = _largest_length(motion)
        if largest == 0.0:
            return 1.0
        margin = CANDIDATE_MARGIN * self.dhat
        found = self._found
        moved = np.inf if found is None else _largest_length(points[:n] - found[0])
        searched = moved + largest > 0.5 * margin
        if not searched:
            pairs = found[1]
            if not len(pairs[0]):
                return 1.0
        else:  # a longer way: the pairs that may meet, or come within reach at its end
            reach = self.dhat + margin
            radius = reach + 2.0 * largest + 0.5 * _largest_length(np.diff(points[:n], axis=0))
            pairs = self._pairs(points, radius)
        if len(self.obstacle_vertices):
            motion = np.concatenate([motion, np.zeros_like(self.obstacle_vertices)])
        point, a, b = pairs[:3]
        t = first_contact(points[point], motion[point], points[a], motion[a], points[b],
                          motion[b])
        earliest = float(t.min()) if len(t) else np.inf
        if earliest > 1.0 and searched:
            # the whole way is free: its end's candidates are among these pairs (a pair
            # within reach there was within reach + 2 largest here), kept for the end
            end = points + motion
            z = point_segment(end[point], end[a], end[b], derivatives=0)
            near = z <= (self.dhat + margin) ** 2
            self._found = (end[:n].copy(), tuple(column[near] for column in pairs))
        return 1.0 if earliest > 1.0 else (1.0 - CCD_MARGIN) * earliest

    def smallest_distance(self, dofs: np.ndarray) -> float:
        """The smallest distance of a point to a segment it may touch (the membrane's
        non-neighbouring parts and the obstacles), inf when none is within 2 dhat."""
        points = self.points(dofs)
        radius = 2.0 * self.dhat + 0.5 * float(np.max(np.linalg.norm(
            np.diff(points[:self.n_samples], axis=0), axis=1)))
        point, a, b, _ = self._pairs(points, radius)
        z = point_segment(points[point], points[a], points[b], derivatives=0)
        return float(np.sqrt(z.min())) if len(z) else np.inf


def band_to_sparse(band: np.ndarray):
    """The matrix of LAPACK gbsv band storage (A[i, j] = band[2 BANDWIDTH + i - j, j]) as
    scipy sparse CSC."""
    from scipy import sparse

    n = band.shape[1]
    offsets = range(-BANDWIDTH, BANDWIDTH + 1)
    diagonals = [band[2 * BANDWIDTH + offset, max(0, -offset):min(n, n - offset)]
                 for offset in offsets]
    return sparse.diags(diagonals, [-offset for offset in offsets], shape=(n, n),
                        format="csc")


def bordered_sparse_direction(band: np.ndarray, hessian, residual: np.ndarray,
                              gradient: np.ndarray, volume_error: float,
                              free_index: np.ndarray) -> tuple[np.ndarray, float, bool]:
    """`banded.bordered_direction` with the barrier's Hessian added to K: the band and
    the Hessian (free dofs, sparse) summed, one sparse LU (SuperLU) with the two
    right-hand sides, then `banded.bordered_increment`."""
    from scipy.sparse.linalg import splu

    matrix = (band_to_sparse(band) + hessian).tocsc()
    try:
        z = splu(matrix).solve(np.column_stack([residual, gradient]))
    except RuntimeError:  # an exactly singular matrix
        return np.zeros(free_index.shape[0]), 0.0, False
    return banded.bordered_increment(np.ascontiguousarray(z), gradient, volume_error,
                                     free_index)


def contact_roundoff(terms: ContactTerms, free_dofs: np.ndarray) -> float:
    """ROUNDOFF_FACTOR eps | |H| |x| |_2 of the barrier's Hessian H (the solver's round-off
    floor of |R|, `banded.roundoff_floor`)."""
    moved = abs(terms.hessian) @ np.abs(free_dofs)
    return banded.ROUNDOFF_FACTOR * float(np.finfo(float).eps) * float(np.linalg.norm(moved))


def _largest_length(vectors: np.ndarray) -> float:
    """max_i |v_i| of (m, 2) vectors (0.0 for none)."""
    if not len(vectors):
        return 0.0
    return float(np.sqrt(np.max(np.einsum("ik,ik->i", vectors, vectors))))

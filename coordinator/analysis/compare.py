"""Differences between two runs' membranes, exactly on their Hermite representations.

A run's membrane at time t is the cubic Hermite curve x(s) given by its nodal dofs
[x, y, Dx_x, Dx_y] on the node parameters s_0 < ... < s_N of the reference arc length
(``structure_node.hermite``). Two runs of the same geometry share the reference
parameter s in [0, L] whatever their meshes, so their curves can be compared point by
point in s. Two measures:

- ``l2_difference``: the paper's measure, ||x_a - x_b||_{L2(S)} / m(S) with m(S) = L,
  integrated exactly: on every piece between consecutive breakpoints of either mesh
  both curves are cubics, the integrand |x_a - x_b|^2 a polynomial of degree 6, and a
  4-point Gauss rule integrates it exactly.
- ``curve_distance``: the symmetric Hausdorff distance between the two curves as point
  sets (how far apart the shapes are, whatever the parametrisation), measured between
  dense samplings of both curves with point-to-segment distances.

Times: a run's steps are on its own time grid; ``Trajectory.at`` interpolates the dofs
and the pressure linearly in time between the two steps around t (exact at a step's
time), so runs with different time steps are compared at common times.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from structure_node.geometry import reference_curve

__all__ = ["Comparison", "Trajectory", "compare_runs", "curve_distance", "hermite_curve",
           "l2_difference", "smallest_gap", "trajectory"]

SAMPLES_PER_LENGTH = 400
"""Curve samples per unit length in ``curve_distance``: with spacing 2.5e-3 the chord of a
sample interval departs from a curve of curvature 3 (the pancake's ends) by about 2e-6."""


def hermite_curve(node_parameters: np.ndarray, dofs: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points x(s), (len(s), 2), of the Hermite curve with nodal ``dofs`` (N + 1, 4).

    Element e covers [s_e, s_{e+1}]; with xi = (s - s_e) / h_e,
    x = N0 x_e + N1 Dx_e + N2 x_{e+1} + N3 Dx_{e+1} (the shape functions of
    ``structure_node.hermite``, slopes scaled by h_e).
    """
    nodes = np.asarray(node_parameters, dtype=float)
    dofs = np.asarray(dofs, dtype=float)
    s = np.asarray(s, dtype=float)
    element = np.clip(np.searchsorted(nodes, s, side="right") - 1, 0, len(nodes) - 2)
    h = nodes[element + 1] - nodes[element]
    xi = ((s - nodes[element]) / h)[:, None]
    start, end = dofs[element], dofs[element + 1]
    return ((1 - 3 * xi**2 + 2 * xi**3) * start[:, :2]
            + h[:, None] * (xi - 2 * xi**2 + xi**3) * start[:, 2:]
            + (3 * xi**2 - 2 * xi**3) * end[:, :2]
            + h[:, None] * (xi**3 - xi**2) * end[:, 2:])


def l2_difference(nodes_a: np.ndarray, dofs_a: np.ndarray, nodes_b: np.ndarray,
                  dofs_b: np.ndarray) -> float:
    """||x_a - x_b||_{L2(S)} / m(S), exact (module docstring).

    Both meshes must cover the same parameter interval [0, L].
    """
    length = float(nodes_a[-1] - nodes_a[0])
    if not np.isclose(nodes_b[-1] - nodes_b[0], length, rtol=1e-12, atol=0.0):
        raise ValueError(f"the runs' membranes have different reference lengths "
                         f"({length!r} and {float(nodes_b[-1] - nodes_b[0])!r}): not the "
                         "same geometry")
    breaks = np.union1d(nodes_a, nodes_b)
    breaks = breaks[np.concatenate(([True], np.diff(breaks) > 1e-12 * length))]
    points, weights = np.polynomial.legendre.leggauss(4)
    h = np.diff(breaks)
    s = (breaks[:-1, None] + 0.5 * h[:, None] * (points + 1.0)).ravel()
    w = (0.5 * h[:, None] * weights).ravel()
    gap = hermite_curve(nodes_a, dofs_a, s) - hermite_curve(nodes_b, dofs_b, s)
    return float(np.sqrt(np.dot(w, np.einsum("ij,ij->i", gap, gap))) / length)


def _samples(nodes: np.ndarray, dofs: np.ndarray, per_length: float) -> np.ndarray:
    length = float(nodes[-1] - nodes[0])
    count = max(int(np.ceil(per_length * length)), 2 * len(nodes))
    return hermite_curve(nodes, dofs, np.linspace(nodes[0], nodes[-1], count + 1))


def _one_sided(points: np.ndarray, polyline: np.ndarray, tree: cKDTree) -> float:
    """max over points of the distance to the polyline (nearest vertex's two segments)."""
    _, nearest = tree.query(points)
    best = np.full(len(points), np.inf)
    for offset in (-1, 0):
        first = np.clip(nearest + offset, 0, len(polyline) - 2)
        a, b = polyline[first], polyline[first + 1]
        edge = b - a
        t = np.clip(np.einsum("ij,ij->i", points - a, edge)
                    / np.maximum(np.einsum("ij,ij->i", edge, edge), 1e-300), 0.0, 1.0)
        foot = a + t[:, None] * edge
        best = np.minimum(best, np.hypot(*(points - foot).T))
    return float(best.max())


def curve_distance(nodes_a: np.ndarray, dofs_a: np.ndarray, nodes_b: np.ndarray,
                   dofs_b: np.ndarray, samples_per_length: float = SAMPLES_PER_LENGTH) -> float:
    """Symmetric Hausdorff distance between the two Hermite curves (module docstring),
    sampled with ``samples_per_length`` points per unit length (and at least two per
    element)."""
    a = _samples(nodes_a, dofs_a, samples_per_length)
    b = _samples(nodes_b, dofs_b, samples_per_length)
    return max(_one_sided(a, b, cKDTree(b)), _one_sided(b, a, cKDTree(a)))


GAP_SAMPLES_PER_LENGTH = 40
"""Polyline vertices per unit length in ``smallest_gap`` (its point-to-segment distances
make it exact for the polyline; the chord error at curvature 3 is 2e-4)."""


def smallest_gap(node_parameters: np.ndarray, dofs: np.ndarray, separation: float) -> float:
    """The smallest distance between two points of the membrane at least ``separation``
    apart along it (reference arc length, either way round the closed contour): the gap
    between opposite walls, e.g. of a pancake with ``separation`` = pi r (points of its end
    cap that far apart are opposite). Between the vertices of a polyline through the curve
    (``GAP_SAMPLES_PER_LENGTH``) and its segments; ``separation`` when no two such points
    are closer than that."""
    nodes = np.asarray(node_parameters, dtype=float)
    length = float(nodes[-1] - nodes[0])
    count = max(int(np.ceil(GAP_SAMPLES_PER_LENGTH * length)), 2 * len(nodes))
    s = np.linspace(nodes[0], nodes[-1], count + 1)
    points = hermite_curve(nodes, dofs, s)
    pairs = cKDTree(points).query_pairs(separation, output_type="ndarray")
    if not len(pairs):
        return float(separation)
    along = np.abs(s[pairs[:, 0]] - s[pairs[:, 1]])
    pairs = pairs[np.minimum(along, length - along) >= separation]
    if not len(pairs):
        return float(separation)
    best = np.full(len(pairs), np.inf)
    point = points[pairs[:, 0]]
    for offset in (-1, 0):  # the two segments at the other vertex
        first = np.clip(pairs[:, 1] + offset, 0, len(points) - 2)
        a, b = points[first], points[first + 1]
        edge = b - a
        t = np.clip(np.einsum("ij,ij->i", point - a, edge)
                    / np.maximum(np.einsum("ij,ij->i", edge, edge), 1e-300), 0.0, 1.0)
        best = np.minimum(best, np.hypot(*(point - a - t[:, None] * edge).T))
    return float(best.min())


@dataclass(frozen=True)
class Trajectory:
    """A run's membrane over time: the initial state and every committed step.

    Attributes
    ----------
    node_parameters : (N + 1,) reference parameters of the Hermite nodes.
    times : (K + 1,) t_0 and the time of every step.
    dofs : (K + 1, N + 1, 4) nodal Hermite dofs at those times.
    pressure : (K + 1,) uniform pressure level lambda (nan at t_0, before any step).
    """

    node_parameters: np.ndarray
    times: np.ndarray
    dofs: np.ndarray
    pressure: np.ndarray

    @classmethod
    def of_run(cls, geometry: dict, initial_dofs: np.ndarray, times: np.ndarray,
               dofs: np.ndarray, pressure: np.ndarray | None = None) -> Trajectory:
        """From a run's geometry section, its initial dofs and the time, dofs and pressure
        of its steps (pressure None: not recorded, nan)."""
        times = np.asarray(times, dtype=float)
        pressure = np.full(len(times), np.nan) if pressure is None else np.asarray(pressure)
        return cls(reference_curve(geometry).node_parameters,
                   np.concatenate(([0.0], times)),
                   np.concatenate((np.asarray(initial_dofs)[None], np.asarray(dofs))),
                   np.concatenate(([np.nan], pressure)))

    def at(self, t: float) -> tuple[np.ndarray, float]:
        """Dofs (N + 1, 4) and pressure at time t, linear in time between steps."""
        if not self.times[0] <= t <= self.times[-1]:
            raise ValueError(f"t = {float(t)!r} is outside the run's time span "
                             f"[{self.times[0]:g}, {self.times[-1]:g}]")
        after = int(np.clip(np.searchsorted(self.times, t), 1, len(self.times) - 1))
        t0, t1 = self.times[after - 1], self.times[after]
        weight = (t - t0) / (t1 - t0)
        dofs = (1.0 - weight) * self.dofs[after - 1] + weight * self.dofs[after]
        pressure = (1.0 - weight) * self.pressure[after - 1] + weight * self.pressure[after]
        if weight == 1.0:  # exactly on a step (also avoids the nan of t_0)
            return self.dofs[after].copy(), float(self.pressure[after])
        return dofs, float(pressure)


def trajectory(results) -> Trajectory:
    """The :class:`Trajectory` of a :class:`coordinator.run.results.Results` (needs the
    ``dofs`` field; the pressure is nan where the ``pressure`` field was not recorded)."""
    if "dofs" not in results.steps:
        raise ValueError(f"{results.path}: the run did not record the 'dofs' field "
                         "([output] fields), which the comparison needs")
    return Trajectory.of_run(results.scene.get("geometry", {}), results.initial["dofs"],
                             results.steps["time"], results.steps["dofs"],
                             results.steps.get("pressure"))


@dataclass(frozen=True)
class Comparison:
    """Differences of two runs' membranes over their common time span.

    Attributes
    ----------
    times : (K,) the first run's step times within the common span (and its start).
    l2 : (K,) ||x_a - x_b||_{L2(S)} / m(S) at those times.
    distance_times, distance : the curve distance at (a subset of, at most
        ``max_distances``) those times.
    pressure : (K,) |lambda_a - lambda_b| (nan before the first step).
    mapping : how the runs were put on common times and parameters, in words.
    """

    times: np.ndarray
    l2: np.ndarray
    distance_times: np.ndarray
    distance: np.ndarray
    pressure: np.ndarray
    mapping: str


def compare_runs(a: Trajectory, b: Trajectory, max_distances: int = 300) -> Comparison:
    """Compare the membranes of run ``b`` with those of run ``a`` at ``a``'s step times.

    Both share the reference parameter s (the same geometry; different meshes are
    compared exactly on their Hermite curves); ``b`` is interpolated linearly in time
    between its own steps where the time grids differ (``Trajectory.at``).
    """
    start, end = max(a.times[0], b.times[0]), min(a.times[-1], b.times[-1])
    if end <= start:
        raise ValueError(f"the runs share no time span ([{a.times[0]:g}, {a.times[-1]:g}] and "
                         f"[{b.times[0]:g}, {b.times[-1]:g}])")
    times = a.times[(a.times >= start) & (a.times <= end)]
    same_mesh = (len(a.node_parameters) == len(b.node_parameters)
                 and np.allclose(a.node_parameters, b.node_parameters, rtol=0, atol=1e-12))
    nearest = np.clip(np.searchsorted(b.times, times), 1, len(b.times) - 1)
    gaps = np.minimum(np.abs(b.times[nearest] - times), np.abs(b.times[nearest - 1] - times))
    same_times = bool(np.all(gaps <= 1e-9 * max(1.0, float(end))))
    mapping = ("same mesh" if same_mesh else
               f"meshes of {len(a.node_parameters) - 1} and {len(b.node_parameters) - 1} "
               "elements compared on the reference parameter s")
    mapping += (", at common step times" if same_times else
                ", the second run interpolated linearly in time to the first run's steps")
    l2 = np.empty(len(times))
    pressure = np.empty(len(times))
    states = []
    for k, t in enumerate(times):
        dofs_a, pressure_a = a.at(t)
        dofs_b, pressure_b = b.at(t)
        states.append((dofs_a, dofs_b))
        l2[k] = l2_difference(a.node_parameters, dofs_a, b.node_parameters, dofs_b)
        pressure[k] = abs(pressure_a - pressure_b)
    picks = np.unique(np.linspace(0, len(times) - 1, min(max_distances, len(times))).astype(int))
    distance = np.array([curve_distance(a.node_parameters, states[k][0],
                                        b.node_parameters, states[k][1]) for k in picks])
    return Comparison(times, l2, times[picks], distance, pressure, mapping)

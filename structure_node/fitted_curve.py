"""A smooth curve through a user's points, parametrised by its own arc length
(``geometry.kind = "curve"``, docs/design.md#geometry-kinds).

The points p_0 .. p_n (``structure_node/points_file.py``) get the chord-length parameters
u_0 = 0, u_k = u_{k-1} + |p_k - p_{k-1}|, and the curve is the not-a-knot cubic spline
S(u) through them (scipy's CubicSpline, one per coordinate: C^2, no condition at the ends
but the third derivative continuous across the second and the last-but-one point). Its arc
length

    s(u) = int_0^u |S'(v)| dv

is integrated by Gauss-Legendre quadrature, GAUSS_POINTS per spline interval (|S'| is
smooth there), and inverted by Newton's method, so the curve is evaluated at a given arc
length s as chi(s) = S(u(s)) with the unit tangent D chi = S'(u) / |S'(u)|: the reference
configuration is unstretched, as the pancake's. With chord-length parameters the spline
converges to a smooth curve sampled at spacing h as O(h^4) in position (Floater 2006);
tests/unit/structure/test_folded_geometry.py measures the rate on a circular arc.

The enclosed area (the curve and the inlet chord from its end back to its start) is
Green's 1/2 closed integral of (x dy - y dx): on each interval x y' - y x' is a polynomial
of degree 5, integrated exactly by the same rule, and the chord adds 1/2 p_n x p_0.
"""

from __future__ import annotations

import numpy as np

from structure_node.points_file import first_crossing

__all__ = ["ArcLengthSpline", "GAUSS_POINTS", "SIMPLICITY_SAMPLES"]

GAUSS_POINTS = 16
"""Gauss-Legendre points per spline interval for the arc length and the area."""

NEWTON_ITERATIONS = 30
"""Newton iterations of the inversion u(s) (quadratic convergence: 5-6 suffice)."""

SIMPLICITY_SAMPLES = 8
"""Points per spline interval at which the fitted curve is checked to be simple."""


class ArcLengthSpline:
    """The cubic spline through ``points`` (n, 2), evaluated by arc length.

    Attributes
    ----------
    length : float
        Arc length L of the spline from the first point to the last.
    area : float
        Area enclosed by the spline and the chord from its last point to its first.
    hinges : ndarray, shape (2, 2)
        The first and the last point.
    """

    def __init__(self, points: np.ndarray, name: str = "geometry.points_file") -> None:
        from scipy.interpolate import CubicSpline

        points = np.asarray(points, dtype=float)
        self.knots = np.concatenate(
            [[0.0], np.cumsum(np.linalg.norm(np.diff(points, axis=0), axis=1))])
        self.spline = CubicSpline(self.knots, points, bc_type="not-a-knot")
        self.derivative = self.spline.derivative()
        nodes, self.weights = np.polynomial.legendre.leggauss(GAUSS_POINTS)
        self.unit_nodes = 0.5 * (nodes + 1.0)
        start, width = self.knots[:-1], np.diff(self.knots)
        u = start[:, None] + width[:, None] * self.unit_nodes
        speed = np.linalg.norm(self.derivative(u), axis=-1)
        self.cumulative = np.concatenate(
            [[0.0], np.cumsum(0.5 * width * (speed * self.weights).sum(axis=1))])
        self.length = float(self.cumulative[-1])
        x, y = np.moveaxis(self.spline(u), -1, 0)
        dx, dy = np.moveaxis(self.derivative(u), -1, 0)
        curve_area = 0.25 * (width * ((x * dy - y * dx) * self.weights).sum(axis=1)).sum()
        chord_area = 0.5 * (points[-1, 0] * points[0, 1] - points[-1, 1] * points[0, 0])
        self.area = float(curve_area + chord_area)
        self.hinges = points[[0, -1]].copy()
        samples = self.positions(np.linspace(0.0, self.length,
                                             SIMPLICITY_SAMPLES * (len(points) - 1) + 1))
        samples[0], samples[-1] = self.hinges
        crossing = first_crossing(samples)
        if crossing is not None:
            first, second = np.array(crossing) / (len(samples) - 1) * self.length
            where = (f"the inlet chord at s = {first:.4g}" if crossing[1] == len(samples) - 1
                     else f"itself between s = {first:.4g} and s = {second:.4g}")
            raise ValueError(
                f"{name}: the spline through the points crosses {where} (the points are "
                "too sparse where the curve bends: add points there)")

    def parameters(self, s: np.ndarray) -> np.ndarray:
        """Spline parameters u(s) of the arc lengths s (Newton on s(u) = s per interval)."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        interval = np.clip(np.searchsorted(self.cumulative, s, side="right") - 1,
                           0, len(self.knots) - 2)
        start, end = self.knots[interval], self.knots[interval + 1]
        covered = s - self.cumulative[interval]
        u = start + (end - start) * covered / np.diff(self.cumulative)[interval]
        for _ in range(NEWTON_ITERATIONS):
            v = start[..., None] + (u - start)[..., None] * self.unit_nodes
            speed = np.linalg.norm(self.derivative(v), axis=-1)
            arc = 0.5 * (u - start) * (speed * self.weights).sum(axis=-1)
            step = (arc - covered) / np.linalg.norm(self.derivative(u), axis=-1)
            u = np.clip(u - step, start, end)
            if np.all(np.abs(step) <= 4.0 * np.finfo(float).eps * self.knots[-1]):
                break
        return u

    def positions(self, s: np.ndarray) -> np.ndarray:
        """Points chi(s) = S(u(s)), shape (len(s), 2)."""
        return self.spline(self.parameters(s))

    def tangents(self, s: np.ndarray) -> np.ndarray:
        """Unit tangents S'(u) / |S'(u)| at the arc lengths s, shape (len(s), 2)."""
        derivative = self.derivative(self.parameters(s))
        return derivative / np.linalg.norm(derivative, axis=-1, keepdims=True)

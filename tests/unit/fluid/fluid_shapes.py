"""Contours and exact flows shared by the fluid tests.

Exact Stokes flows (viscosity mu), each with its stress sigma = -p I + mu (grad u + grad u^T):

- translation u = (1, -2), rotation u = (-y, x): sigma = 0;
- constant pressure p0, u = 0: sigma = -p0 I;
- simple shear u = (y, 0), p = 0: sigma = mu [[0, 1], [1, 0]];
- extension u = (x, -y), p = 0: sigma = mu [[2, 0], [0, -2]];
- quadratic u = (y^2, 0), p = 2 mu x (mu Lap u = grad p = (2 mu, 0)):
  sigma = [[-2 mu x, 2 mu y], [2 mu y, -2 mu x]];
- Poiseuille u = (A (r^2/4 - y^2), 0), p = -2 mu A x:
  sigma = [[2 mu A x, -2 mu A y], [-2 mu A y, 2 mu A x]].

Exact potential flows (harmonic phi, u = grad phi):

- phi = x^2 - y^2 + (x^3 - 3 x y^2)/2 + y;
- inlet flow phi = A (c x - x y^2 + x^3/3), c = r^2/4 - x_in^2, whose normal
  velocity on the vertical inlet x = x_in is the parabola A (r^2/4 - y^2).

The traction the models return is -sigma n (potential: -rho/2 |u|^2 n) at the nodes,
with n the nodal normal, minus its mean normal part (see ``gauged``).
"""

from __future__ import annotations

import numpy as np

from fluid_node.panels import Panels


def ellipse(n: int, a: float = 1.0, b: float = 0.5, start: float = 0.0) -> np.ndarray:
    """n nodes on the ellipse (a cos t, b sin t), counter-clockwise, uniform in t."""
    t = start + 2.0 * np.pi * np.arange(n) / n
    return np.column_stack((a * np.cos(t), b * np.sin(t)))


def stadium(n_side: int, length: float, half_gap: float, n_end: int) -> np.ndarray:
    """Stadium: straight sides y = -+half_gap of the given length, semicircular ends."""
    x = np.linspace(0.0, length, n_side, endpoint=False)
    bottom = np.column_stack((x, np.full_like(x, -half_gap)))
    top = np.column_stack((length - x, np.full_like(x, half_gap)))
    angle = np.linspace(-np.pi / 2, np.pi / 2, n_end, endpoint=False)
    right = np.column_stack((length + half_gap * np.cos(angle), half_gap * np.sin(angle)))
    left = np.column_stack((-half_gap * np.cos(angle), -half_gap * np.sin(angle)))
    return np.concatenate((bottom, right, top, left))


def pancake_wall(elements_per_unit: float, r: float = 1.0 / 3.0, w: float = 9.0) -> np.ndarray:
    """Wall nodes of the pancake (docs/design.md#pancake), lower hinge to upper hinge.

    Each of the five pieces (left arc below the inlet, bottom, right semicircle, top,
    left arc above) gets round(elements_per_unit * length) uniform elements, so the
    curvature jumps sit on nodes and doubling ``elements_per_unit`` halves every panel.
    """
    arc = np.pi / 3.0 * r

    def circle(centre: float, angle0: float):
        return lambda q: np.column_stack(
            (centre + r * np.cos(angle0 + q / r), r * np.sin(angle0 + q / r))
        )

    pieces = []
    for length, curve in (
        (arc, circle(0.0, 7 * np.pi / 6)),
        (w, lambda q: np.column_stack((q, np.full_like(q, -r)))),
        (np.pi * r, circle(w, -np.pi / 2)),
        (w, lambda q: np.column_stack((w - q, np.full_like(q, r)))),
        (arc, circle(0.0, np.pi / 2)),
    ):
        count = max(1, round(elements_per_unit * length))
        pieces.append(curve(np.linspace(0.0, length, count, endpoint=False)))
    upper_hinge = np.array([[-r * np.sqrt(3) / 2, r / 2]])
    return np.concatenate(pieces + [upper_hinge])


def gauged(polygon: np.ndarray, traction: np.ndarray) -> np.ndarray:
    """Remove the mean normal part: T - p0 n_i with sum_i (T_i - p0 n_i) . m_i = 0."""
    panels = Panels.from_polygon(polygon)
    normals, weights = panels.node_normals, panels.normal_weights
    p0 = np.sum(traction * weights) / np.sum(normals * weights)
    return traction - p0 * normals


def stokes_traction(polygon: np.ndarray, stress: np.ndarray) -> np.ndarray:
    """Exact gauged wall traction -sigma n at the nodes, stress of shape (n, 2, 2)."""
    normals = Panels.from_polygon(polygon).node_normals
    return gauged(polygon, -np.einsum("kij,kj->ki", stress, normals))


def potential_traction(polygon: np.ndarray, velocity: np.ndarray, density: float = 1.0):
    """Exact gauged Bernoulli traction -rho/2 |u|^2 n at the nodes."""
    normals = Panels.from_polygon(polygon).node_normals
    return gauged(polygon, -0.5 * density * np.sum(velocity**2, axis=1)[:, None] * normals)


def rates(errors) -> np.ndarray:
    """Observed orders log2(e_k / e_{k+1}) for errors at successively doubled N."""
    errors = np.asarray(errors)
    return np.log2(errors[:-1] / errors[1:])

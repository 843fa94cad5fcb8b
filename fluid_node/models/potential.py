"""Quasi-steady potential flow: direct Laplace-Neumann BEM, Bernoulli traction."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ..operators import laplace_collocation_system, laplace_interior_field
from ..panels import Panels, following, previous
from .base import FluidModel
from .checks import StepRejected
from .linear_algebra import ReusedFactorization, solve_checked
from .settings import PotentialSettings

__all__ = ["PotentialFlow"]


class PotentialFlow(FluidModel):
    """Quasi-steady potential flow, direct Laplace-Neumann BEM, Bernoulli traction.

    (c + K) phi = V (dphi/dn) with dphi/dn = V . n_j linear on each panel j (the P1
    velocity's normal component, exact for linear velocity fields) plus the panel's
    bubble beta_j 6 xi (1 - xi) (:mod:`fluid_node.models.inlet`); the constant null
    space of c + K is removed by a bordered system (multiplier lambda),

        [c + K    1] [phi   ]   [V q]
        [w^T / L  0] [lambda] = [ 0 ],     w_i = (h_{i-1} + h_i) / 2,

    i.e. the potential has zero mean. At node i,

        grad phi = dphi/ds t_i + (V_i . n_i) n_i,

    dphi/ds from the three-point (parabola) difference in chord length, second order
    on smooth contours. Traction T_i = -(rho/2) |grad phi_i|^2 n_i minus its mean
    normal part: T_i = -(rho/2) (g_i - gbar) n_i with gbar = sum g_i c_i / sum c_i,
    c_i = n_i . m_i, so that sum_i T_i . m_i = 0.
    """

    name = "potential"
    Settings = PotentialSettings
    dense_matrices = 2  # bordered system (c + K assembled into it), the LU factors

    settings: PotentialSettings
    density: float

    def __init__(self, settings: PotentialSettings | None = None, /, **values: Any) -> None:
        """``PotentialFlow(density=..., inlet_panels=..., ...)`` or
        ``PotentialFlow(PotentialSettings(...))`` (:class:`FluidModel`)."""
        super().__init__(settings, **values)
        self.density = self.settings.density

    def _closed_contour(self, panels: Panels, V: np.ndarray, hinges=(),
                        bubble: np.ndarray | None = None,
                        factors: ReusedFactorization | None = None,
                        anchor: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
        n = panels.n
        started = time.perf_counter()
        q_start = np.einsum("ij,ij->i", V, panels.normals)
        q_end = np.einsum("ij,ij->i", following(V), panels.normals)
        system = np.empty((n + 1, n + 1))
        # c + K into the system's leading block, V (dphi/dn) applied (compiled)
        _, applied = laplace_collocation_system(panels, q_start, q_end, bubble, out=system)
        assembled = time.perf_counter()
        system[:n, n] = 1.0
        system[n, :n] = panels.node_weights / panels.perimeter
        system[n, n] = 0.0
        rhs = np.zeros(n + 1)
        rhs[:n] = applied
        solution = solve_checked(system, rhs, self.name, factors, anchor)
        solved = time.perf_counter()
        phi = solution[:n]
        h_prev = previous(panels.lengths)
        h_next = panels.lengths
        forward = following(phi) - phi
        backward = phi - previous(phi)
        dphi_ds = (h_prev**2 * forward + h_next**2 * backward) / (
            h_prev * h_next * (h_prev + h_next)
        )
        normals = panels.node_normals.copy()  # the hinges get their one-sided normals
        dphi_dn = np.einsum("ij,ij->i", V, normals)
        speed_sq = dphi_ds**2 + dphi_dn**2
        weights = np.einsum("ij,ij->i", normals, panels.normal_weights)
        split = np.asarray(hinges, dtype=int).reshape(-1, 2)
        if len(split):
            node, extra = split[:, 0], split[:, 1]
            wall = np.where(extra == node, (node - 1) % n, node)
            side_sq, side_normal, side_weight = _one_sided(panels, phi, V, node, wall)
            extra_sq, _, extra_weight = _one_sided(panels, phi, V, node, extra)
            speed_sq[node], normals[node], weights[node] = side_sq, side_normal, side_weight
            # the gauge integrates both sides of the corners (the traction jumps there)
            total = np.dot(speed_sq, weights) + np.dot(extra_sq, extra_weight)
            gauge = float(total / (weights.sum() + extra_weight.sum()))
        else:
            gauge = float(np.dot(speed_sq, weights) / weights.sum())
        traction = -0.5 * self.density * (speed_sq - gauge)[:, None] * normals
        if not np.isfinite(traction).all():
            raise StepRejected("potential: non-finite traction (overflow in |grad phi|^2)")
        diagnostics = {
            "potential_multiplier": float(solution[n]),
            "mean_speed_sq": gauge,
            "assembly_time": assembled - started,
            "solve_time": solved - assembled,
            "refinements": float(factors.refinements if factors is not None else 0),
        }
        density = {"potential": (phi, following(phi)), "flux": (q_start, q_end),
                   "mean_speed_sq": gauge}
        return traction, diagnostics, density

    def _field(self, panels: Panels, V: np.ndarray, bubble: np.ndarray, density: dict,
               points: np.ndarray) -> dict[str, np.ndarray]:
        """phi and u = grad phi from Green's representation
        (:func:`fluid_node.operators.laplace_interior_field`), and the quasi-steady
        Bernoulli pressure p = -(rho/2) (|grad phi|^2 - gbar) with the gauge gbar of the
        wall traction (``mean_speed_sq``), so that p on the wall is T . n."""
        field = laplace_interior_field(panels, density["potential"], density["flux"],
                                       bubble, points)
        speed_sq = np.einsum("ij,ij->i", field["velocity"], field["velocity"])
        field["pressure"] = -0.5 * self.density * (speed_sq - density["mean_speed_sq"])
        return field


def _one_sided(panels: Panels, phi: np.ndarray, V: np.ndarray, node: np.ndarray, panel):
    """|grad phi|^2, the outward normal and the gauge weight at the corner ``node`` on the
    side of its ``panel`` alone (PotentialFlow at the hinges).

    The derivative at the node of the parabola through the node and the next two nodes
    on that side (chord length), second order: for the positions it gives the side's
    tangent (and normal), for phi the tangential derivative. The weight is
    n . n_panel h_panel / 2, the node's share of the integral of the P1 traction's
    normal part on that panel.
    """
    n = panels.n
    step = np.where(panel == node, 1, -1)
    first, second = (node + step) % n, (node + 2 * step) % n
    h1 = panels.lengths[np.where(step > 0, node, first)]
    h2 = panels.lengths[np.where(step > 0, first, second)]
    c0 = -(2.0 * h1 + h2) / (h1 * (h1 + h2))
    c1 = (h1 + h2) / (h1 * h2)
    c2 = -h1 / (h2 * (h1 + h2))
    P = panels.nodes
    dx = c0[:, None] * P[node] + c1[:, None] * P[first] + c2[:, None] * P[second]
    size = np.hypot(dx[:, 0], dx[:, 1])
    tangent = step[:, None] * dx / size[:, None]  # along the contour's orientation
    normal = np.column_stack((tangent[:, 1], -tangent[:, 0]))
    dphi_ds = (c0 * phi[node] + c1 * phi[first] + c2 * phi[second]) / size
    speed_sq = dphi_ds**2 + np.einsum("ij,ij->i", V[node], normal) ** 2
    weight = 0.5 * panels.lengths[panel] * np.einsum("ij,ij->i", normal, panels.normals[panel])
    return speed_sq, normal, weight

"""The structure's side of the interface transfer: what the fluid sees, and the load back.

The fluid discretises the wall as the polygon through the interface points X_i = x(s_i)
(k per element, ``HermiteMesh``) with piecewise-linear (P1) traction T. Sampling the
Hermite velocity at the points alone would lose the motion of the curve between them
(early in an inflation the curve bulges out between points that move in), so every
panel also carries the exact flux of its piece of the membrane (the contract of
docs/design.md#interface-transfer):

- nodal velocities U_i = v(s_i) (v the dof velocity of the step);
- panel fluxes F_j = int_{s_j}^{s_{j+1}} v x D xbar ds, xbar = (x_n + x_{n+1}) / 2,
  the area the membrane's piece j sweeps in the step per unit time (a x b =
  a_x b_y - a_y b_x; positive outward for the counter-clockwise curve). With
  v = (x_{n+1} - x_n) / dt the sum over the panels is exactly the change of the
  enclosed area per time (the area is quadratic in x), so the fluid's data are
  compatible panel by panel with no global correction.

The fluid's wall velocity on panel j (length h_j, outward normal n_j, coordinate xi)
is the P1 interpolant of U plus a normal bubble carrying the flux defect,

    u = (1 - xi) U_j + xi U_{j+1} + beta_j n_j 6 xi (1 - xi),
    h_j beta_j = F_j - Phi_j,   Phi_j = nu_j . (U_j + U_{j+1}) / 2,   nu_j = h_j n_j,

and the power it receives from the P1 traction is

    P = sum_j h_j (2 T_j.U_j + T_j.U_{j+1} + T_{j+1}.U_j + 2 T_{j+1}.U_{j+1}) / 6
        + sum_j tau_j (F_j - Phi_j),        tau_j = (T_j + T_{j+1}) . n_j / 2.

The load on the structure is its exact conjugate, f = dP/dv (geometry fixed): the
power the fluid receives equals the power the structure gives, f . v = P, to
round-off. Rigid motions of the membrane map to the same rigid motions of the polygon
with zero bubbles (a rigid motion is divergence free: its flux through a curve equals
that through the chord), so the load carries the fluid's net force and moment exactly.
Written out,

    f = sum_j [N(s_j) c0_j + N(s_{j+1}) c1_j] + sum_j tau_j int_{s_j}^{s_{j+1}} N J Dxbar ds,
    c0_j = h_j (2 T_j + T_{j+1}) / 6 - tau_j nu_j / 2,
    c1_j = h_j (T_j + 2 T_{j+1}) / 6 - tau_j nu_j / 2,

with J a = (a_y, -a_x). A normal traction that is uniform on a panel gives c0 = c1 = 0:
it acts as a pressure on the membrane's own piece. The tangent df/dx (traction held
fixed) is exact: h_j, nu_j and tau_j depend on the panel's end points X_j, X_{j+1}
(through e_j = X_{j+1} - X_j), the bubble integral on D xbar = (D x_n + D x) / 2.

Layouts follow ``structure_node.hermite``: panel j = k e + l is sub-interval l of
element e; element vectors (4, E, 2), element matrices (4, 4, E, 2, 2).
"""

from __future__ import annotations

import numpy as np

from structure_node.hermite import HermiteMesh, _reference_tables

__all__ = ["InterfaceTransfer"]

ROTATION = np.array([[0.0, 1.0], [-1.0, 0.0]])
"""J: (J a)_k = ROTATION[k, m] a_m = (a_y, -a_x), the outward normal of a CCW tangent."""


class InterfaceTransfer:
    """Panel fluxes and the power-conjugate traction load on a :class:`HermiteMesh`.

    Parameters
    ----------
    mesh : HermiteMesh
        Its ``interface_points`` k define the panels (k per element).
    """

    def __init__(self, mesh: HermiteMesh) -> None:
        self.mesh = mesh
        k = mesh.interface_points
        corners = np.arange(k + 1) / k
        values = _reference_tables(corners)[0]                       # (k + 1, 4)
        scale = mesh._scales[0]                                      # (4, E)
        # N_a at the start and the end point of every panel of every element, (k, 4, E)
        self._start = values[:-1, :, None] * scale[None]
        self._end = values[1:, :, None] * scale[None]
        self._difference = self._end - self._start                   # de_j / dx_a

    # -- panel geometry --------------------------------------------------------------

    def _panels(self, dofs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """e_j (E, k, 2), h_j (E, k), nu_j = J e_j (E, k, 2) of the interface polygon."""
        mesh = self.mesh
        points = mesh.interface_values(dofs)
        edges = np.diff(points, axis=0).reshape(mesh.elements, mesh.interface_points, 2)
        lengths = np.hypot(edges[..., 0], edges[..., 1])
        return edges, lengths, edges @ ROTATION.T

    def _segment_integral(self, density: np.ndarray) -> np.ndarray:
        """Sum over the Q load points of sub-interval l of element e (the load rule is
        ordered by sub-interval), (kQ, E, ...) -> (E, k, ...)."""
        k = self.mesh.interface_points
        segments = density.reshape((k, -1) + density.shape[1:]).sum(axis=1)
        return np.moveaxis(segments, 0, 1)

    def _mean_slopes(self, dofs: np.ndarray, previous: np.ndarray) -> np.ndarray:
        """D xbar = (D x_n + D x) / 2 at the load points, (kQ, E, 2)."""
        return 0.5 * self.mesh.load_field(1, dofs + previous)

    # -- what the fluid sees ---------------------------------------------------------

    def panel_flux(self, dofs: np.ndarray, previous: np.ndarray, velocity: np.ndarray,
                   older: np.ndarray | None = None, c2: float = 0.0) -> np.ndarray:
        """F_j = int v x D xbar ds over every panel, (k E,), in the order of s.

        With BDF2 (v = c0 x_{n+1} + c1 x_n + c2 x_{n-1}, ``older`` = x_{n-1}) the sum of
        these is not the coordinator's c0 A_{n+1} + c1 A_n + c2 A_{n-1}: each panel then
        also gets c2 int (x_n - x_{n-1}) x D(x_{n+1} - x_{n-1}) / 2 ds, which makes the sum
        exact again (A is quadratic). The term does not depend on v, so the load
        f = dP/dv is the same; the power balance f . v = P then holds up to
        sum_j tau_j times that term, O(dt) (docs/design.md#interface-transfer).
        """
        mesh = self.mesh
        v = mesh.load_field(0, velocity)
        mean = self._mean_slopes(dofs, previous)
        cross = v[..., 0] * mean[..., 1] - v[..., 1] * mean[..., 0]
        if c2:
            moved = mesh.load_field(0, previous - older)
            spread = 0.5 * mesh.load_field(1, dofs - older)
            cross = cross + c2 * (moved[..., 0] * spread[..., 1] - moved[..., 1] * spread[..., 0])
        return self._segment_integral(mesh.load_weights * cross).ravel()

    # -- the load back ---------------------------------------------------------------

    def _traction_terms(self, dofs: np.ndarray, traction: np.ndarray):
        mesh = self.mesh
        k = mesh.interface_points
        edges, lengths, rotated = self._panels(dofs)
        start = traction[:-1].reshape(mesh.elements, k, 2)
        end = traction[1:].reshape(mesh.elements, k, 2)
        mean = 0.5 * (start + end)
        tau = np.einsum("elk,elk->el", mean, rotated) / lengths
        return edges, lengths, rotated, start, end, mean, tau

    def load(self, dofs: np.ndarray, previous: np.ndarray,
             traction: np.ndarray) -> np.ndarray:
        """Element vectors (4, E, 2) of f = dP/dv (module docstring).

        ``dofs`` x_{n+1}, ``previous`` x_n (global dof vectors), ``traction`` (k E + 1, 2)
        at the interface points.
        """
        mesh = self.mesh
        edges, lengths, rotated, start, end, mean, tau = self._traction_terms(dofs, traction)
        half = 0.5 * tau[..., None] * rotated
        c0 = lengths[..., None] * (2.0 * start + end) / 6.0 - half
        c1 = lengths[..., None] * (start + 2.0 * end) / 6.0 - half
        nodal = (np.einsum("lae,elk->aek", self._start, c0)
                 + np.einsum("lae,elk->aek", self._end, c1))
        tau_at_points = tau[:, mesh.load_segment].T                      # (kQ, E)
        normal = self._mean_slopes(dofs, previous) @ ROTATION.T
        bubble = mesh.integrate_load_vector(
            0, (mesh.load_weights * tau_at_points)[..., None] * normal)
        return nodal + bubble

    def load_tangent(self, dofs: np.ndarray, previous: np.ndarray,
                     traction: np.ndarray) -> np.ndarray:
        """Element matrices (4, 4, E, 2, 2) of df/dx (traction fixed), same arguments as
        :meth:`load`."""
        mesh = self.mesh
        edges, lengths, rotated, start, end, mean, tau = self._traction_terms(dofs, traction)
        tangent = edges / lengths[..., None]
        # d tau / d e = (J^T Tbar) / h - tau t / h, a row vector per panel (E, k, 2)
        dtau = (mean @ ROTATION - tau[..., None] * tangent) / lengths[..., None]
        # d (tau nu) / d e = nu dtau^T + tau J                              (E, k, 2, 2)
        dhalf = 0.5 * (rotated[..., :, None] * dtau[..., None, :] + tau[..., None, None] * ROTATION)
        d0 = ((2.0 * start + end) / 6.0)[..., :, None] * tangent[..., None, :] - dhalf
        d1 = ((start + 2.0 * end) / 6.0)[..., :, None] * tangent[..., None, :] - dhalf
        nodal = (np.einsum("lae,lbe,elkm->abekm", self._start, self._difference, d0)
                 + np.einsum("lae,lbe,elkm->abekm", self._end, self._difference, d1))
        # bubble: tau_j int N J D xbar, with D xbar = (D x_n + D x) / 2
        tau_at_points = tau[:, mesh.load_segment].T
        bubble = mesh.integrate_load_matrix(
            0, 1, 0.5 * (mesh.load_weights * tau_at_points)[..., None, None] * ROTATION)
        normal = self._mean_slopes(dofs, previous) @ ROTATION.T
        moment = self._segment_integral(
            mesh.load_weights[..., None, None]
            * mesh._load_tables[0][:, None, :, None] * mesh._scales[0].T[None, :, :, None]
            * normal[:, :, None, :])                                     # (E, k, 4, 2)
        cross = np.einsum("elak,elm,lbe->abekm", moment, dtau, self._difference)
        return nodal + bubble + cross

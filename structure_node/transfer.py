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
element e; element vectors (4, E, 2), element matrices (4, 4, E, 2, 2). The loops over the
elements are compiled (``structure_node.kernels.element_loops``: `load_vectors`, `load_matrices`,
`panel_fluxes`; the solver's `step_residual` and `step_tangent` assemble the same element
terms directly).
"""

from __future__ import annotations

import numpy as np

from structure_node.hermite import HermiteMesh
from structure_node.kernels import element_loops

__all__ = ["InterfaceTransfer"]


class InterfaceTransfer:
    """Panel fluxes and the power-conjugate traction load on a :class:`HermiteMesh`.

    Parameters
    ----------
    mesh : HermiteMesh
        Its ``interface_points`` k define the panels (k per element).
    """

    def __init__(self, mesh: HermiteMesh) -> None:
        self.mesh = mesh

    @property
    def load_rule(self) -> tuple:
        """The kernels' mesh arguments of the load: lengths, corner values, load tables,
        weights and segments."""
        mesh = self.mesh
        return (mesh.lengths, mesh.corner_values, mesh.load_tables, mesh.load_weights,
                mesh.load_segment)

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
        dofs, previous, velocity = _vectors(dofs, previous, velocity)
        older = previous if older is None else _vectors(older)[0]
        return element_loops.panel_fluxes(dofs, previous, velocity, older, float(c2), mesh.lengths,
                                    mesh.load_tables, mesh.load_weights, mesh.load_segment,
                                    mesh.interface_points)

    # -- the load back ---------------------------------------------------------------

    def load(self, dofs: np.ndarray, previous: np.ndarray,
             traction: np.ndarray) -> np.ndarray:
        """Element vectors (4, E, 2) of f = dP/dv (module docstring).

        ``dofs`` x_{n+1}, ``previous`` x_n (global dof vectors), ``traction`` (k E + 1, 2)
        at the interface points.
        """
        lengths, corners, tables, weights, segment = self.load_rule
        return element_loops.load_vectors(*_vectors(dofs, previous, traction), lengths, corners,
                                    tables, weights, segment)

    def load_tangent(self, dofs: np.ndarray, previous: np.ndarray,
                     traction: np.ndarray) -> np.ndarray:
        """Element matrices (4, 4, E, 2, 2) of df/dx (traction fixed), same arguments as
        :meth:`load`."""
        lengths, corners, tables, weights, segment = self.load_rule
        return element_loops.load_matrices(*_vectors(dofs, previous, traction), lengths, corners,
                                     tables, weights, segment)


def _vectors(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """The arrays as C-contiguous float arrays (the kernels' types, no copy if they are)."""
    return tuple(np.ascontiguousarray(array, dtype=float) for array in arrays)

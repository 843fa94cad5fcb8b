"""Variational forms of the membrane, each with its residual and its exact tangent.

Conventions: integrals run over the reference arc length s (DESIGN 3.1); D = d/ds;
element vectors have shape (E, 4, 2) = (element, shape function a, component k) and
element matrices (E, 4, 4, 2, 2) = (element, a, b, k, m), as `HermiteMesh` assembles
them. The rotation J(a_x, a_y) = (a_y, -a_x) turns the counter-clockwise tangent into
the outward normal, n |Dx| = J Dx.

Forms (w a test function, u a tangent direction):

- membrane  a(x; w) = (f(|Dx|) Dx, Dw) with
  string          f = c (1 - 1/|Dx|),   energy c/2 (|Dx| - 1)^2
  kirchhoff-love  f = c_k (|Dx|^2 - 1), energy c_k/4 (|Dx|^2 - 1)^2,  c_k = c / 2;
  tangent (C Du, Dw) with C = f I + g Dx Dx^T, g = f'(nu)/nu (c/nu^3 resp. 2 c_k).
- bending   d (D2x, D2w)                      (linear: constant matrix)
- mass      rho (x, w)                        (linear: constant matrix)
- traction  F(x; w) = (T w, |Dx|) with T(s) piecewise linear between the nodes,
  force per current length; tangent (T . w, Dx . Du / |Dx|).
- area      A(x) = 1/2 int (x Dy - y Dx) ds + 1/2 (X_N x X_0) (inlet chord, fixed),
  first variation A'(x; w) = (w, J Dx) (integrated by parts; w = 0 at the hinges),
  second variation A''(u, w) = (w, J Du), constant.
"""

from __future__ import annotations

import numpy as np

from structure_node.hermite import HermiteMesh

__all__ = [
    "MembraneForm",
    "area",
    "area_gradient",
    "area_hessian",
    "bending_matrix",
    "mass_matrix",
    "traction_load",
    "traction_load_tangent",
]

ROTATION = np.array([[0.0, 1.0], [-1.0, 0.0]])
"""J: (J a)_k = ROTATION[k, m] a_m = (a_y, -a_x), the outward normal of a CCW tangent."""


def _identity_blocks(scalar: np.ndarray) -> np.ndarray:
    """(E, 4, 4) scalar element matrices -> (E, 4, 4, 2, 2) with delta_km."""
    return scalar[:, :, :, None, None] * np.eye(2)


class MembraneForm:
    """String or Kirchhoff-Love membrane form with stiffness c (c_k = c/2 for K-L).

    Parameters
    ----------
    mesh : HermiteMesh
    model : {"string", "kirchhoff-love"}
    stiffness : float
        Small-strain stiffness c (force per unit strain).
    """

    def __init__(self, mesh: HermiteMesh, model: str, stiffness: float) -> None:
        self.mesh = mesh
        self.model = model
        self.stiffness = stiffness
        # W DN_a DN_b, flattened over (a, b) for a batched product with C over q.
        self._weighted_pairs = (mesh.weights[:, :, None, None] * mesh.DN[:, :, :, None]
                                * mesh.DN[:, :, None, :]).reshape(mesh.elements,
                                                                  -1, 16).transpose(0, 2, 1)

    def coefficients(self, stretch: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """f(nu) and g(nu) = f'(nu)/nu of the tension law at stretches nu."""
        c = self.stiffness
        if self.model == "string":
            return c * (1.0 - 1.0 / stretch), c / stretch**3
        ck = 0.5 * c
        return ck * (stretch**2 - 1.0), np.full_like(stretch, 2.0 * ck)

    def energy(self, Dx: np.ndarray) -> float:
        """Stored energy int psi(|Dx|) ds."""
        stretch = np.linalg.norm(Dx, axis=-1)
        c = self.stiffness
        if self.model == "string":
            density = 0.5 * c * (stretch - 1.0) ** 2
        else:
            density = 0.125 * c * (stretch**2 - 1.0) ** 2
        return float(np.sum(self.mesh.weights * density))

    def residual(self, Dx: np.ndarray) -> np.ndarray:
        """Element vectors of (f Dx, Dw), shape (E, 4, 2)."""
        f, _ = self.coefficients(np.linalg.norm(Dx, axis=-1))
        flux = (self.mesh.weights * f)[:, :, None] * Dx                       # (E, Q, 2)
        return np.matmul(self.mesh.DN.transpose(0, 2, 1), flux)

    def tangent(self, Dx: np.ndarray) -> np.ndarray:
        """Element matrices of (C Du, Dw), C = f I + g Dx Dx^T, shape (E, 4, 4, 2, 2)."""
        f, g = self.coefficients(np.linalg.norm(Dx, axis=-1))
        material = g[:, :, None, None] * Dx[:, :, :, None] * Dx[:, :, None, :]
        material[:, :, 0, 0] += f
        material[:, :, 1, 1] += f
        elements = self.mesh.elements
        blocks = np.matmul(self._weighted_pairs, material.reshape(elements, -1, 4))
        return blocks.reshape(elements, 4, 4, 2, 2)


def bending_matrix(mesh: HermiteMesh, bending: float) -> np.ndarray:
    """Element matrices of d (D2u, D2w)."""
    scalar = np.einsum("eq,eqa,eqb->eab", mesh.weights, mesh.D2N, mesh.D2N)
    return _identity_blocks(bending * scalar)


def mass_matrix(mesh: HermiteMesh, density: float) -> np.ndarray:
    """Element matrices of the consistent mass rho (u, w)."""
    scalar = np.einsum("eq,eqa,eqb->eab", mesh.weights, mesh.N, mesh.N)
    return _identity_blocks(density * scalar)


def area_hessian(mesh: HermiteMesh) -> np.ndarray:
    """Element matrices of A''(u, w) = (w, J Du) (symmetric once assembled on free dofs)."""
    scalar = np.einsum("eq,eqa,eqb->eab", mesh.weights, mesh.N, mesh.DN)
    return scalar[:, :, :, None, None] * ROTATION


def area(mesh: HermiteMesh, x: np.ndarray, Dx: np.ndarray, hinges: np.ndarray) -> float:
    """Enclosed area 1/2 closed int (x dy - y dx), structure plus the inlet chord.

    ``x``, ``Dx`` at the quadrature points (E, Q, 2); ``hinges`` = [lower, upper]: the
    chord runs from the upper hinge X_N to the lower hinge X_0.
    """
    cross = x[..., 0] * Dx[..., 1] - x[..., 1] * Dx[..., 0]
    lower, upper = hinges
    chord = upper[0] * lower[1] - upper[1] * lower[0]
    return 0.5 * float(np.sum(mesh.weights * cross) + chord)


def area_gradient(mesh: HermiteMesh, Dx: np.ndarray) -> np.ndarray:
    """Element vectors of A'(x; w) = (w, J Dx) = int w . n |Dx| ds."""
    normal = (mesh.weights[:, :, None] * Dx) @ ROTATION.T                    # (E, Q, 2)
    return np.matmul(mesh.N.transpose(0, 2, 1), normal)


def _traction_at_points(mesh: HermiteMesh, traction: np.ndarray) -> np.ndarray:
    """Piecewise-linear nodal traction (n_nodes, 2) at the quadrature points (E, Q, 2)."""
    xi = mesh.xi[None, :, None]
    return traction[:-1, None, :] * (1.0 - xi) + traction[1:, None, :] * xi


def traction_load(mesh: HermiteMesh, Dx: np.ndarray, traction: np.ndarray) -> np.ndarray:
    """Element vectors of F(x; w) = int T . w |Dx| ds (T per current length)."""
    stretch = np.linalg.norm(Dx, axis=-1)
    load = (mesh.weights * stretch)[:, :, None] * _traction_at_points(mesh, traction)
    return np.matmul(mesh.N.transpose(0, 2, 1), load)


def traction_load_tangent(mesh: HermiteMesh, Dx: np.ndarray,
                          traction: np.ndarray) -> np.ndarray:
    """Element matrices of F'(x; u, w) = int (T . w) (Dx . Du) / |Dx| ds (traction fixed)."""
    stretch = np.linalg.norm(Dx, axis=-1)
    t = _traction_at_points(mesh, traction)
    weighted = mesh.weights / stretch
    return np.einsum("eq,eqa,eqb,eqk,eqm->eabkm", weighted, mesh.N, mesh.DN, t, Dx,
                     optimize=True)

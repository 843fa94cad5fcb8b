"""Variational forms of the membrane, each with its residual and its exact tangent.

Conventions: integrals run over the reference arc length s (docs/design.md#units); D = d/ds;
fields at the quadrature points are (Q, E, 2), element vectors (4, E, 2) and element
matrices (4, 4, E, 2, 2), as `HermiteMesh` integrates and assembles them (the membrane
form's element loops are compiled, `structure_node.kernels.element_loops`; the solver assembles the
same element terms there, in one pass per residual or tangent). The rotation
J(a_x, a_y) = (a_y, -a_x) turns the counter-clockwise tangent into the outward normal,
n |Dx| = J Dx.

Forms (w a test function, u a tangent direction):

- membrane  a(x; w) = (f(|Dx|) Dx, Dw) with
  string          f = c (1 - 1/|Dx|),   energy c/2 (|Dx| - 1)^2
  kirchhoff-love  f = c_k (|Dx|^2 - 1), energy c_k/4 (|Dx|^2 - 1)^2,  c_k = c / 2;
  tangent (C Du, Dw) with C = f I + g Dx Dx^T, g = f'(nu)/nu (c/nu^3 resp. 2 c_k).
- bending   d (D2x, D2w)                      (linear: constant matrix)
- mass      rho (x, w)                        (linear: constant matrix)
- traction  the fluid's load, the power conjugate of what the fluid sees
  (`structure_node.transfer`).
- area      A(x) = 1/2 int (x Dy - y Dx) ds + 1/2 (X_N x X_0) (inlet chord, fixed),
  first variation A'(x; w) = (w, J Dx) (integrated by parts; w = 0 at the hinges),
  second variation A''(u, w) = (w, J Du), constant.
"""

from __future__ import annotations

import numpy as np

from structure_node.hermite import HermiteMesh
from structure_node.kernels import element_loops

__all__ = [
    "MembraneForm",
    "area",
    "area_gradient",
    "area_hessian",
    "BendingForce",
    "ElementOperator",
    "bending_matrix",
    "inlet_chord",
    "mass_matrix",
]

ROTATION = np.array([[0.0, 1.0], [-1.0, 0.0]])
"""J: (J a)_k = ROTATION[k, m] a_m = (a_y, -a_x), the outward normal of a CCW tangent."""


def _times_identity(weights: np.ndarray) -> np.ndarray:
    """(Q, E) weights -> (Q, E, 2, 2) densities weights * delta_km."""
    return weights[:, :, None, None] * np.eye(2)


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

    @property
    def kirchhoff(self) -> bool:
        """The Kirchhoff-Love law (else the string's), as the kernels take it."""
        return self.model == "kirchhoff-love"

    def coefficients(self, stretch: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """f(nu) and g(nu) = f'(nu)/nu of the tension law at stretches nu
        (`element_loops.tension`)."""
        return element_loops.tension(np.asarray(stretch, dtype=float), float(self.stiffness),
                               self.kirchhoff)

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
        """Element vectors of (f Dx, Dw), (4, E, 2) (`element_loops.membrane_vectors`)."""
        mesh = self.mesh
        return element_loops.membrane_vectors(np.ascontiguousarray(Dx, dtype=float), mesh.weights,
                                        mesh.tables[1], mesh.lengths, float(self.stiffness),
                                        self.kirchhoff)

    def tangent(self, Dx: np.ndarray) -> np.ndarray:
        """Element matrices of (C Du, Dw), C = f I + g Dx Dx^T, (4, 4, E, 2, 2)
        (`element_loops.membrane_matrices`)."""
        mesh = self.mesh
        return element_loops.membrane_matrices(np.ascontiguousarray(Dx, dtype=float), mesh.weights,
                                         mesh.tables[1], mesh.lengths, float(self.stiffness),
                                         self.kirchhoff)


def bending_matrix(mesh: HermiteMesh, bending: float) -> np.ndarray:
    """Element matrices of d (D2u, D2w)."""
    return mesh.integrate_matrix(2, 2, _times_identity(bending * mesh.weights))


class ElementOperator:
    """The assembled matrix of element matrices, applied element by element:
    ``operator @ dofs`` = sum_e K_e u_e over all dofs (`element_loops.element_products`).

    Parameters
    ----------
    mesh : HermiteMesh
    matrices : (4, 4, E, 2, 2) element matrices.

    Attributes
    ----------
    stacked : ndarray, shape (E, 8, 8)
        One 8 x 8 matrix per element, rows and columns the local dofs i = 2 a + k.
    """

    relative = False
    """Positions relative to each element's first node (`BendingForce`)."""

    def __init__(self, mesh: HermiteMesh, matrices: np.ndarray) -> None:
        self.mesh = mesh
        # (a, b, e, k, m) -> (e, (a, k), (b, m))
        self.stacked = np.ascontiguousarray(
            matrices.transpose(2, 0, 3, 1, 4).reshape(mesh.elements, 8, 8))

    def __matmul__(self, dofs: np.ndarray) -> np.ndarray:
        return element_loops.element_products(self.stacked, np.ascontiguousarray(dofs, dtype=float),
                                        self.relative)


class BendingForce(ElementOperator):
    """The global vector of d (D2x, D2w), ``force(dofs)``, evaluated element by element on
    positions relative to the element's first node.

    Why: D2 of a translation vanishes, so this is the same force as ``B @ dofs`` in exact
    arithmetic, but its round-off is eps d / h^2 instead of eps d |x| / h^3, which on the
    tiny hinge elements (h ~ 1e-5) is the difference between a Newton residual that
    converges and one that stalls at the round-off of the bending term.

    Parameters
    ----------
    mesh : HermiteMesh
    matrices : (4, 4, E, 2, 2) element matrices of :func:`bending_matrix`.
    """

    relative = True

    def __call__(self, dofs: np.ndarray) -> np.ndarray:
        return self @ dofs


def mass_matrix(mesh: HermiteMesh, density: float) -> np.ndarray:
    """Element matrices of the consistent mass rho (u, w)."""
    return mesh.integrate_matrix(0, 0, _times_identity(density * mesh.weights))


def area_hessian(mesh: HermiteMesh) -> np.ndarray:
    """Element matrices of A''(u, w) = (w, J Du) (symmetric once assembled on free dofs)."""
    return mesh.integrate_matrix(0, 1, mesh.weights[:, :, None, None] * ROTATION)


def area(mesh: HermiteMesh, x: np.ndarray, Dx: np.ndarray, hinges: np.ndarray) -> float:
    """Enclosed area 1/2 closed int (x dy - y dx), structure plus the inlet chord.

    ``x``, ``Dx`` at the quadrature points (Q, E, 2); ``hinges`` = [lower, upper]: the
    chord runs from the upper hinge X_N to the lower hinge X_0.
    """
    cross = x[..., 0] * Dx[..., 1] - x[..., 1] * Dx[..., 0]
    return 0.5 * float(np.sum(mesh.weights * cross) + inlet_chord(hinges))


def inlet_chord(hinges: np.ndarray) -> float:
    """X_N x X_0 = int (x dy - y dx) along the inlet chord from the upper hinge X_N to the
    lower hinge X_0 (``hinges`` = [lower, upper]), the chord's part of twice the area."""
    lower, upper = hinges
    return float(upper[0] * lower[1] - upper[1] * lower[0])


def area_gradient(mesh: HermiteMesh, Dx: np.ndarray) -> np.ndarray:
    """Element vectors of A'(x; w) = (w, J Dx) = int w . n |Dx| ds."""
    return mesh.integrate_vector(0, mesh.weights[:, :, None] * (Dx @ ROTATION.T))

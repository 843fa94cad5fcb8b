"""Cubic Hermite elements on the arc-length parameter, with Gauss-Legendre quadrature.

Element e covers [s_e, s_{e+1}] of length h_e; with xi = (s - s_e) / h_e in [0, 1] the
shape functions for the local dofs (x_e, Dx_e, x_{e+1}, Dx_{e+1}) are::

    N_0 = 1 - 3 xi^2 + 2 xi^3        N_1 = h (xi - 2 xi^2 + xi^3)
    N_2 = 3 xi^2 - 2 xi^3            N_3 = h (-xi^2 + xi^3)

where D = d/ds is the derivative with respect to the reference arc length, so the slope
dofs are Dx at the nodes and the curve is C^1 in s.

Global dof vector: per node [x, y, Dx_x, Dx_y], 4 dofs per node, so element e owns the
contiguous global dofs 4 e ... 4 e + 7, in the local order l = 2 a + k (a = shape
function, k = component). The hinges fix the position dofs of the first and last node;
the slopes there are free (zero moment is the natural condition).

Element arrays are vectorised over (element, quadrature point); assembly is `bincount`
on index arrays built once.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import sparse

__all__ = ["BANDWIDTH", "BAND_ROWS", "HermiteMesh"]

BANDWIDTH = 7
"""Half bandwidth of the free-dof matrices (8 dofs per element, see `HermiteMesh`)."""

BAND_ROWS = 3 * BANDWIDTH + 1
"""Rows of LAPACK ``gbsv`` band storage: BANDWIDTH workspace rows for the pivoting fill-in,
then the 2 BANDWIDTH + 1 diagonals; A[i, j] sits in row 2 BANDWIDTH + i - j."""


def _shape_functions(xi: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, ...]:
    """N, DN, D2N at reference points xi for element lengths h: shapes (E, Q, 4)."""
    x = xi[None, :]
    hh = h[:, None]
    one = np.ones_like(hh * x)
    values = np.stack(
        [1 - 3 * x**2 + 2 * x**3 + 0 * hh, hh * (x - 2 * x**2 + x**3),
         3 * x**2 - 2 * x**3 + 0 * hh, hh * (-(x**2) + x**3)], axis=-1)
    first = np.stack(
        [(-6 * x + 6 * x**2) / hh, (1 - 4 * x + 3 * x**2) * one,
         (6 * x - 6 * x**2) / hh, (-2 * x + 3 * x**2) * one], axis=-1)
    second = np.stack(
        [(-6 + 12 * x) / hh**2, (-4 + 6 * x) / hh,
         (6 - 12 * x) / hh**2, (-2 + 6 * x) / hh], axis=-1)
    return values, first, second


@dataclass
class HermiteMesh:
    """Hermite elements on the node parameters s, with their quadrature data.

    Parameters
    ----------
    node_parameters : ndarray, shape (N + 1,)
        Reference arc-length parameters of the nodes.
    quadrature_points : int
        Gauss-Legendre points per element.

    Attributes
    ----------
    N, DN, D2N : ndarray, shape (E, Q, 4)
        Shape functions and their first and second s-derivatives at the quadrature points.
    weights : ndarray, shape (E, Q)
        Quadrature weights times h_e (integrals over the reference parameter s).
    xi : ndarray, shape (Q,)
        Quadrature points on [0, 1] (for fields linear in xi, e.g. the traction).
    free : ndarray
        Global indices of the free dofs (all but the hinge positions).
    """

    node_parameters: np.ndarray
    quadrature_points: int = 6
    N: np.ndarray = field(init=False, repr=False)
    DN: np.ndarray = field(init=False, repr=False)
    D2N: np.ndarray = field(init=False, repr=False)
    weights: np.ndarray = field(init=False, repr=False)
    xi: np.ndarray = field(init=False, repr=False)
    free: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        s = np.asarray(self.node_parameters, dtype=float)
        self.node_parameters = s
        h = np.diff(s)
        points, weights = np.polynomial.legendre.leggauss(self.quadrature_points)
        self.xi = 0.5 * (points + 1.0)
        self.weights = 0.5 * weights[None, :] * h[:, None]
        self.N, self.DN, self.D2N = _shape_functions(self.xi, h)
        n_dofs = self.n_dofs
        fixed = np.array([0, 1, n_dofs - 4, n_dofs - 3])
        self.free = np.setdiff1d(np.arange(n_dofs), fixed)
        self._build_indices()

    @property
    def elements(self) -> int:
        """Number of elements E."""
        return len(self.node_parameters) - 1

    @property
    def n_nodes(self) -> int:
        """Number of nodes E + 1."""
        return len(self.node_parameters)

    @property
    def n_dofs(self) -> int:
        """Total dofs 4 (E + 1), hinge positions included."""
        return 4 * self.n_nodes

    @property
    def n_free(self) -> int:
        """Free dofs (unknowns without the multiplier)."""
        return self.n_dofs - 4

    def _build_indices(self) -> None:
        elements = self.elements
        local = np.arange(8)
        rows = 4 * np.arange(elements)[:, None] + local[None, :]        # (E, 8) global
        free_index = np.full(self.n_dofs, -1)
        free_index[self.free] = np.arange(self.n_free)
        frows = free_index[rows]
        # Element matrices are produced in the order (e, a, b, k, m); local l = 2 a + k.
        a, b, k, m = np.meshgrid(np.arange(4), np.arange(4), np.arange(2), np.arange(2),
                                 indexing="ij")
        row_local = (2 * a + k).ravel()
        col_local = (2 * b + m).ravel()
        i = frows[:, row_local]
        j = frows[:, col_local]
        keep = (i >= 0) & (j >= 0)
        n = self.n_free
        self._band_keep = keep
        self._band_index = ((2 * BANDWIDTH + i - j) * n + j)[keep]
        self._dense_rows = rows[:, row_local]
        self._dense_cols = rows[:, col_local]
        self._vector_index = rows.ravel()

    # -- fields ----------------------------------------------------------------------

    def element_dofs(self, dofs: np.ndarray) -> np.ndarray:
        """Gather the global dof vector (4 (E+1),) into element dofs U[e, a, k], (E, 4, 2)."""
        nodal = dofs.reshape(self.n_nodes, 4)
        return np.concatenate([nodal[:-1], nodal[1:]], axis=1).reshape(self.elements, 4, 2)

    def interpolate(self, dofs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """x, Dx, D2x at the quadrature points, each (E, Q, 2)."""
        u = self.element_dofs(dofs)
        return (np.matmul(self.N, u), np.matmul(self.DN, u), np.matmul(self.D2N, u))

    # -- assembly --------------------------------------------------------------------

    def assemble_vector(self, element_vectors: np.ndarray) -> np.ndarray:
        """Sum element vectors (E, 4, 2) or (E, 8) into the global vector (4 (E+1),)."""
        return np.bincount(self._vector_index, weights=element_vectors.ravel(),
                           minlength=self.n_dofs)

    def assemble_banded(self, element_matrices: np.ndarray) -> np.ndarray:
        """Free-dof matrix in LAPACK ``gbsv`` band storage, shape (BAND_ROWS, n_free).

        ``element_matrices`` has shape (E, 4, 4, 2, 2) in the order (e, a, b, k, m) and
        entry A[i, j] goes to ``ab[2 BANDWIDTH + i - j, j]``.
        """
        n = self.n_free
        values = element_matrices.reshape(self.elements, -1)[self._band_keep]
        return np.bincount(self._band_index, weights=values,
                           minlength=BAND_ROWS * n).reshape(BAND_ROWS, n)

    def assemble_sparse(self, element_matrices: np.ndarray) -> sparse.csr_matrix:
        """Sparse (CSR) matrix over all dofs, hinge dofs included."""
        return sparse.coo_matrix(
            (element_matrices.reshape(self.elements, -1).ravel(),
             (self._dense_rows.ravel(), self._dense_cols.ravel())),
            shape=(self.n_dofs, self.n_dofs)).tocsr()

    def banded_to_dense(self, ab: np.ndarray) -> np.ndarray:
        """Free-dof dense matrix from band storage (for tests)."""
        n = self.n_free
        out = np.zeros((n, n))
        for offset in range(-BANDWIDTH, BANDWIDTH + 1):
            j = np.arange(max(0, -offset), min(n, n - offset))
            out[j + offset, j] = ab[2 * BANDWIDTH + offset, j]
        return out

"""Cubic Hermite elements on the arc-length parameter, with Gauss-Legendre quadrature.

Element e covers [s_e, s_{e+1}] of length h_e; with xi = (s - s_e) / h_e in [0, 1] the
shape functions for the local dofs (x_e, Dx_e, x_{e+1}, Dx_{e+1}) are::

    N_0 = 1 - 3 xi^2 + 2 xi^3        N_1 = h (xi - 2 xi^2 + xi^3)
    N_2 = 3 xi^2 - 2 xi^3            N_3 = h (-xi^2 + xi^3)

where D = d/ds is the derivative with respect to the reference arc length, so the slope
dofs are Dx at the nodes and the curve is C^1 in s.

Every derivative order factorises into a reference table on [0, 1] times a per-element
scaling, D^j N_a(s) = hat_j[q, a] * scale_j[a, e] (scale_0 = [1, h, 1, h],
scale_1 = [1/h, 1, 1/h, 1], scale_2 = [1/h^2, 1/h, 1/h^2, 1/h]), so interpolation and
integration over all elements are compiled loops over the elements
(:mod:`structure_node.kernels`) or single matrix products (the element matrices built once).

Layouts: fields at the quadrature points are (Q, E, 2) (point, element, component);
element vectors are (4, E, 2) (shape function a, element, component k); element matrices
(4, 4, E, 2, 2) (a, b, e, k, m). Global dof vector: per node [x, y, Dx_x, Dx_y], so the
local dof (a, k) of element e is the global dof 4 e + 2 a + k. The hinges fix the
position dofs of the first and last node; the slopes there are free (zero moment is the
natural condition). Assembly of the constant matrices is `bincount` on index arrays built
once; the solver's residual and tangent are assembled by the kernels.

Interface points (docs/design.md#interface-transfer): with k = ``interface_points`` the P1
interface handed to the fluid has the points xi = j/k, j = 0..k-1, of every element plus the
last end point, n_interface = k E + 1, in the order of s (k = 1: the element end points).
The fluid's traction is piecewise linear between consecutive interface points, so the load
term integrates each of the k sub-intervals of an element with its own Q Gauss points: the
load rule has k Q points per element (``load_*``; for k = 1 it IS the main rule, the same
arrays, so results are bit-identical to the end-point interface). ``corner_values`` are the
shape functions at the k + 1 panel end points xi = l/k, l = 0..k, of an element.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from structure_node.kernels import element_loops
from structure_node.kernels.banded import BAND_ROWS, BANDWIDTH  # declared with the band solver

if TYPE_CHECKING:
    from scipy import sparse

__all__ = ["BANDWIDTH", "BAND_ROWS", "HermiteMesh"]


def _reference_tables(xi: np.ndarray) -> np.ndarray:
    """hat_0, hat_1, hat_2 stacked, (3, Q, 4): shape functions and xi-derivatives, h = 1."""
    x = xi[:, None]
    values = np.hstack([1 - 3 * x**2 + 2 * x**3, x - 2 * x**2 + x**3,
                        3 * x**2 - 2 * x**3, -(x**2) + x**3])
    first = np.hstack([-6 * x + 6 * x**2, 1 - 4 * x + 3 * x**2,
                       6 * x - 6 * x**2, -2 * x + 3 * x**2])
    second = np.hstack([-6 + 12 * x, -4 + 6 * x, 6 - 12 * x, -2 + 6 * x])
    return np.stack([values, first, second])


@dataclass
class HermiteMesh:
    """Hermite elements on the node parameters s, with their quadrature data.

    Parameters
    ----------
    node_parameters : ndarray, shape (N + 1,)
        Reference arc-length parameters of the nodes.
    quadrature_points : int
        Gauss-Legendre points per element.
    interface_points : int
        k >= 1, P1 interface segments per element (module docstring).

    Attributes
    ----------
    lengths : ndarray, shape (E,)
        Element lengths h_e.
    weights : ndarray, shape (Q, E)
        Quadrature weights times h_e (integrals over the reference parameter s).
    xi : ndarray, shape (Q,)
        Quadrature points on [0, 1] (for fields linear in xi, e.g. the traction).
    free : ndarray
        Global indices of the free dofs (all but the hinge positions).
    free_index : ndarray of int, shape (4 (E + 1),)
        The free index of every global dof, -1 for the hinge positions.
    tables : ndarray, shape (3, Q, 4)
        hat_0, hat_1, hat_2 at the quadrature points.
    load_points : int
        Points per element of the load rule, k Q.
    load_tables : ndarray, shape (3, k Q, 4)
        hat_0, hat_1, hat_2 at the load rule's points (``tables`` for k = 1).
    load_weights : ndarray, shape (k Q, E)
        Weights of the load rule times h_e (Q Gauss points on each of the k sub-intervals).
    load_segment, load_xi : ndarray, shape (k Q,)
        Sub-interval j of each load point and its coordinate on that sub-interval, [0, 1]
        (for the traction, linear on each sub-interval).
    interface_parameters : ndarray, shape (k E + 1,)
        Reference parameters s of the interface points.
    corner_values : ndarray, shape (k + 1, 4)
        hat_0 at xi = l / k, l = 0..k (the panel end points of an element).
    """

    node_parameters: np.ndarray
    quadrature_points: int = 6
    interface_points: int = 1
    weights: np.ndarray = field(init=False, repr=False)
    xi: np.ndarray = field(init=False, repr=False)
    free: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        s = np.asarray(self.node_parameters, dtype=float)
        self.node_parameters = s
        h = np.diff(s)
        self.lengths = h
        points, weights = np.polynomial.legendre.leggauss(self.quadrature_points)
        self.xi = 0.5 * (points + 1.0)
        self.weights = 0.5 * weights[:, None] * h[None, :]
        self.tables = _reference_tables(self.xi)
        self._build_interface(s, h, points, weights)
        one = np.ones_like(h)
        self._scales = (np.stack([one, h, one, h]), np.stack([1 / h, one, 1 / h, one]),
                        np.stack([1 / h**2, 1 / h, 1 / h**2, 1 / h]))
        self._pair_cache: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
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
    def n_interface(self) -> int:
        """Number of P1 interface points k E + 1."""
        return self.interface_points * self.elements + 1

    @property
    def n_dofs(self) -> int:
        """Total dofs 4 (E + 1), hinge positions included."""
        return 4 * self.n_nodes

    @property
    def n_free(self) -> int:
        """Free dofs (unknowns without the multiplier)."""
        return self.n_dofs - 4

    def _build_interface(self, s: np.ndarray, h: np.ndarray, points: np.ndarray,
                         weights: np.ndarray) -> None:
        k = int(self.interface_points)
        if k < 1:
            raise ValueError(f"interface_points = {k}: expected an integer >= 1")
        self.interface_points = k
        Q = self.quadrature_points
        self.corner_values = _reference_tables(np.arange(k + 1) / k)[0]
        if k == 1:
            self.load_points = Q
            self.load_weights = self.weights
            self.load_segment = np.zeros(Q, dtype=int)
            self.load_xi = self.xi
            self.load_tables = self.tables
            self.interface_parameters = s.copy()
            self._interface_tables = None
            return
        self.load_points = k * Q
        self.load_segment = np.repeat(np.arange(k), Q)
        self.load_xi = np.tile(self.xi, k)
        self.load_weights = np.tile(0.5 * weights / k, k)[:, None] * h[None, :]
        self.load_tables = _reference_tables((self.load_segment + self.load_xi) / k)
        self._interface_tables = self.corner_values[:-1]                # (k, 4)
        inner = s[:-1, None] + h[:, None] * (np.arange(k) / k)[None, :]  # (E, k)
        self.interface_parameters = np.append(inner.ravel(), s[-1])

    def _build_indices(self) -> None:
        elements = self.elements
        a, e, k = np.meshgrid(np.arange(4), np.arange(elements), np.arange(2), indexing="ij")
        self._vector_index = (4 * e + 2 * a + k).ravel()
        a, b, e, k, m = np.meshgrid(np.arange(4), np.arange(4), np.arange(elements),
                                    np.arange(2), np.arange(2), indexing="ij")
        rows = (4 * e + 2 * a + k).ravel()
        cols = (4 * e + 2 * b + m).ravel()
        self._matrix_rows, self._matrix_cols = rows, cols
        free_index = np.full(self.n_dofs, -1, dtype=np.int64)
        free_index[self.free] = np.arange(self.n_free)
        self.free_index = free_index
        i, j = free_index[rows], free_index[cols]
        n = self.n_free
        # Entries of a hinge row or column go to one extra bin past the band, dropped.
        self._band_index = np.where((i >= 0) & (j >= 0), (2 * BANDWIDTH + i - j) * n + j,
                                    BAND_ROWS * n)

    # -- fields ----------------------------------------------------------------------

    def field(self, order: int, dofs: np.ndarray) -> np.ndarray:
        """D^order x at the quadrature points, (Q, E, 2)."""
        return self._field(self.tables[order], order, dofs)

    def _field(self, table: np.ndarray, order: int, dofs: np.ndarray) -> np.ndarray:
        return element_loops.fields(table, order, self.lengths,
                              np.ascontiguousarray(dofs, dtype=float))

    def interface_values(self, dofs: np.ndarray) -> np.ndarray:
        """The curve given by ``dofs`` at the interface points, (k E + 1, 2).

        Linear in the dofs, so the dof velocity gives the interface velocity. k = 1: the
        nodal positions themselves; k > 1: j = 0 and the last point are the nodal values
        too (N_0 = 1 and the other shape functions vanish exactly at xi = 0).
        """
        nodal = dofs.reshape(self.n_nodes, 4)[:, :2]
        if self._interface_tables is None:
            return nodal.copy()
        inner = self._field(self._interface_tables, 0, dofs)             # (k, E, 2)
        return np.concatenate([inner.transpose(1, 0, 2).reshape(-1, 2), nodal[-1:]])

    def interpolate(self, dofs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """x, Dx, D2x at the quadrature points, each (Q, E, 2)."""
        return self.field(0, dofs), self.field(1, dofs), self.field(2, dofs)

    def shape_values(self, order: int) -> np.ndarray:
        """D^order N_a at the quadrature points, (Q, E, 4) (for checks)."""
        return self.tables[order][:, None, :] * self._scales[order].T[None, :, :]

    # -- integration -----------------------------------------------------------------

    def integrate_vector(self, order: int, density: np.ndarray) -> np.ndarray:
        """Element vectors sum_q D^order N_a(q) density[q, e, k], (4, E, 2).

        ``density`` (Q, E, 2) already includes the quadrature weights.
        """
        table = self.tables[order]
        out = (table.T @ density.reshape(len(table), -1)).reshape(4, self.elements, 2)
        out *= self._scales[order][:, :, None]
        return out

    def integrate_matrix(self, order_test: int, order_trial: int,
                         density: np.ndarray) -> np.ndarray:
        """Element matrices sum_q D^i N_a D^j N_b density[q, e, k, m], (4, 4, E, 2, 2).

        ``density`` (Q, E, 2, 2) already includes the quadrature weights; i = order_test
        (rows, the test function), j = order_trial (columns).
        """
        tables = self.tables
        key = (order_test, order_trial)
        if key not in self._pair_cache:
            pairs = (tables[order_test][:, :, None]
                     * tables[order_trial][:, None, :]).reshape(-1, 16).T
            scale = (self._scales[order_test][:, None, :]
                     * self._scales[order_trial][None, :, :]).reshape(16, self.elements, 1)
            self._pair_cache[key] = (np.ascontiguousarray(pairs), scale)
        pairs, scale = self._pair_cache[key]
        table = (pairs @ density.reshape(len(tables[0]), -1)).reshape(16, self.elements, 4)
        table *= scale
        return table.reshape(4, 4, self.elements, 2, 2)

    # -- assembly --------------------------------------------------------------------

    def assemble_vector(self, element_vectors: np.ndarray) -> np.ndarray:
        """Sum element vectors (4, E, 2) into the global vector (4 (E+1),)."""
        return np.bincount(self._vector_index, weights=element_vectors.ravel(),
                           minlength=self.n_dofs)

    def assemble_banded(self, element_matrices: np.ndarray) -> np.ndarray:
        """Free-dof matrix in LAPACK ``gbsv`` band storage, shape (BAND_ROWS, n_free),
        column-major (as the kernels' bands, `kernels.banded`).

        ``element_matrices`` (4, 4, E, 2, 2); entry A[i, j] goes to
        ``ab[2 BANDWIDTH + i - j, j]``.
        """
        n = self.n_free
        band = np.bincount(self._band_index, weights=element_matrices.ravel(),
                           minlength=BAND_ROWS * n + 1)
        return np.asfortranarray(band[:-1].reshape(BAND_ROWS, n))

    def assemble_sparse(self, element_matrices: np.ndarray) -> sparse.csr_matrix:
        """Sparse (CSR) matrix over all dofs, hinge dofs included (for tests and studies:
        the solver works on band storage, so scipy.sparse, 0.1 s to import, is imported
        here and not by a structure node)."""
        from scipy import sparse

        return sparse.coo_matrix((element_matrices.ravel(),
                                  (self._matrix_rows, self._matrix_cols)),
                                 shape=(self.n_dofs, self.n_dofs)).tocsr()

    def banded_to_dense(self, ab: np.ndarray) -> np.ndarray:
        """Free-dof dense matrix from band storage (for tests and comparisons)."""
        n = self.n_free
        out = np.zeros((n, n))
        for offset in range(-BANDWIDTH, BANDWIDTH + 1):
            j = np.arange(max(0, -offset), min(n, n - offset))
            out[j + offset, j] = ab[2 * BANDWIDTH + offset, j]
        return out

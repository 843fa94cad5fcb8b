"""The compiled kernels against independent references: LAPACK's banded solver, the
forms' element matrices assembled by `HermiteMesh`, numpy interpolation; and their caches
against the sources they were compiled from.

The band kernels keep their band in column-major order (`structure_node.kernels`); any
layout must give the same numbers, so both are checked where a band is an input.
"""

from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import lapack
from step_problems import random_dynamic_step

from inflatables.numba_cache import kernel_cache_folder
from structure_node import forms
from structure_node.config import GeometrySettings, StructureSettings
from structure_node.geometry import reference_curve
from structure_node.hermite import BAND_ROWS, BANDWIDTH
from structure_node.kernels import banded, element_loops, newton_system
from structure_node.solver import StructureSolver


def _random_band(n: int, rng: np.random.Generator) -> np.ndarray:
    """A band matrix with kl = ku = BANDWIDTH whose diagonal is small against the entries
    below it, so that partial pivoting swaps rows in nearly every column."""
    band = np.zeros((BAND_ROWS, n))
    band[BANDWIDTH:] = rng.standard_normal((2 * BANDWIDTH + 1, n))
    band[2 * BANDWIDTH] *= 1e-3
    return band


@pytest.fixture(scope="module")
def pancake():
    """A dynamic step's solver, state and problem on a pancake with hinge refinement
    (hinge elements whose scatter drops rows and columns, interior ones that do not)."""
    solver = StructureSolver(reference_curve(GeometrySettings(elements=24)), StructureSettings())
    return solver, *random_dynamic_step(solver, 11, solver.mesh.n_interface)


@pytest.mark.parametrize("order", ["F", "C"])
@pytest.mark.parametrize("n", [5, 9, 60])
def test_banded_solve_is_lapack_dgbsv_bit_for_bit(order, n):
    rng = np.random.default_rng(n)
    band = _random_band(n, rng)
    rhs = rng.standard_normal((n, 2))
    factors, _, expected, info = lapack.dgbsv(BANDWIDTH, BANDWIDTH, band, rhs)
    assert info == 0
    ours, solution = np.array(band, order=order), rhs.copy()
    assert banded.banded_solve(ours, solution) == 0
    np.testing.assert_array_equal(solution, expected)
    np.testing.assert_array_equal(ours, factors)


def test_banded_solve_of_a_tangent_is_lapack_dgbsv_bit_for_bit(pancake):
    solver, dofs, pressure, problem = pancake
    evaluation = solver._evaluate(dofs, pressure, problem)
    band = solver._tangent(dofs, evaluation.slopes, pressure, problem)
    assert band.flags.f_contiguous
    rhs = np.stack([evaluation.residual, evaluation.area_gradient], axis=1)
    _, _, expected, info = lapack.dgbsv(BANDWIDTH, BANDWIDTH, band, rhs)
    assert info == 0
    solution = rhs.copy()
    assert banded.banded_solve(band.copy(order="F"), solution) == 0
    np.testing.assert_array_equal(solution, expected)


def test_banded_solve_reports_an_exact_zero_pivot():
    band = _random_band(12, np.random.default_rng(3))
    band[BANDWIDTH:, 4] = 0.0                      # column 4 of A is zero
    assert banded.banded_solve(np.asfortranarray(band), np.ones((12, 1))) == 5


def test_step_tangent_is_the_assembled_element_matrices(pancake):
    """K = a'(x) + bending + w M - lambda A'' - F'(x) of `newton_system.step_tangent` (its
    own scatter, with and without hinge dofs) equals the forms' element matrices assembled
    by `HermiteMesh.assemble_banded` (summed in another order: equal to round-off)."""
    solver, dofs, pressure, problem = pancake
    mesh, inertia, traction, previous = solver.mesh, problem[0], problem[1], problem[4]
    evaluation = solver._evaluate(dofs, pressure, problem)
    band = solver._tangent(dofs, evaluation.slopes, pressure, problem)
    elements = (solver.membrane.tangent(evaluation.slopes)
                - solver.transfer.load_tangent(dofs, previous, traction)
                + forms.bending_matrix(mesh, solver.structure.bending)
                + inertia.mass_weight * forms.mass_matrix(mesh, solver.structure.density)
                - pressure * forms.area_hessian(mesh))
    expected = mesh.assemble_banded(elements)
    scale = np.abs(expected).max()
    np.testing.assert_allclose(band, expected, rtol=0.0, atol=1e-13 * scale)
    np.testing.assert_array_equal(band[:BANDWIDTH], 0.0)


@pytest.mark.parametrize("order", [0, 1, 2])
def test_fields_are_the_shape_functions_times_the_dofs(pancake, order):
    solver, dofs, _, _ = pancake
    mesh = solver.mesh
    local = np.stack([dofs[4 * e: 4 * e + 8].reshape(4, 2) for e in range(mesh.elements)])
    expected = np.einsum("qea,eak->qek", mesh.shape_values(order), local)
    field = element_loops.fields(mesh.tables[order], order, mesh.lengths, dofs)
    np.testing.assert_allclose(field, expected, rtol=0.0,
                               atol=1e-14 * np.abs(expected).max())


def test_no_kernel_cache_is_older_than_the_kernels_compiled_into_it():
    """numba's cache of a kernel notices changes of the kernel's own file only, and
    `newton_system`'s kernels compile `element_loops`' element terms and `banded`'s
    BANDWIDTH into their own cache (`structure_node.kernels`): a cache of `newton_system`
    written before the last change of those files may hold their old code."""
    source = Path(newton_system.__file__)
    compiled_in = max(Path(module.__file__).stat().st_mtime
                      for module in (element_loops, banded))
    folder = kernel_cache_folder(source)  # numba's cache of this package's kernels
    caches = folder.glob(f"{source.stem}.*.nbi")
    stale = sorted(cache.name for cache in caches if cache.stat().st_mtime < compiled_in)
    assert not stale, f"stale numba caches, delete {folder}/{source.stem}.*: {stale}"

"""Every form's tangent against central finite differences of its residual.

The dofs are a perturbed pancake (stretched and compressed, so that both signs of the
strain are tested); the error measure is the relative max-norm error of the whole
tangent matrix (or gradient), which must be below 1e-6.
"""

import numpy as np
import pytest
from finite_differences import fd_jacobian, relative_error

from structure_node import forms
from structure_node.geometry import pancake_curve
from structure_node.hermite import HermiteMesh


@pytest.fixture(scope="module")
def setup():
    curve = pancake_curve(0.4, 1.0, 6)
    mesh = HermiteMesh(curve.node_parameters, 6)
    rng = np.random.default_rng(7)
    dofs = curve.initial_dofs().ravel()
    dofs = dofs + 0.05 * rng.standard_normal(dofs.size)
    dofs[[0, 1, -4, -3]] = curve.hinges.ravel()
    traction = rng.standard_normal((mesh.n_nodes, 2))
    return mesh, dofs, traction, curve.hinges


@pytest.mark.parametrize("model", ["string", "kirchhoff-love"])
def test_membrane_tangent_and_residual(setup, model):
    mesh, dofs, _, _ = setup
    form = forms.MembraneForm(mesh, model, stiffness=1.3)

    def residual(q):
        return mesh.assemble_vector(form.residual(mesh.interpolate(q)[1]))

    tangent = mesh.assemble_sparse(form.tangent(mesh.interpolate(dofs)[1])).toarray()
    assert relative_error(tangent, fd_jacobian(residual, dofs)) < 1e-6
    np.testing.assert_allclose(tangent, tangent.T, atol=1e-12 * np.abs(tangent).max())
    energy_gradient = fd_jacobian(
        lambda q: np.array([form.energy(mesh.interpolate(q)[1])]), dofs)[0]
    assert relative_error(residual(dofs), energy_gradient) < 1e-6


def test_kirchhoff_love_uses_half_stiffness(setup):
    """Both tension laws have slope c at nu = 1 (small-strain agreement, docs/design.md#models)."""
    mesh = setup[0]
    nu = 1.0 + np.array([-1e-7, 1e-7])
    for model in ("string", "kirchhoff-love"):
        f, _ = forms.MembraneForm(mesh, model, 2.0).coefficients(nu)
        tension = f * nu
        assert (tension[1] - tension[0]) / 2e-7 == pytest.approx(2.0, rel=1e-6)


@pytest.mark.parametrize("matrix", [forms.bending_matrix, forms.mass_matrix])
def test_linear_forms(setup, matrix):
    """Bending and mass: the matrix is the Hessian of the quadratic energy 1/2 u^T A u."""
    mesh, dofs, _, _ = setup
    a = mesh.assemble_sparse(matrix(mesh, 0.7)).toarray()
    np.testing.assert_allclose(a, a.T, atol=1e-14 * np.abs(a).max())
    assert relative_error(a, fd_jacobian(lambda q: a @ q, dofs)) < 1e-9
    # mass: (x, x) equals rho int |x|^2 by direct quadrature; bending: rho int |D2x|^2
    x, _, d2x = mesh.interpolate(dofs)
    field = x if matrix is forms.mass_matrix else d2x
    assert dofs @ a @ dofs == pytest.approx(0.7 * np.sum(mesh.weights * (field**2).sum(-1)))


def test_area_first_and_second_variation(setup):
    mesh, dofs, _, hinges = setup
    free = mesh.free

    def area_of_free(z):
        q = dofs.copy()
        q[free] = z
        x, Dx, _ = mesh.interpolate(q)
        return np.array([forms.area(mesh, x, Dx, hinges)])

    def gradient_of_free(z):
        q = dofs.copy()
        q[free] = z
        return mesh.assemble_vector(forms.area_gradient(mesh, mesh.interpolate(q)[1]))[free]

    gradient = gradient_of_free(dofs[free])
    assert relative_error(gradient, fd_jacobian(area_of_free, dofs[free])[0]) < 1e-6
    hessian = mesh.assemble_sparse(forms.area_hessian(mesh)).toarray()[np.ix_(free, free)]
    assert relative_error(hessian, fd_jacobian(gradient_of_free, dofs[free])) < 1e-6
    np.testing.assert_allclose(hessian, hessian.T, atol=1e-13)
    # the gradient is linear in the dofs: A'(x) = A'' x on free rows (all columns)
    full = mesh.assemble_sparse(forms.area_hessian(mesh)).toarray()
    np.testing.assert_allclose((full @ dofs)[free], gradient, atol=1e-13)


def test_bending_force_is_the_bending_matrix_and_translation_invariant():
    """forms.BendingForce equals B @ x, and translating the membrane far away changes it by
    less than the sparse product's round-off does (positions relative to each element;
    measured with elements of 9e-5 at the hinges: 4e-11 against 1.4e-10 of max |f|)."""
    from structure_node.geometry import pancake_curve

    curve = pancake_curve(1.0 / 3.0, 9.0, 64, 4.0, True, 10)
    mesh = HermiteMesh(curve.node_parameters, 6)
    elements = forms.bending_matrix(mesh, 1e-6)
    matrix = mesh.assemble_sparse(elements)
    dofs = curve.initial_dofs().ravel() + 1e-3 * np.random.default_rng(0).standard_normal(
        4 * mesh.n_nodes)
    bending = forms.BendingForce(mesh, elements)
    force = bending(dofs)
    scale = np.abs(force).max()
    assert np.abs(force - matrix @ dofs).max() < 1e-12 * scale
    far = dofs + np.tile([1e3, -2e3, 0.0, 0.0], mesh.n_nodes)
    moved = np.abs(bending(far) - force).max()
    before = np.abs(matrix @ far - matrix @ dofs).max()
    assert moved < 1e-10 * scale and moved < before

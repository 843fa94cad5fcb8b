"""The interface transfer on a given Hermite curve and motion (no time stepping).

What the fluid sees (nodal velocities plus each panel's exact flux) and the load the
structure gets back (the power conjugate), docs/design.md#interface-transfer:

- every wall panel of the fluid carries the membrane's swept-area rate over its piece,
  and in total the enclosed area's rate of change, to round-off;
- the power the fluid receives equals the power the structure gives, to round-off;
- rigid motions reach the fluid unchanged, so the load carries the fluid's net force and
  moment exactly;
- the load's tangent is exact.
"""

import numpy as np
import pytest
from finite_differences import fd_jacobian, relative_error

from fluid_node.models import inlet_contour, inlet_fractions
from structure_node import forms
from structure_node.geometry import pancake_curve
from structure_node.hermite import HermiteMesh
from structure_node.transfer import InterfaceTransfer

J = np.array([[0.0, 1.0], [-1.0, 0.0]])


def _motion(k, elements=10, seed=3):
    """A pancake mesh with k interface points per element, two perturbed states x0, x1
    (hinges fixed) and the backward-Euler velocity v = (x1 - x0) / dt."""
    curve = pancake_curve(1.0 / 3.0, 2.0, elements)
    mesh = HermiteMesh(curve.node_parameters, 6, k)
    rng = np.random.default_rng(seed)
    x0 = curve.initial_dofs().ravel()
    x1 = x0 + 0.03 * rng.standard_normal(x0.shape)
    for x in (x0, x1):
        x[[0, 1, -4, -3]] = curve.hinges.ravel()
    dt = 0.4
    return curve, mesh, InterfaceTransfer(mesh), x0, x1, (x1 - x0) / dt, dt, rng


def _area(mesh, curve, dofs):
    return forms.area(mesh, mesh.field(0, dofs), mesh.field(1, dofs), curve.hinges)


def _fluid_view(mesh, transfer, x0, x1, v):
    """The fluid's closed contour for this motion, with the inflow that balances it."""
    X, U = mesh.interface_values(x1), mesh.interface_values(v)
    flux = transfer.panel_flux(x1, x0, v)
    panels, V, bubble, diagnostics = inlet_contour(
        X, U, float(flux.sum()), inlet_fractions(8, 3), flux)
    return X, flux, panels, V, bubble, diagnostics


def _wall_power(panels, V, bubble, T):
    """int T . u over the wall panels (those between consecutive wall nodes, the first
    len(T) - 1 panels), T and u as the fluid represents them (3-point Gauss: exact for
    the linear traction times the P1 + quadratic-bubble velocity)."""
    points, weights = np.polynomial.legendre.leggauss(3)
    wall = len(T) - 1
    power = 0.0
    for xi, w in zip(0.5 * (points + 1.0), 0.5 * weights, strict=True):
        traction = (1 - xi) * T[:-1] + xi * T[1:]
        velocity = ((1 - xi) * V[:wall] + xi * V[1 : wall + 1]
                    + (6 * xi * (1 - xi) * bubble[:wall])[:, None] * panels.normals[:wall])
        power += w * np.sum(panels.lengths[:wall] * np.einsum("ij,ij->i", traction, velocity))
    return power


@pytest.mark.parametrize("k", [1, 2, 3])
def test_every_panel_carries_the_membranes_flux(k):
    curve, mesh, transfer, x0, x1, v, dt, _ = _motion(k)
    X, flux, panels, V, bubble, diagnostics = _fluid_view(mesh, transfer, x0, x1, v)
    # in total: the change of the enclosed area per time (backward Euler, exact)
    rate = (_area(mesh, curve, x1) - _area(mesh, curve, x0)) / dt
    assert flux.sum() == pytest.approx(rate, rel=1e-13)
    # panel by panel, on the fluid's side: P1 flux of V plus h beta
    wall = len(X) - 1
    nodal = panels.lengths[:wall] * np.einsum(
        "ij,ij->i", panels.normals[:wall], 0.5 * (V[:wall] + V[1 : wall + 1]))
    carried = nodal + panels.lengths[:wall] * bubble[:wall]
    scale = np.abs(flux).max()
    np.testing.assert_allclose(carried, flux, rtol=0, atol=1e-13 * scale)
    assert np.abs(bubble[wall:]).max() == 0.0          # the inlet carries no bubble
    assert diagnostics["flux_mismatch"] < 1e-13
    assert abs(diagnostics["wall_correction"]) < 1e-13 * np.abs(v).max()
    # the sampled polygon alone misses a large part of it (what the bubbles restore)
    assert np.abs(flux - nodal).max() > 1e-3 * scale


def test_panel_flux_is_the_area_swept_by_the_piece():
    """F_j dt is the area between the piece of membrane at t_n and at t_{n+1} (the
    motion is linear in time): the shoelace formula on the boundary of that region,
    densely sampled."""
    curve, mesh, transfer, x0, x1, v, dt, _ = _motion(1, elements=6)
    flux = transfer.panel_flux(x1, x0, v)
    from coordinator.analysis.compare import hermite_curve

    nodes = curve.node_parameters
    for j in (0, 2, 5):
        s = np.linspace(nodes[j], nodes[j + 1], 20001)
        new = hermite_curve(nodes, x1.reshape(-1, 4), s)
        old = hermite_curve(nodes, x0.reshape(-1, 4), s)
        ring = np.concatenate((new, old[::-1]))           # new piece forwards, old back
        swept = 0.5 * np.sum(ring[:, 0] * np.roll(ring[:, 1], -1)
                             - np.roll(ring[:, 0], -1) * ring[:, 1])
        assert flux[j] * dt == pytest.approx(swept, rel=1e-7, abs=1e-12)


@pytest.mark.parametrize("k", [1, 3])
def test_power_balance_holds_to_round_off(k):
    curve, mesh, transfer, x0, x1, v, dt, rng = _motion(k)
    X, flux, panels, V, bubble, _ = _fluid_view(mesh, transfer, x0, x1, v)
    traction = rng.standard_normal((len(X), 2))   # what the fluid hands back on the wall
    load = mesh.assemble_vector(transfer.load(x1, x0, traction))
    given = load @ v
    # the membrane exchanges power with the fluid on the wall panels (the inlet is
    # fixed and the hinges carry the wall-side traction, docs/design.md#hinges)
    received = _wall_power(panels, V, bubble, traction)
    assert given == pytest.approx(received, rel=1e-13)


def _rigid_motions(mesh, dofs):
    nodal = dofs.reshape(-1, 4)
    translation = np.tile([0.7, -1.1, 0.0, 0.0], (mesh.n_nodes, 1)).ravel()
    rotation = np.hstack([nodal[:, :2] @ J, nodal[:, 2:] @ J]).ravel()   # u = omega e_z x x
    return translation, rotation


def _polygon_work(X, T, U):
    """int T . U over the polygon, both P1 (2-point Gauss: exact)."""
    points, weights = np.polynomial.legendre.leggauss(2)
    lengths = np.hypot(*np.diff(X, axis=0).T)
    work = 0.0
    for xi, w in zip(0.5 * (points + 1.0), 0.5 * weights, strict=True):
        t = (1 - xi) * T[:-1] + xi * T[1:]
        u = (1 - xi) * U[:-1] + xi * U[1:]
        work += w * np.sum(lengths * np.einsum("ij,ij->i", t, u))
    return work


@pytest.mark.parametrize("k", [1, 2])
def test_rigid_motions_reach_the_fluid_unchanged(k):
    """At a state (x_n = x_{n+1}, the quasi-static limit) a translation and a rotation of
    the membrane are the same rigid motion of the polygon with zero bubbles (a rigid
    motion is divergence free: its flux through the piece is its flux through the
    chord), so the load's work on them, its net force and moment, is exactly the
    fluid's net force and moment on the polygon."""
    curve, mesh, transfer, _, x1, _, _, rng = _motion(k)
    X = mesh.interface_values(x1)
    traction = rng.standard_normal((len(X), 2))
    load = mesh.assemble_vector(transfer.load(x1, x1, traction))
    for motion in _rigid_motions(mesh, x1):
        U = mesh.interface_values(motion)
        flux = transfer.panel_flux(x1, x1, motion)
        nodal_flux = np.einsum("ij,ij->i", np.diff(X, axis=0) @ J.T, 0.5 * (U[:-1] + U[1:]))
        np.testing.assert_allclose(flux, nodal_flux, rtol=0,
                                   atol=1e-13 * np.abs(nodal_flux).max())
        assert load @ motion == pytest.approx(_polygon_work(X, traction, U), rel=1e-12)


def test_net_force_over_a_step():
    """Over a step the panel fluxes use the mean curve of the step, so the load's net
    force differs from the fluid's by the traction's mean normal part acting on the
    difference of the chords, sum_j tau_j J (dX_j(x_n) - dX_j(x_{n+1})) / 2: zero for a
    uniform pressure (the hinges are fixed), small with the step otherwise."""
    curve, mesh, transfer, x0, x1, _, _, rng = _motion(1)
    X0, X1 = mesh.interface_values(x0), mesh.interface_values(x1)
    translation, _ = _rigid_motions(mesh, x1)
    U = mesh.interface_values(translation)
    edges = np.diff(X1, axis=0)
    normals = edges @ J.T / np.hypot(*edges.T)[:, None]
    for traction in (rng.standard_normal((len(X1), 2)), None):
        if traction is None:   # uniform pressure 0.3 on every panel: T = p n_j (one per node)
            nodal = np.concatenate((normals[:1], 0.5 * (normals[1:] + normals[:-1]),
                                    normals[-1:]))
            traction = 0.3 * nodal / np.einsum("ij,ij->i", nodal, nodal)[:, None]
        load = mesh.assemble_vector(transfer.load(x1, x0, traction))
        tau = 0.5 * np.einsum("ij,ij->i", traction[:-1] + traction[1:], normals)
        chords = (np.diff(X0, axis=0) - edges) @ J.T
        expected = _polygon_work(X1, traction, U) + 0.5 * np.sum(tau * (chords @ [0.7, -1.1]))
        assert load @ translation == pytest.approx(expected, rel=1e-12)
    assert np.allclose(tau, tau[0]) and abs(np.sum(tau * (chords @ [0.7, -1.1]))) < 1e-13


@pytest.mark.parametrize("k", [1, 2, 3])
def test_load_tangent_is_exact(k):
    curve, mesh, transfer, x0, x1, _, _, rng = _motion(k, elements=5)
    traction = rng.standard_normal((mesh.n_interface, 2))

    def load(q):
        return mesh.assemble_vector(transfer.load(q, x0, traction))

    tangent = mesh.assemble_sparse(transfer.load_tangent(x1, x0, traction)).toarray()
    assert relative_error(tangent, fd_jacobian(load, x1)) < 1e-7


def test_uniform_normal_traction_is_the_pressure_load():
    """T = p n_j on panel j (uniform on every panel) gives p A'(x): the load of a
    pressure on the membrane itself (c0 = c1 = 0), whatever the mesh. With nodal normals
    the traction is linear along the panels and the difference is O(h^2)."""
    from structure_node.geometry import arc_curve

    errors = []
    for elements in (40, 80):
        curve = arc_curve(1.0, 1.0, elements)
        mesh = HermiteMesh(curve.node_parameters, 6)
        transfer = InterfaceTransfer(mesh)
        dofs = curve.initial_dofs().ravel()
        normal = curve.positions(curve.node_parameters)          # outward unit normal
        load = mesh.assemble_vector(transfer.load(dofs, dofs, 0.3 * normal))[mesh.free]
        pressure = 0.3 * mesh.assemble_vector(
            forms.area_gradient(mesh, mesh.field(1, dofs)))[mesh.free]
        errors.append(np.max(np.abs(load - pressure)) / np.max(np.abs(pressure)))
    assert errors[1] < 1e-3
    assert np.log2(errors[0] / errors[1]) == pytest.approx(2.0, abs=0.15)

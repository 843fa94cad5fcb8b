"""structure.interface_points = k: P1 interface with k segments per element.

See docs/design.md#interface-transfer.

The interface points are xi = j/k, j = 0..k-1, of every element plus the last end point
(n_nodes = k E + 1); the traction is piecewise linear between them and its load
(``structure_node.transfer``, tested in test_transfer.py) uses Q Gauss points on each of
the k sub-intervals. k = 1 is the element end point interface.
"""

import math

import numpy as np
import pytest
from finite_differences import fd_jacobian, relative_error, step_residual

from structure_node.component import StructureComponent
from structure_node.config import GeometrySettings, StructureSettings
from structure_node.geometry import pancake_curve, reference_curve
from structure_node.hermite import HermiteMesh
from structure_node.solver import StructureSolver
from structure_node.time_integrators import Inertia


def _perturbed_pancake(elements=6, seed=7):
    curve = pancake_curve(0.4, 1.0, elements)
    rng = np.random.default_rng(seed)
    dofs = curve.initial_dofs().ravel() + 0.05 * rng.standard_normal(4 * (elements + 1))
    dofs[[0, 1, -4, -3]] = curve.hinges.ravel()
    return curve, dofs, rng


def _hermite_at(mesh, dofs, s):
    """The Hermite curve at parameters s, directly from the shape functions."""
    nodes = mesh.node_parameters
    e = np.clip(np.searchsorted(nodes, s, side="right") - 1, 0, mesh.elements - 1)
    h = nodes[e + 1] - nodes[e]
    xi = ((s - nodes[e]) / h)[:, None]
    nodal = dofs.reshape(-1, 4)
    return ((1 - 3 * xi**2 + 2 * xi**3) * nodal[e, :2]
            + h[:, None] * (xi - 2 * xi**2 + xi**3) * nodal[e, 2:]
            + (3 * xi**2 - 2 * xi**3) * nodal[e + 1, :2]
            + h[:, None] * (-(xi**2) + xi**3) * nodal[e + 1, 2:])


# -- mesh ------------------------------------------------------------------------------

@pytest.mark.parametrize("k", [1, 2, 3, 5])
def test_interface_points_are_the_hermite_curve(k):
    curve, dofs, _ = _perturbed_pancake()
    mesh = HermiteMesh(curve.node_parameters, 6, k)
    s = mesh.interface_parameters
    assert mesh.n_interface == s.shape[0] == k * mesh.elements + 1
    assert s[0] == 0.0 and s[-1] == curve.node_parameters[-1] and np.all(np.diff(s) > 0)
    np.testing.assert_array_equal(s[::k], curve.node_parameters)
    X = mesh.interface_values(dofs)
    assert X.shape == (mesh.n_interface, 2)
    np.testing.assert_allclose(X, _hermite_at(mesh, dofs, s), atol=1e-14)
    # the element end points (hinges included) are the nodal positions exactly
    np.testing.assert_array_equal(X[::k], dofs.reshape(-1, 4)[:, :2])


def test_load_rule_integrates_each_sub_interval():
    curve, dofs, _ = _perturbed_pancake()
    mesh = HermiteMesh(curve.node_parameters, 4, 3)
    assert mesh.load_points == 12 and mesh.load_weights.shape == (12, mesh.elements)
    np.testing.assert_allclose(mesh.load_weights.sum(axis=0), np.diff(curve.node_parameters),
                               rtol=1e-14)
    # sum_q w_q xi_q^m over the element is exact up to degree 2 Q - 1 = 7
    xi = (mesh.load_segment + mesh.load_xi) / 3
    for m in range(8):
        assert mesh.load_weights[:, 0] @ xi**m == pytest.approx(
            mesh.weights[:, 0] @ mesh.xi**m, rel=1e-13)


# -- traction load ---------------------------------------------------------------------

def test_solver_tangent_with_traction_and_k3():
    """The step tangent (membrane, bending, mass, pressure, load on the sub-intervals)
    against central differences of the step residual."""
    geometry = GeometrySettings(elements=8, w=2.0, hinge_refinement=0)
    solver = StructureSolver(reference_curve(geometry), StructureSettings(interface_points=3))
    mesh = solver.mesh
    rng = np.random.default_rng(5)
    dofs = solver.initial_state(0.0).dofs.copy()
    dofs[mesh.free] += 0.02 * rng.standard_normal(mesh.n_free)
    traction = 0.1 * rng.standard_normal((mesh.n_interface, 2))
    dt, pressure = 0.3, 0.7
    previous = dofs - 0.01
    # the mass term of backward Euler: weight 1 / dt^2, the known part given directly
    problem = (Inertia(1 / dt**2, np.zeros(0)), traction, 1.0,
               solver._mass @ (dofs + 0.01) / dt**2,
               previous)
    evaluation = solver._evaluate(dofs, pressure, problem)
    tangent = mesh.banded_to_dense(solver._tangent(dofs, evaluation.slopes, pressure, problem))
    fd = fd_jacobian(lambda free: step_residual(solver, dofs, free, pressure, problem),
                     dofs[mesh.free])
    assert relative_error(fd, tangent) < 1e-6


# -- component -------------------------------------------------------------------------

CONFIG = {"geometry": {"kind": "pancake", "elements": 16, "w": 3.0, "grading": 0.0,
                       "hinge_refinement": 0}}


def _component(k=None, **structure):
    if k is not None:
        structure["interface_points"] = k
    component = StructureComponent()
    caps = component.instantiate({**CONFIG, "structure": structure})
    return component, caps


def test_component_outputs_with_k3():
    component, caps = _component(3)
    assert caps["n_nodes"] == 49
    init = component.initialize(0.0)
    assert init["X"].shape == init["U"].shape == (49, 2) and init["s"].shape == (49,)
    assert init["dofs"].shape == (17, 4)
    np.testing.assert_array_equal(init["X"][[0, -1]], init["hinges"])
    np.testing.assert_array_equal(init["X"][::3], init["dofs"][:, :2])
    rng = np.random.default_rng(2)
    out = component.do_step(0.0, 0.5, {"traction": 1e-3 * rng.standard_normal((49, 2)),
                                       "target_volume": init["volume"] * 1.01})
    assert out["status"] == "ok", out["message"]
    assert out["volume"] == pytest.approx(init["volume"] * 1.01, rel=1e-12)
    assert out["dofs"].shape == (17, 4) and out["X"].shape == (49, 2)
    np.testing.assert_allclose(out["U"], (out["X"] - init["X"]) / 0.5, atol=1e-13)
    np.testing.assert_array_equal(out["X"][[0, -1]], init["hinges"])
    np.testing.assert_array_equal(out["U"][[0, -1]], 0.0)
    with pytest.raises(ValueError, match=r"traction: expected shape \(49, 2\)"):
        component.do_step(0.5, 0.5, {"traction": np.zeros((17, 2)), "target_volume": 1.0})


def test_component_k1_is_bit_identical_to_the_default():
    runs = []
    for k in (None, 1):
        component, caps = _component(k)
        assert caps["n_nodes"] == 17
        init = component.initialize(0.0)
        rng = np.random.default_rng(8)
        outputs = [init]
        t, volume = 0.0, init["volume"]
        for _ in range(4):
            volume *= 1.01
            outputs.append(component.do_step(t, 0.5, {
                "traction": 1e-3 * rng.standard_normal((17, 2)), "target_volume": volume}))
            t += 0.5
        runs.append(outputs)
    for a, b in zip(*runs, strict=True):
        for key in ("X", "U", "dofs"):
            np.testing.assert_array_equal(a[key], b[key])
        np.testing.assert_array_equal(a["X"], a["dofs"][:, :2])
        assert a.get("pressure") == b.get("pressure")


@pytest.mark.parametrize("value", [0, 17, 2.5, True, "3"])
def test_invalid_interface_points(value):
    with pytest.raises(ValueError) as error:
        _component(value)
    assert "structure.interface_points" in str(error.value)
    assert "1..16" in str(error.value)


# -- the benefit: discrete wall flux vs the Hermite volume change ----------------------

def _flux_mismatches(elements, k, steps=6, dt=0.44, t1=100.0, t2=200.0):
    """The fluid's flux_mismatch = |F_wall - Q| / max(|Q|, int |U . n|) per step, with
    F_wall the P1 (trapezoid) wall flux of the interface and Q = (v_{n+1} - v_n) / dt the
    Hermite volume change, for the paper's inflow (w = 9, circle + 5 %) and no traction."""
    component = StructureComponent()
    component.instantiate({"geometry": {"elements": elements},
                           "structure": {"interface_points": k}})
    init = component.initialize(0.0)
    curve = reference_curve({"elements": elements})
    inlet = float(np.linalg.norm(curve.hinges[1] - curve.hinges[0]))
    injected = (1.05 * (curve.length + inlet)) ** 2 / (4 * math.pi) - init["volume"]

    def volume(t):
        return init["volume"] + injected * (t - t1 / math.pi * math.sin(math.pi * t / t1)) / (
            2 * t2)

    mismatches, t = [], 0.0
    for _ in range(steps):
        out = component.do_step(t, dt, {"target_volume": volume(t + dt)})
        assert out["status"] == "ok", out["message"]
        flux = (volume(t + dt) - volume(t)) / dt
        X, U = out["X"], out["U"]
        d = np.diff(X, axis=0)
        normal = np.column_stack([d[:, 1], -d[:, 0]])            # n |segment|
        start = np.einsum("ij,ij->i", U[:-1], normal)
        end = np.einsum("ij,ij->i", U[1:], normal)
        wall = 0.5 * float(np.sum(start + end))
        size = 0.5 * float(np.sum(np.abs(start) + np.abs(end)))
        mismatches.append(abs(wall - flux) / max(abs(flux), size))
        t += dt
    return max(mismatches)


@pytest.mark.parametrize("elements", [16, 32])
def test_interface_points_reduce_the_flux_mismatch(elements):
    """Largest mismatch over the first 6 steps (dt = 0.44), measured:

        elements   k = 1    k = 2    k = 3    k = 4
        16         0.98     0.25     0.099    0.052
        32         0.22     0.059    0.025    0.013
        64         0.31     0.079    0.033    0.019

    about 1/k^2 (the O(h^2) chord error of the P1 interface); the Stokes fluid rejects a
    mismatch above 0.5.
    """
    measured = [_flux_mismatches(elements, k) for k in (1, 2, 4)]
    assert measured[0] > measured[1] > measured[2]
    assert measured[2] < measured[0] / 8
    assert measured[2] < 0.06

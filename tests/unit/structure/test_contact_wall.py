"""A closed-form contact case: the string arc inflated against a flat rigid wall.

The arc geometry (radius 1, chord 1: hinges H = (-sqrt(3)/2, +-1/2), the major arc through
x = 1) is inflated quasi-statically, without bending, to the area V against the wall
x = W = 1.05. Frictionless contact loads the membrane only normally, so the tension
N = c (nu - 1) is uniform; where the membrane is free, -D(N Dx) = lambda n |Dx| makes it a
circular arc of radius R = N / lambda, and where it lies on the wall it is straight, so the
contact pressure there is lambda. Without bending the membrane leaves the wall tangentially
(the contact pressure is finite): the upper free part is the arc of radius R centred at
(W - R, l / 2) from the wall at (W, l / 2) to the hinge, the lower its mirror image, and l
is the contact length. The hinge on that circle gives R(l) = ((H_x - W)^2 +
(H_y - l/2)^2) / (2 (W - H_x)); the enclosed area fixes l; the current length 2 R theta + l
= nu L0 (theta the arc's angle) gives nu, then lambda = c (nu - 1) / R.

With the barrier the membrane stops at a gap that is a fixed fraction of dhat (the
stiffness k is a pressure, kappa = k / dhat), so lambda and the contact length
l_num = (contact force) / lambda converge to the closed form as dhat -> 0, at first order.
"""

import numpy as np
import pytest
from scipy.optimize import brentq

from structure_node.config import StructureSettings, contact_settings
from structure_node.contact import ContactModel, barrier
from structure_node.geometry import arc_curve
from structure_node.solver import StructureSolver

HINGE = np.array([-np.sqrt(0.75), 0.5])
WALL = 1.05
AREA = 3.6
STIFFNESS = 0.1


def _wall_shape(contact_length: float, points: int = 20001) -> tuple[float, float, float]:
    """R, the free arc's angle theta and the enclosed area of the exact shape."""
    (hx, hy), half = HINGE, 0.5 * contact_length
    radius = ((hx - WALL) ** 2 + (hy - half) ** 2) / (2.0 * (WALL - hx))
    centre = np.array([WALL - radius, half])
    theta = np.arctan2(hy - half, hx - centre[0]) % (2.0 * np.pi)
    angle = np.linspace(0.0, theta, points)
    upper = centre + radius * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    lower = (upper * [1.0, -1.0])[::-1]
    closed = np.concatenate([lower, upper, lower[:1]])   # the chord closes the curve
    x, y = closed[:, 0], closed[:, 1]
    return radius, theta, 0.5 * float(np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]))


def exact_wall_contact(area: float, reference_length: float) -> tuple[float, float]:
    """Contact length l and pressure lambda of the string (c = 1) inflated to ``area``."""
    contact_length = brentq(lambda length: _wall_shape(length)[2] - area, 1e-9, 1.0,
                            xtol=1e-14)
    radius, theta, _ = _wall_shape(contact_length)
    stretch = (2.0 * radius * theta + contact_length) / reference_length
    return contact_length, (stretch - 1.0) / radius


def _inflate(dhat: float, elements: int = 32, steps: int = 12):
    curve = arc_curve(1.0, 1.0, elements, 0)
    contact = contact_settings({"enabled": True, "dhat": dhat, "stiffness": STIFFNESS,
                                "obstacles": [{"points": [[WALL, -2.0], [WALL, 2.0]]}]})
    solver = StructureSolver(curve, StructureSettings(bending=0.0, inertia=False), contact)
    dense = ContactModel(solver.mesh, curve.hinges,
                         contact_settings({"dhat": dhat, "samples": 64}),
                         every_element=True)
    state = solver.initial_state(0.0)
    start = solver.volume(state.dofs)
    smallest = np.inf
    for step in range(1, steps + 1):
        result = solver.step(state, 1.0, None, start + (AREA - start) * step / steps)
        assert result.status == "ok", result.message
        state = result.state
        curve_points = dense.points(state.dofs)[:dense.n_samples]
        smallest = min(smallest, float(np.min(WALL - curve_points[:, 0])))
    return solver, state, smallest, curve.length


@pytest.fixture(scope="module")
def runs():
    return {dhat: _inflate(dhat) for dhat in (0.02, 0.01, 0.005)}


def test_contact_length_and_pressure_converge_to_the_closed_form(runs):
    reference_length = next(iter(runs.values()))[3]
    length, pressure = exact_wall_contact(AREA, reference_length)
    assert 0.2 < length < 0.4   # a contact zone of some 9 elements
    errors = []
    for solver, state, _, _ in runs.values():
        terms = solver.contact.evaluate(state.dofs)
        # the wall pushes the membrane towards -x with the force -dE_c/dx
        force = float(np.sum(terms.gradient.reshape(-1, 4)[:, 0]))
        errors.append((abs(force / state.pressure - length) / length,
                       abs(state.pressure - pressure) / pressure))
    errors = np.array(errors)
    # measured: length 10.1, 5.0, 2.5 %; pressure 1.5, 0.74, 0.36 % (first order in dhat)
    assert np.all(errors[-1] < [0.03, 0.005])
    ratios = errors[:-1] / errors[1:]
    assert np.all((ratios > 1.7) & (ratios < 2.3)), ratios


def test_the_contact_pressure_on_the_wall_tends_to_the_inflation_pressure(runs):
    reference_length = next(iter(runs.values()))[3]
    length, pressure = exact_wall_contact(AREA, reference_length)
    errors = []
    for solver, state, _, _ in runs.values():
        model = solver.contact
        points = model.points(state.dofs)[:model.n_samples]
        middle = np.abs(points[:, 1]) < 0.25 * length
        gap = WALL - points[middle, 0]
        stretch = float(np.mean(np.linalg.norm(solver.mesh.field(1, state.dofs), axis=-1)))
        # the wall's force per reference length kappa (-b'(d)), per current length / nu
        contact_pressure = -model.stiffness * barrier(gap, model.dhat)[1] / stretch
        weight = model.weight[:model.n_samples][middle]
        errors.append(abs(np.sum(weight * contact_pressure) / np.sum(weight) / pressure - 1))
    # measured: 9.1, 5.0, 2.9 % (the barrier spreads the load over sqrt(2 R dhat) beyond
    # the contact edges; sampled, the pressure varies by +-4 % about its mean at 0.005)
    assert errors[0] > errors[1] > errors[2] and errors[2] < 0.04, errors


def test_no_accepted_step_comes_closer_than_a_quarter_of_dhat(runs):
    for dhat, (_, _, smallest, _) in runs.items():
        # measured: 0.50 dhat at the final area on the Hermite curve sampled 64 times per
        # element
        assert smallest >= 0.25 * dhat, (dhat, smallest)

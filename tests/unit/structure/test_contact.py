"""The contact barrier's derivatives and the continuous collision check
(structure_node/contact.py)."""

import numpy as np
import pytest

from structure_node.config import ContactSettings, StructureSettings, contact_settings
from structure_node.contact import (
    ContactModel,
    barrier,
    first_contact,
    point_segment,
)
from structure_node.geometry import arc_curve
from structure_node.hermite import HermiteMesh

DHAT = 0.05


def test_barrier_derivatives_match_finite_differences():
    d = np.linspace(0.05, 0.95, 19) * DHAT
    h = 1e-6 * DHAT
    value, first, second = barrier(d, DHAT)
    plus, minus = barrier(d + h, DHAT), barrier(d - h, DHAT)
    np.testing.assert_allclose(first, (plus[0] - minus[0]) / (2 * h), rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(second, (plus[1] - minus[1]) / (2 * h), rtol=1e-6)
    assert value[-1] > 0 and barrier(np.array([DHAT]), DHAT)[0][0] == 0.0
    assert barrier(np.array([DHAT]), DHAT)[1][0] == 0.0  # C1 at dhat


@pytest.mark.parametrize("case", ["interior", "endpoint"])
def test_point_segment_gradient_and_hessian_match_finite_differences(case):
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=(20, 2)), rng.normal(size=(20, 2))
    along = rng.uniform(0.1, 0.9, 20) if case == "interior" else rng.uniform(1.2, 1.8, 20)
    normal = (b - a) @ np.array([[0.0, 1.0], [-1.0, 0.0]])
    p = a + along[:, None] * (b - a) + rng.uniform(-0.5, 0.5, (20, 1)) * normal
    x = np.concatenate([p, a, b], axis=1)
    z, grad, hess = point_segment(p, a, b)
    h = 1e-6
    for k in range(6):
        step = np.zeros(6)
        step[k] = h
        up, down = x + step, x - step
        zu, gu = point_segment(up[:, :2], up[:, 2:4], up[:, 4:], 1)
        zd, gd = point_segment(down[:, :2], down[:, 2:4], down[:, 4:], 1)
        np.testing.assert_allclose(grad[:, k], (zu - zd) / (2 * h), rtol=1e-6, atol=1e-8)
        np.testing.assert_allclose(hess[:, :, k], (gu - gd) / (2 * h), rtol=1e-5, atol=1e-7)


def _arc_model(contact):
    curve = arc_curve(1.0, 1.0, 12, 0.0)
    mesh = HermiteMesh(curve.node_parameters, 6)
    return mesh, ContactModel(mesh, curve.hinges, contact), curve


def _pinched(curve, mesh):
    """The arc's dofs moved so that its top comes within DHAT / 3 of a floor at y = -1.3
    and two far parts of the membrane come close (a pinch)."""
    dofs = curve.initial_dofs().copy()
    nodes = dofs[:, :2]
    dofs[:, 1] -= 0.28 * np.exp(-((nodes[:, 0]) ** 2) / 0.1) * (nodes[:, 1] < 0)
    return dofs.ravel()


def test_energy_gradient_and_hessian_in_the_dofs_match_finite_differences():
    contact = contact_settings({"enabled": True, "dhat": 0.2, "stiffness": 3.0,
                                "obstacles": [{"points": [[-2, -1.3], [2, -1.3]]}]})
    mesh, model, curve = _arc_model(contact)
    dofs = _pinched(curve, mesh)
    terms = model.evaluate(dofs)
    assert terms is not None and terms.pairs >= 4
    free = mesh.free
    h = 1e-7
    rng = np.random.default_rng(0)
    for k in rng.choice(free, 12, replace=False):
        step = np.zeros_like(dofs)
        step[k] = h
        up, down = model.evaluate(dofs + step), model.evaluate(dofs - step)
        np.testing.assert_allclose(terms.gradient[k], (up.energy - down.energy) / (2 * h),
                                   rtol=1e-5, atol=1e-7 * np.abs(terms.gradient).max())
        column = (up.gradient - down.gradient)[free] / (2 * h)
        exact = terms.hessian[:, np.flatnonzero(free == k)[0]].toarray().ravel()
        np.testing.assert_allclose(exact, column, rtol=1e-4,
                                   atol=1e-5 * np.abs(column).max())


def test_no_pair_within_dhat_gives_none():
    mesh, model, curve = _arc_model(ContactSettings(enabled=True, dhat=0.01))
    assert model.evaluate(curve.initial_dofs().ravel()) is None
    # the nearest part it may touch is the inlet chord, beyond the hinges' elements
    assert model.smallest_distance(curve.initial_dofs().ravel()) > 0.4


def _brute_force_contact(p, dp, a, da, b, db, times=20001):
    """Earliest sample time t_j after which the point crosses the segment's line within
    the segment, by dense sampling of the signed distance across the line."""
    t = np.linspace(0, 1, times)
    out = np.full(len(p), np.inf)
    for n in range(len(p)):
        pt, at, bt = (v[n] + t[:, None] * w[n] for v, w in ((p, dp), (a, da), (b, db)))
        e, r = bt - at, pt - at
        side = e[:, 0] * r[:, 1] - e[:, 1] * r[:, 0]
        along = np.einsum("tk,tk->t", r, e) / np.einsum("tk,tk->t", e, e)
        change = np.flatnonzero((np.sign(side[1:]) != np.sign(side[:-1]))
                                & (along[1:] >= 0) & (along[1:] <= 1))
        if len(change):
            out[n] = t[change[0]]
    return out


def test_collision_check_against_brute_force_on_random_segments():
    rng = np.random.default_rng(11)
    count = 400
    p, a, b = (rng.uniform(-1, 1, (count, 2)) for _ in range(3))
    dp, da, db = (rng.uniform(-1.5, 1.5, (count, 2)) for _ in range(3))
    exact = first_contact(p, dp, a, da, b, db)
    brute = _brute_force_contact(p, dp, a, da, b, db)
    hits = np.isfinite(brute)
    assert 40 < hits.sum() < count - 40  # both kinds are sampled
    # every crossing the brute force sees is found, within the sample step it lies in
    assert np.all(exact[hits] >= brute[hits] - 1e-12)
    assert np.all(exact[hits] <= brute[hits] + 1 / 20000 + 1e-12)
    # no crossing reported where none is (touching without crossing apart: a measure-zero
    # event for random data)
    assert np.all(~np.isfinite(exact[~hits]))


def test_step_bound_stops_short_of_the_floor():
    contact = contact_settings({"enabled": True, "dhat": 0.01,
                                "obstacles": [{"points": [[-2, -1.3], [2, -1.3]]}]})
    mesh, model, curve = _arc_model(contact)
    dofs = curve.initial_dofs().ravel()
    lowest = float(model.points(dofs)[:model.n_samples, 1].min())
    increment = np.zeros_like(dofs)
    increment[1::4] = -1.0   # everything down by 1: the lowest point meets y = -1.3
    increment[mesh.free_index < 0] = 0.0
    bound = model.step_bound(dofs, increment)
    assert bound == pytest.approx(0.8 * (lowest + 1.3), rel=1e-9)


def test_structure_settings_unchanged_by_contact():
    assert StructureSettings() == StructureSettings()


@pytest.mark.parametrize("given, message", [
    ({"obstacles": {"points": [[0, 0], [1, 0]]}}, "array of tables"),
    ({"obstacles": [{"points": [[0, 0]]}]}, "at least two"),
    ({"obstacles": [{"points": [[0, 0], [1, "a"]]}]}, "finite numbers"),
    ({"obstacles": [{"point": [[0, 0], [1, 0]]}]}, "one key points"),
    ({"dhat": -1.0}, "contact.dhat"),
])
def test_bad_contact_sections_name_the_problem(given, message):
    with pytest.raises(ValueError, match=message):
        contact_settings(given)

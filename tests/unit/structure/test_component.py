"""StructureComponent: life cycle, rollback, serialization, validation messages."""

import numpy as np
import pytest

from structure_node.component import StructureComponent
from structure_node.solver import StructureState

CONFIG = {"geometry": {"kind": "pancake", "elements": 16, "w": 3.0, "grading": 0.0,
                       "hinge_refinement": 0}, "structure": {}}


@pytest.fixture
def component():
    structure = StructureComponent()
    structure.instantiate(CONFIG)
    return structure


def _inputs(n_nodes, volume, scale=0.0):
    rng = np.random.default_rng(11)
    return {"traction": scale * rng.standard_normal((n_nodes, 2)), "target_volume": volume}


def test_instantiate_and_initialize():
    structure = StructureComponent()
    caps = structure.instantiate(CONFIG)
    assert caps == {"can_get_set_state": True, "n_nodes": 17, "model": "string"}
    init = structure.initialize(0.0)
    assert init["X"].shape == init["U"].shape == (17, 2)
    assert init["dofs"].shape == (17, 4)
    np.testing.assert_array_equal(init["X"][[0, -1]], init["hinges"])
    np.testing.assert_array_equal(init["U"], 0.0)
    assert init["s"][0] == 0.0 and init["s"].shape == (17,)
    r, w = 1 / 3, 3.0
    exact = 2 * r * w + np.pi * r**2 - 0.5 * r**2 * (np.pi / 3 - np.sin(np.pi / 3))
    # 16 elements, 2 of them on the right semicircle: the Hermite area is 1.3e-3 low
    assert init["volume"] == pytest.approx(exact, rel=2e-3)


def test_step_outputs_and_velocity(component):
    init = component.initialize(0.0)
    out = component.do_step(0.0, 0.5, _inputs(17, init["volume"] * 1.01, 1e-3))
    assert out["status"] == "ok" and out["message"] == ""
    assert out["volume"] == pytest.approx(init["volume"] * 1.01, rel=1e-12)
    np.testing.assert_allclose(out["U"], (out["X"] - init["X"]) / 0.5, atol=1e-14)
    np.testing.assert_array_equal(out["X"][[0, -1]], init["hinges"])
    assert out["newton_iterations"] >= 1 and np.isfinite(out["pressure"])


def test_rollback_redo_is_bit_identical(component, monkeypatch):
    init = component.initialize(0.0)
    inputs = _inputs(17, init["volume"] * 1.02, 1e-3)
    component.do_step(0.0, 0.5, inputs)
    token = component.get_state()
    first = component.do_step(0.5, 0.5, inputs)
    after_first = component.get_state()
    component.set_state(token)
    solver, evaluations = type(component._require_solver()), []
    evaluate = solver._evaluate
    monkeypatch.setattr(solver, "_evaluate",
                        lambda self, *a: evaluations.append(1) or evaluate(self, *a))
    second = component.do_step(0.5, 0.5, inputs)
    for key in ("X", "U", "dofs", "panel_flux"):
        np.testing.assert_array_equal(first[key], second[key])
    assert first["pressure"] == second["pressure"] and first["volume"] == second["volume"]
    # the redo with the same inputs returns the first answer without solving again (it
    # used to start Newton there, and when that answer had passed Newton's test by the
    # round-off floor of its last iterate, the redo's line search backtracked 30 times
    # before it gave up and kept it: 31 residuals)
    assert first["newton_iterations"] >= 1 and second["newton_iterations"] == 0
    assert evaluations == []
    np.testing.assert_array_equal(component.get_state().velocity, after_first.velocity)
    # the same inputs as arrays equal to the first (not the same objects) are the same
    component.set_state(token)
    again = component.do_step(0.5, 0.5, {**inputs, "traction": inputs["traction"].copy()})
    np.testing.assert_array_equal(again["dofs"], first["dofs"])
    assert evaluations == []
    # a traction that differs is solved
    component.set_state(token)
    component.do_step(0.5, 0.5, {**inputs, "traction": inputs["traction"] * (1 + 1e-12)})
    assert evaluations
    # the token is a copy: stepping did not change it
    component.set_state(token)
    assert component.get_state().time == 0.5


def _two_tractions(structure, change=0.1):
    """A step, then the next step to one traction and, rolled back, to the traction
    scaled by 1 + ``change``: the second coupling iteration of a coupled step. Returns
    the first answer and the two answers to the second traction: from the first answer
    (warm) and from a fresh component (cold)."""
    init = structure.initialize(0.0)
    structure.do_step(0.0, 0.5, _inputs(17, init["volume"] * 1.02, 1e-3))
    token = structure.get_state()
    volume = init["volume"] * 1.04
    first = structure.do_step(0.5, 0.5, _inputs(17, volume, 1e-3))
    structure.set_state(token)
    changed = _inputs(17, volume, 1e-3 * (1.0 + change))
    warm = structure.do_step(0.5, 0.5, changed)
    fresh = StructureComponent()
    fresh.instantiate(CONFIG)
    fresh.initialize(0.0)
    fresh.set_state(token)
    return first, warm, fresh.do_step(0.5, 0.5, changed)


def test_a_step_redone_to_another_traction_starts_from_the_last_answer(component):
    _, warm, cold = _two_tractions(component)
    assert warm["status"] == cold["status"] == "ok"
    assert 1 <= warm["newton_iterations"] < cold["newton_iterations"]
    # both pass Newton's test (relative residual 1e-10): they agree to its level
    scale = np.abs(cold["dofs"]).max()
    np.testing.assert_allclose(warm["dofs"], cold["dofs"], rtol=0, atol=1e-9 * scale)
    assert warm["pressure"] == pytest.approx(cold["pressure"], rel=1e-8)


def test_a_warm_start_moves_by_a_change_below_newtons_tolerance(component):
    # A traction change of 1e-9 moves the residual by about 1e-12 of its scale, below
    # Newton's tolerance 1e-10: the last answer passes the test as it stands (the answer
    # did not move at all before the first step was taken whole). The first
    # Newton step is taken all the same, so the answer moves by the linear response, as
    # the cold solve's does; the coupling's quasi-Newton learns the structure's response
    # from such differences (without it the 512-element pancake needed 2.78 coupling
    # iterations per step instead of 2.20, with a rejected step).
    first, warm, cold = _two_tractions(component, change=1e-9)
    cold_move = cold["dofs"] - first["dofs"]
    assert np.abs(cold_move).max() > 1e-13
    np.testing.assert_allclose(warm["dofs"] - first["dofs"], cold_move, rtol=0,
                               atol=1e-2 * np.abs(cold_move).max())


def test_the_first_newton_step_is_whole_from_a_given_start_only(component):
    # A state at rest in its static equilibrium, under no traction and at its own volume:
    # the extrapolated start is the answer, and the solver's own start passes Newton's
    # test before any step (0 iterations). From the same dofs given as the start, the
    # first step is taken whole all the same (1 iteration), as a warm start needs.
    init = component.initialize(0.0)
    solver, state, long = component._require_solver(), component.get_state(), 1e6
    for k in range(1, 5):  # inflate (taut), then a step so long that inertia is negligible
        state = solver.step(state, 0.5, None, init["volume"] * (1 + 0.01 * k)).state
    state = solver.step(state, long, None, init["volume"] * 1.04).state
    for _ in range(2):  # at rest there, twice: the second start is the answer
        rest = np.zeros_like(state.dofs)
        at_rest = StructureState(state.dofs, rest, state.time, state.pressure,
                                 state.dofs.copy(), rest.copy(), long)
        cold = solver.step(at_rest, long, None, solver.volume(state.dofs))
        state = cold.state
    assert cold.status == "ok" and cold.newton_iterations == 0
    warm = solver.step(at_rest, long, None, solver.volume(at_rest.dofs),
                       (at_rest.dofs, at_rest.pressure))
    assert warm.status == "ok" and warm.newton_iterations == 1
    np.testing.assert_allclose(warm.state.dofs, cold.state.dofs, rtol=0,
                               atol=1e-12 * np.abs(cold.state.dofs).max())


def test_a_warm_start_that_fails_falls_back_to_the_solvers_start(component, monkeypatch):
    solver = type(component._require_solver())
    step, starts = solver.step, []

    def failing_from_a_warm_start(self, state, dt, traction, volume, start=None):
        starts.append(start is not None)
        if start is not None:
            result = step(self, state, dt, traction, volume, start)
            return type(result)("discard", "forced", None, result.volume, 1, [])
        return step(self, state, dt, traction, volume)

    monkeypatch.setattr(solver, "step", failing_from_a_warm_start)
    _, warm, cold = _two_tractions(component)
    # the two steps, the warm start and its fallback, the fresh component's step
    assert starts == [False, False, True, False, False] and warm["status"] == "ok"
    np.testing.assert_array_equal(warm["dofs"], cold["dofs"])


def test_serialize_round_trip(component):
    init = component.initialize(0.0)
    inputs = _inputs(17, init["volume"] * 1.02)
    component.do_step(0.0, 0.5, inputs)
    data = component.serialize_state()
    assert isinstance(data, bytes)
    reference = component.do_step(0.5, 0.5, inputs)
    other = StructureComponent()
    other.instantiate(CONFIG)
    other.deserialize_state(data)
    again = other.do_step(0.5, 0.5, inputs)
    np.testing.assert_array_equal(reference["dofs"], again["dofs"])
    assert reference["pressure"] == again["pressure"]
    with pytest.raises(ValueError, match="data"):
        other.deserialize_state(b"not a state")


def test_discard_leaves_state_unchanged():
    structure = StructureComponent()
    structure.instantiate({**CONFIG, "structure": {"max_newton_iterations": 1}})
    init = structure.initialize(0.0)
    before = structure.serialize_state()
    out = structure.do_step(0.0, 0.5, _inputs(17, init["volume"] * 1.5))
    assert out["status"] == "discard" and "Newton" in out["message"]
    assert structure.serialize_state() == before
    np.testing.assert_array_equal(out["X"], init["X"])


@pytest.mark.parametrize("section, key, value, words", [
    ("structure", "stiffness", 0.0, "structure.stiffness"),
    ("structure", "stiffness", -1.0, "structure.stiffness = -1.0 is out of range: accepted > 0"),
    ("structure", "bending", -1e-6, "structure.bending"),
    ("structure", "density", 0.0, "structure.density"),
    ("structure", "model", "rubber", "one of 'string', 'kirchhoff-love'"),
    ("structure", "quadrature_points", 1, "structure.quadrature_points"),
    ("structure", "quadrature_points", 3, "accepted 4..20"),
    ("structure", "inertia", "yes", "structure.inertia"),
    ("structure", "stiffnes", 1.0, "'stiffnes'"),
    ("geometry", "elements", 1, "geometry.elements"),
    ("geometry", "elements", 8.5, "integer"),
    ("geometry", "r", 0.0, "geometry.r"),
    ("geometry", "w", -1.0, "geometry.w"),
    ("geometry", "grading", -0.5, "geometry.grading"),
    ("geometry", "kind", "torus", "one of 'pancake', 'arc'"),
    ("geometry", "chord", 2.5, "geometry.chord"),
    ("geometry", "radius", float("nan"), "geometry.radius"),
])
def test_invalid_configuration_names_the_key(section, key, value, words):
    config = {"geometry": {}, "structure": {}}
    config[section] = {key: value}
    with pytest.raises(ValueError) as error:
        StructureComponent().instantiate(config)
    assert words in str(error.value)


@pytest.mark.parametrize("inputs, words", [
    ({"traction": np.zeros((16, 2)), "target_volume": 1.0}, "traction: expected shape (17, 2)"),
    ({"traction": np.full((17, 2), np.nan), "target_volume": 1.0}, "traction: contains"),
    ({"traction": np.zeros((17, 2)), "target_volume": -1.0}, "target_volume"),
    ({"traction": np.zeros((17, 2)), "target_volume": float("inf")}, "target_volume"),
    ({"traction": np.zeros((17, 2))}, "target_volume"),
    ({"target_volume": 1.0, "flux": 2.0}, "'flux'"),
])
def test_invalid_step_inputs_name_the_argument(component, inputs, words):
    component.initialize(0.0)
    with pytest.raises(ValueError) as error:
        component.do_step(0.0, 0.5, inputs)
    assert words in str(error.value)


def test_invalid_step_size_and_time(component):
    init = component.initialize(0.0)
    with pytest.raises(ValueError, match="dt"):
        component.do_step(0.0, 0.0, _inputs(17, init["volume"]))
    with pytest.raises(ValueError, match="t = 1.0"):
        component.do_step(1.0, 0.5, _inputs(17, init["volume"]))


def test_calls_out_of_order():
    structure = StructureComponent()
    with pytest.raises(RuntimeError, match="instantiate"):
        structure.initialize(0.0)
    structure.instantiate(CONFIG)
    with pytest.raises(RuntimeError, match="initialize"):
        structure.get_state()
    structure.initialize(0.0)
    structure.terminate()
    with pytest.raises(RuntimeError):
        structure.get_state()


def test_graded_wide_pancake_steps():
    """The w = 20 configuration of the paper: 153 elements graded towards the ends."""
    structure = StructureComponent()
    structure.instantiate({"geometry": {"w": 20.0, "elements": 153, "grading": 3.0},
                           "structure": {"model": "kirchhoff-love"}})
    init = structure.initialize(0.0)
    h = np.diff(init["s"])
    assert h.max() / h.min() > 2.5
    t, volume = 0.0, init["volume"]
    for _ in range(10):
        volume *= 1.01
        out = structure.do_step(t, 0.065, {"target_volume": volume})
        assert out["status"] == "ok", out["message"]
        assert out["volume"] == pytest.approx(volume, rel=1e-12)
        t += 0.065

"""Model registry, plugins, the component, and errors on bad input."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from importlib.metadata import EntryPoint

import numpy as np
import pytest
from fluid_shapes import ellipse, pancake_wall

import fluid_node
from fluid_node import (
    available_models,
    checked_settings,
    dense_bytes,
    load_model,
    model_defaults,
    settings_of,
)
from fluid_node.component import FluidComponent
from fluid_node.models import (
    PotentialFlow,
    StepRejected,
    StokesFlow,
    StokesSettings,
    linear_algebra,
)
from inflatables.settings import Setting, SettingError, setting


class ConstantPressurePlugin:
    """A plugin as a user's package would write it: defaults, __init__(config), solve."""

    defaults = {"level": 1.0}

    def __init__(self, config):
        self.level = config["level"]
        self.last_diagnostics = {}

    def solve(self, X, U, inflow):
        return np.full_like(np.asarray(X, dtype=float), self.level)


@pytest.fixture
def plugin(monkeypatch):
    entry = EntryPoint(
        "constant-pressure", f"{__name__}:ConstantPressurePlugin", fluid_node.ENTRY_POINT_GROUP
    )
    real = fluid_node.entry_points

    def fake(group):
        return (
            [*real(group=group), entry]
            if group == fluid_node.ENTRY_POINT_GROUP
            else real(group=group)
        )

    monkeypatch.setattr(fluid_node, "entry_points", fake)


def test_built_in_models_and_defaults():
    assert {"uniform", "potential", "stokes"} <= set(available_models())
    assert available_models() == sorted(available_models())
    inlet = {"inlet_panels": 12, "inlet_refinement": 6, "compatibility_tolerance": 0.5}
    assert model_defaults("stokes") == {"viscosity": 5e-3, **inlet}  # each its own keys
    assert model_defaults("potential") == {"density": 1.0, **inlet}
    assert model_defaults("uniform") == {}
    model = load_model("stokes", {"viscosity": 1e-2})
    assert isinstance(model, StokesFlow) and model.viscosity == 1e-2
    assert load_model("potential", {"density": 0.5}).density == 0.5


def test_plugin_is_found_by_name(plugin):
    assert "constant-pressure" in available_models()
    assert model_defaults("constant-pressure") == {"level": 1.0}
    model = load_model("constant-pressure", {"level": 2.5})
    assert np.all(model.solve(np.zeros((3, 2)), np.zeros((3, 2)), {"flux": 0.0}) == 2.5)
    with pytest.raises(ValueError, match="unknown key fluid.viscosity for fluid model "
                       "'constant-pressure'"):
        load_model("constant-pressure", {"viscosity": 1.0})


def test_unknown_model_lists_the_available_names(plugin):
    with pytest.raises(ValueError, match="unknown fluid model 'navier'") as error:
        load_model("navier", {})
    for name in ("constant-pressure", "potential", "stokes", "uniform"):
        assert name in str(error.value)


@pytest.mark.parametrize(
    "config, match",
    [
        ({"viscosity": -1.0}, "fluid.viscosity = -1.0 is out of range: accepted > 0"),
        ({"viscosity": 0.0}, "fluid.viscosity = 0.0 is out of range: accepted > 0"),
        ({"viscosity": "thick"}, "fluid.viscosity must be a number"),
        ({"viscosity": float("nan")}, "fluid.viscosity = nan is out of range: accepted > 0"),
        ({"density": 1.0}, "unknown key fluid.density for fluid model 'stokes'; its keys are: "
                            "viscosity, inlet_panels"),
        ({"inlet_panels": 1}, r"fluid.inlet_panels = 1 is out of range: accepted 2\.\.4096"),
        ({"inlet_panels": 2.5}, r"fluid.inlet_panels must be an integer \(2\.\.4096\)"),
        ({"inlet_refinement": 11}, r"fluid.inlet_refinement = 11 is out of range: .* 0\.\.10"),
        ({"compatibility_tolerance": 0.0}, "fluid.compatibility_tolerance"),
        ({"viscosty": 1.0}, "unknown key fluid.viscosty"),
        ({"model": "potential"}, "fluid.model = 'potential' does not match the model 'stokes'"),
    ],
)
def test_bad_config(config, match):
    with pytest.raises(ValueError, match=match):
        load_model("stokes", config)


def test_checked_settings_are_validated_once_with_the_defaults():
    """What the scene keeps of [fluid]: every key of the model, checked, defaults filled,
    without ``model``; a wrong value or key is a SettingError naming fluid.key."""
    assert checked_settings("stokes", {"model": "stokes", "viscosity": 1}) == {
        "viscosity": 1.0, "inlet_panels": 12, "inlet_refinement": 6,
        "compatibility_tolerance": 0.5}
    assert checked_settings("uniform", None) == {}
    with pytest.raises(SettingError, match="fluid.inlet_panels = 1 is out of range"):
        checked_settings("potential", {"inlet_panels": 1})
    with pytest.raises(SettingError, match="unknown key fluid.viscosity for fluid model "
                       "'potential'; its keys are: density, inlet_panels"):
        checked_settings("potential", {"viscosity": 1.0})


def test_dense_bytes_is_the_estimate_of_the_models_matrices():
    """Two dense float64 matrices (the bordered system, its LU factors) of the unknowns of
    the wall nodes, the inlet's inner nodes, the two double nodes and the border; None
    for the uniform pressure, which has none."""
    wall = 81
    inlet = 12 + 2 * 6 - 1
    assert dense_bytes("stokes", {}, wall) == 2 * 8 * (2 * (wall + inlet + 2) + 3) ** 2
    assert dense_bytes("potential", {"model": "potential", "inlet_panels": 20}, wall) == (
        2 * 8 * (wall + 20 + 2 * 6 - 1 + 2 + 3) ** 2)
    assert dense_bytes("uniform", {}, wall) is None


def test_a_model_is_built_from_typed_keywords_or_its_settings():
    """The constructor takes the values as they are (validated where a mapping enters):
    keywords or the settings dataclass, not both; the same model as load_model's."""
    wall = pancake_wall(4)
    by_name = load_model("stokes", {"viscosity": 1e-2, "inlet_panels": 8})
    by_keywords = StokesFlow(viscosity=1e-2, inlet_panels=8)
    by_settings = StokesFlow(StokesSettings(viscosity=1e-2, inlet_panels=8))
    for model in (by_keywords, by_settings):
        assert model.settings == by_name.settings and model.viscosity == 1e-2
        np.testing.assert_array_equal(model.inlet_fractions, by_name.inlet_fractions)
        np.testing.assert_array_equal(model.solve(wall, 0 * wall, {"flux": 0.0}),
                                      by_name.solve(wall, 0 * wall, {"flux": 0.0}))
    with pytest.raises(TypeError, match="not both"):
        StokesFlow(StokesSettings(), viscosity=1e-2)
    with pytest.raises(TypeError, match="viscosty"):
        StokesFlow(viscosty=1e-2)
    assert PotentialFlow(density=2.0).density == 2.0


class DeclaredPlugin:
    """The plugin contract: a settings dataclass, built with every key as a keyword; the
    relation between its keys checked in the dataclass's __post_init__."""

    @dataclass(frozen=True)
    class Settings:
        low: float = setting(0.0, doc="lower level")
        high: float = setting(1.0, doc="upper level")

        def __post_init__(self):
            if not self.low <= self.high:
                raise SettingError(f"fluid.high = {self.high!r} is below fluid.low")

    def __init__(self, *, low, high):
        self.levels = (low, high)


class DictPlugin:
    """An older form: a ``settings`` dict of Setting, built with the checked dict."""

    settings = {"level": Setting(float, 1.0, low=0.0, doc="the level")}

    def __init__(self, config):
        self.config = config


def test_the_plugin_forms_are_validated_and_built(monkeypatch):
    classes = {"declared": DeclaredPlugin, "dict": DictPlugin}
    monkeypatch.setattr(fluid_node, "_model_class", classes.__getitem__)
    assert list(settings_of("declared")) == ["low", "high"]
    assert load_model("declared", {"high": 3}).levels == (0.0, 3.0)
    with pytest.raises(SettingError, match="fluid.high = -1.0 is below fluid.low"):
        checked_settings("declared", {"high": -1})
    assert dense_bytes("declared", {}, 10) is None
    assert load_model("dict", {"level": 2}).config == {"level": 2.0}
    with pytest.raises(SettingError, match="fluid.level = -1.0 is out of range"):
        load_model("dict", {"level": -1})


CIRCLE = ellipse(24, 1.0, 1.0)
SHEAR = np.column_stack((CIRCLE[:, 1], 0 * CIRCLE[:, 0]))


@pytest.mark.parametrize("model_name", ["stokes", "potential"])
@pytest.mark.parametrize(
    "polygon, match",
    [
        (CIRCLE[::-1], "counter-clockwise"),
        (np.array([[0, 0], [1, 1], [1, 0], [0, 1]], dtype=float), "self-intersecting"),
        (np.array([[0, 0], [2, 0], [2, 2], [1, 0], [0, 2]], dtype=float), "self-intersecting"),
        (np.concatenate((CIRCLE[:5], CIRCLE[4:])), "repeated points"),
        (np.where(np.arange(24)[:, None] == 3, np.nan, CIRCLE), "finite"),
        (np.where(np.arange(24)[:, None] == 3, np.inf, CIRCLE), "finite"),
        (CIRCLE[:, :1], r"shape \(n, 2\)"),
        (CIRCLE[:2], r"n >= 3"),
    ],
)
def test_bad_polygons(model_name, polygon, match):
    model = load_model(model_name, {})
    velocity = np.zeros((len(polygon), 2))
    with pytest.raises(ValueError, match=match):
        model.traction_on_closed_contour(polygon, velocity)


def test_touching_polygon_is_self_intersecting():
    """A vertex touching another panel (a pinched contour) is rejected."""
    pinched = np.array([[0, 0], [2, 0], [2, 2], [1, 0.0], [0, 2]], dtype=float)
    pinched[3] = [1.0, 0.0]
    with pytest.raises(ValueError, match="self-intersecting"):
        load_model("stokes", {}).traction_on_closed_contour(pinched, 0 * pinched)


def test_bad_velocity_and_inflow():
    model = load_model("stokes", {})
    with pytest.raises(ValueError, match="V must have the shape of the nodes"):
        model.traction_on_closed_contour(CIRCLE, SHEAR[:-1])
    with pytest.raises(ValueError, match="V must be finite"):
        model.traction_on_closed_contour(CIRCLE, np.where(SHEAR == SHEAR[2, 0], np.nan, SHEAR))
    wall = pancake_wall(4)
    with pytest.raises(ValueError, match="U must have the shape of the nodes"):
        model.solve(wall, np.zeros((3, 2)), {"flux": 0.0})
    with pytest.raises(ValueError, match=r"inflow lacks the key 'flux'.*\['rate'\]"):
        model.solve(wall, 0 * wall, {"rate": 0.0})
    with pytest.raises(ValueError, match="inflow must be a dict with the key 'flux'"):
        model.solve(wall, 0 * wall, 0.0)
    with pytest.raises(ValueError, match="'flux' must be finite"):
        model.solve(wall, 0 * wall, {"flux": float("inf")})


@pytest.mark.parametrize("model_name", ["stokes", "potential"])
@pytest.mark.parametrize("where", ["traction", "multiplier", "singular"])
def test_non_finite_or_singular_solve_is_rejected(monkeypatch, model_name, where):
    """A near-singular system can give non-finite values without any LAPACK error:
    the models check the traction and the constraint multipliers."""
    real = linear_algebra.factorized

    class Broken:
        def __init__(self, system):
            if where == "singular":
                raise np.linalg.LinAlgError("exactly zero pivot")
            self.factors = real(system)

        def solve(self, rhs):
            solution = self.factors.solve(rhs)
            solution[2 if where == "traction" else -1] = np.inf if where == "traction" else np.nan
            return solution

    monkeypatch.setattr(linear_algebra, "factorized", Broken)
    model = load_model(model_name, {})
    match = "singular" if where == "singular" else "non-finite value"
    with pytest.raises(StepRejected, match=match):
        model.traction_on_closed_contour(CIRCLE, SHEAR)
    wall = pancake_wall(4)
    with pytest.raises(StepRejected, match=match):
        model.solve(wall, 0 * wall, {"flux": 0.0})


def test_an_exactly_singular_system_is_rejected():
    system = np.array([[1.0, 2.0], [2.0, 4.0]])
    with pytest.raises(StepRejected, match="stokes boundary-element system is singular"):
        linear_algebra.solve_checked(system, np.ones(2), "stokes")


def test_reused_factors_refine_to_the_direct_solution():
    """The first system is factorized; a nearby one (relative change 1e-6) is solved by
    refinement with those factors to the direct answer at round-off; a far one is
    factorized afresh, and its wall becomes the anchor."""
    rng = np.random.default_rng(3)
    first = rng.standard_normal((60, 60)) + 60.0 * np.eye(60)
    rhs = rng.standard_normal(60)
    reused = linear_algebra.ReusedFactorization()
    assert np.allclose(first @ reused.solve(first, rhs, np.zeros(1)), rhs, rtol=0, atol=1e-12)
    assert (reused.factorizations, reused.refinements) == (1, 0)
    near = first * (1.0 + 1e-6 * rng.standard_normal(first.shape))
    kept = near.copy()
    solution = reused.solve(near, rhs, np.ones(1))
    np.testing.assert_array_equal(near, kept)  # not overwritten
    direct = np.linalg.solve(near, rhs)
    assert np.max(np.abs(solution - direct)) <= 1e-14 * np.max(np.abs(direct))
    assert reused.factorizations == 1 and 1 <= reused.refinements <= 3
    assert reused.anchor.tolist() == [0.0]  # still the first system's factors
    far = rng.standard_normal((60, 60))  # no longer diagonally dominant: refinement diverges
    solution = reused.solve(far, rhs, np.full(1, 2.0))
    assert reused.factorizations == 2 and reused.anchor.tolist() == [2.0]
    assert np.max(np.abs(far @ solution - rhs)) <= 1e-10 * np.max(np.abs(far)) * np.max(
        np.abs(solution))
    # a system of another size (a wall with another node count): factorized, not refined
    smaller = first[:50, :50]
    solution = reused.solve(smaller, rhs[:50], np.full(1, 3.0))
    assert reused.factorizations == 3 and reused.anchor.tolist() == [3.0]
    np.testing.assert_allclose(smaller @ solution, rhs[:50], rtol=0, atol=1e-12)


def test_a_refactorization_reuses_the_old_factors_array_and_leaves_the_system():
    """A refactorization of a system of the same size writes its factors into the array
    of the old ones (no fresh N^2 array) and leaves the caller's system as it was; its
    solution is that of a direct solve of the same system, bit for bit."""
    rng = np.random.default_rng(5)
    first = rng.standard_normal((40, 40)) + 40.0 * np.eye(40)
    rhs = rng.standard_normal(40)
    reused = linear_algebra.ReusedFactorization()
    reused.solve(first, rhs, np.zeros(1))
    storage = reused.factors.lu
    far = rng.standard_normal((40, 40))  # refinement diverges: factorized afresh
    kept = far.copy()
    solution = reused.solve(far, rhs, np.ones(1))
    assert reused.factorizations == 2
    assert np.shares_memory(reused.factors.lu, storage)  # the same array, far's factors now
    np.testing.assert_array_equal(far, kept)
    direct = linear_algebra.factorized(far.copy()).solve(rhs)
    np.testing.assert_array_equal(solution, direct)


def test_a_singular_refactorization_leaves_no_factors_and_the_next_solve_starts_afresh():
    rng = np.random.default_rng(6)
    regular = rng.standard_normal((20, 20)) + 20.0 * np.eye(20)
    rhs = rng.standard_normal(20)
    reused = linear_algebra.ReusedFactorization()
    reused.solve(regular, rhs, np.zeros(1))
    singular = np.zeros((20, 20))
    with pytest.raises(np.linalg.LinAlgError, match="exactly zero pivot"):
        reused.solve(singular, rhs, np.ones(1))
    assert reused.factors is None and reused.anchor is None
    solution = reused.solve(regular, rhs, np.full(1, 2.0))
    assert reused.factorizations == 2 and reused.anchor.tolist() == [2.0]
    np.testing.assert_array_equal(solution, linear_algebra.factorized(regular.copy())
                                  .solve(rhs))


def test_max_row_sum_is_the_max_norm_of_numpy():
    """The compiled |A|_inf of the refinement's round-off test equals numpy's to
    round-off, for row counts that are and are not multiples of the four rows summed at
    once, and is NaN when an entry is."""
    from fluid_node.kernels.dense import max_row_sum

    rng = np.random.default_rng(7)
    for rows, columns in ((1, 1), (3, 5), (4, 4), (9, 7), (215, 215)):
        matrix = rng.standard_normal((rows, columns)) * rng.uniform(0.1, 10.0, (rows, 1))
        expected = np.abs(matrix).sum(axis=1).max()
        assert abs(max_row_sum(matrix) - expected) <= 1e-15 * columns * expected
    matrix[5, 3] = np.nan
    assert np.isnan(max_row_sum(matrix))
    assert max_row_sum(np.zeros((6, 3))) == 0.0


def test_fluid_component_reuses_factors_and_keeps_them_in_its_state():
    """Successive do_step calls refine the first call's factors; a component restored
    from serialize_state re-makes the same factors, so its next traction equals the
    original component's bit for bit; the tractions agree with a direct solve to
    round-off."""
    from fluid_node.component import FluidComponent

    wall = pancake_wall(8)
    theta = np.linspace(0.0, np.pi, len(wall))
    moved = wall + 1e-3 * np.column_stack((np.zeros(len(wall)), np.sin(theta)))
    further = wall + 2e-3 * np.column_stack((np.zeros(len(wall)), np.sin(theta)))
    velocity = np.zeros_like(wall)
    velocity[1:-1, 0] = 1e-2  # sideways: a flow to solve for (the hinges are fixed)

    def step(component, t, X):
        out = component.do_step(t, 0.5, {"X": X, "U": velocity, "flux": 0.0})
        assert out["status"] == "ok", out["message"]
        return out

    def fresh():
        component = FluidComponent()
        component.instantiate({"fluid": {"model": "stokes"}})
        return component

    component = fresh()
    first = step(component, 0.0, wall)
    again = step(component, 0.0, moved)
    assert first["diagnostics"]["refinements"] == 0
    assert again["diagnostics"]["refinements"] >= 1
    direct = load_model("stokes", {}).solve(moved, velocity, {"flux": 0.0})
    scale = np.max(np.abs(direct))
    assert np.max(np.abs(again["traction"] - direct)) <= 1e-12 * scale
    restored = fresh()
    restored.deserialize_state(component.serialize_state())
    np.testing.assert_array_equal(step(restored, 0.5, further)["traction"],
                                  step(component, 0.5, further)["traction"])
    # a state without factors (an older file, or a fresh component) restores to none
    plain = fresh()
    plain.deserialize_state(b'{"model": "stokes"}')
    np.testing.assert_array_equal(step(plain, 0.0, wall)["traction"], first["traction"])


def test_kept_system_array_leaves_no_trace_of_earlier_calls():
    """StokesFlow keeps the array of its bordered system from call to call while the size
    stays; every call sets all of it, so a model that solved other walls before (other
    sizes, with and without hinges) returns what a fresh model returns, bit for bit; with
    reused factors, what a fresh model restored to its factors returns (walls of one size:
    the factors are those of one wall's system)."""
    wall = pancake_wall(8)
    theta = np.linspace(0.0, np.pi, len(wall))
    velocity = np.zeros_like(wall)
    velocity[1:-1, 0] = 1e-2
    moved = wall + 1e-3 * np.column_stack((np.zeros(len(wall)), np.sin(theta)))
    other = pancake_wall(12)
    rotating = ellipse(40) @ np.array([[0.0, 1.0], [-1.0, 0.0]])  # a rigid rotation
    calls = [
        lambda model: model.solve(wall, velocity, {"flux": 0.0}),
        lambda model: model.solve(moved, velocity, {"flux": 0.0}),
        lambda model: model.traction_on_closed_contour(ellipse(40), rotating),
        lambda model: model.solve(other, np.zeros_like(other), {"flux": 0.0}),
        lambda model: model.solve(wall, velocity, {"flux": 0.0}),
    ]
    for reuse in (False, True):
        model = StokesFlow()
        if reuse:
            model.reuse_factors()
        kept = []
        for call in calls[:3] + calls[4:] if reuse else calls:
            fresh = StokesFlow()
            if reuse:
                fresh.reuse_factors()
                fresh.restore_factors(model.factors_anchor())
            np.testing.assert_array_equal(call(model), call(fresh))
            kept.append(model._workspace)
        assert kept[0] is kept[1] and kept[1] is not kept[2]


def test_incompatible_flux_is_an_error_not_a_silent_solve():
    wall = pancake_wall(4)
    model = load_model("stokes", {"compatibility_tolerance": 0.5})
    # The wall at rest but an inflow: the fluid has nowhere to go.
    with pytest.raises(ValueError, match="incompatible boundary flux.*compatibility_tolerance"):
        model.solve(wall, 0 * wall, {"flux": 1.0})
    # A closed contour expanding uniformly without any inlet.
    with pytest.raises(ValueError, match="incompatible boundary flux"):
        model.traction_on_closed_contour(CIRCLE, CIRCLE.copy())
    # At rest with no inflow the mismatch is 0 (not 0/0) and nothing is corrected.
    model.solve(wall, 0 * wall, {"flux": 0.0})
    assert model.last_diagnostics["flux_mismatch"] == 0.0
    assert model.last_diagnostics["wall_correction"] == 0.0


def test_uniform_model_does_nothing():
    model = load_model("uniform", {})
    assert model_defaults("uniform") == {}  # it uses no setting
    with pytest.raises(ValueError, match="unknown key fluid.viscosity for fluid model 'uniform'; "
                       "its keys are: none"):
        load_model("uniform", {"viscosity": 5e-3})
    wall = pancake_wall(4)
    assert np.all(model.solve(wall, 0 * wall, {"flux": 3.0}) == 0.0)
    with pytest.raises(ValueError, match="U must have the shape"):
        model.solve(wall, np.zeros((2, 2)), {"flux": 0.0})


def test_component_life_cycle():
    component = FluidComponent()
    caps = component.instantiate({"fluid": {"model": "stokes", "viscosity": 5e-3}})
    assert caps == {"can_get_set_state": True, "stateless": True, "model": "stokes"}
    assert component.initialize(0.0) == {}
    wall = pancake_wall(4)
    out = component.do_step(0.0, 0.44, {"X": wall, "U": 0 * wall, "flux": 0.0})
    assert out["status"] == "ok" and out["message"] == ""
    assert out["traction"].shape == wall.shape and "flux_mismatch" in out["diagnostics"]
    token = component.get_state()
    component.set_state(token)
    data = component.serialize_state()
    # the state is the token and the wall whose factors the model reuses (the last solve's)
    assert json.loads(data) == {**token, "factors_anchor": wall.tolist()}
    component.deserialize_state(data)
    with pytest.raises(ValueError, match="does not belong"):
        component.set_state({"model": "potential"})
    component.terminate()


def _component(model="stokes"):
    component = FluidComponent()
    component.instantiate({"fluid": {"model": model}})
    return component


WALL = pancake_wall(4)
CROSSED = WALL.copy()
CROSSED[5] = CROSSED[len(WALL) // 2 + 5]  # a wall node thrown across the pancake


@pytest.mark.parametrize("model_name", ["stokes", "potential"])
@pytest.mark.parametrize(
    "X, U, flux, match",
    [
        (WALL[::-1], 0 * WALL, 0.0, "counter-clockwise"),
        (CROSSED, 0 * WALL, 0.0, "self-intersecting"),
        (np.where(np.arange(len(WALL))[:, None] == 3, np.nan, WALL), 0 * WALL, 0.0,
         "X must be finite"),
        (WALL, np.full_like(WALL, np.inf), 0.0, "U must be finite"),
        (WALL, 0 * WALL, 1.0, "incompatible boundary flux"),
    ],
)
def test_component_discards_what_a_smaller_step_can_cure(model_name, X, U, flux, match):
    out = _component(model_name).do_step(0.0, 0.44, {"X": X, "U": U, "flux": flux})
    assert out["status"] == "discard", out
    assert match in out["message"] and model_name in out["message"]
    assert out["traction"].shape == WALL.shape and np.all(out["traction"] == 0.0)


def test_component_discards_a_non_finite_solve(monkeypatch):
    class NotFinite:
        def __init__(self, system):
            pass

        def solve(self, rhs):
            return np.full(len(rhs), np.nan)

    monkeypatch.setattr(linear_algebra, "factorized", NotFinite)
    out = _component().do_step(0.0, 0.44, {"X": WALL, "U": 0 * WALL, "flux": 0.0})
    assert out["status"] == "discard" and "non-finite" in out["message"]


@pytest.mark.parametrize(
    "inputs, match",
    [
        ({"X": WALL, "U": 0 * WALL}, r"missing key\(s\) \['flux'\]"),
        ({"U": 0 * WALL, "flux": 0.0}, r"missing key\(s\) \['X'\]"),
        ({"X": WALL, "U": WALL[:-1], "flux": 0.0}, "same shape"),
        ({"X": WALL[:, :1], "U": WALL[:, :1], "flux": 0.0}, "same shape"),
        ({"X": WALL, "U": 0 * WALL, "flux": "fast"}, "'flux' must be a number"),
        ({"X": WALL, "U": 0 * WALL, "flux": float("nan")}, "'flux' must be finite"),
        ([WALL, 0 * WALL, 0.0], "must be a dict"),
    ],
)
def test_component_reports_broken_inputs_as_error(inputs, match):
    out = _component().do_step(0.0, 0.44, inputs)
    assert out["status"] == "error"
    assert re.search(match, out["message"]), out["message"]


def test_component_reports_a_model_bug_as_error_without_raising(monkeypatch):
    def bug(*args):
        raise ZeroDivisionError("a bug")

    component = _component()
    monkeypatch.setattr(component._model, "solve", bug)
    out = component.do_step(0.0, 0.44, {"X": WALL, "U": 0 * WALL, "flux": 0.0})
    assert out["status"] == "error" and "unexpected ZeroDivisionError: a bug" in out["message"]
    monkeypatch.setattr(component._model, "solve", lambda X, U, inflow: np.zeros((3, 2)))
    out = component.do_step(0.0, 0.44, {"X": WALL, "U": 0 * WALL, "flux": 0.0})
    assert out["status"] == "error" and "traction has shape" in out["message"]


def test_component_rejects_bad_config():
    with pytest.raises(ValueError, match="unknown fluid model 'nope'"):
        FluidComponent().instantiate({"fluid": {"model": "nope"}})
    with pytest.raises(ValueError, match="fluid.density = -1.0 is out of range: accepted > 0"):
        FluidComponent().instantiate({"fluid": {"model": "potential", "density": -1.0}})


def test_fluid_node_imports_no_transport():
    import subprocess
    import sys

    code = (
        "import sys, fluid_node, fluid_node.component, fluid_node.models;"
        "bad = [m for m in ('zenoh', 'msgpack', 'coordinator') if m in sys.modules];"
        "print(bad); sys.exit(bool(bad))"
    )
    assert subprocess.run([sys.executable, "-c", code], capture_output=True).returncode == 0


def test_component_serves_a_model_without_diagnostics():
    """A plugin need not keep ``last_diagnostics`` (nor take ``panel_flux``): its traction is
    served with empty diagnostics."""

    class Bare:
        def solve(self, X, U, inflow):
            return np.ones_like(X)

    component = _component()
    component._model = Bare()
    component._takes_panel_flux = False
    out = component.do_step(0.0, 0.44, {"X": WALL, "U": 0 * WALL, "flux": 0.0,
                                        "panel_flux": np.zeros(len(WALL) - 1)})
    assert out["status"] == "ok", out["message"]
    assert out["diagnostics"] == {} and np.all(out["traction"] == 1.0)


@pytest.mark.parametrize("model_name", ["stokes", "potential"])
def test_the_flux_mismatch_stays_meaningful_as_the_inflow_passes_through_zero(model_name):
    """A wall that moves (gross motion int |U . n| ds of order 1e-2) with a net flux of
    round-off, and an inflow Q of 1e-14, as at the end of an inflow: the mismatch is
    measured against int |U . n| ds where |Q| is below 1e-6 of it, so round-off is not an
    incompatibility. Against |Q| alone it was about 1 here, above the default tolerance
    0.5, and the step was rejected (a run stopped so at t = 300.025 with 256 elements,
    BDF2, dt = 0.0275)."""
    wall = pancake_wall(4)
    model = load_model(model_name, {})
    probe = load_model(model_name, {"compatibility_tolerance": 1e30})  # reads any wall
    rng = np.random.default_rng(3)
    velocity = 0.01 * rng.standard_normal(wall.shape)
    velocity[[0, -1]] = 0.0  # the hinges are fixed
    tangents = np.gradient(wall, axis=0)
    normals = np.stack([tangents[:, 1], -tangents[:, 0]], axis=1)
    normals[[0, -1]] = 0.0

    def wall_flux(U):
        probe.solve(wall, U, {"flux": 0.0})
        return probe.last_diagnostics["wall_flux"]

    velocity -= wall_flux(velocity) / wall_flux(normals) * normals  # net flux: round-off
    assert abs(wall_flux(velocity)) < 1e-15
    flux = 1e-14
    model.solve(wall, velocity, {"flux": flux})
    assert model.last_diagnostics["flux_mismatch"] < 1e-3
    assert abs(wall_flux(velocity) - flux) / flux > 0.5  # what |Q| alone made of it

"""Every setting is declared once, by the component that owns it (issue 12).

The scene schema must be the components' declarations themselves (not copies), the
components' own validation must give what the scene gives, and no module may write a
declared key's default or two-sided range down a second time (an AST scan of the source).
"""

import ast
import dataclasses
from pathlib import Path

import pytest

import fluid_node
from coordinator.run import scene as scene_module
from coordinator.run import scene_files
from coordinator.run.results import SELECTABLE_FIELDS
from coordinator.run.scene import SCHEMA, load_scene, scene_schema
from fluid_node import checked_settings, load_model, model_defaults, settings_of
from fluid_node.models import PotentialFlow, StokesFlow, UniformPressure
from inflatables.settings import Setting, build
from structure_node import config as structure_config
from structure_node.config import GeometrySettings, StructureSettings

ROOT = Path(__file__).resolve().parents[2]
COUPLING_DECLARATIONS = tuple(f"coordinator/coupling/{name}.py" for name in (
    "accelerations", "convergence", "predictors", "schemes", "section"))
"""The coupling's parts, each declaring its own keys of ``[coupling]``."""
PACKAGES = ("inflatables", "coordinator", "structure_node", "fluid_node")
BUILT_IN = {cls.name: cls for cls in (UniformPressure, PotentialFlow, StokesFlow)}
OWNERS = {
    "geometry": structure_config.GEOMETRY_SETTINGS,
    "structure": structure_config.STRUCTURE_SETTINGS,
    "run": scene_module.RUN_SETTINGS,
    "inflow": scene_module.INFLOW_SETTINGS,
    "coupling": scene_module.COUPLING_SETTINGS,
    "output": scene_module.OUTPUT_SETTINGS,
    "contact": structure_config.CONTACT_SETTINGS,
}


def _facts(setting: Setting) -> tuple:
    return (setting.kind, setting.default, setting.low, setting.high, setting.low_open,
            setting.high_open, setting.choices, setting.accepted)


@pytest.mark.parametrize("model", sorted(BUILT_IN))
def test_the_scene_schema_is_the_components_declarations(model):
    schema = scene_schema(model)
    assert list(schema) == ["run", "geometry", "structure", "fluid", "inflow", "coupling",
                            "output", "contact"]
    for section, declared in OWNERS.items():
        assert schema[section] is declared  # derived: the very same objects
    fluid = {"model": scene_module.FLUID_MODEL, **settings_of(model)}
    assert list(schema["fluid"]) == list(fluid)
    for key, setting in fluid.items():
        assert schema["fluid"][key] is setting
        assert _facts(schema["fluid"][key]) == _facts(setting)
    assert SCHEMA["fluid"] == {"model": scene_module.FLUID_MODEL}


@pytest.mark.parametrize("model", sorted(BUILT_IN))
def test_scene_defaults_are_the_components_defaults(model):
    scene = load_scene({"fluid": {"model": model}})
    for section, declared in OWNERS.items():
        # [[contact.obstacles]] is a list of tables, no declared setting: none by default
        extra = {"obstacles": []} if section == "contact" else {}
        assert scene[section] == {**{key: s.default for key, s in declared.items()}, **extra}
    assert scene["geometry"] == dataclasses.asdict(build(GeometrySettings, "geometry", {}))
    assert scene["structure"] == dataclasses.asdict(build(StructureSettings, "structure", {}))
    fluid = {key: value for key, value in scene["fluid"].items() if key != "model"}
    assert fluid == model_defaults(model) == checked_settings(model, {})
    assert scene["output"]["fields"] == list(SELECTABLE_FIELDS)


def test_each_model_declares_only_the_keys_it_uses():
    assert settings_of("uniform") == {}
    assert "viscosity" not in settings_of("potential")
    assert "density" not in settings_of("stokes")
    common = set(settings_of("stokes")) & set(settings_of("potential"))
    assert common == {"inlet_panels", "inlet_refinement", "compatibility_tolerance"}
    # the common keys are declared once (the same objects in both models)
    for key in common:
        assert settings_of("stokes")[key] is settings_of("potential")[key]


def test_the_fluids_listing_shows_each_models_keys(capsys):
    from coordinator.cli import main

    assert main(["fluids"]) == 0
    lines = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()}
    assert lines["uniform"].split(None, 1)[1] == "(no settings)"
    assert "viscosity" not in lines["potential"] and "density=1.0 (> 0)" in lines["potential"]
    assert "density" not in lines["stokes"] and "viscosity=0.005 (> 0)" in lines["stokes"]
    assert "inlet_panels=12 (2..4096)" in lines["stokes"]


def test_another_models_key_is_checked_and_left_out():
    """`--set fluid.model=potential` on a scene that sets the Stokes viscosity."""
    scene = load_scene("pancake", ["fluid.model=potential"])
    assert "viscosity" not in scene["fluid"] and scene["fluid"]["density"] == 1.0
    assert load_scene(scene_files.tomllib.loads(scene.text)).sections == scene.sections
    uniform = load_scene("pancake", ["fluid.model=uniform"])
    assert uniform["fluid"] == {"model": "uniform"}


def test_components_accept_what_the_scene_accepts():
    """The same declaration converts the same way in the scene and in the components."""
    assert build(StructureSettings, "structure", {"interface_points": 2.0}).interface_points == 2
    assert load_scene(None, ["structure.interface_points=2.0"])["structure"][
        "interface_points"] == 2
    assert load_model("stokes", {"viscosity": 1}).viscosity == 1.0


def test_a_plugin_with_only_defaults_gets_a_permissive_declaration(monkeypatch):
    class Plain:
        defaults = {"level": 1.0, "viscosity": 2e-3}

        def __init__(self, config):
            self.config = config

    monkeypatch.setattr(fluid_node, "_model_class", lambda name: Plain)
    settings = settings_of("plain")
    assert settings["level"].kind is float and settings["level"].default == 1.0
    # a built-in key name keeps the built-ins' range, with the plugin's default
    assert settings["viscosity"].default == 2e-3 and settings["viscosity"].accepted == "> 0"
    assert load_model("plain", {"level": 3}).config == {"level": 3.0, "viscosity": 2e-3}
    with pytest.raises(ValueError, match="fluid.viscosity = -1.0 is out of range"):
        load_model("plain", {"viscosity": -1.0})


# -- the source scan -------------------------------------------------------------------

def _sources():
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            yield path, ast.parse(path.read_text(encoding="utf-8"), str(path))


def _declared():
    """(key, Setting) of every declaration: the coordinator's, the structure's and every
    built-in fluid model's."""
    pairs = [(key, s) for section in OWNERS.values() for key, s in section.items()]
    pairs.append(("model", scene_module.FLUID_MODEL))
    pairs += [(key, s) for name in BUILT_IN for key, s in settings_of(name).items()]
    return pairs


def _same(a, b) -> bool:
    return type(a) is type(b) and a == b


def test_setting_is_constructed_only_where_a_key_is_declared():
    """One ``setting(...)`` (a settings dataclass's field) or ``Setting(...)`` call per
    distinct declaration (a second one for the same key, anywhere, fails this)."""
    calls = [
        (path.relative_to(ROOT).as_posix(), node.lineno)
        for path, tree in _sources() for node in ast.walk(tree)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
        and node.func.id in ("Setting", "setting")
    ]
    distinct = {id(s) for _, s in _declared()}
    # inflatables/settings.py builds the declarations of plugins' defaults (permissive)
    # and of settings dataclasses' fields (declarations): two calls, not keys
    owners = {"structure_node/config.py", "fluid_node/models/settings.py",
              "coordinator/run/scene.py", "coordinator/run/inflow.py",
              "inflatables/settings.py", *COUPLING_DECLARATIONS}
    assert {path for path, _ in calls} <= owners, calls
    assert len(calls) == len(distinct) + 2, calls


def test_no_module_writes_a_declared_default_again():
    """No dict literal ``{"key": default}`` nor ``.get("key", default)`` with a declared
    key's own default, and no comparison chain with a declared two-sided range
    (``4 <= v <= 20``), anywhere in the packages: a dict of defaults or a range check
    copied next to the declarations fails here."""
    defaults: dict[str, list] = {}
    ranges = set()
    for key, setting in _declared():
        if not isinstance(setting.default, list):
            defaults.setdefault(key, []).append(setting.default)
        if setting.low is not None and setting.high is not None:
            ranges.add((setting.low, setting.high))
    found = []
    for path, tree in _sources():
        where = path.relative_to(ROOT).as_posix()
        for node in ast.walk(tree):
            pairs = []
            if isinstance(node, ast.Dict):
                pairs = list(zip(node.keys, node.values, strict=True))
            elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                  and node.func.attr == "get" and len(node.args) == 2):
                pairs = [tuple(node.args)]
            for key, value in pairs:
                if (isinstance(key, ast.Constant) and isinstance(value, ast.Constant)
                        and key.value in defaults
                        and any(_same(value.value, d) for d in defaults[key.value])):
                    found.append(f"{where}:{node.lineno}: {key.value!r}: {value.value!r}")
            if isinstance(node, ast.Compare) and len(node.comparators) == 2:
                bounds = (node.left, node.comparators[1])
                if all(isinstance(b, ast.Constant) for b in bounds):
                    pair = tuple(b.value for b in bounds)
                    if pair in ranges:
                        found.append(f"{where}:{node.lineno}: range {pair}")
    assert not found, "declared defaults or ranges written again:\n" + "\n".join(found)

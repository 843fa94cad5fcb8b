"""Scene parsing: defaults, validation by name, overrides, shipped scenes."""

import json
import math
import re

import pytest
import tomllib

from coordinator.run.scene import SCHEMA, SceneError, load_scene, parse_override, shipped_scenes


def test_default_scene_is_the_paper_case():
    scene = load_scene()
    assert scene["geometry"]["kind"] == "pancake"
    assert scene["geometry"]["w"] == 9.0
    assert math.isclose(scene["geometry"]["r"], 1 / 3, rel_tol=1e-15)
    assert scene["geometry"]["elements"] == 64
    assert scene["run"]["dt"] == 0.44 and scene["run"]["t_end"] == 500.0
    assert scene["structure"]["model"] == "string"
    assert scene["fluid"]["model"] == "stokes"
    assert scene["fluid"]["viscosity"] == 5e-3
    assert scene["coupling"]["acceleration"] == "iqn-ils"


def test_every_schema_key_is_filled():
    scene = load_scene({})
    for section, keys in SCHEMA.items():
        assert set(keys) <= set(scene[section])


def test_text_reproduces_the_scene():
    scene = load_scene("pancake", ["geometry.elements=16", "fluid.model=potential"])
    again = load_scene(tomllib.loads(scene.text))
    assert again.sections == scene.sections


@pytest.mark.parametrize("name", sorted(shipped_scenes()))
def test_shipped_scenes_load_with_every_value_of_their_file(name):
    """Each key of the shipped file is in the loaded scene with the file's value (none
    ignored or replaced by a default), and the run writes NAME.h5."""
    scene = load_scene(name)
    assert scene.path.name == name + ".toml"
    assert shipped_scenes()[name]
    with scene.path.open("rb") as file:
        written = tomllib.load(file)
    loaded = {section: {key: scene[section][key] for key in keys}
              for section, keys in written.items()}
    assert loaded == written
    assert scene["run"]["output"] == name + ".h5"


@pytest.mark.parametrize(("name", "overrides"), [
    ("pancake-kl", ["structure.model=kirchhoff-love"]),
    ("pancake-potential", ["fluid.model=potential"]),
    ("pancake-uniform", ["fluid.model=uniform"]),
])
def test_a_variant_of_the_paper_case_differs_from_it_only_as_its_name_says(name, overrides):
    """The variants of the paper's case (their descriptions: 'the paper's case with ...
    instead of ...') are the shipped paper's case with that one override."""
    expected = load_scene("pancake", [*overrides, f'run.output="{name}.h5"'])
    assert load_scene(name).sections == expected.sections


def test_w20_scene_matches_the_paper():
    scene = load_scene("pancake-w20")
    assert scene["geometry"]["w"] == 20.0
    assert scene["geometry"]["elements"] == 153
    assert scene["geometry"]["grading"] > 0
    assert scene["run"]["dt"] == 6.5e-2


@pytest.mark.parametrize(
    ("override", "value"),
    [("fluid.model=uniform", "uniform"), ("geometry.elements=32", 32), ("run.dt=0.1", 0.1),
     ("structure.inertia=false", False), ('output.fields=["X", "volume"]', ["X", "volume"])],
)
def test_overrides(override, value):
    section, key, _ = parse_override(override)
    assert load_scene(None, [override])[section][key] == value


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("geometry.elements=1", "geometry.elements = 1 is out of range: accepted 2..100000"),
        ("geometry.elements=100001", "geometry.elements = 100001 is out of range"),
        ("structure.quadrature_points=3", "structure.quadrature_points = 3 is out of range: "
         "accepted 4..20"),
        ("structure.quadrature_points=21", "structure.quadrature_points"),
        ("fluid.inlet_panels=-1", "fluid.inlet_panels = -1 is out of range: accepted "
         "2..4096"),
        ("fluid.compatibility_tolerance=-1", "fluid.compatibility_tolerance = -1.0 is "
         "out of range: accepted > 0"),
        ("fluid.density=0", "fluid.density = 0.0 is out of range: accepted > 0"),
        ("fluid.level=1", "unknown key fluid.level for fluid model 'stokes'; keys of "
         "[fluid] are: model, viscosity, inlet_panels"),
        ("inflow.final_volume=6", "inflow.final_volume = 6 is out of range: accepted > the "
         "initial enclosed area 6.339"),
        ("geometry.elements=2.5", "geometry.elements must be an integer"),
        ("structure.stiffness=0", "structure.stiffness = 0.0 is out of range: accepted > 0"),
        ("structure.stiffness=-1", "structure.stiffness"),
        ("geometry.r=0", "geometry.r"),
        ("geometry.w=-1", "geometry.w"),
        ("structure.model=beam", "one of 'string', 'kirchhoff-love'"),
        ("fluid.model=lava", "fluid.model = 'lava' is not an available fluid model"),
        ("fluid.viscosity=-1", "fluid.viscosity"),
        ("coupling.acceleration=magic", "coupling.acceleration"),
        ("structure.stifness=2", "unknown key structure.stifness"),
        ("solver.tolerance=1", "unknown section [solver]"),
        ("inflow.final_volume=\"circle\"", "inflow.final_volume"),
        ("inflow.t2=50", "inflow.t2 = 50.0 is out of range: accepted >= inflow.t1"),
        ("run.dt=600", "run.dt = 600.0 exceeds run.t_end"),
        ("structure.inertia=1", "structure.inertia must be true or false"),
        ('output.fields=["X", "speed"]', "output.fields"),
        ("elements=3", "not of the form section.key=value"),
    ],
)
def test_bad_values_name_the_key(override, message):
    with pytest.raises(SceneError, match=message.replace("[", r"\[").replace("(", r"\(")):
        load_scene(None, [override])


def test_arc_chord_must_fit_the_circle():
    with pytest.raises(SceneError, match="geometry.chord"):
        load_scene({"geometry": {"kind": "arc", "radius": 1.0, "chord": 2.0}})


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(SceneError, match="does not exist"):
        load_scene(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[run\n")
    with pytest.raises(SceneError, match="not valid TOML"):
        load_scene(bad)
    with pytest.raises(SceneError, match="no shipped scene named 'nope'"):
        load_scene("nope")


@pytest.mark.parametrize(
    "name", ["a\nb.h5", "tab\there.h5", 'quote"and\\back.h5', "bell\x07\x7f\r\b\f.h5"]
)
def test_control_characters_in_strings_survive_the_stored_text(name):
    scene = load_scene(None, [f"run.output={json.dumps(name)}"])
    assert scene["run"]["output"] == name
    assert tomllib.loads(scene.text)["run"]["output"] == name
    assert load_scene(tomllib.loads(scene.text)).sections == scene.sections


def test_a_value_that_does_not_read_back_is_a_scene_error():
    from coordinator.run import scene_files

    sections = load_scene().sections
    sections["fluid"]["viscosity"] = math.nan
    with pytest.raises(SceneError, match="fluid.viscosity = nan does not read back"):
        scene_files.check_round_trip(sections, scene_files.to_toml(sections))


def test_numeric_final_volume_above_the_initial_area_and_quadrature_limits_pass():
    assert load_scene(None, ["inflow.final_volume=6.4"])["inflow"]["final_volume"] == 6.4
    arc = load_scene({"geometry": {"kind": "arc"}, "inflow": {"final_volume": 3.3}})
    assert arc["inflow"]["final_volume"] == 3.3
    for points in (4, 20):
        overrides = [f"structure.quadrature_points={points}"]
        assert load_scene(None, overrides)["structure"]["quadrature_points"] == points


def test_fluid_model_errors_without_a_key_name_the_section(monkeypatch):
    import fluid_node

    def refuse(name, config=None):
        raise ValueError("this model needs a GPU")

    monkeypatch.setattr(fluid_node, "checked_settings", refuse)
    with pytest.raises(SceneError, match=r"\[fluid\] is rejected by fluid model 'stokes': "
                       "this model needs a GPU"):
        load_scene()


def test_scene_path_mistakes_are_explained(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SceneError, match="'pancake.toml' does not exist; there is a shipped "
                       "scene 'pancake': run it by name"):
        load_scene("pancake.toml")
    with pytest.raises(SceneError, match="'nope.toml' does not exist$"):
        load_scene("nope.toml")
    (tmp_path / "scenes").mkdir()
    with pytest.raises(SceneError, match="'scenes' is a directory"):
        load_scene("scenes")
    with pytest.raises(SceneError, match="is a directory"):
        load_scene(tmp_path / "scenes")
    (tmp_path / "pancake").mkdir()  # a bare shipped name still means the shipped scene
    assert load_scene("pancake").path.name == "pancake.toml"
    latin = tmp_path / "latin.toml"
    latin.write_bytes('[run]\noutput = "caf\u00e9.h5"\n'.encode("latin-1"))
    with pytest.raises(SceneError, match=re.escape(f"scene file {str(latin)!r} is not UTF-8")):
        load_scene(latin)

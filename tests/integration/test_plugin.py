"""A fluid plugin defined here, installed as an entry point, selected by name in a scene.

The plugin ``wall-shear`` declares its key in a settings dataclass and is built with it as
a keyword (the plugin contract, docs/design.md#plugins). It returns a purely tangential
traction of magnitude ``shear`` along the wall's nodal tangents: it has no normal part, so
it satisfies the gauge of docs/design.md#plugins as it is, and the recorded traction of
every step must be exactly ``shear * tangent(X)`` of that step's interface. The plugin
reaches the fluid node process the way a user's package would: through a
``*.dist-info/entry_points.txt`` on the Python path.
"""

import os
import sys
import textwrap

import numpy as np
import pytest

from coordinator.run.claims import new_run_id
from coordinator.run.launcher import launch_nodes
from coordinator.run.results import MemoryRecorder
from coordinator.run.scene import load_scene
from coordinator.run.timeloop import run_coupled
from fluid_node import available_models, checked_settings, dense_bytes, load_model
from fluid_node.component import FluidComponent
from structure_node.component import StructureComponent

PLUGIN_SOURCE = '''
from dataclasses import dataclass

import numpy as np

from inflatables.settings import setting


@dataclass(frozen=True)
class WallShearSettings:
    """The plugin's keys, declared once: the scene, ``inflatables fluids`` and the fluid
    node validate them from here."""

    shear: float = setting(1e-3, low=0, doc="tangential traction along the wall")


class WallShear:
    """Tangential traction shear * t at the wall nodes (t: central-difference tangent)."""

    Settings = WallShearSettings

    def __init__(self, *, shear):
        self.shear = shear
        self.last_diagnostics = {"flux_mismatch": 0.0}

    def solve(self, X, U, inflow):
        return self.shear * tangents(np.asarray(X, dtype=float))


def tangents(X):
    forward = np.diff(X, axis=0)
    t = np.vstack([forward[:1], forward[:-1] + forward[1:], forward[-1:]])
    return t / np.linalg.norm(t, axis=1, keepdims=True)
'''


@pytest.fixture
def wall_shear_plugin(tmp_path, monkeypatch):
    """Install the plugin package and its entry point on sys.path and PYTHONPATH."""
    package = tmp_path / "wall_shear_plugin"
    package.mkdir()
    (package / "__init__.py").write_text(textwrap.dedent(PLUGIN_SOURCE))
    info = tmp_path / "wall_shear_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: wall-shear-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[inflatables.fluid]\nwall-shear = wall_shear_plugin:WallShear\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    path = os.pathsep.join(filter(None, [str(tmp_path), os.environ.get("PYTHONPATH")]))
    monkeypatch.setenv("PYTHONPATH", path)
    yield sys.modules.setdefault("wall_shear_plugin", __import__("wall_shear_plugin"))
    sys.modules.pop("wall_shear_plugin", None)


@pytest.fixture
def broken_plugins(tmp_path, monkeypatch):
    """Two installed entry points that cannot be loaded: a module whose import raises, and
    one that does not exist."""
    (tmp_path / "broken_plugin.py").write_text(
        'raise ImportError("numpy.fft is missing (a broken install)")\n')
    info = tmp_path / "broken_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: broken-plugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        "[inflatables.fluid]\nbroken = broken_plugin:Model\nmissing = no_such_module_xyz:Model\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield
    sys.modules.pop("broken_plugin", None)


def test_a_plugin_that_cannot_be_loaded(broken_plugins, capsys, tmp_path):
    """Decided (issue 26): ``inflatables fluids`` lists what is installed, the working
    models with their keys and each broken plugin with why, and exits 0 (the listing
    itself succeeded); a scene that selects a broken plugin is bad input like an unknown
    model: exit 2, one line naming the plugin, its entry point and its import error, and
    no results file. (It was a traceback with exit 1.)"""
    from coordinator import cli

    assert cli.main(["fluids"]) == 0
    listed = dict(line.split(None, 1) for line in capsys.readouterr().out.splitlines())
    assert set(listed) == {"broken", "missing", "potential", "stokes", "uniform"}
    assert listed["broken"] == ("(fluid plugin 'broken' (broken_plugin:Model) cannot be "
                                "loaded: ImportError: numpy.fft is missing (a broken install))")
    assert "ModuleNotFoundError: No module named 'no_such_module_xyz'" in listed["missing"]
    assert listed["stokes"].startswith("viscosity=0.005")
    for name, error in (("broken", "ImportError"), ("missing", "ModuleNotFoundError")):
        out = tmp_path / f"{name}.h5"
        code = cli.main(["run", "--in-process", "--quiet", "--out", str(out),
                         "--set", f"fluid.model={name}"])
        err = capsys.readouterr().err
        assert code == 2, err
        assert err.startswith(f"inflatables: error: fluid plugin {name!r} (") and error in err
        assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
        assert not out.exists()
        with pytest.raises(ValueError, match=f"fluid plugin '{name}' .* cannot be loaded"):
            load_model(name, {})


def _scene():
    return load_scene(
        {
            "fluid": {"model": "wall-shear", "shear": 2e-3},
            "geometry": {"elements": 16},
            "run": {"t_end": 4.4},
            "output": {"checkpoint_every": 0},
        }
    )


def test_plugin_is_listed_and_its_keys_validated(wall_shear_plugin):
    assert "wall-shear" in available_models()
    scene = _scene()
    assert scene["fluid"] == {"model": "wall-shear", "shear": 2e-3}
    # the paper's scene sets the Stokes viscosity, which this model does not take: checked
    # against the Stokes declaration and left out (docs/design.md#scene-files)
    assert load_scene(None, ["fluid.model=wall-shear"])["fluid"] == {
        "model": "wall-shear", "shear": 1e-3}
    with pytest.raises(ValueError, match="fluid.viscosity = -1.0 is out of range"):
        load_scene(None, ["fluid.model=wall-shear", "fluid.viscosity=-1"])
    # the plugin's own declaration: its range, and its values as typed keywords
    with pytest.raises(ValueError, match=r"fluid.shear = -1.0 is out of range: accepted >= 0"):
        load_scene(None, ["fluid.model=wall-shear", "fluid.shear=-1"])
    assert checked_settings("wall-shear", {"model": "wall-shear", "shear": 2}) == {"shear": 2.0}
    assert load_model("wall-shear", {"shear": 2}).shear == 2.0
    assert dense_bytes("wall-shear", {"shear": 2.0}, 81) is None
    # a key no model declares is an error naming the model
    with pytest.raises(ValueError, match="unknown key fluid.sheer for fluid model 'wall-shear'"):
        load_scene(None, ["fluid.model=wall-shear", "fluid.sheer=1"])


@pytest.mark.integration
def test_plugin_runs_in_process_and_as_a_node(wall_shear_plugin):
    scene = _scene()
    local = MemoryRecorder()
    run_coupled(scene, StructureComponent(), FluidComponent(), recorder=local)
    assert local.summary.status == "ok", local.summary.message
    assert len(local.steps) == 10
    tolerance = scene["coupling"]["tolerance"]
    for step in local.steps:
        # the committed traction is the last coupling input; the convergence criterion
        # bounds its distance to the plugin's answer for the committed interface
        expected = 2e-3 * wall_shear_plugin.tangents(step["X"])
        scale = max(np.linalg.norm(expected), np.sqrt(expected.size) * abs(step["pressure"]))
        assert np.linalg.norm(step["traction"] - expected) <= tolerance * scale
        assert np.linalg.norm(expected) > 0

    remote = MemoryRecorder()
    with launch_nodes(new_run_id(), ["structure", "fluid"]) as nodes:
        run_coupled(scene, nodes["structure"], nodes["fluid"], recorder=remote)
    assert remote.summary.status == "ok", remote.summary.message
    for mine, theirs in zip(local.steps, remote.steps, strict=True):
        np.testing.assert_array_equal(mine["X"], theirs["X"])
        np.testing.assert_array_equal(mine["traction"], theirs["traction"])

"""The ``[contact]`` scene section: ``[[contact.obstacles]]`` through the scene file, its
TOML round trip, the results file's ``/obstacles`` and the messages of bad input."""

import h5py
import numpy as np
import pytest

from coordinator.run.results.writer import ResultWriter
from coordinator.run.scene import SceneError, load_scene
from coordinator.run.scene_files import tomllib

FLOOR = [[-1.0, -0.4], [11.0, -0.4]]
HOUSING = [[-0.5, 0.6], [-0.2, 0.6], [-0.2, -0.6]]


def _scene(tmp_path, contact: str):
    path = tmp_path / "scene.toml"
    path.write_text('[fluid]\nmodel = "uniform"\n' + contact)
    return load_scene(str(path))


def test_obstacles_round_trip_and_reach_the_results_file(tmp_path):
    scene = _scene(tmp_path, "[contact]\nenabled = true\n"
                             f"[[contact.obstacles]]\npoints = {FLOOR}\n"
                             f"[[contact.obstacles]]\npoints = {HOUSING}\n")
    assert scene["contact"]["obstacles"] == [{"points": FLOOR}, {"points": HOUSING}]
    assert load_scene(tomllib.loads(scene.text)).sections == scene.sections
    path = tmp_path / "out.h5"
    ResultWriter(path, scene).close()
    with h5py.File(path) as h5:
        assert list(h5["obstacles"]) == ["0", "1"]
        np.testing.assert_array_equal(h5["obstacles/1"][()], HOUSING)


def test_a_scene_without_obstacles_writes_no_obstacles_group(tmp_path):
    path = tmp_path / "out.h5"
    ResultWriter(path, _scene(tmp_path, "")).close()
    with h5py.File(path) as h5:
        assert "obstacles" not in h5


@pytest.mark.parametrize("contact, message", [
    ("[contact]\ndhat = 0\n", "contact.dhat"),
    ("[contact]\nradius = 1\n", "unknown key contact.radius"),
    ("[[contact.obstacles]]\npoints = [[0, 0]]\n", r"contact.obstacles\[0\].points must be"),
])
def test_bad_contact_input_names_the_key(tmp_path, contact, message):
    with pytest.raises(SceneError, match=message):
        _scene(tmp_path, contact)

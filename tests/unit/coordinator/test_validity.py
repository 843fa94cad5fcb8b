"""Inputs outside what a run can do or a model can represent: refused up front, or warned.

A dt too small to make progress, a mesh whose neighbouring elements differ too much in
size and a fluid whose dense matrices exceed the memory available are refused when the
scene is loaded, with the reason; a final volume beyond the small-strain band, and a run
whose stretch leaves it, warn once (output and file) or stop (structure.strain_limit,
structure.strain_limit_stops).
"""

import math
import re

import numpy as np
import pytest
from test_cli import run_cli

from coordinator.run import scene as scene_module
from coordinator.run.inflow import InflowSchedule, contour_measures
from coordinator.run.results import MemoryRecorder, read_results
from coordinator.run.scene import SceneError, load_scene
from coordinator.run.timeloop import run_coupled
from fluid_node import dense_bytes, load_model
from structure_node.component import StructureComponent
from structure_node.geometry import reference_curve

ARC = "arc-uniform"


# The paper's pancake (r = 1/3, w = 9) at 8 uniform elements: the nodes at the joins give
# each end arc (pi r / 3) one element, the cap two and each straight edge (8 - 4) / 2 = 2
# of w / 2; the hinge refinement halves the end arc's element, so its last part, pi r / 6,
# meets a straight element w / 2: a factor (w / 2) / (pi r / 6) = 25.8 (at both ends: which
# pair the message names is round-off).
UNIFORM_8_FACTOR = (9.0 / 2.0) / (math.pi / 3.0 / 6.0)


@pytest.mark.parametrize(("overrides", "message"), [
    (["run.dt=1e-9"], "run.dt = 1e-09 is too small to make progress: t_end / dt = 5e+11"),
    (["geometry.elements=8", "geometry.grading=0"],
     f"differ in size by a factor {UNIFORM_8_FACTOR:.3g} "
     "(more than 20); use more elements"),
])
def test_hopeless_inputs_are_refused_with_the_reason(overrides, message):
    with pytest.raises(SceneError, match=re.escape(message)):
        load_scene(None, overrides)


@pytest.mark.parametrize("overrides", [["geometry.grading=1000"], ["geometry.elements=8"]])
def test_a_graded_mesh_refused_names_its_worst_neighbours(overrides):
    """The message's pair of elements and factor are those of the mesh: their lengths'
    ratio, above 20, and the largest over all neighbours; the hint is the grading."""
    with pytest.raises(SceneError) as refused:
        load_scene(None, overrides)
    found = re.search(r"neighbouring elements (\d+) and (\d+) differ in size by a factor "
                      r"(\S+) \(more than 20\); lower geometry.grading = (\S+) or use more "
                      "elements", str(refused.value))
    assert found, str(refused.value)
    first, second, factor = int(found[1]), int(found[2]), float(found[3])
    geometry = {**load_scene(None).sections["geometry"],
                **{key.split(".")[1]: float(value) if key.endswith("grading") else int(value)
                   for key, value in (item.split("=") for item in overrides)}}
    sizes = np.diff(reference_curve(geometry).node_parameters)
    assert second == first + 1
    ratio = max(sizes[first] / sizes[second], sizes[second] / sizes[first])
    assert factor == float(f"{ratio:.3g}") and ratio > 20
    assert ratio == max(np.maximum(sizes[1:] / sizes[:-1], sizes[:-1] / sizes[1:]))
    assert float(found[4]) == geometry["grading"]


def test_a_fluid_too_large_for_the_memory_is_refused_with_the_estimate(monkeypatch):
    """The estimate: Stokes holds 2 dense (2 N + 5)^2 matrices of float64, the bordered
    system and its LU factors (N the wall and inlet nodes); refused when above 80 % of
    the memory available."""
    scene = load_scene(None)
    wall = scene["geometry"]["elements"] + 2 * scene["geometry"]["hinge_refinement"] + 1
    model = load_model("stokes", {})
    inlet = len(model.inlet_fractions) - 2
    needed = dense_bytes("stokes", {}, wall)
    assert needed == 2 * 8 * (2 * (wall + inlet + 2) + 3) ** 2
    monkeypatch.setattr(scene_module, "_memory_available", lambda: needed)
    with pytest.raises(SceneError, match=r"the stokes fluid's dense matrices for 81 wall "
                       r"nodes need about .* GiB, more than 80% of the .* GiB available"):
        load_scene(None)
    monkeypatch.setattr(scene_module, "_memory_available", lambda: 2 * needed)
    load_scene(None)  # within the budget


def _arc_run(*overrides):
    scene = load_scene(ARC, ["run.t_end=40", *overrides])
    recorder = MemoryRecorder()
    summary = run_coupled(scene, StructureComponent(), None, recorder)
    return scene, summary, recorder


def test_a_stretch_beyond_the_band_warns_once_or_stops():
    scene, summary, recorder = _arc_run("inflow.final_volume=5.0")
    required = InflowSchedule(scene["inflow"], scene["geometry"], 1.0).required_stretch(
        scene["geometry"])
    # the closed form: the circle of area 5 is 2 sqrt(5 pi) long, the chord is not membrane
    length, chord, _ = contour_measures(scene["geometry"])
    assert required == pytest.approx((2 * math.sqrt(5 * math.pi) - chord) / length)
    assert required - 1 > 0.2
    messages = [w["message"] for w in summary.warnings]
    assert summary.status == "ok"
    assert messages[0].startswith("inflow.final_volume = 5 needs a membrane stretch of at "
                                  f"least {required:.4g}")
    assert len(messages) == 2 and messages[1].startswith("the membrane's stretch left")
    assert recorder.steps[-1]["time"] == 40.0  # the run went on to the end
    # final volume 3.5 needs |nu - 1| >= 0.0756 on average; the stretch near the hinges is
    # larger (measured: 0.080 at t = 60), so a band of 0.078 stops the run there
    _, stopped, recorder = _arc_run("inflow.final_volume=3.5", "structure.strain_limit=0.078",
                                    "structure.strain_limit_stops=true", "run.t_end=100")
    assert stopped.status == "failed", stopped.message
    assert "structure.strain_limit_stops = true" in stopped.message
    assert "|nu - 1| = " in stopped.message
    assert 0 < recorder.steps[-1]["time"] < 100.0  # stopped at the first step beyond it
    with pytest.raises(ValueError, match=r"needs a membrane stretch.*strain_limit_stops"):
        _arc_run("inflow.final_volume=5.0", "structure.strain_limit_stops=true")


def test_a_run_inside_the_band_has_no_warning():
    _, summary, _ = _arc_run()
    assert summary.warnings == []


def test_the_warnings_reach_the_file_and_info(capsys, tmp_path):
    out = tmp_path / "run.h5"
    code, _, err = run_cli(capsys, "run", ARC, "--in-process", "--quiet", "--out", str(out),
                           "--set", "inflow.final_volume=5.0", "--set", "run.t_end=40")
    assert code == 0
    assert "needs a membrane stretch" in err
    results = read_results(out)
    assert len(results.warnings) == 2 and results.warnings[0]["time"] == 0.0
    code, text, _ = run_cli(capsys, "info", str(out))
    assert text.count("warning:") == 2
    assert np.isfinite(results.steps["pressure"]).all()

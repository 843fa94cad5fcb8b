"""The shipped Z-folded scenes unfold to t = 500 without their membrane ever crossing: the
smallest distance between non-neighbouring parts, on the Hermite curves sampled 16 times
per element, stays above a tenth of the barrier distance dhat at every accepted step
(measured: 0.70 dhat with Stokes, 0.19 dhat with a uniform pressure; docs/measurements/
studies.md). A tenth, not the measured values: the claim is "no crossing", and the barrier
lets parts come closer than dhat by design (its force grows as the gap closes)."""

from __future__ import annotations

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from coordinator.run.results import MemoryRecorder
from coordinator.run.scene import load_scene
from coordinator.run.timeloop import run_coupled
from fluid_node.component import FluidComponent
from inflatables.settings import build
from structure_node.component import StructureComponent
from structure_node.config import GeometrySettings, StructureSettings, contact_settings
from structure_node.contact import ContactModel
from structure_node.geometry import reference_curve
from structure_node.solver import StructureSolver

pytestmark = pytest.mark.slow


@pytest.mark.timeout(1800)  # 1141 coupled steps at 128 elements: 1-2 minutes alone
@pytest.mark.parametrize("name", ["pancake-folded-uniform", "pancake-folded"])
def test_a_folded_scene_unfolds_without_crossing(name):
    scene = load_scene(name, ["output.checkpoint_every=0"])
    recorder = MemoryRecorder()
    fluid = None if scene["fluid"]["model"] == "uniform" else FluidComponent()
    with threadpool_limits(1):
        summary = run_coupled(scene, StructureComponent(), fluid, recorder)
    assert summary.status == "ok", summary.message
    assert recorder.steps[-1]["time"] == pytest.approx(scene["run"]["t_end"])
    curve = reference_curve(build(GeometrySettings, "geometry", scene["geometry"]))
    dhat = scene["contact"]["dhat"]
    solver = StructureSolver(curve, StructureSettings(), contact_settings(scene["contact"]))
    dense = ContactModel(solver.mesh, curve.hinges,
                         contact_settings({"dhat": dhat, "samples": 16}), every_element=True)
    smallest = min(dense.smallest_distance(np.ascontiguousarray(step["dofs"]).ravel())
                   for step in recorder.steps)
    assert smallest >= 0.1 * dhat, smallest / dhat
    volume = recorder.steps[-1]["volume"]
    assert volume == pytest.approx(recorder.steps[-1]["target_volume"], rel=1e-9)

"""The shipped ``pancake-converged`` scene is what its name says: within 1e-2 in shape of
the reference converged in time and space, at every sample through t = 0..500.

The reference is the stored sample ``bench/data/pancake_converged.npz`` (512 elements,
BDF2, dt = 0.055; bench/convergence.py), itself good to a few 1e-3 in shape; measured
(docs/measurements/accuracy.md): 8.8e-3 at worst over every step, so 1e-2 is the scene's
claim with 12 % to spare, not a loosened bound. The pressure is checked to the 3 % of max
lambda that the reference resolves (measured 1.9 %). The paper's own discretisation
(the shipped ``pancake``) is 0.51 off on the same measure.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from coordinator.analysis.compare import Trajectory
from coordinator.run.results import MemoryRecorder
from coordinator.run.scene import load_scene
from coordinator.run.timeloop import run_coupled
from coordinator.studies.accuracy import errors, reference_from_file
from fluid_node.component import FluidComponent
from structure_node.component import StructureComponent

pytestmark = pytest.mark.slow

REFERENCE = Path(__file__).resolve().parents[2] / "bench" / "data" / "pancake_converged.npz"


@pytest.mark.timeout(1800)  # 2273 steps at 128 elements: 25 s alone, minutes on a shared machine
def test_the_converged_scene_is_within_1e_2_in_shape_through_t_500():
    scene = load_scene("pancake-converged", ["run.error_estimate=false",
                                             "output.checkpoint_every=0"])
    recorder = MemoryRecorder()
    with threadpool_limits(1):
        summary = run_coupled(scene, StructureComponent(), FluidComponent(), recorder)
    assert summary.status == "ok"
    run = Trajectory.of_run(scene["geometry"], recorder.init["dofs"],
                            [step["time"] for step in recorder.steps],
                            np.array([step["dofs"] for step in recorder.steps]),
                            [step["pressure"] for step in recorder.steps])
    reference = reference_from_file(REFERENCE)
    found = errors(run, reference, reference.sample_times, "largest")
    assert found["distance"].max() <= 1e-2, found["distance"].max()
    assert found["pressure"].max() <= 0.03, found["pressure"].max()

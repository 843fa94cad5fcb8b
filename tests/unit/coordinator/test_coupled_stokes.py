"""The coupled membrane and Stokes fluid (in process): the order in time of the structure's
schemes with the fluid in the loop.

The time schemes' orders are tested under a uniform pressure (``tests/unit/structure/
test_time_schemes.py``); here the Stokes traction, the coordinator's flux and the
coupling iterations are part of every step. The case is the arc scene with Stokes flow,
8 elements, inflated fast (t1 = 2, t2 = 4, to t = 2: smooth in time once the inflow
starts, as in ``test_study.FAST_ARC``), compared at t = 2 in L2(S)/m(S) against the same
scheme at dt = 0.00625 (320 steps).
"""

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from coordinator.analysis.compare import l2_difference
from coordinator.run.results import MemoryRecorder
from coordinator.run.scene import load_scene
from coordinator.run.timeloop import run_coupled
from fluid_node.component import FluidComponent
from structure_node.component import StructureComponent
from structure_node.geometry import reference_curve

FAST_STOKES_ARC = ("fluid.model=stokes", "geometry.elements=8", "run.t_end=2", "inflow.t1=2",
                   "inflow.t2=4", "output.checkpoint_every=0")
FINE_DT = 0.00625
LADDER = (0.2, 0.1, 0.05)


def stokes_arc(*overrides):
    """Run the fast Stokes arc in process: (scene, summary, recorder)."""
    scene = load_scene("arc-uniform", [*FAST_STOKES_ARC, *overrides])
    recorder = MemoryRecorder()
    with threadpool_limits(1):
        summary = run_coupled(scene, StructureComponent(), FluidComponent(), recorder)
    assert summary.status == "ok", summary.message
    assert summary.final_time == 2.0
    return scene, summary, recorder


def _final_membrane(scheme: str, dt: float):
    scene, _, recorder = stokes_arc(f"structure.time_scheme={scheme}", f"run.dt={dt!r}")
    return reference_curve(scene["geometry"]).node_parameters, recorder.steps[-1]["dofs"]


@pytest.fixture(scope="module")
def time_errors():
    """L2(S)/m(S) at t = 2 of dt = 0.2, 0.1, 0.05 against dt = 0.00625, per scheme."""
    errors = {}
    for scheme in ("backward-euler", "bdf2"):
        fine = _final_membrane(scheme, FINE_DT)
        errors[scheme] = np.array([l2_difference(*_final_membrane(scheme, dt), *fine)
                                   for dt in LADDER])
    return errors


@pytest.mark.parametrize(("scheme", "low", "high"), [("backward-euler", 0.8, 1.25),
                                                      ("bdf2", 1.45, 2.4)])
def test_the_coupled_stokes_run_has_its_schemes_order_in_time(time_errors, scheme, low, high):
    """Observed orders log2(e(dt) / e(dt / 2)) against the fine run: backward Euler 1,
    BDF2 2. Measured (2026-12-22): backward Euler 1.4e-4, 7.0e-5, 3.4e-5, orders 0.98 and
    1.06; BDF2 3.7e-5, 1.3e-5, 3.8e-6, orders 1.56 and 1.72 (pre-asymptotic, rising: the
    study's fast uniform arc gives 1.7-1.85, docs/design.md#studies; a coupling tolerance
    of 1e-9 instead of 1e-6 changes neither). The fine run's own error is (0.05 / 0.00625)
    = 8 (backward Euler) and 64 (BDF2) times below the finest rung's. Bands: backward
    Euler 0.8..1.25; BDF2 1.45..2.4 with the finest pair above 1.6, and more accurate than
    backward Euler at every dt. Planted, a BDF2 step that fed the fluid backward Euler's
    flux gave orders 1.47 and 1.34 (falling towards 1) and fails."""
    errors = time_errors[scheme]
    orders = np.log2(errors[:-1] / errors[1:])
    print(scheme, errors, orders)
    assert np.all((orders > low) & (orders < high)), (errors, orders)
    if scheme == "bdf2":
        assert orders[-1] > 1.6, orders
        assert np.all(errors < time_errors["backward-euler"]), time_errors

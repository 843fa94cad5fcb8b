"""The results record what each fluid call was given: the committed step's flux and panel
fluxes (``/steps/flux``, ``/steps/panel_flux``), in the serial scheme the inputs of the
fluid's call in the committed coupling iteration, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from coordinator.run.inflow import InflowSchedule
from coordinator.run.results import MemoryRecorder, ResultWriter, read_results
from coordinator.run.scene import load_scene
from coordinator.run.timeloop import run_coupled
from fluid_node.component import FluidComponent
from structure_node.component import StructureComponent
from structure_node.time_integrators import RateMemory, make_integrator

COARSE_STOKES = ["geometry.elements=16", "run.t_end=2.2", "inflow.t1=1.0", "inflow.t2=2.0",
                 "output.checkpoint_every=0"]


class SpiedFluid(FluidComponent):
    """The fluid component, keeping the inputs of its last ``do_step``."""

    def do_step(self, t, dt, inputs):
        self.last_inputs = {key: np.array(value, copy=True) for key, value in inputs.items()}
        return super().do_step(t, dt, inputs)


class GivenInputs(MemoryRecorder):
    """A recorder that also keeps, per committed step, what the fluid's last call got (the
    serial scheme commits the step of its last, converged, iteration)."""

    def __init__(self, fluid: SpiedFluid) -> None:
        super().__init__()
        self.fluid, self.given = fluid, []

    def record_step(self, step):
        super().record_step(step)
        self.given.append(self.fluid.last_inputs)


@pytest.mark.parametrize("scheme", ["backward-euler", "bdf2", "generalized-alpha"])
def test_the_recorded_flux_and_panel_flux_are_the_fluid_calls_inputs(scheme):
    scene = load_scene(None, [*COARSE_STOKES, f"structure.time_scheme={scheme}"])
    fluid = SpiedFluid()
    recorder = GivenInputs(fluid)
    with threadpool_limits(1):
        summary = run_coupled(scene, StructureComponent(), fluid, recorder)
    assert summary.status == "ok" and summary.steps == 5
    n_nodes = np.asarray(recorder.init["X"]).shape[0]
    for step, given in zip(recorder.steps, recorder.given, strict=True):
        assert step["flux"] == given["flux"]
        assert np.asarray(step["panel_flux"]).shape == (n_nodes - 1,)
        np.testing.assert_array_equal(step["panel_flux"], given["panel_flux"])
        np.testing.assert_array_equal(step["X"], given["X"])
        np.testing.assert_array_equal(step["U"], given["U"])
    # the flux is the time scheme's derivative of the inflow schedule's target volumes
    schedule = InflowSchedule(scene.inflow, scene["geometry"], recorder.init["volume"])
    times = [0.0] + [step["time"] for step in recorder.steps]
    integrator, memory = make_integrator(scheme, scene["structure"]["rho_infinity"]), RateMemory()
    for k, step in enumerate(recorder.steps):
        flux, memory = integrator.volume_flux(schedule.volume, times[k], times[k + 1],
                                              step["dt"], memory)
        assert step["flux"] == flux


def test_the_results_file_stores_the_fluid_inputs_and_the_uniform_fluid_its_own(tmp_path):
    """Written to the file as recorded; with the uniform fluid (no fluid call) the flux of
    the inflow and the structure's panel fluxes are recorded all the same, and they carry
    the volume change: the panel fluxes sum to the flux the wall moves."""
    path = tmp_path / "run.h5"
    scene = load_scene("arc-uniform", ["run.t_end=20.0", "output.checkpoint_every=0"])
    writer = ResultWriter(path, scene)
    summary = run_coupled(scene, StructureComponent(), None, writer)
    assert summary.status == "ok"
    steps = read_results(path).steps
    n = steps["X"].shape[1]
    assert steps["flux"].shape == (summary.steps,)
    assert steps["panel_flux"].shape == (summary.steps, n - 1)
    assert np.all(np.isfinite(steps["panel_flux"]))
    # the membrane's swept area per time is the inflow (the inlet chord does not move)
    np.testing.assert_allclose(steps["panel_flux"].sum(axis=1), steps["flux"], rtol=1e-6,
                               atol=1e-12)

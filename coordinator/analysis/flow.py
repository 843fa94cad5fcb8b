"""The fluid's boundary data of a recorded step, rebuilt from a results file, and the flow
inside the enclosure from it (docs/design.md#interior-flow).

A results file keeps, per committed step, the interface X, U, the Hermite dofs, the step
size and the traction the structure was loaded with; the fluid's other inputs are
rebuilt exactly as the run made them:

- the fluid model from the stored scene's ``[fluid]`` section, through the fluid
  component (``FluidComponent.instantiate``, as the node does);
- the structure's mesh and interface transfer from the ``[geometry]`` and
  ``[structure]`` sections (``StructureSolver``, as ``StructureComponent.instantiate``);
- the dof velocity v_{n+1} = c0 x_{n+1} + c1 x_n + c2 x_{n-1} with the time-scheme
  weights of the step (``time_derivative_weights``; backward Euler, or BDF2 with the
  previous committed step), and the panel fluxes from x_{n+1}, x_n, v_{n+1} (and x_{n-1}
  for BDF2) (``InterfaceTransfer.panel_flux``, as ``StructureComponent.do_step``);
- the inflow flux of the step, c0 v(t_{n+1}) + c1 v(t_n) + c2 v(t_{n-1}) of the
  closed-form target volumes (``InflowSchedule.step_flux``, as the time loop).

The check that this is the run's own data: the recorded traction is the converged
coupling iterate T_k, the re-solved one the fluid's answer to it, so their relative
coupling residual must be the recorded ``residual`` of the step (to round-off), and
below the coupling tolerance (:meth:`StepData.residual`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from coordinator.coupling import RelativeTractionResidual
from coordinator.run.inflow import InflowSchedule
from fluid_node import DEFAULT_MODEL, settings_of
from fluid_node.component import FluidComponent
from structure_node.config import time_derivative_weights, validate_geometry, validate_structure
from structure_node.geometry import reference_curve
from structure_node.solver import StructureSolver

__all__ = ["FlowRun", "StepData", "REQUIRED_FIELDS"]

REQUIRED_FIELDS = ("X", "U", "dofs", "traction")
"""Step fields a results file needs for the flow inside the enclosure."""


@dataclass(frozen=True)
class StepData:
    """The fluid's inputs of one recorded step and what the run recorded with them.

    Attributes
    ----------
    index : position of the step in the file's step arrays (0 for the first step).
    step, time : the step's number and the time it reached.
    inputs : {"X", "U", "flux", "panel_flux"}: what the fluid got in the step.
    traction : (n, 2) the recorded traction (the converged coupling iterate).
    pressure, residual : the recorded pressure level and coupling residual (nan if not
        recorded).
    """

    index: int
    step: int
    time: float
    inputs: dict[str, Any]
    traction: np.ndarray
    pressure: float
    residual: float


class FlowRun:
    """The fluid component and the structure's interface of a results file.

    Parameters
    ----------
    results : coordinator.run.results.Results

    Raises
    ------
    ValueError
        The run has no committed step, lacks one of ``REQUIRED_FIELDS``, or its fluid
        model has no flow field (``uniform``).
    """

    def __init__(self, results) -> None:
        self.results = results
        scene = results.scene
        fluid = dict(scene.get("fluid", {}))
        if fluid.get("model") == "uniform":
            raise ValueError(f"{results.path}: the fluid model 'uniform' has no flow field "
                             "(a uniform pressure); the flow needs 'potential' or 'stokes'")
        missing = [name for name in REQUIRED_FIELDS if name not in results.steps]
        if missing:
            raise ValueError(f"{results.path}: the run did not record the field(s) "
                             f"{', '.join(missing)} ([output] fields), which the flow needs")
        if not results.n_steps:
            raise ValueError(f"{results.path}: no committed step")
        # results files written before each model declared only its own keys store
        # every built-in model's keys: keep the ones this model uses
        used = settings_of(fluid.get("model", DEFAULT_MODEL))
        fluid = {key: value for key, value in fluid.items() if key == "model" or key in used}
        self.fluid = FluidComponent()
        self.fluid.instantiate({"fluid": fluid})
        geometry = validate_geometry(scene.get("geometry"))
        structure = validate_structure(scene.get("structure"))
        self.solver = StructureSolver(reference_curve(geometry), structure)
        self.schedule = InflowSchedule(scene["inflow"], geometry,
                                       float(results.initial["volume"]))
        self.criterion = RelativeTractionResidual(scene["coupling"]["tolerance"])
        steps = results.steps
        self.times = np.concatenate(([0.0], steps["time"]))
        self.dofs = np.concatenate((results.initial["dofs"][None], steps["dofs"]))

    def nearest_step(self, t: float) -> int:
        """Index of the recorded step nearest to time t (ValueError outside the run)."""
        times = self.results.steps["time"]
        if not 0.0 <= t <= times[-1]:
            raise ValueError(f"t = {t:g} is outside the run's time span [0, {times[-1]:g}]")
        return int(np.argmin(np.abs(times - t)))

    def step(self, index: int) -> StepData:
        """The fluid's inputs of the step at ``index`` (module docstring)."""
        steps = self.results.steps
        solver = self.solver
        dt = float(steps["dt"][index])
        previous_dt = float(steps["dt"][index - 1]) if index else 0.0
        c0, c1, c2 = time_derivative_weights(solver.time_scheme, dt, previous_dt)
        dofs, before = self.dofs[index + 1].ravel(), self.dofs[index].ravel()
        older = self.dofs[index - 1].ravel() if index else np.zeros_like(dofs)
        velocity = c0 * dofs + c1 * before + c2 * older
        panel_flux = solver.transfer.panel_flux(dofs, before, velocity, older, c2)
        t = float(self.times[index])
        flux = self.schedule.step_flux(t, float(self.times[index + 1]), (c0, c1, c2),
                                       previous_dt)
        inputs = {"X": steps["X"][index], "U": steps["U"][index], "flux": flux,
                  "panel_flux": panel_flux}
        return StepData(index, int(steps["step"][index]), float(steps["time"][index]), inputs,
                        steps["traction"][index],
                        float(steps["pressure"][index]) if "pressure" in steps else np.nan,
                        float(steps["residual"][index]) if "residual" in steps else np.nan)

    def field(self, data: StepData, points: np.ndarray) -> dict[str, Any]:
        """The fluid component's ``flow_field`` for the step at ``points`` (m, 2)."""
        return self.fluid.flow_field({**data.inputs, "points": points})

    def residual(self, data: StepData, traction: np.ndarray) -> float:
        """Relative coupling residual of the recorded traction against ``traction`` (the
        re-solved one), as the time loop measured it."""
        pressure = 0.0 if np.isnan(data.pressure) else data.pressure
        return self.criterion.relative_residual(data.traction.ravel(), traction.ravel(),
                                                pressure)

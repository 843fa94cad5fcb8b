"""The fluid's boundary data of a recorded step, read from a results file, and the flow
inside the enclosure from it (docs/design.md#interior-flow).

A results file keeps, per committed step, what the fluid was given: the interface X, U,
the inflow flux and the panel fluxes (``flux``, ``panel_flux``; the layout,
``coordinator.run.results.layout``), and the traction the structure was loaded with. The
flow is the fluid component's (``FluidComponent.flow_field``), built from the stored
scene's ``[fluid]`` section as the node builds it; nothing of the run is rebuilt.

The check that these are the run's own data: the recorded traction is the converged
coupling iterate T_k, the re-solved one the fluid's answer to it, so their relative
coupling residual must be the recorded ``residual`` of the step (to round-off), and
below the coupling tolerance (:meth:`FlowRun.residual`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from coordinator.coupling import RelativeTractionResidual
from fluid_node import DEFAULT_MODEL, settings_of
from fluid_node.component import FluidComponent

__all__ = ["FlowRun", "StepData", "REQUIRED_FIELDS"]

REQUIRED_FIELDS = ("X", "U", "dofs", "traction", "flux", "panel_flux")
"""Step fields a results file needs for the flow inside the enclosure (the dofs draw the
membrane)."""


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
    """The fluid component and the recorded fluid inputs of a results file.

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
        self.criterion = RelativeTractionResidual(scene["coupling"]["tolerance"])

    def nearest_step(self, t: float) -> int:
        """Index of the recorded step nearest to time t (ValueError outside the run)."""
        times = self.results.steps["time"]
        if not 0.0 <= t <= times[-1]:
            raise ValueError(f"t = {t:g} is outside the run's time span [0, {times[-1]:g}]")
        return int(np.argmin(np.abs(times - t)))

    def step(self, index: int) -> StepData:
        """The fluid's inputs of the step at ``index``, as recorded."""
        steps = self.results.steps
        inputs = {"X": steps["X"][index], "U": steps["U"][index],
                  "flux": float(steps["flux"][index]),
                  "panel_flux": steps["panel_flux"][index]}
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

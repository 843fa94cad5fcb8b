"""One attempt at a time step: its inputs, the coupled solution, the volume check.

Per step t_n -> t_{n+1} (docs/design.md#coupling):

1. the target volume v(t_{n+1}) and the flux Q, the time scheme's rate of the target
   volume (backward Euler: (v(t_{n+1}) - v(t_n)) / dt; BDF2: its three-point form;
   generalized-alpha: Newmark's rate, ``structure.time_scheme``,
   ``structure_node.time_integrators``) from the closed-form inflow schedule
   (:func:`step_inputs`), and the predictor's first traction guess;
2. the coupling scheme named by ``coupling.scheme`` solves the step from the components'
   checkpoint and returns a ``StepResult`` (:func:`attempt_step`): the committed outputs
   (the structure's state and the traction it is in equilibrium with), or a rejection (the
   components rolled back) or a fatal failure, with its reason. With the ``uniform`` fluid
   the traction is zero, there is one structure solve per step and no coupling iteration;
3. the volume check of a committed step (:func:`check_volume`).

The step control (the time loop's) then commits the step, or retries a rejected one with
half the step (``StepClock.halve``), or ends the run; :func:`failure_message` says why a
step failed for good.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from coordinator.coupling import CoupledComponents, Outcome, StepResult, status_outcome
from inflatables.contract import Status
from structure_node.time_integrators import RateMemory, TimeIntegrator

from .clock import StepClock
from .inflow import InflowSchedule

__all__ = ["VOLUME_TOLERANCE", "StepInputs", "attempt_step", "check_volume",
           "failure_message", "step_inputs", "uniform_step"]

VOLUME_TOLERANCE = 1e-6
"""Relative volume error above which a structure reporting "ok" breaks its contract."""


@dataclass(frozen=True)
class StepInputs:
    """What a step is asked: from t over dt to t_next, the structure's target volume and
    the fluid's flux."""

    t: float
    dt: float
    t_next: float
    target_volume: float
    flux: float
    rate_memory: RateMemory
    """What the loop keeps of the volume's rate once the step is accepted."""


def step_inputs(clock: StepClock, schedule: InflowSchedule, integrator: TimeIntegrator,
                memory: RateMemory) -> StepInputs:
    """The inputs of the clock's next step.

    Both from the clock's times: the flux is the structure's time scheme's rate of the
    target volumes (``TimeIntegrator.volume_flux``; backward Euler: the volume change
    over the step that the target volume asks for, (v(t_{n+1}) - v(t_n)) / dt), the rate
    the wall's panel fluxes carry in that scheme.
    """
    t, dt = clock.next_step()
    target_volume = float(schedule.volume(clock.next_time))
    flux, memory = integrator.volume_flux(schedule.volume, t, clock.next_time, dt, memory)
    return StepInputs(t, dt, clock.next_time, target_volume, flux, memory)


def attempt_step(inputs: StepInputs, structure: Any, coupled: CoupledComponents | None,
                 scheme: Any, predictor: Any, zero_traction: np.ndarray) -> StepResult:
    """One attempt at the step: the coupling scheme's (``coupled`` None: the uniform
    fluid, one structure solve), and the volume check of a committed one."""
    if coupled is None:
        attempt = uniform_step(structure, inputs, zero_traction)
    else:
        attempt = scheme.solve_step(coupled, inputs.t, inputs.dt, inputs.target_volume,
                                    inputs.flux, predictor.predict(inputs.dt))
    if attempt.outcome == Outcome.OK:
        attempt = check_volume(attempt, inputs.target_volume)
    return attempt


def uniform_step(structure: Any, inputs: StepInputs, zero_traction: np.ndarray) -> StepResult:
    """The step with the uniform fluid: one structure solve under zero traction."""
    out = structure.do_step(
        inputs.t, inputs.dt,
        {"traction": zero_traction.copy(), "target_volume": inputs.target_volume}
    )
    status = out["status"]
    if status != Status.OK:
        reason = f"structure {status}: {out.get('message', '')}"
        return StepResult(status_outcome(status), reason)
    return StepResult(
        Outcome.OK,
        structure_out=out,
        traction=zero_traction,
        coupling_iterations=1,
        newton_iterations=int(out["newton_iterations"]),
    )


def check_volume(attempt: StepResult, target_volume: float) -> StepResult:
    """``attempt``, or a fatal result when the structure's volume misses the target by
    more than VOLUME_TOLERANCE (relative): a structure that reports ok keeps it."""
    volume = float(attempt.structure_out["volume"])
    error = abs(volume - target_volume) / abs(target_volume)
    if error > VOLUME_TOLERANCE:
        return StepResult(
            Outcome.FATAL,
            f"the structure reported ok but its volume {volume!r} misses the target "
            f"{target_volume!r} by a relative {error:.3e} (> {VOLUME_TOLERANCE:g})",
        )
    return attempt


def failure_message(rejections: list[dict], attempts: int) -> str:
    """Why a step failed for good: its last rejection and, if it differs, its first
    (``rejections`` the run's, the step's ``attempts`` last)."""
    first, last = rejections[-attempts], rejections[-1]
    message = (
        f"step at t = {last['time']!r} failed with the smallest step dt = "
        f"{last['dt']!r} (after {attempts} attempt{'s' if attempts != 1 else ''}): "
        f"{last['reason']}"
    )
    if first["reason"] != last["reason"]:
        message += f"; first rejection (dt = {first['dt']!r}): {first['reason']}"
    return message

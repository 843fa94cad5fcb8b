"""The master algorithm: time stepping, implicit coupling and step control.

``run_coupled`` drives a structure and (unless the fluid is ``uniform``) a fluid
component through their FMU-style life cycle (docs/design.md#components,
``coordinator.run.components``). Each step (docs/design.md#coupling) is attempted by the
coupling scheme named by ``coupling.scheme`` (``coordinator.run.stepping``: the inputs from
the inflow schedule, the scheme's ``solve_step``, the volume check); the loop knows
nothing of the iteration inside. A committed step is recorded (``coordinator.run.recording``)
and every ``output.checkpoint_every`` steps checkpointed (``coordinator.run.checkpoints``).

Step control. A step fails when the structure discards it (Newton failure), when the
fluid discards it (a recoverable per-step problem: invalid polygon, incompatible flux,
non-finite traction; also a traction that is not a finite (n, 2) array, whatever status
came with it), or when the coupling does not converge (serial: in ``max_iterations``); it
is then rolled back and retried with a shorter step, in integer time
(``coordinator.run.clock.StepClock``): after ``run.grow_after`` accepted steps at a
reduced size the step doubles again, once the time is a multiple of the doubled step (so
the run returns to the nominal time grid). A step that still fails after
``run.max_halvings`` halvings ends the run with status "failed". An ``error`` of either
component (FMI: the instance cannot go on; any status other than "ok" and "discard"
counts as one) ends it at once. A node that dies or stops answering is restarted from the
last checkpoint (``restart``), at most ``run.max_restarts`` times.

Nothing here knows about transport: the components may be in-process objects or
``RemoteComponent`` proxies, and as the loop is deterministic both give bit-identical
results.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

# scipy's LAPACK and BLAS (the IQN-ILS least squares, coordinator.coupling.accelerations; the
# fluid's dense solves in process) are loaded with the time loop, not at their first call: a
# limit of the BLAS threads (threadpoolctl, entered by the caller before the run) holds only
# for the libraries loaded when it is entered, and an unlimited BLAS gives other round-off.
import scipy.linalg  # noqa: F401

from coordinator.coupling import Outcome, make_predictor, make_scheme
from structure_node.time_integrators import make_integrator

from .adaptive import (
    AT_SMALLEST,
    BDF2_GROWTH,
    GROW,
    AdaptiveClock,
    LocalErrorEstimate,
    at_smallest_step,
    end_point_positions,
    error_ratio,
    error_rejection,
    roll_back,
    rollback_tokens,
)
from .checkpoints import LoopState, checkpoint_states, restore_checkpoint
from .clock import StepClock
from .components import NODE_FAILURES, Component, Recorder, RunComponents
from .inflow import InflowSchedule, contour_measures
from .recording import (
    STRETCH_LEFT,
    progress_report,
    step_record,
    stretch_left_band,
    stretch_needed,
)
from .scene import Scene
from .stepping import StepInputs, attempt_step, failure_message, step_inputs
from .summary import RunSummary

__all__ = ["run_coupled"]

_log = logging.getLogger(__name__)


def run_coupled(
    scene: Any,
    structure: Component,
    fluid: Component | None,
    recorder: Recorder | None = None,
    progress: Callable[[dict], None] | None = None,
    resume: dict | None = None,
    restart: Callable[[str], Component] | None = None,
    restarted: Sequence[dict] = (),
) -> RunSummary:
    """Run a scene from t = 0 to run.t_end with implicit structure-fluid coupling.

    Parameters
    ----------
    scene : Scene or mapping of sections
        A loaded scene (``coordinator.run.scene.load_scene``), whose typed sections the
        loop reads as they are; or plain sections run, geometry, structure, fluid, inflow,
        coupling, output, for stand-in components (``Scene.from_sections``: the
        coordinator's sections are checked, missing keys take their defaults).
    structure : component
        Not yet instantiated; must declare ``can_get_set_state`` when a fluid is coupled.
    fluid : component or None
        Not yet instantiated; None for the uniform fluid (zero traction, no iteration).
    recorder : optional
        Receives record_initial, record_step per accepted step, record_checkpoint every
        ``output.checkpoint_every`` steps (states {"structure": bytes, "fluid": bytes})
        and close(summary) however the run ends (also on an exception, which is then
        re-raised).
    progress : callable, optional
        Called after each accepted step with {time, dt, t_end, coupling_iterations,
        volume_error, step}, and with {"warning": text} for each warning of the run.
    resume : dict, optional
        A checkpoint {"step", "time", "states"} of an earlier run of the same scene (as
        ``read_results`` returns them): the components and the loop's own state
        ("coordinator": the clock, counters, predictor and coupling scheme, encoded with
        ``inflatables.wire.codec``) are restored and the run goes on from there, with the
        results of an uninterrupted run. The recorder is not given ``record_initial``
        again: it holds the run up to that step (``ResultWriter.reopen``).
    restart : callable, optional
        ``restart(name)`` returns a new, not yet instantiated component for ``name``
        ("structure" or "fluid") whose node died or stopped answering (``NodeDied``,
        ``NodeTimeout``, ``NodeUnavailable`` from a proxy that is then ``unreachable``).
        The loop instantiates it, restores both components and itself from the last
        checkpoint (kept in memory; the initial state before the first), cuts the
        recorder back to it (``rewind``) and goes on: the results are those of an
        uninterrupted run. After ``run.max_restarts`` restarts the next failure ends
        the run. Without it a node failure ends the run at once. A node that fails before
        the first step (during ``instantiate`` or ``initialize``, its warm-up included) is
        replaced so too and the start made again (``RunComponents.start``).
    restarted : sequence of dict
        Restarts made before the loop began (the launcher's: a node killed before it came
        alive, ``Nodes.restarts``); they are recorded and count towards
        ``run.max_restarts``.

    Returns
    -------
    RunSummary

    Raises
    ------
    ValueError
        A key of plain sections out of range (naming it), a structure that cannot roll
        back (``can_get_set_state`` False) coupled to a fluid, or a fluid that can neither
        roll back nor declares itself stateless.

    On Ctrl-C (KeyboardInterrupt) the summary given to the recorder has status "failed"
    and message "interrupted" (or the interrupt's own text, "terminated" for the CLI's
    SIGTERM); on another exception "<type>: <message>".

    Whatever ends the run (also an exception or Ctrl-C), every instantiated component
    is terminated. When an exception is propagating, a failure of ``terminate`` (e.g. a
    node that went away meanwhile) does not replace it: it is logged and added as a note
    (``__notes__``) to the original exception, which is re-raised. Otherwise the first
    ``terminate`` failure is raised after every component was terminated.
    """
    started = time.perf_counter()
    loop = _CoupledRun(scene, structure, fluid, recorder, progress, resume, restart,
                       restarted)
    summary: RunSummary | None = None
    propagating: BaseException | None = None
    try:
        try:
            summary = loop.run(started)
        except BaseException as error:
            propagating = error
            if isinstance(error, KeyboardInterrupt):
                # what the CLI and the README promise: "interrupted" for Ctrl-C,
                # "terminated" for SIGTERM (the CLI's KeyboardInterrupt subclass)
                message = str(error) or "interrupted"
            else:
                message = f"{type(error).__name__}: {error}"
            summary = loop.summary(started, "failed", message)
            raise
        finally:
            if recorder is not None and summary is not None:
                recorder.close(summary)
    except BaseException as error:
        propagating = error
        raise
    finally:
        loop.components.terminate(propagating)
    return summary


class _CoupledRun:
    """One run_coupled call: its scene, components, recorder and the loop's own state."""

    def __init__(self, scene: Any, structure: Component, fluid: Component | None,
                 recorder: Recorder | None, progress: Callable[[dict], None] | None,
                 resume: dict | None = None,
                 restart: Callable[[str], Component] | None = None,
                 restarted: Sequence[dict] = ()) -> None:
        self.given_scene = scene
        self.early_restarts = [dict(entry) for entry in restarted]
        self.components = RunComponents(structure, fluid)
        self.recorder = recorder
        self.progress = progress
        self.resume = resume
        self.restart = restart
        self.state = LoopState()

    def summary(self, started: float, status: str, message: str) -> RunSummary:
        state = self.state
        return RunSummary(
            status=status,
            message=message,
            steps=state.steps,
            rejected_steps=state.rejected_steps,
            mean_coupling_iterations=(
                state.total_coupling_iterations / state.steps if state.steps else 0.0
            ),
            wall_time=time.perf_counter() - started,
            final_time=state.clock.now if state.clock else 0.0,
            final_volume=state.volume,
            target_volume=state.target_volume,
            rejections=list(state.rejections),
            restarts=list(state.restarts),
            warnings=list(state.warnings),
            adaptations=list(state.adaptations),
            peak_memory=self.components.peak_memory(),
        )

    def _configure(self) -> None:
        """The typed scene, the clock and the coupling scheme (ValueError on bad keys of
        plain sections)."""
        scene = self.given_scene
        self.scene = scene if isinstance(scene, Scene) else Scene.from_sections(scene)
        structure, run = self.scene["structure"], self.scene.run
        scheme = structure["time_scheme"]
        self.integrator = make_integrator(scheme, structure["rho_infinity"])
        self.tolerance = run.time_tolerance
        self.pressure_tolerance = run.pressure_tolerance
        if self.tolerance > 0.0:
            inflow = self.scene.inflow
            self.state.clock = AdaptiveClock(
                run.t_end, run.dt, run.dt / 2**run.max_halvings,
                (inflow.t1, inflow.t2, inflow.t1 + inflow.t2), self.integrator.order,
                BDF2_GROWTH if scheme == "bdf2" else GROW)
        else:
            self.state.clock = StepClock.of(run)
        length = contour_measures(self.scene["geometry"])[0]
        self.state.estimate = LocalErrorEstimate(scheme, self.integrator.order,
                                                 structure["stiffness"] / length)
        if self.components.fluid is not None:
            self.state.scheme = make_scheme(self.scene.coupling)
        self.checkpoint_every = self.scene.output.checkpoint_every
        self.strain_limit = structure["strain_limit"]
        self.strain_stops = structure["strain_limit_stops"]

    def run(self, started: float) -> RunSummary:
        self._configure()
        components, state = self.components, self.state
        started_again = list(self.early_restarts)  # the launcher's, and the start's
        caps, init = components.start(self.scene, self.restart, self.scene.run.max_restarts,
                                      started_again)
        self.zero_traction = np.zeros((np.asarray(init["X"]).shape[0], 2))
        state.predictor = make_predictor(self.scene.coupling, self.zero_traction.ravel())
        state.volume = float(init["volume"])
        state.target_volume = state.volume
        self.schedule = InflowSchedule(
            self.scene.inflow, self.scene["geometry"], initial_volume=float(init["volume"])
        )
        required = self.schedule.required_stretch(self.scene["geometry"]) - 1.0
        if required > self.strain_limit:
            message = stretch_needed(self.schedule.final_volume, required, self.strain_limit)
            if self.strain_stops:
                raise ValueError(message + " (structure.strain_limit_stops = true)")
            self._warn(0.0, message)
        if self.resume is not None:
            restore_checkpoint(self.resume, components, state)
            state.restarts += started_again
            self.last_checkpoint = self.resume
        else:
            state.restarts = started_again
            if self.recorder is not None:
                self.recorder.record_initial(init, caps)
            self.last_checkpoint = {"step": 0, "time": 0.0,
                                    "states": checkpoint_states(components, state)}
        rejected_here = 0
        step_started = time.perf_counter()
        while not state.clock.finished:
            try:
                outcome = self._step(started, rejected_here, step_started)
            except NODE_FAILURES as failure:
                self._recover(failure)
                rejected_here, step_started = 0, time.perf_counter()
                continue
            if isinstance(outcome, RunSummary):
                return outcome
            rejected_here = outcome
            if not rejected_here:
                step_started = time.perf_counter()
        return self.summary(started, "ok", "")

    def _step(self, started: float, rejected_here: int,
              step_started: float) -> RunSummary | int:
        """Attempt the next step: the failed run's summary, or the count of rejected
        attempts of the step so far (0: the step was committed)."""
        components, state = self.components, self.state
        clock = state.clock
        inputs = step_inputs(clock, self.schedule, self.integrator, state.rate_memory)
        coupled = (None if components.fluid is None
                   else components.coupled(self.zero_traction.shape))
        # error-controlled steps roll a converged step back when its error is too large
        tokens = rollback_tokens(components, coupled) if self.tolerance > 0.0 else None
        attempt = attempt_step(inputs, components.structure, coupled, state.scheme,
                               state.predictor, self.zero_traction)
        if attempt.outcome == Outcome.FATAL:
            return self.summary(started, "failed", f"step at t = {inputs.t!r}, dt = "
                                f"{inputs.dt!r}: {attempt.reason}")
        if attempt.outcome == Outcome.REJECT:
            state.rejected_steps += 1
            rejected_here += 1
            state.rejections.append({"time": inputs.t, "dt": inputs.dt,
                                     "reason": attempt.reason})
            if not clock.halve():
                return self.summary(started, "failed",
                                    failure_message(state.rejections, rejected_here))
            return rejected_here
        out = attempt.structure_out
        errors = state.estimate.estimate(inputs.t_next, end_point_positions(out["dofs"]),
                                         float(out["pressure"]))
        ratio = error_ratio(errors, self.tolerance, self.pressure_tolerance)
        if ratio > 1.0:
            if clock.reject(ratio):
                roll_back(tokens)
                state.rejected_steps += 1
                rejected_here += 1
                state.rejections.append({"time": inputs.t, "dt": inputs.dt, "reason":
                                         error_rejection(errors, self.tolerance,
                                                         self.pressure_tolerance)})
                return rejected_here
            if not any(w["message"].startswith(AT_SMALLEST) for w in state.warnings):
                self._warn(inputs.t_next, at_smallest_step(errors, inputs.dt))
        clock.accept(ratio)
        self._commit(inputs, attempt, rejected_here, step_started, errors)
        now = clock.now
        state.adaptations += [{"time": now, "action": action}
                              for action in attempt.adaptations]
        strain = attempt.structure_out.get("max_strain")
        if strain is not None and strain > self.strain_limit:
            message = stretch_left_band(strain, self.strain_limit, now)
            if self.strain_stops:
                return self.summary(started, "failed",
                                    message + " (structure.strain_limit_stops = true)")
            if not any(w["message"].startswith(STRETCH_LEFT) for w in state.warnings):
                self._warn(now, message)
        return 0

    def _commit(self, inputs: StepInputs, attempt: Any, rejected: int,
                step_started: float, errors: tuple[float, float]) -> None:
        """Take a converged step: the state, the predictor, the error estimate's history,
        the record (with the step's local error estimates), the checkpoint."""
        state = self.state
        state.rate_memory = inputs.rate_memory
        out = attempt.structure_out
        state.estimate.commit(inputs.t_next, end_point_positions(out["dofs"]),
                              float(out["pressure"]))
        state.steps += 1
        state.total_coupling_iterations += attempt.coupling_iterations
        state.predictor.commit(attempt.traction.ravel(), inputs.dt)
        state.volume = float(attempt.structure_out["volume"])
        state.target_volume = inputs.target_volume
        time_next = state.clock.now
        record = step_record(state.steps, time_next, inputs, attempt, rejected,
                             time.perf_counter() - step_started,
                             self.zero_traction.shape[0], errors)
        if self.recorder is not None:
            self.recorder.record_step(record)
        if self.checkpoint_every and state.steps % self.checkpoint_every == 0:
            states = checkpoint_states(self.components, state)
            self.last_checkpoint = {"step": state.steps, "time": time_next, "states": states}
            if self.recorder is not None:
                self.recorder.record_checkpoint(state.steps, time_next, states)
        if self.progress is not None:
            self.progress(progress_report(record, state.clock.t_end))

    def _warn(self, t: float, message: str) -> None:
        """Record a warning of the run (summary, results file) and show it: through
        ``progress`` ({"warning": message}) when there is one, else the log."""
        if self.progress is not None:
            self.progress({"warning": message})
        else:
            _log.warning("%s", message)
        self.state.warnings.append({"time": t, "message": message})

    def _recover(self, failure: Exception) -> None:
        """After a node failure: a new node for every unreachable component, both
        restored from the last checkpoint with the loop's own state (``restart`` of
        ``run_coupled``); the failure again when it cannot be (no restart, no
        unreachable component, or ``max_restarts`` used)."""
        components, state = self.components, self.state
        failed = components.unreachable()
        if self.restart is None or not failed:
            raise failure
        max_restarts = self.scene.run.max_restarts
        if len(state.restarts) >= max_restarts:
            raise RuntimeError(
                f"the {' and '.join(failed)} node failed again after {len(state.restarts)} "
                f"restart(s) (run.max_restarts = {max_restarts}): {failure}"
            ) from failure
        failed_time = state.clock.now
        restarts = list(state.restarts)
        for name in failed:
            _log.warning("restarting the %s node at t = %g: %s", name, failed_time, failure)
            components.replace(name, self.restart(name), self.scene)
            restarts.append({"time": failed_time, "step": self.last_checkpoint["step"],
                             "node": name, "cause": str(failure).splitlines()[0]})
        restore_checkpoint(self.last_checkpoint, components, state)
        state.restarts = restarts
        if self.recorder is not None:
            self.recorder.rewind(self.last_checkpoint["step"])

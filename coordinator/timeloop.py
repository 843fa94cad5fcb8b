"""The master algorithm: time stepping, implicit coupling and step control.

``run_coupled`` drives a structure and (unless the fluid is ``uniform``) a fluid
component through their FMU-style life cycle (docs/design.md#components). Per step t_n -> t_{n+1}
(docs/design.md#coupling):

1. target volume v(t_{n+1}) and the flux Q = (v(t_{n+1}) - v(t_n)) / dt (backward Euler;
   BDF2: its three-point form, ``structure.time_scheme``) from the closed-form inflow
   schedule, and the predictor's first traction guess;
2. the coupling scheme named by ``coupling.scheme`` (``coordinator.coupling.make_scheme``;
   "serial": the Gauss-Seidel iteration of ``SerialScheme``) solves the step from the
   components' checkpoint and returns a ``StepResult``: the committed outputs (the
   structure's state and the traction it is in equilibrium with), or a rejection (the
   components rolled back) or a fatal failure, with its reason. The loop knows nothing
   of the iteration inside;
3. the volume check, then the commit (record, predictor, clock) or the step control.

With the ``uniform`` fluid (``fluid=None``) the traction is zero, there is one structure
solve per step and no coupling iteration.

Step control. A step fails when the structure discards it (Newton failure), when the
fluid discards it (a recoverable per-step problem: invalid polygon, incompatible flux,
non-finite traction; also a traction that is not a finite (n, 2) array, whatever status
came with it), or when the coupling does not converge (serial: in ``max_iterations``); it is then
rolled back and retried with a shorter step. After ``run.grow_after``
accepted steps at a reduced size the step doubles again, once the time is a multiple of
the doubled step (so the run returns to the nominal time grid). A step that still fails
after ``run.max_halvings`` halvings ends
the run with status "failed". An ``error`` of either component (FMI: the instance
cannot go on; any status other than "ok" and "discard" counts as one) ends it at once.

Time is counted in integers: the tick is dt_unit = dt / 2**max_halvings (a power-of-two
scaling, so 2**max_halvings ticks are exactly dt), every step is a power of two of
ticks, and t = ticks * dt_unit is computed afresh for every step, never accumulated.
The run ends exactly at t_end: if t_end is a whole number of ticks (to a relative
1e-12), the last point is t_end itself; otherwise the final step is clipped to end on
t_end (it is then shorter than a power of two of ticks; e.g. t_end = 500, dt = 0.44
gives 1136 full steps and a last one of 0.16).

Nothing here knows about transport: the components may be in-process objects or
``RemoteComponent`` proxies, and as the loop is deterministic both give bit-identical
results.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from inflatables.wire import codec
from inflatables.wire.codec import NodeDied, NodeTimeout, NodeUnavailable
from structure_node.config import time_derivative_weights

from .coupling import (
    CoupledComponents,
    StepResult,
    checked_scene_key,
    make_predictor,
    make_scheme,
    status_outcome,
)
from .inflow import InflowSchedule

__all__ = ["RunSummary", "StepClock", "run_coupled"]

_log = logging.getLogger(__name__)

VOLUME_TOLERANCE = 1e-6
"""Relative volume error above which a structure reporting "ok" breaks its contract."""


class Component(Protocol):
    """The component API used here (in-process component or RemoteComponent)."""

    def instantiate(self, config: dict) -> dict: ...
    def initialize(self, t0: float) -> dict: ...
    def do_step(self, t: float, dt: float, inputs: dict) -> dict: ...
    def get_state(self) -> Any: ...
    def set_state(self, token: Any) -> None: ...
    def serialize_state(self) -> bytes: ...
    def terminate(self) -> None: ...


class Recorder(Protocol):
    """What run_coupled writes to (coordinator.results implements it)."""

    def record_initial(self, init: dict, caps: dict) -> None: ...
    def record_step(self, step: dict) -> None: ...
    def record_checkpoint(self, step_index: int, time: float, states: dict) -> None: ...
    def close(self, summary: RunSummary) -> None: ...


@dataclass
class RunSummary:
    """The outcome of a run.

    Attributes
    ----------
    status : str
        "ok" (t_end reached) or "failed".
    message : str
        Empty when ok, else why the run stopped (time, dt and the last reason).
    steps : int
        Accepted steps.
    rejected_steps : int
        Step attempts rolled back (each retried with half the step).
    mean_coupling_iterations : float
        Coupling iterations (structure solves) per accepted step: the health figure of
        the coupling; 1 for the uniform fluid.
    wall_time : float
        Seconds for the whole run, from instantiate to the last step (terminate
        excluded).
    final_time, final_volume, target_volume : float
        Time, enclosed volume and target volume of the last accepted state.
    rejections : list of dict
        Every rejected attempt, in order: {"time", "dt", "reason"}.
    restarts : list of dict
        Every node restarted during the run, in order: {"time", "step", "node", "cause"}
        (the step the run went back to, and the time of the step that failed).
    warnings : list of dict
        Inputs or states outside a model's validity, each once: {"time", "message"}
        (e.g. the membrane's stretch leaving ``structure.strain_limit``).
    adaptations : list of dict
        What the coupling scheme changed by itself in committed steps to converge:
        {"time", "action"} (e.g. IQN-ILS restarted when its residual stagnated).
    peak_memory : dict
        Peak resident memory in bytes by process: "coordinator" (this process, which
        also holds the components of an in-process run) and each component served by a
        node ("structure", "fluid"), as the node reported it with its last answer. The
        fluid's dense boundary-element matrices are the only storage that grows as N^2
        (docs/design.md#performance).
    """

    status: str
    message: str
    steps: int
    rejected_steps: int
    mean_coupling_iterations: float
    wall_time: float
    final_time: float
    final_volume: float
    target_volume: float
    rejections: list[dict] = field(default_factory=list)
    restarts: list[dict] = field(default_factory=list)
    warnings: list[dict] = field(default_factory=list)
    adaptations: list[dict] = field(default_factory=list)
    peak_memory: dict[str, int] = field(default_factory=dict)


NODE_FAILURES = (NodeDied, NodeTimeout, NodeUnavailable)
"""A node that died or stopped answering: the time loop restarts it (``restart``)."""

CHECKPOINT_FORMAT = "inflatables.coordinator.state/1"
"""Format of the time loop's own state in a checkpoint (``_CoupledRun._checkpoint``)."""


class StepClock:
    """Integer time: ticks of dt / 2**max_halvings, steps of 2**(max_halvings - level).

    Parameters
    ----------
    t_end, dt : float
        End time and nominal step (run.t_end, run.dt).
    max_halvings : int
        How often a step may be halved (run.max_halvings).
    grow_after : int
        Accepted steps at a reduced size before the step doubles (run.grow_after).
    """

    def __init__(
        self,
        t_end: float,
        dt: float,
        max_halvings: int,
        grow_after: int,
    ) -> None:
        # usable without a validated scene: the ranges are the scene schema's
        run = {"t_end": t_end, "dt": dt, "max_halvings": max_halvings, "grow_after": grow_after}
        self.t_end = checked_scene_key("run", "t_end", run)
        self.dt = checked_scene_key("run", "dt", run)
        self.max_halvings = checked_scene_key("run", "max_halvings", run)
        self.grow_after = checked_scene_key("run", "grow_after", run)
        self.unit = self.dt / 2**self.max_halvings
        self.max_level = self.max_halvings
        ratio = self.t_end / self.unit
        whole = round(ratio)
        self.whole = abs(ratio - whole) <= 1e-12 * ratio
        self.end_ticks = whole if self.whole else math.ceil(ratio)
        self.ticks = 0
        self.level = 0
        self.successes = 0

    def state(self) -> dict[str, int]:
        """Where the clock is (a run's checkpoint): ticks, level and successes."""
        return {"ticks": self.ticks, "level": self.level, "successes": self.successes}

    def restore(self, state: dict[str, int]) -> None:
        self.ticks, self.level = int(state["ticks"]), int(state["level"])
        self.successes = int(state["successes"])

    def time(self, ticks: int) -> float:
        """t = ticks * dt_unit, and exactly t_end at the end."""
        return self.t_end if ticks >= self.end_ticks else ticks * self.unit

    @property
    def finished(self) -> bool:
        return self.ticks >= self.end_ticks

    @property
    def step_ticks(self) -> int:
        """Size of the next step in ticks (clipped at the end)."""
        return min(2 ** (self.max_halvings - self.level), self.end_ticks - self.ticks)

    @property
    def next_time(self) -> float:
        """t_{n+1}: the time at the end of the next step (exactly t_end for the last)."""
        return self.time(self.ticks + self.step_ticks)

    def next_step(self) -> tuple[float, float]:
        """(t, dt) of the next step.

        dt = size * dt_unit (exactly run.dt for a full step), except the final step
        when t_end is not a whole number of ticks: then dt = t_end - t.
        """
        t = self.time(self.ticks)
        size = self.step_ticks
        if not self.whole and self.ticks + size == self.end_ticks:
            return t, self.t_end - t
        return t, size * self.unit

    def accept(self) -> None:
        """Advance past the step; double it after ``grow_after`` successes when aligned."""
        self.ticks += self.step_ticks
        self.successes += 1
        doubled = 2 ** (self.max_halvings - self.level + 1)
        if self.level > 0 and self.successes >= self.grow_after and self.ticks % doubled == 0:
            self.level -= 1
            self.successes = 0

    def halve(self) -> bool:
        """Halve the step for a retry; False when it is already the smallest allowed.

        The retry is always shorter than the step just attempted: the level rises until
        the power-of-two step is below the attempted ticks. (A clipped final step has
        fewer ticks than the power-of-two step, so one level more may change nothing:
        t_end = 1, dt = 0.3 attempts 3 ticks of 0.0375 at t = 0.9, and the retry is 2
        ticks, not min(4, 3) = 3 again.)
        """
        attempted = self.step_ticks
        level = self.level
        while 2 ** (self.max_halvings - level) >= attempted:
            if level >= self.max_level:
                return False
            level += 1
        self.level = level
        self.successes = 0
        return True


def run_coupled(
    scene: Any,
    structure: Component,
    fluid: Component | None,
    recorder: Recorder | None = None,
    progress: Callable[[dict], None] | None = None,
    resume: dict | None = None,
    restart: Callable[[str], Component] | None = None,
) -> RunSummary:
    """Run a scene from t = 0 to run.t_end with implicit structure-fluid coupling.

    Parameters
    ----------
    scene : Scene or mapping of sections
        Item access ``scene["run"]["dt"]``; sections run, geometry, structure, fluid,
        inflow, coupling, output, all filled with their defaults.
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
        the run. Without it a node failure ends the run at once.

    Returns
    -------
    RunSummary

    Raises
    ------
    ValueError
        A structure that cannot roll back (``can_get_set_state`` False) coupled to a
        fluid, or a fluid that can neither roll back nor declares itself stateless.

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
    loop = _CoupledRun(scene, structure, fluid, recorder, progress, resume, restart)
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
        loop.terminate(propagating)
    return summary


class _CoupledRun:
    """State of one run_coupled call (components, schemes, clock, counters)."""

    def __init__(self, scene, structure, fluid, recorder, progress, resume=None,
                 restart=None) -> None:
        self.scene = scene
        self.resume = resume
        self.restart = restart
        self.restarts: list[dict] = []
        self.warnings: list[dict] = []
        self.adaptations: list[dict] = []
        self.structure = structure
        self.fluid = fluid
        self.recorder = recorder
        self.progress = progress
        self.clock: StepClock | None = None
        self.structure_instantiated = False
        self.fluid_instantiated = False
        self.fluid_rolls_back = False
        self.steps = 0
        self.rejected_steps = 0
        self.total_coupling_iterations = 0
        self.volume = math.nan
        self.target_volume = math.nan
        self.rejections: list[dict] = []

    def terminate(self, propagating: BaseException | None = None) -> None:
        """Terminate every component that was instantiated (fluid first).

        A ``terminate`` failure never stops the other component's ``terminate``. With
        ``propagating`` (the exception that is ending the run) the failures are logged
        and added to it as notes, and nothing is raised; without it the first failure
        is raised (later ones as its notes).
        """
        first: Exception | None = None
        for name, component, instantiated in (
            ("fluid", self.fluid, self.fluid_instantiated),
            ("structure", self.structure, self.structure_instantiated),
        ):
            if not instantiated:
                continue
            try:
                component.terminate()
            except Exception as failure:
                note = f"while terminating the {name}: {type(failure).__name__}: {failure}"
                if propagating is not None:
                    _log.warning("%s (the run was ending with %r)", note, propagating)
                    propagating.add_note(note)
                elif first is None:
                    first = failure
                else:
                    first.add_note(note)
        if first is not None:
            raise first

    def summary(self, started: float, status: str, message: str) -> RunSummary:
        return RunSummary(
            status=status,
            message=message,
            steps=self.steps,
            rejected_steps=self.rejected_steps,
            mean_coupling_iterations=(
                self.total_coupling_iterations / self.steps if self.steps else 0.0
            ),
            wall_time=time.perf_counter() - started,
            final_time=self.clock.time(self.clock.ticks) if self.clock else 0.0,
            final_volume=self.volume,
            target_volume=self.target_volume,
            rejections=list(self.rejections),
            restarts=list(self.restarts),
            warnings=list(self.warnings),
            adaptations=list(self.adaptations),
            peak_memory=self.peak_memory(),
        )

    def peak_memory(self) -> dict[str, int]:
        """RunSummary.peak_memory: this process's, and each node's last report."""
        peaks = {"coordinator": codec.peak_memory()}
        for name, component in (("structure", self.structure), ("fluid", self.fluid)):
            reported = getattr(component, "peak_memory", None)
            if isinstance(reported, int):
                peaks[name] = reported
        return peaks

    def _instantiate(self) -> dict:
        scene = self.scene
        self.structure_instantiated = True
        caps = {
            "structure": self.structure.instantiate(
                {"geometry": dict(scene["geometry"]), "structure": dict(scene["structure"])}
            )
        }
        if self.fluid is None:
            return caps
        if not caps["structure"].get("can_get_set_state", False):
            raise ValueError(
                "the structure component declares can_get_set_state = False: the coupling "
                "iteration needs to roll the structure back to its checkpoint every "
                "iteration; use a structure that can get and set its state, or the uniform "
                "fluid (no iteration)"
            )
        self.fluid_instantiated = True
        caps["fluid"] = self.fluid.instantiate({"fluid": dict(scene["fluid"])})
        stateless = bool(caps["fluid"].get("stateless", False))
        if not stateless and not caps["fluid"].get("can_get_set_state", False):
            raise ValueError(
                "the fluid component declares can_get_set_state = False and is not "
                "stateless: the coupling iteration cannot roll it back"
            )
        self.fluid_rolls_back = not stateless
        return caps

    def _configure(self) -> None:
        """Clock and coupling schemes from the scene (raises ValueError on bad keys)."""
        run, self.coupling = self.scene["run"], self.scene["coupling"]
        self.clock = StepClock(
            run["t_end"],
            run["dt"],
            checked_scene_key("run", "max_halvings", run),
            checked_scene_key("run", "grow_after", run),  # schema defaults when missing
        )
        self.time_scheme = checked_scene_key("structure", "time_scheme", self.scene["structure"])
        self.previous_dt = 0.0  # the last accepted step (0: none yet)
        if self.fluid is not None:
            self.scheme = make_scheme(self.coupling)
        self.checkpoint_every = int(self.scene["output"]["checkpoint_every"])
        self.max_restarts = checked_scene_key("run", "max_restarts", run)
        structure = self.scene["structure"]
        self.strain_limit = checked_scene_key("structure", "strain_limit", structure)
        self.strain_stops = checked_scene_key("structure", "strain_limit_stops", structure)

    def run(self, started: float) -> RunSummary:
        self._configure()
        caps = self._instantiate()
        init = self.structure.initialize(0.0)
        if self.fluid is not None:
            self.fluid.initialize(0.0)
        n_nodes = np.asarray(init["X"]).shape[0]
        self.zero_traction = np.zeros((n_nodes, 2))
        if self.fluid is not None:
            self.components = CoupledComponents(
                self.structure, self.fluid, self.fluid_rolls_back, self.zero_traction.shape
            )
        self.predictor = make_predictor(self.coupling, self.zero_traction.ravel())
        self.volume = float(init["volume"])
        self.target_volume = self.volume
        self.schedule = InflowSchedule(
            self.scene["inflow"], self.scene["geometry"], initial_volume=float(init["volume"])
        )
        required = self.schedule.required_stretch(self.scene["geometry"]) - 1.0
        if required > self.strain_limit:
            message = (f"inflow.final_volume = {self.schedule.final_volume:.6g} needs a "
                       f"membrane stretch of at least {1.0 + required:.4g} (|nu - 1| = "
                       f"{required:.3g} > structure.strain_limit = {self.strain_limit:g}): "
                       "outside the small-strain models' validity")
            if self.strain_stops:
                raise ValueError(message + " (structure.strain_limit_stops = true)")
            self._warn(0.0, message)
        if self.resume is not None:
            self._restore(self.resume)
            self.last_checkpoint = self.resume
        else:
            if self.recorder is not None:
                self.recorder.record_initial(init, caps)
            self.last_checkpoint = {"step": 0, "time": 0.0, "states": self._checkpoint()}
        clock = self.clock
        rejected_here = 0
        step_started = time.perf_counter()
        while not clock.finished:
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
        clock = self.clock
        t, dt = clock.next_step()
        # both from the clock's times: the flux is the structure's time derivative of
        # the target volumes (backward Euler: the volume change over the step that the
        # target volume asks for, (v(t_{n+1}) - v(t_n)) / dt; BDF2: its three-point form)
        target_volume = float(self.schedule.volume(clock.next_time))
        weights = time_derivative_weights(self.time_scheme, dt, self.previous_dt)
        flux = self.schedule.step_flux(t, clock.next_time, weights, self.previous_dt)
        if self.fluid is None:
            attempt = self._uniform_step(t, dt, target_volume)
        else:
            attempt = self.scheme.solve_step(
                self.components, t, dt, target_volume, flux, self.predictor.predict(dt)
            )
        if attempt.outcome == "ok":
            attempt = self._check_volume(attempt, target_volume)
        if attempt.outcome == "fatal":
            return self.summary(
                started, "failed", f"step at t = {t!r}, dt = {dt!r}: {attempt.reason}"
            )
        if attempt.outcome == "reject":
            self.rejected_steps += 1
            rejected_here += 1
            self.rejections.append({"time": t, "dt": dt, "reason": attempt.reason})
            if not clock.halve():
                return self.summary(started, "failed", self._failure(rejected_here))
            return rejected_here
        clock.accept()
        self._commit(attempt, t, dt, target_volume, rejected_here, step_started)
        self.adaptations += [{"time": clock.time(clock.ticks), "action": action}
                             for action in attempt.adaptations]
        strain = attempt.structure_out.get("max_strain")
        if strain is not None and strain > self.strain_limit:
            message = (f"the membrane's stretch left the small-strain band: |nu - 1| = "
                       f"{strain:.4g} > structure.strain_limit = {self.strain_limit:g} at "
                       f"t = {clock.time(clock.ticks):.6g}")
            if self.strain_stops:
                return self.summary(started, "failed",
                                    message + " (structure.strain_limit_stops = true)")
            if not any(w["message"].startswith("the membrane's stretch")
                       for w in self.warnings):
                self._warn(clock.time(clock.ticks), message)
        return 0

    def _warn(self, t: float, message: str) -> None:
        """Record a warning of the run (summary, results file) and show it: through
        ``progress`` ({"warning": message}) when there is one, else the log."""
        if self.progress is not None:
            self.progress({"warning": message})
        else:
            _log.warning("%s", message)
        self.warnings.append({"time": t, "message": message})

    def _recover(self, failure: Exception) -> None:
        """After a node failure: a new node for every unreachable component, both
        restored from the last checkpoint with the loop's own state (``restart`` of
        ``run_coupled``); the failure again when it cannot be (no restart, no
        unreachable component, or ``max_restarts`` used)."""
        failed = [name for name, component in (("structure", self.structure),
                                                 ("fluid", self.fluid))
                  if component is not None and getattr(component, "unreachable", False)]
        if self.restart is None or not failed:
            raise failure
        if len(self.restarts) >= self.max_restarts:
            raise RuntimeError(
                f"the {' and '.join(failed)} node failed again after {len(self.restarts)} "
                f"restart(s) (run.max_restarts = {self.max_restarts}): {failure}"
            ) from failure
        failed_time = self.clock.time(self.clock.ticks)
        restarts = list(self.restarts)
        for name in failed:
            _log.warning("restarting the %s node at t = %g: %s", name, failed_time, failure)
            component = self.restart(name)
            if name == "structure":
                self.structure = component
                component.instantiate({"geometry": dict(self.scene["geometry"]),
                                       "structure": dict(self.scene["structure"])})
            else:
                self.fluid = component
                component.instantiate({"fluid": dict(self.scene["fluid"])})
            component.initialize(0.0)
            restarts.append({"time": failed_time, "step": self.last_checkpoint["step"],
                             "node": name, "cause": str(failure).splitlines()[0]})
        if self.fluid is not None:
            self.components = CoupledComponents(
                self.structure, self.fluid, self.fluid_rolls_back, self.zero_traction.shape
            )
        self._restore(self.last_checkpoint)
        self.restarts = restarts
        if self.recorder is not None:
            self.recorder.rewind(self.last_checkpoint["step"])

    def _checkpoint(self) -> dict[str, bytes]:
        """The serialized states after a committed step: the components' and the loop's
        own ("coordinator": everything the next step depends on, ``inflatables.wire.codec``)."""
        states = {"structure": self.structure.serialize_state()}
        if self.fluid is not None:
            states["fluid"] = self.fluid.serialize_state()
        own = {"steps": self.steps, "rejected_steps": self.rejected_steps,
               "total_coupling_iterations": self.total_coupling_iterations,
               "rejections": self.rejections, "previous_dt": self.previous_dt,
               "volume": self.volume, "target_volume": self.target_volume,
               "clock": self.clock.state(), "predictor": self.predictor.state(),
               "scheme": self.scheme.state() if self.fluid is not None else {},
               "restarts": self.restarts, "warnings": self.warnings,
               "adaptations": self.adaptations}
        states["coordinator"] = codec.encode({"format": CHECKPOINT_FORMAT, **own})
        return states

    def _restore(self, checkpoint: dict) -> None:
        """Continue from ``checkpoint`` {"step", "time", "states"} (``_checkpoint``)."""
        states = checkpoint["states"]
        if "coordinator" not in states:
            raise ValueError(f"the checkpoint of step {checkpoint['step']} has no coordinator "
                             "state (written by an older version): it cannot be resumed")
        own = codec.decode(states["coordinator"])
        if own.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"the checkpoint of step {checkpoint['step']} has the format "
                             f"{own.get('format')!r}, not {CHECKPOINT_FORMAT!r}")
        self.structure.deserialize_state(states["structure"])
        if self.fluid is not None:
            self.fluid.deserialize_state(states["fluid"])
            self.scheme.restore(own["scheme"])
        self.steps, self.rejected_steps = int(own["steps"]), int(own["rejected_steps"])
        self.total_coupling_iterations = int(own["total_coupling_iterations"])
        self.rejections = [dict(entry) for entry in own["rejections"]]
        self.previous_dt = float(own["previous_dt"])
        self.volume, self.target_volume = float(own["volume"]), float(own["target_volume"])
        self.clock.restore(own["clock"])
        self.predictor.restore(own["predictor"])
        self.restarts = [dict(entry) for entry in own["restarts"]]
        self.warnings = [dict(entry) for entry in own["warnings"]]
        self.adaptations = [dict(entry) for entry in own["adaptations"]]

    def _failure(self, attempts: int) -> str:
        """Why the step failed: its last rejection and, if it differs, its first."""
        first, last = self.rejections[-attempts], self.rejections[-1]
        message = (
            f"step at t = {last['time']!r} failed with the smallest step dt = "
            f"{last['dt']!r} (after {attempts} attempt{'s' if attempts != 1 else ''}): "
            f"{last['reason']}"
        )
        if first["reason"] != last["reason"]:
            message += f"; first rejection (dt = {first['dt']!r}): {first['reason']}"
        return message

    def _uniform_step(self, t: float, dt: float, target_volume: float) -> StepResult:
        out = self.structure.do_step(
            t, dt, {"traction": self.zero_traction.copy(), "target_volume": target_volume}
        )
        status = out["status"]
        if status != "ok":
            reason = f"structure {status}: {out.get('message', '')}"
            return StepResult(status_outcome(status), reason)
        return StepResult(
            "ok",
            structure_out=out,
            traction=self.zero_traction,
            coupling_iterations=1,
            newton_iterations=int(out["newton_iterations"]),
        )

    def _check_volume(self, attempt: StepResult, target_volume: float) -> StepResult:
        volume = float(attempt.structure_out["volume"])
        error = abs(volume - target_volume) / abs(target_volume)
        if error > VOLUME_TOLERANCE:
            return StepResult(
                "fatal",
                f"the structure reported ok but its volume {volume!r} misses the target "
                f"{target_volume!r} by a relative {error:.3e} (> {VOLUME_TOLERANCE:g})",
            )
        return attempt

    def _commit(
        self,
        attempt: StepResult,
        t: float,
        dt: float,
        target_volume: float,
        rejected: int,
        step_started: float,
    ) -> None:
        out = attempt.structure_out
        self.previous_dt = dt
        self.steps += 1
        self.total_coupling_iterations += attempt.coupling_iterations
        self.predictor.commit(attempt.traction.ravel(), dt)
        self.volume = float(out["volume"])
        self.target_volume = target_volume
        time_next = self.clock.time(self.clock.ticks)
        diagnostics = attempt.fluid_diagnostics or {}
        step = {
            "step": self.steps,
            "time": time_next,
            "dt": dt,
            "X": out["X"],
            "U": out["U"],
            "traction": attempt.traction,
            "pressure": float(out["pressure"]),
            "volume": self.volume,
            "target_volume": target_volume,
            "coupling_iterations": attempt.coupling_iterations,
            "newton_iterations": attempt.newton_iterations,
            "residual": attempt.residual,
            "rejected": rejected,
            "wall_time": time.perf_counter() - step_started,
            "dofs": out["dofs"],
            "flux_mismatch": float(diagnostics.get("flux_mismatch", math.nan)),
        }
        if self.recorder is not None:
            self.recorder.record_step(step)
        if self.checkpoint_every and self.steps % self.checkpoint_every == 0:
            states = self._checkpoint()
            self.last_checkpoint = {"step": self.steps, "time": time_next, "states": states}
            if self.recorder is not None:
                self.recorder.record_checkpoint(self.steps, time_next, states)
        if self.progress is not None:
            self.progress(
                {
                    "time": time_next,
                    "dt": dt,
                    "t_end": self.clock.t_end,
                    "coupling_iterations": attempt.coupling_iterations,
                    "volume_error": abs(self.volume - target_volume) / abs(target_volume),
                    "step": self.steps,
                }
            )

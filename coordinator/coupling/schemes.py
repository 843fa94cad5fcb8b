"""Coupling schemes: one time step of the coupled structure and fluid, and its result.

A scheme (:class:`CouplingScheme`) solves the step t -> t + dt from the components'
checkpoint and returns a :class:`StepResult`: the committed outputs, or a rejection (the
components rolled back, to be retried with a shorter step) or a fatal failure (the run
ends), with its reason. One attempt at a step (:class:`StepAttempt`) holds the
components' checkpoint and the ways an attempt ends, shared by the schemes. The serial
scheme (:class:`SerialScheme`: structure, then fluid, Gauss-Seidel) is here; the parallel
one is in ``coordinator.coupling.parallel``. The schemes' own key of ``[coupling]`` is
``max_iterations`` (:class:`SchemeSettings`); the scheme is chosen by ``coupling.scheme``
(``coordinator.coupling.section``).

The outcome of an attempt is an :class:`Outcome`; the statuses the components answer with
are ``inflatables.contract.Status`` (FMI 3.0: a ``discard`` rejects the step, an ``error``
ends the run).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from inflatables.contract import Status
from inflatables.settings import setting

from .accelerations import Acceleration
from .convergence import RelativeTractionResidual, restart_count, restart_if_stagnating

__all__ = [
    "CoupledComponents",
    "CouplingScheme",
    "Outcome",
    "SchemeSettings",
    "SerialScheme",
    "StepAttempt",
    "StepResult",
    "checked_traction",
    "fluid_inputs",
    "status_outcome",
]


class Outcome(str, Enum):
    """How an attempt at a time step ends (:class:`StepResult`): ``OK`` the step is
    committed, ``REJECT`` it is rolled back to be retried shorter, ``FATAL`` the run ends.
    A ``str`` enum: it compares equal to its value ("ok", "reject", "fatal")."""

    OK = "ok"
    REJECT = "reject"
    FATAL = "fatal"

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True)
class SchemeSettings:
    """The coupling schemes' own key of ``[coupling]``."""

    max_iterations: int = setting(50, low=1, doc="coupling iterations before a rejection")


@dataclass
class StepResult:
    """What one attempt at a time step gives the time loop.

    ``outcome`` OK: the step is done and its outputs are committed as they stand:
    ``structure_out`` the structure's do_step answer (its state is the components'
    current one), ``traction`` (n, 2) the load that state is in equilibrium with,
    ``fluid_diagnostics`` the fluid's, the iteration counts and the final ``residual``.
    REJECT: the components are rolled back to the step's checkpoint, to be retried
    with a shorter step; FATAL: the run ends (nothing rolled back). ``reason`` says why.
    ``adaptations``: what the scheme changed to converge (e.g. a restarted acceleration).
    """

    outcome: Outcome
    reason: str = ""
    structure_out: dict | None = None
    traction: np.ndarray | None = None
    fluid_diagnostics: dict | None = None
    coupling_iterations: int = 0
    newton_iterations: int = 0
    residual: float = 0.0
    adaptations: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class CoupledComponents:
    """The two instantiated components a coupling scheme drives (FMU-style life cycle,
    docs/design.md#components), and what the scheme needs to know about them.

    ``fluid_rolls_back``: the fluid has a state to checkpoint and restore (not stateless);
    ``traction_shape``: (n_nodes, 2), the interface traction's shape.
    """

    structure: Any
    fluid: Any
    fluid_rolls_back: bool
    traction_shape: tuple[int, int]


def status_outcome(status: str) -> Outcome:
    """The step's outcome for a component status other than ok (FMI 3.0 semantics):
    ``discard`` rejects the step, to be retried shorter; anything else ends the run."""
    return Outcome.REJECT if status == Status.DISCARD else Outcome.FATAL


def checked_traction(traction: Any, shape: tuple[int, int]) -> tuple[np.ndarray, str]:
    """The fluid's traction flattened, and what is wrong with it ("" when nothing).

    A plugin may return anything: a traction that is not a finite float array of the
    interface's shape (n, 2) is treated as a discard of the step.
    """
    try:
        array = np.asarray(traction, dtype=float)
    except (TypeError, ValueError) as error:
        return np.empty(0), f"the fluid's traction is not a float array ({error})"
    if array.shape != shape:
        return array, (f"the fluid's traction has shape {array.shape}, the interface needs {shape}")
    if not np.all(np.isfinite(array)):
        return array, "the fluid returned a non-finite traction"
    return array.ravel(), ""


class CouplingScheme:
    """Base of the coupling schemes: how the structure and the fluid are solved together
    within one time step t -> t + dt.

    A scheme is built from the scene's ``[coupling]`` section (its own keys: tolerance,
    iteration limit, acceleration, ...) and keeps what it learns across steps (e.g. the
    IQN-ILS columns). ``solve_step`` receives the components, the step, the structure's
    target volume, the fluid's flux and the first traction guess (the predictor's); it
    checkpoints the components itself, iterates, and returns a ``StepResult``: the
    committed outputs, or a failure with the components rolled back to the checkpoint
    ("reject") or left as they are ("fatal").
    """

    name = ""

    def solve_step(
        self,
        components: CoupledComponents,
        t: float,
        dt: float,
        target_volume: float,
        flux: float,
        traction_guess: np.ndarray,
    ) -> StepResult:
        """One step's coupled solution; subclasses implement it."""
        raise NotImplementedError

    def state(self) -> dict[str, Any]:
        """What the scheme carries across steps (a run's checkpoint restores it)."""
        return {}

    def restore(self, state: Mapping[str, Any]) -> None:
        """Continue from ``state()`` of a scheme built from the same keys."""


class StepAttempt:
    """One attempt at a step: the components' checkpoint, and the ways it ends (shared by
    the schemes)."""

    def __init__(self, components: CoupledComponents, acceleration: Acceleration) -> None:
        self.structure, self.fluid = components.structure, components.fluid
        self.rolls_back = components.fluid_rolls_back
        self.acceleration = acceleration
        self.token = self.structure.get_state()
        self.fluid_token = self.fluid.get_state() if self.rolls_back else None

    def back_to_checkpoint(self) -> None:
        """Restore both components to the step's start (before a further iteration)."""
        self.structure.set_state(self.token)
        if self.rolls_back:
            self.fluid.set_state(self.fluid_token)

    def rollback(self, outcome: Outcome, reason: str) -> StepResult:
        """End a failed attempt: roll back for a retry (REJECT), not when FATAL.

        After a fatal outcome (a component reported "error") the run ends and nothing
        is retried, so no set_state is sent: a component that cannot go on is not
        asked to restore a state, and over the wire that deferred command would
        travel with terminate and, failing, keep terminate from being executed.
        """
        if outcome != Outcome.FATAL:
            self.back_to_checkpoint()
        self.acceleration.end_step(False)
        return StepResult(outcome, reason)

    def failed(self, name: str, out: dict, iteration: int) -> StepResult:
        """Roll back after component ``name`` answered a status other than ok."""
        status = out["status"]
        return self.rollback(
            status_outcome(status),
            f"{name} {status} in coupling iteration {iteration}: {out.get('message', '')}",
        )

    @staticmethod
    def committed(out: dict, traction: np.ndarray, fluid_out: dict, iteration: int,
                  newton_iterations: int, residual: float, adaptations: list[str]) -> StepResult:
        """The converged attempt: the step committed as it stands, the structure's answer
        ``out`` to ``traction`` with the fluid's diagnostics and the counts."""
        return StepResult(
            Outcome.OK,
            structure_out=out,
            traction=traction,
            fluid_diagnostics=fluid_out.get("diagnostics", {}),
            coupling_iterations=iteration,
            newton_iterations=newton_iterations,
            residual=residual,
            adaptations=adaptations,
        )

    def not_converged(self, max_iterations: int, residual: float, tolerance: float,
                      adaptations: list[str]) -> StepResult:
        """End an attempt that did not converge in ``max_iterations``: REJECT."""
        restarts = restart_count(self.acceleration, adaptations)
        return self.rollback(
            Outcome.REJECT,
            f"coupling not converged in {max_iterations} iterations "
            f"(relative residual {residual:.3e}, tolerance {tolerance:g}"
            + (f"; {restarts} restart(s) of {self.acceleration.name}" if restarts else "") + ")",
        )


def fluid_inputs(out: dict, flux: float) -> dict:
    """The fluid's inputs from the structure's do_step answer ``out``."""
    interface = {"X": out["X"], "U": out["U"], "flux": flux}
    if "panel_flux" in out:  # the membrane's flux between the interface points
        interface["panel_flux"] = out["panel_flux"]
    return interface


class SerialScheme(CouplingScheme):
    """Serial (Gauss-Seidel) implicit coupling: structure, then fluid, until converged.

    Iteration k = 1, 2, ... of a step: the structure solves the step from its checkpoint
    with the traction T_k and the target volume; the fluid returns the traction T_fluid
    on that interface (with the flux); converged when the criterion
    (``RelativeTractionResidual``) accepts |T_fluid - T_k|; else the acceleration forms
    T_{k+1} and the structure (and a stateful fluid) rolls back to its checkpoint. On
    convergence the step is committed as it stands: the structure's state is the one it
    computed with T_k, and T_k is the recorded traction (no extra structure solve). A
    component's discard, a fluid traction that is not a finite (n, 2) array, or
    ``max_iterations`` without convergence reject the step; a component's error ends
    the run.

    Parameters
    ----------
    tolerance : float
        ``coupling.tolerance`` of the criterion.
    max_iterations : int
        ``coupling.max_iterations`` (:class:`SchemeSettings`).
    acceleration : Acceleration
        The acceleration of the iterates (``make_acceleration``).
    """

    name = "serial"

    def __init__(self, tolerance: float, max_iterations: int,
                 acceleration: Acceleration) -> None:
        self.criterion = RelativeTractionResidual(tolerance)
        self.max_iterations = max_iterations
        self.acceleration = acceleration

    def state(self) -> dict[str, Any]:
        return {"acceleration": self.acceleration.state()}

    def restore(self, state: Mapping[str, Any]) -> None:
        self.acceleration.restore(state["acceleration"])

    def solve_step(
        self,
        components: CoupledComponents,
        t: float,
        dt: float,
        target_volume: float,
        flux: float,
        traction_guess: np.ndarray,
    ) -> StepResult:
        structure, fluid, shape = components.structure, components.fluid, components.traction_shape
        attempt = StepAttempt(components, self.acceleration)
        self.acceleration.begin_step(dt)
        traction_in = traction_guess
        newton_iterations = 0
        residual = math.inf
        residuals: list[float] = []
        adaptations: list[str] = []
        for iteration in range(1, self.max_iterations + 1):
            if iteration > 1:
                attempt.back_to_checkpoint()
            out = structure.do_step(
                t,
                dt,
                {"traction": traction_in.reshape(shape).copy(), "target_volume": target_volume},
            )
            if out["status"] != Status.OK:
                return attempt.failed("structure", out, iteration)
            newton_iterations += int(out["newton_iterations"])
            fluid_out = fluid.do_step(t, dt, fluid_inputs(out, flux))
            if fluid_out["status"] != Status.OK:
                return attempt.failed("fluid", fluid_out, iteration)
            traction_out, problem = checked_traction(fluid_out.get("traction"), shape)
            if problem:
                return attempt.rollback(
                    Outcome.REJECT, f"fluid discard in coupling iteration {iteration}: {problem}"
                )
            residual = self.criterion.relative_residual(traction_in, traction_out, out["pressure"])
            if self.criterion.converged(residual):
                self.acceleration.end_step(True, traction_in, traction_out)
                return attempt.committed(out, traction_in.reshape(shape), fluid_out, iteration,
                                         newton_iterations, residual, adaptations)
            residuals.append(residual)
            restart_if_stagnating(self.acceleration, residuals, iteration, residual, adaptations)
            traction_in = self.acceleration.update(traction_in, traction_out)
        return attempt.not_converged(self.max_iterations, residual, self.criterion.tolerance,
                                     adaptations)

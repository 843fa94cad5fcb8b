"""The parallel (Jacobi) coupling scheme: structure and fluid solve at the same time.

The acceleration acts on the joint vector of both inputs (:class:`JointVector`): the
traction and the interface, each block scaled to be dimensionless and the interface
blocks weighed against the traction (``ParallelScheme._rebalance``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from inflatables.contract import Status

from .accelerations import Acceleration
from .convergence import RelativeTractionResidual, restart_if_stagnating
from .schemes import (
    CoupledComponents,
    Outcome,
    SerialScheme,
    StepAttempt,
    StepResult,
    checked_traction,
    fluid_inputs,
)

__all__ = ["REBALANCE", "JointVector", "ParallelScheme"]

REBALANCE = 10.0
"""The parallel scheme re-weighs its joint vector when the residual balance is off by more
than this factor (``ParallelScheme._rebalance``)."""


class ParallelScheme(SerialScheme):
    """Parallel (Jacobi) implicit coupling: structure and fluid solve at the same time.

    Iteration k of a step hands the structure the traction T_k and, at the same time,
    the fluid the interface Y_k = (X, U, panel_flux), and gets back the structure's
    interface S(T_k) and the fluid's traction F(Y_k). With the components in their own
    processes both solve at once (the fluid's call runs on a second thread of the
    coordinator, which only waits for the answers); in one process they take turns,
    with the same iterates. The acceleration (IQN-ILS, as in preCICE's parallel
    schemes) acts on the joint vector
    z = (T / s_T, w X / L, w U dt / L, w panel_flux dt / L^2) of both inputs, each block
    scaled to be dimensionless: s_T the traction scale of ``RelativeTractionResidual``, L
    the interface's extent (its largest coordinate range), dt the step, and w the weight
    that balances the two residuals (:meth:`_rebalance`). A step is converged when the traction
    residual |F(Y_k) - T_k| passes the serial criterion and the positions' residual
    |X(S(T_k)) - X_k| / (sqrt(m) L) is at most the same tolerance: the committed state
    is the structure's answer to T_k, with a fluid traction that belongs to that
    interface to the tolerance.

    The first interface of a step, Y_1, is predicted from the last committed step
    (X + dt U, U, and panel_flux scaled by the ratio of the fluxes, so that the fluid's
    flux check passes). Without a prediction (the first step, a flux starting from 0,
    the retry of a step that did not converge) the first iteration is serial: the
    structure first, then the fluid on the structure's interface.

    Parameters
    ----------
    tolerance, max_iterations, acceleration
        As :class:`SerialScheme`.
    """

    name = "parallel"

    def __init__(self, tolerance: float, max_iterations: int,
                 acceleration: Acceleration) -> None:
        super().__init__(tolerance, max_iterations, acceleration)
        self._last: dict[str, Any] | None = None  # the last committed interface
        self._balance: float | None = None  # weight of the interface blocks in z
        self._pool: ThreadPoolExecutor | None = None

    def state(self) -> dict[str, Any]:
        return {**super().state(), "last_interface": self._last, "balance": self._balance}

    def restore(self, state: Mapping[str, Any]) -> None:
        super().restore(state)
        self._balance = state.get("balance")
        last = state.get("last_interface")
        self._last = None if last is None else {
            key: (float(value) if key == "flux" else np.array(value, dtype=float))
            for key, value in last.items()}

    def _predicted(self, dt: float, flux: float) -> dict | None:
        """Y_1 from the last committed interface, or None (module docstring)."""
        last = self._last
        if last is None:
            return None
        if last["flux"] == 0.0:
            ratio = 1.0 if flux == 0.0 else None
        else:
            ratio = flux / last["flux"]
        if ratio is None or not 0.0 <= ratio <= 2.0:
            return None
        predicted = {"X": last["X"] + dt * last["U"], "U": last["U"].copy(), "flux": flux}
        if "panel_flux" in last:
            predicted["panel_flux"] = ratio * last["panel_flux"]
        return predicted

    def _rebalance(self, blocks: JointVector, traction_in, traction_out, interface_in,
                   interface_out) -> None:
        """Weigh the interface blocks of z so that their residual is as large as the
        traction's (preCICE's residual-sum preconditioning, frozen): the structure answers
        a traction change with a tiny interface change, the fluid a tiny interface change
        with a large traction change, and unweighted the least squares of IQN-ILS see the
        interface part as round-off. The weight is kept across steps and set afresh
        (dropping the acceleration's columns, which are in the old weights) only when the
        balance it gives is off by more than REBALANCE."""
        traction_part = np.linalg.norm(blocks.traction(traction_out)
                                       - blocks.traction(traction_in))
        interface_part = np.linalg.norm(blocks.interface(interface_out, 1.0)
                                        - blocks.interface(interface_in, 1.0))
        if traction_part == 0.0 or interface_part == 0.0:
            return
        wanted = float(traction_part / interface_part)
        if self._balance is None or not (
                1.0 / REBALANCE <= wanted / self._balance <= REBALANCE):
            self._balance = wanted
            self.acceleration.restart()

    def _both(self, structure_call: Callable[[], dict], fluid_call: Callable[[], dict]):
        """Run the two calls at once (the fluid's on the pool's thread); both are waited
        for, whatever happens to either."""
        if self._pool is None:
            self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="fluid-call")
        pending = self._pool.submit(fluid_call)
        try:
            out = structure_call()
        finally:
            fluid_out = pending.result()
        return out, fluid_out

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
        interface_in = self._predicted(dt, flux)
        traction_in = traction_guess
        newton_iterations = 0
        residual = math.inf
        residuals: list[float] = []
        adaptations: list[str] = []
        blocks: JointVector | None = None
        balanced = False  # the weights are checked once per step, before the first update

        def structure_call() -> dict:
            return structure.do_step(
                t, dt,
                {"traction": traction_in.reshape(shape).copy(), "target_volume": target_volume})

        for iteration in range(1, self.max_iterations + 1):
            if iteration > 1:
                attempt.back_to_checkpoint()
            if interface_in is None:  # no prediction: a serial first iteration
                out = structure_call()
                if out["status"] != Status.OK:
                    return attempt.failed("structure", out, iteration)
                fluid_out = fluid.do_step(t, dt, fluid_inputs(out, flux))
            else:
                fluid_in = interface_in
                out, fluid_out = self._both(structure_call,
                                            lambda inputs=fluid_in: fluid.do_step(t, dt, inputs))
                if out["status"] != Status.OK:
                    return attempt.failed("structure", out, iteration)
            newton_iterations += int(out["newton_iterations"])
            interface_out = fluid_inputs(out, flux)
            if interface_in is None:
                interface_in = interface_out  # the serial first iteration
            elif fluid_out["status"] == Status.DISCARD:
                # the fluid refused a predicted or accelerated interface (e.g. one whose
                # flux is too far from the inflow): this iteration goes serial, the fluid
                # on the structure's own answer, which always carries the inflow
                adaptations.append(f"serial coupling iteration {iteration} (the fluid "
                                   f"discarded the predicted interface: "
                                   f"{fluid_out.get('message', '')})")
                interface_in = interface_out
                fluid_out = fluid.do_step(t, dt, interface_in)
            if fluid_out["status"] != Status.OK:
                return attempt.failed("fluid", fluid_out, iteration)
            traction_out, problem = checked_traction(fluid_out.get("traction"), shape)
            if problem:
                return attempt.rollback(
                    Outcome.REJECT, f"fluid discard in coupling iteration {iteration}: {problem}"
                )
            if blocks is None:
                blocks = JointVector(interface_out, dt, traction_out, out["pressure"])
            traction_residual = self.criterion.relative_residual(
                traction_in, traction_out, out["pressure"])
            position_residual = blocks.position_residual(interface_in, interface_out)
            residual = max(traction_residual, position_residual)
            if not balanced:
                self._rebalance(blocks, traction_in, traction_out, interface_in, interface_out)
            balanced = balanced or position_residual > 0.0
            z_in = blocks.join(traction_in, interface_in, self._balance or 1.0)
            z_out = blocks.join(traction_out, interface_out, self._balance or 1.0)
            if self.criterion.converged(residual):
                self.acceleration.end_step(True, z_in, z_out)
                self._last = {key: (value if key == "flux" else np.array(value, dtype=float))
                              for key, value in interface_out.items()}
                return attempt.committed(out, traction_in.reshape(shape), fluid_out, iteration,
                                         newton_iterations, residual, adaptations)
            residuals.append(residual)
            restart_if_stagnating(self.acceleration, residuals, iteration, residual, adaptations)
            traction_in, interface_in = blocks.split(self.acceleration.update(z_in, z_out), flux,
                                                     self._balance or 1.0)
        self._last = None
        return attempt.not_converged(self.max_iterations, residual, self.criterion.tolerance,
                                     adaptations)


class JointVector:
    """The parallel scheme's joint vector of a step: the traction and the interface
    blocks, scaled (:class:`ParallelScheme`), as one flat array and back."""

    def __init__(self, interface: dict, dt: float, traction: np.ndarray,
                 pressure: float) -> None:
        floor = RelativeTractionResidual.ABSOLUTE_FLOOR
        X = np.asarray(interface["X"], dtype=float)
        self.shape = X.shape
        self.extent = max(float(np.ptp(X, axis=0).max()), floor)
        self.traction_scale = max(float(np.linalg.norm(traction)) / np.sqrt(traction.size),
                                  abs(float(pressure)), floor)
        self.scales = {"X": self.extent, "U": self.extent / dt,
                       "panel_flux": self.extent**2 / dt}
        self.keys = [key for key in ("X", "U", "panel_flux") if key in interface]
        self.sizes = [np.asarray(interface[key]).size for key in self.keys]

    def traction(self, traction: np.ndarray) -> np.ndarray:
        """The traction block of z: the traction over its scale."""
        return np.ravel(traction) / self.traction_scale

    def interface(self, interface: dict, weight: float) -> np.ndarray:
        """The interface blocks of z: each over its scale, times ``weight``."""
        return np.concatenate([np.ravel(interface[key]) * (weight / self.scales[key])
                               for key in self.keys])

    def join(self, traction: np.ndarray, interface: dict, weight: float) -> np.ndarray:
        """z: the traction block, then the interface blocks."""
        return np.concatenate((self.traction(traction), self.interface(interface, weight)))

    def split(self, z: np.ndarray, flux: float, weight: float) -> tuple[np.ndarray, dict]:
        """The traction and the interface (with ``flux``) of a joint vector ``z``."""
        size = int(np.prod(self.shape))
        traction = z[:size] * self.traction_scale
        interface: dict[str, Any] = {"flux": flux}
        offset = size
        for key, count in zip(self.keys, self.sizes, strict=True):
            block = z[offset : offset + count] * (self.scales[key] / weight)
            interface[key] = block.reshape(self.shape) if key != "panel_flux" else block
            offset += count
        return traction, interface

    def position_residual(self, interface_in: dict, interface_out: dict) -> float:
        """|X_out - X_in| / (sqrt(m) L), m the number of coordinates."""
        difference = np.asarray(interface_out["X"]) - np.asarray(interface_in["X"])
        return float(np.linalg.norm(difference)) / (np.sqrt(difference.size) * self.extent)

"""The time loop's own state, and the checkpoints that hold it with the components' states.

A checkpoint after a committed step is everything the next step depends on: each
component's serialized state and the loop's own (:class:`LoopState`: the clock, the
predictor, the coupling scheme, the counters and the record of the run so far), encoded
with ``inflatables.wire.codec``. A run continues from one with the results of an
uninterrupted run (``run --resume``, and a node restarted after a failure).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from inflatables.wire import codec
from structure_node.time_integrators import RateMemory

from .clock import StepClock
from .components import RunComponents

__all__ = ["CHECKPOINT_FORMAT", "LoopState", "checkpoint_states", "restore_checkpoint"]

CHECKPOINT_FORMAT = "inflatables.coordinator.state/1"
"""Format of the time loop's own state in a checkpoint (:func:`checkpoint_states`)."""


@dataclass
class LoopState:
    """What the time loop carries from one step to the next.

    Attributes
    ----------
    clock : StepClock (None before the run is configured)
    predictor : the traction predictor (``coordinator.coupling.make_predictor``)
    scheme : the coupling scheme, None for the uniform fluid
    steps, rejected_steps, total_coupling_iterations : int
        Accepted steps, rolled back attempts, coupling iterations of the accepted steps.
    estimate : LocalErrorEstimate
        The committed history the steps' local error estimates read
        (``coordinator.run.adaptive``).
    rate_memory : RateMemory
        What the time scheme keeps of the target volume's rate: the last accepted step (0:
        none yet), and generalized-alpha's Newmark rate and pseudo-acceleration.
    volume, target_volume : float
        Of the last accepted state.
    rejections, restarts, warnings, adaptations : list of dict
        The run's record so far (``RunSummary``).
    """

    clock: StepClock | None = None
    predictor: Any = None
    scheme: Any = None
    steps: int = 0
    rejected_steps: int = 0
    total_coupling_iterations: int = 0
    rate_memory: RateMemory = field(default_factory=RateMemory)
    estimate: Any = None
    volume: float = math.nan
    target_volume: float = math.nan
    rejections: list[dict] = field(default_factory=list)
    restarts: list[dict] = field(default_factory=list)
    warnings: list[dict] = field(default_factory=list)
    adaptations: list[dict] = field(default_factory=list)


def checkpoint_states(components: RunComponents, state: LoopState) -> dict[str, bytes]:
    """The serialized states after a committed step: the components' and the loop's own
    ("coordinator": everything the next step depends on, ``inflatables.wire.codec``)."""
    states = {"structure": components.structure.serialize_state()}
    if components.fluid is not None:
        states["fluid"] = components.fluid.serialize_state()
    own = {"steps": state.steps, "rejected_steps": state.rejected_steps,
           "total_coupling_iterations": state.total_coupling_iterations,
           "rejections": state.rejections, "previous_dt": state.rate_memory.previous_dt,
           "volume_rate": [state.rate_memory.rate, state.rate_memory.acceleration],
           "estimate": state.estimate.state(),
           "volume": state.volume, "target_volume": state.target_volume,
           "clock": state.clock.state(), "predictor": state.predictor.state(),
           "scheme": state.scheme.state() if components.fluid is not None else {},
           "restarts": state.restarts, "warnings": state.warnings,
           "adaptations": state.adaptations}
    states["coordinator"] = codec.encode({"format": CHECKPOINT_FORMAT, **own})
    return states


def restore_checkpoint(checkpoint: dict, components: RunComponents, state: LoopState) -> None:
    """Continue from ``checkpoint`` {"step", "time", "states"} (:func:`checkpoint_states`):
    the components' states and the loop's own.

    Raises
    ------
    ValueError
        A checkpoint without the loop's state (written by an older version), or of
        another format; nothing is restored then.
    """
    states = checkpoint["states"]
    if "coordinator" not in states:
        raise ValueError(f"the checkpoint of step {checkpoint['step']} has no coordinator "
                         "state (written by an older version): it cannot be resumed")
    own = codec.decode(states["coordinator"])
    if own.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"the checkpoint of step {checkpoint['step']} has the format "
                         f"{own.get('format')!r}, not {CHECKPOINT_FORMAT!r}")
    components.structure.deserialize_state(states["structure"])
    if components.fluid is not None:
        components.fluid.deserialize_state(states["fluid"])
        state.scheme.restore(own["scheme"])
    state.steps, state.rejected_steps = int(own["steps"]), int(own["rejected_steps"])
    state.total_coupling_iterations = int(own["total_coupling_iterations"])
    state.rejections = [dict(entry) for entry in own["rejections"]]
    rate, acceleration = own.get("volume_rate", (0.0, 0.0))  # none before generalized-alpha
    state.rate_memory = RateMemory(float(own["previous_dt"]), float(rate), float(acceleration))
    state.volume, state.target_volume = float(own["volume"]), float(own["target_volume"])
    state.clock.restore(own["clock"])
    if "estimate" in own:  # none before the error estimate
        state.estimate.restore(own["estimate"])
    state.predictor.restore(own["predictor"])
    state.restarts = [dict(entry) for entry in own["restarts"]]
    state.warnings = [dict(entry) for entry in own["warnings"]]
    state.adaptations = [dict(entry) for entry in own["adaptations"]]

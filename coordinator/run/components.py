"""The two components of a run and their life cycle, as the time loop drives it.

The structure and (unless the fluid is ``uniform``) the fluid are FMU-style components
(docs/design.md#components): in-process objects or ``RemoteComponent`` proxies of node
processes, the same calls either way. :class:`RunComponents` instantiates them with the
scene's sections and checks the capabilities the coupling needs, replaces one whose node
failed, and terminates every instantiated one however the run ends.
"""

from __future__ import annotations

import logging
from typing import Any, Protocol

from coordinator.coupling import CoupledComponents
from inflatables.wire import codec
from inflatables.wire.codec import NodeDied, NodeTimeout, NodeUnavailable

from .summary import RunSummary

__all__ = ["NODE_FAILURES", "Component", "Recorder", "RunComponents"]

_log = logging.getLogger(__name__)

NODE_FAILURES = (NodeDied, NodeTimeout, NodeUnavailable)
"""A node that died or stopped answering: the time loop restarts it (``restart``)."""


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
    """What run_coupled writes to (``coordinator.run.results`` implements it)."""

    def record_initial(self, init: dict, caps: dict) -> None: ...
    def record_step(self, step: dict) -> None: ...
    def record_checkpoint(self, step_index: int, time: float, states: dict) -> None: ...
    def close(self, summary: RunSummary) -> None: ...


class RunComponents:
    """The structure and the fluid (None: the uniform fluid, no coupling iteration) of a run.

    Attributes
    ----------
    structure, fluid : the components (``replace`` swaps one whose node failed).
    fluid_rolls_back : bool
        The fluid has a state that the coupling rolls back (it is not stateless).
    """

    def __init__(self, structure: Component, fluid: Component | None) -> None:
        self.structure = structure
        self.fluid = fluid
        self.structure_instantiated = False
        self.fluid_instantiated = False
        self.fluid_rolls_back = False

    def instantiate(self, scene: Any) -> dict:
        """Instantiate both components with their sections of ``scene``; their capabilities.

        Raises
        ------
        ValueError
            A structure that cannot roll back (``can_get_set_state`` False) coupled to a
            fluid, or a fluid that can neither roll back nor declares itself stateless.
        """
        self.structure_instantiated = True
        caps = {
            "structure": self.structure.instantiate(_structure_config(scene))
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

    def start(self, scene: Any, restart: Any, max_restarts: int,
              restarts: list[dict]) -> tuple[dict, dict]:
        """Instantiate and initialize both components (:meth:`instantiate`); a node that
        dies meanwhile (its start included: a kill during its warm-up) is replaced through
        ``restart(name)`` and both are started again, as long as
        ``restarts`` (the run's restarts so far, appended to here: time 0, step 0, node,
        cause) holds fewer than ``max_restarts``. Returns the capabilities and the
        structure's initial state.

        Raises
        ------
        NodeDied, NodeUnavailable
            Without ``restart``, or when no component's node is unreachable.
        NodeTimeout
            A call of the start not answered within the call timeout: not a restart, as
            the node is most likely slow rather than hung (a fine mesh, a small
            ``--call-timeout``), which the message of the CLI says.
        RuntimeError
            A failure after ``max_restarts`` restarts, naming the node and the limit.
        """
        while True:
            try:
                caps = self.instantiate(scene)
                init = self.structure.initialize(0.0)
                if self.fluid is not None:
                    self.fluid.initialize(0.0)
                return caps, init
            except (NodeDied, NodeUnavailable) as failure:
                failed = self.unreachable()
                if restart is None or not failed:
                    raise
                if len(restarts) >= max_restarts:
                    raise RuntimeError(
                        f"the {' and '.join(failed)} node failed during the start after "
                        f"{len(restarts)} restart(s) (run.max_restarts = {max_restarts}): "
                        f"{failure}") from failure
                for name in failed:
                    _log.warning("restarting the %s node during the start: %s", name, failure)
                    setattr(self, name, restart(name))
                    restarts.append({"time": 0.0, "step": 0, "node": name,
                                     "cause": str(failure).splitlines()[0]})

    def coupled(self, traction_shape: tuple[int, int]) -> CoupledComponents:
        """The components as the coupling scheme drives them."""
        return CoupledComponents(self.structure, self.fluid, self.fluid_rolls_back,
                                 traction_shape)

    def unreachable(self) -> list[str]:
        """The names of the components whose proxy lost its node (``unreachable``)."""
        return [name for name, component in (("structure", self.structure),
                                             ("fluid", self.fluid))
                if component is not None and getattr(component, "unreachable", False)]

    def replace(self, name: str, component: Component, scene: Any) -> None:
        """Put a new component in the place of ``name``'s, instantiated and initialized."""
        if name == "structure":
            self.structure = component
            component.instantiate(_structure_config(scene))
        else:
            self.fluid = component
            component.instantiate({"fluid": dict(scene["fluid"])})
        component.initialize(0.0)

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

    def peak_memory(self) -> dict[str, int]:
        """RunSummary.peak_memory: this process's, and each node's last report."""
        peaks = {"coordinator": codec.peak_memory()}
        for name, component in (("structure", self.structure), ("fluid", self.fluid)):
            reported = getattr(component, "peak_memory", None)
            if isinstance(reported, int):
                peaks[name] = reported
        return peaks


def _structure_config(scene: Any) -> dict:
    """The structure component's sections of ``scene``: geometry, structure and contact."""
    return {name: dict(scene[name]) for name in ("geometry", "structure", "contact")}

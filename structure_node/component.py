"""FMU-style structure component (docs/design.md#components): the in-process API.

    s = StructureComponent()
    caps = s.instantiate({"geometry": {...}, "structure": {...}})
    init = s.initialize(0.0)
    out = s.do_step(t, dt, {"traction": T, "target_volume": v})
    token = s.get_state(); s.set_state(token)
    b = s.serialize_state(); s.deserialize_state(b)
    s.terminate()

Interface convention (docs/design.md#interface-transfer): with
k = structure.interface_points (default 1) the P1 interface handed to the fluid has
n_nodes = k * elements + 1 points, hinge to hinge in the order of s: the points at
element coordinates xi = j/k, j = 0..k-1, of every element, then the last element end
point (k = 1: the element end points). X and U are the Hermite curve x_{n+1} and
(x_{n+1} - x_n)/dt evaluated at those points, ``panel_flux`` the exact swept-area rate
of the membrane between consecutive points; the traction input is given at the same
points, piecewise linear along the fluid's polygon, and its load is the power conjugate
of what the fluid sees (``structure_node.transfer``). The ``dofs`` output is always the
Hermite dofs [x, y, Dx_x, Dx_y] of the element end points, shape (elements + 1, 4),
whatever k (equal to n_nodes only for k = 1); ``s`` is the reference parameter of the
interface points, (n_nodes,).
On "discard" the state is unchanged, so a caller can retry with a smaller dt. Invalid
configuration or inputs raise ValueError naming the key or argument. The configuration is
checked once, in ``instantiate`` (the sections arrive as plain dicts over the wire): the
solver below it gets the typed sections.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping
from numbers import Real
from typing import Any, NamedTuple, TypeVar

import numpy as np

from inflatables.contract import Status
from inflatables.settings import SettingError, build, declarations
from structure_node.config import GeometrySettings, StructureSettings, contact_settings
from structure_node.geometry import reference_curve
from structure_node.solver import NewtonResult, StructureSolver, StructureState

__all__ = ["StructureComponent"]

_STATE_FORMAT = "inflatables.structure.state/2"
_TIME_TOLERANCE = 1e-9


class StructureComponent:
    """Hermite-FE membrane with the volume constraint, as a co-simulation component."""

    def __init__(self) -> None:
        self._solver: StructureSolver | None = None
        self._state: StructureState | None = None
        self._last_step: _Step | None = None

    # -- life cycle ------------------------------------------------------------------

    def instantiate(self, config: dict) -> dict:
        """Build from the scene sections {"geometry": {...}, "structure": {...}} and,
        optionally, "contact": {...} (``structure_node.config.contact_settings``).

        Returns the capabilities {"can_get_set_state": True, "n_nodes", "model"}; n_nodes
        is the number of interface points, k * elements + 1.
        """
        if not isinstance(config, dict):
            raise ValueError(f"config: expected a dict with sections geometry, structure; "
                             f"got {type(config).__name__}")
        unknown = sorted(set(config) - {"geometry", "structure", "contact"})
        if unknown:
            raise ValueError(f"config: unknown section(s) {', '.join(map(repr, unknown))}; "
                             "accepted: geometry, structure, contact")
        geometry = _section(GeometrySettings, "geometry", config.get("geometry"))
        structure = _section(StructureSettings, "structure", config.get("structure"))
        contact = contact_settings(config.get("contact"))
        self._solver = StructureSolver(reference_curve(geometry), structure, contact)
        self._state = self._last_step = None
        return {"can_get_set_state": True, "n_nodes": self._solver.mesh.n_interface,
                "model": structure.model}

    def initialize(self, t0: float) -> dict:
        """Start at rest on the reference curve at time t0.

        Returns X, U (zeros) (n_nodes, 2) at the interface points, volume (discrete area
        of the initial Hermite curve + inlet), hinges [lower, upper], s (n_nodes,) the
        interface points' parameters and dofs (elements + 1, 4).
        """
        solver = self._require_solver()
        self._state = solver.initial_state(_finite_real("t0", t0))
        state = self._state
        return {"X": solver.mesh.interface_values(state.dofs),
                "U": solver.mesh.interface_values(state.velocity),
                "panel_flux": np.zeros(solver.mesh.n_interface - 1),
                "volume": solver.volume(state.dofs),
                "hinges": solver.hinges.copy(),
                "s": solver.mesh.interface_parameters.copy(),
                "dofs": self._nodal(state.dofs).copy()}

    def do_step(self, t: float, dt: float, inputs: dict) -> dict:
        """Advance from t to t + dt with inputs {"traction": (n_nodes, 2), "target_volume": v}.

        ``t`` must be the current time of the component. Returns status (``Status.OK`` or
        ``Status.DISCARD``, equal to the strings "ok" and "discard"), message, X, U
        (n_nodes, 2) at the interface points, panel_flux (n_nodes - 1,) the swept-area rate
        of the membrane between consecutive interface points (``structure_node.transfer``),
        pressure, volume, newton_iterations, max_strain (the largest |nu - 1| of the
        membrane) and dofs (elements + 1, 4). On "discard" the outputs describe the
        unchanged current state (its panel fluxes on its own curve, as the step that led
        there is not kept).

        Newton's start: when the last ok step was the same step (the same dt from an
        equal state, as in the coordinator's next coupling iteration after set_state),
        its answer, from which the first Newton step is taken whole (so that the answer
        moves by the linear response to a traction change too small for Newton's test);
        else the solver's own (the state extrapolated). Both converge to Newton's
        tolerance, so the answer depends on the start only below it. A redo with the same
        inputs is not solved again: it returns the same outputs bit for bit, with 0
        iterations. A step that fails from the last answer is solved again from the
        solver's start.
        """
        solver = self._require_state()
        t = _finite_real("t", t)
        dt = _finite_real("dt", dt)
        if dt <= 0.0:
            raise ValueError(f"dt = {dt!r}: expected a finite real number > 0")
        if abs(t - self._state.time) > _TIME_TOLERANCE * max(1.0, abs(t)):
            raise ValueError(f"t = {t!r}: the component is at time {self._state.time!r} "
                             "(restore a state with set_state to step from another time)")
        traction, target_volume = self._check_inputs(inputs)
        before = self._state
        last = self._same_step(before, dt)
        if last is not None and last.has_inputs(traction, target_volume):
            # the same step with the same inputs: its answer, not solved again
            result = NewtonResult(Status.OK, "", last.after.copy(), last.volume, 0, [])
        else:
            start = None if last is None else (last.after.dofs, last.after.pressure)
            result = solver.step(before, dt, traction, target_volume, start)
            if result.status != Status.OK and start is not None:  # as robust as the solver's start
                result = solver.step(before, dt, traction, target_volume)
        if result.status == Status.OK:
            result.state.time = t + dt
            self._state = result.state
            self._last_step = _Step(before, dt, None if traction is None else traction.copy(),
                                    target_volume, result.state, result.volume)
        state = self._state
        if result.status == Status.OK:
            panel_flux = solver.integrator.panel_flux(solver.transfer, before, state, dt)
        else:
            panel_flux = solver.transfer.panel_flux(state.dofs, state.dofs, state.velocity)
        return {"status": result.status, "message": result.message,
                "X": solver.mesh.interface_values(state.dofs),
                "U": solver.mesh.interface_values(state.velocity),
                "panel_flux": panel_flux,
                "pressure": float(state.pressure),
                "volume": (result.volume if result.status == Status.OK
                           else solver.volume(state.dofs)),
                "newton_iterations": int(result.newton_iterations),
                "max_strain": solver.max_strain(state.dofs),
                "dofs": self._nodal(state.dofs).copy()}

    def _same_step(self, before: StructureState, dt: float) -> _Step | None:
        """The last ok step if it was the same step as this one: the same dt from a state
        equal to ``before`` bit for bit (e.g. the coordinator's previous coupling
        iteration, rolled back with set_state); else None."""
        last = self._last_step
        if last is None or dt != last.dt or not before.same_as(last.before):
            return None
        return last

    def get_state(self) -> StructureState:
        """Checkpoint: a deep copy of the state (dofs, velocity, time, pressure and the
        state one step back, for BDF2)."""
        self._require_state()
        return self._state.copy()

    def set_state(self, token: StructureState) -> None:
        """Roll back to a checkpoint from `get_state` (copied, the token stays valid)."""
        solver = self._require_solver()
        if not isinstance(token, StructureState):
            raise ValueError(f"token: expected a state from get_state, got "
                             f"{type(token).__name__}")
        self._state = self._checked_state(solver, token.copy())

    def serialize_state(self) -> bytes:
        """The state as bytes (numpy .npz, no pickle)."""
        state = self.get_state()
        buffer = io.BytesIO()
        np.savez(buffer, format=np.array(_STATE_FORMAT), dofs=state.dofs,
                 velocity=state.velocity, time=np.array(state.time),
                 pressure=np.array(state.pressure), previous_dofs=state.previous_dofs,
                 previous_velocity=state.previous_velocity,
                 previous_dt=np.array(state.previous_dt), acceleration=state.acceleration,
                 true_acceleration=state.true_acceleration,
                 panel_rate=_or_empty(state.panel_rate),
                 panel_acceleration=_or_empty(state.panel_acceleration))
        return buffer.getvalue()

    def deserialize_state(self, data: bytes) -> None:
        """Restore a state written by `serialize_state`."""
        solver = self._require_solver()
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as archive:
                if str(archive["format"]) != _STATE_FORMAT:
                    raise ValueError(f"unknown format {str(archive['format'])!r}")
                state = StructureState(archive["dofs"].astype(float),
                                       archive["velocity"].astype(float),
                                       float(archive["time"]), float(archive["pressure"]),
                                       archive["previous_dofs"].astype(float),
                                       archive["previous_velocity"].astype(float),
                                       float(archive["previous_dt"]),
                                       *_generalized_alpha_fields(archive))
        except (OSError, KeyError, ValueError, TypeError) as error:
            raise ValueError(f"data: not a serialized structure state ({error})") from error
        self._state = self._checked_state(solver, state)

    def terminate(self) -> None:
        """Release the solver and the state."""
        self._solver = None
        self._state = None

    # -- helpers ---------------------------------------------------------------------

    def _require_solver(self) -> StructureSolver:
        if self._solver is None:
            raise RuntimeError("StructureComponent: call instantiate first")
        return self._solver

    def _require_state(self) -> StructureSolver:
        solver = self._require_solver()
        if self._state is None:
            raise RuntimeError("StructureComponent: call initialize first")
        return solver

    @staticmethod
    def _nodal(vector: np.ndarray) -> np.ndarray:
        return vector.reshape(-1, 4)

    @staticmethod
    def _checked_state(solver: StructureSolver, state: StructureState) -> StructureState:
        n = solver.mesh.n_dofs
        arrays = (state.dofs, state.velocity, state.previous_dofs, state.previous_velocity)
        if any(array.shape != (n,) for array in arrays):
            raise ValueError(f"state: expected dofs and velocities of shape ({n},), got "
                             f"{[array.shape for array in arrays]}")
        if not (all(np.isfinite(array).all() for array in arrays)
                and math.isfinite(state.time) and math.isfinite(state.pressure)
                and math.isfinite(state.previous_dt) and state.previous_dt >= 0.0):
            raise ValueError("state: non-finite values (or a negative previous step)")
        return state

    def _check_inputs(self, inputs: dict) -> tuple[np.ndarray | None, float]:
        if not isinstance(inputs, dict):
            raise ValueError("inputs: expected a dict with keys traction, target_volume")
        unknown = sorted(set(inputs) - {"traction", "target_volume"})
        if unknown:
            raise ValueError(f"inputs: unknown key(s) {', '.join(map(repr, unknown))}; "
                             "accepted: traction, target_volume")
        if "target_volume" not in inputs:
            raise ValueError("inputs: missing key 'target_volume'")
        target_volume = _finite_real("target_volume", inputs["target_volume"])
        if target_volume <= 0.0:
            raise ValueError(f"target_volume = {target_volume!r}: expected a finite real "
                             "number > 0")
        n_nodes = self._solver.mesh.n_interface
        if "traction" not in inputs:
            return None, target_volume
        try:
            traction = np.asarray(inputs["traction"])
        except (TypeError, ValueError) as error:
            raise ValueError(f"traction: expected a float array of shape ({n_nodes}, 2) "
                             f"({error})") from error
        if traction.dtype.kind not in "fiu":  # complex, bool, strings, objects
            raise ValueError(f"traction: expected a float array of shape ({n_nodes}, 2), got "
                             f"dtype {traction.dtype}")
        traction = traction.astype(float, copy=False)
        if traction.shape != (n_nodes, 2):
            raise ValueError(f"traction: expected shape ({n_nodes}, 2), got {traction.shape}")
        if not np.isfinite(traction).all():
            raise ValueError("traction: contains non-finite values (NaN or inf)")
        return traction, target_volume


class _Step(NamedTuple):
    """An ok step: from ``before`` by ``dt`` with the inputs, to ``after`` (enclosing
    ``volume``)."""

    before: StructureState
    dt: float
    traction: np.ndarray | None
    target_volume: float
    after: StructureState
    volume: float

    def has_inputs(self, traction: np.ndarray | None, target_volume: float) -> bool:
        """Whether the step had these inputs, bit for bit. The solver treats an all-zero
        traction as None; the step keeps the traction as given, so None matches only
        None."""
        if target_volume != self.target_volume:
            return False
        if traction is None or self.traction is None:
            return traction is self.traction
        return np.array_equal(traction, self.traction)


Section = TypeVar("Section", GeometrySettings, StructureSettings)


def _section(cls: type[Section], name: str, given: Mapping[str, Any] | None) -> Section:
    """The section ``name`` of the configuration, typed and checked once (``build``); an
    unknown key is refused with the keys the component accepts (SettingError)."""
    if isinstance(given, Mapping):
        unknown = sorted(set(given) - set(declarations(cls)))
        if unknown:
            raise SettingError(f"{name}: unknown key(s) {', '.join(map(repr, unknown))}; "
                               f"accepted keys: {', '.join(sorted(declarations(cls)))}")
    return build(cls, name, given)


def _finite_real(name: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value):
        raise ValueError(f"{name} = {value!r}: expected a finite real number")
    return float(value)


def _or_empty(array: np.ndarray | None) -> np.ndarray:
    return np.empty(0) if array is None else array


def _generalized_alpha_fields(archive) -> tuple:
    """The generalized-alpha part of a serialized state (zeros and None in a state written
    before the scheme existed, or before its first step)."""
    if "acceleration" not in archive.files:
        return ()
    panels = [archive[name].astype(float) for name in ("panel_rate", "panel_acceleration")]
    return (archive["acceleration"].astype(float), archive["true_acceleration"].astype(float),
            *[None if array.size == 0 else array for array in panels])

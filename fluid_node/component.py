"""FMU-style fluid component (docs/design.md#components): a stateless wrapper around a fluid model.

The fluid is quasi-steady: its traction depends only on the current interface and
inflow, so the component has no time-dependent state.

Statuses of ``do_step`` (:class:`inflatables.contract.Status`, after FMI 3.0,
docs/design.md#components); ``do_step`` never raises:

- ``Status.OK``: the traction is finite and belongs to the inputs;
- ``Status.DISCARD``: the inputs of this step cannot be solved, but a smaller time step
  can cure it: the model raised ValueError (an invalid, clockwise or
  self-intersecting interface polygon, non-finite X or U, an incompatible boundary
  flux, a singular or non-finite boundary-element solve; the built-in models raise
  :class:`fluid_node.models.StepRejected`), or the traction is not finite. The
  coordinator rejects the step and retries it;
- ``Status.ERROR``: anything else, which no step size cures: inputs that break the
  contract (missing keys, arrays that are not (n, 2) or differ in shape, a
  non-numeric or non-finite flux, a traction of the wrong shape) or an unexpected exception in
  the model (a bug). The coordinator stops.

The reason is in ``"message"``; on a discard and an error the traction is zero. ``get_state`` and
``serialize_state`` still exist (the master checkpoints every component) and
return the model name, which ``set_state`` checks.
"""

from __future__ import annotations

import inspect
import json
from typing import Any

import numpy as np

from inflatables.contract import Status

from . import DEFAULT_MODEL, load_model

__all__ = ["FluidComponent"]


class FluidComponent:
    """Fluid node component: ``do_step`` maps the interface (X, U) and flux to traction."""

    def __init__(self) -> None:
        self._model = None
        self._name: str | None = None

    def instantiate(self, config: dict[str, Any]) -> dict[str, Any]:
        """Build the model from ``config["fluid"]`` (a scene section; key ``model`` selects it)."""
        if not isinstance(config, dict) or not isinstance(config.get("fluid", {}), dict):
            raise ValueError("fluid component config must be {'fluid': {...}}")
        fluid = dict(config.get("fluid", {}))
        name = fluid.pop("model", DEFAULT_MODEL)
        self._model = load_model(name, fluid)
        self._name = name
        if hasattr(self._model, "reuse_factors"):
            # successive solves reuse the LU factors of an earlier one (refined to
            # round-off); the factors' wall is the component's state (serialize_state)
            self._model.reuse_factors()
        # a plugin written against solve(X, U, inflow) is served without the panel fluxes
        self._takes_panel_flux = "panel_flux" in inspect.signature(self._model.solve).parameters
        # quasi-steady models: the traction depends on the interface alone, so the
        # coupling never needs to roll the fluid back
        return {"can_get_set_state": True, "stateless": True, "model": name}

    def initialize(self, t0: float) -> dict[str, Any]:
        """Nothing to initialise: returns an empty dict."""
        self._require()
        return {}

    def do_step(self, t: float, dt: float, inputs: dict[str, Any]) -> dict[str, Any]:
        """Traction for ``inputs`` = {"X", "U", "flux"} (and optionally "panel_flux", the
        membrane's flux between consecutive nodes) at the end of the step.

        Returns ``{"status", "message", "traction", "diagnostics"}``: status ``Status.OK``
        with an empty message, or ``Status.DISCARD`` / ``Status.ERROR`` with the reason
        and a zero traction (module docstring). Never raises.
        """
        model = self._require()
        try:
            X, U, flux, panel_flux = self._inputs(inputs)
        except (TypeError, ValueError) as error:
            return self._failed(Status.ERROR, f"bad do_step inputs: {error}", inputs)
        wanted = self._takes_panel_flux and panel_flux is not None
        extra = {"panel_flux": panel_flux} if wanted else {}
        try:
            traction = model.solve(X, U, {"flux": flux}, **extra)
        except (ValueError, np.linalg.LinAlgError) as error:
            return self._failed(Status.DISCARD, str(error), inputs)
        except Exception as error:  # a bug in the model: fatal, but reported, not raised
            return self._failed(Status.ERROR, f"unexpected {type(error).__name__}: {error}", inputs)
        try:
            traction = np.asarray(traction, dtype=np.float64)
            diagnostics = {key: float(value)
                           for key, value in getattr(model, "last_diagnostics", {}).items()}
        except (TypeError, ValueError) as error:
            return self._failed(Status.ERROR, f"model output is not numeric: {error}", inputs)
        if traction.shape != X.shape:
            return self._failed(
                Status.ERROR, f"traction has shape {traction.shape}, expected {X.shape}", inputs
            )
        if not np.isfinite(traction).all():
            return self._failed(Status.DISCARD, "non-finite traction", inputs)
        return {"status": Status.OK, "message": "", "traction": traction,
                "diagnostics": diagnostics}

    def flow_field(self, inputs: dict[str, Any]) -> dict[str, Any]:
        """Velocity and pressure inside the enclosure (docs/design.md#interior-flow).

        ``inputs`` are those of :meth:`do_step` ({"X", "U", "flux"}, optionally
        "panel_flux", checked the same way) plus "points" (m, 2). Returns
        ``{"velocity": (m, 2), "pressure": (m,), "traction": (n, 2), "diagnostics"}``
        (the model's :meth:`~fluid_node.models.FluidModel.interior`; NaN at points that
        are not inside), the traction being what ``do_step`` would return.

        Unlike ``do_step`` this is a query, not a step: it raises ValueError for bad
        inputs, for data the model rejects, and for a model without a flow field (the
        uniform pressure, or a plugin without ``interior``).
        """
        model = self._require()
        X, U, flux, panel_flux = self._inputs(inputs)
        if "points" not in inputs:
            raise ValueError("missing key 'points' (the evaluation points, (m, 2))")
        interior = getattr(model, "interior", None)
        if interior is None:
            raise ValueError(f"fluid model {self._name!r} offers no flow field (no interior "
                             "method)")
        extra = {"panel_flux": panel_flux} if self._takes_panel_flux and panel_flux is not None \
            else {}
        field = interior(X, U, {"flux": flux}, inputs["points"], **extra)
        diagnostics = {key: float(value)
                       for key, value in getattr(model, "last_diagnostics", {}).items()}
        return {**{key: np.asarray(value, dtype=np.float64) for key, value in field.items()},
                "diagnostics": diagnostics}

    @staticmethod
    def _inputs(inputs: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, float, Any]:
        """X, U, flux, panel_flux (None when absent) from ``inputs``; TypeError/ValueError
        naming what breaks the contract."""
        if not isinstance(inputs, dict):
            raise TypeError(f"inputs must be a dict with keys X, U, flux, got {type(inputs)}")
        missing = [key for key in ("X", "U", "flux") if key not in inputs]
        if missing:
            raise ValueError(f"missing key(s) {missing} (expected X, U, flux)")
        X = _real_array("X", inputs["X"])
        U = _real_array("U", inputs["U"])
        if X.ndim != 2 or X.shape[1] != 2 or U.shape != X.shape:
            raise ValueError(f"X and U must have the same shape (n, 2), got {X.shape}, {U.shape}")
        flux = inputs["flux"]
        if isinstance(flux, bool | np.bool_ | complex | np.complexfloating) or not isinstance(
            flux, (int, float, np.number)
        ):
            raise TypeError(f"'flux' must be a number, got {flux!r}")
        if not np.isfinite(flux):
            raise ValueError(f"'flux' must be finite, got {flux!r}")
        panel_flux = inputs.get("panel_flux")
        if panel_flux is not None:
            panel_flux = _real_array("panel_flux", panel_flux)
            if panel_flux.shape != (len(X) - 1,):
                raise ValueError(f"'panel_flux' must have shape ({len(X) - 1},) (one value "
                                 f"per wall panel), got {panel_flux.shape}")
        return X, U, float(flux), panel_flux

    def _failed(self, status: Status, reason: str, inputs: Any) -> dict[str, Any]:
        try:
            shape = np.shape(inputs.get("X", ())) if isinstance(inputs, dict) else ()
        except ValueError:  # ragged
            shape = ()
        return {
            "status": status,
            "message": f"fluid model {self._name!r}: {reason}",
            "traction": np.zeros(shape if len(shape) == 2 else (0, 2)),
            "diagnostics": {},
        }

    def get_state(self) -> dict[str, Any]:
        """Checkpoint token (the fluid is stateless: only the model name)."""
        return {"model": self._name}

    def set_state(self, token: dict[str, Any]) -> None:
        """Roll back to ``token`` (a no-op apart from checking the model name)."""
        if not isinstance(token, dict) or token.get("model") != self._name:
            raise ValueError(f"fluid state token {token!r} does not belong to model {self._name!r}")

    def serialize_state(self) -> bytes:
        """The state token as bytes, with the wall whose LU factors the model reuses
        (``FluidModel.factors_anchor``), so that a run continued from it repeats the
        uninterrupted one bit for bit (JSON: floats round-trip exactly)."""
        model = self._require()
        anchor = getattr(model, "factors_anchor", lambda: None)()
        return json.dumps({**self.get_state(),
                           "factors_anchor": None if anchor is None else anchor.tolist()}).encode()

    def deserialize_state(self, data: bytes) -> None:
        """Restore from :meth:`serialize_state` bytes (the reused factors re-made)."""
        try:
            token = json.loads(bytes(data).decode())
        except (UnicodeDecodeError, json.JSONDecodeError) as error:
            raise ValueError(f"fluid state bytes are not a fluid state: {error}") from None
        if not isinstance(token, dict):
            raise ValueError(f"fluid state bytes are not a fluid state: {token!r}")
        anchor = token.pop("factors_anchor", None)
        self.set_state(token)
        if hasattr(self._model, "restore_factors"):
            self._model.restore_factors(anchor)

    def terminate(self) -> None:
        """Release the model."""
        self._model = None

    def _require(self):
        if self._model is None:
            raise RuntimeError("FluidComponent: call instantiate() first")
        return self._model


def _real_array(name: str, value: Any) -> np.ndarray:
    """``value`` as a float64 array; TypeError unless it holds real numbers (float, int)."""
    array = np.asarray(value)
    if array.dtype.kind not in "fiu":
        raise TypeError(f"'{name}' must hold real numbers, got an array of dtype {array.dtype}")
    return array.astype(np.float64, copy=False)


"""FMU-style fluid component (DESIGN 3.3): a stateless wrapper around a fluid model.

The fluid is quasi-steady: its traction depends only on the current interface and
inflow, so the component has no time-dependent state. ``get_state`` and
``serialize_state`` still exist (the master checkpoints every component) and
return the model name, which ``set_state`` checks.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from . import load_model

__all__ = ["FluidComponent"]

DEFAULT_MODEL = "stokes"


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
        # quasi-steady models: the traction depends on the interface alone, so the
        # coupling never needs to roll the fluid back
        return {"can_get_set_state": True, "stateless": True, "model": name}

    def initialize(self, t0: float) -> dict[str, Any]:
        """Nothing to initialise: returns an empty dict."""
        self._require()
        return {}

    def do_step(self, t: float, dt: float, inputs: dict[str, Any]) -> dict[str, Any]:
        """Traction for ``inputs`` = {"X", "U", "flux"} at the end of the step.

        Returns ``{"status": "ok", "message": "", "traction", "diagnostics"}``, or
        status ``"error"`` with the reason (bad geometry, incompatible flux, ...) and
        a zero traction.
        """
        model = self._require()
        try:
            traction = model.solve(inputs["X"], inputs["U"], {"flux": inputs["flux"]})
        except (ValueError, KeyError, np.linalg.LinAlgError) as error:
            shape = np.shape(inputs.get("X", np.zeros((0, 2))))
            return {
                "status": "error",
                "message": f"fluid model {self._name!r}: {error}",
                "traction": np.zeros(shape if len(shape) == 2 else (0, 2)),
                "diagnostics": {},
            }
        return {
            "status": "ok",
            "message": "",
            "traction": traction,
            "diagnostics": {key: float(value) for key, value in model.last_diagnostics.items()},
        }

    def get_state(self) -> dict[str, Any]:
        """Checkpoint token (the fluid is stateless: only the model name)."""
        return {"model": self._name}

    def set_state(self, token: dict[str, Any]) -> None:
        """Roll back to ``token`` (a no-op apart from checking the model name)."""
        if not isinstance(token, dict) or token.get("model") != self._name:
            raise ValueError(f"fluid state token {token!r} does not belong to model {self._name!r}")

    def serialize_state(self) -> bytes:
        """The state token as bytes."""
        return json.dumps(self.get_state()).encode()

    def deserialize_state(self, data: bytes) -> None:
        """Restore from :meth:`serialize_state` bytes."""
        try:
            token = json.loads(bytes(data).decode())
        except (UnicodeDecodeError, json.JSONDecodeError) as error:
            raise ValueError(f"fluid state bytes are not a fluid state: {error}") from None
        self.set_state(token)

    def terminate(self) -> None:
        """Release the model."""
        self._model = None

    def _require(self):
        if self._model is None:
            raise RuntimeError("FluidComponent: call instantiate() first")
        return self._model

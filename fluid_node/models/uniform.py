"""The uniform pressure: no fluid to solve for (paper 3.1)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from .checks import nodal_array
from .settings import UniformSettings

__all__ = ["UniformPressure", "NO_FLOW_FIELD"]

NO_FLOW_FIELD = ("the fluid model 'uniform' has no flow field (a uniform pressure, the "
                 "structure's volume multiplier); use 'potential' or 'stokes'")


class UniformPressure:
    """No traction at all: the pressure is the structure's volume multiplier (paper 3.1).

    No boundary-element system and no keys (``UniformSettings``); the interface of the
    fluid models (:class:`fluid_node.models.base.FluidModel`) without its inlet.
    """

    name: ClassVar[str] = "uniform"
    Settings: ClassVar[type[UniformSettings]] = UniformSettings

    def __init__(self, settings: UniformSettings | None = None, /) -> None:
        self.settings = UniformSettings() if settings is None else settings
        self.last_diagnostics: dict[str, float] = {}

    def solve(self, X: np.ndarray, U: np.ndarray, inflow: dict[str, Any],
              panel_flux: np.ndarray | None = None) -> np.ndarray:
        """Zero traction (n, 2); only the shapes are checked."""
        X = nodal_array(X, "X")
        nodal_array(U, "U", X.shape)
        self.last_diagnostics = {"flux_mismatch": float("nan")}
        return np.zeros_like(X)

    def traction_on_closed_contour(self, P: np.ndarray, V: np.ndarray) -> np.ndarray:
        """Zero traction (n, 2)."""
        return self.solve(P, V, {"flux": 0.0})

    def interior(self, X: np.ndarray, U: np.ndarray, inflow: dict[str, Any], points: np.ndarray,
                 panel_flux: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Raises ValueError: the uniform pressure has no flow field."""
        raise ValueError(NO_FLOW_FIELD)

    def interior_on_closed_contour(self, P: np.ndarray, V: np.ndarray,
                                   points: np.ndarray) -> dict[str, np.ndarray]:
        """Raises ValueError: the uniform pressure has no flow field."""
        raise ValueError(NO_FLOW_FIELD)

"""What a committed step leaves behind: its row of the results, its progress report, and
the warnings of a run that leaves the models' validity.

The row (:func:`step_record`) holds the step fields of the results layout
(``coordinator.run.results.layout``), among them what the fluid was given for the step:
X, U, the flux and the panel fluxes of the committed interface.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from coordinator.coupling import StepResult

from .stepping import StepInputs

__all__ = ["STRETCH_LEFT", "progress_report", "step_record", "stretch_left_band", "stretch_needed"]


def step_record(step: int, time: float, inputs: StepInputs, attempt: StepResult,
                rejected: int, wall_time: float, n_nodes: int,
                errors: tuple[float, float]) -> dict[str, Any]:
    """The results row of committed step number ``step``, which reached ``time``.

    ``rejected``: attempts of the step rolled back before it; ``wall_time``: seconds it
    took; ``n_nodes``: interface nodes (a structure that gives no panel fluxes records
    n_nodes - 1 NaN); ``errors``: the step's local error estimates of the shape and the
    pressure (``coordinator.run.adaptive``).
    """
    out = attempt.structure_out
    diagnostics = attempt.fluid_diagnostics or {}
    panel_flux = out.get("panel_flux")
    return {
        "step": step,
        "time": time,
        "dt": inputs.dt,
        "X": out["X"],
        "U": out["U"],
        "traction": attempt.traction,
        "pressure": float(out["pressure"]),
        "volume": float(out["volume"]),
        "target_volume": inputs.target_volume,
        "coupling_iterations": attempt.coupling_iterations,
        "newton_iterations": attempt.newton_iterations,
        "residual": attempt.residual,
        "rejected": rejected,
        "wall_time": wall_time,
        "dofs": out["dofs"],
        "flux_mismatch": float(diagnostics.get("flux_mismatch", math.nan)),
        "flux": inputs.flux,
        "panel_flux": np.full(n_nodes - 1, math.nan) if panel_flux is None else panel_flux,
        "error_shape": errors[0],
        "error_pressure": errors[1],
    }


def progress_report(record: dict[str, Any], t_end: float) -> dict[str, Any]:
    """The time loop's ``progress`` call of a committed step (its results row ``record``):
    {time, dt, t_end, coupling_iterations, volume_error, step, rejected} (rejected: the
    attempts of the step rolled back before it)."""
    target_volume = record["target_volume"]
    return {
        "time": record["time"],
        "dt": record["dt"],
        "t_end": t_end,
        "coupling_iterations": record["coupling_iterations"],
        "volume_error": abs(record["volume"] - target_volume) / abs(target_volume),
        "step": record["step"],
        "rejected": record["rejected"],
    }


def stretch_needed(final_volume: float, required: float, strain_limit: float) -> str:
    """The warning of a final volume that needs a stretch ``1 + required`` beyond the
    small-strain band ``strain_limit``."""
    return (f"inflow.final_volume = {final_volume:.6g} needs a "
            f"membrane stretch of at least {1.0 + required:.4g} (|nu - 1| = "
            f"{required:.3g} > structure.strain_limit = {strain_limit:g}): "
            "outside the small-strain models' validity")


STRETCH_LEFT = "the membrane's stretch left the small-strain band"
"""The start of the warning of :func:`stretch_left_band` (given once per run)."""


def stretch_left_band(strain: float, strain_limit: float, time: float) -> str:
    """The warning of a committed state whose largest stretch ``strain`` = |nu - 1| left
    the band ``strain_limit``."""
    return (f"{STRETCH_LEFT}: |nu - 1| = "
            f"{strain:.4g} > structure.strain_limit = {strain_limit:g} at "
            f"t = {time:.6g}")

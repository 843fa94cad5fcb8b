"""The ``[coupling]`` section: the parts' declarations in one typed section, and the scheme
it builds.

Each part declares its own keys (``SchemeSettings``, ``ConvergenceSettings``,
``AccelerationSettings``, ``PredictorSettings``) and ``coupling.scheme`` is declared here,
where the schemes are registered (:data:`COUPLING_SCHEMES`). :class:`CouplingSettings` is
their union, so a typed section is every part's settings at once: a part's factory
(``make_acceleration``, ``make_predictor``) takes it as its own.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from inflatables.settings import build, setting

from .accelerations import AccelerationSettings, make_acceleration
from .convergence import ConvergenceSettings
from .keys import SECTION
from .parallel import ParallelScheme
from .predictors import PredictorSettings
from .schemes import CouplingScheme, SchemeSettings, SerialScheme

__all__ = ["COUPLING_SCHEMES", "CouplingSettings", "make_scheme"]

COUPLING_SCHEMES: dict[str, type[SerialScheme]] = {
    "serial": SerialScheme,
    "parallel": ParallelScheme,
}
"""Coupling schemes by the name used in ``coupling.scheme``."""


@dataclass(frozen=True)
class _SchemeChoice:
    scheme: str = setting(
        "serial", choices=tuple(COUPLING_SCHEMES),
        doc="coupling scheme: serial (Gauss-Seidel: structure, then fluid) or parallel "
            "(Jacobi: both at once) (coordinator.coupling.COUPLING_SCHEMES)")


@dataclass(frozen=True)
class CouplingSettings(PredictorSettings, AccelerationSettings, ConvergenceSettings,
                       SchemeSettings, _SchemeChoice):
    """The ``[coupling]`` section, typed: every part's keys, in the order scheme,
    max_iterations, tolerance, acceleration, relaxation, reuse, filter, predictor (a
    dataclass takes the fields of its bases from the last base to the first)."""


def make_scheme(coupling: CouplingSettings | Mapping[str, Any]) -> CouplingScheme:
    """Build the coupling scheme named by ``coupling.scheme``, with its criterion and
    acceleration.

    Parameters
    ----------
    coupling : CouplingSettings, or a mapping of the ``[coupling]`` section (checked here:
        missing keys take their defaults).

    Raises
    ------
    ValueError
        For a mapping: an unknown key, name or a value out of range, naming the key.
    """
    settings = (coupling if isinstance(coupling, CouplingSettings)
                else build(CouplingSettings, SECTION, coupling))
    return COUPLING_SCHEMES[settings.scheme](settings.tolerance, settings.max_iterations,
                                             make_acceleration(settings))

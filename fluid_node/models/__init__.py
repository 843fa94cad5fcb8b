"""The built-in fluid models (docs/design.md#models), one a module, on a common base.

- :mod:`~fluid_node.models.settings`: the models' keys as frozen dataclasses (validated
  once, where a mapping enters) and the declarations of a plugin's keys;
- :mod:`~fluid_node.models.checks`: the checks of a step's inputs, :class:`StepRejected`;
- :mod:`~fluid_node.models.linear_algebra`: the dense solve (LAPACK's LU, the reused
  factorization);
- :mod:`~fluid_node.models.inlet`: the closing of the wall by the inlet
  (:func:`inlet_fractions`, :func:`inlet_contour`);
- :mod:`~fluid_node.models.base`: :class:`FluidModel`, the wall closed by the inlet;
- :mod:`~fluid_node.models.uniform`, :mod:`~fluid_node.models.potential`,
  :mod:`~fluid_node.models.stokes`: :class:`UniformPressure`, :class:`PotentialFlow`,
  :class:`StokesFlow`.

Every model maps the wall interface (nodes X, velocities U, hinge to hinge,
counter-clockwise) and the inflow ``{"flux": Q}`` to the traction by the fluid on the wall
at the nodes; a model is built from its settings dataclass or its keys as keywords,
``StokesFlow(viscosity=1e-2)``, or by name from a mapping (:func:`fluid_node.load_model`).
"""

from .base import FluidModel
from .checks import StepRejected
from .inlet import inlet_contour, inlet_fractions
from .potential import PotentialFlow
from .settings import InletSettings, PotentialSettings, StokesSettings, UniformSettings
from .stokes import StokesFlow
from .uniform import UniformPressure

__all__ = [
    "FluidModel",
    "StepRejected",
    "UniformPressure",
    "PotentialFlow",
    "StokesFlow",
    "InletSettings",
    "UniformSettings",
    "PotentialSettings",
    "StokesSettings",
    "inlet_contour",
    "inlet_fractions",
]

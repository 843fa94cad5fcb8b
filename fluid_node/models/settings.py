"""The settings of the fluid models: each key declared once, and validated once.

The built-in models declare their keys as the fields of frozen dataclasses
(:func:`inflatables.settings.setting`): :class:`UniformSettings`,
:class:`PotentialSettings`, :class:`StokesSettings`, which take the keys of the inlet
from :class:`InletSettings` and the fluid's own key from :class:`Density` or
:class:`Viscosity` (a dataclass lists the fields of its bases from the last base to the
first: the fluid's key comes first). A plugin declares its keys in one of three forms
(docs/design.md#plugins): a settings dataclass ``Settings`` (constructed with every key
as a keyword), or, older, a ``settings`` dict of ``Setting`` or a ``defaults`` dict
(constructed with the checked dict). :func:`model_settings` gives the declarations of a
model class whatever its form, :func:`checked_values` the values of a mapping checked
once against them, at the boundary where a mapping enters (the scene, the fluid
component's ``instantiate``: :mod:`fluid_node`); the models read typed attributes and
check nothing again.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

from inflatables.settings import (
    Setting,
    SettingError,
    build,
    check_all,
    declarations,
    permissive,
    setting,
)

__all__ = [
    "INLET_PANELS_MAX",
    "INLET_REFINEMENT_MAX",
    "InletSettings",
    "Density",
    "Viscosity",
    "UniformSettings",
    "PotentialSettings",
    "StokesSettings",
    "KNOWN_SETTINGS",
    "declared_settings",
    "settings_class",
    "settings_from_defaults",
    "model_settings",
    "checked_values",
]

INLET_PANELS_MAX = 4096
"""Largest accepted inlet_panels (a typo guard)."""

INLET_REFINEMENT_MAX = 10
"""Largest accepted inlet_refinement: at 12 the traction's sensitivity to round-off in X
(4e-6 relative) exceeds the coupling tolerance 1e-6 and the coupling stalls; up to 10 it
stays below 1e-6."""


@dataclass(frozen=True)
class InletSettings:
    """The keys of every model that closes the wall with the inlet
    (:class:`fluid_node.models.base.FluidModel`, :mod:`fluid_node.models.inlet`)."""

    inlet_panels: int = setting(
        12, low=2, high=INLET_PANELS_MAX,
        doc="equal panels of the inlet segment (:func:`inlet_fractions`)")
    inlet_refinement: int = setting(
        6, low=0, high=INLET_REFINEMENT_MAX, doc="how often the inlet's two end panels are halved")
    compatibility_tolerance: float = setting(
        0.5, low=0, low_open=True,
        doc="largest relative flux mismatch before a step is rejected")


@dataclass(frozen=True)
class Density:
    """The key of the potential model's fluid."""

    density: float = setting(1.0, low=0, low_open=True,
                             doc="fluid density rho (the Bernoulli pressure)")


@dataclass(frozen=True)
class Viscosity:
    """The key of the Stokes model's fluid."""

    viscosity: float = setting(5e-3, low=0, low_open=True, doc="Stokes viscosity mu")


@dataclass(frozen=True)
class UniformSettings:
    """``[fluid]`` of the model "uniform": no keys."""


@dataclass(frozen=True)
class PotentialSettings(InletSettings, Density):
    """``[fluid]`` of the model "potential": density, then the inlet's keys."""


@dataclass(frozen=True)
class StokesSettings(InletSettings, Viscosity):
    """``[fluid]`` of the model "stokes": viscosity, then the inlet's keys."""


def declared_settings(cls: type) -> dict[str, Setting]:
    """The keys the settings dataclass ``cls`` declares, ``{key: Setting}`` in field order,
    each key's ``Setting`` that of the class that declares its field: a key several
    models take from one base (the inlet's) is one declaration, the same object in each."""
    return {key: declarations(_declaring(cls, key))[key] for key in declarations(cls)}


def _declaring(cls: type, key: str) -> type:
    """The class of ``cls``'s bases (or ``cls``) whose own body declares the field ``key``."""
    return next(base for base in cls.__mro__ if key in vars(base).get("__annotations__", {}))


KNOWN_SETTINGS: dict[str, Setting] = {**declared_settings(StokesSettings),
                                      **declared_settings(PotentialSettings)}
"""The built-in models' keys by name: a plugin's ``defaults`` key of one of these names
keeps its range (with the plugin's default), see :func:`settings_from_defaults`."""


def settings_from_defaults(defaults: dict[str, Any], owner: str = "") -> dict[str, Setting]:
    """The declaration of a model known only by its ``defaults`` dict (a plugin): a key
    of the built-ins keeps their range, any other accepts a value of its default's type."""
    return {key: (replace(KNOWN_SETTINGS[key], default=value) if key in KNOWN_SETTINGS
                  else permissive(value, f"{owner} setting".strip()))
            for key, value in defaults.items()}


def settings_class(cls: type) -> type | None:
    """The settings dataclass of a model class (its ``Settings``), None for a model that
    declares its keys in one of the older forms (a ``settings`` or ``defaults`` dict)."""
    found = getattr(cls, "Settings", None)
    return found if isinstance(found, type) and dataclasses.is_dataclass(found) else None


def model_settings(cls: type) -> dict[str, Setting]:
    """The keys a model class declares: those of its settings dataclass ``Settings``, else
    its ``settings`` (a dict of ``Setting``), else derived from its ``defaults`` dict,
    else none."""
    found = settings_class(cls)
    if found is not None:
        return declared_settings(found)
    settings = getattr(cls, "settings", None)
    if isinstance(settings, dict) and all(isinstance(s, Setting) for s in settings.values()):
        return dict(settings)
    return settings_from_defaults(dict(getattr(cls, "defaults", None) or {}),
                                  getattr(cls, "name", ""))


def checked_values(cls: type, name: str, given: Mapping[str, Any]) -> dict[str, Any]:
    """Every key of the model class ``cls`` (named ``name``): its value in ``given``
    checked, else its default, and the relations between the keys checked (the
    ``__post_init__`` of a settings dataclass), once.

    Raises
    ------
    SettingError
        A key the model does not declare, or a value its declaration does not accept; the
        message names ``fluid.key``.
    """
    settings = model_settings(cls)
    unknown = [key for key in given if key not in settings]
    if unknown:
        raise SettingError(
            f"unknown key fluid.{unknown[0]} for fluid model {name!r}; its keys are: "
            + (", ".join(settings) or "none")
        )
    found = settings_class(cls)
    if found is None:
        return check_all("fluid", settings, given)
    built = build(found, "fluid", given)
    return {field.name: getattr(built, field.name) for field in dataclasses.fields(built)}

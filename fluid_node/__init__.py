"""Boundary-element fluid models for inflatables (docs/design.md#components, #plugins).

A model is looked up by name among the built-ins (``uniform``, ``potential``,
``stokes``) and the classes registered under the entry point group
``inflatables.fluid``. A plugin class declares its keys in a ``settings`` dict of
``inflatables.settings.Setting`` (or, older, a ``defaults`` dict), has
``__init__(self, config)`` and ``solve(X, U, inflow)``; ``load_model`` fills the
defaults, rejects unknown keys and checks the values before calling it.

    >>> from fluid_node import load_model
    >>> model = load_model("stokes", {"viscosity": 5e-3, "density": 1.0})
"""

from __future__ import annotations

from importlib.metadata import entry_points
from typing import Any

from inflatables.settings import Setting, check_all

from .models import PotentialFlow, StokesFlow, UniformPressure, model_settings, resolve_config

__all__ = [
    "load_model",
    "available_models",
    "model_defaults",
    "settings_of",
    "DEFAULT_MODEL",
    "ENTRY_POINT_GROUP",
]

ENTRY_POINT_GROUP = "inflatables.fluid"

DEFAULT_MODEL = "stokes"
"""The model of a ``[fluid]`` section without ``model`` (the paper's case)."""

_BUILT_IN = {cls.name: cls for cls in (UniformPressure, PotentialFlow, StokesFlow)}


def _plugins() -> dict[str, Any]:
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)}


def available_models() -> list[str]:
    """Names of the built-in models and the installed plugins, sorted."""
    return sorted(set(_BUILT_IN) | set(_plugins()))


def _model_class(name: str) -> type:
    if name in _BUILT_IN:
        return _BUILT_IN[name]
    plugins = _plugins()
    if name not in plugins:
        raise ValueError(
            f"unknown fluid model {name!r}; available models: {', '.join(available_models())}"
        )
    return plugins[name].load()


def settings_of(name: str) -> dict[str, Setting]:
    """The config keys model ``name`` uses, declared (``fluid_node.models.model_settings``)."""
    return model_settings(_model_class(name))


def model_defaults(name: str) -> dict[str, Any]:
    """The config keys accepted by model ``name``, with their defaults."""
    return {key: setting.default for key, setting in settings_of(name).items()}


def load_model(name: str, config: dict[str, Any] | None = None):
    """Instantiate fluid model ``name`` with ``config`` (defaults filled in).

    Raises
    ------
    ValueError
        Unknown model (the message lists the available names), unknown config key or a
        value the model's declaration does not accept (naming ``fluid.key``).
    """
    cls = _model_class(name)
    settings = model_settings(cls)
    defaults = {key: setting.default for key, setting in settings.items()}
    return cls(check_all("fluid", settings, resolve_config(name, defaults, config or {})))

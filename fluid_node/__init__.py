"""Boundary-element fluid models for inflatables (docs/design.md#components, #plugins).

A model is looked up by name among the built-ins (``uniform``, ``potential``,
``stokes``) and the classes registered under the entry point group
``inflatables.fluid``. A plugin class has a ``defaults`` dict (class attribute),
``__init__(self, config)`` and ``solve(X, U, inflow)``; ``load_model`` fills the
defaults and rejects unknown keys before calling it.

    >>> from fluid_node import load_model
    >>> model = load_model("stokes", {"viscosity": 5e-3, "density": 1.0})
"""

from __future__ import annotations

from importlib.metadata import entry_points
from typing import Any

from .models import PotentialFlow, StokesFlow, UniformPressure, resolve_config

__all__ = ["load_model", "available_models", "model_defaults", "ENTRY_POINT_GROUP"]

ENTRY_POINT_GROUP = "inflatables.fluid"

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


def model_defaults(name: str) -> dict[str, Any]:
    """The config keys accepted by model ``name``, with their defaults."""
    return dict(getattr(_model_class(name), "defaults", {}))


def load_model(name: str, config: dict[str, Any] | None = None):
    """Instantiate fluid model ``name`` with ``config`` (defaults filled in).

    Raises
    ------
    ValueError
        Unknown model (the message lists the available names) or unknown config key.
    """
    cls = _model_class(name)
    return cls(resolve_config(name, getattr(cls, "defaults", {}), config or {}))

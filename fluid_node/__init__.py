"""Boundary-element fluid models for inflatables (docs/design.md#components, #plugins).

A model is looked up by name among the built-ins (``uniform``, ``potential``,
``stokes``: :mod:`fluid_node.models`) and the classes registered under the entry point
group ``inflatables.fluid``. The coordinator asks by name, with the scene's ``[fluid]``
keys as a mapping:

- :func:`available_models`, :func:`settings_of` (the declared keys),
- :func:`checked_settings` (the keys validated once, defaults filled: what the scene keeps),
- :func:`dense_bytes` (the memory of the model's dense matrices),
- :func:`load_model` (the model, built from the keys validated once; nothing below
  checks them again).

A plugin class declares its keys in a settings dataclass ``Settings`` (fields
``inflatables.settings.setting(...)``, relations between keys checked in its
``__post_init__``) and is built with every key as a keyword; the older forms, a
``settings`` dict of ``inflatables.settings.Setting`` or a ``defaults`` dict, are built
with the checked dict (``__init__(self, config)``). It has ``solve(X, U, inflow)``.

    >>> from fluid_node import load_model
    >>> model = load_model("stokes", {"viscosity": 5e-3})
"""

from __future__ import annotations

from collections.abc import Mapping
from importlib.metadata import entry_points
from typing import Any

from inflatables.settings import Setting, SettingError

from .models import PotentialFlow, StokesFlow, UniformPressure
from .models.settings import checked_values, model_settings, settings_class

__all__ = [
    "DEFAULT_MODEL",
    "ENTRY_POINT_GROUP",
    "available_models",
    "settings_of",
    "model_defaults",
    "checked_settings",
    "dense_bytes",
    "load_model",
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
    try:
        return plugins[name].load()
    except Exception as error:  # the plugin's own import error, whatever it is
        raise ValueError(f"fluid plugin {name!r} ({plugins[name].value}) cannot be loaded: "
                         f"{type(error).__name__}: {error}") from None


def settings_of(name: str) -> dict[str, Setting]:
    """The keys model ``name`` declares, ``{key: Setting}`` in declaration order
    (:func:`fluid_node.models.settings.model_settings`)."""
    return model_settings(_model_class(name))


def model_defaults(name: str) -> dict[str, Any]:
    """The keys model ``name`` declares, with their defaults."""
    return {key: setting.default for key, setting in settings_of(name).items()}


def _own_keys(name: str, settings: Mapping[str, Any] | None) -> dict[str, Any]:
    """``settings`` without the key ``model``, which must be ``name`` if given (a whole
    scene section)."""
    given = dict(settings or {})
    if "model" in given and given.pop("model") != name:
        raise SettingError(f"fluid.model = {settings['model']!r} does not match the model "
                           f"{name!r}")
    return given


def checked_settings(name: str, settings: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Every key of model ``name``: its value in ``settings`` checked, else its default,
    and the model's own relations between keys checked; once.

    ``settings`` may hold ``model`` (a whole ``[fluid]`` section), which must be ``name``;
    the result does not.

    Raises
    ------
    ValueError
        Unknown model (the message lists the available names), or a plugin that
        cannot be loaded (the message names it and its import error).
    SettingError
        A key the model does not declare, a value its declaration does not accept, or
        values that break a relation between keys; the message names ``fluid.key``.
    """
    return checked_values(_model_class(name), name, _own_keys(name, settings))


def dense_bytes(name: str, settings: Mapping[str, Any] | None, wall_nodes: int) -> int | None:
    """Estimated peak memory of the dense matrices of model ``name`` with the checked
    ``settings`` (:func:`checked_settings`) for a wall of ``wall_nodes`` nodes, in bytes;
    None for a model that does not tell (one without a settings dataclass, or without the
    class method ``dense_bytes(settings, wall_nodes)``, as the uniform pressure)."""
    cls = _model_class(name)
    found = settings_class(cls)
    estimate = getattr(cls, "dense_bytes", None)
    if found is None or estimate is None:
        return None
    return estimate(found(**_own_keys(name, settings)), wall_nodes)


def load_model(name: str, settings: Mapping[str, Any] | None = None):
    """Fluid model ``name`` built from ``settings`` (defaults filled), checked once
    (:func:`checked_settings`): a model with a settings dataclass is built with every key
    as a keyword, one of the older forms with the checked dict.

    Raises
    ------
    ValueError
        Unknown model, a plugin that cannot be loaded, or the SettingError of
        :func:`checked_settings`.
    """
    cls = _model_class(name)
    values = checked_values(cls, name, _own_keys(name, settings))
    return cls(**values) if settings_class(cls) is not None else cls(values)

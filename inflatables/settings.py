"""Declared settings: the type, default and accepted range of one scene key.

Each component declares its own keys once, next to the code that uses them, as the fields
of a frozen dataclass (:func:`setting`): the field's name is the key, its annotation the
type, and the declaration its default, range and meaning. The scene schema and the
documentation's table of keys are derived from those declarations (:func:`declarations`,
docs/design.md#scene-files), and a section given as a mapping is turned into the typed
dataclass once, at the boundary where it arrives (:func:`build`: the scene file, a node's
``instantiate``); code below that boundary reads typed attributes and checks nothing again.
This module imports nothing of the project.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

__all__ = ["Setting", "SettingError", "build", "check_all", "declarations", "permissive",
           "setting"]


class SettingError(ValueError):
    """A value a declared setting does not accept (the message names ``section.key``)."""


@dataclass(frozen=True)
class Setting:
    """One key: its type, default, accepted range and meaning.

    Attributes
    ----------
    kind : type
        ``float`` (an int is accepted and converted), ``int`` (an integral float is
        accepted and converted), ``bool``, ``str``, ``list`` (of strings) or ``object``
        (a string or a number).
    default : the value of the key when it is not given.
    low, high : bounds of a number, None for none; ``low_open`` / ``high_open`` exclude
        them. A float with a bound must also be finite.
    choices : the accepted strings, if only some are.
    predicate : a further test of the (converted) value, for what bounds cannot say.
    accepted : the accepted values in words, for messages; derived from the bounds and
        choices unless given.
    doc : what the key means (listed by ``inflatables fluids`` and the docs).
    """

    kind: type
    default: Any
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] = ()
    predicate: Callable[[Any], bool] | None = None
    accepted: str = ""
    doc: str = ""

    def __post_init__(self) -> None:
        if not self.accepted:
            object.__setattr__(self, "accepted", self._describe())

    def _describe(self) -> str:
        if self.choices:
            return "one of " + ", ".join(repr(name) for name in self.choices)
        if self.kind is bool:
            return "true or false"
        low, high = self.low, self.high
        if low is None and high is None:
            return f"a {self.kind.__name__}"
        if self.kind is int and not (self.low_open or self.high_open):
            if high is None:
                return f">= {low}"
            if low is not None:
                return f"{low}..{high}"
        if high is None:
            return f"{'>' if self.low_open else '>='} {low}"
        if low is None:
            return f"{'<' if self.high_open else '<='} {high}"
        return f"in {'(' if self.low_open else '['}{low}, {high}{')' if self.high_open else ']'}"

    def in_range(self, value: Any) -> bool:
        """Whether a value of the right type is within the bounds, choices and check."""
        bounded = self.low is not None or self.high is not None
        if self.kind is float and bounded and not math.isfinite(value):
            return False
        if self.low is not None and not (
            value > self.low if self.low_open else value >= self.low
        ):
            return False
        if self.high is not None and not (
            value < self.high if self.high_open else value <= self.high
        ):
            return False
        if self.choices and value not in self.choices:
            return False
        return self.predicate is None or bool(self.predicate(value))

    def validate(self, where: str, value: Any) -> Any:
        """``value`` converted to ``kind`` and checked; SettingError naming ``where`` else."""
        accepted = self.accepted
        kind = self.kind
        if kind is float:
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise SettingError(f"{where} must be a number ({accepted}), got {value!r}")
            value = float(value)
        elif kind is int:
            if isinstance(value, bool) or not (
                isinstance(value, int) or (isinstance(value, float) and value.is_integer())
            ):
                raise SettingError(f"{where} must be an integer ({accepted}), got {value!r}")
            value = int(value)
        elif kind is object:
            if isinstance(value, bool) or not isinstance(value, str | int | float):
                raise SettingError(f"{where} must be {accepted}, got {value!r}")
        elif kind is list:
            if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
                raise SettingError(
                    f"{where} must be a list of strings ({accepted}), got {value!r}"
                )
            value = list(value)
        elif not isinstance(value, kind):
            raise SettingError(f"{where} must be {accepted}, got {value!r}")
        if not self.in_range(value):
            raise SettingError(f"{where} = {value!r} is out of range: accepted {accepted}")
        return value


def permissive(default: Any, doc: str = "") -> Setting:
    """The declaration of a key known only by its default (a plugin's ``defaults`` dict):
    any value of the default's type."""
    kind = type(default) if type(default) in (bool, int, float, str, list) else object
    return Setting(kind, default, doc=doc)


def check_all(section: str, settings: Mapping[str, Setting],
              given: Mapping[str, Any]) -> dict[str, Any]:
    """Every declared key of ``section``: its given value checked, else its default.

    Keys of ``given`` that are not declared are the caller's to reject (the messages
    differ between the scene and the components).
    """
    return {key: setting.validate(f"{section}.{key}", given.get(key, setting.default))
            for key, setting in settings.items()}


_KINDS: dict[Any, type] = {float: float, int: int, bool: bool, str: str, list[str]: list}
"""Field annotations of a settings dataclass and the ``Setting.kind`` each declares;
``str | float`` (a string or a number) declares ``object``."""

_DECLARATION = "setting"
"""The metadata key of a settings dataclass field that holds its ``Setting``."""


def setting(default: Any, *, low: float | None = None, high: float | None = None,
            low_open: bool = False, high_open: bool = False, choices: tuple[str, ...] = (),
            predicate: Callable[[Any], bool] | None = None, accepted: str = "",
            doc: str = "") -> Any:
    """A field of a settings dataclass: one scene key declared (type from the annotation).

    The arguments are those of :class:`Setting` but ``kind``, which :func:`declarations`
    takes from the field's annotation. A list default is copied per instance.
    """
    declaration = {"default": default, "low": low, "high": high, "low_open": low_open,
                   "high_open": high_open, "choices": tuple(choices), "predicate": predicate,
                   "accepted": accepted, "doc": doc}
    metadata = {_DECLARATION: declaration}
    if isinstance(default, list):
        return dataclasses.field(default_factory=lambda: list(default), metadata=metadata)
    return dataclasses.field(default=default, metadata=metadata)


def _kind(annotation: Any, where: str) -> type:
    if annotation in _KINDS:
        return _KINDS[annotation]
    if isinstance(annotation, types.UnionType) and set(typing.get_args(annotation)) == {
        str, float
    }:
        return object
    raise TypeError(f"{where}: a setting's annotation must be one of float, int, bool, str, "
                    f"list[str] or str | float, got {annotation!r}")


_declared: dict[type, dict[str, Setting]] = {}


def declarations(cls: type) -> dict[str, Setting]:
    """The keys a settings dataclass declares, in field order: ``{name: Setting}``."""
    if cls not in _declared:
        if not dataclasses.is_dataclass(cls):
            raise TypeError(f"{cls.__name__} is not a settings dataclass")
        hints = typing.get_type_hints(cls)
        _declared[cls] = {
            field.name: Setting(_kind(hints[field.name], f"{cls.__name__}.{field.name}"),
                                **field.metadata[_DECLARATION])
            for field in dataclasses.fields(cls) if _DECLARATION in field.metadata
        }
    return dict(_declared[cls])


Section = TypeVar("Section")


def build(cls: type[Section], section: str, given: Mapping[str, Any] | None) -> Section:
    """The settings dataclass ``cls`` from a mapping: every key checked once.

    Missing keys take their defaults. Raises SettingError naming ``section.key`` for an
    unknown key or a value the declaration does not accept.
    """
    given = {} if given is None else given
    if not isinstance(given, Mapping):
        raise SettingError(f"[{section}] must be a table of keys, got {given!r}")
    settings = declarations(cls)
    unknown = sorted(set(given) - set(settings))
    if unknown:
        raise SettingError(
            f"unknown key {section}.{unknown[0]}; keys of [{section}] are: "
            + ", ".join(settings)
        )
    return cls(**check_all(section, settings, given))

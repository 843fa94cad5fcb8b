"""The ``[coupling]`` section shared by the coupling's parts.

Each part of the coupling (the scheme, the convergence criterion, the acceleration, the
predictor) declares its own keys of the section as a settings dataclass
(``inflatables.settings.setting``), next to its code; the section's schema is their union
(``coordinator.coupling.section.CouplingSettings``). A part built from a plain mapping of
the section (a script, a test) takes its own keys from it with :func:`part_settings`: they
are checked there, once, and the part receives typed values.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, TypeVar

from inflatables.settings import build, declarations

__all__ = ["SECTION", "part_settings"]

SECTION = "coupling"
"""The scene section of the coupling's keys."""

Part = TypeVar("Part")


def part_settings(cls: type[Part], coupling: Part | Mapping[str, Any]) -> Part:
    """The settings ``cls`` of one part from the ``[coupling]`` section.

    Parameters
    ----------
    cls : a settings dataclass of a part
    coupling : an instance of ``cls`` (a typed section, returned as it is), or a mapping
        of the section: the keys ``cls`` declares are checked (defaults for the missing
        ones; SettingError, a ValueError, naming ``coupling.key``), the other parts'
        keys are theirs.
    """
    if isinstance(coupling, cls):
        return coupling
    own = declarations(cls)
    return build(cls, SECTION, {key: value for key, value in coupling.items() if key in own})

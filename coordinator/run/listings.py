"""The listings of ``inflatables scenes`` and ``inflatables fluids``: the shipped scenes,
every scene key (``scenes --keys``), the fluid models with their keys."""

from __future__ import annotations

from fluid_node import available_models, settings_of
from inflatables.settings import Setting

from .scene import shipped_scenes

__all__ = ["fluids_listing", "scenes_listing"]


def scenes_listing() -> str:
    """One line per shipped scene: its name and its description."""
    scenes = shipped_scenes()
    width = max(map(len, scenes), default=0)
    return "".join(f"{name:<{width}}  {description}\n"
                   for name, description in scenes.items())


def fluids_listing() -> str:
    """One line per fluid model (plugins included): its name and its keys with their
    defaults; a plugin that cannot be loaded is listed with the reason."""
    names = available_models()
    width = max(map(len, names), default=0)
    lines = []
    for name in names:
        try:
            settings = settings_of(name)
        except Exception as error:  # a broken plugin is listed, not fatal to the listing
            lines.append(f"{name:<{width}}  ({error})\n")
            continue
        keys = ", ".join(_setting_text(key, setting) for key, setting in settings.items())
        lines.append(f"{name:<{width}}  {keys or '(no settings)'}\n")
    return "".join(lines)


def _setting_text(key: str, setting: Setting) -> str:
    """``key=default``, with the accepted range when it is short (``viscosity=0.005 (> 0)``)."""
    text = f"{key}={setting.default!r}"
    bounded = setting.low is not None or setting.high is not None or setting.choices
    if bounded and len(setting.accepted) <= 24:
        text += f" ({setting.accepted})"
    return text

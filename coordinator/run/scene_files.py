"""Scene files: where a scene is (a file, or a shipped scene by name), its TOML text, and
``--set section.key=value`` overrides.

What the sections of a scene mean and how they are validated is
``coordinator.run.scene``; this module reads and writes the text.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import tomli_w

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = [
    "SceneError",
    "apply_overrides",
    "check_round_trip",
    "parse_override",
    "read_scene_file",
    "scene_file",
    "shipped_scene_path",
    "shipped_scenes",
    "to_toml",
    "tomllib",
]


class SceneError(ValueError):
    """A scene file or override that does not describe a valid run."""


def shipped_scene_path(name: str) -> Path:
    """Path of a scene shipped in ``coordinator/scenes`` (name with or without .toml)."""
    stem = name.removesuffix(".toml")
    path = Path(str(resources.files("coordinator.scenes").joinpath(stem + ".toml")))
    if not path.is_file():
        raise SceneError(
            f"no shipped scene named {name!r}; shipped scenes: "
            + ", ".join(sorted(shipped_scenes()))
        )
    return path


def shipped_scenes() -> dict[str, str]:
    """Names of the shipped scenes with their one-line descriptions.

    The description is the scene file's first comment line.
    """
    folder = Path(str(resources.files("coordinator.scenes")))
    scenes = {}
    for path in sorted(folder.glob("*.toml")):
        first = path.read_text(encoding="utf-8").splitlines()[0]
        scenes[path.stem] = first.lstrip("# ").strip()
    return scenes


def scene_file(path: Path) -> Path:
    """The file a scene argument names: a file, else a shipped scene's (bare name)."""
    if path.is_file():
        return path
    bare = not path.suffix and path.parent == Path(".")
    shipped = shipped_scenes()
    if bare and str(path) in shipped:
        return shipped_scene_path(str(path))
    if path.is_dir():
        raise SceneError(f"scene file {str(path)!r} is a directory, not a TOML file")
    if bare:
        return shipped_scene_path(str(path))  # raises, listing the shipped scenes
    hint = ""
    if path.suffix == ".toml" and path.stem in shipped:
        hint = (
            f"; there is a shipped scene {path.stem!r}: run it by name "
            f"(`inflatables run {path.stem}`)"
        )
    raise SceneError(f"scene file {str(path)!r} does not exist{hint}")


def read_scene_file(source: str | Path) -> tuple[Path, dict[str, Any]]:
    """The file a scene argument names (:func:`scene_file`) and its sections as read.

    Raises SceneError for a file that cannot be read or is not UTF-8 TOML text.
    """
    path = scene_file(Path(source))
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise SceneError(
            f"scene file {str(path)!r} is not UTF-8 text ({exc.reason} at byte "
            f"{exc.start}); a scene is a TOML file"
        ) from None
    except OSError as exc:
        raise SceneError(
            f"scene file {str(path)!r} cannot be read: {exc.strerror or exc}"
        ) from None
    try:
        return path, tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"scene file {str(path)!r} is not valid TOML: {exc}") from None


def apply_overrides(raw: dict[str, Any], overrides: Sequence[str]) -> None:
    """Set every ``section.key=value`` of ``overrides`` in the sections ``raw`` (in place)."""
    for item in overrides:
        section, key, value = parse_override(item)
        raw.setdefault(section, {})
        if not isinstance(raw[section], dict):
            raise SceneError(f"[{section}] is not a section")
        raw[section][key] = value


def parse_override(text: str) -> tuple[str, str, Any]:
    """Split ``section.key=value`` into its parts, the value read as a TOML value.

    A value that is not valid TOML (``fluid.model=uniform``) is taken as a string.
    """
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise SceneError(f"override {text!r} is not of the form section.key=value")
    name, raw = text.split("=", 1)
    section, key = (part.strip() for part in name.split(".", 1))
    raw = raw.strip()
    try:
        value = tomllib.loads(f"value = {raw}")["value"]
    except tomllib.TOMLDecodeError:
        value = raw
    return section, key, value


def to_toml(sections: Mapping[str, Mapping[str, Any]]) -> str:
    """Sections of scalars and lists as TOML text (tomli-w) that ``tomllib`` reads back."""
    return tomli_w.dumps({name: dict(values) for name, values in sections.items()})


def check_round_trip(sections: dict[str, dict[str, Any]], text: str) -> None:
    """Raise SceneError unless ``text`` (stored in the results file) reads back ``sections``."""
    try:
        back = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"the scene cannot be stored as TOML: {exc}") from None
    for name, values in sections.items():
        for key, value in values.items():
            if back.get(name, {}).get(key, object()) != value:
                raise SceneError(
                    f"{name}.{key} = {value!r} does not read back from the stored scene "
                    "text; use a finite number or plain text"
                )
    if back != sections:
        raise SceneError("the stored scene text does not read back the same sections")

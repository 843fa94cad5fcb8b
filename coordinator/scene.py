"""Scene files: the TOML description of one run, validated key by key.

A scene has the sections ``run``, ``geometry``, ``structure``, ``fluid``, ``inflow``,
``coupling`` and ``output`` (docs/design.md#scene-files). Every key is declared once, as an
``inflatables.settings.Setting`` (type, default, range, meaning), by the component that owns
it: ``[geometry]`` and ``[structure]`` in ``structure_node/config.py``, ``[fluid]`` by the
chosen fluid model (``fluid_node/models.py`` or a plugin), and the coordinator's own
sections below. The scene schema (:func:`scene_schema`) is derived from those declarations.
Unknown keys and sections are errors that name the key, and ``--set section.key=value``
overrides pass through the same validation. The sections are plain dicts: the same dicts
are the components' ``instantiate`` configs and the HDF5 attributes.

The ``fluid`` section holds ``model`` plus the keys that model declares. A key that only
another available model uses (``viscosity`` in a scene switched to ``potential``) is checked
against that model's declaration and left out, so ``--set fluid.model=...`` works on any
scene.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

from coordinator.results import SELECTABLE_FIELDS
from fluid_node import DEFAULT_MODEL
from inflatables.settings import Setting, SettingError
from structure_node.config import (
    GEOMETRY_SETTINGS,
    STRUCTURE_SETTINGS,
    check_geometry_relations,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on Python 3.10 only
    import tomli as tomllib

__all__ = [
    "SCHEMA",
    "OUTPUT_FIELDS",
    "Scene",
    "SceneError",
    "load_scene",
    "parse_override",
    "scene_schema",
    "shipped_scenes",
    "shipped_scene_path",
]


class SceneError(ValueError):
    """A scene file or override that does not describe a valid run."""


OUTPUT_FIELDS = tuple(SELECTABLE_FIELDS)
"""Per-step fields a results file can record (``[output] fields``; declared by
``coordinator/results.py: SELECTABLE_FIELDS``)."""

_FINAL_VOLUME = re.compile(r"^circle\+(\d+(?:\.\d*)?)%$")


def _final_volume_ok(v: Any) -> bool:
    if isinstance(v, str):
        return _FINAL_VOLUME.match(v) is not None
    return v > 0 and v < float("inf")


# The coordinator's own sections.
RUN_SETTINGS: dict[str, Setting] = {
    "t_end": Setting(float, 500.0, low=0, low_open=True,
                     doc="end of the simulated time interval"),
    "dt": Setting(float, 0.44, low=0, low_open=True, doc="nominal time step"),
    "output": Setting(str, "pancake.h5", predicate=bool, accepted="a non-empty file name",
                      doc="HDF5 results file"),
    "max_halvings": Setting(
        int, 10, low=0, high=30,
        doc="how often a rejected step may be halved; dt_min = dt / 2**max_halvings"),
    "grow_after": Setting(int, 4, low=1,
                          doc="accepted steps at a reduced dt before dt doubles again"),
    "max_restarts": Setting(
        int, 3, low=0,
        doc="node restarts (a node that died or stopped answering) before the run stops"),
}

FLUID_MODEL = Setting(str, DEFAULT_MODEL, predicate=bool,
                      accepted="a name listed by `inflatables fluids`",
                      doc="fluid model: uniform, potential, stokes or a plugin")
"""``fluid.model``; the model's own keys are the model's (``fluid_node.settings_of``)."""

INFLOW_SETTINGS: dict[str, Setting] = {
    "t1": Setting(float, 100.0, low=0, low_open=True, doc="length of the ramps of theta(t)"),
    "t2": Setting(float, 200.0, low=0, low_open=True, accepted=">= t1",
                  doc="start of the ramp down of theta(t)"),
    "final_volume": Setting(object, "circle+5%", predicate=_final_volume_ok,
                            accepted="'circle+P%' or a positive number",
                            doc="enclosed area at the end of the inflow"),
}

COUPLING_SETTINGS: dict[str, Setting] = {
    "scheme": Setting(str, "serial", choices=("serial", "parallel"),
                      doc="coupling scheme: serial (Gauss-Seidel: structure, then fluid) or "
                      "parallel (Jacobi: both at once) (coordinator.coupling.COUPLING_SCHEMES)"),
    "acceleration": Setting(str, "iqn-ils", choices=("constant", "aitken", "iqn-ils"),
                            doc="coupling acceleration"),
    "tolerance": Setting(float, 1e-6, low=0, high=1, low_open=True, high_open=True,
                         doc="relative traction residual"),
    "max_iterations": Setting(int, 50, low=1, doc="coupling iterations before a rejection"),
    "relaxation": Setting(
        float, 0.5, low=0, high=1, low_open=True,
        doc="constant relaxation factor (also the first iteration of Aitken and IQN-ILS)"),
    "reuse": Setting(int, 8, low=0, doc="IQN-ILS: time steps whose columns are kept"),
    "predictor": Setting(
        str, "quadratic", choices=("constant", "linear", "quadratic"),
        doc="first traction guess of a step: the last one, or extrapolation (linear, "
            "quadratic) through the last committed ones"),
    "filter": Setting(float, 1e-10, low=0, high=1, high_open=True,
                      doc="IQN-ILS: QR filter threshold for nearly dependent columns"),
}

OUTPUT_SETTINGS: dict[str, Setting] = {
    "fields": Setting(list, list(OUTPUT_FIELDS),
                      predicate=lambda v: set(v) <= set(OUTPUT_FIELDS),
                      accepted="a list of names from " + ", ".join(OUTPUT_FIELDS),
                      doc="per-step fields recorded"),
    "checkpoint_every": Setting(int, 20, low=0,
                                doc="steps between checkpoints (0: none; bench/checkpoints.py)"),
}

SCHEMA: dict[str, dict[str, Setting]] = {
    "run": RUN_SETTINGS,
    "geometry": GEOMETRY_SETTINGS,
    "structure": STRUCTURE_SETTINGS,
    "fluid": {"model": FLUID_MODEL},
    "inflow": INFLOW_SETTINGS,
    "coupling": COUPLING_SETTINGS,
    "output": OUTPUT_SETTINGS,
}
"""Every section's declared keys, ``[fluid]`` with ``model`` alone: the rest of it is the
chosen model's (:func:`scene_schema`)."""


def scene_schema(fluid_model: str = DEFAULT_MODEL) -> dict[str, dict[str, Setting]]:
    """The scene's keys for a fluid model: ``SCHEMA`` with ``[fluid]`` = ``model`` plus
    the keys the model declares (SceneError for a model that is not available)."""
    return {**SCHEMA, "fluid": _fluid_keys(fluid_model)}


@dataclass
class Scene:
    """A validated scene: every section filled with its defaults.

    Attributes
    ----------
    sections : dict of dict
        ``sections["run"]["dt"]`` etc.; also reachable as ``scene["run"]``.
    text : str
        The effective scene as TOML (file plus overrides plus defaults), the text that
        results files store and that reproduces the run.
    path : Path or None
        Where the scene was read from (None for a scene built from a mapping).
    """

    sections: dict[str, dict[str, Any]]
    text: str = ""
    path: Path | None = None
    overrides: tuple[str, ...] = field(default_factory=tuple)

    def __getitem__(self, section: str) -> dict[str, Any]:
        return self.sections[section]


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


def load_scene(
    source: str | Path | Mapping[str, Mapping[str, Any]] | None = None,
    overrides: Sequence[str] = (),
) -> Scene:
    """Read, complete and validate a scene.

    Parameters
    ----------
    source : path, shipped scene name, mapping or None
        A TOML file, the name of a shipped scene (``inflatables scenes`` lists them), a
        mapping of sections (for scripts and tests), or None for the paper's case
        (``pancake``: w = 9, string, Stokes, 64 elements, dt = 0.44, t in [0, 500]).
    overrides : sequence of str
        ``section.key=value`` items applied after the file, validated the same way.

    Raises
    ------
    SceneError
        Naming the offending section or key and the accepted values.
    """
    path: Path | None = None
    if source is None:
        source = "pancake"
    if isinstance(source, Mapping):
        raw = {name: dict(values) for name, values in source.items()}
    else:
        path = _scene_file(Path(source))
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
            raw = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise SceneError(f"scene file {str(path)!r} is not valid TOML: {exc}") from None
    for item in overrides:
        section, key, value = parse_override(item)
        raw.setdefault(section, {})
        if not isinstance(raw[section], dict):
            raise SceneError(f"[{section}] is not a section")
        raw[section][key] = value
    sections = _validate(raw)
    text = to_toml(sections)
    _check_round_trip(sections, text)
    return Scene(sections, text=text, path=path, overrides=tuple(overrides))


def _check_round_trip(sections: dict[str, dict[str, Any]], text: str) -> None:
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


def _scene_file(path: Path) -> Path:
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


def _fluid_keys(model: str) -> dict[str, Setting]:
    """The fluid section's keys: ``model`` plus the keys the model declares."""
    from fluid_node import available_models, settings_of

    names = available_models()
    if model not in names:
        raise SceneError(
            f"fluid.model = {model!r} is not an available fluid model; available: "
            + ", ".join(names)
        )
    return {"model": FLUID_MODEL, **settings_of(model)}


def _other_models_key(model: str, key: str) -> Setting | None:
    """The declaration of ``key`` by another available fluid model than ``model``, if any."""
    from fluid_node import available_models, settings_of

    for name in available_models():
        if name == model:
            continue
        try:
            settings = settings_of(name)
        except Exception:  # a broken plugin does not decide another model's scene
            continue
        if key in settings:
            return settings[key]
    return None


def _validate(raw: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    unknown = set(raw) - set(SCHEMA)
    if unknown:
        raise SceneError(
            f"unknown section [{sorted(unknown)[0]}]; sections are: " + ", ".join(SCHEMA)
        )
    sections: dict[str, dict[str, Any]] = {}
    for name, keys in SCHEMA.items():
        given = raw.get(name, {})
        if not isinstance(given, Mapping):
            raise SceneError(f"[{name}] must be a table of keys")
        if name == "fluid":
            model = _checked(name, "model", FLUID_MODEL, given.get("model", DEFAULT_MODEL))
            keys = _fluid_keys(model)
            given = {**given, "model": model}
            for key in [key for key in given if key not in keys]:
                other = _other_models_key(model, key)
                if other is not None:  # another model's key: checked, then left out
                    _checked(name, key, other, given.pop(key))
        for key in given:
            if key not in keys:
                owner = f" for fluid model {model!r}" if name == "fluid" else ""
                raise SceneError(
                    f"unknown key {name}.{key}{owner}; keys of [{name}] are: "
                    + ", ".join(keys)
                )
        sections[name] = {
            key: _checked(name, key, spec, given.get(key, spec.default))
            for key, spec in keys.items()
        }
    _check_relations(sections)
    _check_mesh(sections, _check_fluid_model(sections["fluid"]))
    return sections


def _check_fluid_model(fluid: Mapping[str, Any]) -> Any:
    """Build the fluid model once, so that its own range checks name the key now (and
    return it).

    A model checks its settings when it is built (``fluid_node.load_model``); without
    this the run would fail on the first fluid call, after the results file exists.
    """
    from fluid_node import load_model

    settings = {key: value for key, value in fluid.items() if key != "model"}
    try:
        return load_model(fluid["model"], settings)
    except ValueError as error:
        message = str(error)
        named = [key for key in settings if f"'{key}'" in message] or [
            key for key in settings if re.search(rf"\b{re.escape(key)}\b", message)
        ]
        where = f"fluid.{named[0]} = {settings[named[0]]!r}" if named else "[fluid]"
        raise SceneError(
            f"{where} is rejected by fluid model {fluid['model']!r}: {error}"
        ) from None


def _checked(section: str, key: str, spec: Setting, value: Any) -> Any:
    try:
        return spec.validate(f"{section}.{key}", value)
    except SettingError as error:
        raise SceneError(str(error)) from None


MAX_STEPS = 10_000_000
"""A run of more nominal steps t_end / dt is refused (about a day at 8 ms per step)."""

MAX_NEIGHBOUR_RATIO = 20.0
"""Largest size ratio of neighbouring elements accepted. Measured on the pancake: 2.1-2.3
in the shipped scenes (the hinge refinement halves: ratio 2), 7.5 at 16 elements and 12.2
at 12 (nodes at the joins cut short pieces), 18.3 for w = 20 at 16 elements, 26 at 8; 16
at grading 300 and 30 at grading 1000 with 64 elements, which fails at t = 50 with the
walls crossing."""

MEMORY_FRACTION = 0.8
"""A fluid whose dense matrices would need more than this share of the memory available
is refused before the run."""


def _check_relations(sections: dict[str, dict[str, Any]]) -> None:
    run, geometry, inflow = sections["run"], sections["geometry"], sections["inflow"]
    if run["dt"] > run["t_end"]:
        raise SceneError(f"run.dt = {run['dt']} exceeds run.t_end = {run['t_end']}")
    if run["t_end"] / run["dt"] > MAX_STEPS:
        raise SceneError(
            f"run.dt = {run['dt']:g} is too small to make progress: t_end / dt = "
            f"{run['t_end'] / run['dt']:.3g} steps (more than {MAX_STEPS:.0e}); the step "
            "control halves dt by itself where a step needs it (run.max_halvings)"
        )
    if inflow["t2"] < inflow["t1"]:
        raise SceneError(
            f"inflow.t2 = {inflow['t2']} is out of range: accepted >= inflow.t1 = {inflow['t1']}"
        )
    try:
        check_geometry_relations(geometry)
    except ValueError as error:
        raise SceneError(str(error)) from None
    final = inflow["final_volume"]
    if not isinstance(final, str):
        from coordinator.inflow import contour_measures

        initial = contour_measures(geometry)[2]
        if not final > initial:
            raise SceneError(
                f"inflow.final_volume = {final!r} is out of range: accepted > the initial "
                f"enclosed area {initial:.6g} of this geometry (the inflow inflates)"
            )


def _check_mesh(sections: dict[str, dict[str, Any]], fluid_model: Any) -> None:
    """Element sizes of neighbours within MAX_NEIGHBOUR_RATIO, and the fluid's dense
    matrices (``dense_bytes`` of the model, if it tells) within MEMORY_FRACTION of the
    memory available here (SceneError)."""
    from structure_node.geometry import reference_curve

    geometry = sections["geometry"]
    sizes = np.diff(reference_curve(dict(geometry)).node_parameters)
    ratios = np.maximum(sizes[1:] / sizes[:-1], sizes[:-1] / sizes[1:])
    if ratios.size and ratios.max() > MAX_NEIGHBOUR_RATIO:
        worst = int(np.argmax(ratios))
        raise SceneError(
            f"geometry: neighbouring elements {worst} and {worst + 1} differ in size by a "
            f"factor {ratios[worst]:.3g} (more than {MAX_NEIGHBOUR_RATIO:g}); "
            + (f"lower geometry.grading = {geometry['grading']:g} or use more elements"
               if geometry["grading"] > 0 else "use more elements")
        )
    dense_bytes = getattr(fluid_model, "dense_bytes", None)
    if dense_bytes is None or sections["fluid"]["model"] == "uniform":
        return
    wall_nodes = sections["structure"]["interface_points"] * len(sizes) + 1
    needed = dense_bytes(wall_nodes)
    available = _memory_available()
    if available is not None and needed > MEMORY_FRACTION * available:
        raise SceneError(
            f"the {sections['fluid']['model']} fluid's dense matrices for {wall_nodes} wall "
            f"nodes need about {needed / 2**30:.3g} GiB, more than {MEMORY_FRACTION:.0%} of "
            f"the {available / 2**30:.3g} GiB available here (they grow as N^2): use fewer "
            "elements or interface points"
        )


def _memory_available() -> int | None:
    """Bytes of memory available to a new allocation (Linux: MemAvailable), or None."""
    try:
        with open("/proc/meminfo") as meminfo:
            for line in meminfo:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def to_toml(sections: Mapping[str, Mapping[str, Any]]) -> str:
    """Sections of scalars and lists as TOML text (tomli-w) that ``tomllib`` reads back."""
    return tomli_w.dumps({name: dict(values) for name, values in sections.items()})

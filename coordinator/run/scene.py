"""Scenes: the TOML description of one run, validated key by key into typed sections.

A scene has the sections ``run``, ``geometry``, ``structure``, ``fluid``, ``inflow``,
``coupling`` and ``output`` (docs/design.md#scene-files). Every key is declared once (type,
default, range, meaning) by the part that owns it: ``[geometry]`` and ``[structure]`` in
``structure_node/config.py``, ``[fluid]`` by the chosen fluid model (``fluid_node`` or a
plugin), ``[inflow]`` by the inflow schedule (``coordinator.run.inflow.InflowSettings``),
``[coupling]`` by the coupling's parts (``coordinator.coupling.CouplingSettings``), and
``[run]`` and ``[output]`` here. The scene schema (:func:`scene_schema`) and the table of
keys (:func:`keys_table`) are derived from those declarations. Unknown keys and sections
are errors that name the key, and ``--set section.key=value`` overrides pass through the
same validation.

A loaded :class:`Scene` is validated once, here: the coordinator's own sections are typed
(frozen dataclasses: ``scene.run``, ``scene.inflow``, ``scene.coupling``,
``scene.output``), which the time loop and its parts read without checking them again; the
structure and fluid sections (and the geometry) stay plain dicts, which go over the wire
as the components' ``instantiate`` configs. ``scene["run"]`` etc. are the plain sections
(also the HDF5 attributes and the stored TOML text).

The ``fluid`` section holds ``model`` plus the keys that model declares. A key that only
another available model uses (``viscosity`` in a scene switched to ``potential``) is checked
against that model's declaration and left out, so ``--set fluid.model=...`` works on any
scene.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import tomli_w

import fluid_node
from coordinator.coupling import CouplingSettings
from fluid_node import DEFAULT_MODEL
from inflatables.settings import Setting, SettingError, build, declarations, setting
from structure_node.config import (
    GEOMETRY_SETTINGS,
    STRUCTURE_SETTINGS,
    check_geometry_relations,
)

from .inflow import InflowSettings, contour_measures
from .results.layout import SELECTABLE_FIELDS
from .scene_files import (
    SceneError,
    apply_overrides,
    check_round_trip,
    parse_override,
    read_scene_file,
    shipped_scene_path,
    shipped_scenes,
    to_toml,
)

__all__ = [
    "COUPLING_SETTINGS",
    "FLUID_MODEL",
    "INFLOW_SETTINGS",
    "OUTPUT_FIELDS",
    "OUTPUT_SETTINGS",
    "RUN_SETTINGS",
    "SCHEMA",
    "OutputSettings",
    "RunSettings",
    "Scene",
    "SceneError",
    "keys_table",
    "load_scene",
    "parse_override",
    "scene_schema",
    "shipped_scene_path",
    "shipped_scenes",
    "to_toml",
]

OUTPUT_FIELDS = tuple(SELECTABLE_FIELDS)
"""Per-step fields a results file can record (``[output] fields``; declared by the results
layout, ``coordinator.run.results.layout.SELECTABLE_FIELDS``)."""


@dataclass(frozen=True)
class RunSettings:
    """The ``[run]`` section: the time interval, the step control and the results file."""

    t_end: float = setting(500.0, low=0, low_open=True,
                           doc="end of the simulated time interval")
    dt: float = setting(0.44, low=0, low_open=True, doc="nominal time step")
    output: str = setting("pancake.h5", predicate=bool, accepted="a non-empty file name",
                          doc="HDF5 results file")
    max_halvings: int = setting(
        10, low=0, high=30,
        doc="how often a rejected step may be halved; dt_min = dt / 2**max_halvings")
    grow_after: int = setting(4, low=1,
                              doc="accepted steps at a reduced dt before dt doubles again")
    time_tolerance: float = setting(
        0.0, low=0,
        doc="> 0: error-controlled steps (up to dt, down to dt / 2**max_halvings) holding "
            "each step's local error estimate of the membrane's positions (a length) below "
            "it; 0: steps of dt (coordinator/run/adaptive.py)")
    pressure_tolerance: float = setting(
        0.0, low=0,
        doc="> 0, with time_tolerance: also each step's local error estimate of the "
            "pressure, relative to its largest value so far (at least stiffness / length)")
    max_restarts: int = setting(
        3, low=0,
        doc="node restarts (a node that died or stopped answering) before the run stops")
    error_estimate: bool = setting(
        False,
        doc="estimate the run's global error in time and space from four companion runs "
            "beside it, coarser in time and in space (coordinator/run/companions.py); "
            "written to /error_estimate")


@dataclass(frozen=True)
class OutputSettings:
    """The ``[output]`` section: what the results file records."""

    fields: list[str] = setting(list(OUTPUT_FIELDS),
                                predicate=lambda v: set(v) <= set(OUTPUT_FIELDS),
                                accepted="a list of names from " + ", ".join(OUTPUT_FIELDS),
                                doc="per-step fields recorded")
    checkpoint_every: int = setting(20, low=0,
                                    doc="steps between checkpoints (0: none; "
                                        "bench/checkpoints.py)")


FLUID_MODEL = Setting(str, DEFAULT_MODEL, predicate=bool,
                      accepted="a name listed by `inflatables fluids`",
                      doc="fluid model: uniform, potential, stokes or a plugin")
"""``fluid.model``; the model's own keys are the model's (``fluid_node.settings_of``)."""

RUN_SETTINGS = declarations(RunSettings)
INFLOW_SETTINGS = declarations(InflowSettings)
COUPLING_SETTINGS = declarations(CouplingSettings)
OUTPUT_SETTINGS = declarations(OutputSettings)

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

TYPED_SECTIONS: dict[str, type] = {"run": RunSettings, "inflow": InflowSettings,
                                   "coupling": CouplingSettings, "output": OutputSettings}
"""The coordinator's own sections and the frozen dataclass each is typed as."""


def scene_schema(fluid_model: str = DEFAULT_MODEL) -> dict[str, dict[str, Setting]]:
    """The scene's keys for a fluid model: ``SCHEMA`` with ``[fluid]`` = ``model`` plus
    the keys the model declares (SceneError for a model that is not available)."""
    return {**SCHEMA, "fluid": _fluid_keys(fluid_model)}


@dataclass(frozen=True)
class Scene:
    """A validated scene: every section filled with its defaults.

    Attributes
    ----------
    sections : dict of dict
        The plain sections, ``sections["run"]["dt"]`` etc.; also reachable as
        ``scene["run"]``.
    run, inflow, coupling, output : RunSettings, InflowSettings, CouplingSettings,
        OutputSettings
        The coordinator's own sections, typed (the same values as ``sections``).
    text : str
        The effective scene as TOML (file plus overrides plus defaults), the text that
        results files store and that reproduces the run.
    path : Path or None
        Where the scene was read from (None for a scene built from a mapping).
    overrides : tuple of str
        The ``section.key=value`` overrides applied.
    """

    sections: dict[str, dict[str, Any]]
    run: RunSettings
    inflow: InflowSettings
    coupling: CouplingSettings
    output: OutputSettings
    text: str = ""
    path: Path | None = None
    overrides: tuple[str, ...] = ()

    def __getitem__(self, section: str) -> dict[str, Any]:
        return self.sections[section]

    @classmethod
    def from_sections(cls, sections: Mapping[str, Mapping[str, Any]]) -> Scene:
        """A scene of plain sections for components other than the shipped ones (the
        stand-ins of scripts and tests), without the components' checks.

        The coordinator's own sections are checked and typed as by :func:`load_scene`
        (missing keys take their defaults); ``[geometry]`` and ``[structure]`` are
        completed with their declared defaults and ``[fluid]`` with its model, unchecked:
        they are the components' (``instantiate`` checks them). The relations between
        keys are not checked.

        Raises
        ------
        ValueError
            (``inflatables.settings.SettingError``) naming the key, or an unknown section.
        """
        unknown = set(sections) - set(SCHEMA)
        if unknown:
            raise SceneError(
                f"unknown section [{sorted(unknown)[0]}]; sections are: " + ", ".join(SCHEMA))
        typed = {name: build(kind, name, sections.get(name))
                 for name, kind in TYPED_SECTIONS.items()}
        completed = {
            "geometry": {**_defaults(GEOMETRY_SETTINGS), **sections.get("geometry", {})},
            "structure": {**_defaults(STRUCTURE_SETTINGS), **sections.get("structure", {})},
            "fluid": {"model": FLUID_MODEL.default, **sections.get("fluid", {})},
        }
        plain = {name: asdict(typed[name]) if name in typed else completed[name]
                 for name in SCHEMA}
        return cls(plain, **typed)


def _defaults(settings: Mapping[str, Setting]) -> dict[str, Any]:
    return {key: declared.default for key, declared in settings.items()}


def _typed(sections: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The typed coordinator's sections of validated plain ones (no check again)."""
    return {name: kind(**sections[name]) for name, kind in TYPED_SECTIONS.items()}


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
        path, raw = read_scene_file(source)
    apply_overrides(raw, overrides)
    sections = _validate(raw)
    text = to_toml(sections)
    check_round_trip(sections, text)
    return Scene(sections, **_typed(sections), text=text, path=path,
                 overrides=tuple(overrides))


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
        if name == "fluid":
            sections[name] = {"model": model, **_checked_fluid(model, given)}
            continue
        sections[name] = {
            key: _checked(name, key, spec, given.get(key, spec.default))
            for key, spec in keys.items()
        }
    _check_relations(sections)
    _check_mesh(sections)
    return sections


def _checked_fluid(model: str, given: Mapping[str, Any]) -> dict[str, Any]:
    """The model's keys of ``[fluid]`` checked once, by the model
    (``fluid_node.checked_settings``: every key's range and the model's relations between
    keys, defaults filled), so that a value the model refuses names its key now: without
    this the run would fail on the first fluid call, after the results file exists."""
    settings = {key: value for key, value in given.items() if key != "model"}
    try:
        return fluid_node.checked_settings(model, settings)
    except SettingError as error:
        raise SceneError(str(error)) from None
    except ValueError as error:  # a plugin's own check, in its own words
        message = str(error)
        named = [key for key in settings if f"'{key}'" in message] or [
            key for key in settings if re.search(rf"\b{re.escape(key)}\b", message)
        ]
        where = f"fluid.{named[0]} = {settings[named[0]]!r}" if named else "[fluid]"
        raise SceneError(f"{where} is rejected by fluid model {model!r}: {error}") from None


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
        initial = contour_measures(geometry)[2]
        if not final > initial:
            raise SceneError(
                f"inflow.final_volume = {final!r} is out of range: accepted > the initial "
                f"enclosed area {initial:.6g} of this geometry (the inflow inflates)"
            )


def _check_mesh(sections: dict[str, dict[str, Any]]) -> None:
    """Element sizes of neighbours within MAX_NEIGHBOUR_RATIO, and the fluid's dense
    matrices (``fluid_node.dense_bytes``, for a model that tells) within MEMORY_FRACTION of
    the memory available here (SceneError)."""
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
    fluid = sections["fluid"]
    wall_nodes = sections["structure"]["interface_points"] * len(sizes) + 1
    needed = fluid_node.dense_bytes(fluid["model"], fluid, wall_nodes)
    if needed is None:
        return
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


SHIPPED_FLUID_MODELS = ("uniform", "potential", "stokes")
"""The fluid models the package ships, each with its ``[fluid]`` table in :func:`keys_table`
(an installed plugin's keys are its own documentation's)."""


def keys_table(fluid_models: Sequence[str] = SHIPPED_FLUID_MODELS) -> str:
    """Every scene key as markdown: one table per section, in scene order, ``[fluid]``
    once per model of ``fluid_models`` (``inflatables scenes --keys``, docs/user-guide.md).

    Each row is ``| `key` | `default` | accepted | meaning |``: the default as TOML writes
    it, the accepted values (``Setting.accepted``) and the meaning (``Setting.doc``).
    """
    blocks = []
    for name, keys in SCHEMA.items():
        if name == "fluid":
            blocks += [_table(f'[fluid] with model = "{model}"', _fluid_keys(model))
                       for model in fluid_models]
        else:
            blocks.append(_table(f"[{name}]", keys))
    return "\n".join(blocks)


def _table(title: str, keys: Mapping[str, Setting]) -> str:
    rows = [f"#### {title}", "", "| key | default | accepted | meaning |", "|---|---|---|---|"]
    rows += [f"| `{key}` | `{_toml_value(declared.default)}` | {_cell(declared.accepted)} | "
             f"{_cell(declared.doc)} |" for key, declared in keys.items()]
    return "\n".join(rows) + "\n"


def _toml_value(value: Any) -> str:
    """A value as TOML writes it (an array on one line)."""
    if isinstance(value, list):
        return "[" + ", ".join(map(_toml_value, value)) + "]"
    return tomli_w.dumps({"v": value}).removeprefix("v = ").rstrip("\n")


def _cell(text: str) -> str:
    """Text for a markdown table cell (a ``|`` of the text escaped)."""
    return text.replace("|", "\\|")

"""Scene files: the TOML description of one run, validated key by key.

A scene has the sections ``run``, ``geometry``, ``structure``, ``fluid``, ``inflow``,
``coupling`` and ``output`` (docs/design.md#scene-files). Every key has a documented default
(the table ``SCHEMA`` below is the documentation), unknown keys and sections are errors that
name the key, and ``--set section.key=value`` overrides pass through the same validation.
The sections are plain dicts: the same dicts are the components' ``instantiate``
configs and the HDF5 attributes.

The ``fluid`` section also accepts the keys a fluid model declares in its ``defaults``
(built-in or plugin), so a plugin's own settings are validated by name too.
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from structure_node.config import HINGE_REFINEMENT_MAX, STRUCTURE_MODELS, TIME_SCHEMES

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
    "shipped_scenes",
    "shipped_scene_path",
]


class SceneError(ValueError):
    """A scene file or override that does not describe a valid run."""


OUTPUT_FIELDS = (
    "X",
    "U",
    "traction",
    "pressure",
    "volume",
    "target_volume",
    "coupling_iterations",
    "newton_iterations",
    "residual",
    "rejected",
    "wall_time",
    "dofs",
    "flux_mismatch",
)
"""Per-step fields a results file can record (``[output] fields``)."""

_FINAL_VOLUME = re.compile(r"^circle\+(\d+(?:\.\d*)?)%$")

MAX_ELEMENTS = 100_000
"""Upper bound of ``geometry.elements`` (a typo guard: the paper's cases use <= 153)."""


@dataclass(frozen=True)
class Key:
    """One scene key: its type, default, accepted range and meaning."""

    kind: type
    default: Any
    check: Callable[[Any], bool] | None = None
    accepted: str = ""
    doc: str = ""


def _positive(v: float) -> bool:
    return v > 0 and math.isfinite(v)


def _non_negative(v: float) -> bool:
    return v >= 0 and math.isfinite(v)


def _one_of(*names: str) -> tuple[Callable[[Any], bool], str]:
    return (lambda v: v in names), "one of " + ", ".join(repr(n) for n in names)


def _final_volume_ok(v: Any) -> bool:
    if isinstance(v, str):
        return _FINAL_VOLUME.match(v) is not None
    return _positive(float(v))


_ACCELERATIONS = _one_of("constant", "aitken", "iqn-ils")
_PREDICTORS = _one_of("constant", "linear")
_KINDS = _one_of("pancake", "arc")
_STRUCTURE_MODELS = _one_of(*STRUCTURE_MODELS)
_TIME_SCHEMES = _one_of(*TIME_SCHEMES)

SCHEMA: dict[str, dict[str, Key]] = {
    "run": {
        "t_end": Key(float, 500.0, _positive, "> 0", "end of the simulated time interval"),
        "dt": Key(float, 0.44, _positive, "> 0", "nominal time step"),
        "output": Key(str, "pancake.h5", bool, "a non-empty file name", "HDF5 results file"),
        "max_halvings": Key(
            int, 10, lambda v: 0 <= v <= 30, "0..30",
            "how often a rejected step may be halved; dt_min = dt / 2**max_halvings",
        ),
        "grow_after": Key(
            int, 4, lambda v: v >= 1, ">= 1",
            "accepted steps at a reduced dt before dt doubles again",
        ),
    },
    "geometry": {
        "kind": Key(str, "pancake", *_KINDS, doc="reference shape (docs/design.md#pancake)"),
        "r": Key(float, 1.0 / 3.0, _positive, "> 0", "pancake half-thickness"),
        "w": Key(float, 9.0, _non_negative, ">= 0", "pancake straight length"),
        "elements": Key(
            int, 64, lambda v: 2 <= v <= MAX_ELEMENTS, f"2..{MAX_ELEMENTS}",
            "number of Hermite elements",
        ),
        "grading": Key(
            float, 4.0, _non_negative, ">= 0",
            "0 = uniform elements; > 0 refines towards the curved ends",
        ),
        "nodes_at_joins": Key(
            bool, True, None, "true or false",
            "pancake: element nodes on the four joins of arcs and straight edges",
        ),
        "hinge_refinement": Key(
            int, 8, lambda v: 0 <= v <= HINGE_REFINEMENT_MAX, f"0..{HINGE_REFINEMENT_MAX}",
            "the element at each hinge split geometrically into 1 + this many elements",
        ),
        "radius": Key(float, 1.0, _positive, "> 0", "arc: circle radius"),
        "chord": Key(float, 1.0, _positive, "> 0 and < 2 radius", "arc: inlet chord length"),
    },
    "structure": {
        "model": Key(
            str, "string", *_STRUCTURE_MODELS, doc="membrane model (docs/design.md#models)"
        ),
        "stiffness": Key(float, 1.0, _positive, "> 0", "c, small-strain membrane stiffness"),
        "bending": Key(float, 1e-6, _non_negative, ">= 0", "d, flexural regularisation"),
        "density": Key(float, 1.0, _positive, "> 0", "fabric density per reference length"),
        "inertia": Key(bool, True, None, "true or false", "false: quasi-static steps"),
        "time_scheme": Key(
            str, "backward-euler", *_TIME_SCHEMES,
            doc="backward-euler (first order, the paper's damping) or bdf2 (second order)",
        ),
        "quadrature_points": Key(
            int, 6, lambda v: 4 <= v <= 20, "4..20",
            "Gauss points per element (4 at least: the mass matrix is then exact)",
        ),
        "newton_tolerance": Key(
            float, 1e-10, lambda v: 0 < v < 1, "in (0, 1)", "relative Newton residual"
        ),
        "max_newton_iterations": Key(
            int, 25, lambda v: v >= 1, ">= 1", "Newton iterations before a discard"
        ),
        "interface_points": Key(
            int, 1, lambda v: 1 <= v <= 16, "1..16",
            "P1 interface segments per element handed to the fluid",
        ),
    },
    "fluid": {
        "model": Key(
            str, "stokes", bool, "a name listed by `inflatables fluids`",
            "fluid model: uniform, potential, stokes or a plugin",
        ),
        "viscosity": Key(float, 5e-3, _positive, "> 0", "Stokes viscosity mu"),
        "density": Key(float, 1.0, _positive, "> 0", "fluid density rho (potential flow)"),
    },
    "inflow": {
        "t1": Key(float, 100.0, _positive, "> 0", "length of the ramps of theta(t)"),
        "t2": Key(float, 200.0, _positive, ">= t1", "start of the ramp down of theta(t)"),
        "final_volume": Key(
            object, "circle+5%", _final_volume_ok, "'circle+P%' or a positive number",
            "enclosed area at the end of the inflow",
        ),
    },
    "coupling": {
        "acceleration": Key(str, "iqn-ils", *_ACCELERATIONS, doc="coupling acceleration"),
        "tolerance": Key(
            float, 1e-6, lambda v: 0 < v < 1, "in (0, 1)", "relative traction residual"
        ),
        "max_iterations": Key(
            int, 50, lambda v: v >= 1, ">= 1", "coupling iterations before a rejection"
        ),
        "relaxation": Key(
            float, 0.5, lambda v: 0 < v <= 1, "in (0, 1]",
            "constant relaxation factor (also the first iteration of Aitken and IQN-ILS)",
        ),
        "reuse": Key(
            int, 8, lambda v: v >= 0, ">= 0", "IQN-ILS: time steps whose columns are kept"
        ),
        "predictor": Key(
            str, "linear", *_PREDICTORS,
            doc="first traction guess of a step: the last one, or linear extrapolation",
        ),
        "filter": Key(
            float, 1e-10, lambda v: 0 <= v < 1, "in [0, 1)",
            "IQN-ILS: QR filter threshold for nearly dependent columns",
        ),
    },
    "output": {
        "fields": Key(
            list, list(OUTPUT_FIELDS), lambda v: set(v) <= set(OUTPUT_FIELDS),
            "a list of names from " + ", ".join(OUTPUT_FIELDS), "per-step fields recorded",
        ),
        "checkpoint_every": Key(
            int, 50, lambda v: v >= 0, ">= 0", "steps between checkpoints (0: none)"
        ),
    },
}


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


def _fluid_keys(model: str) -> dict[str, Key]:
    """The fluid section's keys: ``model`` plus the keys the model declares.

    A declared key that the schema knows (viscosity, density) keeps the schema's range
    check and default; any other takes the model's default and its type.
    """
    from fluid_node import available_models, model_defaults

    names = available_models()
    if model not in names:
        raise SceneError(
            f"fluid.model = {model!r} is not an available fluid model; available: "
            + ", ".join(names)
        )
    keys = {"model": SCHEMA["fluid"]["model"]}
    for name, default in model_defaults(model).items():
        if name in SCHEMA["fluid"]:
            keys[name] = SCHEMA["fluid"][name]
        else:
            kind = type(default) if type(default) in (bool, int, float, str, list) else object
            keys[name] = Key(kind, default, None, f"a {kind.__name__}", f"{model} setting")
    return keys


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
            given = {"model": keys["model"].default, **given}
            keys = _fluid_keys(given["model"])
        for key in given:
            if key not in keys:
                owner = f" for fluid model {given['model']!r}" if name == "fluid" else ""
                raise SceneError(
                    f"unknown key {name}.{key}{owner}; keys of [{name}] are: "
                    + ", ".join(keys)
                )
        sections[name] = {
            key: _checked(name, key, spec, given.get(key, spec.default))
            for key, spec in keys.items()
        }
    _check_relations(sections)
    _check_fluid_model(sections["fluid"])
    return sections


def _check_fluid_model(fluid: Mapping[str, Any]) -> None:
    """Build the fluid model once, so that its own range checks name the key now.

    A model checks its settings when it is built (``fluid_node.load_model``); without
    this the run would fail on the first fluid call, after the results file exists.
    """
    from fluid_node import load_model

    settings = {key: value for key, value in fluid.items() if key != "model"}
    try:
        load_model(fluid["model"], settings)
    except ValueError as error:
        message = str(error)
        named = [key for key in settings if f"'{key}'" in message] or [
            key for key in settings if re.search(rf"\b{re.escape(key)}\b", message)
        ]
        where = f"fluid.{named[0]} = {settings[named[0]]!r}" if named else "[fluid]"
        raise SceneError(
            f"{where} is rejected by fluid model {fluid['model']!r}: {error}"
        ) from None


def _checked(section: str, key: str, spec: Key, value: Any) -> Any:
    where = f"{section}.{key}"
    accepted = spec.accepted or f"a {spec.kind.__name__}"
    if spec.kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise SceneError(f"{where} must be a number ({accepted}), got {value!r}")
        value = float(value)
    elif spec.kind is int:
        if isinstance(value, bool) or not (
            isinstance(value, int) or (isinstance(value, float) and value.is_integer())
        ):
            raise SceneError(f"{where} must be an integer ({accepted}), got {value!r}")
        value = int(value)
    elif spec.kind is object:
        if isinstance(value, bool) or not isinstance(value, str | int | float):
            raise SceneError(f"{where} must be {accepted}, got {value!r}")
    elif spec.kind is list:
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise SceneError(f"{where} must be a list of strings ({accepted}), got {value!r}")
        value = list(value)
    elif not isinstance(value, spec.kind):
        raise SceneError(f"{where} must be {accepted}, got {value!r}")
    if spec.check is not None and not spec.check(value):
        raise SceneError(f"{where} = {value!r} is out of range: accepted {accepted}")
    return value


def _check_relations(sections: dict[str, dict[str, Any]]) -> None:
    run, geometry, inflow = sections["run"], sections["geometry"], sections["inflow"]
    if run["dt"] > run["t_end"]:
        raise SceneError(f"run.dt = {run['dt']} exceeds run.t_end = {run['t_end']}")
    if inflow["t2"] < inflow["t1"]:
        raise SceneError(
            f"inflow.t2 = {inflow['t2']} is out of range: accepted >= inflow.t1 = {inflow['t1']}"
        )
    if geometry["kind"] == "arc" and geometry["chord"] >= 2 * geometry["radius"]:
        raise SceneError(
            f"geometry.chord = {geometry['chord']} is out of range: accepted "
            f"< 2 * geometry.radius = {2 * geometry['radius']}"
        )
    final = inflow["final_volume"]
    if not isinstance(final, str):
        from coordinator.inflow import contour_measures

        initial = contour_measures(geometry)[2]
        if not final > initial:
            raise SceneError(
                f"inflow.final_volume = {final!r} is out of range: accepted > the initial "
                f"enclosed area {initial:.6g} of this geometry (the inflow inflates)"
            )


_TOML_ESCAPES = {"\\": "\\\\", '"': '\\"', "\n": "\\n", "\t": "\\t", "\r": "\\r",
                 "\b": "\\b", "\f": "\\f"}


def _toml_string(text: str) -> str:
    """``text`` as a TOML basic string: quotes, backslashes and control characters escaped."""
    out = []
    for char in text:
        if char in _TOML_ESCAPES:
            out.append(_TOML_ESCAPES[char])
        elif ord(char) < 0x20 or ord(char) == 0x7F:
            out.append(f"\\u{ord(char):04X}")
        else:
            out.append(char)
    return '"' + "".join(out) + '"'


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, float):
        return repr(value)  # validated finite; repr round-trips exactly
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return str(value)


def to_toml(sections: Mapping[str, Mapping[str, Any]]) -> str:
    """Write sections of scalars and lists as TOML text that ``tomllib`` reads back."""
    blocks = []
    for name, values in sections.items():
        lines = [f"[{name}]"] + [f"{key} = {_toml_value(v)}" for key, v in values.items()]
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks) + "\n"

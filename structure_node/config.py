"""The ``[geometry]`` and ``[structure]`` scene sections, declared here once
(docs/design.md#scene-files).

Each section is a frozen dataclass whose fields are its keys (``inflatables.settings.setting``:
type, default, accepted range and meaning). The scene schema (``coordinator/scene.py``) is
derived from ``GEOMETRY_SETTINGS`` and ``STRUCTURE_SETTINGS``, the declarations. A section
given as a mapping is checked once, where it enters (the scene file; the structure
component's ``instantiate``, which gets plain dicts over the wire), by
``inflatables.settings.build``: every key has a default, and an unknown key or a value out
of range raises ``SettingError`` (a ``ValueError``) whose message names the section, the key
and the accepted range. Code below that boundary reads the typed attributes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

from inflatables.settings import Setting, SettingError, build, declarations, setting
from structure_node.points_file import read_points
from structure_node.time_integrators import TIME_SCHEMES

__all__ = [
    "CONTACT_SETTINGS",
    "ContactSettings",
    "GEOMETRY_KINDS",
    "GEOMETRY_SETTINGS",
    "GeometrySettings",
    "HINGE_REFINEMENT_MAX",
    "INTERFACE_POINTS_MAX",
    "MAX_ELEMENTS",
    "MAX_FOLDS",
    "STRUCTURE_MODELS",
    "STRUCTURE_SETTINGS",
    "StructureSettings",
    "check_geometry_relations",
    "contact_settings",
    "obstacle_polylines",
]

HINGE_REFINEMENT_MAX = 12
"""Largest accepted geometry.hinge_refinement (the hinge elements about 2e-5 long on the
paper's case). The bending force is evaluated relative to each element
(``forms.BendingForce``): with the plain sparse product its round-off, d |x| / h^3, reached
the Newton residual at 12 levels and steps were rejected; relative to each element the
paper's case runs at 12 without rejection."""

INTERFACE_POINTS_MAX = 16
"""Largest accepted structure.interface_points (P1 interface segments per element)."""

MAX_ELEMENTS = 100_000
"""Upper bound of ``geometry.elements`` (a typo guard: the paper's cases use <= 153)."""

STRUCTURE_MODELS = ("string", "kirchhoff-love")
GEOMETRY_KINDS = ("pancake", "arc", "folded", "curve")
MAX_FOLDS = 64
"""Upper bound of ``geometry.folds`` (a typo guard)."""


def check_geometry_relations(geometry: GeometrySettings | Mapping[str, Any]) -> None:
    """The ranges that depend on another key (SettingError): 0 < chord < 2 radius; for
    the folded pancake straight layers of positive length, w > folds pi (r + layer_gap / 2);
    for the curve kind a readable points file
    (``structure_node.points_file.read_points``, whose ValueError names the defect).

    ``geometry``: the section, typed or as a mapping with every key (the scene's).
    """
    if not isinstance(geometry, Mapping):
        geometry = {key: getattr(geometry, key) for key in GEOMETRY_SETTINGS}
    chord, radius = geometry["chord"], geometry["radius"]
    if not chord < 2.0 * radius:
        raise SettingError(
            f"geometry.chord = {chord} is out of range: accepted "
            f"< 2 * geometry.radius = {2.0 * radius}"
        )
    if geometry["kind"] == "folded":
        folds, r, gap = geometry["folds"], geometry["r"], geometry["layer_gap"]
        shortest = folds * math.pi * (r + 0.5 * gap)
        if not geometry["w"] > shortest:
            raise SettingError(
                f"geometry.w = {geometry['w']} is out of range for {folds} folds: accepted > "
                f"folds * pi * (r + layer_gap / 2) = {shortest:.6g} (the folds' centre line; "
                "the layers between them need a positive length)")
    if geometry["kind"] == "curve":
        if not geometry["points_file"]:
            raise SettingError("geometry.points_file is required for geometry.kind = 'curve' "
                               "(a CSV file of x, y or a .npy array of shape (n, 2))")
        read_points(geometry["points_file"])


@dataclass(frozen=True)
class GeometrySettings:
    """The ``[geometry]`` keys (docs/design.md#pancake). Keys of the other kind are checked
    too (they must be valid numbers) but otherwise ignored; 0 < chord < 2 radius is checked
    on construction."""

    kind: str = setting("pancake", choices=GEOMETRY_KINDS,
                        doc="reference shape (docs/design.md#pancake, #geometry-kinds)")
    r: float = setting(1.0 / 3.0, low=0, low_open=True,
                       doc="pancake and folded: half-thickness")
    w: float = setting(9.0, low=0,
                       doc="pancake straight length; folded: the tube's centre-line length")
    elements: int = setting(64, low=2, high=MAX_ELEMENTS, doc="number of Hermite elements")
    grading: float = setting(
        4.0, low=0, doc="0 = uniform elements; > 0 refines towards the curved ends (folded: "
                        "the folds too; arc and curve: uniform)")
    nodes_at_joins: bool = setting(
        True, doc="pancake: element nodes on the four joins of arcs and straight edges "
                  "(folded: on every join, and at least 4 elements on each semicircle)")
    hinge_refinement: int = setting(
        8, low=0, high=HINGE_REFINEMENT_MAX,
        doc="the element at each hinge split geometrically into 1 + this many elements")
    radius: float = setting(1.0, low=0, low_open=True, doc="arc: circle radius")
    chord: float = setting(1.0, low=0, low_open=True, accepted="> 0 and < 2 radius",
                           doc="arc: inlet chord length")
    folds: int = setting(2, low=1, high=MAX_FOLDS,
                         doc="folded: folds of the tube (2: a Z of three layers)")
    layer_gap: float = setting(0.05, low=0, low_open=True,
                               doc="folded: gap between the walls of consecutive layers")
    points_file: str = setting(
        "", accepted="a file name (relative to the working directory)",
        doc="curve: CSV (x, y) or .npy (n, 2) file of the membrane's points, lower hinge "
            "first, upper hinge last, counter-clockwise")

    def __post_init__(self) -> None:
        check_geometry_relations(self)


@dataclass(frozen=True)
class StructureSettings:
    """The ``[structure]`` keys (docs/design.md#models)."""

    model: str = setting("string", choices=STRUCTURE_MODELS,
                         doc="membrane model (docs/design.md#models)")
    stiffness: float = setting(1.0, low=0, low_open=True,
                               doc="c, small-strain membrane stiffness")
    bending: float = setting(1e-6, low=0, doc="d, flexural regularisation")
    density: float = setting(1.0, low=0, low_open=True,
                             doc="fabric density per reference length")
    inertia: bool = setting(True, doc="false: quasi-static steps")
    time_scheme: str = setting(
        "backward-euler", choices=TIME_SCHEMES,
        doc="backward-euler (first order, the paper's damping), bdf2 or generalized-alpha "
            "(second order; structure_node/time_integrators.py)")
    rho_infinity: float = setting(
        0.8, low=0, high=1,
        doc="generalized-alpha: spectral radius at infinite frequency (1: no numerical "
            "damping, 0: the most)")
    quadrature_points: int = setting(
        6, low=4, high=20,
        doc="Gauss points per element (4 at least: the consistent mass matrix, of degree 6 "
            "on an element, is then exact)")
    newton_tolerance: float = setting(1e-10, low=0, high=1, low_open=True, high_open=True,
                                      doc="relative Newton residual")
    max_newton_iterations: int = setting(25, low=1, doc="Newton iterations before a discard")
    interface_points: int = setting(
        1, low=1, high=INTERFACE_POINTS_MAX,
        doc="P1 interface segments per element handed to the fluid "
            "(docs/design.md#interface-transfer)")
    strain_limit: float = setting(
        0.2, low=0, low_open=True,
        doc="small-strain band |nu - 1| of the membrane models: a run that leaves it warns "
            "once (or stops, strain_limit_stops)")
    strain_limit_stops: bool = setting(False,
                                       doc="true: a run whose stretch leaves the band stops")


GEOMETRY_SETTINGS: dict[str, Setting] = declarations(GeometrySettings)
"""The ``[geometry]`` keys (docs/design.md#pancake)."""

STRUCTURE_SETTINGS: dict[str, Setting] = declarations(StructureSettings)
"""The ``[structure]`` keys (docs/design.md#models)."""


@dataclass(frozen=True)
class ContactSettings:
    """The ``[contact]`` keys (docs/design.md#contact), and ``[[contact.obstacles]]``: the
    rigid obstacles, each a table with ``points``, a polyline of at least two [x, y]
    points (``obstacles`` is no declared setting: it is checked by
    :func:`contact_settings`)."""

    enabled: bool = setting(False, doc="frictionless self-contact and contact with the "
                                       "obstacles and the inlet chord (an IPC barrier)")
    dhat: float = setting(0.01, low=0, low_open=True,
                          doc="barrier distance: parts closer than this repel "
                              "(docs/design.md#contact)")
    stiffness: float = setting(
        1.0, low=0, low_open=True,
        doc="barrier pressure scale k: kappa = k / dhat, the contact pressure is 1.19 k at "
            "the gap dhat / 2")
    samples: int = setting(8, low=1, high=64,
                           doc="contact polyline points per element at most (about dhat "
                               "apart at least)")
    obstacles: tuple = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "obstacles", tuple(
            tuple(tuple(float(c) for c in point) for point in line) for line in self.obstacles))


CONTACT_SETTINGS: dict[str, Setting] = declarations(ContactSettings)
"""The declared ``[contact]`` keys (``obstacles`` apart, :func:`contact_settings`)."""


def obstacle_polylines(given: Any) -> list[list[list[float]]]:
    """``[[contact.obstacles]]`` checked: a list of tables, each with the one key
    ``points``, a list of at least two finite [x, y] (SettingError naming the obstacle)."""
    if not isinstance(given, list):
        raise SettingError(f"contact.obstacles must be an array of tables "
                           f"([[contact.obstacles]]), got {given!r}")
    lines = []
    for number, table in enumerate(given):
        where = f"contact.obstacles[{number}]"
        if not isinstance(table, Mapping) or set(table) != {"points"}:
            raise SettingError(f"{where} must be a table with the one key points, got "
                               f"{table!r}")
        points = table["points"]
        if (not isinstance(points, list) or len(points) < 2
                or not all(isinstance(p, list) and len(p) == 2
                           and all(isinstance(c, int | float) and not isinstance(c, bool)
                                   and math.isfinite(c) for c in p) for p in points)):
            raise SettingError(f"{where}.points must be at least two [x, y] points of "
                               f"finite numbers, got {points!r}")
        lines.append([[float(c) for c in p] for p in points])
    return lines


def contact_settings(given: Mapping[str, Any] | None) -> ContactSettings:
    """The ``[contact]`` section of a mapping, every key checked once (SettingError)."""
    given = dict(given or {})
    obstacles = obstacle_polylines(given.pop("obstacles", []))
    return replace(build(ContactSettings, "contact", given), obstacles=tuple(obstacles))

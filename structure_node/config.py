"""Validation of the `geometry` and `structure` scene sections (docs/design.md#scene-files).

Every key has a default; an unknown key or a value out of range raises `ValueError`
whose message names the section, the key and the accepted range.
"""

from __future__ import annotations

import math
from numbers import Integral, Real

__all__ = [
    "GEOMETRY_DEFAULTS",
    "HINGE_REFINEMENT_MAX",
    "INTERFACE_POINTS_MAX",
    "STRUCTURE_DEFAULTS",
    "STRUCTURE_MODELS",
    "TIME_SCHEMES",
    "validate_geometry",
    "validate_structure",
]

GEOMETRY_DEFAULTS: dict = {
    "kind": "pancake",
    "r": 1.0 / 3.0,
    "w": 9.0,
    "elements": 64,
    "grading": 4.0,
    "nodes_at_joins": True,
    "hinge_refinement": 8,
    "radius": 1.0,
    "chord": 1.0,
}

STRUCTURE_DEFAULTS: dict = {
    "model": "string",
    "stiffness": 1.0,
    "bending": 1e-6,
    "density": 1.0,
    "inertia": True,
    "time_scheme": "backward-euler",
    "quadrature_points": 6,
    "newton_tolerance": 1e-10,
    "max_newton_iterations": 25,
    "interface_points": 1,
}

HINGE_REFINEMENT_MAX = 12
"""Largest accepted geometry.hinge_refinement (the hinge elements about 2e-5 long on the
paper's case). The bending force is evaluated relative to each element
(``forms.BendingForce``): with the plain sparse product its round-off, d |x| / h^3, reached
the Newton residual at 12 levels and steps were rejected (measured 2026-12-16); now the
paper's case runs at 12 without rejection."""

INTERFACE_POINTS_MAX = 16
"""Largest accepted structure.interface_points (P1 interface segments per element)."""

STRUCTURE_MODELS = ("string", "kirchhoff-love")
TIME_SCHEMES = ("backward-euler", "bdf2")
GEOMETRY_KINDS = ("pancake", "arc")


def _with_defaults(section: str, given: dict | None, defaults: dict) -> dict:
    given = {} if given is None else dict(given)
    unknown = sorted(set(given) - set(defaults))
    if unknown:
        raise ValueError(
            f"{section}: unknown key(s) {', '.join(map(repr, unknown))}; "
            f"accepted keys: {', '.join(sorted(defaults))}"
        )
    return {**defaults, **given}


def _real(section: str, key: str, value, low: float, high: float = math.inf,
          low_open: bool = True, high_open: bool = True) -> float:
    """Check low <(=) value <(=) high for a finite real number; return it as float."""
    left = "(" if low_open else "["
    right = ")" if high_open else "]"
    accepted = f"a finite real number in {left}{low}, {high}{right}"
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value):
        raise ValueError(f"{section}.{key} = {value!r}: expected {accepted}")
    above = value > low if low_open else value >= low
    below = value < high if high_open else value <= high
    if not (above and below):
        raise ValueError(f"{section}.{key} = {value!r}: expected {accepted}")
    return float(value)


def _integer(section: str, key: str, value, low: int, high: int | None = None) -> int:
    accepted = f"an integer >= {low}" + ("" if high is None else f" and <= {high}")
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise ValueError(f"{section}.{key} = {value!r}: expected {accepted}")
    if value < low or (high is not None and value > high):
        raise ValueError(f"{section}.{key} = {value!r}: expected {accepted}")
    return int(value)


def _choice(section: str, key: str, value, accepted: tuple[str, ...]) -> str:
    if value not in accepted:
        raise ValueError(
            f"{section}.{key} = {value!r}: unknown; accepted: {', '.join(accepted)}"
        )
    return value


def validate_geometry(geometry: dict | None) -> dict:
    """Return the geometry section with defaults filled, checked key by key.

    kind in {pancake, arc}; r > 0; w >= 0; integer elements >= 2; grading >= 0;
    hinge_refinement an integer in 0..12; radius > 0; 0 < chord < 2 radius. Keys of the
    other kind are checked too (they must be valid numbers) but otherwise ignored.
    """
    g = _with_defaults("geometry", geometry, GEOMETRY_DEFAULTS)
    g["kind"] = _choice("geometry", "kind", g["kind"], GEOMETRY_KINDS)
    g["r"] = _real("geometry", "r", g["r"], 0.0)
    g["w"] = _real("geometry", "w", g["w"], 0.0, low_open=False)
    g["elements"] = _integer("geometry", "elements", g["elements"], 2)
    g["grading"] = _real("geometry", "grading", g["grading"], 0.0, low_open=False)
    if not isinstance(g["nodes_at_joins"], bool):
        raise ValueError(
            f"geometry.nodes_at_joins = {g['nodes_at_joins']!r}: expected true or false"
        )
    g["hinge_refinement"] = _integer("geometry", "hinge_refinement", g["hinge_refinement"],
                                     0, HINGE_REFINEMENT_MAX)
    g["radius"] = _real("geometry", "radius", g["radius"], 0.0)
    g["chord"] = _real("geometry", "chord", g["chord"], 0.0, 2.0 * g["radius"])
    return g


def validate_structure(structure: dict | None) -> dict:
    """Return the structure section with defaults filled, checked key by key.

    model in {string, kirchhoff-love}; stiffness c > 0; bending d >= 0; density > 0;
    inertia a bool; time_scheme in {backward-euler, bdf2}; quadrature_points an integer
    in [4, 20] (the consistent mass matrix, of degree 6 on an element, needs 4 Gauss
    points to be exact); 0 < newton_tolerance < 1; max_newton_iterations an integer >=
    1; interface_points an integer in 1..16 (P1 interface segments per element handed to
    the fluid, docs/design.md#interface-transfer).
    """
    s = _with_defaults("structure", structure, STRUCTURE_DEFAULTS)
    s["model"] = _choice("structure", "model", s["model"], STRUCTURE_MODELS)
    s["stiffness"] = _real("structure", "stiffness", s["stiffness"], 0.0)
    s["bending"] = _real("structure", "bending", s["bending"], 0.0, low_open=False)
    s["density"] = _real("structure", "density", s["density"], 0.0)
    if not isinstance(s["inertia"], bool):
        raise ValueError(f"structure.inertia = {s['inertia']!r}: expected true or false")
    s["time_scheme"] = _choice("structure", "time_scheme", s["time_scheme"], TIME_SCHEMES)
    s["quadrature_points"] = _integer(
        "structure", "quadrature_points", s["quadrature_points"], 4, 20
    )
    s["newton_tolerance"] = _real("structure", "newton_tolerance", s["newton_tolerance"],
                                  0.0, 1.0)
    s["max_newton_iterations"] = _integer(
        "structure", "max_newton_iterations", s["max_newton_iterations"], 1
    )
    k = s["interface_points"]
    if (isinstance(k, bool) or not isinstance(k, Integral)
            or not 1 <= k <= INTERFACE_POINTS_MAX):
        raise ValueError(f"structure.interface_points = {k!r}: expected an integer in "
                         f"1..{INTERFACE_POINTS_MAX} (P1 interface segments per element)")
    s["interface_points"] = int(k)
    return s

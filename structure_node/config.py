"""The `geometry` and `structure` scene sections: declared here, once (docs/design.md#scene-files).

Every key has a default; an unknown key or a value out of range raises `ValueError`
whose message names the section, the key and the accepted range. The scene schema
(``coordinator/scene.py``) is derived from ``GEOMETRY_SETTINGS`` and ``STRUCTURE_SETTINGS``.
"""

from __future__ import annotations

from inflatables.settings import Setting, check_all

__all__ = [
    "GEOMETRY_DEFAULTS",
    "GEOMETRY_KINDS",
    "GEOMETRY_SETTINGS",
    "HINGE_REFINEMENT_MAX",
    "INTERFACE_POINTS_MAX",
    "MAX_ELEMENTS",
    "STRUCTURE_DEFAULTS",
    "STRUCTURE_MODELS",
    "STRUCTURE_SETTINGS",
    "TIME_SCHEMES",
    "check_geometry_relations",
    "time_derivative_weights",
    "validate_geometry",
    "validate_structure",
]

HINGE_REFINEMENT_MAX = 12
"""Largest accepted geometry.hinge_refinement (the hinge elements about 2e-5 long on the
paper's case). The bending force is evaluated relative to each element
(``forms.BendingForce``): with the plain sparse product its round-off, d |x| / h^3, reached
the Newton residual at 12 levels and steps were rejected (measured 2026-12-16); now the
paper's case runs at 12 without rejection."""

INTERFACE_POINTS_MAX = 16
"""Largest accepted structure.interface_points (P1 interface segments per element)."""

MAX_ELEMENTS = 100_000
"""Upper bound of ``geometry.elements`` (a typo guard: the paper's cases use <= 153)."""

STRUCTURE_MODELS = ("string", "kirchhoff-love")
TIME_SCHEMES = ("backward-euler", "bdf2")
GEOMETRY_KINDS = ("pancake", "arc")


def time_derivative_weights(scheme: str, dt: float,
                            previous_dt: float = 0.0) -> tuple[float, float, float]:
    """Weights (c0, c1, c2) of y'(t_{n+1}) ~ c0 y_{n+1} + c1 y_n + c2 y_{n-1}.

    Backward Euler: (1, -1, 0) / dt. BDF2 with the step ratio w = dt / previous_dt,

        c0 = (1 + 2 w) / ((1 + w) dt),  c1 = -(1 + w) / dt,  c2 = w^2 / ((1 + w) dt)

    ((3/2, -2, 1/2) / dt for equal steps; zero-stable for w < 1 + sqrt 2, and a doubled
    step after halvings has w = 2). Without a previous step (previous_dt = 0, the first
    step) BDF2 starts with backward Euler. The weights of every scheme sum to zero.
    """
    if scheme == "backward-euler" or previous_dt <= 0.0:
        return 1.0 / dt, -1.0 / dt, 0.0
    ratio = dt / previous_dt
    return ((1.0 + 2.0 * ratio) / ((1.0 + ratio) * dt), -(1.0 + ratio) / dt,
            ratio**2 / ((1.0 + ratio) * dt))


GEOMETRY_SETTINGS: dict[str, Setting] = {
    "kind": Setting(str, "pancake", choices=GEOMETRY_KINDS,
                    doc="reference shape (docs/design.md#pancake)"),
    "r": Setting(float, 1.0 / 3.0, low=0, low_open=True, doc="pancake half-thickness"),
    "w": Setting(float, 9.0, low=0, doc="pancake straight length"),
    "elements": Setting(int, 64, low=2, high=MAX_ELEMENTS, doc="number of Hermite elements"),
    "grading": Setting(float, 4.0, low=0,
                       doc="0 = uniform elements; > 0 refines towards the curved ends"),
    "nodes_at_joins": Setting(
        bool, True,
        doc="pancake: element nodes on the four joins of arcs and straight edges"),
    "hinge_refinement": Setting(
        int, 8, low=0, high=HINGE_REFINEMENT_MAX,
        doc="the element at each hinge split geometrically into 1 + this many elements"),
    "radius": Setting(float, 1.0, low=0, low_open=True, doc="arc: circle radius"),
    "chord": Setting(float, 1.0, low=0, low_open=True, accepted="> 0 and < 2 radius",
                     doc="arc: inlet chord length"),
}
"""The ``[geometry]`` keys (docs/design.md#pancake)."""

STRUCTURE_SETTINGS: dict[str, Setting] = {
    "model": Setting(str, "string", choices=STRUCTURE_MODELS,
                     doc="membrane model (docs/design.md#models)"),
    "stiffness": Setting(float, 1.0, low=0, low_open=True,
                         doc="c, small-strain membrane stiffness"),
    "bending": Setting(float, 1e-6, low=0, doc="d, flexural regularisation"),
    "density": Setting(float, 1.0, low=0, low_open=True,
                       doc="fabric density per reference length"),
    "inertia": Setting(bool, True, doc="false: quasi-static steps"),
    "time_scheme": Setting(
        str, "backward-euler", choices=TIME_SCHEMES,
        doc="backward-euler (first order, the paper's damping) or bdf2 (second order)"),
    "quadrature_points": Setting(
        int, 6, low=4, high=20,
        doc="Gauss points per element (4 at least: the consistent mass matrix, of degree 6 "
            "on an element, is then exact)"),
    "newton_tolerance": Setting(float, 1e-10, low=0, high=1, low_open=True, high_open=True,
                                doc="relative Newton residual"),
    "max_newton_iterations": Setting(int, 25, low=1, doc="Newton iterations before a discard"),
    "interface_points": Setting(
        int, 1, low=1, high=INTERFACE_POINTS_MAX,
        doc="P1 interface segments per element handed to the fluid "
            "(docs/design.md#interface-transfer)"),
    "strain_limit": Setting(
        float, 0.2, low=0, low_open=True,
        doc="small-strain band |nu - 1| of the membrane models: a run that leaves it warns "
            "once (or stops, strain_limit_stops)"),
    "strain_limit_stops": Setting(bool, False,
                                  doc="true: a run whose stretch leaves the band stops"),
}
"""The ``[structure]`` keys (docs/design.md#models)."""

GEOMETRY_DEFAULTS: dict = {key: s.default for key, s in GEOMETRY_SETTINGS.items()}
STRUCTURE_DEFAULTS: dict = {key: s.default for key, s in STRUCTURE_SETTINGS.items()}


def _with_defaults(section: str, given: dict | None, settings: dict[str, Setting]) -> dict:
    given = {} if given is None else dict(given)
    unknown = sorted(set(given) - set(settings))
    if unknown:
        raise ValueError(
            f"{section}: unknown key(s) {', '.join(map(repr, unknown))}; "
            f"accepted keys: {', '.join(sorted(settings))}"
        )
    return check_all(section, settings, given)


def check_geometry_relations(g: dict) -> None:
    """The range that depends on another key: 0 < chord < 2 radius (ValueError)."""
    if not g["chord"] < 2.0 * g["radius"]:
        raise ValueError(
            f"geometry.chord = {g['chord']} is out of range: accepted "
            f"< 2 * geometry.radius = {2.0 * g['radius']}"
        )


def validate_geometry(geometry: dict | None) -> dict:
    """Return the geometry section with defaults filled, checked key by key
    (``GEOMETRY_SETTINGS``) and for 0 < chord < 2 radius. Keys of the other kind are
    checked too (they must be valid numbers) but otherwise ignored.
    """
    g = _with_defaults("geometry", geometry, GEOMETRY_SETTINGS)
    check_geometry_relations(g)
    return g


def validate_structure(structure: dict | None) -> dict:
    """Return the structure section with defaults filled, checked key by key
    (``STRUCTURE_SETTINGS``)."""
    return _with_defaults("structure", structure, STRUCTURE_SETTINGS)

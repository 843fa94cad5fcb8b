"""Fluid models: uniform pressure, potential flow and Stokes flow (docs/design.md#models).

Every model maps the wall interface (nodes X, velocities U, hinge to hinge,
counter-clockwise) and the inflow ``{"flux": Q}`` to the traction by the fluid on
the wall at the nodes (force per current length, positive pressure along the
outward normal), gauged so that its mean normal part over the whole closed fluid
boundary (wall + inlet) vanishes:

    sum_i T_i . m_i = 0,   m_i = (h_{i-1} n_{i-1} + h_i n_i) / 2,

the exact integral of the piecewise linear traction against the panel normals.

Closed fluid boundary
---------------------
The wall nodes are followed by the inlet, the straight segment from X[-1] back to X[0],
split into ``inlet_panels`` equal panels whose two end panels (at the hinges) are split
geometrically ``inlet_refinement`` times (:func:`inlet_fractions`), as the membrane's hinge
elements are (``geometry.hinge_refinement``). The node distribution is fixed when the model
is built, never derived from the wall. On the inlet nodes the velocity is the parabola along
the inward inlet
normal,

    u_in(s) = -alpha sigma(s) n_in,   sigma(s) = 4 s (r - s) / r^2,

with alpha = Q / sum_k sigma(s_k) w_k (w_k = (h_{k-1} + h_k) / 2 the nodal weights of
the inlet panels), so that the inlet's discrete P1 flux is exactly Q (the nominal
Q / (2 r / 3) up to the trapezoid rule's error). The inlet velocity depends on Q alone,
never on the wall's motion.

Discrete compatibility (docs/design.md#interface-transfer). With P1 velocities the
discrete outward flux of panel j is Phi_j = h_j n_j . (V_j + V_{j+1}) / 2. The polygon
through the wall nodes misses the motion of the membrane between them (early in an
inflation the curve bulges out between nodes that move in, and the P1 wall flux can
even have the wrong sign), so the structure also sends the exact flux F_j of its piece
of membrane between the nodes of every wall panel (``panel_flux``). Each wall panel then
carries a normal bubble that makes up the difference,

    V(xi) = (1 - xi) V_j + xi V_{j+1} + beta_j n_j 6 xi (1 - xi),   h_j beta_j = F_j - Phi_j,

so the fluid's wall flux equals the membrane's panel by panel. Without ``panel_flux``
(a plain polygon from a script) beta = 0. The wall flux F_wall (the sum of the panel
fluxes, including the wall nodes' share of the two inlet end panels) then differs from
the inflow Q by round-off in a coupled run (the structure meets the target volume to
1e-12); whatever the difference, it is closed on the WALL by a uniform normal velocity
u_c along the nodal normals n_i at the interior wall nodes (the hinges are fixed),

    V_i = U_i + u_c n_i,   u_c = (Q - F_wall) / sum_{i interior} m_i . n_i,

the denominator being the P1 flux of a unit normal velocity field, so that the closed
boundary's flux vanishes to round-off. The reported mismatch is against the inflow,

    flux_mismatch = |F_wall - Q| / |Q|

(against the gross wall motion int_wall |U . n| ds when Q = 0; 0 at rest), and a
mismatch above ``compatibility_tolerance`` raises :class:`StepRejected` instead of
solving an incompatible problem. :meth:`FluidModel.traction_on_closed_contour` has no
inlet: its mismatch is |F| / int |V . n| ds with the same tolerance, and the data are
used as given.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any, ClassVar, NamedTuple

import numpy as np

from inflatables.settings import Setting, check_all, permissive

from .operators import (
    THREADED_PAIRS,
    laplace_collocation_system,
    laplace_interior_field,
    plain_array,
    split_topology,
    stokes_collocation_system,
    stokes_interior_field,
)
from .panels import (
    COLLINEAR_TOLERANCE,
    REPEATED_TOLERANCE,
    Panels,
    following,
    previous,
    raise_defect,
)

__all__ = [
    "FluidModel",
    "UniformPressure",
    "PotentialFlow",
    "StokesFlow",
    "resolve_config",
    "model_settings",
    "settings_from_defaults",
    "INLET_SETTINGS",
    "inlet_contour",
    "StepRejected",
]

def resolve_config(name: str, defaults: dict[str, Any], config: dict[str, Any]) -> dict[str, Any]:
    """Fill ``config`` with ``defaults``; reject unknown keys (naming them and the accepted ones).

    A ``model`` key is accepted when it equals ``name`` (a whole scene section).
    """
    config = dict(config or {})
    if "model" in config:
        if config.pop("model") != name:
            raise ValueError(f"fluid config key 'model' does not match the model {name!r}")
    unknown = sorted(set(config) - set(defaults))
    if unknown:
        raise ValueError(
            f"unknown fluid config key(s) {unknown} for model {name!r}; "
            f"accepted keys: {sorted(defaults)}"
        )
    return {**defaults, **config}


INLET_PANELS_MAX = 4096
"""Largest accepted inlet_panels (a typo guard)."""

INLET_REFINEMENT_MAX = 10
"""Largest accepted inlet_refinement. Measured (2026-12-16): at 12 the traction's
sensitivity to round-off in X (4e-6 relative) exceeds the coupling tolerance 1e-6 and the
coupling stalls; up to 10 it stays below 1e-6."""

INLET_SETTINGS: dict[str, Setting] = {
    "inlet_panels": Setting(int, 12, low=2, high=INLET_PANELS_MAX,
                            doc="equal panels of the inlet segment (:func:`inlet_fractions`)"),
    "inlet_refinement": Setting(int, 6, low=0, high=INLET_REFINEMENT_MAX,
                                doc="how often the inlet's two end panels are halved"),
    "compatibility_tolerance": Setting(
        float, 0.5, low=0, low_open=True,
        doc="largest relative flux mismatch before a step is rejected"),
}
"""The keys of every model that closes the wall with the inlet (:class:`FluidModel`)."""

VISCOSITY = Setting(float, 5e-3, low=0, low_open=True, doc="Stokes viscosity mu")
DENSITY = Setting(float, 1.0, low=0, low_open=True,
                  doc="fluid density rho (the Bernoulli pressure)")

KNOWN_SETTINGS: dict[str, Setting] = {"viscosity": VISCOSITY, "density": DENSITY,
                                      **INLET_SETTINGS}
"""The built-in models' keys by name: a plugin's ``defaults`` key of one of these names
keeps its range (with the plugin's default), see :func:`settings_from_defaults`."""


def settings_from_defaults(defaults: dict[str, Any], owner: str = "") -> dict[str, Setting]:
    """The declaration of a model known only by its ``defaults`` dict (a plugin): a key
    of the built-ins keeps their range, any other accepts a value of its default's type."""
    return {key: (replace(KNOWN_SETTINGS[key], default=value) if key in KNOWN_SETTINGS
                  else permissive(value, f"{owner} setting".strip()))
            for key, value in defaults.items()}


def model_settings(cls: type) -> dict[str, Setting]:
    """The keys a model class declares: its ``settings`` (a dict of ``Setting``), else
    derived from its ``defaults`` dict, else none."""
    settings = getattr(cls, "settings", None)
    if isinstance(settings, dict) and all(isinstance(s, Setting) for s in settings.values()):
        return dict(settings)
    return settings_from_defaults(dict(getattr(cls, "defaults", None) or {}),
                                  getattr(cls, "name", ""))


class StepRejected(ValueError):
    """Per-step data a smaller time step can cure (an FMI ``discard``, docs/design.md#components).

    Non-finite or invalid (self-intersecting, clockwise, ...) interface geometry,
    incompatible boundary flux, non-finite solver results.
    """


NOT_FINITE = "{name} must be finite (found NaN or inf)"
"""The message of a StepRejected (ValueError for points) for an array with a NaN or inf."""


def _nodal_array(value: Any, name: str, shape: tuple[int, ...] | None = None,
                 finite: bool = True) -> np.ndarray:
    """``value`` as a float (n, 2) array (of ``shape`` if given; ValueError otherwise),
    checked to be finite (StepRejected, :data:`NOT_FINITE`) unless ``finite`` is False
    (the caller checks)."""
    array = np.asarray(value, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(f"{name} must have shape (n, 2), got {array.shape}")
    if shape is not None and array.shape != shape:
        raise ValueError(f"{name} must have the shape of the nodes {shape}, got {array.shape}")
    if finite and not np.isfinite(array).all():
        raise StepRejected(NOT_FINITE.format(name=name))
    return array


def _points(points: Any) -> np.ndarray:
    """Evaluation points as a finite (m, 2) float array (ValueError otherwise)."""
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 2:
        raise ValueError(f"points must have shape (m, 2), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(NOT_FINITE.format(name="points"))
    return array


def _flux(inflow: dict[str, Any]) -> float:
    if not isinstance(inflow, dict):
        raise ValueError(
            "inflow must be a dict with the key 'flux' (area per time), got "
            f"{type(inflow).__name__}"
        )
    if "flux" not in inflow:
        raise ValueError(
            f"inflow lacks the key 'flux' (area per time into the enclosure); got keys "
            f"{sorted(map(str, inflow))}"
        )
    flux = inflow["flux"]
    if isinstance(flux, bool) or not isinstance(flux, (int, float, np.floating)):
        raise ValueError(f"inflow key 'flux' must be a finite number, got {flux!r}")
    if not math.isfinite(flux):
        raise ValueError(f"inflow key 'flux' must be finite, got {flux!r}")
    return float(flux)


class _LinearAlgebra(NamedTuple):
    getrf: Callable
    getrs: Callable
    idamax: Callable


@functools.cache
def _linear_algebra() -> _LinearAlgebra:
    """LAPACK's dgetrf and dgetrs and BLAS's idamax (scipy's wrappers), imported on the
    first solve: a coordinator that loads a scene (the models' settings) need not load
    scipy (0.3 s) before it launches its nodes."""
    from scipy.linalg import blas, lapack

    return _LinearAlgebra(lapack.dgetrf, lapack.dgetrs, blas.idamax)


def _idamax(values: np.ndarray) -> int:
    """Index of the entry of largest magnitude (BLAS idamax: a NaN counts as the largest)."""
    return _linear_algebra().idamax(values)


@functools.cache
def _closed_wall():
    """:func:`fluid_node.kernels.polygon.closed_wall` (compiled; the module, and numba,
    imported on the first call)."""
    from .kernels.polygon import closed_wall

    return closed_wall


@functools.cache
def _stokes_kernels():
    """:func:`fluid_node.kernels.stokes.stokes_system` and
    :func:`fluid_node.kernels.stokes.stokes_border` (compiled; the module, and numba,
    imported on the first call)."""
    from .kernels.stokes import stokes_border, stokes_system

    return stokes_system, stokes_border


def _max_row_sum(matrix: np.ndarray) -> float:
    """|A|_inf = max_i sum_j |a_ij| (:func:`fluid_node.kernels.dense.max_row_sum`, compiled;
    the module, and numba, imported on the first call)."""
    from .kernels.dense import max_row_sum

    return max_row_sum(matrix)


def _solve_checked(system: np.ndarray, rhs: np.ndarray, model: str,
                   reused: ReusedFactorization | None = None,
                   anchor: np.ndarray | None = None) -> np.ndarray:
    """Solve the dense system, with a singular system or a non-finite solution (the traction
    or the constraint multipliers) raised as :class:`StepRejected` instead of returned.

    ``reused``: earlier factors (:class:`ReusedFactorization`), refined to this system,
    which belongs to the wall ``anchor`` (``system`` is left as it is); None: a direct LU
    solve (LAPACK getrf/getrs), whose factors overwrite ``system`` (:func:`_factorized`)."""
    try:
        solution = (reused.solve(system, rhs, anchor) if reused is not None
                    else _factorized(system).solve(rhs))
    except np.linalg.LinAlgError as error:
        raise StepRejected(f"{model} boundary-element system is singular ({error})") from error
    if not np.isfinite(solution).all():
        bad = int(np.count_nonzero(~np.isfinite(solution)))
        raise StepRejected(
            f"{model} boundary-element solve gave {bad} non-finite value(s) in the traction "
            "or the constraint multipliers (a near-singular system)"
        )
    return solution


class _LU:
    """LAPACK LU factors (getrf) of the transpose of a square matrix A, P A^T = L U, in a
    Fortran-ordered array; :meth:`solve` applies A^-1 (getrs with ``trans``: A x = b is
    (A^T)^T x = b)."""

    def __init__(self, lu: np.ndarray, pivots: np.ndarray) -> None:
        self.lu, self.pivots = lu, pivots

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        x, info = _linear_algebra().getrs(self.lu, self.pivots, rhs, trans=1)
        if info != 0:  # pragma: no cover - getrs fails only on bad arguments
            raise np.linalg.LinAlgError(f"getrs info {info}")
        return x


def _factorized(system: np.ndarray) -> _LU:
    """LU factors of ``system``, in its own storage (overwritten) when it is a C-ordered
    float64 array, as the models' systems are (any other array is copied first);
    LinAlgError when a pivot is exactly zero.

    LAPACK works on Fortran-ordered (column-major) arrays, and the transpose of a
    C-ordered array is one: A^T is factorized where A is, so no Fortran-ordered copy of A
    is made. Partial pivoting on A^T is a stable LU like that of A; the two solutions
    differ by round-off times the condition number. The factors depend on the values
    only, not on where the array lies (OpenBLAS's getrf on one thread), which the
    bit-for-bit claims of the models rest on (a direct solve and a reused factorization
    of the same system, a restart).
    """
    transposed = np.ascontiguousarray(system, dtype=np.float64).T
    lu, pivots, info = _linear_algebra().getrf(transposed, overwrite_a=True)
    if info > 0:
        raise np.linalg.LinAlgError(f"exactly zero pivot {info} of {len(system)}")
    if info < 0:  # pragma: no cover - getrf fails only on bad arguments
        raise np.linalg.LinAlgError(f"getrf info {info}")
    return _LU(lu, pivots)


class ReusedFactorization:
    """LU factors of an earlier dense system, reused by iterative refinement.

    From one coupling iteration or time step to the next the wall moves a little, so
    the systems A_k x = b_k of successive solves differ little, and the LU factors of an
    earlier one, A_0, make an excellent preconditioner: iterative refinement

        x <- x + A_0^{-1} (b_k - A_k x),    starting from x = A_0^{-1} b_k,

    contracts by about |A_0^{-1} (A_k - A_0)| per pass. It stops once the residual is at
    round-off, |b_k - A_k x|_inf <= ROUNDOFF (|A_k|_inf |x|_inf + |b_k|_inf): the backward
    error of a direct LU solve, so the answer is the direct one to round-off times the
    condition number (measured: docs/design.md#performance), at O(N^2) per pass instead
    of the O(N^3) of a factorization. A system that the old factors do not bring to
    round-off within max(REFRESH_AFTER, N / PASSES_PER_UNKNOWN) passes (a pass costs
    about 1/40 of a factorization of N unknowns here: BLAS-2 against LAPACK's BLAS-3), or
    whose residual a pass fails to halve, is factorized afresh and solved with its own
    factors, which serve the later solves.

    The factors are part of the model's state: :attr:`anchor` is the wall (X) whose
    system they factorize, and a model restored from it (:meth:`FluidModel.restore_factors`)
    re-assembles and re-factorizes that system bit for bit, so a restarted or resumed run
    repeats the uninterrupted one exactly.
    """

    REFRESH_AFTER = 4
    PASSES_PER_UNKNOWN = 40
    ROUNDOFF = 4.0 * np.finfo(np.float64).eps

    def __init__(self) -> None:
        self.factors: _LU | None = None
        self.anchor: np.ndarray | None = None
        self.refinements = 0
        self.factorizations = 0

    def solve(self, system: np.ndarray, rhs: np.ndarray, anchor: np.ndarray) -> np.ndarray:
        """x with system @ x = rhs to round-off (``system`` is not modified); ``anchor``:
        the wall X the system belongs to (kept when it is factorized). Factors of a system
        of another size (another node count) are not tried: the system is factorized."""
        self.refinements = 0
        if self.factors is not None and self.factors.lu.shape == system.shape:
            x = self._refined(system, rhs)
            if x is not None:
                return x
        # The new factors go into the array of the old ones when it has the size, a copy
        # of the system in its own (C) order, so that they are the factors a direct
        # solve of the same system makes, bit for bit (a model's flow_field and its
        # solve give the same traction). No fresh array: one of the size of the
        # factorization costs its page faults (0.80 against 0.33 ms for a factorization
        # of 215 unknowns on the development machine, fresh against reused). The old
        # factors are dropped first (a singular system leaves none, and a system of
        # another size is allocated after the old factors are freed).
        old = self.factors
        storage = old.lu.T if old is not None and old.lu.shape == system.shape else None
        self.factors = self.anchor = old = None
        if storage is None:
            storage = np.empty(system.shape)
        np.copyto(storage, system)
        self.factors = _factorized(storage)
        self.anchor = np.array(anchor, dtype=np.float64)
        self.factorizations += 1
        return self.factors.solve(rhs)

    def _refined(self, system: np.ndarray, rhs: np.ndarray) -> np.ndarray | None:
        """x refined from the old factors to round-off, None when they do not get there
        (the sizes are max norms: BLAS idamax picks the entry, a NaN counting as the
        largest; |A_k|_inf from :func:`fluid_node.kernels.dense.max_row_sum`)."""
        scale = _max_row_sum(system)
        b_norm = abs(float(rhs[_idamax(rhs)]))
        most = max(self.REFRESH_AFTER, len(rhs) // self.PASSES_PER_UNKNOWN)
        x = self.factors.solve(rhs)
        previous, passes = math.inf, 0
        while True:
            residual = rhs - system @ x
            size = abs(float(residual[_idamax(residual)]))
            x_norm = abs(float(x[_idamax(x)]))
            if size <= self.ROUNDOFF * (scale * x_norm + b_norm):
                self.refinements = passes
                return x
            if passes == most or not size <= 0.5 * previous:
                return None
            x += self.factors.solve(residual)
            previous, passes = size, passes + 1


def _relative(mismatch: float, scale: float) -> float:
    return 0.0 if scale == 0.0 else abs(mismatch) / scale


def inlet_fractions(m: int, levels: int) -> np.ndarray:
    """Fractions 0 = f_0 < ... < f_M = 1 of the inlet nodes along the chord, from the
    upper hinge X[-1] to the lower X[0]: m equal panels, the two end panels split at
    2^-j of their length from the hinge, j = 1..levels (M = m + 2 levels panels, the
    smallest 1 / (m 2^levels)). Why: the traction is singular at the hinges,
    docs/design.md#hinges."""
    halves = 0.5 ** np.arange(levels, 0, -1) / m
    uniform = np.arange(1, m) / m
    return np.concatenate(([0.0], halves, uniform, 1.0 - halves[::-1], [1.0]))


def inlet_contour(
    X: np.ndarray, U: np.ndarray, flux: float, fractions: np.ndarray | None = None,
    panel_flux: np.ndarray | None = None,
) -> tuple[Panels, np.ndarray, np.ndarray, dict[str, float]]:
    """Close the wall with the inlet and build compatible boundary velocities.

    The arithmetic and the closed polygon's checks are compiled
    (:func:`fluid_node.kernels.polygon.closed_wall`, imported, with numba, on the first
    call); the messages are here (those of :class:`Panels` for the polygon).

    Parameters
    ----------
    X, U : (n, 2) wall nodes (lower hinge to upper hinge, counter-clockwise) and velocities.
    flux : Q, area per time into the enclosure.
    fractions : (m + 1,) inlet node positions along the chord, :func:`inlet_fractions`
        (default: the models' default inlet).
    panel_flux : (n - 1,), optional
        F_j, the membrane's flux between wall nodes j and j + 1 (module docstring).

    Returns
    -------
    panels : the closed polygon's panels, wall nodes first, then the m - 1 inlet nodes.
    V : (n + m - 1, 2) nodal velocities: the inlet parabola carrying exactly Q, the wall
        velocities U plus the normal correction u_c n_i at the interior wall nodes, so
        that the discrete boundary flux vanishes (module docstring).
    bubble : (n + m - 1,) beta_j of every panel of the closed polygon (0 on the inlet).
    diagnostics : flux_mismatch, wall_flux (F_wall, uncorrected), inflow (Q),
        inlet_amplitude (alpha, the inlet's centre speed), wall_correction (u_c),
        inlet_panels.

    Raises
    ------
    StepRejected
        A NaN or inf in X, U or panel_flux, coinciding hinges, an invalid or
        self-intersecting closed polygon, or a closed polygon without any wall node that
        could carry the correction.
    ValueError
        X and U of different shapes or not (n, 2), panel_flux not (n - 1,).
    """
    if fractions is None:
        fractions = inlet_fractions(INLET_SETTINGS["inlet_panels"].default,
                                    INLET_SETTINGS["inlet_refinement"].default)
    m = len(fractions) - 1
    X, U, fractions = (np.ascontiguousarray(a, dtype=np.float64) for a in (X, U, fractions))
    if X.ndim != 2 or X.shape[1] != 2 or U.shape != X.shape:
        raise ValueError(f"X and U must have one shape (n, 2), got {X.shape} and {U.shape}")
    if panel_flux is None:
        panel_flux = np.empty(0)
    else:
        panel_flux = np.ascontiguousarray(panel_flux, dtype=np.float64)
        if panel_flux.shape != (len(X) - 1,):
            raise ValueError(f"panel_flux must have one value per wall panel, shape "
                             f"({len(X) - 1},), got {panel_flux.shape}")
    (not_finite, r, defect, first, second, area, P, lengths, tangents, normals, node_weights,
     normal_weights, node_tangents, node_normals, V, bubble, finite, wall_flux, size,
     amplitude, unit_flux, correction) = _closed_wall()(
        X, U, fractions, panel_flux, float(flux), REPEATED_TOLERANCE, COLLINEAR_TOLERANCE)
    if not_finite:
        raise StepRejected(NOT_FINITE.format(name="X" if not_finite == 1 else "U"))
    if r == 0.0:
        raise StepRejected("X: the hinges X[0] and X[-1] coincide; the inlet needs length > 0")
    if defect:
        try:
            raise_defect(defect, first, second, area, P, "X (wall closed by the inlet)")
        except ValueError as error:
            raise StepRejected(str(error)) from error
    panels = Panels.from_frame(P, lengths, tangents, normals, node_weights, normal_weights,
                               node_tangents, node_normals)
    if not finite:
        raise StepRejected(NOT_FINITE.format(name="panel_flux"))
    if not unit_flux > 0.0:
        raise StepRejected(
            f"X: the wall's interior nodes carry no outward normal flux (P1 flux of a unit "
            f"normal velocity = {unit_flux:.3e}); the wall flux cannot be corrected"
        )
    diagnostics = {
        "flux_mismatch": _relative(wall_flux - flux, abs(flux) if flux else size),
        "wall_flux": wall_flux,
        "inflow": flux,
        "inlet_amplitude": amplitude,
        "wall_correction": correction,
        "inlet_panels": float(m),
    }
    return panels, V, bubble, diagnostics


class FluidModel:
    """Common interface of the fluid models (plugins follow the same shape).

    Parameters
    ----------
    config : dict
        Model keys (see ``defaults``); missing keys take their defaults, unknown keys
        raise ValueError.
    """

    name: ClassVar[str] = "base"
    settings: ClassVar[dict[str, Setting]] = INLET_SETTINGS
    defaults: ClassVar[dict[str, Any]] = {key: s.default for key, s in INLET_SETTINGS.items()}

    def __init_subclass__(cls, **kwargs: Any) -> None:
        """``defaults`` follows a subclass's ``settings``; a subclass that still declares
        only ``defaults`` (the older plugin API) gets ``settings`` derived from it."""
        super().__init_subclass__(**kwargs)
        if "settings" in cls.__dict__:
            cls.defaults = {key: s.default for key, s in cls.settings.items()}
        elif "defaults" in cls.__dict__:
            cls.settings = settings_from_defaults(cls.defaults, cls.name)

    def __init__(self, config: dict[str, Any] | None = None) -> None:
        config = resolve_config(self.name, self.defaults, config or {})
        self.config = check_all("fluid", self.settings, config)
        for key in ("viscosity", "density", "compatibility_tolerance"):
            if key in self.config:
                setattr(self, key, self.config[key])
        if "inlet_panels" in self.config:
            self.inlet_fractions = inlet_fractions(self.config["inlet_panels"],
                                                   self.config["inlet_refinement"])
        self.last_diagnostics: dict[str, float] = {}
        self._reused: ReusedFactorization | None = None

    def reuse_factors(self) -> None:
        """From now on :meth:`solve` reuses the LU factors of an earlier solve by iterative
        refinement (:class:`ReusedFactorization`), for the coupling iterations and time
        steps of a run: the fluid component turns this on. Without it every solve is a
        direct one."""
        if self._reused is None:
            self._reused = ReusedFactorization()

    def factors_anchor(self) -> np.ndarray | None:
        """The wall X whose system the reused factors factorize (None: no factors), the
        model's only state (:meth:`restore_factors`)."""
        return None if self._reused is None else self._reused.anchor

    def restore_factors(self, anchor: np.ndarray | None) -> None:
        """Continue with the factors of :meth:`factors_anchor`: the system of the wall
        ``anchor`` is assembled and factorized again, bit for bit the same (None: no
        factors). Needs :meth:`reuse_factors`."""
        if self._reused is None:
            raise ValueError("restore_factors: the model does not reuse factors "
                             "(call reuse_factors first)")
        self._reused = ReusedFactorization()
        if anchor is not None:
            X = _nodal_array(anchor, "anchor")
            self.solve(X, np.zeros_like(X), {"flux": 0.0})

    #: Dense float64 matrices of the size of the model's system held at once (the
    #: bordered system and the LU factors); 0: no dense system.
    dense_matrices: ClassVar[int] = 0
    #: Unknowns per boundary node of the dense system.
    unknowns_per_node: ClassVar[int] = 1

    def dense_bytes(self, wall_nodes: int) -> int:
        """Estimated peak memory of the dense boundary-element matrices for a wall of
        ``wall_nodes`` nodes closed by the model's inlet (they grow as N^2)."""
        inlet = len(getattr(self, "inlet_fractions", ())) - 2
        unknowns = self.unknowns_per_node * (wall_nodes + max(inlet, 0) + 2) + 3
        return int(self.dense_matrices * 8 * unknowns**2)

    def solve(self, X: np.ndarray, U: np.ndarray, inflow: dict[str, Any],
              panel_flux: np.ndarray | None = None) -> np.ndarray:
        """Traction (n, 2) by the fluid on the wall nodes X with velocities U.

        The wall is closed by the inlet carrying ``inflow["flux"]``; ``panel_flux``
        (n - 1,), the membrane's flux between consecutive wall nodes, adds the normal
        bubbles that make every wall panel carry it (module docstring). The gauge is
        taken over the whole closed boundary.
        """
        panels, V, bubble, hinges, diagnostics = self._wall_problem(X, U, inflow, panel_flux)
        traction, core, _ = self._closed_contour(panels, V, hinges, bubble, self._reused, X)
        self.last_diagnostics = {**core, **diagnostics}
        return traction[: len(U)]

    def interior(self, X: np.ndarray, U: np.ndarray, inflow: dict[str, Any], points: np.ndarray,
                 panel_flux: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Velocity and pressure inside the enclosure (docs/design.md#interior-flow).

        Solves the boundary problem of :meth:`solve` (same arguments, same checks) and
        evaluates the representation formula of the model at ``points`` (m, 2), every
        panel integral in closed form, so points a small fraction of a panel length from
        the wall are accurate. The pressure is in the gauge of the wall traction.

        Returns
        -------
        dict with ``velocity`` (m, 2), ``pressure`` (m,), ``traction`` (n, 2) (what
        :meth:`solve` returns) and, for potential flow, ``potential`` (m,). Points that
        are not inside the closed contour (wall + inlet), or lie on it (within
        ``fluid_node.operators.ON_BOUNDARY`` of its perimeter), get NaN.

        Raises
        ------
        StepRejected, ValueError
            As :meth:`solve`, and for ``points`` that are not a finite (m, 2) array.
        """
        panels, V, bubble, hinges, diagnostics = self._wall_problem(X, U, inflow, panel_flux)
        points = _points(points)
        traction, core, density = self._closed_contour(panels, V, hinges, bubble)
        self.last_diagnostics = {**core, **diagnostics}
        field = self._field(panels, V, bubble, density, points)
        return {**field, "traction": traction[: len(U)]}

    def interior_on_closed_contour(self, P: np.ndarray, V: np.ndarray,
                                   points: np.ndarray) -> dict[str, np.ndarray]:
        """:meth:`interior` for a closed counter-clockwise polygon P with nodal velocities
        V (the data of :meth:`traction_on_closed_contour`, no inlet); ``traction`` (n, 2)
        is the traction on the polygon's nodes."""
        panels, V, mismatch = self._closed_problem(P, V)
        points = _points(points)
        traction, core, density = self._closed_contour(panels, V)
        self.last_diagnostics = {**core, "flux_mismatch": mismatch}
        return {**self._field(panels, V, np.zeros(panels.n), density, points),
                "traction": traction}

    def _wall_problem(self, X, U, inflow, panel_flux):
        """Checked inputs of :meth:`solve` -> the closed polygon's panels, nodal velocities,
        bubbles, the (node, inlet-side panel) pairs of the hinges, and the diagnostics of
        :func:`inlet_contour`."""
        X = _nodal_array(X, "X", finite=False)  # inlet_contour checks that X and U are finite
        U = _nodal_array(U, "U", X.shape, finite=False)
        panels, V, bubble, diagnostics = inlet_contour(
            X, U, _flux(inflow), self.inlet_fractions, panel_flux)
        self._check_compatibility(diagnostics["flux_mismatch"], "wall flux vs inflow")
        hinges = ((0, panels.n - 1), (len(X) - 1, len(X) - 1))  # (node, inlet-side panel)
        return panels, V, bubble, hinges, diagnostics

    def _closed_problem(self, P, V):
        try:
            panels = Panels.from_polygon(P, "P")
        except ValueError as error:
            raise StepRejected(str(error)) from error
        V = _nodal_array(V, "V", panels.nodes.shape)
        mismatch = _relative(panels.normal_flux(V), panels.absolute_normal_flux(V))
        self._check_compatibility(mismatch, "closed contour flux")
        return panels, V, mismatch

    def traction_on_closed_contour(self, P: np.ndarray, V: np.ndarray) -> np.ndarray:
        """Traction (n, 2) on a closed counter-clockwise polygon P with nodal velocities V.

        No inlet logic; the gauge is sum_i T_i . m_i = 0 over the polygon.
        """
        panels, V, mismatch = self._closed_problem(P, V)
        traction, core, _ = self._closed_contour(panels, V)
        self.last_diagnostics = {**core, "flux_mismatch": mismatch}
        return traction

    def _check_compatibility(self, mismatch: float, what: str) -> None:
        if mismatch > self.compatibility_tolerance:
            raise StepRejected(
                f"incompatible boundary flux ({what}): relative mismatch {mismatch:.3e} exceeds "
                f"compatibility_tolerance = {self.compatibility_tolerance} (the enclosed fluid "
                "is incompressible: the wall must move with the inflow)"
            )

    def _closed_contour(self, panels: Panels, V: np.ndarray, hinges=(),
                        bubble: np.ndarray | None = None,
                        factors: ReusedFactorization | None = None,
                        anchor: np.ndarray | None = None) -> tuple[np.ndarray, dict, dict]:
        """Traction at the nodes of the closed polygon, the model's diagnostics and the
        boundary densities it solved for (what :meth:`_field` needs), for nodal
        velocities V plus the panels' normal bubbles (amplitudes ``bubble``); ``factors``:
        earlier factors to reuse (:meth:`reuse_factors`) for the system of the wall
        ``anchor``, None for a direct solve."""
        raise NotImplementedError

    def _field(self, panels: Panels, V: np.ndarray, bubble: np.ndarray, density: dict,
               points: np.ndarray) -> dict[str, np.ndarray]:
        """The representation formula at ``points`` from the densities of
        :meth:`_closed_contour`."""
        raise NotImplementedError


class UniformPressure(FluidModel):
    """No traction at all: the pressure is the structure's volume multiplier (paper 3.1)."""

    name = "uniform"
    settings: ClassVar[dict[str, Setting]] = {}

    def solve(self, X: np.ndarray, U: np.ndarray, inflow: dict[str, Any],
              panel_flux: np.ndarray | None = None) -> np.ndarray:
        """Zero traction (n, 2); only the shapes are checked."""
        X = _nodal_array(X, "X")
        _nodal_array(U, "U", X.shape)
        self.last_diagnostics = {"flux_mismatch": float("nan")}
        return np.zeros_like(X)

    def traction_on_closed_contour(self, P: np.ndarray, V: np.ndarray) -> np.ndarray:
        """Zero traction (n, 2)."""
        return self.solve(P, V, {"flux": 0.0})

    def interior(self, X: np.ndarray, U: np.ndarray, inflow: dict[str, Any], points: np.ndarray,
                 panel_flux: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Raises ValueError: the uniform pressure has no flow field."""
        raise ValueError(NO_FLOW_FIELD)

    def interior_on_closed_contour(self, P: np.ndarray, V: np.ndarray,
                                   points: np.ndarray) -> dict[str, np.ndarray]:
        """Raises ValueError: the uniform pressure has no flow field."""
        raise ValueError(NO_FLOW_FIELD)


NO_FLOW_FIELD = ("the fluid model 'uniform' has no flow field (a uniform pressure, the "
                 "structure's volume multiplier); use 'potential' or 'stokes'")


class PotentialFlow(FluidModel):
    """Quasi-steady potential flow, direct Laplace-Neumann BEM, Bernoulli traction.

    (c + K) phi = V (dphi/dn) with dphi/dn = V . n_j linear on each panel j (the P1
    velocity's normal component, exact for linear velocity fields) plus the panel's
    bubble beta_j 6 xi (1 - xi) (module docstring); the constant
    null space of c + K is removed by a bordered system (multiplier lambda),

        [c + K    1] [phi   ]   [V q]
        [w^T / L  0] [lambda] = [ 0 ],     w_i = (h_{i-1} + h_i) / 2,

    i.e. the potential has zero mean. At node i,

        grad phi = dphi/ds t_i + (V_i . n_i) n_i,

    dphi/ds from the three-point (parabola) difference in chord length, second order
    on smooth contours. Traction T_i = -(rho/2) |grad phi_i|^2 n_i minus its mean
    normal part: T_i = -(rho/2) (g_i - gbar) n_i with gbar = sum g_i c_i / sum c_i,
    c_i = n_i . m_i, so that sum_i T_i . m_i = 0.
    """

    name = "potential"
    settings: ClassVar[dict[str, Setting]] = {"density": DENSITY, **INLET_SETTINGS}
    dense_matrices = 2  # bordered system (c + K assembled into it), the LU factors

    def _closed_contour(self, panels: Panels, V: np.ndarray, hinges=(),
                        bubble: np.ndarray | None = None,
                        factors: ReusedFactorization | None = None,
                        anchor: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
        n = panels.n
        started = time.perf_counter()
        q_start = np.einsum("ij,ij->i", V, panels.normals)
        q_end = np.einsum("ij,ij->i", following(V), panels.normals)
        system = np.empty((n + 1, n + 1))
        # c + K into the system's leading block, V (dphi/dn) applied (compiled)
        _, applied = laplace_collocation_system(panels, q_start, q_end, bubble, out=system)
        assembled = time.perf_counter()
        system[:n, n] = 1.0
        system[n, :n] = panels.node_weights / panels.perimeter
        system[n, n] = 0.0
        rhs = np.zeros(n + 1)
        rhs[:n] = applied
        solution = _solve_checked(system, rhs, self.name, factors, anchor)
        solved = time.perf_counter()
        phi = solution[:n]
        h_prev = previous(panels.lengths)
        h_next = panels.lengths
        forward = following(phi) - phi
        backward = phi - previous(phi)
        dphi_ds = (h_prev**2 * forward + h_next**2 * backward) / (
            h_prev * h_next * (h_prev + h_next)
        )
        normals = panels.node_normals.copy()  # the hinges get their one-sided normals
        dphi_dn = np.einsum("ij,ij->i", V, normals)
        speed_sq = dphi_ds**2 + dphi_dn**2
        weights = np.einsum("ij,ij->i", normals, panels.normal_weights)
        split = np.asarray(hinges, dtype=int).reshape(-1, 2)
        if len(split):
            node, extra = split[:, 0], split[:, 1]
            wall = np.where(extra == node, (node - 1) % n, node)
            side_sq, side_normal, side_weight = _one_sided(panels, phi, V, node, wall)
            extra_sq, _, extra_weight = _one_sided(panels, phi, V, node, extra)
            speed_sq[node], normals[node], weights[node] = side_sq, side_normal, side_weight
            # the gauge integrates both sides of the corners (the traction jumps there)
            total = np.dot(speed_sq, weights) + np.dot(extra_sq, extra_weight)
            gauge = float(total / (weights.sum() + extra_weight.sum()))
        else:
            gauge = float(np.dot(speed_sq, weights) / weights.sum())
        traction = -0.5 * self.density * (speed_sq - gauge)[:, None] * normals
        if not np.isfinite(traction).all():
            raise StepRejected("potential: non-finite traction (overflow in |grad phi|^2)")
        diagnostics = {
            "potential_multiplier": float(solution[n]),
            "mean_speed_sq": gauge,
            "assembly_time": assembled - started,
            "solve_time": solved - assembled,
            "refinements": float(factors.refinements if factors is not None else 0),
        }
        density = {"potential": (phi, following(phi)), "flux": (q_start, q_end),
                   "mean_speed_sq": gauge}
        return traction, diagnostics, density

    def _field(self, panels: Panels, V: np.ndarray, bubble: np.ndarray, density: dict,
               points: np.ndarray) -> dict[str, np.ndarray]:
        """phi and u = grad phi from Green's representation
        (:func:`fluid_node.operators.laplace_interior_field`), and the quasi-steady
        Bernoulli pressure p = -(rho/2) (|grad phi|^2 - gbar) with the gauge gbar of the
        wall traction (``mean_speed_sq``), so that p on the wall is T . n."""
        field = laplace_interior_field(panels, density["potential"], density["flux"],
                                       bubble, points)
        speed_sq = np.einsum("ij,ij->i", field["velocity"], field["velocity"])
        field["pressure"] = -0.5 * self.density * (speed_sq - density["mean_speed_sq"])
        return field


def _one_sided(panels: Panels, phi: np.ndarray, V: np.ndarray, node: np.ndarray, panel):
    """|grad phi|^2, the outward normal and the gauge weight at the corner ``node`` on the
    side of its ``panel`` alone (PotentialFlow at the hinges).

    The derivative at the node of the parabola through the node and the next two nodes
    on that side (chord length), second order: for the positions it gives the side's
    tangent (and normal), for phi the tangential derivative. The weight is
    n . n_panel h_panel / 2, the node's share of the integral of the P1 traction's
    normal part on that panel.
    """
    n = panels.n
    step = np.where(panel == node, 1, -1)
    first, second = (node + step) % n, (node + 2 * step) % n
    h1 = panels.lengths[np.where(step > 0, node, first)]
    h2 = panels.lengths[np.where(step > 0, first, second)]
    c0 = -(2.0 * h1 + h2) / (h1 * (h1 + h2))
    c1 = (h1 + h2) / (h1 * h2)
    c2 = -h1 / (h2 * (h1 + h2))
    P = panels.nodes
    dx = c0[:, None] * P[node] + c1[:, None] * P[first] + c2[:, None] * P[second]
    size = np.hypot(dx[:, 0], dx[:, 1])
    tangent = step[:, None] * dx / size[:, None]  # along the contour's orientation
    normal = np.column_stack((tangent[:, 1], -tangent[:, 0]))
    dphi_ds = (c0 * phi[node] + c1 * phi[first] + c2 * phi[second]) / size
    speed_sq = dphi_ds**2 + np.einsum("ij,ij->i", V[node], normal) ** 2
    weight = 0.5 * panels.lengths[panel] * np.einsum("ij,ij->i", normal, panels.normals[panel])
    return speed_sq, normal, weight


class StokesFlow(FluidModel):
    """Stokes flow, direct BEM: boundary velocity in, traction by the fluid on the wall out.

    With f the traction ON the fluid, the boundary integral equation (c + K_s) u = V_s f
    (conventions: :mod:`fluid_node.panel_integrals`; assembly: :mod:`fluid_node.operators`) is
    solved for the nodal f in the bordered system

        [V_s        s nu  s e_x  s e_y] [f       ]   [(c + K_s) u]
        [m^T / L    0     0      0    ] [lambda_n]   [     0     ]
        [w e_x^T/L  0     0      0    ] [omega_x ] = [     0     ]
        [w e_y^T/L  0     0      0    ] [omega_y ]   [     0     ]

    with s = L / (4 pi mu) (column scaling only), nu_i the nodal normals and L the
    perimeter. The rows impose zero mean normal traction (the gauge: a constant
    pressure is the null space of the interior problem) and zero net force on the
    fluid (exact for Stokes flow, int sigma n = 0). Because the net force is zero,
    the log-scale term of the Stokeslet drops out and the translation multiplier
    omega replaces the constant-velocity mode that makes the plain V_s singular at
    the logarithmic-capacity scale (a circle of radius e^{1/2} for this kernel): the
    system is regular for contours of every size. The multipliers vanish in the
    continuous problem; their size is a consistency diagnostic.

    The traction on the wall is -f (positive pressure along the outward normal).
    """

    name = "stokes"
    settings: ClassVar[dict[str, Setting]] = {"viscosity": VISCOSITY, **INLET_SETTINGS}
    dense_matrices = 2  # bordered system (V_s assembled into it), the LU factors
    unknowns_per_node = 2
    _workspace: np.ndarray | None = None

    def _system(self, size: int) -> np.ndarray:
        """The (size, size) array of the bordered system, kept from one call to the next
        while the size stays (a workspace: a fresh one of 2566^2 values, 1280 panels, costs
        some 4 ms of page faults; every call sets all its entries, V_s by the kernel and
        the border by :func:`fluid_node.kernels.stokes.stokes_border`, so that no value
        of an earlier call is left in it). A direct solve factorizes it in place
        (:func:`_factorized`), :class:`ReusedFactorization` a copy that it keeps."""
        if self._workspace is None or self._workspace.shape[0] != size:
            self._workspace = None  # the old one is freed before the new one is taken
            self._workspace = np.empty((size, size))
        return self._workspace

    def _closed_contour(self, panels: Panels, V: np.ndarray, hinges=(),
                        bubble: np.ndarray | None = None,
                        factors: ReusedFactorization | None = None,
                        anchor: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
        n = panels.n
        started = time.perf_counter()
        layout = _collocation_layout(n, tuple(hinges))
        k = len(layout.split)
        unknowns = 2 * (n + k)
        # Unknowns: f_x at all nodes, f_y, then the split values g_x, g_y (see operators);
        # V_s is assembled into the system's leading block, the border is set below.
        system = self._system(unknowns + 3)
        # Equation rows: x components, then y components (see operators): x at the kept
        # nodes, x at the hinges' points, y at the kept nodes, y at the points.
        length = panels.perimeter
        scale = length / (4.0 * np.pi * self.viscosity)
        rhs = np.empty(unknowns + 3)
        system_kernel, border_kernel = _stokes_kernels()
        if (n + k) * n < THREADED_PAIRS:
            # V_s, (c + K_s) u and the border in one compiled call on one thread, the
            # values of stokes_collocation_system and the border below, bit for bit
            fields = plain_array(V)[:, :, None]
            amplitudes = np.empty((n, 0)) if bubble is None else plain_array(bubble)[:, None]
            bad = system_kernel(
                plain_array(panels.nodes), plain_array(panels.tangents),
                plain_array(panels.normals), plain_array(panels.lengths), panels.node_normals,
                panels.node_weights, panels.normal_weights, layout.kept, layout.point_panel,
                layout.point_fraction, layout.split_node, layout.split_panel, fields, amplitudes,
                1.0 / (4.0 * np.pi * self.viscosity), scale, length, system, rhs)
            assert bad == 0, bad  # the layout's indices lie in [0, n) by construction
        else:
            _, applied = stokes_collocation_system(
                panels, self.viscosity, V, layout.kept, layout.point_panel,
                layout.point_fraction, layout.split, bubble, out=system)
            border_kernel(system, layout.kept, layout.point_panel, panels.node_normals,
                          panels.normals, panels.lengths, panels.node_weights,
                          panels.normal_weights, layout.split_node, layout.split_panel, scale,
                          length)
            rhs[:unknowns] = applied
            rhs[unknowns:] = 0.0
        assembled = time.perf_counter()
        solution = _solve_checked(system, rhs, self.name, factors, anchor)
        solved = time.perf_counter()
        f = solution[: 2 * n].reshape(2, n).T
        traction = -f
        speed = float(np.abs(V).max())
        multipliers = scale * np.abs(solution[unknowns:])
        diagnostics = {
            "normal_multiplier": _relative(multipliers[0], speed),
            "translation_multiplier": _relative(float(max(multipliers[1], multipliers[2])),
                                                speed),
            "assembly_time": assembled - started,
            "solve_time": solved - assembled,
            "refinements": float(factors.refinements if factors is not None else 0),
        }
        split_f = solution[2 * n : unknowns].reshape(2, k).T
        self.last_split_traction = -split_f
        return traction, diagnostics, {"traction": f, "split_traction": split_f,
                                       "layout": layout}

    def _field(self, panels: Panels, V: np.ndarray, bubble: np.ndarray, density: dict,
               points: np.ndarray) -> dict[str, np.ndarray]:
        """u = V_s f - K_s u and the pressure of the Stokeslet and stresslet
        (:func:`fluid_node.operators.stokes_interior_field`), with f the traction on the
        fluid the model solved for (split at the hinges) and u the boundary velocity
        (P1 plus the bubbles). The pressure is the one whose wall limit gives the wall
        traction -f: its gauge is that of the wall traction, zero mean normal traction
        over the closed boundary, int (p - 2 mu du_n/dn) ds = 0."""
        return stokes_interior_field(panels, self.viscosity, _panel_ends(density),
                                     (V, following(V)), bubble, points)


def _panel_ends(density: dict) -> tuple[np.ndarray, np.ndarray]:
    """f (on the fluid) at the start and at the end of every panel, (n, 2) each, from the
    densities of :meth:`StokesFlow._closed_contour`: the nodal values, and at a double
    node the value of its split panel on that panel (the inlet side at the hinges)."""
    f, layout = density["traction"], density["layout"]
    start, end = f.copy(), following(f)
    for node, panel, value in zip(layout.split_node.tolist(), layout.split_panel.tolist(),
                                  density["split_traction"], strict=True):
        (start if panel == node else end)[panel] = value
    return start, end


# Collocation points of the double nodes, at this fraction of the panel length from the corner.
HINGE_FRACTION = 0.5


class _Layout(NamedTuple):
    """Where StokesFlow's equations and extra unknowns go, for n nodes and the double
    nodes ``split`` ((node, panel) pairs, (k, 2)): the split nodes and their panels
    (:func:`fluid_node.operators.split_topology`) and the rows of :func:`_hinge_topology`."""

    split: np.ndarray
    split_node: np.ndarray
    split_panel: np.ndarray
    point_panel: np.ndarray
    point_fraction: np.ndarray
    kept: np.ndarray


@functools.lru_cache(maxsize=16)
def _collocation_layout(n: int, hinges: tuple[tuple[int, int], ...]) -> _Layout:
    """The :class:`_Layout` of n nodes with the (node, inlet-side panel) pairs ``hinges``
    as double nodes, built once per node count (it depends on the topology alone: callers
    only read it)."""
    split = np.array(hinges, dtype=np.int64).reshape(-1, 2)
    split_node, split_panel = split_topology(n, split)
    if len(split):
        point_panel, point_fraction, kept = _hinge_topology(n, hinges)
    else:
        point_panel, point_fraction = np.empty(0, dtype=np.int64), np.empty(0)
        kept = np.arange(n)
    return _Layout(split, split_node, split_panel, point_panel, point_fraction, kept)


def _hinge_topology(n: int, split: tuple[tuple[int, int], ...]):
    """Collocation of the double nodes (StokesFlow) for n nodes and the (node, panel)
    pairs ``split``: the corner node's own equation is replaced by one at a smooth point
    inside each of its two panels, HINGE_FRACTION of the panel length from the corner.
    Returns the points' panels, their fractions along the panels and the nodes whose
    equations are kept."""
    split = np.array(split, dtype=int).reshape(-1, 2)
    node, extra = split[:, 0], split[:, 1]
    other = np.where(extra == node, (node - 1) % n, node)
    panel = np.concatenate((other, extra))
    fraction = np.where(panel == np.tile(node, 2), HINGE_FRACTION, 1.0 - HINGE_FRACTION)
    keep = np.ones(n, dtype=bool)
    keep[node] = False
    return panel, fraction, np.flatnonzero(keep)

"""The closing of the wall by the inlet: the inlet's nodes and velocities, and compatible
wall velocities (:func:`inlet_contour`).

The wall nodes are followed by the inlet, the straight segment from X[-1] back to X[0],
split into ``inlet_panels`` equal panels whose two end panels (at the hinges) are split
geometrically ``inlet_refinement`` times (:func:`inlet_fractions`), as the membrane's hinge
elements are (``geometry.hinge_refinement``). The node distribution is fixed when the model
is built, never derived from the wall. On the inlet nodes the velocity is the parabola along
the inward inlet normal,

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
boundary's flux vanishes to round-off. The reported mismatch is against the inflow, or
against the wall's gross motion G = int_wall |U . n| ds where the inflow is round-off of it
(:func:`flux_scale`),

    flux_mismatch = |F_wall - Q| / |Q|    (|Q| > GROSS_MOTION_SHARE G),
    flux_mismatch = |F_wall - Q| / G      (otherwise; 0 at rest):

against |Q| alone it lost its meaning as Q passes through 0 at the ends of the inflow,
where round-off of 1e-13 read as a mismatch of 0.4 and stopped a run; against G always it
would let a wall that moves the wrong way (a P1 flux of -123 Q early in an inflation)
pass. A mismatch above ``compatibility_tolerance`` raises
:class:`~fluid_node.models.checks.StepRejected` instead of solving an incompatible problem
(:class:`~fluid_node.models.base.FluidModel`). Its ``traction_on_closed_contour`` has no
inlet: its mismatch is |F| / int |V . n| ds with the same tolerance, and the data are used
as given.
"""

from __future__ import annotations

import functools

import numpy as np

from ..panels import COLLINEAR_TOLERANCE, REPEATED_TOLERANCE, Panels, raise_defect
from .checks import NOT_FINITE, StepRejected, relative_to
from .settings import InletSettings

__all__ = ["GROSS_MOTION_SHARE", "flux_scale", "inlet_fractions", "inlet_contour"]


GROSS_MOTION_SHARE = 1e-6
"""The share of the wall's gross motion int |U . n| ds below which an inflow is round-off
of the wall's own motion (:func:`flux_scale`): the order of the coupling's relative
tolerance, six orders above the structure's volume tolerance."""


def flux_scale(flux: float, gross_motion: float) -> float:
    """The scale of the flux mismatch (module docstring): |Q|, or the wall's gross motion
    where |Q| is at most GROSS_MOTION_SHARE of it (an inflow through 0)."""
    return abs(flux) if abs(flux) > GROSS_MOTION_SHARE * gross_motion else gross_motion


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
        default = InletSettings()
        fractions = inlet_fractions(default.inlet_panels, default.inlet_refinement)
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
        "flux_mismatch": relative_to(wall_flux - flux, flux_scale(flux, size)),
        "wall_flux": wall_flux,
        "inflow": flux,
        "inlet_amplitude": amplitude,
        "wall_correction": correction,
        "inlet_panels": float(m),
    }
    return panels, V, bubble, diagnostics


@functools.cache
def _closed_wall():
    """:func:`fluid_node.kernels.polygon.closed_wall` (compiled; the module, and numba,
    imported on the first call)."""
    from ..kernels.polygon import closed_wall

    return closed_wall

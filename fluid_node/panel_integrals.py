"""Closed-form integrals of the 2D Laplace and Stokes kernels over straight panels.

Stokes kernels and sign conventions
-----------------------------------
Written here once for every Stokes formula of the package (assembly, solve, interior
field). ``r = x - y`` points from the boundary point y to the target x; ``n`` is the
outward normal of the fluid region (the polygon's outward normal, below); ``f = sigma n``
is the traction ON the fluid, sigma = -p I + mu (grad u + grad u^T) with the viscosity
mu (the traction on the wall is -f). The Stokeslet S and the stresslet K are

    S(r) = 1/(4 pi mu) (-I log r + r r / r^2),        K(r) = (1/pi) r r (r . n) / r^4,

and the boundary integral equation at a boundary point x is

    c(x) u(x) + (K_s u)(x) = (V_s f)(x),    K_s u = int K u dy,    V_s f = int S f dy:

K_s enters with a plus sign next to the free term. A uniform translation gives
int K dy = -I inside the contour and 0 outside, so c = I/2 at a smooth boundary point
and c = I inside, where the representation formula reads u(x) = V_s f (x) - K_s u (x).
In the panel frame below (r . n = b),

    r r = u^2 t t - u b (t n + n t) + b^2 n n,

so the Stokeslet's parts log, tt, tn, nn are the integrals of (log r, u^2/r^2,
u b/r^2, b^2/r^2) with the signs (-1, 1, -1, 1) (applied by
:func:`stokes_single_integrals`) and the stresslet's parts tt, tn, nn those of
(b u^2/r^4, u b^2/r^4, b^3/r^4) with the factors ``DOUBLE_FACTORS`` =
(1/pi, -1/pi, 1/pi) (applied by the callers, with the velocity). The factor
1/(4 pi mu) (:func:`stokeslet_factor`) is applied by the callers too
(:mod:`fluid_node.operators`, :class:`fluid_node.models.stokes.StokesFlow`).

Local coordinates
-----------------
A target point x and a straight panel from ``P`` to ``P + h t`` (unit tangent t,
outward normal n = (t_y, -t_x)) give ``a = (x - P) . t`` and ``b = (x - P) . n``.
The panel point at arc length s in [0, h] is ``y = P + s t``; with ``u = s - a``,

    r = x - y = -u t + b n,    r^2 = u^2 + b^2,    r . n = b,

and u runs over [u0, u1] = [-a, h - a]. The P1 shape functions are
N0 = 1 - s/h, N1 = s/h, so every integral is assembled from the moments of the
kernel against {1, u} (then s = u + a). All antiderivatives are elementary in
log(r^2), 1/r^2 and the angle the panel subtends from the target,

    theta = atan(u1/b) - atan(u0/b) = atan2(b h, b^2 + u0 u1),

which is odd in b and tends to +-pi (target just off the panel interior) or 0
(outside the panel's span). On the panel line (b = 0) every rational kernel
below carries a factor b and vanishes: that is the principal value on the panel
itself and the exact value at its end points; theta is set to 0 there, and
0 * log 0 terms are evaluated as 0. No quadrature is used anywhere, so the
integrals are exact at any distance (thin gaps included). A target within
round-off of a panel's interior gets one of the two one-sided limits (theta = +-pi);
collocation nodes never sit there: their own two panels are given exact local
coordinates (``target_index``), every other panel is a finite distance away.

Moments used (A_m = int u^m / r^2 du, B_m = int u^m / r^4 du):

    int log r du        = (u1 L1 - u0 L0)/2 - h + b theta,        L = log r^2
    int u log r du      = (r1^2 L1 - r0^2 L0 - u1^2 + u0^2) / 4
    b A0 = theta,  b A1 = b (L1 - L0)/2,  A2 = h - b theta,
    A3 = (u1^2 - u0^2)/2 - b^2 (L1 - L0)/2,
    b^3 B0 = theta/2 + b (u1/r1^2 - u0/r0^2)/2,  b^2 B1 = -b^2 (1/r1^2 - 1/r0^2)/2,
    b B2 = theta - b^3 B0,  b B3 = b A1 - b^3 B1.

The normal bubble of a panel (the flux the P1 velocity misses, docs/design.md#interface-transfer)
is quadratic, 6 xi (1 - xi) with xi = s / h, so its integrals also need the second moments
(``bubble_weights``):

    int u^2 log r du    = (u1^3 L1 - u0^3 L0)/6 - (u1^3 - u0^3)/9 + b^2 h/3 - b^3 theta/3,
    b B4 = b A2 - b^2 (b B2),   b^2 B3 = b (b B3),   b^3 B2 = b^2 (b B2)

(from B_{m+2} = A_m - b^2 B_m), and 6 s (h - s) / h^2 = 6 (-u^2 + (h - 2a) u + a (h - a)) / h^2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "PanelMoments",
    "panel_moments",
    "laplace_integrals",
    "shape_function_integrals",
    "stokes_moments",
    "stokes_single_integrals",
    "DOUBLE_FACTORS",
    "stokeslet_factor",
    "bubble_combination",
    "laplace_bubble_single",
    "stokes_double_second_moments",
    "ray_moments",
    "dipole_moments",
]


@dataclass(frozen=True)
class PanelMoments:
    """Target-panel quantities shared by all kernels, arrays of shape (targets, panels)."""

    a: np.ndarray
    b: np.ndarray
    h: np.ndarray
    u0: np.ndarray
    u1: np.ndarray
    r0_sq: np.ndarray
    r1_sq: np.ndarray
    log_r0_sq: np.ndarray
    log_r1_sq: np.ndarray
    theta: np.ndarray
    inv_r0_sq: np.ndarray
    inv_r1_sq: np.ndarray


def panel_moments(
    targets: np.ndarray,
    starts: np.ndarray,
    tangents: np.ndarray,
    normals: np.ndarray,
    lengths: np.ndarray,
    target_index: np.ndarray | None = None,
    target_panel: np.ndarray | None = None,
) -> PanelMoments:
    """Local coordinates of every target relative to every panel.

    Parameters
    ----------
    targets : (m, 2) target points.
    starts, tangents, normals : (p, 2) panel start points, unit tangents, outward normals.
    lengths : (p,) panel lengths.
    target_index : (m,) int, optional
        Node index of each target when the targets are the polygon's own nodes
        (panel j joins nodes j and j+1 mod p). The target's coordinates on its two
        adjacent panels are then set exactly (a = 0 or h, b = 0) so round-off cannot
        move a node off its own panel line. A negative entry marks a target that is
        not a node (e.g. a collocation point given in ``target_panel``).
    target_panel : (m,) int, optional
        Panel whose interior each target lies on (a collocation point between nodes):
        its normal coordinate there is set to exactly 0 (the principal value, theta = 0).
        A negative entry marks a target that lies on no panel's interior. Node rows and
        panel-point rows can thus be evaluated together in one call.
    """
    dx = targets[:, None, 0] - starts[None, :, 0]
    dy = targets[:, None, 1] - starts[None, :, 1]
    a = dx * tangents[None, :, 0] + dy * tangents[None, :, 1]
    b = dx * normals[None, :, 0] + dy * normals[None, :, 1]
    h = np.broadcast_to(lengths[None, :], a.shape)
    if target_panel is not None:
        target_panel = np.asarray(target_panel)
        on_panel = np.flatnonzero(target_panel >= 0)
        b[on_panel, target_panel[on_panel]] = 0.0
    if target_index is not None:
        target_index = np.asarray(target_index)
        rows = np.flatnonzero(target_index >= 0)
        own = target_index[rows]
        free = np.flatnonzero(target_index < 0)  # rows that are not nodes
        own_start = own % len(lengths)
        own_end = (own - 1) % len(lengths)
        a[rows, own_start] = 0.0
        a[rows, own_end] = lengths[own_end]
        b[rows, own_start] = 0.0
        b[rows, own_end] = 0.0
    u0 = -a
    u1 = h - a
    b_sq = b * b
    r0_sq = u0 * u0 + b_sq
    r1_sq = u1 * u1 + b_sq
    if target_index is None:
        zero0, zero1 = r0_sq == 0.0, r1_sq == 0.0
        safe0, safe1 = np.where(zero0, 1.0, r0_sq), np.where(zero1, 1.0, r1_sq)
    else:
        # A node coincides only with the end points of its own two panels (exact zeros).
        safe0, safe1 = r0_sq.copy(), r1_sq.copy()
        safe0[rows, own_start] = 1.0
        safe1[rows, own_end] = 1.0
        if len(free):
            zero0, zero1 = r0_sq[free] == 0.0, r1_sq[free] == 0.0
            safe0[free] = np.where(zero0, 1.0, r0_sq[free])
            safe1[free] = np.where(zero1, 1.0, r1_sq[free])
    log_r0_sq = np.log(safe0)
    log_r1_sq = np.log(safe1)
    inv_r0_sq = np.divide(1.0, safe0, out=safe0)
    inv_r1_sq = np.divide(1.0, safe1, out=safe1)
    if target_index is None:
        inv_r0_sq[zero0] = 0.0
        inv_r1_sq[zero1] = 0.0
        theta = np.where(b == 0.0, 0.0, np.arctan2(b * h, b_sq + u0 * u1))
    else:
        inv_r0_sq[rows, own_start] = 0.0
        inv_r1_sq[rows, own_end] = 0.0
        # On the own panels b = +0.0 and b^2 + u0 u1 = +0.0 exactly: arctan2 gives 0.
        theta = np.arctan2(b * h, b_sq + u0 * u1)
        if len(free):
            inv_r0_sq[free] = np.where(zero0, 0.0, inv_r0_sq[free])
            inv_r1_sq[free] = np.where(zero1, 0.0, inv_r1_sq[free])
            theta[free] = np.where(b[free] == 0.0, 0.0, theta[free])
    return PanelMoments(
        a, b, h, u0, u1, r0_sq, r1_sq, log_r0_sq, log_r1_sq, theta, inv_r0_sq, inv_r1_sq
    )


def shape_function_integrals(m: PanelMoments, zeroth: np.ndarray, first: np.ndarray):
    """Moments against {1, u} -> integrals against (N0, N1), using s = u + a."""
    against_n1 = (first + m.a * zeroth) / m.h
    return zeroth - against_n1, against_n1


def laplace_integrals(m: PanelMoments):
    """Laplace single and double layer of P1 densities on each panel.

    With G(x, y) = -log|x - y| / (2 pi) and its normal derivative
    dG/dn_y = (x - y) . n(y) / (2 pi r^2) = b / (2 pi r^2):

    Returns
    -------
    (single0, single1, double0, double1) : arrays (targets, panels)
        single_k = int_panel G N_k ds,  double_k = int_panel dG/dn_y N_k ds.
    """
    s0, s1 = shape_function_integrals(m, *_log_moments(m))
    scale = -1.0 / (2.0 * np.pi)
    d0, d1 = shape_function_integrals(m, m.theta, 0.5 * m.b * (m.log_r1_sq - m.log_r0_sq))
    return scale * s0, scale * s1, -scale * d0, -scale * d1


def bubble_combination(m: PanelMoments, zeroth, first, second) -> np.ndarray:
    """int K 6 xi (1 - xi) ds from the moments of K against {1, u, u^2} (s = u + a)."""
    return 6.0 * (-second + (m.h - 2.0 * m.a) * first + m.a * (m.h - m.a) * zeroth) / m.h**2


def _log_moments(m: PanelMoments):
    zeroth = 0.5 * (m.u1 * m.log_r1_sq - m.u0 * m.log_r0_sq) - m.h + m.b * m.theta
    first = 0.25 * (m.r1_sq * m.log_r1_sq - m.r0_sq * m.log_r0_sq - (m.u1 * m.u1 - m.u0 * m.u0))
    return zeroth, first


def laplace_bubble_single(m: PanelMoments) -> np.ndarray:
    """int_panel G(x, y) 6 xi (1 - xi) ds, G = -log r / (2 pi), (targets, panels)."""
    zeroth, first = _log_moments(m)
    cube0, cube1 = m.u0**3, m.u1**3
    second = ((cube1 * m.log_r1_sq - cube0 * m.log_r0_sq) / 6.0 - (cube1 - cube0) / 9.0
              + m.b * m.b * (m.h - m.b * m.theta) / 3.0)
    return -bubble_combination(m, zeroth, first, second) / (2.0 * np.pi)


def stokes_double_second_moments(m: PanelMoments, double) -> dict:
    """Second moments (against u^2) of the stresslet parts tt, tn, nn, from the zeroth
    and first of :func:`stokes_moments` (``double``); factors ``DOUBLE_FACTORS`` still to
    be applied."""
    b = m.b
    b_b2, b_b3 = double["tt"]
    return {"tt": b * (m.h - b * m.theta) - b * b * b_b2, "tn": b * b_b3, "nn": b * b * b_b2}


def stokes_moments(m: PanelMoments):
    """Moments of the Stokes kernels against {1, u} (before :func:`shape_function_integrals`),
    split along the panel frame (module docstring, Stokes kernels and sign conventions).

    Returns
    -------
    single : dict kind -> (zeroth, first) for log, tt, tn, nn, the signs
        (-1, 1, -1, 1) still to be applied (:func:`stokes_single_integrals`).
    double : dict kind -> (zeroth, first) for tt, tn, nn, the factors ``DOUBLE_FACTORS``
        still to be applied.
    """
    b, theta = m.b, m.theta
    dlog = m.log_r1_sq - m.log_r0_sq
    dinv = m.inv_r1_sq - m.inv_r0_sq
    log_moment0, log_moment1 = _log_moments(m)
    b_a1 = 0.5 * b * dlog
    a2 = m.h - b * theta
    a3 = 0.5 * (m.u1 * m.u1 - m.u0 * m.u0) - b * b_a1
    b3_b0 = 0.5 * theta + 0.5 * b * (m.u1 * m.inv_r1_sq - m.u0 * m.inv_r0_sq)
    b2_b1 = -0.5 * b * b * dinv
    b_b2 = theta - b3_b0
    b_b3 = b_a1 - b * b2_b1
    single = {
        "log": (log_moment0, log_moment1),
        "tt": (a2, a3),
        "tn": (b_a1, b * a2),
        "nn": (b * theta, b * b_a1),
    }
    double = {"tt": (b_b2, b_b3), "tn": (b2_b1, b * b_b2), "nn": (b3_b0, b * b2_b1)}
    return single, double


DOUBLE_FACTORS = {"tt": 1.0 / np.pi, "tn": -1.0 / np.pi, "nn": 1.0 / np.pi}
"""Factors of the stresslet's frame parts in :func:`stokes_moments` (module docstring)."""


def stokeslet_factor(viscosity: float) -> float:
    """1 / (4 pi mu), the factor of the Stokeslet S of the viscosity mu (module docstring)."""
    return 1.0 / (4.0 * np.pi * viscosity)


def stokes_single_integrals(m: PanelMoments, single=None):
    """Stokeslet integrals of P1 densities on each panel, without 1/(4 pi mu).

    Returns (log, tt, tn, nn), each a pair (N0, N1) of (targets, panels) arrays:
    int (-delta_ij log r + r_i r_j / r^2) N_k ds = log_k delta_ij + tt_k t_i t_j
    + tn_k (t_i n_j + n_i t_j) + nn_k n_i n_j. ``single``: the first result of
    :func:`stokes_moments`, if already computed."""
    if single is None:
        single = stokes_moments(m)[0]
    shape = shape_function_integrals
    return (
        tuple(-c for c in shape(m, *single["log"])),
        shape(m, *single["tt"]),
        tuple(-c for c in shape(m, *single["tn"])),
        shape(m, *single["nn"]),
    )


def ray_moments(m: PanelMoments) -> dict:
    """Moments of the ray kernel r / r^2 against {1, u, u^2}, split along the panel frame.

    r / r^2 = (-u t + b n) / r^2, so with A_m = int u^m / r^2 du (module docstring)

        t part: (-A1, -A2, -A3),    n part: (b A0, b A1, b A2),

    all free of a division by b (b A0 = theta). Used for the gradient of the Laplace
    single layer, grad_x G = -r / (2 pi r^2), and the pressure of the Stokeslet,
    p = r . F / (2 pi r^2) (docs/design.md#interior-flow).

    Returns
    -------
    {"t": (zeroth, first, second), "n": (zeroth, first, second)}, arrays (targets, panels).
    """
    b, theta = m.b, m.theta
    b_a1 = 0.5 * b * (m.log_r1_sq - m.log_r0_sq)
    a2 = m.h - b * theta
    a3 = 0.5 * (m.u1 * m.u1 - m.u0 * m.u0) - b * b_a1
    return {"t": (-0.5 * (m.log_r1_sq - m.log_r0_sq), -a2, -a3),
            "n": (theta, b_a1, b * a2)}


def dipole_moments(m: PanelMoments) -> dict:
    """Moments of the dipole kernel D = grad_x ((r . n) / r^2) against {1, u, u^2}.

    D = n / r^2 - 2 (r . n) r / r^4 = n (1 / r^2 - 2 b^2 / r^4) + t 2 b u / r^4, and with
    B_m = int u^m / r^4 du (module docstring; dinv = 1/r1^2 - 1/r0^2)

        n part: A0 - 2 b^2 B0 = -(u1 / r1^2 - u0 / r0^2),
                A1 - 2 b^2 B1 = (L1 - L0) / 2 + b^2 dinv,
                A2 - 2 b^2 B2 = h - 3 b theta + 2 b (b^3 B0),
        t part: 2 b B1 = -b dinv,   2 b B2 = 2 (theta - b^3 B0),   2 b B3 = 2 (b A1 - b (b^2 B1)),

    where the 1/b of A0 = theta / b and of b^2 B0 cancel exactly, so targets on a
    panel's line outside the panel (b = 0) are exact too. It is the gradient of the
    Laplace double-layer kernel (times 2 pi) and the pressure kernel of the stresslet
    (docs/design.md#interior-flow).

    Returns
    -------
    {"t": (zeroth, first, second), "n": (zeroth, first, second)}, arrays (targets, panels).
    """
    b, theta = m.b, m.theta
    dlog = m.log_r1_sq - m.log_r0_sq
    dinv = m.inv_r1_sq - m.inv_r0_sq
    b3_b0 = 0.5 * theta + 0.5 * b * (m.u1 * m.inv_r1_sq - m.u0 * m.inv_r0_sq)
    b_a1 = 0.5 * b * dlog
    b2_b1 = -0.5 * b * b * dinv
    return {"n": (-(m.u1 * m.inv_r1_sq - m.u0 * m.inv_r0_sq), 0.5 * dlog + b * b * dinv,
                  m.h - 3.0 * b * theta + 2.0 * b * b3_b0),
            "t": (-b * dinv, 2.0 * (theta - b3_b0), 2.0 * (b_a1 - b * b2_b1))}

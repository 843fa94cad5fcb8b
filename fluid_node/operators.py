"""Dense boundary-element operators on a closed polygon, P1 densities, nodal collocation.

The kernels, ``r = x - y``, the outward normal ``n`` and the Stokes sign conventions
are those of :mod:`fluid_node.panel_integrals` (its module docstring). Densities are continuous
and piecewise linear (P1) in the node values; the equations are collocated at the nodes.
The boundary velocity may carry, on top of its P1 interpolant, a normal bubble
beta_j n_j 6 xi (1 - xi) on each panel j (the flux of the membrane between the nodes,
docs/design.md#interface-transfer): its double layer (Stokes) or its single layer
(Laplace: a normal flux) is integrated in closed form too.

Laplace (G = -log r / (2 pi)); interior Green identity at a boundary node x,

    c(x) phi(x) + int dG/dn_y phi dy = int G dphi/dn dy,          (K, V)

Stokes: c(x) u(x) + (K_s u)(x) = (V_s f)(x) with the Stokeslet (V_s) and the stresslet
(K_s) of :mod:`fluid_node.panel_integrals`. The single layer V_s is formed (it is the matrix
of the solve); the double layer is applied to the boundary velocity in the same pass,
never formed (:func:`stokes_collocation_system`, a compiled kernel:
:mod:`fluid_node.kernels.stokes`; :func:`stokes_operators` forms it from the same
assembly, for tests).

The free terms c are not computed from corner angles: they follow from the rigid
modes that the discrete operators reproduce exactly. A constant potential has
zero flux, so c_i = -sum_j K_ij; a uniform translation has zero traction, so the
2x2 block c_i = -sum_k (K_s)_ik. Both are then exactly consistent with the
discretisation at smooth points and corners alike.
"""

from __future__ import annotations

import functools

import numpy as np

from .panel_integrals import (
    DOUBLE_FACTORS,
    bubble_combination,
    dipole_moments,
    laplace_bubble_single,
    laplace_integrals,
    panel_moments,
    ray_moments,
    shape_function_integrals,
    stokes_double_second_moments,
    stokes_moments,
    stokes_single_integrals,
    stokeslet_factor,
)
from .panels import Panels

__all__ = [
    "laplace_operators",
    "laplace_collocation_system",
    "stokes_operators",
    "stokes_collocation_system",
    "stokes_interior_field",
    "laplace_interior_field",
    "ASSEMBLY_PAIRS",
    "INTERIOR_PAIRS",
    "ON_BOUNDARY",
    "THREADED_PAIRS",
    "plain_array",
    "split_topology",
]

# Target-panel pairs per block of the Laplace assembly: keeps the kernel temporaries
# (block x N) cache-sized.
ASSEMBLY_PAIRS = 16384


def _node_blocks(n: int):
    rows = max(8, ASSEMBLY_PAIRS // n)
    for start in range(0, n, rows):
        yield slice(start, min(start + rows, n))


def _moments(panels: Panels, rows: slice):
    index = np.arange(rows.start, rows.stop)
    return panel_moments(
        panels.nodes[rows],
        panels.nodes,
        panels.tangents,
        panels.normals,
        panels.lengths,
        target_index=index,
    )


def _nodal(at_start: np.ndarray, at_end: np.ndarray) -> np.ndarray:
    """Panel contributions (to the start and end node of each panel) -> node columns.

    Column k gets the start value of panel k and the end value of panel k - 1.
    """
    nodal = at_start.copy()
    nodal[..., 1:] += at_end[..., :-1]
    nodal[..., 0] += at_end[..., -1]
    return nodal


def laplace_operators(panels: Panels):
    """Laplace single layer (panel-wise) and double layer with its free term.

    Returns
    -------
    single0, single1 : (n, n)
        ``single_k[i, j] = int_{panel j} G(x_i, y) N_k ds``: the single layer of a
        density that is linear on each panel, possibly discontinuous at the nodes
        (start value weight single0, end value weight single1).
    double : (n, n)
        ``c + K`` acting on the nodal values of a continuous P1 potential.
    bubble : (n, n)
        ``bubble[i, j] = int_{panel j} G(x_i, y) 6 xi (1 - xi) ds``, the single layer of
        the panels' normal-flux bubbles.
    """
    n = panels.n
    single0 = np.empty((n, n))
    single1 = np.empty((n, n))
    double = np.empty((n, n))
    bubble = np.empty((n, n))
    for rows in _node_blocks(n):
        moments = _moments(panels, rows)
        s0, s1, d0, d1 = laplace_integrals(moments)
        single0[rows], single1[rows] = s0, s1
        double[rows] = _nodal(d0, d1)
        bubble[rows] = laplace_bubble_single(moments)
    double[np.diag_indices(n)] -= double.sum(axis=1)
    return single0, single1, double, bubble


def laplace_collocation_system(panels: Panels, q_start: np.ndarray, q_end: np.ndarray,
                               bubble: np.ndarray | None = None, out: np.ndarray | None = None):
    """c + K and V (dphi/dn) of :func:`laplace_operators`, at the nodes, in one pass of the
    compiled kernel (:mod:`fluid_node.kernels.laplace`), without forming the single layer.

    Parameters
    ----------
    q_start, q_end : (n,) dphi/dn at the start and the end of every panel.
    bubble : (n,), optional, the panels' normal-bubble amplitudes.
    out : optional, a writeable C-contiguous float64 array of at least (n, n) whose
        leading (n, n) block receives c + K (the rest is left as it is).

    Returns
    -------
    double : (n, n) c + K acting on the nodal potential (with ``out``: its leading block).
    applied : (n,) single0 @ q_start + single1 @ q_end (+ bubble_single @ bubble).
    """
    n = panels.n
    bubble = np.empty(0) if bubble is None else plain_array(bubble)
    q_start, q_end = plain_array(q_start), plain_array(q_end)
    for name, values in (("q_start", q_start), ("q_end", q_end), ("bubble", bubble)):
        if values.shape != (n,) and not (name == "bubble" and values.size == 0):
            raise ValueError(f"{name} must have shape ({n},), got {values.shape}")
    double = _output_array(out, (n, n))
    applied = np.empty(n)
    arguments = (plain_array(panels.nodes), plain_array(panels.tangents),
                 plain_array(panels.normals), plain_array(panels.lengths), q_start, q_end,
                 bubble, double, applied)
    _row_kernel("laplace", n * n)(*arguments)
    return double[:n, :n], applied


def split_topology(n: int, split) -> tuple[np.ndarray, np.ndarray]:
    """The nodes and panels of the double nodes ``split`` ((node, panel) pairs) of a polygon
    of n nodes, (k,) int64 each, checked: each panel is one of its node's two (ValueError).
    They depend on the topology alone, so they are built once per node count and pairs
    and shared: callers only read them."""
    split = np.asarray(split, dtype=np.int64).reshape(-1, 2)
    return _split_topology(n, split.tobytes())


@functools.lru_cache(maxsize=16)
def _split_topology(n: int, pairs: bytes):
    """:func:`split_topology` for n nodes and the (node, panel) pairs as int64 bytes."""
    split = np.frombuffer(pairs, dtype=np.int64).reshape(-1, 2)
    node, panel = split[:, 0].copy(), split[:, 1].copy()
    if np.any((panel != node) & (panel != (node - 1) % n)):
        raise ValueError("split: each panel must be one of the two panels of its node")
    return node, panel


def stokes_collocation_system(
    panels: Panels, viscosity: float, velocity: np.ndarray, nodes, panel=(), fraction=(), split=(),
    bubble=None, out=None,
):
    """Rows of V_s (formed) and of (c + K_s) u (applied) at the nodes ``nodes`` followed
    by the points inside panels (``panel``, ``fraction``), assembled in one pass.

    The boundary integral equation (c + K_s) u = V_s f and its kernels are those of
    :mod:`fluid_node.panel_integrals`; the free term c follows from the translation identity
    (module docstring). Point p lies on panel ``panel[p]`` at ``fraction[p]`` (in
    (0, 1)) of its length: there c_p = -sum_k (K_s)_pk (1/2 I up to round-off: the own
    panel's stresslet vanishes on its line) acts on the velocity at the point, the P1
    interpolant (1 - xi) u_j + xi u_{j+1} of the panel's end nodes (plus the bubble), so
    that a uniform translation is reproduced exactly at the nodes and the points alike.

    Rows and columns are component-major: rows x at the nodes, x at the points, y at the
    nodes, y at the points; entry ``[j n + i, l n + k]`` of V_s couples velocity
    component j at row i with density component l at node k (``v.T.reshape(-1)`` for
    v of shape (n, 2)).

    Parameters
    ----------
    velocity : (n, 2) nodal velocity, or (n, 2, q) for q velocity fields at once.
    split : sequence of (node, panel) pairs, optional
        Nodes where the traction density is double valued (a corner where the traction
        jumps). ``panel`` is one of the node's two panels: on it the density takes an
        extra value g (the panel's start value if panel == node, its end value if
        panel == node - 1); the nodal value then serves only the other panel. The
        extra columns [g_x (k), g_y (k)] are appended to V_s.
    bubble : (n,) (or (n, q)), optional
        The amplitudes beta_j of the panels' normal bubbles (module docstring), added to
        the velocity (also in the free term at points inside panels, where the bubble
        does not vanish).
    out : C-contiguous float64 array of at least (2r, 2n + 2k), optional
        V_s is written to its leading block, the rest left as it is (StokesFlow's bordered
        system, so that V_s is not copied into it).

    Returns
    -------
    single : (2r, 2n + 2k) V_s, including the factor 1 / (4 pi mu), r = len(nodes) + len(panel)
        (with ``out``: the leading block of ``out``, a view).
    applied : (2r,) (or (2r, q)) (c + K_s) u.
    """
    velocity = np.asarray(velocity, dtype=np.float64)
    fields = velocity if velocity.ndim == 3 else velocity[:, :, None]
    if bubble is not None:
        bubble = np.asarray(bubble, dtype=np.float64).reshape(len(velocity), -1)
    single, applied = _stokes_rows(panels, viscosity, nodes, panel, fraction, split, fields,
                                   bubble, out)
    return single, applied if velocity.ndim == 3 else applied[:, 0]


def stokes_operators(panels: Panels, viscosity: float, nodes=None, panel=(), fraction=(),
                     split=()):
    """V_s and the formed c + K_s of :func:`stokes_collocation_system` (the same
    assembly, applied to the 2n unit velocities): for tests and studies of the matrices.

    ``nodes`` None: all the nodes. Returns single (2r, 2n + 2k) and double (2r, 2n),
    double @ u.T.reshape(-1) = (c + K_s) u. The double layer costs O(n^3) this way (a
    dense product with the identity) instead of the O(n^2) of the applied form.
    """
    n = panels.n
    unit = np.eye(2 * n).reshape(2, n, 2 * n).transpose(1, 0, 2)  # (node, component, column)
    nodes = np.arange(n) if nodes is None else nodes
    return stokes_collocation_system(panels, viscosity, unit, nodes, panel, fraction, split)


THREADED_PAIRS = 90_000
"""(target, panel) pairs from which :func:`_stokes_rows` and
:func:`laplace_collocation_system` share the rows among numba's threads
(``stokes_rows_threaded``, ``laplace_rows_threaded``: one block per thread, the same
result bit for bit), about 300 panels. Below, waking the other threads costs
more than they save: on the 2-core machine a team that went to sleep between two calls
(as between the fluid calls of a run) takes 0.9 ms to start, against an assembly of
0.25 ms at 70 panels and 1.2 ms at 200; at 320 panels it is 2.9 ms on one thread and
1.6 ms on two, at 1280 panels 44 ms and 22 ms (docs/design.md#linear-algebra-and-threads)."""


def _output_array(out, shape: tuple[int, int]) -> np.ndarray:
    """The array a kernel sets the leading ``shape`` block of: ``out`` checked, or a new
    one (the kernels set every entry of that block)."""
    if out is None:
        return np.empty(shape)
    if not (isinstance(out, np.ndarray) and out.dtype == np.float64 and out.ndim == 2
            and out.flags.c_contiguous and out.flags.writeable
            and out.shape[0] >= shape[0] and out.shape[1] >= shape[1]):
        raise ValueError(f"out must be a writeable C-contiguous float64 array of at least "
                         f"{shape}, got {getattr(out, 'shape', type(out).__name__)}")
    return out


def plain_array(array, dtype=np.float64) -> np.ndarray:
    """``array`` as a C-contiguous, writeable array of ``dtype`` (copied only if it is not):
    the one layout the kernels are compiled for (numba compiles, and caches, one version
    per layout and per read-only flag). An array that already is one is returned as it is
    without the cost of np.require."""
    if (type(array) is np.ndarray and array.dtype == dtype and array.flags.c_contiguous
            and array.flags.writeable):
        return array
    return np.require(array, dtype, ("C", "W"))


def _row_kernel(kernel: str, pairs: int):
    """The compiled rows of ``kernel`` ("laplace" or "stokes", :func:`_compiled_rows`)
    for a system of ``pairs`` (target, panel) pairs: on one thread below
    :data:`THREADED_PAIRS`, else in one block per numba thread (numba's thread count is
    asked only then: the first call starts its thread pool)."""
    serial, threaded, get_num_threads = _compiled_rows(kernel)
    threads = get_num_threads() if pairs >= THREADED_PAIRS else 1
    if threads == 1:
        return serial
    return lambda *arguments: threaded(*arguments, threads)


@functools.cache
def _compiled_rows(kernel: str) -> tuple:
    """The row kernels of ``kernel``, on one thread and threaded
    (:func:`fluid_node.kernels.laplace.laplace_rows` and ``laplace_rows_threaded``, or
    those of :mod:`fluid_node.kernels.stokes`), and ``numba.get_num_threads``, imported
    on the first call, so that importing the package compiles nothing."""
    from numba import get_num_threads

    from .kernels import laplace, stokes

    rows = {"laplace": (laplace.laplace_rows, laplace.laplace_rows_threaded),
            "stokes": (stokes.stokes_rows, stokes.stokes_rows_threaded)}
    return (*rows[kernel], get_num_threads)


def _stokes_rows(panels: Panels, viscosity: float, nodes, panel, fraction, split, velocity,
                 bubble, out=None):
    """The rows of :func:`stokes_collocation_system` for velocity (n, 2, q) and bubble
    (n, q) or None: V_s (2r, 2n + 2k), in the leading block of ``out`` if given, and
    (c + K_s) u (2r, q).

    The numerical work is one pass of the compiled kernel
    :func:`fluid_node.kernels.stokes.stokes_rows` over the (target, panel) pairs; here
    only the arguments are checked and laid out. The kernel module (and numba) is
    imported on the first call (:func:`_compiled_rows`), so that importing the package
    compiles nothing.
    """
    n = panels.n
    q = velocity.shape[2]
    nodes = plain_array(nodes, np.int64).reshape(-1)
    panel = plain_array(panel, np.int64).reshape(-1)
    fraction = plain_array(fraction, np.float64).reshape(-1)
    if len(panel) != len(fraction):
        raise ValueError(f"panel and fraction differ in length ({len(panel)}, {len(fraction)})")
    split_node, split_panel = split_topology(panels.n, split)
    count = len(nodes) + len(panel)
    k = len(split_node)
    if bubble is None:
        bubble = np.empty((n, 0))
    elif bubble.shape != (n, q):
        bubble = np.broadcast_to(bubble, (n, q))
    shape = (2 * count, 2 * n + 2 * k)
    single = _output_array(out, shape)
    applied = np.empty((2 * count, q))
    arguments = (
        plain_array(panels.nodes), plain_array(panels.tangents), plain_array(panels.normals),
        plain_array(panels.lengths), nodes, panel, fraction, split_node, split_panel,
        plain_array(velocity), plain_array(bubble), stokeslet_factor(viscosity), single,
        applied,
    )
    bad = _row_kernel("stokes", count * n)(*arguments)
    if bad:
        name, index = (("nodes", nodes), ("panel", panel), ("split", split_node),
                       ("split", split_panel))[bad - 1]
        raise ValueError(f"{name}: indices must lie in [0, {n}), got {index.min()} to "
                         f"{index.max()}")
    return single[: shape[0], : shape[1]], applied


# ----------------------------------------------------------------- interior evaluation
#
# Representation formulas at points x inside the contour (free term 1), every panel
# integral in closed form (fluid_node/panel_integrals.py, targets off the panels), so that points
# a small fraction of a panel length from the wall are as exact as distant ones
# (docs/design.md#interior-flow). Panel densities are given per panel as (start, end)
# values, so double-valued densities at corners need no special case.

INTERIOR_PAIRS = 65536
"""Point-panel pairs per block of the interior evaluation (bounds the temporaries)."""

ON_BOUNDARY = 1e-10
"""Points closer to the contour than this fraction of its perimeter count as on it (NaN)."""


def _framed(panels: Panels, vectors: np.ndarray) -> dict:
    """The frame kinds of the Stokes kernels applied to per-panel vectors (p, 2):
    tt: t (t . v), tn: t (n . v) + n (t . v), nn: n (n . v)."""
    t, n = panels.tangents, panels.normals
    along = np.einsum("pi,pi->p", t, vectors)[:, None]
    across = np.einsum("pi,pi->p", n, vectors)[:, None]
    return {"tt": t * along, "tn": t * across + n * along, "nn": n * across}


def _shape_pairs(moments, three) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray]:
    """Moments (zeroth, first, second) -> the integrals against (N0, N1) and the bubble
    6 xi (1 - xi)."""
    return (shape_function_integrals(moments, three[0], three[1]),
            bubble_combination(moments, *three))


def _interior_pass(panels: Panels, points: np.ndarray, evaluate, fields: dict) -> dict:
    """Evaluate ``evaluate(moments) -> {name: (block, ...) array}`` on blocks of the points
    and set NaN at the points that are not inside the contour.

    Inside means winding number -1: with the outward normals, sum_j theta_j = 2 pi
    int dG/dn_y = -2 pi inside and 0 outside (theta_j the signed angle panel j subtends,
    :mod:`fluid_node.panel_integrals`); points within ``ON_BOUNDARY`` times the perimeter of the
    contour count as on it and are NaN as well.
    """
    count = len(points)
    out = {name: np.full((count, *shape), np.nan) for name, shape in fields.items()}
    tolerance_sq = (ON_BOUNDARY * panels.perimeter) ** 2
    rows = max(8, INTERIOR_PAIRS // panels.n)
    for start in range(0, count, rows):
        block = slice(start, min(start + rows, count))
        m = panel_moments(points[block], panels.nodes, panels.tangents, panels.normals,
                          panels.lengths)
        winding = m.theta.sum(axis=1) / (2.0 * np.pi)
        along = (m.a >= 0.0) & (m.a <= m.h)
        distance_sq = np.where(along, m.b * m.b, np.minimum(m.r0_sq, m.r1_sq)).min(axis=1)
        inside = (winding < -0.5) & (distance_sq > tolerance_sq)
        values = evaluate(m)
        for name, value in values.items():
            out[name][block][inside] = value[inside]
    return out


def stokes_interior_field(panels: Panels, viscosity: float, traction: tuple, velocity: tuple,
                          bubble: np.ndarray, points: np.ndarray) -> dict:
    """Velocity and pressure of the Stokes representation formula at interior points.

    With f the traction on the fluid, u the boundary velocity, the Stokeslet S and the
    stresslet K of :mod:`fluid_node.panel_integrals` (its conventions) and x inside the contour
    (free term I),

        u(x) = V_s f (x) - K_s u (x),
        p(x) = 1/(2 pi) int r . f / r^2 dy + mu/pi int u . D dy,
        D = n / r^2 - 2 (r . n) r / r^4:

    S F has the pressure r . F / (2 pi r^2), and the stresslet velocity K_ijk q_jk
    (q = u n^T, K_ijk n_k = K_ij) has the pressure
    (mu/pi) (-q_kk / r^2 + 2 r . q r / r^4) = -(mu/pi) u . D, which enters with the
    minus sign of the double layer. The pressure is the one whose wall limit gives the
    traction f: a constant c added to p changes f by -c n, and the representation then
    adds c (int r . n / r^2 dy = -2 pi inside).

    Parameters
    ----------
    traction, velocity : pairs (start, end) of (p, 2) arrays: f and u at the start and
        the end of every panel (linear in between).
    bubble : (p,) beta_j: the velocity also has beta_j n_j 6 xi (1 - xi) on panel j.
    points : (m, 2).

    Returns
    -------
    {"velocity": (m, 2), "pressure": (m,)}, NaN at the points not inside
    (:func:`_interior_pass`).
    """
    f_framed = [_framed(panels, f) for f in traction]
    u_framed = [_framed(panels, u) for u in velocity]
    f_along = [np.einsum("pi,pi->p", panels.tangents, f) for f in traction]
    f_across = [np.einsum("pi,pi->p", panels.normals, f) for f in traction]
    u_along = [np.einsum("pi,pi->p", panels.tangents, u) for u in velocity]
    u_across = [np.einsum("pi,pi->p", panels.normals, u) for u in velocity]
    b_framed = _framed(panels, bubble[:, None] * panels.normals)
    single_scale = stokeslet_factor(viscosity)

    def evaluate(m):
        single_moments, double_moments = stokes_moments(m)
        log, s_tt, s_tn, s_nn = stokes_single_integrals(m, single_moments)
        second = stokes_double_second_moments(m, double_moments)
        single = {"tt": s_tt, "tn": s_tn, "nn": s_nn}
        u = sum(log[k] @ traction[k] for k in (0, 1))
        for kind in ("tt", "tn", "nn"):
            u = u + sum(single[kind][k] @ f_framed[k][kind] for k in (0, 1))
        u = single_scale * u
        for kind in ("tt", "tn", "nn"):
            factor = DOUBLE_FACTORS[kind]
            pair, bubbled = _shape_pairs(m, (*double_moments[kind], second[kind]))
            u = u - factor * (sum(pair[k] @ u_framed[k][kind] for k in (0, 1))
                              + bubbled @ b_framed[kind])
        ray, dipole = ray_moments(m), dipole_moments(m)
        ray_t, _ = _shape_pairs(m, ray["t"])
        ray_n, _ = _shape_pairs(m, ray["n"])
        dip_t, _ = _shape_pairs(m, dipole["t"])
        dip_n, dip_bubble = _shape_pairs(m, dipole["n"])
        p = sum(ray_t[k] @ f_along[k] + ray_n[k] @ f_across[k] for k in (0, 1)) / (2.0 * np.pi)
        p = p + viscosity / np.pi * (sum(dip_t[k] @ u_along[k] + dip_n[k] @ u_across[k]
                                         for k in (0, 1)) + dip_bubble @ bubble)
        return {"velocity": u, "pressure": p}

    return _interior_pass(panels, points, evaluate, {"velocity": (2,), "pressure": ()})


def laplace_interior_field(panels: Panels, potential: tuple, flux: tuple, bubble: np.ndarray,
                           points: np.ndarray) -> dict:
    """Potential and velocity of Green's representation formula at interior points.

    With q = dphi/dn (n outward) and x inside the contour (free term 1),

        phi(x) = int G q dy - int dG/dn_y phi dy,         G = -log r / (2 pi),
        grad phi(x) = -1/(2 pi) int q r / r^2 dy - 1/(2 pi) int phi D dy,

    D = grad_x ((r . n) / r^2) = n / r^2 - 2 (r . n) r / r^4 (:func:`fluid_node.panel_integrals.
    dipole_moments`).

    Parameters
    ----------
    potential, flux : pairs (start, end) of (p,) arrays: phi and q at the start and the
        end of every panel (linear in between).
    bubble : (p,) beta_j: q also has beta_j 6 xi (1 - xi) on panel j.
    points : (m, 2).

    Returns
    -------
    {"potential": (m,), "velocity": (m, 2)}, NaN at the points not inside.
    """
    t, n = panels.tangents, panels.normals
    scale = -1.0 / (2.0 * np.pi)

    def evaluate(m):
        s0, s1, d0, d1 = laplace_integrals(m)
        phi = (s0 @ flux[0] + s1 @ flux[1] + laplace_bubble_single(m) @ bubble
               - d0 @ potential[0] - d1 @ potential[1])
        ray, dipole = ray_moments(m), dipole_moments(m)
        ray_t, ray_t_bubble = _shape_pairs(m, ray["t"])
        ray_n, ray_n_bubble = _shape_pairs(m, ray["n"])
        dip_t, _ = _shape_pairs(m, dipole["t"])
        dip_n, _ = _shape_pairs(m, dipole["n"])
        grad = sum(ray_t[k] @ (flux[k][:, None] * t) + ray_n[k] @ (flux[k][:, None] * n)
                   + dip_t[k] @ (potential[k][:, None] * t) + dip_n[k] @ (potential[k][:, None] * n)
                   for k in (0, 1))
        grad = grad + ray_t_bubble @ (bubble[:, None] * t) + ray_n_bubble @ (bubble[:, None] * n)
        return {"potential": phi, "velocity": scale * grad}

    return _interior_pass(panels, points, evaluate, {"potential": (), "velocity": (2,)})

"""Dense boundary-element operators on a closed polygon, P1 densities, nodal collocation.

Conventions: ``n`` is the outward normal of the enclosed (fluid) region, ``r = x - y``
with x the collocation node and y on the boundary. Densities are continuous and
piecewise linear (P1) in the node values; the equations are collocated at the nodes.

Laplace (G = -log r / (2 pi)); interior Green identity at a boundary node x,

    c(x) phi(x) + int dG/dn_y phi dy = int G dphi/dn dy,          (K, V)

Stokes (viscosity mu, traction on the fluid f = sigma n, sigma = -p I + mu (grad u + grad u^T)),

    c(x) u(x) + (1/pi) int r (r r . n) / r^4 . u dy
        = 1/(4 pi mu) int (-I log r + r r / r^2) f dy.            (K_s, V_s)

The free terms c are not computed from corner angles: they follow from the rigid
modes that the discrete operators reproduce exactly. A constant potential has
zero flux, so c_i = -sum_j K_ij; a uniform translation has zero traction, so the
2x2 block c_i = -sum_k (K_s)_ik. Both are then exactly consistent with the
discretisation at smooth points and corners alike.
"""

from __future__ import annotations

import numpy as np

from .kernels import laplace_integrals, panel_moments, stokes_integrals
from .panels import Panels

__all__ = [
    "laplace_operators",
    "stokes_operators",
    "stokes_panel_point_operators",
    "ASSEMBLY_PAIRS",
]

# Target-panel pairs per block: keeps the kernel temporaries (block x N) cache-sized.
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
    nodal[:, 1:] += at_end[:, :-1]
    nodal[:, 0] += at_end[:, -1]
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
    """
    n = panels.n
    single0 = np.empty((n, n))
    single1 = np.empty((n, n))
    double = np.empty((n, n))
    for rows in _node_blocks(n):
        s0, s1, d0, d1 = laplace_integrals(_moments(panels, rows))
        single0[rows], single1[rows] = s0, s1
        double[rows] = _nodal(d0, d1)
    double[np.diag_indices(n)] -= double.sum(axis=1)
    return single0, single1, double


def _on_panel_moments(panels: Panels, panel: np.ndarray, fraction: np.ndarray):
    """Moments for targets inside panels: panel[p] at fraction[p] of its length."""
    points = (
        panels.nodes[panel] + (fraction * panels.lengths[panel])[:, None] * panels.tangents[panel]
    )
    return points, panel_moments(
        points,
        panels.nodes,
        panels.tangents,
        panels.normals,
        panels.lengths,
        target_panel=panel,
    )


def _stokes_frames(panels: Panels):
    t, nrm = panels.tangents, panels.normals
    return {
        "tt": np.einsum("pi,pj->ijp", t, t),
        "tn": np.einsum("pi,pj->ijp", t, nrm) + np.einsum("pi,pj->ijp", nrm, t),
        "nn": np.einsum("pi,pj->ijp", nrm, nrm),
    }


def _stokes_block(moments, frames, split_node, split_panel, single, double, extra, rows):
    """Fill single[:, rows], double[:, rows] (nodal, (2, *, 2, n)) and the split columns
    extra[:, rows] ((2, *, 2, k)) from the panel integrals at the block's targets."""
    ints = stokes_integrals(moments)
    at_end = split_panel != split_node  # the split value is the end value of its panel
    # Both kernels are symmetric in the two components: (0, 1) and (1, 0) coincide.
    for i, j in ((0, 0), (0, 1), (1, 1)):
        f_tt, f_tn, f_nn = frames["tt"][i, j], frames["tn"][i, j], frames["nn"][i, j]
        sl = [
            ints.single_tt[k] * f_tt + ints.single_tn[k] * f_tn + ints.single_nn[k] * f_nn
            for k in (0, 1)
        ]
        if i == j:
            sl = [sl[k] + ints.single_log[k] for k in (0, 1)]
        dl = [
            ints.double_tt[k] * f_tt + ints.double_tn[k] * f_tn + ints.double_nn[k] * f_nn
            for k in (0, 1)
        ]
        nodal = _nodal(*sl)
        if len(split_node):
            piece = np.where(at_end, sl[1][:, split_panel], sl[0][:, split_panel])
            nodal[:, split_node] -= piece
            extra[i, rows, j] = piece
        single[i, rows, j] = nodal
        double[i, rows, j] = _nodal(*dl)
    single[1, rows, 0] = single[0, rows, 1]
    double[1, rows, 0] = double[0, rows, 1]
    if len(split_node):
        extra[1, rows, 0] = extra[0, rows, 1]


def _split_arrays(panels: Panels, split):
    split = np.asarray(split, dtype=int).reshape(-1, 2)
    node, panel = split[:, 0], split[:, 1]
    n = panels.n
    if np.any((panel != node) & (panel != (node - 1) % n)):
        raise ValueError("split: each panel must be one of the two panels of its node")
    return node, panel


def stokes_operators(panels: Panels, viscosity: float, split=()):
    """Stokes single layer V_s and double layer with free term c + K_s at the nodes.

    Both act on nodal vectors in component-major order, ``v.T.reshape(-1)`` for v of
    shape (n, 2): entry ``[j n + i, l n + k]`` couples velocity component j at node i
    with density component l at node k.

    Parameters
    ----------
    split : sequence of (node, panel) pairs, optional
        Nodes where the traction density is double valued (a corner where the traction
        jumps). ``panel`` is one of the node's two panels: on it the density takes an
        extra value g (the panel's start value if panel == node, its end value if
        panel == node - 1); the nodal value then serves only the other panel. The
        extra columns [g_x (k), g_y (k)] are appended to V_s.

    Returns
    -------
    single : (2n, 2n + 2k) V_s, including the factor 1 / (4 pi mu).
    double : (2n, 2n) c + K_s (the velocity stays continuous).
    """
    n = panels.n
    split_node, split_panel = _split_arrays(panels, split)
    k = len(split_node)
    frames = _stokes_frames(panels)
    single = np.empty((2, n, 2, n))
    double = np.empty((2, n, 2, n))
    extra = np.empty((2, n, 2, k))
    for rows in _node_blocks(n):
        moments = _moments(panels, rows)
        _stokes_block(moments, frames, split_node, split_panel, single, double, extra, rows)
    scale = 1.0 / (4.0 * np.pi * viscosity)
    free = double.sum(axis=3)
    node = np.arange(n)
    double[:, node, :, node] -= free.transpose(1, 0, 2)
    single = np.concatenate((single.reshape(2 * n, 2 * n), extra.reshape(2 * n, 2 * k)), axis=1)
    return scale * single, double.reshape(2 * n, 2 * n)


def stokes_panel_point_operators(
    panels: Panels, viscosity: float, panel: np.ndarray, fraction: np.ndarray, split=()
):
    """Rows of V_s and c + K_s collocated at points inside panels (smooth points).

    Point p lies on panel ``panel[p]`` at ``fraction[p]`` (in (0, 1)) of its length.
    The free term is taken from the translation identity like at the nodes,
    c_p = -sum_k (K_s)_pk (1/2 I up to round-off: the own panel's stresslet vanishes
    on its line), and acts on the velocity at the point, the P1 interpolant
    (1 - xi) u_j + xi u_{j+1} of the panel's end nodes, so that a uniform translation
    is reproduced exactly. Same layout and ``split`` as :func:`stokes_operators`.

    Returns
    -------
    single : (2p, 2n + 2k), double : (2p, 2n).
    """
    n = panels.n
    panel = np.asarray(panel, dtype=int)
    fraction = np.asarray(fraction, dtype=np.float64)
    p = len(panel)
    split_node, split_panel = _split_arrays(panels, split)
    k = len(split_node)
    single = np.empty((2, p, 2, n))
    double = np.empty((2, p, 2, n))
    extra = np.empty((2, p, 2, k))
    _, moments = _on_panel_moments(panels, panel, fraction)
    rows = slice(0, p)
    _stokes_block(
        moments, _stokes_frames(panels), split_node, split_panel, single, double, extra, rows
    )
    free = double.sum(axis=3)  # (2, p, 2)
    point = np.arange(p)
    double[:, point, :, panel] -= (1.0 - fraction)[:, None, None] * free.transpose(1, 0, 2)
    double[:, point, :, (panel + 1) % n] -= fraction[:, None, None] * free.transpose(1, 0, 2)
    scale = 1.0 / (4.0 * np.pi * viscosity)
    single = np.concatenate((single.reshape(2 * p, 2 * n), extra.reshape(2 * p, 2 * k)), axis=1)
    return scale * single, double.reshape(2 * p, 2 * n)

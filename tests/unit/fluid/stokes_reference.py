"""The numpy Stokes collocation assembly, kept as the reference of the compiled kernel.

This is the assembly :func:`fluid_node.operators.stokes_collocation_system` used before
the numba kernel (``fluid_node.kernels.stokes``), unchanged: blocks of target rows, the
numpy panel integrals of :mod:`fluid_node.panel_integrals` (``panel_moments``, ``stokes_moments``,
``stokes_single_integrals``, ``stokes_double_second_moments``, ``DOUBLE_FACTORS``) on
(rows, panels) arrays, the Stokeslet scattered to the nodal and split columns, the
stresslet contracted with the velocity through per-panel weights (never formed), the
bubbles folded into those weights, and the free term from the row sums. Only the tests
(test_compiled_assembly.py) and ``bench/bem.py`` (its ratio column) use it.
"""

from __future__ import annotations

import numpy as np

from fluid_node.operators import _nodal, _node_blocks, split_topology
from fluid_node.panel_integrals import (
    DOUBLE_FACTORS,
    panel_moments,
    stokes_double_second_moments,
    stokes_moments,
    stokes_single_integrals,
)
from fluid_node.panels import Panels

__all__ = ["stokes_rows_reference"]


def _stokes_frames(panels: Panels):
    t, nrm = panels.tangents, panels.normals
    return {
        "tt": np.einsum("pi,pj->ijp", t, t),
        "tn": np.einsum("pi,pj->ijp", t, nrm) + np.einsum("pi,pj->ijp", nrm, t),
        "nn": np.einsum("pi,pj->ijp", nrm, nrm),
    }


def _stokes_block(moments, frames, split_node, split_panel, single, extra, rows, weights,
                  bubble_weights=None):
    """Fill single[:, rows] (nodal, (2, *, 2, n)) and the split columns extra[:, rows]
    ((2, *, 2, k)) from the panel integrals at the block's targets, and return the
    stresslet rows contracted with the ``weights`` of :func:`_double_weights`."""
    single_moments, double_moments = stokes_moments(moments)
    log, s_tt, s_tn, s_nn = stokes_single_integrals(moments, single_moments)
    at_end = split_panel != split_node  # the split value is the end value of its panel
    for i, j in ((0, 0), (0, 1), (1, 1)):
        f_tt, f_tn, f_nn = frames["tt"][i, j], frames["tn"][i, j], frames["nn"][i, j]
        sl = [s_tt[k] * f_tt + s_tn[k] * f_tn + s_nn[k] * f_nn for k in (0, 1)]
        if i == j:
            sl = [sl[k] + log[k] for k in (0, 1)]
        nodal = _nodal(*sl)
        if len(split_node):
            piece = np.where(at_end, sl[1][:, split_panel], sl[0][:, split_panel])
            nodal[:, split_node] -= piece
            extra[i, rows, j] = piece
        single[i, rows, j] = nodal
    single[1, rows, 0] = single[0, rows, 1]
    if len(split_node):
        extra[1, rows, 0] = extra[0, rows, 1]
    # In the moments against s = u + a, S_1 = first + a zeroth, S_2 = second + a (first + S_1)
    applied = 0.0
    second = None if bubble_weights is None else stokes_double_second_moments(
        moments, double_moments)
    a = moments.a
    velocity_columns = slice(0, None if bubble_weights is None else bubble_weights.shape[2])
    for c, key in enumerate(("tt", "tn", "nn")):
        zeroth, first = double_moments[key]
        along = first + a * zeroth
        applied = applied + zeroth @ weights[0, c] + along @ weights[1, c]
        if second is not None:
            applied[:, velocity_columns] -= (second[key] + a * (first + along)) @ bubble_weights[c]
    return applied


def _bubble_weights(frames, panels: Panels, bubble: np.ndarray, weights: np.ndarray):
    """Fold the panels' normal bubbles (n, q) into the stresslet weights (in place) and
    return the (3, n, 2q) weights 6 b_c / h^2 of S_2."""
    n, q = bubble.shape
    vector = bubble[:, None, :] * panels.normals[:, :, None]
    frame_applied = np.stack([
        np.einsum("ijp,pjq->pqi", DOUBLE_FACTORS[key] * frames[key], vector).reshape(n, 2 * q)
        for key in ("tt", "tn", "nn")
    ])
    h = panels.lengths[None, :, None]
    weights[1, :, :, : 2 * q] += 6.0 * frame_applied / h
    return 6.0 * frame_applied / h**2


def _double_weights(panels: Panels, frames, velocity: np.ndarray) -> np.ndarray:
    """(2, 3, n, 2q + 4) weights contracting the stresslet moments with the q velocity
    fields and the four row sums (the free term)."""
    n, _, q = velocity.shape
    ends = (velocity, np.concatenate((velocity[1:], velocity[:1])))  # start, end node
    per_shape = np.empty((2, 3, n, 2 * q + 4))
    for c, key in enumerate(("tt", "tn", "nn")):
        f = DOUBLE_FACTORS[key] * frames[key]
        g = f[:, :, :, None]
        for k, v in enumerate(ends):
            per_shape[k, c, :, 0 : 2 * q : 2] = g[0, 0] * v[:, 0] + g[0, 1] * v[:, 1]
            per_shape[k, c, :, 1 : 2 * q : 2] = g[1, 0] * v[:, 0] + g[1, 1] * v[:, 1]
            per_shape[k, c, :, 2 * q :] = f.reshape(4, n).T
    weights = np.empty_like(per_shape)
    weights[0] = per_shape[0]
    weights[1] = (per_shape[1] - per_shape[0]) / panels.lengths[:, None]
    return weights


def stokes_rows_reference(panels: Panels, viscosity: float, nodes, panel=(), fraction=(),
                          split=(), velocity=None, bubble=None):
    """V_s (2r, 2n + 2k) and (c + K_s) u (2r, q) as
    :func:`fluid_node.operators.stokes_collocation_system` computed them with numpy;
    velocity (n, 2, q), bubble None or (n, q)."""
    n = panels.n
    q = velocity.shape[2]
    nodes = np.asarray(nodes, dtype=int).reshape(-1)
    panel = np.asarray(panel, dtype=int).reshape(-1)
    fraction = np.asarray(fraction, dtype=np.float64).reshape(-1)
    m, p = len(nodes), len(panel)
    count = m + p
    split_node, split_panel = split_topology(panels.n, split)
    k = len(split_node)
    if p:
        points = (
            panels.nodes[panel]
            + (fraction * panels.lengths[panel])[:, None] * panels.tangents[panel]
        )
        targets = np.concatenate((panels.nodes[nodes], points))
    else:
        targets = panels.nodes[nodes]
    target_index = np.concatenate((nodes, np.full(p, -1)))
    target_panel = np.concatenate((np.full(m, -1), panel)) if p else None
    frames = _stokes_frames(panels)
    out = np.empty((2 * count, 2 * n + 2 * k))
    single = out[:, : 2 * n].reshape(2, count, 2, n)
    extra = out[:, 2 * n :].reshape(2, count, 2, k)
    weights = _double_weights(panels, frames, velocity)
    bubble_weights = None if bubble is None else _bubble_weights(frames, panels, bubble, weights)
    applied = np.empty((count, 2 * q + 4))
    for rows in _node_blocks(count):
        moments = panel_moments(
            targets[rows],
            panels.nodes,
            panels.tangents,
            panels.normals,
            panels.lengths,
            target_index=target_index[rows],
            target_panel=None if target_panel is None else target_panel[rows],
        )
        applied[rows] = _stokes_block(
            moments, frames, split_node, split_panel, single, extra, rows, weights,
            bubble_weights,
        )
    out *= 1.0 / (4.0 * np.pi * viscosity)
    at_point = velocity[nodes]
    if p:
        xi = fraction[:, None, None]
        inside = (1.0 - xi) * velocity[panel] + xi * velocity[(panel + 1) % n]
        if bubble is not None:
            inside += ((6.0 * xi[:, 0] * (1.0 - xi[:, 0]) * bubble[panel])[:, None, :]
                       * panels.normals[panel][:, :, None])
        at_point = np.concatenate((at_point, inside))
    free = applied[:, 2 * q :].reshape(count, 2, 2)
    result = applied[:, : 2 * q].reshape(count, q, 2) - np.einsum("rij,rjq->rqi", free, at_point)
    return out, result.transpose(2, 0, 1).reshape(2 * count, q)

"""Stokes flow: direct BEM with double nodes at the hinges, traction by the fluid out."""

from __future__ import annotations

import functools
import time
from typing import Any, NamedTuple

import numpy as np

from ..operators import (
    THREADED_PAIRS,
    plain_array,
    split_topology,
    stokes_collocation_system,
    stokes_interior_field,
)
from ..panel_integrals import stokeslet_factor
from ..panels import Panels, following
from .base import FluidModel
from .checks import relative_to
from .linear_algebra import ReusedFactorization, solve_checked
from .settings import StokesSettings

__all__ = ["StokesFlow", "CollocationLayout", "collocation_layout", "panel_ends",
           "HINGE_FRACTION"]


class StokesFlow(FluidModel):
    """Stokes flow, direct BEM: boundary velocity in, traction by the fluid on the wall out.

    With f the traction ON the fluid, the boundary integral equation (c + K_s) u = V_s f
    (conventions: :mod:`fluid_node.panel_integrals`; assembly: :mod:`fluid_node.operators`)
    is solved for the nodal f in the bordered system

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
    the logarithmic-capacity scale (a circle of radius e^{1/2} for this Stokeslet): the
    system is regular for contours of every size. The multipliers vanish in the
    continuous problem; their size is a consistency diagnostic.

    The traction on the wall is -f (positive pressure along the outward normal).
    """

    name = "stokes"
    Settings = StokesSettings
    dense_matrices = 2  # bordered system (V_s assembled into it), the LU factors
    unknowns_per_node = 2

    settings: StokesSettings
    viscosity: float
    _workspace: np.ndarray | None = None

    def __init__(self, settings: StokesSettings | None = None, /, **values: Any) -> None:
        """``StokesFlow(viscosity=..., inlet_panels=..., inlet_refinement=...,
        compatibility_tolerance=...)`` or ``StokesFlow(StokesSettings(...))``
        (:class:`FluidModel`)."""
        super().__init__(settings, **values)
        self.viscosity = self.settings.viscosity

    def _system(self, size: int) -> np.ndarray:
        """The (size, size) array of the bordered system, kept from one call to the next
        while the size stays (a workspace: a fresh one of 2566^2 values, 1280 panels, costs
        some 4 ms of page faults; every call sets all its entries, V_s by the kernel and
        the border by :func:`fluid_node.kernels.stokes.stokes_border`, so that no value
        of an earlier call is left in it). A direct solve factorizes it in place
        (:func:`~fluid_node.models.linear_algebra.factorized`), :class:`ReusedFactorization` a
        copy that it keeps."""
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
        layout = collocation_layout(n, tuple(hinges))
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
                stokeslet_factor(self.viscosity), scale, length, system, rhs)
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
        solution = solve_checked(system, rhs, self.name, factors, anchor)
        solved = time.perf_counter()
        f = solution[: 2 * n].reshape(2, n).T
        traction = -f
        speed = float(np.abs(V).max())
        multipliers = scale * np.abs(solution[unknowns:])
        diagnostics = {
            "normal_multiplier": relative_to(multipliers[0], speed),
            "translation_multiplier": relative_to(float(max(multipliers[1], multipliers[2])),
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
        return stokes_interior_field(panels, self.viscosity, panel_ends(density),
                                     (V, following(V)), bubble, points)


def panel_ends(density: dict) -> tuple[np.ndarray, np.ndarray]:
    """f (on the fluid) at the start and at the end of every panel, (n, 2) each, from the
    densities of :meth:`StokesFlow._closed_contour`: the nodal values, and at a double
    node the value of its split panel on that panel (the inlet side at the hinges)."""
    f, layout = density["traction"], density["layout"]
    start, end = f.copy(), following(f)
    for node, panel, value in zip(layout.split_node.tolist(), layout.split_panel.tolist(),
                                  density["split_traction"], strict=True):
        (start if panel == node else end)[panel] = value
    return start, end


HINGE_FRACTION = 0.5
"""The collocation points of the double nodes lie this fraction of the panel length from
the corner."""


class CollocationLayout(NamedTuple):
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
def collocation_layout(n: int, hinges: tuple[tuple[int, int], ...]) -> CollocationLayout:
    """The :class:`CollocationLayout` of n nodes with the (node, inlet-side panel) pairs
    ``hinges`` as double nodes, built once per node count (it depends on the topology
    alone: callers only read it)."""
    split = np.array(hinges, dtype=np.int64).reshape(-1, 2)
    split_node, split_panel = split_topology(n, split)
    if len(split):
        point_panel, point_fraction, kept = _hinge_topology(n, hinges)
    else:
        point_panel, point_fraction = np.empty(0, dtype=np.int64), np.empty(0)
        kept = np.arange(n)
    return CollocationLayout(split, split_node, split_panel, point_panel, point_fraction, kept)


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


@functools.cache
def _stokes_kernels():
    """:func:`fluid_node.kernels.stokes.stokes_system` and
    :func:`fluid_node.kernels.stokes.stokes_border` (compiled; the module, and numba,
    imported on the first call)."""
    from ..kernels.stokes import stokes_border, stokes_system

    return stokes_system, stokes_border

"""The common base of the boundary-element fluid models: the wall closed by the inlet.

:class:`FluidModel` closes the wall with the inlet
(:func:`~fluid_node.models.inlet.inlet_contour`), rejects a step whose boundary flux is
incompatible (the enclosed fluid is incompressible), reuses the LU factors of earlier
solves if asked (:class:`~fluid_node.models.linear_algebra.ReusedFactorization`), and
leaves the solve on the closed polygon to its subclasses (``_closed_contour``, ``_field``):
:class:`~fluid_node.models.potential.PotentialFlow`,
:class:`~fluid_node.models.stokes.StokesFlow`, or a plugin (docs/design.md#plugins).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from ..panels import Panels
from .checks import (
    StepRejected,
    check_minimum_gap,
    evaluation_points,
    inflow_flux,
    nodal_array,
    relative_to,
)
from .inlet import inlet_contour, inlet_fractions
from .linear_algebra import ReusedFactorization
from .settings import InletSettings

__all__ = ["FluidModel"]


class FluidModel:
    """A boundary-element fluid model of the wall closed by the inlet.

    Every model maps the wall interface (nodes X, velocities U, hinge to hinge,
    counter-clockwise) and the inflow ``{"flux": Q}`` to the traction by the fluid on the
    wall at the nodes (force per current length, positive pressure along the outward
    normal), gauged so that its mean normal part over the whole closed fluid boundary
    (wall + inlet) vanishes,

        sum_i T_i . m_i = 0,   m_i = (h_{i-1} n_{i-1} + h_i n_i) / 2,

    the exact integral of the piecewise linear traction against the panel normals.

    Parameters
    ----------
    settings : the model's settings dataclass (``Settings``), or
    **values : its keys as keywords (the others take their defaults).
        The values are taken as they are: a mapping is validated where it enters
        (``fluid_node.load_model``, ``fluid_node.checked_settings``).
    """

    name: ClassVar[str] = "base"
    #: The settings dataclass of the model's keys.
    Settings: ClassVar[type[InletSettings]] = InletSettings
    #: Dense float64 matrices of the size of the model's system held at once (the
    #: bordered system and the LU factors); 0: no dense system.
    dense_matrices: ClassVar[int] = 0
    #: Unknowns per boundary node of the dense system.
    unknowns_per_node: ClassVar[int] = 1

    settings: InletSettings
    compatibility_tolerance: float
    #: Walls closer than this are refused (StepRejected, ``checks.check_minimum_gap``):
    #: 0 (no check) unless the structure's contact sets it (a fraction of contact.dhat).
    minimum_gap: float
    inlet_fractions: np.ndarray
    last_diagnostics: dict[str, float]

    def __init__(self, settings: InletSettings | None = None, /, **values: Any) -> None:
        if settings is None:
            settings = self.Settings(**values)
        elif values:
            raise TypeError(f"{type(self).__name__}: give the settings or keywords, not both")
        self.settings = settings
        self.compatibility_tolerance = settings.compatibility_tolerance
        self.minimum_gap = 0.0
        self.inlet_fractions = inlet_fractions(settings.inlet_panels, settings.inlet_refinement)
        self.last_diagnostics = {}
        self._reused: ReusedFactorization | None = None

    @classmethod
    def dense_bytes(cls, settings: InletSettings, wall_nodes: int) -> int:
        """Estimated peak memory of the dense boundary-element matrices for a wall of
        ``wall_nodes`` nodes closed by the inlet of ``settings`` (they grow as N^2)."""
        inlet = len(inlet_fractions(settings.inlet_panels, settings.inlet_refinement)) - 2
        unknowns = cls.unknowns_per_node * (wall_nodes + max(inlet, 0) + 2) + 3
        return int(cls.dense_matrices * 8 * unknowns**2)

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
            X = nodal_array(anchor, "anchor")
            self.solve(X, np.zeros_like(X), {"flux": 0.0})

    def solve(self, X: np.ndarray, U: np.ndarray, inflow: dict[str, Any],
              panel_flux: np.ndarray | None = None) -> np.ndarray:
        """Traction (n, 2) by the fluid on the wall nodes X with velocities U.

        The wall is closed by the inlet carrying ``inflow["flux"]``; ``panel_flux``
        (n - 1,), the membrane's flux between consecutive wall nodes, adds the normal
        bubbles that make every wall panel carry it (:mod:`fluid_node.models.inlet`). The
        gauge is taken over the whole closed boundary.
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
        points = evaluation_points(points)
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
        points = evaluation_points(points)
        traction, core, density = self._closed_contour(panels, V)
        self.last_diagnostics = {**core, "flux_mismatch": mismatch}
        return {**self._field(panels, V, np.zeros(panels.n), density, points),
                "traction": traction}

    def _wall_problem(self, X, U, inflow, panel_flux):
        """Checked inputs of :meth:`solve` -> the closed polygon's panels, nodal velocities,
        bubbles, the (node, inlet-side panel) pairs of the hinges, and the diagnostics of
        :func:`inlet_contour`."""
        X = nodal_array(X, "X", finite=False)  # inlet_contour checks that X and U are finite
        U = nodal_array(U, "U", X.shape, finite=False)
        panels, V, bubble, diagnostics = inlet_contour(
            X, U, inflow_flux(inflow), self.inlet_fractions, panel_flux)
        check_minimum_gap(panels.nodes, self.minimum_gap, "X (wall closed by the inlet)")
        self._check_compatibility(diagnostics["flux_mismatch"], "wall flux vs inflow")
        hinges = ((0, panels.n - 1), (len(X) - 1, len(X) - 1))  # (node, inlet-side panel)
        return panels, V, bubble, hinges, diagnostics

    def _closed_problem(self, P, V):
        try:
            panels = Panels.from_polygon(P, "P")
        except ValueError as error:
            raise StepRejected(str(error)) from error
        check_minimum_gap(panels.nodes, self.minimum_gap, "P")
        V = nodal_array(V, "V", panels.nodes.shape)
        mismatch = relative_to(panels.normal_flux(V), panels.absolute_normal_flux(V))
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
        """StepRejected when the relative flux ``mismatch`` of the boundary exceeds
        ``compatibility_tolerance`` (:mod:`fluid_node.models.inlet`)."""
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

"""Volume-constrained Newton solver and backward Euler time step of the membrane.

One step n -> n+1 of size dt solves for the Hermite dofs x = x_{n+1} (free dofs: all
but the hinge positions) and the pressure lambda together::

    R(x, lambda) = M (x - x_n - dt v_n) / dt^2 + a(x) - F(x) - lambda A'(x) = 0
    A(x) = V                                       (V = target_volume)

with a(x) the membrane plus bending form, F the fluid traction load (traction held
fixed within the solve), A the enclosed area and M the consistent mass. This is backward
Euler in first-order form: v_{n+1} = (x_{n+1} - x_n)/dt, a_{n+1} = (v_{n+1} - v_n)/dt
(``structure.time_scheme = "backward-euler"``, the paper's). With ``"bdf2"`` both
derivatives take the variable-step BDF2 weights of
:func:`structure_node.time_integrators.time_derivative_weights`,
v_{n+1} = c0 x_{n+1} + c1 x_n + c2 x_{n-1} and a_{n+1} = c0 v_{n+1} + c1 v_n + c2 v_{n-1},
so the mass term is M (c0^2 x - known) with the tangent c0^2 M (second order, with far
less numerical damping).
Quasi-static steps (inertia = false) drop the mass term; the velocity is still the
difference quotient. Their Newton start is the extrapolated state moved along the uniform
expansion to the target area (``_expanded``: a normal offset, M^-1 dA/dx in the unit mass
metric): from a stress-free state, where every shape mode that keeps the area is soft, it
makes the membrane taut so that Newton converges (a stress-free arc inflates to Laplace's
arc). A slack state that no expansion makes taut (the flat pancake) stays ill-posed.
lambda times the outward normal is the inflating load.

The traction is given at the k E + 1 interface points (k = structure.interface_points,
the points xi = j/k of every element plus the last end point, see `HermiteMesh`),
piecewise linear along the fluid's polygon through them; its load F(x) is the exact
conjugate of the power the fluid receives (`structure_node.transfer`: it depends on x
and on x_n through the panel fluxes), with its exact tangent. The interface X, U are the
Hermite curve x_{n+1} and (x_{n+1} - x_n)/dt at those points (k = 1: the element end
points), plus the panel fluxes.

Newton on the saddle-point system (K = dR/dx, a = A'(x) on free dofs)::

    [ K    -a ] [dx     ]   [ -R    ]
    [ -a^T  0 ] [dlambda] = [ A - V ]

by bordering: one banded LU of K (half bandwidth 7, LAPACK dgbsv's algorithm compiled in
`kernels.banded.banded_solve`) with two right-hand sides,
K z1 = R and K z2 = a, then dlambda = (a^T z1 - (A - V)) / (a^T z2), dx = -z1 + z2 dlambda.
Each iteration costs O(elements). A backtracking line search on the merit
phi = (|R| / s)^2 + ((A - V)/V)^2 (s the force scale of the current iterate) keeps Newton
robust. Convergence: |R| <= newton_tolerance * s + F, where s = sum of the norms of the
force terms (membrane + bending, inertia, traction, pressure) and F = 4 eps | |K| |x| |_2
is the round-off floor of |R| estimated from the last tangent (when all forces are tiny,
e.g. the floppy start of an inflation or fine meshes, it exceeds newton_tolerance * s and
the residual cannot go lower), AND |A - V| <= 1e-12 V.
A failed line search within STAGNATION_FACTOR of that test is accepted (round-off
stagnation). When the force test holds before and after the full Newton step (|R| at its
round-off floor, fine meshes), that step is taken if it reduces |A - V|: the noise of |R|
would otherwise defeat the descent test of phi and leave the volume error above its
tolerance.
With contact on (``contact.enabled``, `structure_node.contact`, docs/design.md#contact) the
barrier's gradient joins R and the force scale, and its Hessian K; while a pair is within
dhat the bordered solve factorises the band plus that sparse Hessian with SuperLU
(`contact.bordered_sparse_direction`), and every line search, and a Newton start that moves
from x_n, begins at the fraction of the step that the continuous collision check allows
(`ContactModel.step_bound`), so that no iterate crosses. With no pair within dhat and no
collision on the way, the iteration is the one without contact, bit for bit.
Failure (iteration cap, failed line search, singular or non-finite system) returns a
``Status.DISCARD`` result and the caller's state is untouched.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from inflatables.contract import Status
from structure_node import forms
from structure_node.config import ContactSettings, StructureSettings
from structure_node.contact import (
    ContactModel,
    ContactTerms,
    bordered_sparse_direction,
    contact_roundoff,
)
from structure_node.geometry import ReferenceCurve
from structure_node.hermite import HermiteMesh
from structure_node.kernels import banded, element_loops, newton_system
from structure_node.time_integrators import make_integrator
from structure_node.transfer import InterfaceTransfer

__all__ = ["NewtonResult", "StructureSolver", "StructureState", "VOLUME_TOLERANCE"]

VOLUME_TOLERANCE = 1e-12
"""Relative volume error |A - V| / V required at acceptance of a step."""

_ARMIJO = 1e-4
STAGNATION_FACTOR = 10.0
"""A Newton iterate whose line search finds no descent is accepted when its residual is
within this factor of the convergence test (the round-off floor ``_roundoff_floor``
estimates can be low: a slowed-down inflation, nearly static and taut, stagnated at
1.7e-10 against the tolerance 1e-10 and every retry failed the same way)."""
_MAX_BACKTRACKS = 30
_NO_TRACTION = np.empty((0, 2))
_TINY = float(np.finfo(float).tiny)
_NO_PREDICTOR = np.empty(0)


@dataclass(eq=False)
class StructureState:
    """Time-stepping state: dofs x_n, dof velocities v_n (both (4 (E+1),)), time, pressure,
    and the state one step back (x_{n-1}, v_{n-1} and the step dt_{n-1} from there to
    here; zeros and 0.0 before the first step), which BDF2 needs; generalized-alpha's
    pseudo-acceleration a_n and acceleration x''_n (dof vectors) and Newmark's rate and
    pseudo-acceleration of every interface panel's area (None before the first step: at
    rest, zero), ``structure_node.time_integrators``.

    The pressure of the last step is the multiplier's Newton start value, so it is state:
    a step redone from a restored state is bit-identical.
    """

    dofs: np.ndarray
    velocity: np.ndarray
    time: float
    pressure: float
    previous_dofs: np.ndarray | None = None
    previous_velocity: np.ndarray | None = None
    previous_dt: float = 0.0
    acceleration: np.ndarray | None = None
    true_acceleration: np.ndarray | None = None
    panel_rate: np.ndarray | None = None
    panel_acceleration: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in ("previous_dofs", "previous_velocity", "acceleration",
                     "true_acceleration"):
            if getattr(self, name) is None:
                setattr(self, name, np.zeros_like(self.dofs))

    def copy(self) -> StructureState:
        """Deep copy."""
        return StructureState(
            self.dofs.copy(), self.velocity.copy(), float(self.time), float(self.pressure),
            self.previous_dofs.copy(), self.previous_velocity.copy(), float(self.previous_dt),
            self.acceleration.copy(), self.true_acceleration.copy(),
            None if self.panel_rate is None else self.panel_rate.copy(),
            None if self.panel_acceleration is None else self.panel_acceleration.copy())

    def same_as(self, other: StructureState) -> bool:
        """Whether ``other`` is this state bit for bit, field by field (``==`` is identity:
        a dataclass's generated ``==`` would take the arrays' comparison as a truth value)."""
        if self is other:
            return True
        for name in _FIELDS:
            mine, theirs = getattr(self, name), getattr(other, name)
            arrays = isinstance(mine, np.ndarray) or isinstance(theirs, np.ndarray)
            if not (np.array_equal(mine, theirs) if arrays else mine == theirs):
                return False
        return True


_FIELDS = tuple(f.name for f in fields(StructureState))


@dataclass
class NewtonResult:
    """Outcome of one step's Newton solve.

    Attributes
    ----------
    status : Status
        ``Status.OK`` or ``Status.DISCARD``.
    message : str
        Empty when ok, else why the step was discarded.
    state : StructureState or None
        The new state (ok only).
    volume : float
        Enclosed area of the last iterate.
    newton_iterations : int
        Linear solves performed.
    history : list of (float, float)
        Relative force residual and relative volume error at each iterate.
    """

    status: Status
    message: str
    state: StructureState | None
    volume: float
    newton_iterations: int
    history: list[tuple[float, float]] = field(default_factory=list)


@dataclass
class _Evaluation:
    residual: np.ndarray          # R on free dofs
    volume_error: float           # A - V
    volume: float
    area_gradient: np.ndarray     # A'(x) on free dofs
    scale: float                  # force scale s
    slopes: np.ndarray            # Dx at the quadrature points
    residual_norm: float          # |R|
    is_finite: bool               # R, the volume and the scale are finite
    contact: ContactTerms | None = None  # the barrier's part, None when no pair is active

    def relative(self, target_volume: float) -> tuple[float, float]:
        return self.residual_norm / self.scale, abs(self.volume_error) / target_volume

    def finite(self) -> bool:
        return self.is_finite


class StructureSolver:
    """Hermite membrane with the volume constraint, for one validated configuration.

    Parameters
    ----------
    curve : ReferenceCurve
        Reference curve (nodes, hinges, exact initial dofs).
    structure : StructureSettings
        The structure section, checked where it entered (the component's instantiate).
    contact : ContactSettings, optional
        The contact section; None or not enabled: no contact (`structure_node.contact`).
    """

    def __init__(self, curve: ReferenceCurve, structure: StructureSettings,
                 contact: ContactSettings | None = None) -> None:
        self.curve = curve
        self.structure = structure
        self.mesh = mesh = HermiteMesh(curve.node_parameters, structure.quadrature_points,
                                       structure.interface_points)
        self.membrane = forms.MembraneForm(mesh, structure.model, structure.stiffness)
        self.transfer = InterfaceTransfer(mesh)
        self.inertia = structure.inertia
        self.integrator = make_integrator(structure.time_scheme, structure.rho_infinity)
        self.tolerance = structure.newton_tolerance
        self.max_iterations = structure.max_newton_iterations
        self.hinges = curve.hinges
        bending = forms.bending_matrix(mesh, structure.bending)
        hessian = forms.area_hessian(mesh)
        self._bending = forms.BendingForce(mesh, bending)
        self._bending_band = mesh.assemble_banded(bending)
        self._area_hessian = forms.ElementOperator(mesh, hessian)
        self._area_hessian_band = mesh.assemble_banded(hessian)
        if self.inertia:
            mass = forms.mass_matrix(mesh, structure.density)
            self._mass = forms.ElementOperator(mesh, mass)
            self._mass_band = mesh.assemble_banded(mass)
            mass_stack = self._mass.stacked
        else:  # the metric of the quasi-static predictor (``_expanded``)
            self._metric_band = mesh.assemble_banded(forms.mass_matrix(mesh, 1.0))
            mass_stack = np.empty((0, 8, 8))
        self._constant_band: tuple[float, np.ndarray] | None = None
        # the kernels' arguments that do not change (``_evaluate``, ``_tangent``)
        self._rule = (mesh.lengths, mesh.weights, mesh.tables, mesh.load_weights,
                      mesh.load_tables, mesh.load_segment, mesh.corner_values, mesh.free_index)
        self._operators = (self._bending.stacked, self._area_hessian.stacked, mass_stack)
        self._material = (float(structure.stiffness), self.membrane.kirchhoff)
        self._chord = forms.inlet_chord(self.hinges)
        self._sizes = (mesh.n_free, (mesh.quadrature_points, mesh.elements, 2))
        self.contact = (ContactModel(mesh, self.hinges, contact)
                        if contact is not None and contact.enabled else None)

    # -- public ----------------------------------------------------------------------

    def initial_state(self, time: float) -> StructureState:
        """Exact-curve dofs at rest, pressure 0."""
        dofs = self.curve.initial_dofs().ravel()
        return StructureState(dofs, np.zeros_like(dofs), float(time), 0.0)

    def volume(self, dofs: np.ndarray) -> float:
        """Enclosed area of the Hermite curve plus the inlet chord."""
        return forms.area(self.mesh, self.mesh.field(0, dofs), self.mesh.field(1, dofs),
                          self.hinges)

    def step(self, state: StructureState, dt: float, traction: np.ndarray | None,
             target_volume: float, start: tuple[np.ndarray, float] | None = None
             ) -> NewtonResult:
        """Advance ``state`` by dt to the target volume (``state`` is not modified).

        ``traction`` (k E + 1, 2) per current length at the interface points
        (``mesh.interface_parameters``), or None for none. ``start``: Newton's start
        (dofs, pressure) at t + dt, the answer of the same step to nearby inputs (another
        traction); from it the first Newton step is taken whole, without the convergence
        test before it or the line search (unless the full step is not finite): the answer
        then moves by the linear response to the change even where the change is below
        Newton's tolerance or the residual's round-off floor (fine meshes), which the
        coupling's quasi-Newton needs. Default: the state extrapolated (and, quasi-static,
        expanded to the target volume), with the test and the line search from the first
        step on.
        """
        if traction is not None:
            traction = np.ascontiguousarray(traction, dtype=float)
            if not traction.any():
                traction = None
        inertia = self.integrator.inertia(state, dt)
        mass_predictor = None
        if self.inertia:
            # M x''_{n+1} = w M x + M known: the mass term w M x - (-M known), tangent w M
            mass_predictor = -(self._mass @ inertia.known)
        problem = (inertia, traction, target_volume, mass_predictor, state.dofs)
        if start is not None:
            dofs, pressure = start[0].copy(), float(start[1])
        else:
            dofs = state.dofs + dt * state.velocity  # Newton's start: the state extrapolated
            if not self.inertia:
                dofs = self._expanded(dofs, target_volume)
            pressure = state.pressure
        if self.contact is not None:  # a start that would cross is pulled back towards x_n
            bound = self.contact.step_bound(state.dofs, dofs - state.dofs)
            if bound < 1.0:
                dofs = state.dofs + bound * (dofs - state.dofs)
        evaluation = self._evaluate(dofs, pressure, problem)
        history: list[tuple[float, float]] = []
        floor = 0.0
        for iteration in range(self.max_iterations + 1):
            if not evaluation.finite():
                return self._discard(state, "non-finite residual", evaluation, iteration,
                                     history)
            relative_force, relative_volume = evaluation.relative(target_volume)
            history.append((relative_force, relative_volume))
            whole = start is not None and iteration == 0
            if (not whole and relative_force <= self.tolerance + floor / evaluation.scale
                    and relative_volume <= VOLUME_TOLERANCE):
                return self._accept(state, dofs, pressure, dt, inertia, evaluation, iteration,
                                    history)
            if iteration == self.max_iterations:
                break
            band = self._tangent(dofs, evaluation.slopes, pressure, problem)
            floor = self._roundoff_floor(band, dofs, evaluation.contact)
            step = self._newton_direction(band, evaluation)
            if step is None:
                return self._discard(state, "singular saddle-point system", evaluation,
                                     iteration + 1, history)
            increment, pressure_increment = step
            merit = relative_force**2 + relative_volume**2
            force_test = self.tolerance + floor / evaluation.scale
            alpha = 1.0 if self.contact is None else self.contact.step_bound(dofs, increment)
            for _ in range(_MAX_BACKTRACKS):
                trial_dofs = dofs + alpha * increment
                trial_pressure = pressure + alpha * pressure_increment
                trial = self._evaluate(trial_dofs, trial_pressure, problem)
                if trial.finite():
                    if whole:
                        break
                    force = trial.residual_norm / evaluation.scale
                    volume = abs(trial.volume_error) / target_volume
                    if force**2 + volume**2 <= (1.0 - 2.0 * _ARMIJO * alpha) * merit:
                        break
                    if (alpha == 1.0 and relative_force <= force_test and force <= force_test
                            and volume < relative_volume):
                        # the force residual is at its round-off floor before and after the
                        # full step, and its noise defeats the descent test (fine meshes):
                        # the full step, which reduces the volume error, is taken
                        break
                alpha *= 0.5
            else:
                if (relative_force <= STAGNATION_FACTOR * force_test
                        and relative_volume <= VOLUME_TOLERANCE):
                    # no descent is left within STAGNATION_FACTOR of the tolerance: the
                    # residual is at its round-off floor, which the estimate undershot
                    return self._accept(state, dofs, pressure, dt, inertia, evaluation,
                                        iteration, history)
                return self._discard(state, "line search failed", evaluation, iteration + 1,
                                     history)
            dofs, pressure, evaluation = trial_dofs, trial_pressure, trial
        return self._discard(state, "iteration cap reached", evaluation, self.max_iterations,
                             history)

    # -- internals -------------------------------------------------------------------

    def _evaluate(self, dofs: np.ndarray, pressure: float, problem: tuple) -> _Evaluation:
        """Residual, volume, area gradient and force scale at (dofs, pressure)
        (`newton_system.step_residual`, one pass over the elements)."""
        inertia, traction, target_volume, mass_predictor, previous = problem
        n_free, points = self._sizes
        residual, gradient, slopes = np.empty(n_free), np.empty(n_free), np.empty(points)
        scale, volume, norm, finite = newton_system.step_residual(
            dofs, previous, _NO_TRACTION if traction is None else traction, float(pressure),
            inertia.mass_weight, _NO_PREDICTOR if mass_predictor is None else mass_predictor,
            *self._rule, *self._operators, *self._material, self._chord, residual, gradient,
            slopes)
        terms = None if self.contact is None else self.contact.evaluate(dofs)
        if terms is not None:  # the barrier's force, a term of the residual and its scale
            force = terms.gradient[self.mesh.free]
            residual += force
            norm = float(np.linalg.norm(residual))
            scale += float(np.linalg.norm(force))
            finite = finite and bool(np.isfinite(terms.energy)) and bool(np.isfinite(norm))
        return _Evaluation(residual, volume - target_volume, volume, gradient,
                           max(scale, _TINY), slopes, norm, finite, terms)

    def _constant_tangent(self, mass_weight: float) -> np.ndarray:
        """Bending (+ the step's mass weight w times the mass; w = 1 / dt^2 for backward
        Euler) in band storage, cached for the last w."""
        if self._constant_band is None or self._constant_band[0] != mass_weight:
            band = self._bending_band.copy(order="F")
            if self.inertia:
                band += mass_weight * self._mass_band
            self._constant_band = (mass_weight, band)
        return self._constant_band[1]

    def _tangent(self, dofs: np.ndarray, slopes: np.ndarray, pressure: float,
                 problem: tuple) -> np.ndarray:
        """Tangent in band storage (exact; `newton_system.step_tangent`), the membrane's at
        ``slopes`` (Dx of ``dofs`` at the quadrature points, as `_evaluate` returns them)."""
        inertia, traction, previous = problem[0], problem[1], problem[4]
        return newton_system.step_tangent(
            dofs, previous, _NO_TRACTION if traction is None else traction, slopes,
            float(pressure), self._constant_tangent(inertia.mass_weight), self._area_hessian_band,
            *self._rule, *self._material)

    def _expanded(self, dofs: np.ndarray, target_volume: float) -> np.ndarray:
        """Quasi-static predictor: ``dofs`` moved along the uniform expansion to the target
        area (linearised). The L2 gradient of the area is the normal field, M^-1 dA/dx in
        the dofs (M the unit mass matrix), so the move is a uniform normal offset, which
        stretches a curve evenly; from a stress-free state it makes the membrane taut,
        where Newton converges."""
        free = self.mesh.free
        gradient = (self._area_hessian @ dofs)[free]
        direction = gradient[:, None].copy()
        if banded.banded_solve(self._metric_band.copy(order="F"), direction) != 0:
            return dofs
        rate = float(gradient @ direction[:, 0])
        if not rate > 0.0:
            return dofs
        moved = dofs.copy()
        moved[free] += (target_volume - self.volume(dofs)) / rate * direction[:, 0]
        return moved

    def _roundoff_floor(self, band: np.ndarray, dofs: np.ndarray,
                        contact: ContactTerms | None = None) -> float:
        """Round-off level of |R|: representing x to eps |x_j| per entry moves R_i by up
        to sum_j |K_ij| eps |x_j|; the 2-norm of that vector, times
        `banded.ROUNDOFF_FACTOR` (`banded.roundoff_floor`), plus the same of the
        barrier's Hessian when pairs are active."""
        floor = banded.roundoff_floor(band, dofs, self.mesh.free)
        if contact is not None:
            floor += contact_roundoff(contact, dofs[self.mesh.free])
        return floor

    def _newton_direction(self, band: np.ndarray,
                          evaluation: _Evaluation) -> tuple[np.ndarray, float] | None:
        """Bordered solve of the saddle-point system (overwrites ``band``;
        `banded.bordered_direction`): the increment of all dofs (zero at the hinges) and
        of the pressure, None if the system is singular or the solution not finite."""
        if evaluation.contact is not None:  # distant dofs coupled: a sparse LU
            increment, pressure_increment, ok = bordered_sparse_direction(
                band, evaluation.contact.hessian, evaluation.residual,
                evaluation.area_gradient, evaluation.volume_error, self.mesh.free_index)
            return (increment, pressure_increment) if ok else None
        increment, pressure_increment, ok = banded.bordered_direction(
            band, evaluation.residual, evaluation.area_gradient, evaluation.volume_error,
            self.mesh.free_index)
        return (increment, pressure_increment) if ok else None

    def _accept(self, state: StructureState, dofs: np.ndarray, pressure: float, dt: float,
                inertia, evaluation: _Evaluation, iterations: int,
                history: list) -> NewtonResult:
        new_state = self.integrator.advanced(state, dofs, pressure, dt, inertia)
        return NewtonResult(Status.OK, "", new_state, evaluation.volume, iterations, history)

    def _discard(self, state: StructureState, reason: str, evaluation: _Evaluation,
                 iterations: int, history: list) -> NewtonResult:
        force, volume = history[-1] if history else (float("nan"), float("nan"))
        message = (f"structure Newton failed: {reason} after {iterations} iteration(s) "
                   f"(relative residual {force:.3e}, relative volume error {volume:.3e})")
        if not self.inertia:
            tension = self._min_tension(state.dofs)
            if tension <= 0.0:
                message += (f"; the membrane is slack (min tension {tension:.3e} <= 0, only "
                            "the bending regularisation resists): a quasi-static step needs "
                            "a taut state, use structure.inertia = true")
        volume_value = evaluation.volume if np.isfinite(evaluation.volume) else float("nan")
        return NewtonResult(Status.DISCARD, message, None, volume_value, iterations, history)

    def max_strain(self, dofs: np.ndarray) -> float:
        """The largest |nu - 1| over the quadrature points (nu = |Dx|, the stretch)."""
        return element_loops.max_strain(self.mesh.field(1, dofs))

    def _min_tension(self, dofs: np.ndarray) -> float:
        """Smallest membrane tension f(nu) nu over the quadrature points (< 0: compressed)."""
        slopes = self.mesh.field(1, dofs)
        stretch = np.linalg.norm(slopes, axis=-1)
        f, _ = self.membrane.coefficients(stretch)
        return float(np.min(f * stretch))

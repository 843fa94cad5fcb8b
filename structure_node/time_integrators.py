"""Time integrators of the membrane: named parts, chosen by ``structure.time_scheme``.

Every scheme advances the second-order system of ``structure_node.solver``,

    M x'' + a(x) - F(x) - lambda A'(x) = 0,    A(x) = V(t),

by one implicit solve per step for x_{n+1} and lambda_{n+1}, with the constraint met at
t_{n+1}. What a scheme decides is how x'' and x' at t_{n+1} follow from x_{n+1} and the
state it keeps; for all of them the acceleration is affine in the new positions,

    x''_{n+1} = w x_{n+1} + k        (w: ``Inertia.mass_weight``, k: ``Inertia.known``),

so the solver's mass term is M (w x - (-k)) with the constant tangent w M. The schemes:

- ``"backward-euler"`` (``Multistep``, order 1, the paper's): v_{n+1} = (x_{n+1} - x_n)/dt,
  x''_{n+1} = (v_{n+1} - v_n)/dt. Its numerical damping is of first order in dt.
- ``"bdf2"`` (``Multistep``, order 2): both derivatives by the variable-step BDF2 weights
  of :func:`time_derivative_weights`, y'(t_{n+1}) ~ c0 y_{n+1} + c1 y_n + c2 y_{n-1}.
- ``"generalized-alpha"`` (:class:`GeneralizedAlpha`, order 2): Chung and Hulbert's method
  in the form of Arnold and Bruls for constrained systems (the equation of motion and the
  constraint at t_{n+1}), with the high-frequency damping set by its spectral radius at
  infinite frequency ``structure.rho_infinity`` (1: none, 0: the largest). Newmark's
  relations with a pseudo-acceleration a,

      x_{n+1} = x_n + dt v_n + dt^2 ((1/2 - beta) a_n + beta a_{n+1}),
      v_{n+1} = v_n + dt ((1 - gamma) a_n + gamma a_{n+1}),
      (1 - alpha_m) a_{n+1} + alpha_m a_n = (1 - alpha_f) x''_{n+1} + alpha_f x''_n,

  alpha_m = (2 rho - 1)/(rho + 1), alpha_f = rho/(rho + 1), gamma = 1/2 - alpha_m + alpha_f,
  beta = (gamma + 1/2)^2 / 4: second order with the least low-frequency damping for a
  given rho (the structural-dynamics standard).

Higher order was measured and not taken: a BDF3 of the same form (the cubic through four
points) amplifies every undamped oscillation with omega dt below about 1.9 (|R(i y)| =
1.04 at y = 1), so the lightly damped membrane of the paper's case left the small-strain
band at t = 150 and its walls crossed at t = 160 (64 elements, dt = 0.44), and more so at
smaller dt; no linear multistep method above order 2 is A-stable (Dahlquist), and an
implicit Runge-Kutta method would take several coupled solves per step
(docs/design.md#time-integration).

Fluxes. The fluid needs the rate of the enclosed area that the wall velocities carry, the
coordinator the same rate of the target volume (:meth:`TimeIntegrator.volume_flux`), so
that the two agree exactly: a multistep scheme takes the rate of the areas by its weights
(the structure adds to the panel fluxes what makes their sum the weights' rate of the
area, ``structure_node.transfer``); generalized-alpha applies Newmark's relations to the
swept area of every panel and to the target volume, linear maps whose sums agree to
round-off.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

__all__ = ["TIME_SCHEMES", "GeneralizedAlpha", "Inertia", "Multistep", "RateMemory",
           "TimeIntegrator", "make_integrator", "newmark_rate", "time_derivative_weights"]

TIME_SCHEMES = ("backward-euler", "bdf2", "generalized-alpha")
"""The accepted ``structure.time_scheme`` names (module docstring)."""


def time_derivative_weights(scheme: str, dt: float,
                            previous_dt: float = 0.0) -> tuple[float, float, float]:
    """Weights (c0, c1, c2) of y'(t_{n+1}) ~ c0 y_{n+1} + c1 y_n + c2 y_{n-1}.

    Backward Euler: (1, -1, 0) / dt. BDF2 with the step ratio w = dt / previous_dt,

        c0 = (1 + 2 w) / ((1 + w) dt),  c1 = -(1 + w) / dt,  c2 = w^2 / ((1 + w) dt)

    ((3/2, -2, 1/2) / dt for equal steps; zero-stable for w < 1 + sqrt 2). Without a
    previous step (previous_dt = 0, the first step) BDF2 takes backward Euler's weights.
    The weights sum to zero.

    Parameters
    ----------
    scheme : {"backward-euler", "bdf2"}
    dt : float
        The step t_{n+1} - t_n, > 0.
    previous_dt : float
        The step before, t_n - t_{n-1}; 0 when there is none.
    """
    if scheme == "backward-euler" or previous_dt <= 0.0:
        return 1.0 / dt, -1.0 / dt, 0.0
    ratio = dt / previous_dt
    return ((1.0 + 2.0 * ratio) / ((1.0 + ratio) * dt), -(1.0 + ratio) / dt,
            ratio**2 / ((1.0 + ratio) * dt))


def newmark_rate(change, dt: float, rate, acceleration, beta: float, gamma: float):
    """Newmark's relations for y with y_{n+1} - y_n = ``change``: (rate, a) at n+1,

        a_{n+1} = (change - dt rate_n - dt^2 (1/2 - beta) a_n) / (beta dt^2),
        rate_{n+1} = rate_n + dt ((1 - gamma) a_n + gamma a_{n+1}),

    elementwise for arrays (``rate``, ``acceleration`` the values at n)."""
    new_acceleration = ((change - dt * rate - dt * dt * (0.5 - beta) * acceleration)
                        / (beta * dt * dt))
    return rate + dt * ((1.0 - gamma) * acceleration + gamma * new_acceleration), \
        new_acceleration


@dataclass(frozen=True)
class Inertia:
    """The acceleration of a step as an affine map of the new positions,
    x''_{n+1} = mass_weight x_{n+1} + known (known: a dof vector)."""

    mass_weight: float
    known: np.ndarray


@dataclass(frozen=True)
class RateMemory:
    """What the coordinator keeps of the target volume's rate between steps: the last
    step (multistep schemes) and Newmark's rate and pseudo-acceleration of the volume
    (generalized-alpha); all zero before the first step (at rest)."""

    previous_dt: float = 0.0
    rate: float = 0.0
    acceleration: float = 0.0


class TimeIntegrator:
    """The interface of a time scheme (module docstring); the solver and the coordinator
    call nothing else of it."""

    name: str = ""
    order: int = 0

    def inertia(self, state, dt: float) -> Inertia:
        """x''_{n+1} as an affine map of x_{n+1}, from ``state`` (a StructureState)."""
        raise NotImplementedError

    def advanced(self, state, dofs: np.ndarray, pressure: float, dt: float,
                 inertia: Inertia):
        """The StructureState after an accepted step to the positions ``dofs`` and the
        pressure level ``pressure`` (``inertia``: the step's map, :meth:`inertia`)."""
        raise NotImplementedError

    def panel_flux(self, transfer, before, after, dt: float) -> np.ndarray:
        """The panel fluxes of an accepted step from ``before`` to ``after`` (States),
        this scheme's rate of every panel's area (``transfer``: the InterfaceTransfer)."""
        raise NotImplementedError

    def volume_flux(self, volume: Callable[[float], float], t: float, t_next: float,
                    dt: float, memory: RateMemory) -> tuple[float, RateMemory]:
        """The rate of the target volume v(t) this scheme gives at t_next for the step dt
        from t (the clock's step size: t_next - t up to round-off), and the memory to keep
        once the step is accepted."""
        raise NotImplementedError


class Multistep(TimeIntegrator):
    """Backward Euler or BDF2 (module docstring): both derivatives by the same weights."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.order = 1 if name == "backward-euler" else 2

    def weights(self, dt: float, previous_dt: float) -> tuple[float, float, float]:
        return time_derivative_weights(self.name, dt, previous_dt)

    def inertia(self, state, dt: float) -> Inertia:
        # a_{n+1} = c0 v_{n+1} + c1 v_n + c2 v_{n-1}, v_{n+1} = c0 x + c1 x_n + c2 x_{n-1}
        c0, c1, c2 = self.weights(dt, state.previous_dt)
        known = (c0 * (c1 * state.dofs + c2 * state.previous_dofs)
                 + c1 * state.velocity + c2 * state.previous_velocity)
        return Inertia(c0**2, known)

    def advanced(self, state, dofs, pressure, dt, inertia):
        """v_{n+1} = c0 x_{n+1} + c1 x_n + c2 x_{n-1}; x_n, v_n, dt become the state one
        step back."""
        c0, c1, c2 = self.weights(dt, state.previous_dt)
        velocity = c0 * dofs + c1 * state.dofs + c2 * state.previous_dofs
        return type(state)(dofs, velocity, state.time + dt, pressure, state.dofs.copy(),
                           state.velocity.copy(), dt)

    def panel_flux(self, transfer, before, after, dt):
        """The exact swept-area rate between consecutive points, with BDF2's term that
        makes their sum the three-point rate of the area (``structure_node.transfer``)."""
        c2 = self.weights(dt, before.previous_dt)[2]
        return transfer.panel_flux(after.dofs, before.dofs, after.velocity,
                                   before.previous_dofs, c2)

    def volume_flux(self, volume, t, t_next, dt, memory):
        """c0 v(t_next) + c1 v(t) + c2 v(t - previous_dt); BDF2 in differences from v(t)
        (the weights sum to zero), so that a constant volume has exactly no rate, where
        the three-term sum would leave a round-off flux (1e-14)."""
        c0, c1, c2 = self.weights(dt, memory.previous_dt)
        target, now = float(volume(t_next)), float(volume(t))
        if c2:
            flux = c0 * (target - now) + c2 * (float(volume(t - memory.previous_dt)) - now)
        else:
            flux = c0 * target + c1 * now
        return flux, RateMemory(previous_dt=dt)


class GeneralizedAlpha(TimeIntegrator):
    """Chung and Hulbert's generalized-alpha method (module docstring).

    Parameters
    ----------
    rho_infinity : float
        Spectral radius at infinite frequency, in [0, 1].
    """

    name = "generalized-alpha"
    order = 2

    def __init__(self, rho_infinity: float) -> None:
        rho = float(rho_infinity)
        self.rho_infinity = rho
        self.alpha_m = (2.0 * rho - 1.0) / (rho + 1.0)
        self.alpha_f = rho / (rho + 1.0)
        self.gamma = 0.5 - self.alpha_m + self.alpha_f
        self.beta = 0.25 * (self.gamma + 0.5) ** 2

    def inertia(self, state, dt: float) -> Inertia:
        """From Newmark's position relation a_{n+1} = (x_{n+1} - x_n - dt v_n
        - dt^2 (1/2 - beta) a_n) / (beta dt^2) and the alpha relation."""
        weight = (1.0 - self.alpha_m) / ((1.0 - self.alpha_f) * self.beta * dt * dt)
        known = (-weight * (state.dofs + dt * state.velocity
                            + dt * dt * (0.5 - self.beta) * state.acceleration)
                 + (self.alpha_m * state.acceleration - self.alpha_f * state.true_acceleration)
                 / (1.0 - self.alpha_f))
        return Inertia(weight, known)

    def advanced(self, state, dofs, pressure, dt, inertia):
        """(v_{n+1}, a_{n+1}) by Newmark's relations and x''_{n+1} = w x_{n+1} + k kept
        for the next step; the panels' rates stay those of ``state`` until
        :meth:`panel_flux` sets them."""
        velocity, acceleration = newmark_rate(dofs - state.dofs, dt, state.velocity,
                                              state.acceleration, self.beta, self.gamma)
        return type(state)(dofs, velocity, state.time + dt, pressure, state.dofs.copy(),
                           state.velocity.copy(), dt, acceleration,
                           inertia.mass_weight * dofs + inertia.known, state.panel_rate,
                           state.panel_acceleration)

    def panel_flux(self, transfer, before, after, dt):
        """Newmark's rate of the area each panel swept (the exact swept areas of backward
        Euler's panel fluxes times dt), kept in ``after`` with its pseudo-acceleration."""
        swept = dt * transfer.panel_flux(after.dofs, before.dofs, (after.dofs - before.dofs) / dt)
        zero = np.zeros_like(swept)
        rate, acceleration = newmark_rate(
            swept, dt, zero if before.panel_rate is None else before.panel_rate,
            zero if before.panel_acceleration is None else before.panel_acceleration,
            self.beta, self.gamma)
        after.panel_rate, after.panel_acceleration = rate, acceleration
        return rate

    def volume_flux(self, volume, t, t_next, dt, memory):
        """Newmark's rate of v(t) over the step (the same map as the panels' swept areas)."""
        rate, acceleration = newmark_rate(float(volume(t_next)) - float(volume(t)), dt,
                                          memory.rate, memory.acceleration, self.beta,
                                          self.gamma)
        return rate, RateMemory(previous_dt=dt, rate=rate, acceleration=acceleration)


def make_integrator(time_scheme: str, rho_infinity: float) -> TimeIntegrator:
    """The integrator named ``time_scheme`` (``TIME_SCHEMES``)."""
    if time_scheme == "generalized-alpha":
        return GeneralizedAlpha(rho_infinity)
    if time_scheme in ("backward-euler", "bdf2"):
        return Multistep(time_scheme)
    raise ValueError(f"unknown time scheme {time_scheme!r}; known: {', '.join(TIME_SCHEMES)}")

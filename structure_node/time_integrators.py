"""Time integrators of the structure: the weights of the time derivative of each scheme.

A step n -> n+1 of size dt = t_{n+1} - t_n approximates the time derivative of a quantity y
at the new time by three values of it,

    y'(t_{n+1}) ~ c0 y_{n+1} + c1 y_n + c2 y_{n-1},

with the weights (c0, c1, c2) of the scheme (``structure.time_scheme``, ``TIME_SCHEMES``):

- ``"backward-euler"`` (first order, the paper's damping): (c0, c1, c2) = (1, -1, 0) / dt.
- ``"bdf2"`` (second order, far less numerical damping), with variable steps: with the
  step ratio w = dt / previous_dt (previous_dt = t_n - t_{n-1}),

      c0 = (1 + 2 w) / ((1 + w) dt),  c1 = -(1 + w) / dt,  c2 = w^2 / ((1 + w) dt),

  which is (3/2, -2, 1/2) / dt for equal steps. Zero-stable for w < 1 + sqrt 2 (a doubled
  step after halvings has w = 2). Without a previous step (previous_dt = 0, the first
  step) it starts with backward Euler.

Conventions: the same weights give the velocity from the positions and the acceleration
from the velocities (the first-order form of ``structure_node.solver``),
v_{n+1} = c0 x_{n+1} + c1 x_n + c2 x_{n-1} and a_{n+1} = c0 v_{n+1} + c1 v_n + c2 v_{n-1};
the coordinator takes them for the rate of the enclosed area, so that the flux it imposes
is the discrete derivative the structure sees. The weights of every scheme sum to zero
(a constant has no derivative).
"""

from __future__ import annotations

__all__ = ["TIME_SCHEMES", "time_derivative_weights"]

TIME_SCHEMES = ("backward-euler", "bdf2")
"""The accepted ``structure.time_scheme`` names (module docstring)."""


def time_derivative_weights(scheme: str, dt: float,
                            previous_dt: float = 0.0) -> tuple[float, float, float]:
    """Weights (c0, c1, c2) of y'(t_{n+1}) ~ c0 y_{n+1} + c1 y_n + c2 y_{n-1}.

    Parameters
    ----------
    scheme : {"backward-euler", "bdf2"}
        One of ``TIME_SCHEMES`` (module docstring for the weights).
    dt : float
        The step t_{n+1} - t_n, > 0.
    previous_dt : float
        The step before, t_n - t_{n-1}; 0 when there is none (BDF2 then takes backward
        Euler's weights).

    Returns
    -------
    tuple of float
        (c0, c1, c2), summing to zero.
    """
    if scheme == "backward-euler" or previous_dt <= 0.0:
        return 1.0 / dt, -1.0 / dt, 0.0
    ratio = dt / previous_dt
    return ((1.0 + 2.0 * ratio) / ((1.0 + ratio) * dt), -(1.0 + ratio) / dt,
            ratio**2 / ((1.0 + ratio) * dt))

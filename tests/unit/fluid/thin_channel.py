"""A thin channel closed by semicircular caps, and two exact Stokes flows through it: plane
Poiseuille flow and a squeeze film (tests/unit/fluid/test_thin_gap.py, bench/thin_gap.py).

The channel's walls are y = -+h/2 for |x| <= L/2 (gap h, length L), closed by semicircles
of radius h/2 with ``cap_panels`` equal panels each. The wall panels grow geometrically by
2 from the cap panel length pi h / (2 cap_panels) to ``panel`` (the wall panel length of
the middle, so gap / panel = h / panel there).

Exact flows, viscosity mu, the stress sigma = -p I + mu (grad u + grad u^T):

- Poiseuille, u = A (h^2/4 - y^2) e_x, p = -2 mu A x: the wall traction is linear in x, a
  P1 field, so the collocation solution on the walls is exact up to the caps' error.
- Squeeze film, the upper wall moving down at speed V, the lower one at rest, and with
  eta = y + h/2 in [0, h]: u = 6 V x eta (h - eta) / h^3, v = -V (3 eta^2/h^2 - 2 eta^3/h^3),
  p = (6 mu V / h^3) (eta^2 - eta h - x^2) + const. It is an exact Stokes flow (div u = 0,
  mu Lap u = grad p), and on both walls (eta = 0, h) its pressure is the lubrication one,
  p = 6 mu V (L^2/4 - x^2) / h^3, up to a constant; the wall shear is -+6 mu V x / h^2.

The model returns the traction on the wall, -sigma n at the nodes (n the outward normal of
the fluid), with its mean normal part removed: on the lower wall (n = -e_y) its y
component is sigma_yy = -p (v_y = 0 on a wall), so the model's wall pressure is -T_y there
and T_y on the upper wall.
"""

from __future__ import annotations

import numpy as np

MU = 0.2
"""Viscosity of the channel flows."""

AWAY = 0.4
"""The walls are compared where |x| <= AWAY L: 0.1 L (10 to 100 gaps) from the ends."""


def channel(gap: float, length: float, panel: float, cap_panels: int
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nodes (n, 2) of the closed counter-clockwise channel, and the indices of the lower
    and of the upper wall's nodes (both ordered by x)."""
    sizes = []
    size = np.pi * gap / (2 * cap_panels)
    while size < panel:
        sizes.append(size)
        size *= 2.0
    middle = length - 2.0 * sum(sizes)
    count = max(1, round(middle / panel))
    edges = np.concatenate([sizes, np.full(count, middle / count), sizes[::-1]])
    x = -0.5 * length + np.concatenate([[0.0], np.cumsum(edges)[:-1]])
    angle = np.linspace(-0.5 * np.pi, 0.5 * np.pi, cap_panels, endpoint=False)
    radius = 0.5 * gap
    lower = np.column_stack((x, np.full_like(x, -radius)))
    right = np.column_stack((0.5 * length + radius * np.cos(angle), radius * np.sin(angle)))
    upper = np.column_stack((-x, np.full_like(x, radius)))
    left = np.column_stack((-0.5 * length - radius * np.cos(angle), -radius * np.sin(angle)))
    nodes = np.concatenate((lower, right, upper, left))
    walls = len(x)
    return nodes, np.arange(walls), (walls + cap_panels + np.arange(walls))[::-1]


def poiseuille(nodes: np.ndarray, gap: float
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Velocity (n, 2), wall pressure p (n,) and wall shear mu du/dy (n,) of Poiseuille
    flow with A = 1 at the nodes, and its speed scale: the mean speed A h^2 / 6."""
    x, y = nodes.T
    velocity = np.column_stack((0.25 * gap**2 - y**2, 0.0 * x))
    return velocity, -2.0 * MU * x, -2.0 * MU * y, gap**2 / 6.0


def squeeze_film(nodes: np.ndarray, gap: float, speed: float = 1.0
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Velocity (n, 2), pressure p (n,) (the lubrication pressure on the walls, gauged to
    zero at the channel's ends x = -+L/2 there, L from the nodes' extent) and shear stress
    mu (u_y + v_x) (n,) of the squeeze film at the nodes, for a wall at ``speed`` V, and
    its speed scale V."""
    x, y = nodes.T
    eta = y + 0.5 * gap
    half = np.abs(x).max() - 0.5 * gap
    velocity = np.column_stack((6.0 * speed * x * eta * (gap - eta) / gap**3,
                                -speed * (3.0 * eta**2 / gap**2 - 2.0 * eta**3 / gap**3)))
    pressure = 6.0 * MU * speed / gap**3 * (half**2 - x**2 + eta**2 - eta * gap)
    shear = 6.0 * MU * speed * x * (gap - 2.0 * eta) / gap**3
    return velocity, pressure, shear, speed


def wall_errors(traction: np.ndarray, pressure: np.ndarray, shear: np.ndarray,
                lower: np.ndarray, upper: np.ndarray, nodes: np.ndarray, length: float
                ) -> tuple[float, float]:
    """Largest error of the wall pressure and of the wall shear over the walls away from
    the ends (|x| <= AWAY L), each relative to the largest exact value there (the
    lubrication pressure at x = 0, gauged to zero at the ends). The pressure is compared up
    to a constant (the model's gauge): the constant is the mean difference over those
    nodes."""
    model_pressure = np.concatenate((-traction[lower, 1], traction[upper, 1]))
    model_shear = np.concatenate((traction[lower, 0], -traction[upper, 0]))
    walls = np.concatenate((lower, upper))
    middle = np.abs(nodes[walls, 0]) <= AWAY * length
    difference = (model_pressure - pressure[walls])[middle]
    pressure_error = np.abs(difference - difference.mean()).max()
    shear_error = np.abs(model_shear - shear[walls])[middle].max()
    return (pressure_error / np.abs(pressure[walls][middle]).max(),
            shear_error / np.abs(shear[walls][middle]).max())

"""The Stokes BEM in a thin channel against exact flows, at gap / panel length = 1, 0.1, 0.01
(tests/unit/fluid/thin_channel.py; the table is docs/measurements/accuracy.md, 2026-12-22,
thin gaps; ``python bench/thin_gap.py`` prints it).

The channel is 1000 gaps long (L = 1, h = 1e-3) with 64 panels on each end cap; the walls
are compared 0.1 L (100 gaps) and more from the ends. What the numbers say: the panel
integrals are exact at any distance (closed forms), so facing panels a small fraction of
their length apart cost no accuracy by quadrature. Poiseuille flow, whose wall traction is
P1, is as accurate with panels 100 gaps long as with panels one gap long (8.2e-3); its
error is the caps' (third order in the cap panels, and growing with the channel's aspect
ratio). The squeeze film's parabolic pressure is not P1: the error of its P1 interpolant
between the nodes, seen from the facing wall a gap away, drives wall velocities between
the collocation nodes (the residual of the boundary integral equation at the middle of a
wall panel) of 0.023, 2.2 and 26 times the wall speed at gap / panel = 1, 0.1, 0.01, and
the wall pressure is 1.3e-3, 4.6e-2 and 0.31 off the lubrication pressure, the shear
3.1e-3, 0.11 and 0.83. The P1 collocation needs wall panels no longer than about the gap
where two walls squeeze fluid between them; a better quadrature would not help.
"""

from __future__ import annotations

import numpy as np
import pytest
from thin_channel import AWAY, MU, channel, poiseuille, squeeze_film, wall_errors

from fluid_node import load_model
from fluid_node.models import StepRejected
from fluid_node.models.checks import closest_panels
from fluid_node.operators import stokes_collocation_system
from fluid_node.panels import Panels

GAP, LENGTH, CAP_PANELS = 1e-3, 1.0, 64
RATIOS = (1.0, 0.1, 0.01)


def _solved(flow, ratio: float, cap_panels: int = CAP_PANELS):
    nodes, lower, upper = channel(GAP, LENGTH, GAP / ratio, cap_panels)
    velocity, pressure, shear, speed = flow(nodes, GAP)
    traction = load_model("stokes", {"viscosity": MU}).traction_on_closed_contour(nodes,
                                                                                  velocity)
    errors = wall_errors(traction, pressure, shear, lower, upper, nodes, LENGTH)
    return nodes, lower, velocity, traction, speed, errors


def _leak(nodes, lower, velocity, traction, speed) -> float:
    """Largest residual |(c + K_s) u - V_s f| at the midpoints of the lower wall's panels
    away from the ends (|x| <= AWAY L), relative to the flow's ``speed``: the velocity the
    discrete solution gives the wall between its collocation nodes, minus the wall's own."""
    middle = lower[np.abs(nodes[lower, 0]) <= AWAY * LENGTH][:-1]
    single, applied = stokes_collocation_system(
        Panels.from_polygon(nodes), MU, velocity, np.zeros(0, dtype=int), middle,
        np.full(len(middle), 0.5))
    residual = applied - single @ (-traction).T.reshape(-1)
    return float(np.abs(residual).max() / speed)


def test_poiseuille_in_a_thin_channel_is_as_accurate_with_panels_of_100_gaps():
    results = [_solved(poiseuille, ratio) for ratio in RATIOS]
    errors = np.array([result[-1] for result in results])  # (ratio, pressure / shear)
    # measured 8.18e-3, 8.18e-3, 8.17e-3 in pressure and shear (the caps' error)
    assert (errors < 9e-3).all(), errors
    np.testing.assert_allclose(errors, np.tile(errors[0], (len(RATIOS), 1)), rtol=5e-3)
    for result in results:
        assert _leak(*result[:-1]) < 2e-4  # measured 9.6e-5 of the mean speed


def test_poiseuille_error_in_a_thin_channel_is_the_end_caps():
    """Doubling the cap panels (32, 64, 128) at gap / panel = 0.01: 6.1e-2, 8.2e-3, 1.1e-3."""
    errors = [_solved(poiseuille, 0.01, caps)[-1][0] for caps in (32, 64, 128)]
    rates = np.log2(np.array(errors[:-1]) / errors[1:])
    assert (rates > 2.8).all(), (errors, rates)


def test_squeeze_film_against_lubrication_at_gap_per_panel_one():
    *solution, (pressure, shear) = _solved(squeeze_film, 1.0)
    assert pressure < 2e-3 and shear < 4e-3, (pressure, shear)  # measured 1.3e-3, 3.1e-3
    assert _leak(*solution) < 3e-2  # measured 2.3e-2 of the wall speed


@pytest.mark.parametrize(("ratio", "low", "high"), [(0.1, 0.03, 0.07), (0.01, 0.25, 0.4)])
def test_squeeze_film_loses_accuracy_when_panels_are_longer_than_the_gap(ratio, low, high):
    """Documents the limit (module docstring): measured 4.6e-2 and 0.31 in pressure at
    gap / panel = 0.1 and 0.01, with the wall leaking at 2.2 and 26 times the wall speed
    between the nodes. A discretisation that resolves the pressure between the nodes
    (higher-order traction, more collocation points, Galerkin) would move these numbers
    down: then update them."""
    *solution, (pressure, _) = _solved(squeeze_film, ratio)
    assert low < pressure < high, pressure
    assert _leak(*solution) > 1.0


def _point_to_segment(point, start, end):
    t = np.clip(np.dot(point - start, end - start) / np.dot(end - start, end - start), 0, 1)
    return float(np.linalg.norm(point - start - t * (end - start)))


def _pair_distance(nodes, i, j):
    ends = np.roll(nodes, -1, axis=0)
    return min(_point_to_segment(nodes[i], nodes[j], ends[j]),
               _point_to_segment(ends[i], nodes[j], ends[j]),
               _point_to_segment(nodes[j], nodes[i], ends[i]),
               _point_to_segment(ends[j], nodes[i], ends[i]))


def _closest_by_brute_force(nodes, minimum_gap):
    n, best = len(nodes), (None, None, np.inf)
    ends = np.roll(nodes, -1, axis=0)
    lengths = np.linalg.norm(ends - nodes, axis=1)
    for i in range(n):
        for j in range(i + 1, n):
            between = min(lengths[i + 1:j].sum(), lengths[j + 1:].sum() + lengths[:i].sum())
            if between < np.pi / 2 * minimum_gap:
                continue
            d = _pair_distance(nodes, i, j)
            if d < best[2]:
                best = (i, j, d)
    return best


def test_closest_panels_agrees_with_all_pairs():
    rng = np.random.default_rng(27)
    found = 0
    for _ in range(60):
        angle = np.sort(rng.uniform(0.0, 2 * np.pi, rng.integers(5, 40)))
        radius = 1.0 + 0.6 * rng.uniform(-1.0, 1.0, len(angle))
        nodes = np.column_stack((radius * np.cos(angle), radius * np.sin(angle)))
        gap = rng.uniform(0.05, 0.5)
        distance = _closest_by_brute_force(nodes, gap)[2]
        if distance < gap:  # the pair, or one at the same distance (a shared end point)
            i, j, closest = closest_panels(nodes, gap)
            assert closest == pytest.approx(distance, rel=1e-12)
            assert _pair_distance(nodes, i, j) == pytest.approx(distance, rel=1e-12)
            found += 1
        else:
            assert closest_panels(nodes, gap) is None
    assert 10 < found < 50  # both outcomes are exercised


def test_walls_closer_than_the_minimum_gap_are_refused():
    nodes, lower, _ = channel(GAP, LENGTH, 10 * GAP, 8)
    velocity = poiseuille(nodes, GAP)[0]
    model = load_model("stokes", {"viscosity": MU})
    assert closest_panels(nodes, 1.01 * GAP)[2] == pytest.approx(GAP, rel=1e-9)
    assert closest_panels(nodes, 0.99 * GAP) is None  # the caps' bends are not contacts
    model.minimum_gap = 0.99 * GAP  # walls a gap apart pass
    model.traction_on_closed_contour(nodes, velocity)
    model.minimum_gap = 2 * GAP
    with pytest.raises(StepRejected, match=r"^P: panels \d+ and \d+ are 1.000e-03 apart, "
                                           r"closer than the minimum gap 0.002"):
        model.traction_on_closed_contour(nodes, velocity)

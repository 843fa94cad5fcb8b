"""The volume budget: schedule, closed-form integral, final volume of the paper."""

import math

import numpy as np
import pytest
from scipy.integrate import quad

from coordinator.run.inflow import InflowSchedule, contour_measures

PAPER_INFLOW = {"t1": 100.0, "t2": 200.0, "final_volume": "circle+5%"}
PANCAKE = {"kind": "pancake", "r": 1 / 3, "w": 9.0}


def test_pancake_measures():
    length, inlet, area = contour_measures(PANCAKE)
    r = 1 / 3
    assert math.isclose(length, 18 + 5 / 3 * math.pi * r)
    assert inlet == r
    # the left cap is a circle of radius r minus the segment cut by a chord of length r
    # (central angle pi/3): area of the stadium part + the remaining disc sector part
    segment = r**2 / 2 * (math.pi / 3 - math.sqrt(3) / 2)
    assert math.isclose(area, 2 * r * 9 + math.pi * r**2 - segment)


def test_arc_measures_against_a_half_circle():
    # chord = diameter would be a half circle; just below it the major arc -> pi R
    length, chord, area = contour_measures({"kind": "arc", "radius": 2.0, "chord": 4.0 - 1e-12})
    assert math.isclose(length, 2 * math.pi, rel_tol=1e-5)
    assert math.isclose(area, math.pi * 4 / 2, rel_tol=1e-5)


def test_theta_integrates_to_one_and_matches_the_cumulative():
    schedule = InflowSchedule(PAPER_INFLOW, PANCAKE, initial_volume=6.0)
    total, _ = quad(schedule.theta, 0, 500, points=[100, 200, 300], limit=200)
    assert math.isclose(total, 1.0, rel_tol=1e-12)
    for t in [0.0, 37.0, 100.0, 150.0, 200.0, 250.0, 300.0, 420.0]:
        value, _ = quad(schedule.theta, 0, t, points=[p for p in (100, 200, 300) if p < t] or None)
        assert math.isclose(schedule.cumulative(t), value, rel_tol=1e-12, abs_tol=1e-14)


def test_the_scalar_cumulative_is_the_array_one():
    """The time loop's scalar branch and the array evaluation (plots) agree on every
    piece of the schedule and at its breaks, to round-off."""
    schedule = InflowSchedule(PAPER_INFLOW, PANCAKE, initial_volume=6.0)
    times = np.concatenate([np.linspace(-10.0, 420.0, 4301), [0.0, 100.0, 200.0, 300.0]])
    scalars = np.array([schedule.cumulative(float(t)) for t in times])
    assert all(isinstance(schedule.cumulative(float(t)), float) for t in times[:3])
    np.testing.assert_allclose(scalars, schedule.cumulative(times), rtol=0, atol=1e-15)


def test_theta_is_continuous_at_the_breaks():
    schedule = InflowSchedule(PAPER_INFLOW, PANCAKE, initial_volume=6.0)
    for t in [100.0, 200.0, 300.0]:
        assert abs(schedule.theta(t - 1e-9) - schedule.theta(t + 1e-9)) < 1e-12


def test_final_volume_is_the_circle_with_five_percent_more_circumference():
    length, inlet, _ = contour_measures(PANCAKE)
    schedule = InflowSchedule(PAPER_INFLOW, PANCAKE, initial_volume=6.0)
    assert math.isclose(schedule.final_volume, (1.05 * (length + inlet)) ** 2 / (4 * math.pi))
    assert schedule.volume(0.0) == 6.0
    assert math.isclose(schedule.volume(500.0), schedule.final_volume, rel_tol=1e-15)
    assert schedule.volume(300.0) == schedule.volume(500.0)


def test_step_fluxes_add_up_to_the_injected_volume():
    schedule = InflowSchedule(PAPER_INFLOW, PANCAKE, initial_volume=6.0)
    dt = 0.44
    times = np.arange(round(500 / dt)) * dt
    injected = sum(schedule.flux(t, dt) * dt for t in times)
    assert math.isclose(injected, schedule.injected_volume, rel_tol=1e-10)


def test_numeric_final_volume():
    schedule = InflowSchedule({**PAPER_INFLOW, "final_volume": 10.0}, PANCAKE, 6.0)
    assert schedule.injected_volume == pytest.approx(4.0)

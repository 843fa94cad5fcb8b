"""Property-based tests on random smooth star-shaped contours.

r(t) = R (1 + sum_{k=2..4} a_k cos k t + b_k sin k t), |a_k|, |b_k| <= 0.08, sampled at
uniform t with a random phase, random size and centre.
- rigid motion U0 + w x (x - c) gives zero Stokes traction (to round-off: the discrete
  operators reproduce rigid modes exactly);
- the Stokes traction of a divergence-free flow is gauged (zero mean normal part: any
  pressure level is removed) and exerts no net force, to round-off;
- a uniform stream (|grad phi| constant, a pure pressure) gives zero gauge-free
  potential traction to O(h^2);
- renumbering the nodes from another start index only renumbers the traction.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from fluid_node import load_model
from fluid_node.panels import Panels

coefficient = st.floats(-0.08, 0.08)


@st.composite
def star_contours(draw):
    n = draw(st.integers(40, 90))
    modes = np.array([[draw(coefficient), draw(coefficient)] for _ in range(3)])
    size = draw(st.floats(0.1, 10.0))
    centre = np.array([draw(st.floats(-5, 5)), draw(st.floats(-5, 5))])
    t = draw(st.floats(0, 2 * np.pi)) + 2 * np.pi * np.arange(n) / n
    k = np.arange(2, 5)[:, None]
    radius = size * (1 + modes[:, 0] @ np.cos(k * t) + modes[:, 1] @ np.sin(k * t))
    return centre + radius[:, None] * np.column_stack((np.cos(t), np.sin(t))), centre, size


stokes = load_model("stokes", {"viscosity": 0.01})
potential = load_model("potential", {"density": 1.0})
PROPERTY_SETTINGS = settings(max_examples=30, deadline=None)


@PROPERTY_SETTINGS
@given(star_contours(), st.floats(-2, 2), st.floats(-2, 2), st.floats(-2, 2))
def test_rigid_motion_gives_zero_stokes_traction(contour, ux, uy, spin):
    polygon, centre, size = contour
    velocity = np.array([ux, uy]) + spin * np.column_stack(
        (-(polygon[:, 1] - centre[1]), polygon[:, 0] - centre[0])
    )
    traction = stokes.traction_on_closed_contour(polygon, velocity)
    scale = 0.01 * (abs(ux) + abs(uy) + abs(spin) * size + 1e-300) / size
    assert np.abs(traction).max() <= 1e-9 * scale


@PROPERTY_SETTINGS
@given(star_contours())
def test_pressure_level_is_gauged_and_net_force_vanishes(contour):
    polygon, centre, size = contour
    x, y = (polygon - centre).T / size
    traction = stokes.traction_on_closed_contour(polygon, np.column_stack((y + x**2, -2 * x * y)))
    panels = Panels.from_polygon(polygon)
    scale = np.abs(traction).max()
    assert scale > 0
    assert abs(np.sum(traction * panels.normal_weights)) <= 1e-11 * scale * panels.perimeter
    assert np.abs(panels.node_weights @ traction).max() <= 1e-11 * scale * panels.perimeter
    stream = np.tile([0.6, -0.8], (len(polygon), 1))  # |grad phi| = 1
    traction = potential.traction_on_closed_contour(polygon, stream)
    assert np.abs(traction).max() <= 0.05 * 0.5  # O(h^2) of the dynamic pressure 1/2


@PROPERTY_SETTINGS
@given(star_contours(), st.integers(1, 200))
def test_numbering_start_does_not_matter(contour, shift):
    polygon, centre, size = contour
    x, y = (polygon - centre).T / size
    velocity = np.column_stack((y + x**2, -2 * x * y - 0.3))  # divergence free
    shift %= len(polygon)
    for model in (stokes, potential):
        reference = model.traction_on_closed_contour(polygon, velocity)
        rolled = model.traction_on_closed_contour(
            np.roll(polygon, shift, axis=0), np.roll(velocity, shift, axis=0)
        )
        scale = np.abs(reference).max()
        assert np.abs(np.roll(reference, shift, axis=0) - rolled).max() <= 1e-9 * scale

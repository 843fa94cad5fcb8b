"""Quasi-static inflation from the stress-free state converges to Laplace's circular arc.

A circular arc (radius 1, chord 0.3: the large arc, stress free) inflated with
``structure.inertia = false`` to 1.3 times its area in 20 steps. At the stress-free arc
only the shape modes that keep the area are soft; the quasi-static predictor (a uniform
normal offset to the target area, ``StructureSolver._expanded``) makes the membrane taut
before Newton starts. The equilibrium under a uniform pressure is the circular arc
through the hinges with the target area, stretched evenly, with lambda R = T(nu)
(Laplace's law; T the model's tension at the stretch nu = arc length / reference length:
c (nu - 1) for the string, c (nu^2 - 1) nu / 2 for the Kirchhoff-Love section).
"""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from coordinator.run.results import MemoryRecorder
from coordinator.run.scene import load_scene
from coordinator.run.timeloop import run_coupled
from structure_node.component import StructureComponent
from structure_node.geometry import reference_curve

CHORD = 0.3


def _arc_through_the_hinges(area: float) -> tuple[float, float]:
    """Radius and central angle of the circular arc with chord CHORD enclosing ``area``
    with its chord (the large arc: angle > pi): R^2 (theta - sin theta) / 2 = area."""
    def excess(theta):
        radius = CHORD / (2.0 * math.sin(theta / 2.0))
        return radius**2 * (theta - math.sin(theta)) / 2.0 - area

    theta = brentq(excess, math.pi, 2.0 * math.pi - 1e-9, xtol=1e-15)
    return CHORD / (2.0 * math.sin(theta / 2.0)), theta


@pytest.mark.parametrize("model", ["string", "kirchhoff-love"])
def test_quasi_static_inflation_of_a_stress_free_arc_reaches_laplaces_arc(model):
    base = ["structure.inertia=false", f"geometry.chord={CHORD}", "geometry.elements=48",
            "structure.bending=1e-7", f"structure.model={model}", "run.dt=5.0",
            "run.t_end=100.0", "output.checkpoint_every=0"]
    area0 = float(reference_curve(load_scene("arc-uniform", base)["geometry"]).exact_area)
    scene = load_scene("arc-uniform", [*base, f"inflow.final_volume={1.3 * area0!r}"])
    recorder = MemoryRecorder()
    summary = run_coupled(scene, StructureComponent(), None, recorder)
    # measured: 20 steps, 0 (string) and 1 (Kirchhoff-Love: the first step halved once)
    # rejected attempts
    assert summary.status == "ok", summary.message
    assert summary.steps <= 22 and summary.rejected_steps <= 2
    final = recorder.steps[-1]
    assert final["volume"] == pytest.approx(1.3 * area0, rel=1e-12)
    radius, theta = _arc_through_the_hinges(1.3 * area0)
    # the membrane lies on the circle through the hinges of that radius
    X = final["X"]
    hinges = X[[0, -1]]
    middle, half = hinges.mean(axis=0), 0.5 * np.linalg.norm(hinges[1] - hinges[0])
    normal = np.array([-(hinges[1] - hinges[0])[1], (hinges[1] - hinges[0])[0]]) / (2 * half)
    # the centre lies on the chord's perpendicular bisector, on one side or the other
    offset = math.sqrt(radius**2 - half**2)
    centres = [middle + offset * normal, middle - offset * normal]
    spread = min(np.abs(np.linalg.norm(X - c, axis=1) - radius).max() for c in centres)
    assert spread < 1e-5 * radius, spread  # measured: 1.1e-6 and 9.4e-7 of the radius
    # Laplace's law with the model's tension at the uniform stretch
    length = float(reference_curve(scene["geometry"]).length)
    stretch = radius * theta / length
    c = scene["structure"]["stiffness"]
    tension = c * (stretch - 1.0) if model == "string" else 0.5 * c * (stretch**2 - 1.0) * stretch
    # measured: 8.2e-7 (string), 6.7e-7 (Kirchhoff-Love)
    assert final["pressure"] * radius == pytest.approx(tension, rel=1e-5)

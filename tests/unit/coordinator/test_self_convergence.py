"""Coupled self-convergence of a coarse Stokes inflation (in-process, a few seconds).

A short pancake (w = 2, the paper's r, string membrane, Stokes) inflated for t = 0..20 at
dt = 0.44 with the shipped accuracy settings (grading 4, hinge refinement 4 here), the
inlet panels refined with the elements. The differences between successive meshes in
the paper's measure ||x_N - x_2N||_{L2(S)} / m(S) at t = 20 must fall at least at
second order on the finest pair; measured: 5.8e-4, 2.3e-4, 2.4e-5 for
16/32, 32/64, 64/128 elements, observed orders 1.35 (pre-asymptotic) and 3.2.
"""

import math

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from coordinator.analysis.compare import l2_difference
from coordinator.run.results import MemoryRecorder
from coordinator.run.scene import load_scene
from coordinator.run.timeloop import run_coupled
from fluid_node.component import FluidComponent
from structure_node.component import StructureComponent
from structure_node.geometry import reference_curve

T_END = 20.0


def _membrane(elements: int):
    scene = load_scene(None, ["geometry.w=2.0", "geometry.hinge_refinement=4",
                              f"geometry.elements={elements}",
                              f"fluid.inlet_panels={elements // 2}", f"run.t_end={T_END}",
                              "output.checkpoint_every=0"])
    recorder = MemoryRecorder()
    with threadpool_limits(1):
        summary = run_coupled(scene, StructureComponent(), FluidComponent(), recorder)
    assert summary.status == "ok", summary.message
    assert recorder.steps[-1]["time"] == T_END
    nodes = reference_curve(scene["geometry"]).node_parameters
    return nodes, recorder.steps[-1]["dofs"], recorder.init["dofs"]


def test_mesh_refinement_converges_at_second_order_at_least():
    membranes = {n: _membrane(n) for n in (32, 64, 128)}
    differences = [l2_difference(*membranes[a][:2], *membranes[b][:2])
                   for a, b in ((32, 64), (64, 128))]
    assert np.all(np.isfinite(differences)) and differences[1] > 0
    order = math.log2(differences[0] / differences[1])
    assert order >= 2.0, (differences, order)
    # and the finest difference is small against the motion itself (measured: 1.1 % of
    # the membrane's displacement since t = 0, 2.3e-3 in the same measure)
    nodes, final, initial = membranes[128]
    motion = l2_difference(nodes, final, nodes, initial)
    assert differences[1] < 2e-2 * motion, (differences, motion)


def _first_steps(*overrides):
    """The paper's case to t = 4.4 (10 steps), in process: its scene and recorder."""
    scene = load_scene(None, [*overrides, "run.t_end=4.4", "output.checkpoint_every=0"])
    recorder = MemoryRecorder()
    with threadpool_limits(1):
        summary = run_coupled(scene, StructureComponent(), FluidComponent(), recorder)
    assert summary.status == "ok", summary.message
    assert summary.final_time == 4.4 and summary.steps >= 10
    return scene, recorder


def test_the_largest_refinements_run():
    """The paper's case with the largest hinge and inlet refinements accepted (12 and 10):
    the first 10 steps complete (at 12 inlet levels the traction's round-off sensitivity
    exceeds the coupling tolerance and the run fails, hence the cap). The refinements are
    in effect (64 + 2 x 12 elements) and, local to the hinges, change the membrane and
    the pressure level little against the default refinements (8 and 6). Measured: 10
    steps, none rejected; the shapes 1.5e-10 apart in L2(S)/m(S), 1.4e-6 of the motion
    since t = 0 (bound 1e-3 of it); the pressure levels 3e-4 apart relative (bound 1e-2)."""
    scene, refined = _first_steps("geometry.hinge_refinement=12", "fluid.inlet_refinement=10")
    default_scene, default = _first_steps()
    final = refined.steps[-1]
    assert final["dofs"].shape == (64 + 2 * 12 + 1, 4)
    assert abs(final["volume"] - final["target_volume"]) <= 1e-10 * final["target_volume"]
    # the same schedule (the initial areas differ only by the round-off of more elements)
    assert final["target_volume"] == pytest.approx(default.steps[-1]["target_volume"], rel=1e-14)
    nodes = reference_curve(scene["geometry"]).node_parameters
    default_nodes = reference_curve(default_scene["geometry"]).node_parameters
    apart = l2_difference(nodes, final["dofs"], default_nodes, default.steps[-1]["dofs"])
    motion = l2_difference(default_nodes, default.steps[-1]["dofs"], default_nodes,
                           default.init["dofs"])
    assert apart < 1e-3 * motion, (apart, motion)
    assert final["pressure"] == pytest.approx(default.steps[-1]["pressure"], rel=1e-2)

"""Three processes give the in-process results with every time scheme (the schemes keep
state in the structure component and send panel fluxes of their own: generalized-alpha's
Newmark rates, BDF2's three-point rates), and with the error-controlled steps, whose
rollbacks go through the components' state tokens over the wire.

The inflow is slower than the coarse scene's (t1 = 5, t2 = 10 instead of 1, 2): at that
rate on 16 elements the lightly damped second-order schemes fold the membrane at the inlet
by t = 4 (self-intersecting wall), which backward Euler's damping prevents."""

from __future__ import annotations

import pytest
from test_three_process import assert_same_run, coarse_scene, run_in_process, run_three_process

from coordinator.run.claims import new_run_id

pytestmark = pytest.mark.integration


@pytest.mark.parametrize("settings", [
    ("structure.time_scheme=generalized-alpha",),
    ("structure.time_scheme=bdf2",),
    ("structure.time_scheme=generalized-alpha", "run.time_tolerance=1e-4"),
], ids=["generalized-alpha", "bdf2", "generalized-alpha-adaptive"])
def test_three_process_equals_in_process_for_each_time_scheme(settings) -> None:
    scene = coarse_scene("stokes", "inflow.t1=5", "inflow.t2=10", *settings)
    expected = run_in_process(scene)
    assert expected[0].status == "ok" and expected[0].steps >= 5, expected[0].message
    summary, steps, _, _ = run_three_process(scene, new_run_id())
    assert_same_run(expected, (summary, steps))

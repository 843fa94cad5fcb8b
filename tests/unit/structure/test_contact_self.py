"""Self-contact: a short pancake inflated, then deflated to a fifth of its area so that its
walls are sucked together; with contact they stay apart, without they cross."""

import numpy as np
import pytest

from structure_node.config import GeometrySettings, StructureSettings, contact_settings
from structure_node.contact import ContactModel
from structure_node.geometry import reference_curve
from structure_node.solver import StructureSolver

DHAT = 0.05


def _deflate(enabled: bool) -> tuple[float, int, int]:
    """Smallest distance of non-neighbouring parts over all accepted steps (the Hermite
    curve sampled 16 times per element), the active pairs at the end and the steps."""
    curve = reference_curve(GeometrySettings(w=2.0, elements=32, hinge_refinement=2))
    contact = contact_settings({"enabled": enabled, "dhat": DHAT})
    solver = StructureSolver(curve, StructureSettings(bending=1e-4), contact)
    dense = ContactModel(solver.mesh, curve.hinges,
                         contact_settings({"dhat": DHAT, "samples": 16}), every_element=True)
    state = solver.initial_state(0.0)
    start = solver.volume(state.dofs)
    smallest = np.inf
    steps = 160
    for step in range(1, steps + 1):   # dt = 0.1: up to 1.3 by t = 4, down to 0.2 by t = 12
        fraction = 1.0 + 0.3 * step / 40 if step <= 40 else 1.3 - 1.1 * min(1.0,
                                                                           (step - 40) / 80)
        result = solver.step(state, 0.1, None, fraction * start)
        assert result.status == "ok", (step, result.message)
        state = result.state
        smallest = min(smallest, dense.smallest_distance(state.dofs))
    terms = solver.contact.evaluate(state.dofs) if enabled else None
    return smallest, 0 if terms is None else terms.pairs, steps


@pytest.mark.parametrize("enabled", [True, False])
def test_deflated_walls_stay_apart_with_contact_and_cross_without(enabled):
    smallest, pairs, _ = _deflate(enabled)
    if enabled:
        # measured: 0.43 dhat, 52 points in contact at the end
        assert smallest >= 0.25 * DHAT
        assert pairs > 20
    else:
        # measured: 1.3e-4 dhat, the walls pass through each other
        assert smallest < 0.01 * DHAT

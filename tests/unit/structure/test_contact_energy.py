"""Energy in a contact impact: the string arc (no bending) set moving towards a rigid wall
bounces off it; with generalized-alpha at rho_infinity = 1 (no numerical damping) the
total energy 1/2 v^T M v + int psi(|Dx|) ds + E_c is conserved to the scheme's second order.

The initial velocity is a bump towards the wall x = 1.02 around the arc's rightmost point
(x = 1), made to keep the area (its component along A'(x) removed), so the volume
constraint, A = V fixed, does no work; the membrane starts stress-free at rest
acceleration 0, which is consistent.
"""

import numpy as np

from structure_node import forms
from structure_node.config import StructureSettings, contact_settings
from structure_node.geometry import arc_curve
from structure_node.solver import StructureSolver, StructureState

WALL, DHAT = 1.02, 0.02


def _impact(dt: float, t_end: float = 2.0) -> tuple[float, np.ndarray, float]:
    """Initial energy, the energy error after every step and the smallest gap."""
    structure = StructureSettings(bending=0.0, time_scheme="generalized-alpha",
                                  rho_infinity=1.0, newton_tolerance=1e-12)
    contact = contact_settings({"enabled": True, "dhat": DHAT,
                                "obstacles": [{"points": [[WALL, -2.0], [WALL, 2.0]]}]})
    solver = StructureSolver(arc_curve(1.0, 1.0, 32, 0), structure, contact)
    mesh = solver.mesh
    rest = solver.initial_state(0.0)
    nodes = rest.dofs.reshape(-1, 4)
    velocity = np.zeros_like(nodes)
    velocity[:, 0] = 0.3 * np.exp(-nodes[:, 1] ** 2 / 0.1) * (nodes[:, 0] > 0)
    velocity = velocity.ravel()
    fixed = mesh.free_index < 0
    velocity[fixed] = 0.0
    normal = solver._area_hessian @ rest.dofs   # A'(x) = A'' x on the free dofs
    normal[fixed] = 0.0
    velocity -= (normal @ velocity) / (normal @ normal) * normal
    state = StructureState(rest.dofs, velocity, 0.0, 0.0)
    mass = mesh.assemble_sparse(forms.mass_matrix(mesh, 1.0))

    def energy(current: StructureState) -> tuple[float, float]:
        terms = solver.contact.evaluate(current.dofs)
        kinetic = 0.5 * current.velocity @ (mass @ current.velocity)
        strain = solver.membrane.energy(mesh.field(1, current.dofs))
        return (kinetic + strain + (0.0 if terms is None else terms.energy),
                np.inf if terms is None else terms.smallest)

    initial, _ = energy(state)
    volume = solver.volume(rest.dofs)
    errors, smallest = [], np.inf
    for _ in range(int(round(t_end / dt))):
        result = solver.step(state, dt, None, volume)
        assert result.status == "ok", result.message
        state = result.state
        total, gap = energy(state)
        errors.append(total - initial)
        smallest = min(smallest, gap)
    return initial, np.array(errors), smallest


def test_impact_conserves_energy_to_second_order():
    coarse, fine = _impact(0.02), _impact(0.01)
    for _, _, smallest in (coarse, fine):
        # it touched (some pair within dhat) and never came closer than 0.05 dhat
        # (measured 0.115 and 0.094 dhat)
        assert 0.05 * DHAT < smallest < DHAT
    initial = coarse[0]
    # measured: largest error 4.0e-2 and 1.1e-2 of the energy, at the end 3.7e-3 and 9.0e-4
    largest = [np.abs(run[1]).max() / initial for run in (coarse, fine)]
    final = [abs(run[1][-1]) / initial for run in (coarse, fine)]
    assert largest[1] < 0.02
    assert 3.2 < largest[0] / largest[1] < 4.8
    assert 3.2 < final[0] / final[1] < 4.8

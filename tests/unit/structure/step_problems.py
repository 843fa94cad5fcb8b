"""A random dynamic step of the structure solver, shared by the solver's and the kernels' tests."""

import numpy as np

from structure_node.time_integrators import Inertia


def random_dynamic_step(solver, seed: int, traction_points: int):
    """Dofs perturbed from the solver's initial state, and a backward-Euler step's
    ``problem`` (time weights for dt = 0.3, a random traction at ``traction_points``
    points, the inertia terms) with the pressure 0.7; returns (dofs, pressure, problem)."""
    rng = np.random.default_rng(seed)
    dofs = solver.initial_state(0.0).dofs.copy()
    dofs[solver.mesh.free] += 0.02 * rng.standard_normal(solver.mesh.n_free)
    traction = 0.1 * rng.standard_normal((traction_points, 2))
    dt, pressure = 0.3, 0.7
    # the mass term of backward Euler: weight 1 / dt^2, the known part given directly
    problem = (Inertia(1 / dt**2, np.zeros(0)), traction, 1.0,
               solver._mass @ (dofs + 0.01) / dt**2,
               dofs - 0.01)
    return dofs, pressure, problem

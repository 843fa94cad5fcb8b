"""Central finite differences: the reference every exact tangent is checked against."""

import numpy as np

STEP = 1e-6
"""Central-difference step: truncation ~STEP^2 and round-off ~eps/STEP both near 1e-10
relative for the O(1) dofs of these tests."""


def fd_jacobian(function, dofs: np.ndarray, step: float = STEP) -> np.ndarray:
    """Jacobian d function / d dofs by central differences, one column per dof."""
    columns = []
    for i in range(dofs.size):
        e = np.zeros_like(dofs)
        e[i] = step
        columns.append((function(dofs + e) - function(dofs - e)) / (2 * step))
    return np.array(columns).T


def relative_error(exact: np.ndarray, approx: np.ndarray) -> float:
    """Largest entry error relative to the largest exact entry."""
    return np.max(np.abs(exact - approx)) / np.max(np.abs(exact))


def step_residual(solver, dofs: np.ndarray, free_values: np.ndarray, pressure: float,
                  problem) -> np.ndarray:
    """The solver's step residual with the free dofs of ``dofs`` set to ``free_values``
    (the function whose Jacobian the assembled step tangent must be)."""
    shifted = dofs.copy()
    shifted[solver.mesh.free] = free_values
    return solver._evaluate(shifted, pressure, problem).residual

"""The coupling wing: the implicit structure-fluid iteration of one time step.

The serial (Gauss-Seidel) coupling (docs/design.md#coupling) is a fixed-point problem on the
interface traction. With the structure S (traction -> interface X, U) and the fluid F
(interface -> traction), the fluid-side map is

    x_out = H(x_in) = F(S(x_in)),     x = the traction (n_nodes, 2) flattened,

and a step is converged when the residual r = x_out - x_in is small. The wing holds the
small, swappable parts of that iteration, each chosen by name in the scene's
``[coupling]`` section (the preCICE / CoCoNuT shape), each in its module and declaring its
own keys of the section:

- :mod:`~coordinator.coupling.schemes`, :mod:`~coordinator.coupling.parallel`: the
  *coupling scheme*, the iteration of one step itself, from the step's checkpoint to its
  committed outputs or a failure reason (``SerialScheme``: structure, then fluid,
  Gauss-Seidel; ``ParallelScheme``: both at once, Jacobi, accelerated on the joint
  vector); the time loop only calls ``scheme.solve_step`` and gets a ``StepResult``;
- :mod:`~coordinator.coupling.accelerations`: the *acceleration*, the rule that turns
  (x_in, x_out) into the next x_in (constant, Aitken, IQN-ILS with QR filtering);
- :mod:`~coordinator.coupling.convergence`: the *convergence criterion*
  (``RelativeTractionResidual``) and the stagnation rule;
- :mod:`~coordinator.coupling.predictors`: the *predictor*, the first traction guess of a
  new step, kept by the time loop (it learns from the committed steps);
- :mod:`~coordinator.coupling.section`: the section's keys in one typed
  ``CouplingSettings`` and ``make_scheme``.

Everything is deterministic (no randomness, fixed operation order; the parallel scheme's
second thread only carries the fluid's call, whose inputs are fixed before it starts), so
the same inputs give bit-identical iterates whether the components run in process or over
the bus (with the coordinator's BLAS on one thread, as for every process of a run).
"""

from .accelerations import (
    ACCELERATIONS,
    Acceleration,
    AccelerationSettings,
    AitkenRelaxation,
    ConstantRelaxation,
    InterfaceQuasiNewtonILS,
    make_acceleration,
    qr_filtered,
)
from .convergence import (
    MAX_RESTARTS_PER_STEP,
    STAGNATION_WINDOW,
    ConvergenceSettings,
    RelativeTractionResidual,
)
from .parallel import ParallelScheme
from .predictors import (
    PREDICTORS,
    ConstantPredictor,
    LinearPredictor,
    PredictorSettings,
    QuadraticPredictor,
    make_predictor,
)
from .schemes import (
    CoupledComponents,
    CouplingScheme,
    Outcome,
    SchemeSettings,
    SerialScheme,
    StepResult,
    status_outcome,
)
from .section import COUPLING_SCHEMES, CouplingSettings, make_scheme

__all__ = [
    "ACCELERATIONS",
    "COUPLING_SCHEMES",
    "MAX_RESTARTS_PER_STEP",
    "PREDICTORS",
    "STAGNATION_WINDOW",
    "Acceleration",
    "AccelerationSettings",
    "AitkenRelaxation",
    "ConstantPredictor",
    "ConstantRelaxation",
    "ConvergenceSettings",
    "CoupledComponents",
    "CouplingScheme",
    "CouplingSettings",
    "InterfaceQuasiNewtonILS",
    "LinearPredictor",
    "Outcome",
    "ParallelScheme",
    "PredictorSettings",
    "QuadraticPredictor",
    "RelativeTractionResidual",
    "SchemeSettings",
    "SerialScheme",
    "StepResult",
    "make_acceleration",
    "make_predictor",
    "make_scheme",
    "qr_filtered",
    "status_outcome",
]

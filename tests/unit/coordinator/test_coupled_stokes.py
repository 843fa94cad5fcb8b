"""The coupled membrane and Stokes fluid (in process): the order in time of the structure's
schemes with the fluid in the loop, and the energy balance of the coupled run.

The time schemes' orders are tested under a uniform pressure (``tests/unit/structure/
test_time_schemes.py``); here the Stokes traction, the coordinator's flux and the
coupling iterations are part of every step. The case is the arc scene with Stokes flow,
8 elements, inflated fast (t1 = 2, t2 = 4, to t = 2: smooth in time once the inflow
starts, as in ``test_study.FAST_ARC``), compared at t = 2 in L2(S)/m(S) against the same
scheme at dt = 0.00625 (320 steps).
"""

import numpy as np
import pytest
from threadpoolctl import threadpool_limits

from coordinator.analysis.compare import l2_difference
from coordinator.run.results import MemoryRecorder
from coordinator.run.scene import load_scene
from coordinator.run.timeloop import run_coupled
from fluid_node.component import FluidComponent
from structure_node import forms
from structure_node.component import StructureComponent
from structure_node.geometry import reference_curve

FAST_STOKES_ARC = ("fluid.model=stokes", "geometry.elements=8", "run.t_end=2", "inflow.t1=2",
                   "inflow.t2=4", "output.checkpoint_every=0")
FINE_DT = 0.00625
LADDER = (0.2, 0.1, 0.05)


def stokes_arc(*overrides):
    """Run the fast Stokes arc in process: (scene, summary, recorder)."""
    scene = load_scene("arc-uniform", [*FAST_STOKES_ARC, *overrides])
    recorder = MemoryRecorder()
    with threadpool_limits(1):
        summary = run_coupled(scene, StructureComponent(), FluidComponent(), recorder)
    assert summary.status == "ok", summary.message
    assert summary.final_time == 2.0
    return scene, summary, recorder


def _final_membrane(scheme: str, dt: float):
    scene, _, recorder = stokes_arc(f"structure.time_scheme={scheme}", f"run.dt={dt!r}")
    return reference_curve(scene["geometry"]).node_parameters, recorder.steps[-1]["dofs"]


@pytest.fixture(scope="module")
def time_errors():
    """L2(S)/m(S) at t = 2 of dt = 0.2, 0.1, 0.05 against dt = 0.00625, per scheme."""
    errors = {}
    for scheme in ("backward-euler", "bdf2"):
        fine = _final_membrane(scheme, FINE_DT)
        errors[scheme] = np.array([l2_difference(*_final_membrane(scheme, dt), *fine)
                                   for dt in LADDER])
    return errors


@pytest.mark.parametrize(("scheme", "low", "high"), [("backward-euler", 0.8, 1.25),
                                                      ("bdf2", 1.45, 2.4)])
def test_the_coupled_stokes_run_has_its_schemes_order_in_time(time_errors, scheme, low, high):
    """Observed orders log2(e(dt) / e(dt / 2)) against the fine run: backward Euler 1,
    BDF2 2. Measured (2026-12-22): backward Euler 1.4e-4, 7.0e-5, 3.4e-5, orders 0.98 and
    1.06; BDF2 3.7e-5, 1.3e-5, 3.8e-6, orders 1.56 and 1.72 (pre-asymptotic, rising: the
    study's fast uniform arc gives 1.7-1.85, docs/design.md#studies; a coupling tolerance
    of 1e-9 instead of 1e-6 changes neither). The fine run's own error is (0.05 / 0.00625)
    = 8 (backward Euler) and 64 (BDF2) times below the finest rung's. Bands: backward
    Euler 0.8..1.25; BDF2 1.45..2.4 with the finest pair above 1.6, and more accurate than
    backward Euler at every dt. Planted, a BDF2 step that fed the fluid backward Euler's
    flux gave orders 1.47 and 1.34 (falling towards 1) and fails."""
    errors = time_errors[scheme]
    orders = np.log2(errors[:-1] / errors[1:])
    print(scheme, errors, orders)
    assert np.all((orders > low) & (orders < high)), (errors, orders)
    if scheme == "bdf2":
        assert orders[-1] > 1.6, orders
        assert np.all(errors < time_errors["backward-euler"]), time_errors


def _energy_balance(dt: float) -> tuple[np.ndarray, float, float]:
    """Backward Euler on the fast Stokes arc (inflow t1 = 1, t2 = 1.5): the defect of the
    membrane's energy balance after every step, sum (E_{n+1} - E_n) - (W_T + W_lambda),
    and the run's W_T and W_lambda.

    E = 1/2 v^T M v + int psi(|Dx|) ds + 1/2 x^T B x (v = (x_{n+1} - x_n) / dt, the
    scheme's velocity); W_T = f . (x_{n+1} - x_n) the work of the recorded fluid traction
    through the structure's power-conjugate load f (``InterfaceTransfer.load``, f . v the
    power the wall panels exchange with the fluid); W_lambda = lambda_{n+1} (V_{n+1} -
    V_n) the work of the volume multiplier, the uniform pressure level.
    """
    scene, _, recorder = stokes_arc("inflow.t1=1", "inflow.t2=1.5", f"run.dt={dt!r}")
    structure = StructureComponent()
    structure.instantiate({"geometry": dict(scene["geometry"]),
                           "structure": dict(scene["structure"])})
    solver = structure._solver  # its mesh, membrane form and transfer: the run's own
    mesh = solver.mesh
    mass = mesh.assemble_sparse(forms.mass_matrix(mesh, scene["structure"]["density"]))
    bending = mesh.assemble_sparse(forms.bending_matrix(mesh, scene["structure"]["bending"]))

    def stored(q):
        return solver.membrane.energy(mesh.interpolate(q)[1]) + 0.5 * q @ (bending @ q)

    dofs = [recorder.init["dofs"].ravel(), *(step["dofs"].ravel() for step in recorder.steps)]
    volumes = [recorder.init["volume"], *(step["volume"] for step in recorder.steps)]
    defects, traction_work, pressure_work = [], 0.0, 0.0
    for n, step in enumerate(recorder.steps):
        before, after = dofs[n], dofs[n + 1]
        velocity = (after - before) / step["dt"]
        old_velocity = (before - dofs[n - 1]) / recorder.steps[n - 1]["dt"] if n else 0 * before
        change = (0.5 * velocity @ (mass @ velocity) + stored(after)
                  - 0.5 * old_velocity @ (mass @ old_velocity) - stored(before))
        load = mesh.assemble_vector(solver.transfer.load(after, before, step["traction"]))
        work_t = load @ (after - before)
        work_p = step["pressure"] * (volumes[n + 1] - volumes[n])
        defects.append(change - work_t - work_p)
        traction_work += work_t
        pressure_work += work_p
    structure.terminate()
    return np.array(defects), traction_work, pressure_work


def test_the_coupled_energy_balance_closes_at_first_order():
    """Membrane energy change against the work of the interface traction and of the
    pressure level (``_energy_balance``): backward Euler dissipates at every step (the
    defect is negative) and the run's defect falls at first order in dt; the Stokes
    traction (its uniform part is in lambda) takes energy from the membrane over the run,
    W_T < 0: the wall's share of the fluid's viscous dissipation.

    Measured for dt = 0.1, 0.05, 0.025: total defects -1.72e-3, -9.1e-4, -4.7e-4 (ratios
    1.89, 1.92; 11 %, 6.4 %, 3.5 % of W_lambda = 1.4e-2), the largest step defect -3.9e-7
    (never positive), W_T = -1.7e-4 .. -1.8e-4. Bands: ratios 1.7..2.3 (a second-order
    defect gives 4, a missing work term a defect that does not fall), below 5 % of
    W_lambda at dt = 0.025."""
    runs = [_energy_balance(dt) for dt in (0.1, 0.05, 0.025)]
    totals = np.array([defects.sum() for defects, _, _ in runs])
    print(totals, [(t, p) for _, t, p in runs])
    for defects, traction_work, pressure_work in runs:
        assert np.all(defects < 0), defects.max()
        assert traction_work < 0 < pressure_work
    ratios = totals[:-1] / totals[1:]
    assert np.all((ratios > 1.7) & (ratios < 2.3)), ratios
    assert abs(totals[-1]) < 0.05 * runs[-1][2]

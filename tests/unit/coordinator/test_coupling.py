"""Acceleration schemes, QR filtering, convergence criterion and predictors.

The schemes are checked on affine fixed-point problems x = H(x) = A x + b, whose
solution x* = (I - A)^{-1} b and whose convergence rates are known in closed form.
"""

import numpy as np
import pytest
from test_timeloop import (
    N_NODES,
    FakeFluid,
    FakeStructure,
    ListRecorder,
    assert_at_the_fixed_point,
    make_scene,
)

from coordinator.coupling import (
    COUPLING_SCHEMES,
    AitkenRelaxation,
    ConstantPredictor,
    ConstantRelaxation,
    CoupledComponents,
    InterfaceQuasiNewtonILS,
    LinearPredictor,
    QuadraticPredictor,
    RelativeTractionResidual,
    SerialScheme,
    make_acceleration,
    make_predictor,
    make_scheme,
    qr_filtered,
)
from coordinator.run.scene import SCHEMA
from coordinator.run.timeloop import run_coupled

COUPLING = {"acceleration": "iqn-ils", "relaxation": 0.5, "reuse": 8, "filter": 1e-10}


def iterate(accel, operator, offset, x0, tolerance=1e-12, max_iterations=200, dt=None):
    """Run one coupling 'step'; return (x, number of evaluations of H, errors)."""
    solution = np.linalg.solve(np.eye(len(offset)) - operator, offset)
    accel.begin_step(dt)
    x_in = x0.copy()
    errors = []
    for evaluation in range(1, max_iterations + 1):
        x_out = operator @ x_in + offset
        errors.append(np.linalg.norm(x_in - solution))
        if np.linalg.norm(x_out - x_in) <= tolerance * np.linalg.norm(x_out):
            accel.end_step(True, x_in, x_out)
            return x_in, evaluation, errors
        x_in = accel.update(x_in, x_out)
    accel.end_step(False)
    return x_in, max_iterations, errors


def random_operator(dim, eigenvalues, seed=0):
    """A non-symmetric A = S diag(eigenvalues) S^-1 with a well-conditioned S."""
    rng = np.random.default_rng(seed)
    basis = np.eye(dim) + 0.3 * rng.standard_normal((dim, dim))
    return basis @ np.diag(eigenvalues) @ np.linalg.inv(basis)


def test_constant_relaxation_converges_at_the_predicted_linear_rate():
    eigenvalues = np.array([-0.8, -0.2, 0.1, 0.6])
    operator = np.diag(eigenvalues)
    offset = np.array([1.0, -2.0, 0.5, 3.0])
    omega = 0.5
    _, _, errors = iterate(ConstantRelaxation(omega), operator, offset, np.zeros(4), 1e-13)
    rate = np.max(np.abs(1 - omega + omega * eigenvalues))  # 0.8, from a = 0.6
    observed = errors[30] / errors[29]
    assert rate == pytest.approx(0.8)
    assert observed == pytest.approx(rate, rel=1e-6)


def test_plain_iteration_diverges_where_relaxation_converges():
    operator = np.diag([-1.5, 0.3])  # an 'added-mass' eigenvalue below -1
    offset = np.array([1.0, 1.0])
    _, evaluations, _ = iterate(ConstantRelaxation(1.0), operator, offset, np.zeros(2))
    assert evaluations == 200  # never converged
    x, evaluations, _ = iterate(ConstantRelaxation(0.5), operator, offset, np.zeros(2))
    assert evaluations < 200
    assert np.allclose(x, np.linalg.solve(np.eye(2) - operator, offset), atol=1e-10)


def test_aitken_needs_fewer_iterations_than_constant_relaxation():
    operator = random_operator(6, [-0.9, -0.5, 0.2, 0.4, 0.7, 0.8])
    offset = np.arange(1.0, 7.0)
    solution = np.linalg.solve(np.eye(6) - operator, offset)
    x_c, n_constant, _ = iterate(ConstantRelaxation(0.5), operator, offset, np.zeros(6))
    x_a, n_aitken, _ = iterate(AitkenRelaxation(0.5), operator, offset, np.zeros(6))
    assert np.allclose(x_a, solution, rtol=1e-9)
    assert np.allclose(x_c, solution, rtol=1e-9)
    assert n_aitken < n_constant / 2


def test_aitken_is_exact_for_a_scalar_affine_map():
    # for a scalar map the secant factor is the exact Newton step: converged after the
    # relaxed first update plus one Aitken update, i.e. at the third evaluation
    x, evaluations, _ = iterate(
        AitkenRelaxation(0.5), np.array([[-3.0]]), np.array([2.0]), np.zeros(1)
    )
    assert evaluations == 3
    assert x[0] == pytest.approx(0.5, rel=1e-14)


def test_aitken_clips_omega_and_survives_a_repeated_residual():
    accel = AitkenRelaxation(0.5)
    accel.begin_step()
    x_in, x_out = np.array([0.0, 0.0]), np.array([1.0, 1.0])
    first = accel.update(x_in, x_out)
    second = accel.update(x_in, x_out)  # same residual: no change, omega kept
    assert np.array_equal(first, second)
    assert accel.omega == 0.5
    # residuals 1 then 1 - 5e-4: omega = -0.5 * (1 * -5e-4) / 5e-4**2 = 1000, clipped
    accel.begin_step()
    accel.update(np.array([0.0]), np.array([1.0]))
    accel.update(np.array([0.0]), np.array([1.0 - 5e-4]))
    assert abs(accel.omega) == AitkenRelaxation.OMEGA_MAX


def test_iqn_ils_converges_in_at_most_dim_plus_one_updates():
    dim = 6
    # includes an eigenvalue below -1 on which plain and constant iterations fail
    operator = random_operator(dim, [-2.5, -0.9, 0.1, 0.5, 0.9, 1.5], seed=1)
    offset = np.linspace(-1.0, 2.0, dim)
    solution = np.linalg.solve(np.eye(dim) - operator, offset)
    accel = InterfaceQuasiNewtonILS(0.5, reuse=0, filter=1e-10)
    x, evaluations, _ = iterate(accel, operator, offset, np.zeros(dim), tolerance=1e-10)
    assert evaluations <= dim + 2  # dim + 1 updates, the last evaluation confirms
    assert np.allclose(x, solution, rtol=1e-8)
    _, n_constant, _ = iterate(ConstantRelaxation(0.5), operator, offset, np.zeros(dim))
    assert n_constant == 200  # constant relaxation diverges on this map


def test_iqn_ils_reuses_columns_across_steps():
    dim = 6
    operator = random_operator(dim, [-0.9, -0.6, 0.1, 0.3, 0.5, 0.7], seed=2)
    offsets = [np.linspace(1.0, 2.0, dim) * (1 + 0.1 * step) for step in range(4)]

    def counts(reuse):
        accel = InterfaceQuasiNewtonILS(0.5, reuse=reuse, filter=1e-10)
        x, result = np.zeros(dim), []
        for offset in offsets:
            x, evaluations, _ = iterate(accel, operator, offset, x, tolerance=1e-10)
            assert np.allclose(x, np.linalg.solve(np.eye(dim) - operator, offset), rtol=1e-8)
            result.append(evaluations)
        return result

    without, with_reuse = counts(0), counts(2)
    assert without[0] == with_reuse[0]
    # the previous step's columns span the residual space: one exact update, so the
    # second evaluation of each later step confirms convergence
    assert with_reuse[1:] == [2, 2, 2]
    assert min(without[1:]) > 3


def test_iqn_ils_keeps_the_converged_iterate_as_the_newest_column():
    operator = np.diag([0.2, -0.4, 0.5])
    offset = np.ones(3)
    used = {}
    for keep_final in (True, False):
        accel = InterfaceQuasiNewtonILS(0.5, reuse=4, filter=1e-10)
        accel.begin_step()
        x_in = np.zeros(3)
        for _ in range(3):  # three updates: residuals r0, r1, r2 -> two columns
            x_out = operator @ x_in + offset
            x_in = accel.update(x_in, x_out)
        x_out = operator @ x_in + offset  # the 'converged' evaluation, r3
        accel.end_step(True, *((x_in, x_out) if keep_final else ()))
        accel.begin_step()
        accel.update(np.zeros(3), offset)
        used[keep_final] = accel.columns_used
    assert used == {True: 3, False: 2}


def test_iqn_ils_rejected_step_forgets_its_columns():
    dim = 3
    operator = np.diag([0.2, -0.4, 0.5])
    accel = InterfaceQuasiNewtonILS(0.5, reuse=4, filter=1e-10)
    iterate(accel, operator, np.ones(dim), np.zeros(dim), tolerance=1e-10)
    accel.begin_step()
    accel.update(np.zeros(dim), np.ones(dim))
    assert accel.columns_used > 0  # reused from the first step
    accel.end_step(False)
    accel.begin_step()
    x_next = accel.update(np.zeros(dim), np.ones(dim))
    assert accel.columns_used == 0
    assert np.array_equal(x_next, 0.5 * np.ones(dim))  # constant relaxation


def test_qr_filter_drops_a_duplicated_column():
    rng = np.random.default_rng(3)
    columns = rng.standard_normal((10, 3))
    columns = np.column_stack([columns, columns[:, 1], np.zeros(10)])
    q, r, kept = qr_filtered(columns, 1e-10)
    assert kept == [0, 1, 2]
    assert np.allclose(q @ r, columns[:, kept], atol=1e-13)
    assert np.allclose(q.T @ q, np.eye(3), atol=1e-14)
    assert np.allclose(r, np.triu(r))


def test_qr_filter_threshold_decides_on_nearly_dependent_columns():
    base = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [2.0, -1.0]])
    nearly = base[:, 0] + 1e-12 * np.array([0.0, 0.0, 1.0, -1.0])
    columns = np.column_stack([base, nearly])
    assert qr_filtered(columns, 1e-10)[2] == [0, 1]
    assert qr_filtered(columns, 0.0)[2] == [0, 1, 2]


def test_iqn_ils_guards_zero_residual_and_repeated_columns():
    accel = InterfaceQuasiNewtonILS(0.5, reuse=2, filter=1e-10)
    accel.begin_step()
    x = np.array([1.0, 2.0, 3.0])
    # a zero residual: nothing to correct and nothing stored
    assert np.array_equal(accel.update(x, x.copy()), x)
    # the same (x_in, x_out) twice: a zero difference column is not stored, and the
    # update stays the relaxation one instead of a singular least-squares solve
    x_out = np.array([2.0, 2.0, 2.0])
    first = accel.update(x, x_out)
    second = accel.update(x, x_out)
    assert accel.columns_used == 0
    assert np.array_equal(first, second)
    assert np.array_equal(first, x + 0.5 * (x_out - x))


def test_relative_traction_residual_uses_the_pressure_floor():
    criterion = RelativeTractionResidual(1e-6)
    zero = np.zeros(8)
    # zero traction and zero pressure: converged at once
    assert criterion.relative_residual(zero, zero, 0.0) == 0.0
    assert criterion.converged(criterion.relative_residual(zero, zero, 0.0))
    # a traction residual tiny against the pressure level is converged ...
    small = np.full(8, 1e-9)
    assert criterion.relative_residual(zero, small, 2.0) == pytest.approx(0.5e-9)
    # ... but relative to the traction alone it is a 100% error
    assert criterion.relative_residual(zero, small, 0.0) == pytest.approx(1.0)
    x_out = np.array([3.0, 4.0])
    assert criterion.relative_residual(np.array([3.0, 4.0 + 5e-6]), x_out) == pytest.approx(1e-6)


def test_predictors():
    # the initial traction (zero: fluid at rest, no flux) counts as the first committed one
    initial = np.zeros(2)
    constant, linear = ConstantPredictor(initial), LinearPredictor(initial)
    assert np.array_equal(constant.predict(0.5), initial)
    assert np.array_equal(linear.predict(0.5), initial)
    for predictor in (constant, linear):
        predictor.commit(np.array([1.0, 2.0]), 0.5)
    assert np.array_equal(constant.predict(0.5), [1.0, 2.0])
    assert np.array_equal(linear.predict(0.5), [2.0, 4.0])
    for predictor in (constant, linear):
        predictor.commit(np.array([2.0, 3.0]), 0.5)
    assert np.array_equal(constant.predict(0.25), [2.0, 3.0])
    # T_n + (dt_new / dt_old)(T_n - T_n-1) with the step halved
    assert np.array_equal(linear.predict(0.25), [2.5, 3.5])


def test_the_quadratic_predictor_is_exact_on_a_parabola_with_changing_steps():
    """Tractions T(t) = a + b t + c t^2 committed at the end times of steps of 0.5, 0.3
    and 0.2 (the initial one counts as the first); each guess from three of them, for
    next steps of 0.1 and 0.4, is T at that time to round-off. With two committed it is
    the linear guess."""
    def parabola(t: float) -> np.ndarray:
        return np.array([1.0 - 2.0 * t + 3.0 * t**2, 0.5 * t**2])

    quadratic, linear = QuadraticPredictor(parabola(0.0)), LinearPredictor(parabola(0.0))
    for predictor in (quadratic, linear):
        predictor.commit(parabola(0.5), 0.5)
    assert np.array_equal(quadratic.predict(0.3), linear.predict(0.3))
    time = 0.5
    for dt in (0.3, 0.2):
        time += dt
        for predictor in (quadratic, linear):
            predictor.commit(parabola(time), dt)
        for guess in (0.1, 0.4):
            np.testing.assert_allclose(quadratic.predict(guess), parabola(time + guess),
                                       rtol=0, atol=1e-14)
        assert not np.allclose(linear.predict(0.4), parabola(time + 0.4))
    copy = QuadraticPredictor(np.zeros(2))
    copy.restore(quadratic.state())
    assert np.array_equal(copy.predict(0.4), quadratic.predict(0.4))
    # the state of a linear predictor (a checkpoint written with "linear") restores to
    # the linear guess until a third traction is committed
    copy.restore(linear.state())
    assert np.array_equal(copy.predict(0.4), linear.predict(0.4))


def test_factories_choose_by_name_and_name_bad_keys():
    assert isinstance(make_acceleration(COUPLING), InterfaceQuasiNewtonILS)
    assert isinstance(make_acceleration({**COUPLING, "acceleration": "aitken"}), AitkenRelaxation)
    assert isinstance(
        make_acceleration({**COUPLING, "acceleration": "constant"}), ConstantRelaxation
    )
    with pytest.raises(ValueError, match="coupling.acceleration = 'newton'"):
        make_acceleration({**COUPLING, "acceleration": "newton"})
    with pytest.raises(ValueError, match=r"coupling.relaxation = 1.5 .*\(0, 1\]"):
        make_acceleration({**COUPLING, "relaxation": 1.5})
    with pytest.raises(ValueError, match="coupling.filter"):
        make_acceleration({**COUPLING, "filter": 1.0})
    with pytest.raises(ValueError, match="coupling.reuse"):
        make_acceleration({**COUPLING, "reuse": -1})
    assert isinstance(make_predictor(COUPLING, np.zeros(2)), QuadraticPredictor)
    assert type(make_predictor({**COUPLING, "predictor": "linear"}, np.zeros(2))) is LinearPredictor
    assert isinstance(
        make_predictor({**COUPLING, "predictor": "constant"}, np.zeros(2)), ConstantPredictor
    )
    with pytest.raises(ValueError, match="coupling.predictor = 'cubic'"):
        make_predictor({**COUPLING, "predictor": "cubic"}, np.zeros(2))


def test_iqn_ils_forgets_reused_columns_when_dt_changes():
    """A map that depends on dt, H_dt(x) = dt A x + b: columns of another dt mislead."""
    dim = 6
    rng = np.random.default_rng(7)
    basis = np.linalg.qr(rng.normal(size=(dim, dim)))[0]
    base = basis @ np.diag(np.linspace(-1.6, 1.2, dim)) @ basis.T
    offset = np.linspace(1.0, 2.0, dim)

    def step(accel, dt, x0):
        return iterate(accel, dt * base, offset, x0, tolerance=1e-10, dt=dt)[1]

    accel = InterfaceQuasiNewtonILS(0.5, reuse=4, filter=1e-10)
    for _ in range(3):
        step(accel, 1.0, np.zeros(dim))
    assert step(accel, 1.0, np.zeros(dim)) == 2  # same dt: the reused columns are exact
    # a new dt: no reused column in the first update (constant relaxation), and the
    # step converges exactly as on a fresh scheme
    accel.begin_step(0.4)
    assert np.array_equal(accel.update(np.zeros(dim), offset), 0.5 * offset)
    assert accel.columns_used == 0
    accel.end_step(False)
    fresh = step(InterfaceQuasiNewtonILS(0.5, reuse=4, filter=1e-10), 0.4, np.zeros(dim))
    accel = InterfaceQuasiNewtonILS(0.5, reuse=4, filter=1e-10)
    for _ in range(3):
        step(accel, 1.0, np.zeros(dim))
    assert step(accel, 0.4, np.zeros(dim)) == fresh  # measured: 8 (14 with stale columns)
    # within the step its own columns are used; the next step of the same dt reuses them
    assert step(accel, 0.4, np.zeros(dim)) == 2
    # dt None (size unknown): the stored columns are kept
    accel.begin_step(None)
    accel.update(np.zeros(dim), offset)
    assert accel.columns_used > 0


def test_missing_keys_take_the_scene_schemas_defaults_and_ranges():
    from coordinator.coupling import ConvergenceSettings, PredictorSettings
    from coordinator.run.scene import SCHEMA, RunSettings
    from inflatables.settings import build

    accel = make_acceleration({"acceleration": "iqn-ils"})
    coupling = SCHEMA["coupling"]
    assert (accel.relaxation, accel.reuse, accel.filter) == (
        coupling["relaxation"].default, coupling["reuse"].default, coupling["filter"].default
    )  # fmt: skip
    assert PredictorSettings().predictor == coupling["predictor"].default
    assert build(RunSettings, "run", {}).grow_after == SCHEMA["run"]["grow_after"].default
    # the keys are checked once, where a mapping enters (the parts receive typed values)
    with pytest.raises(ValueError, match=r"coupling.reuse must be an integer \(>= 0\), got 2.5"):
        make_acceleration({**COUPLING, "reuse": 2.5})
    with pytest.raises(ValueError, match=r"coupling.tolerance must be a number .*, got True"):
        build(ConvergenceSettings, "coupling", {"tolerance": True})


def test_the_coupling_scheme_is_chosen_by_name_with_serial_the_default():
    coupling = {**COUPLING, "tolerance": 1e-6, "max_iterations": 50}
    for scheme in (make_scheme(coupling), make_scheme({**coupling, "scheme": "serial"})):
        assert isinstance(scheme, SerialScheme) and scheme.name == "serial"
        assert isinstance(scheme.acceleration, InterfaceQuasiNewtonILS)
        assert scheme.max_iterations == 50 and scheme.criterion.tolerance == 1e-6
    assert make_scheme({**coupling, "scheme": "parallel"}).name == "parallel"
    with pytest.raises(ValueError, match="coupling.scheme = 'jacobi' is out of range: "
                       "accepted one of 'serial', 'parallel'"):
        make_scheme({**coupling, "scheme": "jacobi"})
    # the scene's accepted names are the registered schemes
    assert set(SCHEMA["coupling"]["scheme"].choices) == set(COUPLING_SCHEMES)
    with pytest.raises(ValueError, match="coupling.max_iterations = 0"):
        make_scheme({**coupling, "max_iterations": 0})


class _Structure:
    """A structure whose interface is the traction it is given (X = T), state-free."""

    def get_state(self):
        return 0

    def set_state(self, token):
        pass

    def do_step(self, t, dt, inputs):
        traction = np.asarray(inputs["traction"], dtype=float)
        return {"status": "ok", "X": traction.copy(), "U": 0 * traction, "pressure": 1.0,
                "newton_iterations": 1}


class _Fluid:
    """A fluid whose traction is the affine map A X + b of the interface."""

    def __init__(self, operator, offset):
        self.operator, self.offset = operator, offset

    def do_step(self, t, dt, interface):
        x = np.asarray(interface["X"]).ravel()
        return {"status": "ok", "traction": (self.operator @ x + self.offset).reshape(-1, 2)}


class _StuckUntilRestarted(InterfaceQuasiNewtonILS):
    """IQN-ILS whose updates make no progress (they return the input) until restarted."""

    def __init__(self):
        super().__init__(relaxation=0.5, reuse=8, filter=1e-10)
        self.stuck = True

    def update(self, x_in, x_out):
        return x_in.copy() if self.stuck else super().update(x_in, x_out)

    def restart(self):
        self.stuck = False
        return True


def _affine_components(dim=6):
    operator, offset = random_operator(dim, np.linspace(-0.6, 0.6, dim), seed=4), np.ones(dim)
    return CoupledComponents(_Structure(), _Fluid(operator, offset), False, (dim // 2, 2))


def test_a_stagnating_acceleration_is_restarted_and_recorded():
    """The residual that has not halved over STAGNATION_WINDOW iterations restarts the
    acceleration (once it is stuck, at iteration STAGNATION_WINDOW + 1), the step then
    converges, and the restart is the step's adaptation."""
    from coordinator import coupling

    scheme = make_scheme({**COUPLING, "tolerance": 1e-10, "max_iterations": 50})
    scheme.acceleration = _StuckUntilRestarted()
    result = scheme.solve_step(_affine_components(), 0.0, 1.0, 1.0, 0.0, np.zeros(6))
    assert result.outcome == "ok", result.reason
    assert len(result.adaptations) == 1
    assert result.adaptations[0].startswith(
        f"iqn-ils restarted at coupling iteration {coupling.STAGNATION_WINDOW + 1} ")
    assert result.coupling_iterations <= coupling.STAGNATION_WINDOW + 1 + 8  # dim + 2


def test_restarts_per_step_are_limited_and_named_in_the_rejection(monkeypatch):
    """An acceleration that stays stuck after its restarts: the step is rejected after
    max_iterations, and the reason counts MAX_RESTARTS_PER_STEP restarts."""
    from coordinator import coupling

    class AlwaysStuck(_StuckUntilRestarted):
        def restart(self):
            return True

    scheme = make_scheme({**COUPLING, "tolerance": 1e-10, "max_iterations": 40})
    scheme.acceleration = AlwaysStuck()
    result = scheme.solve_step(_affine_components(), 0.0, 1.0, 1.0, 0.0, np.zeros(6))
    assert result.outcome == "reject"
    assert result.reason.startswith("coupling not converged in 40 iterations")
    assert f"; {coupling.MAX_RESTARTS_PER_STEP} restart(s) of iqn-ils)" in result.reason


def test_the_parallel_scheme_converges_to_the_serial_solution():
    """Both schemes solve the same coupled steps: on a coarse Stokes pancake with a fast
    inflow (the walls move; no step is rejected by either) the committed interfaces agree
    to the coupling tolerance (measured: 2e-7 of the interface's extent at tolerance
    1e-6) and every step of the parallel run is converged in both residuals (traction
    and positions)."""
    from threadpoolctl import threadpool_limits

    from coordinator.run.results import MemoryRecorder
    from coordinator.run.scene import load_scene
    from coordinator.run.timeloop import run_coupled
    from fluid_node.component import FluidComponent
    from structure_node.component import StructureComponent

    runs = {}
    for name in ("serial", "parallel"):
        scene = load_scene(None, ["geometry.elements=16", "run.t_end=8.8", "inflow.t1=5",
                                  "inflow.t2=10", "output.checkpoint_every=0",
                                  f"coupling.scheme={name}"])
        recorder = MemoryRecorder()
        with threadpool_limits(1):
            summary = run_coupled(scene, StructureComponent(), FluidComponent(), recorder)
        assert summary.status == "ok", summary.message
        runs[name] = (summary, recorder.steps)
    (serial, serial_steps), (parallel, parallel_steps) = runs["serial"], runs["parallel"]
    assert all(s["residual"] <= 1e-6 for s in parallel_steps)
    assert [s["time"] for s in serial_steps] == [s["time"] for s in parallel_steps]
    assert serial.rejected_steps == parallel.rejected_steps == 0
    extent = np.ptp(serial_steps[-1]["X"], axis=0).max()
    for a, b in zip(serial_steps, parallel_steps, strict=True):
        assert np.max(np.abs(np.asarray(a["X"]) - np.asarray(b["X"]))) <= 1e-6 * extent
    # Jacobi needs more iterations than Gauss-Seidel on this strongly coupled problem
    assert parallel.mean_coupling_iterations > serial.mean_coupling_iterations


def _sequential_filter(columns, threshold):
    """The QR2 filter's definition: Gram-Schmidt (twice) left to right, a column kept when
    its part orthogonal to the kept ones is at least threshold times its norm."""
    q, kept = np.empty((columns.shape[0], 0)), []
    for index in range(columns.shape[1]):
        column = columns[:, index]
        norm = np.linalg.norm(column)
        orthogonal = column - q @ (q.T @ column)
        orthogonal = orthogonal - q @ (q.T @ orthogonal)
        size = np.linalg.norm(orthogonal)
        if norm > 0.0 and size > 0.0 and size >= threshold * norm:
            q = np.column_stack([q, orthogonal / size])
            kept.append(index)
    return kept


def test_qr_filter_keeps_the_columns_of_its_sequential_definition():
    """The one-QR filter keeps exactly the columns of the sequential Gram-Schmidt filter,
    on random sets with nearly dependent (1e-14 .. 1e-7 off the span), zero and surplus
    columns (more than the dimension), and q r reproduces the kept columns."""
    rng = np.random.default_rng(0)
    for _ in range(500):
        rows, count = int(rng.integers(2, 12)), int(rng.integers(1, 16))
        columns = rng.standard_normal((rows, count))
        for j in range(1, count):
            if rng.random() < 0.3:
                columns[:, j] = (columns[:, :j] @ rng.standard_normal(j)
                                 + 10.0 ** rng.integers(-14, -6) * rng.standard_normal(rows))
            if rng.random() < 0.05:
                columns[:, j] = 0.0
        threshold = 10.0 ** float(rng.integers(-12, -4))
        q, r, kept = qr_filtered(columns, threshold)
        assert kept == _sequential_filter(columns, threshold)
        if kept:
            np.testing.assert_allclose(q @ r, columns[:, kept], atol=1e-12)
            np.testing.assert_allclose(q.T @ q, np.eye(len(kept)), atol=1e-12)
            assert np.all(np.diag(r) > 0.0)


@pytest.mark.parametrize("acceleration", ["constant", "aitken", "iqn-ils"])
def test_the_parallel_scheme_reaches_the_known_fixed_point(acceleration):
    """The parallel (Jacobi) scheme iterates structure and fluid on the joint vector of
    both inputs; its fixed point is the serial one, T* = Q p / (1 + B C) entry by entry,
    and the committed interface is the structure's answer to the committed traction.
    Measured: 33-54 iterations a step on average (Jacobi contracts more slowly than the
    serial scheme's sweep; the step limit is 100), traction within 1.9e-10 of T*; Aitken
    diverged once (relative residual 1.1e3 at dt = 1) and converged at dt = 0.5, so a
    rejection (one step split in two, grown back after grow_after = 2) is allowed."""
    compliance = np.linspace(0.2, 0.9, 2 * N_NODES).reshape(N_NODES, 2)
    structure, fluid, recorder = FakeStructure(compliance), FakeFluid(), ListRecorder()
    scene = make_scene(coupling={"acceleration": acceleration, "scheme": "parallel"},
                       run={"t_end": 3.0})
    summary = run_coupled(scene, structure, fluid, recorder)
    assert summary.status == "ok", summary.message
    assert summary.final_time == 3.0 and summary.rejected_steps <= 1
    assert summary.steps == 3 + summary.rejected_steps
    assert_at_the_fixed_point(scene, structure, fluid, recorder, compliance)

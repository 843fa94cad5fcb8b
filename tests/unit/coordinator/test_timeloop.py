"""The master algorithm with small fake components whose coupled solution is known.

The fake structure moves its nodes linearly with the traction, X = X_ref + C T (C a
diagonal compliance per entry), and keeps the target volume exactly; the fake fluid
answers T = -B (X - X_ref) + Q p. The fixed point of one step is T* = Q p / (1 + B C)
entry by entry, and the fluid-side map T -> -B C T + Q p contracts by max |B C|.
"""

import pickle
import time

import numpy as np
import pytest

from coordinator.run import timeloop
from coordinator.run.clock import StepClock
from coordinator.run.scene import RunSettings
from coordinator.run.summary import RunSummary
from coordinator.run.timeloop import run_coupled
from inflatables.settings import build

N_NODES = 5


def make_scene(**sections):
    scene = {
        "run": {"t_end": 4.0, "dt": 1.0, "max_halvings": 3, "grow_after": 2},
        "geometry": {"kind": "arc", "radius": 1.0, "chord": 1.0, "elements": N_NODES - 1},
        "structure": {"model": "fake"},
        "fluid": {"model": "fake"},
        "inflow": {"t1": 1.0, "t2": 2.0, "final_volume": 4.0},
        "coupling": {
            "acceleration": "constant",
            "tolerance": 1e-10,
            "max_iterations": 100,
            "relaxation": 0.5,
            "reuse": 4,
            "filter": 1e-10,
        },
        "output": {"checkpoint_every": 0},
    }
    for name, values in sections.items():
        scene[name] = {**scene[name], **values}
    return scene


class FakeStructure:
    """X = X_ref + compliance * T; discards when ``discard(t, dt)`` is true."""

    def __init__(self, compliance=0.5, discard=None, can_get_set_state=True, pressure=0.0):
        self.compliance = np.broadcast_to(compliance, (N_NODES, 2)).astype(float)
        self.discard = discard or (lambda t, dt: False)
        self.can_get_set_state = can_get_set_state
        self.pressure = pressure
        self.calls = []
        self.reference = np.column_stack([np.linspace(0.0, 1.0, N_NODES), np.zeros(N_NODES)])

    def instantiate(self, config):
        self.calls.append(("instantiate", config))
        return {"can_get_set_state": self.can_get_set_state, "n_nodes": N_NODES}

    def initialize(self, t0):
        self.calls.append(("initialize", t0))
        self.state = {"time": t0, "X": self.reference.copy(), "steps": 0}
        return {
            "X": self.reference.copy(),
            "U": np.zeros((N_NODES, 2)),
            "volume": 1.0,
            "hinges": self.reference[[0, -1]],
            "s": self.reference[:, 0],
            "dofs": np.zeros((N_NODES, 4)),
        }

    def do_step(self, t, dt, inputs):
        self.calls.append(("do_step", t, dt))
        # the coordinator must call from the state the step starts at (rollback works)
        assert t == pytest.approx(self.state["time"], abs=1e-12)
        if self.discard(t, dt):
            return {"status": "discard", "message": f"fake discard at dt {dt}"}
        X = self.reference + self.compliance * inputs["traction"]
        U = (X - self.state["X"]) / dt
        self.state = {"time": t + dt, "X": X, "steps": self.state["steps"] + 1}
        return {
            "status": "ok",
            "message": "",
            "X": X,
            "U": U,
            "pressure": self.pressure,
            "volume": inputs["target_volume"],
            "newton_iterations": 2,
            "dofs": np.column_stack([X, np.zeros((N_NODES, 2))]),
        }

    def get_state(self):
        self.calls.append(("get_state",))
        return dict(self.state)

    def set_state(self, token):
        self.calls.append(("set_state",))
        self.state = dict(token)

    def serialize_state(self):
        return pickle.dumps(self.state)

    def terminate(self):
        self.calls.append(("terminate",))


class FakeFluid:
    """T = -stiffness (X - X_ref) + Q pattern; discards when ``discard(t, dt)``, returns an
    error when ``error(t, dt)``."""

    def __init__(self, stiffness=1.0, error=None, discard=None):
        self.stiffness = np.broadcast_to(stiffness, (N_NODES, 2)).astype(float)
        self.error = error or (lambda t, dt: False)
        self.discard = discard or (lambda t, dt: False)
        self.pattern = np.column_stack([np.linspace(1.0, 2.0, N_NODES), np.ones(N_NODES)])
        self.calls = []

    def instantiate(self, config):
        self.calls.append(("instantiate", config))
        return {"can_get_set_state": True, "model": "fake"}

    def initialize(self, t0):
        self.calls.append(("initialize", t0))
        return {}

    def do_step(self, t, dt, inputs):
        self.calls.append(("do_step", t, dt, inputs["flux"]))
        if self.error(t, dt):
            return {"status": "error", "message": "fake fluid error", "diagnostics": {}}
        if self.discard(t, dt):
            return {"status": "discard", "message": "fake fluid discard", "diagnostics": {}}
        reference = np.column_stack([np.linspace(0.0, 1.0, N_NODES), np.zeros(N_NODES)])
        traction = -self.stiffness * (inputs["X"] - reference) + inputs["flux"] * self.pattern
        return {
            "status": "ok",
            "message": "",
            "traction": traction,
            "diagnostics": {"flux_mismatch": 1e-3},
        }

    def get_state(self):
        self.calls.append(("get_state",))
        return None

    def set_state(self, token):
        self.calls.append(("set_state",))

    def serialize_state(self):
        return b"fluid"

    def terminate(self):
        self.calls.append(("terminate",))


class ListRecorder:
    def __init__(self):
        self.calls = []

    def record_initial(self, init, caps):
        self.calls.append(("initial", init, caps))

    def record_step(self, step):
        self.calls.append(("step", step))

    def record_checkpoint(self, step_index, time, states):
        self.calls.append(("checkpoint", step_index, time, states))

    def close(self, summary):
        self.calls.append(("close", summary))

    @property
    def steps(self):
        return [call[1] for call in self.calls if call[0] == "step"]


def test_time_is_counted_in_integers_over_thousands_of_steps():
    scene = make_scene(run={"t_end": 300.0, "dt": 0.1, "max_halvings": 10})
    recorder = ListRecorder()
    summary = run_coupled(scene, FakeStructure(), None, recorder)
    times = [step["time"] for step in recorder.steps]
    assert summary.status == "ok"
    assert summary.steps == 3000 == len(times)
    assert times[-1] == 300.0 == summary.final_time
    assert times == [k * 0.1 for k in range(1, 3001)]
    assert {step["dt"] for step in recorder.steps} == {0.1}
    # a clock that added dt = 0.1 3000 times would end at 299.9999999999997 (and
    # take a 3001st step of 3e-13 to reach t_end): both equalities above catch it


def test_final_step_is_clipped_when_t_end_is_not_a_multiple_of_dt():
    recorder = ListRecorder()
    run_coupled(make_scene(run={"t_end": 1.0, "dt": 0.3}), FakeStructure(), None, recorder)
    times = [step["time"] for step in recorder.steps]
    dts = [step["dt"] for step in recorder.steps]
    assert times == [0.3, 0.6, 0.8999999999999999, 1.0]
    assert dts[:3] == [0.3, 0.3, 0.3]
    assert dts[3] == pytest.approx(0.1, rel=1e-14)


def test_a_rejected_clipped_final_step_is_retried_with_a_shorter_step():
    # t_end = 1, dt = 0.3: the last step is 0.1 (3 ticks of 0.0375); every retry must be
    # shorter than the attempt before it (2 ticks, then 1), never the same 0.1 again;
    # the structure discards the final step while it is longer than 0.05
    structure = FakeStructure(discard=lambda t, dt: t > 0.85 and dt > 0.05)
    recorder = ListRecorder()
    scene = make_scene(run={"t_end": 1.0, "dt": 0.3})
    summary = run_coupled(scene, structure, None, recorder)
    assert summary.status == "ok"
    rejections = [(r["time"], r["dt"]) for r in summary.rejections]
    assert rejections == [(0.8999999999999999, pytest.approx(0.1, rel=1e-14)),
                              (0.8999999999999999, 0.075)]  # fmt: skip
    assert [step["dt"] for step in recorder.steps][-3:] == [
        0.0375, 0.0375, pytest.approx(0.025, rel=1e-12)
    ]  # fmt: skip
    assert recorder.steps[-1]["time"] == 1.0


def test_halving_a_clipped_step_always_shortens_it():
    clock = StepClock(t_end=1.0, dt=0.3, max_halvings=3, grow_after=2)
    clock.ticks = 24  # t = 0.9, 3 ticks left
    sizes = [clock.step_ticks]
    while clock.halve():
        sizes.append(clock.step_ticks)
    assert sizes == [3, 2, 1]


def test_step_clock_limits():
    clock = StepClock(t_end=10.0, dt=1.0, max_halvings=2, grow_after=1)
    assert clock.halve() and clock.halve() and not clock.halve()
    assert clock.next_step() == (0.0, 0.25) and clock.next_time == 0.25
    # the keys are checked once, where the [run] section enters (the clock takes them typed)
    with pytest.raises(ValueError, match="run.max_halvings = 31"):
        StepClock.of(build(RunSettings, "run", {"t_end": 10.0, "dt": 1.0, "max_halvings": 31}))
    with pytest.raises(ValueError, match="run.dt"):
        StepClock.of(build(RunSettings, "run", {"t_end": 10.0, "dt": 0.0, "max_halvings": 3}))


def test_rejected_steps_are_halved_and_grow_back():
    # discards any step longer than 0.5 that starts in [3, 4.5)
    structure = FakeStructure(discard=lambda t, dt: 3.0 <= t < 4.5 and dt > 0.5)
    recorder = ListRecorder()
    summary = run_coupled(make_scene(run={"t_end": 7.0}), structure, None, recorder)
    steps = recorder.steps
    assert [(s["time"], s["dt"]) for s in steps] == [
        (1.0, 1.0), (2.0, 1.0), (3.0, 1.0),
        (3.5, 0.5), (4.0, 0.5),  # halved at 3; two successes, aligned: grows at 4
        (4.5, 0.5), (5.0, 0.5),  # rejected again at 4 (t < 4.5), halved once more
        (6.0, 1.0), (7.0, 1.0),
    ]  # fmt: skip
    assert [s["rejected"] for s in steps] == [0, 0, 0, 1, 0, 1, 0, 0, 0]
    assert summary.status == "ok"
    assert summary.rejected_steps == 2
    assert [(r["time"], r["dt"]) for r in summary.rejections] == [(3.0, 1.0), (4.0, 1.0)]
    assert summary.steps == 9
    assert structure.state["steps"] == 9  # a discard leaves the state unchanged


def test_failure_at_the_smallest_step_ends_the_run_with_a_summary():
    structure = FakeStructure(discard=lambda t, dt: t >= 2.0)
    recorder = ListRecorder()
    summary = run_coupled(make_scene(), structure, FakeFluid(), recorder)
    assert summary.status == "failed"
    assert summary.steps == 2
    assert summary.rejected_steps == 4  # dt 1, 1/2, 1/4, 1/8
    assert summary.final_time == 2.0
    assert "t = 2.0" in summary.message and "dt = 0.125" in summary.message
    assert "fake discard at dt 0.125" in summary.message
    assert "first rejection (dt = 1.0): structure discard" in summary.message
    assert [(r["time"], r["dt"]) for r in summary.rejections] == [
        (2.0, 1.0), (2.0, 0.5), (2.0, 0.25), (2.0, 0.125)
    ]  # fmt: skip
    assert recorder.calls[-1] == ("close", summary)
    assert structure.calls[-1] == ("terminate",)


def test_a_fatal_structure_error_ends_the_run_without_a_rollback():
    structure, fluid = FakeStructure(), FakeFluid()
    original = structure.do_step

    def error_at_two(t, dt, inputs):
        if t >= 2.0:
            structure.calls.append(("do_step", t, dt))
            return {"status": "error", "message": "fake structure error"}
        return original(t, dt, inputs)

    structure.do_step = error_at_two
    summary = run_coupled(make_scene(), structure, fluid)
    assert summary.status == "failed" and summary.steps == 2 and summary.rejected_steps == 0
    assert "structure error in coupling iteration 1: fake structure error" in summary.message
    # after the failing do_step: no set_state (structure or fluid), only terminate
    last_step = max(i for i, call in enumerate(structure.calls) if call[0] == "do_step")
    assert structure.calls[last_step + 1 :] == [("terminate",)]
    assert fluid.calls[-1] == ("terminate",)
    assert fluid.calls.count(("set_state",)) == structure.calls.count(("set_state",))


def test_fluid_discard_is_rejected_and_retried_with_half_the_step():
    fluid = FakeFluid(discard=lambda t, dt: dt > 0.5)
    recorder = ListRecorder()
    structure = FakeStructure()
    summary = run_coupled(make_scene(run={"t_end": 2.0}), structure, fluid, recorder)
    assert summary.status == "ok"
    assert [s["dt"] for s in recorder.steps] == [0.5, 0.5, 0.5, 0.5]
    # rejected at t = 0 and after each growth at t = 1
    assert summary.rejected_steps == 2
    assert structure.state["steps"] == 4  # rolled back after each rejected attempt
    assert summary.rejections[0]["reason"] == (
        "fluid discard in coupling iteration 1: fake fluid discard"
    )


def test_fluid_error_ends_the_run_at_once():
    fluid = FakeFluid(error=lambda t, dt: t >= 1.0)
    recorder = ListRecorder()
    summary = run_coupled(make_scene(), FakeStructure(), fluid, recorder)
    assert summary.status == "failed" and summary.steps == 1 and summary.rejected_steps == 0
    assert summary.message == (
        "step at t = 1.0, dt = 1.0: fluid error in coupling iteration 1: fake fluid error"
    )
    assert recorder.calls[-1] == ("close", summary)


def test_a_non_finite_traction_is_rejected_at_once():
    fluid = FakeFluid()
    original = fluid.do_step

    def nan_when_long(t, dt, inputs):
        out = original(t, dt, inputs)
        if dt > 0.5:
            out["traction"] = np.full_like(out["traction"], np.nan)
        return out

    fluid.do_step = nan_when_long
    summary = run_coupled(make_scene(run={"t_end": 1.0}), FakeStructure(), fluid)
    assert summary.status == "ok" and summary.steps == 2
    assert summary.rejections[0]["reason"] == (
        "fluid discard in coupling iteration 1: the fluid returned a non-finite traction"
    )


@pytest.mark.parametrize(
    ("garbage", "problem"),
    [
        (np.zeros(2 * N_NODES), "the fluid's traction has shape (10,), the interface needs (5, 2)"),
        (np.zeros((N_NODES + 1, 2)), "has shape (6, 2), the interface needs (5, 2)"),
        (None, "has shape (), the interface needs (5, 2)"),
        ("garbage", "the fluid's traction is not a float array"),
        ({"a": 1}, "the fluid's traction is not a float array"),
    ],
)
def test_a_traction_of_the_wrong_shape_or_type_is_a_discard(garbage, problem):
    fluid = FakeFluid()
    original = fluid.do_step

    def garbage_when_long(t, dt, inputs):
        out = original(t, dt, inputs)
        if dt > 0.5:
            out["traction"] = garbage
        return out

    fluid.do_step = garbage_when_long
    summary = run_coupled(make_scene(run={"t_end": 1.0}), FakeStructure(), fluid)
    assert summary.status == "ok" and summary.steps == 2 and summary.rejected_steps == 1
    assert summary.rejections[0]["reason"].startswith("fluid discard in coupling iteration 1: ")
    assert problem in summary.rejections[0]["reason"]


def test_coupling_that_does_not_converge_is_reported():
    # B C = 3: the plain iteration diverges, relaxation 0.5 gives a factor of -0.5 and
    # needs more than 3 iterations
    scene = make_scene(coupling={"max_iterations": 3}, run={"max_halvings": 1})
    summary = run_coupled(scene, FakeStructure(compliance=3.0), FakeFluid())
    assert summary.status == "failed"
    assert "coupling not converged in 3 iterations" in summary.message


def assert_at_the_fixed_point(scene, structure, fluid, recorder, compliance) -> None:
    """Every committed step of a run of the fakes at the coupled fixed point,
    T* = Q p / (1 + B C) entry by entry, the committed interface the structure's answer to
    the recorded traction, each Newton solve converged (two iterations per call)."""
    schedule = timeloop.InflowSchedule(scene["inflow"], scene["geometry"], 1.0)
    for step in recorder.steps:
        flux = schedule.flux(step["time"] - step["dt"], step["dt"])
        exact = flux * fluid.pattern / (1 + compliance)
        assert np.allclose(step["traction"], exact, rtol=1e-9, atol=1e-12)
        assert np.array_equal(step["X"], structure.reference + compliance * step["traction"])
        assert step["residual"] <= 1e-10
        assert step["newton_iterations"] == 2 * step["coupling_iterations"]


@pytest.mark.parametrize("acceleration", ["constant", "aitken", "iqn-ils"])
def test_coupled_steps_reach_the_known_fixed_point(acceleration):
    compliance = np.linspace(0.2, 0.9, 2 * N_NODES).reshape(N_NODES, 2)
    structure, fluid, recorder = FakeStructure(compliance), FakeFluid(), ListRecorder()
    scene = make_scene(coupling={"acceleration": acceleration}, run={"t_end": 3.0})
    summary = run_coupled(scene, structure, fluid, recorder)
    assert summary.status == "ok"
    assert_at_the_fixed_point(scene, structure, fluid, recorder, compliance)
    for step in recorder.steps:
        assert step["flux_mismatch"] == 1e-3
    # one set_state per extra coupling iteration, one get_state per step
    total = sum(step["coupling_iterations"] for step in recorder.steps)
    assert structure.calls.count(("set_state",)) == total - summary.steps
    assert structure.calls.count(("get_state",)) == summary.steps
    assert summary.mean_coupling_iterations == total / summary.steps


def test_iqn_ils_needs_fewer_iterations_than_aitken_and_constant():
    compliance = np.linspace(0.2, 1.6, 2 * N_NODES).reshape(N_NODES, 2)  # B C up to 1.6
    means = {}
    for acceleration in ("constant", "aitken", "iqn-ils"):
        # the linear first guess, with which the bound 4 was measured: this schedule has
        # a kink every 2 steps (t1 = 1 at dt = 0.5), and the parabola of the default
        # quadratic predictor through a kink guesses worse (4.44 iterations a step)
        scene = make_scene(coupling={"acceleration": acceleration, "predictor": "linear"},
                           run={"t_end": 8.0, "dt": 0.5})
        summary = run_coupled(scene, FakeStructure(compliance), FakeFluid())
        assert summary.status == "ok"
        means[acceleration] = summary.mean_coupling_iterations
    assert means["iqn-ils"] < means["aitken"] < means["constant"]
    assert means["iqn-ils"] <= 4


def test_recorder_calls_in_order_with_checkpoints_and_progress():
    recorder, reports = ListRecorder(), []
    scene = make_scene(run={"t_end": 5.0}, output={"checkpoint_every": 2})
    summary = run_coupled(scene, FakeStructure(), FakeFluid(), recorder, reports.append)
    kinds = [call[0] if call[0] != "checkpoint" else ("checkpoint", call[1])
             for call in recorder.calls]  # fmt: skip
    assert kinds == [
        "initial", "step", "step", ("checkpoint", 2), "step", "step", ("checkpoint", 4),
        "step", "close",
    ]  # fmt: skip
    initial, caps = recorder.calls[0][1], recorder.calls[0][2]
    assert initial["volume"] == 1.0
    assert caps["structure"]["can_get_set_state"] and caps["fluid"]["model"] == "fake"
    checkpoint = recorder.calls[3]
    assert checkpoint[2] == 2.0
    assert set(checkpoint[3]) == {"structure", "fluid", "coordinator"}
    assert pickle.loads(checkpoint[3]["structure"])["steps"] == 2
    step = recorder.steps[0]
    assert set(step) == {
        "step", "time", "dt", "X", "U", "traction", "pressure", "volume", "target_volume",
        "coupling_iterations", "newton_iterations", "residual", "rejected", "wall_time",
        "dofs", "flux_mismatch", "flux", "panel_flux", "error_shape", "error_pressure",
    }  # fmt: skip
    assert [s["step"] for s in recorder.steps] == [1, 2, 3, 4, 5]
    assert recorder.calls[-1][1] is summary
    assert [r["step"] for r in reports] == [1, 2, 3, 4, 5]
    assert set(reports[0]) == {"time", "dt", "t_end", "coupling_iterations", "volume_error", "step",
                               "rejected"}
    assert reports[-1]["time"] == 5.0 and reports[-1]["t_end"] == 5.0
    assert reports[-1]["volume_error"] == 0.0


def test_target_volume_and_flux_come_from_the_inflow_schedule():
    structure, fluid, recorder = FakeStructure(), FakeFluid(), ListRecorder()
    scene = make_scene(run={"t_end": 3.0, "dt": 0.5})
    run_coupled(scene, structure, fluid, recorder)
    schedule = timeloop.InflowSchedule(scene["inflow"], scene["geometry"], 1.0)
    for step in recorder.steps:
        assert step["target_volume"] == schedule.volume(step["time"])
    fluxes = {(call[1], call[2]): call[3] for call in fluid.calls if call[0] == "do_step"}
    for (t, dt), flux in fluxes.items():
        # the volume change to the step's end on the clock's grid, over dt
        t_next = min(round((t + dt) / 0.5) * 0.5, 3.0)
        assert flux == (schedule.volume(t_next) - schedule.volume(t)) / dt
        assert flux == pytest.approx(schedule.flux(t, dt), rel=1e-12)
    assert recorder.steps[-1]["target_volume"] == pytest.approx(4.0, rel=1e-14)


def test_uniform_fluid_makes_one_structure_solve_per_step_with_zero_traction():
    structure, recorder = FakeStructure(), ListRecorder()
    traction_seen = []
    original = structure.do_step

    def spy(t, dt, inputs):
        traction_seen.append(inputs["traction"].copy())
        return original(t, dt, inputs)

    structure.do_step = spy
    summary = run_coupled(make_scene(), structure, None, recorder)
    assert summary.steps == 4 and summary.mean_coupling_iterations == 1.0
    assert len(traction_seen) == 4
    assert all(not np.any(traction) for traction in traction_seen)
    assert ("get_state",) not in structure.calls and ("set_state",) not in structure.calls
    assert all(np.isnan(step["flux_mismatch"]) for step in recorder.steps)
    assert "fluid" not in recorder.calls[0][2]


def test_a_structure_that_cannot_roll_back_is_refused_for_coupling():
    structure, fluid, recorder = FakeStructure(can_get_set_state=False), FakeFluid(), ListRecorder()
    with pytest.raises(ValueError, match="can_get_set_state = False"):
        run_coupled(make_scene(), structure, fluid, recorder)
    assert fluid.calls == []  # never instantiated
    assert structure.calls[-1] == ("terminate",)
    closing = recorder.calls[-1]
    assert closing[0] == "close" and closing[1].status == "failed"
    assert "can_get_set_state" in closing[1].message
    # without a fluid there is no iteration, so no rollback is needed
    assert run_coupled(make_scene(), FakeStructure(can_get_set_state=False), None).status == "ok"


def test_components_are_terminated_after_an_exception():
    structure, fluid = FakeStructure(), FakeFluid()

    def broken(t, dt, inputs):
        raise RuntimeError("node died")

    fluid.do_step = broken
    with pytest.raises(RuntimeError, match="node died"):
        run_coupled(make_scene(), structure, fluid)
    assert fluid.calls[-1] == ("terminate",) and structure.calls[-1] == ("terminate",)


def test_ctrl_c_closes_the_recorder_with_the_message_interrupted():
    structure, fluid, recorder = FakeStructure(), FakeFluid(), ListRecorder()
    original = fluid.do_step

    def interrupted_at_two(t, dt, inputs):
        if t >= 2.0:
            raise KeyboardInterrupt
        return original(t, dt, inputs)

    fluid.do_step = interrupted_at_two
    with pytest.raises(KeyboardInterrupt):
        run_coupled(make_scene(), structure, fluid, recorder)
    kind, summary = recorder.calls[-1]
    assert kind == "close"
    assert (summary.status, summary.message, summary.steps) == ("failed", "interrupted", 2)
    assert fluid.calls[-1] == ("terminate",) and structure.calls[-1] == ("terminate",)


def test_a_terminate_failure_does_not_mask_the_original_exception(caplog):
    """Ctrl-C in a step, then both nodes fail to terminate: Ctrl-C comes back, with notes."""
    structure, fluid = FakeStructure(), FakeFluid()

    def interrupted(t, dt, inputs):
        raise KeyboardInterrupt

    def gone(name):
        def terminate():
            {"fluid": fluid, "structure": structure}[name].calls.append(("terminate",))
            raise RuntimeError(f"{name} node is gone")

        return terminate

    fluid.do_step = interrupted
    fluid.terminate, structure.terminate = gone("fluid"), gone("structure")
    recorder = ListRecorder()
    with pytest.raises(KeyboardInterrupt) as caught:
        run_coupled(make_scene(), structure, fluid, recorder)
    assert caught.value.__notes__ == [
        "while terminating the fluid: RuntimeError: fluid node is gone",
        "while terminating the structure: RuntimeError: structure node is gone",
    ]
    assert fluid.calls[-1] == ("terminate",) and structure.calls[-1] == ("terminate",)
    assert "while terminating the structure" in caplog.text
    assert recorder.calls[-1][0] == "close"


def test_a_terminate_failure_after_a_good_run_is_raised_after_both_terminate():
    structure, fluid = FakeStructure(), FakeFluid()

    def gone():
        fluid.calls.append(("terminate",))
        raise RuntimeError("fluid node is gone")

    fluid.terminate = gone
    with pytest.raises(RuntimeError, match="fluid node is gone"):
        run_coupled(make_scene(), structure, fluid)
    assert structure.calls[-1] == ("terminate",)


class SerializingProxy:
    """Every argument and result goes through pickle, as through a transport."""

    def __init__(self, component):
        self.component = component

    def __getattr__(self, name):
        method = getattr(self.component, name)

        def call(*args):
            result = method(*pickle.loads(pickle.dumps(args)))
            return pickle.loads(pickle.dumps(result))

        return call


def test_results_are_bit_identical_through_a_serializing_proxy():
    compliance = np.linspace(0.2, 1.4, 2 * N_NODES).reshape(N_NODES, 2)
    scene = make_scene(coupling={"acceleration": "iqn-ils"}, run={"t_end": 6.0, "dt": 0.5})
    direct, proxied = ListRecorder(), ListRecorder()
    run_coupled(scene, FakeStructure(compliance), FakeFluid(), direct)
    run_coupled(
        scene, SerializingProxy(FakeStructure(compliance)), SerializingProxy(FakeFluid()), proxied
    )
    assert len(direct.steps) == len(proxied.steps) == 12
    for a, b in zip(direct.steps, proxied.steps, strict=True):
        for key in ("X", "U", "traction", "dofs"):
            assert np.array_equal(a[key], b[key])
        assert a["coupling_iterations"] == b["coupling_iterations"]
        assert a["residual"] == b["residual"]


def test_run_summary_fields():
    """t_end = 4 at dt = 1: 4 steps; the wall time, in seconds, spans every step's own
    wall time and lies within the call's."""
    recorder = ListRecorder()
    outer = time.perf_counter()
    summary = run_coupled(make_scene(), FakeStructure(), FakeFluid(), recorder)
    outer = time.perf_counter() - outer
    assert isinstance(summary, RunSummary)
    assert summary.status == "ok" and summary.message == ""
    assert (summary.steps, summary.rejected_steps, summary.final_time) == (4, 0, 4.0)
    assert summary.final_volume == pytest.approx(4.0) == summary.target_volume
    per_step = sum(step["wall_time"] for step in recorder.steps)
    assert 0 < per_step <= summary.wall_time <= outer, (per_step, summary.wall_time, outer)


def test_a_loaded_scene_and_the_hdf5_writer_work_with_the_time_loop(tmp_path):
    import h5py

    from coordinator.run.results import ResultWriter
    from coordinator.run.scene import load_scene

    scene = load_scene(
        None, ["run.t_end=2.2", "fluid.model=potential", "output.checkpoint_every=2"]
    )
    writer = ResultWriter(tmp_path / "run.h5", scene)
    summary = run_coupled(scene, FakeStructure(), FakeFluid(), writer)
    assert summary.status == "ok" and summary.steps == 5  # 2.2 / 0.44
    assert summary.final_time == 2.2
    with h5py.File(tmp_path / "run.h5", "r") as h5:
        assert h5["steps/time"].shape == (5,)
        assert h5["steps/traction"].shape == (5, N_NODES, 2)
        assert sorted(h5["checkpoints"]) == ["2", "4"]


@pytest.mark.parametrize(
    ("section", "values", "message"),
    [
        ("run", {"dt": -1.0}, "run.dt = -1.0"),
        ("coupling", {"max_iterations": 0}, "coupling.max_iterations = 0"),
        ("coupling", {"tolerance": 2.0}, "coupling.tolerance = 2.0"),
        ("coupling", {"acceleration": "broyden"}, "coupling.acceleration = 'broyden'"),
    ],
)
def test_bad_keys_are_named_and_the_recorder_is_closed(section, values, message):
    recorder, structure = ListRecorder(), FakeStructure()
    with pytest.raises(ValueError, match=message):
        run_coupled(make_scene(**{section: values}), structure, FakeFluid(), recorder)
    assert recorder.calls[-1][0] == "close" and recorder.calls[-1][1].status == "failed"
    assert structure.calls == []  # refused before anything was instantiated


def test_iqn_ils_needs_fewer_iterations_than_constant_relaxation_on_a_stokes_pancake():
    from coordinator.run.scene import load_scene
    from fluid_node.component import FluidComponent
    from structure_node.component import StructureComponent

    counts = {}
    for acceleration in ("iqn-ils", "constant"):
        scene = load_scene(None, ["run.t_end=2.2", f"coupling.acceleration={acceleration}"])
        recorder = ListRecorder()
        summary = run_coupled(scene, StructureComponent(), FluidComponent(), recorder)
        assert summary.status == "ok" and summary.steps == 5 and summary.rejected_steps == 0
        assert all(step["residual"] <= 1e-6 for step in recorder.steps)
        counts[acceleration] = [step["coupling_iterations"] for step in recorder.steps]
    # measured: iqn-ils [7, 5, 5, 5, 5], constant [18, 21, 19, 19, 19]
    assert all(q < c / 2 for q, c in zip(counts["iqn-ils"], counts["constant"], strict=True))
    assert counts["iqn-ils"][-1] < counts["iqn-ils"][0]  # columns reused from earlier steps


def test_fluid_rollback_follows_its_declared_capabilities():
    class StatelessFluid(FakeFluid):
        def instantiate(self, config):
            return {"can_get_set_state": False, "stateless": True, "model": "fake"}

    class StatefulFluidWithoutRollback(FakeFluid):
        def instantiate(self, config):
            return {"can_get_set_state": False, "model": "fake"}

    stateless = StatelessFluid()
    summary = run_coupled(
        make_scene(coupling={"acceleration": "aitken"}), FakeStructure(), stateless
    )
    assert summary.status == "ok" and summary.mean_coupling_iterations > 1
    assert ("get_state",) not in stateless.calls and ("set_state",) not in stateless.calls
    rolled_back = FakeFluid()
    run_coupled(make_scene(coupling={"acceleration": "aitken"}), FakeStructure(), rolled_back)
    assert rolled_back.calls.count(("get_state",)) == 4
    with pytest.raises(ValueError, match="fluid component declares can_get_set_state = False"):
        run_coupled(make_scene(), FakeStructure(), StatefulFluidWithoutRollback())

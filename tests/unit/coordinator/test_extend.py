"""`run --resume FILE --set run.t_end=T`: a finished run extended to a later end equals, bit
for bit, the run made that long at once."""

import numpy as np
import pytest
from test_cli import run_cli

from coordinator.run.results import read_results

#: A coarse Stokes pancake whose end t = 20 is not on the step grid of dt = 0.44 (the last
#: step, 46, is clipped to 0.24) and has a checkpoint (every 23 steps), which the
#: extension must not continue from.
SHORT = ("geometry.elements=16", "inflow.t1=5", "inflow.t2=10", "output.checkpoint_every=23",
         "run.t_end=20")
SUMMARY = ("steps", "rejected_steps", "mean_coupling_iterations", "final_time",
           "final_volume", "target_volume", "status", "message")


def _run(capsys, out, *settings):
    argv = ["run", "--in-process", "--quiet", "--out", str(out)]
    for item in settings:
        argv += ["--set", item]
    code, _, err = run_cli(capsys, *argv)
    assert code == 0, err


@pytest.mark.parametrize("clock", [(), ("run.time_tolerance=1e-4",)],
                         ids=["fixed-steps", "error-controlled"])
def test_an_extended_run_equals_the_run_made_that_long_at_once(capsys, tmp_path, clock):
    """Every /steps field but the wall times, every checkpoint's bytes, the summary and
    the stored scene: equal. Both clocks end their last step exactly on t_end (the fixed
    clock clips it, the error-controlled one shortens or stretches it), which the
    extension must redo."""
    extended, direct = tmp_path / "extended.h5", tmp_path / "direct.h5"
    _run(capsys, extended, *SHORT, *clock)
    short = read_results(extended)
    assert short.steps["time"][-1] == 20.0
    if not clock:
        assert short.steps["dt"][-1] == pytest.approx(20.0 - 45 * 0.44, rel=1e-12)
    code, _, err = run_cli(capsys, "run", "--resume", str(extended), "--set", "run.t_end=30",
                           "--in-process", "--quiet")
    assert code == 0, err
    assert f"resume: {extended} extended from t_end = 20 to 30" in err
    _run(capsys, direct, *SHORT, *clock, "run.t_end=30")
    a, b = read_results(extended), read_results(direct)
    assert a.n_steps == b.n_steps > short.n_steps
    assert sorted(a.steps) == sorted(b.steps)
    for name in a.steps:
        if name != "wall_time":
            np.testing.assert_array_equal(a.steps[name], b.steps[name], err_msg=name)
    assert a.checkpoints.keys() == b.checkpoints.keys()
    for step, entry in a.checkpoints.items():
        assert entry == b.checkpoints[step], step
    assert {key: a.attrs[key] for key in SUMMARY} == {key: b.attrs[key] for key in SUMMARY}
    assert a.scene_text == b.scene_text
    assert a.rejections == b.rejections and a.adaptations == b.adaptations


def test_resume_takes_no_other_key_and_only_a_later_end(capsys, tmp_path):
    """One line, exit 2, naming the keys refused; an end not after the run's is refused;
    the file is left as it was."""
    out = tmp_path / "run.h5"
    _run(capsys, out, "fluid.model=uniform", *SHORT)
    before = read_results(out)
    code, _, err = run_cli(capsys, "run", "--resume", str(out), "--set", "fluid.model=stokes",
                           "--set", "run.t_end=30", "--set", "run.dt=0.2", "--in-process")
    assert code == 2
    assert err == (f"inflatables: error: --resume continues the run stored in {out}: --set "
                   "does not apply to fluid.model, run.dt (only run.t_end, to extend the run)\n")
    code, _, err = run_cli(capsys, "run", "--resume", str(out), "--set", "run.t_end=20",
                           "--in-process")
    assert code == 2
    assert err == (f"inflatables: error: --set run.t_end=20: the run in {out} already "
                   "reached t = 20; extend it to a later time\n")
    code, _, err = run_cli(capsys, "run", "--resume", str(out), "--in-process")
    assert code == 2 and "the run finished (status ok); nothing to resume" in err
    after = read_results(out)
    assert after.attrs == before.attrs and after.n_steps == before.n_steps

"""Progress into a batch log: one line every LOG_EVERY seconds when standard error is not a
terminal, timed by a fake clock."""

import io

from test_cli import TINY_RUN, run_cli

from coordinator.run import command
from coordinator.run.progress import ProgressBar


def _report(step: int, time: float, rejected: int = 0) -> dict:
    return {"time": time, "dt": 1.0, "t_end": 10.0, "coupling_iterations": 2,
            "volume_error": 0.0, "step": step, "rejected": rejected}


def test_a_line_every_ten_seconds_with_the_time_left():
    """Steps of dt = 1 every 3 s of a fake clock from 0: lines at the first step after
    10 s and after 20 s of the last line, with the rejections so far and the time left
    wall / (t - t_start) * (t_end - t)."""
    ticks = iter([0.0, 3.0, 6.0, 9.0, 12.0, 15.0, 18.0, 21.0, 24.0])
    stream = io.StringIO()
    with ProgressBar(10.0, enabled=False, stream=stream, log_every=10.0,
                     clock=lambda: next(ticks)) as bar:
        for step in range(1, 9):
            bar(_report(step, float(step), rejected=1 if step == 2 else 0))
    assert stream.getvalue().splitlines() == [
        # at 12 s: t = 4 reached from t = 0, 12 s for 4 time units, 6 to go
        "inflatables: t = 4 of 10 (40 %), 4 steps (1 rejected), wall 12 s, about 18 s left",
        # at 24 s (12 s after the last line, 21 s was only 9 s after it): 24 / 8 * 2 = 6
        "inflatables: t = 8 of 10 (80 %), 8 steps (1 rejected), wall 24 s, about 6 s left",
    ]


def test_no_line_without_log_every():
    stream = io.StringIO()
    with ProgressBar(10.0, enabled=False, stream=stream, clock=lambda: 100.0) as bar:
        bar(_report(1, 1.0))
    assert stream.getvalue() == ""


def test_a_run_into_a_batch_log_prints_progress_lines(capsys, tmp_path, monkeypatch):
    """Standard error of pytest is not a terminal: no bar, the lines instead (every step
    with LOG_EVERY = 0); none with --quiet."""
    monkeypatch.setattr(command, "LOG_EVERY", 0.0)
    code, out, err = run_cli(capsys, "run", "--in-process", "--out", str(tmp_path / "a.h5"),
                             *TINY_RUN)
    assert code == 0, err
    steps = int(out.split(" steps")[0].split()[-1])
    lines = [line for line in err.splitlines() if line.startswith("inflatables: t = ")]
    assert len(lines) == steps
    assert lines[-1].startswith(f"inflatables: t = 2 of 2 (100 %), {steps} steps (0 rejected)")
    assert "\r" not in err and "|" not in err  # no bar
    code, _, err = run_cli(capsys, "run", "--in-process", "--quiet", "--overwrite",
                           "--out", str(tmp_path / "a.h5"), *TINY_RUN)
    assert code == 0 and "inflatables: t = " not in err

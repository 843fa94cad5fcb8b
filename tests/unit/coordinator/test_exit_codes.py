"""The exit statuses as the shell sees them: literal numbers from real processes."""

import subprocess
import sys
from pathlib import Path

from test_cli import TINY_RUN

from coordinator.run.results import read_results


def test_the_exit_statuses_are_the_documented_numbers(tmp_path):
    """What a shell sees from real processes, as literal numbers (the user guide's table:
    0 success, 1 a failed run, 2 bad input; 130 and 143 through real signals are in
    test_signals_and_outputs.py): a tiny run, a bad override, and the coarse potential
    pancake with the fast inflow, which stops where the walls meet (t = 4.3, the file kept
    with status failed)."""
    root = Path(__file__).resolve().parents[3]
    guide = (root / "docs" / "user-guide.md").read_text()
    table = guide[guide.index("### Exit codes"):].split("\n\n")[1]
    assert [int(row.split("|")[1]) for row in table.splitlines()[2:]] == [0, 1, 2, 130, 143]

    def status(*argv):
        done = subprocess.run([sys.executable, "-m", "coordinator.cli", *argv], cwd=root,
                              capture_output=True, text=True, timeout=600)
        return done.returncode, done.stderr

    assert status("run", "--in-process", "--quiet", "--out", str(tmp_path / "ok.h5"),
                  *TINY_RUN) == (0, "")
    code, err = status("run", "--in-process", "--quiet", "--out", str(tmp_path / "bad.h5"),
                       "--set", "geometry.elements=1")
    assert code == 2 and "geometry.elements = 1 is out of range" in err
    assert not (tmp_path / "bad.h5").exists()
    failed = tmp_path / "failed.h5"
    code, err = status("run", "pancake-potential", "--in-process", "--quiet", "--out",
                       str(failed), "--set", "geometry.elements=24", "--set",
                       "geometry.hinge_refinement=4", "--set", "inflow.t1=10", "--set",
                       "inflow.t2=20", "--set", "run.t_end=6", "--set",
                       "output.checkpoint_every=0")
    assert code == 1, err
    assert "self-intersecting" in err
    assert read_results(failed).status == "failed"

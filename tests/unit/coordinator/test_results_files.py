"""The results file under misuse: one writer per file, a full disk (an injected ENOSPC),
foreign files and unknown layouts, names and folders that cannot hold it, and a study
that must not replace the runs of another scene (issue 26, "Files" and "Messages")."""

from __future__ import annotations

import errno
import os

import h5py
import numpy as np
import pytest
from test_cli import TINY_RUN, run_cli

from coordinator import cli
from coordinator.run.results import ResultsFileInUse, ResultWriter, read_results
from coordinator.run.results.lock import lock_path
from coordinator.run.scene import load_scene
from coordinator.studies.cases import Case, run_cases

# 12 steps, a checkpoint every 2: the writer flushes at every checkpoint
LONGER = [*TINY_RUN, "--set", "run.t_end=6.0"]


def _one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def _same_steps(a, b) -> None:
    assert a.steps.keys() == b.steps.keys()
    for name in a.steps:
        if name != "wall_time":
            assert np.array_equal(a.steps[name], b.steps[name], equal_nan=True), name


def test_a_second_writer_of_a_file_is_refused_before_it_truncates_anything(tmp_path):
    path = tmp_path / "run.h5"
    first = ResultWriter(path, load_scene(None))
    try:
        before = path.read_bytes()
        with pytest.raises(ResultsFileInUse, match=rf"being written by another run "
                           rf"\(process {os.getpid()} holds"):
            ResultWriter(path, load_scene(None))
        with pytest.raises(ResultsFileInUse):
            ResultWriter.reopen(path)
        assert path.read_bytes() == before  # not truncated, not touched
        assert lock_path(path).exists()
    finally:
        first.close(None)
    assert not lock_path(path).exists()  # removed with the writer
    ResultWriter(path, load_scene(None)).close(None)  # free again
    assert not lock_path(path).exists()


def test_a_full_disk_ends_the_run_with_exit_1_and_leaves_a_consistent_resumable_file(
        tmp_path, capsys, monkeypatch):
    """The fifth write (rows 5 and 6, at the checkpoint of step 6) fails with ENOSPC: the
    file keeps the 4 rows and the checkpoints 2 and 4, says failed, and --resume makes it
    the clean run's."""
    clean = tmp_path / "clean.h5"
    assert run_cli(capsys, "run", "--in-process", "--quiet", "--out", str(clean),
                   *LONGER)[0] == 0
    path = tmp_path / "full.h5"
    calls = []
    write = ResultWriter._write_pending

    def full_disk(self, h5):
        calls.append(1)
        if len(calls) >= 5:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        write(self, h5)

    monkeypatch.setattr(ResultWriter, "_write_pending", full_disk)
    code, _, err = run_cli(capsys, "run", "--in-process", "--quiet", "--out", str(path),
                           *LONGER)
    assert code == cli.EXIT_FAILED == 1
    line = _one_line(err)
    assert "No space left on device" in line and "keeps the 4 steps" in line
    assert f"inflatables run --resume {path}" in line
    monkeypatch.setattr(ResultWriter, "_write_pending", write)
    broken = read_results(path)
    assert broken.status == "failed" and "No space left on device" in broken.attrs["message"]
    assert broken.attrs["steps"] == broken.attrs["steps_written"] == broken.n_steps == 4
    assert list(broken.steps["step"]) == [1, 2, 3, 4]  # no row that was not written
    assert list(broken.checkpoints) == [2, 4]
    assert not lock_path(path).exists()
    code, _, err = run_cli(capsys, "run", "--in-process", "--quiet", "--resume", str(path))
    assert code == 0, err
    assert "from step 4" in err
    _same_steps(read_results(clean), read_results(path))


def test_too_little_room_is_found_before_the_write_is_begun(tmp_path, capsys, monkeypatch):
    """HDF5 cut off in a write leaves a file it cannot open: the writer does not begin a
    write that the file system has no room for (statvfs)."""
    path = tmp_path / "run.h5"
    real = os.statvfs

    def no_room(where):
        found = real(where)
        if os.fspath(where) == os.fspath(path):
            return os.statvfs_result((found.f_bsize, found.f_frsize, *found[2:4], 1, 1,
                                      *found[6:]))
        return found

    monkeypatch.setattr(os, "statvfs", no_room)
    code, _, err = run_cli(capsys, "run", "--in-process", "--quiet", "--out", str(path),
                           *LONGER)
    assert code == cli.EXIT_FAILED
    assert "No space left on device (0.00 MB free" in _one_line(err)
    monkeypatch.setattr(os, "statvfs", real)
    results = read_results(path)
    assert results.status == "failed" and results.n_steps == 0 == results.attrs["steps"]


@pytest.mark.parametrize("attrs", [{"status": "running"},
                                   {"status": "running", "layout_version": 1},
                                   {"status": "running", "layout_version": 2, "scene": "x=1"},
                                   {"status": "running", "layout_version": 99}])
def test_resume_refuses_a_foreign_file_or_an_unknown_layout_and_leaves_it(tmp_path, capsys,
                                                                          attrs):
    path = tmp_path / "foreign.h5"
    with h5py.File(path, "w") as h5:
        h5.attrs.update(attrs)
        h5.create_dataset("data", data=np.arange(5.0))
    before = path.read_bytes()
    code, _, err = run_cli(capsys, "run", "--in-process", "--resume", str(path))
    assert code == cli.EXIT_BAD_INPUT
    line = _one_line(err)
    version = attrs.get("layout_version")
    if version in (2, 99):
        assert f"layout_version {version} is not one this version of inflatables reads" in line
    else:
        assert "not an inflatables results file" in line or "stores no scene" in line
    assert path.read_bytes() == before


def test_output_names_and_folders_that_cannot_hold_a_results_file(tmp_path, capsys):
    cases = {
        str(tmp_path / ("r" * 300 + ".h5")): "has 303 bytes; the file system takes at most 255",
        str(tmp_path / "missing" / "run.h5"): "does not exist; create it first",
        "/proc/run.h5": "cannot write results file '/proc/run.h5' (the folder '/proc' takes "
                        "no new files): ",
    }
    for out, expected in cases.items():
        code, _, err = run_cli(capsys, "run", "--in-process", "--quiet", "--out", out,
                               *TINY_RUN)
        assert code == cli.EXIT_BAD_INPUT, (out, err)
        line = _one_line(err)
        assert expected in line and "flags =" not in line, line
    assert not (tmp_path / "missing").exists()


def test_a_file_without_read_permission_is_said_so_not_damaged(tmp_path, capsys, monkeypatch):
    """As root a chmod does not keep the reader out, so the permission is taken away
    where the reader asks (os.access) and where it opens (PermissionError)."""
    path = tmp_path / "run.h5"
    assert run_cli(capsys, "run", "--in-process", "--quiet", "--out", str(path),
                   *TINY_RUN)[0] == 0
    monkeypatch.setattr(os, "access", lambda where, mode, **_: os.fspath(where) != str(path))
    for argv in (["info", str(path)], ["run", "--in-process", "--resume", str(path)]):
        code, _, err = run_cli(capsys, *argv)
        assert code == cli.EXIT_BAD_INPUT
        line = _one_line(err)
        assert "no permission to read it" in line
        assert "try again" not in line and "damaged" not in line


def test_a_study_does_not_replace_a_finished_run_of_another_scene(tmp_path):
    tiny = tuple(item for item in TINY_RUN if item != "--set")
    runs = tmp_path / "runs"
    first = run_cases([Case("a", overrides=tiny)], runs, workers=1, log=lambda _: None)
    stored = first["a"].read_bytes()
    other = Case("a", overrides=(*tiny, "structure.stiffness=2.0"))
    with pytest.raises(ValueError, match=rf"{runs / 'a.h5'} holds a finished run of another "
                       r"scene .* pass --overwrite to replace it"):
        run_cases([other], runs, workers=1, log=lambda _: None)
    assert first["a"].read_bytes() == stored
    run_cases([other], runs, workers=1, log=lambda _: None, overwrite=True)
    assert read_results(first["a"]).scene["structure"]["stiffness"] == 2.0

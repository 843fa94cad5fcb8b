"""HDF5 results: layout, incremental writing, field selection, checkpoints, read-back.

Fed by a fake run (plain dicts shaped like the time loop's), so these tests depend on
no other part of the coordinator.
"""

import subprocess
import sys
import textwrap
import threading
import time
from types import SimpleNamespace

import h5py
import numpy as np
import pytest

from coordinator.analysis.report import describe
from coordinator.run.results import (
    ALWAYS_RECORDED,
    SELECTABLE_FIELDS,
    ResultWriter,
    read_results,
    recorded_fields,
    software_version,
)
from coordinator.run.summary import RunSummary

N_NODES = 9
END_POINTS = 5  # two interface segments per element: dofs live on the end points
SCENE_TEXT = textwrap.dedent(
    """\
    [run]
    t_end = 1.0
    dt = 0.25

    [geometry]
    kind = "arc"
    elements = 8

    [structure]
    model = "string"

    [fluid]
    model = "uniform"

    [output]
    checkpoint_every = 2
    """
)




def fake_scene(fields=None, checkpoint_every=2):
    output = {"checkpoint_every": checkpoint_every}
    if fields is not None:
        output["fields"] = fields
    return SimpleNamespace(text=SCENE_TEXT, sections={"output": output})


def fake_initial():
    s = np.linspace(0.0, 1.0, N_NODES)
    X = np.column_stack([np.cos(3 * s), np.sin(3 * s)])
    dofs = np.column_stack([X, -3 * X[:, 1], 3 * X[:, 0]])[::2]
    return {
        "X": X,
        "U": np.zeros_like(X),
        "s": s,
        "dofs": dofs,
        "hinges": X[[0, -1]],
        "volume": 2.5,
    }


def fake_step(index):
    """Step ``index`` with every value a distinct function of it, to check rows."""
    base = np.arange(N_NODES * 2, dtype=float).reshape(N_NODES, 2)
    return {
        "step": index,
        "time": 0.25 * index,
        "dt": 0.25,
        "X": base + index,
        "U": base - index,
        "traction": base * index,
        "pressure": 0.1 * index,
        "volume": 2.5 + 0.01 * index,
        "target_volume": 2.5 + 0.0101 * index,
        "coupling_iterations": index + 1,
        "newton_iterations": 3 * index,
        "residual": 1e-7 * index,
        "rejected": index % 2,
        "wall_time": 0.001 * index,
        "dofs": np.arange(END_POINTS * 4, dtype=float).reshape(END_POINTS, 4) + index,
        "flux_mismatch": float("nan"),
        "flux": 0.01 * index,
        "panel_flux": np.arange(N_NODES - 1, dtype=float) + index,
        "error_shape": 1e-6 * index,
        "error_pressure": 2e-6 * index,
    }


def write_run(path, steps=4, fields=None, summary=True):
    writer = ResultWriter(path, fake_scene(fields))
    writer.record_initial(fake_initial(), {"can_get_set_state": True, "n_nodes": N_NODES})
    for index in range(1, steps + 1):
        writer.record_step(fake_step(index))
        if index % 2 == 0:  # fake_scene's checkpoint_every
            writer.record_checkpoint(
                index, 0.25 * index, {"structure": bytes([index, 0, 255]) * 5}
            )
    if summary:
        writer.close(
            RunSummary("ok", "", steps, 2, 2.5, 0.01, 0.25 * steps, 2.54, 2.5404)
        )
    return writer


def test_layout_shapes_and_values_of_a_finished_run(tmp_path):
    path = tmp_path / "run.h5"
    write_run(path, steps=4)
    with h5py.File(path, "r") as h5:
        assert set(h5) == {"initial", "steps", "checkpoints", "rejections", "restarts",
                           "warnings", "adaptations"}
        assert set(h5["steps"]) == set(ALWAYS_RECORDED) | set(SELECTABLE_FIELDS)
        for name, (dtype, shape) in SELECTABLE_FIELDS.items():
            row = tuple({"n": N_NODES, "p": N_NODES - 1, "m": END_POINTS}.get(axis, axis)
                        for axis in shape)
            assert h5["steps"][name].shape == (4, *row), name
            assert h5["steps"][name].maxshape == (None, *row), name
            assert h5["steps"][name].dtype == np.dtype(dtype), name
        assert h5["initial/X"].shape == (N_NODES, 2)
        assert h5["initial/dofs"].shape == (END_POINTS, 4)
        assert h5["initial/hinges"].shape == (2, 2)
        assert h5.attrs["status"] == "ok"
    results = read_results(path)
    np.testing.assert_array_equal(results.steps["step"], [1, 2, 3, 4])
    np.testing.assert_array_equal(results.steps["X"][2], fake_step(3)["X"])
    np.testing.assert_array_equal(results.steps["dofs"][3], fake_step(4)["dofs"])
    np.testing.assert_array_equal(results.steps["rejected"], [1, 0, 1, 0])
    np.testing.assert_array_equal(results.initial["X"], fake_initial()["X"])
    assert results.initial["volume"] == 2.5
    assert np.isnan(results.steps["flux_mismatch"]).all()
    assert results.attrs["steps"] == 4
    assert results.attrs["mean_coupling_iterations"] == 2.5


def test_scene_text_version_and_summary_attributes(tmp_path):
    path = tmp_path / "run.h5"
    write_run(path)
    results = read_results(path)
    assert results.scene_text == SCENE_TEXT
    assert results.scene["geometry"] == {"kind": "arc", "elements": 8}
    assert results.attrs["software_version"] == software_version() != ""
    assert results.attrs["layout_version"] == 1
    assert results.attrs["created"].endswith("+00:00")
    assert results.status == "ok"
    assert results.attrs["final_time"] == 1.0


def test_field_selection_keeps_step_time_dt(tmp_path):
    path = tmp_path / "run.h5"
    write_run(path, fields=["volume", "pressure"])
    results = read_results(path)
    assert set(results.steps) == {"step", "time", "dt", "volume", "pressure"}
    assert results.attrs["fields"] == ["step", "time", "dt", "pressure", "volume"]
    np.testing.assert_allclose(results.steps["volume"], 2.5 + 0.01 * np.arange(1, 5))


def test_unknown_field_names_the_key():
    with pytest.raises(ValueError, match=r"output\.fields: unknown field 'preasure'"):
        recorded_fields(["volume", "preasure"])
    assert recorded_fields(None) == ALWAYS_RECORDED + tuple(SELECTABLE_FIELDS)
    with pytest.raises(ValueError, match="unknown field 'all'"):
        recorded_fields(["all"])  # the scene schema rejects it too
    with pytest.raises(ValueError, match="must be a list of field names"):
        recorded_fields("volume")


def test_checkpoints_round_trip_bytes(tmp_path):
    path = tmp_path / "run.h5"
    write_run(path, steps=5)
    results = read_results(path)
    assert list(results.checkpoints) == [2, 4]
    assert results.checkpoints[4]["time"] == 1.0
    assert results.checkpoints[2]["states"] == {"structure": bytes([2, 0, 255]) * 5}


def test_a_checkpoint_recorded_again_replaces_the_earlier_one(tmp_path):
    writer = ResultWriter(tmp_path / "run.h5", fake_scene())
    writer.record_initial(fake_initial(), {})
    writer.record_checkpoint(2, 0.5, {"structure": b"old", "fluid": b""})
    writer.record_checkpoint(2, 0.5, {"structure": b"new"})
    writer.close(None)
    results = read_results(tmp_path / "run.h5")
    assert results.checkpoints[2]["states"] == {"structure": b"new"}


def test_a_checkpoint_cut_off_while_written_leaves_a_readable_file(tmp_path):
    """SIGTERM or Ctrl-C land between any two writes: a checkpoint interrupted after some
    of its states leaves a file that reads, without that checkpoint (the earlier ones
    stay), and a checkpoint written afterwards for the same step replaces the partial one."""

    class Interrupted:
        def __bytes__(self):
            raise KeyboardInterrupt

    writer = ResultWriter(tmp_path / "run.h5", fake_scene())
    writer.record_initial(fake_initial(), {})
    writer.record_checkpoint(2, 0.5, {"structure": b"two", "fluid": b"2"})
    with pytest.raises(KeyboardInterrupt):
        writer.record_checkpoint(4, 1.0, {"structure": b"four", "fluid": Interrupted()})
    writer.fail("interrupted")
    results = read_results(tmp_path / "run.h5")
    assert list(results.checkpoints) == [2]
    assert results.checkpoints[2]["states"] == {"structure": b"two", "fluid": b"2"}
    with h5py.File(tmp_path / "run.h5", "r+") as h5:  # the partial group is there
        assert list(h5["checkpoints"]) == ["2", "partial-4"]
    writer = ResultWriter(tmp_path / "again.h5", fake_scene())
    writer.record_initial(fake_initial(), {})
    with pytest.raises(KeyboardInterrupt):
        writer.record_checkpoint(4, 1.0, {"structure": b"four", "fluid": Interrupted()})
    writer.record_checkpoint(4, 1.0, {"structure": b"four", "fluid": b"4"})
    writer.close(None)
    assert read_results(tmp_path / "again.h5").checkpoints[4]["states"]["fluid"] == b"4"


def test_steps_are_written_in_blocks_bounded_in_time_and_count(tmp_path):
    path = tmp_path / "run.h5"
    writer = ResultWriter(path, fake_scene(), flush_seconds=3600.0)
    writer.record_initial(fake_initial(), {})
    for index in range(1, 4):
        writer.record_step(fake_step(index))
    assert read_results(path).n_steps == 0  # buffered: within the time bound
    writer.flush()
    assert read_results(path).n_steps == 3
    for index in range(4, 4 + 64):
        writer.record_step(fake_step(index))
    assert read_results(path).n_steps == 3 + 64  # a full chunk is written at once
    writer.record_step(fake_step(68))
    writer.close(None)
    results = read_results(path)
    assert results.n_steps == 68
    np.testing.assert_array_equal(results.steps["step"], np.arange(1, 69))


def test_file_is_readable_while_the_run_writes_it(tmp_path):
    path = tmp_path / "run.h5"
    writer = ResultWriter(path, fake_scene(), flush_seconds=0.0)
    writer.record_initial(fake_initial(), {})
    for index in (1, 2, 3):
        writer.record_step(fake_step(index))
        mid_run = read_results(path)
        assert mid_run.n_steps == index
        assert mid_run.status == "running"
        assert "still going, or was cut off" in describe(mid_run)
        np.testing.assert_array_equal(mid_run.steps["U"][-1], fake_step(index)["U"])
    writer.close(None)
    assert read_results(path).status == "failed"


def test_reads_while_another_process_writes_are_retried(tmp_path):
    """A reader catching the writer mid-flush retries; it never sees a raw h5py error."""
    path = tmp_path / "run.h5"
    ready = tmp_path / "ready"
    script = textwrap.dedent(
        f"""
        import time
        from pathlib import Path
        from types import SimpleNamespace
        import numpy as np
        from coordinator.run.results import ResultWriter
        n = 257
        X = np.arange(n * 2, dtype=float).reshape(n, 2)
        scene = SimpleNamespace(text="", sections={{"output": {{"checkpoint_every": 0}}}})
        writer = ResultWriter({str(path)!r}, scene, flush_seconds=0.0)
        writer.record_initial({{"X": X, "volume": 1.0}}, {{}})
        Path({str(ready)!r}).touch()
        end = time.monotonic() + 2.5
        index = 0
        while time.monotonic() < end:
            index += 1
            writer.record_step(dict(
                step=index, time=0.25 * index, dt=0.25, X=X + index, U=X, traction=X,
                pressure=0.0, volume=1.0, target_volume=1.0, coupling_iterations=1,
                newton_iterations=1, residual=0.0, rejected=0, wall_time=0.0,
                dofs=np.zeros((n, 4)), flux_mismatch=0.0, flux=0.0,
                panel_flux=np.zeros(n - 1), error_shape=0.0, error_pressure=0.0))
            if index % 20 == 0:
                writer.record_checkpoint(index, 0.25 * index, {{"structure": b"s" * 1000}})
        writer.close(None)
        """
    )
    writer = subprocess.Popen([sys.executable, "-c", script])
    try:
        deadline = time.monotonic() + 60
        while not ready.exists():
            assert writer.poll() is None and time.monotonic() < deadline
            time.sleep(0.01)
        running_reads, inconsistent = 0, 0
        while writer.poll() is None and time.monotonic() < deadline:
            try:
                results = read_results(path)
            except ValueError as error:  # every retry caught a flush: named, not raw
                assert "is being written and could not be read consistently" in str(error)
                inconsistent += 1
                continue
            running_reads += results.status == "running"
            assert results.n_steps == 0 or results.steps["step"][-1] == results.n_steps
        assert writer.wait(timeout=60) == 0
    finally:
        if writer.poll() is None:
            writer.kill()
            writer.wait()
    assert running_reads > 0 and inconsistent <= running_reads // 10
    assert read_results(path).status == "failed"


@pytest.mark.parametrize("group", ["initial", "steps", "checkpoints"])
def test_a_read_that_fails_midway_leaves_h5pys_lock_free(tmp_path, monkeypatch, group):
    """A read caught by an error halfway through a group (as when it catches the writer
    mid-flush) must not leave h5py's global lock held while the error lives: h5py's
    items() iterator holds it from one member to the next, and a garbage collection on
    another thread that frees an h5py object then waits for it forever (a test session
    hung so, in the parallel scheme's fluid thread)."""
    import h5py._objects

    import coordinator.run.results.reader

    path = tmp_path / "run.h5"
    write_run(path)
    monkeypatch.setattr(coordinator.run.results.reader, "READ_ATTEMPTS", 1)
    read = h5py.Dataset.__getitem__
    seen = []

    def failing_in_the_group(self, key):
        if self.parent.name.startswith(f"/{group}"):
            seen.append(self.name)
            if len(seen) == 2:  # the second member: the iteration is halfway
                raise OSError("caught mid-flush (simulated)")
        return read(self, key)

    monkeypatch.setattr(h5py.Dataset, "__getitem__", failing_in_the_group)
    with pytest.raises(ValueError, match="simulated") as failure:
        read_results(path)
    assert len(seen) == 2 and failure.value.__cause__ is not None  # the error lives on
    free = []

    def try_the_lock() -> None:
        free.append(h5py._objects.phil.acquire(False))
        if free[0]:
            h5py._objects.phil.release()

    other = threading.Thread(target=try_the_lock)
    other.start()
    other.join(10.0)
    assert free == [True]


def test_a_killed_writer_leaves_a_readable_file_with_every_step(tmp_path):
    path = tmp_path / "run.h5"
    # The writing process dies without closing the file (no finally, no atexit).
    script = textwrap.dedent(
        f"""
        import os
        from types import SimpleNamespace
        import numpy as np
        from coordinator.run.results import ResultWriter
        X = np.arange({N_NODES} * 2, dtype=float).reshape({N_NODES}, 2)
        writer = ResultWriter({str(path)!r}, SimpleNamespace(text="", sections={{}}))
        writer.record_initial({{"X": X, "volume": 1.0}}, {{}})
        for index in range(1, 8):
            step = dict(step=index, time=0.25 * index, dt=0.25, X=X + index, U=X,
                        traction=X, pressure=0.0, volume=1.0, target_volume=1.0,
                        coupling_iterations=1, newton_iterations=1, residual=0.0,
                        rejected=0, wall_time=0.0, dofs=np.zeros(({N_NODES}, 4)),
                        flux_mismatch=0.0, flux=0.0, panel_flux=np.zeros({N_NODES} - 1),
                        error_shape=0.0, error_pressure=0.0)
            writer.record_step(step)
        writer.record_checkpoint(7, 1.75, {{"structure": b"state"}})
        os._exit(3)
        """
    )
    completed = subprocess.run([sys.executable, "-c", script], timeout=60)
    assert completed.returncode == 3
    results = read_results(path)
    assert results.status == "running"
    assert results.n_steps == 7
    np.testing.assert_array_equal(results.steps["X"][-1], fake_step(0)["X"] + 7)
    assert results.checkpoints[7]["states"]["structure"] == b"state"


def test_failed_run_records_status_and_message(tmp_path):
    path = tmp_path / "run.h5"
    writer = ResultWriter(path, fake_scene())
    writer.record_initial(fake_initial(), {})
    writer.record_step(fake_step(1))
    writer.fail("structure node died")
    writer.close(None)  # idempotent after fail
    results = read_results(path)
    assert results.status == "failed"
    assert results.attrs["message"] == "structure node died"
    assert results.n_steps == 1


def test_context_manager_marks_an_exception_as_failure(tmp_path):
    path = tmp_path / "run.h5"
    with pytest.raises(RuntimeError), ResultWriter(path, fake_scene()) as writer:
        writer.record_initial(fake_initial(), {})
        raise RuntimeError("boom")
    assert read_results(path).attrs["message"] == "RuntimeError: boom"


def test_wrong_shapes_and_missing_fields_are_rejected(tmp_path):
    writer = ResultWriter(tmp_path / "run.h5", fake_scene())
    with pytest.raises(ValueError, match="before record_initial"):
        writer.record_step(fake_step(1))
    writer.record_initial(fake_initial(), {})
    bad = fake_step(1)
    bad["X"] = bad["X"][:-1]
    with pytest.raises(ValueError, match=r"field 'X': expected shape \(9, 2\), got \(8, 2\)"):
        writer.record_step(bad)
    incomplete = fake_step(1)
    del incomplete["residual"]
    with pytest.raises(ValueError, match="missing field 'residual'"):
        writer.record_step(incomplete)
    writer.close(None)


def test_checkpoint_every_is_the_scenes(tmp_path):
    for every in (0, 3):
        writer = ResultWriter(tmp_path / f"every{every}.h5", fake_scene(checkpoint_every=every))
        assert writer.checkpoint_every == every
        writer.close(None)
        assert read_results(tmp_path / f"every{every}.h5").attrs["checkpoint_every"] == every
    with pytest.raises(TypeError):
        ResultWriter(tmp_path / "x.h5", fake_scene(), checkpoint_every=5)


def test_read_results_rejects_other_files(tmp_path):
    with pytest.raises(ValueError, match="no such file"):
        read_results(tmp_path / "missing.h5")
    (tmp_path / "text.h5").write_text("not hdf5")
    with pytest.raises(ValueError, match="not a readable HDF5 file"):
        read_results(tmp_path / "text.h5")
    with h5py.File(tmp_path / "other.h5", "w") as h5:
        h5["x"] = 1
    with pytest.raises(ValueError, match="not an inflatables results file"):
        read_results(tmp_path / "other.h5")


def test_a_bad_stored_scene_is_a_value_error_naming_the_file(tmp_path):
    path = _finished_run(tmp_path)
    with h5py.File(path, "a") as h5:
        h5.attrs["scene"] = '[run]\noutput = "a\nb.h5"\n'  # a raw newline: bad TOML
    with pytest.raises(ValueError, match=f"results file {path}: the stored scene text"):
        read_results(path)


def test_describe_summarises_the_run(tmp_path):
    path = tmp_path / "run.h5"
    write_run(path, steps=4)
    text = describe(read_results(path))
    assert "status:    ok" in text
    assert "steps:     4 committed, t = 0.25 .. 1" in text
    assert "rejected:  2 step attempts" in text
    # the summary's mean (2.5), not the mean of /steps (3.5)
    assert "coupling:  2.5 iterations per step (max 5)" in text
    assert "checkpoints: 2, 4" in text


def test_describe_counts_the_rejections_of_the_summary_and_says_one_iteration(tmp_path):
    path = tmp_path / "run.h5"
    writer = write_run(path, steps=2, summary=False)
    rejections = [{"time": 0.75, "dt": 0.25 / 2**k, "reason": "structure discard"}
                  for k in range(5)]  # the last step failed for good: in no /steps row
    writer.close(RunSummary("failed", "gave up", 2, 6, 1.0, 0.1, 0.5, 2.52, 2.5202,
                            rejections))
    text = describe(read_results(path))
    assert "rejected:  6 step attempts" in text
    assert "coupling:  1 iteration per step (max 3)" in text
    cut_off = tmp_path / "cut.h5"
    writer = ResultWriter(cut_off, fake_scene(), flush_seconds=0.0)
    writer.record_initial(fake_initial(), {})
    writer.record_step(fake_step(1))  # rejected = 1, no summary yet
    text = describe(read_results(cut_off))
    assert "rejected:  1 step attempt\n" in text
    writer.close(None)



def test_selectable_fields_are_the_scene_output_fields():
    from coordinator.run.scene import OUTPUT_FIELDS

    assert tuple(SELECTABLE_FIELDS) == OUTPUT_FIELDS


def test_rejections_are_stored_as_a_table_of_any_length(tmp_path):
    path = tmp_path / "run.h5"
    writer = write_run(path, summary=False)
    reason = "structure discard: Newton iteration cap reached " * 10
    rejections = [{"time": 0.25 * k, "dt": 0.5 ** k, "reason": f"{k}: {reason}"}
                  for k in range(400)]  # ~200 KB of text: more than an attribute holds
    writer.close(RunSummary("failed", "gave up", 4, 400, 1.0, 0.1, 1.0, 2.5, 2.6,
                             rejections))
    results = read_results(path)
    assert results.rejections == rejections
    assert "rejections" not in results.attrs
    assert "last rejection of 400: t = 99.75, dt = " in describe(results)
    assert read_results(_finished_run(tmp_path)).rejections == []


def _finished_run(tmp_path):
    path = tmp_path / "ok.h5"
    write_run(path)
    return path

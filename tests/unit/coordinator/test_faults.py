"""Faults (issue 9): run-id races, stale sockets of dead runs, bad endpoints, bad messages.

Every test uses fresh run ids, so two test runs may go at once; each checks that no
process and no socket, ``.lock`` or claim file of its runs is left behind.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import msgpack
import numpy as np
import pytest
from process_table import processes_of
from test_cli import TINY_RUN

from coordinator import cli
from coordinator.run.claims import claim_path, claim_run, socket_path
from coordinator.run.launcher import launch_nodes
from coordinator.run.results import read_results
from inflatables.wire.codec import PROTOCOL_VERSION, RemoteError, RemoteValueError, encode

ROOT = Path(__file__).resolve().parents[3]
CLI = [sys.executable, "-m", "coordinator.cli"]


def fresh(prefix: str) -> str:
    return f"{prefix}{uuid.uuid4().hex[:10]}"


def run_files(run_id: str) -> list[Path]:
    sock = socket_path(run_id)
    return [sock, Path(f"{sock}.lock"), claim_path(run_id)]


def assert_nothing_left(run_id: str, wait: float = 60.0) -> None:
    """No process, socket, .lock or claim file of ``run_id`` left; ``wait`` seconds for the
    processes to go only guards against a hang (the waiting ends when they are gone)."""
    deadline = time.monotonic() + wait
    while processes_of(run_id) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert processes_of(run_id) == [], f"processes of run {run_id} left behind"
    assert [path for path in run_files(run_id) if path.exists()] == []


def _steps_written(out: Path) -> int:
    """Steps a run has committed to ``out`` so far (0 before the file is readable)."""
    try:
        return read_results(out).n_steps if out.exists() else 0
    except ValueError:  # created but not yet initialised
        return 0


def start_run(run_id: str, out: Path, *more: str) -> subprocess.Popen:
    return subprocess.Popen(
        [*CLI, "run", "--quiet", "--run-id", run_id, "--out", str(out), *TINY_RUN, *more],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def kill_all(*runs: subprocess.Popen) -> None:
    for run in runs:
        if run.poll() is None:
            run.kill()
        run.wait()


# --------------------------------------------------------------------------- run-id race


def race(tmp_path: Path, rounds: int) -> None:
    for round_ in range(rounds):
        run_id = fresh("race")
        outs = [tmp_path / f"{run_id}-{k}.h5" for k in (0, 1)]
        runs = [start_run(run_id, out) for out in outs]  # both at the same instant
        try:
            results = [run.communicate(timeout=60) for run in runs]
        finally:
            kill_all(*runs)
        codes = [run.returncode for run in runs]
        assert sorted(codes) == [cli.EXIT_OK, cli.EXIT_BAD_INPUT], (round_, codes, results)
        winner, loser = (0, 1) if codes[0] == cli.EXIT_OK else (1, 0)
        err = results[loser][1]
        assert "in use" in err and len(err.strip().splitlines()) == 1, err
        assert outs[winner].exists() and not outs[loser].exists()
        assert_nothing_left(run_id)


@pytest.mark.integration
def test_two_runs_with_one_run_id_at_once_one_starts_the_other_is_refused(tmp_path):
    """20 rounds (about 1.1 s each, 22 s in all; 39 s when two test runs go at once):
    exactly one exits 0, the other 2 with "in use" and no results file, and the loser
    removes nothing of the winner's (the winner's run ends normally)."""
    race(tmp_path, 20)


# --------------------------------------------------------------------------- kill -9


@pytest.mark.integration
def test_a_run_id_left_by_a_kill_9_coordinator_can_be_used_again(tmp_path):
    """SIGKILL a coordinator mid-run: its node exits within 2 s by itself, its socket,
    .lock and claim file stay (stale), and a new run with the same id starts and ends."""
    run_id = fresh("kill9")
    first_out = tmp_path / "first.h5"
    first = start_run(run_id, first_out, "--set", "run.t_end=1e6")
    try:
        # the nodes are serving once the results file holds a step (the deadline only
        # guards against hanging)
        deadline = time.monotonic() + 120
        while not (socket_path(run_id).exists() and len(processes_of(run_id)) >= 2
                   and _steps_written(first_out) > 0):
            assert first.poll() is None, first.communicate()
            assert time.monotonic() < deadline, "the run did not start"
            time.sleep(0.05)
        nodes = [pid for pid in processes_of(run_id) if pid != first.pid]
        assert nodes
        first.send_signal(signal.SIGKILL)
        first.wait()
        # The node leaving by itself is the event waited for (measured: 0.08-0.24 s after
        # the kill on the idle machine, once 2.01 s under load); the deadline only guards
        # against a node that never leaves, it times nothing
        deadline = time.monotonic() + 120.0
        while any(pid in processes_of(run_id) for pid in nodes):
            assert time.monotonic() < deadline, "the node outlived its coordinator"
            time.sleep(0.02)
    finally:
        kill_all(first)
    assert all(path.exists() for path in run_files(run_id))  # stale, not removed by anyone
    second = start_run(run_id, tmp_path / "second.h5")
    try:
        out, err = second.communicate(timeout=60)
    finally:
        kill_all(second)
    assert second.returncode == cli.EXIT_OK, err
    assert "ok: " in out
    assert_nothing_left(run_id)


def test_a_live_claim_is_in_use_and_a_released_one_is_free():
    run_id = fresh("claim")
    with claim_run(run_id) as claim:
        assert claim.held and claim_path(run_id).read_text().strip() == str(os.getpid())
        with pytest.raises(FileExistsError, match=f"in use by process {os.getpid()}"):
            claim_run(run_id)
    assert not claim_path(run_id).exists()
    claim_run(run_id).release()
    assert_nothing_left(run_id)


def test_a_socket_listened_on_without_a_claim_is_in_use():
    """A live listener on the run's socket (e.g. an older coordinator) is not removed."""
    from inflatables.wire.session import open_session

    run_id = fresh("listened")
    session = open_session(listen=[f"unixsock-stream/{socket_path(run_id)}"])
    try:
        with pytest.raises(FileExistsError, match="a live process listens on"):
            claim_run(run_id)
        assert socket_path(run_id).exists()
    finally:
        session.close()
    assert_nothing_left(run_id)


# --------------------------------------------------------------------------- command lines


def _port_in_use():
    """A tcp port bound and listened on by this test (closed by the caller)."""
    held = socket.socket()
    held.bind(("127.0.0.1", 0))
    held.listen()
    return held, f"tcp/127.0.0.1:{held.getsockname()[1]}"


@pytest.mark.parametrize(
    "case",
    ["invalid-port", "unknown-protocol", "not-an-address", "port-in-use", "run-id-too-long",
     "run-id-in-use"],
)
def test_bad_command_lines_exit_2_with_one_line_and_no_results_file(capsys, tmp_path, case):
    run_id = fresh("badline")
    held = claim = None
    if case == "port-in-use":
        held, endpoint = _port_in_use()
    argv = {
        "invalid-port": ["--listen", "tcp/127.0.0.1:99999"],
        "unknown-protocol": ["--listen", "foo/bar"],
        "not-an-address": ["--listen", "tcp/nonsense"],
        "port-in-use": ["--listen", endpoint] if held else [],
        "run-id-too-long": ["--run-id", "x" * 120],
        "run-id-in-use": ["--run-id", run_id],
    }[case]
    expected = {
        "invalid-port": "invalid port value",
        "unknown-protocol": "foo",
        "not-an-address": "invalid socket address",
        "port-in-use": "Address already in use",
        "run-id-too-long": "too long",
        "run-id-in-use": "in use",
    }[case]
    if case == "run-id-in-use":
        claim = claim_run(run_id)  # a live run of this id (this process)
    out = tmp_path / "run.h5"
    try:
        code = cli.main(["run", "--quiet", "--out", str(out), *TINY_RUN, *argv])
    finally:
        if held is not None:
            held.close()
        if claim is not None:
            claim.release()
    captured = capsys.readouterr()
    assert code == cli.EXIT_BAD_INPUT, captured
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("inflatables: error: "), captured.err
    assert expected in lines[0]
    assert "/site-packages/" not in lines[0] and ".py" not in lines[0]
    assert ".rs:" not in lines[0] and "Traceback" not in lines[0]
    assert not out.exists()
    assert_nothing_left(run_id)


@pytest.mark.integration
def test_a_node_without_a_coordinator_says_what_it_waits_for(tmp_path):
    run_id = fresh("waiting")
    endpoint = f"unixsock-stream/{socket_path(run_id)}"
    node = subprocess.Popen(
        [*CLI, "node", "structure", "--run-id", run_id, "--connect", endpoint],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(node.stderr), daemon=True)
    reader.start()
    try:
        # the first line is the event waited for; the deadline guards against hanging only
        deadline = time.monotonic() + 120.0
        while not lines and time.monotonic() < deadline and node.poll() is None:
            time.sleep(0.02)
        assert lines, "nothing on stderr"
        assert node.poll() is None  # still waiting
    finally:
        node.send_signal(signal.SIGTERM)
        node.wait(10)
        reader.join(5)
    first = lines[0]
    assert f"structure node, run {run_id}: waiting for the coordinator" in first
    assert f"inflatables/{run_id}/coordinator/alive" in first and endpoint in first
    assert_nothing_left(run_id)


@pytest.mark.integration
def test_a_node_without_any_endpoint_is_a_command_line_error():
    node = subprocess.run(
        [*CLI, "node", "structure", "--run-id", fresh("noendpoint")],
        cwd=ROOT, capture_output=True, text=True, timeout=30,
    )
    assert node.returncode == 2
    assert "nothing can reach this node" in node.stderr


# --------------------------------------------------------------------------- bad messages

STRUCTURE = {"geometry": {"kind": "pancake", "elements": 16, "w": 3.0, "grading": 0.0,
                          "hinge_refinement": 0}, "structure": {}}
N = 17  # interface nodes of STRUCTURE
GOOD = {"traction": np.zeros((N, 2)), "target_volume": 3.0}


def _step(inputs=GOOD, t=0.0, dt=0.1, **extra) -> bytes:
    return encode({"version": PROTOCOL_VERSION, "args": {"t": t, "dt": dt, "inputs": inputs},
                   **extra})


BAD_MESSAGES = {
    "garbage": (b"\xc1 not msgpack", "MalformedMessage", "malformed message"),
    "empty": (b"", "MalformedMessage", "malformed message"),
    "wrong-version": (encode({"version": 99, "args": {}}), "VersionMismatch", "version 99"),
    "no-version": (encode({"args": {}}), "VersionMismatch", "version None"),
    "another-run-id": (_step(run_id="another"), "WrongRun", "for run 'another'"),
    "missing-argument": (encode({"version": PROTOCOL_VERSION, "args": {"t": 0.0}}),
                         "BadArguments", "do_step takes the arguments"),
    "non-string-argument-name": (
        encode({"version": PROTOCOL_VERSION, "args": {1: 0.0, "dt": 0.1, "inputs": GOOD}}),
        "BadArguments", "got ['1', 'dt', 'inputs']"),
    "missing-input": (_step({"traction": GOOD["traction"]}), "ValueError",
                      "missing key 'target_volume'"),
    "wrong-shape": (_step({**GOOD, "traction": np.zeros((N + 1, 2))}), "ValueError",
                    f"expected shape ({N}, 2), got ({N + 1}, 2)"),
    "complex-dtype": (_step({**GOOD, "traction": np.zeros((N, 2), complex)}), "ValueError",
                      "dtype complex128"),
    "bool-dtype": (_step({**GOOD, "traction": np.zeros((N, 2), bool)}), "ValueError",
                   "dtype bool"),
    "string-array": (_step({**GOOD, "traction": [["a", "b"]] * N}), "ValueError", "dtype <U1"),
    "nan-traction": (_step({**GOOD, "traction": np.full((N, 2), np.nan)}), "ValueError",
                     "non-finite"),
    "nan-time": (_step(t=float("nan")), "ValueError", "t = nan"),
    "nan-step": (_step(dt=float("nan")), "ValueError", "dt = nan"),
    "array-bytes-short": (
        msgpack.packb({"version": PROTOCOL_VERSION, "args": {"t0": 0.0}, "x": {
            "__ndarray__": True, "dtype": "<f8", "shape": [N, 2], "bytes": b"123"}},
            use_bin_type=True),
        "MalformedMessage", "3 bytes do not hold shape"),
    "object-dtype": (
        msgpack.packb({"version": PROTOCOL_VERSION, "args": {"t0": 0.0}, "x": {
            "__ndarray__": True, "dtype": "|O", "shape": [1], "bytes": b"12345678"}},
            use_bin_type=True),
        "MalformedMessage", "dtype object is not allowed"),
}


@pytest.fixture(scope="module")
def structure_node():
    """One real structure node process (`python -m structure_node.node`), instantiated."""
    run_id = fresh("badmsg")
    with launch_nodes(run_id, ["structure"]) as nodes:
        proxy = nodes["structure"]
        assert proxy.instantiate(STRUCTURE)["n_nodes"] == N
        yield proxy
    assert_nothing_left(run_id)


@pytest.mark.integration
@pytest.mark.parametrize("case", list(BAD_MESSAGES))
def test_a_node_answers_a_malformed_request_with_an_error_and_keeps_serving(
    structure_node, case
):
    payload, error_type, match = BAD_MESSAGES[case]
    structure_node.initialize(0.0)
    with pytest.raises(RemoteError) as caught:
        structure_node.request("do_step", payload)
    assert caught.value.error_type == error_type
    assert match in caught.value.remote_message
    assert isinstance(caught.value, RemoteValueError) == (error_type == "ValueError")
    assert structure_node.alive
    structure_node.initialize(0.0)
    assert structure_node.do_step(0.0, 0.1, GOOD)["status"] == "ok"  # still serving

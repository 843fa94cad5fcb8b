"""Launcher and node processes: start, liveliness, dead and hung nodes, clean-up.

Every test starts real node processes serving the fake component of
``fake_node.py`` under its own fresh run id, so two test sessions can run at
once; after each test no process of its runs may be left (checked in /proc).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import fake_node
import numpy as np
import pytest
from process_table import processes_of

from coordinator.run.claims import claim_path, claim_run, new_run_id, socket_path
from coordinator.run.launcher import (
    NodeStartError,
    connect_endpoint,
    external_command,
    launch_nodes,
)
from inflatables.wire.codec import NodeDied, NodeTimeout
from inflatables.wire.keys import COORDINATOR, alive_key, call_key
from inflatables.wire.proxy import RemoteComponent, messages_sent
from inflatables.wire.session import open_session

FAKE = {"fake": fake_node.command()}

pytestmark = pytest.mark.integration
"""Every test here but the first starts real node processes."""


@pytest.fixture
def run_ids():
    """Fresh run ids for a test; afterwards none of them has a process or socket left."""
    made: list[str] = []

    def make() -> str:
        made.append(new_run_id())
        return made[-1]

    yield make
    for run_id in made:
        assert processes_of(run_id) == [], f"processes of run {run_id} left behind"
        assert not socket_path(run_id).exists()
        assert not Path(f"{socket_path(run_id)}.lock").exists()
        assert not claim_path(run_id).exists()


def test_run_ids_are_fresh_and_key_safe() -> None:
    ids = {new_run_id() for _ in range(100)}
    assert len(ids) == 100
    for run_id in ids:
        # 12 hex digits (new_run_id's docstring), accepted by the key check unchanged
        assert len(run_id) == 12 and int(run_id, 16) >= 0
        assert call_key(run_id, "fluid", "do_step") == f"inflatables/{run_id}/fluid/do_step"


def test_launch_serve_and_stop(run_ids) -> None:
    run_id = run_ids()
    with launch_nodes(run_id, ["fake"], commands=FAKE) as nodes:
        assert [p.name for p in nodes.processes] == ["fake"]
        assert nodes.endpoint == f"unixsock-stream/{socket_path(run_id)}"
        assert processes_of(run_id) == [nodes.processes[0].pid]
        caps = nodes["fake"].instantiate({"a": 1})
        assert caps["pid"] == nodes.processes[0].pid
        X = np.random.default_rng(3).random((17, 2))
        out = nodes["fake"].do_step(0.0, 0.44, {"X": X})
        assert out["echo"]["X"].tobytes() == X.tobytes()
        assert nodes.messages_sent() == {"fake": 2}
        nodes["fake"].terminate()
        # after terminate the node leaves on its own, with status 0
        assert nodes.processes[0].popen.wait(5.0) == 0


def test_a_node_stopped_while_it_leaves_leaves_cleanly(run_ids) -> None:
    """After ``terminate`` the node closes its session and exits; the launcher's SIGTERM
    arrives meanwhile (it signals every process still running). It must not interrupt
    the close: it did, and the node then ended with the Stop's traceback, status 1 and
    the interpreter's teardown (0.2 s the coordinator waited), in about half the runs.
    A signal after ``node_main`` has put the handlers back ends the process at once
    (status -SIGTERM), which is fine: it had nothing left to do."""
    for _ in range(6):
        with launch_nodes(run_ids(), ["fake"], commands=FAKE) as nodes:
            node = nodes.processes[0]
            nodes["fake"].terminate()
            node.popen.send_signal(signal.SIGTERM)
            assert node.popen.wait(5.0) in (0, -signal.SIGTERM), node.output_tail()
            assert "Traceback" not in node.output_tail()


def test_processes_are_stopped_after_an_exception(run_ids) -> None:
    run_id = run_ids()
    with pytest.raises(RuntimeError, match="failing run"):
        with launch_nodes(run_id, ["fake"], commands=FAKE) as nodes:
            pid = nodes.processes[0].pid
            raise RuntimeError("failing run")
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)


def test_meanwhile_runs_after_the_start_and_its_error_stops_the_nodes(run_ids) -> None:
    """``meanwhile`` is called once the node processes exist, before their tokens are
    awaited; an exception from it propagates and leaves no node running."""
    run_id = run_ids()
    started: list[int] = []

    def meanwhile() -> None:
        # The node's command line can read empty for a moment after Popen returns: the
        # kernel wakes the parent of a vfork once the child's new memory is in place, before
        # the loader has set the child's argument area (seen once in a CI run under load).
        deadline = time.monotonic() + 5.0
        while not started and time.monotonic() < deadline:
            started.extend(processes_of(run_id))
        raise RuntimeError("import failed")

    with pytest.raises(RuntimeError, match="import failed"):
        with launch_nodes(run_id, ["fake"], commands=FAKE, meanwhile=meanwhile):
            pytest.fail("the launch must not yield after meanwhile raised")
    assert len(started) == 1, started  # the node was running when meanwhile was called
    with pytest.raises(ProcessLookupError):
        os.kill(started[0], 0)


def test_cleanup_goes_on_when_stopping_the_nodes_raises(run_ids, monkeypatch) -> None:
    """A second Ctrl-C during the grace wait still closes everything and the socket."""
    from coordinator.run import launcher

    real_stop = launcher._stop

    def stop_then_interrupted(processes, grace):
        real_stop(processes, grace)  # the nodes are gone (as _stop's own finally ensures)
        raise KeyboardInterrupt

    monkeypatch.setattr(launcher, "_stop", stop_then_interrupted)
    closed: list[str] = []
    real_close = RemoteComponent.close

    def close(self):
        closed.append(self.name)
        real_close(self)

    monkeypatch.setattr(RemoteComponent, "close", close)
    run_id = run_ids()
    with pytest.raises(KeyboardInterrupt):
        with launch_nodes(run_id, ["fake"], commands=FAKE) as nodes:
            assert socket_path(run_id).exists()
            node = nodes.processes[0]
    assert closed == ["fake"]
    assert node.log.closed
    assert not socket_path(run_id).exists()  # the run_ids fixture checks the .lock too


def test_processes_are_stopped_after_keyboard_interrupt_in_a_hung_call(run_ids) -> None:
    """The interrupt ends the 30 s call (without it the call would return normally and
    ``pytest.raises`` fail) and the launcher stops both nodes (the fixture checks /proc)."""
    run_id = run_ids()
    with pytest.raises(KeyboardInterrupt):
        with launch_nodes(
            run_id,
            ["fake", "other"],
            commands={**FAKE, "other": fake_node.command("other")},
            grace=1.0,
        ) as nodes:
            assert len(nodes.processes) == 2
            # Ctrl-C, pressed again if needed: once, with two test sessions running at
            # once, a single SIGINT never surfaced (presumably consumed while the main
            # thread was inside zenoh's native get()); a user would press it again too
            presses = [threading.Timer(delay, os.kill, (os.getpid(), signal.SIGINT))
                       for delay in (0.3, 1.3, 2.3)]
            for press in presses:
                press.start()
            try:
                nodes["fake"].do_step(0.0, 1.0, {"sleep": 30.0})
            finally:
                for press in presses:
                    press.cancel()


def test_node_that_exits_early_is_reported_with_its_output(run_ids) -> None:
    run_id = run_ids()
    broken = [
        sys.executable,
        "-c",
        "import sys; sys.stderr.write('boom: no component'); sys.exit(3)",
    ]
    with pytest.raises(NodeStartError, match="exited with status 3") as caught:
        with launch_nodes(run_id, ["fake"], commands={"fake": broken}):
            pytest.fail("must not get here")
    assert "boom: no component" in str(caught.value)


def test_node_that_never_comes_alive_times_out(run_ids) -> None:
    run_id = run_ids()
    silent = [
        sys.executable,
        "-c",
        "import time; print('waiting', flush=True); time.sleep(60)",
        "--",
    ]
    with pytest.raises(NodeStartError, match=r"did not come alive within 0.5 s(.|\n)*waiting"):
        with launch_nodes(run_id, ["fake"], commands={"fake": silent}, timeout=0.5, grace=0.5):
            pytest.fail("must not get here")


def test_killed_node_raises_node_died_at_once(run_ids) -> None:
    run_id = run_ids()
    with launch_nodes(run_id, ["fake"], commands=FAKE, call_timeout=30.0) as nodes:
        fake = nodes["fake"]
        pid = nodes.processes[0].pid
        threading.Timer(0.3, os.kill, (pid, signal.SIGKILL)).start()
        # NodeDied, not the NodeTimeout the 30 s call timeout would give: the death is seen
        # through the liveliness token, not by waiting the call out
        with pytest.raises(NodeDied, match="liveliness token disappeared"):
            fake.do_step(0.0, 1.0, {"sleep": 20.0})
        sent = fake.messages_sent
        with pytest.raises(NodeDied, match="call initialize"):
            fake.initialize(0.0)
        assert fake.messages_sent == sent  # refused without sending (nothing to wait for)


def test_hung_node_times_out_and_is_still_stopped(run_ids) -> None:
    run_id = run_ids()
    with launch_nodes(run_id, ["fake"], commands=FAKE, call_timeout=0.5) as nodes:
        with pytest.raises(NodeTimeout, match="no answer within 0.5 s"):
            nodes["fake"].do_step(0.0, 1.0, {"sleep": 30.0})
    # SIGTERM interrupts the hung call and the node exits by itself with status 0; a node
    # that ignored it would be killed after the grace period (status -SIGKILL)
    assert nodes.processes[0].popen.returncode == 0


def test_node_leaves_when_the_coordinator_disappears(run_ids) -> None:
    run_id = run_ids()
    endpoint = f"unixsock-stream/{socket_path(run_id)}"
    session = open_session(listen=[endpoint])
    token = session.liveliness().declare_token(alive_key(run_id, COORDINATOR))
    node = subprocess.Popen([*FAKE["fake"], "--run-id", run_id, "--connect", endpoint])
    try:
        proxy = RemoteComponent(session, run_id, "fake")
        assert proxy.wait_alive(10.0)
        token.undeclare()
        assert node.wait(5.0) == 0
        proxy.close()
    finally:
        if node.poll() is None:
            node.kill()
            node.wait()
        session.close()
        for leftover in (socket_path(run_id), Path(f"{socket_path(run_id)}.lock")):
            leftover.unlink(missing_ok=True)


def test_runs_on_one_network_do_not_see_each_other(run_ids) -> None:
    """A node of run B on run A's socket answers only run B's calls, and vice versa."""
    run_a, run_b = run_ids(), run_ids()
    with launch_nodes(run_a, ["fake"], commands=FAKE) as nodes:
        intruder = subprocess.Popen([*FAKE["fake"], "--run-id", run_b, "--connect", nodes.endpoint])
        try:
            proxy_b = RemoteComponent(nodes.session, run_b, "fake", timeout=5.0)
            assert proxy_b.wait_alive(10.0)
            pid_a = nodes["fake"].instantiate({})["pid"]
            assert proxy_b.instantiate({})["pid"] == intruder.pid != pid_a
            for step in range(3):
                assert nodes["fake"].do_step(step, 1.0, {})["pid"] == pid_a
            assert proxy_b.do_step(0.0, 1.0, {})["count"] == 1
            assert nodes["fake"].do_step(3.0, 1.0, {})["count"] == 4
            assert messages_sent(run_a) == {"fake": 5}
            assert messages_sent(run_b) == {"fake": 2}
            proxy_b.close()
        finally:
            intruder.terminate()
            intruder.wait(5.0)


def test_two_concurrent_launches(run_ids) -> None:
    run_a, run_b = run_ids(), run_ids()
    with (
        launch_nodes(run_a, ["fake"], commands=FAKE) as a,
        launch_nodes(run_b, ["fake"], commands=FAKE) as b,
    ):
        assert a.endpoint != b.endpoint
        for step in range(3):
            a["fake"].do_step(step, 1.0, {})
        assert b["fake"].do_step(0.0, 1.0, {})["count"] == 1
        assert a["fake"].do_step(3.0, 1.0, {})["count"] == 4


def test_launch_argument_errors(run_ids) -> None:
    run_id = run_ids()
    with pytest.raises(ValueError, match="components must be a non-empty list"):
        with launch_nodes(run_id, []):
            pass
    with pytest.raises(ValueError, match="distinct"):
        with launch_nodes(run_id, ["fluid", "fluid"]):
            pass
    with pytest.raises(ValueError, match="run_id"):
        with launch_nodes("bad/id", ["fluid"]):
            pass
    with pytest.raises(ValueError, match="timeout must be > 0"):
        with launch_nodes(run_id, ["fluid"], timeout=0):
            pass


@pytest.mark.parametrize("module", ["structure_node.node", "fluid_node.node"])
def test_node_main_command_line(module: str) -> None:
    missing = subprocess.run([sys.executable, "-m", module], capture_output=True, text=True)
    assert missing.returncode == 2 and "--run-id" in missing.stderr
    bad = subprocess.run(
        [sys.executable, "-m", module, "--run-id", "a/b"], capture_output=True, text=True
    )
    assert bad.returncode == 2 and "letters, digits" in bad.stderr


def _clean_up_after(coordinator: subprocess.Popen, run_id: str) -> None:
    """Kill a test's coordinator process and what is left of its run; the dead run's
    socket, .lock and claim file are stale: the next claim removes them."""
    if coordinator.poll() is None:
        coordinator.kill()
    for pid in processes_of(run_id):
        os.kill(pid, signal.SIGKILL)
    claim_run(run_id).release()


def test_nodes_leave_when_the_coordinator_is_killed(run_ids) -> None:
    """A SIGKILLed coordinator runs no clean-up: its nodes must notice and leave."""
    run_id = run_ids()
    script = (
        "import sys, time; sys.path.insert(0, sys.argv[2]);"
        "import fake_node as f;"
        "from coordinator.run.launcher import launch_nodes\n"
        "with launch_nodes(sys.argv[1], ['fake'], commands={'fake': f.command()}) as n:\n"
        "    print(n.processes[0].pid, flush=True); time.sleep(60)\n"
    )
    here = str(Path(fake_node.__file__).parent)
    coordinator = subprocess.Popen(
        [sys.executable, "-c", script, run_id, here], stdout=subprocess.PIPE, text=True
    )
    try:
        node_pid = int(coordinator.stdout.readline())
        coordinator.kill()
        coordinator.wait()
        deadline = time.monotonic() + 120.0  # guards against hanging only
        while processes_of(run_id) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert node_pid not in processes_of(run_id) == []  # gone (or a zombie of init)
    finally:
        _clean_up_after(coordinator, run_id)


def test_a_node_leaves_a_coordinator_killed_before_the_node_saw_it(run_ids) -> None:
    """The coordinator is SIGKILLed while its node is still starting (a 2 s delay before
    the node's main): the node never sees the coordinator's liveliness token, so only the
    launcher's pid, handed to the node, tells it to leave; it does, at once."""
    run_id = run_ids()
    script = (
        "import sys; sys.path.insert(0, sys.argv[2]);"
        "import fake_node as f;"
        "from coordinator.run.launcher import launch_nodes\n"
        "with launch_nodes(sys.argv[1], ['fake'], commands={'fake': f.command()}):\n"
        "    pass\n"
    )
    here = str(Path(fake_node.__file__).parent)
    coordinator = subprocess.Popen([sys.executable, "-c", script, run_id, here],
                                   env={**os.environ, "FAKE_NODE_START_DELAY": "2"})
    try:
        deadline = time.monotonic() + 30.0
        while not [p for p in processes_of(run_id) if p != coordinator.pid]:
            assert time.monotonic() < deadline, "the node did not start"
            time.sleep(0.02)
        (node_pid,) = [p for p in processes_of(run_id) if p != coordinator.pid]
        coordinator.kill()
        coordinator.wait()
        # The node leaving is the event waited for; the deadline only guards against a
        # node that never leaves (it would sleep on forever), it times nothing
        deadline = time.monotonic() + 120.0
        while node_pid in processes_of(run_id):
            assert time.monotonic() < deadline, "the node outlived its coordinator"
            time.sleep(0.05)
    finally:
        _clean_up_after(coordinator, run_id)


def test_an_external_node_is_waited_for_and_not_started(run_ids, capsys) -> None:
    """The external node is started by hand on an extra listen endpoint (loopback)."""
    run_id = run_ids()
    extra = Path(f"{socket_path(run_id)}.external")
    listen = f"unixsock-stream/{extra}"
    by_hand = subprocess.Popen(
        [*fake_node.command("other"), "--run-id", run_id, "--connect", listen]
    )
    try:
        with launch_nodes(
            run_id,
            ["fake", "other"],
            commands={**FAKE, "other": ["false"]},  # never run: "other" is external
            listen=[listen],
            external=["other"],
        ) as nodes:
            assert [p.name for p in nodes.processes] == ["fake"]
            assert (nodes.listen, nodes.external) == ([listen], ["other"])
            assert nodes["other"].instantiate({})["pid"] == by_hand.pid
            assert nodes["fake"].instantiate({})["pid"] == nodes.processes[0].pid
        # the launcher does not signal it: it leaves with the coordinator's token
        assert by_hand.wait(5.0) == 0
    finally:
        if by_hand.poll() is None:
            by_hand.kill()
            by_hand.wait()
    err = capsys.readouterr().err
    assert f"inflatables node other --run-id {run_id} --connect {listen}" in err
    assert not extra.exists() and not Path(f"{extra}.lock").exists()


def test_external_argument_errors_and_commands(run_ids) -> None:
    run_id = run_ids()
    with pytest.raises(ValueError, match=r"external components \['fluid'\] must be distinct"):
        with launch_nodes(run_id, ["structure"], listen=["tcp/127.0.0.1:1"], external=["fluid"]):
            pass
    with pytest.raises(ValueError, match="need a listen endpoint"):
        with launch_nodes(run_id, ["structure", "fluid"], external=["fluid"]):
            pass
    host = socket.gethostname()
    assert connect_endpoint("tcp/0.0.0.0:7447") == f"tcp/{host}:7447"
    assert connect_endpoint("tcp/[::]:7447") == f"tcp/{host}:7447"
    assert connect_endpoint("tcp/10.0.0.2:7447") == "tcp/10.0.0.2:7447"
    assert external_command("fluid", "abc", ["tcp/0.0.0.0:7447", "tcp/10.0.0.2:7448"]) == [
        "inflatables", "node", "fluid", "--run-id", "abc",
        "--connect", f"tcp/{host}:7447", "--connect", "tcp/10.0.0.2:7448",
    ]  # fmt: skip


_WARM_UP_CHECK = """
import numpy as np
from numba.core.registry import CPUDispatcher
import importlib
from coordinator.run.command import COMPILED_MODULES
from {package}.node import warm_up

def overloads():
    modules = [importlib.import_module(name) for name in COMPILED_MODULES]
    return {{f"{{m.__name__}}.{{n}}": len(d.signatures) for m in modules
            for n, d in vars(m).items() if isinstance(d, CPUDispatcher)}}

warm_up()
after_warm_up = overloads()
from coordinator.run.scene import load_scene
from coordinator.run.timeloop import run_coupled
from fluid_node.component import FluidComponent
from structure_node.component import StructureComponent
run_coupled(load_scene(None, ["run.t_end=0.88", "geometry.elements=16",
                              "output.checkpoint_every=0"]),
            StructureComponent(), FluidComponent())
after_run = overloads()
print(sorted(k for k in {kernels} if after_warm_up[k] == 0))
print(sorted(k for k in after_run if after_run[k] > after_warm_up[k] and k in {kernels}))
"""


@pytest.mark.parametrize("package, prefixes", [
    ("structure_node", ("structure_node.",)),
    ("fluid_node", ("fluid_node.",)),
])
def test_a_node_warm_up_loads_the_kernels_a_run_uses(package: str, prefixes: tuple) -> None:
    """In a fresh process: after the node's warm_up, the public kernels of its package that
    a run calls have their overloads, and a coupled Stokes run adds none (the warm-up
    passed the same types, so it loaded what the run uses instead of something else)."""
    kernels = ("[k for k in after_run if after_run[k] and k.split('.')[-1][0] != '_' "
               f"and k.startswith({prefixes!r})]")
    script = _WARM_UP_CHECK.format(package=package, kernels=kernels)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    missing, added = done.stdout.splitlines()
    assert missing == "[]", f"kernels the warm-up did not load: {missing}"
    assert added == "[]", f"kernels the run needed other types of: {added}"

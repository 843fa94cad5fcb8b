"""Node server and proxy: error replies, deferred state commands, proxy errors (one process).

The node side runs :func:`serve_component` on a thread of the test process and the proxy
talks to it through the same zenoh session, so these tests need no child process; the
process-level behaviour (dead nodes, clean-up) is in ``tests/unit/coordinator/test_launcher.py``.
"""

from __future__ import annotations

import logging
import threading
import time
import uuid

import numpy as np
import pytest
from fake_node import FakeComponent

from inflatables.wire.codec import (
    PROTOCOL_VERSION,
    NodeDied,
    NodeTimeout,
    NodeUnavailable,
    RemoteError,
    RemoteValueError,
    encode,
)
from inflatables.wire.proxy import RemoteComponent, messages_sent
from inflatables.wire.server import STATE_HANDLES_KEPT, serve_component
from inflatables.wire.session import open_session


def new_run_id() -> str:
    """A fresh run id (as ``coordinator.launcher.new_run_id``, which this layer does not use)."""
    return uuid.uuid4().hex[:12]


def assert_bit_exact(a: np.ndarray, b: np.ndarray) -> None:
    assert isinstance(b, np.ndarray)
    assert a.dtype.str == b.dtype.str
    assert a.shape == b.shape
    assert np.ascontiguousarray(a).tobytes() == b.tobytes()


# --------------------------------------------------------------------------- served


class Served:
    """A component served on a thread of this process under a fresh run id, and a proxy."""

    def __init__(self, session, component: object, timeout: float) -> None:
        self.run_id = new_run_id()
        self.stop = threading.Event()
        self.served = component
        self.thread = threading.Thread(
            target=serve_component,
            args=(session, self.run_id, "fake", component, self.stop),
            daemon=True,
        )
        self.proxy = RemoteComponent(session, self.run_id, "fake", timeout=timeout)
        self.thread.start()
        assert self.proxy.wait_alive(5.0)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(10.0)
        self.proxy.close()


@pytest.fixture
def served():
    """Factory of served components; all of one test share one zenoh session."""
    session = open_session()
    made: list[Served] = []

    def make(component=None, timeout: float = 5.0) -> Served:
        made.append(Served(session, component or FakeComponent(), timeout))
        return made[-1]

    yield make
    for each in made:
        each.close()
    session.close()


def test_component_calls_round_trip(served) -> None:
    node = served()
    proxy = node.proxy
    caps = proxy.instantiate({"geometry": {"elements": 16}})
    assert caps["can_get_set_state"] is True
    assert caps["config"] == {"geometry": {"elements": 16}}
    assert proxy.initialize(0.0)["X"].shape == (3, 2)
    T = np.linspace(-1.0, 1.0, 34).reshape(17, 2)
    out = proxy.do_step(0.5, 0.25, {"traction": T, "target_volume": 3.0})
    assert out["time"] == 0.75 and out["count"] == 1
    assert_bit_exact(T, out["echo"]["traction"])
    handle = proxy.get_state()
    assert isinstance(handle, int)
    proxy.do_step(0.75, 0.25, {})
    proxy.set_state(handle)
    assert proxy.do_step(0.75, 0.25, {})["count"] == 2
    data = proxy.serialize_state()
    assert data == (2).to_bytes(8, "little")
    proxy.deserialize_state((9).to_bytes(8, "little"))
    assert proxy.do_step(1.0, 0.25, {})["count"] == 10
    # get_state and set_state rode on the next do_step: 8 messages for 10 calls
    assert proxy.messages_sent == 8
    assert messages_sent(node.run_id) == {"fake": 8}


def test_state_commands_cost_no_round_trip_and_run_in_order(served) -> None:
    """A coupling iteration's set_state + do_step is one message; order is kept."""
    proxy = served().proxy
    proxy.do_step(0.0, 1.0, {})
    sent = proxy.messages_sent
    h0 = proxy.get_state()  # count 1
    proxy.do_step(1.0, 1.0, {})  # count 2
    h1 = proxy.get_state()
    proxy.set_state(h0)
    assert (h0, h1) == (0, 1) and proxy.deferred == [("get_state", 1), ("set_state", 0)]
    assert proxy.messages_sent == sent + 1
    assert proxy.do_step(1.0, 1.0, {})["count"] == 2  # restored to 1, then stepped
    assert proxy.deferred == []
    proxy.set_state(h1)
    proxy.set_state(h0)
    proxy.set_state(h1)
    assert proxy.do_step(2.0, 1.0, {})["count"] == 3  # the last restore wins
    assert proxy.messages_sent == sent + 3


def test_queued_commands_are_flushed_by_flush_serialize_and_terminate(served) -> None:
    node = served()
    proxy = node.proxy
    proxy.do_step(0.0, 1.0, {})
    handle = proxy.get_state()
    proxy.do_step(1.0, 1.0, {})
    proxy.set_state(handle)
    sent = proxy.messages_sent
    proxy.flush()
    assert proxy.deferred == [] and proxy.messages_sent == sent + 1
    proxy.flush()  # nothing queued: no message
    assert proxy.messages_sent == sent + 1
    assert proxy.serialize_state() == (1).to_bytes(8, "little")
    proxy.do_step(1.0, 1.0, {})
    proxy.set_state(handle)
    assert proxy.serialize_state() == (1).to_bytes(8, "little")  # restored first
    proxy.do_step(1.0, 1.0, {})
    proxy.set_state(handle)
    proxy.terminate()  # the restore is executed before terminate
    node.thread.join(5.0)
    assert not node.thread.is_alive() and node.served.count == 1


def test_state_handles_are_bounded_and_unknown_handles_named(served) -> None:
    proxy = served().proxy
    handles = [proxy.get_state() for _ in range(STATE_HANDLES_KEPT + 2)]
    proxy.set_state(handles[-1])
    proxy.flush()
    proxy.set_state(handles[0])  # forgotten by the node: the next call says so
    with pytest.raises(RemoteValueError, match=r"unknown state handle 0\b") as caught:
        proxy.do_step(0.0, 1.0, {})
    error = caught.value
    assert isinstance(error, ValueError)
    assert (error.call, error.sent_with, error.error_type) == ("set_state", "do_step", "ValueError")
    assert "fake.set_state (deferred, executed by the node before do_step) failed" in str(error)
    assert proxy.deferred == []
    assert proxy.do_step(0.0, 1.0, {})["count"] == 1  # do_step was not executed before
    for bad in ("x", -1, len(handles), True, 1.0):
        with pytest.raises(ValueError, match=r"is not a state handle of .*0\.\.257"):
            proxy.set_state(bad)
    assert proxy.deferred == []


def test_a_failed_deferred_command_stops_the_later_ones_and_the_call(served) -> None:
    class BrokenCheckpoint(FakeComponent):
        def get_state(self):
            if self.count == 1:
                raise RuntimeError("cannot checkpoint at count 1")
            return super().get_state()

    proxy = served(BrokenCheckpoint()).proxy
    first = proxy.get_state()
    proxy.do_step(0.0, 1.0, {})
    proxy.get_state()
    proxy.set_state(first)
    with pytest.raises(RemoteError, match="cannot checkpoint at count 1") as caught:
        proxy.serialize_state()
    assert not isinstance(caught.value, ValueError)
    assert (caught.value.call, caught.value.sent_with) == ("get_state", "serialize_state")
    assert caught.value.error_type == "RuntimeError"
    assert proxy.serialize_state() == (1).to_bytes(8, "little")  # the restore was skipped


def test_an_unencodable_call_keeps_the_queue(served) -> None:
    proxy = served().proxy
    handle = proxy.get_state()
    with pytest.raises(TypeError, match="object"):
        proxy.do_step(0.0, 1.0, {"bad": object()})
    assert proxy.deferred == [("get_state", handle)]
    proxy.do_step(0.0, 1.0, {})
    proxy.set_state(handle)
    assert proxy.do_step(0.0, 1.0, {})["count"] == 1


def test_malformed_deferred_commands_get_an_error_reply(served) -> None:
    proxy = served().proxy
    for deferred in ([["do_step", 0]], [["get_state"]], "get_state", [["set_state", "h"]]):
        payload = encode({"version": PROTOCOL_VERSION, "args": {}, "deferred": deferred})
        with pytest.raises(RemoteError) as caught:
            proxy.request("serialize_state", payload)
        assert caught.value.error_type in ("MalformedMessage", "ValueError")
    assert proxy.serialize_state() == (0).to_bytes(8, "little")


def test_version_mismatch_gets_a_clear_error_reply(served) -> None:
    proxy = served().proxy
    payload = encode({"version": PROTOCOL_VERSION + 41, "args": {"t0": 0.0}})
    with pytest.raises(RemoteError) as caught:
        proxy.request("initialize", payload)
    assert caught.value.error_type == "VersionMismatch"
    assert f"version {PROTOCOL_VERSION + 41} not understood" in caught.value.remote_message
    assert f"speaks version {PROTOCOL_VERSION}" in caught.value.remote_message
    with pytest.raises(RemoteError, match="VersionMismatch: protocol version None"):
        proxy.request("initialize", encode({"args": {"t0": 0.0}}))
    assert proxy.initialize(1.5)["t0"] == 1.5  # the node keeps serving


def test_unknown_call_gets_a_clear_error_reply(served) -> None:
    proxy = served().proxy
    with pytest.raises(RemoteError) as caught:
        proxy.request("explode", encode({"version": PROTOCOL_VERSION, "args": {}}))
    assert caught.value.error_type == "UnknownCall"
    assert "unknown call 'explode'" in caught.value.remote_message
    assert "do_step" in caught.value.remote_message


@pytest.mark.parametrize(
    "payload, error_type, match",
    [
        (b"\xc1 not msgpack", "MalformedMessage", "malformed message"),
        (encode([1, 2]), "MalformedMessage", "must be a msgpack map"),
        (
            encode({"version": PROTOCOL_VERSION, "args": {"t": 0.0}}),
            "BadArguments",
            r"do_step takes the arguments \['t', 'dt', 'inputs'\], got \['t'\]",
        ),
    ],
    ids=["garbage", "not-a-map", "missing-arguments"],
)
def test_malformed_requests_get_error_replies(served, payload, error_type, match) -> None:
    proxy = served().proxy
    with pytest.raises(RemoteError, match=match) as caught:
        proxy.request("do_step", payload)
    assert caught.value.error_type == error_type
    assert proxy.do_step(0.0, 1.0, {})["status"] == "ok"


def test_component_value_error_reaches_the_caller(served) -> None:
    proxy = served().proxy
    with pytest.raises(ValueError, match="structure.stiffness must be > 0, got -1") as caught:
        proxy.do_step(0.0, 1.0, {"fail": "structure.stiffness must be > 0, got -1"})
    error = caught.value
    assert isinstance(error, RemoteValueError)
    assert (error.component, error.call, error.error_type) == ("fake", "do_step", "ValueError")
    assert error.remote_message == "structure.stiffness must be > 0, got -1"
    assert "raise ValueError" in error.remote_traceback
    assert proxy.do_step(0.0, 1.0, {})["count"] == 1


def test_hung_node_raises_node_timeout(served) -> None:
    """The proxy's 0.3 s, not the node's 1 s sleep, ends the call: a NodeTimeout naming it
    (the proxy raises NodeTimeout only after 0.9 of the timeout has passed)."""
    proxy = served(timeout=0.3).proxy
    with pytest.raises(NodeTimeout, match="no answer within 0.3 s"):
        proxy.do_step(0.0, 1.0, {"sleep": 1.0})
    assert proxy.unreachable


def test_terminate_is_not_sent_to_a_node_that_timed_out(served) -> None:
    node = served(timeout=0.3)
    proxy = node.proxy
    with pytest.raises(NodeTimeout):
        proxy.do_step(0.0, 1.0, {"sleep": 1.5})
    assert proxy.unreachable and proxy.alive
    sent = proxy.messages_sent
    proxy.terminate()  # would queue behind the sleeping do_step
    assert proxy.messages_sent == sent  # not sent, so nothing to wait for


def test_terminate_is_not_sent_to_a_dead_node(served, caplog) -> None:
    node = served()
    node.stop.set()  # the node stops serving: its liveliness token goes away
    node.thread.join(10.0)
    deadline = time.monotonic() + 5.0
    while node.proxy.alive and time.monotonic() < deadline:
        time.sleep(0.01)
    assert node.proxy.unreachable
    sent = node.proxy.messages_sent
    node.proxy.terminate()  # no NodeDied, no long warning
    assert node.proxy.messages_sent == sent
    assert not [r for r in caplog.records if r.levelno >= logging.WARNING]


def test_terminate_waits_only_a_short_time(served) -> None:
    class SlowTerminate(FakeComponent):
        def terminate(self):
            time.sleep(1.0)

    proxy = served(SlowTerminate(), timeout=30.0).proxy
    proxy.TERMINATE_TIMEOUT = 0.3
    assert RemoteComponent.TERMINATE_TIMEOUT == 2.0
    # the message names the terminate timeout, not the proxy's 30 s call timeout
    with pytest.raises(NodeTimeout, match="terminate of run .* no answer within 0.3 s"):
        proxy.terminate()
    assert proxy.unreachable


def test_terminate_stops_serving_and_later_calls_raise_node_died(served) -> None:
    node = served()
    node.proxy.terminate()
    node.thread.join(5.0)
    assert not node.thread.is_alive()
    deadline = time.monotonic() + 5.0
    while node.proxy.alive and time.monotonic() < deadline:
        time.sleep(0.01)
    with pytest.raises(NodeDied, match="after terminate"):
        node.proxy.initialize(0.0)


def test_nothing_serving_raises_node_unavailable() -> None:
    session = open_session()
    try:
        proxy = RemoteComponent(session, new_run_id(), "fluid", timeout=5.0)
        # NodeUnavailable, not NodeTimeout: the proxy raises NodeTimeout once 0.9 of the 5 s
        # have passed, so this answer came without waiting the timeout out
        with pytest.raises(NodeUnavailable, match="no node serves"):
            proxy.initialize(0.0)
        proxy.close()
    finally:
        session.close()


def test_two_run_ids_on_one_session_do_not_see_each_other(served) -> None:
    first, second = served(), served()
    first.proxy.do_step(0.0, 1.0, {})
    first.proxy.do_step(1.0, 1.0, {})
    assert second.proxy.do_step(0.0, 1.0, {})["count"] == 1
    assert first.proxy.do_step(2.0, 1.0, {})["count"] == 3
    assert messages_sent(first.run_id) == {"fake": 3}
    assert messages_sent(second.run_id) == {"fake": 1}


def test_bad_proxy_arguments() -> None:
    session = open_session()
    try:
        with pytest.raises(ValueError, match="timeout must be a positive number"):
            RemoteComponent(session, new_run_id(), "fluid", timeout=0)
        with pytest.raises(ValueError, match="run_id"):
            RemoteComponent(session, "bad/id", "fluid")
    finally:
        session.close()


def test_the_fluid_nodes_flow_field_call_round_trips(served) -> None:
    """The flow_field call of a fluid component through a served node: the same arrays as
    the in-process call, and a model without a flow field is a RemoteValueError."""
    from fluid_node.component import FluidComponent
    from fluid_node.models import inlet_contour

    component = FluidComponent()
    node = served(component)
    node.proxy.instantiate({"fluid": {"model": "potential"}})
    angle = np.linspace(0.0, 1.9 * np.pi, 24)
    X = np.column_stack((np.cos(-angle - 0.05 * np.pi), np.sin(-angle - 0.05 * np.pi)))[::-1]
    flux = inlet_contour(X, 0.1 * X, 0.0)[3]["wall_flux"]  # the inflow that balances U
    inputs = {"X": X, "U": 0.1 * X, "flux": flux, "points": np.array([[0.0, 0.1], [3.0, 0.0]])}
    remote = node.proxy.flow_field(inputs)
    local = component.flow_field(inputs)
    np.testing.assert_array_equal(remote["velocity"], local["velocity"])
    assert np.isnan(remote["pressure"][1]) and np.isfinite(remote["pressure"][0])
    node.proxy.instantiate({"fluid": {"model": "uniform"}})
    with pytest.raises(RemoteValueError, match="no flow field"):
        node.proxy.flow_field(inputs)


@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")  # the drop
def test_a_stop_dropped_in_a_ctypes_callback_still_stops_the_node():
    """A signal's Stop raised inside a ctypes callback is printed and dropped (numba's
    loading of cached kernels runs in llvmlite's callbacks: a node told to stop during
    its warm-up went on serving, deaf to signals). serve_component raises it once the
    warm-up returns, before taking any call."""
    import ctypes
    import signal

    import inflatables.wire.server as server

    previous = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    callback = ctypes.CFUNCTYPE(None)(lambda: server.raise_stop(signal.SIGTERM, None))
    session = open_session()
    stop = threading.Event()  # without the remembered signal: serving ends here, no Stop
    timer = threading.Timer(3.0, stop.set)
    timer.start()
    try:
        with pytest.raises(server.Stop, match="SIGTERM"):
            serve_component(session, new_run_id(), "structure", object(), stop=stop,
                            warm_up=callback)
    finally:
        timer.cancel()
        server._stop_signal.clear()
        for s, handler in previous.items():
            signal.signal(s, handler)
        session.close()

"""The coordinator side: a proxy with the component API for a node (docs/design.md#wire-protocol).

:class:`RemoteComponent` has the component API (docs/design.md#components); every call
is a zenoh query with a timeout, and the proxy notices a dead node at once through the
node's liveliness token. :func:`messages_sent` counts the calls this process sent.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from collections.abc import Mapping
from typing import Any

import zenoh

from inflatables.wire import DEFAULT_CALL_TIMEOUT
from inflatables.wire.codec import (
    NodeDied,
    NodeTimeout,
    NodeUnavailable,
    ProtocolError,
    decode,
    encode,
    make_request,
    reply_result,
)
from inflatables.wire.keys import alive_key, call_key, check_name

DIED_GRACE = 0.25
"""Seconds a call still waits for its reply after the node's token disappeared: a node
that replied and then left (terminate) is not dead for that call, and zenoh may deliver
the token's removal (control priority) before the reply (data priority)."""

_sent_messages: collections.Counter[tuple[str, str]] = collections.Counter()
_sent_lock = threading.Lock()
_log = logging.getLogger(__name__)


def _cancel_later(call: zenoh.CancellationToken) -> None:
    """Cancel a call in flight :data:`DIED_GRACE` seconds from now (its node is gone)."""
    timer = threading.Timer(DIED_GRACE, call.cancel)
    timer.daemon = True
    timer.start()


def messages_sent(run_id: str) -> dict[str, int]:
    """Number of calls this process has sent to each component of ``run_id``."""
    with _sent_lock:
        return {c: n for (r, c), n in _sent_messages.items() if r == run_id}


class RemoteComponent:
    """Proxy with the component API (docs/design.md#components) for a component served by a node.

    Every method but ``get_state`` and ``set_state`` is one zenoh query with a timeout;
    results are the node's results (arrays bit-exact).

    ``get_state`` and ``set_state`` cost no round trip of their own. ``get_state``
    chooses the next integer handle (a counter of this proxy) and returns it at once;
    ``set_state(handle)`` checks that this proxy issued the handle and returns at once.
    Both only queue the command ("save the state as handle h", "restore the state h");
    the queued commands travel in the message of the next call (any call:
    ``do_step``, ``serialize_state``, ``terminate``, ...), and the node executes them in
    order before that call. So the node's state is the same as if every command had
    been a call of its own. A queued command is never dropped: the next call always
    carries it, and :meth:`flush` sends the queue without another call (e.g. before
    handing the node to someone else; ``terminate`` and ``serialize_state`` carry it
    like every call). Commands that were sent with a call are no longer queued, even
    when that call then fails in transport (timeout, dead node).

    A failure of a queued command is raised by the call that carried it, as the same
    exception type the command would have raised on its own (e.g. a
    :class:`RemoteValueError` for an unknown handle, which is a ``ValueError``), with
    ``call`` set to the command (``"set_state"``/``"get_state"``), ``sent_with`` set to
    the carrying call and a message saying it was deferred; neither that call nor the
    commands queued after the failed one were executed. The node keeps the last
    :data:`inflatables.wire.server.STATE_HANDLES_KEPT` handles.

    Parameters
    ----------
    session : zenoh.Session
        The coordinator's session, connected to the node.
    run_id, name : str
        Run id and component name of the node.
    timeout : float
        Seconds a call may take before :class:`NodeTimeout` (> 0).

    Raises (from the calls)
    -----------------------
    RemoteValueError, RemoteError
        The node answered with an error (component exception or protocol error).
    NodeTimeout
        No answer within ``timeout`` from a node whose token is still alive.
    NodeDied
        The node's liveliness token disappeared (before or during the call); noticed
        as soon as zenoh reports it, not after the timeout.
    NodeUnavailable
        No node serves this component under this run id.
    """

    TERMINATE_TIMEOUT = 2.0
    """Seconds ``terminate`` waits for its answer (the launcher cleans up anyway)."""

    def __init__(
        self,
        session: zenoh.Session,
        run_id: str,
        name: str,
        timeout: float = DEFAULT_CALL_TIMEOUT,
    ) -> None:
        if not (isinstance(timeout, int | float) and timeout > 0):
            raise ValueError(f"timeout must be a positive number of seconds, got {timeout!r}")
        self.session = session
        self.run_id = check_name("run_id", run_id)
        self.name = check_name("component", name)
        self.timeout = float(timeout)
        self.messages_sent = 0
        self._next_handle = 0
        self._deferred: list[list] = []
        self._alive = threading.Event()
        self._died = threading.Event()
        self._terminated = False
        self._timed_out = False
        self._pending: zenoh.CancellationToken | None = None  # the call in flight
        self.peak_memory: int | None = None  # the node's, from its last reply (bytes)
        self._lock = threading.Lock()
        self._closed = False
        self._watch = session.liveliness().declare_subscriber(
            alive_key(run_id, name), self._on_liveliness, history=True
        )

    def __repr__(self) -> str:
        return f"RemoteComponent(run_id={self.run_id!r}, name={self.name!r})"

    def _on_liveliness(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._alive.set()
        elif self._alive.is_set():
            self._died.set()
            pending = self._pending
            if pending is not None:
                _cancel_later(pending)

    @property
    def alive(self) -> bool:
        """True once the node's token was seen and as long as it exists."""
        return self._alive.is_set() and not self._died.is_set()

    def wait_alive(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for the node's liveliness token; True if it is there."""
        return self._alive.wait(timeout) and not self._died.is_set()

    def wait_gone(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s until the node's liveliness token has disappeared
        (its process ended); True if it has."""
        return self._died.wait(timeout)

    def close(self) -> None:
        """Stop watching the node's liveliness (the node itself is not touched).

        Queued state commands are not sent: call :meth:`flush` first if the node's state
        matters after this proxy (e.g. another proxy takes the node over). Idempotent.
        """
        if not self._closed:
            self._closed = True
            self._watch.undeclare()

    def _died_error(self, call: str) -> NodeDied:
        how = "after terminate" if self._terminated else "its liveliness token disappeared"
        return NodeDied(f"{self.name} node of run {self.run_id} is gone ({how}); call {call}")

    def request(self, call: str, payload: bytes) -> Any:
        """Send one raw query payload for ``call`` and return the decoded result.

        The component methods build their payloads with :meth:`call`; this is public so
        tests can send messages that the methods would never build (wrong version,
        garbage). The payload goes as it is: it carries no queued state command.
        """
        with self._lock:
            return self._request(call, payload)

    @property
    def unreachable(self) -> bool:
        """True once the node died (its token went away) or a call of it timed out.

        Such a node is not sent ``terminate``: a dead node cannot answer it and a hung
        one would queue it behind the stuck call; the launcher ends both processes.
        """
        return self._died.is_set() or self._timed_out

    def _request(self, call: str, payload: bytes, timeout: float | None = None) -> Any:
        """:meth:`request` with ``self._lock`` held (``timeout`` defaults to the proxy's)."""
        try:
            return self._request_once(call, payload, self.timeout if timeout is None else timeout)
        except NodeTimeout:
            self._timed_out = True
            raise

    def _request_once(self, call: str, payload: bytes, timeout: float) -> Any:
        key = call_key(self.run_id, self.name, call)
        if self._died.is_set():
            raise self._died_error(call)
        # The reply waits in zenoh's own channel, and this thread blocks in its recv()
        # (the GIL released; Ctrl-C still interrupts it): no Python callback runs on
        # zenoh's threads per call (measured: 0.08 ms less per call than a reply callback
        # and a queue). zenoh's query timeout bounds the wait; a node that dies during
        # the call cancels the query (DIED_GRACE after its token disappeared).
        cancel = zenoh.CancellationToken()
        self._pending = cancel
        try:
            with _sent_lock:
                _sent_messages[(self.run_id, self.name)] += 1
            self.messages_sent += 1
            start = time.monotonic()
            replies = self.session.get(
                key,
                payload=payload,
                timeout=timeout,
                consolidation=zenoh.ConsolidationMode.NONE,
                congestion_control=zenoh.CongestionControl.BLOCK,
                cancellation_token=cancel,
            )
            if self._died.is_set():  # died before the liveliness callback saw this call
                _cancel_later(cancel)
            try:
                answer = replies.recv()
            except zenoh.ZError:  # closed without a reply: cancelled, or nothing serves key
                answer = None
        finally:
            self._pending = None
        if answer is None:
            if self._died.is_set() or self._died.wait(0.05 if self.alive else 0.0):
                raise self._died_error(call)
            if time.monotonic() - start >= 0.9 * timeout:
                raise NodeTimeout(self._timeout_message(call, timeout))
            raise NodeUnavailable(
                f"{self.name}.{call} of run {self.run_id}: no node serves {key!r}"
            )
        if answer.ok is not None:
            return self._result(call, decode(answer.ok.payload.to_bytes()))
        data = answer.err.payload.to_bytes()
        try:
            message = decode(data)
        except ProtocolError:  # an error made by zenoh itself, e.g. b"Timeout"
            text = data.decode(errors="replace")
            if time.monotonic() - start >= 0.9 * timeout:
                raise NodeTimeout(self._timeout_message(call, timeout)) from None
            raise ProtocolError(f"{self.name}.{call}: zenoh error reply {text!r}") from None
        return self._result(call, message)

    def _timeout_message(self, call: str, timeout: float) -> str:
        return (
            f"{self.name}.{call} of run {self.run_id}: no answer within {timeout:g} s "
            "(the node is alive but hung or busy)"
        )

    def _result(self, call: str, message: Any) -> Any:
        """The result of an answer to ``call``, or its error raised as an exception."""
        if isinstance(message, dict) and isinstance(message.get("peak_memory"), int):
            self.peak_memory = message["peak_memory"]
        return reply_result(self.name, call, message)

    def call(self, call: str, *args: Any, timeout: float | None = None) -> Any:
        """Call ``call`` on the node with positional ``args`` (``inflatables.wire.codec.CALLS``).

        The message also carries the queued state commands (see the class docstring).
        ``timeout`` (s) replaces the proxy's call timeout for this call.
        """
        message = make_request(call, args, run_id=self.run_id)
        with self._lock:
            if self._deferred:
                message["deferred"] = self._deferred
            payload = encode(message)  # a TypeError here keeps the queue
            self._deferred = []
            return self._request(call, payload, timeout)

    @property
    def deferred(self) -> list[tuple[str, int]]:
        """The queued state commands, oldest first, e.g. ``[("set_state", 3)]``."""
        with self._lock:
            return [(call, handle) for call, handle in self._deferred]

    def flush(self) -> None:
        """Send the queued state commands now (one round trip; nothing when none).

        The last queued command goes as the call itself, the earlier ones ride with it.
        """
        with self._lock:
            if not self._deferred:
                return
            *earlier, (call, handle) = self._deferred
            self._deferred = earlier
        self.call(call, handle)

    # The component API (docs/design.md#components).

    def instantiate(self, config: Mapping[str, Any]) -> dict:
        """Build the component from its scene sections; returns its capabilities."""
        return self.call("instantiate", dict(config))

    def initialize(self, t0: float) -> dict:
        """Initialise at ``t0``; returns the initial outputs."""
        return self.call("initialize", float(t0))

    def do_step(self, t: float, dt: float, inputs: Mapping[str, Any]) -> dict:
        """Advance from ``t`` to ``t + dt`` with ``inputs``; returns outputs and status."""
        return self.call("do_step", float(t), float(dt), dict(inputs))

    def flow_field(self, inputs: Mapping[str, Any]) -> dict:
        """The fluid's velocity and pressure at interior points (fluid components only,
        ``fluid_node.component.FluidComponent.flow_field``)."""
        return self.call("flow_field", dict(inputs))

    def get_state(self) -> int:
        """Checkpoint the node's component; returns a handle for :meth:`set_state`.

        No round trip: the command travels with the next call (class docstring).
        """
        with self._lock:
            handle = self._next_handle
            self._next_handle += 1
            self._deferred.append(["get_state", handle])
        return handle

    def set_state(self, token: int) -> None:
        """Roll the node's component back to the state of a :meth:`get_state` handle.

        No round trip: the command travels with the next call (class docstring).

        Raises
        ------
        ValueError
            At once, for a token that is not a handle issued by this proxy's
            :meth:`get_state`.
        """
        with self._lock:
            if (
                not isinstance(token, int)
                or isinstance(token, bool)
                or not 0 <= token < self._next_handle
            ):
                raise ValueError(
                    f"set_state: {token!r} is not a state handle of {self!r}; accepted: the "
                    f"integers 0..{self._next_handle - 1} returned by its get_state"
                )
            self._deferred.append(["set_state", token])

    def serialize_state(self) -> bytes:
        """The component's current state as bytes (for checkpoints and restart)."""
        return self.call("serialize_state")

    def deserialize_state(self, data: bytes) -> None:
        """Restore a state written by :meth:`serialize_state`."""
        self.call("deserialize_state", bytes(data))

    def terminate(self) -> None:
        """Terminate the component; the node stops serving and exits afterwards.

        Nothing is sent to an :attr:`unreachable` node (dead, or a call timed out: the
        terminate would wait behind the stuck call); the launcher's SIGTERM/SIGKILL
        ends its process. Otherwise the call waits at most :attr:`TERMINATE_TIMEOUT`
        seconds (then :class:`NodeTimeout`), not the proxy's call timeout.
        """
        if self.unreachable:
            _log.info("%s node of run %s unreachable: terminate not sent", self.name, self.run_id)
            return
        self.call("terminate", timeout=min(self.TERMINATE_TIMEOUT, self.timeout))
        self._terminated = True

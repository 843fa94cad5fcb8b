"""Wire protocol between the coordinator and the component nodes (docs/design.md#wire-protocol).

This is the only module of the project that imports ``zenoh`` and ``msgpack``. It holds

- the message schema and its version (:data:`PROTOCOL_VERSION`), with the encoding of
  numpy arrays (:func:`encode`, :func:`decode`);
- the key expressions of a run (:func:`call_key`, :func:`alive_key`);
- session opening on loopback with multicast scouting off (:func:`open_session`);
- the node side: :func:`serve_component` answers the component calls of one component,
  :func:`node_main` is the whole body of a node's ``main``;
- the coordinator side: :class:`RemoteComponent`, a proxy with the component API
  (docs/design.md#components) whose every call is a zenoh query with a timeout, and
  which notices a dead node at once through the node's liveliness token.

Messages
--------
A call is a zenoh query on ``inflatables/<run_id>/<component>/<call>`` whose payload is
the msgpack map ``{"version": PROTOCOL_VERSION, "args": {name: value, ...}}`` with the
argument names of :data:`CALLS`, and optionally ``"deferred": [[call, handle], ...]``:
state commands (``"get_state"``: save the component's state as ``handle``;
``"set_state"``: restore the state saved as ``handle``) that the node executes, in order,
before the call itself. The node answers with exactly one reply:
``{"version", "ok": True, "result": ...}`` on success, or an error reply
``{"version", "ok": False, "error": <type name>, "message": str, "traceback": str}`` for
an unknown call, a version mismatch, a malformed payload, wrong arguments, or an
exception raised by the component. When a deferred command fails, the reply also has
``"deferred": [call, handle]`` naming it, and neither the later deferred commands nor
the call are executed. An error never stops the node.

A numpy array travels as ``{"__ndarray__": True, "dtype": dtype.str, "shape": [...],
"bytes": C-order raw bytes}`` (``"scalar": True`` for a numpy scalar), so every dtype
with a fixed item size round-trips bit-exactly, byte order included. Python floats are
msgpack float64 (bit-exact, NaN and -0.0 included); bytes pass through as msgpack bin;
tuples arrive as lists.

State tokens never leave the node: the proxy numbers the states itself (0, 1, 2, ...),
``get_state`` stores the component's token in the node under that integer handle and
``set_state`` restores it. The node keeps the last :data:`STATE_HANDLES_KEPT` handles.
Because the proxy chooses the handle, neither command needs an answer:
:class:`RemoteComponent` sends them deferred, with its next call (no round trip of
their own).
"""

from __future__ import annotations

import argparse
import collections
import json
import logging
import math
import queue
import re
import signal
import threading
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import msgpack
import numpy as np
import zenoh

PROTOCOL_VERSION = 2
"""Version of the message schema; a node rejects any other version with an error reply."""

KEY_PREFIX = "inflatables"

CALLS: dict[str, tuple[str, ...]] = {
    "instantiate": ("config",),
    "initialize": ("t0",),
    "do_step": ("t", "dt", "inputs"),
    "flow_field": ("inputs",),
    "get_state": ("handle",),
    "set_state": ("handle",),
    "serialize_state": (),
    "deserialize_state": ("data",),
    "terminate": (),
}
"""The component calls (docs/design.md#components) and the names of their arguments, in order."""

STATE_CALLS = ("get_state", "set_state")
"""The calls that may travel deferred, as ``[call, handle]`` items of ``"deferred"``."""

STATE_HANDLES_KEPT = 256
"""How many ``get_state`` handles a node keeps (the oldest are forgotten first)."""

COORDINATOR = "coordinator"
"""Component name under which the coordinator's own liveliness token is declared."""

DEFAULT_CALL_TIMEOUT = 60.0

DIED_GRACE = 0.25
"""Seconds a call still waits for its reply after the node's token disappeared."""

_NAME = re.compile(r"[A-Za-z0-9_-]+")

_sent_messages: collections.Counter[tuple[str, str]] = collections.Counter()
_sent_lock = threading.Lock()
_log = logging.getLogger(__name__)


# --------------------------------------------------------------------------- errors


class TransportError(RuntimeError):
    """Base class of every failure of a remote call."""


class ProtocolError(TransportError):
    """A message that does not follow the schema (malformed payload, wrong version)."""


class RemoteError(TransportError):
    """The node answered a call with an error reply.

    Attributes
    ----------
    component, call : str
        Where the error happened (``call`` is ``"set_state"`` or ``"get_state"`` for a
        failed deferred state command).
    sent_with : str or None
        For a deferred state command, the call whose message carried it (the call that
        raised this error, and which was not executed); else None.
    error_type : str
        The name of the exception type on the node (e.g. ``"ValueError"``), or one of the
        protocol error names (``"UnknownCall"``, ``"VersionMismatch"``,
        ``"MalformedMessage"``, ``"BadArguments"``).
    remote_message : str
        The node's message, unchanged.
    remote_traceback : str
        The node's formatted traceback ("" for protocol errors).
    """

    def __init__(
        self,
        component: str,
        call: str,
        error_type: str,
        remote_message: str,
        remote_traceback: str = "",
        sent_with: str | None = None,
    ) -> None:
        where = f"{component}.{call}"
        if sent_with is not None:
            where += f" (deferred, executed by the node before {sent_with})"
        super().__init__(f"{where} failed on the node: {error_type}: {remote_message}")
        self.component = component
        self.call = call
        self.sent_with = sent_with
        self.error_type = error_type
        self.remote_message = remote_message
        self.remote_traceback = remote_traceback


class RemoteValueError(RemoteError, ValueError):
    """A ``ValueError`` raised by the component on the node (bad scene key, bad input).

    It is also a ``ValueError``, so a caller handles a bad configuration the same way
    whether the component runs in-process or behind a node.
    """


class NodeTimeout(TransportError):
    """A live node did not answer a call within the call timeout (hung or overloaded)."""


class NodeDied(TransportError):
    """The node's liveliness token disappeared: the node process is gone."""


class NodeUnavailable(TransportError):
    """No node answered: nothing serves this component under this run id."""


# --------------------------------------------------------------------------- encoding


def _pack_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray | np.generic):
        array = np.asarray(obj)
        if array.dtype.hasobject or array.dtype.fields is not None:
            raise TypeError(
                f"cannot encode a numpy array of dtype {array.dtype}: "
                "only plain (non-object, non-structured) dtypes travel"
            )
        message = {
            "__ndarray__": True,
            "dtype": array.dtype.str,
            "shape": list(array.shape),
            "bytes": np.ascontiguousarray(array).tobytes(),
        }
        if isinstance(obj, np.generic):
            message["scalar"] = True
        return message
    raise TypeError(f"cannot encode an object of type {type(obj).__name__}")


def _unpack_hook(obj: dict) -> Any:
    if obj.get("__ndarray__") is not True:
        return obj
    try:
        dtype = np.dtype(obj["dtype"])
        shape = tuple(int(n) for n in obj["shape"])
        data = obj["bytes"]
    except (KeyError, TypeError, ValueError) as error:
        raise ProtocolError(f"malformed array message: {error}") from None
    if dtype.hasobject or dtype.fields is not None:
        raise ProtocolError(f"malformed array message: dtype {dtype} is not allowed")
    if not isinstance(data, bytes) or any(n < 0 for n in shape):
        raise ProtocolError("malformed array message: 'bytes' must be bin, 'shape' >= 0")
    if len(data) != dtype.itemsize * math.prod(shape):
        raise ProtocolError(
            f"malformed array message: {len(data)} bytes do not hold shape {shape} of dtype {dtype}"
        )
    array = np.frombuffer(data, dtype=dtype).reshape(shape).copy()
    return array[()] if obj.get("scalar") else array


def encode(message: Any) -> bytes:
    """Encode a message (nested dicts, lists, scalars, str, bytes, numpy arrays) as msgpack.

    Raises
    ------
    TypeError
        For an object that has no encoding (e.g. an arbitrary class, an object array).
    """
    return msgpack.packb(message, default=_pack_default, use_bin_type=True)


def decode(payload: bytes) -> Any:
    """Decode a msgpack message written by :func:`encode`.

    Raises
    ------
    ProtocolError
        If the payload is not valid msgpack or holds a malformed array.
    """
    try:
        return msgpack.unpackb(payload, object_hook=_unpack_hook, raw=False, strict_map_key=False)
    except ProtocolError:
        raise
    except Exception as error:  # msgpack raises several unrelated types
        raise ProtocolError(f"malformed message: {type(error).__name__}: {error}") from None


# --------------------------------------------------------------------------- keys


def _check_name(what: str, value: str) -> str:
    if not isinstance(value, str) or not _NAME.fullmatch(value):
        raise ValueError(
            f"{what} must be a non-empty string of letters, digits, '_' and '-', got {value!r}"
        )
    return value


def call_key(run_id: str, component: str, call: str) -> str:
    """Key expression ``inflatables/<run_id>/<component>/<call>`` of one call."""
    return "/".join(
        (
            KEY_PREFIX,
            _check_name("run_id", run_id),
            _check_name("component", component),
            _check_name("call", call),
        )
    )


def alive_key(run_id: str, component: str) -> str:
    """Key expression ``inflatables/<run_id>/<component>/alive`` of a liveliness token."""
    return call_key(run_id, component, "alive")


def messages_sent(run_id: str) -> dict[str, int]:
    """Number of calls this process has sent to each component of ``run_id``."""
    with _sent_lock:
        return {c: n for (r, c), n in _sent_messages.items() if r == run_id}


# --------------------------------------------------------------------------- sessions


def open_session(
    listen: Sequence[str] | None = None, connect: Sequence[str] | None = None
) -> zenoh.Session:
    """Open a zenoh peer session on explicit endpoints only.

    Parameters
    ----------
    listen, connect : sequence of str, optional
        Zenoh endpoints, e.g. ``"unixsock-stream//tmp/inflatables-<run_id>.sock"`` or
        ``"tcp/127.0.0.1:7447"``. Default: none, i.e. no listener at all (zenoh's own
        default would listen on every interface) and no outgoing connection. Multicast
        scouting is off, so a session only ever talks to the endpoints it is given.
    """
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(list(listen or ())))
    config.insert_json5("connect/endpoints", json.dumps(list(connect or ())))
    return zenoh.open(config)


# --------------------------------------------------------------------------- node side


class _Stop(BaseException):
    """Raised by the node's signal handler to leave the serve loop."""


def _error_reply(error_type: str, message: str, tb: str = "") -> dict:
    return {
        "version": PROTOCOL_VERSION,
        "ok": False,
        "error": error_type,
        "message": message,
        "traceback": tb,
    }


class _Server:
    """Executes the queued calls of one component on the serving (main) thread."""

    def __init__(self, component: Any) -> None:
        self.component = component
        self.states: collections.OrderedDict[int, Any] = collections.OrderedDict()
        self.terminated = False

    def answer(self, call: str, payload: bytes) -> dict:
        if call not in CALLS:
            return _error_reply(
                "UnknownCall", f"unknown call {call!r}; accepted: {', '.join(CALLS)}"
            )
        try:
            request = decode(payload)
        except ProtocolError as error:
            return _error_reply("MalformedMessage", str(error))
        if not isinstance(request, dict):
            return _error_reply("MalformedMessage", "the payload must be a msgpack map")
        version = request.get("version")
        if version != PROTOCOL_VERSION:
            return _error_reply(
                "VersionMismatch",
                f"protocol version {version!r} not understood; this node speaks version "
                f"{PROTOCOL_VERSION}",
            )
        args = request.get("args", {})
        expected = CALLS[call]
        if not isinstance(args, dict) or sorted(args) != sorted(expected):
            got = sorted(args) if isinstance(args, dict) else type(args).__name__
            return _error_reply(
                "BadArguments", f"{call} takes the arguments {list(expected)}, got {got}"
            )
        deferred = request.get("deferred", [])
        if not isinstance(deferred, list) or not all(
            isinstance(item, list) and len(item) == 2 and item[0] in STATE_CALLS
            for item in deferred
        ):
            return _error_reply(
                "MalformedMessage",
                f"'deferred' must be a list of [call, handle] with call in {list(STATE_CALLS)}",
            )
        for item in deferred:
            try:
                self.dispatch(item[0], item[1:])
            except Exception as error:
                reply = _error_reply(type(error).__name__, str(error), traceback.format_exc())
                reply["deferred"] = item
                return reply
        try:
            result = self.dispatch(call, [args[name] for name in expected])
        except Exception as error:
            return _error_reply(type(error).__name__, str(error), traceback.format_exc())
        return {"version": PROTOCOL_VERSION, "ok": True, "result": result}

    def dispatch(self, call: str, args: list) -> Any:
        if call in STATE_CALLS:
            (handle,) = args
            if not isinstance(handle, int) or isinstance(handle, bool):
                raise ValueError(f"{call}: a state handle is an integer, got {handle!r}")
        if call == "get_state":
            self.states[handle] = self.component.get_state()
            self.states.move_to_end(handle)
            while len(self.states) > STATE_HANDLES_KEPT:
                self.states.popitem(last=False)
            return handle
        if call == "set_state":
            if handle not in self.states:
                raise ValueError(
                    f"set_state: unknown state handle {handle!r}; this node keeps the last "
                    f"{STATE_HANDLES_KEPT} handles, currently {list(self.states)[:1]}.."
                    f"{list(self.states)[-1:]}"
                )
            return self.component.set_state(self.states[handle])
        result = getattr(self.component, call)(*args)
        if call == "terminate":
            self.terminated = True
            self.states.clear()
        return result


def serve_component(
    session: zenoh.Session,
    run_id: str,
    name: str,
    component: Any,
    stop: threading.Event | None = None,
    watch_coordinator: bool = False,
) -> None:
    """Serve the component calls of ``component`` under ``name`` until it is terminated.

    One queryable on ``inflatables/<run_id>/<name>/*`` receives every call; the zenoh
    callback only queues the query, and the calling thread (the node's main thread)
    decodes, runs the component and replies, one call at a time, in arrival order. The
    liveliness token ``inflatables/<run_id>/<name>/alive`` is declared after the
    queryable and undeclared with it on return.

    Parameters
    ----------
    session : zenoh.Session
        An open session (see :func:`open_session`); left open on return.
    run_id, name : str
        The run and the component name in the key expressions.
    component : object
        Any object with the component API (docs/design.md#components).
    stop : threading.Event, optional
        Serving also ends when this event is set (checked at least every 0.1 s).
    watch_coordinator : bool
        Also stop when the coordinator's liveliness token of this run, once seen,
        disappears (a node outlives no coordinator).

    Returns when ``terminate`` has been answered, ``stop`` is set, or the coordinator is
    gone; exceptions of the serving thread (e.g. from a signal handler) propagate after
    the queryable and the token are undeclared.
    """
    work: queue.SimpleQueue = queue.SimpleQueue()
    server = _Server(component)
    # The callback only queues the query, so it may run on zenoh's own thread
    # (indirect=False saves a thread hand-off per call, ~0.2 ms measured).
    queryable = session.declare_queryable(
        alive_key(run_id, name)[: -len("alive")] + "*",
        zenoh.handlers.Callback(work.put, indirect=False),
    )
    watcher = None
    if watch_coordinator:

        def on_coordinator(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.DELETE:
                work.put(None)

        watcher = session.liveliness().declare_subscriber(
            alive_key(run_id, COORDINATOR), on_coordinator, history=True
        )
    token = session.liveliness().declare_token(alive_key(run_id, name))
    try:
        while not server.terminated and not (stop is not None and stop.is_set()):
            try:
                query = work.get(timeout=0.1)
            except queue.Empty:
                continue
            if query is None:
                break
            with query:
                call = str(query.key_expr).rsplit("/", 1)[-1]
                payload = query.payload.to_bytes() if query.payload is not None else b""
                reply = server.answer(call, payload)
                try:
                    data = encode(reply)
                except TypeError as error:
                    data = encode(_error_reply("UnencodableResult", str(error)))
                query.reply(query.key_expr, data)
    finally:
        token.undeclare()
        if watcher is not None:
            watcher.undeclare()
        queryable.undeclare()


def _raise_stop(signum: int, frame: Any) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    raise _Stop(signal.Signals(signum).name)


def node_main(
    name: str,
    component_factory: Callable[[], Any],
    argv: Sequence[str] | None = None,
) -> int:
    """Run one node: parse ``--run-id/--connect/--listen``, serve, close cleanly.

    The BLAS of the process is limited to one thread (three processes share the
    machine's cores). The node serves until ``terminate`` is called, the coordinator's
    liveliness token disappears, or the process gets SIGTERM/SIGINT; then it undeclares
    its queryable and token and closes the session. Returns the exit status (0).
    """
    parser = argparse.ArgumentParser(
        prog=f"{name}_node.node", description=f"Serve the {name} component over zenoh."
    )
    parser.add_argument("--run-id", required=True, help="run id in the key expressions")
    parser.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="zenoh endpoint to connect to (repeatable), e.g. "
        "unixsock-stream//tmp/inflatables-ID.sock or tcp/10.0.0.2:7447",
    )
    parser.add_argument(
        "--listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="zenoh endpoint to listen on (repeatable)",
    )
    args = parser.parse_args(argv)
    try:
        _check_name("--run-id", args.run_id)
    except ValueError as error:
        parser.error(str(error))

    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    previous = {s: signal.signal(s, _raise_stop) for s in (signal.SIGTERM, signal.SIGINT)}
    session = None
    try:
        session = open_session(listen=args.listen, connect=args.connect)
        serve_component(session, args.run_id, name, component_factory(), watch_coordinator=True)
    except _Stop:
        pass
    finally:
        if session is not None:
            session.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0


# --------------------------------------------------------------------------- proxy side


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
    :data:`STATE_HANDLES_KEPT` handles.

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
        self.run_id = _check_name("run_id", run_id)
        self.name = _check_name("component", name)
        self.timeout = float(timeout)
        self.messages_sent = 0
        self._next_handle = 0
        self._deferred: list[list] = []
        self._alive = threading.Event()
        self._died = threading.Event()
        self._terminated = False
        self._timed_out = False
        self._pending: queue.SimpleQueue | None = None
        self._lock = threading.Lock()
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
                pending.put(("died", None))

    @property
    def alive(self) -> bool:
        """True once the node's token was seen and as long as it exists."""
        return self._alive.is_set() and not self._died.is_set()

    def wait_alive(self, timeout: float) -> bool:
        """Wait up to ``timeout`` s for the node's liveliness token; True if it is there."""
        return self._alive.wait(timeout) and not self._died.is_set()

    def close(self) -> None:
        """Stop watching the node's liveliness (the node itself is not touched).

        Queued state commands are not sent: call :meth:`flush` first if the node's state
        matters after this proxy (e.g. another proxy takes the node over).
        """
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
        replies: queue.SimpleQueue = queue.SimpleQueue()
        self._pending = replies
        try:
            with _sent_lock:
                _sent_messages[(self.run_id, self.name)] += 1
            self.messages_sent += 1
            start = time.monotonic()
            self.session.get(
                key,
                zenoh.handlers.Callback(
                    lambda reply: replies.put(("reply", reply)),
                    lambda: replies.put(("done", None)),
                    indirect=False,
                ),
                payload=payload,
                timeout=timeout,
                consolidation=zenoh.ConsolidationMode.NONE,
                congestion_control=zenoh.CongestionControl.BLOCK,
            )
            answer = None
            backstop = start + timeout + 1.0  # zenoh's own timeout comes first
            died_at = None
            while answer is None:
                try:
                    # short waits: a signal (Ctrl-C) delivered to another thread is
                    # handled within 0.1 s rather than at the end of the call
                    kind, item = replies.get(timeout=0.1)
                except queue.Empty:
                    if died_at is not None and time.monotonic() > died_at + DIED_GRACE:
                        raise self._died_error(call) from None
                    if time.monotonic() < backstop:
                        continue
                    kind, item = "done", None
                if kind == "died":
                    # A node that replied and then left (terminate) is not dead for
                    # this call: zenoh may deliver the token's removal (control
                    # priority) before the reply (data priority), so wait a little.
                    died_at = time.monotonic()
                elif kind == "reply":
                    answer = item
                elif kind == "done":
                    if died_at is not None or self._died.wait(0.05 if self.alive else 0.0):
                        raise self._died_error(call)
                    elapsed = time.monotonic() - start
                    if elapsed >= 0.9 * timeout:
                        raise NodeTimeout(self._timeout_message(call, timeout))
                    raise NodeUnavailable(
                        f"{self.name}.{call} of run {self.run_id}: no node serves {key!r}"
                    )
        finally:
            self._pending = None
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
        if not isinstance(message, dict) or "ok" not in message:
            raise ProtocolError(f"{self.name}.{call}: reply is not a protocol map")
        if message.get("version") != PROTOCOL_VERSION:
            raise ProtocolError(
                f"{self.name}.{call}: reply has protocol version {message.get('version')!r}, "
                f"expected {PROTOCOL_VERSION}"
            )
        if message["ok"]:
            return message.get("result")
        error_type = str(message.get("error", "RemoteError"))
        cls = RemoteValueError if error_type == "ValueError" else RemoteError
        deferred = message.get("deferred")
        failed, sent_with = call, None
        if isinstance(deferred, list) and deferred:
            failed, sent_with = str(deferred[0]), call
        raise cls(
            self.name,
            failed,
            error_type,
            str(message.get("message", "")),
            str(message.get("traceback", "")),
            sent_with=sent_with,
        )

    def call(self, call: str, *args: Any, timeout: float | None = None) -> Any:
        """Call ``call`` on the node with positional ``args`` (names from :data:`CALLS`).

        The message also carries the queued state commands (see the class docstring).
        ``timeout`` (s) replaces the proxy's call timeout for this call.
        """
        names = CALLS[call]
        if len(args) != len(names):
            raise TypeError(f"{call} takes {len(names)} arguments {list(names)}")
        message = {"version": PROTOCOL_VERSION, "args": dict(zip(names, args, strict=True))}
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

"""Messages of the wire protocol, without zenoh (docs/design.md#wire-protocol).

The message schema and its version (:data:`PROTOCOL_VERSION`, :data:`CALLS`), the
encoding of numpy arrays (:func:`encode`, :func:`decode`), the checks of a request on
the node (:func:`parse_request`, :func:`error_reply`) and of a reply on the proxy
(:func:`reply_result`), and the error types of a remote call. This module imports
msgpack and numpy only: it loads and tests without zenoh.

Messages
--------
A call is a zenoh query on ``inflatables/<run_id>/<component>/<call>`` whose payload is
the msgpack map ``{"version": PROTOCOL_VERSION, "run_id": run_id, "args": {name: value, ...}}`` with
the argument names of :data:`CALLS` (``"run_id"`` is optional: a node refuses a request
that names another run), and optionally ``"deferred": [[call, handle], ...]``:
state commands (``"get_state"``: save the component's state as ``handle``;
``"set_state"``: restore the state saved as ``handle``) that the node executes, in order,
before the call itself. The node answers with exactly one reply:
``{"version", "ok": True, "result": ...}`` on success, or an error reply
``{"version", "ok": False, "error": <type name>, "message": str, "traceback": str}`` for
an unknown call, a version mismatch, another run id, a malformed payload, wrong
arguments, or an exception raised by the component. When a deferred command fails, the
reply also has
``"deferred": [call, handle]`` naming it, and neither the later deferred commands nor
the call are executed. An error never stops the node. Every reply of a node also
carries ``"peak_memory"``: the node process's peak resident memory so far, in bytes
(:func:`peak_memory`), which the proxy keeps (the run's summary reports it).

A numpy array travels as ``{"__ndarray__": True, "dtype": dtype.str, "shape": [...],
"bytes": C-order raw bytes}`` (``"scalar": True`` for a numpy scalar), so every dtype
with a fixed item size round-trips bit-exactly, byte order included. Python floats are
msgpack float64 (bit-exact, NaN and -0.0 included); bytes pass through as msgpack bin;
tuples arrive as lists.

State tokens never leave the node: the proxy numbers the states itself (0, 1, 2, ...),
``get_state`` stores the component's token in the node under that integer handle and
``set_state`` restores it. The node keeps the last
:data:`inflatables.wire.server.STATE_HANDLES_KEPT` handles. Because the proxy chooses the
handle, neither command needs an answer: :class:`inflatables.wire.proxy.RemoteComponent` sends
them deferred, with its next call (no round trip of their own).
"""

from __future__ import annotations

import math
import resource
import sys
from typing import Any

import msgpack
import numpy as np

PROTOCOL_VERSION = 2
"""Version of the message schema; a node rejects any other version with an error reply."""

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


# --------------------------------------------------------------------------- errors


class TransportError(RuntimeError):
    """Base class of every failure of a remote call."""


class ProtocolError(TransportError):
    """A message that does not follow the schema (malformed payload, wrong version)."""


class RequestRefused(ProtocolError):
    """A request that the node answers with a protocol error reply (:func:`parse_request`).

    Attributes
    ----------
    error_type : str
        ``"UnknownCall"``, ``"VersionMismatch"``, ``"WrongRun"``, ``"MalformedMessage"``
        or ``"BadArguments"``: the ``"error"`` of the reply; the message is ``str(self)``.
    """

    def __init__(self, error_type: str, message: str) -> None:
        super().__init__(message)
        self.error_type = error_type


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


# --------------------------------------------------------------------------- checks


def make_request(
    call: str, args: tuple | list, deferred: list | None = None, run_id: str | None = None
) -> dict:
    """The request map of ``call`` with positional ``args`` (names from :data:`CALLS`).

    ``deferred``: the ``[call, handle]`` state commands it carries, if any; ``run_id``:
    the run it is meant for (``"run_id"``, checked by the node), if given.

    Raises
    ------
    TypeError
        For a wrong number of arguments.
    """
    names = CALLS[call]
    if len(args) != len(names):
        raise TypeError(f"{call} takes {len(names)} arguments {list(names)}")
    message = {"version": PROTOCOL_VERSION, "args": dict(zip(names, args, strict=True))}
    if deferred:
        message["deferred"] = deferred
    if run_id is not None:
        message["run_id"] = run_id
    return message


def parse_request(
    call: str, payload: bytes, run_id: str | None = None
) -> tuple[list, list[list]]:
    """Check the request payload of ``call``, as a node does before executing anything.

    ``run_id``: the node's run; a request whose optional ``"run_id"`` names another run
    is refused (the key expression already holds the run id, so only a request built for
    another run and sent on this run's key has one).

    Returns
    -------
    args : list
        The call's arguments, in the order of :data:`CALLS`.
    deferred : list of [call, handle]
        The state commands to execute before the call, in order (the handles are not
        checked here: a bad handle fails as that command, with a ``ValueError``).

    Raises
    ------
    RequestRefused
        For an unknown call, a payload that is not a msgpack map, a version other than
        :data:`PROTOCOL_VERSION`, another run's ``"run_id"``, wrong argument names (or
        names that are not strings), or a malformed ``"deferred"``;
        its ``error_type`` and message make the node's error reply.
    """
    if call not in CALLS:
        raise RequestRefused("UnknownCall", f"unknown call {call!r}; accepted: {', '.join(CALLS)}")
    try:
        message = decode(payload)
    except ProtocolError as error:
        raise RequestRefused("MalformedMessage", str(error)) from None
    if not isinstance(message, dict):
        raise RequestRefused("MalformedMessage", "the payload must be a msgpack map")
    version = message.get("version")
    if version != PROTOCOL_VERSION:
        raise RequestRefused(
            "VersionMismatch",
            f"protocol version {version!r} not understood; this node speaks version "
            f"{PROTOCOL_VERSION}",
        )
    if run_id is not None and message.get("run_id", run_id) != run_id:
        raise RequestRefused(
            "WrongRun",
            f"the request is for run {message.get('run_id')!r}; this node serves run "
            f"{run_id!r}",
        )
    args = message.get("args", {})
    expected = CALLS[call]
    if not isinstance(args, dict) or sorted(map(repr, args)) != sorted(map(repr, expected)):
        got = sorted(map(str, args)) if isinstance(args, dict) else type(args).__name__
        raise RequestRefused(
            "BadArguments", f"{call} takes the arguments {list(expected)}, got {got}"
        )
    deferred = message.get("deferred", [])
    if not isinstance(deferred, list) or not all(
        isinstance(item, list) and len(item) == 2 and item[0] in STATE_CALLS for item in deferred
    ):
        raise RequestRefused(
            "MalformedMessage",
            f"'deferred' must be a list of [call, handle] with call in {list(STATE_CALLS)}",
        )
    return [args[name] for name in expected], deferred


def peak_memory() -> int:
    """The peak resident memory of this process so far, in bytes (getrusage's ru_maxrss,
    which Linux gives in KiB and macOS in bytes)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(peak if sys.platform == "darwin" else peak * 1024)


def ok_reply(result: Any) -> dict:
    """The reply map of a call that succeeded."""
    return {"version": PROTOCOL_VERSION, "ok": True, "result": result}


def error_reply(error_type: str, message: str, tb: str = "") -> dict:
    """The reply map of a call that failed (``tb``: the node's formatted traceback)."""
    return {
        "version": PROTOCOL_VERSION,
        "ok": False,
        "error": error_type,
        "message": message,
        "traceback": tb,
    }


def reply_result(component: str, call: str, message: Any) -> Any:
    """The result of a decoded reply to ``component.call``, or its error raised.

    Raises
    ------
    ProtocolError
        For a reply that is not a protocol map or has another version.
    RemoteValueError, RemoteError
        For an error reply (a ``ValueError`` on the node, or any other error); for a
        failed deferred command, ``call`` is that command and ``sent_with`` the call.
    """
    if not isinstance(message, dict) or "ok" not in message:
        raise ProtocolError(f"{component}.{call}: reply is not a protocol map")
    if message.get("version") != PROTOCOL_VERSION:
        raise ProtocolError(
            f"{component}.{call}: reply has protocol version {message.get('version')!r}, "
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
        component,
        failed,
        error_type,
        str(message.get("message", "")),
        str(message.get("traceback", "")),
        sent_with=sent_with,
    )

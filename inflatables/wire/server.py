"""The node side: serve one component's calls over zenoh (docs/design.md#wire-protocol).

:func:`serve_component` answers the component calls of one component, one at a time,
on the calling thread; :class:`Stop` and :func:`raise_stop` are the signal handling
that ends it in a node process (:func:`inflatables.wire.node.node_main`). The checks of a
request and the reply maps are :mod:`inflatables.wire.codec`.
"""

from __future__ import annotations

import collections
import signal
import threading
import traceback
from collections.abc import Callable
from typing import Any

import zenoh

from inflatables.wire.codec import (
    STATE_CALLS,
    RequestRefused,
    encode,
    error_reply,
    ok_reply,
    parse_request,
    peak_memory,
)
from inflatables.wire.keys import COORDINATOR, alive_key, calls_key

QUEUED_CALLS = 16
"""Calls a node's channel holds while it executes one (a coordinator sends one at a time)."""

STATE_HANDLES_KEPT = 256
"""How many ``get_state`` handles a node keeps (the oldest are forgotten first)."""


class Stop(BaseException):
    """Raised by the node's signal handler (:func:`raise_stop`) to leave the serve loop."""


_stop_signal: list[str] = []  # the signal raise_stop handled, once it has


def raise_stop(signum: int, frame: Any) -> None:
    """Signal handler for SIGTERM and SIGINT: ignore further ones, raise :class:`Stop`.

    The signal is also remembered (:func:`stop_if_signalled`): a Python signal handler runs
    wherever the main thread is, and an exception raised inside a ctypes callback is
    printed and dropped ("Exception ignored on calling ctypes callback function"), which is
    where numba's loading of cached kernels (llvmlite's object cache) spends much of its
    time. A node told to stop during its warm-up then went on serving, deaf to signals.
    """
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    name = signal.Signals(signum).name
    _stop_signal[:] = [name]
    raise Stop(name)


def stop_if_signalled() -> None:
    """Raise :class:`Stop` if :func:`raise_stop` handled a signal whose Stop was dropped."""
    if _stop_signal:
        raise Stop(_stop_signal[0])


class _Server:
    """Executes the queued calls of one component on the serving (main) thread."""

    def __init__(self, component: Any, run_id: str | None = None) -> None:
        self.component = component
        self.run_id = run_id
        self.states: collections.OrderedDict[int, Any] = collections.OrderedDict()
        self.terminated = False

    def answer(self, call: str, payload: bytes) -> dict:
        try:
            args, deferred = parse_request(call, payload, self.run_id)
        except RequestRefused as refused:
            return error_reply(refused.error_type, str(refused))
        except Exception as error:  # a check that did not foresee this payload
            return error_reply("MalformedMessage", f"{type(error).__name__}: {error}",
                               traceback.format_exc())
        for item in deferred:
            try:
                self.dispatch(item[0], item[1:])
            except Exception as error:
                reply = error_reply(type(error).__name__, str(error), traceback.format_exc())
                reply["deferred"] = item
                return reply
        try:
            result = self.dispatch(call, args)
        except Exception as error:
            return error_reply(type(error).__name__, str(error), traceback.format_exc())
        return ok_reply(result)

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
    warm_up: Callable[[], None] | None = None,
) -> None:
    """Serve the component calls of ``component`` under ``name`` until it is terminated.

    One queryable on ``inflatables/<run_id>/<name>/*`` receives every call into zenoh's
    channel, and the calling thread (the node's main thread) takes them from it, decodes,
    runs the component and replies, one call at a time, in arrival order. The
    liveliness token ``inflatables/<run_id>/<name>/alive`` is declared after the
    queryable and undeclared with it on return.

    Parameters
    ----------
    session : zenoh.Session
        An open session (see :func:`inflatables.wire.session.open_session`); left open on return.
    run_id, name : str
        The run and the component name in the key expressions.
    component : object
        Any object with the component API (docs/design.md#components).
    stop : threading.Event, optional
        Serving also ends when this event is set (checked at least every 0.1 s).
    watch_coordinator : bool
        Also stop when the coordinator's liveliness token of this run, once seen,
        disappears (a node outlives no coordinator).
    warm_up : callable, optional
        Called once when the token is declared, before the first call is taken (calls
        that arrive meanwhile wait in the channel), e.g. to load the component's
        compiled kernels while the coordinator starts the other nodes.

    Returns when ``terminate`` has been answered, ``stop`` is set, or the coordinator is
    gone; exceptions of the serving thread (e.g. from a signal handler) propagate after
    the queryable and the token are undeclared.
    """
    server = _Server(component, run_id)
    # The queries wait in zenoh's own channel and this thread blocks in its recv() (the
    # GIL released; signals still interrupt it): no Python callback runs on zenoh's
    # threads per call, which saves a thread hand-off (0.03-0.04 ms a call measured).
    # Undeclaring the queryable closes the channel and ends the wait: that is how the
    # coordinator's disappearance and the stop event end serving.
    queryable = session.declare_queryable(calls_key(run_id, name),
                                          zenoh.handlers.FifoChannel(QUEUED_CALLS))
    calls = queryable.handler
    closing = threading.Lock()
    closed = threading.Event()

    def close_calls() -> None:
        with closing:
            if not closed.is_set():
                closed.set()
                queryable.undeclare()

    watcher = None
    if watch_coordinator:

        def on_coordinator(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.DELETE:
                # not on zenoh's callback thread: undeclaring from there can wait on it
                threading.Thread(target=close_calls, name=f"{name}-close", daemon=True).start()

        watcher = session.liveliness().declare_subscriber(
            alive_key(run_id, COORDINATOR), on_coordinator, history=True
        )
    if stop is not None:

        def watch_stop() -> None:
            while not closed.is_set():
                if stop.wait(0.1):
                    close_calls()

        threading.Thread(target=watch_stop, name=f"{name}-stop", daemon=True).start()
    token = session.liveliness().declare_token(alive_key(run_id, name))
    try:
        if warm_up is not None:
            warm_up()
        while not server.terminated:
            stop_if_signalled()
            try:
                query = calls.recv()
            except zenoh.ZError:  # the channel closed: the queryable was undeclared
                break
            with query:
                call = str(query.key_expr).rsplit("/", 1)[-1]
                payload = query.payload.to_bytes() if query.payload is not None else b""
                reply = server.answer(call, payload)
                reply["peak_memory"] = peak_memory()
                try:
                    data = encode(reply)
                except Exception as error:  # TypeError, OverflowError (int > 64 bits), ...
                    data = encode(error_reply("UnencodableResult",
                                              f"{type(error).__name__}: {error}"))
                query.reply(query.key_expr, data)
    finally:
        token.undeclare()
        if watcher is not None:
            watcher.undeclare()
        close_calls()

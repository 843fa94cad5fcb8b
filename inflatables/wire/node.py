"""A node's command line: the whole body of ``structure_node.node`` and ``fluid_node.node``.

A numerical package's node entry point passes its component class, e.g.
``node_main("structure", StructureComponent, argv)``; this package never imports the
numerical packages itself (docs/design.md#wire-protocol).
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

import zenoh

from inflatables.wire.keys import COORDINATOR, KEY_PREFIX, alive_key, check_name
from inflatables.wire.server import Stop, raise_stop, serve_component
from inflatables.wire.session import error_text, open_session

OTHER_RUN_QUERIES = 30
"""Seconds for which a waiting node asks for other runs' coordinators once a second."""

COORDINATOR_PID_VARIABLE = "INFLATABLES_COORDINATOR_PID"
"""Environment variable by which the launcher gives the nodes it starts its own pid."""

_PR_SET_PDEATHSIG = 1  # prctl(2) option: the signal a process gets when its parent dies


def leave_with_the_coordinator() -> bool:
    """For a node started by the launcher (``COORDINATOR_PID_VARIABLE`` is set): ask the
    kernel (Linux ``prctl(PR_SET_PDEATHSIG, SIGTERM)``) to end this process with SIGTERM
    when its parent, the coordinator, dies; False if the coordinator is gone already (its
    pid is neither the parent's nor alive), True otherwise (also where prctl is not
    available: then the coordinator's liveliness token is the only watch).

    The liveliness watch of :func:`inflatables.wire.server.serve_component` misses a coordinator
    that died before the node saw its token at all (a kill -9 during the node's start);
    this does not.
    """
    expected = os.environ.get(COORDINATOR_PID_VARIABLE)
    if not expected:
        return True
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if str(os.getppid()) == expected:
        return True
    try:  # started through a wrapper (a shell script): is the coordinator itself alive?
        os.kill(int(expected), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, ValueError):
        pass
    return True


def exit_node(code: int) -> NoReturn:
    """End a node's process with exit status ``code`` without the interpreter's teardown.

    :func:`node_main` has released all the node holds (its queryable, token and session)
    by the time it returns; what the teardown would add is the finalisation of the
    modules (numba, llvmlite, scipy, zenoh): 0.16 s from the closed session to the process
    gone, against 0.013 s this way, and the coordinator waits for that at the end of
    every run. The output streams and logging are flushed first. An exception that
    escapes ``node_main`` never gets here and ends the process as usual, traceback and
    all.
    """
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError):
            stream.flush()
    os._exit(code)


def node_main(
    name: str,
    component_factory: Callable[[], Any],
    argv: Sequence[str] | None = None,
    warm_up: Callable[[], None] | None = None,
) -> int:
    """Run one node: parse ``--run-id/--connect/--listen``, serve, close cleanly.

    ``warm_up`` (optional) runs once when the node is alive, before it takes its first
    call (:func:`inflatables.wire.server.serve_component`), e.g. a tiny computation that loads
    (after an installation: compiles) the component's compiled kernels: the nodes of a
    run then load theirs at the same time, and not one after the other inside their
    first calls.

    The BLAS of the process is limited to one thread (three processes share the
    machine's cores). The node serves until ``terminate`` is called, the coordinator's
    liveliness token disappears, or the process gets SIGTERM/SIGINT; then it undeclares
    its queryable and token and closes the session. Returns the exit status (0).

    On standard error it says what it waits for (the coordinator of the run, on which
    endpoints), then when the coordinator is there and when it is gone. Without any
    ``--connect`` or ``--listen`` endpoint nothing could reach the node: exit status 2,
    like an endpoint that cannot be opened (one line, zenoh's reason).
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
        check_name("--run-id", args.run_id)
    except ValueError as error:
        parser.error(str(error))
    if not args.connect and not args.listen:
        parser.error(
            "give --connect ENDPOINT (the coordinator's, e.g. tcp/HOST:7447) or --listen "
            "ENDPOINT: with neither, nothing can reach this node"
        )

    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    previous = {s: signal.signal(s, raise_stop) for s in (signal.SIGTERM, signal.SIGINT)}
    session = None
    where = "; ".join(
        f"{what} {' '.join(endpoints)}"
        for what, endpoints in (("connect to", args.connect), ("listen on", args.listen))
        if endpoints
    )
    coordinator = alive_key(args.run_id, COORDINATOR)

    def say(text: str) -> None:
        # one write of the whole line: zenoh's thread says things too (on_coordinator)
        print(f"{name} node, run {args.run_id}: {text}\n", end="", file=sys.stderr,
              flush=True)

    others_said: set[str] = set()

    def on_coordinator(sample: zenoh.Sample) -> None:
        # every run's coordinator token (inflatables/<run id>/coordinator/alive): a node
        # started with a wrong --run-id says so (once per run) instead of waiting in silence
        other = str(sample.key_expr).split("/")[1]
        if other != args.run_id:
            if sample.kind == zenoh.SampleKind.PUT and other not in others_said:
                others_said.add(other)
                say(f"the coordinator here is of run {other}, not of run {args.run_id}: "
                    f"restart this node with --run-id {other} if it is meant for that run")
        elif sample.kind == zenoh.SampleKind.PUT:
            say("the coordinator is here; serving")
        else:
            say("the coordinator is gone; stopping")

    try:
        if not leave_with_the_coordinator():
            say("the coordinator that started this node is gone; not serving")
            return 0
        try:
            session = open_session(listen=args.listen, connect=args.connect)
        except zenoh.ZError as error:
            say(f"cannot open the endpoints ({where}): {error_text(error)}")
            return 2
        component = component_factory()
        every_coordinator = f"{KEY_PREFIX}/*/{COORDINATOR}/alive"
        watcher = session.liveliness().declare_subscriber(every_coordinator, on_coordinator,
                                                          history=True)
        # The subscriber's history is what the session knew when it was declared: a token
        # of a peer reached a little later (the connection still being made) came as no
        # sample in some starts. Asking again for a while closes that gap.
        asked = threading.Event()

        def ask_again() -> None:
            for _ in range(OTHER_RUN_QUERIES):
                if asked.wait(1.0):
                    return
                with contextlib.suppress(zenoh.ZError):
                    for reply in session.liveliness().get(every_coordinator, timeout=1.0):
                        if reply.ok is not None:
                            on_coordinator(reply.ok)

        asker = threading.Thread(target=ask_again, name="other-runs", daemon=True)
        asker.start()
        say(f"waiting for the coordinator (its liveliness token {coordinator}; {where})")
        try:
            serve_component(session, args.run_id, name, component, watch_coordinator=True,
                            warm_up=warm_up)
        finally:
            asked.set()
            asker.join()
            watcher.undeclare()
    except Stop:
        pass
    finally:
        # Leaving: a stop signal now (the launcher signals every node still running once
        # the run is over) would raise Stop out of the session's close, and the node would
        # end with a traceback and the interpreter's teardown.
        try:
            for s in previous:
                signal.signal(s, signal.SIG_IGN)
        except Stop:  # it came just now; raise_stop has ignored further signals itself
            pass
        if session is not None:
            session.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0

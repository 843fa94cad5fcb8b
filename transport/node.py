"""A node's command line: the whole body of ``structure_node.node`` and ``fluid_node.node``.

A numerical package's node entry point passes its component class, e.g.
``node_main("structure", StructureComponent, argv)``; this package never imports the
numerical packages itself (docs/design.md#wire-protocol).
"""

from __future__ import annotations

import argparse
import signal
from collections.abc import Callable, Sequence
from typing import Any

from transport.keys import check_name
from transport.server import Stop, raise_stop, serve_component
from transport.session import open_session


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
        check_name("--run-id", args.run_id)
    except ValueError as error:
        parser.error(str(error))

    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    previous = {s: signal.signal(s, raise_stop) for s in (signal.SIGTERM, signal.SIGINT)}
    session = None
    try:
        session = open_session(listen=args.listen, connect=args.connect)
        serve_component(session, args.run_id, name, component_factory(), watch_coordinator=True)
    except Stop:
        pass
    finally:
        if session is not None:
            session.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0

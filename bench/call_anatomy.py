"""Anatomy of one remote call: where the time of a ``do_step`` over zenoh goes.

A node process serves a stand-in component whose ``do_step`` returns at once an answer of
the structure's size (the paper's 129 interface points: X, U, panel_flux, dofs); the
coordinator side calls it through the real proxy (``inflatables.wire.proxy.RemoteComponent``)
and server (``inflatables.wire.server.serve_component``). Both clocks are CLOCK_MONOTONIC, so
the stamps taken in the two processes are comparable; the component stamps its entry and
exit and sends them back. Printed: median microseconds per part over the calls, and for
comparison the bare zenoh round trip (a queryable that echoes the payload, no protocol).

    python bench/call_anatomy.py [--calls 3000]

Parts: "to the node" is from the proxy's call to the component's entry (encode, zenoh's
get, transport, the node waking up, decode and checks); "back" from the component's exit
to the proxy's return (the reply encoded, transport, the coordinator waking up, decode).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

import numpy as np
import zenoh

from inflatables.wire.proxy import RemoteComponent
from inflatables.wire.server import serve_component
from inflatables.wire.session import open_session

POINTS = 129  # the paper's interface points (64 elements, k = 2, plus the hinge refinements)


class StandIn:
    """Answers ``do_step`` at once with arrays of the structure's size and its own stamps."""

    def __init__(self) -> None:
        self.answer = {"status": "ok", "message": "", "X": np.zeros((POINTS, 2)),
                       "U": np.zeros((POINTS, 2)), "panel_flux": np.zeros(POINTS - 1),
                       "dofs": np.zeros((65, 4)), "pressure": 1.0, "volume": 1.0,
                       "newton_iterations": 3, "max_strain": 0.0}

    def do_step(self, t: float, dt: float, inputs: dict) -> dict:
        entered = time.perf_counter()
        return {**self.answer, "entered": entered, "left": time.perf_counter()}

    def terminate(self) -> None:
        pass


def serve(endpoint: str, run_id: str) -> None:
    session = open_session(connect=[endpoint])
    echo = session.declare_queryable(f"echo/{run_id}",
                                     zenoh.handlers.Callback(_echo, indirect=False))
    try:
        serve_component(session, run_id, "structure", StandIn())
    finally:
        echo.undeclare()
        session.close()


def _echo(query: zenoh.Query) -> None:
    with query:
        query.reply(query.key_expr, query.payload.to_bytes())


def measure(session: zenoh.Session, run_id: str, calls: int) -> None:
    node = RemoteComponent(session, run_id, "structure")
    if not node.wait_alive(30.0):
        raise SystemExit("the node did not come up")
    inputs = {"traction": np.zeros((POINTS, 2)), "target_volume": 1.0}
    parts: dict[str, list[float]] = {"to the node": [], "in the component": [], "back": [],
                                     "whole call": []}
    for _ in range(calls):
        start = time.perf_counter()
        out = node.do_step(0.0, 0.44, inputs)
        end = time.perf_counter()
        parts["to the node"].append(out["entered"] - start)
        parts["in the component"].append(out["left"] - out["entered"])
        parts["back"].append(end - out["left"])
        parts["whole call"].append(end - start)
    payload = bytes(8 * POINTS * 2 + 200)
    echoes = []
    for _ in range(calls):
        start = time.perf_counter()
        replies = session.get(f"echo/{run_id}", payload=payload, timeout=10.0)
        replies.recv()
        echoes.append(time.perf_counter() - start)
    node.terminate()
    node.close()
    skip = calls // 10  # the first calls warm the caches up
    print(f"one do_step over zenoh (unix socket), median of {calls - skip} calls, microseconds")
    for name, values in parts.items():
        print(f"  {name:<18} {1e6 * statistics.median(values[skip:]):8.1f}")
    print(f"  {'bare zenoh echo':<18} {1e6 * statistics.median(echoes[skip:]):8.1f}"
          "   (a queryable that returns the payload: no protocol, no component)")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=3000)
    parser.add_argument("--serve", nargs=2, metavar=("ENDPOINT", "RUN_ID"),
                        help=argparse.SUPPRESS)  # the node process
    args = parser.parse_args(argv)
    if args.serve:
        serve(*args.serve)
        return
    run_id = f"anatomy{os.getpid()}"
    endpoint = f"unixsock-stream//tmp/inflatables-{run_id}.sock"
    session = open_session(listen=[endpoint])  # as the launcher: the nodes connect
    node = subprocess.Popen([sys.executable, __file__, "--serve", endpoint, run_id])
    try:
        measure(session, run_id, args.calls)
    finally:
        node.terminate()
        node.wait(10)
        session.close()
        for suffix in ("", ".lock"):
            path = f"/tmp/inflatables-{run_id}.sock{suffix}"
            if os.path.exists(path):
                os.remove(path)


if __name__ == "__main__":
    main()

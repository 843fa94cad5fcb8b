"""How fast faults are seen: the timings the fault tests used to assert, measured here.

The tests (tests/unit/coordinator/test_launcher.py, tests/unit/wire/test_server_and_proxy.py)
now assert what happened (NodeDied rather than NodeTimeout, nothing sent to a dead node,
exit statuses); the durations are printed here, each the median of ``--runs`` launches
of the fake node of tests/fake_node.py, and as a ratio to the baseline measured in the
same process: one ordinary ``do_step`` round trip.

    python bench/fault_latency.py [--runs 5]

Rows: a node SIGKILLed 0.3 s into a 20 s call, seconds from the kill to NodeDied (the
call timeout is 30 s); a call to a node known dead, until its NodeDied (nothing is sent);
a hung call with a 0.5 s call timeout, seconds to NodeTimeout; the launcher's exit after
a hung call, with the node stopped by SIGTERM (grace 5 s).
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import fake_node  # noqa: E402

from coordinator.run.claims import new_run_id  # noqa: E402
from coordinator.run.launcher import launch_nodes  # noqa: E402
from inflatables.wire.codec import NodeDied, NodeTimeout  # noqa: E402

FAKE = {"fake": fake_node.command()}


def _round_trip() -> float:
    with launch_nodes(new_run_id(), ["fake"], commands=FAKE) as nodes:
        nodes["fake"].do_step(0.0, 1.0, {})
        start = time.perf_counter()
        nodes["fake"].do_step(0.0, 1.0, {})
        return time.perf_counter() - start


def _death() -> tuple[float, float]:
    with launch_nodes(new_run_id(), ["fake"], commands=FAKE, call_timeout=30.0) as nodes:
        pid = nodes.processes[0].pid
        killed = []
        timer = threading.Timer(0.3, lambda: (killed.append(time.perf_counter()),
                                              os.kill(pid, signal.SIGKILL)))
        timer.start()
        try:
            nodes["fake"].do_step(0.0, 1.0, {"sleep": 20.0})
        except NodeDied:
            seen = time.perf_counter() - killed[0]
        start = time.perf_counter()
        try:
            nodes["fake"].initialize(0.0)
        except NodeDied:
            refused = time.perf_counter() - start
        return seen, refused


def _hang() -> tuple[float, float]:
    with launch_nodes(new_run_id(), ["fake"], commands=FAKE, call_timeout=0.5) as nodes:
        start = time.perf_counter()
        try:
            nodes["fake"].do_step(0.0, 1.0, {"sleep": 30.0})
        except NodeTimeout:
            timed_out = time.perf_counter() - start
        stop = time.perf_counter()
    return timed_out, time.perf_counter() - stop


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5)
    runs = parser.parse_args().runs
    baseline = statistics.median(_round_trip() for _ in range(runs))
    deaths = [_death() for _ in range(runs)]
    hangs = [_hang() for _ in range(runs)]
    rows = [("do_step round trip (baseline)", baseline),
            ("SIGKILL to NodeDied", statistics.median(d[0] for d in deaths)),
            ("call to a dead node refused", statistics.median(d[1] for d in deaths)),
            ("hung call to NodeTimeout (0.5 s)", statistics.median(h[0] for h in hangs)),
            ("launcher exit after a hung call", statistics.median(h[1] for h in hangs))]
    print(f"| what ({runs} runs, median) | seconds | / baseline |")
    print("|---|---|---|")
    for name, seconds in rows:
        print(f"| {name} | {seconds:.4g} | {seconds / baseline:.3g} |")


if __name__ == "__main__":
    main()

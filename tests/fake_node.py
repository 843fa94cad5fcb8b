"""A small fake component and its node, to test the transport without the numerics.

Run as a node: ``python fake_node.py NAME --run-id ID --connect ENDPOINT``.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np


class FakeComponent:
    """Component API with observable behaviour: echoes, counts, sleeps or raises on request.

    ``do_step(t, dt, inputs)`` returns ``{"status": "ok", "time": t + dt, "echo": inputs,
    "count": steps so far, "pid": os.getpid()}``; ``inputs["sleep"]`` seconds of sleep
    make it hang, ``inputs["fail"]`` makes it raise ``ValueError(inputs["fail"])``.
    """

    def __init__(self) -> None:
        self.count = 0
        self.config = None

    def instantiate(self, config):
        self.config = config
        return {"can_get_set_state": True, "pid": os.getpid(), "config": config}

    def initialize(self, t0):
        return {"t0": t0, "X": np.zeros((3, 2))}

    def do_step(self, t, dt, inputs):
        if "sleep" in inputs:
            time.sleep(inputs["sleep"])
        if "fail" in inputs:
            raise ValueError(inputs["fail"])
        self.count += 1
        return {
            "status": "ok",
            "time": t + dt,
            "echo": inputs,
            "count": self.count,
            "pid": os.getpid(),
        }

    def get_state(self):
        return {"count": self.count}

    def set_state(self, token):
        self.count = token["count"]

    def serialize_state(self):
        return self.count.to_bytes(8, "little")

    def deserialize_state(self, data):
        self.count = int.from_bytes(data, "little")

    def terminate(self):
        self.config = None


def command(name: str = "fake") -> list[str]:
    """argv prefix that starts this fake node serving as ``name`` (for ``commands=``)."""
    return [sys.executable, os.path.abspath(__file__), name]


if __name__ == "__main__":
    # Run as a script (also without the launcher's PYTHONPATH): import this source tree's
    # transport, not an installed copy.
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from inflatables.wire.node import node_main

    time.sleep(float(os.environ.get("FAKE_NODE_START_DELAY", "0")))  # a slow start
    raise SystemExit(node_main(sys.argv[1], FakeComponent, sys.argv[2:]))

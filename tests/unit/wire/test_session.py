"""Sessions talk to the endpoints they are given and to nothing else."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
import time
import uuid

import zenoh

from inflatables.wire.session import open_session

HANG_GUARD = 60.0
"""Seconds after which a wait below gives up: it only guards against hanging, it times
nothing (the waits end on events: sessions connected)."""


def _gossiping_session(listen: list[str], connect: list[str]) -> zenoh.Session:
    """A session as ``open_session`` opens one, but with zenoh's default gossip scouting on."""
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("connect/endpoints", json.dumps(connect))
    return zenoh.open(config)


def _peers(session: zenoh.Session) -> set[str]:
    return {str(zid) for zid in session.info.peers_zid()}


def _wait_for(condition, what: str) -> None:
    deadline = time.monotonic() + HANG_GUARD
    while not condition():
        assert time.monotonic() < deadline, what
        time.sleep(0.01)


def test_a_node_does_not_connect_to_the_peers_the_coordinator_knows() -> None:
    """Two nodes connect to one coordinator; the first also listens (as a node started with
    --listen does). With zenoh's gossip scouting (its default) the second node learns the
    first one's endpoint from the coordinator and connects to it too; and a node whose
    session opens after a peer became known waits for it (up to zenoh's scouting delay,
    0.5 s, which was half of a run's node start-up). The run is a star: each node talks
    to the coordinator only.

    The same star opened with gossip on at the same time is the control: once its second
    node has connected to its first (the event waited for), gossip had its time, and the
    sessions of ``open_session`` must still be a star."""
    run = uuid.uuid4().hex[:12]
    # in the system's temporary folder, as the launcher's: a unix socket path has at most
    # 107 bytes, which a deep pytest tmp_path can exceed
    sockets = [os.path.join(tempfile.gettempdir(), f"inflatables-test-{run}-{who}.sock")
               for who in ("coordinator", "node", "gossip-coordinator", "gossip-node")]
    coordinator_endpoint, node_endpoint, *gossip_endpoints = (
        f"unixsock-stream/{path}" for path in sockets)
    sessions = []
    try:
        coordinator = open_session(listen=[coordinator_endpoint])
        gossip_coordinator = _gossiping_session([gossip_endpoints[0]], [])
        sessions += [coordinator, gossip_coordinator]
        first = open_session(listen=[node_endpoint], connect=[coordinator_endpoint])
        gossip_first = _gossiping_session([gossip_endpoints[1]], [gossip_endpoints[0]])
        sessions += [first, gossip_first]
        second = open_session(connect=[coordinator_endpoint])
        gossip_second = _gossiping_session([], [gossip_endpoints[0]])
        sessions += [second, gossip_second]
        _wait_for(lambda: len(_peers(coordinator)) == 2,
                  "the nodes did not reach the coordinator")
        _wait_for(lambda: str(gossip_first.info.zid()) in _peers(gossip_second),
                  "the control: gossip never connected the second node to the first")
        assert _peers(second) == {str(coordinator.info.zid())}
        assert _peers(first) == {str(coordinator.info.zid())}
    finally:
        for session in reversed(sessions):
            session.close()
        for path in sockets:
            for leftover in (path, f"{path}.lock"):
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(leftover)

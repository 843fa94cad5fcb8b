"""Sessions talk to the endpoints they are given and to nothing else."""

from __future__ import annotations

import time
import uuid

from transport.session import open_session


def test_a_node_does_not_connect_to_the_peers_the_coordinator_knows(tmp_path) -> None:
    """Two nodes connect to one coordinator; the first also listens (as a node started with
    --listen does). With zenoh's gossip scouting (its default) the second node learns the
    first one's endpoint from the coordinator and connects to it too; and a node whose
    session opens after a peer became known waits for it (up to zenoh's scouting delay,
    0.5 s, which was half of a run's node start-up). The run is a star: each node talks
    to the coordinator only."""
    run = uuid.uuid4().hex[:8]
    coordinator_endpoint = f"unixsock-stream/{tmp_path}/coordinator-{run}.sock"
    node_endpoint = f"unixsock-stream/{tmp_path}/node-{run}.sock"
    coordinator = open_session(listen=[coordinator_endpoint])
    first = open_session(listen=[node_endpoint], connect=[coordinator_endpoint])
    second = open_session(connect=[coordinator_endpoint])
    try:
        deadline = time.monotonic() + 5.0
        while len(list(coordinator.info.peers_zid())) < 2:
            assert time.monotonic() < deadline, "the nodes did not reach the coordinator"
            time.sleep(0.01)
        time.sleep(0.5)  # with gossip on, the second node has connected to the first by now
        assert [str(z) for z in second.info.peers_zid()] == [str(coordinator.info.zid())]
        assert [str(z) for z in first.info.peers_zid()] == [str(coordinator.info.zid())]
    finally:
        for session in (second, first, coordinator):
            session.close()

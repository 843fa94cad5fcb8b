"""Sessions talk to the endpoints they are given and to nothing else."""

from __future__ import annotations

import contextlib
import os
import tempfile
import time
import uuid

from inflatables.wire.session import open_session


def test_a_node_does_not_connect_to_the_peers_the_coordinator_knows() -> None:
    """Two nodes connect to one coordinator; the first also listens (as a node started with
    --listen does). With zenoh's gossip scouting (its default) the second node learns the
    first one's endpoint from the coordinator and connects to it too; and a node whose
    session opens after a peer became known waits for it (up to zenoh's scouting delay,
    0.5 s, which was half of a run's node start-up). The run is a star: each node talks
    to the coordinator only."""
    run = uuid.uuid4().hex[:12]
    # in the system's temporary folder, as the launcher's: a unix socket path has at most
    # 107 bytes, which a deep pytest tmp_path can exceed
    sockets = [os.path.join(tempfile.gettempdir(), f"inflatables-test-{run}-{who}.sock")
               for who in ("coordinator", "node")]
    coordinator_endpoint, node_endpoint = (f"unixsock-stream/{path}" for path in sockets)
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
        for path in sockets:
            for leftover in (path, f"{path}.lock"):
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(leftover)

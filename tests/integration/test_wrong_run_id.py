"""A node started by hand with a wrong run id says that the coordinator it reached is of
another run, instead of waiting in silence."""

import os
import selectors
import socket
import subprocess
import sys
import uuid

import pytest

from inflatables.wire.keys import COORDINATOR, alive_key
from inflatables.wire.session import open_session

pytestmark = pytest.mark.integration


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def _line_with(stream, text: str, seconds: float) -> tuple[str, str]:
    """Read ``stream`` until a line holds ``text`` (or ``seconds`` without output pass);
    returns that line ("" if none came) and everything read."""
    selector = selectors.DefaultSelector()
    selector.register(stream, selectors.EVENT_READ)
    read = ""
    while selector.select(seconds):
        line = stream.readline()
        if not line:
            break
        read += line
        if text in line:
            return line, read
    return "", read


def test_a_node_of_another_run_id_names_the_coordinator_s_run():
    ours, theirs = f"right-{uuid.uuid4().hex[:8]}", f"wrong-{uuid.uuid4().hex[:8]}"
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    session = open_session(listen=[endpoint])
    token = session.liveliness().declare_token(alive_key(ours, COORDINATOR))
    env = {key: value for key, value in os.environ.items()
           if key != "INFLATABLES_COORDINATOR_PID"}
    node = subprocess.Popen([sys.executable, "-m", "structure_node.node", "--run-id", theirs,
                             "--connect", endpoint], stderr=subprocess.PIPE, text=True,
                            stdin=subprocess.DEVNULL, env=env)
    try:
        line, read = _line_with(node.stderr, "the coordinator here is of run", 60.0)
        assert line == (f"structure node, run {theirs}: the coordinator here is of run {ours}, "
                        f"not of run {theirs}: restart this node with --run-id {ours} if it "
                        "is meant for that run\n"), read
        assert "serving" not in read
    finally:
        node.terminate()
        node.wait(30)
        node.stderr.close()
        token.undeclare()
        session.close()
    assert node.returncode == 0

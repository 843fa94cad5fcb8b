"""Opening a zenoh session on explicit endpoints only (docs/design.md#wire-protocol)."""

from __future__ import annotations

import json
import re
from collections.abc import Sequence

import zenoh


def open_session(
    listen: Sequence[str] | None = None, connect: Sequence[str] | None = None
) -> zenoh.Session:
    """Open a zenoh peer session on explicit endpoints only.

    Parameters
    ----------
    listen, connect : sequence of str, optional
        Zenoh endpoints, e.g. ``"unixsock-stream//tmp/inflatables-<run_id>.sock"`` or
        ``"tcp/127.0.0.1:7447"``. Default: none, i.e. no listener at all (zenoh's own
        default would listen on every interface) and no outgoing connection. Multicast
        and gossip scouting are off, so a session only ever talks to the endpoints it is
        given: a run is a star, every node connected to the coordinator only. (With
        gossip, zenoh's default, a node whose session opened after another node was known
        to the coordinator waited up to the scouting delay, 0.5 s, for a connection to that
        node: half of a run's node start-up in about half the runs.)
    """
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    config.insert_json5("listen/endpoints", json.dumps(list(listen or ())))
    config.insert_json5("connect/endpoints", json.dumps(list(connect or ())))
    return zenoh.open(config)


_SOURCE_LOCATION = re.compile(r"\s*\bat \S+\.rs:\d+\.?")


def error_text(error: BaseException) -> str:
    """A zenoh error as one line, without the library's source locations
    (``... at /root/.cargo/.../unicast.rs:338.``)."""
    text = _SOURCE_LOCATION.sub("", str(error))
    return " ".join(text.split()).replace("[", "(").replace("]", ")")


def check_listen(endpoints: Sequence[str]) -> None:
    """Listen on ``endpoints`` once and stop again: a bad address or a port in use fails now.

    Raises
    ------
    ValueError
        With zenoh's reason as one line (:func:`error_text`), e.g. ``Can not create a new
        TCP listener bound to tcp/127.0.0.1:7447: (127.0.0.1:7447: Address already in use
        (os error 98))``.
    """
    for endpoint in endpoints:
        try:
            open_session(listen=[endpoint]).close()
        except zenoh.ZError as error:
            raise ValueError(error_text(error)) from None

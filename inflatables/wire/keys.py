"""Key expressions of a run and the checks of run ids and names, without zenoh.

Every key of run ``run_id`` is ``inflatables/<run_id>/<component>/<call>``
(:func:`call_key`); a node's liveliness token is ``.../<component>/alive``
(:func:`alive_key`), the coordinator's own token is under the component name
:data:`COORDINATOR`. Run ids and names are letters, digits, ``_`` and ``-``, so a key of
one run never matches a key of another.
"""

from __future__ import annotations

import re

KEY_PREFIX = "inflatables"

COORDINATOR = "coordinator"
"""Component name under which the coordinator's own liveliness token is declared."""

_NAME = re.compile(r"[A-Za-z0-9_-]+")


def check_name(what: str, value: str) -> str:
    """``value`` if it is a valid run id, component or call name; else ``ValueError``.

    ``what`` names the value in the message (e.g. ``"run_id"``, ``"--run-id"``).
    """
    if not isinstance(value, str) or not _NAME.fullmatch(value):
        raise ValueError(
            f"{what} must be a non-empty string of letters, digits, '_' and '-', got {value!r}"
        )
    return value


def call_key(run_id: str, component: str, call: str) -> str:
    """Key expression ``inflatables/<run_id>/<component>/<call>`` of one call."""
    return "/".join(
        (
            KEY_PREFIX,
            check_name("run_id", run_id),
            check_name("component", component),
            check_name("call", call),
        )
    )


def alive_key(run_id: str, component: str) -> str:
    """Key expression ``inflatables/<run_id>/<component>/alive`` of a liveliness token."""
    return call_key(run_id, component, "alive")


def calls_key(run_id: str, component: str) -> str:
    """Key expression ``inflatables/<run_id>/<component>/*`` of every call of a component."""
    return alive_key(run_id, component)[: -len("alive")] + "*"

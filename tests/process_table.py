"""Which processes are alive: the check that tests leave no node process behind."""

from __future__ import annotations

import os
from pathlib import Path


def processes_of(text: str) -> list[int]:
    """Pids of the live (non-zombie) processes, other than this one, whose command line
    holds ``text`` (a run id: every node's command line carries ``--run-id``)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes()
            state = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if text.encode() in cmdline and state != "Z":
            pids.append(int(entry.name))
    return pids

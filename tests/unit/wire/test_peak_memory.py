"""The peak resident memory a node reports with its answers (inflatables.wire.codec.peak_memory)."""

import re
from pathlib import Path

import numpy as np

from inflatables.wire.codec import peak_memory

BLOCK_BYTES = 320_000_000
SLACK = 4 * 1024**2
"""Bytes by which two reads of the kernel's counters may differ: the high-water mark is
brought up to date lazily (measured 8 KiB below VmRSS), and pages touched between reads."""


def _status_bytes(field: str) -> int:
    """A ``kB`` field of /proc/self/status (Linux's own accounting) in bytes."""
    text = Path("/proc/self/status").read_text()
    return int(re.search(rf"^{field}:\s+(\d+) kB$", text, re.M).group(1)) * 1024


def test_peak_memory_follows_what_the_process_touched():
    """peak_memory is the kernel's high-water mark of the resident set in bytes: it equals
    /proc's VmHWM (a unit slip, KiB for bytes, is off by 1024) and, with a 320 MB block
    written, is at least the resident set that holds the block."""
    block = np.ones(BLOCK_BYTES // 8)  # every page written
    resident = _status_bytes("VmRSS")
    after = peak_memory()
    high_water = _status_bytes("VmHWM")
    assert float(block[-1]) == 1.0
    assert resident >= BLOCK_BYTES
    assert after >= resident - SLACK, (after, resident)
    assert abs(after - high_water) <= SLACK, (after, high_water)

"""The peak resident memory a node reports with its answers (inflatables.wire.codec.peak_memory)."""

import numpy as np

from inflatables.wire.codec import peak_memory


def test_peak_memory_follows_what_the_process_touched():
    before = peak_memory()
    block = np.ones(40_000_000)  # 320 MB, every page written
    after = peak_memory()
    assert float(block[-1]) == 1.0
    assert after >= before
    # the peak can only be at or above the live block; it is not more than the machine has
    assert after >= 320e6 and after < 1e12

"""Two runs' committed steps compared bit for bit (restart, resume and start-restart tests)."""

from __future__ import annotations

import numpy as np


def assert_same_steps(expected: list[dict], got: list[dict]) -> None:
    """The same steps with the same values in every recorded field but wall_time, NaN
    equal to NaN (the first steps' error estimates are NaN by design)."""
    assert [s["step"] for s in got] == [s["step"] for s in expected]
    for a, b in zip(expected, got, strict=True):
        for name in a:
            if name != "wall_time":
                assert np.array_equal(np.asarray(a[name]), np.asarray(b[name]),
                                      equal_nan=True), (a["step"], name)

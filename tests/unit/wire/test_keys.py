"""Key expressions of a run and the name checks: no zenoh."""

from __future__ import annotations

import pytest

from inflatables.wire import keys


def test_key_expressions_and_name_checks() -> None:
    assert keys.call_key("abc123", "fluid", "do_step") == "inflatables/abc123/fluid/do_step"
    assert keys.alive_key("abc123", "structure") == "inflatables/abc123/structure/alive"
    for bad in ["", "a/b", "a*", "$x", "a b"]:
        with pytest.raises(ValueError, match="run_id"):
            keys.call_key(bad, "fluid", "do_step")
    with pytest.raises(ValueError, match="component"):
        keys.alive_key("abc", "fl/uid")
    assert keys.calls_key("abc123", "fluid") == "inflatables/abc123/fluid/*"
    assert keys.alive_key("abc123", keys.COORDINATOR) == "inflatables/abc123/coordinator/alive"
    with pytest.raises(ValueError, match="--run-id must be a non-empty string"):
        keys.check_name("--run-id", "a.b")

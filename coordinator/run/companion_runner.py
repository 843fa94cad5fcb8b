"""The process of a run's companion runs (``coordinator.run.companions``): one process for
all four, so that the interpreter, numpy, scipy and the numba kernels load once.

``python -m coordinator.run.companion_runner PLAN.json`` runs each ``inflatables run``
command line of the plan in turn (in process: ``coordinator.cli.main``) and after each
writes the outcomes so far to the plan's ``status`` file, JSON: name -> {"status": "ok"
| "failed", "wall_time": s, "message": the last line the command printed to standard
error}.
"""

from __future__ import annotations

import contextlib
import io
import json
import sys
import time
from pathlib import Path

__all__ = ["main"]


def main(plan_path: str) -> int:
    """Run the plan's companions (module docstring); 0 when every one succeeded."""
    from coordinator.cli import main as cli_main

    plan = json.loads(Path(plan_path).read_text())
    outcomes: dict[str, dict] = {}
    for name, command in plan["commands"].items():
        errors = io.StringIO()
        started = time.perf_counter()
        try:
            with contextlib.redirect_stderr(errors):
                code = cli_main(command)
        except Exception as error:  # reported in the status file, not raised
            code, errors = 1, io.StringIO(f"{type(error).__name__}: {error}")
        lines = [line for line in errors.getvalue().splitlines() if line.strip()]
        outcomes[name] = {"status": "ok" if code == 0 else "failed",
                          "wall_time": round(time.perf_counter() - started, 3),
                          "message": "" if code == 0 else (lines[-1] if lines
                                                           else f"exit status {code}")}
        Path(plan["status"]).write_text(json.dumps(outcomes))
    return 0 if all(entry["status"] == "ok" for entry in outcomes.values()) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))

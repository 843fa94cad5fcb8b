"""How the hard w = 20 runs go: the shipped ``pancake-w20`` scene to t = 500 with each fluid.

Runs ``pancake-w20`` with Stokes (the scene's), potential flow and uniform pressure
through ``coordinator.studies.cases.run_cases`` (in-process, one BLAS thread, one worker
process per core) into ``--out`` (finished runs there are reused) and prints, per run,
``coordinator.studies.paper_measures.run_health``: status, steps, rejected steps, smallest
dt, mean and max coupling iterations, wall time, the smallest gap between opposite walls
(with its time) and the largest |lambda|, then the message of every run that stopped.

    python bench/hard.py [--out bench-hard] [--workers N]

Its measured tables (the runs, the smallest gaps, where potential flow stops) are in the
measurement logs (docs/measurements/).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

# this checkout's code, not an installed copy (``python bench/hard.py`` puts bench/ first)
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coordinator.run.results import read_results  # noqa: E402
from coordinator.studies.cases import Case, run_cases  # noqa: E402
from coordinator.studies.paper_measures import run_health  # noqa: E402

CASES = (Case("w20-stokes", "pancake-w20", (), "Stokes"),
         Case("w20-potential", "pancake-w20", ("fluid.model=potential",), "potential"),
         Case("w20-uniform", "pancake-w20", ("fluid.model=uniform",), "uniform"))


def table(files: dict[str, Path]) -> list[str]:
    """The health table of the runs in ``files`` (markdown), then the stop messages."""
    lines = ["| fluid | status | final t | steps | rejected | smallest dt | coupling mean / max "
             "| wall s | smallest gap (t) | largest abs lambda |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    stops = []
    for case in CASES:
        h = run_health(read_results(files[case.name]))
        lines.append(f"| {case.label} | {h['status']} | {h['final_time']:.4g} | {h['steps']} | "
                     f"{h['rejected_steps']} | {h['smallest_dt']:.3g} | "
                     f"{h['mean_coupling']:.2f} / {h['max_coupling']} | {h['wall_time']:.1f} | "
                     f"{h['smallest_gap']:.3g} ({h['gap_time']:.4g}) | "
                     f"{h['largest_pressure']:.3g} |")
        if h["status"] != "ok":
            stops.append(f"- {case.label} stopped at t = {h['final_time']:.4g}: {h['message']}")
    return lines + ([""] + stops if stops else [])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench-hard", help="directory of the runs' files")
    parser.add_argument("--workers", type=int, default=None,
                        help="worker processes (default: the cores)")
    args = parser.parse_args(argv)
    files = run_cases(list(CASES), args.out, workers=args.workers)
    print("\n".join(table(files)))


if __name__ == "__main__":
    main()

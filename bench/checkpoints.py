"""What checkpoints cost: the paper's case with checkpoints every N steps.

Runs the shipped ``pancake`` scene in-process (one BLAS thread) into a results file, to
``--t-end`` (default 100: 228 steps), with ``output.checkpoint_every`` = 0 (none), 50,
10 and 1, and prints the median wall time of ``--repeats`` runs, the ratio to the run
without checkpoints, the checkpoints written and the file size. A checkpoint holds the
structure's state (about 8 KB at 80 elements), the fluid's (its model name) and the time
loop's own (clock, counters, predictor and the IQN-ILS columns it reuses, up to about
60 KB), and flushes the file.

    python bench/checkpoints.py [--repeats 3] [--t-end 100]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from coordinator.run.compose import run_components
from coordinator.run.results import ResultWriter, read_results
from coordinator.run.scene import load_scene

EVERY = (0, 50, 10, 1)


def run(every: int, t_end: float, directory: Path) -> tuple[float, int, int]:
    scene = load_scene(None, [f"run.t_end={t_end}", f"output.checkpoint_every={every}"])
    path = directory / f"every{every}.h5"
    writer = ResultWriter(path, scene)
    started = time.perf_counter()
    summary = run_components(scene, True, writer, None)
    writer.close(summary)
    seconds = time.perf_counter() - started
    return seconds, len(read_results(path).checkpoints), path.stat().st_size


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--t-end", type=float, default=100.0)
    args = parser.parse_args(argv)
    print(f"pancake to t = {args.t_end:g}, in-process, median of {args.repeats} runs")
    print(f"{'checkpoint_every':>16} {'wall s':>8} {'ratio':>6} {'checkpoints':>11} "
          f"{'file MB':>8}")
    baseline = None
    with tempfile.TemporaryDirectory() as directory:
        for every in EVERY:
            runs = [run(every, args.t_end, Path(directory)) for _ in range(args.repeats)]
            seconds = statistics.median(r[0] for r in runs)
            baseline = baseline or seconds
            print(f"{every:>16} {seconds:8.2f} {seconds / baseline:6.2f} {runs[-1][1]:>11} "
                  f"{runs[-1][2] / 1e6:8.2f}")


if __name__ == "__main__":
    main()

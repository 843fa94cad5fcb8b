"""What writing a run's results file costs: the paper's case's steps through ``ResultWriter``.

Writes the rows of the paper's case (1137 steps, 129 interface points, 81 end points, every
field the CLI records by default) with a checkpoint every 20 steps (states of the sizes
the components send: structure 11 KB, fluid 130 KB), as the time loop does, into a file
in a temporary directory, and prints the median wall time over the repeats and per step
(the writer writes its buffered rows in blocks: at every checkpoint, every 64 steps and at
the end).

    python bench/results_writer.py [--repeats 5] [--steps 1137]

To compare two versions of the writer, run this in each work tree, one after the other.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from coordinator.run.results import ResultWriter
from coordinator.run.scene import load_scene

POINTS, END_POINTS = 129, 81  # the paper's case (64 elements, k = 2, hinge splits)
STATE_BYTES = {"structure": 11_000, "fluid": 130_000, "coordinator": 2_000}


def write_run(path: Path, steps: int) -> float:
    """Write one run's file; returns the wall time."""
    scene = load_scene(None, [])
    rng = np.random.default_rng(0)
    X = rng.random((POINTS, 2))
    states = {name: rng.bytes(size) for name, size in STATE_BYTES.items()}
    started = time.perf_counter()
    writer = ResultWriter(path, scene)
    writer.record_initial({"X": X, "U": X, "s": X[:, 0], "dofs": rng.random((END_POINTS, 4)),
                           "hinges": X[:2], "volume": 1.0}, {})
    for step in range(1, steps + 1):
        writer.record_step({"step": step, "time": 0.44 * step, "dt": 0.44, "X": X, "U": X,
                            "traction": X, "pressure": 1.0, "volume": 1.0,
                            "target_volume": 1.0, "coupling_iterations": 2,
                            "newton_iterations": 3, "residual": 1e-7, "rejected": 0,
                            "wall_time": 0.003, "dofs": np.ones((END_POINTS, 4)),
                            "flux_mismatch": 0.0, "flux": 0.01,
                            "panel_flux": np.zeros(POINTS - 1)})
        if writer.checkpoint_every and step % writer.checkpoint_every == 0:
            writer.record_checkpoint(step, 0.44 * step, states)
    writer.close()
    return time.perf_counter() - started


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=1137)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as folder:
        seconds = statistics.median(write_run(Path(folder) / f"run{i}.h5", args.steps)
                                    for i in range(args.repeats))
    print(f"{args.steps} steps, median of {args.repeats}: {seconds:.3f} s, "
          f"{1e6 * seconds / args.steps:.0f} us per step, checkpoints included")


if __name__ == "__main__":
    main()

"""The paper's case in one process to a given time: wall time, steps, coupling iterations.

Runs the pancake (default scene, Stokes) in-process to ``--t-end`` (default 100) with one
BLAS thread, prints the wall time, the accepted steps and the mean coupling iterations,
and the final volume. ``--save FILE`` stores the final state (X, dofs, traction, volume)
as .npz; ``--compare FILE`` prints the largest relative differences against such a file
(to check that a change of the fluid's arithmetic moves the results by round-off only).

    python bench/paper_run.py --t-end 100 --save before.npz
    python bench/paper_run.py --t-end 100 --compare before.npz
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from threadpoolctl import threadpool_limits

from coordinator.run.scene import load_scene
from coordinator.run.timeloop import run_coupled
from fluid_node.component import FluidComponent
from structure_node.component import StructureComponent


class _LastStep:
    """A recorder that keeps the last accepted step only."""

    def __init__(self) -> None:
        self.step: dict = {}

    def record_initial(self, init, caps) -> None:
        pass

    def record_step(self, step) -> None:
        self.step = step

    def record_checkpoint(self, step_index, time, states) -> None:
        pass

    def close(self, summary) -> None:
        pass


def _relative(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = np.abs(b).max()
    return float(np.abs(a - b).max() / scale) if scale else float(np.abs(a - b).max())


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--t-end", type=float, default=100.0)
    parser.add_argument("--set", action="append", default=[], help="scene override")
    parser.add_argument("--save", help="write the final state to this .npz")
    parser.add_argument("--compare", help="compare the final state with this .npz")
    args = parser.parse_args(argv)
    scene = load_scene(None, [f"run.t_end={args.t_end}", "output.checkpoint_every=0",
                              *args.set])
    recorder = _LastStep()
    started = time.perf_counter()
    with threadpool_limits(1):
        summary = run_coupled(scene, StructureComponent(), FluidComponent(), recorder)
    wall = time.perf_counter() - started
    last = recorder.step
    print(f"wall {wall:.3f} s  steps {summary.steps}  rejected {summary.rejected_steps}  "
          f"mean coupling iterations {summary.mean_coupling_iterations:.4f}  "
          f"final volume {summary.final_volume:.15g}")
    state = {"X": last["X"], "dofs": last["dofs"], "traction": last["traction"],
             "volume": np.array(summary.final_volume),
             "iterations": np.array(summary.mean_coupling_iterations)}
    if args.save:
        np.savez(args.save, **state)
    if args.compare:
        reference = np.load(args.compare)
        print("max relative difference: "
              + "  ".join(f"{key} {_relative(state[key], reference[key]):.2e}"
                          for key in ("X", "dofs", "traction", "volume", "iterations")))


if __name__ == "__main__":
    main()

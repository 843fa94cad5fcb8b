"""Transport overhead: the paper's Stokes case in-process vs three processes over zenoh.

Runs the first steps (default t_end = 26.4, i.e. 60 steps of dt = 0.44) of the paper's
pancake (64 elements, string, Stokes) several times each way and prints a table of the
median wall time of ``run_coupled`` (instantiate to the last step), the calls sent per
component, and the ratio three-process / in-process (issue target: <= 1.3).

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python bench/remote_calls.py [--runs 5] [--t-end 26.4]

Both ways run their BLAS on one thread (the nodes do; in-process uses threadpoolctl), so
the two give bit-identical results, which the script checks.
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np
from threadpoolctl import threadpool_limits

from coordinator.run.claims import new_run_id
from coordinator.run.launcher import launch_nodes
from coordinator.run.scene import load_scene
from coordinator.run.timeloop import run_coupled
from fluid_node.component import FluidComponent
from inflatables.wire.proxy import messages_sent
from structure_node.component import StructureComponent


class _Volumes:
    """Keeps the committed volumes (to check both ways agree)."""

    def __init__(self) -> None:
        self.volumes: list[float] = []

    def record_initial(self, init: dict, caps: dict) -> None:
        pass

    def record_step(self, step: dict) -> None:
        self.volumes.append(step["volume"])
        self.last_X = step["X"]

    def record_checkpoint(self, step_index: int, time: float, states: dict) -> None:
        pass

    def close(self, summary) -> None:
        pass


def in_process(scene) -> tuple[float, _Volumes, dict]:
    recorder = _Volumes()
    with threadpool_limits(1):
        summary = run_coupled(scene, StructureComponent(), FluidComponent(), recorder)
    return summary.wall_time, recorder, {}


def three_process(scene) -> tuple[float, _Volumes, dict]:
    recorder = _Volumes()
    run_id = new_run_id()
    with launch_nodes(run_id, ["structure", "fluid"]) as nodes:
        summary = run_coupled(scene, nodes["structure"], nodes["fluid"], recorder)
    return summary.wall_time, recorder, messages_sent(run_id)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=5, help="runs per way (median)")
    parser.add_argument("--t-end", type=float, default=26.4, help="run.t_end")
    args = parser.parse_args()
    scene = load_scene(None, [f"run.t_end={args.t_end}"])
    times: dict[str, list[float]] = {"in-process": [], "three-process": []}
    results = {}
    for _ in range(args.runs):  # interleaved, so a load change hits both ways
        for way, run in (("in-process", in_process), ("three-process", three_process)):
            wall, recorder, sent = run(scene)
            times[way].append(wall)
            results[way] = (recorder, sent)
    (local, _), (remote, sent) = results["in-process"], results["three-process"]
    identical = local.volumes == remote.volumes and np.array_equal(local.last_X, remote.last_X)
    median = {way: statistics.median(t) for way, t in times.items()}
    steps = len(local.volumes)
    print(f"paper's Stokes pancake, 64 elements, {steps} steps, {args.runs} runs each")
    print(f"{'way':<14} {'median s':>9} {'min s':>7} {'max s':>7} {'ms/step':>8}")
    for way, values in times.items():
        print(
            f"{way:<14} {median[way]:9.3f} {min(values):7.3f} {max(values):7.3f} "
            f"{1e3 * median[way] / steps:8.2f}"
        )
    print(f"calls sent per run: {sent}")
    ratio = median["three-process"] / median["in-process"]
    best = min(times["three-process"]) / min(times["in-process"])
    print(f"ratio three-process / in-process: {ratio:.3f} (medians), {best:.3f} (minima)")
    print(f"results bit-identical: {identical}")


if __name__ == "__main__":
    main()

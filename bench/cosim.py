"""Co-simulation benchmark: the paper's full case, three-process against in-process.

Runs the pancake (w = 9, 64 elements, dt = 0.44, t = 0..500) with each fluid model, once
as three processes over zenoh and once in one process with direct calls, and prints
per fluid and mode the median wall time over the repeats, the steps, rejected steps
and mean coupling iterations per step, and the ratio three-process / in-process
(measured in the same process, run after run, so both see the same machine load).

    python bench/cosim.py                    # full paper case, 3 repeats
    python bench/cosim.py --t-end 50 --repeats 1 --fluids stokes
"""

from __future__ import annotations

import argparse
import statistics
import time

from threadpoolctl import threadpool_limits

from coordinator.launcher import launch_nodes, new_run_id
from coordinator.scene import load_scene
from coordinator.timeloop import RunSummary, run_coupled
from fluid_node.component import FluidComponent
from structure_node.component import StructureComponent

MODES = ("in-process", "three-process")


def run_once(fluid: str, mode: str, t_end: float) -> tuple[RunSummary, float]:
    """One run of the paper's case with ``fluid``; returns its summary and wall time."""
    scene = load_scene(None, [f"fluid.model={fluid}", f"run.t_end={t_end}",
                              "output.checkpoint_every=0"])
    uniform = fluid == "uniform"
    started = time.perf_counter()
    # one BLAS thread in every process, as `inflatables run` does
    # (docs/design.md#linear-algebra-and-threads)
    with threadpool_limits(1):
        if mode == "in-process":
            summary = run_coupled(scene, StructureComponent(),
                                  None if uniform else FluidComponent())
        else:
            components = ["structure"] if uniform else ["structure", "fluid"]
            with launch_nodes(new_run_id(), components) as nodes:
                summary = run_coupled(scene, nodes["structure"],
                                      None if uniform else nodes["fluid"])
    return summary, time.perf_counter() - started


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--t-end", type=float, default=500.0)
    parser.add_argument("--fluids", nargs="+", default=["uniform", "potential", "stokes"])
    args = parser.parse_args(argv)

    header = (f"{'fluid':<10} {'mode':<14} {'wall s':>8} {'loop s':>8} {'steps':>6} "
              f"{'rejected':>8} {'coupling it':>11} {'status':>7} {'ratio wall':>10} "
              f"{'ratio loop':>10}")
    print(f"paper case to t = {args.t_end:g}, median of {args.repeats} run(s); wall: "
          "including node start-up, loop: the time loop alone; ratio: / in-process")
    print(header)
    print("-" * len(header))
    for fluid in args.fluids:
        wall, loop = {}, {}
        for mode in MODES:
            runs = [run_once(fluid, mode, args.t_end) for _ in range(args.repeats)]
            summary = runs[-1][0]
            wall[mode] = statistics.median(seconds for _, seconds in runs)
            loop[mode] = statistics.median(s.wall_time for s, _ in runs)
            print(f"{fluid:<10} {mode:<14} {wall[mode]:8.2f} {loop[mode]:8.2f} "
                  f"{summary.steps:6d} {summary.rejected_steps:8d} "
                  f"{summary.mean_coupling_iterations:11.2f} {summary.status:>7} "
                  f"{wall[mode] / wall['in-process']:10.2f} "
                  f"{loop[mode] / loop['in-process']:10.2f}")
            if summary.status != "ok":
                print(f"    {summary.message}")


if __name__ == "__main__":
    main()

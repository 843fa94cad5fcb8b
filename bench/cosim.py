"""Co-simulation benchmark: the paper's full case, three-process against in-process.

Runs the pancake (w = 9, 64 elements, dt = 0.44, t = 0..500) with each fluid model and
coupling scheme, once as three processes over zenoh and once in one process with direct
calls, and prints per case and mode the median wall time over the repeats, the steps,
rejected steps and mean coupling iterations per step, the peak memory of the largest
process (of one more run, its coordinator in a process of its own), and the ratios against
the in-process serial run of the same fluid (measured in the same process, run after run,
the modes alternating within every repeat, so all see the same machine load).

    python bench/cosim.py                    # full paper case, 3 repeats
    python bench/cosim.py --t-end 50 --repeats 1 --fluids stokes --schemes serial
    python bench/cosim.py --scene pancake-w20 --fluids stokes --repeats 1 --no-peak
"""

from __future__ import annotations

import argparse
import statistics
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import forkserver, get_context

from threadpoolctl import threadpool_limits

from coordinator.run.claims import new_run_id
from coordinator.run.launcher import launch_nodes
from coordinator.run.scene import load_scene
from coordinator.run.summary import RunSummary
from coordinator.run.timeloop import run_coupled
from fluid_node.component import FluidComponent
from structure_node.component import StructureComponent

MODES = ("in-process", "three-process")


def run_once(scene_name: str | None, fluid: str, scheme: str, mode: str, t_end: float,
             more: list[str]) -> tuple[RunSummary, float]:
    """One run of the scene (None: the paper's case); returns its summary and wall time."""
    scene = load_scene(scene_name, [f"fluid.model={fluid}", f"run.t_end={t_end}",
                              f"coupling.scheme={scheme}", "output.checkpoint_every=0", *more])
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


def peak_memory(scene_name: str | None, fluid: str, scheme: str, mode: str, t_end: float,
                more: list[str]) -> int:
    """Peak resident memory (bytes) of the largest process of one more run (not timed),
    its coordinator in a process of its own. Not this process: its peak is that of every
    run it made before. Nor a process started from it: Linux's ru_maxrss counts the
    parent's resident set at the fork, and keeps it through exec. The forkserver, started
    at the beginning (``main``), is small."""
    with ProcessPoolExecutor(1, mp_context=get_context("forkserver")) as pool:
        summary, _ = pool.submit(run_once, scene_name, fluid, scheme, mode, t_end,
                                 more).result()
    return max(summary.peak_memory.values())


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--t-end", type=float, default=500.0)
    parser.add_argument("--fluids", nargs="+", default=["uniform", "potential", "stokes"])
    parser.add_argument("--schemes", nargs="+", default=["serial", "parallel"],
                        help="coupling schemes (the uniform fluid has no coupling: serial only)")
    parser.add_argument("--scene", default=None,
                        help="a shipped scene or a scene file (default: the paper's case)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="further scene overrides, e.g. --set geometry.w=20")
    parser.add_argument("--no-peak", action="store_true",
                        help="skip the extra run per case that measures the peak memory")
    args = parser.parse_args(argv)
    forkserver.set_forkserver_preload([])
    forkserver.ensure_running()  # now, while this process is small (peak_memory)

    header = (f"{'fluid':<10} {'scheme':<9} {'mode':<14} {'wall s':>8} {'loop s':>8} "
              f"{'steps':>6} {'rejected':>8} {'coupling it':>11} {'peak MB':>8} {'status':>7} "
              f"{'ratio wall':>10} {'ratio loop':>10}")
    print(f"{args.scene or 'paper case'} to t = {args.t_end:g} {' '.join(args.set)}, median of "
          f"{args.repeats} "
          "run(s); wall: including node start-up, loop: the time loop alone; ratio: / the "
          "in-process serial run; peak: the largest process")
    print(header)
    print("-" * len(header))
    for fluid in args.fluids:
        baseline: dict[str, float] = {}
        for scheme in (["serial"] if fluid == "uniform" else args.schemes):
            # the modes alternate within every repeat, so that a change of the machine's
            # load during the case reaches both
            all_runs: dict[str, list] = {mode: [] for mode in MODES}
            for _ in range(args.repeats):
                for mode in MODES:
                    all_runs[mode].append(run_once(args.scene, fluid, scheme, mode, args.t_end,
                                                   args.set))
            for mode, runs in all_runs.items():
                summary = runs[-1][0]
                wall = statistics.median(seconds for _, seconds in runs)
                loop = statistics.median(s.wall_time for s, _ in runs)
                baseline = baseline or {"wall": wall, "loop": loop}
                peak = (float("nan") if args.no_peak else
                        peak_memory(args.scene, fluid, scheme, mode, args.t_end, args.set) / 1e6)
                print(f"{fluid:<10} {scheme:<9} {mode:<14} {wall:8.2f} {loop:8.2f} "
                      f"{summary.steps:6d} {summary.rejected_steps:8d} "
                      f"{summary.mean_coupling_iterations:11.2f} {peak:8.0f} "
                      f"{summary.status:>7} {wall / baseline['wall']:10.2f} "
                      f"{loop / baseline['loop']:10.2f}", flush=True)
                if summary.status != "ok":
                    print(f"    {summary.message}")


if __name__ == "__main__":
    main()

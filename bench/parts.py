"""Where the time of the paper's case goes, in one process: the run taken apart by component.

Runs the pancake (default scene, Stokes, t = 0..500) in-process with one BLAS thread
``--repeats`` times and times, around every call, the structure's ``do_step``, the fluid's
``do_step`` (with the Stokes assembly and the dense solve that its diagnostics report for
every solve, and the closing of the wall, ``fluid_node.models.base.inlet_contour``) and the
IQN-ILS update of the coordinator. Prints per part the median seconds over the repeats,
the calls and the time per call; "whole run" is ``run_coupled``'s wall time. The timers
cost about 1 us a call. The table in docs/design.md#performance comes from it.

    python bench/parts.py [--repeats 3] [--t-end 500] [--set section.key=value ...]
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import time
from collections import defaultdict

from paper_run import _LastStep
from threadpoolctl import threadpool_limits

from coordinator import coupling
from coordinator.run.scene import load_scene
from coordinator.run.timeloop import run_coupled
from fluid_node.component import FluidComponent
from fluid_node.models import base
from structure_node.component import StructureComponent

PARTS = ("fluid do_step", "- Stokes assembly", "- dense solve", "- closing the wall",
         "structure do_step", "IQN-ILS update", "whole run")


@contextlib.contextmanager
def _timed(owner, name: str, part: str, seconds: dict, calls: dict, read=None):
    """``owner.name`` timed into ``seconds[part]`` and ``calls[part]`` while inside;
    ``read(result)``, if given, sees every result (the fluid's diagnostics)."""
    original = getattr(owner, name)

    def timed(*args, **kwargs):
        started = time.perf_counter()
        result = original(*args, **kwargs)
        seconds[part] += time.perf_counter() - started
        calls[part] += 1
        if read is not None:
            read(result)
        return result

    setattr(owner, name, timed)
    try:
        yield
    finally:
        setattr(owner, name, original)


def measure(t_end: float, overrides: list[str]) -> tuple[dict, dict]:
    """One run of the paper's case to ``t_end`` (with the scene ``overrides``): seconds
    and calls per part."""
    seconds: dict[str, float] = defaultdict(float)
    calls: dict[str, int] = defaultdict(int)

    def fluid_parts(out: dict) -> None:
        diagnostics = out.get("diagnostics", {})
        for part, key in (("- Stokes assembly", "assembly_time"),
                          ("- dense solve", "solve_time")):
            if key in diagnostics:
                seconds[part] += diagnostics[key]
                calls[part] += 1

    scene = load_scene(None, [f"run.t_end={t_end}", "output.checkpoint_every=0", *overrides])
    with contextlib.ExitStack() as timers, threadpool_limits(1):
        for owner, name, part, read in (
                (FluidComponent, "do_step", "fluid do_step", fluid_parts),
                (base, "inlet_contour", "- closing the wall", None),
                (StructureComponent, "do_step", "structure do_step", None),
                (coupling.InterfaceQuasiNewtonILS, "update", "IQN-ILS update", None)):
            timers.enter_context(_timed(owner, name, part, seconds, calls, read))
        summary = run_coupled(scene, StructureComponent(), FluidComponent(), _LastStep())
    seconds["whole run"], calls["whole run"] = summary.wall_time, 1
    return seconds, calls


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--t-end", type=float, default=500.0)
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="section.key=value", help="scene override (repeatable)")
    args = parser.parse_args(argv)
    measure(min(args.t_end, 5.0), args.overrides)  # the kernels loaded, the caches warm
    runs = [measure(args.t_end, args.overrides) for _ in range(args.repeats)]
    print(f"the paper's case in process to t = {args.t_end:g} "
          f"{' '.join(args.overrides)}, median of {args.repeats} run(s), one BLAS thread")
    print(f"{'part':<22}{'seconds':>9}{'calls':>8}{'per call':>11}")
    for part in PARTS:
        median = statistics.median(seconds[part] for seconds, _ in runs)
        count = runs[0][1][part]
        per_call = f"{1e3 * median / count:8.3f} ms" if count > 1 else ""
        print(f"{part:<22}{median:9.3f}{count:8d}{per_call:>11}")


if __name__ == "__main__":
    main()

"""Benchmark of the boundary-element fluid models against the number of panels.

Prints, for the potential and the Stokes model on an ellipse (aspect 2) with a
smooth velocity, the median over repeats of

- assembly: the dense operators (closed-form panel integrals for all pairs),
- solve: the bordered dense system (LAPACK via numpy.linalg.solve),
- total: one ``traction_on_closed_contour`` call (validation, assembly, solve, traction),

with the operator memory (bytes of the dense matrices) and the tracemalloc peak of one
call, and the growth factor of the total time per doubling of N (O(N^2) is 4, O(N^3)
is 8). BLAS runs on one thread (docs/design.md#linear-algebra-and-threads).
Usage: ``python bench/bem.py [--max N]``.
"""

from __future__ import annotations

import argparse
import statistics
import time
import tracemalloc

import numpy as np
from threadpoolctl import threadpool_limits

from fluid_node import load_model

PANELS = (70, 160, 320, 640, 1280, 2560)


def _case(n: int):
    t = 2.0 * np.pi * np.arange(n) / n
    polygon = np.column_stack((np.cos(t), 0.5 * np.sin(t)))
    x, y = polygon.T
    velocity = np.column_stack((y + x**2, -2.0 * x * y))  # divergence free
    return polygon, velocity


def _repeats(n: int) -> int:
    return max(3, min(31, int(3e5 / n**2) + 3))


def _measure(model, n: int):
    polygon, velocity = _case(n)
    model.traction_on_closed_contour(polygon, velocity)  # warm up
    assembly, solve, total = [], [], []
    for _ in range(_repeats(n)):
        started = time.perf_counter()
        model.traction_on_closed_contour(polygon, velocity)
        total.append(time.perf_counter() - started)
        assembly.append(model.last_diagnostics["assembly_time"])
        solve.append(model.last_diagnostics["solve_time"])
    tracemalloc.start()
    model.traction_on_closed_contour(polygon, velocity)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return statistics.median(assembly), statistics.median(solve), statistics.median(total), peak


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max", type=int, default=PANELS[-1], help="largest panel count")
    args = parser.parse_args(argv)
    models = {
        "potential": load_model("potential", {}),
        "stokes": load_model("stokes", {"viscosity": 5e-3}),
    }
    header = (
        f"{'model':<10}{'N':>6}{'reps':>6}{'assembly ms':>13}{'solve ms':>11}"
        f"{'total ms':>11}{'x per 2N':>10}{'matrices MB':>13}{'peak MB':>10}"
    )
    with threadpool_limits(limits=1):
        print(header)
        print("-" * len(header))
        for name, model in models.items():
            previous = None
            for n in (p for p in PANELS if p <= args.max):
                assembly, solve, total, peak = _measure(model, n)
                unknowns = n if name == "potential" else 2 * n
                # potential: V (two panel-wise parts) and c + K; Stokes: V_s and c + K_s
                matrices = (3 if name == "potential" else 2) * 8 * unknowns**2
                growth = f"{total / previous:.1f}" if previous else "-"
                print(
                    f"{name:<10}{n:>6}{_repeats(n):>6}{assembly * 1e3:>13.2f}"
                    f"{solve * 1e3:>11.2f}{total * 1e3:>11.2f}{growth:>10}"
                    f"{matrices / 1e6:>13.1f}{peak / 1e6:>10.1f}",
                    flush=True,
                )
                previous = total


if __name__ == "__main__":
    main()

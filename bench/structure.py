"""Benchmark of the structure solver: time per Newton iteration and per time step.

Prints a table for the pancake (w = 9, uniform elements) at 64, 153, 512 and 2048
elements, in the middle of an inflation (dt = 0.44, no traction), median over repeated
runs, with the ratio to the 64-element case. A breakdown per iteration (residual,
tangent assembly, banded bordered solve) and, for comparison, a sparse LU (splu) of the
same bordered saddle-point matrix are printed too, then the wall time of the whole
paper inflation (w = 9, 64 elements, dt = 0.44, t = 0..500, no traction) through the
component API. BLAS runs on one thread.

    python bench/structure.py [--repeats 5] [--steps 20]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from scipy import sparse  # noqa: E402
from scipy.sparse import linalg as sparse_linalg  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from structure_node.config import GeometrySettings, StructureSettings  # noqa: E402
from structure_node.geometry import reference_curve  # noqa: E402
from structure_node.solver import StructureSolver  # noqa: E402

ELEMENTS = (64, 153, 512, 2048)
DT = 0.44


def _median_time(function, repeats: int) -> float:
    samples = []
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        samples.append(time.perf_counter() - start)
    return statistics.median(samples)


def _inflated_state(solver: StructureSolver, warmup_steps: int):
    """March 40 steps of an inflation growing the area by 1.5 % per step."""
    state = solver.initial_state(0.0)
    volume = solver.volume(state.dofs)
    for _ in range(warmup_steps):
        volume *= 1.015
        result = solver.step(state, DT, None, volume)
        if result.status != "ok":
            raise RuntimeError(f"warm-up inflation: {result.message}")
        state = result.state
    return state, volume


def measure(elements: int, repeats: int, steps: int) -> dict:
    geometry = GeometrySettings(elements=elements)
    solver = StructureSolver(reference_curve(geometry), StructureSettings())
    start, volume = _inflated_state(solver, 40)

    def march() -> int:
        state, target, iterations = start, volume, 0
        for _ in range(steps):
            target *= 1.015
            result = solver.step(state, DT, None, target)
            state, iterations = result.state, iterations + result.newton_iterations
        return iterations

    iterations = march()
    step_time = _median_time(march, repeats) / steps

    # breakdown of one iteration at the start state
    predictor = start.dofs + DT * start.velocity
    problem = ((1.0 / DT, -1.0 / DT, 0.0), None, volume * 1.015,
               solver._mass @ predictor / DT**2, start.dofs)
    evaluation = solver._evaluate(predictor, start.pressure, problem)
    loops = max(10, 20000 // elements)

    def repeat(function):
        return lambda: [function() for _ in range(loops)]

    residual = _median_time(repeat(lambda: solver._evaluate(predictor, start.pressure,
                                                            problem)), repeats) / loops
    tangent = _median_time(repeat(lambda: solver._tangent(predictor, evaluation.slopes,
                                                          start.pressure, problem)),
                           repeats) / loops
    band = solver._tangent(predictor, evaluation.slopes, start.pressure, problem)
    samples = []
    for _ in range(repeats):
        bands = [band.copy(order="F") for _ in range(loops)]
        begin = time.perf_counter()
        for copy in bands:
            solver._newton_direction(copy, evaluation)
        samples.append((time.perf_counter() - begin) / loops)
    solve = statistics.median(samples)
    stiffness = sparse.csc_matrix(solver.mesh.banded_to_dense(band))
    gradient = evaluation.area_gradient[:, None]
    bordered = sparse.bmat([[stiffness, -gradient], [-gradient.T, None]], format="csc")
    rhs = np.append(-evaluation.residual, evaluation.volume_error)
    splu = _median_time(repeat(lambda: sparse_linalg.splu(bordered).solve(rhs)),
                        repeats) / loops
    return {"elements": elements, "unknowns": solver.mesh.n_free + 1,
            "iterations_per_step": iterations / steps,
            "iteration": step_time * steps / iterations, "step": step_time,
            "residual": residual, "tangent": tangent, "solve": solve, "splu": splu}


def full_inflation_seconds() -> tuple[float, int, int]:
    """Wall time, steps and Newton iterations of the paper's inflation, uniform fluid."""
    from coordinator.run.inflow import InflowSchedule
    from structure_node.component import StructureComponent

    t_end = 500.0
    structure = StructureComponent()
    structure.instantiate({"geometry": {}, "structure": {}})
    start = time.perf_counter()
    schedule = InflowSchedule({"t1": 100.0, "t2": 200.0, "final_volume": "circle+5%"},
                              {"kind": "pancake"}, structure.initialize(0.0)["volume"])
    steps = int(np.ceil(t_end / DT - 1e-9))
    t, iterations = 0.0, 0
    for k in range(steps):
        t_next = min((k + 1) * DT, t_end)
        out = structure.do_step(t, t_next - t, {"target_volume": schedule.volume(t_next)})
        if out["status"] != "ok":
            raise RuntimeError(out["message"])
        t, iterations = t_next, iterations + out["newton_iterations"]
    return time.perf_counter() - start, steps, iterations


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--steps", type=int, default=20)
    args = parser.parse_args()
    with threadpool_limits(limits=1):
        rows = [measure(n, args.repeats, args.steps) for n in ELEMENTS]
    base = rows[0]
    print(f"structure solver, pancake w = 9, dt = {DT}, median of {args.repeats} runs, "
          f"{args.steps} steps each, 1 BLAS thread")
    print(f"{'elements':>8} {'unknowns':>8} {'it/step':>7} {'ms/iter':>8} {'ratio':>6} "
          f"{'ms/step':>8} {'ratio':>6} | {'resid ms':>8} {'tangent':>8} {'banded':>8} "
          f"{'splu':>8}")
    for row in rows:
        print(f"{row['elements']:>8} {row['unknowns']:>8} {row['iterations_per_step']:>7.2f} "
              f"{1e3 * row['iteration']:>8.3f} {row['iteration'] / base['iteration']:>6.2f} "
              f"{1e3 * row['step']:>8.3f} {row['step'] / base['step']:>6.2f} | "
              f"{1e3 * row['residual']:>8.3f} {1e3 * row['tangent']:>8.3f} "
              f"{1e3 * row['solve']:>8.3f} {1e3 * row['splu']:>8.3f}")
    print("ratio = time / time at 64 elements (elements ratio: 1, 2.4, 8, 32); "
          "banded = bordered banded LU (kernels.banded.bordered_direction, dgbsv's algorithm), "
          "splu = sparse LU of the same saddle matrix")
    with threadpool_limits(limits=1):
        seconds, steps, iterations = full_inflation_seconds()
    print(f"paper inflation (w = 9, 64 elements, dt = {DT}, t = 0..500, uniform fluid): "
          f"{seconds:.2f} s, {steps} steps, {iterations / steps:.2f} Newton iterations/step")


if __name__ == "__main__":
    main()

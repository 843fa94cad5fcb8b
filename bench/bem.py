"""Benchmark of the boundary-element fluid models against the number of panels.

Prints, for the potential and the Stokes model on an ellipse (aspect 2) with a
smooth velocity, the median over repeats of

- assembly: the dense operators (closed-form panel integrals for all pairs),
- solve: the bordered dense system (LAPACK getrf/getrs, a direct solve: no reused factors),
- total: one ``traction_on_closed_contour`` call (validation, assembly, solve, traction),

with the operator memory (bytes of the dense matrices) and the tracemalloc peak of one
call, and the growth factor of the total time per doubling of N (O(N^2) is 4, O(N^3)
is 8). For the Stokes model it adds the assembly alone, into a fresh array and into a
kept one (as StokesFlow, which keeps the array of its bordered system), and that of the
numpy implementation the compiled kernel replaced (tests/unit/fluid/stokes_reference.py,
the same rows, measured in the same process) with the ratio of the numpy one to the
compiled one into a fresh array.

Then the paper's case: one ``StokesFlow.solve(X, U, {"flux": Q}, panel_flux)`` on the
pancake's interface after ten uniform-pressure steps of the structure (the default scene,
104 fluid panels, and ``geometry.elements=32, geometry.hinge_refinement=7``, 70 panels),
median of repeats, with its assembly and dense-solve parts, and the same solve with the
numpy assembly. BLAS runs on one thread (docs/design.md#linear-algebra-and-threads).

Last, the one compiled part of the dense solve: |A|_inf of the reused factorization's
round-off test (``fluid_node.kernels.dense.max_row_sum``) against LAPACK's ``dlange``
(scipy.linalg.lapack: the 1-norm of A^T, the Fortran-ordered view of the C-ordered system,
so no copy), median of repeats on random systems of the Stokes model's sizes and on the
pancake's bordered system, with the ratio of LAPACK's time to the compiled one's and
whether the two norms are equal bit for bit.
Usage: ``python bench/bem.py [--max N] [--no-reference] [--row-norm-only]``.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from fluid_node import load_model
from fluid_node import operators as fluid_operators
from fluid_node.panels import Panels

PANELS = (70, 160, 320, 640, 1280, 2560)

PAPER_CASES = {
    "default scene": (),
    "70 panels": ("geometry.elements=32", "geometry.hinge_refinement=7"),
}
"""The scenes of the paper section: overrides of load_scene(None, ...)."""

PAPER_REPEATS = 101


def _reference():
    """The numpy Stokes assembly of the tests (tests/unit/fluid/stokes_reference.py)."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "unit" / "fluid"))
    from stokes_reference import stokes_rows_reference

    return stokes_rows_reference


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


def _median_time(call, repeats: int) -> float:
    call()  # warm up
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        call()
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def _stokes_assembly(n: int, reference) -> tuple[float, float, float]:
    """Median assembly time of the compiled kernel into a fresh array, into a kept one (the
    ``out`` argument, as StokesFlow assembles into the array of its bordered system that
    it keeps from call to call) and of the numpy reference (node rows, one velocity field)
    on the benchmark ellipse."""
    polygon, velocity = _case(n)
    panels = Panels.from_polygon(polygon)
    nodes, fields = np.arange(n), velocity[:, :, None]
    compiled = _median_time(
        lambda: fluid_operators._stokes_rows(panels, 5e-3, nodes, (), (), (), fields, None),
        _repeats(n))
    kept = np.empty((2 * n, 2 * n))
    into_kept = _median_time(
        lambda: fluid_operators._stokes_rows(panels, 5e-3, nodes, (), (), (), fields, None,
                                             kept),
        _repeats(n))
    if reference is None:
        return compiled, into_kept, float("nan")
    numpy_time = _median_time(
        lambda: reference(panels, 5e-3, nodes, (), (), (), fields, None), max(3, _repeats(n) // 3))
    return compiled, into_kept, numpy_time


def inflated_structure(overrides=(), steps: int = 10):
    """The pancake's structure component after ``steps`` steps under a uniform pressure
    (zero traction) from the scene's inflow: the component, the scene, the inflow
    schedule, the time reached and the last step's outputs."""
    from coordinator.run.inflow import InflowSchedule
    from coordinator.run.scene import load_scene
    from structure_node.component import StructureComponent

    scene = load_scene(None, list(overrides))
    structure = StructureComponent()
    structure.instantiate({"geometry": dict(scene["geometry"]),
                           "structure": dict(scene["structure"])})
    initial = structure.initialize(0.0)
    schedule = InflowSchedule(scene["inflow"], scene["geometry"], initial["volume"])
    dt, t, out = scene["run"]["dt"], 0.0, initial
    for _ in range(steps):
        out = structure.do_step(t, dt, {"traction": np.zeros_like(initial["X"]),
                                        "target_volume": schedule.volume(t + dt)})
        if out["status"] != "ok":
            raise RuntimeError(f"structure step failed: {out['message']}")
        t += dt
    return structure, scene, schedule, t, out


def paper_interface(overrides, steps: int = 10):
    """X, U, Q, panel_flux and the fluid section of the pancake after ``steps`` steps of
    the structure (:func:`inflated_structure`)."""
    _, scene, schedule, t, out = inflated_structure(overrides, steps)
    dt = scene["run"]["dt"]
    return out["X"], out["U"], schedule.flux(t - dt, dt), out["panel_flux"], scene["fluid"]


def _reused_solve(overrides, X, U, flux, panel_flux, fluid) -> tuple[float, float]:
    """Median seconds of the solve as a run makes it, and its refinement passes: the
    model reuses factors (``reuse_factors``), here those of the wall one time step
    earlier (a coupling iteration's wall is closer still), and refines to round-off."""
    earlier = paper_interface(overrides, steps=9)
    model = load_model("stokes", dict(fluid))
    model.reuse_factors()
    model.solve(earlier[0], earlier[1], {"flux": earlier[2]}, earlier[3])

    def solve():
        model.solve(X, U, {"flux": flux}, panel_flux)

    median = _median_time(solve, PAPER_REPEATS)
    if model._reused.factorizations != 1:
        raise RuntimeError("the earlier wall's factors did not serve: the system was factorized")
    return median, model.last_diagnostics["refinements"]


def _paper_solves(reference) -> None:
    header = (f"{'case':<15}{'panels':>8}{'solve ms':>10}{'assembly ms':>13}{'dense ms':>10}"
              f"{'reused ms':>11}{'passes':>8}{'numpy solve ms':>16}{'ratio':>7}")
    print()
    print("StokesFlow.solve on the pancake (median of", PAPER_REPEATS, "calls; solve: a direct "
          "LU solve; reused: as in a run, refined from the factors of the wall one step "
          "earlier)")
    print(header)
    print("-" * len(header))
    for name, overrides in PAPER_CASES.items():
        X, U, flux, panel_flux, fluid = paper_interface(overrides)
        model = load_model("stokes", dict(fluid))

        def solve(model=model, X=X, U=U, flux=flux, panel_flux=panel_flux):
            model.solve(X, U, {"flux": flux}, panel_flux)

        solve()
        total, assembly, dense = [], [], []
        for _ in range(PAPER_REPEATS):
            started = time.perf_counter()
            solve()
            total.append(time.perf_counter() - started)
            assembly.append(model.last_diagnostics["assembly_time"])
            dense.append(model.last_diagnostics["solve_time"])
        panels = len(X) - 1 + int(model.last_diagnostics["inlet_panels"])
        reused, passes = _reused_solve(overrides, X, U, flux, panel_flux, fluid)
        numpy_total = float("nan")
        if reference is not None:
            compiled_rows = fluid_operators._stokes_rows

            def numpy_rows(panels, viscosity, nodes, panel, fraction, split, velocity, bubble,
                           out=None):
                single, applied = reference(panels, viscosity, nodes, panel, fraction, split,
                                            velocity, bubble)
                if out is not None:  # the bordered system's leading block, as the kernel
                    out[: single.shape[0], : single.shape[1]] = single
                return single, applied

            fluid_operators._stokes_rows = numpy_rows
            try:
                numpy_total = _median_time(solve, PAPER_REPEATS // 4)
            finally:
                fluid_operators._stokes_rows = compiled_rows
        median = statistics.median(total)
        print(f"{name:<15}{panels:>8}{median * 1e3:>10.3f}"
              f"{statistics.median(assembly) * 1e3:>13.3f}{statistics.median(dense) * 1e3:>10.3f}"
              f"{reused * 1e3:>11.3f}{passes:>8.0f}"
              f"{numpy_total * 1e3:>16.3f}{numpy_total / median:>7.1f}", flush=True)


ROW_NORM_REPEATS = 31


def _row_norms(max_panels: int) -> None:
    """The table of |A|_inf: the compiled max_row_sum against LAPACK's dlange."""
    from scipy.linalg import lapack

    from fluid_node.kernels.dense import max_row_sum

    rng = np.random.default_rng(1)
    systems = {}
    for n in (p for p in PANELS if p <= max_panels):
        size = 2 * (n + 2) + 3  # a Stokes wall of n panels: two double nodes, the border
        systems[f"random {size}"] = (rng.standard_normal((size, size))
                                     * rng.uniform(0.1, 10.0, (size, 1)))
    X, U, flux, panel_flux, fluid = paper_interface(())
    model = load_model("stokes", dict(fluid))
    model.reuse_factors()  # the kept workspace then holds the system, not its LU factors
    model.solve(X, U, {"flux": flux}, panel_flux)
    systems[f"pancake {len(model._workspace)}"] = model._workspace.copy()
    header = f"{'system':<16}{'compiled us':>13}{'dlange us':>11}{'ratio':>7}{'identical':>11}"
    print()
    print(f"|A|_inf of the refinement's round-off test (median of {ROW_NORM_REPEATS} calls)")
    print(header)
    print("-" * len(header))
    for name, system in systems.items():
        compiled = _median_time(lambda system=system: max_row_sum(system), ROW_NORM_REPEATS)
        lapack_time = _median_time(lambda system=system: lapack.dlange("1", system.T),
                                   ROW_NORM_REPEATS)
        identical = max_row_sum(system) == lapack.dlange("1", system.T)
        print(f"{name:<16}{compiled * 1e6:>13.1f}{lapack_time * 1e6:>11.1f}"
              f"{lapack_time / compiled:>7.2f}{str(identical):>11}", flush=True)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--max", type=int, default=PANELS[-1], help="largest panel count")
    parser.add_argument("--no-reference", action="store_true",
                        help="skip the numpy assembly (the slow part at large N)")
    parser.add_argument("--row-norm-only", action="store_true",
                        help="only the table of |A|_inf (compiled against LAPACK's dlange)")
    args = parser.parse_args(argv)
    if args.row_norm_only:
        with threadpool_limits(limits=1):
            _row_norms(args.max)
        return
    reference = None if args.no_reference else _reference()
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
        header = f"{'N':>6}{'compiled ms':>13}{'into kept ms':>14}{'numpy ms':>10}{'ratio':>7}"
        print()
        print("Stokes assembly alone (stokes_collocation_system's rows, median)")
        print(header)
        print("-" * len(header))
        for n in (p for p in PANELS if p <= args.max):
            compiled, into_kept, numpy_time = _stokes_assembly(n, reference)
            print(f"{n:>6}{compiled * 1e3:>13.2f}{into_kept * 1e3:>14.2f}"
                  f"{numpy_time * 1e3:>10.2f}{numpy_time / compiled:>7.1f}", flush=True)
        _paper_solves(reference)
        _row_norms(args.max)


if __name__ == "__main__":
    main()

"""Benchmark of the contact (structure_node/contact.py): what it costs when no pair is within
dhat, and how its search scales.

1. The cost of a Newton iteration of the paper's pancake (w = 9, default grading and hinge
   refinement, dt = 0.44, uniform pressure: 10 inflation steps first) at
   geometry.elements = 512, with contact off and on (dhat = 0.01, default samples; no pair
   within dhat, so the two runs are the same bit for bit): the wall time of the same steps
   divided by their Newton iterations, the median of ``--repeats`` runs (off and on in
   turn), and the ratio on / off (target: at most 1.5).
2. The search: one barrier evaluation (``ContactModel.evaluate``: the samples, the tree,
   the candidate pairs and their distances, no pair active) and one collision check
   (``step_bound`` along a random increment of 1e-3 per dof, which moves samples beyond the
   candidates' margin: a second search, of radius twice the motion) of the pancake's
   reference curve from 128 to 4096 elements, with the time per n log2 n (n the samples),
   which an O(n log n) search keeps flat.

    python bench/contact.py [--repeats 5]

(from a source tree that is not the installed one: ``PYTHONPATH=. python bench/contact.py``)
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from structure_node.config import GeometrySettings, StructureSettings, contact_settings  # noqa: E402
from structure_node.contact import ContactModel  # noqa: E402
from structure_node.geometry import reference_curve  # noqa: E402
from structure_node.solver import StructureSolver  # noqa: E402

DT = 0.44
WARM_UP_STEPS = 10
TIMED_STEPS = 5
SEARCH_ELEMENTS = (128, 256, 512, 1024, 2048, 4096)


def _inflation(elements: int, contact) -> tuple[StructureSolver, object, float]:
    curve = reference_curve(GeometrySettings(elements=elements))
    solver = StructureSolver(curve, StructureSettings(), contact)
    state = solver.initial_state(0.0)
    volume = solver.volume(state.dofs)
    for _ in range(WARM_UP_STEPS):
        volume += 0.01 * DT
        state = solver.step(state, DT, None, volume).state
    return solver, state, volume


def newton_iteration_cost(repeats: int) -> None:
    print("Newton iteration, pancake 512 elements, no pair within dhat")
    print(f"{'contact':>8} {'iterations':>10} {'median [ms]':>12} {'ratio':>7}")
    runs = {label: _inflation(512, contact) for label, contact in (
        ("off", None), ("on", contact_settings({"enabled": True, "dhat": 0.01})))}
    times: dict[str, list[float]] = {label: [] for label in runs}
    iterations = {}
    for _ in range(repeats):   # off and on in turn, so that a change of load hits both
        for label, (solver, state, volume) in runs.items():
            current, target, elapsed, count = state, volume, 0.0, 0
            for _ in range(TIMED_STEPS):
                target += 0.01 * DT
                start = time.perf_counter()
                result = solver.step(current, DT, None, target)
                elapsed += time.perf_counter() - start
                count += result.newton_iterations
                current = result.state
            times[label].append(elapsed / count)
            iterations[label] = count
    baseline = statistics.median(times["off"])
    for label in runs:
        median = statistics.median(times[label])
        print(f"{label:>8} {iterations[label]:>10} {1e3 * median:>12.3f} "
              f"{median / baseline:>7.2f}")


def search_scaling(repeats: int) -> None:
    print("\nSearch on the reference pancake, dhat = 0.01, samples = 8 per element")
    print(f"{'elements':>8} {'samples n':>9} {'evaluate [ms]':>13} {'per n log n [ns]':>16} "
          f"{'step_bound [ms]':>15} {'per n log n [ns]':>16}")
    for elements in SEARCH_ELEMENTS:
        curve = reference_curve(GeometrySettings(elements=elements))
        solver = StructureSolver(curve, StructureSettings())
        model = ContactModel(solver.mesh, curve.hinges, contact_settings({"dhat": 0.01}))
        dofs = solver.initial_state(0.0).dofs
        increment = np.zeros_like(dofs)
        increment[solver.mesh.free] = 1e-3 * np.random.default_rng(0).standard_normal(
            solver.mesh.n_free)
        n = model.n_samples
        scale = n * np.log2(n)
        rows = []
        for search in (True, False):
            samples = []
            for _ in range(repeats + 1):
                model.forget()   # the candidates found again, as after a long motion
                start = time.perf_counter()
                if search:
                    model.evaluate(dofs)
                else:
                    model.step_bound(dofs, increment)
                samples.append(time.perf_counter() - start)
            rows.append(statistics.median(samples[1:]))
        print(f"{elements:>8} {n:>9} {1e3 * rows[0]:>13.3f} {1e9 * rows[0] / scale:>16.1f} "
              f"{1e3 * rows[1]:>15.3f} {1e9 * rows[1] / scale:>16.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    with threadpool_limits(1):
        newton_iteration_cost(args.repeats)
        search_scaling(args.repeats)


if __name__ == "__main__":
    main()

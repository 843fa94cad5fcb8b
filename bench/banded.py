"""Benchmark of the structure's Newton solve: the hand-written banded LU against LAPACK's.

The Newton direction of a structure step is one LU with partial pivoting of the free-dof
tangent K in band storage (half bandwidth 7) with two right-hand sides, then the bordering
for the pressure (``structure_node.kernels.banded.bordered_direction``). This compares, on
the Newton systems of an inflation of the pancake (w = 9, the default grading and hinge
refinement, dt = 0.44, no traction: 40 steps to an inflated state, then the systems of the
next steps) at geometry.elements = 64, 128 and 512 (the hinge refinement adds 16 elements):

- ``hand-written``: ``bordered_direction``, the compiled LU (LAPACK ``dgbsv``'s algorithm)
  and the bordering in one call;
- ``dgbsv``: ``scipy.linalg.lapack.dgbsv`` (factorization and both solves), then the same
  bordering compiled;
- ``dgbtrf+dgbtrs``: ``scipy.linalg.lapack.dgbtrf`` and ``dgbtrs``, then the bordering;
- ``solve_banded``: ``scipy.linalg.solve_banded`` (without the finiteness check), then the
  bordering;
- ``dgbsv in numba``: LAPACK's ``dgbsv`` called from compiled code through
  ``scipy.linalg.cython_lapack`` (no Python wrapper), with the bordering, in one call.

Prints the median time of a Newton direction over ``--repeats`` runs of every system, the
ratio to the hand-written one, and whether the direction (dx and dlambda) equals the
hand-written one bit for bit on every system. BLAS runs on one thread.

    python bench/banded.py [--repeats 7] [--systems 30]

(from a source tree that is not the installed one: ``PYTHONPATH=. python bench/banded.py``)
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import ctypes  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402
from numba.extending import get_cython_function_address  # noqa: E402
from scipy.linalg import lapack, solve_banded  # noqa: E402
from threadpoolctl import threadpool_limits  # noqa: E402

from structure_node.config import GeometrySettings, StructureSettings  # noqa: E402
from structure_node.geometry import reference_curve  # noqa: E402
from structure_node.kernels import banded  # noqa: E402
from structure_node.solver import StructureSolver  # noqa: E402

ELEMENTS = (64, 128, 512)
DT = 0.44
WARM_UP_STEPS = 40
KL = KU = banded.BANDWIDTH

_VOID = ctypes.c_void_p
_DGBSV = ctypes.CFUNCTYPE(None, *(_VOID,) * 10)(
    get_cython_function_address("scipy.linalg.cython_lapack", "dgbsv"))


@njit
def numba_dgbsv_direction(band, residual, gradient, volume_error, free_index):
    """``bordered_direction`` with LAPACK's dgbsv (scipy.linalg.cython_lapack) as the LU."""
    n = residual.shape[0]
    z = np.empty((2, n)).T                       # column-major, as LAPACK's
    z[:, 0] = residual
    z[:, 1] = gradient
    # n, kl, ku, nrhs, ldab, ldb, info: LAPACK's integer arguments, passed by reference
    sizes = np.array([n, KL, KU, 2, band.shape[0], n, 0], dtype=np.int32)
    pivots = np.empty(n, dtype=np.int32)
    _DGBSV(sizes[0:].ctypes, sizes[1:].ctypes, sizes[2:].ctypes, sizes[3:].ctypes,
           band.ctypes, sizes[4:].ctypes, pivots.ctypes, z.ctypes, sizes[5:].ctypes,
           sizes[6:].ctypes)
    if sizes[6] != 0:
        return np.zeros(free_index.shape[0]), 0.0, False
    return banded.bordered_increment(z, gradient, volume_error, free_index)


def _right_hand_sides(residual, gradient):
    z = np.empty((residual.shape[0], 2), order="F")
    z[:, 0] = residual
    z[:, 1] = gradient
    return z


def dgbsv_direction(band, residual, gradient, volume_error, free_index):
    """scipy.linalg.lapack.dgbsv as the LU, the bordering compiled."""
    _, _, z, info = lapack.dgbsv(KL, KU, band, _right_hand_sides(residual, gradient),
                                 overwrite_ab=1, overwrite_b=1)
    if info != 0:
        return np.zeros(free_index.shape[0]), 0.0, False
    return banded.bordered_increment(z, gradient, volume_error, free_index)


def dgbtrf_direction(band, residual, gradient, volume_error, free_index):
    """scipy.linalg.lapack.dgbtrf and dgbtrs as the LU, the bordering compiled."""
    factors, pivots, info = lapack.dgbtrf(band, KL, KU, overwrite_ab=1)
    if info != 0:
        return np.zeros(free_index.shape[0]), 0.0, False
    z, info = lapack.dgbtrs(factors, KL, KU, _right_hand_sides(residual, gradient), pivots,
                            overwrite_b=1)
    return banded.bordered_increment(z, gradient, volume_error, free_index)


def solve_banded_direction(band, residual, gradient, volume_error, free_index):
    """scipy.linalg.solve_banded (the diagonals only: it adds the workspace rows itself)."""
    z = solve_banded((KL, KU), band[KL:], _right_hand_sides(residual, gradient),
                     overwrite_ab=True, overwrite_b=True, check_finite=False)
    return banded.bordered_increment(z, gradient, volume_error, free_index)


VARIANTS = {
    "hand-written": banded.bordered_direction,
    "dgbsv": dgbsv_direction,
    "dgbtrf+dgbtrs": dgbtrf_direction,
    "solve_banded": solve_banded_direction,
    "dgbsv in numba": numba_dgbsv_direction,
}


def newton_systems(elements: int, count: int) -> tuple[list[tuple], np.ndarray]:
    """The first ``count`` Newton systems (band, residual, gradient, volume error) after an
    inflation of WARM_UP_STEPS steps that grow the area by 1.5 % each, and free_index."""
    solver = StructureSolver(reference_curve(GeometrySettings(elements=elements)),
                             StructureSettings())
    state = solver.initial_state(0.0)
    volume = solver.volume(state.dofs)
    systems: list[tuple] = []
    original = banded.bordered_direction

    def recording(band, residual, gradient, volume_error, free_index):
        if recording.on and len(systems) < count:
            systems.append((band.copy(order="F"), residual.copy(), gradient.copy(),
                            float(volume_error)))
        return original(band, residual, gradient, volume_error, free_index)

    recording.on = False
    banded.bordered_direction = recording
    try:
        for step in range(WARM_UP_STEPS + count):
            recording.on = step >= WARM_UP_STEPS
            volume *= 1.015
            result = solver.step(state, DT, None, volume)
            if result.status != "ok":
                raise RuntimeError(f"inflation at {elements} elements: {result.message}")
            state = result.state
            if len(systems) == count:
                break
    finally:
        banded.bordered_direction = original
    return systems, solver.mesh.free_index


def measure(elements: int, repeats: int, count: int) -> dict:
    systems, free_index = newton_systems(elements, count)
    reference = [banded.bordered_direction(band.copy(order="F"), r, g, v, free_index)
                 for band, r, g, v in systems]
    row = {"elements": elements, "unknowns": systems[0][0].shape[1] + 1,
           "systems": len(systems)}
    identical = {
        name: all(ok == expected[2] and np.array_equal(increment, expected[0])
                  and pressure == expected[1]
                  for (band, r, g, v), expected in zip(systems, reference, strict=True)
                  for increment, pressure, ok in [direction(band.copy(order="F"), r, g, v,
                                                            free_index)])
        for name, direction in VARIANTS.items()
    }
    samples: dict[str, list[float]] = {name: [] for name in VARIANTS}
    for _ in range(repeats):  # the variants interleaved, so that a load hits them alike
        for name, direction in VARIANTS.items():
            bands = [band.copy(order="F") for band, _, _, _ in systems]
            begin = time.perf_counter()
            for copy, (_, r, g, v) in zip(bands, systems, strict=True):
                direction(copy, r, g, v, free_index)
            samples[name].append((time.perf_counter() - begin) / len(systems))
    for name in VARIANTS:
        row[name] = (statistics.median(samples[name]), identical[name])
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--systems", type=int, default=30)
    args = parser.parse_args()
    with threadpool_limits(limits=1):
        rows = [measure(n, args.repeats, args.systems) for n in ELEMENTS]
    print(f"Newton direction of the structure, pancake w = 9, dt = {DT}, {args.systems} "
          f"systems after {WARM_UP_STEPS} inflation steps, median of {args.repeats} runs, "
          "1 BLAS thread")
    print("us per direction (ratio to hand-written; = : bit-identical direction on every "
          "system, ! : not)")
    header = f"{'elements':>8} {'unknowns':>8} " + " ".join(f"{name:>20}" for name in VARIANTS)
    print(header)
    for row in rows:
        base = row["hand-written"][0]
        cells = [f"{1e6 * seconds:8.1f} ({seconds / base:4.2f}) {'=' if same else '!'}"
                 for seconds, same in (row[name] for name in VARIANTS)]
        print(f"{row['elements']:>8} {row['unknowns']:>8} "
              + " ".join(f"{cell:>20}" for cell in cells))


if __name__ == "__main__":
    main()

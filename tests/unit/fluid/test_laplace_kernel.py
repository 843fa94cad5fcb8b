"""The compiled Laplace collocation rows (fluid_node.kernels.laplace, through
operators.laplace_collocation_system) against the numpy operators of
operators.laplace_operators, against the same formulas in extended precision where the
closed forms lose digits, on threads or not, and their argument checks."""

import numpy as np
import pytest
from test_compiled_assembly import _polygon

from fluid_node import operators
from fluid_node.kernels.laplace import laplace_rows, laplace_rows_threaded
from fluid_node.operators import laplace_collocation_system, laplace_operators
from fluid_node.panels import Panels

TOLERANCE = 1e-12
"""Largest difference to the numpy operators, relative to the largest entry."""


def _fluxes(n: int, seed: int):
    rng = np.random.default_rng(seed)
    return rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)


def _relative(got, expected) -> float:
    return float(np.abs(got - expected).max() / np.abs(expected).max())


@pytest.mark.parametrize("kind, n", [("convex", 24), ("star", 61), ("convex", 257),
                                     ("star", 400)])
def test_compiled_rows_equal_the_numpy_operators(kind, n):
    panels = _polygon(kind, n, seed=n)
    q_start, q_end, _ = _fluxes(n, n + 1)
    single0, single1, double, _ = laplace_operators(panels)
    got_double, applied = laplace_collocation_system(panels, q_start, q_end)
    assert got_double.shape == (n, n) and applied.shape == (n,)
    assert _relative(got_double, double) <= TOLERANCE
    assert _relative(applied, single0 @ q_start + single1 @ q_end) <= TOLERANCE
    # the free term: a constant potential has no double-layer response
    assert np.abs(got_double.sum(axis=1)).max() <= 1e-13 * np.abs(got_double).max()


@pytest.mark.parametrize("kind, n", [("convex", 200), ("convex", 512), ("star", 61)])
def test_bubbles_as_accurate_as_the_numpy_operators_in_extended_precision(kind, n):
    """The bubbles' single layer loses digits to cancellation for short panels seen from
    far away (both evaluations lose the same: 6.8e-9 of the scale at 512 jittered panels);
    the compiled one is within twice the numpy one's error of the long-double value."""
    panels = _polygon(kind, n, seed=n)
    q_start, q_end, bubble = _fluxes(n, n + 2)
    long = np.longdouble
    extended = Panels(*(np.asarray(getattr(panels, name), dtype=long)
                        for name in ("nodes", "lengths", "tangents", "normals")))
    best = laplace_operators(extended)[3] @ bubble.astype(long)
    numpy_value = laplace_operators(panels)[3] @ bubble
    with_bubble = laplace_collocation_system(panels, q_start, q_end, bubble)[1]
    without = laplace_collocation_system(panels, q_start, q_end)[1]
    scale = float(np.abs(best).max())
    numpy_error = float(np.abs(numpy_value - best).max())
    error = float(np.abs((with_bubble - without) - best).max())
    assert error <= 2.0 * numpy_error + 1e-14 * scale


@pytest.mark.parametrize("blocks", [1, 2, 5])
def test_threaded_rows_equal_the_serial_rows_bit_for_bit(blocks, monkeypatch):
    panels = _polygon("star", 150, seed=4)
    q_start, q_end, bubble = _fluxes(150, 5)
    arguments = (panels.nodes, panels.tangents, panels.normals, panels.lengths, q_start,
                 q_end, bubble)
    serial = np.full((150, 150), np.nan), np.full(150, np.nan)
    threaded = np.full((150, 150), np.nan), np.full(150, np.nan)
    laplace_rows(*arguments, *serial)
    laplace_rows_threaded(*arguments, *threaded, blocks)
    for got, expected in zip(threaded, serial, strict=True):
        assert np.isfinite(expected).all() and np.array_equal(got, expected)
    monkeypatch.setattr(operators, "THREADED_PAIRS", 0)
    for got, expected in zip(laplace_collocation_system(panels, q_start, q_end, bubble),
                             serial, strict=True):
        assert np.array_equal(got, expected)


def test_into_a_larger_array_and_the_argument_checks():
    panels = _polygon("convex", 30, seed=6)
    q_start, q_end, bubble = _fluxes(30, 7)
    system = np.full((31, 31), 7.0)
    double, applied = laplace_collocation_system(panels, q_start, q_end, bubble, out=system)
    expected, expected_applied = laplace_collocation_system(panels, q_start, q_end, bubble)
    assert np.shares_memory(double, system) and np.array_equal(double, expected)
    assert np.array_equal(applied, expected_applied)
    assert np.all(system[30] == 7.0) and np.all(system[:, 30] == 7.0)  # the border is kept
    with pytest.raises(ValueError, match=r"q_end must have shape \(30,\), got \(29,\)"):
        laplace_collocation_system(panels, q_start, q_end[:-1])
    with pytest.raises(ValueError, match=r"out must be a writeable C-contiguous float64 "
                                         r"array of at least \(30, 30\), got \(29, 30\)"):
        laplace_collocation_system(panels, q_start, q_end, out=np.empty((29, 30)))

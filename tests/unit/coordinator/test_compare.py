"""Differences between runs: the exact L2(S) measure, the curve distance, `inflatables compare`."""

import math

import numpy as np
import pytest
from figure_data import lines_of, panel_titled
from test_cli import TINY_RUN, run_cli

from coordinator.analysis.compare import (
    Trajectory,
    compare_runs,
    curve_distance,
    hermite_curve,
    l2_difference,
    smallest_gap,
    trajectory,
)
from coordinator.analysis.plots import SAMPLES_PER_ELEMENT, comparison_figure
from coordinator.run.results import read_results
from structure_node.geometry import arc_curve


def test_l2_of_a_translation_is_exact():
    """x_b = x_a + d: ||d||_{L2(S)} / m(S) = |d| sqrt(L) / L, whatever the two meshes."""
    fine, coarse = arc_curve(1.0, 1.0, 16), arc_curve(1.0, 1.0, 7)
    shift = np.array([0.3, -0.4, 0.0, 0.0])
    a = fine.initial_dofs()
    b = coarse.initial_dofs() + shift
    # the coarse curve is not the fine one: compare both with themselves shifted
    length = fine.length
    assert l2_difference(fine.node_parameters, a, fine.node_parameters, a + shift) == (
        pytest.approx(0.5 * math.sqrt(length) / length, rel=1e-13))
    assert l2_difference(coarse.node_parameters, coarse.initial_dofs(),
                         coarse.node_parameters, b) == pytest.approx(
        0.5 * math.sqrt(length) / length, rel=1e-13)


def test_two_meshes_of_the_same_circle_differ_by_the_interpolation_error():
    """Hermite interpolants of one circle on 8 and 16 elements: the difference falls as h^4
    and the curve distance is the largest radial error."""
    differences, distances = [], []
    for elements in (8, 16, 32):
        coarse, fine = arc_curve(1.0, 1.0, elements), arc_curve(1.0, 1.0, 8 * elements)
        differences.append(l2_difference(coarse.node_parameters, coarse.initial_dofs(),
                                         fine.node_parameters, fine.initial_dofs()))
        distances.append(curve_distance(coarse.node_parameters, coarse.initial_dofs(),
                                        fine.node_parameters, fine.initial_dofs()))
        s = np.linspace(0.0, coarse.length, 20001)
        radial = np.abs(np.hypot(*hermite_curve(coarse.node_parameters, coarse.initial_dofs(),
                                                s).T) - 1.0).max()
        assert distances[-1] == pytest.approx(radial, rel=0.05)
    for errors in (differences, distances):
        assert all(math.log2(a / b) > 3.7 for a, b in zip(errors[:-1], errors[1:], strict=True))


def test_a_straight_membrane_moved_sideways():
    """Segment y = 0, x in [0, 2] against y = 0.1: distance 0.1 exactly, L2 0.1 / sqrt(2)."""
    nodes = np.linspace(0.0, 2.0, 5)
    flat = np.column_stack((nodes, 0 * nodes, np.ones(5), np.zeros(5)))
    moved = flat + [0.0, 0.1, 0.0, 0.0]
    assert curve_distance(nodes, flat, nodes, moved) == pytest.approx(0.1, rel=1e-12)
    assert l2_difference(nodes, flat, nodes, moved) == pytest.approx(0.1 / math.sqrt(2.0))


def test_compare_runs_maps_time_grids_and_meshes():
    curve = arc_curve(1.0, 1.0, 8)
    dofs = curve.initial_dofs()
    times = np.array([0.0, 1.0, 2.0])
    a = Trajectory(curve.node_parameters, times, np.array([dofs, dofs + 0.1, dofs + 0.2]),
                   np.array([np.nan, 1.0, 2.0]))
    halves = np.array([0.0, 0.5, 1.0, 1.5, 2.0])
    b = Trajectory(curve.node_parameters, halves, np.array([dofs + 0.05 * k for k in range(5)]),
                   np.array([np.nan, 0.5, 1.0, 1.5, 2.0]))
    assert compare_runs(a, b).mapping == "same mesh, at common step times"
    comparison = compare_runs(b, a)      # at b's half steps, a is interpolated
    assert "same mesh" in comparison.mapping and "interpolated" in comparison.mapping
    assert len(comparison.times) == 5
    np.testing.assert_allclose(comparison.l2, 0.0, atol=1e-15)       # the same motion
    # (lambda is undefined before the first step, so also within a's first step)
    np.testing.assert_allclose(comparison.pressure[2:], 0.0, atol=1e-15)
    with pytest.raises(ValueError, match="share no time span"):
        compare_runs(a, Trajectory(b.node_parameters, halves + 5.0, b.dofs, b.pressure))


def test_the_comparison_figure_draws_a_zero_difference_and_names_an_unwritable_path(tmp_path):
    """A run against itself (every difference zero, drawn on the log scale) gives a PNG;
    a path in a missing directory raises OSError."""
    curve = arc_curve(1.0, 1.0, 8)
    dofs = curve.initial_dofs()
    run = Trajectory(curve.node_parameters, np.array([0.0, 1.0]), np.array([dofs, dofs + 0.1]),
                     np.array([np.nan, 1.0]))
    comparison = compare_runs(run, run)
    path = tmp_path / "difference.png"
    comparison_figure(comparison, path, ("a.h5", "b.h5"))
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert np.array_equal(comparison.l2, [0.0, 0.0])  # a run against itself
    with pytest.raises(OSError):
        comparison_figure(comparison, tmp_path / "missing" / "difference.png", ("a.h5", "b.h5"))


def _tiny(capsys, path, *more):
    code, _, err = run_cli(capsys, "run", "--in-process", "--quiet", "--out", str(path),
                           *TINY_RUN, *more)
    assert code == 0, err
    return path


def _drawn_at(lines, times, values):
    """True if one of ``lines`` passes through every (time, value) with value > 0."""
    positive = values > 0
    for x, y in lines:
        at = {float(t): v for t, v in zip(x, y, strict=True)}
        if all(float(t) in at and at[float(t)] == pytest.approx(v, rel=1e-12)
               for t, v in zip(times[positive], values[positive], strict=True)):
            return True
    return False


def test_inflatables_compare_prints_a_summary_and_plots(capsys, tmp_path, saved_figures):
    """The figure draws the two runs' differences themselves: a curve through every
    positive L2(S)/m(S) of compare_runs at its time, and the curve distances likewise."""
    a = _tiny(capsys, tmp_path / "a.h5")
    b = _tiny(capsys, tmp_path / "b.h5", "--set", "geometry.elements=16")
    plot = tmp_path / "difference.png"
    code, out, err = run_cli(capsys, "compare", str(a), str(b), "--plot", str(plot))
    assert code == 0, err
    assert "meshes of 24 and 32 elements compared on the reference parameter s" in out
    assert "at common step times" in out
    assert "L2(S)/m(S): max " in out and "distance:   max " in out
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    comparison = compare_runs(*(trajectory(read_results(path)) for path in (a, b)))
    assert np.count_nonzero(comparison.l2 > 0) >= 4  # the meshes differ after t = 0
    drawn = [line for axis in saved_figures[plot.name].axes for line in lines_of(axis)]
    assert _drawn_at(drawn, comparison.times, comparison.l2)
    assert _drawn_at(drawn, comparison.distance_times, comparison.distance)
    code, out, _ = run_cli(capsys, "compare", str(a), str(a))
    assert code == 0 and "same mesh, at common step times" in out
    assert "L2(S)/m(S): max 0.000e+00" in out and "distance:   max 0.000e+00" in out


def test_inflatables_compare_refuses_different_geometries(capsys, tmp_path):
    a = _tiny(capsys, tmp_path / "a.h5")
    b = _tiny(capsys, tmp_path / "b.h5", "--set", "geometry.chord=0.8")
    code, _, err = run_cli(capsys, "compare", str(a), str(b))
    assert code == 2 and "are not the same geometry" in err
    code, _, err = run_cli(capsys, "compare", str(a), str(tmp_path / "missing.h5"))
    assert code == 2 and "missing.h5" in err


def test_inflatables_plot_writes_snapshots_and_histories(capsys, tmp_path, saved_figures):
    """The snapshot panel of time t draws each run's membrane at t: the Hermite curve of
    the dofs it recorded at t (the initial ones at t = 0); the volume panel draws each
    run's recorded volume history."""
    a = _tiny(capsys, tmp_path / "a.h5")
    b = _tiny(capsys, tmp_path / "b.h5", "--set", "geometry.elements=16")
    code, out, err = run_cli(capsys, "plot", str(a), str(b), "--times", "0", "1", "2",
                             "--out", str(tmp_path), "--animate", "--frames", "5")
    assert code == 0, err
    assert "(t = 0, 1, 2)" in out
    for name in ("a_snapshots.png", "a_history.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    runs = [read_results(path) for path in (a, b)]
    for t in (0.0, 1.0, 2.0):
        panel = panel_titled(saved_figures["a_snapshots.png"], f"t = {t:g}")
        drawn = lines_of(panel)
        assert len(drawn) == 2
        for (x, y), run in zip(drawn, runs, strict=True):
            dofs = (run.initial["dofs"] if t == 0.0
                    else run.steps["dofs"][list(run.steps["time"]).index(t)])
            nodes = trajectory(run).node_parameters
            s = np.linspace(nodes[0], nodes[-1], SAMPLES_PER_ELEMENT * (len(nodes) - 1) + 1)
            np.testing.assert_allclose(np.column_stack((x, y))[:-1], hermite_curve(nodes, dofs, s),
                                       rtol=0, atol=1e-14)
    volume = panel_titled(saved_figures["a_history.png"], "enclosed volume")
    for run in runs:
        assert any(np.array_equal(x, run.steps["time"]) and np.array_equal(y, run.steps["volume"])
                   for x, y in lines_of(volume))
    from PIL import Image

    with Image.open(tmp_path / "a_membrane.gif") as movie:
        assert movie.format == "GIF" and movie.n_frames == 5
    code, _, err = run_cli(capsys, "plot", str(a), "--times", "3", "--out", str(tmp_path))
    assert code == 2 and "t = 3.0 is outside the run's time span [0, 2]" in err
    code, _, err = run_cli(capsys, "plot", str(a), "--out", str(tmp_path / "new" / "dir"))
    assert code == 0, err  # made, as `study --out` makes its directory
    assert (tmp_path / "new" / "dir" / "a_snapshots.png").read_bytes()[:4] == b"\x89PNG"
    code, _, err = run_cli(capsys, "plot", str(a), "--out", str(tmp_path / "a_snapshots.png"))
    assert code == 2 and "exists and is not a directory" in err


def test_the_smallest_gap_of_a_pancake_and_of_a_circle():
    """The gap between opposite walls: 2 r for the initial pancake (separation pi r along
    its end caps), the diameter for a circle (separation just under pi R, half its
    length: the chord 2 R sin(s / 2 R)), and it closes when the two walls of the pancake
    are pushed together."""
    from structure_node.geometry import pancake_curve

    r = 1.0 / 3.0
    pancake = pancake_curve(r, 4.0, 40)
    dofs = pancake.initial_dofs()
    gap = smallest_gap(pancake.node_parameters, dofs, math.pi * r)
    assert gap == pytest.approx(2.0 * r, rel=2e-3)  # the polyline's chord error
    circle = arc_curve(1.0, 1e-3, 32)  # nearly the whole circle
    assert smallest_gap(circle.node_parameters, circle.initial_dofs(), 0.999 * math.pi) == (
        pytest.approx(2.0, rel=2e-3))
    squeezed = dofs.copy()
    middle = np.abs(squeezed[:, 0] - 2.0) < 0.5
    squeezed[middle, 1] *= 0.01  # both walls of the straight part to y = +-r / 100
    assert smallest_gap(pancake.node_parameters, squeezed, math.pi * r) == pytest.approx(
        0.02 * r, rel=1e-2)

"""The folded pancake and a user's curve from a file of points (docs/design.md#geometry-kinds):
layers and gaps measured on the sampled curve, closed-form length and area, simplicity, the
fit's order under refinement of the points, and the messages on bad files."""

from __future__ import annotations

import numpy as np
import pytest

from coordinator.run.scene import SceneError, load_scene
from structure_node.config import GeometrySettings
from structure_node.geometry import (
    FOLD_ELEMENTS,
    arc_curve,
    fitted_curve,
    folded_curve,
    pancake_curve,
    reference_curve,
)
from structure_node.points_file import first_crossing, read_points, signed_area

R, W, GAP = 1.0 / 3.0, 9.0, 0.05


def _sampled(curve, count=200_001):
    s = np.linspace(0.0, curve.length, count)
    return s, curve.positions(s)


def _crossings_at(points: np.ndarray, x: float) -> np.ndarray:
    """Heights y where the closed polygon ``points`` crosses the vertical line at x."""
    start, end = points, np.roll(points, -1, axis=0)
    crossing = (start[:, 0] - x) * (end[:, 0] - x) < 0
    a, b = start[crossing], end[crossing]
    return np.sort(a[:, 1] + (x - a[:, 0]) * (b[:, 1] - a[:, 1]) / (b[:, 0] - a[:, 0]))


@pytest.mark.parametrize("folds", [1, 2, 3])
def test_folded_layers_and_gaps_measured_on_the_curve(folds):
    curve = folded_curve(R, W, folds, GAP, 128, grading=4.0)
    _, points = _sampled(curve)
    straight = (W - folds * np.pi * (R + GAP / 2)) / (folds + 1)
    heights = _crossings_at(points, 0.5 * straight)
    assert len(heights) == 2 * (folds + 1)  # two walls a layer
    np.testing.assert_allclose(np.diff(heights)[0::2], 2 * R, atol=1e-9)  # the tube
    np.testing.assert_allclose(np.diff(heights)[1::2], GAP, atol=1e-9)  # between layers
    assert first_crossing(points) is None


@pytest.mark.parametrize("folds", [1, 2, 5])
def test_folded_length_and_area_are_the_flat_pancakes(folds):
    curve = folded_curve(R, W, folds, GAP, 96)
    flat = pancake_curve(R, W, 64)
    assert curve.length == flat.length
    assert curve.exact_area == flat.exact_area
    s, points = _sampled(curve)
    # the polygon of 2e5 samples closed by the inlet chord falls short of the curve by
    # int h^2 k^2 / 24 ds, 1.4e-8 of L with five folds (k = 40 on the inner folds)
    assert np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)) == pytest.approx(
        2 * W + 5 / 3 * np.pi * R, rel=5e-8)
    assert signed_area(points) == pytest.approx(
        2 * R * W + np.pi * R**2 - R**2 / 2 * (np.pi / 3 - np.sin(np.pi / 3)), rel=5e-8)
    np.testing.assert_allclose(points[[0, -1]], curve.hinges, atol=1e-13)
    # arc length is the parameter: the tangents are the derivatives of the positions
    step = 1e-6
    inner = s[1000:-1000:97]
    slope = (curve.positions(inner + step) - curve.positions(inner - step)) / (2 * step)
    np.testing.assert_allclose(slope, curve.tangents(inner), atol=1e-6)


def test_no_folds_is_the_pancake():
    s = np.linspace(0.0, pancake_curve(R, W, 8).length, 5001)
    np.testing.assert_allclose(folded_curve(R, W, 0, GAP, 64).positions(s),
                               pancake_curve(R, W, 64).positions(s), atol=1e-13)


def test_folded_mesh_has_nodes_at_joins_and_resolves_the_folds():
    curve = folded_curve(R, W, 2, GAP, 128, grading=4.0, hinge_refinement=8)
    rho = R + GAP / 2
    straight = (W - 2 * np.pi * rho) / 3
    pieces = [np.pi * R / 3, straight, np.pi * (rho + R), straight, np.pi * (rho - R),
              straight, np.pi * R, straight, np.pi * (rho + R), straight, np.pi * (rho - R),
              straight, np.pi * R / 3]
    joins = np.cumsum(pieces)[:-1]
    nodes = curve.node_parameters
    assert np.abs(nodes[:, None] - joins).min(axis=0).max() < 1e-12
    ends = np.concatenate([[0], joins, [curve.length]])
    per_piece = np.diff(np.searchsorted(nodes, ends + 1e-12))
    assert (per_piece[[2, 4, 6, 8, 10]] >= FOLD_ELEMENTS).all()
    assert curve.elements == 128 + 16
    sizes = np.diff(nodes)
    assert np.maximum(sizes[1:] / sizes[:-1], sizes[:-1] / sizes[1:]).max() < 4.0


def test_folded_scenes_load_with_the_flat_pancakes_volumes():
    for name in ("pancake-folded", "pancake-folded-uniform"):
        scene = load_scene(name)
        curve = reference_curve(scene.sections["geometry"])
        assert (curve.kind, curve.elements) == ("folded", 128 + 16)
        assert curve.exact_area == pancake_curve(R, W, 64).exact_area


def test_folded_without_room_for_the_layers_is_refused():
    with pytest.raises(SceneError, match=r"geometry.w = 2.0 is out of range for 2 folds: "
                                         r"accepted > folds \* pi \* \(r \+ layer_gap / 2\)"):
        load_scene("pancake-folded-uniform", ["geometry.w=2.0"])


def _arc_points(count: int, radius: float = 1.0, chord: float = 1.0) -> np.ndarray:
    alpha = np.arcsin(0.5 * chord / radius)
    angle = np.linspace(np.pi + alpha, 3 * np.pi - alpha, count)
    return radius * np.column_stack((np.cos(angle), np.sin(angle)))


def test_curve_from_arc_points_converges_at_fourth_order():
    """The spline through n points of the arc_curve's circle against the closed forms as
    the points double: its distance from the circle and from the arc's point at the same
    arc length at rate 4 (observed 3.97..4.00 from 17 points on), its length and area
    approaching rate 4 more slowly (3.68, 3.86, 3.93 from 65 to 513 points)."""
    exact = arc_curve(1.0, 1.0, 8)
    radial, position, length, area = [], [], [], []
    for count in (17, 33, 65, 129, 257, 513):
        curve = fitted_curve(_arc_points(count), 16)
        s = np.linspace(0.0, curve.length, 8001)
        points = curve.positions(s)
        radial.append(np.abs(np.linalg.norm(points, axis=1) - 1.0).max())
        position.append(np.linalg.norm(points - exact.positions(s), axis=1).max())
        length.append(abs(curve.length - exact.length))
        area.append(abs(curve.exact_area - exact.exact_area))
        np.testing.assert_allclose(np.linalg.norm(curve.tangents(s), axis=1), 1.0, rtol=1e-14)

    def rates(errors):
        return np.log2(np.array(errors[:-1]) / errors[1:])

    for errors in (radial, position):
        assert (rates(errors) > 3.9).all(), (errors, rates(errors))
    for errors in (length, area):
        assert (rates(errors)[2:] > 3.6).all() and rates(errors)[-1] > 3.9, rates(errors)
    assert radial[-1] < 1e-9


def test_curve_is_parametrised_by_its_arc_length():
    curve = fitted_curve(_arc_points(12) * [1.0, 0.6], 20)
    s = np.linspace(0.0, curve.length, 20001)
    steps = np.linalg.norm(np.diff(curve.positions(s), axis=0), axis=1)
    np.testing.assert_allclose(steps, curve.length / 20000, rtol=1e-6)
    np.testing.assert_allclose(curve.positions(np.array([0.0, curve.length])), curve.hinges,
                               atol=1e-14)


def test_curve_kind_reads_csv_and_npy(tmp_path):
    points = _arc_points(40)
    csv = tmp_path / "arc.csv"
    csv.write_text("x, y  # the arc\n" + "\n".join(f"{x:.17g}, {y:.17g}" for x, y in points))
    np.save(tmp_path / "arc.npy", points)
    for path in (csv, tmp_path / "arc.npy"):
        curve = reference_curve({"kind": "curve", "points_file": str(path), "elements": 24,
                                 "hinge_refinement": 2})
        assert curve.elements == 28
        np.testing.assert_array_equal(curve.hinges, points[[0, -1]])
        assert curve.exact_area == pytest.approx(arc_curve(1.0, 1.0, 8).exact_area, rel=1e-6)


BAD_FILES = {
    "missing": (None, "does not exist"),
    "columns": ("1, 2, 3\n4, 5, 6\n7, 8, 9\n1, 1, 1\n", "line 1: expected two columns x, y, got 3"),
    "few": ("0, 0\n1, 0\n1, 1\n", "has 3 points; at least 4 are needed"),
    "text": ("x, y\n0, 0\n1, zero\n", "line 3: expected two numbers x, y, got '1, zero'"),
    "crossing": ("0, 0\n1, 1\n1, 0\n0, 1\n", r"crosses itself: segment 0 \(points 0, 1\) meets "
                                             r"segment 2 \(points 2, 3\)"),
    "chord": ("0, 0\n1, 0\n1, 1\n-1, 0.5\n0, 1\n", "meets the inlet chord between the ends"),
    "closed": ("0, 0\n1, 0\n1, 1\n0, 1\n0, 0\n", "its ends are the hinges and must be apart"),
    "clockwise": ("0, 1\n1, 1\n1, 0\n0, 0\n", "runs clockwise"),
    "repeated": ("0, 0\n1, 0\n1, 0\n1, 1\n0, 1\n", r"repeats a point \(points 1 and 2"),
    "nan": ("0, 0\n1, 0\nnan, 1\n0, 1\n", "has NaN or inf at point 2"),
}


@pytest.mark.parametrize("defect", list(BAD_FILES))
def test_bad_points_files_are_refused_in_one_line(tmp_path, defect):
    text, message = BAD_FILES[defect]
    path = tmp_path / f"{defect}.csv"
    if text is not None:
        path.write_text(text)
    with pytest.raises(ValueError, match=message) as raised:
        read_points(path)
    assert "\n" not in str(raised.value) and str(path) in str(raised.value)
    with pytest.raises(SceneError, match=message):
        load_scene("arc-uniform", ["geometry.kind='curve'", f"geometry.points_file='{path}'"])


def test_npy_of_the_wrong_shape_and_no_file_given(tmp_path):
    np.save(tmp_path / "flat.npy", np.zeros(8))
    with pytest.raises(ValueError, match=r"must hold an array of shape \(n, 2\), got \(8,\)"):
        read_points(tmp_path / "flat.npy")
    with pytest.raises(ValueError, match="geometry.points_file is required"):
        GeometrySettings(kind="curve")


def test_a_spline_that_bends_past_the_chord_is_refused(tmp_path):
    # simple as a polygon, but the smooth curve through the points overshoots the chord
    points = np.array([[0.0, 0.0], [0.05, 0.3], [0.6, 0.5], [0.05, 0.7], [0.0, 1.0]])
    assert first_crossing(points) is None and signed_area(points) > 0
    with pytest.raises(ValueError, match=r"the spline through the points crosses the inlet "
                                         r"chord at s = 0.23"):
        fitted_curve(points, 8)


def _crossing_by_brute_force(points):
    n = len(points)

    def orientation(a, b, c):
        return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])

    for i in range(n):
        for j in range(i + 2, n):
            if (j - i) % n == n - 1:
                continue
            p, p2, q, q2 = points[i], points[(i + 1) % n], points[j], points[(j + 1) % n]
            if (orientation(p, p2, q) * orientation(p, p2, q2) <= 0
                    and orientation(q, q2, p) * orientation(q, q2, p2) <= 0
                    and (np.minimum(p, p2) <= np.maximum(q, q2)).all()
                    and (np.minimum(q, q2) <= np.maximum(p, p2)).all()):
                return i, j
    return None


def test_crossing_search_agrees_with_all_pairs_on_random_polygons():
    rng = np.random.default_rng(27)
    found = 0
    for _ in range(400):
        points = rng.random((rng.integers(4, 14), 2)) * [1.0, rng.choice([1.0, 0.01])]
        if rng.random() < 0.5:
            points[0] *= 20.0  # a long edge, as the inlet chord of a sampled curve
        expected = _crossing_by_brute_force(points)
        assert first_crossing(points) == expected
        found += expected is not None
    assert 100 < found < 390  # both outcomes are exercised


def test_a_curve_through_arc_points_inflates_as_the_arc(tmp_path):
    """arc-uniform with the arc's closed form and with the spline through 65 of its points:
    the same final pressure to 5e-8 (measured) and volume to 1e-7."""
    import h5py

    from coordinator.cli import main

    points = tmp_path / "arc.csv"
    points.write_text("\n".join(f"{x:.17g}, {y:.17g}" for x, y in _arc_points(65)))
    finals = []
    for name, extra in (("arc", []), ("curve", ["--set", "geometry.kind='curve'", "--set",
                                                f"geometry.points_file='{points}'"])):
        out = tmp_path / f"{name}.h5"
        assert main(["run", "arc-uniform", "--in-process", "--quiet", "--out", str(out),
                     *extra]) == 0
        with h5py.File(out) as results:
            finals.append((results["steps/pressure"][-1], results["steps/volume"][-1]))
    (arc_pressure, arc_volume), (curve_pressure, curve_volume) = finals
    assert curve_pressure == pytest.approx(arc_pressure, rel=5e-7)
    assert curve_volume == pytest.approx(arc_volume, rel=1e-7)

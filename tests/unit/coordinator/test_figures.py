"""Figures a reader understands unaided: the comparison's y range and its "identical", the
legend labels of runs of the same file name, notes and point labels inside their axes."""

import math
from pathlib import Path

import numpy as np
import pytest
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from coordinator.analysis import plots
from coordinator.analysis.compare import Comparison
from coordinator.studies import paper_figures
from coordinator.studies.accuracy import AccuracyRun, AccuracyStudy, front


@pytest.fixture
def drawn(monkeypatch):
    """The figures the code under test saves, kept instead of written."""
    figures = []
    monkeypatch.setattr(plots, "save", lambda figure, path: figures.append(figure))
    monkeypatch.setattr(Figure, "savefig", lambda figure, *_, **__: figures.append(figure))
    return figures


def _inside(figure, artist, axis) -> bool:
    """Whether the drawn ``artist`` lies within the axes ``axis`` (to half a pixel)."""
    renderer = figure.canvas.get_renderer()
    box, frame = artist.get_window_extent(renderer), axis.get_window_extent(renderer)
    return (box.x0 >= frame.x0 - 0.5 and box.x1 <= frame.x1 + 0.5
            and box.y0 >= frame.y0 - 0.5 and box.y1 <= frame.y1 + 0.5)


@pytest.mark.parametrize(("paths", "labels"), [
    (["A/pancake.h5", "B/pancake.h5"], ["A/pancake", "B/pancake"]),
    (["runs/a.h5", "runs/b.h5"], ["a", "b"]),
    (["x/A/p.h5", "y/A/p.h5", "z/q.h5"], ["x/A/p", "y/A/p", "q"]),
    (["same.h5", "same.h5"], ["same", "same"]),
])
def test_runs_of_the_same_file_name_get_distinct_labels(tmp_path, monkeypatch, paths, labels):
    monkeypatch.chdir(tmp_path)
    assert plots.run_labels(paths) == labels


def _comparison(l2, distance, pressure) -> Comparison:
    times = np.arange(len(l2), dtype=float)
    return Comparison(times, np.asarray(l2, float), times, np.asarray(distance, float),
                      np.asarray(pressure, float), "same mesh, at common step times")


def test_comparison_y_range_is_that_of_the_positive_differences(drawn):
    """A difference of 0 at t = 0 does not stretch the log axis to 1e-300: the range is
    [smallest positive / 2, largest * 2], and the pressure difference has its own panel."""
    plots.comparison_figure(_comparison([0.0, 1e-6, 4e-5], [0.0, 3e-5, 2e-4],
                                        [math.nan, 2e-7, 8e-7]), Path("c.png"), ("A", "B"))
    shape, pressure = drawn[0].axes
    assert shape.get_ylim() == pytest.approx((1e-6 / 2, 2e-4 * 2))
    assert pressure.get_ylim() == pytest.approx((2e-7 / 2, 8e-7 * 2))
    np.testing.assert_array_equal(pressure.lines[0].get_ydata(), [2e-7, 8e-7])
    assert "0 at 1 of 3 times" in " ".join(text.get_text() for text in shape.texts)
    for axis in (shape, pressure):
        assert "[" in axis.get_ylabel() or any("[" in line.get_label() for line in axis.lines)
    assert pressure.get_xlabel() == "t [T]"


def test_identical_runs_are_said_to_be_identical(drawn):
    plots.comparison_figure(_comparison([0.0, 0.0], [0.0, 0.0], [math.nan, 0.0]),
                            Path("c.png"), ("A", "B"))
    for axis in drawn[0].axes:
        assert [text.get_text() for text in axis.texts] == [
            "identical: every difference is 0 over t = 0 .. 1"]
        assert len(axis.lines) == 0


def test_the_difference_figure_keeps_its_notes_inside_and_labels_plainly(drawn):
    times = np.linspace(0.0, 10.0, 50)
    paper_figures.difference_figure(
        [("a vs b", {"times": times, "l2": 1e-3 * np.exp(-times) + 1e-9})], Path("d.png"),
        "title", marks=[(3.0, "inflow ends"), (9.5, "paper's T")])
    figure = drawn[0]
    axis = figure.axes[0]
    FigureCanvasAgg(figure).draw()
    assert [text.get_text() for text in axis.texts] == [" inflow ends", " paper's T"]
    assert all(_inside(figure, text, axis) for text in axis.texts)
    assert axis.get_ylabel().startswith("$")  # mathtext, drawn as a formula
    assert "{L2(S)}" not in axis.get_ylabel()


def test_accuracy_front_point_labels_stay_inside_the_axes(drawn):
    """The labels sit 4 points above or 11 below their points: the lowest and the rightmost
    ones too, with the axes' margins."""
    runs = []
    for setting, values, walls, errors in (
            ("elements", (32, 64, 128), (3.0, 4.0, 7.0), (2e-2, 1.1e-2, 9.8e-3)),
            ("dt", (0.88, 0.44, 0.11), (2.8, 3.8, 14.3), (2.3e-2, 1.1e-2, 1.6e-3))):
        for value, wall, error in zip(values, walls, errors, strict=True):
            runs.append(AccuracyRun("stokes", setting, value, None, None, "ok", wall,
                                    errors={"l2": np.array([error]),
                                            "pressure": np.array([10 * error])}))
    front(AccuracyStudy(runs, np.array([25.0, 200.0]), {}, [], {}), Path("f.png"))
    figure = drawn[0]
    FigureCanvasAgg(figure).draw()  # its window was closed: a canvas to draw on again
    for axis in figure.axes:
        labels = [text for text in axis.texts if text.get_text()]
        assert len(labels) == 6
        assert all(_inside(figure, text, axis) for text in labels), axis.get_title()

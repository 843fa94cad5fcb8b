"""What a saved matplotlib figure shows (for the ``saved_figures`` fixture of conftest.py)."""

import numpy as np


def lines_of(axis) -> list[tuple[np.ndarray, np.ndarray]]:
    """(x, y) arrays of every line drawn on a matplotlib axis."""
    return [(np.asarray(line.get_xdata(), float), np.asarray(line.get_ydata(), float))
            for line in axis.get_lines()]


def panel_titled(figure, title: str):
    """The one visible axis of ``figure`` whose title starts with ``title``."""
    found = [axis for axis in figure.axes
             if axis.get_visible() and axis.get_title().startswith(title)]
    assert len(found) == 1, [axis.get_title() for axis in figure.axes]
    return found[0]

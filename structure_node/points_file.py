"""A user's membrane from a file of points (``geometry.kind = "curve"``), read and checked.

The file holds the points of the membrane in order from the lower hinge to the upper hinge:
a CSV file of two columns x, y (a header line of non-numbers is skipped; ``#`` starts a
comment) or a ``.npy`` array of shape (n, 2). The first and the last point are the hinges;
the straight inlet chord from the last point back to the first closes the contour, which
must be simple and counter-clockwise (the interior on the left when walking from the lower
hinge along the points). Every defect raises a ValueError of one line naming the file and
the problem (:func:`read_points`); :func:`first_crossing` is the simplicity test, also
applied to the fitted curve (``structure_node/fitted_curve.py``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["MIN_POINTS", "first_crossing", "read_points", "signed_area"]

MIN_POINTS = 4
"""Fewest points accepted: the not-a-knot cubic spline through them needs four."""

LONG_EDGE = 4.0
"""Edges longer than this many times the median edge are tested against every edge."""

REPEATED_FRACTION = 1e-12
"""Consecutive points closer than this fraction of the bounding box's diameter repeat."""


def signed_area(polygon: np.ndarray) -> float:
    """Shoelace area 1/2 sum_j (x_j y_{j+1} - x_{j+1} y_j) of the closed polygon (n, 2):
    positive for a counter-clockwise one."""
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def first_crossing(polygon: np.ndarray) -> tuple[int, int] | None:
    """The first pair (i, j), i < j, of non-adjacent edges of the closed polygon (n, 2)
    that meet (edge k from vertex k to vertex k + 1 mod n), or None for a simple polygon.

    Two segments p p' and q q' meet when the orientations o(p, p', q), o(p, p', q') have
    opposite signs or one is zero, and so do o(q, q', p), o(q, q', p'), with
    o(a, b, c) = (b - a) x (c - a), and their bounding boxes overlap (for collinear
    pairs). Two edges of lengths l, l' can only meet when their midpoints are within
    (l + l') / 2: the candidates among the short edges (at most LONG_EDGE times the median
    length) come from a k-d tree of the midpoints (scipy's cKDTree), and each long edge
    (the inlet chord of a finely sampled curve) is paired with every edge. O(n log n) for
    a curve whose edges are of comparable length.
    """
    from scipy.spatial import cKDTree

    start = np.asarray(polygon, dtype=float)
    end = np.roll(start, -1, axis=0)
    n = len(start)
    lengths = np.linalg.norm(end - start, axis=1)
    long = lengths > LONG_EDGE * np.median(lengths)
    short = np.flatnonzero(~long)
    reach = float(lengths[short].max())
    near = cKDTree(0.5 * (start + end)[short]).query_pairs(reach * (1.0 + 1e-9),
                                                           output_type="ndarray")
    pairs = [short[near].reshape(-1, 2)] + [
        np.column_stack((np.full(n, edge), np.arange(n))) for edge in np.flatnonzero(long)]
    i, j = np.sort(np.concatenate(pairs), axis=1).T
    gap = (j - i) % n
    keep = (gap != 0) & (gap != 1) & (gap != n - 1)
    i, j = i[keep], j[keep]

    def orientation(a, b, c):
        return ((b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1])
                - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]))

    p, p2, q, q2 = start[i], end[i], start[j], end[j]
    low, high = np.minimum(start, end), np.maximum(start, end)
    meet = ((orientation(p, p2, q) * orientation(p, p2, q2) <= 0)
            & (orientation(q, q2, p) * orientation(q, q2, p2) <= 0)
            & (low[i] <= high[j]).all(axis=1) & (low[j] <= high[i]).all(axis=1))
    if not meet.any():
        return None
    first = np.lexsort((j[meet], i[meet]))[0]
    return int(i[meet][first]), int(j[meet][first])


def _loaded(path: Path) -> np.ndarray:
    if path.suffix.lower() == ".npy":
        try:
            return np.load(path, allow_pickle=False)
        except (OSError, ValueError) as error:
            raise ValueError(f"geometry.points_file {str(path)!r} is not a readable .npy "
                             f"array ({error})") from None
    rows: list[list[float]] = []
    first = True
    for number, line in enumerate(path.read_text(errors="replace").splitlines(), start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        fields = [field.strip() for field in text.replace(";", ",").split(",")]
        header, first = first, False
        try:
            rows.append([float(field) for field in fields])
        except ValueError:
            if header:  # the first line may name the columns
                continue
            raise ValueError(f"geometry.points_file {str(path)!r} line {number}: "
                             f"expected two numbers x, y, got {text!r}") from None
        if len(fields) != 2:
            raise ValueError(f"geometry.points_file {str(path)!r} line {number}: expected two "
                             f"columns x, y, got {len(fields)}")
    return np.array(rows, dtype=float).reshape(-1, 2)


def read_points(path: str | Path) -> np.ndarray:
    """The membrane's points from ``path`` (CSV or .npy, see the module docstring), checked.

    Returns
    -------
    ndarray, shape (n, 2), n >= MIN_POINTS
        The points, lower hinge first, upper hinge last.

    Raises
    ------
    ValueError
        One line naming the file and the defect: missing or unreadable, not of shape
        (n, 2), fewer than MIN_POINTS points, NaN or inf, repeated consecutive points, ends
        that coincide (no inlet between the hinges), a contour (points and inlet chord)
        that crosses itself, or a clockwise one.
    """
    path = Path(path)
    name = f"geometry.points_file {str(path)!r}"
    if not str(path) or not path.is_file():
        raise ValueError(f"{name} does not exist (a CSV file of x, y or a .npy array of "
                         "shape (n, 2), relative to the working directory)")
    points = _loaded(path)
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f"{name} must hold an array of shape (n, 2), got {points.shape}")
    points = np.asarray(points, dtype=float)
    if len(points) < MIN_POINTS:
        raise ValueError(f"{name} has {len(points)} points; at least {MIN_POINTS} are needed "
                         "(the cubic spline through them)")
    if not np.isfinite(points).all():
        first = int(np.argwhere(~np.isfinite(points))[0, 0])
        raise ValueError(f"{name} has NaN or inf at point {first}")
    diameter = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    if (steps <= REPEATED_FRACTION * diameter).any():
        first = int(np.argmax(steps <= REPEATED_FRACTION * diameter))
        raise ValueError(f"{name} repeats a point (points {first} and {first + 1} coincide)")
    if np.linalg.norm(points[-1] - points[0]) <= REPEATED_FRACTION * diameter:
        raise ValueError(f"{name}: its ends are the hinges and must be apart (the inlet chord "
                         "runs between them), but the first and last point coincide")
    crossing = first_crossing(points)
    if crossing is not None:
        i, j = crossing
        where = ("the inlet chord between the ends" if j == len(points) - 1
                 else f"segment {j} (points {j}, {j + 1})")
        raise ValueError(f"{name} crosses itself: segment {i} (points {i}, {i + 1}) meets "
                         f"{where}")
    if signed_area(points) <= 0.0:
        raise ValueError(f"{name} runs clockwise (the enclosed area is on the right): list "
                         "the points from the lower hinge counter-clockwise to the upper one")
    return points

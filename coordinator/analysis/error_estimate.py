"""A run's estimate of its own global error in time and in space, from companion runs.

A run of step h (``run.dt``, or the tolerance of error-controlled steps) on n elements is
accompanied by four runs of the same scene (``coordinator.run.companions``), coarsened
by a factor c in time (c = 2 in ``run.dt`` with fixed steps, c = 4 in ``run.time_tolerance``
and ``run.pressure_tolerance`` with error-controlled ones) and by 2 in space (elements and
inlet panels halved):

    T1 = (n, c h),   T2 = (n, c^2 h),   S1 = (n / 2, c h),   S2 = (n / 4, c h).

With the error of a discretisation taken as E(h) ~ K h^p, successive differences fall by a
ratio rho = c^p; Richardson's extrapolation then gives the error of the finer of two runs
from their difference d = |u_h - u_ch| as d / (rho - 1). The ratio is observed, not
assumed: with d1(t) = |u(n, h) - u(T1)| and d2(t) = |u(T1) - u(T2)|,

    rho_time = max_t d2 / max_t d1,      e_time(t) = d1(t) / (rho_time - 1),

and in space, at the coarser step c h (time and space errors add to leading order, so
the spatial error of T1 stands for the run's), with s1 = |u(T1) - u(S1)|,
s2 = |u(S1) - u(S2)|,

    rho_space = max_t s2 / max_t s1,     e_space(t) = s1(t) / (rho_space - 1).

The estimate of the run's error is e(t) = e_time(t) + e_space(t). The observed order is
p = log(rho) / log(c). A ratio outside [RATIO_FLOOR, c^(order + 1)] (order: the scheme's
in time, 4 for cubic Hermite elements in space) says the runs are not in the asymptotic
range; it is clamped there and the estimate says so in its notes (below the floor the
estimate is a guess of at most 1 / (RATIO_FLOOR - 1) = 5 times the difference).

Two measures, those of the accuracy tables (``coordinator.analysis.compare``): the shape,
the symmetric Hausdorff distance of the membranes (a length), at up to SHAPE_TIMES times;
and the pressure, |lambda_a - lambda_b|, at every step of T2. Both are taken at the step
times of T2, common to all five runs with fixed steps; with error-controlled steps the
runs are interpolated linearly in time to them (``Trajectory.at``).

Written to the results file as ``/error_estimate`` (``write_estimate``, layout in
``coordinator.run.results.layout``), read back as ``Results.error_estimate``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from .compare import Trajectory, curve_distance

__all__ = ["ESTIMATE_SAMPLES_PER_LENGTH", "RATIO_FLOOR", "SHAPE_TIMES", "SPACE_ORDER",
           "ErrorEstimate", "Part", "Resolved", "distances", "estimate", "estimate_from",
           "estimate_line", "resolved", "write_estimate"]

RATIO_FLOOR = 1.2
"""The smallest ratio of successive differences taken as converging (module docstring)."""

SPACE_ORDER = 4
"""The cubic Hermite elements' order in L2, the ceiling of the observed spatial order."""

SHAPE_TIMES = 200
"""Most times at which the shape difference is measured (each a curve distance)."""

ESTIMATE_SAMPLES_PER_LENGTH = 100
"""Curve samples per unit length for the estimate's distances: spacing 0.01, a chord error
of 4e-5 at the pancake's curvature 3, below the errors estimated (>= 1e-4), and 4 times
cheaper than the accuracy tables' 400."""


@dataclass(frozen=True)
class Part:
    """One part of the estimate (time or space), for one measure.

    Attributes
    ----------
    ratio : the observed ratio rho of successive differences, clamped (module docstring).
    order : log(rho) / log(c) of the unclamped ratio (nan when a difference is 0).
    error : (K,) the estimated error at the estimate's times.
    note : "" or why the ratio was clamped.
    """

    ratio: float
    order: float
    error: np.ndarray
    note: str = ""


@dataclass
class ErrorEstimate:
    """A run's estimated global error (module docstring).

    Attributes
    ----------
    shape_times, shape, shape_time, shape_space : (M,) times and the estimated error of
        the membrane's shape there (a length): total, in time, in space.
    pressure_times, pressure, pressure_time, pressure_space : (K,) the same for the
        pressure level lambda (absolute, in lambda's units).
    max_pressure : the run's largest |lambda| (to state the pressure error relative).
    orders : observed orders and ratios, ``{"shape_time": p, ..., "ratio_shape_time": rho}``.
    factors : the coarsening factors ``{"time": c, "space": 2}``.
    notes : the parts out of the asymptotic range, in words.
    companions : what ran beside the run: name -> {"overrides", "status", "wall_time"}.
    """

    shape_times: np.ndarray
    shape: np.ndarray
    shape_time: np.ndarray
    shape_space: np.ndarray
    pressure_times: np.ndarray
    pressure: np.ndarray
    pressure_time: np.ndarray
    pressure_space: np.ndarray
    max_pressure: float
    orders: dict[str, float] = field(default_factory=dict)
    factors: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    companions: dict[str, Any] = field(default_factory=dict)

    def at(self, t: float) -> tuple[float, float]:
        """The estimated (shape, pressure) error at the estimate's time nearest t."""
        shape = float(self.shape[int(np.argmin(np.abs(self.shape_times - t)))])
        pressure = float(self.pressure[int(np.argmin(np.abs(self.pressure_times - t)))])
        return shape, pressure


def _part(d1: np.ndarray, d2: np.ndarray | None, factor: float, order: int,
          what: str) -> Part:
    """Richardson's estimate from the differences d1 (fine) and d2 (coarse; None when the
    coarsest companion failed: the ratio is then RATIO_FLOOR's)."""
    fine = float(np.nanmax(d1, initial=0.0))
    ceiling = factor ** (order + 1)
    if fine == 0.0:
        return Part(ceiling, math.nan, np.zeros_like(d1),
                    f"{what}: the run and its first companion agree exactly")
    if d2 is None:
        return Part(RATIO_FLOOR, math.nan, np.nan_to_num(d1) / (RATIO_FLOOR - 1.0),
                    f"{what}: no coarsest companion, the estimate is "
                    f"{1 / (RATIO_FLOOR - 1):g} times the difference")
    ratio = float(np.nanmax(d2, initial=0.0)) / fine
    observed = math.log(ratio) / math.log(factor) if ratio > 0 else math.nan
    note = ""
    if ratio < RATIO_FLOOR:
        note = (f"{what}: the differences do not fall (ratio {ratio:.3g} < {RATIO_FLOOR}): "
                f"not in the asymptotic range, the estimate is {1 / (RATIO_FLOOR - 1):g} "
                "times the difference")
    elif ratio > ceiling:
        note = (f"{what}: the differences fall faster than order {order + 1} (ratio "
                f"{ratio:.3g}): the coarsest companion is off the asymptotic range, taken "
                f"as order {order + 1}")
    clamped = min(max(ratio, RATIO_FLOOR), ceiling)
    return Part(clamped, observed, np.nan_to_num(d1) / (clamped - 1.0), note)


def distances(a: Trajectory, b: Trajectory, times: np.ndarray) -> np.ndarray:
    """The curve distance of two runs at ``times``, sampled for the estimate
    (ESTIMATE_SAMPLES_PER_LENGTH)."""
    return np.array([curve_distance(a.node_parameters, a.at(t)[0], b.node_parameters,
                                    b.at(t)[0], ESTIMATE_SAMPLES_PER_LENGTH)
                     for t in times])


def _pressures(a: Trajectory, b: Trajectory, times: np.ndarray) -> np.ndarray:
    return np.array([abs(a.at(t)[1] - b.at(t)[1]) for t in times])


def estimate(run: Trajectory, companions: Mapping[str, Trajectory], time_order: int,
             time_factor: float) -> ErrorEstimate:
    """The estimated global error of ``run`` from its companions (module docstring).

    Parameters
    ----------
    run : the run's trajectory.
    companions : the trajectories of "time-1", "time-2", "space-1", "space-2" (the
        coarsest of each, "time-2" and "space-2", may be missing: a companion that
        failed; that part is then RATIO_FLOOR's).
    time_order : the order of the run's time scheme (it caps the time ratio).
    time_factor : c, the coarsening in time (2 for dt, 4 for a tolerance).
    """
    t1, s1 = companions["time-1"], companions["space-1"]
    t2, s2 = companions.get("time-2"), companions.get("space-2")
    present = [trajectory for trajectory in (run, t1, t2, s1, s2) if trajectory is not None]
    end = min(trajectory.times[-1] for trajectory in present)
    coarsest = (t2 or t1).times
    grid = coarsest[(coarsest > 0.0) & (coarsest <= end)]
    if not len(grid):
        raise ValueError("the companion runs share no step with the run")
    picks = np.unique(np.linspace(0, len(grid) - 1, min(SHAPE_TIMES, len(grid))).astype(int))
    shape_times = grid[picks]
    parts = {}
    for measure, times, difference in (("shape", shape_times, distances),
                                       ("pressure", grid, _pressures)):
        parts[measure, "time"] = _part(
            difference(run, t1, times), None if t2 is None else difference(t1, t2, times),
            time_factor, time_order, f"{measure} in time")
        parts[measure, "space"] = _part(
            difference(t1, s1, times), None if s2 is None else difference(s1, s2, times),
            2.0, SPACE_ORDER, f"{measure} in space")
    max_pressure = float(np.nanmax(np.abs(run.pressure), initial=0.0))
    return ErrorEstimate(
        shape_times=shape_times,
        shape=parts["shape", "time"].error + parts["shape", "space"].error,
        shape_time=parts["shape", "time"].error,
        shape_space=parts["shape", "space"].error,
        pressure_times=grid,
        pressure=parts["pressure", "time"].error + parts["pressure", "space"].error,
        pressure_time=parts["pressure", "time"].error,
        pressure_space=parts["pressure", "space"].error,
        max_pressure=max_pressure,
        orders={**{f"{m}_{w}": part.order for (m, w), part in parts.items()},
                **{f"ratio_{m}_{w}": part.ratio for (m, w), part in parts.items()}},
        factors={"time": float(time_factor), "space": 2.0},
        notes=[part.note for part in parts.values() if part.note],
    )


ARRAYS = ("shape_times", "shape", "shape_time", "shape_space", "pressure_times", "pressure",
          "pressure_time", "pressure_space")
"""The estimate's datasets in ``/error_estimate``."""


def write_estimate(path: str | Path, result: ErrorEstimate) -> None:
    """Store ``result`` as the group ``/error_estimate`` of a finished results file
    (replacing an earlier one): the arrays as datasets, the rest as JSON attributes."""
    values = asdict(result)
    with h5py.File(path, "a", locking=False) as h5:
        if "error_estimate" in h5:
            del h5["error_estimate"]
        group = h5.create_group("error_estimate")
        for name in ARRAYS:
            group.create_dataset(name, data=np.asarray(values[name], dtype=float))
        group.attrs["max_pressure"] = result.max_pressure
        for name in ("orders", "factors", "notes", "companions"):
            group.attrs[name] = json.dumps(values[name])


def estimate_from(group: Mapping[str, Any]) -> ErrorEstimate:
    """An :class:`ErrorEstimate` from the mapping read from ``/error_estimate``
    (``Results.error_estimate``: arrays, ``max_pressure`` and the JSON attributes)."""
    return ErrorEstimate(
        **{name: np.asarray(group[name]) for name in ARRAYS},
        max_pressure=float(group["max_pressure"]),
        **{name: json.loads(group[name]) for name in ("orders", "factors", "notes",
                                                      "companions")},
    )


MARKS = (150.0, 300.0, 500.0)
"""The times the end-of-run line quotes the estimate at (those inside the run)."""


def estimate_line(result: ErrorEstimate | str) -> str:
    """The end-of-run line of the error estimate: the largest estimated errors of the
    shape and of the pressure (of max |lambda|) and their values at MARKS."""
    if isinstance(result, str):
        return f"error estimate: none ({result})"
    relative = 100.0 / result.max_pressure if result.max_pressure > 0 else float("nan")
    marks = [t for t in MARKS if t <= result.shape_times[-1]]
    at = ", ".join(f"t = {t:g}: {result.at(t)[0]:.1e} / {result.at(t)[1] * relative:.2g} %"
                   for t in marks)
    walls = [entry.get("wall_time", 0.0) for entry in result.companions.values()]
    companions = (f" ({len(walls)} runs, {sum(walls):.3g} s)" if walls else "")
    return (f"error estimate (time + space, from companion runs{companions}): shape <= "
            f"{result.shape.max():.1e}, pressure <= {result.pressure.max() * relative:.2g} % "
            f"of max lambda" + (f"; {at}" if at else "")
            + ("; " + "; ".join(result.notes) if result.notes else ""))


@dataclass(frozen=True)
class Resolved:
    """A difference of two runs beside their numerical errors (``resolved``).

    Attributes
    ----------
    times : (K,) the times compared.
    difference : (K,) the difference of the runs there.
    error : (K,) the sum of the two runs' estimated errors there.
    """

    times: np.ndarray
    difference: np.ndarray
    error: np.ndarray

    @property
    def above(self) -> np.ndarray:
        """Where the difference exceeds the numerical error (a difference of the models)."""
        return self.difference > self.error

    def line(self, measure: str) -> str:
        """The difference in words: where it is above the numerical error and where not."""
        above = self.above
        text = (f"{measure}: difference <= {self.difference.max():.2e}, numerical error "
                f"(A + B, estimated) <= {self.error.max():.2e}; ")
        if above.all():
            return text + "the difference is above the numerical error at every time"
        if not above.any():
            return text + ("the difference is below the numerical error at every time: "
                           "not resolved by these runs")
        below = self.times[~above]
        return text + (f"above it at {above.sum()} of {len(above)} times, below it at "
                       f"{len(below)} (t = {below[0]:.4g} .. {below[-1]:.4g})")


def resolved(times: np.ndarray, difference: np.ndarray, first: ErrorEstimate,
             second: ErrorEstimate, measure: str) -> Resolved:
    """A difference of two runs at ``times`` beside their estimated errors there (each
    interpolated linearly in time from its own estimate's times); ``measure``: "shape"
    or "pressure". Times outside both estimates' spans are left out."""
    attribute = {"shape": ("shape_times", "shape"),
                 "pressure": ("pressure_times", "pressure")}[measure]
    times, difference = np.asarray(times, dtype=float), np.asarray(difference, dtype=float)
    inside = np.ones(len(times), dtype=bool)
    error = np.zeros(len(times))
    for found in (first, second):
        known, values = (getattr(found, name) for name in attribute)
        inside &= (times >= known[0]) & (times <= known[-1])
        error += np.interp(times, known, values)
    inside &= np.isfinite(difference)
    return Resolved(times[inside], difference[inside], error[inside])

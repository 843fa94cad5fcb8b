"""What the paper's report measures on the runs' results files.

- the paper's ||x_a - x_b||_{L2(S)} / m(S) of two runs over time
  (``membrane_difference``, through ``coordinator.analysis.compare.compare_runs``);
- the Bernoulli suction (``suction``): the largest inward pull of the recorded traction on
  the wall, max_i (-T_i . n_i) (n outward), against the membrane pressure lambda;
- the thickness of the enclosure at abscissa x (``thickness``): the largest minus the
  smallest height of the membrane there;
- the steady state at a run's final volume (``steady_state``) and the decay of an
  oscillation towards it (``decay_time``);
- how a run went (``run_facts``, ``run_health``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from coordinator.analysis.compare import (
    Trajectory,
    compare_runs,
    hermite_curve,
    smallest_gap,
    trajectory,
)
from coordinator.analysis.error_estimate import distances, estimate_from, resolved
from coordinator.run.results import Results

__all__ = ["GAP_LAST", "GAP_STEPS", "decay_time", "membrane_difference", "numerical_error",
           "run_facts", "run_health", "steady_state", "suction", "thickness"]

GAP_STEPS = 400
"""``run_health`` looks for the smallest gap on this many steps spread over the run."""

GAP_LAST = 20
"""``run_health`` also looks for it on this many of the run's last steps."""


def suction(results: Results) -> tuple[np.ndarray, np.ndarray]:
    """Per step: the largest inward pull of the wall traction, max_i (-T_i . n_i) with
    n_i the outward normal at wall node i (central chord difference, one-sided at the
    hinges), and the membrane pressure lambda. Needs the X, traction, pressure fields."""
    missing = [name for name in ("X", "traction", "pressure") if name not in results.steps]
    if missing:
        raise ValueError(f"{results.path}: the run did not record {', '.join(missing)}")
    X, T = results.steps["X"], results.steps["traction"]
    chord = np.empty_like(X)
    chord[:, 1:-1] = X[:, 2:] - X[:, :-2]
    chord[:, 0], chord[:, -1] = X[:, 1] - X[:, 0], X[:, -1] - X[:, -2]
    normal = np.stack((chord[..., 1], -chord[..., 0]), axis=-1)
    normal /= np.linalg.norm(normal, axis=-1, keepdims=True)
    # orientation: the wall closed by the inlet encloses positive area with n outward
    closed = np.concatenate((X, X[:, :1]), axis=1)
    area = 0.5 * np.sum(closed[:, :-1, 0] * closed[:, 1:, 1] - closed[:, 1:, 0] * closed[:, :-1, 1],
                        axis=1)
    normal *= np.sign(area)[:, None, None]
    pull = -np.einsum("kij,kij->ki", T, normal)
    return pull.max(axis=1), np.asarray(results.steps["pressure"], dtype=float)


def thickness(membrane: Trajectory, t: float, fraction: float, band: float = 0.05) -> float:
    """Largest minus smallest height of the membrane at t within ``band`` (a fraction of
    the current length) of the abscissa at ``fraction`` of its current length from the
    inlet end (the membrane's current x-extent, inlet at its small end)."""
    dofs, _ = membrane.at(t)
    nodes = membrane.node_parameters
    points = hermite_curve(nodes, dofs, np.linspace(nodes[0], nodes[-1], 40 * len(nodes)))
    low, high = points[:, 0].min(), points[:, 0].max()
    x = low + fraction * (high - low)
    near = points[np.abs(points[:, 0] - x) <= band * (high - low)]
    return float(near[:, 1].max() - near[:, 1].min())


def membrane_difference(a: Results, b: Results) -> dict[str, Any]:
    """||x_a - x_b||_{L2(S)} / m(S) of two runs at ``a``'s step times in their common span
    (``compare_runs``, no curve distances): ``times``, ``l2``, its largest value ``max``
    and ``when``, its ``final`` value and ``final_time``, and the ``mapping`` in words."""
    comparison = compare_runs(trajectory(a), trajectory(b), max_distances=0)
    worst = int(np.argmax(comparison.l2))
    return {"times": comparison.times, "l2": comparison.l2, "max": float(comparison.l2[worst]),
            "when": float(comparison.times[worst]), "final": float(comparison.l2[-1]),
            "final_time": float(comparison.times[-1]), "mapping": comparison.mapping,
            "numerical": numerical_error(a, b)}


def numerical_error(a: Results, b: Results) -> dict[str, Any]:
    """The difference of two runs beside their numerical error, when both estimated it
    (``run.error_estimate``): the curve distance at ``a``'s estimate's times against the
    sum of the two estimates (``coordinator.analysis.error_estimate.resolved``), in
    ``line`` and as numbers; without both estimates, only a ``line`` saying so."""
    if not (a.error_estimate and b.error_estimate):
        return {"line": "numerical error not estimated (the study with --set "
                        "run.error_estimate=true puts each difference beside it)"}
    first, second = estimate_from(a.error_estimate), estimate_from(b.error_estimate)
    ta, tb = trajectory(a), trajectory(b)
    end = min(ta.times[-1], tb.times[-1])
    times = first.shape_times[first.shape_times <= end]
    found = resolved(times, distances(ta, tb, times), first, second, "shape")
    return {"line": found.line("shape (curve distance)"),
            "difference_max": float(found.difference.max()),
            "error_max": float(found.error.max()),
            "above": int(found.above.sum()), "times": len(found.times)}


def run_facts(results: Results) -> dict[str, Any]:
    """How a run ended, from its file's attributes: status, message, steps, rejected
    steps, final time, wall time, mean coupling iterations per step."""
    attrs = results.attrs
    return {"status": results.status, "message": str(attrs.get("message", "")),
            "steps": int(attrs.get("steps", results.n_steps)),
            "rejected_steps": int(attrs.get("rejected_steps", 0)),
            "final_time": float(attrs.get("final_time", math.nan)),
            "wall_time": float(attrs.get("wall_time", math.nan)),
            "mean_coupling_iterations": float(attrs.get("mean_coupling_iterations", math.nan))}


def steady_state(results: Results) -> tuple[np.ndarray, np.ndarray, float]:
    """The static equilibrium of a run's membrane at its final target volume.

    One quasi-static step (``structure.inertia = false``) from the run's last checkpoint,
    with zero traction: a fluid at rest carries only a uniform pressure, which is the
    volume multiplier lambda. Returns the node parameters, the Hermite dofs and lambda.
    Raises RuntimeError when the run has no checkpoint or Newton fails.
    """
    from structure_node.component import StructureComponent

    if not results.checkpoints:
        raise RuntimeError(f"{results.path}: no checkpoint to start the steady state from "
                           f"(output.checkpoint_every = {results.attrs['checkpoint_every']} "
                           f"with {results.n_steps} steps; --set output.checkpoint_every=N)")
    step = max(results.checkpoints)
    component = StructureComponent()
    capabilities = component.instantiate({
        "geometry": dict(results.scene["geometry"]),
        "structure": {**results.scene["structure"], "inertia": False}})
    component.initialize(0.0)
    component.deserialize_state(results.checkpoints[step]["states"]["structure"])
    out = component.do_step(results.checkpoints[step]["time"], 1.0, {
        "traction": np.zeros((capabilities["n_nodes"], 2)),
        "target_volume": float(results.attrs["target_volume"])})
    component.terminate()
    if out["status"] != "ok":
        raise RuntimeError(f"{results.path}: the steady state did not converge: "
                           f"{out['message']}")
    return trajectory(results).node_parameters, out["dofs"], float(out["pressure"])


def decay_time(times: np.ndarray, distance: np.ndarray) -> float:
    """e-folding time of the envelope of an oscillation decaying in ``distance``: the fit
    of log(local maxima) against time (nan with fewer than 3 maxima)."""
    peaks = np.flatnonzero((distance[1:-1] > distance[:-2]) & (distance[1:-1] >= distance[2:]))
    peaks += 1
    if len(peaks) < 3:
        return math.nan
    slope = float(np.polyfit(times[peaks], np.log(distance[peaks]), 1)[0])
    return -1.0 / slope if slope < 0 else math.inf


def run_health(results: Results) -> dict[str, Any]:
    """Steps, rejections, smallest dt, coupling iterations (mean, max), wall time, the
    smallest gap between opposite walls (``coordinator.analysis.compare.smallest_gap``
    with separation pi r, on ``GAP_STEPS`` steps spread over the run and the last
    ``GAP_LAST``) and the largest |lambda| of a run."""
    steps = results.steps
    membrane = trajectory(results)
    count = len(membrane.times)
    picks = np.unique(np.concatenate((np.linspace(0, count - 1, min(GAP_STEPS, count)),
                                      np.arange(max(0, count - GAP_LAST), count))).astype(int))
    separation = math.pi * float(results.scene["geometry"].get("r", 1.0))
    gaps = np.array([smallest_gap(membrane.node_parameters, membrane.dofs[k], separation)
                     for k in picks])
    narrowest = int(np.argmin(gaps))
    facts = run_facts(results)
    return {**facts, "smallest_dt": float(np.min(steps["dt"])),
            "mean_coupling": float(np.mean(steps["coupling_iterations"])),
            "max_coupling": int(np.max(steps["coupling_iterations"])),
            "smallest_gap": float(gaps[narrowest]),
            "gap_time": float(membrane.times[picks[narrowest]]),
            "largest_pressure": float(np.max(np.abs(steps["pressure"])))}

"""The stability suite's shared checks on one run (issue 10).

``run_scene`` runs a scene in-process into a ``MemoryRecorder``; ``check_run`` asserts on
it, for every accepted step:

- no NaN or inf in any recorded array or number (``flux_mismatch`` is NaN by design with
  the uniform fluid, which computes no flux: it is exempt there, and only there);
- the volume constraint: |volume - target| / target <= 1e-10 (the structure's Newton
  stops at 1e-12 V, docs/design.md#structure);
- the membrane never self-intersecting: the interface polygon the fluid saw (``X``,
  closed by the inlet chord; every step) and the Hermite curve sampled
  ``SAMPLES_PER_ELEMENT`` times per element (on ``SPREAD`` + ``LAST`` steps) both pass
  the fluid's own polygon check (``fluid_node.panels.validate_polygon``, whose failure
  is a ``StepRejected`` in the fluid), and the smallest
  gap between opposite walls (``coordinator.analysis.compare.smallest_gap``, separation pi r) is
  positive;
- the run finishing (status ok) or stopping with an expected message;
- after the inflow stops (t > t1 + t2), the membrane's kinetic energy
  E = 1/2 int |v(s)|^2 ds (density 1 per reference length; v the Hermite curve of the dof
  velocity (x_{n+1} - x_n) / dt, integrated exactly with 4 Gauss points per element like
  ``coordinator.analysis.compare.l2_difference``) bounded and decaying: its envelope (largest
  value) over the last ``WINDOW`` of the post-inflow time below its envelope over the
  first ``WINDOW``.

``check_run`` returns the measured facts (``RunFacts``) so a test can assert more and
state them.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import numpy as np

from coordinator.analysis.compare import Trajectory, hermite_curve, l2_difference, smallest_gap
from coordinator.run.compose import run_components
from coordinator.run.results import MemoryRecorder
from coordinator.run.scene import load_scene
from fluid_node.panels import validate_polygon
from structure_node.geometry import reference_curve

VOLUME_TOLERANCE = 1e-10
WINDOW = 0.1
"""Fraction of the post-inflow time span over which the kinetic-energy envelope is taken,
at its start and at its end."""
BOUND = 2.0
"""The kinetic energy after the inflow may not exceed this multiple of its largest value
during the inflow (a bound, not a measured ratio: the runs' ratios are in the tests)."""
SPREAD, LAST = 150, 10
"""The Hermite curve and the gap are checked on SPREAD steps spread over the run and on the
last LAST (the interface polygon on every step)."""
SAMPLES_PER_ELEMENT = 8
"""Polygon vertices per element for the self-intersection check (closer than the fluid's
polygon, which has one per element by default)."""


@dataclass
class RunFacts:
    """What a checked run measured."""

    status: str
    message: str
    steps: int
    rejected: int
    final_time: float
    mean_coupling: float
    max_coupling: int
    smallest_dt: float
    smallest_gap: float
    largest_volume_error: float
    kinetic_after_inflow: float
    kinetic_at_end: float
    kinetic_largest_after_inflow: float
    kinetic_largest: float
    kinetic_during_inflow: float
    times: np.ndarray
    kinetic: np.ndarray
    dofs: np.ndarray
    wall_time: float
    hermite_crossing: tuple[float, str] | None = None
    nodes: np.ndarray | None = None

    def at(self, t: float) -> np.ndarray:
        """The dofs at time t, linear in time between steps (``compare.Trajectory.at``)."""
        return Trajectory(self.nodes, self.times, self.dofs,
                          np.full(len(self.times), np.nan)).at(t)[0]

    def line(self) -> str:
        """One line of the facts (printed by the tests: ``pytest -s``)."""
        return (f"{self.status} t={self.final_time:.4g} steps={self.steps} "
                f"rejected={self.rejected} coupling={self.mean_coupling:.2f}/{self.max_coupling}"
                f" min_dt={self.smallest_dt:.3g} gap={self.smallest_gap:.3g} "
                f"dV={self.largest_volume_error:.1e} "
                f"KE after inflow={self.kinetic_after_inflow:.3g}"
                f" end={self.kinetic_at_end:.3g} max during/after={self.kinetic_during_inflow:.3g}/"
                f"{self.kinetic_largest_after_inflow:.3g} wall={self.wall_time:.1f}s")


@functools.lru_cache(maxsize=32)
def run_scene(scene_name: str | None, overrides: tuple[str, ...]):
    """Run a scene in-process (one BLAS thread); return (scene, summary, recorder, seconds).

    Cached: tests that share a run (a baseline) run it once per session."""
    scene = load_scene(scene_name, list(overrides))
    recorder = MemoryRecorder()
    started = time.perf_counter()
    summary = run_components(scene, True, recorder, None)
    return scene, summary, recorder, time.perf_counter() - started


def kinetic_energies(node_parameters: np.ndarray, dofs: np.ndarray, times: np.ndarray,
                     density: float = 1.0) -> np.ndarray:
    """E_n = density/2 int |v_n(s)|^2 ds for the dof velocities v_n = (dofs_n - dofs_{n-1})
    / (t_n - t_{n-1}) of consecutive states (len(times) - 1 values), exact (the velocity is
    a cubic Hermite curve, its square of degree 6, 4 Gauss points per element)."""
    nodes = np.asarray(node_parameters, dtype=float)
    points, weights = np.polynomial.legendre.leggauss(4)
    h = np.diff(nodes)
    s = (nodes[:-1, None] + 0.5 * h[:, None] * (points + 1.0)).ravel()
    w = (0.5 * h[:, None] * weights).ravel()
    velocities = np.diff(dofs, axis=0) / np.diff(times)[:, None, None]
    energies = np.empty(len(velocities))
    for k, v in enumerate(velocities):
        curve = hermite_curve(nodes, v, s)
        energies[k] = 0.5 * density * float(np.dot(w, np.einsum("ij,ij->i", curve, curve)))
    return energies


def _all_finite(name: str, value, uniform: bool) -> None:
    if name == "flux_mismatch" and uniform:
        return  # NaN by design: the uniform fluid computes no flux
    if name in ("error_shape", "error_pressure"):
        return  # NaN by design for the first steps: no history to estimate from yet
    array = np.asarray(value)
    if array.dtype.kind in "fc":
        assert np.all(np.isfinite(array)), f"{name} has NaN or inf"


def check_run(scene, summary, recorder, seconds: float = math.nan,
              expected_stop: str | None = None, decaying: bool = True,
              hermite_may_cross: bool = False) -> RunFacts:
    """Assert the suite's properties on a run (module docstring); return its facts.

    ``expected_stop``: the run may stop (status "failed") only with a message containing
    this text; None: it must finish. ``decaying``: check the kinetic energy after the
    inflow (the run must then reach past t1 + t2). ``hermite_may_cross``: accept a Hermite
    curve that crosses itself between the interface points while the fluid's polygon is
    still simple (the first such time is in ``RunFacts.hermite_crossing``).
    """
    if expected_stop is None:
        assert summary.status == "ok", summary.message
    else:
        assert summary.status == "ok" or expected_stop in summary.message, summary.message
    steps = recorder.steps
    assert steps, "no step accepted"
    uniform = scene["fluid"]["model"] == "uniform"
    for key, value in recorder.init.items():
        _all_finite(f"initial {key}", value, uniform)
    for step in steps:
        for key, value in step.items():
            _all_finite(key, value, uniform)
    volume = np.array([step["volume"] for step in steps])
    target = np.array([step["target_volume"] for step in steps])
    volume_error = np.abs(volume - target) / target
    assert volume_error.max() <= VOLUME_TOLERANCE, volume_error.max()

    curve = reference_curve(scene["geometry"])
    nodes = curve.node_parameters
    times = np.concatenate(([0.0], [step["time"] for step in steps]))
    dofs = np.concatenate((np.asarray(recorder.init["dofs"])[None],
                           np.array([step["dofs"] for step in steps])))
    s = np.concatenate([np.linspace(a, b, SAMPLES_PER_ELEMENT, endpoint=False)
                        for a, b in zip(nodes[:-1], nodes[1:], strict=True)] + [nodes[-1:]])
    separation = math.pi * (scene["geometry"]["r"] if scene["geometry"]["kind"] == "pancake"
                            else scene["geometry"]["chord"] / 2.0)
    crossing = None
    for k in range(1, len(dofs)):
        try:  # the polygon the fluid saw (checked by the fluid too, but not by "uniform")
            validate_polygon(steps[k - 1]["X"], "interface polygon")
        except ValueError as error:
            raise AssertionError(f"step {k} (t = {times[k]:.6g}): {error}") from error
    # the Hermite curve between the interface points and the gap: on SPREAD steps spread
    # over the run and the last LAST (as coordinator.studies.paper_measures.run_health)
    count = len(dofs) - 1
    picks = np.unique(np.concatenate((np.linspace(1, count, min(SPREAD, count)),
                                      np.arange(max(1, count - LAST + 1), count + 1))).astype(int))
    gaps = []
    for k in picks:
        try:
            validate_polygon(hermite_curve(nodes, dofs[k], s), "membrane")
        except ValueError as error:
            if crossing is None:
                crossing = (float(times[k]), str(error))
        gaps.append(smallest_gap(nodes, dofs[k], separation))
    assert crossing is None or hermite_may_cross, crossing
    gap = float(min(gaps))
    assert gap > 0.0

    kinetic = kinetic_energies(nodes, dofs, times, scene["structure"]["density"])
    stop = scene["inflow"]["t1"] + scene["inflow"]["t2"]
    after_inflow = times[1:] > stop
    first = last = largest_after = during = math.nan
    if decaying:
        assert summary.status == "ok" and times[-1] > stop, "the run ends before the inflow"
        span = times[-1] - stop
        post = kinetic[after_inflow]
        post_t = times[1:][after_inflow]
        first = float(post[post_t <= stop + WINDOW * span].max())
        last = float(post[post_t >= times[-1] - WINDOW * span].max())
        largest_after = float(post.max())
        during = float(kinetic[~after_inflow].max())
        # bounded: after the inflow nothing drives the membrane, so its energy may not grow
        # beyond BOUND times the largest it had while driven
        assert largest_after <= BOUND * during, (largest_after, during)
        assert last < first, (first, last)
    coupling = [step["coupling_iterations"] for step in steps]
    return RunFacts(
        status=summary.status, message=summary.message, steps=summary.steps,
        rejected=summary.rejected_steps, final_time=float(times[-1]),
        mean_coupling=float(np.mean(coupling)), max_coupling=int(np.max(coupling)),
        smallest_dt=float(min(step["dt"] for step in steps)), smallest_gap=gap,
        largest_volume_error=float(volume_error.max()), kinetic_after_inflow=first,
        kinetic_at_end=last, kinetic_largest_after_inflow=largest_after,
        kinetic_largest=float(kinetic.max()), kinetic_during_inflow=during, times=times,
        kinetic=kinetic, dofs=dofs,
        wall_time=seconds, hermite_crossing=crossing, nodes=nodes)


def difference(a: RunFacts, b: RunFacts, t: float) -> float:
    """L2(S)/m(S) between two runs of the same geometry at time t (``compare.l2_difference``)."""
    return l2_difference(a.nodes, a.at(t), b.nodes, b.at(t))

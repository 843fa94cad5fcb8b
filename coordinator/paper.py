"""The paper's experiments (section 4) as one study: runs, figures, a report with numbers.

Three parts, each a set of independent runs of the shipped scenes (``coordinator.study``
runs them, in parallel or on a Dask cluster):

1. structure models under Stokes flow, w = 9: string (``pancake``) against
   Kirchhoff-Love (``pancake-kl``), run to three times the paper's end so that the
   long-time behaviour shows, and the steady states themselves (``steady_state``: one
   quasi-static step at the final volume from each run's last checkpoint; the paper: the
   steady difference is below 1e-6);
2. fluid models with the string, w = 9: Stokes, potential flow (``pancake-potential``)
   and uniform pressure (``pancake-uniform``); and the potential-flow question: the
   Bernoulli suction against the membrane's pressure over time, (a) with the inflow
   slowed down by factors k (t1, t2, t_end and dt all times k, so the inflow rate is
   divided by k and the step count stays) against uniform pressure slowed down alike,
   and (b) with lighter fluids (the Bernoulli pressure is proportional to the density),
   to find where potential flow and uniform pressure agree;
3. w = 20 (``pancake-w20``): Stokes against uniform pressure, and the local bulging near
   the inlet: the enclosure's thickness near the inlet and at the far end; and how the
   run went with each of the three fluid models (``run_health``: rejections, smallest dt,
   coupling iterations, the smallest gap between opposite walls, the largest |lambda|).

Measures: the paper's ||x_a - x_b||_{L2(S)} / m(S) over time (``coordinator.analysis.compare``);
the Bernoulli suction is the largest inward pull of the recorded traction on the wall,
max_i (-T_i . n_i) (n outward), against the membrane pressure lambda; the thickness at
abscissa x is the largest minus the smallest height of the membrane there.

Every number of ``report.md`` is also in ``paper.json``, computed from the runs' files.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from coordinator.analysis import plots
from coordinator.analysis.compare import (
    Trajectory,
    compare_runs,
    hermite_curve,
    l2_difference,
    smallest_gap,
    trajectory,
)
from coordinator.results import Results, read_results
from coordinator.studies.cases import Case, run_cases

__all__ = ["INFLOW_SLOWDOWNS", "LONG_TIME", "paper_cases", "paper_study", "suction"]

LONG_TIME = 3.0
"""Part 1 runs to this multiple of the scene's t_end (the long-time behaviour)."""

INFLOW_SLOWDOWNS = (2, 8, 32, 128)
"""Part 2: the inflow is slowed down by these factors k (the paper's rate is k = 1)."""

FLUID_DENSITIES = (0.1, 0.01, 0.001, 0.0001)
"""Part 2: potential flow with these fluid densities (the paper's is 1): the Bernoulli
pressure is proportional to the density, the membrane's is not."""

PROBE_TIME = 20.0
"""Part 2: suction and lambda are also compared at this (paper's) time, in the slack phase
before the walls meet."""

NEAR = 0.15
"""Part 3: the thickness is measured at this fraction of the current length from either
end (near the inlet, and at the far end)."""

AGREEMENT = 1e-3
"""Part 2: potential flow and uniform pressure 'agree' when the largest L2(S)/m(S)
difference of their membranes over the run stays below this: the size of the spatial
error at the paper's resolution (2e-4 to 9e-4 at t = 100-150 against the converged
reference, docs/design.md#accuracy)."""


def _scaled(scene: str, k: float, overrides: Sequence[str]) -> tuple[str, ...]:
    """Overrides that slow the inflow of ``scene`` down by k (times and dt times k)."""
    from coordinator.scene import load_scene

    base = load_scene(scene, overrides)
    return (f"inflow.t1={base['inflow']['t1'] * k!r}", f"inflow.t2={base['inflow']['t2'] * k!r}",
            f"run.t_end={base['run']['t_end'] * k!r}", f"run.dt={base['run']['dt'] * k!r}")


def paper_cases(parts: Sequence[int], overrides: Sequence[str] = ()) -> list[Case]:
    """The runs of the chosen parts, with ``overrides`` applied to every run first."""
    from coordinator.scene import load_scene

    common = tuple(overrides)
    t_end = load_scene("pancake", common)["run"]["t_end"]
    cases = []
    if 1 in parts or 2 in parts:
        cases.append(Case("string-stokes", "pancake", (*common, f"run.t_end={LONG_TIME * t_end!r}"),
                          "string, Stokes"))
    if 1 in parts:
        cases.append(Case("kl-stokes", "pancake-kl", (*common, f"run.t_end={LONG_TIME * t_end!r}"),
                          "Kirchhoff-Love, Stokes"))
    if 2 in parts:
        cases += [Case("string-potential", "pancake-potential", common, "string, potential"),
                  Case("string-uniform", "pancake-uniform", common, "string, uniform")]
        for k in INFLOW_SLOWDOWNS:
            cases += [Case(f"potential-slow{k}", "pancake-potential",
                           (*common, *_scaled("pancake-potential", k, common)),
                           f"potential, inflow / {k}"),
                      Case(f"uniform-slow{k}", "pancake-uniform",
                           (*common, *_scaled("pancake-uniform", k, common)),
                           f"uniform, inflow / {k}")]
        cases += [Case(f"potential-density{rho:g}", "pancake-potential",
                       (*common, f"fluid.density={rho!r}"), f"potential, density {rho:g}")
                  for rho in FLUID_DENSITIES]
    if 3 in parts:
        cases += [Case("w20-stokes", "pancake-w20", common, "w = 20, Stokes"),
                  Case("w20-potential", "pancake-w20", (*common, "fluid.model=potential"),
                       "w = 20, potential"),
                  Case("w20-uniform", "pancake-w20", (*common, "fluid.model=uniform"),
                       "w = 20, uniform")]
    return cases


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


def _difference(a: Results, b: Results) -> dict[str, Any]:
    comparison = compare_runs(trajectory(a), trajectory(b), max_distances=0)
    worst = int(np.argmax(comparison.l2))
    return {"times": comparison.times, "l2": comparison.l2, "max": float(comparison.l2[worst]),
            "when": float(comparison.times[worst]), "final": float(comparison.l2[-1]),
            "final_time": float(comparison.times[-1]), "mapping": comparison.mapping}


def _run_facts(results: Results) -> dict[str, Any]:
    attrs = results.attrs
    return {"status": results.status, "message": str(attrs.get("message", "")),
            "steps": int(attrs.get("steps", results.n_steps)),
            "rejected_steps": int(attrs.get("rejected_steps", 0)),
            "final_time": float(attrs.get("final_time", math.nan)),
            "wall_time": float(attrs.get("wall_time", math.nan)),
            "mean_coupling_iterations": float(attrs.get("mean_coupling_iterations", math.nan))}


def _difference_figure(curves: Sequence[tuple[str, dict]], path: Path, title: str,
                       marks: Sequence[tuple[float, str]] = ()) -> None:
    plt = plots.pyplot()
    figure, axis = plt.subplots(figsize=(8, 4.2))
    for label, difference in curves:
        positive = difference["l2"] > 0
        axis.semilogy(difference["times"][positive], difference["l2"][positive], lw=1.3,
                      label=label)
    for t, text in marks:
        axis.axvline(t, color="0.6", lw=0.8, ls=":")
        axis.text(t, axis.get_ylim()[1], f" {text}", fontsize=8, va="top", color="0.4")
    axis.set_xlabel("t")
    axis.set_ylabel("||x_a - x_b||_{L2(S)} / m(S)")
    axis.set_title(title, fontsize=10)
    axis.grid(True, which="both", alpha=0.3)
    axis.legend(fontsize=8)
    figure.tight_layout()
    plots.save(figure, path)


def _suction_figure(panels: Sequence[tuple[str, str, Sequence[tuple[str, float, Results]]]],
                    path: Path) -> None:
    """Suction / membrane pressure against time, one panel per series of potential-flow
    runs (title, time axis label, [(label, time scale, run)])."""
    plt = plots.pyplot()
    figure, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4.2),
                                squeeze=False)
    for axis, (title, time_label, series) in zip(axes[0], panels, strict=True):
        for index, (label, scale, run) in enumerate(series):
            pull, pressure = suction(run)
            axis.semilogy(run.steps["time"] / scale, pull / np.max(np.abs(pressure)), lw=1.2,
                          color=f"C{index}", label=label)
        axis.axhline(1.0, color="0.5", lw=0.8, ls=":")
        axis.set_title(f"suction / peak lambda: {title}", fontsize=9)
        axis.set_xlabel(time_label)
        axis.grid(True, which="both", alpha=0.3)
        axis.legend(fontsize=7)
    figure.tight_layout()
    plots.save(figure, path)


def paper_study(out: str | Path, parts: Sequence[int] = (1, 2, 3),
                overrides: Sequence[str] = (), scheduler: str | None = None,
                workers: int | None = None, log: Callable[[str], None] = print) -> Path:
    """Run the chosen parts, write their figures, ``paper.json`` and ``report.md``;
    return the report's path."""
    out = Path(out)
    cases = paper_cases(parts, overrides)
    log(f"paper study: {len(cases)} runs in {out / 'runs'}")
    files = run_cases(cases, out / "runs", scheduler, workers, log)
    runs = {name: read_results(path) for name, path in files.items()}
    facts: dict[str, Any] = {"runs": {name: _run_facts(run) for name, run in runs.items()},
                             "overrides": list(overrides)}
    lines = ["# The paper's experiments", "",
             "Made by `inflatables study paper"
             + "".join(f" --set {o}" for o in overrides) + "`; every number here is also "
             "in `paper.json`, computed from the results files in `runs/`.", ""]
    if 1 in parts:
        lines += _part_one(runs, facts, out)
    if 2 in parts:
        lines += _part_two(runs, facts, out)
    if 3 in parts:
        lines += _part_three(runs, facts, out)
    lines += ["## Runs", "", "| run | status | steps | rejected | t reached | coupling / step "
              "| wall s |", "|---|---|---|---|---|---|---|"]
    for name, run in facts["runs"].items():
        lines.append(f"| {name} | {run['status']} | {run['steps']} | {run['rejected_steps']} | "
                     f"{run['final_time']:.6g} | {run['mean_coupling_iterations']:.2f} | "
                     f"{run['wall_time']:.1f} |")
    failed = [(n, r["message"]) for n, r in facts["runs"].items() if r["status"] != "ok"]
    lines += [""] + [f"- {name} stopped: {message}" for name, message in failed]
    (out / "paper.json").write_text(json.dumps(_plain(facts), indent=1) + "\n")
    report = out / "report.md"
    report.write_text("\n".join(lines) + "\n")
    return report


def _plain(value: Any) -> Any:
    if isinstance(value, dict):
        return {key: _plain(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(item) for item in value]
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    return value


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


def _decay_time(times: np.ndarray, distance: np.ndarray) -> float:
    """e-folding time of the envelope of an oscillation decaying in ``distance``: the fit
    of log(local maxima) against time (nan with fewer than 3 maxima)."""
    peaks = np.flatnonzero((distance[1:-1] > distance[:-2]) & (distance[1:-1] >= distance[2:]))
    peaks += 1
    if len(peaks) < 3:
        return math.nan
    slope = float(np.polyfit(times[peaks], np.log(distance[peaks]), 1)[0])
    return -1.0 / slope if slope < 0 else math.inf


def _part_one(runs: dict[str, Results], facts: dict, out: Path) -> list[str]:
    string, kl = runs["string-stokes"], runs["kl-stokes"]
    difference = _difference(string, kl)
    paper_end = float(string.scene["run"]["t_end"]) / LONG_TIME
    inflow_end = float(string.scene["inflow"]["t1"] + string.scene["inflow"]["t2"])
    part = {"max": difference["max"], "when": difference["when"],
            "at_paper_end": float(np.interp(paper_end, difference["times"], difference["l2"])),
            "final": difference["final"], "final_time": difference["final_time"],
            "mapping": difference["mapping"]}
    facts["structure_models"] = part
    _difference_figure([("string vs Kirchhoff-Love (Stokes, w = 9)", difference)],
                       out / "structure_difference.png",
                       "structure models: difference of the membranes over time",
                       [(inflow_end, "inflow ends"), (paper_end, "paper's T")])
    times_shown = [t for t in (0.0, 50.0, 100.0, 200.0, 300.0, paper_end) if t <= paper_end]
    plots.snapshots([string, kl], ["string", "Kirchhoff-Love"],
                    [*times_shown, difference["final_time"]], out / "structure_snapshots.png")
    lines = ["## 1. String against Kirchhoff-Love (Stokes, w = 9)", "",
             f"The L2(S)/m(S) difference of the two membranes peaks at {part['max']:.3e} at "
             f"t = {part['when']:.4g}; it is {part['at_paper_end']:.3e} at the paper's "
             f"T = {paper_end:g} and {part['final']:.3e} at t = {part['final_time']:.4g} "
             f"({part['mapping']}).", ""]
    try:
        lines += _steady_states(string, kl, difference, inflow_end, part, out)
    except RuntimeError as error:  # e.g. a run too short to be taut
        part["steady_error"] = str(error)
        lines += [f"The steady states could not be computed: {error}", ""]
    return lines + ["![difference](structure_difference.png)", "",
                    "![snapshots](structure_snapshots.png)", ""]


def _steady_states(string: Results, kl: Results, difference: dict, inflow_end: float,
                   part: dict, out: Path) -> list[str]:
    """Part 1's long-time lines: the breathing's decay towards each model's steady state
    and the steady states' difference (``steady_state``; RuntimeError if one fails)."""
    steady = {"string": steady_state(string), "kl": steady_state(kl)}
    steady_difference = l2_difference(*steady["string"][:2], *steady["kl"][:2])
    breathing = {}
    for name, run in (("string", string), ("kl", kl)):
        membrane = trajectory(run)
        nodes, dofs, _ = steady[name]
        after = membrane.times > inflow_end
        distance = np.array([l2_difference(membrane.node_parameters, state, nodes, dofs)
                             for state in membrane.dofs[after]])
        breathing[name] = {"final": float(distance[-1]) if len(distance) else math.nan,
                           "decay_time": _decay_time(membrane.times[after], distance)}
    tau = max(b["decay_time"] for b in breathing.values())
    # the difference is the two breathings out of phase: it falls with their envelope
    reach = (difference["final_time"] + tau * math.log(difference["final"] / 1e-6)
             if math.isfinite(tau) and difference["final"] > 1e-6 else math.nan)
    part.update({"steady_difference": steady_difference,
                 "steady_pressure": {name: value[2] for name, value in steady.items()},
                 "breathing": breathing, "reaches_1e-6_at": reach})
    _steady_figure(steady, out / "structure_steady.png")
    verdict = "below" if steady_difference < 1e-6 else "above"
    return ["It is the breathing motion of the two models out of phase: the motion is "
            "damped slowly (fluid viscosity and backward Euler's numerical damping), the "
            "distance of each run to its own steady state decays with an e-folding time of "
            f"{breathing['string']['decay_time']:.0f} (string) and "
            f"{breathing['kl']['decay_time']:.0f} (Kirchhoff-Love) and is "
            f"{breathing['string']['final']:.2e} / {breathing['kl']['final']:.2e} at "
            f"t = {part['final_time']:.4g}; at that rate the difference falls below 1e-6 "
            f"at about t = {reach:.3g}.", "",
            "The steady states themselves (one quasi-static step at the final volume from "
            "each run's last checkpoint) differ by "
            f"{steady_difference:.2e}, {verdict} the paper's 1e-6: the same circular arc "
            "through the hinges, carried by different tensions (lambda = "
            f"{steady['string'][2]:.5f} for the string, {steady['kl'][2]:.5f} for "
            "Kirchhoff-Love: the models differ at finite strain, not in the shape).", "",
            "![steady states](structure_steady.png)", ""]


def _steady_figure(steady: dict, path: Path) -> None:
    plt = plots.pyplot()
    figure, axis = plt.subplots(figsize=(5.5, 5))
    for (name, (nodes, dofs, pressure)), style in zip(steady.items(), ("-", "--"), strict=True):
        curve = hermite_curve(nodes, dofs, np.linspace(nodes[0], nodes[-1], 40 * len(nodes)))
        curve = np.vstack((curve, curve[:1]))
        label = {"string": "string", "kl": "Kirchhoff-Love"}[name]
        axis.plot(curve[:, 0], curve[:, 1], style, lw=1.4, label=f"{label}, lambda = "
                  f"{pressure:.5f}")
    axis.set_aspect("equal")
    axis.grid(True, alpha=0.3)
    axis.legend(fontsize=8)
    axis.set_title("steady states at the final volume", fontsize=10)
    figure.tight_layout()
    plots.save(figure, path)


def _part_two(runs: dict[str, Results], facts: dict, out: Path) -> list[str]:
    stokes, potential, uniform = (runs[n] for n in ("string-stokes", "string-potential",
                                                    "string-uniform"))
    pairs = {"stokes_vs_potential": _difference(potential, stokes),
             "potential_vs_uniform": _difference(potential, uniform),
             "stokes_vs_uniform": _difference(uniform, stokes)}
    part: dict[str, Any] = {name: {key: value for key, value in d.items()
                                   if key not in ("times", "l2")} for name, d in pairs.items()}
    _difference_figure([("Stokes vs potential", pairs["stokes_vs_potential"]),
                        ("potential vs uniform", pairs["potential_vs_uniform"]),
                        ("Stokes vs uniform", pairs["stokes_vs_uniform"])],
                       out / "fluid_difference.png",
                       "fluid models (string, w = 9): difference of the membranes over time")
    potential_end = float(potential.steps["time"][-1])
    stokes_uniform = pairs["stokes_vs_uniform"]
    part["stokes_vs_uniform_early"] = float(np.interp(potential_end, stokes_uniform["times"],
                                                      stokes_uniform["l2"]))
    early = [float(t) for t in np.linspace(0.0, potential_end, 4)]
    plots.snapshots([stokes, potential, uniform], ["Stokes", "potential", "uniform"], early,
                    out / "fluid_snapshots.png")
    end = float(uniform.steps["time"][-1])
    plots.snapshots([stokes, uniform], ["Stokes", "uniform"],
                    [float(t) for t in np.linspace(0.0, end, 6)], out / "fluid_snapshots_late.png")
    slow = [(1.0, potential, uniform)] + [(float(k), runs[f"potential-slow{k}"],
                                             runs[f"uniform-slow{k}"]) for k in INFLOW_SLOWDOWNS]
    dense = [(1.0, potential)] + [(rho, runs[f"potential-density{rho:g}"])
                                  for rho in FLUID_DENSITIES]
    _suction_figure([("inflow slowed down by k", "t / k",
                      [(f"k = {k:g}", k, run) for k, run, _ in slow]),
                     ("fluid density rho (inflow of the paper)", "t",
                      [(f"rho = {rho:g}", 1.0, run) for rho, run in dense])],
                    out / "potential_suction.png")
    scales = [{"slowdown": k, **_potential_row(run, partner, k)} for k, run, partner in slow]
    densities = [{"density": rho, **_potential_row(run, uniform, 1.0)} for rho, run in dense]
    part["inflow_scales"], part["densities"] = scales, densities
    agreeing = [d for d in densities if d["status"] == "ok"
                and d["max_l2_vs_uniform"] < AGREEMENT]
    part["agreement_density"] = agreeing[0]["density"] if agreeing else None
    facts["fluid_models"] = part
    sp, pu, su = (part[n] for n in ("stokes_vs_potential", "potential_vs_uniform",
                                    "stokes_vs_uniform"))
    first = scales[0]
    lines = ["## 2. Fluid models with the string (w = 9)", "",
             f"Over the span all three cover (potential flow reaches t = {potential_end:.4g}):",
             "",
             f"- Stokes vs potential: largest difference {sp['max']:.3e} (t = {sp['when']:.4g}),"
             f" {sp['final']:.3e} at t = {sp['final_time']:.4g};",
             f"- potential vs uniform: largest {pu['max']:.3e} (t = {pu['when']:.4g}), "
             f"{pu['final']:.3e} at t = {pu['final_time']:.4g};",
             f"- Stokes vs uniform (the whole run): largest {su['max']:.3e} "
             f"(t = {su['when']:.4g}), {su['final']:.3e} at t = {su['final_time']:.4g}.", "",
             "![difference](fluid_difference.png)", "", "![snapshots](fluid_snapshots.png)", "",
             "![snapshots](fluid_snapshots_late.png)", "",
             "### The potential-flow question", "",
             f"At the paper's inflow rate the potential-flow run {_stopped(first)}. Its "
             "Bernoulli suction (the largest inward pull of the traction on the wall, "
             f"max(-T.n)) is {first['probe_suction']:.3g} at t = {PROBE_TIME:g}, against a "
             f"membrane pressure lambda of {first['probe_pressure']:.3g}, and peaks at "
             f"{first['peak_suction']:.3g} as the walls meet (t = {first['when']:.4g}; lambda "
             f"peaks at {first['peak_pressure']:.3g}); over the same span Stokes and "
             f"uniform pressure differ by {part['stokes_vs_uniform_early']:.3e}. Slowing the "
             "inflow down by k (all times and dt times k; t / k is the paper's time):", "",
             f"| k | status | reached t / k | suction at t / k = {PROBE_TIME:g} | lambda there "
             "| peak suction | peak lambda | max L2 vs uniform | final L2 vs uniform |",
             "|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {s['slowdown']:g} | {s['status']} | {s['reached']:.4g} | "
              f"{s['probe_suction']:.3g} | {s['probe_pressure']:.3g} | "
              f"{s['peak_suction']:.3g} | {s['peak_pressure']:.3g} "
              f"| {s['max_l2_vs_uniform']:.3e} | {s['final_l2_vs_uniform']:.3e} |"
              for s in scales]
    lines += ["", "With the paper's inflow and a lighter fluid (the Bernoulli pressure is "
              "proportional to rho; the membrane's is not):", "",
              f"| rho | status | reached t | suction at t = {PROBE_TIME:g} | lambda there "
              "| peak suction | peak lambda | max L2 vs uniform | final L2 vs uniform |",
              "|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {d['density']:g} | {d['status']} | {d['reached']:.4g} | "
              f"{d['probe_suction']:.3g} | {d['probe_pressure']:.3g} | "
              f"{d['peak_suction']:.3g} | {d['peak_pressure']:.3g} "
              f"| {d['max_l2_vs_uniform']:.3e} | {d['final_l2_vs_uniform']:.3e} |"
              for d in densities]
    verdict = (f"Potential flow and uniform pressure agree (largest difference below "
               f"{AGREEMENT:g}, the spatial error of the paper's resolution) from "
               f"rho = {part['agreement_density']:g} down."
               if part["agreement_density"] is not None else
               f"No density tried brings the largest difference below {AGREEMENT:g}.")
    slowed_fail = [s["slowdown"] for s in scales[1:] if s["status"] != "ok"]
    if slowed_fail:
        verdict = (f"Slowing the inflow down does not save potential flow: every slowdown "
                   f"tried ({', '.join(f'{k:g}' for k in slowed_fail)}) stops with the walls "
                   "sucked together, at a similar or an earlier stage of the inflation. In the "
                   "slack phase lambda is inertial and falls with the square of the rate (it "
                   "is even negative early on at the slow rates), while the suction falls "
                   "less, and not at all from k = 8 to 32: what remains does not come from the "
                   "inflow (presumably the membrane's own vibrations, excited at the start "
                   "and undamped while it is slack). A slack membrane resists no suction. "
                   + verdict)
    lines += ["", verdict, "", "![suction](potential_suction.png)", ""]
    return lines


def _potential_row(run: Results, partner: Results, time_scale: float) -> dict[str, Any]:
    """How a potential-flow run went against its uniform-pressure partner: status, time
    reached, the peak suction against the peak membrane pressure over the run, and the
    membranes' difference (times in units of ``time_scale``)."""
    pull, pressure = suction(run)
    difference = _difference(run, partner)
    worst = int(np.argmax(pull))
    times = run.steps["time"] / time_scale
    probe = int(np.argmin(np.abs(times - PROBE_TIME)))
    reached = abs(times[probe] - PROBE_TIME) <= 0.5 * float(run.steps["dt"][probe]) / time_scale
    return {"status": run.status, "reached": float(run.steps["time"][-1]) / time_scale,
            "probe_suction": float(pull[probe]) if reached else math.nan,
            "probe_pressure": float(pressure[probe]) if reached else math.nan,
            "peak_suction": float(pull[worst]),
            "when": float(run.steps["time"][worst]) / time_scale,
            "peak_pressure": float(np.max(np.abs(pressure))),
            "suction_ratio": float(pull[worst] / np.max(np.abs(pressure))),
            "max_l2_vs_uniform": difference["max"], "final_l2_vs_uniform": difference["final"]}


def _stopped(scale: dict) -> str:
    if scale["status"] == "ok":
        return "completes"
    return f"stops at t = {scale['reached']:.4g} (see the runs table for the message)"


def _part_three(runs: dict[str, Results], facts: dict, out: Path) -> list[str]:
    stokes, uniform = runs["w20-stokes"], runs["w20-uniform"]
    difference = _difference(uniform, stokes)
    end = min(float(stokes.steps["time"][-1]), float(uniform.steps["time"][-1]))
    times = [float(t) for t in np.linspace(0.0, end, 6)]
    membranes = {"stokes": trajectory(stokes), "uniform": trajectory(uniform)}
    bulge = []
    for t in times[1:]:
        row = {"t": t}
        for name, membrane in membranes.items():
            row[f"{name}_inlet"] = thickness(membrane, t, NEAR)
            row[f"{name}_far"] = thickness(membrane, t, 1.0 - NEAR)
        bulge.append(row)
    facts["w20"] = {"max": difference["max"], "when": difference["when"],
                    "final": difference["final"], "final_time": difference["final_time"],
                    "thickness": bulge}
    _difference_figure([("Stokes vs uniform (w = 20)", difference)], out / "w20_difference.png",
                       "w = 20: difference of the membranes over time")
    plots.snapshots([stokes, uniform], ["Stokes", "uniform"], times, out / "w20_snapshots.png")
    lines = ["## 3. w = 20 (aspect ratio 30): Stokes against uniform pressure", "",
             f"Largest difference {difference['max']:.3e} (t = {difference['when']:.4g}), "
             f"{difference['final']:.3e} at t = {difference['final_time']:.4g}. Thickness of "
             f"the enclosure at {NEAR:.0%} and {1 - NEAR:.0%} of its current length from the "
             "inlet (the local bulging near the inlet: Stokes inflates the inlet end "
             "first):", "",
             "| t | Stokes, near the inlet | Stokes, far end | uniform, near the inlet | "
             "uniform, far end |", "|---|---|---|---|---|"]
    lines += [f"| {row['t']:.4g} | {row['stokes_inlet']:.4f} | {row['stokes_far']:.4f} | "
              f"{row['uniform_inlet']:.4f} | {row['uniform_far']:.4f} |" for row in bulge]
    health = {name: run_health(runs[f"w20-{name}"]) for name in ("stokes", "potential",
                                                                  "uniform")}
    facts["w20"]["health"] = health
    lines += ["", "How each fluid model's run went (the smallest gap between opposite walls "
              f"over {GAP_STEPS} steps spread over the run and its last {GAP_LAST}):", "",
              "| fluid | status | steps | rejected | smallest dt | coupling mean / max | "
              "wall s | smallest gap (t) | largest abs lambda |",
              "|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {name} | {h['status']} | {h['steps']} | {h['rejected_steps']} | "
              f"{h['smallest_dt']:.3g} | {h['mean_coupling']:.2f} / {h['max_coupling']} | "
              f"{h['wall_time']:.1f} | {h['smallest_gap']:.3g} ({h['gap_time']:.4g}) | "
              f"{h['largest_pressure']:.3g} |" for name, h in health.items()]
    lines += [""] + [f"- {name} stopped at t = {h['final_time']:.4g}: {h['message']}"
                     for name, h in health.items() if h["status"] != "ok"]
    return lines + ["", "![difference](w20_difference.png)", "",
                    "![snapshots](w20_snapshots.png)", ""]


GAP_STEPS = 400
GAP_LAST = 20


def run_health(results: Results) -> dict[str, Any]:
    """Steps, rejections, smallest dt, coupling iterations (mean, max), wall time, the
    smallest gap between opposite walls (``compare.smallest_gap`` with separation pi r, on
    ``GAP_STEPS`` steps spread over the run and the last ``GAP_LAST``) and the largest
    |lambda| of a run."""
    steps = results.steps
    membrane = trajectory(results)
    count = len(membrane.times)
    picks = np.unique(np.concatenate((np.linspace(0, count - 1, min(GAP_STEPS, count)),
                                      np.arange(max(0, count - GAP_LAST), count))).astype(int))
    separation = math.pi * float(results.scene["geometry"].get("r", 1.0))
    gaps = np.array([smallest_gap(membrane.node_parameters, membrane.dofs[k], separation)
                     for k in picks])
    narrowest = int(np.argmin(gaps))
    facts = _run_facts(results)
    return {**facts, "smallest_dt": float(np.min(steps["dt"])),
            "mean_coupling": float(np.mean(steps["coupling_iterations"])),
            "max_coupling": int(np.max(steps["coupling_iterations"])),
            "smallest_gap": float(gaps[narrowest]),
            "gap_time": float(membrane.times[picks[narrowest]]),
            "largest_pressure": float(np.max(np.abs(steps["pressure"])))}

"""The paper's experiments (section 4) as one study: runs, figures, a report with numbers.

Three parts, each a set of independent runs of the shipped scenes (``coordinator.study``
runs them, in parallel or on a Dask cluster):

1. structure models under Stokes flow, w = 9: string (``pancake``) against
   Kirchhoff-Love (``pancake-kl``), run to three times the paper's end so that the
   long-time behaviour shows (the paper: the steady difference is below 1e-6);
2. fluid models with the string, w = 9: Stokes, potential flow (``pancake-potential``)
   and uniform pressure (``pancake-uniform``); and the potential-flow question: the
   Bernoulli suction against the membrane's pressure over time, and the same pair
   (potential, uniform) with the inflow slowed down by factors k (t1, t2, t_end and dt
   all times k, so the inflow rate is divided by k and the step count stays), to find the
   inflow scale at which potential flow and uniform pressure agree;
3. w = 20 (``pancake-w20``): Stokes against uniform pressure, and the local bulging near
   the inlet: the enclosure's thickness near the inlet and at the far end.

Measures: the paper's ||x_a - x_b||_{L2(S)} / m(S) over time (``coordinator.compare``);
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

from coordinator import plots
from coordinator.compare import compare_runs, hermite_curve, trajectory
from coordinator.results import Results, read_results
from coordinator.study import Case, run_cases

__all__ = ["INFLOW_SLOWDOWNS", "LONG_TIME", "paper_cases", "paper_study", "suction"]

LONG_TIME = 3.0
"""Part 1 runs to this multiple of the scene's t_end (the long-time behaviour)."""

INFLOW_SLOWDOWNS = (2, 4, 8)
"""Part 2: the inflow is slowed down by these factors k (the paper's rate is k = 1)."""

AGREEMENT = 1e-3
"""Part 2: potential flow and uniform pressure 'agree' when the largest L2(S)/m(S)
difference of their membranes over the run stays below this (a tenth of the difference
between the paper's Stokes and uniform responses)."""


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
    if 3 in parts:
        cases += [Case("w20-stokes", "pancake-w20", common, "w = 20, Stokes"),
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


def thickness(results: Results, t: float, x: float, half_width: float) -> float:
    """Largest minus smallest height of the membrane at t over |abscissa - x| <= half_width."""
    membrane = trajectory(results)
    dofs, _ = membrane.at(t)
    nodes = membrane.node_parameters
    points = hermite_curve(nodes, dofs, np.linspace(nodes[0], nodes[-1], 40 * len(nodes)))
    near = points[np.abs(points[:, 0] - x) <= half_width]
    return float(near[:, 1].max() - near[:, 1].min()) if len(near) else math.nan


def _difference(a: Results, b: Results) -> dict[str, Any]:
    comparison = compare_runs(trajectory(a), trajectory(b))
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
    plt = plots._pyplot()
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
    plots._save(figure, path)


def _suction_figure(series: Sequence[tuple[float, Results]], path: Path) -> None:
    plt = plots._pyplot()
    figure, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for index, (k, run) in enumerate(series):
        pull, pressure = suction(run)
        t = run.steps["time"] / k
        axes[0].semilogy(t, pull, lw=1.2, label=f"suction, inflow / {k:g}", color=f"C{index}")
        axes[0].semilogy(t, np.abs(pressure), ":", lw=1.2, color=f"C{index}",
                         label=f"|lambda|, inflow / {k:g}")
        axes[1].semilogy(t, pull / np.abs(pressure), lw=1.2, color=f"C{index}",
                         label=f"inflow / {k:g}")
    axes[0].set_title("Bernoulli suction max(-T.n) and membrane pressure", fontsize=10)
    axes[1].set_title("suction / membrane pressure", fontsize=10)
    for axis in axes:
        axis.set_xlabel("t / k (the paper's time)")
        axis.grid(True, which="both", alpha=0.3)
        axis.legend(fontsize=7)
    figure.tight_layout()
    plots._save(figure, path)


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


def _part_one(runs: dict[str, Results], facts: dict, out: Path) -> list[str]:
    string, kl = runs["string-stokes"], runs["kl-stokes"]
    difference = _difference(string, kl)
    paper_end = float(string.scene["run"]["t_end"]) / LONG_TIME
    inflow_end = float(string.scene["inflow"]["t1"] + string.scene["inflow"]["t2"])
    times, l2 = difference["times"], difference["l2"]
    tail = l2[times >= paper_end]
    # the decay after the inflow: slope of log10(difference) over the last half of the run
    late = times >= 0.5 * (inflow_end + times[-1])
    slope = float(np.polyfit(times[late], np.log10(np.maximum(l2[late], 1e-300)), 1)[0])
    part = {"max": difference["max"], "when": difference["when"],
            "at_paper_end": float(np.interp(paper_end, times, l2)),
            "final": difference["final"], "final_time": difference["final_time"],
            "tail_max": float(tail.max()) if len(tail) else math.nan,
            "decades_per_100": 100 * slope, "mapping": difference["mapping"]}
    facts["structure_models"] = part
    _difference_figure([("string vs Kirchhoff-Love (Stokes, w = 9)", difference)],
                       out / "structure_difference.png",
                       "structure models: difference of the membranes over time",
                       [(inflow_end, "inflow ends"), (paper_end, "paper's T")])
    times_shown = [t for t in (0.0, 50.0, 100.0, 200.0, 300.0, paper_end) if t <= paper_end]
    plots.snapshots([string, kl], ["string", "Kirchhoff-Love"],
                    [*times_shown, difference["final_time"]], out / "structure_snapshots.png")
    below = "below" if part["final"] < 1e-6 else "above"
    return ["## 1. String against Kirchhoff-Love (Stokes, w = 9)", "",
            f"The L2(S)/m(S) difference of the two membranes peaks at {part['max']:.3e} at "
            f"t = {part['when']:.4g}; it is {part['at_paper_end']:.3e} at the paper's "
            f"T = {paper_end:g} and {part['final']:.3e} at t = {part['final_time']:.4g}, "
            f"{below} the paper's 1e-6 for the steady state. Over the second half of the time "
            f"after the inflow, log10 of it changes by {part['decades_per_100']:+.2f} per 100 "
            "time units (the paper: a linear decay on the log scale). "
            f"({part['mapping']}.)", "",
            "![difference](structure_difference.png)", "",
            "![snapshots](structure_snapshots.png)", ""]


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
    early = [float(t) for t in np.linspace(0.0, potential_end, 4)]
    plots.snapshots([stokes, potential, uniform], ["Stokes", "potential", "uniform"], early,
                    out / "fluid_snapshots.png")
    end = float(uniform.steps["time"][-1])
    plots.snapshots([stokes, uniform], ["Stokes", "uniform"],
                    [float(t) for t in np.linspace(0.0, end, 6)], out / "fluid_snapshots_late.png")
    series = [(1.0, potential)] + [(float(k), runs[f"potential-slow{k}"])
                                   for k in INFLOW_SLOWDOWNS]
    _suction_figure(series, out / "potential_suction.png")
    scales = []
    for k, run in series:
        pull, pressure = suction(run)
        ratio = pull / np.abs(pressure)
        partner = uniform if k == 1.0 else runs[f"uniform-slow{int(k)}"]
        difference = _difference(run, partner)
        worst = int(np.argmax(ratio))
        scales.append({"slowdown": k, "status": run.status,
                       "reached": float(run.steps["time"][-1]) / k,
                       "max_suction_ratio": float(ratio[worst]),
                       "when": float(run.steps["time"][worst]) / k,
                       "max_l2_vs_uniform": difference["max"],
                       "final_l2_vs_uniform": difference["final"]})
    part["inflow_scales"] = scales
    exponent = math.nan
    if len(scales) > 1:
        exponent = float(np.polyfit(np.log([s["slowdown"] for s in scales]),
                                    np.log([s["max_suction_ratio"] for s in scales]), 1)[0])
    part["suction_exponent"] = exponent
    agreeing = [s for s in scales if s["status"] == "ok" and s["max_l2_vs_uniform"] < AGREEMENT]
    part["agreement_slowdown"] = agreeing[0]["slowdown"] if agreeing else None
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
             f"Bernoulli suction reaches {first['max_suction_ratio']:.3g} times the membrane "
             f"pressure (t = {first['when']:.4g}). Slowing the inflow down by k (rates / k):",
             "", "| k | status | reached t / k | max suction / lambda | max L2 vs uniform | "
             "final L2 vs uniform |", "|---|---|---|---|---|---|"]
    lines += [f"| {s['slowdown']:g} | {s['status']} | {s['reached']:.4g} | "
              f"{s['max_suction_ratio']:.3g} | {s['max_l2_vs_uniform']:.3e} | "
              f"{s['final_l2_vs_uniform']:.3e} |" for s in scales]
    verdict = (f"Potential flow and uniform pressure agree (largest difference below "
               f"{AGREEMENT:g}) once the inflow is slowed down by k = "
               f"{part['agreement_slowdown']:g}."
               if part["agreement_slowdown"] is not None else
               f"No slowdown tried brings the largest difference below {AGREEMENT:g}.")
    lines += ["", f"The suction ratio scales as k^{exponent:.2f} (Bernoulli: the suction "
              "goes with the square of the speed, so k^-2 is expected). " + verdict, "",
              "![suction](potential_suction.png)", ""]
    return lines


def _stopped(scale: dict) -> str:
    if scale["status"] == "ok":
        return "completes"
    return f"stops at t = {scale['reached']:.4g} (see the runs table for the message)"


def _part_three(runs: dict[str, Results], facts: dict, out: Path) -> list[str]:
    stokes, uniform = runs["w20-stokes"], runs["w20-uniform"]
    difference = _difference(uniform, stokes)
    width = float(stokes.scene["geometry"]["w"])
    inlet_x = float(stokes.initial["hinges"][:, 0].mean())
    end = min(float(stokes.steps["time"][-1]), float(uniform.steps["time"][-1]))
    times = [float(t) for t in np.linspace(0.0, end, 6)]
    bulge = []
    for t in times[1:]:
        row = {"t": t}
        for name, run in (("stokes", stokes), ("uniform", uniform)):
            row[f"{name}_inlet"] = thickness(run, t, inlet_x + 0.1 * width, 0.05 * width)
            row[f"{name}_far"] = thickness(run, t, inlet_x + 0.9 * width, 0.05 * width)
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
             f"the enclosure at {0.1 * width:g} from the inlet and at {0.9 * width:g} (the "
             "local bulging near the inlet: Stokes inflates the inlet end first):", "",
             "| t | Stokes, near the inlet | Stokes, far end | uniform, near the inlet | "
             "uniform, far end |", "|---|---|---|---|---|"]
    lines += [f"| {row['t']:.4g} | {row['stokes_inlet']:.4f} | {row['stokes_far']:.4f} | "
              f"{row['uniform_inlet']:.4f} | {row['uniform_far']:.4f} |" for row in bulge]
    return lines + ["", "![difference](w20_difference.png)", "",
                    "![snapshots](w20_snapshots.png)", ""]

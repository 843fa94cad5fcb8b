"""The accuracy study: what accuracy costs in time, setting by setting.

``accuracy_study`` sweeps settings one at a time around a base scene (each value one
:class:`coordinator.studies.cases.Case`, run by ``run_cases``) and measures each run
against a reference (the finest run of the sweep, or a given file):

- ``L2``: the paper's ||x - x_ref||_{L2(S)} / m(S), exact on the Hermite curves
  (``coordinator.analysis.compare.l2_difference``);
- ``distance``: the largest distance between the two curves (symmetric Hausdorff,
  ``coordinator.analysis.compare.curve_distance``);
- ``pressure``: |lambda - lambda_ref| / max |lambda_ref|, the uniform pressure level
  against the reference's largest over the comparison times,

each at the comparison times (step times common to the runs where the step sizes allow;
elsewhere the run is interpolated linearly in time) and summarised as the largest value
over them and the value at the last one. Observed orders are given two ways: against the
reference, log(e_i / e_{i+1}) / log(h_i / h_{i+1}) for successive values of a setting
(h the element size ~ 1 / elements, or dt); and reference-free, from the differences of
successive runs, log(d_{i-1,i} / d_{i,i+1}) / log(h_i / h_{i+1}) with d_{i,j} the L2
difference of runs i and j (the estimate that stays meaningful next to the finest run,
whose error against itself is zero).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from coordinator.analysis.compare import Trajectory, curve_distance, l2_difference, trajectory
from coordinator.run.results import read_results
from coordinator.run.scene import load_scene
from coordinator.studies.cases import Case, run_cases

METRICS = ("l2", "distance", "pressure")
"""The error measures (module docstring)."""

__all__ = ["AccuracyRun", "AccuracyStudy", "Reference", "SWEEPS", "accuracy_study", "errors",
           "reference_from_file"]


# ---------------------------------------------------------------------------------------
# Errors against a reference

@dataclass(frozen=True)
class Reference:
    """A reference trajectory; ``sample_times`` set when it is known only at those times
    (a stored sample such as ``bench/data/pancake_reference.npz``), None for a whole run."""

    trajectory: Trajectory
    description: str
    sample_times: tuple[float, ...] | None = None

    def at(self, t: float) -> tuple[np.ndarray, float]:
        if self.sample_times is not None:
            k = int(np.argmin(np.abs(np.asarray(self.sample_times) - t)))
            if abs(self.sample_times[k] - t) > 1e-9 * max(1.0, abs(t)):
                raise ValueError(f"t = {t:g} is not a time of the reference ({self.description}:"
                                 f" {', '.join(f'{s:g}' for s in self.sample_times)})")
            t = self.sample_times[k]
        return self.trajectory.at(t)


def reference_from_file(path: str | Path) -> Reference:
    """A reference from a results file (.h5) or a stored sample (.npz with
    node_parameters, times, dofs, pressure, as ``bench/convergence.py`` writes)."""
    path = Path(path)
    if path.suffix == ".npz":
        with np.load(path) as data:
            times = tuple(float(t) for t in data["times"])
            stored = Trajectory(data["node_parameters"], np.asarray(times), data["dofs"],
                                data["pressure"])
            settings = ", ".join(map(str, data["settings"])) if "settings" in data else ""
        return Reference(stored, f"{path} ({settings})", times)
    results = read_results(path)
    if results.status != "ok":
        raise ValueError(f"{path}: the reference run did not finish (status {results.status})")
    return Reference(trajectory(results), str(path))


def errors(run: Trajectory, reference: Reference, times: Iterable[float],
           pressure_scale: str = "value") -> dict[str, np.ndarray]:
    """The L2, distance and pressure errors of ``run`` at each of ``times``.

    ``pressure_scale``: "value" divides |lambda - lambda_ref| by |lambda_ref| at the same
    time; "largest" by the largest |lambda_ref| over ``times`` (the study's measure: early
    in an inflation lambda is near zero, and a ratio to it says little).
    """
    times = np.asarray(list(times), dtype=float)
    out = {name: np.empty(len(times)) for name in METRICS}
    nodes = reference.trajectory.node_parameters
    ref_pressure = np.empty(len(times))
    for k, t in enumerate(times):
        dofs, pressure = run.at(t)
        ref_dofs, ref_pressure[k] = reference.at(t)
        out["l2"][k] = l2_difference(run.node_parameters, dofs, nodes, ref_dofs)
        out["distance"][k] = curve_distance(run.node_parameters, dofs, nodes, ref_dofs)
        out["pressure"][k] = pressure - ref_pressure[k]
    scale = np.abs(ref_pressure) if pressure_scale == "value" else np.max(np.abs(ref_pressure))
    out["pressure"] = np.abs(out["pressure"]) / scale
    return out


# ---------------------------------------------------------------------------------------
# The accuracy sweep

#: Sweepable settings: the command-line name, the scene key, the value type, and how the
#: setting's size h scales with its value for the observed orders (h ~ value ** power).
SWEEPS: dict[str, tuple[str, type, float]] = {
    "elements": ("geometry.elements", int, -1.0),
    "interface_points": ("structure.interface_points", int, -1.0),
    "dt": ("run.dt", float, 1.0),
    "tolerance": ("coupling.tolerance", float, 1.0),
}
#: The finest value of each setting (the reference run combines them).
_FINEST = {"elements": max, "interface_points": max, "dt": min, "tolerance": min}
#: Settings whose observed order is reported (the discretisation sizes).
ORDER_SETTINGS = ("elements", "dt")


@dataclass
class AccuracyRun:
    """One run of an accuracy study with its cost and its errors at the comparison times."""

    fluid: str
    setting: str
    value: float
    case: Case
    path: Path
    status: str = ""
    wall_time: float = math.nan
    steps: int = 0
    coupling: float = math.nan
    errors: dict[str, np.ndarray] = field(default_factory=dict)

    def worst(self, metric: str) -> float:
        values = self.errors.get(metric)
        return float(np.max(values)) if values is not None and len(values) else math.nan

    def final(self, metric: str) -> float:
        values = self.errors.get(metric)
        return float(values[-1]) if values is not None and len(values) else math.nan


@dataclass
class AccuracyStudy:
    """What ``accuracy_study`` measured (see ``write``)."""

    runs: list[AccuracyRun]
    times: np.ndarray
    references: dict[str, str]
    orders: list[dict[str, Any]]
    base: dict[str, Any]


def _inlet_overrides(scene, elements: int) -> tuple[str, ...]:
    """The inlet panels grow with the elements (the defaults' mesh family): 12 panels at
    64 elements become 12 n / 64 at n, so the inlet is refined with the wall."""
    if scene["fluid"]["model"] == "uniform" or "inlet_panels" not in scene["fluid"]:
        return ()
    base = scene["geometry"]["elements"]
    panels = max(2, round(scene["fluid"]["inlet_panels"] * elements / base))
    return (f"fluid.inlet_panels={panels}",)


def _value_text(value: float) -> str:
    return f"{value:g}"


def accuracy_cases(scene: str | None, sweeps: Mapping[str, Sequence[float]],
                   fluids: Sequence[str] = (), overrides: Sequence[str] = ()):
    """The cases of a sweep: each setting varied alone around the base scene, per fluid
    model, plus one reference run per fluid (every setting at its finest) unless it is
    among them. Returns (base scene, [(fluid, setting, value, case)], {fluid: case})."""
    unknown = sorted(set(sweeps) - set(SWEEPS))
    if unknown:
        raise ValueError(f"unknown sweep setting {unknown[0]!r}; accepted: {', '.join(SWEEPS)}")
    if not any(sweeps.values()):
        raise ValueError("nothing to sweep: give at least one of --elements, "
                         "--interface-points, --dt, --tolerance")
    base = load_scene(scene, overrides)
    fluids = list(dict.fromkeys(fluids or [base["fluid"]["model"]]))
    entries, references = [], {}
    by_text: dict[str, Case] = {}  # one run per distinct scene, whichever sweep names it

    def unique(case: Case) -> Case:
        return by_text.setdefault(case.load().text, case)

    for fluid in fluids:
        fluid_overrides = (*overrides, f"fluid.model={fluid}")
        base_fluid = load_scene(scene, fluid_overrides)
        finest = {}
        for setting, values in sweeps.items():
            if not values:
                continue
            key, kind, _ = SWEEPS[setting]
            for value in sorted({kind(v) for v in values}):
                extra = (f"{key}={value}",)
                if setting == "elements":
                    extra += _inlet_overrides(base_fluid, int(value))
                name = f"{fluid}-{setting}-{_value_text(value)}"
                case = unique(Case(name, scene, (*fluid_overrides, *extra),
                                   f"{fluid}, {setting} = {_value_text(value)}"))
                entries.append((fluid, setting, value, case))
            finest[setting] = _FINEST[setting](kind(v) for v in values)
        extra = ()
        for setting, value in finest.items():
            extra += (f"{SWEEPS[setting][0]}={value}",)
            if setting == "elements":
                extra += _inlet_overrides(base_fluid, int(value))
        references[fluid] = unique(Case(
            f"{fluid}-reference", scene, (*fluid_overrides, *extra),
            f"{fluid}, reference: " + ", ".join(f"{s} = {_value_text(v)}"
                                                for s, v in finest.items())))
    return base, entries, references


def comparison_times(base, runs_dt: Iterable[float], count: int = 8) -> np.ndarray:
    """``count`` times spread over (0, t_end], each a multiple of the largest dt of the
    study (a step time of every run whose dt divides it)."""
    t_end = float(base["run"]["t_end"])
    coarse = max(runs_dt)
    steps = np.unique(np.floor(np.linspace(t_end / count, t_end, count) / coarse + 1e-9))
    times = steps[steps > 0] * coarse
    return times if len(times) else np.array([t_end])


def accuracy_study(scene: str | None, sweeps: Mapping[str, Sequence[float]],
                   out: str | Path, fluids: Sequence[str] = (), overrides: Sequence[str] = (),
                   reference: str | Path | None = None, times: Sequence[float] | None = None,
                   scheduler: str | None = None, workers: int | None = None,
                   log: Callable[[str], None] = print,
                   overwrite: bool = False) -> AccuracyStudy:
    """Run the sweep (module docstring), measure every run, write the table, the
    accuracy-cost plot and the report into ``out``; return what was measured."""
    out = Path(out)
    base, entries, reference_cases = accuracy_cases(scene, sweeps, fluids, overrides)
    t_end = float(base["run"]["t_end"])
    outside = [float(t) for t in (() if times is None else times)
               if not 0.0 <= t <= t_end * (1 + 1e-12)]
    if outside:  # before any run starts
        raise ValueError(f"--at {' '.join(f'{t:g}' for t in outside)}: outside the runs' "
                         f"time span [0, {t_end:g}] (run.t_end)")
    cases = list(dict.fromkeys([case for *_, case in entries]))
    if reference is None:
        cases += [case for case in reference_cases.values() if case not in cases]
    given = reference_from_file(reference) if reference is not None else None  # before any run
    log(f"accuracy study: {len(cases)} runs in {out / 'runs'}")
    files = run_cases(cases, out / "runs", scheduler, workers, log, overwrite)
    references: dict[str, Reference] = {}
    for fluid, case in reference_cases.items():
        if given is not None:
            references[fluid] = given
            continue
        results = read_results(files[case.name])
        if results.status != "ok":
            raise RuntimeError(f"the reference run {case.name} failed: "
                               f"{results.attrs.get('message', '')}")
        references[fluid] = Reference(trajectory(results), f"{case.label} ({files[case.name]})")
    dts = [case.load()["run"]["dt"] for case in cases]
    if times is None:
        if given is not None and given.sample_times is not None:
            times = np.array(given.sample_times)
            times = times[times <= float(base["run"]["t_end"]) * (1 + 1e-12)]
        else:
            times = comparison_times(base, dts)
    times = np.asarray(times, dtype=float)
    runs = []
    trajectories = {}
    for fluid, setting, value, case in entries:
        results = read_results(files[case.name])
        run = AccuracyRun(fluid, setting, value, case, files[case.name], results.status,
                          float(results.attrs.get("wall_time", math.nan)), results.n_steps,
                          float(results.attrs.get("mean_coupling_iterations", math.nan)))
        if results.status == "ok":
            trajectories[case.name] = trajectory(results)
            run.errors = errors(trajectories[case.name], references[fluid], times, "largest")
        runs.append(run)
    study = AccuracyStudy(runs, times, {f: r.description for f, r in references.items()},
                          observed_orders(runs, trajectories, times),
                          {"scene": base.path.name if base.path else "pancake",
                           "overrides": list(overrides), "t_end": base["run"]["t_end"],
                           "given_reference": reference is not None})
    write(study, out)
    return study


def observed_orders(runs: Sequence[AccuracyRun], trajectories: Mapping[str, Trajectory],
                    times: np.ndarray) -> list[dict[str, Any]]:
    """Orders between successive values of ``elements`` and ``dt`` (module docstring)."""
    orders = []
    groups: dict[tuple[str, str], list[AccuracyRun]] = {}
    for run in runs:
        if run.setting in ORDER_SETTINGS and run.status == "ok":
            groups.setdefault((run.fluid, run.setting), []).append(run)
    for (fluid, setting), members in groups.items():
        power = SWEEPS[setting][2]
        members.sort(key=lambda r: r.value ** power, reverse=True)  # coarse to fine
        final = len(times) - 1
        for i in range(len(members) - 1):
            a, b = members[i], members[i + 1]
            ratio = math.log((a.value / b.value) ** power)
            row = {"fluid": fluid, "setting": setting, "from": a.value, "to": b.value}
            for metric in METRICS:
                ea, eb = a.final(metric), b.final(metric)
                row[metric] = math.log(ea / eb) / ratio if ea > 0 and eb > 0 else math.nan
            if i > 0:
                prev = members[i - 1]
                d_coarse = _l2_between(trajectories[prev.case.name],
                                       trajectories[a.case.name], times[final])
                d_fine = _l2_between(trajectories[a.case.name], trajectories[b.case.name],
                                     times[final])
                row["self"] = (math.log(d_coarse / d_fine) / ratio
                               if d_coarse > 0 and d_fine > 0 else math.nan)
            else:
                row["self"] = math.nan
            if any(math.isfinite(row[key]) for key in (*METRICS, "self")):
                orders.append(row)  # (not the pair whose finer run is the reference alone)
    return orders


def _l2_between(a: Trajectory, b: Trajectory, t: float) -> float:
    return l2_difference(a.node_parameters, a.at(t)[0], b.node_parameters, b.at(t)[0])


COLUMNS = ("fluid", "setting", "value", "status", "wall_s", "steps", "coupling",
           "l2_max", "l2_final", "distance_max", "distance_final", "pressure_max",
           "pressure_final")


def table_rows(study: AccuracyStudy) -> list[dict[str, Any]]:
    """One row per run, the columns of ``COLUMNS``."""
    rows = []
    for run in study.runs:
        row = {"fluid": run.fluid, "setting": run.setting, "value": run.value,
               "status": run.status, "wall_s": run.wall_time, "steps": run.steps,
               "coupling": run.coupling}
        for metric in METRICS:
            row[f"{metric}_max"] = run.worst(metric)
            row[f"{metric}_final"] = run.final(metric)
        rows.append(row)
    return rows


def _number(value: Any) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, (int, np.integer)):
        return str(value)
    if not math.isfinite(value):
        return "-"
    return f"{value:.3g}" if 1e-2 <= abs(value) < 1e4 or value == 0 else f"{value:.2e}"


def write(study: AccuracyStudy, out: Path) -> None:
    """``accuracy.csv``, ``accuracy.md`` (table, orders, references) and
    ``accuracy_front.png`` (error against wall time, one curve per swept setting)."""
    out.mkdir(parents=True, exist_ok=True)
    rows = table_rows(study)
    with open(out / "accuracy.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, COLUMNS)
        writer.writeheader()
        writer.writerows({key: row[key] for key in COLUMNS} for row in rows)
    lines = ["# Accuracy study", "",
             f"Scene `{study.base['scene']}`"
             + (f" with {', '.join(f'`{o}`' for o in study.base['overrides'])}"
                if study.base["overrides"] else "")
             + f", to t = {study.base['t_end']:g}; each setting varied alone, the runs "
             "in-process with one BLAS thread (wall time: the time loop's).", "",
             "Errors at t = " + ", ".join(f"{t:g}" for t in study.times)
             + " (max over these times, and at the last one): `l2` the paper's "
             "||x - x_ref||_{L2(S)} / m(S), `distance` the largest distance between the "
             "curves, `pressure` |lambda - lambda_ref| / max_t |lambda_ref|.", "",
             "References:", ""]
    lines += [f"- {fluid}: {text}" for fluid, text in study.references.items()]
    if study.base["given_reference"] and any(run.setting == "dt" for run in study.runs):
        lines += ["", "The given reference has a time step of its own: the errors of the dt "
                  "sweep against it include the reference's time error (they can grow as dt "
                  "falls below the reference's). The `self` orders below do not depend on it."]
    lines += ["", "| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(_number(row[key]) for key in COLUMNS) + " |" for row in rows]
    if study.orders:
        lines += ["", "## Observed orders", "",
                  "At the last comparison time; `self` from the differences of successive "
                  "runs (reference-free).", "",
                  "| fluid | setting | from | to | l2 | distance | pressure | self (l2) |",
                  "|---|---|---|---|---|---|---|---|"]
        lines += [f"| {o['fluid']} | {o['setting']} | {_number(o['from'])} | "
                  f"{_number(o['to'])} | {o['l2']:.2f} | {o['distance']:.2f} | "
                  f"{o['pressure']:.2f} | {o['self']:.2f} |" for o in study.orders]
    lines += ["", "Files: `accuracy.csv` (the table), `accuracy_front.png` (error against "
              "wall time), `runs/` (every run's results file)."]
    (out / "accuracy.md").write_text("\n".join(lines) + "\n")
    front(study, out / "accuracy_front.png")


def front(study: AccuracyStudy, path: Path) -> None:
    """Error (largest over the comparison times) against wall time, log-log: one curve
    per (fluid, swept setting), each point labelled with its value."""
    from coordinator.analysis.plots import pyplot

    plt = pyplot()
    figure, axes = plt.subplots(1, 2, figsize=(11, 4.5), constrained_layout=True)
    groups: dict[tuple[str, str], list[AccuracyRun]] = {}
    for run in study.runs:
        if run.status == "ok":
            groups.setdefault((run.fluid, run.setting), []).append(run)
    for axis, metric, title in ((axes[0], "l2", "membrane, L2(S) / m(S) [L^1/2]"),
                                (axes[1], "pressure", "pressure level, relative to its "
                                 "largest")):
        for index, ((fluid, setting), members) in enumerate(groups.items()):
            members.sort(key=lambda r: r.wall_time)
            points = [(r.wall_time, r.worst(metric), r.value) for r in members
                      if r.worst(metric) > 0]
            if not points:
                continue
            x, y, values = zip(*points, strict=True)
            axis.loglog(x, y, "o-", color=f"C{index}", label=f"{fluid}: {setting}")
            for xi, yi, value in points:  # labels above the first curve, below the next
                axis.annotate(_value_text(value), (xi, yi), textcoords="offset points",
                              xytext=(4, 4 if index % 2 == 0 else -11), fontsize=8,
                              color=f"C{index}")
        # room for the point labels at the ends (offset 11 points below the lowest)
        axis.margins(x=0.08, y=0.12)
        axis.set_xlabel("wall time [s]")
        axis.set_ylabel(f"largest error over t = {study.times[0]:g} .. {study.times[-1]:g}")
        axis.set_title(title)
        axis.grid(True, which="both", alpha=0.3)
        if axis.get_legend_handles_labels()[0]:
            axis.legend(fontsize=8)
    figure.suptitle("accuracy against cost (errors against the reference run)")
    figure.savefig(path, dpi=110)
    plt.close(figure)

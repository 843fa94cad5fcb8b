"""A results file as a few lines of text (the ``inflatables info`` report)."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

import numpy as np

from coordinator.run.results import Results
from coordinator.run.summary import memory_listing

from .error_estimate import estimate_from, estimate_line

__all__ = ["describe"]


def _summary_number(attrs: Mapping[str, Any], name: str) -> float | None:
    """A numeric run-summary attribute, or None (absent, or empty: no summary yet)."""
    value = attrs.get(name)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return value if np.isfinite(value) else None


def _plural(count: float) -> str:
    return "" if count == 1 else "s"


def _listing(steps: list[int], shown: int = 8) -> str:
    """Steps as text: all of them when few, else the count, the first and the last."""
    if not steps:
        return "none"
    if len(steps) <= shown:
        return ", ".join(map(str, steps))
    return f"{len(steps)}, at steps {steps[0]}, {steps[1]}, ... {steps[-1]}"


def describe(results: Results) -> str:
    """A few lines summarising a results file (the ``inflatables info`` text)."""
    attrs = results.attrs
    scene = results.scene
    geometry = scene.get("geometry", {})
    lines = [
        f"file:      {results.path}",
        f"status:    {results.status}"
        + (f" ({attrs['message']})" if attrs.get("message") else "")
        + (" (the run is still going, or was cut off: the steps below are complete)"
           if results.status == "running" else ""),
        f"created:   {attrs.get('created', '?')} with inflatables "
        f"{attrs.get('software_version', '?')}",
        "scene:     "
        + ", ".join(
            f"{name} {scene.get(section, {}).get('model', '?')}"
            for section, name in (("structure", "structure"), ("fluid", "fluid"))
        )
        + f", geometry {geometry.get('kind', '?')} with {geometry.get('elements', '?')} "
        "elements"
        + (f" (+ {2 * geometry['hinge_refinement']} at the hinges)"
           if geometry.get("hinge_refinement") else ""),
    ]
    steps = results.steps
    if results.n_steps:
        time = steps["time"]
        lines.append(
            f"steps:     {results.n_steps} committed, t = {time[0]:.6g} .. {time[-1]:.6g}"
            f", dt = {steps['dt'].min():.6g} .. {steps['dt'].max():.6g}"
        )
    else:
        lines.append("steps:     none committed")
    # The run summary's counts (written at the end) include the attempts of a last
    # step that failed for good, which /steps (committed steps only) cannot show.
    rejected = _summary_number(attrs, "rejected_steps")
    if rejected is None and "rejected" in steps and results.n_steps:
        rejected = int(steps["rejected"].sum())
    if rejected is not None:
        rejected = int(rejected)
        lines.append(f"rejected:  {rejected} step attempt{_plural(rejected)}")
    if results.n_steps:
        mean = _summary_number(attrs, "mean_coupling_iterations")
        if mean is None and "coupling_iterations" in steps:
            mean = float(steps["coupling_iterations"].mean())
        if mean is not None:
            most = (f" (max {int(steps['coupling_iterations'].max())})"
                    if "coupling_iterations" in steps else "")
            lines.append(
                f"coupling:  {mean:.3g} iteration{_plural(float(f'{mean:.3g}'))} per "
                f"step{most}"
            )
        if "volume" in steps and "target_volume" in steps:
            error = np.abs(steps["volume"] - steps["target_volume"]) / np.abs(
                steps["target_volume"]
            )
            lines.append(
                f"volume:    final {steps['volume'][-1]:.6g} (target "
                f"{steps['target_volume'][-1]:.6g}), max relative error {error.max():.2e}"
            )
        if "pressure" in steps:
            lines.append(f"pressure:  final {steps['pressure'][-1]:.6g}")
        if "error_shape" in steps and np.isfinite(steps["error_shape"]).any():
            shape, pressure = steps["error_shape"], steps["error_pressure"]
            lines.append(
                f"local error estimates (per step, in time): shape max {np.nanmax(shape):.2e}"
                f", sum {np.nansum(shape):.2e}; pressure max {np.nanmax(pressure):.2e} "
                "(coordinator/run/adaptive.py)")
    if results.error_estimate:
        lines.append(estimate_line(estimate_from(results.error_estimate)).replace(
            "error estimate", "estimate:  global error", 1))
    if results.rejections:
        last = results.rejections[-1]
        lines.append(
            f"last rejection of {len(results.rejections)}: t = {last['time']:.6g}, "
            f"dt = {last['dt']:.6g}: {last['reason']}"
        )
    for entry in results.warnings:
        lines.append(f"warning:   t = {float(entry['time']):.6g}: {entry['message']}")
    if results.adaptations:
        last = results.adaptations[-1]
        lines.append(f"adapted:   the coupling {len(results.adaptations)} time(s), last at "
                     f"t = {float(last['time']):.6g}: {last['action']}")
    for entry in results.restarts:
        lines.append(f"restart:   {entry['node']} node at t = {float(entry['time']):.6g}, "
                     f"back to step {int(entry['step'])}: {entry['cause']}")
    if "wall_time" in attrs and attrs["wall_time"] != "":
        lines.append(f"wall time: {float(attrs['wall_time']):.3g} s")
    peaks = json.loads(attrs["peak_memory"]) if attrs.get("peak_memory") else {}
    if peaks:
        lines.append(f"memory:    peak {memory_listing(peaks)}")
    lines.append(f"fields:    {', '.join(attrs.get('fields', list(steps)))}")
    lines.append(
        "checkpoints: " + _listing(list(results.checkpoints))
    )
    return "\n".join(lines)

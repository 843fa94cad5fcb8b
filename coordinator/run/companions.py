"""Companion runs: the runs beside a run that estimate its global error
(``run.error_estimate = true``).

With the error estimate on, ``inflatables run`` starts four runs of the same scene beside
the run itself, coarsened in time and in space (``companion_overrides``; the estimate from
them is ``coordinator.analysis.error_estimate``). They run one after the other in one
process of their own (``coordinator.run.companion_runner``: the interpreter and the
kernels load once) with one BLAS thread, on the core the run leaves: a three-process run keeps about
one core busy, as its coordinator, structure and fluid take turns. Their cost together is
about that of the run itself (half, a quarter, and the two coarse meshes at half the
steps), so the run's wall time grows little when a second core is free.

Each writes its own results file (the membrane's dofs and the pressure only, no
checkpoints) in a directory beside the results file, ``<out>.companions/``, which is
removed when the estimate is written into the run's file, and when the run fails or is
interrupted.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from structure_node.time_integrators import make_integrator

from .launcher import code_environment, module_command
from .results import read_results

if TYPE_CHECKING:
    from coordinator.analysis.error_estimate import ErrorEstimate

__all__ = ["COMPANIONS", "COMPANION_FIELDS", "CompanionRuns", "companion_overrides",
           "time_factor"]

COMPANIONS = ("time-1", "time-2", "space-1", "space-2")
"""The companions, in the order they run (``coordinator.analysis.error_estimate``)."""

COMPANION_FIELDS = ("dofs", "pressure")
"""What a companion records: what the estimate compares."""

TOLERANCE_FACTOR = 4.0
"""The coarsening in time of error-controlled steps: the tolerances times 4 (about a
factor 1.6 in step size for a second-order scheme, sqrt(4)^(2/3) with the controller's
error per step)."""

STEP_FACTOR = 2.0
"""The coarsening in time of fixed steps: run.dt times 2."""

SINGLE_THREAD = {name: "1" for name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS",
                                        "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")}
"""A companion's environment: one thread, to leave the run its core."""


def time_factor(scene: Any) -> float:
    """c, the companions' coarsening in time: of the tolerance or of the step."""
    return TOLERANCE_FACTOR if scene["run"]["time_tolerance"] > 0 else STEP_FACTOR


def companion_overrides(scene: Any) -> dict[str, tuple[str, ...]]:
    """The ``section.key=value`` overrides of each companion of ``scene``.

    time-k: the step (``run.dt``, or the tolerances of error-controlled steps) coarsened by
    c^k; space-k: the elements (and the inlet panels, at least 2) divided by 2^k at the
    step of time-1. Raises ValueError when the mesh is too coarse to halve twice.
    """
    run = scene["run"]
    factor = time_factor(scene)

    def coarser(level: int) -> tuple[str, ...]:
        if run["time_tolerance"] > 0:
            keys = ("time_tolerance", "pressure_tolerance")
            return tuple(f"run.{key}={run[key] * factor**level!r}" for key in keys
                         if run[key] > 0)
        return (f"run.dt={run['dt'] * factor**level!r}",)

    missing = [name for name in COMPANION_FIELDS if name not in scene["output"]["fields"]]
    if missing:
        raise ValueError(f"run.error_estimate compares the runs' {' and '.join(missing)}: "
                         "add them to output.fields")
    elements = int(scene["geometry"]["elements"])
    if elements < 8:
        raise ValueError(f"run.error_estimate needs geometry.elements >= 8 (the space "
                         f"companions run on a half and a quarter of them), got {elements}")
    panels = scene["fluid"].get("inlet_panels")

    def fewer(level: int) -> tuple[str, ...]:
        keys = (f"geometry.elements={elements // 2**level}",)
        if panels is not None:
            keys += (f"fluid.inlet_panels={max(2, round(panels / 2**level))}",)
        return keys

    return {"time-1": coarser(1), "time-2": coarser(2),
            "space-1": coarser(1) + fewer(1), "space-2": coarser(1) + fewer(2)}


@dataclass
class Companion:
    """One companion's run: its overrides, file and outcome (status: waiting, running,
    ok, failed, or stopped with the run)."""

    name: str
    overrides: tuple[str, ...]
    path: Path
    status: str = "waiting"
    wall_time: float = 0.0
    message: str = ""


class CompanionRuns:
    """The companions of one run, run one after the other in one process, watched by a
    thread of their own.

    Parameters
    ----------
    scene : the run's scene (``coordinator.run.scene.Scene``).
    out : the run's results file; the companions' files go to ``<out>.companions/``.
    launch : how a companion's command is started (``subprocess.Popen``; tests replace it).
    """

    def __init__(self, scene: Any, out: Path,
                 launch: Callable[..., subprocess.Popen] = subprocess.Popen) -> None:
        self.directory = out.with_name(out.name + ".companions")
        self.scene_file = self.directory / "scene.toml"
        self.companions = [
            Companion(name, overrides, self.directory / f"{name}.h5")
            for name, overrides in companion_overrides(scene).items()
        ]
        self._launch = launch
        self._process: subprocess.Popen | None = None
        self._stopped = threading.Event()
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run_all, name="companions", daemon=True)
        self._scene_text = scene.text

    def start(self) -> None:
        """Write the scene beside the results file and start the first companion."""
        self.directory.mkdir(parents=True, exist_ok=True)
        self.scene_file.write_text(self._scene_text)
        self._thread.start()

    def _command(self, companion: Companion) -> list[str]:
        """The ``inflatables run`` command line of ``companion`` (without the program)."""
        fields = "[" + ", ".join(f'"{name}"' for name in COMPANION_FIELDS) + "]"
        command = ["run", str(self.scene_file), "--in-process", "--quiet", "--overwrite",
                   "--out", str(companion.path), "--set", "run.error_estimate=false",
                   "--set", f"output.fields={fields}", "--set", "output.checkpoint_every=0"]
        for override in companion.overrides:
            command += ["--set", override]
        return command

    def _run_all(self) -> None:
        plan = self.directory / "plan.json"
        status = self.directory / "status.json"
        plan.write_text(json.dumps({"status": str(status), "commands": {
            c.name: self._command(c) for c in self.companions}}))
        with self._lock:  # stop() sees either no process or the one started here
            if self._stopped.is_set():
                return
            for companion in self.companions:
                companion.status = "running"
            # -P: the runner imports the project's code, whatever the current directory
            # holds (a folder named coordinator/: issue 26)
            self._process = self._launch(
                [*module_command("coordinator.run.companion_runner"), str(plan)],
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                env=code_environment({**os.environ, **SINGLE_THREAD}), text=True)
        _, error = self._process.communicate()
        outcomes = json.loads(status.read_text()) if status.exists() else {}
        for companion in self.companions:
            outcome = outcomes.get(companion.name)
            if outcome is not None:
                companion.status = outcome["status"]
                companion.wall_time = outcome["wall_time"]
                companion.message = outcome["message"]
            elif self._stopped.is_set():
                companion.status = "stopped"
            else:  # the process died before this companion ended
                lines = [line for line in (error or "").splitlines() if line.strip()]
                companion.status = "failed"
                companion.message = (lines[-1] if lines else
                                     f"exit status {self._process.returncode}")

    def wait(self) -> list[Companion]:
        """Wait for every companion to end; their outcomes."""
        self._thread.join()
        return self.companions

    def stop(self) -> None:
        """End the companions (the run failed or was interrupted) and remove their files."""
        with self._lock:
            self._stopped.set()
            process = self._process
        if process is not None and process.poll() is None:
            process.terminate()
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        if self._thread.is_alive():
            self._thread.join()
        self.remove()

    def remove(self) -> None:
        """Remove the companions' directory."""
        shutil.rmtree(self.directory, ignore_errors=True)

    def outcomes(self) -> dict[str, dict[str, Any]]:
        """What each companion ran and how it ended, for the results file."""
        return {c.name: {"overrides": list(c.overrides), "status": c.status,
                         "wall_time": round(c.wall_time, 3), "message": c.message}
                for c in self.companions}

    def finish(self, out: Path, scene: Any) -> ErrorEstimate | str:
        """Wait for the companions, estimate the run's error from them and write it into
        the run's file ``out`` (``/error_estimate``); the estimate, or why there is none
        (time-1 or space-1 failed; a failed time-2 or space-2 is said in the notes)."""
        # the analysis (scipy) loads here, after the run: a three-process run's
        # coordinator starts its nodes before scipy (tests/unit/wire/test_light_imports.py)
        from coordinator.analysis.compare import trajectory
        from coordinator.analysis.error_estimate import estimate, write_estimate

        try:
            companions = self.wait()
            failed = [c for c in companions if c.status != "ok"]
            reasons = [f"companion {c.name} ({' '.join(c.overrides)}) failed: {c.message}"
                       for c in failed]
            if any(c.name in ("time-1", "space-1") for c in failed):
                return "; ".join(reasons)
            result = estimate(trajectory(read_results(out)),
                              {c.name: trajectory(read_results(c.path)) for c in companions
                               if c.status == "ok"},
                              make_integrator(scene["structure"]["time_scheme"],
                                              scene["structure"]["rho_infinity"]).order,
                              time_factor(scene))
            result.companions = self.outcomes()
            result.notes += reasons
            write_estimate(out, result)
            return result
        finally:
            self.remove()


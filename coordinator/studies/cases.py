"""Cases of a study: independent runs, run in parallel, each into its own results file.

A study is a list of :class:`Case` (a scene and its overrides), each run in-process with
one BLAS thread into its own results file, ``<out>/runs/<name>.h5``. The runs are
independent, so each is one task of an executor that returns the file's bytes
(:func:`run_case`): the local cores by default (``concurrent.futures`` worker processes),
or a Dask distributed cluster (``scheduler="tcp://HOST:PORT"``) whose workers need not
share a file system with the caller. The results are the same either way: a run is
deterministic (docs/design.md#linear-algebra-and-threads), so the two paths give files
equal in every field but the wall times and the creation stamp. A finished file whose
stored scene is the case's is reused, so a study that was interrupted picks up where it
stopped; a finished file of another scene (the study run again with another ``--set``) is
never replaced without ``overwrite`` (:func:`run_cases`).
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

from coordinator.run.companions import CompanionRuns
from coordinator.run.compose import run_components
from coordinator.run.results import ResultWriter, read_results
from coordinator.run.scene import load_scene

__all__ = ["Case", "run_case", "run_cases", "share_the_cores"]


@dataclass(frozen=True)
class Case:
    """One run of a study: ``scene`` (a file, a shipped scene's name, or None for the
    paper's case) with ``overrides`` ("section.key=value"), stored as ``<name>.h5``."""

    name: str
    scene: str | None = None
    overrides: tuple[str, ...] = ()
    label: str = ""

    def load(self):
        """The validated scene of this case."""
        return load_scene(self.scene, self.overrides)


def run_case(case: Case) -> tuple[str, bytes]:
    """Run ``case`` in-process into a temporary file; return (name, the file's bytes).

    The unit of work of every executor: it writes no shared file, so it runs the same in
    a local worker process and on a Dask worker of another machine. A run that fails
    (status "failed") still returns its file.
    """
    scene = case.load()
    with tempfile.TemporaryDirectory(prefix="inflatables-study-") as directory:
        path = Path(directory) / f"{case.name}.h5"
        writer = ResultWriter(path, scene)
        companions = CompanionRuns(scene, path) if scene["run"]["error_estimate"] else None
        if companions is not None:
            companions.start()
        try:
            summary = run_components(scene, True, writer, None)
        except Exception as error:
            writer.fail(f"{type(error).__name__}: {error}")
            if companions is not None:
                companions.stop()
        else:
            writer.close(summary)
            if companions is not None:
                if summary.status == "ok":
                    # the estimate into the file (none if a companion failed)
                    companions.finish(path, scene)
                else:
                    companions.stop()
        return case.name, path.read_bytes()


def share_the_cores(threads: int) -> None:
    """Initializer of a local worker process: its fluid assembles on at most ``threads``
    numba threads (fluid_node.operators.THREADED_PAIRS), so that workers running side by
    side do not ask for more threads than there are cores."""
    import numba

    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))


def _finished_scene(path: Path) -> str | None:
    """The stored scene text of the finished run (status ok or failed) in ``path``; None
    if there is none (no file, not a results file, a run not finished)."""
    if not path.exists():
        return None
    try:
        results = read_results(path)
    except ValueError:
        return None
    return results.scene_text if results.status in ("ok", "failed") else None


def run_cases(cases: Sequence[Case], directory: str | Path, scheduler: str | None = None,
              workers: int | None = None,
              log: Callable[[str], None] = print, overwrite: bool = False) -> dict[str, Path]:
    """Run every case not already finished in ``directory``; return {name: file}.

    Parameters
    ----------
    scheduler : str, optional
        Address of a Dask distributed scheduler ("tcp://HOST:PORT"): each case is one
        task there. Default: the local cores.
    workers : int, optional
        Local worker processes (default: the machine's cores, at most the number of
        cases); 1 runs the cases one after the other in this process.
    overwrite : bool
        Replace the finished runs of other scenes in ``directory`` (otherwise a ValueError
        names the first and how to go on, before any run).
    """
    names = [case.name for case in cases]
    if len(set(names)) != len(names):
        raise ValueError(f"study cases need distinct names, got {names}")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    files = {case.name: directory / f"{case.name}.h5" for case in cases}
    if not overwrite:
        for case in cases:
            stored = _finished_scene(files[case.name])
            if stored is not None and stored != case.load().text:
                raise ValueError(
                    f"{files[case.name]} holds a finished run of another scene than the "
                    f"study's case {case.name!r} (another --set?); pass --overwrite to "
                    "replace it, or give another --out")
    todo = [case for case in cases if _finished_scene(files[case.name]) != case.load().text]
    for case in cases:
        if case not in todo:
            log(f"  {case.name}: reusing {files[case.name]}")
    if not todo:
        return files
    started = time.perf_counter()

    def store(name: str, data: bytes) -> None:
        files[name].write_bytes(data)
        results = read_results(files[name])
        log(f"  {name}: {results.status}, {results.n_steps} steps, "
            f"{float(results.attrs.get('wall_time', math.nan)):.1f} s "
            f"({time.perf_counter() - started:.0f} s into the study)")

    if scheduler is not None:
        try:
            from distributed import Client
            from distributed import as_completed as dask_completed
        except ImportError as error:
            raise RuntimeError("--scheduler needs Dask distributed: pip install "
                               "'dask[distributed]'") from error
        with Client(scheduler, timeout=30) as client:
            futures = client.map(run_case, todo, key=[f"inflatables-{case.name}-{os.getpid()}"
                                                      for case in todo], pure=False)
            for _, (name, data) in dask_completed(futures, with_results=True):
                store(name, data)
        return files
    workers = min(workers or os.cpu_count() or 1, len(todo))
    if workers == 1:
        for case in todo:
            store(*run_case(case))
        return files
    # spawn: the workers start clean (no threads or BLAS state inherited from this process)
    threads = max(1, (os.cpu_count() or 1) // workers)
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn"),
                             initializer=share_the_cores, initargs=(threads,)) as pool:
        for future in as_completed([pool.submit(run_case, case) for case in todo]):
            store(*future.result())
    return files

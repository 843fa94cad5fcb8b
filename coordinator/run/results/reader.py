"""Reading a results file back (``coordinator.run.results.layout``), also one that a run
is writing meanwhile."""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass, field
from pathlib import Path
from time import sleep, time
from typing import Any

import h5py
import numpy as np

from .layout import LAYOUT_VERSION, PARTIAL_CHECKPOINT

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

__all__ = ["DAMAGED_AFTER", "READ_ATTEMPTS", "READ_RETRY_DELAY", "Results", "read_results"]


@dataclass
class Results:
    """A results file read back into memory.

    Attributes
    ----------
    path
        The file read.
    attrs
        Root attributes (status, message, summary, software_version, created, ...).
    scene
        The scene's sections parsed from the stored TOML text (dict of dicts).
    scene_text
        The stored TOML text itself.
    initial
        Arrays of ``/initial`` (X, U, s, dofs, hinges, volume).
    steps
        Arrays of ``/steps``, one row per committed step.
    checkpoints
        ``{step: {"time": float, "states": {component: bytes}}}``.
    rejections
        Every rejected step attempt of the run, ``{"time", "dt", "reason"}`` (empty
        while the run goes: written with the summary).
    restarts
        Every node restarted, ``{"time", "step", "node", "cause"}`` (written with the
        summary).
    warnings
        Inputs or states outside a model's validity, ``{"time", "message"}``.
    adaptations
        What the coupling scheme changed by itself to converge, ``{"time", "action"}``.
    error_estimate
        ``/error_estimate`` (``run.error_estimate``): its arrays and attributes, empty
        when the run has none (``coordinator.analysis.error_estimate.estimate_from``).
    """

    path: Path
    attrs: dict[str, Any]
    scene: dict[str, Any]
    scene_text: str
    initial: dict[str, np.ndarray] = field(default_factory=dict)
    steps: dict[str, np.ndarray] = field(default_factory=dict)
    checkpoints: dict[int, dict[str, Any]] = field(default_factory=dict)
    rejections: list[dict[str, Any]] = field(default_factory=list)
    restarts: list[dict[str, Any]] = field(default_factory=list)
    warnings: list[dict[str, Any]] = field(default_factory=list)
    adaptations: list[dict[str, Any]] = field(default_factory=list)
    error_estimate: dict[str, Any] = field(default_factory=dict)

    @property
    def status(self) -> str:
        """"ok" or "failed" for a finished run, "running" for one still going or cut off."""
        return str(self.attrs.get("status", ""))

    @property
    def n_steps(self) -> int:
        """Committed steps in the file."""
        time = self.steps.get("time")
        return 0 if time is None else int(time.shape[0])


def _attribute_to_python(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.ndarray):
        return [_attribute_to_python(item) for item in value.tolist()]
    if isinstance(value, np.generic):
        return value.item()
    return value


#: ``read_results`` tries this often, ``READ_RETRY_DELAY`` s apart, before it gives up on

#: a file that a run is writing meanwhile.
READ_ATTEMPTS = 8
READ_RETRY_DELAY = 0.05
#: An unreadable file unchanged for this many seconds is damaged, not being written: a
#: running run flushes at least once a second (``ResultWriter``).
DAMAGED_AFTER = 5.0

_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"


class _NotResults(ValueError):
    """The file is not (or does not hold) a readable results file.

    ``retry``: the answer may change (an empty file the writer has only just created).
    """

    def __init__(self, message: str, retry: bool = False) -> None:
        super().__init__(message)
        self.retry = retry


def _has_hdf5_signature(path: Path) -> bool:
    """Whether the file has the HDF5 superblock signature (at 0, 512, 1024, 2048, ...)."""
    size = path.stat().st_size
    with path.open("rb") as handle:
        offset = 0
        while offset + len(_HDF5_SIGNATURE) <= size:
            handle.seek(offset)
            if handle.read(len(_HDF5_SIGNATURE)) == _HDF5_SIGNATURE:
                return True
            offset = 512 if offset == 0 else 2 * offset
    return False


def read_results(path: str | Path) -> Results:
    """Read a results file, finished or still being written, into a ``Results``.

    A file that a run writes meanwhile can be caught in the middle of a flush, where
    HDF5 sees an inconsistent file (h5py raises OSError, RuntimeError, TypeError, ...):
    the read is then tried again, up to ``READ_ATTEMPTS`` times ``READ_RETRY_DELAY`` s
    apart. The steps read are the complete rows at that moment.

    Raises
    ------
    ValueError
        Naming the file: if ``path`` is not an ``inflatables`` results file (no
        ``layout_version``, or one other than ``LAYOUT_VERSION``), if it cannot be read
        for want of permission, if its stored scene text is not valid TOML, if it is
        damaged (unreadable and unchanged for ``DAMAGED_AFTER`` s), or if it is being
        written and could not be read consistently in ``READ_ATTEMPTS`` tries.
    """
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"results file {path}: is a directory")
    if not path.is_file():
        raise ValueError(f"results file {path}: no such file")
    if not os.access(path, os.R_OK):
        raise ValueError(f"results file {path}: no permission to read it (mode "
                         f"{stat.filemode(path.stat().st_mode)}); chmod u+r {path}")
    last: Exception | None = None
    for attempt in range(READ_ATTEMPTS):
        if attempt:
            sleep(READ_RETRY_DELAY)
        try:
            if not _has_hdf5_signature(path):
                raise _NotResults(
                    f"results file {path}: not a readable HDF5 file (no HDF5 signature)",
                    retry=path.stat().st_size == 0,  # created, nothing written yet
                )
            return _read_once(path)
        except _NotResults as error:
            last = error
            if not error.retry:
                raise ValueError(str(error)) from None
        except PermissionError:  # no read permission: no retry will change it
            raise ValueError(f"results file {path}: no permission to read it") from None
        except Exception as error:  # h5py's errors on a file caught mid-flush
            last = error
    if isinstance(last, _NotResults):
        raise ValueError(str(last)) from None
    quiet = time() - path.stat().st_mtime
    if quiet > DAMAGED_AFTER:
        raise ValueError(
            f"results file {path}: damaged (truncated or corrupt): HDF5 cannot read it "
            f"({type(last).__name__}: {last}), and it has not changed for {quiet:.0f} s, "
            "while a running run writes at least once a second"
        ) from last
    raise ValueError(
        f"results file {path}: is being written and could not be read consistently in "
        f"{READ_ATTEMPTS} tries ({type(last).__name__}: {last}); try again"
    ) from last


def _read_once(path: Path) -> Results:
    """One read of a results file; h5py errors pass through (the caller retries)."""
    with h5py.File(path, "r", locking=False) as h5:
        if "layout_version" not in h5.attrs:
            # an empty root may be a file the writer has just created: worth a retry
            fresh = not h5.attrs.keys() and not h5.keys()
            raise _NotResults(
                f"results file {path}: not an inflatables results file", retry=fresh
            )
        version = _attribute_to_python(h5.attrs["layout_version"])
        if version != LAYOUT_VERSION:
            raise _NotResults(
                f"results file {path}: layout_version {version!r} is not one this version "
                f"of inflatables reads ({LAYOUT_VERSION}); written by another program or "
                "a newer version")
        attrs = {key: _attribute_to_python(value) for key, value in _members(h5.attrs)}
        scene_text = str(attrs.get("scene", ""))
        initial = {name: data[()] for name, data in _members(h5.get("initial", {}))}
        steps_group = h5.get("steps", {})
        steps = {name: data[()] for name, data in _members(steps_group)}
        # A step is committed once its last recorded field is written: a run cut off
        # between two field writes leaves rows of unequal length; keep the full rows.
        # A write that failed (a full disk) may leave rows beyond those flushed before,
        # which steps_written counts (none of them written data).
        if steps:
            complete = min(array.shape[0] for array in steps.values())
            complete = min(complete, int(attrs.get("steps_written", complete)))
            steps = {name: array[:complete] for name, array in steps.items()}
        checkpoints = {}
        for name, group in _members(h5.get("checkpoints", {})):
            if name.startswith(PARTIAL_CHECKPOINT):  # cut off while it was written
                continue
            checkpoints[int(group.attrs["step"])] = {
                "time": float(group.attrs["time"]),
                "states": {name: data[()].tobytes() for name, data in _members(group)},
            }
        rejections = _read_table(h5["rejections"]) if "rejections" in h5 else []
        restarts = _read_table(h5["restarts"]) if "restarts" in h5 else []
        warnings = _read_table(h5["warnings"]) if "warnings" in h5 else []
        adaptations = _read_table(h5["adaptations"]) if "adaptations" in h5 else []
        error_estimate = {}
        if "error_estimate" in h5:
            group = h5["error_estimate"]
            error_estimate = {**{name: data[()] for name, data in _members(group)},
                              **{key: _attribute_to_python(value)
                                 for key, value in _members(group.attrs)}}
    try:
        scene = tomllib.loads(scene_text)
    except tomllib.TOMLDecodeError as error:
        raise _NotResults(
            f"results file {path}: the stored scene text is not valid TOML ({error})"
        ) from None
    return Results(
        path=path,
        attrs=attrs,
        scene=scene,
        scene_text=scene_text,
        initial=initial,
        steps=steps,
        checkpoints=dict(sorted(checkpoints.items())),
        rejections=rejections,
        restarts=restarts,
        warnings=warnings,
        adaptations=adaptations,
        error_estimate=error_estimate,
    )


def _members(group: Any) -> list[tuple[str, Any]]:
    """The (name, member) pairs of an h5py group or attribute set (or of a dict), all
    taken before the caller reads any of them.

    Not h5py's ``items()``: its iterator holds h5py's global lock from one item to the
    next, so one left suspended by an error in the caller's loop (a read that catches the
    writer mid-flush) keeps the lock for as long as the error's traceback lives. When
    the garbage collector then runs on another thread (the fluid's call of the parallel
    scheme in one process) and frees an h5py object, that thread waits for the lock
    forever: a test session hung so. Iterating the names takes the lock per call only.
    """
    return [(name, group[name]) for name in group]


def _read_table(group: h5py.Group) -> list[dict[str, Any]]:
    columns = {
        key: (data.asstr()[()].tolist() if h5py.check_string_dtype(data.dtype)
              else data[()].tolist())
        for key, data in _members(group)
    }
    return [
        {key: values[row] for key, values in columns.items()}
        for row in range(int(group.attrs["rows"]))
    ]

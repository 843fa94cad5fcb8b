"""Writing a run's results: the recorders of the time loop (``run_coupled``).

:class:`ResultWriter` writes the HDF5 results file (``coordinator.run.results.layout``)
incrementally while the run goes; :class:`MemoryRecorder` keeps everything in memory
(scripts and tests).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import asdict, is_dataclass
from datetime import datetime, timezone
from pathlib import Path
from time import monotonic
from typing import Any

import h5py
import numpy as np
from h5py import h5s

from .layout import (
    ALWAYS_LAYOUT,
    INITIAL_FIELDS,
    LAYOUT_VERSION,
    PARTIAL_CHECKPOINT,
    SELECTABLE_FIELDS,
    SUMMARY_KEYS,
    SUMMARY_TABLES,
    recorded_fields,
    software_version,
)
from .lock import WriterLock

__all__ = ["ResultWriter", "ResultsWriteError", "system_reason"]

#: Steps per HDF5 chunk along the step axis: small enough that a flush per step writes
#: little, large enough that reading a whole history is a few chunk reads.
_STEPS_PER_CHUNK = 64

ROOM_RESERVE = 1 << 20
"""Bytes the file system must keep free beyond a write's own (its data, a new chunk of
every dataset): room for HDF5's metadata and the closing summary. A write that would
leave less is not attempted (:meth:`ResultWriter.flush`): HDF5 cut off in the middle of a
write leaves a file it cannot open again (``addr overflow``, measured on a full 3 MB
tmpfs), whereas a write not begun leaves the file as its last flush."""


def _row_shape(shape: tuple[int | str, ...], axes: Mapping[str, int]) -> tuple[int, ...]:
    return tuple(axes[axis] if isinstance(axis, str) else int(axis) for axis in shape)



def _attribute_value(value: Any) -> Any:
    """A summary value as an HDF5 attribute (None becomes an empty string)."""
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, float, str, np.integer, np.floating)):
        return value
    return json.dumps(value, default=str)



class ResultsWriteError(OSError):
    """The results file could not be written (a full disk, a quota, an I/O error): the
    message is one line naming the file and the system's reason."""


def system_reason(error: BaseException) -> str:
    """The system's reason in an error of h5py's (``... errno = 28, error message = 'No
    space left on device' ...``) or of the OS; else the error's first line."""
    text = str(error)
    found = re.search(r"error message = '([^']*)'", text)
    if found:
        return found.group(1)
    if getattr(error, "errno", None) == errno.ENOSPC or "errno = 28" in text:
        return "No space left on device"
    if isinstance(error, OSError) and error.strerror:
        return error.strerror
    return (text.splitlines() or [type(error).__name__])[0]


class ResultWriter:
    """Recorder of a coupled run (the ``recorder`` of ``run_coupled``) writing HDF5.

    The file is created at ``path`` when the writer is constructed, with the scene text
    and software version as attributes and ``status = "running"``; each
    ``record_step`` appends one row to every recorded dataset in ``/steps``, written
    and flushed in blocks at most ``flush_seconds`` apart. ``close(summary)`` stores the
    run summary and status and closes the file.

    One writer per file: the writer holds the file's lock (``coordinator.run.results.lock``)
    from before it opens the file until it is closed; a file another live process writes
    is refused (``ResultsFileInUse``) before anything is opened or truncated. A write that
    fails (``ResultsWriteError``: a full disk) leaves the file consistent: the root
    attribute ``steps_written`` counts the rows flushed before, the datasets are cut back
    to them where the file allows, no checkpoint is created whose rows are not written
    (the rows go first), and ``close`` then records status failed with that count.

    Parameters
    ----------
    path
        Output file. It is created (truncated if it exists: whether an existing file
        may be replaced is the caller's decision: ``inflatables run --overwrite``).
    scene
        The run's scene: an object with ``.text`` (effective TOML text) and item access
        to its sections; ``scene["output"]`` supplies ``fields`` (unless given here)
        and ``checkpoint_every``, which is stored as an attribute (the time loop
        schedules the checkpoints from the same scene key and calls
        ``record_checkpoint``).
    fields
        Recorded step fields (see ``recorded_fields``); default: the scene's.
    flush_seconds
        Longest wall time a committed step waits in memory before it is written and
        flushed (0: every step at once); a killed process loses at most these steps.
    """

    def __init__(
        self,
        path: str | Path,
        scene: Any,
        fields: Iterable[str] | None = None,
        flush_seconds: float = 1.0,
    ) -> None:
        output = _scene_section(scene, "output")
        if fields is None:
            fields = output.get("fields")
        checkpoint_every = int(output.get("checkpoint_every", 0))
        if checkpoint_every < 0:
            raise ValueError(
                f"output.checkpoint_every: must be >= 0 (0 = no checkpoints), "
                f"got {checkpoint_every}"
            )
        fields = recorded_fields(fields)
        lock = WriterLock.acquire(path)  # before the file is truncated
        try:
            h5 = h5py.File(path, "w", locking=False)
        except BaseException:
            lock.release()
            raise
        self._attach(Path(path), h5, fields, checkpoint_every, flush_seconds, lock=lock)
        attrs = self._file.attrs
        attrs["layout_version"] = LAYOUT_VERSION
        attrs["software_version"] = software_version()
        attrs["created"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
        attrs["scene"] = str(getattr(scene, "text", ""))
        attrs["fields"] = list(self.fields)
        attrs["checkpoint_every"] = checkpoint_every
        attrs["status"] = "running"
        attrs["message"] = ""
        attrs["steps_written"] = 0
        self._file.create_group("checkpoints")
        _write_obstacles(self._file, _scene_section(scene, "contact").get("obstacles", []))
        self._file.flush()

    @classmethod
    def reopen(cls, path: str | Path, flush_seconds: float = 1.0) -> ResultWriter:
        """A writer that goes on with an existing results file (``run --resume``): its
        recorded fields and layout, ``status`` back to "running", the summary of the
        interrupted run cleared (``close`` writes the new one). ``rewind`` then cuts it
        back to the checkpoint the run continues from.

        Raises ValueError naming the file if it is not a results file with steps,
        ``ResultsFileInUse`` if another live process writes it.
        """
        lock = WriterLock.acquire(path)
        try:
            h5 = h5py.File(path, "r+", locking=False)
        except OSError as error:
            lock.release()
            raise ValueError(f"results file {path}: cannot be opened for writing "
                             f"({system_reason(error)})") from None
        if "steps" not in h5 or "initial" not in h5:
            h5.close()
            lock.release()
            raise ValueError(f"results file {path}: has no initial state or steps to go on from")
        fields = tuple(str(name) for name in h5.attrs["fields"])
        rows = min(h5["steps"][name].shape[0] for name in fields)
        writer = cls.__new__(cls)  # not __init__: that creates a new file
        writer._attach(
            Path(path), h5, fields, int(h5.attrs["checkpoint_every"]), flush_seconds,
            layout={name: (h5["steps"][name].dtype, h5["steps"][name].shape[1:])
                    for name in fields},
            n_nodes=int(h5["initial"].attrs["n_nodes"]),
            steps=min(rows, int(h5.attrs.get("steps_written", rows))), lock=lock)
        for key in SUMMARY_KEYS:
            if key in h5.attrs:
                del h5.attrs[key]
        for table in SUMMARY_TABLES:
            if table in h5:
                del h5[table]
        h5.attrs["status"] = "running"
        h5.attrs["message"] = ""
        h5.flush()
        return writer

    def store_scene(self, text: str) -> None:
        """Store ``text`` as the run's scene, if it differs from the stored one (a resumed
        run extended to a later ``run.t_end``)."""
        h5 = self._open_file()
        if h5.attrs["scene"] != text:
            h5.attrs["scene"] = text
            h5.flush()

    def _attach(self, path: Path, h5: h5py.File, fields: tuple[str, ...],
                checkpoint_every: int, flush_seconds: float,
                layout: dict[str, tuple[Any, tuple[int, ...]]] | None = None,
                n_nodes: int | None = None, steps: int = 0,
                lock: WriterLock | None = None) -> None:
        """The writer's state for the open file ``h5`` holding ``steps`` rows."""
        self._lock = lock
        self._failed_write: str | None = None  # the reason of a write that failed
        self.path = path
        self.fields = fields
        self.checkpoint_every = checkpoint_every
        self.flush_seconds = flush_seconds
        self.steps_written = self.steps_recorded = steps
        self._pending: list[dict[str, np.ndarray]] = []
        self._layout = dict(layout or {})
        self._last_write = monotonic()
        self._n_nodes = n_nodes
        self._file: h5py.File | None = h5
        self._datasets: dict[str, h5py.Dataset] = {}  # /steps/<field>, found at the first write

    def rewind(self, step_index: int) -> None:
        """Cut the file back to committed step ``step_index``: the steps after it and the
        checkpoints after it are removed (a restart or a resume redoes them)."""
        h5 = self._open_file()
        self._pending = [row for row in self._pending if int(row["step"]) <= step_index]
        self.flush()
        written = h5["steps"]["step"][: self.steps_written]
        rows = int(np.searchsorted(written, step_index, side="right"))
        for name in self.fields:
            h5["steps"][name].resize(rows, axis=0)
        self.steps_written = self.steps_recorded = rows
        for name in list(h5["checkpoints"]):
            if name.startswith(PARTIAL_CHECKPOINT) or int(name) > step_index:
                del h5["checkpoints"][name]
        h5.attrs["steps_written"] = rows
        h5.flush()

    @property
    def closed(self) -> bool:
        """True once ``close`` (or ``fail``) has run."""
        return self._file is None

    def _open_file(self) -> h5py.File:
        if self._file is None:
            raise ValueError(f"results file {self.path}: the writer is already closed")
        return self._file

    def record_initial(self, init: Mapping[str, Any], caps: Mapping[str, Any]) -> None:
        """Store the initial interface and create the per-step datasets.

        Parameters
        ----------
        init
            The structure's ``initialize`` output: X, U (n, 2), s (n,), dofs (m, 4),
            hinges (2, 2), volume; keys it lacks are left out of ``/initial``.
        caps
            Capabilities returned by ``instantiate`` (any JSON-able mapping), kept as
            JSON text in ``/initial`` attribute ``capabilities``.
        """
        h5 = self._open_file()
        if "initial" in h5:
            raise ValueError(f"results file {self.path}: record_initial called twice")
        n_nodes = int(np.asarray(init["X"]).shape[0])
        self._n_nodes = n_nodes
        end_points = int(np.asarray(init["dofs"]).shape[0]) if "dofs" in init else n_nodes
        axes = {"n": n_nodes, "p": n_nodes - 1, "m": end_points}
        initial = h5.create_group("initial")
        for name, shape in INITIAL_FIELDS.items():
            if name in init:
                value = np.asarray(init[name], dtype=np.float64)
                expected = _row_shape(shape, axes)
                if value.shape != expected:
                    raise ValueError(
                        f"initial {name}: expected shape {expected}, got {value.shape}"
                    )
                initial.create_dataset(name, data=value)
        initial.attrs["n_nodes"] = n_nodes
        initial.attrs["n_end_points"] = end_points
        initial.attrs["capabilities"] = json.dumps(_plain(caps), default=str)
        steps = h5.create_group("steps")
        layout = {**ALWAYS_LAYOUT, **SELECTABLE_FIELDS}
        for name in self.fields:
            dtype, shape = layout[name]
            row = _row_shape(shape, axes)
            self._layout[name] = (dtype, row)
            steps.create_dataset(
                name,
                shape=(0, *row),
                maxshape=(None, *row),
                chunks=(_STEPS_PER_CHUNK, *row),
                dtype=dtype,
            )
        h5.flush()

    def record_step(self, step: Mapping[str, Any]) -> None:
        """Buffer one committed step (the time loop's step dict); write when due.

        Rows are checked at once and written to the file in blocks: when a chunk's
        worth of steps is buffered, when ``flush_seconds`` have passed since the last
        write, at a checkpoint and at ``close``. Writing a row per step costs about a
        millisecond in h5py's per-call overhead, as much as a whole structure solve.
        Only the recorded fields are read from ``step``; a missing one is an error.
        """
        self._open_file()
        if self._n_nodes is None:
            raise ValueError(f"results file {self.path}: record_step before record_initial")
        missing = [name for name in self.fields if name not in step]
        if missing:
            raise ValueError(f"step {step.get('step', '?')}: missing field {missing[0]!r}")
        row = {}
        for name in self.fields:
            dtype, shape = self._layout[name]
            value = np.asarray(step[name], dtype=dtype)
            if value.shape != shape:
                raise ValueError(
                    f"step {step['step']} field {name!r}: expected shape {shape}, "
                    f"got {value.shape}"
                )
            row[name] = value.copy()
        self._pending.append(row)
        self.steps_recorded += 1
        due = monotonic() - self._last_write >= self.flush_seconds
        if len(self._pending) >= _STEPS_PER_CHUNK or due:
            self.flush()

    def flush(self) -> None:
        """Write the buffered steps to ``/steps`` and flush the file; then count them in
        the root attribute ``steps_written`` and flush again.

        Raises
        ------
        ResultsWriteError
            The file could not be written (one line: the file and the system's reason);
            the datasets are cut back to the rows written before, and every later write
            of this writer is refused the same way.
        """
        h5 = self._open_file()
        if self._failed_write is not None:
            raise ResultsWriteError(self._failed_write)
        rows = sum(value.nbytes for row in self._pending for value in row.values())
        chunks = sum(_STEPS_PER_CHUNK * np.dtype(dtype).itemsize * int(np.prod(shape))
                     for dtype, shape in self._layout.values())
        self._check_room(rows + chunks)
        try:
            self._write_pending(h5)
            # the count only once its rows are flushed, then itself
            h5.attrs["steps_written"] = self.steps_written
            h5.flush()
        except Exception as error:
            self._failed_write = (f"cannot write results file {str(self.path)!r}: "
                                  f"{system_reason(error)}")
            self._cut_back(h5)
            raise ResultsWriteError(self._failed_write) from None
        self._last_write = monotonic()

    def _check_room(self, size: int) -> None:
        """ResultsWriteError (and no write) unless the file system has ``size`` bytes and
        ``ROOM_RESERVE`` free for this process."""
        try:
            system = os.statvfs(self.path)
        except OSError:
            return  # no answer: the write itself says
        free = system.f_bavail * system.f_frsize
        if free < size + ROOM_RESERVE:
            self._failed_write = (
                f"cannot write results file {str(self.path)!r}: No space left on device "
                f"({free / 1e6:.2f} MB free, the next write needs "
                f"{(size + ROOM_RESERVE) / 1e6:.2f} MB with HDF5's reserve)")
            raise ResultsWriteError(self._failed_write)

    def _cut_back(self, h5: h5py.File) -> None:
        """After a failed write: the datasets back to the rows written before, as far as
        the file allows (a shrink needs no space)."""
        for name in self.fields:
            try:
                h5["steps"][name].resize(self.steps_written, axis=0)
            except Exception:  # the file may refuse more; steps_written stands
                return

    def _write_pending(self, h5: h5py.File) -> None:
        """The buffered rows into ``/steps``, and the file flushed."""
        if self._pending:
            if not self._datasets:  # h5py's lookup of a dataset costs about 70 us
                self._datasets = {name: h5["steps"][name] for name in self.fields}
            start, count = self.steps_written, len(self._pending)  # counted once flushed
            for name, dataset in self._datasets.items():
                block = np.stack([row[name] for row in self._pending])
                dataset.resize(start + count, axis=0)
                # h5py's low-level write of the rows' hyperslab: a third of the time of
                # dataset[start:] = block, which goes through h5py's general selections
                rows = dataset.id.get_space()
                rows.select_hyperslab((start,) + (0,) * (block.ndim - 1), block.shape)
                dataset.id.write(h5s.create_simple(block.shape), rows, block)
        h5.flush()
        if self._pending:  # written and flushed: counted
            self.steps_written += len(self._pending)
            self._pending.clear()

    def record_checkpoint(
        self, step_index: int, time: float, states: Mapping[str, bytes]
    ) -> None:
        """Store the serialized component states after committed step ``step_index``.

        A checkpoint recorded again for the same step replaces the earlier one.
        """
        h5 = self._open_file()
        self.flush()  # the rows first: a checkpoint exists only with its rows written
        checkpoints = h5["checkpoints"]
        name = str(int(step_index))
        # Written whole under a partial name, then renamed (one link operation): a run
        # interrupted in between (SIGTERM, Ctrl-C land between any two writes) leaves a
        # partial group that readers skip, never a checkpoint without its time or states.
        partial = f"{PARTIAL_CHECKPOINT}{name}"
        if partial in checkpoints:
            del checkpoints[partial]
        try:
            group = checkpoints.create_group(partial)
            group.attrs["step"] = int(step_index)
            group.attrs["time"] = float(time)
            for component, state in states.items():
                data = bytes(state)
                self._check_room(len(data))
                group.create_dataset(component, data=np.frombuffer(data, dtype=np.uint8))
            if name in checkpoints:
                del checkpoints[name]
            checkpoints.move(partial, name)
        except ResultsWriteError:
            raise
        except Exception as error:  # HDF5's, e.g. a disk filled by another process
            self._failed_write = (f"cannot write results file {str(self.path)!r}: "
                                  f"{system_reason(error)}")
            raise ResultsWriteError(self._failed_write) from None
        self.flush()

    def close(self, summary: Any = None) -> None:
        """Store the run status and summary and close the file (idempotent).

        Parameters
        ----------
        summary
            The time loop's ``RunSummary`` (a dataclass or a mapping with ``status``,
            ``message``, ``steps``, ...). ``None`` records status "failed" with the
            message "run ended without a summary".
        """
        if self._file is None:
            return
        try:
            self.flush()
        except ResultsWriteError:
            pass  # recorded in _failed_write: the status below says it
        if summary is None:
            values: dict[str, Any] = {
                "status": "failed",
                "message": "run ended without a summary",
            }
        elif is_dataclass(summary):
            values = asdict(summary)
        else:
            values = dict(summary)
        if self._failed_write is not None:  # the file holds the rows written before
            values.update(status="failed", message=self._failed_write,
                          steps=self.steps_written)
        try:
            for key, value in values.items():
                if _is_table(value):
                    # e.g. the rejections: one row per entry, which can outgrow the 64 KiB
                    # an HDF5 attribute may hold
                    _write_table(self._file, key, value)
                else:
                    self._file.attrs[key] = _attribute_value(value)
        except Exception:
            if self._failed_write is None:
                raise
            # a full disk may refuse the summary too: status and count are kept in place
        finally:
            self._release()

    def _release(self) -> None:
        """Close the file (whatever HDF5 says of a file it could not write) and drop its
        lock."""
        h5, self._file = self._file, None
        try:
            if self._failed_write is None:
                h5.close()
            else:
                with contextlib.suppress(Exception):
                    h5.close()
        finally:
            if self._lock is not None:
                self._lock.release()

    def fail(self, message: str) -> None:
        """Close the file with status "failed" and ``message`` (a run that raised)."""
        self.close(
            {"status": "failed", "message": message, "steps": self.steps_recorded}
        )

    def __enter__(self) -> ResultWriter:
        return self

    def __exit__(self, exc_type, exc, traceback) -> None:
        if exc is not None:
            self.fail(f"{exc_type.__name__}: {exc}")
        else:
            self.close(None)


def _is_table(value: Any) -> bool:
    """Whether a summary entry is a list of records (dicts), stored as a group."""
    return isinstance(value, list) and all(isinstance(row, Mapping) for row in value)


def _write_table(h5: h5py.File, name: str, rows: list[Mapping[str, Any]]) -> None:
    """Store records as group ``name`` with one dataset per key (strings: UTF-8 text)."""
    if name in h5:
        del h5[name]
    group = h5.create_group(name)
    group.attrs["rows"] = len(rows)
    for key in dict.fromkeys(key for row in rows for key in row):
        column = [row.get(key) for row in rows]
        if all(isinstance(item, (int, float, np.number)) and not isinstance(item, bool)
               for item in column):
            group.create_dataset(key, data=np.asarray(column, dtype=np.float64))
        else:
            text = ["" if item is None else str(item) for item in column]
            group.create_dataset(key, data=text, dtype=h5py.string_dtype())


def _plain(value: Any) -> Any:
    """A mapping of capabilities with numpy scalars and arrays made JSON-able."""
    if isinstance(value, Mapping):
        return {str(key): _plain(item) for key, item in value.items()}
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def _scene_section(scene: Any, name: str) -> Mapping[str, Any]:
    """Section ``name`` of a scene object or mapping ({} if it has none)."""
    sections = getattr(scene, "sections", scene)
    try:
        return sections[name]
    except (KeyError, TypeError):
        return {}


def _write_obstacles(h5: h5py.File, obstacles: list[Mapping[str, Any]]) -> None:
    """The scene's rigid obstacles ``[[contact.obstacles]]`` as group ``/obstacles``, one
    (points, 2) dataset per polyline, named by its index "0", "1", ... (none: no group)."""
    if not obstacles:
        return
    group = h5.create_group("obstacles")
    for number, obstacle in enumerate(obstacles):
        group.create_dataset(str(number), data=np.asarray(obstacle["points"], dtype=float))

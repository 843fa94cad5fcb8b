"""HDF5 results of one coupled run: the recorder of the time loop and its reader.

One file per run, written incrementally while the run goes and flushed at least once a
second (and at every checkpoint and at the end), so that a crash leaves a readable file:
an exception or a dead node loses nothing (the time loop closes the recorder), a killed
coordinator at most the last second of steps.

Layout (``LAYOUT_VERSION`` 1)::

    /                       attrs: layout_version, software_version, created (ISO 8601,
                            UTC), scene (effective TOML text), fields (recorded step
                            fields), checkpoint_every, status ("running" while the run
                            goes, then "ok" | "failed"), message, and on close the run
                            summary: steps, rejected_steps, mean_coupling_iterations,
                            wall_time, final_time, final_volume, target_volume
    /initial                X (n, 2), U (n, 2), s (n,), dofs (m, 4), hinges (2, 2),
                            volume (); attrs: n_nodes, capabilities (JSON text)
    /steps                  one row per committed step, first axis resizable:
        step (N,) int64         index of the committed step (1, 2, ...)
        time (N,)               t_{n+1}, the time the step reached
        dt (N,)                 the step size taken
        X, U, traction (N, n, 2)
        dofs (N, m, 4)          Hermite dofs [x, y, Dx_x, Dx_y] per element end point
        pressure, volume, target_volume, residual, wall_time, flux_mismatch (N,)
        coupling_iterations, newton_iterations, rejected (N,) int64
    /checkpoints/<step>     one uint8 dataset per component (its serialized state,
                            opaque bytes); attrs: step, time
    /restarts               on close, every node restarted: time, step (the checkpoint
                            the run went back to), node, cause
    /warnings               on close, inputs or states outside a model's validity:
                            time, message
    /adaptations            on close, what the coupling changed by itself: time, action
    /rejections             on close, every rejected step attempt: time (R,), dt (R,),
                            reason (R,) UTF-8 text; attrs: rows

``time``, ``dt`` and ``step`` are always recorded; the scene's ``[output] fields`` select
the others (default: all).

The file is written in place at its final path with ``status = "running"``; a reader
tells a finished run from an interrupted one by ``status``. Neither writer nor reader
takes the HDF5 file lock, so a second process can read a file while a run writes it;
a read that catches a flush half done sees an inconsistent file and is retried
(``read_results``).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field, is_dataclass
from datetime import datetime, timezone
from pathlib import Path
from time import monotonic, sleep, time
from typing import Any

import h5py
import numpy as np
from h5py import h5s

from inflatables import __version__

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

LAYOUT_VERSION = 1

#: Step fields that are recorded whatever ``[output] fields`` says.
ALWAYS_RECORDED = ("step", "time", "dt")

PARTIAL_CHECKPOINT = "partial-"
"""Prefix of a checkpoint group while it is written (``ResultWriter.record_checkpoint``)."""

#: Step fields that ``[output] fields`` may select, with their dtype and the shape of one
#: row: "n" is the interface node axis (k E + 1 with k structure interface_points per
#: element and E = elements + 2 hinge_refinement), "m" the element end points (E + 1).
SELECTABLE_FIELDS: dict[str, tuple[str, tuple[int | str, ...]]] = {
    "X": ("f8", ("n", 2)),
    "U": ("f8", ("n", 2)),
    "traction": ("f8", ("n", 2)),
    "pressure": ("f8", ()),
    "volume": ("f8", ()),
    "target_volume": ("f8", ()),
    "coupling_iterations": ("i8", ()),
    "newton_iterations": ("i8", ()),
    "residual": ("f8", ()),
    "rejected": ("i8", ()),
    "wall_time": ("f8", ()),
    "dofs": ("f8", ("m", 4)),
    "flux_mismatch": ("f8", ()),
}

_ALWAYS_LAYOUT: dict[str, tuple[str, tuple[int | str, ...]]] = {
    "step": ("i8", ()),
    "time": ("f8", ()),
    "dt": ("f8", ()),
}

#: Arrays of the structure's initial state kept in /initial, with their row shape.
INITIAL_FIELDS: dict[str, tuple[int | str, ...]] = {
    "X": ("n", 2),
    "U": ("n", 2),
    "s": ("n",),
    "dofs": ("m", 4),
    "hinges": (2, 2),
    "volume": (),
}

#: Root attributes the run summary writes on close (``reopen`` clears them).
SUMMARY_KEYS = ("steps", "rejected_steps", "mean_coupling_iterations", "wall_time",
                "final_time", "final_volume", "target_volume")
#: Tables the run summary writes on close (groups of one dataset per column).
SUMMARY_TABLES = ("rejections", "restarts", "warnings", "adaptations")

#: Steps per HDF5 chunk along the step axis: small enough that a flush per step writes
#: little, large enough that reading a whole history is a few chunk reads.
_STEPS_PER_CHUNK = 64


def software_version() -> str:
    """Version of the installed ``inflatables`` package (``inflatables.__version__``)."""
    return __version__


def recorded_fields(fields: Iterable[str] | None) -> tuple[str, ...]:
    """The step fields a run records, in layout order.

    Parameters
    ----------
    fields
        The scene's ``[output] fields``: a list of names from ``SELECTABLE_FIELDS``
        (``step``, ``time`` and ``dt`` may be listed and are recorded anyway), or
        ``None`` for every field (the scene's default lists them all).

    Raises
    ------
    ValueError
        Naming ``output.fields`` and the accepted names, for an unknown name or a
        value that is not a list of names.
    """
    if fields is None:
        return ALWAYS_RECORDED + tuple(SELECTABLE_FIELDS)
    if isinstance(fields, str):
        raise ValueError(f"output.fields: must be a list of field names, got {fields!r}")
    names = list(fields)
    accepted = set(ALWAYS_RECORDED) | set(SELECTABLE_FIELDS)
    unknown = [name for name in names if name not in accepted]
    if unknown:
        raise ValueError(
            f"output.fields: unknown field {unknown[0]!r}; accepted: "
            + ", ".join(repr(name) for name in (*ALWAYS_RECORDED, *SELECTABLE_FIELDS))
        )
    return ALWAYS_RECORDED + tuple(name for name in SELECTABLE_FIELDS if name in names)


def _row_shape(shape: tuple[int | str, ...], axes: Mapping[str, int]) -> tuple[int, ...]:
    return tuple(axes[axis] if isinstance(axis, str) else int(axis) for axis in shape)


def memory_listing(peaks: dict[str, int]) -> str:
    """``RunSummary.peak_memory`` as text, e.g. "coordinator 180 MB, fluid 95 MB"."""
    return ", ".join(f"{name} {value / 1e6:.0f} MB" for name, value in peaks.items())


def _attribute_value(value: Any) -> Any:
    """A summary value as an HDF5 attribute (None becomes an empty string)."""
    if value is None:
        return ""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, float, str, np.integer, np.floating)):
        return value
    return json.dumps(value, default=str)


class MemoryRecorder:
    """Recorder of a coupled run that keeps everything in memory (scripts and tests).

    ``run_coupled(scene, structure, fluid, recorder=MemoryRecorder())`` leaves the
    initial state in ``init`` (with the capabilities in ``caps``), the committed step
    dicts in ``steps``, the checkpoints as ``(step_index, time, states)`` in
    ``checkpoints`` and the run summary in ``summary``.
    """

    def __init__(self) -> None:
        self.init: dict[str, Any] = {}
        self.caps: dict[str, Any] = {}
        self.steps: list[dict[str, Any]] = []
        self.checkpoints: list[tuple[int, float, dict[str, bytes]]] = []
        self.summary: Any = None

    def record_initial(self, init: Mapping[str, Any], caps: Mapping[str, Any]) -> None:
        """Keep the initial interface and the capabilities."""
        self.init, self.caps = dict(init), dict(caps)

    def record_step(self, step: Mapping[str, Any]) -> None:
        """Keep one committed step."""
        self.steps.append(dict(step))

    def record_checkpoint(
        self, step_index: int, time: float, states: Mapping[str, bytes]
    ) -> None:
        """Keep the serialized component states of a checkpoint."""
        self.checkpoints.append((step_index, time, dict(states)))

    def rewind(self, step_index: int) -> None:
        """Forget the steps and checkpoints after committed step ``step_index``."""
        self.steps = [step for step in self.steps if step["step"] <= step_index]
        self.checkpoints = [entry for entry in self.checkpoints if entry[0] <= step_index]

    def close(self, summary: Any = None) -> None:
        """Keep the run summary."""
        self.summary = summary


class ResultWriter:
    """Recorder of a coupled run (the ``recorder`` of ``run_coupled``) writing HDF5.

    The file is created at ``path`` when the writer is constructed, with the scene text
    and software version as attributes and ``status = "running"``; each
    ``record_step`` appends one row to every recorded dataset in ``/steps``, written
    and flushed in blocks at most ``flush_seconds`` apart. ``close(summary)`` stores the
    run summary and status and closes the file.

    Parameters
    ----------
    path
        Output file. It is created (truncated if it exists: whether an existing file
        may be replaced is the caller's decision, see ``coordinator.cli``).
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
        self._attach(Path(path), h5py.File(path, "w", locking=False),
                     recorded_fields(fields), checkpoint_every, flush_seconds)
        attrs = self._file.attrs
        attrs["layout_version"] = LAYOUT_VERSION
        attrs["software_version"] = software_version()
        attrs["created"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
        attrs["scene"] = str(getattr(scene, "text", ""))
        attrs["fields"] = list(self.fields)
        attrs["checkpoint_every"] = checkpoint_every
        attrs["status"] = "running"
        attrs["message"] = ""
        self._file.create_group("checkpoints")
        self._file.flush()

    @classmethod
    def reopen(cls, path: str | Path, flush_seconds: float = 1.0) -> ResultWriter:
        """A writer that goes on with an existing results file (``run --resume``): its
        recorded fields and layout, ``status`` back to "running", the summary of the
        interrupted run cleared (``close`` writes the new one). ``rewind`` then cuts it
        back to the checkpoint the run continues from.

        Raises ValueError naming the file if it is not a results file with steps.
        """
        try:
            h5 = h5py.File(path, "r+", locking=False)
        except OSError as error:
            raise ValueError(f"results file {path}: cannot be opened for writing "
                             f"({error})") from None
        if "steps" not in h5 or "initial" not in h5:
            h5.close()
            raise ValueError(f"results file {path}: has no initial state or steps to go on from")
        fields = tuple(str(name) for name in h5.attrs["fields"])
        writer = cls.__new__(cls)  # not __init__: that creates a new file
        writer._attach(
            Path(path), h5, fields, int(h5.attrs["checkpoint_every"]), flush_seconds,
            layout={name: (h5["steps"][name].dtype, h5["steps"][name].shape[1:])
                    for name in fields},
            n_nodes=int(h5["initial"].attrs["n_nodes"]),
            steps=min(h5["steps"][name].shape[0] for name in fields))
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

    def _attach(self, path: Path, h5: h5py.File, fields: tuple[str, ...],
                checkpoint_every: int, flush_seconds: float,
                layout: dict[str, tuple[Any, tuple[int, ...]]] | None = None,
                n_nodes: int | None = None, steps: int = 0) -> None:
        """The writer's state for the open file ``h5`` holding ``steps`` rows."""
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
        rows = int(np.searchsorted(h5["steps"]["step"][()], step_index, side="right"))
        for name in self.fields:
            h5["steps"][name].resize(rows, axis=0)
        self.steps_written = self.steps_recorded = rows
        for name in list(h5["checkpoints"]):
            if name.startswith(PARTIAL_CHECKPOINT) or int(name) > step_index:
                del h5["checkpoints"][name]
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
        axes = {"n": n_nodes, "m": end_points}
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
        layout = {**_ALWAYS_LAYOUT, **SELECTABLE_FIELDS}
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
        """Write the buffered steps to ``/steps`` and flush the file."""
        h5 = self._open_file()
        if self._pending:
            if not self._datasets:  # h5py's lookup of a dataset costs about 70 us
                self._datasets = {name: h5["steps"][name] for name in self.fields}
            start, count = self.steps_written, len(self._pending)
            for name, dataset in self._datasets.items():
                block = np.stack([row[name] for row in self._pending])
                dataset.resize(start + count, axis=0)
                # h5py's low-level write of the rows' hyperslab: a third of the time of
                # dataset[start:] = block, which goes through h5py's general selections
                rows = dataset.id.get_space()
                rows.select_hyperslab((start,) + (0,) * (block.ndim - 1), block.shape)
                dataset.id.write(h5s.create_simple(block.shape), rows, block)
            self.steps_written = start + count
            self._pending.clear()
        h5.flush()
        self._last_write = monotonic()

    def record_checkpoint(
        self, step_index: int, time: float, states: Mapping[str, bytes]
    ) -> None:
        """Store the serialized component states after committed step ``step_index``.

        A checkpoint recorded again for the same step replaces the earlier one.
        """
        h5 = self._open_file()
        checkpoints = h5["checkpoints"]
        name = str(int(step_index))
        # Written whole under a partial name, then renamed (one link operation): a run
        # interrupted in between (SIGTERM, Ctrl-C land between any two writes) leaves a
        # partial group that readers skip, never a checkpoint without its time or states.
        partial = f"{PARTIAL_CHECKPOINT}{name}"
        if partial in checkpoints:
            del checkpoints[partial]
        group = checkpoints.create_group(partial)
        group.attrs["step"] = int(step_index)
        group.attrs["time"] = float(time)
        for component, state in states.items():
            group.create_dataset(component, data=np.frombuffer(bytes(state), dtype=np.uint8))
        if name in checkpoints:
            del checkpoints[name]
        checkpoints.move(partial, name)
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
        self.flush()
        if summary is None:
            values: dict[str, Any] = {
                "status": "failed",
                "message": "run ended without a summary",
            }
        elif is_dataclass(summary):
            values = asdict(summary)
        else:
            values = dict(summary)
        for key, value in values.items():
            if _is_table(value):
                # e.g. the rejections: one row per entry, which can outgrow the 64 KiB
                # an HDF5 attribute may hold
                _write_table(self._file, key, value)
            else:
                self._file.attrs[key] = _attribute_value(value)
        self._file.close()
        self._file = None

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
        Naming the file: if ``path`` is not an ``inflatables`` results file, if its
        stored scene text is not valid TOML, if it is damaged (unreadable and unchanged
        for ``DAMAGED_AFTER`` s), or if it is being written and could not be read
        consistently in ``READ_ATTEMPTS`` tries.
    """
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"results file {path}: is a directory")
    if not path.is_file():
        raise ValueError(f"results file {path}: no such file")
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
        attrs = {key: _attribute_to_python(value) for key, value in _members(h5.attrs)}
        scene_text = str(attrs.get("scene", ""))
        initial = {name: data[()] for name, data in _members(h5.get("initial", {}))}
        steps_group = h5.get("steps", {})
        steps = {name: data[()] for name, data in _members(steps_group)}
        # A step is committed once its last recorded field is written: a run cut off
        # between two field writes leaves rows of unequal length; keep the full rows.
        if steps:
            complete = min(array.shape[0] for array in steps.values())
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
    )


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

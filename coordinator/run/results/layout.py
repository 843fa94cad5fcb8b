"""The layout of a results file: what a run records, under which names, in which shapes.

One file per run, written incrementally while the run goes and flushed at least once a
second (and at every checkpoint and at the end), so that a crash leaves a readable file:
an exception or a dead node loses nothing (the time loop closes the recorder), a killed
coordinator at most the last second of steps.

Layout (``LAYOUT_VERSION`` 1)::

    /                       attrs: layout_version, software_version, created (ISO 8601,
                            UTC), scene (effective TOML text), fields (recorded step
                            fields), checkpoint_every, status ("running" while the run
                            goes, then "ok" | "failed"), message, steps_written
                            (the rows of /steps complete on disk, counted after each
                            flush: a reader keeps no more), and on close the run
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
        flux (N,)               what the fluid was given for the step: the inflow flux,
                                the time scheme's derivative of the target volumes
                                (area per time into the enclosure)
        panel_flux (N, n-1)     what the fluid was given for the step: the swept-area
                                rate of the membrane between consecutive interface
                                points, from the structure's committed answer (in the
                                serial scheme the very input of the fluid's converged
                                call; NaN where the structure gives none). With the
                                uniform fluid, which is not called, the same quantities.
    /checkpoints/<step>     one uint8 dataset per component (its serialized state,
                            opaque bytes); attrs: step, time
    /restarts               on close, every node restarted: time, step (the checkpoint
                            the run went back to), node, cause
    /warnings               on close, inputs or states outside a model's validity:
                            time, message
    /adaptations            on close, what the coupling changed by itself: time, action
    /rejections             on close, every rejected step attempt: time (R,), dt (R,),
                            reason (R,) UTF-8 text; attrs: rows
    /error_estimate         after close, with run.error_estimate: the run's estimated
                            global error from its companion runs
                            (coordinator.analysis.error_estimate): shape_times (M,),
                            shape, shape_time, shape_space (M,) (lengths);
                            pressure_times (K,), pressure, pressure_time,
                            pressure_space (K,) (lambda's units); attrs: max_pressure,
                            orders, factors, notes, companions (JSON text)

``time``, ``dt`` and ``step`` are always recorded; the scene's ``[output] fields`` select
the others (default: all). X, U, flux and panel_flux of a step are the fluid's inputs: the
flow inside the enclosure is evaluated from the file alone (``coordinator.analysis.flow``).

The file is written in place at its final path with ``status = "running"``; a reader
tells a finished run from an interrupted one by ``status``. Neither writer nor reader
takes the HDF5 file lock, so a second process can read a file while a run writes it;
a read that catches a flush half done sees an inconsistent file and is retried
(``read_results``). One run writes a file at a time: the writer holds an OS lock on the
sidecar ``FILE.lock`` while it writes (``coordinator.run.results.lock``).
"""

from __future__ import annotations

from collections.abc import Iterable

from inflatables import __version__

__all__ = [
    "ALWAYS_LAYOUT",
    "ALWAYS_RECORDED",
    "INITIAL_FIELDS",
    "LAYOUT_VERSION",
    "PARTIAL_CHECKPOINT",
    "SELECTABLE_FIELDS",
    "SUMMARY_KEYS",
    "SUMMARY_TABLES",
    "recorded_fields",
    "software_version",
]

LAYOUT_VERSION = 1

#: Step fields that are recorded whatever ``[output] fields`` says.
ALWAYS_RECORDED = ("step", "time", "dt")

PARTIAL_CHECKPOINT = "partial-"
"""Prefix of a checkpoint group while it is written (``ResultWriter.record_checkpoint``)."""

#: Step fields that ``[output] fields`` may select, with their dtype and the shape of one
#: row: "n" is the interface node axis (k E + 1 with k structure interface_points per
#: element and E = elements + 2 hinge_refinement), "p" the panels between consecutive
#: interface nodes (n - 1), "m" the element end points (E + 1).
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
    "flux": ("f8", ()),
    "panel_flux": ("f8", ("p",)),
    "error_shape": ("f8", ()),
    "error_pressure": ("f8", ()),
}

#: The always recorded step fields, with their dtype and row shape.
ALWAYS_LAYOUT: dict[str, tuple[str, tuple[int | str, ...]]] = {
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

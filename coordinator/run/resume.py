"""``run --resume FILE``: an interrupted or failed run continued from the last checkpoint
in its results file, with the scene stored in it.

The time loop restores the components and its own state from the checkpoint
(``coordinator.run.checkpoints``) and the file is cut back to it, so the results are those
of an uninterrupted run.

``run --resume FILE --set run.t_end=T`` extends a run, finished or not, to a later end
(``extended``): the only key that may be set on resume. No step before the last one
depends on t_end (the fixed clock clips only the last step to end on it, the
error-controlled clock shortens or stretches only the step that reaches it), so the run
goes on from its last checkpoint before its last step with the results of a run made that
long at once.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from coordinator.exits import EXIT_BAD_INPUT, CommandError

from .results import ResultWriter, read_results, system_reason, writer_pid
from .scene import load_scene
from .scene_files import parse_override

__all__ = ["extended", "not_applying", "resume_writer", "resumed"]


def not_applying(options: Sequence[str]) -> str:
    """``"--out does not apply"``, ``"--set, --out do not apply"``."""
    return f"{', '.join(options)} {'does' if len(options) == 1 else 'do'} not apply"


def resumed(args: Any) -> tuple[Any, dict | None]:
    """For ``run --resume FILE``: the scene stored in FILE and its last checkpoint (None:
    no checkpoint, the run starts again from t = 0 in the same file); the file is not
    changed here. One-line errors for a file that is not a results file of a run (no
    stored scene; a layout version this version does not read: ``read_results``), a
    finished run, a file that a live run still writes (it holds the file's lock), or
    options that do not apply. A file with status running whose writer is gone (killed)
    is taken over at once."""
    given = [option for option, value in (("SCENE", args.scene), ("--out", args.out),
                                          ("--overwrite", args.overwrite)) if value]
    if given:
        raise CommandError(f"--resume continues the run stored in {args.resume}: "
                           f"{not_applying(given)}", EXIT_BAD_INPUT)
    try:
        results = read_results(args.resume)
    except ValueError as error:
        raise CommandError(str(error), EXIT_BAD_INPUT) from error
    if not results.scene_text.strip() or "software_version" not in results.attrs:
        raise CommandError(f"{args.resume}: not the results file of an inflatables run (it "
                           "stores no scene); nothing to resume", EXIT_BAD_INPUT)
    try:
        scene = load_scene(results.scene)
    except ValueError as error:
        raise CommandError(f"{args.resume}: its stored scene: {error}",
                           EXIT_BAD_INPUT) from error
    longer = extended(args, results)
    if longer is not None:
        print(f"resume: {args.resume} extended from t_end = {scene.run.t_end:g} to "
              f"{longer.run.t_end:g}", file=sys.stderr)
        scene, results.checkpoints = longer, {
            step: entry for step, entry in results.checkpoints.items()
            if step < results.n_steps}  # the last step may have ended on the old t_end
    elif results.status == "ok":
        raise CommandError(f"{args.resume}: the run finished (status ok); nothing to resume",
                           EXIT_BAD_INPUT)
    writer = writer_pid(args.resume)
    if writer is not None:
        stop = f"Ctrl-C or kill {writer}" if writer > 0 else "Ctrl-C"
        raise CommandError(f"{args.resume}: a run is still writing it (process "
                           f"{writer if writer > 0 else '?'}); wait for it to end or stop it "
                           f"({stop}), then resume", EXIT_BAD_INPUT)
    if results.status == "running":
        print(f"resume: {args.resume}: the run that wrote it ended without closing it "
              "(killed or crashed); taking it over", file=sys.stderr)
    resumable = [step for step, entry in results.checkpoints.items()
                 if "coordinator" in entry["states"]]
    if not resumable:
        print(f"resume: {args.resume} has no checkpoint to continue from; the run starts "
              "again from t = 0", file=sys.stderr)
        return scene, None
    step = max(resumable)
    redone = results.n_steps - step
    print(f"resume: {args.resume} from step {step} (t = {results.checkpoints[step]['time']:.6g}"
          f"); {redone} step{'s' if redone != 1 else ''} after it redone", file=sys.stderr)
    return scene, {"step": step, **results.checkpoints[step]}


def extended(args: Any, results: Any) -> Any:
    """For ``run --resume FILE --set run.t_end=T``: the scene stored in ``results`` with the
    later end T (None without ``--set``). One-line errors for any other key set, and for a T that
    does not go past the end of the run's last step."""
    if not args.overrides:
        return None
    try:
        keys = [".".join(parse_override(item)[:2]) for item in args.overrides]
    except ValueError as error:
        raise CommandError(str(error), EXIT_BAD_INPUT) from error
    others = [key for key in keys if key != "run.t_end"]
    if others:
        raise CommandError(f"--resume continues the run stored in {args.resume}: --set does "
                           f"not apply to {', '.join(others)} (only run.t_end, to extend the "
                           "run)", EXIT_BAD_INPUT)
    try:
        longer = load_scene(results.scene, args.overrides)
    except ValueError as error:
        raise CommandError(str(error), EXIT_BAD_INPUT) from error
    reached = float(results.steps["time"][-1]) if results.n_steps else 0.0
    if longer.run.t_end <= reached:
        raise CommandError(f"--set run.t_end={longer.run.t_end:g}: the run in {args.resume} "
                           f"already reached t = {reached:.6g}; extend it to a later time",
                           EXIT_BAD_INPUT)
    return longer


def resume_writer(path: Path, scene: Any, checkpoint: dict | None) -> ResultWriter:
    """The writer of a resumed run: FILE reopened and cut back to ``checkpoint`` (a new
    file in its place when there is none)."""
    try:
        if checkpoint is None:
            return ResultWriter(path, scene)
        writer = ResultWriter.reopen(path)  # locked before anything is changed
        writer.store_scene(scene.text)  # extended (``extended``): its later t_end
    except ValueError as error:  # also ResultsFileInUse: a run started since resumed()
        raise CommandError(str(error), EXIT_BAD_INPUT) from error
    except OSError as error:
        raise CommandError(f"cannot write results file {str(path)!r}: {system_reason(error)}",
                           EXIT_BAD_INPUT) from error
    writer.rewind(checkpoint["step"])
    return writer

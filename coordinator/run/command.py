"""``inflatables run``: a scene run into its results file, and what the command says.

The command checks everything it can before any work (the scene, the node options, the
results file: an existing one is never replaced silently, ``--overwrite``), claims the run
id of a three-process run before the file exists, runs the components
(``coordinator.run.compose.run_components``) under a progress bar, and closes the file
whatever ends the run: with the summary, or with status failed and how to continue
(``run --resume FILE``, ``coordinator.run.resume``) after Ctrl-C or SIGTERM.
"""

from __future__ import annotations

import errno
import os
import shlex
import sys
from pathlib import Path
from typing import Any

from coordinator.exits import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_OK, CommandError
from inflatables.wire import DEFAULT_CALL_TIMEOUT
from inflatables.wire.codec import NodeTimeout

from . import claims, compose
from .companions import CompanionRuns
from .progress import LOG_EVERY, ProgressBar
from .results import ResultsFileInUse, ResultsWriteError, ResultWriter, system_reason
from .resume import not_applying, resume_writer, resumed
from .scene import load_scene
from .summary import memory_listing

__all__ = ["CALL_TIMEOUT_HINT", "COMPILED_MODULES", "compile_kernels", "interrupted",
           "kernels_cached",
           "node_options", "print_summary", "results_path", "run_command"]

CALL_TIMEOUT_HINT = "; a call that needs longer (a fine mesh) wants a larger --call-timeout"


COMPILED_MODULES = ("structure_node.kernels.element_loops", "structure_node.kernels.newton_system",
                    "structure_node.kernels.banded", "fluid_node.kernels.stokes",
                    "fluid_node.kernels.polygon", "fluid_node.kernels.dense")
"""The modules of numba kernels a run of the paper's case uses (docs/design.md#performance);
the potential model's ``fluid_node.kernels.laplace`` compiles in its first run (about 1 s)."""


def kernels_cached() -> bool:
    """Whether numba's cache holds kernels of every module of ``COMPILED_MODULES``: its
    index files (``<module>.<kernel>-<line>.pyXY.nbi``) in the module's folder of the
    per-user cache directory (``inflatables.numba_cache``). A heuristic for the first-run
    message only: a stale cache (changed sources) reads as present."""
    import importlib.util

    from inflatables.numba_cache import kernel_cache_folder

    for module in COMPILED_MODULES:
        source = Path(importlib.util.find_spec(module).origin)
        if not any(kernel_cache_folder(source).glob(f"{source.stem}.*.nbi")):
            return False
    return True


def compile_kernels(scene: Any) -> None:
    """Compile the kernels of the scene's nodes in this process, before the nodes start:
    the nodes' warm-ups (``structure_node.node.warm_up``, ``fluid_node.node.warm_up``)
    with numba's cache empty. A node compiling them itself does so inside its first call,
    whose ``--call-timeout`` (60 s) a loaded machine exceeded on the first run after an
    installation (measured under a load average of 11 on 2 cores); from the cache the
    nodes load them in their warm-up, as on every later run."""
    from structure_node.node import warm_up as structure_warm_up

    structure_warm_up()
    if scene["fluid"]["model"] != "uniform":
        from fluid_node.node import warm_up as fluid_warm_up

        fluid_warm_up()


def run_command(args: Any) -> int:
    """``inflatables run``: the scene (or ``--resume FILE``'s) run into its results file.

    ``args``: the parsed options of ``run`` (``coordinator.cli``). Returns the exit code;
    raises CommandError for bad input (nothing written: a scene, an option or an output
    file that is not right) and for a run that aborted (its file written, status failed),
    and the interrupt of Ctrl-C or SIGTERM after closing the file.
    """
    checkpoint = None
    nodes = None
    companions = None
    try:
        if args.resume is not None:
            scene, checkpoint = resumed(args)
            out = Path(args.resume)
            nodes = node_options(args, scene)  # before the file is touched
            companions = companions_of(scene, out)
            writer = resume_writer(out, scene, checkpoint)
        else:
            try:
                scene = load_scene(args.scene, args.overrides)
            except ValueError as error:
                raise CommandError(str(error), EXIT_BAD_INPUT) from error
            nodes = node_options(args, scene)
            out = results_path(args, scene)
            if out.exists() and not args.overwrite:
                raise CommandError(
                    f"results file {str(out)!r} exists; pass --overwrite to replace it or "
                    "--out to write another file",
                    EXIT_BAD_INPUT,
                )
            companions = companions_of(scene, out)
            try:
                writer = ResultWriter(out, scene)  # locked before it is truncated
            except ResultsFileInUse as error:
                raise CommandError(str(error), EXIT_BAD_INPUT) from error
            except (OSError, ValueError) as error:
                refused = getattr(error, "errno", None) in (
                    errno.ENOENT, errno.EACCES, errno.EPERM, errno.EROFS)
                where = (f" (the folder {str(out.parent)!r} takes no new files)"
                         if refused else "")
                raise CommandError(f"cannot write results file {str(out)!r}{where}: "
                                   f"{system_reason(error)}", EXIT_BAD_INPUT) from error
        show_bar = not args.quiet and sys.stderr.isatty()  # the stream the bar draws on
        if not kernels_cached():
            if not args.quiet:
                print("inflatables: first run after an installation: the components compile "
                      "their numba kernels (about 20 s, once)", file=sys.stderr)
            if not args.in_process:
                compile_kernels(scene)
        if companions is not None:
            companions.start()
        try:
            # on a terminal the bar, into a batch log a line every LOG_EVERY seconds
            log_every = None if args.quiet or show_bar else LOG_EVERY
            with ProgressBar(scene["run"]["t_end"], enabled=show_bar,
                             log_every=log_every) as progress:
                summary = compose.run_components(scene, args.in_process, writer, progress,
                                                 nodes, checkpoint)
        except KeyboardInterrupt as interrupt:
            if companions is not None:
                companions.stop()
            writer.fail(str(interrupt) or "interrupted")  # "terminated" for SIGTERM
            print(f"inflatables: the results so far are in {out} (status failed); continue "
                  f"with: inflatables run --resume {shlex.quote(str(out))}", file=sys.stderr)
            raise
        except Exception as error:
            if companions is not None:
                companions.stop()
            writer.fail(f"{type(error).__name__}: {error}")
            if args.traceback:
                raise
            if interrupted(error):
                # Ctrl-C, then a clean-up error (e.g. a node that went away meanwhile)
                raise KeyboardInterrupt from error
            if isinstance(error, ResultsWriteError):  # a full disk: the file is consistent
                raise CommandError(
                    f"run aborted: {error}; the file keeps the {writer.steps_written} steps "
                    "written before (status failed); make room, then continue with: "
                    f"inflatables run --resume {shlex.quote(str(out))}", EXIT_FAILED,
                ) from error
            # a node's failure carries its output tail on further lines: one line here,
            # the whole text with --traceback
            first, *more = str(error).splitlines() or [""]
            raise CommandError(
                f"run aborted: {type(error).__name__}: {first}"
                + (" [...; --traceback shows all]" if more else "")
                + (CALL_TIMEOUT_HINT if isinstance(error, NodeTimeout) else "")
                + f" (partial results in {out})",
                EXIT_FAILED,
            ) from error
        writer.close(summary)
        print_summary(summary, out)
        if companions is not None:
            if summary.status == "ok":
                from coordinator.analysis.error_estimate import estimate_line  # scipy: late

                print(estimate_line(companions.finish(out, scene)))
            else:
                companions.stop()
        return EXIT_OK if summary.status == "ok" else EXIT_FAILED
    finally:
        # The run id's claim (three-process runs) is the launcher's once the run starts,
        # and it releases it; this releases it when the run never got there (a results
        # file that exists or cannot be written, an error before the launch), instead of
        # leaving it to the garbage collector.
        claim = (nodes or {}).get("claim")
        if claim is not None:
            claim.release()


def companions_of(scene: Any, out: Path) -> CompanionRuns | None:
    """The companion runs of ``run.error_estimate`` (None when it is off), checked before
    any file is written."""
    if not scene["run"]["error_estimate"]:
        return None
    try:
        return CompanionRuns(scene, out)
    except ValueError as error:
        raise CommandError(str(error), EXIT_BAD_INPUT) from error


def results_path(args: Any, scene: Any) -> Path:
    """The results file of ``run``: ``--out`` or the scene's run.output, checked before any
    work (not empty, a name the file system accepts, in a folder that exists, not a
    directory, not the scene file itself, even with --overwrite)."""
    if args.out is not None and not args.out.strip():
        raise CommandError("--out: empty file name", EXIT_BAD_INPUT)
    out = Path(args.out if args.out else scene["run"]["output"])
    folder = out.parent
    if not folder.is_dir():
        raise CommandError(f"cannot write results file {str(out)!r}: the folder "
                           f"{str(folder)!r} does not exist; create it first or write "
                           "elsewhere", EXIT_BAD_INPUT)
    longest = os.pathconf(folder, "PC_NAME_MAX")
    if len(os.fsencode(out.name)) > longest:
        raise CommandError(f"--out: the file name {out.name[:40]!r}... has "
                           f"{len(os.fsencode(out.name))} bytes; the file system takes at "
                           f"most {longest}", EXIT_BAD_INPUT)
    if out.is_dir():
        raise CommandError(f"--out {str(out)!r} is a directory; give a file name such as "
                           f"{str(out / 'run.h5')!r}", EXIT_BAD_INPUT)
    if scene.path is not None and out.exists() and out.resolve() == scene.path.resolve():
        raise CommandError(f"--out {str(out)!r} is the scene file itself", EXIT_BAD_INPUT)
    return out


def interrupted(error: BaseException) -> bool:
    """Whether ``error`` was raised while handling a KeyboardInterrupt."""
    while error is not None:
        if isinstance(error, KeyboardInterrupt):
            return True
        error = error.__context__
    return False


def node_options(args: Any, scene: Any) -> dict[str, Any]:
    """The launcher's options from ``run``'s node options, checked against the scene."""
    given = [f"--{name}" for name, value in (
        ("listen", args.listen), ("run-id", args.run_id), ("external", args.external),
        ("call-timeout", args.call_timeout is not None),
    ) if value]
    if args.in_process and given:
        raise CommandError(
            f"--in-process runs no nodes: {not_applying(given)}", EXIT_BAD_INPUT
        )
    for option, value in (("--node-timeout", args.node_timeout),
                          ("--call-timeout", args.call_timeout)):
        if value is not None and not value > 0:
            raise CommandError(f"{option} must be > 0 seconds, got {value:g}", EXIT_BAD_INPUT)
    needed = ["structure"] if scene["fluid"]["model"] == "uniform" else ["structure", "fluid"]
    for name in args.external:
        if name not in needed:
            raise CommandError(
                f"--external {name}: this scene runs no {name} node (fluid.model = "
                f"{scene['fluid']['model']!r}); accepted: {', '.join(needed)}",
                EXIT_BAD_INPUT,
            )
    if args.external and not args.listen:
        raise CommandError(
            "--external needs --listen ENDPOINT (e.g. --listen tcp/0.0.0.0:7447), an "
            "endpoint the external nodes can connect to",
            EXIT_BAD_INPUT,
        )
    run_id = args.run_id
    if run_id is not None:
        try:
            claims.socket_path(run_id)
        except ValueError as error:
            raise CommandError(f"--run-id: {error}", EXIT_BAD_INPUT) from error
    for endpoint in args.listen:
        if "/" not in endpoint:
            raise CommandError(
                f"--listen {endpoint!r}: a zenoh endpoint is PROTOCOL/ADDRESS, e.g. "
                "tcp/0.0.0.0:7447",
                EXIT_BAD_INPUT,
            )
    options = {
        "components": needed,
        "run_id": run_id,
        "listen": list(args.listen),
        "external": list(dict.fromkeys(args.external)),
        "timeout": args.node_timeout,
        "call_timeout": (DEFAULT_CALL_TIMEOUT if args.call_timeout is None
                         else args.call_timeout),
    }
    if args.in_process:
        return options
    # Claimed here, before the results file exists: a run id in use (or, below, an
    # endpoint that cannot be listened on) leaves no file. The launcher releases it.
    try:
        claim = claims.claim_run(run_id or claims.new_run_id())
    except claims.RunIdInUse as error:
        raise CommandError(f"--run-id {run_id}: {error}", EXIT_BAD_INPUT) from error
    from inflatables.wire.session import check_listen

    for endpoint in args.listen:
        try:
            check_listen([endpoint])
        except ValueError as error:
            claim.release()
            raise CommandError(f"--listen {endpoint}: {error}", EXIT_BAD_INPUT) from error
    return {**options, "run_id": claim.run_id, "claim": claim}


def print_summary(summary: Any, out: Path) -> None:
    """The end-of-run lines: what ran, where the results are, how to look at them."""
    line = (
        f"{summary.status}: {summary.steps} steps ({summary.rejected_steps} rejected) "
        f"to t = {summary.final_time:.6g}, {summary.mean_coupling_iterations:.2f} "
        f"coupling iterations per step, wall time {summary.wall_time:.3g} s"
    )
    if summary.peak_memory:
        line += "; peak memory " + memory_listing(summary.peak_memory)
    if summary.restarts:
        nodes = ", ".join(f"{entry['node']} at t = {entry['time']:.6g}"
                          for entry in summary.restarts)
        line += f"; {len(summary.restarts)} node restart(s): {nodes}"
    if summary.status != "ok":
        print(f"inflatables: error: run failed: {summary.message}", file=sys.stderr)
    print(line)
    quoted = shlex.quote(str(out))
    print(f"results: {out}")
    print(f"inspect: inflatables info {quoted}")
    print(f"plot:    inflatables plot {quoted}")

"""The ``inflatables`` command: run scenes, run a node by hand, list scenes and fluids.

Subcommands::

    inflatables run [SCENE] [--out FILE] [--set section.key=value ...] [--in-process]
                    [--overwrite] [--quiet]
                    [--listen EP ...] [--run-id ID] [--external COMPONENT ...]
                    [--node-timeout SECONDS]
    inflatables run --resume FILE.h5 [--in-process] [--quiet] [node options]
    inflatables info FILE
    inflatables compare A.h5 B.h5 [--plot FILE.png]
    inflatables plot FILE.h5 [MORE.h5 ...] [--times T ...] [--out DIR] [--animate] [--flow]
    inflatables study accuracy [SCENE] [--elements N ...] [--interface-points K ...]
                    [--dt DT ...] [--tolerance TOL ...] [--fluid NAME ...] [--out DIR]
                    [--reference FILE] [--workers N | --scheduler tcp://HOST:PORT]
    inflatables study paper [--out DIR] [--workers N | --scheduler tcp://HOST:PORT]
    inflatables node structure|fluid --run-id ID [--connect EP] [--listen EP]
    inflatables scenes
    inflatables fluids

Exit codes: 0 success; 1 the run failed (its results file is still written, with
``status = "failed"``) or a node failed; 2 bad input (scene, override, output file,
command line); 130 interrupted (Ctrl-C); 143 terminated (SIGTERM). Both close the results
file with status failed and say how to continue (``run --resume FILE``). Errors are one
line on standard error, without a traceback (``inflatables --traceback ...`` shows it).

An existing results file is never replaced silently: ``run`` refuses to start when the
output exists unless ``--overwrite`` is given.

Nodes on another machine: ``inflatables run --listen tcp/0.0.0.0:7447 --external fluid``
starts only the structure node here, prints the command that starts the fluid node
(``inflatables node fluid --run-id ID --connect tcp/thishost:7447``) and waits up to
``--node-timeout`` seconds for it (``--run-id`` fixes the id, so the command can be
prepared in advance).
"""

from __future__ import annotations

import argparse
import os
import shlex
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from inflatables.wire import DEFAULT_CALL_TIMEOUT

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143  # 128 + SIGTERM, what shells and batch schedulers expect


class Terminated(KeyboardInterrupt):
    """SIGTERM (``timeout``, batch schedulers, container runtimes), handled like Ctrl-C."""

    def __init__(self) -> None:
        super().__init__("terminated")


_signalled: list[type[KeyboardInterrupt]] = []  # the interrupt a signal raised, once one has


def _terminate(signum: int, frame: Any) -> None:
    """SIGTERM: raise :class:`Terminated`, and remember it (:func:`_raise_if_signalled`)."""
    _signalled[:] = [Terminated]
    raise Terminated


def _interrupt(signum: int, frame: Any) -> None:
    """SIGINT: raise KeyboardInterrupt, as Python's own handler does, and remember it."""
    _signalled[:] = [KeyboardInterrupt]
    raise KeyboardInterrupt


def _raise_if_signalled() -> None:
    """Raise the interrupt of a signal whose exception was dropped: a signal handler runs
    wherever the main thread is, and an exception raised inside a weakref or ctypes
    callback is printed and ignored ("Exception ignored in: ..."), so a SIGTERM once
    reached a run that then finished as if nothing had happened. The run checks at every
    committed step (the progress callback)."""
    if _signalled:
        raise _signalled[0]()


def _checked_progress(progress: Any) -> Any:
    """``progress`` (or None) that first raises a dropped signal's interrupt
    (:func:`_raise_if_signalled`)."""

    def checked(info: dict) -> None:
        _raise_if_signalled()
        if progress is not None:
            progress(info)

    return checked


_CALL_TIMEOUT_HINT = "; a call that needs longer (a fine mesh) wants a larger --call-timeout"

DEFAULT_NODE_TIMEOUT = 120.0
"""Seconds ``run`` waits for the nodes' liveliness (an external node is started by hand)."""


class CommandError(Exception):
    """A failure reported as one line with an exit code."""

    def __init__(self, message: str, exit_code: int) -> None:
        super().__init__(message)
        self.exit_code = exit_code


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="inflatables",
        description="FE/BE co-simulation of inflatables: Hermite FE membrane, "
        "boundary-element fluid, coupled over Eclipse Zenoh.",
    )
    parser.add_argument(
        "--traceback", action="store_true", help="show the Python traceback of an error"
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = commands.add_parser(
        "run",
        help="run a scene (default: the paper's pancake case)",
        description="Run a scene and write its HDF5 results file. Without SCENE, runs the "
        "paper's case (pancake w = 9, string, Stokes, 64 elements, dt = 0.44, t = 0..500).",
    )
    run.add_argument(
        "scene", nargs="?", metavar="SCENE",
        help="a scene TOML file or the name of a shipped scene (see `inflatables scenes`)",
    )
    run.add_argument(
        "--out", metavar="FILE", help="results file (default: the scene's run.output)"
    )
    run.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
        help="override a scene key, e.g. --set fluid.model=uniform (repeatable)",
    )
    run.add_argument(
        "--in-process", action="store_true",
        help="run the components in this process (direct calls, no zenoh nodes)",
    )
    run.add_argument(
        "--overwrite", action="store_true", help="replace the results file if it exists"
    )
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument(
        "--resume", metavar="FILE.h5",
        help="continue an interrupted or failed run from the last checkpoint in its results "
        "file, with the scene stored in it (no SCENE, --set, --out or --overwrite)",
    )
    run.add_argument(
        "--listen", action="append", default=[], metavar="ENDPOINT",
        help="also listen on this zenoh endpoint, for nodes on other machines, e.g. "
        "tcp/0.0.0.0:7447 (repeatable)",
    )
    run.add_argument(
        "--run-id", metavar="ID",
        help="the run id (letters, digits, '_', '-'; default: a fresh random one)",
    )
    run.add_argument(
        "--external", action="append", default=[], choices=("structure", "fluid"),
        metavar="COMPONENT",
        help="do not start this component's node: it is started by hand with "
        "`inflatables node COMPONENT --run-id ID --connect ENDPOINT` (printed at start; "
        "needs --listen; repeatable)",
    )
    run.add_argument(
        "--node-timeout", type=float, default=DEFAULT_NODE_TIMEOUT, metavar="SECONDS",
        help=f"seconds to wait for every node to come alive (default {DEFAULT_NODE_TIMEOUT:g})",
    )
    run.add_argument(
        "--call-timeout", type=float, metavar="SECONDS",
        help=f"seconds a node may take over one call before it counts as hung (default "
        f"{DEFAULT_CALL_TIMEOUT:g}); a fine mesh's fluid calls can take longer",
    )

    info = commands.add_parser("info", help="summarise a results file")
    info.add_argument("file", metavar="FILE", help="an HDF5 results file")

    compare = commands.add_parser(
        "compare", help="the difference of two runs' membranes over time",
        description="The difference of two runs' membranes at the first run's step times: "
        "the paper's ||x_A - x_B||_{L2(S)} / m(S), exact on the Hermite curves, and the "
        "largest distance between the two curves. Runs on different meshes are compared "
        "on the reference parameter, different time steps by linear interpolation of the "
        "second run in time.",
    )
    compare.add_argument("first", metavar="A.h5", help="a results file")
    compare.add_argument("second", metavar="B.h5", help="a results file of the same geometry")
    compare.add_argument("--plot", metavar="FILE.png",
                         help="also plot both differences against time (log scale)")

    plot = commands.add_parser(
        "plot", help="membrane snapshots and histories of one or more runs",
        description="Write FILE_snapshots.png (the membranes at the chosen times, every run "
        "overlaid, equal axis scaling) and FILE_history.png (volume, pressure level, "
        "coupling iterations and dt against time) for the first run's name FILE.",
    )
    plot.add_argument("files", nargs="+", metavar="FILE.h5", help="results files")
    plot.add_argument("--times", nargs="+", type=float, metavar="T",
                      help="snapshot times (default: 6 from t = 0 to the end)")
    plot.add_argument("--out", metavar="DIR", default=".",
                      help="directory for the figures, made if missing (default: the "
                      "current one)")
    plot.add_argument("--animate", action="store_true",
                      help="also write FILE_membrane.gif: the membranes from t = 0 to the end")
    plot.add_argument("--frames", type=int, default=100, metavar="N",
                      help="frames of the animation (default 100)")
    plot.add_argument("--flow", action="store_true",
                      help="also write FILE_flow.png: velocity (streamlines) and pressure "
                      "(colour) inside the enclosure at the recorded steps nearest to the "
                      "times (one results file only; not for the uniform fluid)")

    _study_parser(commands)

    node = commands.add_parser(
        "node", help="run one node by hand (e.g. on another machine)",
        description="Serve one component over zenoh for the coordinator of run ID.",
    )
    node.add_argument("component", choices=("structure", "fluid"))
    node.add_argument("--run-id", required=True, metavar="ID", help="the coordinator's run id")
    node.add_argument(
        "--connect", action="append", default=[], metavar="ENDPOINT",
        help="zenoh endpoint to connect to, e.g. tcp/10.0.0.2:7447 (repeatable)",
    )
    node.add_argument(
        "--listen", action="append", default=[], metavar="ENDPOINT",
        help="zenoh endpoint to listen on (repeatable)",
    )

    commands.add_parser("scenes", help="list the shipped scenes")
    commands.add_parser("fluids", help="list the fluid models, plugins included")
    return parser


def _study_parser(commands) -> None:
    study = commands.add_parser(
        "study", help="sweeps of runs: accuracy against cost, the paper's experiments",
        description="Run a set of independent runs (in parallel on the local cores, or as "
        "tasks of a Dask distributed cluster) and write their files, figures and a report.",
    )
    kinds = study.add_subparsers(dest="study", required=True, metavar="STUDY")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="SECTION.KEY=VALUE", help="override a key of every run "
                        "(repeatable)")
    common.add_argument("--workers", type=int, metavar="N",
                        help="local worker processes (default: the cores; 1: one run after "
                        "the other in this process)")
    common.add_argument("--scheduler", metavar="tcp://HOST:PORT",
                        help="run each case as a task of this Dask distributed scheduler")
    accuracy = kinds.add_parser(
        "accuracy", parents=[common], help="errors against a reference and wall times",
        description="Vary each given setting alone around the scene; measure every run "
        "against a reference (the run with every setting at its finest, or --reference) in "
        "the L2(S)/m(S) measure, the largest curve distance and the pressure level; write "
        "accuracy.md, accuracy.csv and accuracy_front.png (error against wall time).",
    )
    accuracy.add_argument("scene", nargs="?", metavar="SCENE",
                          help="a scene file or shipped scene (default: the paper's case)")
    accuracy.add_argument("--elements", nargs="+", type=int, default=[], metavar="N",
                          help="structure elements (the inlet panels grow with them)")
    accuracy.add_argument("--interface-points", nargs="+", type=int, default=[],
                          metavar="K", help="interface points per element")
    accuracy.add_argument("--dt", nargs="+", type=float, default=[], metavar="DT",
                          help="time steps")
    accuracy.add_argument("--tolerance", nargs="+", type=float, default=[], metavar="TOL",
                          help="coupling tolerances")
    accuracy.add_argument("--fluid", nargs="+", default=[], metavar="NAME",
                          help="fluid models, each swept with its own reference")
    accuracy.add_argument("--reference", metavar="FILE",
                          help="the reference: a results file (.h5) or a stored sample "
                          "(.npz of bench/convergence.py)")
    accuracy.add_argument("--at", nargs="+", type=float, metavar="T",
                          help="comparison times (default: 8 step times up to t_end)")
    accuracy.add_argument("--out", metavar="DIR", default="study-accuracy",
                          help="directory for the runs and the report (default "
                          "study-accuracy)")
    paper = kinds.add_parser(
        "paper", parents=[common], help="the paper's experiments, figures and a report",
        description="Run the paper's model comparisons (string vs Kirchhoff-Love under "
        "Stokes; Stokes, potential flow and uniform pressure; w = 20) and write the "
        "figures and report.md with the measured numbers.",
    )
    paper.add_argument("--out", metavar="DIR", default="study-paper",
                       help="directory for the runs, figures and report (default study-paper)")
    paper.add_argument("--parts", nargs="+", type=int, default=[1, 2, 3], choices=(1, 2, 3),
                       help="which experiments (default all three)")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``inflatables`` console script; returns the exit code."""
    args = _parser().parse_args(argv)
    handlers = {
        "run": _run,
        "info": _info,
        "compare": _compare,
        "plot": _plot,
        "study": _study,
        "node": _node,
        "scenes": _scenes,
        "fluids": _fluids,
    }
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = ({s: signal.signal(s, handler) for s, handler in
                 ((signal.SIGTERM, _terminate), (signal.SIGINT, _interrupt))}
                if in_main_thread else {})
    _signalled.clear()
    try:
        return handlers[args.command](args)
    except Terminated:
        print("inflatables: terminated (SIGTERM)", file=sys.stderr)
        return EXIT_TERMINATED
    except CommandError as error:
        if args.traceback:
            raise
        print(f"inflatables: error: {error}", file=sys.stderr)
        return error.exit_code
    except KeyboardInterrupt:
        print("inflatables: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # the reader of our output went away (`inflatables info F | head`): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILED
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


COMPILED_MODULES = ("structure_node.kernels", "fluid_node.stokes_kernel",
                    "fluid_node.polygon_kernel", "fluid_node.dense_kernel")
"""The modules of numba kernels a run of the paper's case uses (docs/design.md#performance);
the potential model's ``fluid_node.laplace_kernel`` compiles in its first run (about 1 s)."""


def kernels_cached() -> bool:
    """Whether numba's cache holds kernels of every module of ``COMPILED_MODULES``: its
    index files (``<module>.<kernel>-<line>.pyXY.nbi``) next to the module, in
    ``__pycache__``. A heuristic for the first-run message only: a cache elsewhere
    (``NUMBA_CACHE_DIR``) reads as missing, a stale one (changed sources) as present."""
    import importlib.util

    for module in COMPILED_MODULES:
        source = Path(importlib.util.find_spec(module).origin)
        if not any((source.parent / "__pycache__").glob(f"{source.stem}.*.nbi")):
            return False
    return True


def _run(args: argparse.Namespace) -> int:
    from coordinator.progress import ProgressBar
    from coordinator.results import ResultWriter
    from coordinator.scene import load_scene
    from inflatables.wire.codec import NodeTimeout

    checkpoint = None
    nodes = None
    try:
        if args.resume is not None:
            scene, checkpoint = _resumed(args)
            out = Path(args.resume)
            nodes = _node_options(args, scene)  # before the file is touched
            writer = _resume_writer(out, scene, checkpoint)
        else:
            try:
                scene = load_scene(args.scene, args.overrides)
            except ValueError as error:
                raise CommandError(str(error), EXIT_BAD_INPUT) from error
            nodes = _node_options(args, scene)
            out = _results_path(args, scene)
            if out.exists() and not args.overwrite:
                raise CommandError(
                    f"results file {str(out)!r} exists; pass --overwrite to replace it or "
                    "--out to write another file",
                    EXIT_BAD_INPUT,
                )
            try:
                writer = ResultWriter(out, scene)
            except (OSError, ValueError) as error:
                raise CommandError(f"cannot write results file {str(out)!r}: {error}",
                                   EXIT_BAD_INPUT) from error
        show_bar = not args.quiet and sys.stderr.isatty()  # the stream the bar draws on
        if not args.quiet and not kernels_cached():
            print("inflatables: first run after an installation: the components compile their "
                  "numba kernels (about 20 s, once)", file=sys.stderr)
        try:
            with ProgressBar(scene["run"]["t_end"], enabled=show_bar) as progress:
                summary = run_components(scene, args.in_process, writer, progress, nodes,
                                         checkpoint)
        except KeyboardInterrupt as interrupt:
            writer.fail(str(interrupt) or "interrupted")  # "terminated" for SIGTERM
            print(f"inflatables: the results so far are in {out} (status failed); continue "
                  f"with: inflatables run --resume {shlex.quote(str(out))}", file=sys.stderr)
            raise
        except Exception as error:
            writer.fail(f"{type(error).__name__}: {error}")
            if args.traceback:
                raise
            if _interrupted(error):
                # Ctrl-C, then a clean-up error (e.g. a node that went away meanwhile)
                raise KeyboardInterrupt from error
            # a node's failure carries its output tail on further lines: one line here,
            # the whole text with --traceback
            first, *more = str(error).splitlines() or [""]
            raise CommandError(
                f"run aborted: {type(error).__name__}: {first}"
                + (" [...; --traceback shows all]" if more else "")
                + (_CALL_TIMEOUT_HINT if isinstance(error, NodeTimeout) else "")
                + f" (partial results in {out})",
                EXIT_FAILED,
            ) from error
        writer.close(summary)
        _print_summary(summary, out)
        return EXIT_OK if summary.status == "ok" else EXIT_FAILED
    finally:
        # The run id's claim (three-process runs) is the launcher's once the run starts,
        # and it releases it; this releases it when the run never got there (a results
        # file that exists or cannot be written, an error before the launch), instead of
        # leaving it to the garbage collector.
        claim = (nodes or {}).get("claim")
        if claim is not None:
            claim.release()


def _not_applying(options: Sequence[str]) -> str:
    """``"--out does not apply"``, ``"--set, --out do not apply"``."""
    return f"{', '.join(options)} {'does' if len(options) == 1 else 'do'} not apply"


def _resumed(args: argparse.Namespace) -> tuple[Any, dict | None]:
    """For ``run --resume FILE``: the scene stored in FILE and its last checkpoint (None:
    no checkpoint, the run starts again from t = 0 in the same file); the file is not
    changed here. One-line errors for a finished run, a file that a live run still
    writes, or options that do not apply."""
    from time import time

    from coordinator.results import DAMAGED_AFTER, read_results
    from coordinator.scene import load_scene

    given = [option for option, value in (("SCENE", args.scene), ("--set", args.overrides),
                                          ("--out", args.out), ("--overwrite", args.overwrite))
             if value]
    if given:
        raise CommandError(f"--resume continues the run stored in {args.resume}: "
                           f"{_not_applying(given)}", EXIT_BAD_INPUT)
    try:
        results = read_results(args.resume)
        scene = load_scene(results.scene)
    except ValueError as error:
        raise CommandError(str(error), EXIT_BAD_INPUT) from error
    if results.status == "ok":
        raise CommandError(f"{args.resume}: the run finished (status ok); nothing to resume",
                           EXIT_BAD_INPUT)
    quiet = time() - Path(args.resume).stat().st_mtime
    if results.status == "running" and quiet < DAMAGED_AFTER:
        raise CommandError(f"{args.resume}: a run is still writing it (changed {quiet:.1f} s "
                           "ago); stop that run first", EXIT_BAD_INPUT)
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


def _resume_writer(path: Path, scene: Any, checkpoint: dict | None) -> Any:
    """The writer of a resumed run: FILE reopened and cut back to ``checkpoint`` (a new
    file in its place when there is none)."""
    from coordinator.results import ResultWriter

    try:
        if checkpoint is None:
            return ResultWriter(path, scene)
        writer = ResultWriter.reopen(path)
    except (OSError, ValueError) as error:
        raise CommandError(str(error), EXIT_BAD_INPUT) from error
    writer.rewind(checkpoint["step"])
    return writer


def _results_path(args: argparse.Namespace, scene: Any) -> Path:
    """The results file of ``run``: ``--out`` or the scene's run.output, checked before any
    work (not empty, not a directory, not the scene file itself, even with --overwrite)."""
    if args.out is not None and not args.out.strip():
        raise CommandError("--out: empty file name", EXIT_BAD_INPUT)
    out = Path(args.out if args.out else scene["run"]["output"])
    if out.is_dir():
        raise CommandError(f"--out {str(out)!r} is a directory; give a file name such as "
                           f"{str(out / 'run.h5')!r}", EXIT_BAD_INPUT)
    if scene.path is not None and out.exists() and out.resolve() == scene.path.resolve():
        raise CommandError(f"--out {str(out)!r} is the scene file itself", EXIT_BAD_INPUT)
    return out


def _interrupted(error: BaseException) -> bool:
    """Whether ``error`` was raised while handling a KeyboardInterrupt."""
    while error is not None:
        if isinstance(error, KeyboardInterrupt):
            return True
        error = error.__context__
    return False


def _node_options(args: argparse.Namespace, scene: Any) -> dict[str, Any]:
    """The launcher's options from ``run``'s node options, checked against the scene."""
    from coordinator import launcher

    given = [f"--{name}" for name, value in (
        ("listen", args.listen), ("run-id", args.run_id), ("external", args.external),
        ("call-timeout", args.call_timeout is not None),
    ) if value]
    if args.in_process and given:
        raise CommandError(
            f"--in-process runs no nodes: {_not_applying(given)}", EXIT_BAD_INPUT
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
            launcher.socket_path(run_id)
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
        claim = launcher.claim_run(run_id or launcher.new_run_id())
    except launcher.RunIdInUse as error:
        raise CommandError(f"--run-id {run_id}: {error}", EXIT_BAD_INPUT) from error
    from inflatables.wire.session import check_listen

    for endpoint in args.listen:
        try:
            check_listen([endpoint])
        except ValueError as error:
            claim.release()
            raise CommandError(f"--listen {endpoint}: {error}", EXIT_BAD_INPUT) from error
    return {**options, "run_id": claim.run_id, "claim": claim}


def run_components(
    scene: Any, in_process: bool, writer: Any, progress: Any, nodes: dict | None = None,
    resume: dict | None = None,
) -> Any:
    """Build the components (in-process or as zenoh nodes) and run the time loop.

    ``nodes``: the launcher's options from :func:`_node_options` (default: local nodes
    only, a fresh run id). ``resume``: the checkpoint to continue from (``run_coupled``).
    At every committed step the interrupt of a signal whose exception was dropped is
    raised (:func:`_raise_if_signalled`), then ``progress`` (if any) is called.

    The BLAS of this process runs on one thread during the run, as in the nodes
    (docs/design.md#linear-algebra-and-threads): the small dense solves are faster so, and
    the coordinator's own numerics (the IQN-ILS least squares) and, in-process, the
    components' give the same round-off either way, so in-process and three-process results
    are bit-identical.
    """
    from threadpoolctl import threadpool_limits

    progress = _checked_progress(progress)
    uniform = scene["fluid"]["model"] == "uniform"
    if in_process:
        from coordinator.timeloop import run_coupled
        from fluid_node.component import FluidComponent
        from structure_node.component import StructureComponent

        fluid = None if uniform else FluidComponent()
        with threadpool_limits(1):
            return run_coupled(scene, StructureComponent(), fluid, recorder=writer,
                               progress=progress, resume=resume)
    from coordinator.launcher import launch_nodes, new_run_id

    options = dict(nodes or {})
    components = options.pop("components", ["structure"] if uniform else ["structure", "fluid"])
    run_id = options.pop("run_id", None) or new_run_id()
    # The time loop (and through its coupling scipy, 0.3 s) is imported while the nodes
    # start, not before the coordinator has started them.
    with launch_nodes(run_id, components, meanwhile=_import_time_loop,
                      **options) as started, threadpool_limits(1):
        from coordinator.timeloop import run_coupled

        return run_coupled(scene, started["structure"], None if uniform else started["fluid"],
                           recorder=writer, progress=progress, resume=resume,
                           restart=started.restart)


def _import_time_loop() -> None:
    """Import :mod:`coordinator.timeloop` (the launcher's ``meanwhile`` of a run)."""
    import coordinator.timeloop  # noqa: F401


def _print_summary(summary: Any, out: Path) -> None:
    """The end-of-run lines: what ran, where the results are, how to look at them."""
    line = (
        f"{summary.status}: {summary.steps} steps ({summary.rejected_steps} rejected) "
        f"to t = {summary.final_time:.6g}, {summary.mean_coupling_iterations:.2f} "
        f"coupling iterations per step, wall time {summary.wall_time:.3g} s"
    )
    if summary.peak_memory:
        from coordinator.results import memory_listing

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


def _info(args: argparse.Namespace) -> int:
    from coordinator.results import describe, read_results

    try:
        results = read_results(args.file)
    except ValueError as error:
        raise CommandError(str(error), EXIT_BAD_INPUT) from error
    print(describe(results))
    return EXIT_OK


MESH_KEYS = ("elements", "grading", "hinge_refinement", "nodes_at_joins")
"""Geometry keys that change the mesh, not the shape: runs differing only in them compare."""


def _compare(args: argparse.Namespace) -> int:
    import numpy as np

    from coordinator.compare import compare_runs, trajectory
    from coordinator.results import read_results

    runs = []
    for path in (args.first, args.second):
        try:
            results = read_results(path)
            runs.append((results, trajectory(results)))
        except ValueError as error:
            raise CommandError(str(error), EXIT_BAD_INPUT) from error
    shapes = [{key: value for key, value in results.scene.get("geometry", {}).items()
               if key not in MESH_KEYS} for results, _ in runs]
    if shapes[0] != shapes[1]:
        raise CommandError(f"{args.first} and {args.second} are not the same geometry "
                           f"({shapes[0]} and {shapes[1]})", EXIT_BAD_INPUT)
    try:
        comparison = compare_runs(runs[0][1], runs[1][1])
    except ValueError as error:
        raise CommandError(str(error), EXIT_BAD_INPUT) from error
    print(f"compare {args.first} (A) with {args.second} (B): {comparison.mapping}")
    print(f"times: {len(comparison.times)} of A's steps, t = {comparison.times[0]:.6g} .. "
          f"{comparison.times[-1]:.6g}")
    for name, times, values in (
        ("L2(S)/m(S)", comparison.times, comparison.l2),
        ("distance", comparison.distance_times, comparison.distance),
    ):
        k = int(np.argmax(values))
        print(f"{name + ':':<12}max {values[k]:.3e} at t = {times[k]:.6g}, "
              f"final {values[-1]:.3e}")
    pressure = comparison.pressure[np.isfinite(comparison.pressure)]
    if len(pressure):
        print(f"{'pressure:':<12}max |lambda_A - lambda_B| {pressure.max():.3e}, "
              f"final {pressure[-1]:.3e}")
    if args.plot:
        _plot_comparison(comparison, args, Path(args.plot))
        print(f"plot: {args.plot}")
    return EXIT_OK


def _plot_comparison(comparison, args: argparse.Namespace, path: Path) -> None:
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axis = plt.subplots(figsize=(8, 4.5))
    floor = np.finfo(float).tiny  # a zero difference on a log scale
    axis.semilogy(comparison.times, np.maximum(comparison.l2, floor), label="L2(S) / m(S)")
    axis.semilogy(comparison.distance_times, np.maximum(comparison.distance, floor),
                  label="largest distance between the curves")
    axis.set_xlabel("t")
    axis.set_ylabel("difference")
    import textwrap

    axis.set_title(f"{Path(args.first).name} (A) vs {Path(args.second).name} (B)\n"
                   + "\n".join(textwrap.wrap(comparison.mapping, 90)), fontsize=9)
    axis.grid(True, which="both", alpha=0.3)
    axis.legend()
    figure.tight_layout()
    try:
        figure.savefig(path, dpi=110)
    except OSError as error:
        raise CommandError(f"cannot write the plot {str(path)!r}: {error}",
                           EXIT_BAD_INPUT) from error
    finally:
        plt.close(figure)


def _plot(args: argparse.Namespace) -> int:
    from coordinator import plots
    from coordinator.results import read_results

    try:
        runs = [read_results(path) for path in args.files]
    except ValueError as error:
        raise CommandError(str(error), EXIT_BAD_INPUT) from error
    empty = [path for path, run in zip(args.files, runs, strict=True) if not run.n_steps]
    if empty:
        raise CommandError(f"{empty[0]} has no committed step to plot", EXIT_BAD_INPUT)
    if args.frames < 2:
        raise CommandError(f"--frames {args.frames}: expected at least 2", EXIT_BAD_INPUT)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CommandError(f"--out {args.out!r} exists and is not a directory", EXIT_BAD_INPUT)
    try:
        out.mkdir(parents=True, exist_ok=True)  # as `study --out`
    except OSError as error:
        raise CommandError(f"--out {args.out!r}: cannot make the directory ({error.strerror})",
                           EXIT_BAD_INPUT) from error
    labels = [Path(path).stem for path in args.files]
    times = args.times or plots.default_times(runs)
    stem = out / labels[0]
    if args.flow:
        _check_flow(args, runs, times)
    try:
        if args.flow:
            rows = plots.flow(runs[0], times, Path(f"{stem}_flow.png"))
        plots.snapshots(runs, labels, times, Path(f"{stem}_snapshots.png"))
        plots.histories(runs, labels, Path(f"{stem}_history.png"))
        if args.animate:
            plots.animation(runs, labels, Path(f"{stem}_membrane.gif"), frames=args.frames)
    except ValueError as error:  # a time outside a run, a run without dofs
        raise CommandError(str(error), EXIT_BAD_INPUT) from error
    except OSError as error:
        raise CommandError(f"cannot write the figures in {str(out)!r}: {error}",
                           EXIT_BAD_INPUT) from error
    print(f"snapshots: {stem}_snapshots.png (t = {', '.join(f'{t:.4g}' for t in times)})")
    print(f"history:   {stem}_history.png")
    if args.animate:
        print(f"animation: {stem}_membrane.gif")
    if args.flow:
        seconds = sum(row["seconds"] for row in rows)
        steps = ", ".join(f"{row['step']} (t = {row['time']:.5g})" for row in rows)
        print(f"flow:      {stem}_flow.png (steps {steps}; evaluated in {seconds:.1f} s)")
    return EXIT_OK


def _study(args: argparse.Namespace) -> int:
    if args.workers is not None and args.workers < 1:
        raise CommandError(f"--workers {args.workers}: expected at least 1", EXIT_BAD_INPUT)
    if args.workers is not None and args.scheduler:
        raise CommandError("--workers and --scheduler exclude each other (the cluster "
                           "decides how many runs go at once)", EXIT_BAD_INPUT)
    if args.scheduler and not args.scheduler.startswith(("tcp://", "tls://", "inproc://")):
        raise CommandError(f"--scheduler {args.scheduler!r}: expected a Dask scheduler "
                           "address such as tcp://HOST:8786", EXIT_BAD_INPUT)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CommandError(f"--out {args.out!r} exists and is not a directory", EXIT_BAD_INPUT)
    try:
        if args.study == "accuracy":
            from coordinator.study import accuracy_study

            sweeps = {"elements": args.elements, "interface_points": args.interface_points,
                      "dt": args.dt, "tolerance": args.tolerance}
            accuracy_study(args.scene, sweeps, out, args.fluid, args.overrides,
                           args.reference, args.at, args.scheduler, args.workers)
            report = out / "accuracy.md"
        else:
            from coordinator.paper import paper_study

            report = paper_study(out, args.parts, args.overrides, args.scheduler, args.workers)
    except (ValueError, FileNotFoundError) as error:
        raise CommandError(str(error), EXIT_BAD_INPUT) from error
    except RuntimeError as error:
        raise CommandError(str(error), EXIT_FAILED) from error
    print(f"report: {report}")
    return EXIT_OK


def _check_flow(args: argparse.Namespace, runs: list, times: Sequence[float]) -> None:
    """One-line errors for --flow before any figure is written: one file only, a fluid
    with a flow field, the fields it needs, times inside the run."""
    from coordinator.flow import FlowRun

    if len(runs) != 1:
        raise CommandError(f"--flow draws one run: got {len(runs)} results files "
                           f"({', '.join(args.files)})", EXIT_BAD_INPUT)
    try:
        source = FlowRun(runs[0])
        for t in times:
            source.nearest_step(t)
    except ValueError as error:
        raise CommandError(f"--flow: {error}", EXIT_BAD_INPUT) from error


def _node(args: argparse.Namespace) -> int:
    if args.component == "structure":
        from structure_node.node import main as node_main
    else:
        from fluid_node.node import main as node_main
    argv = ["--run-id", args.run_id]
    for endpoint in args.connect:
        argv += ["--connect", endpoint]
    for endpoint in args.listen:
        argv += ["--listen", endpoint]
    return int(node_main(argv) or 0)


def _scenes(args: argparse.Namespace) -> int:
    from coordinator.scene import shipped_scenes

    scenes = shipped_scenes()
    width = max(map(len, scenes), default=0)
    for name, description in scenes.items():
        print(f"{name:<{width}}  {description}")
    return EXIT_OK


def _fluids(args: argparse.Namespace) -> int:
    from fluid_node import available_models, settings_of

    names = available_models()
    width = max(map(len, names), default=0)
    for name in names:
        try:
            settings = settings_of(name)
        except Exception as error:  # a broken plugin is listed, not fatal to the listing
            print(f"{name:<{width}}  (cannot be loaded: {error})")
            continue
        keys = ", ".join(_setting_text(key, setting) for key, setting in settings.items())
        print(f"{name:<{width}}  {keys or '(no settings)'}")
    return EXIT_OK


def _setting_text(key: str, setting) -> str:
    """``key=default``, with the accepted range when it is short (``viscosity=0.005 (> 0)``)."""
    text = f"{key}={setting.default!r}"
    bounded = setting.low is not None or setting.high is not None or setting.choices
    if bounded and len(setting.accepted) <= 24:
        text += f" ({setting.accepted})"
    return text


if __name__ == "__main__":
    sys.exit(main())

"""The ``inflatables`` command: run scenes, run a node by hand, list scenes and fluids.

Subcommands::

    inflatables run [SCENE] [--out FILE] [--set section.key=value ...] [--in-process]
                    [--overwrite] [--quiet]
                    [--listen EP ...] [--run-id ID] [--external COMPONENT ...]
                    [--node-timeout SECONDS]
    inflatables run --resume FILE.h5 [--set run.t_end=T] [--in-process] [--quiet]
                    [node options]
    inflatables info FILE
    inflatables compare A.h5 B.h5 [--plot FILE.png]
    inflatables plot FILE.h5 [MORE.h5 ...] [--times T ...] [--out DIR] [--animate] [--flow]
    inflatables study accuracy [SCENE] [--elements N ...] [--interface-points K ...]
                    [--dt DT ...] [--tolerance TOL ...] [--fluid NAME ...] [--out DIR]
                    [--reference FILE] [--workers N | --scheduler tcp://HOST:PORT]
    inflatables study paper [--out DIR] [--workers N | --scheduler tcp://HOST:PORT]
    inflatables node structure|fluid --run-id ID [--connect EP] [--listen EP]
    inflatables export FILE.h5 --format vtk|csv [--out DIR] [--overwrite]
    inflatables scenes [--keys | --show NAME]
    inflatables fluids
    inflatables --version

Exit codes: 0 success; 1 the run failed (its results file is still written, with
``status = "failed"``) or a node failed; 2 bad input (scene, override, output file,
command line); 130 interrupted (Ctrl-C); 143 terminated (SIGTERM). Both close the results
file with status failed and say how to continue (``run --resume FILE``). Errors are one
line on standard error, without a traceback (``--traceback``, anywhere on the line, shows
it).

An existing results file is never replaced silently: ``run`` refuses to start when the
output exists unless ``--overwrite`` is given.

The command line is this module's, the bodies of the commands are the wings': ``run`` in
``coordinator.run.command`` (and ``--resume`` in ``coordinator.run.resume``), ``info``,
``compare`` and ``plot`` in ``coordinator.analysis.commands``, ``study`` in
``coordinator.studies``.

Nodes on another machine: ``inflatables run --listen tcp/0.0.0.0:7447 --external fluid``
starts only the structure node here, prints the command that starts the fluid node
(``inflatables node fluid --run-id ID --connect tcp/thishost:7447``) and waits up to
``--node-timeout`` seconds for it (``--run-id`` fixes the id, so the command can be
prepared in advance).
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

from coordinator.exits import (
    EXIT_BAD_INPUT,
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    EXIT_TERMINATED,
    CommandError,
)
from coordinator.run import signals
from inflatables import __version__
from inflatables.wire import DEFAULT_CALL_TIMEOUT

__all__ = ["DEFAULT_NODE_TIMEOUT", "EXIT_BAD_INPUT", "EXIT_FAILED", "EXIT_INTERRUPTED",
           "EXIT_OK", "EXIT_TERMINATED", "main"]

DEFAULT_NODE_TIMEOUT = 120.0
"""Seconds ``run`` waits for the nodes' liveliness (an external node is started by hand)."""


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="inflatables",
        description="FE/BE co-simulation of inflatables: Hermite FE membrane, "
        "boundary-element fluid, coupled over Eclipse Zenoh.",
    )
    parser.add_argument(
        "--traceback", action="store_true",
        help="show the Python traceback of an error (accepted anywhere on the line)"
    )
    parser.add_argument("--version", action="version", version=f"inflatables {__version__}")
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
    run.add_argument("--quiet", action="store_true",
                     help="no progress bar (nor, into a non-terminal, the line every 10 s)")
    run.add_argument(
        "--resume", metavar="FILE.h5",
        help="continue an interrupted or failed run from the last checkpoint in its results "
        "file, with the scene stored in it (no SCENE, --out or --overwrite); with "
        "--set run.t_end=T (the only key it takes) extend a run, finished or not, to T",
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

    export = commands.add_parser(
        "export", help="a results file as a ParaView time series or a CSV table",
        description="Write the run's recorded steps for other tools: --format vtk a "
        "ParaView time series (FILE.pvd over one .vtu polyline per step: the Hermite curve "
        "sampled at the interface points and 8 points per element, with velocity, traction "
        "and the pressure level lambda and time as field data); --format csv FILE_steps.csv "
        "(every per-step history, the header naming units).",
    )
    export.add_argument("file", metavar="FILE.h5", help="a results file")
    export.add_argument("--format", required=True, choices=("vtk", "csv"),
                        help="vtk (ParaView .pvd + .vtu) or csv")
    export.add_argument("--out", metavar="DIR",
                        help="directory for the files (default: FILE-FORMAT in the current "
                        "directory); an existing one needs --overwrite")
    export.add_argument("--overwrite", action="store_true",
                        help="write into an existing --out directory")

    _study_parser(commands)

    node = commands.add_parser(
        "node", help="run one node by hand (e.g. on another machine)",
        description="Serve one component over zenoh for the coordinator of run ID.",
    )
    components = node.add_subparsers(dest="component", required=True, metavar="COMPONENT")
    for component in ("structure", "fluid"):
        served = components.add_parser(
            component, help=f"serve the {component} component",
            description=f"Serve the {component} component over zenoh for the coordinator "
            "of run ID (its --run-id, printed by `inflatables run --external`).")
        served.add_argument("--run-id", required=True, metavar="ID",
                            help="the coordinator's run id")
        served.add_argument(
            "--connect", action="append", default=[], metavar="ENDPOINT",
            help="zenoh endpoint to connect to, e.g. tcp/10.0.0.2:7447 (repeatable)",
        )
        served.add_argument(
            "--listen", action="append", default=[], metavar="ENDPOINT",
            help="zenoh endpoint to listen on (repeatable)",
        )
        served.set_defaults(node_parser=served)

    scenes = commands.add_parser("scenes", help="list the shipped scenes")
    listing = scenes.add_mutually_exclusive_group()
    listing.add_argument("--keys", action="store_true",
                         help="instead, every scene key with its default, accepted values and "
                         "meaning (markdown tables)")
    listing.add_argument("--show", metavar="NAME",
                         help="instead, the complete effective scene NAME (a shipped scene or "
                         "a scene file): every key with its value, defaults included, as TOML "
                         "to start a scene file of one's own")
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
    common.add_argument("--overwrite", action="store_true",
                        help="replace finished runs of other scenes in DIR/runs (e.g. of "
                        "the study with another --set)")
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
    argv = list(sys.argv[1:] if argv is None else argv)
    # --traceback is global, accepted anywhere on the line (before or after the command),
    # up to a "--" that ends the options
    options = argv[:argv.index("--")] if "--" in argv else argv
    traceback = "--traceback" in options
    argv = [item for item in options if item != "--traceback"] + argv[len(options):]
    args = _parser().parse_args(argv)
    args.traceback = traceback
    handlers = {
        "run": _run,
        "info": _info,
        "compare": _compare,
        "plot": _plot,
        "export": _export,
        "study": _study,
        "node": _node,
        "scenes": _scenes,
        "fluids": _fluids,
    }
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signals.install_handlers() if in_main_thread else {}
    signals.forget_signals()
    try:
        return handlers[args.command](args)
    except signals.Terminated:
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
        signals.restore_handlers(previous)


def _run(args: argparse.Namespace) -> int:
    from coordinator.run.command import run_command

    return run_command(args)


def _info(args: argparse.Namespace) -> int:
    from coordinator.analysis.commands import info_command

    return info_command(args)


def _compare(args: argparse.Namespace) -> int:
    from coordinator.analysis.commands import compare_command

    return compare_command(args)


def _plot(args: argparse.Namespace) -> int:
    from coordinator.analysis.commands import plot_command

    return plot_command(args)


def _export(args: argparse.Namespace) -> int:
    from coordinator.analysis.commands import export_command

    return export_command(args)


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
    if args.scheduler:
        _check_scheduler(args.scheduler)
    try:
        if args.study == "accuracy":
            from coordinator.studies.accuracy import accuracy_study

            sweeps = {"elements": args.elements, "interface_points": args.interface_points,
                      "dt": args.dt, "tolerance": args.tolerance}
            accuracy_study(args.scene, sweeps, out, args.fluid, args.overrides,
                           args.reference, args.at, args.scheduler, args.workers,
                           overwrite=args.overwrite)
            report = out / "accuracy.md"
        else:
            from coordinator.studies.paper import paper_study

            report = paper_study(out, args.parts, args.overrides, args.scheduler, args.workers,
                                 overwrite=args.overwrite)
    except (ValueError, FileNotFoundError) as error:
        raise CommandError(str(error), EXIT_BAD_INPUT) from error
    except RuntimeError as error:
        raise CommandError(str(error), EXIT_FAILED) from error
    print(f"report: {report}")
    return EXIT_OK


SCHEDULER_TIMEOUT = 5.0
"""Seconds ``study --scheduler`` waits for the scheduler's port to answer before any run."""


def _check_scheduler(address: str) -> None:
    """Fail fast, in one line, when the TCP port of a ``tcp://`` or ``tls://`` scheduler
    address does not answer (Dask's own client would wait 30 s and raise a traceback)."""
    import socket
    from urllib.parse import urlsplit

    if address.startswith("inproc://"):
        return
    try:
        parts = urlsplit(address)
        host, port = parts.hostname, parts.port
    except ValueError as error:
        raise CommandError(f"--scheduler {address!r}: {error}", EXIT_BAD_INPUT) from error
    if not host or port is None:
        raise CommandError(f"--scheduler {address!r}: expected tcp://HOST:PORT",
                           EXIT_BAD_INPUT)
    try:
        socket.create_connection((host, port), timeout=SCHEDULER_TIMEOUT).close()
    except OSError as error:
        reason = error.strerror or type(error).__name__
        raise CommandError(f"--scheduler {address}: no Dask scheduler answers there "
                           f"({reason}); start one with `dask scheduler` or check the "
                           "address", EXIT_BAD_INPUT) from error


def _node(args: argparse.Namespace) -> int:
    from inflatables.wire.keys import check_name

    try:
        check_name("--run-id", args.run_id)
    except ValueError as error:
        args.node_parser.error(str(error))
    if not args.connect and not args.listen:
        args.node_parser.error(
            "give --connect ENDPOINT (the coordinator's, e.g. tcp/HOST:7447) or --listen "
            "ENDPOINT: with neither, nothing can reach this node")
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
    if args.show:
        from coordinator.run.scene import load_scene

        try:
            scene = load_scene(args.show)
        except ValueError as error:
            raise CommandError(str(error), EXIT_BAD_INPUT) from error
        print(f"# the scene {args.show}, every key with its value (defaults included); "
              "`inflatables run FILE` runs a copy\n")
        print(scene.text, end="")
    elif args.keys:
        from coordinator.run.scene import keys_table

        print(keys_table(), end="")
    else:
        from coordinator.run.listings import scenes_listing

        print(scenes_listing(), end="")
    return EXIT_OK


def _fluids(args: argparse.Namespace) -> int:
    from coordinator.run.listings import fluids_listing

    print(fluids_listing(), end="")
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())

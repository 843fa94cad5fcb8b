"""The composition root of a run: the components built, in process or as zenoh nodes, and
the time loop run with them (``run_components``; the CLI's ``run`` and the studies call it).
"""

from __future__ import annotations

from typing import Any

from . import claims
from .signals import checked_progress

__all__ = ["run_components"]


def run_components(
    scene: Any, in_process: bool, writer: Any, progress: Any, nodes: dict | None = None,
    resume: dict | None = None,
) -> Any:
    """Build the components (in-process or as zenoh nodes) and run the time loop.

    ``nodes``: the launcher's options (``coordinator.run.command.node_options``; default:
    local nodes only, a fresh run id). ``resume``: the checkpoint to continue from
    (``run_coupled``). At every committed step the interrupt of a signal whose exception
    was dropped is raised (``coordinator.run.signals.raise_if_signalled``), then
    ``progress`` (if any) is called. Returns the ``RunSummary``.

    The BLAS of this process runs on one thread during the run, as in the nodes
    (docs/design.md#linear-algebra-and-threads): the small dense solves are faster so, and
    the coordinator's own numerics (the IQN-ILS least squares) and, in-process, the
    components' give the same round-off either way, so in-process and three-process results
    are bit-identical.
    """
    from threadpoolctl import threadpool_limits

    progress = checked_progress(progress)
    uniform = scene["fluid"]["model"] == "uniform"
    if in_process:
        from fluid_node.component import FluidComponent
        from structure_node.component import StructureComponent

        from .timeloop import run_coupled

        fluid = None if uniform else FluidComponent()
        with threadpool_limits(1):
            return run_coupled(scene, StructureComponent(), fluid, recorder=writer,
                               progress=progress, resume=resume)
    from .launcher import launch_nodes

    options = dict(nodes or {})
    components = options.pop("components", ["structure"] if uniform else ["structure", "fluid"])
    run_id = options.pop("run_id", None) or claims.new_run_id()
    # The time loop (and through it scipy, 0.3 s) is imported while the nodes start, not
    # before the coordinator has started them.
    # a node killed before it comes alive is started again by the launcher, within the
    # run's budget of restarts; the time loop records those and counts them in
    with launch_nodes(run_id, components, meanwhile=_import_time_loop,
                      start_restarts=scene["run"]["max_restarts"],
                      **options) as started, threadpool_limits(1):
        from .timeloop import run_coupled

        return run_coupled(scene, started["structure"], None if uniform else started["fluid"],
                           recorder=writer, progress=progress, resume=resume,
                           restart=started.restart, restarted=started.restarts)


def _import_time_loop() -> None:
    """Import the time loop, and with it scipy (0.3 s): the launcher's ``meanwhile``."""
    from . import timeloop  # noqa: F401

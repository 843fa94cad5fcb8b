"""Structure node: serves a :class:`~structure_node.component.StructureComponent` over zenoh.

Usage::

    python -m structure_node.node --run-id ID --connect unixsock-stream//tmp/inflatables-ID.sock

The transport (queryables, liveliness, signals, BLAS on one thread) is
:func:`inflatables.wire.node.node_main`; this module only names the component.
"""

from __future__ import annotations

from collections.abc import Sequence

from inflatables.wire.node import exit_node, node_main


def warm_up() -> None:
    """One step of the default geometry (the pancake) at 8 elements, zero traction, the
    volume up by 0.1 %:
    loads the compiled kernels that every run of this node uses (docs/design.md#performance).

    Raises
    ------
    RuntimeError
        If the step does not succeed (the node then fails at its start, not in a call).
    """
    import numpy as np

    from inflatables.contract import Status
    from structure_node.component import StructureComponent

    component = StructureComponent()
    component.instantiate({"geometry": {"elements": 8}, "structure": {}})  # the pancake
    initial = component.initialize(0.0)
    out = component.do_step(0.0, 0.1, {"traction": np.zeros_like(initial["X"]),
                                       "target_volume": 1.001 * initial["volume"]})
    if out["status"] != Status.OK:
        raise RuntimeError(f"structure warm-up step failed: {out['message']}")


def main(argv: Sequence[str] | None = None) -> int:
    """Serve the structure component until terminated (SIGTERM/SIGINT or ``terminate``)."""
    from structure_node.component import StructureComponent

    return node_main("structure", StructureComponent, argv, warm_up)


if __name__ == "__main__":
    exit_node(main())

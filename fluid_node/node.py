"""Fluid node: serves a :class:`~fluid_node.component.FluidComponent` over zenoh.

Usage::

    python -m fluid_node.node --run-id ID --connect unixsock-stream//tmp/inflatables-ID.sock

The transport (queryables, liveliness, signals, BLAS on one thread) is
:func:`inflatables.wire.node.node_main`; this module only names the component.
"""

from __future__ import annotations

from collections.abc import Sequence

from inflatables.wire.node import exit_node, node_main


def warm_up() -> None:
    """Two Stokes solves on a fluid at rest in an open circle of 16 panels (the inlet gap
    closes it), the second with the first one's reused factors: loads the compiled kernels
    of the Stokes model, of the refinement, and of the inlet and the polygon check, which
    every model uses (docs/design.md#performance).

    Raises
    ------
    RuntimeError
        If the solve does not succeed (the node then fails at its start, not in a call).
    """
    import numpy as np

    from fluid_node.component import FluidComponent
    from fluid_node.models import StokesFlow
    from inflatables.contract import Status

    angle = np.linspace(0.3, 2.0 * np.pi - 0.3, 17)
    X = np.column_stack([np.cos(angle), np.sin(angle)])
    component = FluidComponent()
    component.instantiate({"fluid": {"model": StokesFlow.name}})
    for _ in range(2):  # the second solve refines with the first one's factors
        out = component.do_step(0.0, 0.1, {"X": X, "U": np.zeros_like(X), "flux": 0.0,
                                           "panel_flux": np.zeros(len(X) - 1)})
        if out["status"] != Status.OK:
            raise RuntimeError(f"fluid warm-up solve failed: {out['message']}")


def main(argv: Sequence[str] | None = None) -> int:
    """Serve the fluid component until terminated (SIGTERM/SIGINT or ``terminate``)."""
    from fluid_node.component import FluidComponent

    return node_main("fluid", FluidComponent, argv, warm_up)


if __name__ == "__main__":
    exit_node(main())

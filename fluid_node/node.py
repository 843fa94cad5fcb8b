"""Fluid node: serves a :class:`~fluid_node.component.FluidComponent` over zenoh.

Usage::

    python -m fluid_node.node --run-id ID --connect unixsock-stream//tmp/inflatables-ID.sock

The transport (queryables, liveliness, signals, BLAS on one thread) is
:func:`transport.node.node_main`; this module only names the component.
"""

from __future__ import annotations

from collections.abc import Sequence

from transport.node import node_main


def main(argv: Sequence[str] | None = None) -> int:
    """Serve the fluid component until terminated (SIGTERM/SIGINT or ``terminate``)."""
    from fluid_node.component import FluidComponent

    return node_main("fluid", FluidComponent, argv)


if __name__ == "__main__":
    raise SystemExit(main())

"""Structure node: serves a :class:`~structure_node.component.StructureComponent` over zenoh.

Usage::

    python -m structure_node.node --run-id ID --connect unixsock-stream//tmp/inflatables-ID.sock

The transport (queryables, liveliness, signals, BLAS on one thread) is
:func:`transport.node.node_main`; this module only names the component.
"""

from __future__ import annotations

from collections.abc import Sequence

from transport.node import node_main


def main(argv: Sequence[str] | None = None) -> int:
    """Serve the structure component until terminated (SIGTERM/SIGINT or ``terminate``)."""
    from structure_node.component import StructureComponent

    return node_main("structure", StructureComponent, argv)


if __name__ == "__main__":
    raise SystemExit(main())

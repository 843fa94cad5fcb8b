"""The shared ground floor of the inflatables co-simulation.

Everything the numerical packages and the coordinator have in common, and nothing of
them (docs/design.md#layout)::

    coordinator  ->  structure_node, fluid_node  ->  inflatables

- :mod:`inflatables.settings`: the declaration of one scene key (type, default, range,
  meaning) and its validation;
- :mod:`inflatables.contract`: the component contract's statuses (FMI 3.0 style);
- :mod:`inflatables.wire`: the wire protocol (codec, key expressions, zenoh session, node
  server, node command line and the coordinator's proxy).

This ``__init__`` imports none of them, so a light import stays light.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("inflatables")
except PackageNotFoundError:  # pragma: no cover - a source tree that was never installed
    __version__ = "0+unknown"

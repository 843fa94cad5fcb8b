"""The wire of the inflatables co-simulation: the protocol and the node server.

The layer between the numerical packages and the coordinator (docs/design.md#wire-protocol)::

    structure_node, fluid_node  <-  inflatables.wire  <-  coordinator

The numerical packages' ``node.py`` entry points pass their component class to
:func:`inflatables.wire.node.node_main`; the coordinator talks to a node through
:class:`inflatables.wire.proxy.RemoteComponent`. This package imports none of
``coordinator``, ``structure_node`` or ``fluid_node``.

Modules (this ``__init__`` imports none of them, so ``inflatables.wire.codec`` and
``inflatables.wire.keys`` load without zenoh):

- :mod:`inflatables.wire.codec`: message schema and version, msgpack encoding of numpy arrays,
  the checks of requests and replies, the error types (no zenoh);
- :mod:`inflatables.wire.keys`: key expressions and run id / name checks (no zenoh);
- :mod:`inflatables.wire.session`: opening a zenoh session on explicit endpoints;
- :mod:`inflatables.wire.server`: the node side,
  :func:`~inflatables.wire.server.serve_component`, and the stop signal handling;
- :mod:`inflatables.wire.node`: :func:`~inflatables.wire.node.node_main`, a node's command line;
- :mod:`inflatables.wire.proxy`: the coordinator side,
  :class:`~inflatables.wire.proxy.RemoteComponent`.
"""

DEFAULT_CALL_TIMEOUT = 60.0
"""Seconds a node may take over one call before the proxy counts it as hung
(:class:`inflatables.wire.proxy.RemoteComponent`; ``inflatables run --call-timeout``)."""

"""Transport of the inflatables co-simulation: the wire protocol and the node server.

The layer between the numerical packages and the coordinator (docs/design.md#wire-protocol)::

    structure_node, fluid_node  <-  transport  <-  coordinator

The numerical packages' ``node.py`` entry points pass their component class to
:func:`transport.node.node_main`; the coordinator talks to a node through
:class:`transport.proxy.RemoteComponent`. This package imports none of
``coordinator``, ``structure_node`` or ``fluid_node``.

Modules (this ``__init__`` imports none of them, so ``transport.codec`` and
``transport.keys`` load without zenoh):

- :mod:`transport.codec`: message schema and version, msgpack encoding of numpy arrays,
  the checks of requests and replies, the error types (no zenoh);
- :mod:`transport.keys`: key expressions and run id / name checks (no zenoh);
- :mod:`transport.session`: opening a zenoh session on explicit endpoints;
- :mod:`transport.server`: the node side, :func:`~transport.server.serve_component`, and
  the stop signal handling;
- :mod:`transport.node`: :func:`~transport.node.node_main`, a node's command line;
- :mod:`transport.proxy`: the coordinator side, :class:`~transport.proxy.RemoteComponent`.
"""

DEFAULT_CALL_TIMEOUT = 60.0
"""Seconds a node may take over one call before the proxy counts it as hung
(:class:`transport.proxy.RemoteComponent`; ``inflatables run --call-timeout``)."""

"""Coordinator of the inflatables co-simulation: scenes, the coupled run, its results,
their analysis and the studies (the wire protocol is :mod:`inflatables.wire`)."""

"""Coordinator of the inflatables co-simulation, in wings (every import points down)::

    cli  ->  studies  ->  analysis  ->  run  ->  coupling

- ``coupling``: the implicit iteration of one time step (schemes, accelerations,
  predictors, the convergence criterion), each part declaring its ``[coupling]`` keys;
- ``run``: one coupled run, from a scene (typed, validated sections) through the time
  loop and the components (in process or as zenoh nodes) to its results file;
- ``analysis``: what is read from results files (compare, plots, the flow, the report);
- ``studies``: sets of runs and their reports (accuracy, the paper's experiments);
- ``cli``: the ``inflatables`` command line, which parses and dispatches to the wings.

The wire protocol is :mod:`inflatables.wire`; ``coordinator.exits`` holds the exit codes
the command bodies of the wings raise with.
"""

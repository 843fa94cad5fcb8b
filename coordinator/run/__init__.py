"""The run wing: one coupled run, from a scene to its results file.

- the scene (:mod:`~coordinator.run.scene`, its files :mod:`~coordinator.run.scene_files`)
  turned into typed, validated sections; the inflow schedule
  (:mod:`~coordinator.run.inflow`);
- the time loop (:mod:`~coordinator.run.timeloop`) with its clock
  (:mod:`~coordinator.run.clock`), the attempt at one step
  (:mod:`~coordinator.run.stepping`), the record of a committed step
  (:mod:`~coordinator.run.recording`), the checkpoints (:mod:`~coordinator.run.checkpoints`),
  the components' life cycle (:mod:`~coordinator.run.components`) and the run's summary
  (:mod:`~coordinator.run.summary`);
- the node processes (:mod:`~coordinator.run.launcher`, the run id's claim
  :mod:`~coordinator.run.claims`) and the composition root that runs the components
  in process or as nodes (:mod:`~coordinator.run.compose`);
- the results file (:mod:`~coordinator.run.results`: layout, writer, reader) and the
  progress bar (:mod:`~coordinator.run.progress`);
- the ``run`` command (:mod:`~coordinator.run.command`, :mod:`~coordinator.run.resume`,
  :mod:`~coordinator.run.signals`) and the listings of ``scenes`` and ``fluids``
  (:mod:`~coordinator.run.listings`).

This ``__init__`` imports none of them, so the command line stays light.
"""

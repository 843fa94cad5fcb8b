"""The analysis wing: what is done with results files after a run.

- :mod:`~coordinator.analysis.report`: a file summarised as text (``inflatables info``);
- :mod:`~coordinator.analysis.flow`: the flow inside the enclosure of a recorded step,
  from the fluid inputs the file records;
- :mod:`~coordinator.analysis.compare`: the difference of two runs' membranes;
- :mod:`~coordinator.analysis.plots`: snapshots, histories, animations, the flow figure;
- :mod:`~coordinator.analysis.commands`: the bodies of ``info``, ``compare`` and ``plot``.
"""

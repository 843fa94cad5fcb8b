"""Studies: sets of independent runs of the coupled problem, and reports made of them.

``cases`` runs a list of cases (a scene and its overrides each) in parallel, on the local
cores or a Dask cluster, each into its own results file; ``accuracy`` sweeps settings one
at a time and measures what accuracy costs in time; ``paper`` runs the paper's
experiments (section 4) and writes their figures and a report with the numbers. A study
runs through the composition root that ``inflatables run`` uses and reads its results
through the analysis wing (``coordinator.analysis``).
"""

"""Analysis of results files, after a run and never a run itself.

Everything here reads what ``inflatables run`` wrote (the results file of one or more
runs) and derives numbers or figures from it: ``compare`` (the differences of two runs'
membranes, exact on their Hermite curves), ``plots`` (snapshots, histories, animations,
the flow inside the enclosure, the comparison of two runs). Nothing here steps a
component forward in time.
"""

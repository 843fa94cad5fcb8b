"""Analysis of results files, after a run and never a run itself.

Everything here reads what ``inflatables run`` wrote (the results file of one or more
runs) and derives numbers, text or figures from it: ``compare`` (the differences of two
runs' membranes, exact on their Hermite curves), ``plots`` (snapshots, histories,
animations, the flow inside the enclosure, the comparison of two runs), ``flow`` (the
flow inside the enclosure at a recorded step) and ``report`` (a results file described
in text). Nothing here steps a run forward in time.
"""

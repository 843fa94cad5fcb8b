"""Structure node: Hermite finite-element membrane with the volume constraint.

Pipeline: `geometry` (reference curves) -> `hermite` (basis, quadrature, assembly) ->
`forms` (string, Kirchhoff-Love, bending, mass, traction, area) -> `solver` (Newton on x
and the pressure, with the time derivatives of `time_integrators`: backward Euler or BDF2)
-> `component` (FMU-style API). `kernels` is the compiled (numba) code the forms, the
transfer and the solver call. `config` declares the scene sections (typed, checked once
where they enter). `node` serves the component over zenoh
(`inflatables.wire.node.node_main`).
"""

"""Structure node: Hermite finite-element membrane with the volume constraint.

Pipeline: `geometry` (reference curves) -> `hermite` (basis, quadrature, assembly) ->
`forms` (string, Kirchhoff-Love, bending, mass, traction, area) -> `solver` (Newton on x
and the pressure, backward Euler) -> `component` (FMU-style API). `config` validates the
scene sections. `node` serves the component over zenoh (`inflatables.wire.node.node_main`).
"""

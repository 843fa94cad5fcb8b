"""The fluid's compiled code: numba functions (``cache=True``, no fastmath).

- :mod:`fluid_node.kernels.stokes`: the Stokes collocation rows (V_s formed, (c + K_s) u
  applied) and StokesFlow's bordered system;
- :mod:`fluid_node.kernels.laplace`: the Laplace collocation rows (PotentialFlow);
- :mod:`fluid_node.kernels.polygon`: the check and frame of a closed polygon, and the
  closing of the wall by the inlet;
- :mod:`fluid_node.kernels.dense`: the max norm of the rows of a dense matrix (the
  round-off test of the reused factorization).

The closed-form panel integrals they evaluate are written in numpy in
:mod:`fluid_node.panel_integrals`. This package imports none of its modules, so that
importing :mod:`fluid_node` imports no numba: each module is imported (and its functions
compiled, or loaded from numba's cache in ``__pycache__`` next to it) where it is first
called.
"""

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
compiled, or loaded from numba's cache) where it is first called. The cache is the per-user
cache directory (``~/.cache/inflatables/numba`` by default), never the package's folder:
importing this package sets it before any of its modules imports numba
(:func:`inflatables.numba_cache.use_user_cache`).
"""

from inflatables.numba_cache import use_user_cache

use_user_cache()

"""The structure's compiled (numba) code: the loops over the elements and the band solver.

Why: on the paper's meshes (80 elements, 6 Gauss points) every array of a Newton iteration
has a few hundred entries, so the time went into the Python and numpy call overhead of
dozens of small array operations per residual and tangent, not into arithmetic. These
kernels do each job in one loop over the elements, with no temporaries per element.

Modules:

- :mod:`~structure_node.kernels.element_loops`: one element's terms (fields, membrane,
  traction load) and the element arrays of the forms and the transfer;
- :mod:`~structure_node.kernels.newton_system`: the solver's step residual and its tangent
  in band storage, each in one pass over the elements;
- :mod:`~structure_node.kernels.banded`: the band storage, its LU with partial pivoting
  (LAPACK ``dgbsv``'s algorithm), the bordered Newton direction and the round-off floor.

Conventions (as :mod:`structure_node.hermite`): the local dof (a, k) of element e is the
global dof 4 e + 2 a + k, so the 8 local dofs of element e are ``dofs[4 e : 4 e + 8]`` and
a local vector or matrix is indexed by i = 2 a + k. D^j N_a(s) = hat_j[q, a] scale_j[a]
with, on an element of length h,

    scale_0 = (1, h, 1, h),   scale_1 = (1/h, 1, 1/h, 1),   scale_2 = (1/h^2, 1/h, 1/h^2, 1/h),

and the fields at the points of a table are D^j x(q) = sum_a hat_j[q, a] (scale_j[a] u_a).
``tables`` stacks hat_0, hat_1, hat_2, shape (3, Q, 4). The band storage is LAPACK's
``gbsv`` layout of BAND_ROWS = 3 BANDWIDTH + 1 rows: A[i, j] in row 2 BANDWIDTH + i - j,
column j, over the free dofs (``free_index`` maps a global dof to its free index, -1 for the
hinge positions), in column-major (Fortran) order as LAPACK's, so that a column of the band
is contiguous in memory (the LU and the assembly run down columns). The formulas of the
forms and of the traction load are derived in :mod:`structure_node.forms` and
:mod:`structure_node.transfer`; J a = (a_y, -a_x).

All kernels are compiled with ``JIT``: ``cache=True`` (the first call of a kernel compiles
it and writes numba's cache in the per-user cache directory, ``~/.cache/inflatables/numba``
by default, set before numba is imported: :func:`inflatables.numba_cache.use_user_cache`;
about 13 s for all of them; later processes load it, about 0.3 s) and numpy's error model:
a division by zero gives inf or nan, as in numpy, and the solver's finiteness checks see
it. No fastmath: the operations are those written, in that order. numba's cache of a
kernel notices changes of the kernel's own file only:
``newton_system`` compiles the element terms of ``element_loops`` (and BANDWIDTH) into its
own cache, so after a change of those its cache is stale until it is deleted
(``newton_system.*`` in the cache directory's ``kernels_<sha1>`` folder of this package,
:func:`inflatables.numba_cache.kernel_cache_folder`);
``tests/unit/structure/test_kernels.py`` fails on such a cache.
"""

from inflatables.numba_cache import use_user_cache

__all__ = ["JIT"]

use_user_cache()  # before the kernel modules import numba

JIT = {"cache": True, "error_model": "numpy"}
"""The compile options of every kernel (module docstring)."""

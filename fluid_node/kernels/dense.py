"""The compiled helper of the dense solve: |A|_inf of the refinement's round-off test.

One numba function (``cache=True``, no fastmath): the max norm of a matrix's rows, the
scale of the round-off test of iterative refinement
(:class:`fluid_node.models.linear_algebra.ReusedFactorization`, which imports this module,
and numba, on its first refinement). LAPACK's ``dlange`` gives the same norm bit for bit
but 2.2 to 3.4 times slower (one chain of additions per row against four rows at once
here; ``bench/bem.py --row-norm-only``).
"""

from __future__ import annotations

import numba

__all__ = ["max_row_sum"]


@numba.njit(cache=True)
def max_row_sum(matrix):
    """|A|_inf = max_i sum_j |a_ij| of a C-contiguous (n, m) float64 matrix.

    Four rows are summed at once (four independent sums, each along its row in the order
    of j: the additions overlap instead of waiting on each other); a NaN entry makes the
    result NaN.
    """
    n, m = matrix.shape
    largest = 0.0
    i = 0
    while i + 4 <= n:
        s0 = s1 = s2 = s3 = 0.0
        for j in range(m):
            s0 += abs(matrix[i, j])
            s1 += abs(matrix[i + 1, j])
            s2 += abs(matrix[i + 2, j])
            s3 += abs(matrix[i + 3, j])
        largest = _larger(_larger(largest, s0), _larger(_larger(s1, s2), s3))
        i += 4
    for row in range(i, n):
        total = 0.0
        for j in range(m):
            total += abs(matrix[row, j])
        largest = _larger(largest, total)
    return largest


@numba.njit(cache=True)
def _larger(a, b):
    """max(a, b), NaN if either is NaN."""
    return a if a >= b or a != a else b

"""
Small symmetric positive-definite systems solved inline by their Cholesky factor.

The kappa fit (:mod:`~scp_ros.control.kappa_estimator`) solves two 5 x 5 systems per sample.
Through numba's ``np.linalg.solve`` each costs about 0.5 us, nearly all of it LAPACK's per-call
work for any size (copies to Fortran order, checks, pivots, its blocked LU) rather than the 60
multiply-adds; factored in place here, about 0.03 us. The matrices are positive definite by
construction (sums of outer products plus a positive prior); a pivot that is not positive (lost
to rounding, or a non-finite entry) is reported, and :func:`solve_symmetric` then solves with
LAPACK.
"""
from __future__ import annotations

import math

import numpy as np

from ..compiled import compiled


@compiled('boolean(float64[:, ::1], float64[:, ::1])')
def solve_spd(a, b):
    """
    Solve ``a x = b_k`` in place for each row ``b_k`` of ``b``; ``a`` symmetric positive definite.

    Only ``a``'s lower triangle is read; it is overwritten by the factor ``L`` (``a = L L'``).
    Return False, ``a`` and ``b`` then partly overwritten, when a pivot is not positive.
    """
    n = a.shape[0]
    for j in range(n):
        pivot = a[j, j]
        for k in range(j):
            pivot -= a[j, k] * a[j, k]
        if not pivot > 0.0:
            return False
        pivot = math.sqrt(pivot)
        a[j, j] = pivot
        for i in range(j + 1, n):
            acc = a[i, j]
            for k in range(j):
                acc -= a[i, k] * a[j, k]
            a[i, j] = acc / pivot
    for r in range(b.shape[0]):
        for i in range(n):                  # L y = b
            acc = b[r, i]
            for k in range(i):
                acc -= a[i, k] * b[r, k]
            b[r, i] = acc / a[i, i]
        for i in range(n - 1, -1, -1):      # L' x = y
            acc = b[r, i]
            for k in range(i + 1, n):
                acc -= a[k, i] * b[r, k]
            b[r, i] = acc / a[i, i]
    return True


@compiled('void(float64[:, ::1], float64[:, ::1])')
def solve_symmetric(a, b):
    """
    Solve ``a x = b_k`` in place for each row ``b_k`` of ``b``; ``a`` symmetric, kept as it is.

    By :func:`solve_spd`; by LAPACK's LU (numba's ``np.linalg.solve``) where ``a`` is not
    positive definite to working precision, which raises LinAlgError for a singular ``a``.
    """
    factor, x = a.copy(), b.copy()
    if solve_spd(factor, x):
        b[:, :] = x
    else:
        b[:, :] = np.linalg.solve(a, np.ascontiguousarray(b.T)).T

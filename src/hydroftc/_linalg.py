"""Small dense linear algebra on plain float64 arrays for compiled code (no allocation).

The symmetric positive definite solves of the inverse kinematics (the damped normal
equations) and of the EKF (mass matrix, innovation covariance). The engine's own solve of
M is the LDL^T of `hydroftc.engine.physics` (``ldl_factor`` / ``ldl_solve``) on its work
array.
"""

import numpy as np

from ._jit import jit

__all__ = ["cholesky_apply", "cholesky_factor", "cholesky_solve"]


@jit
def cholesky_factor(A, L):
    """Cholesky factor ``A = L L^T`` into L (lower); False when A is not positive definite."""
    n = A.shape[0]
    for i in range(n):
        for j in range(i + 1):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if not s > 0.0:
                    return False
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
    return True


@jit
def cholesky_apply(L, b, x):
    """Solve ``L L^T x = b`` with the factor of `cholesky_factor` (b, x not aliased)."""
    n = L.shape[0]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * x[k]
        x[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= L[k, i] * x[k]
        x[i] = s / L[i, i]


@jit
def cholesky_solve(A, b, x, L):
    """Solve ``A x = b`` for symmetric positive definite A (n, n), using buffer L (n, n).

    Returns False when A is not positive definite (x untouched then).
    """
    if not cholesky_factor(A, L):
        return False
    cholesky_apply(L, b, x)
    return True

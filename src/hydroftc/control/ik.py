"""Inverse kinematics from the impedance reference X_ref to joint references.

Generic n: damped least squares (Levenberg-Marquardt) Newton iterations warm-started from
the previous solution,

    dq = (J^T J + mu^2 I)^-1 J^T (X_ref - fk(q)),

then ``qd_ref = J# X_ref'`` and ``qdd_ref = J# (X_ref'' - Jdot qd_ref)`` with the same damped
pseudo-inverse ``J#``. The iteration in the closed loop is the kernel's stage `_ik`
(`hydroftc.engine.kernel`: it evaluates fk, J and Jdot qd with the engine's functions of the
nominal model, the generated straight-line ones in a generated kernel); this module holds
its damped solve `nb_dls_solve`. A target the arm cannot reach leaves a residual: the
kernel stops the run with status ``ik_failed`` and the scenario check rejects unreachable
paths before running.
The planar two-link closed form (`planar_2link_ik`) serves for initial poses and tests.
"""

from __future__ import annotations

import numpy as np

from .._jit import jit
from .._linalg import cholesky_solve

__all__ = ["nb_dls_solve", "planar_2link_ik", "solve_ik"]


def solve_ik(arm, X, q0, *, iters: int = 100, tol: float = 1e-12,
             damping: float = 1e-8) -> np.ndarray:
    """Joint angles (n,) rad that put the end effector of ``arm`` (`hydroftc.model.arm.Arm`)
    at X (3,) m: damped least squares from q0, the same iteration as the kernel's `_ik`
    (here for initial poses and analysis, outside the kernel). The residual is left to the caller."""
    q = np.array(q0, dtype=float)
    eye = damping * np.eye(q.shape[0])
    for _ in range(iters):
        e = np.asarray(X, dtype=float) - arm.fk(q)
        if np.linalg.norm(e) < tol:
            break
        J = arm.jacobian(q)
        q = q + np.linalg.solve(J.T @ J + eye, J.T @ e)
    return q


def planar_2link_ik(x: float, z: float, l1: float, l2: float, elbow_up: bool = True):
    """Joint angles (q1, q2) of a planar 2-link arm reaching (x, z) from its shoulder."""
    c2 = (x * x + z * z - l1 * l1 - l2 * l2) / (2 * l1 * l2)
    if abs(c2) > 1:
        raise ValueError(f"target ({x:.3f}, {z:.3f}) m is out of reach (reach {l1 + l2:.3f} m)")
    q2 = np.arccos(c2) * (-1.0 if elbow_up else 1.0)
    q1 = np.arctan2(z, x) - np.arctan2(l2 * np.sin(q2), l1 + l2 * np.cos(q2))
    return q1, q2


@jit
def nb_dls_solve(J, v, mu, A, L, b, out):
    """The damped least-squares step ``out = (J^T J + mu^2 I)^-1 J^T v`` (n,).

    J: the 3 x n position Jacobian flattened row-major (3n,), e.g. the J block of the
    engine's work array; v (3,); A, L (n, n) and b (n,) scratch. Returns False when the
    normal matrix is not positive definite (out untouched then).
    """
    n = b.shape[0]
    for i in range(n):
        s = 0.0
        for r in range(3):
            s += J[r * n + i] * v[r]
        b[i] = s
        for j in range(n):
            s = 0.0
            for r in range(3):
                s += J[r * n + i] * J[r * n + j]
            A[i, j] = s + (mu * mu if i == j else 0.0)
    return cholesky_solve(A, b, out, L)

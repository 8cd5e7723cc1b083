"""The assembled plant: arm (4) + actuators (5)-(7) + wall (1), and its RK4 integrator.

State layout (a contract inside hydroftc; use the slice helpers, never raw offsets)::

    x = [q (n) rad, qd (n) rad/s, P1 (n) Pa, P2 (n) Pa]

Right-hand side::

    q'  = qd
    qd' = M^-1 (tau_act + J^T F_ext - C qd - G - D qd - tau_dist)          (4), (5)
    P'  = chamber continuity with valve flows                                (6), (7)

The valve input ``u`` (V, one per joint) is held constant over a step (zero-order hold).

Pressure limits. A chamber pressure cannot fall below the cavitation floor ``p_min`` (the
oil's vapour pressure; dissolved-air release is not modelled) nor rise above the port
relief ``p_max``. The right-hand side stops a pressure at a limit (`nb_chamber_rates`);
because an RK4 step can still step past a limit between evaluations, `nb_rk4_step` ends
with a projection onto ``[p_min, p_max]``, so every state it returns is physical and the
bounds check in the kernel can be exact.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._jit import jit, jit_inline
from .._linalg import cholesky_solve
from .arm import (
    ArmData,
    ArmWork,
    joint_damping,
    make_arm_work,
    nb_bias,
    nb_fk,
    nb_jacobian,
    nb_kinematics,
    nb_mass_matrix,
)
from .environment import nb_contact_force
from .hydraulics import H_PMAX, H_PMIN, nb_chamber_rates, nb_torque

__all__ = ["PlantWork", "make_plant_work", "nb_plant_rhs", "nb_rk4_step", "state_slices"]


def state_slices(n: int) -> dict[str, slice]:
    """Named slices of the plant state vector."""
    return {"q": slice(0, n), "qd": slice(n, 2 * n), "p1": slice(2 * n, 3 * n),
            "p2": slice(3 * n, 4 * n)}


class PlantWork(NamedTuple):
    arm: ArmWork
    M: np.ndarray  # (n, n)
    L: np.ndarray  # (n, n) Cholesky factor
    J: np.ndarray  # (3, n)
    h: np.ndarray  # (n,)
    rhs: np.ndarray  # (n,)
    qdd: np.ndarray  # (n,)
    X: np.ndarray  # (3,) end-effector position of the last evaluation
    V: np.ndarray  # (3,) end-effector velocity
    F: np.ndarray  # (3,) contact force
    tau: np.ndarray  # (n,) actuator torque
    tau_dist: np.ndarray  # (n,) external disturbance torque (the paper's Delta), input
    k1: np.ndarray  # (4n,) RK4 stages
    k2: np.ndarray
    k3: np.ndarray
    k4: np.ndarray
    xs: np.ndarray  # (4n,) RK4 stage state
    flag: np.ndarray  # (1,) int64: 1 when M was not positive definite
    damping: np.ndarray  # (n,) viscous joint friction of the active joints
    q: np.ndarray  # (n,) copies of the state's q and qd
    qd: np.ndarray


def make_plant_work(arm: ArmData, n: int) -> PlantWork:
    N = arm.link.shape[0]
    z = np.zeros
    damping = joint_damping(arm)
    return PlantWork(make_arm_work(N, n), z((n, n)), z((n, n)), z((3, n)), z(n), z(n), z(n),
                     z(3), z(3), z(3), z(n), z(n), z(4 * n), z(4 * n), z(4 * n), z(4 * n),
                     z(4 * n), np.zeros(1, dtype=np.int64), damping, z(n), z(n))




@jit_inline
def nb_plant_rhs(arm, hyd, env, pw, x, u, dx):
    """Plant right-hand side; also leaves X, V, F, tau of this state in `pw`."""
    n = u.shape[0]
    # named-tuple fields are read once: each access inside a loop costs a refcount pair
    wk = pw.arm
    M = pw.M
    J = pw.J
    h = pw.h
    X = pw.X
    V = pw.V
    F = pw.F
    tau = pw.tau
    rhs = pw.rhs
    qdd = pw.qdd
    tau_dist = pw.tau_dist
    damping = pw.damping
    q = pw.q
    qd = pw.qd
    for i in range(n):
        q[i] = x[i]
        qd[i] = x[n + i]
    nb_kinematics(arm, q, wk)
    nb_mass_matrix(arm, wk, M)
    nb_bias(arm, wk, qd, h)
    nb_jacobian(arm, wk, J)
    nb_fk(arm, wk, X)
    for r in range(3):
        v = 0.0
        for j in range(n):
            v += J[r, j] * qd[j]
        V[r] = v
    nb_contact_force(env, X, V, F)
    for i in range(n):
        p1 = x[2 * n + i]
        p2 = x[3 * n + i]
        tau[i] = nb_torque(hyd, i, q[i], p1, p2)
        r1, r2 = nb_chamber_rates(hyd, i, q[i], qd[i], u[i], p1, p2)
        dx[2 * n + i] = r1
        dx[3 * n + i] = r2
    for i in range(n):
        jtf = J[0, i] * F[0] + J[1, i] * F[1] + J[2, i] * F[2]
        rhs[i] = tau[i] + jtf - h[i] - damping[i] * qd[i] - tau_dist[i]
    if not cholesky_solve(M, rhs, qdd, pw.L):
        pw.flag[0] = 1
    for i in range(n):
        dx[i] = qd[i]
        dx[n + i] = qdd[i]


@jit
def nb_rk4_step(arm, hyd, env, pw, x, u, dt):
    """Advance the plant state `x` in place by one classical RK4 step with ZOH input u."""
    m = x.shape[0]
    xs = pw.xs
    k1 = pw.k1
    k2 = pw.k2
    k3 = pw.k3
    k4 = pw.k4
    nb_plant_rhs(arm, hyd, env, pw, x, u, k1)
    for j in range(m):
        xs[j] = x[j] + 0.5 * dt * k1[j]
    nb_plant_rhs(arm, hyd, env, pw, xs, u, k2)
    for j in range(m):
        xs[j] = x[j] + 0.5 * dt * k2[j]
    nb_plant_rhs(arm, hyd, env, pw, xs, u, k3)
    for j in range(m):
        xs[j] = x[j] + dt * k3[j]
    nb_plant_rhs(arm, hyd, env, pw, xs, u, k4)
    for j in range(m):
        x[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    n = u.shape[0]
    for c in range(2 * n):  # cavitation floor and relief (module docstring)
        j = c % n
        p = x[2 * n + c]
        if p < hyd[j, H_PMIN]:
            x[2 * n + c] = hyd[j, H_PMIN]
        elif p > hyd[j, H_PMAX]:
            x[2 * n + c] = hyd[j, H_PMAX]

"""Rigid-body dynamics of an n-DOF serial chain with revolute joints, eq. (4).

    M(q) q'' + C(q, q') q' + G(q) + Delta = tau + J(q)^T F_ext            (4)

`F_ext` is the force the environment applies on the end effector (base frame); see
`hydroftc.model.environment` for the convention. The paper writes ``+ J^T F_ext`` on the
left-hand side with the opposite sign of `F_ext`; `docs/paper-deviations.md` explains.

One algorithm serves every quantity: the recursive Newton-Euler algorithm (RNEA) in the base
frame. With it

* ``M[:, j] = RNEA(q, 0, e_j)`` without gravity (Property 2: symmetric positive definite),
* ``G = RNEA(q, 0, 0)`` with gravity,
* the Christoffel-symbol Coriolis matrix (Property 1, ``dM/dt - 2C`` skew) from the
  symmetric bilinear form ``b(u, v) = (h(u + v) - h(u) - h(v)) / 2`` of the velocity
  product ``h(qd) = RNEA(q, qd, 0)`` without gravity: ``C[:, j] = b(qd, e_j)``. This is exact
  because ``h_i(qd) = sum_jk c_ijk qd_j qd_k`` with the Christoffel symbols ``c_ijk``
  symmetric in ``j, k``.

The functions prefixed ``nb_`` are numba-compiled, allocate nothing, and are called from the
closed-loop kernel; `SerialArm` wraps them for Python use (one implementation of the physics).

Standard (distal) Denavit-Hartenberg parameters: joint i rotates about ``z_{i-1}``; link i
carries frame i, ``A_i = Rot_z(theta_i) Trans_z(d_i) Trans_x(a_i) Rot_x(alpha_i)`` with
``theta_i = q_i + theta_offset_i``. Locked joints keep a fixed angle and have no DOF.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._jit import jit, jit_inline

__all__ = ["ArmData", "ArmWork", "SerialArm", "make_arm_work"]


class ArmData(NamedTuple):
    """Flat, numba-friendly parameters of a serial chain (N links in all, n active joints).

    dh: (N, 4) [a m, alpha rad, d m, theta_offset rad]; mass: (N,) kg; com: (N, 3) m in link
    frame i; inertia: (N, 3, 3) kg m^2 about the COM in link frame i; gravity: (3,) m/s^2 base
    frame; active: (N,) int64, index of the joint in q or -1 when locked; q_locked: (N,) rad,
    angle of locked joints; damping: (N,) N m s/rad viscous joint friction (active joints).
    """

    dh: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    gravity: np.ndarray
    active: np.ndarray
    q_locked: np.ndarray
    damping: np.ndarray
    base_R: np.ndarray  # (3, 3) base orientation (leading locked links folded in)
    base_p: np.ndarray  # (3,) base origin


class ArmWork(NamedTuple):
    """Caller-owned buffers for the kinematics and RNEA (no allocation per call)."""

    R: np.ndarray  # (N+1, 3, 3) frame orientations, R[0] = I
    o: np.ndarray  # (N+1, 3) frame origins
    c: np.ndarray  # (N, 3) link COM positions, base frame
    Iw: np.ndarray  # (N, 3, 3) link inertia about COM, base frame
    w: np.ndarray  # (N, 3) angular velocities
    dw: np.ndarray  # (N, 3) angular accelerations
    a: np.ndarray  # (N+1, 3) origin accelerations
    f: np.ndarray  # (N+1, 3) joint forces (backward pass)
    m: np.ndarray  # (N+1, 3) joint moments about o[i-1]
    tmp_n: np.ndarray  # (4, n) scratch vectors
    tmp_nn: np.ndarray  # (n, n) scratch matrix


def make_arm_work(N: int, n: int) -> ArmWork:
    return ArmWork(
        R=np.zeros((N + 1, 3, 3)),
        o=np.zeros((N + 1, 3)),
        c=np.zeros((N, 3)),
        Iw=np.zeros((N, 3, 3)),
        w=np.zeros((N, 3)),
        dw=np.zeros((N, 3)),
        a=np.zeros((N + 1, 3)),
        f=np.zeros((N + 1, 3)),
        m=np.zeros((N + 1, 3)),
        tmp_n=np.zeros((4, max(n, 1))),
        tmp_nn=np.zeros((max(n, 1), max(n, 1))),
    )




@jit
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@jit_inline
def nb_kinematics(arm, q, wk):
    """Frame poses, COM positions and world inertias at joint angles ``q`` (n,)."""
    dh = arm.dh
    active = arm.active
    q_locked = arm.q_locked
    com = arm.com
    inertia = arm.inertia
    base_R = arm.base_R
    base_p = arm.base_p
    c_out = wk.c
    Iw = wk.Iw
    N = dh.shape[0]
    R = wk.R
    o = wk.o
    for r in range(3):
        for s in range(3):
            R[0, r, s] = base_R[r, s]
        o[0, r] = base_p[r]
    for i in range(N):
        a = dh[i, 0]
        ca = np.cos(dh[i, 1])
        sa = np.sin(dh[i, 1])
        d = dh[i, 2]
        k = active[i]
        th = dh[i, 3] + (q[k] if k >= 0 else q_locked[i])
        ct = np.cos(th)
        st = np.sin(th)
        # local transform A_i: rotation rows and translation
        l00, l01, l02 = ct, -st * ca, st * sa
        l10, l11, l12 = st, ct * ca, -ct * sa
        l20, l21, l22 = 0.0, sa, ca
        px, py, pz = a * ct, a * st, d
        for r in range(3):
            r0 = R[i, r, 0]
            r1 = R[i, r, 1]
            r2 = R[i, r, 2]
            R[i + 1, r, 0] = r0 * l00 + r1 * l10 + r2 * l20
            R[i + 1, r, 1] = r0 * l01 + r1 * l11 + r2 * l21
            R[i + 1, r, 2] = r0 * l02 + r1 * l12 + r2 * l22
            o[i + 1, r] = o[i, r] + r0 * px + r1 * py + r2 * pz
        # COM and inertia in the base frame
        for r in range(3):
            c_out[i, r] = (
                o[i + 1, r]
                + R[i + 1, r, 0] * com[i, 0]
                + R[i + 1, r, 1] * com[i, 1]
                + R[i + 1, r, 2] * com[i, 2]
            )
        for r in range(3):
            for s in range(r, 3):
                acc = 0.0
                for u in range(3):
                    ru = R[i + 1, r, u]
                    for v in range(3):
                        acc += ru * inertia[i, u, v] * R[i + 1, s, v]
                Iw[i, r, s] = acc
                Iw[i, s, r] = acc


@jit_inline
def nb_rnea(arm, wk, qd, qdd, with_gravity, tau):
    """Inverse dynamics ``tau = M qdd + C qd + G`` (G only if ``with_gravity``), eq. (4).

    Requires `nb_kinematics` at the same q. Writes `tau` (n,). Damping is not included.
    """
    N = arm.dh.shape[0]
    active = arm.active
    mass = arm.mass
    R = wk.R
    o = wk.o
    w = wk.w
    dw = wk.dw
    a = wk.a
    cpos = wk.c
    I = wk.Iw
    gx = arm.gravity[0] if with_gravity else 0.0
    gy = arm.gravity[1] if with_gravity else 0.0
    gz = arm.gravity[2] if with_gravity else 0.0
    # base acceleration -g carries gravity through the chain
    a[0, 0] = -gx
    a[0, 1] = -gy
    a[0, 2] = -gz
    wpx = wpy = wpz = 0.0
    dwpx = dwpy = dwpz = 0.0
    for i in range(N):
        zx = R[i, 0, 2]
        zy = R[i, 1, 2]
        zz = R[i, 2, 2]
        k = active[i]
        v = qd[k] if k >= 0 else 0.0
        acc = qdd[k] if k >= 0 else 0.0
        wx = wpx + zx * v
        wy = wpy + zy * v
        wz = wpz + zz * v
        cx, cy, cz = _cross(wpx, wpy, wpz, zx * v, zy * v, zz * v)
        dwx = dwpx + zx * acc + cx
        dwy = dwpy + zy * acc + cy
        dwz = dwpz + zz * acc + cz
        w[i, 0] = wx
        w[i, 1] = wy
        w[i, 2] = wz
        dw[i, 0] = dwx
        dw[i, 1] = dwy
        dw[i, 2] = dwz
        rx = o[i + 1, 0] - o[i, 0]
        ry = o[i + 1, 1] - o[i, 1]
        rz = o[i + 1, 2] - o[i, 2]
        t1 = _cross(dwx, dwy, dwz, rx, ry, rz)
        u = _cross(wx, wy, wz, rx, ry, rz)
        t2 = _cross(wx, wy, wz, u[0], u[1], u[2])
        a[i + 1, 0] = a[i, 0] + t1[0] + t2[0]
        a[i + 1, 1] = a[i, 1] + t1[1] + t2[1]
        a[i + 1, 2] = a[i, 2] + t1[2] + t2[2]
        wpx, wpy, wpz = wx, wy, wz
        dwpx, dwpy, dwpz = dwx, dwy, dwz
    # backward pass: force F_i and moment N_i (about o[i]) that link i-1 applies on link i
    fx = fy = fz = 0.0
    mx = my = mz = 0.0
    for i in range(N - 1, -1, -1):
        m_i = mass[i]
        rcx = cpos[i, 0] - o[i, 0]
        rcy = cpos[i, 1] - o[i, 1]
        rcz = cpos[i, 2] - o[i, 2]
        wx = w[i, 0]
        wy = w[i, 1]
        wz = w[i, 2]
        dwx = dw[i, 0]
        dwy = dw[i, 1]
        dwz = dw[i, 2]
        t1 = _cross(dwx, dwy, dwz, rcx, rcy, rcz)
        u = _cross(wx, wy, wz, rcx, rcy, rcz)
        t2 = _cross(wx, wy, wz, u[0], u[1], u[2])
        acx = a[i, 0] + t1[0] + t2[0]
        acy = a[i, 1] + t1[1] + t2[1]
        acz = a[i, 2] + t1[2] + t2[2]
        Fx = m_i * acx
        Fy = m_i * acy
        Fz = m_i * acz
        Iwx = I[i, 0, 0] * wx + I[i, 0, 1] * wy + I[i, 0, 2] * wz
        Iwy = I[i, 1, 0] * wx + I[i, 1, 1] * wy + I[i, 1, 2] * wz
        Iwz = I[i, 2, 0] * wx + I[i, 2, 1] * wy + I[i, 2, 2] * wz
        gyro = _cross(wx, wy, wz, Iwx, Iwy, Iwz)
        Nx = I[i, 0, 0] * dwx + I[i, 0, 1] * dwy + I[i, 0, 2] * dwz + gyro[0]
        Ny = I[i, 1, 0] * dwx + I[i, 1, 1] * dwy + I[i, 1, 2] * dwz + gyro[1]
        Nz = I[i, 2, 0] * dwx + I[i, 2, 1] * dwy + I[i, 2, 2] * dwz + gyro[2]
        # moment about o[i]: own (about COM) + r_c x F + child moment + r_child x f_child
        rc = _cross(rcx, rcy, rcz, Fx, Fy, Fz)
        rox = o[i + 1, 0] - o[i, 0]
        roy = o[i + 1, 1] - o[i, 1]
        roz = o[i + 1, 2] - o[i, 2]
        rf = _cross(rox, roy, roz, fx, fy, fz)
        mx = Nx + rc[0] + mx + rf[0]
        my = Ny + rc[1] + my + rf[1]
        mz = Nz + rc[2] + mz + rf[2]
        fx = Fx + fx
        fy = Fy + fy
        fz = Fz + fz
        k = active[i]
        if k >= 0:
            tau[k] = R[i, 0, 2] * mx + R[i, 1, 2] * my + R[i, 2, 2] * mz


@jit_inline
def nb_mass_matrix(arm, wk, M):
    """Joint-space inertia ``M(q)`` (n, n), Property 2; needs `nb_kinematics`.

    Composite-rigid-body algorithm in the base frame: for joint j with axis ``z_j`` at
    ``o_j`` and the composite body of links j..N (mass ``m``, COM ``c``, inertia ``I``
    about ``c``), unit acceleration of joint j needs the force ``f = m z_j x (c - o_j)``
    and the moment about ``c`` ``I z_j``; ``M[i, j] = z_i . (I z_j + (c - o_i) x f)`` for
    joints i <= j.
    """
    N = arm.dh.shape[0]
    active = arm.active
    mass = arm.mass
    R = wk.R
    o = wk.o
    cpos = wk.c
    Iw = wk.Iw
    # composite quantities accumulated from the tip: mass, first moment, inertia about origin
    mc = 0.0
    sx = sy = sz = 0.0  # sum m_k c_k
    J00 = J01 = J02 = J11 = J12 = J22 = 0.0  # sum (I_k + m_k ([c]^T [c])) about the base origin
    for j in range(N - 1, -1, -1):
        m = mass[j]
        cx = cpos[j, 0]
        cy = cpos[j, 1]
        cz = cpos[j, 2]
        mc += m
        sx += m * cx
        sy += m * cy
        sz += m * cz
        J00 += Iw[j, 0, 0] + m * (cy * cy + cz * cz)
        J11 += Iw[j, 1, 1] + m * (cx * cx + cz * cz)
        J22 += Iw[j, 2, 2] + m * (cx * cx + cy * cy)
        J01 += Iw[j, 0, 1] - m * cx * cy
        J02 += Iw[j, 0, 2] - m * cx * cz
        J12 += Iw[j, 1, 2] - m * cy * cz
        kj = active[j]
        if kj < 0:
            continue
        zx = R[j, 0, 2]
        zy = R[j, 1, 2]
        zz = R[j, 2, 2]
        ox = o[j, 0]
        oy = o[j, 1]
        oz = o[j, 2]
        # linear momentum rate of the composite body: f = z x (s - m o)
        fx, fy, fz = _cross(zx, zy, zz, sx - mc * ox, sy - mc * oy, sz - mc * oz)
        # moment about the base origin: J z + s x (z x (-o)) ... written as
        # n_0 = J_0 z - (m o) x (z x (s/m - o)) ... use n_0 = J_0 z + o x f - (m o) x ... :
        # the moment about the base origin of a body rotating about the axis (z, o) is
        # J_0 z - [s]x [o]x z + ... ; we evaluate it directly from the definition:
        #   n_0 = sum_k I_k z + m_k c_k x (z x (c_k - o)) = J_0 z - s x (z x o) + ... below
        jzx = J00 * zx + J01 * zy + J02 * zz
        jzy = J01 * zx + J11 * zy + J12 * zz
        jzz = J02 * zx + J12 * zy + J22 * zz
        # sum_k m_k c_k x (z x (-o)) = -(s x (z x o))
        zox, zoy, zoz = _cross(zx, zy, zz, ox, oy, oz)
        t = _cross(sx, sy, sz, zox, zoy, zoz)
        nx = jzx - t[0]
        ny = jzy - t[1]
        nz = jzz - t[2]
        for i in range(j + 1):
            ki = active[i]
            if ki < 0:
                continue
            # moment about o_i: n_0 - o_i x f
            ix = o[i, 0]
            iy = o[i, 1]
            iz = o[i, 2]
            of = _cross(ix, iy, iz, fx, fy, fz)
            val = R[i, 0, 2] * (nx - of[0]) + R[i, 1, 2] * (ny - of[1]) + R[i, 2, 2] * (nz - of[2])
            M[ki, kj] = val
            M[kj, ki] = val


@jit_inline
def nb_gravity(arm, wk, G):
    """Gravity torque ``G(q)`` (n,); needs `nb_kinematics`."""
    n = G.shape[0]
    zero = wk.tmp_n[0]
    for j in range(n):
        zero[j] = 0.0
    nb_rnea(arm, wk, zero, zero, True, G)


@jit_inline
def nb_bias(arm, wk, qd, h):
    """``h = C(q, qd) qd + G(q)`` (n,); needs `nb_kinematics`."""
    n = h.shape[0]
    zero = wk.tmp_n[0]
    for j in range(n):
        zero[j] = 0.0
    nb_rnea(arm, wk, qd, zero, True, h)


@jit
def nb_coriolis(arm, wk, qd, C):
    """Christoffel-symbol Coriolis matrix ``C(q, qd)`` (n, n), Property 1.

    ``C[:, j] = (h(qd + s e_j) - h(qd) - h(s e_j)) / (2 s)`` with ``h`` the gravity-free
    velocity product; exact for any ``s`` because ``h`` is a quadratic form.
    """
    n = C.shape[0]
    zero = wk.tmp_n[0]
    v = wk.tmp_n[1]
    h0 = wk.tmp_n[2]
    h1 = wk.tmp_n[3]
    for j in range(n):
        zero[j] = 0.0
    nb_rnea(arm, wk, qd, zero, False, h0)
    for j in range(n):
        for k in range(n):
            v[k] = qd[k]
        v[j] += 1.0
        nb_rnea(arm, wk, v, zero, False, h1)
        for k in range(n):
            C[k, j] = h1[k] - h0[k]
        for k in range(n):
            v[k] = 0.0
        v[j] = 1.0
        nb_rnea(arm, wk, v, zero, False, h1)
        for k in range(n):
            C[k, j] = 0.5 * (C[k, j] - h1[k])


@jit
def nb_passivity_torque(arm, wk, qd, v, a, out):
    """``M(q) a + C(q, qd) v + G(q)`` (n,) with the Christoffel C, in four RNEA passes.

    ``C(q, qd) v = (h(qd + v) - h(qd) - h(v)) / 2`` (bilinear form of the velocity product)
    and ``M a + G = RNEA(q, 0, a)``; the FBSMC's (30) needs exactly this. Uses ``wk.tmp_n``
    rows 0-3; needs `nb_kinematics`.
    """
    n = out.shape[0]
    zero = wk.tmp_n[0]
    w = wk.tmp_n[1]
    hw = wk.tmp_n[2]
    for j in range(n):
        zero[j] = 0.0
        w[j] = qd[j] + v[j]
    nb_rnea(arm, wk, w, zero, False, hw)
    for j in range(n):
        out[j] = 0.5 * hw[j]
    nb_rnea(arm, wk, qd, zero, False, hw)
    for j in range(n):
        out[j] -= 0.5 * hw[j]
    nb_rnea(arm, wk, v, zero, False, hw)
    for j in range(n):
        out[j] -= 0.5 * hw[j]
    nb_rnea(arm, wk, zero, a, True, hw)
    for j in range(n):
        out[j] += hw[j]


@jit_inline
def nb_fk(arm, wk, x):
    """End-effector position (origin of the last DH frame) (3,); needs `nb_kinematics`."""
    N = arm.dh.shape[0]
    for r in range(3):
        x[r] = wk.o[N, r]


@jit_inline
def nb_jacobian(arm, wk, J):
    """Position Jacobian ``d fk / d q`` (3, n): column = ``z_{i-1} x (o_N - o_{i-1})``."""
    N = arm.dh.shape[0]
    for i in range(N):
        k = arm.active[i]
        if k < 0:
            continue
        zx = wk.R[i, 0, 2]
        zy = wk.R[i, 1, 2]
        zz = wk.R[i, 2, 2]
        c = _cross(zx, zy, zz, wk.o[N, 0] - wk.o[i, 0], wk.o[N, 1] - wk.o[i, 1],
                   wk.o[N, 2] - wk.o[i, 2])
        J[0, k] = c[0]
        J[1, k] = c[1]
        J[2, k] = c[2]


@jit
def nb_jacobian_dot_qd(arm, wk, qd, out):
    """``Jdot(q, qd) qd`` (3,): end-effector acceleration at zero joint acceleration.

    Uses the RNEA forward pass (gravity off) and the acceleration of the last origin.
    """
    N = arm.dh.shape[0]
    zero = wk.tmp_n[0]
    tau = wk.tmp_n[3]
    for j in range(qd.shape[0]):
        zero[j] = 0.0
    nb_rnea(arm, wk, qd, zero, False, tau)
    for r in range(3):
        out[r] = wk.a[N, r]


@jit_inline
def nb_cholesky_solve(A, b, x, L):
    """Solve ``A x = b`` for symmetric positive definite A (n, n), using buffer L (n, n).

    Returns False when A is not positive definite (x untouched then).
    """
    n = A.shape[0]
    for i in range(n):
        for j in range(i + 1):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            if i == j:
                if s <= 0.0:
                    return False
                L[i, i] = np.sqrt(s)
            else:
                L[i, j] = s / L[j, j]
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
    return True


def _dh_transform(a, alpha, d, theta):
    """Standard DH link transform ``Rot_z(theta) Trans_z(d) Trans_x(a) Rot_x(alpha)``."""
    ct, st, ca, sa = np.cos(theta), np.sin(theta), np.cos(alpha), np.sin(alpha)
    R = np.array([[ct, -st * ca, st * sa], [st, ct * ca, -ct * sa], [0.0, sa, ca]])
    return R, np.array([a * ct, a * st, d])


def _as_float_array(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: non-finite value")
    return arr


@dataclass(frozen=True, eq=False)
class SerialArm:
    """An n-DOF serial arm with revolute joints (standard DH), eq. (4) and Properties 1-2.

    Build it with `SerialArm.from_dh`; lock joints with `lock`. Methods allocate their
    results; the kernel calls the ``nb_*`` functions on `data` with its own buffers.
    """

    data: ArmData

    @classmethod
    def from_dh(
        cls,
        a,
        alpha,
        d,
        theta_offset,
        mass,
        com,
        inertia,
        gravity=(0.0, 0.0, -9.81),
        damping=None,
    ) -> SerialArm:
        """Build a chain from standard DH parameters (m, rad) and link inertial parameters.

        com: (n, 3) m in link frame i; inertia: (n, 3, 3) kg m^2 about the COM in link
        frame i (symmetric positive semidefinite, triangle inequality); gravity in the base
        frame (m/s^2); damping: (n,) viscous joint friction N m s/rad (default 0).
        """
        a_arr = np.atleast_1d(np.asarray(a, dtype=float))
        N = a_arr.shape[0]
        if N < 1:
            raise ValueError("a: a chain needs at least one joint")
        a_arr = _as_float_array("a", a_arr, (N,))
        alpha_arr = _as_float_array("alpha", np.atleast_1d(alpha), (N,))
        d_arr = _as_float_array("d", np.atleast_1d(d), (N,))
        off = _as_float_array("theta_offset", np.atleast_1d(theta_offset), (N,))
        m = _as_float_array("mass", np.atleast_1d(mass), (N,))
        if np.any(m <= 0.0):
            raise ValueError(f"mass: every link mass must be > 0 kg, got {m.tolist()}")
        c = _as_float_array("com", com, (N, 3))
        inertia_arr = np.asarray(inertia, dtype=float)
        if inertia_arr.shape != (N, 3, 3):
            raise ValueError(f"inertia: expected shape {(N, 3, 3)}, got {inertia_arr.shape}")
        inertia_arr = _as_float_array("inertia", inertia_arr, (N, 3, 3))
        for i in range(N):
            Ii = inertia_arr[i]
            if not np.allclose(Ii, Ii.T, rtol=1e-10, atol=1e-12):
                raise ValueError(f"inertia[{i}]: must be symmetric")
            ev = np.linalg.eigvalsh(Ii)
            tol = 1e-12 * max(1.0, float(np.max(np.abs(ev))))
            if ev[0] < -tol:
                raise ValueError(f"inertia[{i}]: must be positive semidefinite")
            if ev[0] + ev[1] < ev[2] - tol:
                raise ValueError(f"inertia[{i}]: principal moments violate the triangle inequality")
        g = _as_float_array("gravity", gravity, (3,))
        damp = np.zeros(N) if damping is None else _as_float_array("damping", np.atleast_1d(damping), (N,))
        if np.any(damp < 0):
            raise ValueError("damping: must be >= 0")
        data = ArmData(
            dh=np.stack([a_arr, alpha_arr, d_arr, off], axis=1),
            mass=m,
            com=c,
            inertia=inertia_arr.copy(),
            gravity=g,
            active=np.arange(N, dtype=np.int64),
            q_locked=np.zeros(N),
            damping=damp,
            base_R=np.eye(3),
            base_p=np.zeros(3),
        )
        return cls(data)

    # ---- structure -------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of active (unlocked) joints."""
        return int(np.sum(self.data.active >= 0))

    @property
    def n_links(self) -> int:
        return int(self.data.dh.shape[0])

    def lock(self, joints: dict[int, float]) -> SerialArm:
        """Return a copy with the given joints (indices in the full chain) fixed at angles (rad).

        The paper locks joint 1 of its 3-DOF arm: ``arm.lock({0: 0.0})``.
        """
        active = self.data.active.copy()
        q_locked = self.data.q_locked.copy()
        for j, angle in joints.items():
            if not 0 <= j < self.n_links:
                raise ValueError(f"lock: joint {j} does not exist (chain has {self.n_links})")
            if not np.isfinite(angle):
                raise ValueError(f"lock: joint {j} angle must be finite")
            active[j] = -1
            q_locked[j] = float(angle)
        if not np.any(active >= 0):
            raise ValueError("lock: at least one joint must stay active")
        # Leading locked links never move: fold their transforms into the base so that the
        # kernel does not spend work on them (their mass carries no dynamics).
        D = self.data
        R, p = D.base_R.copy(), D.base_p.copy()
        first = int(np.argmax(active >= 0))
        for i in range(first):
            Ri, pi = _dh_transform(D.dh[i, 0], D.dh[i, 1], D.dh[i, 2], D.dh[i, 3] + q_locked[i])
            p = p + R @ pi
            R = R @ Ri
        keep = slice(first, None)
        active = active[keep]
        active[active >= 0] = np.arange(int(np.sum(active >= 0)))
        return SerialArm(D._replace(dh=D.dh[keep].copy(), mass=D.mass[keep].copy(),
                                    com=D.com[keep].copy(), inertia=D.inertia[keep].copy(),
                                    active=active, q_locked=q_locked[keep].copy(),
                                    damping=D.damping[keep].copy(), base_R=R, base_p=p))

    def with_masses(self, scale: float) -> SerialArm:
        """Copy with every link mass and inertia scaled (model-mismatch studies)."""
        if not (np.isfinite(scale) and scale > 0):
            raise ValueError("scale: must be a positive finite number")
        return SerialArm(self.data._replace(mass=self.data.mass * scale,
                                            inertia=self.data.inertia * scale))

    def work(self) -> ArmWork:
        return make_arm_work(self.n_links, self.n)

    # ---- Python API ------------------------------------------------------------------
    def _q(self, q, name="q") -> np.ndarray:
        return _as_float_array(name, np.atleast_1d(q), (self.n,))

    def _kin(self, q):
        wk = self.work()
        nb_kinematics(self.data, self._q(q), wk)
        return wk

    def fk(self, q) -> np.ndarray:
        """End-effector position (3,) m, base frame."""
        wk = self._kin(q)
        x = np.zeros(3)
        nb_fk(self.data, wk, x)
        return x

    def jacobian(self, q) -> np.ndarray:
        """Position Jacobian (3, n)."""
        wk = self._kin(q)
        J = np.zeros((3, self.n))
        nb_jacobian(self.data, wk, J)
        return J

    def mass_matrix(self, q) -> np.ndarray:
        wk = self._kin(q)
        M = np.zeros((self.n, self.n))
        nb_mass_matrix(self.data, wk, M)
        return M

    def coriolis(self, q, qd) -> np.ndarray:
        wk = self._kin(q)
        C = np.zeros((self.n, self.n))
        nb_coriolis(self.data, wk, self._q(qd, "qd"), C)
        return C

    def gravity_torque(self, q) -> np.ndarray:
        wk = self._kin(q)
        G = np.zeros(self.n)
        nb_gravity(self.data, wk, G)
        return G

    def inverse_dynamics(self, q, qd, qdd) -> np.ndarray:
        """``tau = M qdd + C qd + G`` (n,), without friction or contact."""
        wk = self._kin(q)
        tau = np.zeros(self.n)
        nb_rnea(self.data, wk, self._q(qd, "qd"), self._q(qdd, "qdd"), True, tau)
        return tau

    def forward_dynamics(self, q, qd, tau, f_ext=None) -> np.ndarray:
        """Joint accelerations from (4): ``M^-1 (tau + J^T F_ext - C qd - G - D qd)``."""
        wk = self._kin(q)
        qd = self._q(qd, "qd")
        h = np.zeros(self.n)
        nb_bias(self.data, wk, qd, h)
        M = np.zeros((self.n, self.n))
        nb_mass_matrix(self.data, wk, M)
        rhs = self._q(tau, "tau") - h - self.joint_damping() * qd
        if f_ext is not None:
            J = np.zeros((3, self.n))
            nb_jacobian(self.data, wk, J)
            rhs = rhs + J.T @ _as_float_array("f_ext", f_ext, (3,))
        return np.linalg.solve(M, rhs)

    def joint_damping(self) -> np.ndarray:
        out = np.zeros(self.n)
        for i, k in enumerate(self.data.active):
            if k >= 0:
                out[k] = self.data.damping[i]
        return out

    def energy(self, q, qd) -> tuple[float, float]:
        """(kinetic, potential) energy, J. Potential is ``-sum m_i g . c_i``."""
        wk = self._kin(q)
        M = np.zeros((self.n, self.n))
        nb_mass_matrix(self.data, wk, M)
        qd = self._q(qd, "qd")
        kin = 0.5 * qd @ M @ qd
        pot = -float(np.sum(self.data.mass * (wk.c @ self.data.gravity)))
        return float(kin), pot

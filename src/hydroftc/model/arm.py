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


# ---- flat layouts --------------------------------------------------------------------
# Compiled code pays a reference-count pair for every array it takes out of a named tuple
# (measured: ~1000 atomic operations per RK4 step with one array per quantity), so the arm's
# parameters and work buffers are a few flat arrays with named columns.
# ArmData.link columns, one row per link:
L_A, L_ALPHA, L_D, L_OFF, L_CA, L_SA, L_MASS = range(7)
L_COM = 7  # 3 columns: COM in link frame i, m
L_INERTIA = 10  # 9 columns, row-major: inertia about the COM in link frame i, kg m^2
L_QLOCK = 19  # angle of a locked joint, rad
L_DAMP = 20  # viscous joint friction, N m s/rad
L_WIDTH = 21
# ArmWork.W columns, row i = frame i (0..N) or link i (0..N-1):
W_R = 0  # 9: orientation of frame i, row-major
W_O = 9  # 3: origin of frame i
W_C = 12  # 3: COM of link i, base frame
W_I = 15  # 9: inertia of link i about its COM, base frame
W_W = 24  # 3: angular velocity of link i
W_DW = 27  # 3: angular acceleration of link i
W_A = 30  # 3: acceleration of origin i (RNEA)
W_WIDTH = 33


class ArmData(NamedTuple):
    """Flat, numba-friendly parameters of a serial chain (N links in all, n active joints).

    link: (N, L_WIDTH) named columns ``L_*`` (DH a, alpha, d, theta offset in m and rad, cos
    and sin of alpha, mass kg, COM m, inertia kg m^2, locked angle rad, damping N m s/rad);
    active: (N,) int64, index of the joint in q or -1 when locked; base: (12,) base
    orientation (row-major 3x3) and origin (leading locked links folded in); gravity: (3,)
    m/s^2 in the base frame.
    """

    link: np.ndarray
    active: np.ndarray
    base: np.ndarray
    gravity: np.ndarray


class ArmWork(NamedTuple):
    """Caller-owned buffers for the kinematics and RNEA (no allocation per call)."""

    W: np.ndarray  # (N+1, W_WIDTH) frames and link quantities, columns W_*
    tmp_n: np.ndarray  # (4, n) scratch vectors
    tmp_nn: np.ndarray  # (n, n) scratch matrix


def make_arm_work(N: int, n: int) -> ArmWork:
    return ArmWork(W=np.zeros((N + 1, W_WIDTH)), tmp_n=np.zeros((4, max(n, 1))),
                   tmp_nn=np.zeros((max(n, 1), max(n, 1))))


def joint_damping(arm: ArmData) -> np.ndarray:
    """Viscous friction of the active joints, in joint order (n,)."""
    n = int(np.sum(arm.active >= 0))
    out = np.zeros(n)
    for i, k in enumerate(arm.active):
        if k >= 0:
            out[k] = arm.link[i, L_DAMP]
    return out


@jit
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@jit_inline
def nb_kinematics(arm, q, wk):
    """Frame poses, COM positions and world inertias at joint angles ``q`` (n,)."""
    P = arm.link
    active = arm.active
    base = arm.base
    W = wk.W
    N = P.shape[0]
    for r in range(9):
        W[0, W_R + r] = base[r]
    for r in range(3):
        W[0, W_O + r] = base[9 + r]
    for i in range(N):
        a = P[i, L_A]
        ca = P[i, L_CA]
        sa = P[i, L_SA]
        d = P[i, L_D]
        k = active[i]
        th = P[i, L_OFF] + (q[k] if k >= 0 else P[i, L_QLOCK])
        ct = np.cos(th)
        st = np.sin(th)
        # local transform A_i: rotation rows and translation
        l00, l01, l02 = ct, -st * ca, st * sa
        l10, l11, l12 = st, ct * ca, -ct * sa
        l20, l21, l22 = 0.0, sa, ca
        px, py, pz = a * ct, a * st, d
        for r in range(3):
            r0 = W[i, W_R + 3 * r]
            r1 = W[i, W_R + 3 * r + 1]
            r2 = W[i, W_R + 3 * r + 2]
            W[i + 1, W_R + 3 * r] = r0 * l00 + r1 * l10 + r2 * l20
            W[i + 1, W_R + 3 * r + 1] = r0 * l01 + r1 * l11 + r2 * l21
            W[i + 1, W_R + 3 * r + 2] = r0 * l02 + r1 * l12 + r2 * l22
            W[i + 1, W_O + r] = W[i, W_O + r] + r0 * px + r1 * py + r2 * pz
        # COM and inertia in the base frame
        for r in range(3):
            W[i, W_C + r] = (W[i + 1, W_O + r]
                             + W[i + 1, W_R + 3 * r] * P[i, L_COM]
                             + W[i + 1, W_R + 3 * r + 1] * P[i, L_COM + 1]
                             + W[i + 1, W_R + 3 * r + 2] * P[i, L_COM + 2])
        for r in range(3):
            for c in range(r, 3):
                acc = 0.0
                for u in range(3):
                    ru = W[i + 1, W_R + 3 * r + u]
                    for v in range(3):
                        acc += ru * P[i, L_INERTIA + 3 * u + v] * W[i + 1, W_R + 3 * c + v]
                W[i, W_I + 3 * r + c] = acc
                W[i, W_I + 3 * c + r] = acc


@jit_inline
def nb_rnea(arm, wk, qd, qdd, with_gravity, tau):
    """Inverse dynamics ``tau = M qdd + C qd + G`` (G only if ``with_gravity``), eq. (4).

    Requires `nb_kinematics` at the same q. Writes `tau` (n,). Damping is not included.
    """
    P = arm.link
    active = arm.active
    W = wk.W
    N = P.shape[0]
    gx = arm.gravity[0] if with_gravity else 0.0
    gy = arm.gravity[1] if with_gravity else 0.0
    gz = arm.gravity[2] if with_gravity else 0.0
    # base acceleration -g carries gravity through the chain
    W[0, W_A] = -gx
    W[0, W_A + 1] = -gy
    W[0, W_A + 2] = -gz
    wpx = wpy = wpz = 0.0
    dwpx = dwpy = dwpz = 0.0
    for i in range(N):
        zx = W[i, W_R + 2]
        zy = W[i, W_R + 5]
        zz = W[i, W_R + 8]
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
        W[i, W_W] = wx
        W[i, W_W + 1] = wy
        W[i, W_W + 2] = wz
        W[i, W_DW] = dwx
        W[i, W_DW + 1] = dwy
        W[i, W_DW + 2] = dwz
        rx = W[i + 1, W_O] - W[i, W_O]
        ry = W[i + 1, W_O + 1] - W[i, W_O + 1]
        rz = W[i + 1, W_O + 2] - W[i, W_O + 2]
        t1 = _cross(dwx, dwy, dwz, rx, ry, rz)
        u = _cross(wx, wy, wz, rx, ry, rz)
        t2 = _cross(wx, wy, wz, u[0], u[1], u[2])
        W[i + 1, W_A] = W[i, W_A] + t1[0] + t2[0]
        W[i + 1, W_A + 1] = W[i, W_A + 1] + t1[1] + t2[1]
        W[i + 1, W_A + 2] = W[i, W_A + 2] + t1[2] + t2[2]
        wpx, wpy, wpz = wx, wy, wz
        dwpx, dwpy, dwpz = dwx, dwy, dwz
    # backward pass: force F_i and moment N_i (about o[i]) that link i-1 applies on link i
    fx = fy = fz = 0.0
    mx = my = mz = 0.0
    for i in range(N - 1, -1, -1):
        m_i = P[i, L_MASS]
        rcx = W[i, W_C] - W[i, W_O]
        rcy = W[i, W_C + 1] - W[i, W_O + 1]
        rcz = W[i, W_C + 2] - W[i, W_O + 2]
        wx = W[i, W_W]
        wy = W[i, W_W + 1]
        wz = W[i, W_W + 2]
        dwx = W[i, W_DW]
        dwy = W[i, W_DW + 1]
        dwz = W[i, W_DW + 2]
        t1 = _cross(dwx, dwy, dwz, rcx, rcy, rcz)
        u = _cross(wx, wy, wz, rcx, rcy, rcz)
        t2 = _cross(wx, wy, wz, u[0], u[1], u[2])
        Fx = m_i * (W[i, W_A] + t1[0] + t2[0])
        Fy = m_i * (W[i, W_A + 1] + t1[1] + t2[1])
        Fz = m_i * (W[i, W_A + 2] + t1[2] + t2[2])
        I00 = W[i, W_I]
        I01 = W[i, W_I + 1]
        I02 = W[i, W_I + 2]
        I11 = W[i, W_I + 4]
        I12 = W[i, W_I + 5]
        I22 = W[i, W_I + 8]
        Iwx = I00 * wx + I01 * wy + I02 * wz
        Iwy = I01 * wx + I11 * wy + I12 * wz
        Iwz = I02 * wx + I12 * wy + I22 * wz
        gyro = _cross(wx, wy, wz, Iwx, Iwy, Iwz)
        Nx = I00 * dwx + I01 * dwy + I02 * dwz + gyro[0]
        Ny = I01 * dwx + I11 * dwy + I12 * dwz + gyro[1]
        Nz = I02 * dwx + I12 * dwy + I22 * dwz + gyro[2]
        # moment about o[i]: own (about COM) + r_c x F + child moment + r_child x f_child
        rc = _cross(rcx, rcy, rcz, Fx, Fy, Fz)
        rox = W[i + 1, W_O] - W[i, W_O]
        roy = W[i + 1, W_O + 1] - W[i, W_O + 1]
        roz = W[i + 1, W_O + 2] - W[i, W_O + 2]
        rf = _cross(rox, roy, roz, fx, fy, fz)
        mx = Nx + rc[0] + mx + rf[0]
        my = Ny + rc[1] + my + rf[1]
        mz = Nz + rc[2] + mz + rf[2]
        fx = Fx + fx
        fy = Fy + fy
        fz = Fz + fz
        k = active[i]
        if k >= 0:
            tau[k] = W[i, W_R + 2] * mx + W[i, W_R + 5] * my + W[i, W_R + 8] * mz


@jit_inline
def nb_mass_matrix(arm, wk, M):
    """Joint-space inertia ``M(q)`` (n, n), Property 2; needs `nb_kinematics`.

    Composite-rigid-body algorithm in the base frame: for joint j with axis ``z_j`` at
    ``o_j`` and the composite body of links j..N (mass ``m``, first moment ``s = sum m_k
    c_k`` and inertia ``J_0`` about the base origin), unit acceleration of joint j needs
    the force ``f = z_j x (s - m o_j)`` and the moment about the base origin
    ``n_0 = J_0 z_j - s x (z_j x o_j)``; then ``M[i, j] = z_i . (n_0 - o_i x f)``, i <= j.
    """
    P = arm.link
    active = arm.active
    W = wk.W
    N = P.shape[0]
    mc = 0.0
    sx = sy = sz = 0.0
    J00 = J01 = J02 = J11 = J12 = J22 = 0.0
    for j in range(N - 1, -1, -1):
        m = P[j, L_MASS]
        cx = W[j, W_C]
        cy = W[j, W_C + 1]
        cz = W[j, W_C + 2]
        mc += m
        sx += m * cx
        sy += m * cy
        sz += m * cz
        J00 += W[j, W_I] + m * (cy * cy + cz * cz)
        J11 += W[j, W_I + 4] + m * (cx * cx + cz * cz)
        J22 += W[j, W_I + 8] + m * (cx * cx + cy * cy)
        J01 += W[j, W_I + 1] - m * cx * cy
        J02 += W[j, W_I + 2] - m * cx * cz
        J12 += W[j, W_I + 5] - m * cy * cz
        kj = active[j]
        if kj < 0:
            continue
        zx = W[j, W_R + 2]
        zy = W[j, W_R + 5]
        zz = W[j, W_R + 8]
        ox = W[j, W_O]
        oy = W[j, W_O + 1]
        oz = W[j, W_O + 2]
        fx, fy, fz = _cross(zx, zy, zz, sx - mc * ox, sy - mc * oy, sz - mc * oz)
        zox, zoy, zoz = _cross(zx, zy, zz, ox, oy, oz)
        t = _cross(sx, sy, sz, zox, zoy, zoz)
        nx = J00 * zx + J01 * zy + J02 * zz - t[0]
        ny = J01 * zx + J11 * zy + J12 * zz - t[1]
        nz = J02 * zx + J12 * zy + J22 * zz - t[2]
        for i in range(j + 1):
            ki = active[i]
            if ki < 0:
                continue
            of = _cross(W[i, W_O], W[i, W_O + 1], W[i, W_O + 2], fx, fy, fz)
            val = (W[i, W_R + 2] * (nx - of[0]) + W[i, W_R + 5] * (ny - of[1])
                   + W[i, W_R + 8] * (nz - of[2]))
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

    ``C[:, j] = (h(qd + e_j) - h(qd) - h(e_j)) / 2`` with ``h`` the gravity-free velocity
    product; exact because ``h`` is a quadratic form.
    """
    n = C.shape[0]
    tmp = wk.tmp_n
    zero = tmp[0]
    v = tmp[1]
    h0 = tmp[2]
    h1 = tmp[3]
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


@jit_inline
def nb_fk(arm, wk, x):
    """End-effector position (origin of the last DH frame) (3,); needs `nb_kinematics`."""
    N = arm.link.shape[0]
    W = wk.W
    for r in range(3):
        x[r] = W[N, W_O + r]


@jit_inline
def nb_jacobian(arm, wk, J):
    """Position Jacobian ``d fk / d q`` (3, n): column = ``z_{i-1} x (o_N - o_{i-1})``."""
    active = arm.active
    W = wk.W
    N = active.shape[0]
    for i in range(N):
        k = active[i]
        if k < 0:
            continue
        c = _cross(W[i, W_R + 2], W[i, W_R + 5], W[i, W_R + 8], W[N, W_O] - W[i, W_O],
                   W[N, W_O + 1] - W[i, W_O + 1], W[N, W_O + 2] - W[i, W_O + 2])
        J[0, k] = c[0]
        J[1, k] = c[1]
        J[2, k] = c[2]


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
        link = np.zeros((N, L_WIDTH))
        link[:, L_A], link[:, L_ALPHA], link[:, L_D], link[:, L_OFF] = a_arr, alpha_arr, d_arr, off
        link[:, L_CA], link[:, L_SA] = np.cos(alpha_arr), np.sin(alpha_arr)
        link[:, L_MASS] = m
        link[:, L_COM:L_COM + 3] = c
        link[:, L_INERTIA:L_INERTIA + 9] = inertia_arr.reshape(N, 9)
        link[:, L_DAMP] = damp
        base = np.concatenate([np.eye(3).ravel(), np.zeros(3)])
        data = ArmData(link=link, active=np.arange(N, dtype=np.int64), base=base, gravity=g)
        return cls(data)

    # ---- structure -------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of active (unlocked) joints."""
        return int(np.sum(self.data.active >= 0))

    @property
    def n_links(self) -> int:
        return int(self.data.link.shape[0])

    # named views of the flat parameters (read-only use)
    @property
    def dh(self) -> np.ndarray:
        """(N, 4) [a, alpha, d, theta_offset]."""
        return self.data.link[:, [L_A, L_ALPHA, L_D, L_OFF]]

    @property
    def mass(self) -> np.ndarray:
        return self.data.link[:, L_MASS]

    @property
    def com(self) -> np.ndarray:
        return self.data.link[:, L_COM:L_COM + 3]

    @property
    def inertia(self) -> np.ndarray:
        return self.data.link[:, L_INERTIA:L_INERTIA + 9].reshape(-1, 3, 3)

    @property
    def gravity(self) -> np.ndarray:
        return self.data.gravity

    @property
    def base_position(self) -> np.ndarray:
        return self.data.base[9:12]

    def lock(self, joints: dict[int, float]) -> SerialArm:
        """Return a copy with the given joints (indices in the full chain) fixed at angles (rad).

        The paper locks joint 1 of its 3-DOF arm: ``arm.lock({0: 0.0})``.
        """
        active = self.data.active.copy()
        link = self.data.link.copy()
        for j, angle in joints.items():
            if not 0 <= j < self.n_links:
                raise ValueError(f"lock: joint {j} does not exist (chain has {self.n_links})")
            if not np.isfinite(angle):
                raise ValueError(f"lock: joint {j} angle must be finite")
            active[j] = -1
            link[j, L_QLOCK] = float(angle)
        if not np.any(active >= 0):
            raise ValueError("lock: at least one joint must stay active")
        # Leading locked links never move: fold their transforms into the base so that the
        # kernel does not spend work on them (their mass carries no dynamics).
        base = self.data.base
        R, p = base[:9].reshape(3, 3).copy(), base[9:].copy()
        first = int(np.argmax(active >= 0))
        for i in range(first):
            Ri, pi = _dh_transform(link[i, L_A], link[i, L_ALPHA], link[i, L_D],
                                   link[i, L_OFF] + link[i, L_QLOCK])
            p = p + R @ pi
            R = R @ Ri
        active = active[first:]
        active[active >= 0] = np.arange(int(np.sum(active >= 0)))
        return SerialArm(self.data._replace(link=link[first:].copy(), active=active,
                                            base=np.concatenate([R.ravel(), p])))

    def with_masses(self, scale: float) -> SerialArm:
        """Copy with every link mass and inertia scaled (model-mismatch studies)."""
        if not (np.isfinite(scale) and scale > 0):
            raise ValueError("scale: must be a positive finite number")
        link = self.data.link.copy()
        link[:, L_MASS] *= scale
        link[:, L_INERTIA:L_INERTIA + 9] *= scale
        return SerialArm(self.data._replace(link=link))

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
        return joint_damping(self.data)

    def energy(self, q, qd) -> tuple[float, float]:
        """(kinetic, potential) energy, J. Potential is ``-sum m_i g . c_i``."""
        wk = self._kin(q)
        M = np.zeros((self.n, self.n))
        nb_mass_matrix(self.data, wk, M)
        qd = self._q(qd, "qd")
        kin = 0.5 * qd @ M @ qd
        com_world = wk.W[:self.n_links, W_C:W_C + 3]
        pot = -float(np.sum(self.mass * (com_world @ self.data.gravity)))
        return float(kin), pot

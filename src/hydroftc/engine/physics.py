"""Generic physics of the engine on flat arrays: arm (4), actuators (5)-(7), (10), wall (1).

One implementation for any n: every function takes the parameter array ``p`` and the work
array ``w`` of `hydroftc.engine.layout` (float64, block offsets in the header of ``p``) plus
float64 vectors and scalars, allocates nothing, and is compiled by numba as a real call (no
named tuples, so no reference counting inside). The same functions are the reference of the
code generator (`hydroftc.engine.codegen`), which runs their Python source with symbolic
values to write a straight-line module per arm structure; hence two rules for this file:

* a branch may test only structure (sizes, which joints are active, actuator kind, wall on,
  with_gravity); a branch on a run-time value lives in one of the small scalar functions
  listed in `BRANCHING_PRIMITIVES`, which the generated code calls as they are;
* only ``np.sqrt``, ``np.uintp`` (`_at`) and arithmetic on scalars; cos and sin come from
  the primitives ``cos_sin_tab`` (`hydroftc._trig`: inline, no libm call) and
  ``_cos_sin_near``, which return a pair (`PAIR_PRIMITIVES`).

Equations (see `hydroftc.model.arm`, `hydroftc.model.hydraulics`, `hydroftc.model.plant`)::

    M(q) q'' + C(q, q') q' + G(q) + D q' + Delta = tau + J(q)^T F_ext       (4)
    tau_i = dx_a/dq (A1 P1 - A2 P2)                                         (5)
    P1' = beta / V1 (Q1 - A1 dx_a/dq q' - C_leak (P1 - P2)), P2' likewise   (6)
    Q1, Q2 from the valve orifice law with spool x_v = K_v sat(u)           (7)
    x3' = f + g u - x_l,  x3 = A1 P1 - A2 P2                                (10)

The state is ``x = [q (n) rad, qd (n) rad/s, P1 (n) Pa, P2 (n) Pa]``; M is solved with an
LDL^T factorisation (no square roots).
"""

from __future__ import annotations

import numpy as np

from .._jit import jit, unlikely
from .._trig import add_small_angle, cos_sin_tab
from ..model.arm import (
    L_A,
    L_CA,
    L_COM,
    L_D,
    L_INERTIA,
    L_MASS,
    L_OFF,
    L_QLOCK,
    L_SA,
    L_WIDTH,
    W_A,
    W_C,
    W_DW,
    W_I,
    W_O,
    W_R,
    W_W,
    W_WIDTH,
)
from ..model.environment import E_DE, E_KE, E_MU, E_NX, E_NY, E_NZ, E_OFFSET, E_ON, E_VEPS
from ..model.hydraulics import (
    H_A1,
    H_A2,
    H_BETA,
    H_CLEAK,
    H_DPLAM,
    H_KIND,
    H_KV,
    H_LRET,
    H_PHI,
    H_PMAX,
    H_PMIN,
    H_PS,
    H_PT,
    H_QC,
    H_R1,
    H_R2,
    H_UMAX,
    H_V10,
    H_V20,
    KIND_ROTARY,
    N_H,
)
from .layout import (
    P_ACTIVE,
    P_BASE,
    P_DAMP,
    P_GRAV,
    P_HYD,
    P_LINK,
    P_N,
    P_NLINK,
    P_ORIFICE,
    P_WALL,
    W_F,
    W_FLAG,
    W_FRAME,
    W_H,
    W_J,
    W_K1,
    W_K2,
    W_K3,
    W_K4,
    W_LDL,
    W_M,
    W_Q,
    W_QD,
    W_QDD,
    W_RHS,
    W_TAU,
    W_TAU_DIST,
    W_TMP,
    W_TRIG,
    W_TRIG0,
    W_V,
    W_X,
    W_XS,
)

__all__ = [
    "BRANCHING_PRIMITIVES", "NEAR_STEP", "joint_trig", "joint_trig_near", "frames",
    "kinematics", "fk", "jacobian", "jacobian_dot_qd", "rnea", "bias", "gravity",
    "passivity_torque", "mass_matrix", "ldl_factor", "ldl_solve", "geometry", "valve_flows",
    "chamber_rates", "actuator_torque", "x3_drift", "x3_terms", "valve_x3_rate", "valve_command",
    "wall_force",
    "plant_outputs", "plant_rhs", "rk4_step", "controller_terms", "model_acceleration",
]

# Scalar functions with a branch on a run-time value: the code generator emits calls to them.
BRANCHING_PRIMITIVES = ("_signed_root", "_root_select", "_root_select_ge", "_saturate",
                        "_limit_rate", "_floor", "_wall_normal", "_flag_not_positive", "_clip",
                        "_cos_sin_near", "cos_sin_tab")
# Those of them that return a pair (cos, sin).
PAIR_PRIMITIVES = ("_cos_sin_near", "cos_sin_tab")

# `_cos_sin_near`: the largest angle step (rad) taken by angle addition from a given angle.
# Below it the truncated series of sin d and 1 - cos d are exact to far below rounding (their
# first omitted terms, d^7/5040 and d^8/40320, are under 2e-18 at 1e-2); above it the table
# of `hydroftc._trig` is used.
NEAR_STEP = 1e-2


# ---- indexing ------------------------------------------------------------------------------
@jit
def _at(p, k):
    """``p[k]`` for an index that is >= 0 by construction (a layout offset read from p plus
    a column): indexed as unsigned, so compiled code skips numba's wrap-around of negative
    indices, a compare and a select per read (about 200 instructions of a case-1 step)."""
    return p[np.uintp(k)]


# ---- branching primitives (scalars only) ---------------------------------------------------
@jit
def _signed_root(dp, dp_lam):
    """``sign(dp) sqrt(|dp|)``, linear for ``|dp| < dp_lam`` (continuous there), Pa^0.5."""
    if dp >= dp_lam:
        return np.sqrt(dp)
    if dp <= -dp_lam:
        return -np.sqrt(-dp)
    return dp / np.sqrt(dp_lam)


@jit
def _root_select(s, a, b, dp_lam):
    """`_signed_root` of ``a`` when ``s > 0`` (spool open to supply on side 1), else of ``b``."""
    if s > 0.0:
        return _signed_root(a, dp_lam)
    return _signed_root(b, dp_lam)


@jit
def _root_select_ge(s, a, b, dp_lam):
    """`_signed_root` of ``a`` when ``s >= 0``, else of ``b``."""
    if s >= 0.0:
        return _signed_root(a, dp_lam)
    return _signed_root(b, dp_lam)


@jit
def _saturate(u, umax):
    """``u`` clipped to ``[-umax, umax]``."""
    if u > umax:
        return umax
    if u < -umax:
        return -umax
    return u


@jit
def _limit_rate(pr, rate, pmin, pmax):
    """Pressure-limit model of (6): no decrease at ``pmin`` (cavitation), no increase at
    ``pmax`` (relief)."""
    if (pr <= pmin and rate < 0.0) or (pr >= pmax and rate > 0.0):
        return 0.0
    return rate


@jit
def _floor(x, lo):
    """``max(x, lo)``."""
    if x < lo:
        return lo
    return x


@jit
def _wall_normal(pen, vn, ke, de):
    """Normal wall force ``K_e pen + D_e max(0, -vn)`` in contact (pen > 0, force > 0), else 0."""
    if pen <= 0.0:
        return 0.0
    damp = -vn if vn < 0.0 else 0.0
    fn = ke * pen + de * damp
    if fn <= 0.0:
        return 0.0
    return fn


@jit
def _clip(x, lo, hi):
    """``x`` projected onto ``[lo, hi]`` (lo tested first)."""
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


@jit
def _flag_not_positive(flag, d):
    """1.0 when the pivot ``d`` is not > 0 (M not positive definite), else ``flag``."""
    if not d > 0.0:
        return 1.0
    return flag


@jit
def _cos_sin_near(th, d, c0, s0):
    """``cos(th), sin(th)`` for ``th = th0 + d`` from ``c0, s0 = cos(th0), sin(th0)``: angle
    addition (`hydroftc._trig.add_small_angle`) when ``|d| <= NEAR_STEP``, else the table's
    (`hydroftc._trig.cos_sin_tab`)."""
    if unlikely(not abs(d) <= NEAR_STEP):  # (a nan d too) a step far larger than RK4's
        return cos_sin_tab(th)
    return add_small_angle(c0, s0, d)


@jit
def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


# ---- rigid body, eq. (4) -------------------------------------------------------------------
@jit
def _dh_angle(p, i, q):
    """DH angle ``theta_i = offset_i + q_k`` of link i (the locked angle for a locked link)."""
    li = int(p[P_LINK]) + i * L_WIDTH
    k = int(p[int(p[P_ACTIVE]) + i])
    return p[li + L_OFF] + (q[k] if k >= 0 else p[li + L_QLOCK])


@jit
def joint_trig(p, w, q):
    """``cos, sin`` of each link's DH angle (`_dh_angle`) at joint angles ``q`` (n,) rad into
    w's TRIG block (2N)."""
    ot = int(p[W_TRIG])
    for i in range(int(p[P_NLINK])):
        c, s = cos_sin_tab(_dh_angle(p, i, q))  # inline, no libm call
        w[ot + 2 * i] = c
        w[ot + 2 * i + 1] = s


@jit
def joint_trig_near(p, w, q, q0):
    """`joint_trig` at ``q`` from TRIG0, which holds it at ``q0``: by angle addition for each
    joint with ``|q_k - q0_k| <= NEAR_STEP`` (`_cos_sin_near`), else from `joint_trig`'s
    table; a locked link's values are copied. Within an RK4 step the stage angles differ
    from the step's start by ``dt qd / 2`` or ``dt qd``: the table at all four stages cost
    400 more instructions a case-1 step (measured with the table's first, divided series:
    docs/performance.md, eleventh stop; not measured again since)."""
    oa = int(p[P_ACTIVE])
    ot = int(p[W_TRIG])
    o0 = int(p[W_TRIG0])
    for i in range(int(p[P_NLINK])):
        c0 = w[o0 + 2 * i]
        s0 = w[o0 + 2 * i + 1]
        if int(p[oa + i]) >= 0:
            th = _dh_angle(p, i, q)
            d = th - _dh_angle(p, i, q0)  # exact for th, th0 within 2x (Sterbenz)
            c, s = _cos_sin_near(th, d, c0, s0)
            w[ot + 2 * i] = c
            w[ot + 2 * i + 1] = s
        else:
            w[ot + 2 * i] = c0
            w[ot + 2 * i + 1] = s0


@jit
def kinematics(p, w, q):
    """Frame poses, COM positions and base-frame inertias at joint angles ``q`` (n,) rad.

    Writes w's TRIG block (`joint_trig`) and the W_R, W_O (frames 0..N) and W_C, W_I (links
    0..N-1) columns of its FRAME block (`frames`).
    """
    joint_trig(p, w, q)
    frames(p, w)


@jit
def frames(p, w):
    """The FRAME block of `kinematics` from the joint angles' cos and sin in w's TRIG block.

    Standard DH: ``A_i = Rot_z(theta_i) Trans_z(d_i) Trans_x(a_i) Rot_x(alpha_i)``.
    """
    N = int(p[P_NLINK])
    ol = int(p[P_LINK])
    ob = int(p[P_BASE])
    of = int(p[W_FRAME])
    ot = int(p[W_TRIG])
    for r in range(9):
        w[of + W_R + r] = p[ob + r]
    for r in range(3):
        w[of + W_O + r] = p[ob + 9 + r]
    for i in range(N):
        li = ol + i * L_WIDTH
        fi = of + i * W_WIDTH  # frame i (and link i's COM and inertia)
        fj = fi + W_WIDTH  # frame i + 1
        a = p[li + L_A]
        ca = p[li + L_CA]
        sa = p[li + L_SA]
        d = p[li + L_D]
        ct = w[ot + 2 * i]
        st = w[ot + 2 * i + 1]
        l00 = ct
        l01 = -st * ca
        l02 = st * sa
        l10 = st
        l11 = ct * ca
        l12 = -ct * sa
        l21 = sa
        l22 = ca
        px = a * ct
        py = a * st
        for r in range(3):
            r0 = w[fi + W_R + 3 * r]
            r1 = w[fi + W_R + 3 * r + 1]
            r2 = w[fi + W_R + 3 * r + 2]
            w[fj + W_R + 3 * r] = r0 * l00 + r1 * l10
            w[fj + W_R + 3 * r + 1] = r0 * l01 + r1 * l11 + r2 * l21
            w[fj + W_R + 3 * r + 2] = r0 * l02 + r1 * l12 + r2 * l22
            w[fj + W_O + r] = w[fi + W_O + r] + r0 * px + r1 * py + r2 * d
        for r in range(3):
            w[fi + W_C + r] = (w[fj + W_O + r]
                               + w[fj + W_R + 3 * r] * p[li + L_COM]
                               + w[fj + W_R + 3 * r + 1] * p[li + L_COM + 1]
                               + w[fj + W_R + 3 * r + 2] * p[li + L_COM + 2])
        # I_base = R I R^T in two products: A = R I (stored in the W_I columns), then A R^T
        for r in range(3):
            for c in range(3):
                acc = 0.0
                for u in range(3):
                    acc += w[fj + W_R + 3 * r + u] * p[li + L_INERTIA + 3 * u + c]
                w[fi + W_I + 3 * r + c] = acc
        for r in range(3):
            a0 = w[fi + W_I + 3 * r]
            a1 = w[fi + W_I + 3 * r + 1]
            a2 = w[fi + W_I + 3 * r + 2]
            for c in range(r, 3):
                w[fi + W_I + 3 * r + c] = (a0 * w[fj + W_R + 3 * c] + a1 * w[fj + W_R + 3 * c + 1]
                                           + a2 * w[fj + W_R + 3 * c + 2])
        for r in range(3):
            for c in range(r):
                w[fi + W_I + 3 * r + c] = w[fi + W_I + 3 * c + r]


@jit
def fk(p, w):
    """End-effector position (origin of the last DH frame) into w's X block (3,) m."""
    of = int(p[W_FRAME]) + int(p[P_NLINK]) * W_WIDTH
    ox = int(p[W_X])
    for r in range(3):
        w[ox + r] = w[of + W_O + r]


@jit
def jacobian(p, w):
    """Position Jacobian into w's J block (3 x n, row-major): ``z_{i-1} x (o_N - o_{i-1})``."""
    n = int(p[P_N])
    N = int(p[P_NLINK])
    oa = int(p[P_ACTIVE])
    of = int(p[W_FRAME])
    oe = of + N * W_WIDTH
    oj = int(p[W_J])
    for i in range(N):
        k = int(p[oa + i])
        if k < 0:
            continue
        fi = of + i * W_WIDTH
        c = _cross(w[fi + W_R + 2], w[fi + W_R + 5], w[fi + W_R + 8],
                   w[oe + W_O] - w[fi + W_O], w[oe + W_O + 1] - w[fi + W_O + 1],
                   w[oe + W_O + 2] - w[fi + W_O + 2])
        w[oj + k] = c[0]
        w[oj + n + k] = c[1]
        w[oj + 2 * n + k] = c[2]


@jit
def rnea(p, w, qd, qdd, with_gravity, tau):
    """Inverse dynamics ``tau = M qdd + C qd + G`` (G only if ``with_gravity``), eq. (4).

    qd, qdd, tau: (n,) rad/s, rad/s^2, N m. Needs `kinematics` at the same q; writes the
    W_W, W_DW, W_A columns of the FRAME block. Damping is not included.
    """
    N = int(p[P_NLINK])
    oa = int(p[P_ACTIVE])
    ol = int(p[P_LINK])
    og = int(p[P_GRAV])
    of = int(p[W_FRAME])
    gx = p[og] if with_gravity else 0.0
    gy = p[og + 1] if with_gravity else 0.0
    gz = p[og + 2] if with_gravity else 0.0
    w[of + W_A] = -gx
    w[of + W_A + 1] = -gy
    w[of + W_A + 2] = -gz
    wpx = 0.0
    wpy = 0.0
    wpz = 0.0
    dwpx = 0.0
    dwpy = 0.0
    dwpz = 0.0
    for i in range(N):
        fi = of + i * W_WIDTH
        fj = fi + W_WIDTH
        zx = w[fi + W_R + 2]
        zy = w[fi + W_R + 5]
        zz = w[fi + W_R + 8]
        k = int(p[oa + i])
        v = qd[k] if k >= 0 else 0.0
        acc = qdd[k] if k >= 0 else 0.0
        wx = wpx + zx * v
        wy = wpy + zy * v
        wz = wpz + zz * v
        cx, cy, cz = _cross(wpx, wpy, wpz, zx * v, zy * v, zz * v)
        dwx = dwpx + zx * acc + cx
        dwy = dwpy + zy * acc + cy
        dwz = dwpz + zz * acc + cz
        w[fi + W_W] = wx
        w[fi + W_W + 1] = wy
        w[fi + W_W + 2] = wz
        w[fi + W_DW] = dwx
        w[fi + W_DW + 1] = dwy
        w[fi + W_DW + 2] = dwz
        rx = w[fj + W_O] - w[fi + W_O]
        ry = w[fj + W_O + 1] - w[fi + W_O + 1]
        rz = w[fj + W_O + 2] - w[fi + W_O + 2]
        t1 = _cross(dwx, dwy, dwz, rx, ry, rz)
        u = _cross(wx, wy, wz, rx, ry, rz)
        t2 = _cross(wx, wy, wz, u[0], u[1], u[2])
        w[fj + W_A] = w[fi + W_A] + t1[0] + t2[0]
        w[fj + W_A + 1] = w[fi + W_A + 1] + t1[1] + t2[1]
        w[fj + W_A + 2] = w[fi + W_A + 2] + t1[2] + t2[2]
        wpx = wx
        wpy = wy
        wpz = wz
        dwpx = dwx
        dwpy = dwy
        dwpz = dwz
    # backward pass: force f and moment m (about o_i) that link i-1 applies on link i
    fx = 0.0
    fy = 0.0
    fz = 0.0
    mx = 0.0
    my = 0.0
    mz = 0.0
    for i in range(N - 1, -1, -1):
        fi = of + i * W_WIDTH
        fj = fi + W_WIDTH
        m_i = p[ol + i * L_WIDTH + L_MASS]
        rcx = w[fi + W_C] - w[fi + W_O]
        rcy = w[fi + W_C + 1] - w[fi + W_O + 1]
        rcz = w[fi + W_C + 2] - w[fi + W_O + 2]
        wx = w[fi + W_W]
        wy = w[fi + W_W + 1]
        wz = w[fi + W_W + 2]
        dwx = w[fi + W_DW]
        dwy = w[fi + W_DW + 1]
        dwz = w[fi + W_DW + 2]
        t1 = _cross(dwx, dwy, dwz, rcx, rcy, rcz)
        u = _cross(wx, wy, wz, rcx, rcy, rcz)
        t2 = _cross(wx, wy, wz, u[0], u[1], u[2])
        Fx = m_i * (w[fi + W_A] + t1[0] + t2[0])
        Fy = m_i * (w[fi + W_A + 1] + t1[1] + t2[1])
        Fz = m_i * (w[fi + W_A + 2] + t1[2] + t2[2])
        I00 = w[fi + W_I]
        I01 = w[fi + W_I + 1]
        I02 = w[fi + W_I + 2]
        I11 = w[fi + W_I + 4]
        I12 = w[fi + W_I + 5]
        I22 = w[fi + W_I + 8]
        Iwx = I00 * wx + I01 * wy + I02 * wz
        Iwy = I01 * wx + I11 * wy + I12 * wz
        Iwz = I02 * wx + I12 * wy + I22 * wz
        gyro = _cross(wx, wy, wz, Iwx, Iwy, Iwz)
        Nx = I00 * dwx + I01 * dwy + I02 * dwz + gyro[0]
        Ny = I01 * dwx + I11 * dwy + I12 * dwz + gyro[1]
        Nz = I02 * dwx + I12 * dwy + I22 * dwz + gyro[2]
        rc = _cross(rcx, rcy, rcz, Fx, Fy, Fz)
        rox = w[fj + W_O] - w[fi + W_O]
        roy = w[fj + W_O + 1] - w[fi + W_O + 1]
        roz = w[fj + W_O + 2] - w[fi + W_O + 2]
        rf = _cross(rox, roy, roz, fx, fy, fz)
        mx = Nx + rc[0] + mx + rf[0]
        my = Ny + rc[1] + my + rf[1]
        mz = Nz + rc[2] + mz + rf[2]
        fx = Fx + fx
        fy = Fy + fy
        fz = Fz + fz
        k = int(p[oa + i])
        if k >= 0:
            tau[k] = w[fi + W_R + 2] * mx + w[fi + W_R + 5] * my + w[fi + W_R + 8] * mz


@jit
def jacobian_dot_qd(p, w, qd, out):
    """``Jdot(q, qd) qd`` (3,) m/s^2 into out: end-effector acceleration at zero joint
    acceleration, from the gravity-free RNEA forward pass; needs `kinematics`. Uses TMP rows
    0 and 3 (the torques of that pass are discarded)."""
    n = int(p[P_N])
    ot = int(p[W_TMP])
    oe = int(p[W_FRAME]) + int(p[P_NLINK]) * W_WIDTH
    for j in range(n):
        w[ot + j] = 0.0
    rnea(p, w, qd, w[ot:ot + n], False, w[ot + 3 * n:ot + 4 * n])
    for r in range(3):
        out[r] = w[oe + W_A + r]


@jit
def bias(p, w, qd):
    """``h = C(q, qd) qd + G(q)`` (n,) N m into w's H block; needs `kinematics`. Uses TMP row 0."""
    n = int(p[P_N])
    ot = int(p[W_TMP])
    oh = int(p[W_H])
    for j in range(n):
        w[ot + j] = 0.0
    rnea(p, w, qd, w[ot:ot + n], True, w[oh:oh + n])


@jit
def gravity(p, w, out):
    """Gravity torque ``G(q)`` (n,) N m into ``out``; needs `kinematics`. Uses TMP row 0."""
    n = int(p[P_N])
    ot = int(p[W_TMP])
    for j in range(n):
        w[ot + j] = 0.0
    rnea(p, w, w[ot:ot + n], w[ot:ot + n], True, out)


@jit
def passivity_torque(p, w, qd, v, a, out):
    """``M(q) a + C(q, qd) v + G(q)`` (n,) N m into ``out``, Christoffel C, four RNEA passes.

    ``C(q, qd) v = (h(qd + v) - h(qd) - h(v)) / 2`` with the gravity-free velocity product h,
    and ``M a + G = RNEA(q, 0, a)``: the FBSMC's (30). Needs `kinematics`; TMP rows 0-2.
    """
    n = int(p[P_N])
    ot = int(p[W_TMP])
    zero = w[ot:ot + n]
    s = w[ot + n:ot + 2 * n]
    hs = w[ot + 2 * n:ot + 3 * n]
    for j in range(n):
        zero[j] = 0.0
        s[j] = qd[j] + v[j]
    rnea(p, w, s, zero, False, hs)
    for j in range(n):
        out[j] = 0.5 * hs[j]
    rnea(p, w, qd, zero, False, hs)
    for j in range(n):
        out[j] -= 0.5 * hs[j]
    rnea(p, w, v, zero, False, hs)
    for j in range(n):
        out[j] -= 0.5 * hs[j]
    rnea(p, w, zero, a, True, hs)
    for j in range(n):
        out[j] += hs[j]


@jit
def mass_matrix(p, w):
    """Joint-space inertia ``M(q)`` (n x n, row-major) into w's M block; needs `kinematics`.

    Composite-rigid-body algorithm in the base frame (as `hydroftc.model.arm.nb_mass_matrix`):
    for joint j with axis ``z_j`` at ``o_j`` and the composite body of links j..N (mass m,
    first moment s, inertia J_0 about the base origin), ``f = z_j x (s - m o_j)``,
    ``n_0 = J_0 z_j - s x (z_j x o_j)`` and ``M[i, j] = z_i . (n_0 - o_i x f)``, i <= j.
    """
    n = int(p[P_N])
    N = int(p[P_NLINK])
    oa = int(p[P_ACTIVE])
    ol = int(p[P_LINK])
    of = int(p[W_FRAME])
    oM = int(p[W_M])
    mc = 0.0
    sx = 0.0
    sy = 0.0
    sz = 0.0
    J00 = 0.0
    J01 = 0.0
    J02 = 0.0
    J11 = 0.0
    J12 = 0.0
    J22 = 0.0
    for j in range(N - 1, -1, -1):
        fjj = of + j * W_WIDTH
        m = p[ol + j * L_WIDTH + L_MASS]
        cx = w[fjj + W_C]
        cy = w[fjj + W_C + 1]
        cz = w[fjj + W_C + 2]
        mc += m
        sx += m * cx
        sy += m * cy
        sz += m * cz
        J00 += w[fjj + W_I] + m * (cy * cy + cz * cz)
        J11 += w[fjj + W_I + 4] + m * (cx * cx + cz * cz)
        J22 += w[fjj + W_I + 8] + m * (cx * cx + cy * cy)
        J01 += w[fjj + W_I + 1] - m * cx * cy
        J02 += w[fjj + W_I + 2] - m * cx * cz
        J12 += w[fjj + W_I + 5] - m * cy * cz
        kj = int(p[oa + j])
        if kj < 0:
            continue
        zx = w[fjj + W_R + 2]
        zy = w[fjj + W_R + 5]
        zz = w[fjj + W_R + 8]
        ox = w[fjj + W_O]
        oy = w[fjj + W_O + 1]
        oz = w[fjj + W_O + 2]
        fx, fy, fz = _cross(zx, zy, zz, sx - mc * ox, sy - mc * oy, sz - mc * oz)
        zox, zoy, zoz = _cross(zx, zy, zz, ox, oy, oz)
        t = _cross(sx, sy, sz, zox, zoy, zoz)
        nx = J00 * zx + J01 * zy + J02 * zz - t[0]
        ny = J01 * zx + J11 * zy + J12 * zz - t[1]
        nz = J02 * zx + J12 * zy + J22 * zz - t[2]
        for i in range(j + 1):
            ki = int(p[oa + i])
            if ki < 0:
                continue
            fii = of + i * W_WIDTH
            o = _cross(w[fii + W_O], w[fii + W_O + 1], w[fii + W_O + 2], fx, fy, fz)
            val = (w[fii + W_R + 2] * (nx - o[0]) + w[fii + W_R + 5] * (ny - o[1])
                   + w[fii + W_R + 8] * (nz - o[2]))
            w[oM + ki * n + kj] = val
            w[oM + kj * n + ki] = val


@jit
def ldl_factor(p, w):
    """Factor ``M = L D L^T`` (w's M block) into w's LDL block: unit-lower L below the diagonal,
    D on it. A pivot that is not > 0 sets w's FLAG to 1 (M not positive definite)."""
    n = int(p[P_N])
    oM = int(p[W_M])
    oL = int(p[W_LDL])
    of = int(p[W_FLAG])
    for j in range(n):
        d = w[oM + j * n + j]
        for k in range(j):
            d -= w[oL + j * n + k] * w[oL + j * n + k] * w[oL + k * n + k]
        w[oL + j * n + j] = d
        w[of] = _flag_not_positive(w[of], d)
        dinv = 1.0 / d
        for i in range(j + 1, n):
            s = w[oM + i * n + j]
            for k in range(j):
                s -= w[oL + i * n + k] * w[oL + j * n + k] * w[oL + k * n + k]
            w[oL + i * n + j] = s * dinv


@jit
def ldl_solve(p, w, b, x):
    """Solve ``L D L^T x = b`` (n,) with the factor of `ldl_factor` (b and x not aliased)."""
    n = int(p[P_N])
    oL = int(p[W_LDL])
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= w[oL + i * n + k] * x[k]
        x[i] = s
    for i in range(n):
        x[i] = x[i] / w[oL + i * n + i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= w[oL + k * n + i] * x[k]
        x[i] = s


# ---- actuators, eqs. (5)-(7), (10) ---------------------------------------------------------
@jit
def geometry(p, i, q):
    """Actuator displacement ``x_a`` (rad or m) and ``dx_a/dq`` (the paper's J_a) of joint i.

    Rotary: ``x_a = q - q_center``, 1. Cylinder: ``L = sqrt(r1^2 + r2^2 - 2 r1 r2 cos(q +
    phi))``, ``x_a = L - L_retracted``, ``dx_a/dq = r1 r2 sin(q + phi) / L``.
    """
    oh = int(p[P_HYD]) + i * N_H
    if _at(p, oh + H_KIND) == KIND_ROTARY:
        return q - _at(p, oh + H_QC), 1.0
    r1 = _at(p, oh + H_R1)
    r2 = _at(p, oh + H_R2)
    ang = q + _at(p, oh + H_PHI)
    ca, sa = cos_sin_tab(ang)
    L = _floor(np.sqrt(r1 * r1 + r2 * r2 - 2.0 * r1 * r2 * ca), 1e-12)
    return L - _at(p, oh + H_LRET), r1 * r2 * sa / L


@jit
def valve_flows(p, i, u, p1, p2):
    """Valve flows (7) of joint i: ``Q1`` into chamber 1, ``Q2`` out of chamber 2, m^3/s.

    u: valve input V (saturated to +-u_max); p1, p2: chamber pressures Pa.
    """
    oh = int(p[P_HYD]) + i * N_H
    xv = _at(p, oh + H_KV) * _saturate(u, _at(p, oh + H_UMAX))
    k = _orifice_factor(p, i) * xv
    lam = _at(p, oh + H_DPLAM)
    ps = _at(p, oh + H_PS)
    pt = _at(p, oh + H_PT)
    q1 = k * _root_select(xv, ps - p1, p1 - pt, lam)
    q2 = k * _root_select(xv, p2 - pt, ps - p2, lam)
    return q1, q2


@jit
def chamber_rates(p, i, q, qd, u, p1, p2):
    """Chamber pressure rates (6) of joint i with the cavitation/relief limits, Pa/s."""
    oh = int(p[P_HYD]) + i * N_H
    xa, dxdq = geometry(p, i, q)
    a1 = _at(p, oh + H_A1)
    a2 = _at(p, oh + H_A2)
    v1 = _at(p, oh + H_V10) + a1 * xa
    v2 = _at(p, oh + H_V20) - a2 * xa
    q1, q2 = valve_flows(p, i, u, p1, p2)
    leak = _at(p, oh + H_CLEAK) * (p1 - p2)
    beta = _at(p, oh + H_BETA)
    r1 = beta / v1 * (q1 - a1 * dxdq * qd - leak)
    r2 = beta / v2 * (-q2 + a2 * dxdq * qd + leak)
    pmin = _at(p, oh + H_PMIN)
    pmax = _at(p, oh + H_PMAX)
    return _limit_rate(p1, r1, pmin, pmax), _limit_rate(p2, r2, pmin, pmax)


@jit
def actuator_torque(p, i, q, p1, p2):
    """Joint torque (5) of joint i: ``dx_a/dq (A1 P1 - A2 P2)``, N m."""
    oh = int(p[P_HYD]) + i * N_H
    _, dxdq = geometry(p, i, q)
    return dxdq * (_at(p, oh + H_A1) * p1 - _at(p, oh + H_A2) * p2)


@jit
def x3_drift(p, i, q, qd):
    """Model terms of ``x3' = f + g u - x_l`` (10) for joint i that do not depend on the valve:
    returns ``(f, dx_a/dq, psi1, psi2)`` with ``psi_k = beta A_k / V_k`` (the rate of x3 per
    unit flow into chamber k) and ``f = -(A1 psi1 + A2 psi2) (dx_a/dq) qd``."""
    oh = int(p[P_HYD]) + i * N_H
    xa, dxdq = geometry(p, i, q)
    a1 = _at(p, oh + H_A1)
    a2 = _at(p, oh + H_A2)
    beta = _at(p, oh + H_BETA)
    psi1 = beta * a1 / (_at(p, oh + H_V10) + a1 * xa)
    psi2 = beta * a2 / (_at(p, oh + H_V20) - a2 * xa)
    f = -(a1 * psi1 + a2 * psi2) * dxdq * qd
    return f, dxdq, psi1, psi2


@jit
def _orifice_factor(p, i):
    """``C_d w sqrt(2 / rho)`` of the valve flows (7) of joint i (`layout.pack_params`)."""
    return _at(p, int(p[P_ORIFICE]) + i)


@jit
def x3_terms(p, i, q, qd, p1, p2, direction):
    """Terms of ``x3' = f + g u - x_l`` (10) for joint i; returns (f, g, x_l, psi).

    g is evaluated for the spool direction ``sign(u) = direction`` (>= 0: side 1 on supply).
    """
    oh = int(p[P_HYD]) + i * N_H
    f, _, psi1, psi2 = x3_drift(p, i, q, qd)
    k = _orifice_factor(p, i) * _at(p, oh + H_KV)
    lam = _at(p, oh + H_DPLAM)
    ps = _at(p, oh + H_PS)
    pt = _at(p, oh + H_PT)
    g = k * (psi1 * _root_select_ge(direction, ps - p1, p1 - pt, lam)
             + psi2 * _root_select_ge(direction, p2 - pt, ps - p2, lam))
    psi = psi1 + psi2
    xl = psi * _at(p, oh + H_CLEAK) * (p1 - p2)
    return f, g, xl, psi


@jit
def valve_x3_rate(p, i, q, u, p1, p2):
    """The valve part ``g u = psi1 Q1 + psi2 Q2`` of ``x3'`` (10), with the flows (7)."""
    _, _, psi1, psi2 = x3_drift(p, i, q, 0.0)
    q1, q2 = valve_flows(p, i, u, p1, p2)
    return psi1 * q1 + psi2 * q2


@jit
def valve_command(p, i, num, psi1, psi2, p1, p2):
    """The valve input of (31), ``u = sat(num / g)`` (0 where ``g <= 0``), and the valve
    part ``psi1 Q1 + psi2 Q2`` of ``x3'`` (10) that u gives; returns ``(u, rate)``.

    ``num`` is the numerator of (31); psi1, psi2 from `x3_drift`. The same arithmetic as
    `x3_terms` (g for the direction ``sign(num)``), `_saturate` and `valve_x3_rate`, with
    the orifice factor and the pressure roots computed once: the roots that g selects are
    those the flows select, since ``sign(u) = sign(num)`` (where u = 0 the flows are 0
    whichever root is taken).
    """
    oh = int(p[P_HYD]) + i * N_H
    c = _orifice_factor(p, i)
    lam = _at(p, oh + H_DPLAM)
    ps = _at(p, oh + H_PS)
    pt = _at(p, oh + H_PT)
    r1 = _root_select_ge(num, ps - p1, p1 - pt, lam)
    r2 = _root_select_ge(num, p2 - pt, ps - p2, lam)
    g = c * _at(p, oh + H_KV) * (psi1 * r1 + psi2 * r2)
    umax = _at(p, oh + H_UMAX)
    u = _saturate(num / g if g > 0.0 else 0.0, umax)
    k = c * (_at(p, oh + H_KV) * _saturate(u, umax))
    return u, psi1 * (k * r1) + psi2 * (k * r2)


# ---- wall, eq. (1) -------------------------------------------------------------------------
@jit
def wall_force(p, w):
    """Wall force on the end effector into w's F block (3,) N, from w's X and V blocks.

    ``f_n = K_e pen + D_e max(0, -n . V)`` in contact, ``F = f_n n - mu f_n v_t /
    sqrt(|v_t|^2 + v_eps^2)`` (see `hydroftc.model.environment`); 0 without contact.
    """
    ow = int(p[P_WALL])
    ox = int(p[W_X])
    ovv = int(p[W_V])
    oF = int(p[W_F])
    if _at(p, ow + E_ON) == 0.0:
        w[oF] = 0.0
        w[oF + 1] = 0.0
        w[oF + 2] = 0.0
        return
    nx = _at(p, ow + E_NX)
    ny = _at(p, ow + E_NY)
    nz = _at(p, ow + E_NZ)
    pen = _at(p, ow + E_OFFSET) - (nx * w[ox] + ny * w[ox + 1] + nz * w[ox + 2])
    vn = nx * w[ovv] + ny * w[ovv + 1] + nz * w[ovv + 2]
    fn = _wall_normal(pen, vn, _at(p, ow + E_KE), _at(p, ow + E_DE))
    tx = w[ovv] - vn * nx
    ty = w[ovv + 1] - vn * ny
    tz = w[ovv + 2] - vn * nz
    veps = _at(p, ow + E_VEPS)
    scale = _at(p, ow + E_MU) * fn / np.sqrt(tx * tx + ty * ty + tz * tz + veps * veps)
    w[oF] = fn * nx - scale * tx
    w[oF + 1] = fn * ny - scale * ty
    w[oF + 2] = fn * nz - scale * tz


# ---- plant ---------------------------------------------------------------------------------
@jit
def plant_outputs(p, w, x):
    """End-effector X (m), V (m/s), Jacobian J and wall force F (N) of state ``x`` (4n,) into w.

    Also leaves the frames of q in w (`kinematics`).
    """
    n = int(p[P_N])
    oq = int(p[W_Q])
    for i in range(n):
        w[oq + i] = x[i]
    kinematics(p, w, w[oq:oq + n])
    fk(p, w)
    jacobian(p, w)
    oj = int(p[W_J])
    ovv = int(p[W_V])
    for r in range(3):
        v = 0.0
        for j in range(n):
            v += w[oj + r * n + j] * x[n + j]
        w[ovv + r] = v
    wall_force(p, w)


@jit
def plant_rhs(p, w, x, u, dx):
    """Plant right-hand side ``dx = f(x, u)`` (4n,), eqs. (4)-(7) and (1).

    ``q' = qd``, ``qd' = M^-1 (tau + J^T F - h - D qd - Delta)`` with Delta read from w's
    TAU_DIST block, ``P1', P2'`` from (6). u: (n,) valve inputs V. Leaves TAU (and, with the
    wall on, X, V, J, F) of this state in w.
    """
    joint_trig(p, w, x)
    _rhs_at_trig(p, w, x, u, dx)


@jit
def _rhs_at_trig(p, w, x, u, dx):
    """`plant_rhs` with w's TRIG block already at the state's angles (`joint_trig` or
    `joint_trig_near`)."""
    n = int(p[P_N])
    oq = int(p[W_Q])
    oqd = int(p[W_QD])
    oh = int(p[W_H])
    orhs = int(p[W_RHS])
    oqdd = int(p[W_QDD])
    otau = int(p[W_TAU])
    odist = int(p[W_TAU_DIST])
    od = int(p[P_DAMP])
    for i in range(n):
        w[oq + i] = x[i]
        w[oqd + i] = x[n + i]
    frames(p, w)
    mass_matrix(p, w)
    bias(p, w, w[oqd:oqd + n])
    for i in range(n):
        p1 = x[2 * n + i]
        p2 = x[3 * n + i]
        q = x[i]
        qd = x[n + i]
        w[otau + i] = actuator_torque(p, i, q, p1, p2)
        r1, r2 = chamber_rates(p, i, q, qd, u[i], p1, p2)
        dx[2 * n + i] = r1
        dx[3 * n + i] = r2
    for i in range(n):
        w[orhs + i] = w[otau + i] - w[oh + i] - p[od + i] * x[n + i] - w[odist + i]
    if p[int(p[P_WALL]) + E_ON] != 0.0:
        fk(p, w)
        jacobian(p, w)
        oj = int(p[W_J])
        ovv = int(p[W_V])
        oF = int(p[W_F])
        for r in range(3):
            v = 0.0
            for j in range(n):
                v += w[oj + r * n + j] * x[n + j]
            w[ovv + r] = v
        wall_force(p, w)
        for i in range(n):
            w[orhs + i] += (w[oj + i] * w[oF] + w[oj + n + i] * w[oF + 1]
                            + w[oj + 2 * n + i] * w[oF + 2])
    ldl_factor(p, w)
    ldl_solve(p, w, w[orhs:orhs + n], w[oqdd:oqdd + n])
    for i in range(n):
        dx[i] = x[n + i]
        dx[n + i] = w[oqdd + i]


@jit
def rk4_step(p, w, x, u, dt):
    """Advance the plant state ``x`` (4n,) in place by one classical RK4 step of ``dt`` s.

    The valve input u (n,) V and w's TAU_DIST are held over the step (zero-order hold). Ends
    with the projection of the chamber pressures onto ``[p_min, p_max]`` (module
    `hydroftc.model.plant`: an RK4 step can pass a limit between its stage evaluations).
    Sets w's FLAG when M was not positive definite at a stage; other blocks of w are scratch.
    """
    m = 4 * int(p[P_N])
    o1 = int(p[W_K1])
    o2 = int(p[W_K2])
    o3 = int(p[W_K3])
    o4 = int(p[W_K4])
    oxs = int(p[W_XS])
    ot = int(p[W_TRIG])
    o0 = int(p[W_TRIG0])
    n2 = 2 * int(p[P_NLINK])
    xs = w[oxs:oxs + m]
    plant_rhs(p, w, x, u, w[o1:o1 + m])
    for j in range(n2):  # the angles' cos and sin at x, for the later stages
        w[o0 + j] = w[ot + j]
    for j in range(m):
        xs[j] = x[j] + 0.5 * dt * w[o1 + j]
    joint_trig_near(p, w, xs, x)
    _rhs_at_trig(p, w, xs, u, w[o2:o2 + m])
    for j in range(m):
        xs[j] = x[j] + 0.5 * dt * w[o2 + j]
    joint_trig_near(p, w, xs, x)
    _rhs_at_trig(p, w, xs, u, w[o3:o3 + m])
    for j in range(m):
        xs[j] = x[j] + dt * w[o3 + j]
    joint_trig_near(p, w, xs, x)
    _rhs_at_trig(p, w, xs, u, w[o4:o4 + m])
    for j in range(m):
        x[j] += dt / 6.0 * (w[o1 + j] + 2.0 * w[o2 + j] + 2.0 * w[o3 + j] + w[o4 + j])
    # cavitation floor and relief: every returned state has p_min <= P <= p_max, Pa (the
    # pressure limits of hydroftc.model.plant's docstring; the kernel's bounds check is exact)
    n = m // 4
    ohyd = int(p[P_HYD])
    for c in range(2 * n):
        row = ohyd + (c % n) * N_H
        x[2 * n + c] = _clip(x[2 * n + c], _at(p, row + H_PMIN), _at(p, row + H_PMAX))


# ---- fused model evaluations for the controller and the observers ---------------------------
@jit
def controller_terms(p, w, q, qd, v, a, out):
    """At (q, qd): frames, Jacobian (w's J) and ``M(q) a + C(q, qd) v + G(q)`` (n,) into out.

    The FBSMC's (30) with ``v = x2s`` and ``a = x2s'``; one call instead of `kinematics`,
    `jacobian` and `passivity_torque`. Uses TMP rows 0-2 and Q.
    """
    _controller_terms(p, w, q, qd, v, a, out, True)


@jit
def controller_terms_free(p, w, q, qd, v, a, out):
    """`controller_terms` without the Jacobian: for a zero end-effector force, whose
    ``J^T F`` the FBSMC's (30) then does not need (free motion; the kernel's
    `_inner_controller` picks it by the force)."""
    _controller_terms(p, w, q, qd, v, a, out, False)


@jit
def _controller_terms(p, w, q, qd, v, a, out, with_jacobian):
    n = int(p[P_N])
    oq = int(p[W_Q])
    for i in range(n):
        w[oq + i] = q[i]
    kinematics(p, w, w[oq:oq + n])
    if with_jacobian:
        jacobian(p, w)
    passivity_torque(p, w, qd, v, a, out)


@jit
def model_acceleration(p, w, q, qd, x3, f, out):
    """Model joint acceleration ``M^-1 (J_a x3 + J^T f - h - D qd)`` (n,) rad/s^2 into out.

    (4)-(5) with the actuator state ``x3 = A1 P1 - A2 P2`` (n,) given (the ESO's model) and
    an end-effector force f (3,) N; ``J_a = dx_a/dq`` from `geometry`. Sets w's FLAG when M is
    not positive definite. Leaves M, J, H, RHS of (q, qd) in w.
    """
    _model_acceleration(p, w, q, qd, x3, f, out, True)


@jit
def model_acceleration_free(p, w, q, qd, x3, out):
    """`model_acceleration` for ``f = 0`` (free motion), without the Jacobian that only
    ``J^T f`` needs; leaves M, H, RHS in w. The kernel's `_model_accel` picks it by the
    force."""
    _model_acceleration(p, w, q, qd, x3, x3, out, False)


@jit
def _model_acceleration(p, w, q, qd, x3, f, out, with_force):
    """`model_acceleration`; ``with_force`` False: ``J^T f`` taken as 0 and f not read."""
    n = int(p[P_N])
    oq = int(p[W_Q])
    oqd = int(p[W_QD])
    oh = int(p[W_H])
    oj = int(p[W_J])
    orhs = int(p[W_RHS])
    od = int(p[P_DAMP])
    for i in range(n):
        w[oq + i] = q[i]
        w[oqd + i] = qd[i]
    kinematics(p, w, w[oq:oq + n])
    mass_matrix(p, w)
    bias(p, w, w[oqd:oqd + n])
    if with_force:
        jacobian(p, w)
    for i in range(n):
        _, dxdq = geometry(p, i, q[i])
        jtf = 0.0
        if with_force:
            jtf = w[oj + i] * f[0] + w[oj + n + i] * f[1] + w[oj + 2 * n + i] * f[2]
        w[orhs + i] = dxdq * x3[i] + jtf - w[oh + i] - p[od + i] * qd[i]
    ldl_factor(p, w)
    ldl_solve(p, w, w[orhs:orhs + n], out)

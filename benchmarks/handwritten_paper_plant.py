"""Hand-written plant RK4 step of the paper arm (``paper-3dof``, joint 1 locked): the yardstick
for the generated code of `hydroftc.engine.codegen` (issue 10: generated <= 1.5x this).

Same physics as `hydroftc.engine.physics.rk4_step` for this structure, written out by hand as
scalars: a planar 2R chain in the base X-Z plane (joint axes along base -Y after the locked
joint 1 with alpha = pi/2), standard DH with d = 0 and no theta offsets, rotary actuators.
Every parameter is read from the flat ``p`` of `hydroftc.engine.layout` at run time, as the
generated code does. In the plane of motion (x along base X, y along base Z) link i's COM
relative to its joint is ``R(phi_i) l_i`` with ``l_i = (a_i + c_ix, c_iy)`` and only the
link-frame ``I_zz`` enters::

    M11 = I1 + I2 + m1 |l1|^2 + m2 (a1^2 + |l2|^2 + 2 a1 (l2x c2 - l2y s2))
    M12 = I2 + m2 (|l2|^2 + a1 (l2x c2 - l2y s2)),   M22 = I2 + m2 |l2|^2
    b = m2 a1 (l2x s2 + l2y c2):  h1 = -b (2 q1' q2' + q2'^2) + G1,  h2 = b q1'^2 + G2

It is checked against the generic engine to 1e-12 in tests/test_engine.py and in
benchmarks/bench_engine.py.
"""

import numba as nb
import numpy as np

from hydroftc.engine.layout import P_DAMP, P_GRAV, P_HYD, P_LINK, W_TAU_DIST
from hydroftc.model.arm import L_A, L_COM, L_INERTIA, L_MASS, L_WIDTH
from hydroftc.model.hydraulics import (
    H_A1,
    H_A2,
    H_BETA,
    H_CD,
    H_CLEAK,
    H_DPLAM,
    H_KV,
    H_PMAX,
    H_PMIN,
    H_PS,
    H_PT,
    H_QC,
    H_RHO,
    H_UMAX,
    H_V10,
    H_V20,
    H_W,
    N_H,
)

jit = nb.njit(cache=True, nogil=True, error_model="numpy")


@jit
def _sroot(dp, lam):
    if dp >= lam:
        return np.sqrt(dp)
    if dp <= -lam:
        return -np.sqrt(-dp)
    return dp / np.sqrt(lam)


@jit
def _rates(p, j, q, qd, u, p1, p2):
    """Chamber rates (6) of rotary joint j with valve flows (7) and the pressure limits."""
    o = int(p[P_HYD]) + j * N_H
    umax = p[o + H_UMAX]
    us = umax if u > umax else (-umax if u < -umax else u)
    xv = p[o + H_KV] * us
    k = p[o + H_CD] * p[o + H_W] * np.sqrt(2.0 / p[o + H_RHO]) * xv
    lam = p[o + H_DPLAM]
    ps = p[o + H_PS]
    pt = p[o + H_PT]
    if xv > 0.0:
        q1 = k * _sroot(ps - p1, lam)
        q2 = k * _sroot(p2 - pt, lam)
    else:
        q1 = k * _sroot(p1 - pt, lam)
        q2 = k * _sroot(ps - p2, lam)
    a1 = p[o + H_A1]
    a2 = p[o + H_A2]
    xa = q - p[o + H_QC]
    leak = p[o + H_CLEAK] * (p1 - p2)
    beta = p[o + H_BETA]
    r1 = beta / (p[o + H_V10] + a1 * xa) * (q1 - a1 * qd - leak)
    r2 = beta / (p[o + H_V20] - a2 * xa) * (-q2 + a2 * qd + leak)
    pmin = p[o + H_PMIN]
    pmax = p[o + H_PMAX]
    if (p1 <= pmin and r1 < 0.0) or (p1 >= pmax and r1 > 0.0):
        r1 = 0.0
    if (p2 <= pmin and r2 < 0.0) or (p2 >= pmax and r2 > 0.0):
        r2 = 0.0
    return a1 * p1 - a2 * p2, r1, r2


@jit
def _rhs(p, td1, td2, q1, q2, v1, v2, p1a, p1b, p2a, p2b, u1, u2):
    """Right-hand side of the paper arm in state order (q', qd', P1', P2'), joints a, b."""
    ol = int(p[P_LINK])
    l1 = ol  # link 2 of the paper (the locked link 1 is folded into the base)
    l2 = ol + L_WIDTH
    og = int(p[P_GRAV])
    od = int(p[P_DAMP])
    m1 = p[l1 + L_MASS]
    m2 = p[l2 + L_MASS]
    a1 = p[l1 + L_A]
    l1x = a1 + p[l1 + L_COM]
    l1y = p[l1 + L_COM + 1]
    l2x = p[l2 + L_A] + p[l2 + L_COM]
    l2y = p[l2 + L_COM + 1]
    i1 = p[l1 + L_INERTIA + 8]
    i2 = p[l2 + L_INERTIA + 8]
    gx = p[og]
    gy = p[og + 2]
    c1 = np.cos(q1)
    s1 = np.sin(q1)
    c2 = np.cos(q2)
    s2 = np.sin(q2)
    c12 = c1 * c2 - s1 * s2
    s12 = s1 * c2 + c1 * s2
    ll1 = l1x * l1x + l1y * l1y
    ll2 = l2x * l2x + l2y * l2y
    e = a1 * (l2x * c2 - l2y * s2)
    M22 = i2 + m2 * ll2
    M12 = M22 + m2 * e
    M11 = i1 + m1 * ll1 + M12 + m2 * (a1 * a1 + e)
    b = m2 * a1 * (l2x * s2 + l2y * c2)
    A1x = l1x * c1 - l1y * s1
    A1y = l1x * s1 + l1y * c1
    A2x = l2x * c12 - l2y * s12
    A2y = l2x * s12 + l2y * c12
    G2 = -m2 * (gy * A2x - gx * A2y)
    G1 = -m1 * (gy * A1x - gx * A1y) - m2 * (gy * (a1 * c1 + A2x) - gx * (a1 * s1 + A2y))
    h1 = -b * (2.0 * v1 * v2 + v2 * v2) + G1
    h2 = b * v1 * v1 + G2
    t1, ra1, rb1 = _rates(p, 0, q1, v1, u1, p1a, p2a)
    t2, ra2, rb2 = _rates(p, 1, q2, v2, u2, p1b, p2b)
    f1 = t1 - h1 - p[od] * v1 - td1
    f2 = t2 - h2 - p[od + 1] * v2 - td2
    det = M11 * M22 - M12 * M12
    acc1 = (M22 * f1 - M12 * f2) / det
    acc2 = (M11 * f2 - M12 * f1) / det
    return v1, v2, acc1, acc2, ra1, ra2, rb1, rb2


@jit
def rk4_step(p, w, x, u, dt):
    """One RK4 step of the paper arm's plant, in place on x (8,), same API as the engine's."""
    td1 = w[int(p[W_TAU_DIST])]
    td2 = w[int(p[W_TAU_DIST]) + 1]
    u1 = u[0]
    u2 = u[1]
    y0, y1, y2, y3, y4, y5, y6, y7 = x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7]
    k = _rhs(p, td1, td2, y0, y1, y2, y3, y4, y5, y6, y7, u1, u2)
    h = 0.5 * dt
    k2 = _rhs(p, td1, td2, y0 + h * k[0], y1 + h * k[1], y2 + h * k[2], y3 + h * k[3],
              y4 + h * k[4], y5 + h * k[5], y6 + h * k[6], y7 + h * k[7], u1, u2)
    k3 = _rhs(p, td1, td2, y0 + h * k2[0], y1 + h * k2[1], y2 + h * k2[2], y3 + h * k2[3],
              y4 + h * k2[4], y5 + h * k2[5], y6 + h * k2[6], y7 + h * k2[7], u1, u2)
    k4 = _rhs(p, td1, td2, y0 + dt * k3[0], y1 + dt * k3[1], y2 + dt * k3[2], y3 + dt * k3[3],
              y4 + dt * k3[4], y5 + dt * k3[5], y6 + dt * k3[6], y7 + dt * k3[7], u1, u2)
    s = dt / 6.0
    for j in range(8):
        x[j] += s * (k[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])

"""The hybrid estimator: jump-hold abrupt channel + identifying EKF slow channel (issue 13).

Uses only what `EstimatorInput` carries (encoder readings, the actuator states of the
pressure sensors, the force sensor, the nominal model) and the assumed noise levels.
docs/estimators.md gives the design, its analysis and the measured scoreboard.

Per control sample (period h), n joints:

1. **Abrupt channel** (the jump-hold observer of `detector.py`, inlined here so that its
   gate can follow the noise monitor): a third-order ESO ``(q_hat, qd_hat, d_hat)`` on the
   corrected reading ``y_c = y - f_a - f_s_applied``, with the nominal-model acceleration
   at ``(y - f_a, qd_hat)`` as known input (``d_hat`` absorbs the slow part); innovations
   beyond the gate ``max(k_sigma sigma_enc, r_min)`` for ``n_confirm`` samples in a row
   are a jump, added to ``f_a``.
2. **Slow channel**: an extended Kalman filter, run every ``D`` samples (block period
   ``H = D h``, about 0.1 ms) on the block mean of ``y - f_a``, with the state
   ``[q, qd, f_s, r_s, theta]``: the fault as a first-order polynomial (offset ``f_s``,
   rate ``r_s``, random walks: an augmented-state observer with a fault model of order 1)
   and ``theta = 1/s - 1``, the online-identified inverse mass scale of the arm, in
   ``qd' = a(q, qd) + theta M^-1 (tau - D qd)`` (every link mass and inertia times s,
   driven by the measured torque). Observable where ``da/dq`` is nonsingular (gravity,
   inertia); theta is separable from the fault once the arm accelerates. A change test
   (windowed normalised innovations) opens the fault-rate covariance when a ramp starts.
   The slow fault is *applied* (to the angle estimate and the output) only while
   significant and identified (``|f_s| > k_engage sd``, ``sd < sd_max``; engaged over
   ``engage_tau``); theta enters the abrupt channel only once its sd is below
   ``theta_sd_max``. In contact (model wall force nonzero) the channel sleeps, its angle
   and velocity following the ESO, and restarts from its prior afterwards.
3. **Noise, erratic and stuck-at monitors** per encoder: an innovation variance above
   ``noise_ratio^2`` times the assumed one (noisy), more than ``erratic_jumps`` jumps per
   ``erratic_tau`` (erratic), an exactly repeated reading for ``stuck_samples`` samples
   while noise is assumed (stuck). Such a channel's gate follows its measured noise, its
   fault estimate is the innovation ``y - q_hat``, its EKF states follow the ESO and
   every fault state and theta are held (Schmidt update, Joseph form).
4. **Force sensor**: the force part of the paper's (38), with the wall model at this
   estimator's angle estimate (as the jump-hold variants do).

Flags: ``|f_a| > gate``, or the applied slow fault beyond ``max(gate, k_post sd)``, or
noisy / erratic / stuck (hysteresis: down below half); force: ``max |f2| > force_thr``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._jit import jit, jit_alloc
from ..engine.kernel import model_wall_force
from ..engine.layout import W_FLAG, W_H
from ..engine.physics import ldl_solve, model_acceleration
from .detector import jump_hold_matrices

__all__ = ["HybridGains", "HybridParams", "HybridState", "make_hybrid", "hybrid_step",
           "make"]


@dataclass(frozen=True)
class HybridGains:
    """Settings (defaults used by the bundled ``hybrid`` estimator)."""

    omega: float = 60.0  # 1/s, ESO triple pole (abrupt channel)
    k_sigma: float = 6.0  # gate in noise standard deviations
    r_min_deg: float = 0.3  # gate floor, deg
    n_confirm: int = 20  # samples
    block_s: float = 1e-4  # EKF block period, s
    sigma_a: float = 0.03  # rad/s^2/sqrt(Hz): model acceleration uncertainty
    sigma_f: float = 3e-3  # rad/sqrt(s): random walk of the fault offset
    sigma_r: float = 0.01  # rad/s/sqrt(s): random walk of the fault rate
    sigma_theta: float = 1e-5  # 1/sqrt(s): random walk of theta
    f0_deg: float = 15.0  # prior sd of the fault at t = 0, deg
    r0_deg: float = 5.0  # prior sd of the fault rate, deg/s
    theta0: float = 0.15  # prior sd of theta
    qd0: float = 0.05  # prior sd of the velocity, rad/s
    noise_tau: float = 0.05  # s, window of the innovation variance
    noise_ratio: float = 1.6  # noisy when innovation sd > ratio x assumed sd
    stuck_samples: int = 200  # identical readings in a row => stuck (with assumed noise)
    force_threshold: float = 1.0  # N
    theta_sd_max: float = 0.03  # theta feeds the abrupt channel only once identified
    k_engage: float = 2.0  # the slow fault is applied beyond k_engage posterior sd
    sd_max_deg: float = 2.0  # the slow fault counts only once its posterior sd is below
    engage_tau: float = 0.05  # s, the slow fault is engaged / released over this time
    erratic_tau: float = 0.5  # s, window of the jump rate
    erratic_jumps: float = 4.0  # more jumps than this per window: the channel is erratic
    k_post: float = 3.0  # slow-fault flag: beyond k_post posterior sd (and the gate)
    change_tau: float = 0.05  # s, window of the innovation change test (slow channel)
    change_k: float = 2.5  # test threshold in standard deviations of the windowed mean
    boost_r_deg: float = 5.0  # fault-rate sd added on a detected change, deg/s
    boost_f_deg: float = 0.5  # fault-offset sd added on a detected change, deg
    fd: float = 1e-6  # finite-difference step of the Jacobian


class HybridParams(NamedTuple):
    Phi: np.ndarray  # (3, 3)
    Gam: np.ndarray  # (3, 2)
    Phi_open: np.ndarray  # (3, 3)
    Gam_open: np.ndarray  # (3, 2)
    sc: np.ndarray  # scalars, see make_hybrid
    qdiag: np.ndarray  # (4n + 1,) process noise densities^2
    kf2: np.ndarray  # (3,) force part rate of (38)
    decay2: np.ndarray  # (3,) exp(-kf2 h): the force part's decay over one sample


# indices into HybridParams.sc
SC_THR, SC_NCONF, SC_D, SC_R0, SC_LAMV, SC_RATIO2, SC_STUCK, SC_FTHR, SC_FD, SC_SIG2, \
    SC_KSIG, SC_LAMC, SC_CTHR, SC_BR, SC_BF, SC_KP, SC_JDEC, SC_JMAX, SC_ENG, SC_SDMAX, SC_THSD, SC_F0, SC_QD0, SC_RR0, SC_KENG, SC_TH0 = range(26)


class HybridState(NamedTuple):
    zj: np.ndarray  # (n, 3) ESO [q_hat, qd_hat, d_hat]
    fa: np.ndarray  # (n,) abrupt fault
    acc: np.ndarray  # (n,) gated innovation sums
    count: np.ndarray  # (n,) gated samples in a row
    x: np.ndarray  # (4n + 1,) EKF [q, qd, f_s, r_s, theta]
    P: np.ndarray  # (4n + 1, 4n + 1)
    zsum: np.ndarray  # (n,) block sum of y - f_a
    x3sum: np.ndarray  # (n,) block sum of x3m
    fsum: np.ndarray  # (3,) block sum of the net force
    blk: np.ndarray  # (2,) [samples in the block, any gating in the block]
    var: np.ndarray  # (n,) innovation variance
    ylast: np.ndarray  # (n,) previous reading
    same: np.ndarray  # (n,) identical readings in a row
    noisy: np.ndarray  # (n,) 0/1
    stuck: np.ndarray  # (n,) 0/1
    flag: np.ndarray  # (n,) 0/1
    zf2: np.ndarray  # (3,) force fault
    # work
    q_c: np.ndarray  # (n,)
    qd_c: np.ndarray  # (n,)
    a: np.ndarray  # (n,)
    phi: np.ndarray  # (n,)
    tmp: np.ndarray  # (n,)
    f_net: np.ndarray  # (3,)
    A: np.ndarray  # (N, N) continuous Jacobian
    T: np.ndarray  # (N, N) scratch
    g: np.ndarray  # (N,) gain
    hrow: np.ndarray  # (N,)
    fm_: np.ndarray  # (3,) model force
    fprev: np.ndarray  # (n,) unused (kept for the layout)
    fsu: np.ndarray  # (n,) applied slow fault: w f_s
    w: np.ndarray  # (n,) engagement of the slow fault (0: insignificant, 1: applied)
    wt: np.ndarray  # (n,) its target (significance test with hysteresis)
    sleep: np.ndarray  # (1,) 1 while the slow channel sleeps (contact)
    cus: np.ndarray  # (n,) windowed mean of the normalised innovations
    jrate: np.ndarray  # (n,) jumps in the recent window
    erratic: np.ndarray  # (n,) 0/1: jumps too often (an unmodelled fault: sinusoid ...)
    ve: np.ndarray  # (n,) EKF block-innovation variance


def make_hybrid(g: HybridGains, n: int, h: float, sigma_enc: float, sigma_force: float = 0.0,
                kf2: np.ndarray | None = None):
    """Parameters and a fresh state for n joints at control period h."""
    Phi, Gam, Po, Go = jump_hold_matrices(g.omega, h)
    D = max(1, int(round(g.block_s / h)))
    sig = max(sigma_enc, 1e-6)
    sc = np.zeros(26)
    sc[SC_THR] = max(g.k_sigma * sigma_enc, np.deg2rad(g.r_min_deg))
    sc[SC_NCONF] = g.n_confirm
    sc[SC_D] = D
    sc[SC_R0] = sig**2
    sc[SC_LAMV] = min(1.0, h / g.noise_tau)
    sc[SC_RATIO2] = g.noise_ratio**2
    sc[SC_STUCK] = g.stuck_samples if sigma_enc > 0 else 0
    sc[SC_FTHR] = max(g.force_threshold, g.k_sigma * sigma_force)
    sc[SC_FD] = g.fd
    sc[SC_SIG2] = sig**2
    sc[SC_KSIG] = g.k_sigma
    lamc = min(1.0, D * h / g.change_tau)
    sc[SC_LAMC] = lamc
    sc[SC_CTHR] = g.change_k * np.sqrt(lamc / (2.0 - lamc))
    sc[SC_BR] = np.deg2rad(g.boost_r_deg) ** 2
    sc[SC_BF] = np.deg2rad(g.boost_f_deg) ** 2
    sc[SC_KP] = g.k_post
    sc[SC_JDEC] = np.exp(-h / g.erratic_tau)
    sc[SC_JMAX] = g.erratic_jumps
    sc[SC_ENG] = g.engage_tau
    sc[SC_SDMAX] = np.deg2rad(g.sd_max_deg)
    sc[SC_THSD] = g.theta_sd_max
    sc[SC_F0] = np.deg2rad(g.f0_deg) ** 2
    sc[SC_KENG] = g.k_engage
    sc[SC_TH0] = g.theta0**2
    sc[SC_QD0] = g.qd0**2
    sc[SC_RR0] = np.deg2rad(g.r0_deg) ** 2
    N = 4 * n + 1
    qdiag = np.concatenate([np.full(n, 1e-10), np.full(n, g.sigma_a**2),
                            np.full(n, g.sigma_f**2), np.full(n, g.sigma_r**2),
                            [g.sigma_theta**2]])
    P0 = np.zeros((N, N))
    f0 = np.deg2rad(g.f0_deg) ** 2
    for j in range(n):
        P0[j, j] = f0 + sig**2
        P0[2 * n + j, 2 * n + j] = f0
        P0[j, 2 * n + j] = P0[2 * n + j, j] = -f0
        P0[n + j, n + j] = g.qd0**2
        P0[3 * n + j, 3 * n + j] = np.deg2rad(g.r0_deg) ** 2
    P0[N - 1, N - 1] = g.theta0**2
    kf2 = np.zeros(3) if kf2 is None else np.asarray(kf2, float)
    # math.exp: the C library's exp, which the step called each sample before (same bits)
    decay2 = np.array([math.exp(-k * h) for k in kf2])
    params = HybridParams(Phi, Gam, Po, Go, sc, qdiag, kf2, decay2)
    z = np.zeros
    state = HybridState(z((n, 3)), z(n), z(n), z(n), z(N), P0, z(n), z(n), z(3), z(2),
                        np.full(n, sig**2), z(n), z(n), z(n), z(n), z(n), z(3),
                        z(n), z(n), z(n), z(n), z(n), z(3), z((N, N)), z((N, N)), z(N), z(N),
                        z(3), z(n), z(n), z(n), z(n), np.full(n, sig**2 / D), z(n), z(n),
                        z(n), z(1))
    return params, state


@jit
def _dyn(p_m, wm, q, qd, x3, f, theta, a, phi, tmp):
    """a + theta phi with phi = M^-1 (tau - D qd) = a + M^-1 h; returns False if M is not PD."""
    n = q.shape[0]
    model_acceleration(p_m, wm, q, qd, x3, f, a)
    if wm[int(p_m[W_FLAG])] != 0.0:
        return False
    oh = int(p_m[W_H])
    ldl_solve(p_m, wm, wm[oh:oh + n], tmp)
    for i in range(n):
        phi[i] = a[i] + tmp[i]
        a[i] = a[i] + theta * phi[i]
    return True


@jit
def _gain(Pm, hrow, g, r):
    """``g = P h^T`` into g; returns the innovation variance ``s = h P h^T + r``."""
    N = g.shape[0]
    s = r
    for i in range(N):
        v = 0.0
        for m in range(N):
            v += Pm[i, m] * hrow[m]
        g[i] = v
    for m in range(N):
        s += hrow[m] * g[m]
    return s


@jit_alloc
def _ekf_block(P_, S, p_m, wm):
    """Predict the EKF over one block (period H) with the block-mean inputs, then update
    with the block mean of ``y - f_a`` (joints that were gated, stuck: skipped). Allocates
    (copies of the state and its Jacobian), hence numba's runtime on (`jit_alloc`)."""
    n = S.fa.shape[0]
    N = 4 * n + 1
    nb = S.blk[0]
    if nb <= 0:
        return True
    x = S.x
    # block means of the inputs
    for k in range(3):
        S.f_net[k] = S.fsum[k] / nb
    # in contact the wall (stiff, K_e J^T J, not in this model's Jacobian) dominates the
    # dynamics and the force sensor itself is suspect: the slow channel sleeps (a
    # free-motion channel), its angle and velocity following the abrupt channel's ESO
    for k in range(3):
        if abs(S.f_net[k]) > 0.5:
            for i in range(n):
                x[i] = S.zj[i, 0] + S.fsu[i] - x[2 * n + i]
                x[n + i] = S.zj[i, 1]
            S.sleep[0] = 1.0
            return True
    if S.sleep[0] != 0.0:
        # waking up: the whole slow channel restarts from its prior, as at t = 0 (the
        # contact phase invalidated its linearisation; measured: keeping theta and the
        # fault states made it settle on phantom faults after contact in case 2)
        S.sleep[0] = 0.0
        f0 = P_.sc[SC_F0]
        for r in range(N):
            for m in range(N):
                S.P[r, m] = 0.0
        S.P[N - 1, N - 1] = P_.sc[SC_TH0]
        x[N - 1] = 0.0
        for i in range(n):
            x[i] = S.zj[i, 0]
            x[n + i] = S.zj[i, 1]
            x[2 * n + i] = S.fsu[i]
            S.wt[i] = 0.0
        for i in range(n):
            S.P[i, i] = f0 + P_.sc[SC_R0]
            S.P[2 * n + i, 2 * n + i] = f0
            S.P[i, 2 * n + i] = -f0
            S.P[2 * n + i, i] = -f0
            S.P[n + i, n + i] = P_.sc[SC_QD0]
            S.P[3 * n + i, 3 * n + i] = P_.sc[SC_RR0]
            x[3 * n + i] = 0.0
    # q_c, qd_c = current estimate
    for i in range(n):
        S.q_c[i] = x[i]
        S.qd_c[i] = x[n + i]
    x3m = np.empty(n)
    for i in range(n):
        x3m[i] = S.x3sum[i] / nb
    th = x[N - 1]
    H = nb * _H_of(P_)
    if not _dyn(p_m, wm, S.q_c, S.qd_c, x3m, S.f_net, th, S.a, S.phi, S.tmp):
        return False
    a0 = S.a.copy()
    phi0 = S.phi.copy()
    # continuous Jacobian A
    for r in range(N):
        for c in range(N):
            S.A[r, c] = 0.0
    for i in range(n):
        S.A[i, n + i] = 1.0
        S.A[2 * n + i, 3 * n + i] = 1.0
        S.A[n + i, N - 1] = phi0[i]
    fd = P_.sc[SC_FD]
    for j in range(n):
        S.q_c[j] += fd
        if not _dyn(p_m, wm, S.q_c, S.qd_c, x3m, S.f_net, th, S.a, S.phi, S.tmp):
            return False
        for i in range(n):
            S.A[n + i, j] = (S.a[i] - a0[i]) / fd
        S.q_c[j] -= fd
        S.qd_c[j] += fd
        if not _dyn(p_m, wm, S.q_c, S.qd_c, x3m, S.f_net, th, S.a, S.phi, S.tmp):
            return False
        for i in range(n):
            S.A[n + i, n + j] = (S.a[i] - a0[i]) / fd
        S.qd_c[j] -= fd
    # mean
    for i in range(n):
        x[i] += H * x[n + i] + 0.5 * H * H * a0[i]
        x[n + i] += H * a0[i]
        x[2 * n + i] += H * x[3 * n + i]
    # covariance: F = I + H A; P <- F P F^T + Q H
    T = S.T
    Pm = S.P
    for r in range(N):
        for c in range(N):
            s = Pm[r, c]
            for m in range(N):
                s += H * S.A[r, m] * Pm[m, c]
            T[r, c] = s
    for r in range(N):
        for c in range(N):
            s = T[r, c]
            for m in range(N):
                s += H * T[r, m] * S.A[c, m]
            Pm[r, c] = s
    for r in range(N):
        Pm[r, r] += P_.qdiag[r] * H
    # update, joint by joint (scalar measurements)
    cmid = 0.5 * (nb - 1) * _H_of(P_)
    frozen = False
    for j in range(n):
        if S.noisy[j] != 0.0 or S.erratic[j] != 0.0 or S.stuck[j] != 0.0:
            # unreliable encoder: its joint's EKF states follow the abrupt channel's ESO
            # (decoupled fallback), so that its model error cannot drag the other joints
            frozen = True
            x[j] = S.zj[j, 0] + S.fsu[j] - x[2 * n + j]
            x[n + j] = S.zj[j, 1]
            x[3 * n + j] = 0.0
            for m in range(N):
                for jj in (j, n + j, 3 * n + j):
                    Pm[jj, m] = 0.0
                    Pm[m, jj] = 0.0
            Pm[j, j] = P_.sc[SC_R0]
            Pm[n + j, n + j] = P_.sc[SC_R0] * 1e4
            Pm[3 * n + j, 3 * n + j] = P_.sc[SC_R0]
    for j in range(n):
        if S.stuck[j] != 0.0 or S.noisy[j] != 0.0 or S.erratic[j] != 0.0 or S.blk[1] != 0.0:
            continue
        for m in range(N):
            S.hrow[m] = 0.0
        S.hrow[j] = 1.0
        S.hrow[2 * n + j] = 1.0
        S.hrow[n + j] = -cmid
        S.hrow[3 * n + j] = -cmid
        zpred = 0.0
        for m in range(N):
            zpred += S.hrow[m] * x[m]
        nu = S.zsum[j] / nb - zpred
        S.ve[j] += P_.sc[SC_LAMC] * (nu * nu - S.ve[j])
        rj = P_.sc[SC_R0] / nb + 1e-14
        if S.noisy[j] != 0.0 or S.erratic[j] != 0.0:
            # unmodelled reading (extra noise, oscillation): no credit for averaging
            rj = max(S.var[j], S.ve[j], P_.sc[SC_R0])
        s = _gain(Pm, S.hrow, S.g, rj)
        # change test: a windowed mean of the normalised innovation far from zero means
        # the fault model (slow offset and rate) no longer fits: open up the fault states
        S.cus[j] += P_.sc[SC_LAMC] * (nu / np.sqrt(s) - S.cus[j])
        if abs(S.cus[j]) > P_.sc[SC_CTHR]:
            S.cus[j] = 0.0
            Pm[3 * n + j, 3 * n + j] += P_.sc[SC_BR]
            Pm[2 * n + j, 2 * n + j] += P_.sc[SC_BF]
            s = _gain(Pm, S.hrow, S.g, rj)
        if frozen:
            # the fault states and theta are held ("consider" states, Schmidt) while a
            # channel is unreliable: gain K = g / s with those rows 0, Joseph form
            # P' = P - K g^T - g K^T + s K K^T
            # every fault state and theta are held: a reading the model cannot explain
            # on one joint must not be written into the others' faults
            for r in range(N):
                T[0, r] = S.g[r] / s if r < 2 * n else 0.0
            for r in range(N):
                x[r] += T[0, r] * nu
            for r in range(N):
                for c in range(N):
                    Pm[r, c] += (-T[0, r] * S.g[c] - S.g[r] * T[0, c]
                                 + s * T[0, r] * T[0, c])
            continue
        for r in range(N):
            x[r] += S.g[r] * nu / s
        for r in range(N):
            for c in range(N):
                Pm[r, c] -= S.g[r] * S.g[c] / s
    for r in range(N):
        for c in range(r + 1, N):
            v = 0.5 * (Pm[r, c] + Pm[c, r])
            Pm[r, c] = v
            Pm[c, r] = v
    return True


@jit
def _H_of(P_):
    # control period: recovered from the ESO's open-loop discretisation (Phi_open[0, 1] = h)
    return P_.Phi_open[0, 1]


@jit
def hybrid_step(params, state, inp, k, h, out):
    """One control sample of the hybrid estimator (interface signature). Returns 0, or 3
    (`Status.MASS`) when the nominal M is not positive definite."""
    P_ = params
    S = state
    y = inp.y
    n = y.shape[0]
    N = 4 * n + 1
    thr0 = P_.sc[SC_THR]
    if k == 0:
        for j in range(n):
            S.zj[j, 0] = y[j]
            S.zj[j, 1] = inp.v0[j]
            S.zj[j, 2] = 0.0
            S.fa[j] = 0.0
            S.fsu[j] = 0.0
            S.w[j] = 0.0
            S.wt[j] = 0.0
            S.acc[j] = 0.0
            S.count[j] = 0.0
            S.x[j] = y[j]
            S.x[n + j] = inp.v0[j]
            S.x[2 * n + j] = 0.0
            S.x[3 * n + j] = 0.0
            S.ylast[j] = y[j]
            S.same[j] = 0.0
            S.zsum[j] = 0.0
            S.x3sum[j] = 0.0
        S.x[N - 1] = 0.0
        for kk in range(3):
            S.zf2[kk] = inp.fm[kk]
            S.fsum[kk] = 0.0
        S.blk[0] = 0.0
        S.blk[1] = 0.0
    # ---- net force and the model acceleration at the corrected reading ----------------
    for kk in range(3):
        S.f_net[kk] = inp.fm[kk] - S.zf2[kk]
    fs_off = 2 * n
    for j in range(n):
        # the model at y - f_a: the ESO's d_hat absorbs the slow part (-da/dq f_s), so the
        # slow channel's start-up transient cannot fake a jump
        S.q_c[j] = y[j] - S.fa[j]
        S.qd_c[j] = S.zj[j, 1]
    # theta (mass scale) in the abrupt channel's model only once identified
    th = S.x[N - 1] if S.P[N - 1, N - 1] < P_.sc[SC_THSD] ** 2 else 0.0
    if not _dyn(inp.p_m, inp.wm, S.q_c, S.qd_c, inp.x3m, S.f_net, th, S.a, S.phi, S.tmp):
        return 3
    # ---- stuck monitor ------------------------------------------------------------------
    nst = P_.sc[SC_STUCK]
    for j in range(n):
        if k > 0 and y[j] == S.ylast[j]:
            S.same[j] += 1.0
        else:
            S.same[j] = 0.0
            S.stuck[j] = 0.0
        S.ylast[j] = y[j]
        if nst > 0 and S.same[j] >= nst:
            S.stuck[j] = 1.0
    # ---- abrupt channel (jump-hold ESO) ------------------------------------------------
    nconf = P_.sc[SC_NCONF]
    lamv = P_.sc[SC_LAMV]
    gated_any = 0.0
    for j in range(n):
        thr = thr0
        if S.noisy[j] != 0.0:
            thr = max(thr0, P_.sc[SC_KSIG] * np.sqrt(S.var[j]))
        fs = S.fsu[j]
        yc = y[j] - S.fa[j] - fs
        r = yc - S.zj[j, 0]
        S.jrate[j] *= P_.sc[SC_JDEC]
        if S.jrate[j] > P_.sc[SC_JMAX]:
            S.erratic[j] = 1.0
        elif S.jrate[j] < 0.5:
            S.erratic[j] = 0.0
        gated = (abs(r) > thr and S.erratic[j] == 0.0) or S.stuck[j] != 0.0
        if gated and S.stuck[j] == 0.0:
            S.acc[j] += r
            S.count[j] += 1.0
            gated_any = 1.0
            if S.count[j] >= nconf:
                S.fa[j] += S.acc[j] / S.count[j]
                S.acc[j] = 0.0
                S.count[j] = 0.0
                S.jrate[j] += 1.0
                gated = False
                yc = y[j] - S.fa[j] - fs
        elif not gated:
            if S.count[j] > 0.0:
                gated_any = 1.0
            S.acc[j] = 0.0
            S.count[j] = 0.0
            # innovation variance (noise monitor)
            S.var[j] += lamv * (r * r - S.var[j])
            S.noisy[j] = 1.0 if S.var[j] > P_.sc[SC_RATIO2] * P_.sc[SC_SIG2] else 0.0
        z0 = S.zj[j, 0]
        z1 = S.zj[j, 1]
        z2 = S.zj[j, 2]
        am = S.a[j]
        for rr in range(3):
            if gated:
                v = (P_.Phi_open[rr, 0] * z0 + P_.Phi_open[rr, 1] * z1
                     + P_.Phi_open[rr, 2] * z2 + P_.Gam_open[rr, 1] * am)
                if rr == 1:
                    v += P_.Gam_open[1, 1] * z2
                S.zj[j, rr] = v
            else:
                S.zj[j, rr] = (P_.Phi[rr, 0] * z0 + P_.Phi[rr, 1] * z1 + P_.Phi[rr, 2] * z2
                               + P_.Gam[rr, 0] * yc + P_.Gam[rr, 1] * am)
    # ---- slow channel: accumulate the block, run the EKF at its end --------------------
    for j in range(n):
        S.zsum[j] += y[j] - S.fa[j]
        S.x3sum[j] += inp.x3m[j]
    for kk in range(3):
        S.fsum[kk] += S.f_net[kk]
    S.blk[0] += 1.0
    if gated_any != 0.0:
        S.blk[1] = 1.0
    if S.blk[0] >= P_.sc[SC_D]:
        dtb = S.blk[0] * h
        if not _ekf_block(P_, S, inp.p_m, inp.wm):
            return 3
        kp = P_.sc[SC_KENG]
        for j in range(n):
            # the slow fault is applied only while significant (beyond kp posterior sd,
            # released below kp - 1), engaged and released gradually (engage_tau): a
            # weakly observable fault (slow motion, start-up) does not move the estimate
            fsj = S.x[fs_off + j]
            sd = np.sqrt(max(S.P[fs_off + j, fs_off + j], 0.0))
            if abs(fsj) > kp * sd and sd < P_.sc[SC_SDMAX]:
                S.wt[j] = 1.0
            elif abs(fsj) < 0.5 * kp * sd or sd > 1.5 * P_.sc[SC_SDMAX]:
                S.wt[j] = 0.0
            dw = dtb / P_.sc[SC_ENG]
            S.w[j] += min(max(S.wt[j] - S.w[j], -dw), dw)
            new = S.w[j] * fsj
            S.zj[j, 0] -= new - S.fsu[j]  # the angle estimate moves with it
            S.fsu[j] = new
        for j in range(n):
            S.zsum[j] = 0.0
            S.x3sum[j] = 0.0
        for kk in range(3):
            S.fsum[kk] = 0.0
        S.blk[0] = 0.0
        S.blk[1] = 0.0
    # ---- force part (38) at this estimator's angle estimate ---------------------------
    for j in range(n):
        S.q_c[j] = S.zj[j, 0]
    model_wall_force(inp.p_m, inp.wm, S.q_c, S.fm_)
    for kk in range(3):
        target = inp.fm[kk] - S.fm_[kk]
        S.zf2[kk] = target + (S.zf2[kk] - target) * P_.decay2[kk]
    # ---- outputs -----------------------------------------------------------------------
    fmax = 0.0
    for kk in range(3):
        out.f2[kk] = S.zf2[kk]
        out.f_model[kk] = S.fm_[kk]
        fmax = max(fmax, abs(S.zf2[kk]))
    out.force_flag[0] = 1.0 if fmax > P_.sc[SC_FTHR] else 0.0
    for j in range(n):
        out.q[j] = S.zj[j, 0]
        out.qd[j] = S.zj[j, 1]
        f = S.fa[j] + S.fsu[j]
        if S.erratic[j] != 0.0 or S.stuck[j] != 0.0 or S.noisy[j] != 0.0:
            f = y[j] - S.zj[j, 0]
        out.f1[j] = f
        out.y_hat[j] = S.zj[j, 0] + S.fa[j] + S.fsu[j]
        # slow part: significant only beyond k_p posterior standard deviations
        thr_s = max(thr0, P_.sc[SC_KP] * np.sqrt(max(S.P[fs_off + j, fs_off + j], 0.0)))
        fsj = S.x[fs_off + j] if S.wt[j] != 0.0 else 0.0
        up = abs(S.fa[j]) > thr0 or abs(fsj) > thr_s or abs(f) > thr_s
        if S.noisy[j] != 0.0 or S.stuck[j] != 0.0 or S.erratic[j] != 0.0 or up:
            S.flag[j] = 1.0
        elif abs(S.fa[j]) < 0.5 * thr0 and abs(fsj) < 0.5 * thr_s and abs(f) < 0.5 * thr_s:
            S.flag[j] = 0.0
        out.flag[j] = S.flag[j]
    return 0


def make(ctx, gains: HybridGains | None = None):
    """``make(ctx)`` of the interface: parameters and a fresh state from the scenario."""
    g = gains or HybridGains()
    ob = ctx.scenario.observer
    kf2 = np.full(3, ob.eta_f2 / ob.sigma1**3)
    return make_hybrid(g, ctx.n, ctx.h, ctx.sigma_enc, ctx.sigma_force, kf2)

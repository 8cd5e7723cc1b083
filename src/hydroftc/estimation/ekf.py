"""Gravity-referenced extended Kalman filter: hydroftc's second encoder-fault estimator.

Model. Encoders read ``y = q + f`` with ``f`` an unknown, piecewise-constant encoder fault;
the joint torque ``tau_meas`` is known from fault-free pressure sensors, and an optional
external generalised force ``tau_ext = J^T F`` (n,) is computed by the caller. The filter
state is the fault-augmented vector ``x = [q, qd, f]`` (3n,) with

    q'  = qd
    qd' = a(q, qd, u) = M(q)^-1 (u - C(q, qd) qd - G(q) - D qd),   u = tau_meas + tau_ext
    f'  = 0  (+ random walk)
    y   = q + f + v,   v ~ N(0, R),   R = (sigma_enc^2 + r_floor) I

evaluated with the NOMINAL arm (``D`` its viscous joint damping, zero for the paper's arm; the
closed loop evaluates ``a`` with the engine's physics of the nominal model in the kernel's
stage ``_ekf_model``, the offline re-run in `hydroftc.engine.offline`). A constant fault is observable only through the model: ``y`` alone
cannot tell ``q`` from ``f``, but the gravity term makes ``a`` depend on the true ``q``, so a
wrong split ``(q_hat, f_hat)`` predicts an acceleration the measurements do not show. The
linearised pair is observable iff ``M^-1 dG/dq`` (more precisely ``da/dq``) is nonsingular.

Discretisation (control step h). Explicit Euler for the mean,

    q_{k+1} = q_k + h qd_k,   qd_{k+1} = qd_k + h a(q_k, qd_k, u_k),   f_{k+1} = f_k

with the consistent transition Jacobian ``F = I + h dfdx``,
``dfdx = [[0, I, 0], [da/dq, da/dqd, 0], [0, 0, 0]]``; ``da/dq`` and ``da/dqd`` by central
differences of ``a`` with step ``fd_step`` (``da/dqd`` is exact: ``a`` is quadratic in qd).
Euler's local error ``h^2/2 |qd'|`` is far below the process noise at h <= 1e-3 s, and the
measurement update removes the drift every step. Process noise ``Q = diag(sigma_q^2 I,
sigma_a^2 I, sigma_f^2 I) h``: sigma_a (rad/s^2 per sqrt(Hz), "acceleration uncertainty")
covers model error and unmodelled torque, sigma_f (rad/sqrt(s)) lets the fault random-walk
so that a new fault step is tracked, sigma_q is a tiny regulariser. Because ``Q`` scales
with h (white-noise densities), the prediction side does not depend on h; ``R`` is a
per-sample variance, so a faster loop (smaller h) with the same ``sigma_enc`` gives the
filter more independent samples per second and a higher bandwidth (see `make_ekf`).

Covariance prediction ``P <- F P F^T + Q`` exploits the block structure of F (12 n^3 flops,
no 3n x 3n product). Measurement update (``H = [I, 0, I]``): ``S = H P H^T + R``,
``K = P H^T S^-1`` (Cholesky), ``x <- x + K (y - q_hat - f_hat)`` and the Joseph form
``P <- (I - K H) P (I - K H)^T + K R K^T``, symmetrised, for numerical robustness.

Timing of one step (`nb_ekf_begin`, the model, `nb_ekf_step(y_k, tau_k, tau_ext_k)`): predict ``x_{k-1|k-1}`` to
``x_{k|k-1}`` with the input stored by the previous call (zero-order hold of ``u_{k-1}`` over
the step, like the plant), update with ``y_k``, store ``u_k``. After the call ``state.x`` is
the filtered estimate ``x_{k|k}``; the first call after `reset` only updates.

Assumptions: revolute joints, rigid-body model (4) exact up to the process noise; encoder
noise white and Gaussian; tau_meas noise-free (pressure-sensor noise acts like an extra
sigma_a of ``|M^-1| sigma_tau``); faults piecewise constant (slow drifts are tracked within
the random-walk bandwidth).

Where it fails.

* Model mismatch in G biases f_hat: in a quasi-static pose the filter finds the q_hat whose
  nominal gravity matches the torque, so a relative mass error ``s - 1`` shifts the estimate
  by roughly ``(dG/dq)^-1 dG`` with ``dG = (s - 1) G``. For a 1-DOF pendulum
  ``G = m g l cos q`` that is ``(s - 1) cot q`` rad: 8 deg at q = 0.6 rad for +10 % mass.
  On the paper's arm (tests/test_ekf.py, sinusoid around (45, 45) deg, masses +10 %) the
  bias is 7.3 and 6.6 deg; the static prediction at the centre pose is 5.7 deg per joint.
* Weak or lost observability where ``M^-1 dG/dq`` is (near) singular, e.g. a link whose
  COM is horizontal (``G = m g l cos q`` at q = 0: ``dG/dq = 0``), or a gravity-free plane;
  the fault estimate then converges slowly or not at all, and ``P_ff`` stays large (read
  ``state.P`` as a confidence measure).
* A fault step is first attributed to a joint jump; it moves into f_hat at the rate the
  model lets the filter see the inconsistency, set by the ratio sigma_f / sigma_a (larger:
  faster, noisier). Defaults (0.1, 0.5): a 0.1 rad step on a pendulum at 0.6 rad is within
  1 % after 2.1 s, a 10 deg step on the paper's arm within 0.5 deg after 1.4 s.
* ``P`` is conservative when the model is exact: sigma_a sizes it for model error, so
  ``sqrt(P_ff)`` (~0.08 rad on that pendulum) is far above the actual error (1e-4 rad).

Cost. Per prediction, 2n + 1 evaluations of kinematics, mass matrix and Cholesky factor
and 4n + 1 of the bias (the qd perturbations reuse the nominal factor), plus O(n^3) on the
3n x 3n covariance: about 5 us per step for n = 2 and 30 us for n = 7. ``jacobian_every``
(`EkfGains`) refreshes ``da/dq``, ``da/dqd`` only every k steps (the mean still uses the
exact ``a`` each step): at h = 1e-5 s, k = 10 halves the cost (2.5 us for n = 2, 14 us
for n = 7) with no visible change of the estimate (the Jacobian moves with the arm, on a
scale of 10-100 ms).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._jit import jit
from .._linalg import cholesky_apply, cholesky_factor

__all__ = ["EkfGains", "EkfParams", "EkfState", "make_ekf", "nb_ekf_begin", "nb_ekf_step",
           "reset"]


@dataclass(frozen=True)
class EkfGains:
    """Noise settings of the EKF; see the module docstring (all positive and finite)."""

    sigma_a: float = 0.5  # rad/s^2/sqrt(Hz): acceleration (model) uncertainty, qd block
    sigma_f: float = 0.1  # rad/sqrt(s): random walk of the fault
    sigma_q: float = 1e-4  # rad/sqrt(s): tiny regulariser of the q block
    r_floor: float = 1e-10  # rad^2: added to sigma_enc^2 in R (noise-free measurements)
    fd_step: float = 1e-6  # rad and rad/s: central-difference step of the Jacobian
    jacobian_every: int = 1  # control steps between Jacobian refreshes (cost option)

    def __post_init__(self):
        for name in ("sigma_a", "sigma_f", "sigma_q", "r_floor", "fd_step"):
            v = getattr(self, name)
            try:
                ok = bool(np.isfinite(v) and v > 0)
            except TypeError:
                ok = False
            if not ok:
                raise ValueError(f"{name}: must be positive and finite, got {v!r}")
        je = self.jacobian_every
        if isinstance(je, bool) or not isinstance(je, int | np.integer) or je < 1:
            raise ValueError(f"jacobian_every: must be an integer >= 1, got {je!r}")


class EkfParams(NamedTuple):
    h: np.ndarray  # (1,) control step, s
    qdiag: np.ndarray  # (3n,) diagonal of Q (already times h)
    r: np.ndarray  # (n,) measurement variances, rad^2
    fd: np.ndarray  # (1,) finite-difference step
    jac_every: np.ndarray  # (1,) int64, steps between Jacobian refreshes
    damp: np.ndarray  # (n,) viscous joint damping of the nominal arm, N m s/rad


class EkfState(NamedTuple):
    x: np.ndarray  # (3n,) [q_hat, qd_hat, f_hat], filtered x_{k|k}
    P: np.ndarray  # (3n, 3n) covariance
    u_prev: np.ndarray  # (n,) tau_meas + tau_ext of the previous call
    primed: np.ndarray  # (1,) int64, 0 right after reset (no prediction on the first call)
    jac_count: np.ndarray  # (1,) int64, predictions since the last Jacobian refresh
    innov: np.ndarray  # (n,) last innovation y - q_hat - f_hat (before the update)
    # work buffers (no allocation per step)
    T: np.ndarray  # (3n, 3n)
    K: np.ndarray  # (3n, n)
    W: np.ndarray  # (3n, n)
    S: np.ndarray  # (n, n)
    LS: np.ndarray  # (n, n)
    M: np.ndarray  # (n, n)
    LM: np.ndarray  # (n, n)
    dadq: np.ndarray  # (n, n)
    dadqd: np.ndarray  # (n, n)
    a0: np.ndarray  # (n,)
    acc: np.ndarray  # (n,)
    qb: np.ndarray  # (n,)
    qdb: np.ndarray  # (n,)
    rhs: np.ndarray  # (n,)
    tmp: np.ndarray  # (n,)


def make_ekf(gains: EkfGains, sigma_enc: float, h: float, n: int, damping):
    """Parameters and (zeroed) state of the EKF for n joints at control step h (s).

    sigma_enc: encoder noise standard deviation per sample (rad, >= 0); damping: (n,) the
    viscous joint damping of the NOMINAL arm (N m s/rad, `SerialArm.joint_damping`; it
    enters the model). Call `reset` before the first step.
    Q is a density times h, so the same gains serve any h (measured on a pendulum, 0.1 rad
    step: within 1 % after 2.09 s at h = 1e-3 s, 2.22 s at h = 1e-5 s). R is a per-sample
    variance: at a smaller h the same sigma_enc means more independent samples per second,
    so the estimate gets less noisy (0.05 deg encoder noise: 8e-4 rad RMS fault error at
    1e-3 s, 3.7e-4 rad at 1e-5 s). If the noise is not white per sample (quantisation,
    filtered encoders), pass a larger sigma_enc, up to ``sigma_enc * sqrt(1e-3 / h)``.
    """
    if not isinstance(gains, EkfGains):
        raise TypeError("gains: expected EkfGains")
    if not (np.isfinite(sigma_enc) and sigma_enc >= 0):
        raise ValueError(f"sigma_enc: must be finite and >= 0, got {sigma_enc!r}")
    if not (np.isfinite(h) and h > 0):
        raise ValueError(f"h: must be positive and finite, got {h!r}")
    n = int(n)
    damp = np.array(damping, dtype=float).ravel()
    if n < 1 or n != damp.shape[0]:
        raise ValueError(f"n: {n} does not match the arm's {damp.shape[0]} active joints")
    qdiag = np.concatenate([np.full(n, gains.sigma_q**2), np.full(n, gains.sigma_a**2),
                            np.full(n, gains.sigma_f**2)]) * h
    params = EkfParams(h=np.array([float(h)]), qdiag=qdiag,
                       r=np.full(n, float(sigma_enc) ** 2 + gains.r_floor),
                       fd=np.array([gains.fd_step]),
                       jac_every=np.array([int(gains.jacobian_every)], dtype=np.int64),
                       damp=damp)
    m = 3 * n
    state = EkfState(
        x=np.zeros(m), P=np.eye(m), u_prev=np.zeros(n), primed=np.zeros(1, dtype=np.int64),
        jac_count=np.zeros(1, dtype=np.int64),
        innov=np.zeros(n), T=np.zeros((m, m)), K=np.zeros((m, n)), W=np.zeros((m, n)),
        S=np.zeros((n, n)), LS=np.zeros((n, n)), M=np.zeros((n, n)), LM=np.zeros((n, n)),
        dadq=np.zeros((n, n)), dadqd=np.zeros((n, n)), a0=np.zeros(n), acc=np.zeros(n),
        qb=np.zeros(n), qdb=np.zeros(n), rhs=np.zeros(n), tmp=np.zeros(n))
    return params, state


def reset(state: EkfState, y0, qd0, p_fault, p_q: float = 1e-6, p_qd: float = 1.0,
          correlated: bool = False) -> None:
    """Initialise ``x = [y0, qd0, 0]`` and ``P = diag(p_q, p_qd, p_fault)`` in place.

    p_fault: prior variance of the fault (rad^2, scalar or (n,)), e.g. ``deg2rad(20)**2``;
    p_q (rad^2) and p_qd ((rad/s)^2) as scalars. ``correlated=True`` uses the exact prior
    of ``q = y0 - f`` instead: ``P_qq = p_q + p_fault``, ``P_qf = -p_fault`` (consistent
    when a fault may already be present at start).
    """
    n = state.u_prev.shape[0]
    y0 = np.broadcast_to(np.asarray(y0, dtype=float), (n,))
    qd0 = np.broadcast_to(np.asarray(0.0 if qd0 is None else qd0, dtype=float), (n,))
    pf = np.broadcast_to(np.asarray(p_fault, dtype=float), (n,))
    for name, v in (("y0", y0), ("qd0", qd0)):
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{name}: non-finite value")
    for name, v in (("p_fault", pf), ("p_q", np.asarray(p_q)), ("p_qd", np.asarray(p_qd))):
        if not (np.all(np.isfinite(v)) and np.all(v > 0)):
            raise ValueError(f"{name}: must be positive and finite")
    state.x[:n] = y0
    state.x[n:2 * n] = qd0
    state.x[2 * n:] = 0.0
    state.P[:] = 0.0
    idx = np.arange(n)
    state.P[idx, idx] = p_q + (pf if correlated else 0.0)
    state.P[n + idx, n + idx] = p_qd
    state.P[2 * n + idx, 2 * n + idx] = pf
    if correlated:
        state.P[idx, 2 * n + idx] = -pf
        state.P[2 * n + idx, idx] = -pf
    state.u_prev[:] = 0.0
    state.innov[:] = 0.0
    state.primed[0] = 0
    state.jac_count[0] = 0


@jit
def nb_ekf_begin(params, state):
    """Start a step: 0 when the filter was just reset (no prediction, update only), else 1
    when the model Jacobian is due this step (every ``jacobian_every`` predictions) or 2
    when only ``a0`` is. The caller then evaluates the model at ``state.x`` with the input
    ``state.u_prev``: ``a0`` (n,) into ``state.a0`` and, when 1, ``da/dq``, ``da/dqd`` by
    central differences (step ``params.fd``) into ``state.dadq``, ``state.dadqd``
    (the kernel's ``_ekf_model``), and calls `nb_ekf_step`."""
    if state.primed[0] == 0:
        return 0
    full = state.jac_count[0] == 0
    state.jac_count[0] += 1
    if state.jac_count[0] >= params.jac_every[0]:
        state.jac_count[0] = 0
    return 1 if full else 2


@jit
def _predict(P, S):
    """Euler mean step and ``P <- F P F^T + Q`` with ``F = I + h dfdx`` (block structure),
    from the model's a0, da/dq, da/dqd in S."""
    n = S.u_prev.shape[0]
    m = 3 * n
    h = P.h[0]
    x = S.x
    Pm = S.P
    T = S.T
    A = S.dadq
    B = S.dadqd
    a0 = S.a0
    # mean
    for i in range(n):
        x[i] += h * x[n + i]
        x[n + i] += h * a0[i]
    # T = F P
    for c in range(m):
        for i in range(n):
            T[i, c] = Pm[i, c] + h * Pm[n + i, c]
            s = 0.0
            for j in range(n):
                s += A[i, j] * Pm[j, c] + B[i, j] * Pm[n + j, c]
            T[n + i, c] = Pm[n + i, c] + h * s
            T[2 * n + i, c] = Pm[2 * n + i, c]
    # P = T F^T (row r of the result depends only on row r of T)
    for r in range(m):
        for i in range(n):
            Pm[r, i] = T[r, i] + h * T[r, n + i]
            s = 0.0
            for j in range(n):
                s += A[i, j] * T[r, j] + B[i, j] * T[r, n + j]
            Pm[r, n + i] = T[r, n + i] + h * s
            Pm[r, 2 * n + i] = T[r, 2 * n + i]
    qdiag = P.qdiag
    for r in range(m):
        for c in range(r + 1, m):
            v = 0.5 * (Pm[r, c] + Pm[c, r])
            Pm[r, c] = v
            Pm[c, r] = v
        Pm[r, r] += qdiag[r]
    return True


@jit
def _update(P, S, y):
    """Measurement ``y = q + f``: Kalman gain by Cholesky, Joseph-form covariance update."""
    n = y.shape[0]
    m = 3 * n
    x = S.x
    Pm = S.P
    T = S.T
    K = S.K
    W = S.W
    Sm = S.S
    LS = S.LS
    rhs = S.rhs
    tmp = S.tmp
    innov = S.innov
    R = P.r
    f0 = 2 * n
    # S = H P H^T + R
    for i in range(n):
        for j in range(n):
            Sm[i, j] = Pm[i, j] + Pm[i, f0 + j] + Pm[f0 + i, j] + Pm[f0 + i, f0 + j]
        Sm[i, i] += R[i]
    if not cholesky_factor(Sm, LS):
        return False
    # K = P H^T S^-1, row by row (S symmetric)
    for r in range(m):
        for j in range(n):
            rhs[j] = Pm[r, j] + Pm[r, f0 + j]
        cholesky_apply(LS, rhs, tmp)
        for j in range(n):
            K[r, j] = tmp[j]
    for i in range(n):
        innov[i] = y[i] - x[i] - x[f0 + i]
    for r in range(m):
        s = 0.0
        for i in range(n):
            s += K[r, i] * innov[i]
        x[r] += s
    # T = (I - K H) P
    for r in range(m):
        for c in range(m):
            s = Pm[r, c]
            for i in range(n):
                s -= K[r, i] * (Pm[i, c] + Pm[f0 + i, c])
            T[r, c] = s
    # W = T H^T
    for r in range(m):
        for i in range(n):
            W[r, i] = T[r, i] + T[r, f0 + i]
    # P = T - W K^T + K R K^T
    for r in range(m):
        for c in range(r, m):
            s = T[r, c]
            for i in range(n):
                s += K[c, i] * (R[i] * K[r, i] - W[r, i])
            Pm[r, c] = s
    # symmetrise: T - W K^T is symmetric in exact arithmetic; average both halves
    for r in range(m):
        for c in range(r + 1, m):
            s2 = T[c, r]
            for i in range(n):
                s2 += K[r, i] * (R[i] * K[c, i] - W[c, i])
            v = 0.5 * (Pm[r, c] + s2)
            Pm[r, c] = v
            Pm[c, r] = v
    return True


@jit
def nb_ekf_step(params, state, mode, model_ok, y, tau_meas, tau_ext):
    """One control step of the EKF after `nb_ekf_begin` (which returned ``mode``) and the
    model evaluation (``model_ok``: False when a mass matrix was not positive definite);
    see the module docstring for the timing convention.

    y, tau_meas, tau_ext: (n,) encoder readings (rad), measured joint torques and the
    external generalised force ``J^T F`` (N m; zeros when there is no contact). Estimates:
    ``state.x = [q_hat, qd_hat, f_hat]``, covariance ``state.P``. Returns False (state left
    partly updated) if the model or the innovation covariance was not positive definite.
    Allocates nothing.
    """
    n = y.shape[0]
    ok = model_ok
    if ok and mode != 0:
        _predict(params, state)
    if ok:
        ok = _update(params, state, y)
    for i in range(n):
        state.u_prev[i] = tau_meas[i] + tau_ext[i]
    state.primed[0] = 1
    return ok

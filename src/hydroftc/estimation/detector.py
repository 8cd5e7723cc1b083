"""The project's own encoder-fault estimator and the fault detector (not in the paper).

Why. With the paper's ESO the constant encoder fault is not observable in free motion
(PAPER_NOTES section 4; `hydroftc analyze`): the estimate decays back to zero with a ~20 s
time constant. The fault becomes observable only through the model (gravity, contact
stiffness), which makes a model-based estimate as wrong as the model (a 10 % mass error
biases it by several degrees). hydroftc's estimator instead uses the one property that
separates a sensor fault from motion: a real joint angle is continuous with a bounded
acceleration that the measured torque explains, while an encoder fault changes abruptly.

Design ("jump-hold observer", per joint, uses only y, the pressures, the force sensor, the
valve input and the nominal model):

* corrected reading ``y_c = y - f_hat``;
* a third-order ESO on ``(q_hat, qd_hat, d_hat)`` with the model acceleration
  ``a = M^-1(y_c) (tau_meas - C(y_c, qd_hat) qd_hat - G(y_c) + J^T F_c)`` as known input and
  a lumped disturbance ``d_hat`` that absorbs model error; poles at ``-omega`` (triple);
* innovation ``r = y_c - q_hat``. While ``|r|`` exceeds the gate ``r_thr`` the measurement
  is not used (innovation gating: the ESO predicts from the model), and the residuals are
  accumulated; after ``n_confirm`` consecutive gated samples the mean residual is declared
  a fault jump and added to ``f_hat`` (detection). A single noise outlier is rejected.
* Threshold rule: ``r_thr = max(k_sigma * sigma_enc, r_min)``, with the encoder noise
  standard deviation ``sigma_enc`` of the sensor and ``k_sigma = 6`` by default (a
  false-alarm probability below 1e-9 per sample for Gaussian noise, and confirmation
  needs several samples in a row), ``r_min`` a floor for model error.

Faults that change slower than the ESO tracks (drifts, slow ramps) stay below the gate
and are neither detected nor estimated: docs/estimators.md reports where this fails.

The detector flag for every estimator is ``|fault estimate| > threshold`` (encoder:
``r_thr``; force: ``force_thr``), so paper and project estimators are compared alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .._jit import jit
from .._validate import zoh

__all__ = ["DetectorParams", "DetectorState", "JumpHoldGains", "make_detector"]


@dataclass(frozen=True)
class JumpHoldGains:
    """Settings of the jump-hold observer; see the module docstring."""

    omega: float = 60.0  # 1/s, triple pole of the tracking ESO
    k_sigma: float = 6.0
    r_min: float = np.deg2rad(0.3)  # rad
    n_confirm: int = 20  # control samples
    force_threshold: float = 1.0  # N

    def __post_init__(self):
        for name in ("omega", "k_sigma", "r_min", "force_threshold"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be positive and finite")
        if int(self.n_confirm) < 1:
            raise ValueError("n_confirm: must be >= 1")

    def threshold(self, sigma_enc: float) -> float:
        return max(self.k_sigma * sigma_enc, self.r_min)


class DetectorParams(NamedTuple):
    Phi: np.ndarray  # (3, 3) ESO with measurement injection, state [q, qd, d]
    Gam: np.ndarray  # (3, 2) inputs [y_c, a]
    Phi_open: np.ndarray  # (3, 3) prediction without measurement
    Gam_open: np.ndarray  # (3, 2)
    thr: np.ndarray  # (1,) encoder threshold, rad
    force_thr: np.ndarray  # (1,) N
    n_confirm: np.ndarray  # (1,) int64


class DetectorState(NamedTuple):
    zj: np.ndarray  # (n, 3) [q_hat, qd_hat, d_hat]
    fhat: np.ndarray  # (n,) encoder fault estimate
    acc: np.ndarray  # (n,) residual sums while gated
    count: np.ndarray  # (n,) int64
    flag: np.ndarray  # (n,) detection flags (float 0/1)
    force_flag: np.ndarray  # (1,)


def jump_hold_matrices(omega: float, h: float):
    """The jump-hold observer's matrices at period h: ``Phi, Gam`` (the triple-pole ESO
    with poles at ``-omega``, exact ZOH) and ``Po, Go`` (the same chain held open: the
    prediction while a jump is held)."""
    l1, l2, l3 = 3 * omega, 3 * omega**2, omega**3
    A = np.array([[-l1, 1.0, 0.0], [-l2, 0.0, 1.0], [-l3, 0.0, 0.0]])
    B = np.array([[l1, 0.0], [l2, 1.0], [l3, 0.0]])
    Ao = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    Bo = np.array([[0.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    Phi, Gam = zoh(A, B, h)
    Po, Go = zoh(Ao, Bo, h)
    return Phi, Gam, Po, Go


def make_detector(g: JumpHoldGains, sigma_enc: float, h: float, n: int,
                  sigma_force: float = 0.0):
    """Parameters and a zero state of the jump-hold observer for n joints at period h.

    sigma_enc (rad), sigma_force (N): the ASSUMED sensor noise standard deviations; the
    encoder gate is ``max(k_sigma sigma_enc, r_min)``, the force flag threshold
    ``max(force_threshold, k_sigma sigma_force)``.
    """
    Phi, Gam, Po, Go = jump_hold_matrices(g.omega, h)
    params = DetectorParams(Phi, Gam, Po, Go, np.array([g.threshold(sigma_enc)]),
                            np.array([max(g.force_threshold, g.k_sigma * sigma_force)]),
                            np.array([int(g.n_confirm)], dtype=np.int64))
    state = DetectorState(np.zeros((n, 3)), np.zeros(n), np.zeros(n),
                          np.zeros(n, dtype=np.int64), np.zeros(n), np.zeros(1))
    return params, state


@jit
def nb_jump_hold_step(P, S, y, acc_model):
    """Advance the jump-hold observer by one control step (y, acc_model: (n,))."""
    n = y.shape[0]
    thr = P.thr[0]
    for j in range(n):
        yc = y[j] - S.fhat[j]
        r = yc - S.zj[j, 0]
        gated = abs(r) > thr
        if gated:
            S.acc[j] += r
            S.count[j] += 1
            if S.count[j] >= P.n_confirm[0]:
                S.fhat[j] += S.acc[j] / S.count[j]
                S.acc[j] = 0.0
                S.count[j] = 0
                gated = False
                yc = y[j] - S.fhat[j]
        else:
            S.acc[j] = 0.0
            S.count[j] = 0
        z0 = S.zj[j, 0]
        z1 = S.zj[j, 1]
        z2 = S.zj[j, 2]
        a = acc_model[j]  # once: the stores to S.zj may alias it, as far as LLVM knows
        if gated:
            for r_ in range(3):
                S.zj[j, r_] = (P.Phi_open[r_, 0] * z0 + P.Phi_open[r_, 1] * z1
                               + P.Phi_open[r_, 2] * z2 + P.Gam_open[r_, 1] * a)
            S.zj[j, 1] += P.Gam_open[1, 1] * z2  # disturbance held during the gap
        else:
            for r_ in range(3):
                S.zj[j, r_] = (P.Phi[r_, 0] * z0 + P.Phi[r_, 1] * z1 + P.Phi[r_, 2] * z2
                               + P.Gam[r_, 0] * yc + P.Gam[r_, 1] * a)


@jit
def nb_detector_step(P, S, fault_est, force_fault_est):
    """Detection flags: ``|fault estimate| > threshold`` per encoder and for the force."""
    for j in range(fault_est.shape[0]):
        S.flag[j] = 1.0 if abs(fault_est[j]) > P.thr[0] else 0.0
    m = 0.0
    for k in range(3):
        m = max(m, abs(force_fault_est[k]))
    S.force_flag[0] = 1.0 if m > P.force_thr[0] else 0.0


def run_offline(model, y: np.ndarray, x3: np.ndarray, h: float, gains: JumpHoldGains,
                sigma_enc: float = 0.0, q0_velocity=None) -> dict:
    """Re-run the jump-hold observer from recorded measurements alone (free motion).

    model: `RobotModel` (nominal); y: (N, n) encoder readings and x3: (N, n) actuator
    torque states from the pressure sensors, sampled every control step h. Returns
    ``q_hat``, ``qd_hat``, ``fault`` (N, n): what the kernel computes in the loop, which
    shows the estimator uses nothing the real controller lacks.
    """
    from ..model.hydraulics import _geometry_py, actuator_table

    n = model.arm.n
    params, state = make_detector(gains, sigma_enc, h, n)
    tab = actuator_table(list(model.actuators))
    N = y.shape[0]
    out = {k: np.zeros((N, n)) for k in ("q_hat", "qd_hat", "fault")}
    state.zj[:, 0] = y[0]
    if q0_velocity is not None:
        state.zj[:, 1] = q0_velocity
    acc = np.zeros(n)
    for k in range(N):
        qc = y[k] - state.fhat
        qdc = state.zj[:, 1].copy()
        tau = np.array([_geometry_py(tab[j], qc[j])[1] * x3[k, j] for j in range(n)])
        acc[:] = model.arm.forward_dynamics(qc, qdc, tau)
        nb_jump_hold_step(params, state, y[k].copy(), acc)
        out["q_hat"][k] = state.zj[:, 0]
        out["qd_hat"][k] = state.zj[:, 1]
        out["fault"][k] = state.fhat
    return out

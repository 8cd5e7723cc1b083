"""Offline re-runs of the kernel's estimators on recorded measurements.

`run_ekf_offline` drives the same compiled EKF step as the closed loop
(`hydroftc.engine.kernel.ekf_step`: `hydroftc.estimation.ekf` with its model evaluated by
the engine's physics of the nominal arm), here over the generic engine physics.
"""

from __future__ import annotations

import numpy as np

from ..estimation.ekf import EkfGains, make_ekf, reset
from ..model.environment import Wall
from ..model.hydraulics import N_H
from . import kernel
from .layout import make_work, pack_params

__all__ = ["model_arrays", "run_ekf_offline"]


def model_arrays(arm) -> tuple[np.ndarray, np.ndarray]:
    """The engine's parameters ``p`` and work ``w`` of a bare `SerialArm` (no actuators, no
    wall): enough for its rigid-body functions (kinematics, M, bias, J)."""
    p = pack_params(arm, np.zeros((arm.n, N_H)), Wall(enabled=False).array())
    return p, make_work(p)


def run_ekf_offline(arm, y: np.ndarray, tau: np.ndarray, h: float, gains: EkfGains,
                    sigma_enc: float = 0.0, qd0=None, tau_ext=None,
                    p_fault: float = np.deg2rad(20.0) ** 2) -> dict:
    """Re-run the EKF on recorded encoder readings y (N, n) and measured torques tau (N, n).

    arm: the NOMINAL `SerialArm`; tau_ext: optional (N, n) external generalised force; qd0:
    initial velocity (default 0). Returns ``q_hat``, ``qd_hat``, ``fault``, ``fault_std``
    (N, n), the final covariance ``P`` (3n, 3n) and ``ok`` (N,) bool per step.
    """
    y = np.ascontiguousarray(y, dtype=float)
    tau = np.ascontiguousarray(tau, dtype=float)
    n = arm.n
    if y.ndim != 2 or y.shape[1] != n or tau.shape != y.shape:
        raise ValueError(f"y, tau: expected matching shapes (N, {n}), got {y.shape}, {tau.shape}")
    N = y.shape[0]
    if tau_ext is None:
        tau_ext = np.zeros((N, n))
    else:
        tau_ext = np.ascontiguousarray(tau_ext, dtype=float)
        if tau_ext.shape != y.shape:
            raise ValueError(f"tau_ext: expected shape {y.shape}, got {tau_ext.shape}")
    params, state = make_ekf(gains, sigma_enc, h, n, arm.joint_damping())
    reset(state, y[0], np.zeros(n) if qd0 is None else qd0, p_fault)
    p, w = model_arrays(arm)
    out = {k: np.zeros((N, n)) for k in ("q_hat", "qd_hat", "fault", "fault_std")}
    ok = np.zeros(N, dtype=bool)
    diag_f = np.arange(2 * n, 3 * n)
    for k in range(N):
        ok[k] = kernel.ekf_step(params, state, p, w, y[k], tau[k], tau_ext[k])
        out["q_hat"][k] = state.x[:n]
        out["qd_hat"][k] = state.x[n:2 * n]
        out["fault"][k] = state.x[2 * n:]
        out["fault_std"][k] = np.sqrt(np.maximum(state.P[diag_f, diag_f], 0.0))
    out["P"] = state.P.copy()
    out["ok"] = ok
    return out

"""Backstepping sliding-mode controller (FBSMC), eqs. (27)-(31), with the adaptive law (29).

Per control step, with the signals chosen by the reconfiguration block (q_c, qd_c, F_c)::

    e1 = q_c - x1d,  e2 = qd_c - x2d,  s1 = e2 + lambda e1                      (27)
    x2s = x2d - lambda e1,  x2s' = x2d' - lambda e2                              (28)
    Delta_hat' = -gamma_Delta s1                                                 (29)
    tau_d = M x2s' + C x2s + G - J^T F_c + Delta_hat - K1 s1 - eta1 tanh(s1/delta) (30)
    x3d = tau_d / J_a                 (actuator level: x3 = A1 P1 - A2 P2, tau = J_a x3)
    s2 = x3 - x3d
    u = g^-1 (-f + xl_hat + x3d' - K2 s2 - eta2 sign(s2) - J_a s1)                (31)

Deviations (docs/paper-deviations.md): ``-J^T F_c`` because hydroftc's F_ext is the force
on the end effector; ``+xl_hat`` (the paper prints ``-d/dt xl_hat``), which the Lyapunov
argument (33)-(34) needs since the leakage enters ``x3'`` with a minus sign; ``x3d'`` by one
of `X3D_DOT_METHODS`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .._jit import jit
from .._validate import positive_gains

__all__ = ["FbsmcGains", "X3D_DOT_METHODS"]

# "difference": backward difference of x3d over the control step, low-passed with time
# constant tau (tau = 0: raw difference); "none": x3d' = 0 (ablation).
X3D_DOT_METHODS = {"difference": 0, "none": 1}


def _pos(name, v, n):
    return positive_gains(name, v, (n,))


@dataclass(frozen=True)
class FbsmcGains:
    """Section V-A gains by default: lambda = 1000, K1 = K2 = 120, eta1 = eta2 = 0.5.

    Every gain but ``delta`` (the boundary layer of tanh) is per joint: a scalar for all
    joints or an array (n,); ``gamma_delta`` is the adaptive law's gain of (29)."""

    n: int
    lam: np.ndarray = field(default_factory=lambda: np.array(1000.0))
    k1: np.ndarray = field(default_factory=lambda: np.array(120.0))
    eta1: np.ndarray = field(default_factory=lambda: np.array(0.5))
    delta: float = 1e-4
    k2: np.ndarray = field(default_factory=lambda: np.array(120.0))
    eta2: np.ndarray = field(default_factory=lambda: np.array(0.5))
    gamma_delta: np.ndarray = field(default_factory=lambda: np.array(1.0))
    x3d_dot: str = "difference"
    x3d_filter_tau: float = 0.0

    def __post_init__(self):
        for name in ("lam", "k1", "eta1", "k2", "eta2", "gamma_delta"):
            object.__setattr__(self, name, _pos(name, getattr(self, name), self.n))
        v = float(self.delta)
        if not (np.isfinite(v) and v > 0):
            raise ValueError("delta: must be positive and finite")
        if self.x3d_dot not in X3D_DOT_METHODS:
            raise ValueError(f"x3d_dot: one of {sorted(X3D_DOT_METHODS)}")
        if not (np.isfinite(self.x3d_filter_tau) and self.x3d_filter_tau >= 0):
            raise ValueError("x3d_filter_tau: must be >= 0")

    def array(self) -> np.ndarray:
        """(n, 6) per-joint [lam, k1, eta1, k2, eta2, gamma_delta]."""
        return np.stack([self.lam, self.k1, self.eta1, self.k2, self.eta2, self.gamma_delta],
                        axis=1)


@jit
def nb_sign(x):
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0

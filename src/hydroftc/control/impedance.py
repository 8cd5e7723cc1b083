"""Position-based impedance control (PB-IC), eqs. (2)-(3).

    D_m dX'' + B_m dX' + K_m dX = u_imp                                          (2)
    u_imp = K_Pf (F - F_d) + K_If int (F - F_d)                                  (3)
    X_ref = X_d + dX

hydroftc's F is the force the environment applies on the end effector, so pressing too hard
(``F > F_d``) must move the reference out of the wall: with that convention (2)-(3) hold as
printed when ``dX = X_ref - X_d`` (the paper writes ``X_d - X_ref`` with the opposite force
sign). The filter is integrated at the control rate by semi-implicit Euler; ``X_ref'`` and
``X_ref''`` follow from the filter state, so the inverse kinematics gets consistent
derivatives. The case-2 gain ``eta_f`` appears in no equation of the paper and is not used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._jit import jit

__all__ = ["ImpedanceGains", "nb_impedance_step"]


@dataclass(frozen=True)
class ImpedanceGains:
    """Diagonal gains per Cartesian axis (3,): case 2 uses D=10, B=100, K=500, KP=4, KI=60."""

    D: np.ndarray
    B: np.ndarray
    K: np.ndarray
    KP: np.ndarray
    KI: np.ndarray

    def array(self) -> np.ndarray:
        a = np.stack([np.broadcast_to(np.asarray(getattr(self, k), float), (3,))
                      for k in ("D", "B", "K", "KP", "KI")])
        if not np.all(np.isfinite(a)) or np.any(a[0] <= 0) or np.any(a[1:] < 0):
            raise ValueError("impedance: D must be > 0 and B, K, KP, KI >= 0 (finite)")
        return a


@jit
def nb_impedance_step(gains, st, F, Fd, h, out_acc):
    """Advance st = [dX (3), dX' (3), int(F - Fd) (3)] by h; write dX'' (3) to out_acc."""
    for k in range(3):
        e = F[k] - Fd[k]
        st[6 + k] += e * h
        u = gains[3, k] * e + gains[4, k] * st[6 + k]
        acc = (u - gains[1, k] * st[3 + k] - gains[2, k] * st[k]) / gains[0, k]
        st[3 + k] += acc * h
        st[k] += st[3 + k] * h
        out_acc[k] = acc

"""Stability of the position-based impedance force loop (2)-(3) against a stiff wall.

With a perfect inner position loop (X follows X_ref) and the wall force ``F = K_e p`` along
its normal, (2)-(3) close the loop

    D dX'' + B dX' + K dX = KP (F - F_d) + KI int (F - F_d),   F = -K_e dX + ...

whose characteristic polynomial is ``D s^3 + B s^2 + (K + KP K_e) s + KI K_e``. By
Routh-Hurwitz it is stable iff all coefficients are positive and
``B (K + KP K_e) > D KI K_e``. A real inner loop only adds lag, so this is a necessary
condition for the closed loop with the FBSMC.
"""

from __future__ import annotations

import numpy as np

__all__ = ["force_loop"]


def force_loop(D: float, B: float, K: float, KP: float, KI: float, K_e: float) -> dict:
    """Roots, Routh-Hurwitz verdict and margin ``B (K + KP K_e) / (D KI K_e)``."""
    coeffs = np.array([D, B, K + KP * K_e, KI * K_e], dtype=float)
    if not np.all(np.isfinite(coeffs)) or D <= 0:
        raise ValueError("D: impedance mass must be positive and finite")
    roots = np.roots(coeffs) if KI * K_e != 0 else np.roots(coeffs[:3])
    lhs = B * (K + KP * K_e)
    rhs = D * KI * K_e
    stable = bool(np.all(coeffs[:3] > 0) and (rhs == 0 or lhs > rhs))
    return {
        "characteristic": coeffs.tolist(),
        "roots": [[float(r.real), float(r.imag)] for r in roots],
        "stable": stable,
        "routh_margin": float(lhs / rhs) if rhs > 0 else None,
        "max_real": float(np.max(roots.real)),
    }

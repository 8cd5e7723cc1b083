"""Small shared helpers: gain validation and zero-order-hold discretisation."""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm


def positive_gains(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    """Broadcast a scalar or check an array of gains: positive, finite, of `shape`."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(shape, float(arr))
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"{name}: gains must be positive and finite, got {arr.tolist()}")
    return arr


def zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation of ``x' = A x + B u`` with u held over h: ``(Phi, Gamma)``."""
    m, k = B.shape
    aug = np.zeros((m + k, m + k))
    aug[:m, :m] = A * h
    aug[:m, m:] = B * h
    E = expm(aug)
    return E[:m, :m], E[:m, m:]

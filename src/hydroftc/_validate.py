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


_ZOH_CACHE: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
_ZOH_CACHE_SIZE = 256


def zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation of ``x' = A x + B u`` with u held over h: ``(Phi, Gamma)``.

    Memoised on the exact bytes of A, B and h (a sweep builds the same observers for
    every point: the matrix exponentials were half of a run's set-up); returns copies."""
    A = np.ascontiguousarray(A, dtype=float)
    B = np.ascontiguousarray(B, dtype=float)
    key = (A.shape, B.shape, A.tobytes(), B.tobytes(), float(h))
    hit = _ZOH_CACHE.get(key)
    if hit is None:
        hit = _zoh(A, B, h)
        if len(_ZOH_CACHE) >= _ZOH_CACHE_SIZE:
            _ZOH_CACHE.clear()
        _ZOH_CACHE[key] = hit
    return hit[0].copy(), hit[1].copy()


def _zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    m, k = B.shape
    aug = np.zeros((m + k, m + k))
    aug[:m, :m] = A * h
    aug[:m, m:] = B * h
    E = expm(aug)
    return E[:m, :m], E[:m, m:]

"""Levant's arbitrary-order robust exact differentiator (the paper's Remark 1, ref. [53]).

The paper obtains the joint velocity ``x2`` and acceleration ``x2'`` from the encoder angle
with "Levant's differentiator" and gives no formula or gains. This module implements the
standard *recursive* form of Levant (2003), "Higher-order sliding modes, differentiation
and output-feedback control", Int. J. Control 76(9-10), 924-941 (not the non-recursive
form of Levant 2005, "Homogeneity approach to high-order sliding mode design", whose gains
differ). For a signal ``f`` whose ``k``-th
derivative is Lipschitz with constant ``L`` (``|f^(k+1)| <= L``)::

    z_0' = v_0,      v_0 = -lam_k     L^(1/(k+1)) |z_0 - f      |^(k/(k+1)) sign(z_0 - f) + z_1
    z_i' = v_i,      v_i = -lam_(k-i) L^(1/(k+1-i)) |z_i - v_(i-1)|^((k-i)/(k+1-i))
                                                             sign(z_i - v_(i-1)) + z_(i+1)
    z_k' = -lam_0 L sign(z_k - v_(k-1))

so ``z_i -> f^(i)`` in finite time. Gains (Levant 2003, "a possible choice" for
k <= 5): ``lam_0 = 1.1, lam_1 = 1.5, lam_2 = 2, lam_3 = 3, lam_4 = 5, lam_5 = 8``; for
``k = 1`` this is the super-twisting differentiator with ``1.1 L`` and ``1.5 L^(1/2)``.

Array convention here: ``lambdas[i]`` is the gain of the equation of ``z_i``, i.e.
``lambdas = (lam_k, lam_(k-1), ..., lam_0)`` (state order), see `levant_gains`.

Discretisation (``t_j = j dt``, ``v_i`` evaluated at ``z(t_j)`` and the sample ``f(t_j)``):

* ``"euler"`` (default, `nb_levant_step`): explicit Euler,
  ``z_i(t_j + dt) = z_i(t_j) + dt v_i``. Simple, but the derivatives come out half a
  step early: ``z_1(t_j) -> f'(t_j + dt/2)``, an ``O(dt)`` bias (measured on ``sin t``,
  k = 2: ``max |z_1 - f'| = 0.5 dt``).
* ``"taylor"`` (`nb_levant_step_taylor`): the explicit scheme of Livne and Levant (2014),
  "Proper discretization of homogeneous differentiators", Automatica 50 (2014):
  ``z_i(t_j + dt) = z_i + dt v_i + sum_{s=2}^{k-i} dt^s / s! z_(i+s)``, which keeps the
  asymptotic accuracy below.

Accuracy (Levant 2003; the homogeneity law ``eps ~ L dt^(k+1)``): with noise
``|f - f0| <= eps`` the differentiator reaches, in finite time,
``|z_i - f0^(i)| <= mu_i L^(i/(k+1)) eps^((k+1-i)/(k+1))``; with sampling step ``dt`` and
no noise ``|z_i - f0^(i)| <= mu_i L dt^(k+1-i)`` (``"taylor"``; ``"euler"`` has
``O(dt)`` for every ``i >= 1``). Constants ``mu_i`` depend on the gains only.
"""

from __future__ import annotations

import numpy as np

from .._jit import jit

__all__ = [
    "levant_differentiate",
    "levant_gains",
    "nb_levant_line_gains",
    "nb_levant_run",
    "nb_levant_step",
    "nb_levant_step_gains",
    "nb_levant_step_taylor",
    "two_thirds_power",
]

# Levant (2003): lam_0 .. lam_5, indexed by the homogeneity degree (lam_0 in the last line).
_LEVANT_2003 = (1.1, 1.5, 2.0, 3.0, 5.0, 8.0)
MAX_TABLE_ORDER = len(_LEVANT_2003) - 1


def levant_gains(order: int) -> np.ndarray:
    """Gains of the order-``order`` recursive differentiator, in state order, shape (order+1,).

    ``levant_gains(k)[i]`` multiplies the correction of ``z_i``: for ``k = 2`` this is
    ``[2.0, 1.5, 1.1]`` (Levant 2003's ``lam_2, lam_1, lam_0``). Orders 1 to 5.
    """
    if isinstance(order, bool) or not isinstance(order, int | np.integer):
        raise ValueError(f"order: must be an integer, got {order!r}")
    if not 1 <= order <= MAX_TABLE_ORDER:
        raise ValueError(
            f"order: Levant's gain table covers orders 1 to {MAX_TABLE_ORDER}, got {order}"
        )
    return np.array(_LEVANT_2003[order::-1], dtype=np.float64)


# Seed of `two_thirds_power`: the float with bits ``_INV_CBRT_SEED - bits(a) // 3`` is
# a^(-1/3) within 3.5 % for every normal a (the bits are about 2^52 (log2 x + 1023); the
# constant is the scan's best over one period of the exponent, a in [1, 8)).
_INV_CBRT_SEED = 0x553EF10CB295E9E2
_MIN_NORMAL = 2.2250738585072014e-308
_MAX_FLOAT = 1.7976931348623157e308
_THIRD = 1.0 / 3.0
_TWO_NINTHS = 2.0 / 9.0


@jit
def two_thirds_power(a):
    """``a^(2/3)`` for ``a >= 0``, inline: within 1.4 units in the last place of the exact
    value for every normal ``a`` (``tests/test_levant.py`` checks it in exact rational
    arithmetic), in about 40 instructions against ``pow``'s 130.

    ``pow(a, 2.0 / 3.0)`` is not a^(2/3): its exponent is rounded (by 3.7e-17), which
    moves the result by ``3.7e-17 |ln a|`` relative, up to 7 units in the last place for
    the differentiator's errors of 1e-9 to 0.1. Here ``r = a^(-1/3)`` comes from a seed
    of its bits (`_INV_CBRT_SEED`) and two third-order steps of
    ``r <- r (1 - h)^(-1/3) = r (1 + h/3 + 2 h^2 / 9 + ...)``, ``h = 1 - a r^3``
    (3.5 % -> 2e-4 -> 4e-11), then ``y = a r`` and one first-order correction
    ``y (1 + h / 3)``. ``a r^3`` is formed as ``(a r) r^2``, whose factors stay normal at
    both ends of the range. Zero, subnormals, inf and nan go to ``pow``."""
    if not (a >= _MIN_NORMAL and a <= _MAX_FLOAT):
        return a ** (2.0 / 3.0)
    r = np.int64(_INV_CBRT_SEED - np.float64(a).view(np.int64) // 3).view(np.float64)
    for _ in range(2):
        h = 1.0 - (a * r) * (r * r)
        r = r + r * (h * (_THIRD + h * _TWO_NINTHS))
    y = a * r
    h = 1.0 - y * (r * r)
    return y + y * (h * _THIRD)


@jit
def _line_power(a, p):
    """``a^((p-1)/p)`` for a line of homogeneity degree p, ``a >= 0``: 1 for p = 1, the
    square root for p = 2 (correctly rounded, and a fifth of the cost of the C library's
    ``pow(a, 0.5)``, which is off by one unit in the last place for about 1 value in
    1300), `two_thirds_power` for p = 3 (the second-order differentiator's top line),
    ``pow`` otherwise."""
    if p == 1:
        return 1.0
    if p == 2:
        return np.sqrt(a)
    if p == 3:
        return two_thirds_power(a)
    return a ** ((p - 1.0) / p)


@jit
def _gain_line(z, i, k, ref, dt, gi):
    """Line ``i`` (degree ``p = k + 1 - i``) of one explicit-Euler step, in place, with its
    factor ``gi = -lambda_i L^(1/p)``; returns its ``v_i``, the next line's reference."""
    e = z[i] - ref
    s = 1.0 if e > 0.0 else (-1.0 if e < 0.0 else 0.0)
    mag = _line_power(abs(e), k + 1 - i)
    v = gi * mag * s
    if i < k:
        v += z[i + 1]  # old z_(i+1): it is updated after this line
    z[i] += dt * v
    return v


@jit
def nb_levant_step(z, f, dt, L, lambdas):
    """One explicit-Euler step of the recursive differentiator, in place, no allocation.

    z: (k+1,) state ``[z_0, ..., z_k]`` at ``t`` (estimates of ``f, f', ..., f^(k)``),
    overwritten with the state at ``t + dt``; f: the sample ``f(t)``; dt: s; L: Lipschitz
    constant of ``f^(k)`` (units of ``f`` per s^(k+1)); lambdas: (k+1,) float64 gains in
    state order (`levant_gains`). Callable from other compiled kernels.
    """
    k = z.shape[0] - 1
    ref = f  # f for z_0, v_(i-1) for z_i
    for i in range(k + 1):
        p = k + 1 - i  # homogeneity degree of this line: p = k+1 ... 1
        ref = _gain_line(z, i, k, ref, dt, -lambdas[i] * L ** (1.0 / p))


@jit
def nb_levant_line_gains(lambdas, L, out):
    """Per-line factors ``out[i] = -lambda_i L^(1/p_i)`` (p_i = k + 1 - i) of
    `nb_levant_step`, (k+1,): constant over a run, so a kernel computes them once."""
    k = lambdas.shape[0] - 1
    for i in range(k + 1):
        p = k + 1 - i
        out[i] = -lambdas[i] * L ** (1.0 / p)


@jit
def nb_levant_step_gains(z, f, dt, g):
    """`nb_levant_step` with the factors ``g`` of `nb_levant_line_gains` (same arithmetic,
    bit for bit: ``-lambda_i L^(1/p)`` is the left-most product of each line there).
    The second order (the kernel's default) is unrolled, so each line's degree is a
    constant that selects its power at compile time."""
    k = z.shape[0] - 1
    if k == 2:
        v = _gain_line(z, 0, 2, f, dt, g[0])
        v = _gain_line(z, 1, 2, v, dt, g[1])
        _gain_line(z, 2, 2, v, dt, g[2])
        return
    ref = f
    for i in range(k + 1):
        ref = _gain_line(z, i, k, ref, dt, g[i])


@jit
def nb_levant_step_taylor(z, f, dt, L, lambdas):
    """Like `nb_levant_step`, with the Taylor terms of Livne and Levant (2014), in place.

    ``z_i += dt v_i + sum_{s=2}^{k-i} dt^s / s! z_(i+s)`` (old values of ``z``), which
    removes the ``O(dt)`` lag of explicit Euler (module docstring).
    """
    k = z.shape[0] - 1
    ref = f
    for i in range(k + 1):
        p = k + 1 - i
        e = z[i] - ref
        s = 1.0 if e > 0.0 else (-1.0 if e < 0.0 else 0.0)
        mag = _line_power(abs(e), p)
        v = -lambdas[i] * L ** (1.0 / p) * mag * s
        if i < k:
            v += z[i + 1]
        # z_(i+1..k) still hold their values at t: they are updated later in this loop
        incr = dt * v
        c = dt
        for m in range(2, k - i + 1):
            c *= dt / m  # dt^m / m!
            incr += c * z[i + m]
        z[i] += incr
        ref = v


@jit
def nb_levant_run(samples, dt, L, lambdas, z, out, taylor):
    """Run the differentiator over ``samples`` (N,); ``out[j]`` = state at ``t_j`` (N, k+1).

    ``z`` (k+1,) holds the initial state on entry and the state after the last sample on
    exit. ``out[j]`` is the estimate at the sampling instant ``t_j`` (built from the samples
    before ``t_j``), the ordering for which the accuracy laws hold. ``taylor`` selects
    `nb_levant_step_taylor` instead of `nb_levant_step`.
    """
    N = samples.shape[0]
    m = z.shape[0]
    for j in range(N):
        for i in range(m):
            out[j, i] = z[i]
        if taylor:
            nb_levant_step_taylor(z, samples[j], dt, L, lambdas)
        else:
            nb_levant_step(z, samples[j], dt, L, lambdas)


def _positive_finite(name: str, value) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a number, got {value!r}") from None
    if not np.isfinite(x) or x <= 0.0:
        raise ValueError(f"{name}: must be a finite number > 0, got {value!r}")
    return x


def levant_differentiate(
    samples,
    dt: float,
    order: int = 2,
    lipschitz: float = 1.0,
    *,
    gains=None,
    discretization: str = "euler",
) -> np.ndarray:
    """Estimate ``f, f', ..., f^(order)`` from uniformly sampled ``samples`` (Remark 1).

    Parameters
    ----------
    samples : (N,) array
        ``f(t_j)`` at ``t_j = j dt``; finite.
    dt : float
        Sampling step, s (> 0).
    order : int
        Differentiator order ``k >= 1`` (1 to 5 with the default gains).
    lipschitz : float
        ``L > 0``, a bound on ``|f^(k+1)|`` (units of ``f`` / s^(k+1)).
    gains : (order+1,) array, optional
        Gains in state order; default `levant_gains(order)` (Levant 2003).
    discretization : {"euler", "taylor"}
        Explicit Euler (default) or Livne-Levant's Taylor-corrected scheme (module
        docstring).

    Returns
    -------
    (N, order+1) array
        Row ``j`` holds ``[z_0, ..., z_k]`` at ``t_j``. The state starts at
        ``z_0 = samples[0]``, ``z_i = 0`` otherwise, so early rows are the transient; the
        estimates are exact (up to the discretisation and noise bounds in the module
        docstring) after a finite time that grows with the initial error and falls with L.
    """
    if isinstance(order, bool) or not isinstance(order, int | np.integer) or order < 1:
        raise ValueError(f"order: must be an integer >= 1, got {order!r}")
    dt = _positive_finite("dt", dt)
    L = _positive_finite("lipschitz", lipschitz)
    f = np.asarray(samples, dtype=np.float64)
    if f.ndim != 1 or f.shape[0] < 1:
        raise ValueError(f"samples: expected a non-empty 1-D array, got shape {f.shape}")
    if not np.all(np.isfinite(f)):
        raise ValueError("samples: contains non-finite values")
    if gains is None:
        lam = levant_gains(int(order))
    else:
        lam = np.asarray(gains, dtype=np.float64)
        if lam.shape != (order + 1,):
            raise ValueError(f"gains: expected shape {(order + 1,)}, got {lam.shape}")
        if not np.all(np.isfinite(lam)) or np.any(lam <= 0.0):
            raise ValueError("gains: must be finite and > 0")
    if discretization not in ("euler", "taylor"):
        raise ValueError(f"discretization: must be 'euler' or 'taylor', got {discretization!r}")
    z = np.zeros(order + 1)
    z[0] = f[0]
    out = np.empty((f.shape[0], order + 1))
    nb_levant_run(np.ascontiguousarray(f), dt, L, lam, z, out, discretization == "taylor")
    return out

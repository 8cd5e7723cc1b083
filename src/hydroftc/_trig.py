"""Cosine, sine and tanh inline in compiled code: addition formulas from tables.

A libm ``sincos`` is a real call of about 110 instructions, and the x86-64 calling convention
saves no vector register, so every float live across it is spilled to the stack and loaded
again. The closed loop evaluates the joint angles' cos and sin at every plant stage, in the
controller's and the observers' models and in the references: 8 calls a case-1 step were
left after the RK4's later stages took angle addition (`physics.joint_trig_near`).
`cos_sin_tab` takes them from the nearest node ``th_k = k TRIG_GRID`` of a table
of ``math.cos``, ``math.sin`` (libm, at import) by angle addition::

    cos(th_k + d) = c_k - (s_k sin d + c_k (1 - cos d))
    sin(th_k + d) = s_k + (c_k sin d - s_k (1 - cos d))

with ``sin d`` and ``1 - cos d`` from their series (`add_small_angle`). The grid is a power of two,
so ``th_k`` and ``d = th - th_k`` are exact, ``|d| <= TRIG_GRID / 2``. Angles beyond
TRIG_REACH are first reduced by whole turns (Cody and Waite: ``2 pi`` in a short high part,
whose multiples are exact, and a low part), up to TRIG_REDUCE; libm beyond that and for
nan or inf.

Accuracy (``tests/test_trig.py``): within 1.2e-16 of libm in absolute value over the table's
reach (the rounding of the table entry, plus the correction's), 3.4e-16 for reduced angles
(the reduced angle's own rounding). That is the size of the rounding of the angle itself
near 1 rad (1.1e-16), and below it for larger angles (3.6e-15 at 38 rad). Near a zero of
cos or sin the relative accuracy is that absolute accuracy, as for any rounded angle.

`tanh_tab` replaces libm's ``tanh`` (about 70 instructions with its ``expm1``, and the same
spills) in the controller's boundary layer (30) the same way: the nearest node of a table of
``tanh`` on the grid TANH_GRID (a double-double from 50-digit decimal arithmetic, so the
table adds no rounding of its own) and the addition formula
``tanh(x_k + d) = t_k + tanh d (1 - t_k^2) / (1 + t_k tanh d)``; below TANH_SERIES the
Taylor series itself, beyond TANH_REACH +-1. Within 0.6 ulp of the exact value
(``tests/test_trig.py``, against decimal arithmetic; glibc's ``tanh`` reached 1.14 ulp on a
sample of 52 000 arguments where this reached 0.57).
"""

from __future__ import annotations

import math
from decimal import Decimal, localcontext

import numpy as np

from ._jit import jit

__all__ = ["TANH_GRID", "TANH_REACH", "TANH_SERIES", "TANH_TABLE", "TRIG_GRID", "TRIG_REACH",
           "TRIG_REDUCE", "TRIG_TABLE", "add_small_angle", "cos_sin_tab", "tanh_tab"]

TRIG_GRID = 2.0 ** -6
# Joint angles (DH offset plus joint angle) of an arm within two turns either way need no
# reduction; references of the form sin(omega t + phi) do.
TRIG_REACH = 4.0 * math.pi
_NODES = int(TRIG_REACH / TRIG_GRID)
# (cos, sin) pairs of nodes -_NODES .. _NODES
TRIG_TABLE = np.array([f(k * TRIG_GRID) for k in range(-_NODES, _NODES + 1)
                       for f in (math.cos, math.sin)])

# 2 pi = _TWO_PI_HI + _TWO_PI_LO to 7e-26: _TWO_PI_HI has 27 significant bits, so m _TWO_PI_HI
# is exact for whole turns m < 2^26 (TRIG_REDUCE is 2^20 turns); _TWO_PI_LO is the rest of the
# double 2 pi plus the double's own error, 2 pi - fl(2 pi) = 2.4492935982947064e-16.
_TWO_PI_HI = math.ldexp(round(math.ldexp(2.0 * math.pi, 24)), -24)
_TWO_PI_LO = (2.0 * math.pi - _TWO_PI_HI) + 2.4492935982947064e-16
TRIG_REDUCE = 2.0 ** 20 * 2.0 * math.pi


@jit
def add_small_angle(c0, s0, d):
    """``cos, sin`` of ``th0 + d`` from ``c0, s0 = cos th0, sin th0`` by angle addition, with
    ``sin d`` and ``1 - cos d`` from their series to d^5 and d^6. Their first omitted terms,
    ``d^7 / 5040`` and ``d^8 / 40320``, are under 2e-18 for ``|d| <= 1e-2``. The coefficients
    are multiplied, not divided: a division by 6 is a division instruction (20 cycles)."""
    d2 = d * d
    sd = d + d * d2 * (-1.0 / 6.0 + d2 * (1.0 / 120.0))
    vd = d2 * (0.5 + d2 * (-1.0 / 24.0 + d2 * (1.0 / 720.0)))
    return c0 - (s0 * sd + c0 * vd), s0 + (c0 * sd - s0 * vd)


@jit
def _node(th):
    """Pair index ``k`` of the table node nearest ``th`` (after reduction by whole turns) and
    the offset ``d`` from it; ``k = -1`` beyond TRIG_REDUCE, nan and inf."""
    if not abs(th) <= TRIG_REACH:
        if not abs(th) <= TRIG_REDUCE:
            return -1, 0.0
        turns = np.floor(th * (0.5 / math.pi) + 0.5)
        th = (th - turns * _TWO_PI_HI) - turns * _TWO_PI_LO
    # |th| <= TRIG_REACH here, so x >= 0.5 and truncation is the floor: the nearest node
    k = int(th * (1.0 / TRIG_GRID) + (_NODES + 0.5))
    return k, th - (k - _NODES) * TRIG_GRID


@jit
def cos_sin_tab(th):
    """``cos(th), sin(th)`` by angle addition from the nearest node of TRIG_TABLE (module
    docstring); libm beyond TRIG_REDUCE and for nan, inf."""
    k, d = _node(th)
    if k < 0:
        return np.cos(th), np.sin(th)
    return add_small_angle(TRIG_TABLE[2 * k], TRIG_TABLE[2 * k + 1], d)


TANH_GRID = 2.0 ** -6
# tanh(x) rounds to 1 for x > 19.07 (1 - tanh x = 2 e^(-2x) is below half an ulp of 1)
TANH_REACH = 20.0
# Below, the correction of the addition formula would be a large part of tanh itself, and
# its rounding with it: the series (to x^13; the first omitted term is 1e-20 relative).
TANH_SERIES = 2.0 ** -4
_TANH_NODES = int(TANH_REACH / TANH_GRID)


def _tanh_table() -> np.ndarray:
    """``(hi, lo, 1 - tanh^2)`` of the nodes ``k TANH_GRID``, k = 0 .. _TANH_NODES, flat:
    ``hi + lo`` is tanh of the node to 2^-106, from ``e^(2x)`` in 50-digit decimal
    arithmetic (one multiplication per node: 14 ms at import)."""
    out = []
    with localcontext() as ctx:
        ctx.prec = 50
        step = (Decimal(2) * Decimal(TANH_GRID)).exp()
        e2x = Decimal(1)
        for _ in range(_TANH_NODES + 1):
            th = (e2x - 1) / (e2x + 1)
            hi = float(th)
            out += [hi, float(th - Decimal(hi)), float(1 - th * th)]
            e2x *= step
    return np.array(out)


TANH_TABLE = _tanh_table()
# Taylor coefficients of tanh, x^3 .. x^13
_T3, _T5, _T7 = -1.0 / 3.0, 2.0 / 15.0, -17.0 / 315.0
_T9, _T11, _T13 = 62.0 / 2835.0, -1382.0 / 155925.0, 21844.0 / 6081075.0


@jit
def tanh_tab(x):
    """``tanh(x)`` inline (module docstring): the series below TANH_SERIES, the table's
    nearest node and the addition formula up to TANH_REACH, ``+-1`` beyond; nan for nan.
    ``tanh d`` of the offset ``|d| <= TANH_GRID / 2`` to d^7 (the d^9 term is 3e-19
    relative)."""
    ax = abs(x)
    if ax < TANH_SERIES:
        x2 = ax * ax
        y = ax + ax * (x2 * (_T3 + x2 * (_T5 + x2 * (_T7 + x2 * (_T9 + x2 * (_T11
                                                                          + x2 * _T13))))))
    elif ax < TANH_REACH:
        k = int(ax * (1.0 / TANH_GRID) + 0.5)
        d = ax - k * TANH_GRID  # exact: the grid is a power of two
        d2 = d * d
        td = d + d * d2 * (_T3 + d2 * (_T5 + d2 * _T7))
        hi = TANH_TABLE[3 * k]
        y = hi + (TANH_TABLE[3 * k + 1] + td * TANH_TABLE[3 * k + 2] / (1.0 + hi * td))
    elif ax >= TANH_REACH:
        y = 1.0
    else:
        return x  # nan
    return math.copysign(y, x)

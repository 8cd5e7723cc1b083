"""Cosine and sine inline in compiled code: angle addition from a table of libm's values.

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
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import jit

__all__ = ["TRIG_GRID", "TRIG_REACH", "TRIG_REDUCE", "TRIG_TABLE", "add_small_angle",
           "cos_sin_tab"]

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

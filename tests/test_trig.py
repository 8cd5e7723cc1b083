"""`hydroftc._trig`: cos and sin by angle addition from a table, against libm (``math``);
tanh by the addition formula from a table, against decimal arithmetic."""

import math
from decimal import Decimal, localcontext

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from hydroftc._jit import jit
from hydroftc._trig import (
    TANH_GRID,
    TANH_REACH,
    TANH_SERIES,
    TRIG_GRID,
    TRIG_REACH,
    TRIG_REDUCE,
    cos_sin_tab,
    tanh_tab,
)

# The table entry's rounding (half an ulp of 1) plus the correction's, which is under
# TRIG_GRID / 2 in size: the module docstring's bound.
TABLE_BOUND = 1.2e-16
# Reduced angles carry the rounding of th - m 2 pi (half an ulp of pi) as well.
REDUCED_BOUND = 3.4e-16


@jit
def _both(x, c, s):
    for i in range(x.shape[0]):
        c[i], s[i] = cos_sin_tab(x[i])


def _errors(x):
    """Largest |cos - math.cos| and |sin - math.sin| of `cos_sin_tab` over x, compiled."""
    c = np.empty_like(x)
    s = np.empty_like(x)
    _both(x, c, s)
    ce = np.array([math.cos(v) for v in x])
    se = np.array([math.sin(v) for v in x])
    return np.abs(c - ce).max(), np.abs(s - se).max()


def test_within_reach_to_the_table_rounding(rng):
    """Random angles over the reach, angles near the nodes and near the half-way points
    between them (where ``|d|`` is largest), near the zeros of cos and sin, and tiny ones."""
    nodes = np.arange(-TRIG_REACH, TRIG_REACH, TRIG_GRID)
    x = np.concatenate([
        rng.uniform(-TRIG_REACH, TRIG_REACH, 100_000),
        nodes + rng.uniform(-1e-12, 1e-12, nodes.size),
        nodes + TRIG_GRID / 2 + rng.uniform(-1e-12, 1e-12, nodes.size),
        np.arange(-8, 9) * np.pi / 2 + rng.uniform(-1e-9, 1e-9, 17),
        rng.uniform(-1e-6, 1e-6, 1000), [0.0, -0.0, 5e-324, TRIG_REACH, -TRIG_REACH],
    ])
    x = x[np.abs(x) <= TRIG_REACH]
    ec, es = _errors(x)
    # a dropped series term would show: d^5 / 120 at d = TRIG_GRID / 2 is 2.4e-13
    assert ec <= TABLE_BOUND and es <= TABLE_BOUND, (ec, es)
    assert cos_sin_tab(0.0) == (1.0, 0.0)


def test_reduced_angles_to_the_reduction_rounding(rng):
    """Beyond TRIG_REACH, after reduction by whole turns: references sin(omega t + phi)."""
    x = np.concatenate([rng.uniform(-3e3, 3e3, 50_000),
                        rng.uniform(-TRIG_REDUCE, TRIG_REDUCE, 50_000),
                        [TRIG_REDUCE, -TRIG_REDUCE, np.nextafter(TRIG_REACH, np.inf)]])
    ec, es = _errors(x)
    assert ec <= REDUCED_BOUND and es <= REDUCED_BOUND, (ec, es)


@settings(max_examples=300, deadline=None)
@given(st.floats(min_value=-TRIG_REDUCE, max_value=TRIG_REDUCE))
def test_any_angle_in_range(th):
    bound = TABLE_BOUND if abs(th) <= TRIG_REACH else REDUCED_BOUND
    c, s = cos_sin_tab(th)
    assert abs(c - math.cos(th)) <= bound and abs(s - math.sin(th)) <= bound


def test_libm_beyond_the_reduction_and_for_non_finite():
    for th in (np.nextafter(TRIG_REDUCE, np.inf), -1e10, 1e300, -5e307):
        assert cos_sin_tab(th) == (math.cos(th), math.sin(th))
    for th in (np.nan, np.inf, -np.inf):
        assert np.isnan(cos_sin_tab(th)).all()


# `tanh_tab`'s bound in units in the last place of the result (the module docstring)
TANH_ULP = 0.6


@jit
def _tanh_all(x, out):
    for i in range(x.shape[0]):
        out[i] = tanh_tab(x[i])


def _tanh_ulps(x):
    """|tanh_tab(x) - tanh(x)| / ulp, compiled, against 40-digit decimal arithmetic."""
    y = np.empty_like(x)
    _tanh_all(x, y)
    out = np.empty_like(x)
    with localcontext() as ctx:
        ctx.prec = 40
        for i, (v, w) in enumerate(zip(x, y, strict=True)):
            d = Decimal(v)
            if abs(v) < 1e-3:  # e^(2x) - 1 would cancel: the series (omitted: 2e-26 relative)
                d2 = d * d
                exact = d * (1 + d2 * (Decimal(-1) / 3 + d2 * (Decimal(2) / 15
                                                               + d2 * Decimal(-17) / 315)))
            else:
                e2x = (2 * d).exp()
                exact = (e2x - 1) / (e2x + 1)
            out[i] = abs((Decimal(w) - exact) / Decimal(math.ulp(w)))
    return out


def test_tanh_within_its_bound(rng):
    """Random arguments over the table's reach and far below it, half-way between nodes
    (the largest offsets), both sides of TANH_SERIES and of TANH_REACH."""
    mid = (np.arange(TANH_SERIES / TANH_GRID, TANH_REACH / TANH_GRID) + 0.5) * TANH_GRID
    x = np.concatenate([
        rng.uniform(-TANH_REACH, TANH_REACH, 3000),
        np.exp(rng.uniform(math.log(1e-300), math.log(TANH_REACH), 2000)),
        mid[::2] + rng.uniform(-1e-12, 1e-12, mid[::2].size),
        -mid[1::2],
        TANH_SERIES * (1.0 + rng.uniform(-0.1, 0.1, 200)),
        [TANH_SERIES, np.nextafter(TANH_SERIES, 0.0), np.nextafter(TANH_REACH, 0.0),
         1e-300, 5e-324],
    ])
    ulps = _tanh_ulps(x)
    # a dropped term shows: the d^7 term at d = TANH_GRID / 2 is 1e-16 of tanh d
    assert ulps.max() <= TANH_ULP, (x[ulps.argmax()], ulps.max())


@settings(max_examples=300, deadline=None)
@given(st.floats(min_value=-TANH_REACH, max_value=TANH_REACH))
def test_tanh_any_argument(x):
    assert _tanh_ulps(np.array([x]))[0] <= TANH_ULP


def test_tanh_limits_and_signs():
    y = np.empty(9)
    _tanh_all(np.array([0.0, -0.0, TANH_REACH, -TANH_REACH, 1e300, np.inf, -np.inf,
                        np.nan, 19.5]), y)
    assert y[0] == 0.0 and math.copysign(1.0, y[1]) == -1.0  # tanh(-0) = -0
    np.testing.assert_array_equal(y[2:7], [1.0, -1.0, 1.0, 1.0, -1.0])
    assert np.isnan(y[7]) and y[8] == 1.0  # tanh(19.5) rounds to 1

"""Levant's robust exact differentiator (Remark 1): exactness, discretisation and noise laws."""

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hydroftc._jit import jit
from hydroftc.estimation.levant import (
    levant_differentiate,
    levant_gains,
    nb_levant_step,
    nb_levant_step_taylor,
    two_thirds_power,
)

# `two_thirds_power`'s bound in units in the last place of the result (its docstring)
TWO_THIRDS_ULP = 1.4
MIN_NORMAL = np.finfo(np.float64).tiny


@jit
def _two_thirds_all(a, out):
    for i in range(a.shape[0]):
        out[i] = two_thirds_power(a[i])


def _within_ulps(a, y, ulps):
    """Whether ``|y - a^(2/3)| <= ulps * ulp(y)``, decided exactly: ``a`` and ``y`` are
    rationals, and so is ``(y +- ulps ulp(y))^3`` against ``a^2``."""
    a2 = Fraction(a) ** 2
    u = Fraction(ulps) * Fraction(math.ulp(y))
    return (Fraction(y) - u) ** 3 <= a2 <= (Fraction(y) + u) ** 3


def _errors(z, t, t_after):
    """Max |z_i - sin^(i)(t)| for t >= t_after, i = 0, 1, 2."""
    m = t >= t_after
    exact = [np.sin(t[m]), np.cos(t[m]), -np.sin(t[m])]
    return np.array([np.max(np.abs(z[m, i] - exact[i])) for i in range(3)])


def test_gain_table_levant_2003():
    # lam_0 = 1.1, lam_1 = 1.5, lam_2 = 2, ... in state order (z_0 first)
    np.testing.assert_array_equal(levant_gains(1), [1.5, 1.1])
    np.testing.assert_array_equal(levant_gains(2), [2.0, 1.5, 1.1])
    np.testing.assert_array_equal(levant_gains(5), [8.0, 5.0, 3.0, 2.0, 1.5, 1.1])


@pytest.mark.parametrize("discretization", ["euler", "taylor"])
def test_sine_converges_in_finite_time(discretization):
    """sin t, dt = 1e-3, order 2, L = 2 >= |f'''|: f' error < 1e-2 after a finite time."""
    dt = 1e-3
    t = np.arange(0.0, 12.0, dt)
    z = levant_differentiate(np.sin(t), dt, order=2, lipschitz=2.0, discretization=discretization)
    assert z.shape == (t.size, 3)
    assert z[0, 0] == 0.0 and z[0, 1] == 0.0  # z_0 = f(0), others 0: initial f' error 1
    e1 = np.abs(z[:, 1] - np.cos(t))
    last_bad = t[np.nonzero(e1 >= 1e-2)[0][-1]]
    assert last_bad < 5.0  # converged within 5 s and stays converged
    err = _errors(z, t, 5.0)
    assert err[1] < 1e-2
    assert err[2] < 5e-2


def test_discretisation_order_noise_free():
    """Without noise, f' error ~ dt^2 with the Taylor scheme, ~ dt/2 |f''| with Euler."""
    e = {}
    for disc in ("euler", "taylor"):
        for dt in (1e-2, 1e-3):
            t = np.arange(0.0, 12.0, dt)
            z = levant_differentiate(np.sin(t), dt, 2, 2.0, discretization=disc)
            e[disc, dt] = _errors(z, t, 8.0)
    slope = {d: np.log10(e[d, 1e-2][1] / e[d, 1e-3][1]) for d in ("euler", "taylor")}
    assert abs(slope["taylor"] - 2.0) < 0.15
    assert abs(slope["euler"] - 1.0) < 0.1
    assert e["euler", 1e-3][1] == pytest.approx(0.5e-3, rel=0.1)  # half-step lag


@pytest.mark.parametrize(("discretization", "dt"), [("taylor", 1e-4), ("euler", 2e-5)])
def test_noise_accuracy_law(discretization, dt):
    """Levant (2003), accuracy theorem: with noise |f - f0| <= eps the order-k differentiator has
    |z_i - f0^(i)| ~ eps^((k+1-i)/(k+1)). Here k = 2, uniform noise of amplitude eps in
    [1e-6, 1e-3], dt fixed and small enough that the noise term dominates the
    discretisation term; the fitted log-log slopes of the max error (t >= 6 s) are 1, 2/3,
    1/3 within 0.08."""
    k = 2
    rng = np.random.default_rng(0)
    eps_values = np.logspace(-6, -3, 7)
    t = np.arange(0.0, 12.0, dt)
    errs = []
    for eps in eps_values:
        f = np.sin(t) + rng.uniform(-eps, eps, t.size)
        z = levant_differentiate(f, dt, k, 2.0, discretization=discretization)
        errs.append(_errors(z, t, 6.0))
    errs = np.array(errs)
    for i in range(k + 1):
        slope = np.polyfit(np.log(eps_values), np.log(errs[:, i]), 1)[0]
        assert abs(slope - (k + 1 - i) / (k + 1)) < 0.08, (i, slope)


@pytest.mark.parametrize(
    ("step", "discretization"), [(nb_levant_step, "euler"), (nb_levant_step_taylor, "taylor")]
)
def test_step_function_matches_batch(step, discretization):
    dt, L = 1e-3, 3.0
    t = np.arange(0.0, 2.0, dt)
    f = np.sin(3 * t) + 0.1 * t**2
    batch = levant_differentiate(f, dt, 3, L, discretization=discretization)
    z = np.zeros(4)
    z[0] = f[0]
    lam = levant_gains(3)
    for j in range(t.size):
        np.testing.assert_array_equal(z, batch[j])
        step(z, f[j], dt, L, lam)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"order": 0}, "order"),
        ({"order": 2.5}, "order"),
        ({"dt": 0.0}, "dt"),
        ({"dt": -1e-3}, "dt"),
        ({"dt": float("nan")}, "dt"),
        ({"lipschitz": 0.0}, "lipschitz"),
        ({"lipschitz": -1.0}, "lipschitz"),
        ({"samples": [0.0, float("nan"), 1.0]}, "samples"),
        ({"samples": [0.0, float("inf")]}, "samples"),
        ({"samples": []}, "samples"),
        ({"order": 6}, "order"),  # beyond the gain table without explicit gains
        ({"gains": [1.0, 2.0]}, "gains"),
        ({"discretization": "rk4"}, "discretization"),
    ],
)
def test_bad_input_names_argument(kwargs, name):
    args = {"samples": np.zeros(10), "dt": 1e-3, "order": 2, "lipschitz": 1.0}
    args.update(kwargs)
    with pytest.raises(ValueError, match=name):
        levant_differentiate(**args)


@pytest.mark.parametrize("order", [1, 2, 3])
def test_step_with_precomputed_line_gains_is_bit_identical(order):
    """The kernel's `nb_levant_step_gains` (factors -lambda_i L^(1/p) computed once by
    `nb_levant_line_gains`) gives the same bits as `nb_levant_step` on a noisy sine."""
    from hydroftc.estimation.levant import nb_levant_line_gains, nb_levant_step_gains

    lam = levant_gains(order)
    L, dt = 1000.0, 1e-5
    g = np.zeros(order + 1)
    nb_levant_line_gains(lam, L, g)
    rng = np.random.default_rng(order)
    za = np.zeros(order + 1)
    zb = np.zeros(order + 1)
    for k in range(5000):
        f = np.sin(2 * np.pi * 0.2 * k * dt) + 1e-4 * rng.normal()
        nb_levant_step(za, f, dt, L, lam)
        nb_levant_step_gains(zb, f, dt, g)
        assert np.array_equal(za, zb), k


def test_line_power_is_the_homogeneous_power():
    """`_line_power(a, p)` is ``a^((p-1)/p)``. For p = 2 it is the square root, rounded
    correctly (checked exactly, in rationals), and within one unit in the last place of
    the C library's ``pow(a, 0.5)`` that it replaced; p = 3 is `two_thirds_power`, p >= 4
    the library's pow; p = 1 gives 1."""
    from numba import njit

    from hydroftc.estimation.levant import _line_power

    @njit
    def worst_ulps(x, p, e):
        # e is a run-time argument: a literal 0.5 would let LLVM turn pow into sqrt itself
        worst = 0.0
        for v in x:
            r = _line_power(v, p)
            ref = v ** e
            d = abs(r - ref) / max(np.spacing(ref), 5e-324)
            worst = max(worst, d)
        return worst

    rng = np.random.default_rng(7)
    a = rng.random(400_000) * np.exp(rng.uniform(-40.0, 5.0, 400_000))
    a = np.concatenate([a, [0.0, 1.0, 4.0, 1e-300, 5e-324, 1e300]])
    assert worst_ulps(a, 2, 0.5) <= 1.0
    y = np.empty_like(a)
    _two_thirds_all(a, y)
    assert all(_line_power(float(v), 3) == w for v, w in zip(a[:300], y[:300], strict=True))
    assert worst_ulps(a, 5, 4.0 / 5.0) == 0.0
    for v in a[:300]:
        r = _line_power(float(v), 2)
        half = Fraction(float(np.spacing(r))) / 2
        assert (Fraction(r) - half) ** 2 <= Fraction(float(v)) <= (Fraction(r) + half) ** 2
    assert _line_power(0.3, 1) == 1.0


def test_two_thirds_power_exact_to_its_bound(rng):
    """`two_thirds_power` (the second-order differentiator's top line, compiled) is within
    1.4 ulp of the exact a^(2/3) over the whole normal range, at its ends, at perfect
    cubes and in the differentiator's own range; ``pow(a, 2/3)`` is not (its exponent
    is rounded), which is why the kernel does not use it."""
    a = np.concatenate([
        np.exp(rng.uniform(math.log(MIN_NORMAL), math.log(np.finfo(np.float64).max), 2000)),
        rng.uniform(1.0, 8.0, 500),  # one period of the seed's error
        np.exp(rng.uniform(math.log(1e-9), math.log(0.1), 500)),
        [MIN_NORMAL, np.nextafter(MIN_NORMAL, 1.0), np.finfo(np.float64).max, 1.0, 8.0, 0.125],
    ])
    y = np.empty_like(a)
    _two_thirds_all(a, y)
    bad = [(v, w) for v, w in zip(a, y, strict=True) if not _within_ulps(v, w, TWO_THIRDS_ULP)]
    assert not bad, bad[:5]
    assert two_thirds_power(8.0) == 4.0 and two_thirds_power(27.0) == 9.0  # exact cubes
    assert 8.0 ** (2.0 / 3.0) != 4.0  # the library's pow: the rounded exponent shows
    small = a[2500:3000]
    assert sum(not _within_ulps(v, v ** (2.0 / 3.0), TWO_THIRDS_ULP) for v in small) > 10


@settings(max_examples=300, deadline=None)
@given(st.floats(min_value=MIN_NORMAL, max_value=np.finfo(np.float64).max))
def test_two_thirds_power_property(a):
    y = np.empty(1)
    _two_thirds_all(np.array([a]), y)
    assert _within_ulps(a, float(y[0]), TWO_THIRDS_ULP)


def test_two_thirds_power_outside_the_normal_range_is_pow():
    """Zero, subnormals, inf and nan go to the library's pow, bit for bit."""
    a = np.array([0.0, 5e-324, 1e-310, np.nextafter(MIN_NORMAL, 0.0), np.inf, np.nan])
    y = np.empty_like(a)
    _two_thirds_all(a, y)
    np.testing.assert_array_equal(y, a ** (2.0 / 3.0))

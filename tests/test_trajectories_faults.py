"""Reference signals (39), (42), (43) and sensor fault profiles (9), (40), (44)."""

import numpy as np
import pytest

from hydroftc.control.trajectories import (
    constant,
    cubic_point_to_point,
    evaluate,
    nb_eval,
    piecewise_constant,
    quintic_point_to_point,
    ramp,
    sinusoid,
    stack_channels,
)
from hydroftc.faults import fault_row, nb_fault_values

# ---- trajectories ----------------------------------------------------------------------------

BUILDERS = {
    "constant": (constant(0.7), []),
    "ramp": (ramp(0.2, -0.35, t_start=0.5, t_end=2.5), [0.5, 2.5]),
    "sinusoid": (sinusoid(0.8, 0.3, 2 * np.pi * 0.4, 0.6), []),
    "cubic": (cubic_point_to_point(0.26, 1.31, 2.0, t0=0.0), [2.0]),
    "quintic": (quintic_point_to_point(-0.4, 0.9, 1.5, t0=0.0), [1.5]),
    "piecewise": (piecewise_constant([0.0, 1.0, 2.2], [0.0, 30.0, -12.0]), [1.0, 2.2]),
}


@pytest.mark.parametrize("name", list(BUILDERS))
def test_trajectory_derivatives_match_finite_differences(name):
    """The analytic first and second time derivatives of every reference signal equal the
    central finite differences (v(t+h) - v(t-h))/2h and (v(t+h) - 2v(t) + v(t-h))/h^2 of its
    value (away from segment boundaries, where the reference is smooth)."""
    ch, breaks = BUILDERS[name]
    h = 1e-4
    ts = np.linspace(0.05, 3.0, 60)
    ts = np.array([t for t in ts if all(abs(t - b) > 3 * h for b in breaks)])
    v = evaluate(ch, ts)
    vp = evaluate(ch, ts + h)[:, 0]
    vm = evaluate(ch, ts - h)[:, 0]
    d1 = (vp - vm) / (2 * h)
    d2 = (vp - 2 * v[:, 0] + vm) / h**2
    scale = max(1.0, np.max(np.abs(v[:, 1])), np.max(np.abs(v[:, 2])))
    np.testing.assert_allclose(v[:, 1], d1, rtol=1e-6, atol=1e-6 * scale)
    np.testing.assert_allclose(v[:, 2], d2, rtol=1e-4, atol=1e-4 * scale)


@pytest.mark.parametrize("name", list(BUILDERS))
def test_evaluate_is_nb_eval_at_each_time(name):
    """`evaluate` (one compiled call over the times) gives, to the last bit, what the
    kernel's `nb_eval` gives at each time alone, segment boundaries and times before the
    first segment included."""
    ch, breaks = BUILDERS[name]
    ts = np.concatenate([[-0.5, 0.0], np.linspace(0.0, 3.0, 37), breaks])
    table, counts = stack_channels([ch])
    one_by_one = np.array([nb_eval(table, counts, 0, float(t)) for t in ts])
    np.testing.assert_array_equal(evaluate(ch, ts), one_by_one)
    np.testing.assert_array_equal(evaluate(ch, 1.3)[0], nb_eval(table, counts, 0, 1.3))


def test_sinusoid_is_eq39():
    """Joint reference (39): q_d = offset + A sin(omega t + phase)."""
    off, amp, w, ph = 0.78, 0.52, 2 * np.pi * 0.1, 0.3
    t = np.linspace(0, 20, 41)
    v = evaluate(sinusoid(off, amp, w, ph), t)
    np.testing.assert_allclose(v[:, 0], off + amp * np.sin(w * t + ph), atol=1e-14)
    np.testing.assert_allclose(v[:, 2], -(w**2) * (v[:, 0] - off), atol=1e-13)


@pytest.mark.parametrize("t0", [0.0, 1.0])
def test_cubic_eq42_rest_to_rest(t0):
    """The cubic of (42), x0 + 3 dx tau^2/tf^2 - 2 dx tau^3/tf^3: starts at x0 and ends at
    xf (reached exactly at tf), with zero velocity at both ends, passes the midpoint
    (x0 + xf)/2 at tf/2 with the peak velocity 1.5 dx/tf, and then holds xf."""
    x0, xf, tf = 0.26, 1.31, 2.0
    ch = cubic_point_to_point(x0, xf, tf, t0=t0)
    start = evaluate(ch, t0)[0]
    assert start[0] == pytest.approx(x0, abs=1e-14) and start[1] == pytest.approx(0, abs=1e-14)
    assert start[2] == pytest.approx(6 * (xf - x0) / tf**2, rel=1e-12)
    end_left = evaluate(ch, t0 + tf * (1 - 1e-12))[0]  # end of the polynomial segment
    assert end_left[0] == pytest.approx(xf, abs=1e-10)
    assert end_left[1] == pytest.approx(0.0, abs=1e-10)
    mid = evaluate(ch, t0 + tf / 2)[0]
    assert mid[0] == pytest.approx(0.5 * (x0 + xf), rel=1e-12)
    assert mid[1] == pytest.approx(1.5 * (xf - x0) / tf, rel=1e-12)
    after = evaluate(ch, [t0 + tf, t0 + tf + 3.0])
    np.testing.assert_allclose(after, [[xf, 0, 0], [xf, 0, 0]], atol=1e-14)


def test_quintic_rest_to_rest():
    """Rest-to-rest quintic: x0 -> xf in tf with zero velocity and zero acceleration at both
    ends (continuous acceleration at the junction with the hold)."""
    x0, xf, tf = -0.4, 0.9, 1.5
    ch = quintic_point_to_point(x0, xf, tf)
    np.testing.assert_allclose(evaluate(ch, 0.0)[0], [x0, 0, 0], atol=1e-14)
    np.testing.assert_allclose(evaluate(ch, tf * (1 - 1e-12))[0], [xf, 0, 0], atol=1e-9)
    mid = evaluate(ch, tf / 2)[0]
    assert mid[0] == pytest.approx(0.5 * (x0 + xf), rel=1e-12)
    assert mid[1] == pytest.approx(15 / 8 * (xf - x0) / tf, rel=1e-12)
    np.testing.assert_allclose(evaluate(ch, tf + 1.0)[0], [xf, 0, 0], atol=1e-14)


def test_piecewise_constant_schedule_eq43():
    """Desired-force schedule (43): values[k] holds from times[k] on, zero derivatives."""
    ch = piecewise_constant([0.0, 5.0, 10.0], [0.0, 30.0, 0.0])
    v = evaluate(ch, [0.0, 4.999, 5.0, 7.0, 9.99, 10.0, 50.0])
    np.testing.assert_allclose(v[:, 0], [0, 0, 30, 30, 30, 0, 0])
    assert np.all(v[:, 1:] == 0.0)


def test_ramp_slope_and_hold():
    """Ramp: slope `rate` from t_start, held at start + rate (t_end - t_start) after t_end."""
    ch = ramp(0.2, -0.35, t_start=0.5, t_end=2.5)
    v = evaluate(ch, [1.0, 2.0, 2.5, 4.0])
    np.testing.assert_allclose(v[:, 0], [0.2 - 0.35 * 0.5, 0.2 - 0.35 * 1.5, -0.5, -0.5])
    np.testing.assert_allclose(v[:, 1], [-0.35, -0.35, 0.0, 0.0])


def test_ramp_holds_start_before_t_start():
    """Ramp docstring: the value is `start` (at rest) until t_start."""
    v = evaluate(ramp(1.0, 2.0, t_start=1.0), [0.0, 0.5])
    np.testing.assert_allclose(v, [[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])


@pytest.mark.parametrize("builder", [cubic_point_to_point, quintic_point_to_point])
def test_point_to_point_rests_at_x0_before_t0(builder):
    """A rest-to-rest motion starting at t0 > 0 must rest at x0 before t0 (the arm is at
    x0 and the runner starts the plant there: _initial_pose evaluates the channel at t = 0)."""
    v = evaluate(builder(0.0, 1.0, 2.0, t0=1.0), [0.0, 0.5])
    np.testing.assert_allclose(v, [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]], atol=1e-14)


# ---- faults ----------------------------------------------------------------------------------


def _run(faults, times, dt=0.0, n=2, force_desired_on=True, in_contact=True):
    """Encoder (len(times), n) and force (len(times), 3) fault values along `times`."""
    faults = np.atleast_2d(np.asarray(faults))
    state = np.zeros(faults.shape[0])
    enc_out, f_out = [], []
    enc, force, pres = np.zeros(n), np.zeros(3), np.zeros(2 * n)
    for i, t in enumerate(times):
        fd = force_desired_on(t) if callable(force_desired_on) else force_desired_on
        nb_fault_values(faults, state, float(t), dt, fd, in_contact, enc, force, pres)
        assert not np.any(pres)  # these tests inject no pressure fault
        enc_out.append(enc.copy())
        f_out.append(force.copy())
        assert i == len(enc_out) - 1
    return np.array(enc_out), np.array(f_out)


def test_pressure_fault_goes_to_its_chamber_only():
    """A pressure-sensor fault on chamber 2 of joint 1 (n = 2) lands in channel n + 1 of
    the pressure vector [P1 (n), P2 (n)], nowhere else."""
    from hydroftc.faults import pressure_channel

    n = 2
    row = fault_row("pressure", pressure_channel(1, 2, n), "ramp", 1.0, 4e5, duration=2.0)
    state = np.zeros(1)
    enc, force, pres = np.zeros(n), np.zeros(3), np.zeros(2 * n)
    nb_fault_values(row[None, :], state, 2.0, 0.0, True, True, enc, force, pres)
    np.testing.assert_allclose(pres, [0.0, 0.0, 0.0, 2e5])
    assert not np.any(enc) and not np.any(force)
    with pytest.raises(ValueError, match="chamber"):
        pressure_channel(0, 3, n)


def test_step_fault():
    """Step sensor fault (40): f = 0 before the onset, f = magnitude after it (encoder
    channel 1 only; other channels and the force sensor stay healthy)."""
    mag = np.deg2rad(10.0)
    t = np.array([0.0, 19.99, 20.0, 25.0, 100.0])
    enc, force = _run(fault_row("encoder", 1, "step", 20.0, mag), t)
    np.testing.assert_array_equal(enc[:, 1], [0, 0, mag, mag, mag])
    assert np.all(enc[:, 0] == 0) and np.all(force == 0)


def test_ramp_fault_reaches_magnitude():
    """Ramp fault: f = magnitude (t - onset)/duration, reaching magnitude at onset + duration
    and staying there."""
    row = fault_row("force", 2, "ramp", 1.0, 8.0, duration=4.0)
    t = np.array([0.5, 1.0, 2.0, 3.0, 5.0, 9.0])
    _, force = _run(row, t)
    np.testing.assert_allclose(force[:, 2], [0, 0, 2.0, 4.0, 8.0, 8.0], atol=1e-14)


def test_drift_fault_linear_in_time():
    """Drift fault: f = rate (t - onset), unbounded, zero before the onset."""
    row = fault_row("encoder", 0, "drift", 2.0, rate=0.01)
    t = np.linspace(0, 30, 61)
    enc, _ = _run(row, t)
    np.testing.assert_allclose(enc[:, 0], np.where(t >= 2.0, 0.01 * (t - 2.0), 0.0), atol=1e-15)


def test_sinusoid_fault():
    """Sinusoidal fault: f = magnitude sin(2 pi frequency (t - onset)) after the onset."""
    row = fault_row("encoder", 1, "sinusoid", 3.0, 0.05, frequency=0.5)
    t = np.linspace(0, 10, 101)
    enc, _ = _run(row, t)
    ref = np.where(t >= 3.0, 0.05 * np.sin(np.pi * (t - 3.0)), 0.0)
    np.testing.assert_allclose(enc[:, 1], ref, atol=1e-15)


def test_intermittent_fault_duty_cycle():
    """Intermittent fault: on (= magnitude) for duty*period out of every period after the
    onset, so its time average tends to duty*magnitude."""
    row = fault_row("force", 0, "intermittent", 1.0, 5.0, period=0.4, duty=0.3)
    t = np.arange(0.0, 41.0, 1e-3)
    _, force = _run(row, t)
    on = force[:, 0]
    assert set(np.unique(on)) <= {0.0, 5.0}
    assert np.all(on[t < 1.0] == 0)
    after = on[(t >= 1.0) & (t < 41.0 - 1e-9)]
    assert np.mean(after > 0) == pytest.approx(0.3, abs=2e-3)
    tp = (t - 1.0) % 0.4
    inside = (t >= 1.0) & (np.abs(tp - 0.12) > 1e-6) & (np.abs(tp) > 1e-6) & (np.abs(tp - 0.4) > 1e-6)
    np.testing.assert_array_equal(on[inside] > 0, tp[inside] < 0.12)


def test_fault_end_time():
    """A fault with an end time disappears at `end` (transient fault)."""
    row = fault_row("encoder", 0, "step", 1.0, 0.2, end=3.0)
    enc, _ = _run(row, [0.5, 1.0, 2.9, 3.0, 4.0])
    np.testing.assert_array_equal(enc[:, 0], [0, 0.2, 0.2, 0, 0])


def test_force_desired_gate_eq44():
    """Gate of (44): a force-sensor fault gated by force_desired is zero while the desired
    force is zero (the sensor reads its calibrated zero) and present while it is on."""
    row = fault_row("force", 2, "step", 0.0, 15.0, gate="force_desired")
    t = np.arange(0.0, 10.0, 0.5)
    on = lambda s: 3.0 <= s < 7.0  # noqa: E731
    _, force = _run(row, t, force_desired_on=on)
    np.testing.assert_array_equal(force[:, 2], np.where((t >= 3.0) & (t < 7.0), 15.0, 0.0))
    _, force = _run(row, t, force_desired_on=False)
    assert np.all(force == 0)
    # contact gate
    row = fault_row("force", 2, "step", 0.0, 15.0, gate="contact")
    _, force = _run(row, t, in_contact=False)
    assert np.all(force == 0)
    _, force = _run(row, t, in_contact=True)
    assert np.all(force[:, 2] == 15.0)


@pytest.mark.parametrize("mag", [12.0, -12.0])
def test_rate_limited_fault_grows_linearly(mag):
    """Rate limiter (continuous fault required by (44)): after the onset the fault grows at
    |magnitude|/ramp_time, reaching |magnitude| after ramp_time and holding there; when the
    gate closes it decays at the same rate."""
    onset, T, dt = 1.0, 2.0, 1e-3
    row = fault_row("force", 2, "step", onset, mag, gate="force_desired", ramp_time=T)
    t = np.arange(0, 8000) * dt
    on = lambda s: s < 5.0  # noqa: E731
    _, force = _run(row, t, dt=dt, force_desired_on=on)
    f = force[:, 2]
    step = abs(mag) / T * dt
    assert np.all(f[t < onset - 1e-12] == 0)
    grow = (t >= onset) & (t < onset + T - 2 * dt)
    np.testing.assert_allclose(f[grow], mag * (t[grow] - onset) / T, atol=step * 1.001)
    assert np.all(np.abs(np.diff(f)) <= step * (1 + 1e-12))  # continuous
    held = (t >= onset + T + dt) & (t < 5.0)
    np.testing.assert_allclose(f[held], mag, rtol=1e-12)
    fall = (t >= 5.0) & (t < 5.0 + T - 2 * dt)
    np.testing.assert_allclose(f[fall], mag * (1 - (t[fall] - 5.0) / T), atol=step * 1.001)
    assert np.all(f[t > 5.0 + T + dt] == 0)


def test_faults_on_same_channel_add():
    """Faults on one channel superpose: step + drift on encoder 1 reads
    magnitude + rate (t - onset2); a fault on another sensor does not leak in."""
    rows = np.stack([
        fault_row("encoder", 1, "step", 1.0, 0.1),
        fault_row("encoder", 1, "drift", 2.0, rate=0.02),
        fault_row("force", 1, "step", 0.0, 4.0),
        fault_row("force", 1, "ramp", 0.0, 2.0, duration=1.0),
    ])
    t = np.array([0.5, 1.5, 3.0, 6.0])
    enc, force = _run(rows, t)
    np.testing.assert_allclose(enc[:, 1], [0.0, 0.1, 0.12, 0.18], atol=1e-15)
    assert np.all(enc[:, 0] == 0)
    np.testing.assert_allclose(force[:, 1], [5.0, 6.0, 6.0, 6.0], atol=1e-15)
    assert np.all(force[:, [0, 2]] == 0)

"""The reading-dependent fault kinds (stuck, gain, noise): unit tests of
`faults.nb_reading_fault` and one closed-loop run each."""

import numpy as np
import pytest

from hydroftc import load_scenario, simulate
from hydroftc.faults import (
    FAULT_STATE_COLS,
    SENSORS,
    fault_row,
    nb_fault_values,
    nb_normal,
    nb_reading_fault,
    noise_keys,
    pressure_channel,
    reading_fault_channels,
)
from hydroftc.scenario import ScenarioError


def _readings(rows, truth, times, noise=None, sensor="encoder", ch=0, keys=None):
    """Fault value along `times` for one channel with true value `truth[i]`."""
    rows = np.atleast_2d(rows)
    state = np.zeros(FAULT_STATE_COLS * rows.shape[0])
    keys = noise_keys(7, rows.shape[0]) if keys is None else keys
    noise = np.zeros(len(times)) if noise is None else noise
    out = []
    for k, (t, x) in enumerate(zip(times, truth, strict=True)):
        out.append(nb_reading_fault(rows, state, keys, float(t), k, SENSORS[sensor], ch,
                                    float(x), 0.0, float(noise[k])))
    return np.array(out)


def test_additive_profile_of_the_new_kinds_is_zero():
    """nb_fault_values leaves them to nb_reading_fault (no division by a zero period)."""
    rows = np.array([fault_row("encoder", 0, k, 0.0, 3.0) for k in ("stuck", "gain", "noise")])
    enc, force, pres = np.ones(2), np.ones(3), np.ones(4)
    nb_fault_values(rows, np.zeros(3 * FAULT_STATE_COLS), 1.0, 1e-3, True, True, enc, force,
                    pres)
    assert not np.any(enc) and not np.any(force) and not np.any(pres)


def test_reading_fault_channels_mark_exactly_the_channels_that_need_the_call():
    """The sense stage skips `nb_reading_fault` where the mask is 0: there the call must
    give back the additive fault unchanged, and every channel a reading kind targets must
    be marked (channels in the noise order: n encoders, 2n pressures, 3 force axes)."""
    n = 3
    rows = np.array([fault_row("encoder", 2, "gain", 0.0, 0.1),
                     fault_row("pressure", pressure_channel(1, 2, n), "stuck", 0.0),
                     fault_row("force", 0, "noise", 0.0, 0.3),
                     fault_row("encoder", 0, "step", 0.0, 0.2),  # additive: no call
                     fault_row("force", 2, "drift", 0.0, rate=1.0)])
    mask = reading_fault_channels(rows, n)
    expect = np.zeros(3 * n + 3, dtype=np.int64)
    expect[[2, n + pressure_channel(1, 2, n), 3 * n]] = 1
    np.testing.assert_array_equal(mask, expect)
    keys = noise_keys(5, rows.shape[0])
    first = {"encoder": 0, "pressure": n, "force": 3 * n}
    for sensor, count in (("encoder", n), ("pressure", 2 * n), ("force", 3)):
        for ch in range(count):
            if mask[first[sensor] + ch]:
                continue
            state = np.zeros(FAULT_STATE_COLS * rows.shape[0])
            for k, t in enumerate((0.0, 0.5, 2.0)):
                assert nb_reading_fault(rows, state, keys, t, k, SENSORS[sensor], ch, 1.7,
                                        0.25, 0.01) == 0.25


def test_gain_fault_is_magnitude_times_the_true_value_from_the_onset():
    t = np.array([0.0, 0.99, 1.0, 2.0])
    x = np.array([0.3, 0.4, 0.5, -0.6])
    f = _readings(fault_row("encoder", 1, "gain", 1.0, 0.05), x, t, ch=1)
    np.testing.assert_allclose(f, [0.0, 0.0, 0.025, -0.03], rtol=1e-15)
    # another channel is untouched
    assert not np.any(_readings(fault_row("encoder", 1, "gain", 1.0, 0.05), x, t, ch=0))


def test_noise_fault_uses_its_own_stream():
    t = np.arange(6) * 0.1
    keys = noise_keys(3, 2)
    rows = np.array([fault_row("force", 2, "noise", 0.2, 0.5),
                     fault_row("force", 2, "noise", 0.0, 0.0)])
    f = _readings(rows, np.zeros(6), t, sensor="force", ch=2, keys=keys)
    expect = [0.0, 0.0] + [0.5 * nb_normal(keys[0], k) for k in range(2, 6)]
    np.testing.assert_allclose(f, expect, rtol=1e-15)
    assert np.all(f[2:] != 0.0)


def test_stuck_fault_freezes_the_reading_at_the_onset_then_releases_at_end():
    t = np.arange(8) * 0.5
    x = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0])
    noise = np.array([0.1, -0.1, 0.2, 0.3, -0.2, 0.1, 0.0, 0.4])
    row = fault_row("pressure", 3, "stuck", 1.0, end=3.0)
    f = _readings(row, x, t, noise=noise, sensor="pressure", ch=3)
    reading = x + f + noise
    np.testing.assert_allclose(reading[2:6], 3.2)  # frozen at truth + noise at t = 1 s
    np.testing.assert_allclose(f[:2], 0.0)
    np.testing.assert_allclose(f[6:], 0.0)  # released at end_s = 3 s
    np.testing.assert_allclose(f[3], 3.2 - 4.0 - 0.3)  # reading - true - regular noise


def test_scenario_validates_the_new_kinds():
    sc = load_scenario("case1")
    sc.replace(**{"faults.0.kind": "gain", "faults.0.magnitude": 0.05})
    with pytest.raises(ScenarioError, match="faults.0"):
        sc.replace(**{"faults.0.kind": "stuck", "faults.0.ramp_time_s": 0.5})
    with pytest.raises(ScenarioError, match="faults.0"):
        sc.replace(**{"faults.0.kind": "noise", "faults.0.magnitude": -1.0})


# ---- closed loop ------------------------------------------------------------------------


def _run(faults, **extra):
    sc = load_scenario("case1").replace(faults=faults, **extra)
    return simulate(sc, t_end=0.1, variant="no_ftc").sel(variant="no_ftc")


def test_closed_loop_stuck_encoder_reading_is_frozen():
    ds = _run([{"sensor": "encoder", "channel": 0, "kind": "stuck", "onset_s": 0.03}],
              **{"noise.encoder_deg": 0.01})
    t = ds.time.values
    ym = ds.q_measured.values[:, 0]
    after = t >= 0.0305
    # frozen, to the rounding of (truth + (held - truth - noise)) + noise
    np.testing.assert_allclose(ym[after], ym[after][0], rtol=0, atol=1e-14)
    assert np.std(ym[t < 0.03]) > 0  # it moved before
    assert np.all(ds.fault_encoder.values[t < 0.0295, 0] == 0.0)
    # the saved true fault is the reading minus the true angle minus the regular noise
    # (to the motion in one step and the 0.01 deg noise)
    err = ym[after] - ds.q.values[after, 0] - ds.fault_encoder.values[after, 0]
    assert np.max(np.abs(np.rad2deg(err))) < 0.06
    assert np.ptp(ds.fault_encoder.values[after, 0]) > 0  # the arm moves under the frozen reading


def test_closed_loop_gain_encoder_fault():
    ds = _run([{"sensor": "encoder", "channel": 1, "kind": "gain", "onset_s": 0.05,
                "magnitude": 0.05}])
    t = ds.time.values
    f = ds.fault_encoder.values[:, 1]
    assert np.all(f[t < 0.0495] == 0.0)
    q = ds.q.values[:, 1]
    np.testing.assert_allclose(f[t > 0.0505], 0.05 * q[t > 0.0505], rtol=1e-3)
    np.testing.assert_allclose(ds.q_measured.values[:, 1], q + f, atol=1e-5)


def test_closed_loop_noise_fault_adds_its_own_noise_and_leaves_other_streams():
    base = {"noise.encoder_deg": 0.01}
    clean = _run([], **base)
    ds = _run([{"sensor": "encoder", "channel": 1, "kind": "noise", "onset_s": 0.05,
                "magnitude": 0.5}], **base)
    t = ds.time.values
    f = np.rad2deg(ds.fault_encoder.values[:, 1])
    assert np.all(f[t < 0.0495] == 0.0)
    assert 0.3 < np.std(f[t > 0.0505]) < 0.7  # sd 0.5 deg, ~50 samples
    # the regular noise of the faulty channel and of the other one is the same as without
    # the fault: before the onset the runs are identical
    np.testing.assert_array_equal(ds.q_measured.values[t < 0.0495],
                                  clean.q_measured.values[t < 0.0495])


def test_closed_loop_stuck_pressure_sensor():
    ds = _run([{"sensor": "pressure", "channel": 0, "chamber": 1, "kind": "stuck",
                "onset_s": 0.02}], **{"noise.pressure_Pa": 1000.0})
    t = ds.time.values
    pm = ds.p1_measured.values[:, 0]
    after = t >= 0.0205
    np.testing.assert_allclose(pm[after], pm[after][0], rtol=1e-15, atol=0)
    assert np.std(pm[t < 0.02]) > 0

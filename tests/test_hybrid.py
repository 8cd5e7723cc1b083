"""The hybrid estimator (issue 13 item 1, estimation/hybrid.py): per-class checks on short
case-1 runs that can fail, the offline replay of recorded measurements equal to the closed
loop, no false alarm fault-free, and the online mass-scale identification."""

import numba
import numpy as np
import pytest

from hydroftc import load_scenario, simulate
from hydroftc.control.trajectories import evaluate, reference_channels
from hydroftc.engine.layout import P_HYD, make_work
from hydroftc.engine.runner import build_setup
from hydroftc.engine.status import Status
from hydroftc.estimation import EstimatorInput, get_estimator
from hydroftc.estimation.hybrid import hybrid_step, make
from hydroftc.estimation.interface import EstimatorContext, EstimatorOutput
from hydroftc.model.hydraulics import H_A1, H_A2, N_H

NOISE = 0.05  # deg, injected and assumed


def _scenario(faults, t_end, **changes):
    ch = {"noise.encoder_deg": NOISE, "estimator_assumptions.encoder_noise_deg": NOISE,
          "noise.seed": 7, "time.t_end": t_end, "time.save_every": 1,
          "variants": {"hybrid": {"estimator": "hybrid", "feedback": "estimated"}}}
    ch.update(changes)
    return load_scenario("case1").replace(faults=faults, **ch)


@numba.njit(cache=False)
def _loop(params, state, inp, out, Y, X3, FM, h, Q, F1, FL):
    for k in range(Y.shape[0]):
        for j in range(Y.shape[1]):
            inp.y[j] = Y[k, j]
            inp.x3m[j] = X3[k, j]
        for c in range(3):
            inp.fm[c] = FM[k, c]
        code = hybrid_step(params, state, inp, k, h, out)
        if code != 0:
            return k
        for j in range(Y.shape[1]):
            Q[k, j] = out.q[j]
            F1[k, j] = out.f1[j]
            FL[k, j] = out.flag[j]
    return Y.shape[0]


def replay(sc, ds):
    """Re-run the hybrid estimator from the saved measurements alone (encoder readings,
    chamber pressures, force sensor) and the nominal model; returns its outputs and state."""
    setup = build_setup(sc)
    model = setup.model
    n = model.arm.n
    h = sc.time.dt * sc.time.ctrl_every
    ctx = EstimatorContext(scenario=sc, model=model, p_m=None, n=n, h=h,
                           sigma_enc=np.deg2rad(sc.estimator_assumptions.encoder_noise_deg),
                           sigma_force=sc.estimator_assumptions.force_noise_N)
    from hydroftc.engine.layout import pack_params
    from hydroftc.engine.runner import _wall
    from hydroftc.model.hydraulics import actuator_table

    p_m = pack_params(model.arm, actuator_table(list(model.actuators)),
                      _wall(sc, plant=False).array())
    params, state = make(ctx)
    oh = int(p_m[P_HYD])
    a1 = np.array([p_m[oh + j * N_H + H_A1] for j in range(n)])
    a2 = np.array([p_m[oh + j * N_H + H_A2] for j in range(n)])
    d = ds.isel(variant=0)
    Y = np.ascontiguousarray(d.q_measured.values)
    X3 = np.ascontiguousarray(a1 * d.p1_measured.values - a2 * d.p2_measured.values)
    FM = np.ascontiguousarray(d.force_measured.values)
    v0 = np.array([evaluate(c, 0.0)[0, 1] for c in reference_channels(sc.trajectory)[:n]])
    z = np.zeros
    nan = np.full(n, np.nan)
    inp = EstimatorInput(z(n), z(n), z(2 * n), z(n), z(3), z(n), v0, p_m, make_work(p_m),
                         nan, nan.copy())
    out = EstimatorOutput(z(n), z(n), z(n), z(n), z(3), z(3), z(n), z(1))
    N = Y.shape[0]
    Q, F1, FL = z((N, n)), z((N, n)), z((N, n))
    kend = _loop(params, state, inp, out, Y, X3, FM, h, Q, F1, FL)
    assert kend == N
    return {"q": Q, "f1": F1, "flag": FL, "state": state}


@pytest.fixture(scope="module")
def step_run():
    sc = _scenario([{"sensor": "encoder", "channel": 0, "kind": "step", "onset_s": 0.2,
                     "magnitude": 3.0}], 0.5)
    return sc, simulate(sc)


def test_registered_and_benchmarked():
    from hydroftc.bench import ESTIMATOR_VARIANTS

    spec = get_estimator("hybrid")
    assert not spec.in_kernel and spec.resolve_step() is hybrid_step
    assert ESTIMATOR_VARIANTS["hybrid"]["estimator"] == "hybrid"


@pytest.mark.slow  # the hybrid kernel (a plug-in set of its own): a whole cold compile
def test_offline_replay_gives_the_closed_loop_estimates(step_run):
    sc, ds = step_run
    d = ds.isel(variant=0)
    r = replay(sc, ds)
    np.testing.assert_allclose(r["q"], d.q_est.values, rtol=0, atol=1e-9)
    np.testing.assert_allclose(r["f1"], d.fault_encoder_est.values, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(r["flag"], d.fault_detected.values)


@pytest.mark.slow  # the hybrid kernel (a plug-in set of its own): a whole cold compile
def test_step_detected_within_20_ms_and_estimated(step_run):
    _, ds = step_run
    d = ds.isel(variant=0)
    t = d.time.values
    flag = d.fault_detected.values[:, 0] > 0.5
    assert not flag[t < 0.2].any()
    t_det = t[np.argmax(flag & (t >= 0.2))] - 0.2
    assert 0.0 <= t_det <= 0.02
    after = t >= 0.3
    err = np.rad2deg(d.fault_encoder_est.values[after, 0] - d.fault_encoder.values[after, 0])
    assert np.sqrt(np.mean(err**2)) < 0.05
    track = np.rad2deg(d.q.values[after] - d.q_desired.values[after])
    assert np.sqrt(np.mean(track**2)) < 0.1
    assert not (d.fault_detected.values[:, 1] > 0.5).any()  # isolated: joint 3 never flagged


@pytest.mark.slow  # the hybrid kernel (a plug-in set of its own): a whole cold compile
def test_fault_free_no_false_alarm():
    ds = simulate(_scenario([], 1.0, **{"time.save_every": 10}))
    d = ds.isel(variant=0)
    assert not (d.fault_detected.values > 0.5).any()
    assert np.abs(np.rad2deg(d.fault_encoder_est.values)).max() < 0.3


@pytest.mark.slow  # the hybrid kernel (a plug-in set of its own): a whole cold compile
def test_extra_noise_is_flagged_and_the_loop_stays_on_track():
    ds = simulate(_scenario([{"sensor": "encoder", "channel": 1, "kind": "noise",
                              "onset_s": 0.3, "magnitude": 0.5}], 0.8,
                            **{"time.save_every": 10}))
    d = ds.isel(variant=0)
    t = d.time.values
    flag = d.fault_detected.values[:, 1] > 0.5
    assert not flag[t < 0.3].any()
    assert flag[(t >= 0.4)].all()
    track = np.rad2deg(d.q.values[t >= 0.4] - d.q_desired.values[t >= 0.4])
    assert np.sqrt(np.mean(track**2)) < 0.2


@pytest.fixture(scope="module")
def drift_run():
    sc = _scenario([{"sensor": "encoder", "channel": 1, "kind": "drift", "onset_s": 1.5,
                     "magnitude": 2.0}], 3.0, **{"model_mismatch.mass_scale": 1.1})
    return sc, simulate(sc)


@pytest.mark.slow  # the hybrid kernel (a plug-in set of its own): a whole cold compile
def test_slow_drift_is_detected_and_tracked_with_masses_10_percent_off(drift_run):
    """A 2 deg/s drift from 1.5 s (masses +10 %): flagged within 1 s of exceeding three
    times the gate (0.9 deg at 1.95 s), tracked within 0.5 deg at the end; joint 2 silent."""
    _, ds = drift_run
    d = ds.isel(variant=0)
    t = d.time.values
    flag = d.fault_detected.values[:, 1] > 0.5
    assert not flag[t < 1.5].any()
    assert flag[t >= 2.95].all()
    t_det = t[np.argmax(flag & (t >= 1.5))]
    assert t_det <= 1.95 + 1.0
    err = np.rad2deg(d.fault_encoder_est.values[:, 1] - d.fault_encoder.values[:, 1])
    assert np.abs(err[t >= 2.9]).max() < 0.5
    assert not (d.fault_detected.values[:, 0] > 0.5).any()


@pytest.mark.slow  # the hybrid kernel (a plug-in set of its own): a whole cold compile
def test_mass_scale_is_identified_online(drift_run):
    sc, ds = drift_run
    r = replay(sc, ds)
    theta = r["state"].x[-1]  # 1/s - 1 with s = 1.1
    assert abs(theta - (1 / 1.1 - 1)) < 0.02


# Issue 13's per-class targets on short case-1 runs (noise 0.05 deg, nominal model): the
# fault-estimate and tracking RMS after onset + 1 s within max(0.5 deg, 5 % of the fault's
# peak), no flag on a healthy joint. Strict xfails for what the hybrid misses
# (docs/estimators.md, issue 13's 20-run scoreboard): sinusoids (1 of 15 runs within the
# bound), stuck-at (20 of 20 diverge) and a gain fault at the edge of the issue's range,
# g = 0.05 (0.59 deg RMS over 2-8 s; 19 of 20 drawn gains in +-0.05 pass), so a change
# that makes them pass must update the docs. An offset from t = 0 runs 10 s, as in the
# scoreboard: the first seconds separate it from the mass scale (0.87 deg RMS over 1-3 s).
ENC = {"sensor": "encoder"}
CLASS_RUNS = {
    "ramp": ([{**ENC, "channel": 0, "kind": "ramp", "onset_s": 1.0, "magnitude": 4.0,
               "duration_s": 1.0}], 4.0, 4.0),
    "at_t0": ([{**ENC, "channel": 1, "kind": "step", "onset_s": 0.0, "magnitude": -3.0}],
              10.0, 3.0),
    "two_joints": ([{**ENC, "channel": 0, "kind": "step", "onset_s": 1.0, "magnitude": 3.0},
                    {**ENC, "channel": 1, "kind": "step", "onset_s": 1.3,
                     "magnitude": -4.0}], 3.0, 4.0),
    "intermittent": ([{**ENC, "channel": 1, "kind": "intermittent", "onset_s": 1.0,
                       "magnitude": 3.0, "period_s": 0.5, "duty": 0.5}], 3.5, 3.0),
    "gain": ([{**ENC, "channel": 0, "kind": "gain", "onset_s": 1.0, "magnitude": 0.05}],
             8.0, 0.05 * 75.0),
    "sinusoid": ([{**ENC, "channel": 1, "kind": "sinusoid", "onset_s": 1.0,
                   "magnitude": 2.0, "frequency_hz": 1.0}], 4.0, 2.0),
    "stuck": ([{**ENC, "channel": 0, "kind": "stuck", "onset_s": 1.0}], 3.0, 0.0),
}
MISSED = {"sinusoid", "stuck", "gain"}


@pytest.mark.slow  # the hybrid kernel (a plug-in set of its own): a whole cold compile
@pytest.mark.parametrize("cls", [
    pytest.param(c, marks=pytest.mark.xfail(strict=True, reason="missed class (docs)"))
    if c in MISSED else c for c in CLASS_RUNS])
def test_each_encoder_class_within_the_issue_13_bound(cls):
    faults, t_end, peak = CLASS_RUNS[cls]
    ds = simulate(_scenario(faults, t_end))
    d = ds.isel(variant=0)
    assert int(d.status) == Status.OK, str(d.message.values)
    t = d.time.values
    onset = min(f["onset_s"] for f in faults)
    after = t >= onset + 1.0
    bound = max(0.5, 0.05 * peak)
    est_err = np.rad2deg(d.fault_encoder_est.values - d.fault_encoder.values)[after]
    track = np.rad2deg(d.q.values - d.q_desired.values)[after]
    faulty = sorted({f["channel"] for f in faults})
    for j in range(est_err.shape[1]):
        assert np.sqrt(np.mean(est_err[:, j] ** 2)) <= bound, (cls, j)
        assert np.sqrt(np.mean(track[:, j] ** 2)) <= bound, (cls, j)
    for j in set(range(est_err.shape[1])) - set(faulty):
        assert not (d.fault_detected.values[:, j] > 0.5).any(), (cls, j)

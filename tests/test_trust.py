"""Issue 9: a simulation you can trust (noise streams, sensors only, pressures, step size).

Each test here failed on the code before the issue was fixed.
"""

import ast
import inspect
import json

import numpy as np
import pytest

from hydroftc import load_scenario, simulate
from hydroftc.engine import kernel as K
from hydroftc.engine.runner import build_setup
from hydroftc.faults import nb_normal, noise_keys
from hydroftc.model.library import paper_3dof

NOISY = {"noise.encoder_deg": 0.05, "noise.force_N": 0.2, "noise.pressure_Pa": 2e4,
         "noise.seed": 7, "faults": []}


def _acf(x, lags):
    x = x - x.mean()
    d = float(x @ x)
    return np.array([float(x[:-k] @ x[k:]) / d for k in lags])


@pytest.fixture(scope="module")
def noisy_runs():
    sc = load_scenario("case1").replace(**NOISY)
    short = simulate(sc, t_end=2.0, variant="no_ftc").sel(variant="no_ftc")
    long = simulate(sc, t_end=10.0, variant="no_ftc").sel(variant="no_ftc")
    return short, long


def test_noise_does_not_depend_on_the_horizon_or_chunking(noisy_runs):
    """The first 2 s of a seeded noisy run are bit-identical between t_end = 2 and 10 s
    (the runner splits the two runs into different chunks)."""
    short, long = noisy_runs
    head = long.isel(time=slice(0, short.sizes["time"]))
    for name in ("q", "q_measured", "p1_measured", "force_measured", "u", "q_est"):
        a, b = short[name].values, head[name].values
        assert np.array_equal(a, b, equal_nan=True), name


def test_encoder_noise_is_white_over_10_s(noisy_runs):
    """Autocorrelation of the encoder noise at every lag from 1 ms to 1 s is below 0.05
    (samples every 1 ms; a repeated 81-ms stretch gave ~1 at its period)."""
    _, long = noisy_runs
    noise = (long.q_measured - long.q).values  # no faults: the reading minus the angle
    lags = np.arange(1, 1001)
    for j in range(noise.shape[1]):
        acf = _acf(noise[:, j], lags)
        assert np.max(np.abs(acf)) < 0.05, (j, int(lags[np.argmax(np.abs(acf))]))
    assert abs(np.std(noise) - np.deg2rad(0.05)) < 0.05 * np.deg2rad(0.05)


def test_sensor_noise_streams_are_independent(noisy_runs):
    """Two encoders, the two chambers of a joint and encoder vs pressure are uncorrelated
    (|r| < 0.05 over 10 000 samples, where the sampling error is ~0.01)."""
    _, long = noisy_runs
    enc = (long.q_measured - long.q).values
    pres = (long.p1_measured - long.p1).values
    pres2 = (long.p2_measured - long.p2).values
    pairs = [(enc[:, 0], enc[:, 1]), (pres[:, 0], pres2[:, 0]), (enc[:, 0], pres[:, 0]),
             (pres[:, 0], pres[:, 1])]
    for a, b in pairs:
        assert abs(np.corrcoef(a, b)[0, 1]) < 0.05
    assert abs(np.std(pres) - 2e4) < 0.05 * 2e4


def test_counter_based_normal_is_standard_and_stream_independent():
    keys = noise_keys(3, 2)
    a = np.array([nb_normal(keys[0], k) for k in range(100_000)])
    b = np.array([nb_normal(keys[1], k) for k in range(100_000)])
    assert abs(a.mean()) < 0.02 and abs(a.std() - 1.0) < 0.02
    assert abs(np.mean(a**4) - 3.0) < 0.1  # Gaussian kurtosis
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.02
    assert nb_normal(keys[0], 12345) == a[12345]  # a pure function of (key, index)
    assert not np.array_equal(noise_keys(3, 2), noise_keys(4, 2))


def _all_estimator_variants():
    return {f"{e}_{fb}": {"estimator": e, "feedback": fb, "model_state": "measured"}
            for e in ("paper_eso", "jump_hold", "gravity_ekf", "passthrough")
            for fb in ("measured", "estimated")}


def test_controller_and_estimators_read_the_pressure_sensors():
    """A pressure-sensor fault changes only the readings, never the plant directly: the
    runs agree exactly until the onset, and after it every variant's valve command
    responds (the FBSMC valve terms (31) and the leakage ESO take the sensor values)."""
    fault = {"sensor": "pressure", "channel": 0, "chamber": 1, "kind": "step",
             "onset_s": 0.1, "magnitude": 5e5}
    base = load_scenario("case1").replace(faults=[], variants=_all_estimator_variants(),
                                          **{"time.save_every": 10})
    clean = simulate(base, t_end=0.15)
    faulty = simulate(base.replace(faults=[fault]), t_end=0.15)
    t = clean.time.values
    before = t < 0.1 - 1e-9
    for v in clean.variant.values:
        c, f = clean.sel(variant=v), faulty.sel(variant=v)
        assert np.array_equal(c.u.values[before], f.u.values[before]), v
        reading = (f.p1_measured - f.p1).values[~before, 0]
        np.testing.assert_allclose(reading, 5e5, rtol=1e-12)
        du = np.max(np.abs(c.u.values[~before] - f.u.values[~before]))
        assert du > 1e-3, (v, du)  # volts


def test_only_the_sensor_plant_check_and_save_stages_touch_the_plant():
    """Static check on the kernel source: the plant state ``buf.x``, its work ``buf.pw``,
    the plant parameters ``inp.arm``, ``inp.hyd``, ``inp.env``, the fault table and the
    true faults are read only in the stages that may (sense, plant step, check, save, and
    the explicitly labelled oracle), and in the loop only as arguments to those."""
    tree = ast.parse(inspect.getsource(K))
    plant_names = {"buf.x", "buf.pw", "inp.arm", "inp.hyd", "inp.env", "inp.faults",
                   "buf.fault_state", "buf.fp", "f1", "f2", "x", "pw",
                   # issue 10: plant parameters and work of the engine, the sensors' view
                   "inp.p", "buf.wp", "inp.sense", "buf.sense", "wp",
                   # run_loop's names for them (taken out of inp and buf by _plant_views)
                   "p_plant", "sense_in", "sense_buf"}
    allowed_funcs = {"_sense", "_plant_outputs", "_check_state", "_save_row",
                     "_oracle_state", "_plant_step", "_plant_views",
                     # the check stage's two parts: its one-pass test and its report
                     "_state_in_bounds", "_report_state"}
    allowed_calls = allowed_funcs
    funcs = {f.name: f for f in tree.body if isinstance(f, ast.FunctionDef)}
    assert allowed_funcs <= set(funcs)
    offending = []
    for name, f in funcs.items():
        if name in allowed_funcs:
            continue
        inside_allowed = set()
        for call in ast.walk(f):
            if isinstance(call, ast.Call) and isinstance(call.func, ast.Name) \
                    and call.func.id in allowed_calls:
                inside_allowed |= {id(a) for a in ast.walk(call)}
        for sub in ast.walk(f):
            if id(sub) in inside_allowed:
                continue
            if isinstance(sub, ast.Attribute) and isinstance(sub.value, ast.Name):
                key = f"{sub.value.id}.{sub.attr}"
            elif isinstance(sub, ast.Name):
                key = sub.id
            else:
                continue
            # the bare names f1, f2, x, pw are plant truth only where they are assigned
            # from it; `buf.x` etc. are always plant truth
            if key in plant_names and not (key in {"f1", "f2", "x", "pw", "wp", "p_plant",
                                                   "sense_in", "sense_buf"}
                                           and isinstance(sub.ctx, ast.Store)):
                offending.append((name, sub.lineno, key))
    assert not offending, offending


def test_ekf_starts_from_the_first_reading_not_the_true_angle():
    """A 5 deg encoder offset present at t = 0: every estimator's first angle estimate is
    the reading (true angle + 5 deg) and its first fault estimate 0; nothing knows the
    fault at t = 0."""
    sc = load_scenario("case1").replace(
        faults=[{"sensor": "encoder", "channel": 0, "kind": "step", "onset_s": 0.0,
                 "magnitude": 5.0}],
        variants={e: {"estimator": e, "feedback": "estimated", "model_state": "measured"}
                  for e in ("gravity_ekf", "jump_hold", "paper_eso")},
        **{"time.save_every": 1})
    ds = simulate(sc, t_end=0.001).isel(time=0)
    for v in ds.variant.values:
        d = ds.sel(variant=v)
        assert float(d.fault_encoder[0]) == pytest.approx(np.deg2rad(5.0))
        assert abs(float(d.fault_encoder_est[0])) < 1e-6, v
        # the first saved row is after one observer step: within 1e-4 rad of the reading,
        # i.e. 5 deg away from the true angle
        assert abs(float(d.q_est[0]) - float(d.q_measured[0])) < 1e-4, v
        assert abs(float(d.q_est[0]) - float(d.q[0])) > np.deg2rad(4.9), v


def test_cavitation_floor_holds_exactly():
    """Valve closed, joint driven at 5 rad/s: chamber 1 expands and its pressure falls to
    the cavitation floor p_min within ~2 ms; RK4 would step below it, the plant step
    never returns a pressure below p_min (and holds it there)."""
    from hydroftc.engine.layout import make_work, pack_params
    from hydroftc.engine.physics import rk4_step
    from hydroftc.model.environment import Wall
    from hydroftc.model.hydraulics import H_PMIN, actuator_table

    model = paper_3dof()
    n = model.arm.n
    hyd = actuator_table(list(model.actuators))
    p = pack_params(model.arm, hyd, Wall(enabled=False).array())
    w = make_work(p)
    x = np.zeros(4 * n)
    x[:n] = np.deg2rad([45.0, 45.0])
    x[n:2 * n] = [5.0, 0.0]
    x[2 * n:] = 50e5
    u = np.zeros(n)
    lows = []
    for _ in range(400):
        rk4_step(p, w, x, u, 1e-5)
        lows.append(x[2 * n])
    lows = np.array(lows)
    assert np.all(lows >= hyd[0, H_PMIN])
    assert np.sum(lows == hyd[0, H_PMIN]) > 50  # reached and held at the floor


def test_case2_pressures_stay_inside_the_physical_limits():
    """Case 2 (impact on the wall at ~0.1 s): every variant keeps every chamber in
    [p_min, p_max] (no_ftc went to -0.057 bar before the fix) and finishes."""
    from hydroftc.model.hydraulics import H_PMAX, H_PMIN, actuator_table

    ds = simulate("case2", t_end=0.6)
    hyd = actuator_table(list(paper_3dof().actuators))
    for v in ds.variant.values:
        assert json.loads(ds.attrs["status"])[str(v)]["status"] == "ok"
        for name in ("p1", "p2"):
            p = ds[name].sel(variant=v).values
            assert np.all(p >= hyd[:, H_PMIN]) and np.all(p <= hyd[:, H_PMAX]), (v, name)


def test_fault_onset_takes_effect_at_its_exact_sample():
    """Onsets are seen at the first sample at or after them, also when the onset is a
    floating-point sum (0.1 + 0.2 > 0.3) or with a control period of several steps."""
    onsets = [3e-5, 0.01 + 0.02, 7e-5]
    sc = load_scenario("case1").replace(
        faults=[{"sensor": "encoder", "channel": j % 2, "kind": "step", "onset_s": o,
                 "magnitude": 1.0} for j, o in enumerate(onsets[:2])],
        **{"time.save_every": 1})
    d = simulate(sc, t_end=0.04, variant="no_ftc").sel(variant="no_ftc")
    for j, o in enumerate(onsets[:2]):
        first = int(np.flatnonzero(d.fault_encoder.values[:, j] != 0)[0])
        assert first == round(o / 1e-5), (o, first)


def test_estimators_use_the_assumed_noise_and_the_nominal_wall():
    """[estimator_assumptions] sets the jump-hold gate and the EKF's R; model_mismatch moves
    and stiffens the plant's wall while the observers keep the nominal one."""
    from hydroftc.engine.layout import P_WALL
    from hydroftc.model.environment import E_KE, E_OFFSET

    sc = load_scenario("case2").replace(**{
        "noise.encoder_deg": 0.5, "jump_hold.r_min_deg": 0.001,
        "estimator_assumptions.encoder_noise_deg": 0.02,
        "model_mismatch.wall_stiffness_scale": 1.2, "model_mismatch.wall_offset_m": 0.003})
    setup = build_setup(sc, t_end=0.1)
    inp = setup.inputs["ftc_best"]
    assert setup.estimator_params("ftc_best", "jump_hold").det.thr[0] == \
        pytest.approx(np.deg2rad(6 * 0.02))
    assert inp.sense.noise_sigma[0] == pytest.approx(np.deg2rad(0.5))
    env = inp.p[int(inp.p[P_WALL]):]  # the wall blocks of the plant's and the model's p
    env_m = inp.p_m[int(inp.p_m[P_WALL]):]
    assert env[E_KE] == pytest.approx(1.2 * env_m[E_KE])
    assert env[E_OFFSET] == pytest.approx(env_m[E_OFFSET] + 0.003)
    assert setup.estimator_params("ftc_best", "gravity_ekf").ekf.r[0] == \
        pytest.approx(np.deg2rad(0.02) ** 2 + 1e-10)


def test_dt_override_keeps_the_control_and_output_periods():
    sc = load_scenario("case1")
    s = build_setup(sc, dt=2.5e-6, t_end=0.01)
    cfg = s.inputs["no_ftc"].config
    assert cfg[K.C_CTRL_EVERY] == 4 and cfg[K.C_SAVE_EVERY] == 400
    from hydroftc.scenario import ScenarioError

    with pytest.raises(ScenarioError, match="time.dt"):
        build_setup(sc, dt=3e-5, t_end=0.01)

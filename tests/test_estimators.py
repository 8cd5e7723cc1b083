"""The project's jump-hold observer: measurements only, noise, model mismatch."""

import json

import numpy as np
import pytest

from hydroftc import load_scenario, simulate
from hydroftc.analysis.metrics import compute_metrics
from hydroftc.estimation.detector import JumpHoldGains, run_offline
from hydroftc.model.library import paper_3dof


def test_jump_hold_runs_offline_from_recorded_measurements():
    """Replaying the recorded encoder readings and pressure-sensor torques through the
    estimator, outside the simulator, gives the same estimates as in the loop: it uses no
    true state."""
    sc = load_scenario("case1").replace(**{
        "time.save_every": 1,
        "faults": [{"sensor": "encoder", "channel": 0, "kind": "step", "onset_s": 0.1,
                    "magnitude": 10.0}]})
    ds = simulate(sc, t_end=0.25, variant="ftc_best").sel(variant="ftc_best")
    y = ds.q_measured.values
    x3 = ds.x3.values
    # the loop starts the observer at the reference velocity q_d'(0) of (39)
    w = 2 * np.pi / 5
    qd0 = np.deg2rad(30.0) * w * np.array([1.0, np.cos(np.pi / 4)])
    off = run_offline(paper_3dof(), y, x3, sc.time.dt, JumpHoldGains(), q0_velocity=qd0)
    np.testing.assert_allclose(off["fault"], ds.fault_encoder_est.values, atol=1e-9)
    np.testing.assert_allclose(off["q_hat"], ds.q_est.values, atol=1e-9)
    assert abs(off["fault"][-1, 0] - np.deg2rad(10.0)) < np.deg2rad(0.05)


def test_no_false_alarm_with_noise_and_fast_detection():
    """Encoder noise 0.05 deg RMS: no false alarm in a fault-free stretch of the run and
    detection within 0.2 s of a 10 deg step (30 s: no alarm before the onset at 29 s)."""
    sc = load_scenario("case1").replace(**{
        "noise.encoder_deg": 0.05,
        "time.dt": 2e-5,
        "faults": [{"sensor": "encoder", "channel": 1, "kind": "step", "onset_s": 29.0,
                    "magnitude": 10.0}]})
    ds = simulate(sc, t_end=30.0, variant="ftc_best")
    m = compute_metrics(ds)["variants"]["ftc_best"]
    assert m["status"] == "ok"
    assert m["false_alarms_total"] == 0, m["false_alarms"]
    assert m["detection_time_s"][1] is not None and m["detection_time_s"][1] < 0.2


@pytest.mark.parametrize("scale", [1.1, 0.9])
def test_mass_mismatch_tracking_after_onset(scale):
    """Link masses +-10 % in the plant, nominal in the model: tracking RMS after the
    joint-2 onset + 1 s below 1.5 deg."""
    sc = load_scenario("case1").replace(**{"model_mismatch.mass_scale": scale})
    ds = simulate(sc, t_end=14.0, variant="ftc_best")
    m = compute_metrics(ds)["variants"]["ftc_best"]
    assert json.loads(ds.attrs["status"])["ftc_best"]["status"] == "ok"
    assert m["joint_rmse_after_own_fault_deg"][0] < 1.5, m


def test_weak_observability_pose_warned_and_worse_in_simulation():
    """Near a pose where M^-1 dG/dq is singular (link 2 horizontal), the analysis reports
    weak observability, and the gravity-referenced EKF's fault estimate is worse there
    than at the case-1 pose in simulation (same fault, same horizon)."""
    from hydroftc.analysis import analyze
    from hydroftc.analysis.scenario_inputs import analysis_inputs

    base = load_scenario("case1").replace(
        variants={"ekf": {"estimator": "gravity_ekf", "feedback": "estimated"}},
        faults=[{"sensor": "encoder", "channel": 0, "kind": "step", "onset_s": 1.0,
                 "magnitude": 10.0}])
    poses = {"case-1 pose": (45.0, 5.0), "weak pose": (0.0, 2.0)}
    err, sigma, weak = {}, {}, {}
    for name, (offset, amp) in poses.items():
        sc = base.replace(**{"trajectory.joint.0.offset_deg": offset,
                             "trajectory.joint.0.amplitude_deg": amp,
                             "trajectory.joint.1.amplitude_deg": 5.0})
        arm, _, gains, kw = analysis_inputs(sc)
        rep = analyze(arm, np.deg2rad([[offset, 45.0]]), gains, **kw)
        sigma[name] = rep["observability"]["free"]["min_singular_value"]
        weak[name] = rep["observability"]["free"]["weak"]
        ds = simulate(sc, t_end=4.0).sel(variant="ekf", joint="joint2")
        w = ds.time >= 2.0
        err[name] = float(np.sqrt(((ds.fault_encoder_est - ds.fault_encoder).where(w) ** 2)
                                  .mean()))
    assert weak["weak pose"] and not weak["case-1 pose"], weak
    assert sigma["weak pose"] < 0.1 * sigma["case-1 pose"], sigma
    assert err["weak pose"] > 3 * err["case-1 pose"], err

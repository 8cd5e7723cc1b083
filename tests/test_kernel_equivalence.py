"""Issue 10: the engine kernel gives the results of the kernel it replaced.

Two checks, because the old kernel (`hydroftc.model` physics in named tuples, Cholesky) is
gone from the code:

* `test_matches_the_old_kernel_checksums`: ``data/kernel_checksums.json`` holds, for 22
  runs (case1 and case2, t_end = 0.25 s, saved every 0.1 ms: the bundled variants; one
  variant per estimator (paper_eso with model_state measured, jump_hold, gravity_ekf,
  passthrough, feedback estimated); the same with sensor noise and a 5 bar pressure-sensor
  fault), the sum, the sum of absolute values and the count of finite samples of 9
  signals, and the status, computed from the old kernel's output just before it was
  replaced (same machine, same numba). The new kernel must reproduce each sum within
  ``rtol * sum|x|``: 1e-9 for 10 runs, 1e-5 for 12. Why 1e-5 there: the engine solves M by
  LDL^T instead of Cholesky and snaps cos(pi/2) to 0, so its model evaluations differ from
  the old ones by O(1e-16); the paper-ESO variants (model at the true state or the
  readings) and the noisy EKF variants amplify that: their largest relative difference
  from the old kernel (max over signals and samples, relative to each signal's range) is
  9.7e-7 (case1 ftc_paper), 4.9e-7, 2.5e-8, 1.4e-8, 9.8e-9, 5.0e-9. The closed loop itself
  does the same with its own round-off: the new kernel started one ulp away in q1(0)
  differs from itself by 2.7e-9 (case1 ftc_paper), 6.9e-7 (case1 paper_eso measured),
  1.1e-7 (case2 paper_eso measured) and 1.4e-8 (case1 noisy EKF) after 0.25 s.
  Five more runs went to 1e-5 when the RK4's later stages took cos and sin by angle
  addition (`physics.joint_trig_near`, within 2 ulp of libm): case1 ftc_best, jump_hold and
  gravity_ekf, case2 jump_hold and gravity_ekf. Any rounding change of the physics moves
  them past 1e-9: the code before it, with FMA contraction in the generated physics,
  gave 2.5e-9 (case1 ftc_best), 2.1e-7 (case2 jump_hold), 1.5e-7 (case2 gravity_ekf), and
  with one ulp more model mass 1.8e-9 (case1 gravity_ekf); angle addition gives 1.6e-9,
  6e-11, 1.3e-7 and 1.7e-9.
  One more, case2 ftc_best, when every cos and sin came from `hydroftc._trig`'s table
  (within 1.1e-16 of libm): 1.3e-7, all from one saved sample. At t = 0.1153 s joint 1's
  s2 of (31) is +4.3e-6 before and -6.1e-6 after (x3d, which goes through the finite-
  difference derivative x3d' of (31), moved by 2e-8 relative), so the hard sign(s2) of (31)
  flips and u moves by 3.9e-7 V at that sample against at most 4.5e-10 V at its neighbours.
  The sliding surface s2 stays near zero by design, so any rounding change can flip its
  sign at some sample; the same run with q1(0) one ulp larger happens to move it by 1e-10.
* `test_generated_kernel_equals_the_generic_engine_kernel`: the generated kernel (straight-
  line physics per arm structure) against the same stages over the generic engine physics,
  for the same runs (t_end = 0.1 s): equal to 1e-12 relative.
"""

import json
from pathlib import Path

import numpy as np
import pytest

from hydroftc import load_scenario
from hydroftc.engine import runner

SIGNALS = ("q", "qd", "p1", "p2", "u", "q_est", "qd_measured", "force_measured",
           "ee_position")
EST = {f"{e}_est": {"estimator": e, "feedback": "estimated", "model_state": "measured"}
       for e in ("paper_eso", "jump_hold", "gravity_ekf", "passthrough")}
NOISE = {"noise.encoder_deg": 0.05, "noise.force_N": 0.2, "noise.pressure_Pa": 2e4,
         "noise.seed": 7}
PRESSURE_FAULT = {"sensor": "pressure", "channel": 0, "chamber": 1, "kind": "step",
                  "onset_s": 0.1, "magnitude": 5e5}


def configs():
    for case in ("case1", "case2"):
        sc = load_scenario(case)
        yield f"{case}_bundled", sc.replace(**{"time.save_every": 10})
        yield f"{case}_estimators", sc.replace(variants=EST, **{"time.save_every": 10})
        yield f"{case}_noise_pfault", sc.replace(variants=EST, faults=[PRESSURE_FAULT],
                                                 **NOISE, **{"time.save_every": 10})


def _run(sc, t_end, kernel):
    setup = runner.build_setup(sc, t_end=t_end, kernel=kernel)
    return runner.to_dataset(setup, {v: runner.run_variant(setup, v) for v in setup.inputs})


@pytest.mark.parametrize("name", [n for n, _ in configs()])
def test_matches_the_old_kernel_checksums(name):
    ref = json.loads((Path(__file__).parent / "data" / "kernel_checksums.json").read_text())
    sc = dict(configs())[name]
    ds = _run(sc, 0.25, "generated")
    st = json.loads(ds.attrs["status"])
    for v in ds.variant.values:
        entry = ref[f"{name}/{v}"]
        assert st[v]["status"] == entry["status"], v
        if entry["time"] is not None:
            assert st[v]["time"] == pytest.approx(entry["time"], abs=1e-12), v
        d = ds.sel(variant=v)
        for s in SIGNALS:
            a = d[s].values
            total, scale, count = entry["sums"][s]
            assert int(np.isfinite(a).sum()) == count, (v, s)
            assert abs(float(np.nansum(a)) - total) <= entry["rtol"] * scale, \
                (v, s, float(np.nansum(a)), total, scale)


@pytest.mark.parametrize("name", [n for n, _ in configs()])
def test_generated_kernel_equals_the_generic_engine_kernel(name):
    sc = dict(configs())[name]
    a = _run(sc, 0.1, "generated")
    b = _run(sc, 0.1, "generic")
    assert list(a.message.values) == list(b.message.values)
    for s in a.data_vars:
        if a[s].dtype.kind != "f":
            assert np.array_equal(a[s].values, b[s].values), s
            continue
        x, y = a[s].values, b[s].values
        assert np.array_equal(np.isfinite(x), np.isfinite(y)), s
        fin = np.isfinite(x)
        if fin.any():
            scale = max(float(np.max(np.abs(x[fin]))), 1e-300)
            assert float(np.max(np.abs(x[fin] - y[fin]))) <= 1e-12 * scale, s


def test_status_message_and_t_fail_are_dataset_variables():
    """A run that stops (IK target out of reach after the pressure fault, no estimator) and
    one that completes: ``status`` (Status code), ``message``, ``t_fail`` over variant, and
    the same in ``ds.attrs["status"]``."""
    from hydroftc.engine.status import Status

    sc = dict(configs())["case2_noise_pfault"].replace(
        variants={k: EST[k] for k in ("passthrough_est", "jump_hold_est")})
    ds = _run(sc, 0.25, "generated")
    st = json.loads(ds.attrs["status"])
    bad, good = ds.sel(variant="passthrough_est"), ds.sel(variant="jump_hold_est")
    assert Status(int(bad.status)) is Status.IK
    assert str(bad.message.values).startswith(Status.IK.message + " at t = ")
    assert 0.0 < float(bad.t_fail) < 0.25
    assert float(bad.t_fail) == st["passthrough_est"]["time"]
    assert st["passthrough_est"]["status"] == "diverged"
    assert Status(int(good.status)) is Status.OK and np.isnan(float(good.t_fail))
    assert str(good.message.values) == Status.OK.message == st["jump_hold_est"]["message"]

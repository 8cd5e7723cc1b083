"""Closed loop (issue: control and kernel): tracking, contact force, divergence reporting."""

import json

import numpy as np
import pytest

from hydroftc import load_scenario, simulate


def _rms_deg(ds, variant, t0):
    d = ds.sel(variant=variant)
    e = np.rad2deg(d.q - d.q_desired).where(ds.time >= t0)
    return np.sqrt((e**2).mean("time")).values


@pytest.fixture(scope="module")
def fault_free_case1():
    sc = load_scenario("case1").replace(faults=[])
    return simulate(sc, t_end=2.5)


def test_fault_free_free_motion_tracking(fault_free_case1):
    """Paper gains on the paper's arm: tracking RMS < 0.05 deg after 1 s, u within limits."""
    ds = fault_free_case1
    for v in ds.variant.values:
        assert json.loads(ds.attrs["status"])[v]["status"] == "ok"
        assert np.all(_rms_deg(ds, v, 1.0) < 0.05), (v, _rms_deg(ds, v, 1.0))
        assert float(np.abs(ds.u.sel(variant=v)).max()) < 1.0  # below the 1 V saturation


def test_sliding_surface_lyapunov_decreases_after_transient(fault_free_case1):
    """V12 = 1/2 s1^T M s1 + 1/2 s2^T s2 (part of (32)) falls from its initial transient
    and stays bounded: its 1-s average after the transient is below the first 10 ms one."""
    from hydroftc.model.library import paper_3dof

    ds = fault_free_case1.sel(variant="ftc_paper")
    arm = paper_3dof().arm
    s1 = ds.s1.values
    s2 = ds.s2.values
    q = ds.q.values
    V = np.array([0.5 * s1[k] @ arm.mass_matrix(q[k]) @ s1[k] + 0.5 * s2[k] @ s2[k]
                  for k in range(0, len(q), 10)])
    t = ds.time.values[::10]
    early = V[(t > 0) & (t < 0.01)].mean()
    late = V[(t > 1.5)].mean()
    assert late < early


def test_fault_free_contact_force_tracking():
    """Case-2 set-up without fault: force RMS < 1 N over constant-force phases (0.5 s
    settling left out)."""
    from hydroftc.analysis.metrics import compute_metrics

    sc = load_scenario("case2").replace(faults=[])
    ds = simulate(sc, t_end=9.0, variant="ftc_paper")
    m = compute_metrics(ds)["variants"]["ftc_paper"]
    assert m["status"] == "ok"
    assert m["force_rmse_N"] < 1.0, m["force_rmse_N"]


def test_diverging_run_reports_time_state_and_keeps_partial_data():
    """Absurd gains: status diverged, with the time and the state; samples before kept."""
    sc = load_scenario("case1").replace(**{"controller.k2": 1e9, "controller.lambda": 1e6})
    ds = simulate(sc, t_end=1.0, variant="no_ftc")
    st = json.loads(ds.attrs["status"])["no_ftc"]
    assert st["status"] == "diverged"
    assert 0 < st["time"] < 1.0
    assert "t =" in st["message"] and "state" in st["message"]
    q = ds.q.sel(variant="no_ftc").values
    finite = np.isfinite(q[:, 0])
    assert finite[0] and not finite[-1]

"""Metrics against analytically known answers, and the figure files save_figures writes.

Time grids use dt = 1/64 s (exact in binary), so every window boundary lands exactly on a
sample and the expected RMS values follow from sample counts; one test uses dt = 0.01 s to
check the boundary tolerance.
"""

from __future__ import annotations

import json
import math
import struct

import numpy as np
import pytest
import xarray as xr

from hydroftc.analysis.metrics import compute_metrics, summary_table
from hydroftc.plots import DPI, figure_names, make_figures, save_figures

DEG = math.pi / 180.0
DT = 1.0 / 64.0
T_END = 30.0
JOINTS = ("joint2", "joint3")
AXES = ("x", "y", "z")

_JOINT_VARS = {
    "q": ("rad", "real joint angle"),
    "q_measured": ("rad", "encoder reading"),
    "q_est": ("rad", "estimated real angle"),
    "q_measured_est": ("rad", "estimated measured angle"),
    "q_desired": ("rad", "desired joint angle"),
    "qd": ("rad/s", "joint velocity"),
    "qd_est": ("rad/s", "estimated joint velocity"),
    "fault_encoder": ("rad", "encoder fault"),
    "fault_encoder_est": ("rad", "estimated encoder fault"),
    "p1": ("Pa", "chamber 1 pressure"),
    "p2": ("Pa", "chamber 2 pressure"),
    "u": ("V", "valve input"),
    "s1": ("1", "sliding variable 1"),
    "s2": ("1", "sliding variable 2"),
    "leak": ("N m/s", "leakage term"),
    "leak_est": ("N m/s", "estimated leakage term"),
}
_AXIS_VARS = {
    "force": ("N", "real contact force"),
    "force_measured": ("N", "measured force"),
    "force_measured_est": ("N", "estimated measured force"),
    "force_est": ("N", "estimated real force"),
    "force_desired": ("N", "desired force"),
    "fault_force": ("N", "force-sensor fault"),
    "fault_force_est": ("N", "estimated force-sensor fault"),
    "ee_position": ("m", "end-effector position"),
    "ee_desired": ("m", "desired end-effector position X_d"),
    "ee_reference": ("m", "impedance reference X_ref"),
}


def make_ds(
    variants=("no_ftc", "ftc_paper", "ftc_best"),
    *,
    dt=DT,
    t_end=T_END,
    mode="joint",
    detector=False,
    status=None,
) -> xr.Dataset:
    """A Dataset in the simulator's layout, all signals zero, to be filled by each test."""
    n = round(t_end / dt) + 1
    t = np.arange(n) * dt
    nv = len(variants)
    data = {
        k: (
            ("variant", "time", "joint"),
            np.zeros((nv, n, len(JOINTS))),
            {"units": u, "long_name": ln},
        )
        for k, (u, ln) in _JOINT_VARS.items()
    }
    data |= {
        k: (("variant", "time", "axis"), np.zeros((nv, n, 3)), {"units": u, "long_name": ln})
        for k, (u, ln) in _AXIS_VARS.items()
    }
    if detector:
        data["fault_detected"] = (
            ("variant", "time", "joint"),
            np.zeros((nv, n, len(JOINTS))),
            {"units": "1", "long_name": "fault detected"},
        )
    status = status or {v: {"status": "ok", "message": "", "time": None} for v in variants}
    return xr.Dataset(
        data,
        coords={"variant": list(variants), "time": t, "joint": list(JOINTS), "axis": list(AXES)},
        attrs={
            "scenario": "synthetic",
            "dt": 1e-5,
            "t_end": t_end,
            "mode": mode,
            "status": json.dumps(status),
            "wall_time_s": json.dumps({v: 0.5 + i for i, v in enumerate(variants)}),
            "variant_labels": json.dumps({v: v.replace("_", " ").upper() for v in variants}),
        },
    )


def fill_case1(ds: xr.Dataset) -> None:
    """Case-1-like signals: sinusoidal reference (39), step encoder faults (40)."""
    t = ds["time"].values
    qd = np.stack(
        [
            (45 + 30 * np.sin(2 * np.pi / 5 * t)) * DEG,
            (45 + 30 * np.sin(2 * np.pi / 5 * t + np.pi / 4)) * DEG,
        ],
        axis=-1,
    )
    f = np.stack([np.where(t >= 10, 10.0, 0.0), np.where(t >= 20, 10.0, 0.0)], axis=-1) * DEG
    for k in ("q_desired", "q", "q_est"):
        ds[k].values[:] = qd
    ds["fault_encoder"].values[:] = f
    ds["fault_encoder_est"].values[:] = f
    ds["q_measured"].values[:] = qd + f
    ds["q_measured_est"].values[:] = qd + f
    ds["p1"].values[:] = 50e5
    ds["p2"].values[:] = 40e5


def count(t, lo, hi=np.inf):
    return int(np.sum((t >= lo) & (t < hi)))


def rms_of_pieces(t, pieces):
    """RMS of a piecewise-constant error: pieces = [(t_lo, t_hi, value), ...]."""
    n = [count(t, a, b) for a, b, _ in pieces]
    return math.sqrt(sum(k * v * v for k, (_, _, v) in zip(n, pieces, strict=True)) / sum(n))


# --------------------------------------------------------------------------- joint metrics


def test_constant_tracking_error_after_one_second():
    ds = make_ds(("a",))
    fill_case1(ds)
    t = ds["time"].values
    err = np.where(t < 1.0, 5.0, 1.0)[:, None] * np.array([0.2, -0.3]) * DEG
    ds["q"].values[0] = ds["q_desired"].values[0] + err
    m = compute_metrics(ds)["variants"]["a"]
    assert m["joint_rmse_deg"] == pytest.approx([0.2, 0.3], abs=1e-9)


def test_after_fault_windows_and_fault_estimate_offsets():
    ds = make_ds(("a",))
    fill_case1(ds)
    t = ds["time"].values
    # tracking error: 0.2 deg until 11 s (first onset 10 s + 1 s), 1.0 deg after
    e2 = np.where(t < 11.0, 0.2, 1.0)
    # joint 3: 0.1 deg until 21 s, 0.4 deg after (its own onset 20 s + 1 s)
    e3 = np.where(t < 21.0, 0.1, 0.4)
    ds["q"].values[0] = ds["q_desired"].values[0] + np.stack([e2, e3], -1) * DEG
    # fault estimates: exact except a large transient in [onset, onset + 1 s) and a known
    # offset afterwards (0.5 deg on joint 2, -0.25 deg on joint 3)
    f = ds["fault_encoder"].values[0]
    off2 = np.where(t < 10, 0.0, np.where(t < 11, 7.0, 0.5))
    off3 = np.where(t < 20, 0.0, np.where(t < 21, -7.0, -0.25))
    ds["fault_encoder_est"].values[0] = f + np.stack([off2, off3], -1) * DEG

    m = compute_metrics(ds)["variants"]["a"]
    assert m["fault_onsets_s"] == [10.0, 20.0]
    expect_after = [1.0, rms_of_pieces(t, [(11, 21, 0.1), (21, np.inf, 0.4)])]
    assert m["joint_rmse_after_fault_deg"] == pytest.approx(expect_after, abs=1e-9)
    assert m["joint_rmse_after_own_fault_deg"] == pytest.approx([1.0, 0.4], abs=1e-9)
    expect_all = [
        rms_of_pieces(t, [(1, 11, 0.2), (11, np.inf, 1.0)]),
        rms_of_pieces(t, [(1, 21, 0.1), (21, np.inf, 0.4)]),
    ]
    assert m["joint_rmse_deg"] == pytest.approx(expect_all, abs=1e-9)
    assert m["fault_estimate_rmse_deg"] == pytest.approx([0.5, 0.25], abs=1e-9)
    assert m["fault_estimate_max_error_after_onset_deg"] == pytest.approx([0.5, 0.25], abs=1e-9)


def test_joint_without_fault_uses_whole_run_and_no_fault_gives_null():
    ds = make_ds(("a", "b"))
    fill_case1(ds)
    ds["fault_encoder"].values[:, :, 1] = 0.0  # joint 3 fault-free
    ds["fault_encoder_est"].values[0, :, 1] = 0.1 * DEG  # constant bias over the whole run
    ds["fault_encoder_est"].values[0, :, 0] = ds["fault_encoder"].values[0, :, 0]
    ds["fault_encoder"].values[1] = 0.0  # variant b: no encoder fault at all
    m = compute_metrics(ds)["variants"]
    assert m["a"]["fault_onsets_s"] == [10.0, None]
    assert m["a"]["fault_estimate_rmse_deg"] == pytest.approx([0.0, 0.1], abs=1e-9)
    assert m["a"]["joint_rmse_after_own_fault_deg"][1] is None
    assert m["a"]["joint_rmse_after_fault_deg"] == pytest.approx([0.0, 0.0], abs=1e-9)
    assert m["b"]["fault_estimate_rmse_deg"] is None
    assert m["b"]["joint_rmse_after_fault_deg"] is None
    assert m["b"]["force_rmse_N"] is None  # free motion: F_d zero
    assert m["b"]["force_fault_estimate_rmse_N"] is None


def test_window_boundaries_on_a_decimal_grid():
    """dt = 0.01 s: samples at 1 s and onset + 1 s must be counted despite rounding."""
    ds = make_ds(("a",), dt=0.01, t_end=25.0)
    t = ds["time"].values
    rng = np.random.default_rng(3)
    err = rng.normal(size=(t.size, 2))
    ds["q"].values[0] = err * DEG
    f = np.zeros((t.size, 2))
    f[1000:, 0] = 1.0  # onset at sample 1000 (t = 10 s)
    ds["fault_encoder"].values[0] = f
    m = compute_metrics(ds)["variants"]["a"]
    i1, i11 = 100, 1100  # samples of t = 1 s and t = 11 s
    assert m["joint_rmse_deg"][0] == pytest.approx(np.sqrt(np.mean(err[i1:, 0] ** 2)), abs=1e-9)
    assert m["joint_rmse_after_fault_deg"][1] == pytest.approx(
        np.sqrt(np.mean(err[i11:, 1] ** 2)), abs=1e-9
    )


def test_diverged_variant_reports_no_figures():
    """A diverged variant keeps status, time and message; every RMS and detection figure is
    None (an RMS over the samples before the divergence would flatter it)."""
    status = {
        "no_ftc": {"status": "ok", "message": "", "time": None},
        "ftc_paper": {"status": "diverged", "message": "p1 not finite", "time": 15.0},
    }
    ds = make_ds(tuple(status), status=status, detector=True)
    fill_case1(ds)
    t = ds["time"].values
    ds["q"].values[1] += 0.2 * DEG
    ds["fault_encoder_est"].values[1] += 0.3 * DEG
    ds["fault_detected"].values[1, t >= 10.5, 0] = 1.0
    gone = t >= 15.0
    for name in ds.data_vars:
        ds[name].values[1, gone] = np.nan

    out = compute_metrics(ds)
    json.dumps(out, allow_nan=False)  # plain JSON: no NaN anywhere
    assert out["status"] == "diverged"
    m = out["variants"]["ftc_paper"]
    assert m["status"] == "diverged"
    assert m["message"] == "p1 not finite"
    assert m["diverged_at_s"] == 15.0
    for key in (
        "joint_rmse_deg",
        "joint_rmse_after_fault_deg",
        "joint_rmse_after_own_fault_deg",
        "fault_estimate_rmse_deg",
        "fault_estimate_max_error_after_onset_deg",
        "force_rmse_N",
        "force_fault_estimate_rmse_N",
        "detection_time_s",
        "false_alarms",
        "missed_detections",
        "false_alarms_total",
        "missed_detections_total",
    ):
        assert m[key] is None, key
    # joint 3's fault (20 s) comes after the divergence: its onset is taken from no_ftc
    assert m["fault_onsets_s"] == [10.0, 20.0]
    # the variant that completed still gets its figures
    ok = out["variants"]["no_ftc"]
    assert ok["status"] == "ok"
    assert ok["joint_rmse_deg"] == pytest.approx([0.0, 0.0], abs=1e-12)
    assert ok["fault_estimate_rmse_deg"] == pytest.approx([0.0, 0.0], abs=1e-12)
    table = summary_table(out)
    row = next(line for line in table.splitlines() if line.startswith("ftc_paper"))
    assert "diverged at 15 s" in row and "0.2" not in row and "0.3" not in row


def test_detection_time_and_false_alarms():
    ds = make_ds(("a", "b"), detector=True)
    fill_case1(ds)
    t = ds["time"].values
    flag = ds["fault_detected"].values
    flag[0, (t >= 3.0) & (t < 3.5), 0] = 1.0  # false alarm on joint 2 before its onset
    flag[0, t >= 10.25, 0] = 1.0  # detection 0.25 s after the onset at 10 s
    flag[0, (t >= 12.0) & (t < 19.0), 1] = 1.0  # joint 3 alarm before its onset (20 s)
    flag[0, t >= 20.5, 1] = 1.0  # ... and detection 0.5 s after it
    ds["fault_encoder"].values[1, :, 1] = 0.0  # variant b: joint 3 fault-free
    flag[1, (t >= 5.0) & (t < 6.0), 1] = 1.0  # two alarms on the fault-free joint
    flag[1, (t >= 25.0) & (t < 26.0), 1] = 1.0
    m = compute_metrics(ds)["variants"]
    assert m["a"]["detection_time_s"] == pytest.approx([0.25, 0.5], abs=1e-9)
    assert m["a"]["false_alarms"] == [1, 1]
    assert m["a"]["false_alarms_total"] == 2
    assert m["b"]["detection_time_s"] == [None, None]
    assert m["b"]["false_alarms"] == [0, 2]


def detector_ds(variants=("a",), *, t_end=4.0):
    """dt = 1 ms, 2 joints, zero signals, encoder and force flags; sample k is t = k ms."""
    ds = make_ds(variants, dt=1e-3, t_end=t_end, detector=True)
    ds["force_fault_detected"] = (
        ("variant", "time"),
        np.zeros((len(variants), ds.sizes["time"])),
        {"units": "1", "long_name": "force fault detected"},
    )
    return ds


def test_detection_time_is_the_first_rising_edge_after_the_onset():
    ds = detector_ds(("a", "b"))
    f = ds["fault_encoder"].values
    flag = ds["fault_detected"].values
    f[:, 1000:, :] = 2.0 * DEG  # both joints: step fault from t = 1 s to the end
    flag[0, 1012:, 0] = 1.0  # a, joint 2: the flag rises 12 ms after the onset
    flag[0, 500:1500, 1] = 1.0  # a, joint 3: up from a false alarm at 0.5 s through the
    flag[0, 1800:, 1] = 1.0  # onset, down at 1.5 s, up again at 1.8 s: detected at 0.8 s
    flag[1, 500:, 0] = 1.0  # b, joint 2: up from 0.5 s to the end: never a detection
    m = compute_metrics(ds)["variants"]
    assert m["a"]["detection_time_s"] == pytest.approx([0.012, 0.8], abs=1e-9)
    assert m["a"]["false_alarms"] == [0, 1]
    assert m["a"]["missed_detections"] == [0, 0]
    assert m["b"]["detection_time_s"] == [None, None]
    assert m["b"]["false_alarms"] == [1, 0]
    assert m["b"]["missed_detections"] == [1, 1]  # the 3 s faults were never detected


def test_false_alarms_over_the_whole_run_encoders_and_force_sensor():
    ds = detector_ds()
    t = ds["time"].values
    f = ds["fault_encoder"].values
    flag = ds["fault_detected"].values
    f[0, 1000:2000, 0] = 1.0 * DEG  # joint 2: a fault from 1 s that ends at 2 s
    flag[0, 1100:2100, 0] = 1.0  # detected at 1.1 s, released at 2.1 s
    flag[0, 2500:2600, 0] = 1.0  # a rise after the fault ended: a false alarm
    flag[0, 3000:3001, 1] = 1.0  # joint 3 has no fault: a one-sample alarm counts
    ds["force_fault_detected"].values[0, (t >= 0.2) & (t < 0.3)] = 1.0  # no force fault
    ds["force_fault_detected"].values[0, t >= 3.5] = 1.0
    m = compute_metrics(ds)["variants"]["a"]
    assert m["detection_time_s"] == pytest.approx([0.1, None], abs=1e-9)
    assert m["false_alarms"] == [1, 1]
    assert m["force_false_alarms"] == 2
    assert m["force_detection_time_s"] is None
    assert m["false_alarms_total"] == 4
    assert m["missed_detections_total"] == 0


def test_force_sensor_detection_and_false_alarm_after_the_fault():
    ds = detector_ds()
    t = ds["time"].values
    ds["fault_force"].values[0, 1000:3000, 2] = -5.0  # 2 s force fault along z
    ff = ds["force_fault_detected"].values[0]
    ff[(t >= 1.05) & (t < 3.0)] = 1.0  # detected 50 ms after the onset
    ff[t >= 3.2] = 1.0  # raised again after the fault ended
    m = compute_metrics(ds)["variants"]["a"]
    assert m["force_detection_time_s"] == pytest.approx(0.05, abs=1e-9)
    assert m["force_false_alarms"] == 1
    assert m["force_missed_detections"] == 0


def test_missed_detection_needs_a_fault_of_at_least_one_second():
    ds = detector_ds(("a", "b", "c"))
    f = ds["fault_encoder"].values
    f[:, 1000:3000, 0] = 1.0 * DEG  # joint 2: a 2 s fault
    f[:, 1000:1500, 1] = 1.0 * DEG  # joint 3: a 0.5 s fault
    ds["fault_force"].values[:, 500:2500, 2] = 3.0  # a 2 s force fault
    # a: nothing flagged -> the 2 s faults are missed, the 0.5 s one is not counted
    # b: flags rise during each fault -> nothing missed
    ds["fault_detected"].values[1, 1200:1300, :] = 1.0
    ds["force_fault_detected"].values[1, 600:700] = 1.0
    # c: flags up from before the onset to the end (false alarms, not detections)
    ds["fault_detected"].values[2, 100:, :] = 1.0
    ds["force_fault_detected"].values[2, 100:] = 1.0
    m = compute_metrics(ds)["variants"]
    assert m["a"]["missed_detections"] == [1, 0]
    assert m["a"]["force_missed_detections"] == 1
    assert m["a"]["missed_detections_total"] == 2
    assert m["b"]["missed_detections"] == [0, 0]
    assert m["b"]["force_missed_detections"] == 0
    assert m["b"]["detection_time_s"] == pytest.approx([0.2, 0.2], abs=1e-9)
    assert m["b"]["force_detection_time_s"] == pytest.approx(0.1, abs=1e-9)
    assert m["c"]["missed_detections"] == [1, 0]
    assert m["c"]["force_missed_detections"] == 1
    assert m["c"]["false_alarms"] == [1, 1]
    assert m["c"]["force_false_alarms"] == 1


def test_missed_detection_of_an_intermittent_fault():
    """Episodes: 1-2 s and 2.5-3.5 s. A flag that rose in the first and stays up through the
    second detects both; a flag that rises only in the first misses the second."""
    ds = detector_ds(("latched", "released"))
    f = ds["fault_encoder"].values
    f[:, 1000:2000, 0] = 1.0 * DEG
    f[:, 2500:3500, 0] = 1.0 * DEG
    ds["fault_detected"].values[0, 1100:, 0] = 1.0
    ds["fault_detected"].values[1, 1100:2000, 0] = 1.0
    m = compute_metrics(ds)["variants"]
    assert m["latched"]["missed_detections"] == [0, 0]
    assert m["latched"]["false_alarms"] == [0, 0]
    assert m["released"]["missed_detections"] == [1, 0]


# --------------------------------------------------------------------------- force metrics


def fill_case2(ds: xr.Dataset) -> None:
    """Case-2-like signals: F_d (43) along z, force fault (44) while in contact."""
    t = ds["time"].values
    fd = np.select([t < 4.5, t < 9, t < 13, t < 17], [0.0, 30.0, 0.0, 15.0], 0.0)
    ff = np.select([t < 6, t < 12, t < 17], [0.0, -10.0, -6.0], 0.0)
    ds["force_desired"].values[:, :, 2] = fd
    ds["force"].values[:, :, 2] = fd
    ds["force_est"].values[:, :, 2] = fd
    ds["fault_force"].values[:, :, 2] = ff
    ds["fault_force_est"].values[:, :, 2] = ff
    ds["force_measured"].values[:, :, 2] = fd + ff
    ds["force_measured_est"].values[:, :, 2] = fd + ff
    s = np.clip(t / 20.0, 0, 1)
    xd = 0.2 + 0.4 * (3 * s**2 - 2 * s**3)
    zd = 0.5 - 0.3 * (3 * s**2 - 2 * s**3)
    ds["ee_desired"].values[:, :, 0] = xd
    ds["ee_desired"].values[:, :, 2] = zd
    ds["ee_reference"].values[:] = ds["ee_desired"].values
    ds["ee_position"].values[:, :, 0] = xd
    # in contact with a wall at z = 0.4 m of stiffness 5000 N/m, free above it
    ds["ee_position"].values[:, :, 2] = np.where(fd > 0, 0.4 - fd / 5000.0, np.maximum(zd, 0.41))


def test_force_tracking_and_force_fault_estimation():
    ds = make_ds(("a", "b"), mode="task")
    fill_case2(ds)
    t = ds["time"].values
    fd = ds["force_desired"].values[0, :, 2]
    # real - desired: 5 N in the 0.5 s after each F_d change (left out), 1 N in the 30 N
    # phase, -0.5 N in the 15 N phase, 3 N out of contact (left out: F_d = 0)
    e = np.select(
        [t < 4.5, t < 5.0, t < 9.0, t < 13.0, t < 13.5, t < 17.0], [3, 5, 1, 3, 5, -0.5], 3.0
    )
    ds["force"].values[0, :, 2] = fd + e
    # a small x-axis desired force with a big error: not the normal axis, so ignored
    ds["force_desired"].values[0, :, 0] = 1.0
    ds["force"].values[0, :, 0] = 100.0
    # fault estimate: +0.3 N while the fault is -10 N, -0.4 N while it is -6 N, and a
    # spurious 4 N where the true fault is zero (counted too)
    ff = ds["fault_force"].values[0, :, 2]
    ds["fault_force_est"].values[0, :, 2] = ff + np.select([ff == -10, ff == -6], [0.3, -0.4], 4.0)

    out = compute_metrics(ds)
    assert out["force_axis"] == "z"
    m = out["variants"]["a"]
    assert m["force_rmse_N"] == pytest.approx(
        rms_of_pieces(t, [(5.0, 9.0, 1.0), (13.5, 17.0, -0.5)]), abs=1e-9
    )
    assert m["force_fault_estimate_rmse_N"] == pytest.approx(
        rms_of_pieces(t, [(0, 6, 4.0), (6, 12, 0.3), (12, 17, -0.4), (17, np.inf, 4.0)]),
        abs=1e-9,
    )
    assert m["force_fault_estimate_max_error_N"] == pytest.approx(4.0, abs=1e-9)
    # the extra key keeps the error while the fault is active only
    assert m["force_fault_estimate_rmse_while_active_N"] == pytest.approx(
        rms_of_pieces(t, [(6, 12, 0.3), (12, 17, -0.4)]), abs=1e-9
    )
    assert m["force_fault_onset_s"] == 6.0
    assert out["variants"]["b"]["force_rmse_N"] == pytest.approx(0.0, abs=1e-12)
    # no encoder faults in this run
    assert m["fault_estimate_rmse_deg"] is None
    assert m["joint_rmse_after_fault_deg"] is None


def test_no_force_fault_gives_null():
    ds = make_ds(("a",), mode="task")
    fill_case2(ds)
    ds["fault_force"].values[:] = 0.0
    m = compute_metrics(ds)["variants"]["a"]
    assert m["force_fault_estimate_rmse_N"] is None
    assert m["force_rmse_N"] == pytest.approx(0.0, abs=1e-12)


def test_top_level_contract_and_table():
    ds = make_ds()
    fill_case1(ds)
    out = compute_metrics(ds)
    assert set(out) >= {"scenario", "status", "dt", "t_end", "wall_time_s", "steps", "variants"}
    assert out["scenario"] == "synthetic"
    assert out["status"] == "ok"
    assert out["dt"] == 1e-5 and out["t_end"] == 30.0
    assert out["steps"] == 3_000_000 and isinstance(out["steps"], int)
    assert out["wall_time_s"] == pytest.approx(0.5 + 1.5 + 2.5, abs=1e-12)
    contract = {
        "status",
        "joint_rmse_deg",
        "joint_rmse_after_fault_deg",
        "fault_estimate_rmse_deg",
        "force_rmse_N",
        "force_fault_estimate_rmse_N",
    }
    for m in out["variants"].values():
        assert set(m) >= contract
    json.loads(json.dumps(out, allow_nan=False))

    table = summary_table(out)
    lines = table.splitlines()
    assert len(lines) == 1 + 2 + 3  # title, header, rule, one row per variant
    for v in ("no_ftc", "ftc_paper", "ftc_best"):
        assert any(line.startswith(v) for line in lines)
    assert "0 / 0" in table and "2.50" in table


# ---------------------------------------------------------------------------------- plots


def png_size(path):
    """(width, height) in pixels from a PNG file's IHDR chunk."""
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", head[16:24])


def check_written(ds, tmp_path, expected):
    assert figure_names(ds) == expected
    figs = make_figures(ds)
    sizes = {k: tuple(round(x * DPI) for x in f.get_size_inches()) for k, f in figs.items()}
    for name, fig in figs.items():
        for ax in fig.axes:
            if ax.lines:
                y = ax.get_ylabel()
                assert "[" in y and y.endswith("]"), (name, y)
        assert fig.get_suptitle().startswith("synthetic"), name
        assert any(ax.get_legend() is not None for ax in fig.axes), name
        bottom = [ax for ax in fig.axes if ax.get_xlabel()]
        assert bottom and all("[" in ax.get_xlabel() for ax in bottom), name
    paths = save_figures(ds, tmp_path / "figures")
    assert [p.name for p in paths] == expected
    assert sorted(p.name for p in (tmp_path / "figures").iterdir()) == sorted(expected)
    for p in paths:
        assert p.stat().st_size > 10_000, p.name
        w, h = png_size(p)
        assert (w, h) == pytest.approx(sizes[p.name], abs=1), p.name
        assert 600 <= w <= 4000 and 400 <= h <= 4000, p.name


def test_save_figures_joint_mode(tmp_path):
    status = {
        "no_ftc": {"status": "ok", "message": "", "time": None},
        "ftc_paper": {"status": "diverged", "message": "x", "time": 25.0},
        "ftc_best": {"status": "ok", "message": "", "time": None},
    }
    ds = make_ds(tuple(status), status=status, detector=True)
    fill_case1(ds)
    t = ds["time"].values
    ds["fault_detected"].values[:, t >= 10.2, 0] = 1.0
    for name in ds.data_vars:
        ds[name].values[1, t >= 25.0] = np.nan
    expected = [f"fig4_5_tracking_{v}.png" for v in status] + ["fig6_faults.png", "actuators.png"]
    check_written(ds, tmp_path, expected)


def test_save_figures_task_mode(tmp_path):
    ds = make_ds(("no_ftc", "ftc_best"), mode="task")
    fill_case2(ds)
    expected = [
        "fig7_8_force_no_ftc.png",
        "fig7_8_force_ftc_best.png",
        "fig9_force_fault.png",
        "fig10_path.png",
        "actuators.png",
    ]
    check_written(ds, tmp_path, expected)


def test_wall_is_recovered_from_contact():
    from hydroftc.plots import wall_offset

    ds = make_ds(("a",), mode="task")
    fill_case2(ds)
    assert wall_offset(ds) == pytest.approx(0.4, abs=1e-9)
    ds.attrs["wall_offset"] = 0.35
    assert wall_offset(ds) == 0.35


# --------------------------------------------------------------------------------- oracle


def _dataset_without_running(sc):
    """The runner's Dataset for ``sc`` with empty (NaN) signals: no kernel is run."""
    from hydroftc.engine.runner import build_setup, to_dataset

    setup = build_setup(sc, t_end=0.01)
    empty = {"out": np.full((1, setup.width), np.nan), "rows": 0, "status": "ok",
             "message": "completed", "time": None, "wall_time_s": 0.0}
    return setup, to_dataset(setup, {k: dict(empty) for k in setup.inputs})


def test_is_oracle_rule():
    from hydroftc.scenario import Observer, Variant, is_oracle

    true_ob, meas_ob = Observer(model_state="true"), Observer()
    assert Observer().model_state == "measured"  # the default reads no true state
    assert is_oracle(Variant(estimator="paper_eso"), true_ob)
    assert is_oracle(Variant(estimator="paper_eso", feedback="estimated"), true_ob)
    assert is_oracle(Variant(estimator="paper_eso", model_state="true"), meas_ob)
    assert not is_oracle(Variant(estimator="paper_eso"), meas_ob)
    assert not is_oracle(Variant(estimator="paper_eso", model_state="estimated"), true_ob)
    assert not is_oracle(Variant(estimator="paper_eso", model_state="measured"), true_ob)
    # the other estimators do not evaluate the ESO's encoder part: model_state reads nothing
    for est in ("jump_hold", "gravity_ekf", "passthrough"):
        assert not is_oracle(Variant(estimator=est, model_state="true"), true_ob), est


def test_paper_eso_at_the_true_state_is_labelled_oracle_everywhere():
    from hydroftc.scenario import load_scenario

    sc = load_scenario("case1").replace(variants={
        "mine": {"estimator": "paper_eso", "feedback": "estimated", "model_state": "true"},
        "ours": {"estimator": "jump_hold", "feedback": "estimated", "model_state": "true"},
    }, **{"observer.model_state": "measured"})
    _, ds = _dataset_without_running(sc)
    assert json.loads(ds.attrs["variant_oracle"]) == {"mine": True, "ours": False}
    out = compute_metrics(ds)
    assert out["variants"]["mine"]["oracle"] is True
    assert out["variants"]["ours"]["oracle"] is False
    json.dumps(out, allow_nan=False)
    table = summary_table(out)
    rows = {line.split()[0]: line for line in table.splitlines()[3:5]}
    assert "[oracle]" in rows["mine"] and "[oracle]" not in rows["ours"]
    assert "[oracle]: reads the plant's true state" in table


def test_scenario_without_model_state_is_not_an_oracle():
    from hydroftc.engine import kernel as K
    from hydroftc.estimation.eso import MODEL_STATES
    from hydroftc.scenario import is_oracle, load_scenario, parse_scenario

    data = load_scenario("case1").model_dump(by_alias=True)
    del data["observer"]["model_state"]  # a user's scenario that does not choose
    data["variants"] = {"mine": {"estimator": "paper_eso", "feedback": "estimated"}}
    sc = parse_scenario(data)
    assert not is_oracle(sc.variants["mine"], sc.observer)
    setup, ds = _dataset_without_running(sc)
    assert setup.estimator_params("mine").model_state[0] == MODEL_STATES["measured"]
    assert setup.inputs["mine"].config[K.C_ORACLE] == 0
    assert json.loads(ds.attrs["variant_oracle"]) == {"mine": False}
    out = compute_metrics(ds)
    assert out["variants"]["mine"]["oracle"] is False
    assert "[oracle]" not in summary_table(out)


def test_bundled_paper_variants_keep_the_true_state():
    """case1 / case2 reproduce the paper: its ESO at the true state, explicitly, so oracle;
    the no-FTC baseline runs no estimator (measured signals only), so it is no oracle."""
    from hydroftc.scenario import is_oracle, load_scenario, resolved_model_state

    for name in ("case1", "case2"):
        sc = load_scenario(name)
        assert resolved_model_state(sc.variants["ftc_paper"], sc.observer) == "true", name
        assert is_oracle(sc.variants["ftc_paper"], sc.observer), name
        assert sc.variants["no_ftc"].estimator == "passthrough", name
        for v in ("no_ftc", "ftc_best"):
            assert not is_oracle(sc.variants[v], sc.observer), (name, v)


def test_figure_titles_mark_oracle_variants():
    from hydroftc.plots import fig_encoder_faults, fig_tracking

    ds = make_ds(("no_ftc", "ftc_paper", "ftc_best"))
    fill_case1(ds)
    ds.attrs["variant_oracle"] = json.dumps({"no_ftc": False, "ftc_paper": True, "ftc_best": False})
    assert "FTC PAPER [oracle]" in fig_tracking(ds, "ftc_paper").get_suptitle()
    assert "[oracle]" not in fig_tracking(ds, "ftc_best").get_suptitle()
    titles = [ax.get_title() for ax in fig_encoder_faults(ds).axes]
    assert "FTC PAPER [oracle]" in titles and "FTC BEST" in titles

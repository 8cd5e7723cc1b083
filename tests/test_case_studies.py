"""The paper's case studies on shortened horizons, and the command line contract."""

import json
import subprocess
import sys

import numpy as np
import pytest
import xarray as xr

from hydroftc import load_scenario, simulate
from hydroftc.analysis.metrics import compute_metrics


@pytest.fixture(scope="module")
def case1_ftc():
    return simulate("case1", t_end=23.0)


def test_case1_no_ftc_real_angle_off_by_the_fault(case1_ftc):
    """Fig. 4: after the 10 deg joint-2 fault the controller tracks the faulty reading,
    so the real angle is off the desired by the fault (mean error 12-14 s: 10 +- 1 deg).
    (The run of all variants serves: a run up to 14 s gives the same samples.)"""
    d = case1_ftc.sel(variant="no_ftc", joint="joint2")
    e = np.rad2deg(d.q - d.q_desired).where((d.time >= 12.0) & (d.time <= 14.0))
    assert abs(abs(float(e.mean())) - 10.0) < 1.0


def test_case1_ftc_best_reaches_the_paper_claim(case1_ftc):
    """Figs. 5-6 with hydroftc's estimator: tracking RMS after each onset + 1 s < 0.5 deg,
    encoder-fault estimate RMS < 0.5 deg and within 0.5 deg from onset + 1 s on."""
    m = compute_metrics(case1_ftc)["variants"]["ftc_best"]
    assert m["status"] == "ok"
    assert max(m["joint_rmse_after_own_fault_deg"]) < 0.5, m
    assert max(m["fault_estimate_rmse_deg"]) < 0.5, m
    assert max(m["fault_estimate_max_error_after_onset_deg"]) < 0.5, m


def test_case1_ftc_paper_reports_what_the_paper_eso_does(case1_ftc):
    """The paper's ESO (true-state model) loses the fault estimate: its slow mode (~20 s)
    drifts the estimate back toward zero, so 2 s after the joint-2 onset it has already
    lost a measurable part, and tracking after the onset is worse than with ftc_best."""
    ds = case1_ftc
    est = ds.fault_encoder_est.sel(variant="ftc_paper", joint="joint2")
    early = float(est.sel(time=10.2, method="nearest"))
    later = float(est.sel(time=19.0, method="nearest"))
    assert np.deg2rad(9.0) < early  # the fast modes catch the step ...
    assert later < early - np.deg2rad(2.0)  # ... and the slow mode gives it back
    m = compute_metrics(ds)["variants"]
    assert m["ftc_paper"]["joint_rmse_after_own_fault_deg"][0] > \
        m["ftc_best"]["joint_rmse_after_own_fault_deg"][0]


@pytest.fixture(scope="module")
def case2_run():
    return simulate("case2", t_end=18.0)


def test_case2_no_ftc_force_exceeds_desired_by_the_fault(case2_run):
    """Fig. 7: the controller regulates the measured force, so the real force exceeds the
    desired by the fault size (10 N) while the -10 N fault is fully active (7-9 s)."""
    d = case2_run.sel(variant="no_ftc", axis="z")
    w = (d.time >= 7.0) & (d.time < 9.0)
    excess = float((d.force - d.force_desired).where(w).mean())
    assert abs(excess - 10.0) < 1.0, excess


def _phase_metrics(ds, variant, t0, t1):
    d = ds.sel(variant=variant, axis="z")
    w = (d.time >= t0) & (d.time < t1)
    f_rms = float(np.sqrt(((d.force - d.force_desired).where(w) ** 2).mean()))
    e_rms = float(np.sqrt(((d.fault_force_est - d.fault_force).where(w) ** 2).mean()))
    return f_rms, e_rms


def test_case2_ftc_paper_first_force_phase(case2_run):
    """Figs. 8-9, first force phase (30 N, 5-9 s, fault -10 N from 6 s): the paper's ESO
    tracks the real force within 1.5 N RMS and estimates the fault within 0.5 N RMS."""
    f_rms, e_rms = _phase_metrics(case2_run, "ftc_paper", 5.0, 9.0)
    assert f_rms < 1.5 and e_rms < 0.5, (f_rms, e_rms)


def test_case2_ftc_paper_second_phase_oscillates_at_the_analysed_contact_mode(case2_run):
    """The analysis finds a lightly damped contact mode of the paper's ESO (A1 in contact,
    ~45 rad/s, decay ~0.06 1/s). In the second force phase (15 N, 13.5-17 s) the real force
    of ftc_paper oscillates at that frequency (within 10 %) and misses the 1.5 N claim."""
    from hydroftc.analysis import analyze
    from hydroftc.analysis.scenario_inputs import analysis_inputs

    ds = case2_run
    f_rms, _ = _phase_metrics(ds, "ftc_paper", 13.5, 17.0)
    assert f_rms > 1.5
    d = ds.sel(variant="ftc_paper", axis="z")
    w = (d.time >= 13.5) & (d.time < 17.0)
    sig = (d.force - d.force.where(w).mean()).where(w, drop=True).values
    dt = float(d.time[1] - d.time[0])
    spec = np.abs(np.fft.rfft(sig * np.hanning(len(sig))))
    freqs = np.fft.rfftfreq(len(sig), dt) * 2 * np.pi
    omega_sim = freqs[1 + np.argmax(spec[1:])]
    sc = load_scenario("case2")
    arm, _, gains, kw = analysis_inputs(sc)
    q_mid = ds.q.sel(variant="ftc_paper").sel(time=15.0, method="nearest").values
    rep = analyze(arm, q_mid[None, :], gains, **kw)
    eig = np.array(rep["eso"]["contact"]["eigenvalues"])
    omega_lin = np.max(np.abs(eig[np.abs(eig[:, 0]) < 1.0, 1]))
    assert abs(omega_sim - omega_lin) < 0.1 * omega_lin, (omega_sim, omega_lin)


def test_case2_ftc_best_meets_the_claim_over_both_phases(case2_run):
    """hydroftc's estimator: force RMS < 1.5 N and force-fault estimate RMS < 0.5 N over
    both force phases, at least as good as the paper's ESO."""
    m = compute_metrics(case2_run)["variants"]
    assert m["ftc_best"]["force_rmse_N"] < 1.5, m["ftc_best"]
    assert m["ftc_best"]["force_fault_estimate_rmse_N"] < 0.5, m["ftc_best"]
    assert m["ftc_best"]["force_rmse_N"] <= m["ftc_paper"]["force_rmse_N"]
    assert m["ftc_best"]["force_fault_estimate_rmse_N"] <= \
        m["ftc_paper"]["force_fault_estimate_rmse_N"]


def _cli(*args, cwd=None):
    """The command line in a new interpreter (the smoke test of `python -m hydroftc.cli`)."""
    return subprocess.run([sys.executable, "-m", "hydroftc.cli", *args], capture_output=True,
                          text=True, cwd=cwd)


def _cli_in_process(*args):
    """The command line in this process (no interpreter start and imports per call)."""
    from typer.testing import CliRunner

    from hydroftc.cli import app

    return CliRunner().invoke(app, [str(a) for a in args], catch_exceptions=False)


def test_cli_run_writes_files_that_open(tmp_path):
    out = tmp_path / "c1"
    r = _cli("run", "case1", "--t-end", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    ds = xr.open_dataset(out / "results.nc", engine="h5netcdf")
    assert set(ds.variant.values) == {"no_ftc", "ftc_paper", "ftc_best"}
    assert ds.q.attrs["units"] == "rad"
    metrics = json.loads((out / "metrics.json").read_text())
    for key in ("scenario", "status", "dt", "t_end", "wall_time_s", "steps", "variants"):
        assert key in metrics
    assert (out / "figures").is_dir() and any((out / "figures").glob("*.png"))
    # the resolved scenario is re-runnable
    assert load_scenario(out / "scenario.toml").name == "case1"


@pytest.mark.parametrize(
    "patch,field",
    [
        ("[time]\nt_end = 30.0\ndt = 1e-5\nbogus = 1\n", "time.bogus"),
        ("[environment]\nstiffness_N_per_m = -5.0\n", "environment.stiffness_N_per_m"),
        ("[time]\nt_end = 1e-6\ndt = 1e-5\n", "time"),
    ],
)
def test_cli_invalid_scenario_exits_2_naming_the_field(tmp_path, patch, field):
    base = (load_scenario("case1").model_dump(by_alias=True, exclude_none=True))
    import tomli_w

    base.pop("time")
    base.pop("environment")
    text = tomli_w.dumps(base) + "\n" + patch
    p = tmp_path / "bad.toml"
    p.write_text(text)
    r = _cli_in_process("run", str(p), "--no-plots", "--out", str(tmp_path / "o"))
    assert r.exit_code == 2, (r.stdout, r.stderr)
    assert field in r.stderr
    assert "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_cli_fault_on_missing_joint_exits_2(tmp_path):
    import tomli_w

    data = load_scenario("case1").model_dump(by_alias=True, exclude_none=True)
    data["faults"][0]["channel"] = 5
    p = tmp_path / "bad.toml"
    p.write_text(tomli_w.dumps(data))
    r = _cli_in_process("run", str(p), "--no-plots")
    assert r.exit_code == 2
    assert "faults.0.channel" in r.stderr

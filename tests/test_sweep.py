"""Sweeps: spec expansion, validation naming the axis, resume after SIGKILL, local pool vs
Dask LocalCluster, statistics with known answers."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from hydroftc.cli import app
from hydroftc.sweeps import (
    binomial_ci,
    bootstrap_ci,
    compare_tables,
    expand,
    group_stats,
    parse_spec,
    point_hash,
)
from hydroftc.sweeps import sweep as run_sweep

SRC = str(Path(__file__).resolve().parent.parent / "src")


def _write(tmp_path, text, name="spec.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_grid_expands_to_the_product_last_axis_fastest():
    spec = parse_spec({"base": "case1", "axes": {
        "model_mismatch.mass_scale": [0.9, 1.0, 1.1], "noise.seed": {"range": [3, 5]}}})
    pts = expand(spec)
    assert len(pts) == 6
    assert [p.values for p in pts[:3]] == [
        {"model_mismatch.mass_scale": 0.9, "noise.seed": 3},
        {"model_mismatch.mass_scale": 0.9, "noise.seed": 4},
        {"model_mismatch.mass_scale": 1.0, "noise.seed": 3}]
    assert [p.scenario.model_mismatch.mass_scale for p in pts] == [0.9, 0.9, 1.0, 1.0, 1.1, 1.1]
    assert [p.scenario.noise.seed for p in pts] == [3, 4] * 3
    assert len({p.hash for p in pts}) == 6


def test_nested_toml_tables_are_dot_paths_and_linspace(tmp_path):
    from hydroftc.sweeps import load_spec

    spec, _ = load_spec(_write(tmp_path, """
base = "case1"
variants = ["no_ftc"]
[set]
time.t_end = 2.0
[axes]
faults.0.onset_s = {linspace = [0.5, 1.5, 3]}
"""))
    pts = expand(spec)
    assert [p.values["faults.0.onset_s"] for p in pts] == [0.5, 1.0, 1.5]
    assert [p.scenario.faults[0].onset_s for p in pts] == [0.5, 1.0, 1.5]
    assert all(p.scenario.time.t_end == 2.0 and list(p.scenario.variants) == ["no_ftc"]
               for p in pts)


def test_random_spec_is_seeded_and_draws_in_range():
    d = {"base": "case1", "mode": "random", "samples": 7, "seed": 11, "axes": {
        "faults.0.magnitude": {"uniform": [1, 10]}, "noise.seed": {"range": [0, 100]},
        "model_mismatch.mass_scale": [0.9, 1.1]}}
    a = expand(parse_spec(d))
    b = expand(parse_spec(d))
    c = expand(parse_spec({**d, "seed": 12}))
    assert len(a) == 7
    assert [p.values for p in a] == [p.values for p in b]
    assert [p.values for p in a] != [p.values for p in c]
    mags = [p.values["faults.0.magnitude"] for p in a]
    assert all(1 <= m < 10 for m in mags) and len(set(mags)) == 7
    assert all(isinstance(p.values["noise.seed"], int) and 0 <= p.values["noise.seed"] < 100
               for p in a)
    assert {p.values["model_mismatch.mass_scale"] for p in a} <= {0.9, 1.1}
    assert [p.scenario.faults[0].magnitude for p in a] == mags


def test_list_mode_points():
    spec = parse_spec({"base": "case1", "mode": "list", "points": [
        {"noise.seed": 5}, {"noise.seed": 6, "model_mismatch.leakage_scale": 2.0}]})
    pts = expand(spec)
    assert [p.scenario.noise.seed for p in pts] == [5, 6]
    assert [p.scenario.model_mismatch.leakage_scale for p in pts] == [1.0, 2.0]


def test_hash_is_the_resolved_scenario_and_the_version(monkeypatch):
    import hydroftc

    spec = parse_spec({"base": "case1", "axes": {"noise.seed": [1, 1, 2]}})
    p = expand(spec)
    assert p[0].hash == p[1].hash != p[2].hash
    h = point_hash(p[0].scenario)
    monkeypatch.setattr(hydroftc, "__version__", "9.9.9")
    assert point_hash(p[0].scenario) != h


@pytest.mark.parametrize("axes,needle", [
    ('"model_mismatch.mas_scale" = [1.0]', "axes.model_mismatch.mas_scale"),
    ('"model_mismatch.mass_scale" = [1.0, -2.0]', "axes.model_mismatch.mass_scale"),
    ('"faults.5.magnitude" = [1.0]', "axes.faults.5.magnitude"),
    ('"faults.0.magnitude" = {uniform = [1, 10]}', "axes.faults.0.magnitude.uniform"),
    ('"noise.seed" = {range = [5, 5]}', "axes.noise.seed.range"),
    ('"faults.0.channel" = [0, 9]', "axes.faults.0.channel"),
])
def test_invalid_axis_exits_2_naming_it(tmp_path, axes, needle):
    spec = _write(tmp_path, f'base = "case1"\n[axes]\n{axes}\n')
    r = CliRunner().invoke(app, ["sweep", str(spec), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2, r.output
    assert needle in r.output, r.output
    assert not (tmp_path / "o" / "points").exists()  # nothing ran


def test_unknown_variant_exits_2(tmp_path):
    spec = _write(tmp_path, 'base = "case1"\nvariants = ["nope"]\n')
    r = CliRunner().invoke(app, ["sweep", str(spec), "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "variants" in r.output


# ---- statistics with known answers --------------------------------------------------------


def test_wilson_interval_known_values():
    lo, hi = binomial_ci(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.27753, abs=1e-5)
    lo, hi = binomial_ci(5, 10)
    assert (lo, hi) == pytest.approx((0.23659, 0.76341), abs=1e-5)
    assert np.isnan(binomial_ci(0, 0)[0])


def test_bootstrap_interval_brackets_the_mean_and_is_seeded():
    x = np.random.default_rng(0).normal(3.0, 1.0, 200)
    lo, hi = bootstrap_ci(x)
    assert lo < x.mean() < hi
    assert hi - lo == pytest.approx(2 * 1.96 / np.sqrt(200), rel=0.2)
    assert bootstrap_ci(x) == (lo, hi)


def test_group_stats_on_a_hand_table():
    t = pd.DataFrame({"variant": ["a"] * 4 + ["b"] * 2, "status": ["ok", "diverged", "ok",
                                                                  "ok", "ok", "ok"],
                      "x": [1.0, np.nan, 3.0, 5.0, 2.0, 2.0],
                      "missed_detections_total": [0, None, 1, 0, 0, 0]})
    s = group_stats(t, ["variant"]).set_index(["variant", "metric"])
    assert s.loc[("a", "x"), "n"] == 3 and s.loc[("a", "x"), "mean"] == 3.0
    assert s.loc[("a", "x"), "std"] == pytest.approx(2.0)
    assert s.loc[("a", "x"), "p50"] == 3.0
    assert s.loc[("a", "diverged_rate"), "mean"] == 0.25
    assert s.loc[("a", "missed_detection_rate"), "mean"] == pytest.approx(1 / 3)
    assert s.loc[("b", "diverged_rate"), "mean"] == 0.0
    assert s.loc[("b", "x"), "std"] == 0.0


# ---- running: resume after SIGKILL, local pool vs Dask ------------------------------------

TINY = """
base = "case1"
variants = ["ftc_best"]
[set]
"time.t_end" = {t_end}
"noise.encoder_deg" = 0.01
"faults.0.onset_s" = 0.02
[axes]
"noise.seed" = {{range = [1, {stop}]}}
"""


@pytest.mark.parametrize("workers", [1, 2])  # 2: threads of one process, killed in flight
def test_sigkilled_sweep_resumes_to_the_uninterrupted_table(tmp_path, workers):
    spec = _write(tmp_path, TINY.format(t_end=0.3, stop=7))
    ref = run_sweep(spec, tmp_path / "ref", workers=1, log=lambda m: None)
    assert ref.ran == 6 and len(ref.table) == 6
    out = tmp_path / "killed"
    env = {**os.environ, "PYTHONPATH": SRC, "NUMBA_NUM_THREADS": "1"}
    err_log = tmp_path / "killed.stderr"
    with open(err_log, "wb") as err:
        proc = subprocess.Popen([sys.executable, "-m", "hydroftc.cli", "sweep", str(spec),
                                 "--out", str(out), "--workers", str(workers)], env=env,
                                start_new_session=True, stdout=subprocess.DEVNULL,
                                stderr=err)
    deadline = time.time() + 300
    try:
        while time.time() < deadline:
            n = len(list((out / "points").glob("*.json"))) if (out / "points").exists() else 0
            if n >= 2:
                break
            assert proc.poll() is None, ("the sweep ended before it could be killed: "
                                         + err_log.read_text()[-3000:])
            time.sleep(0.01)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    done = len(list((out / "points").glob("*.json")))
    assert 2 <= done < 6, done
    assert not (out / "runs.parquet").exists()
    msgs = []
    res = run_sweep(spec, out, workers=1, log=msgs.append)
    assert res.skipped == done and res.ran == 6 - done
    assert f"{done} already finished (skipped)" in msgs[0]
    assert compare_tables(res.table, ref.table)
    again = run_sweep(spec, out, workers=1, log=msgs.append)
    assert again.skipped == 6 and again.ran == 0
    assert compare_tables(pd.read_parquet(out / "runs.parquet"), ref.table)


def test_local_pool_and_dask_localcluster_give_the_same_table(tmp_path):
    import xarray as xr

    spec = _write(tmp_path, TINY.format(t_end=0.05, stop=3))
    pool = run_sweep(spec, tmp_path / "pool", workers=2, save_traces=True, log=lambda m: None)
    dsk = run_sweep(spec, tmp_path / "dask", dask="local", workers=2, save_traces=True,
                    log=lambda m: None)
    assert pool.ran == dsk.ran == 2
    assert list(pool.table["noise.seed"]) == [1, 2]
    assert pool.table["status"].tolist() == ["ok", "ok"]
    assert compare_tables(pool.table, dsk.table)
    assert compare_tables(pd.read_parquet(tmp_path / "pool" / "runs.parquet"),
                          pd.read_parquet(tmp_path / "dask" / "runs.parquet"))
    qm = []
    for p in pool.points:
        a = xr.open_dataset(tmp_path / "pool" / "traces" / f"{p.hash}.nc", engine="h5netcdf")
        b = xr.open_dataset(tmp_path / "dask" / "traces" / f"{p.hash}.nc", engine="h5netcdf")
        a.attrs.pop("wall_time_s")  # timing: the only thing that may differ
        b.attrs.pop("wall_time_s")
        xr.testing.assert_identical(a.load(), b.load())
        qm.append(a.q_measured.values)
    # the seeds differ, so the noisy runs differ: the comparison above can fail
    assert not np.array_equal(qm[0], qm[1])
    rec = json.loads(next((tmp_path / "pool" / "points").glob("*.json")).read_text())
    assert rec["status"] == "ok" and rec["metrics"]["variants"]["ftc_best"]["status"] == "ok"


def test_save_traces_writes_one_dataset_per_point(tmp_path):
    import xarray as xr

    spec = _write(tmp_path, TINY.format(t_end=0.05, stop=2))
    res = run_sweep(spec, tmp_path / "o", workers=1, save_traces=True, log=lambda m: None)
    files = list((tmp_path / "o" / "traces").glob("*.nc"))
    assert len(files) == 1 and files[0].stem == res.points[0].hash
    ds = xr.open_dataset(files[0], engine="h5netcdf")
    assert list(ds.variant.values) == ["ftc_best"] and ds.time.size > 10


def test_cli_sweep_runs_then_skips_finished_points(tmp_path):
    spec = _write(tmp_path, TINY.format(t_end=0.05, stop=2))
    out = tmp_path / "o"
    args = ["sweep", str(spec), "--out", str(out), "--workers", "1"]
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    assert "1 points: 0 skipped (already finished), 1 run" in r.output
    r = CliRunner().invoke(app, args)
    assert r.exit_code == 0, r.output
    assert "1 already finished (skipped)" in r.output
    assert "1 points: 1 skipped (already finished), 0 run" in r.output
    t = pd.read_parquet(out / "runs.parquet")
    assert list(t.columns[:3]) == ["point", "hash", "noise.seed"] and len(t) == 1
    assert (out / "stats.csv").read_text().startswith("variant,metric,n,mean")


def test_thread_executor_and_process_pool_give_the_same_table(tmp_path):
    spec = _write(tmp_path, TINY.format(t_end=0.05, stop=5))
    one = run_sweep(spec, tmp_path / "one", workers=1, log=lambda m: None)
    thr = run_sweep(spec, tmp_path / "thr", workers=2, log=lambda m: None)
    proc = run_sweep(spec, tmp_path / "proc", workers=2, pool="processes", log=lambda m: None)
    assert one.ran == thr.ran == proc.ran == 4
    for other in (thr, proc):
        assert compare_tables(one.table, other.table)
    assert (thr.table["point_wall_time_s"] > 0).all()
    with pytest.raises(Exception, match="pool"):
        run_sweep(spec, tmp_path / "x", pool="nope", log=lambda m: None)


# prange (kept for comparison; the sweep uses threads) compiles run_batch for the parallel
# target, 45 s of the default tier's cold compile (measured): the slow tier, like its
# Dataset-level check in test_batch.py
@pytest.mark.slow
def test_prange_executor_gives_the_same_table(tmp_path):
    spec = _write(tmp_path, TINY.format(t_end=0.05, stop=5))
    one = run_sweep(spec, tmp_path / "one", workers=1, log=lambda m: None)
    prg = run_sweep(spec, tmp_path / "prg", workers=2, method="prange", chunk=3,
                    log=lambda m: None)
    assert one.ran == prg.ran == 4
    assert compare_tables(one.table, prg.table)


def test_ctrl_c_in_a_run_stops_the_sweep_and_records_nothing(tmp_path, monkeypatch):
    from hydroftc.engine import kernel as K

    spec = _write(tmp_path, TINY.format(t_end=0.05, stop=3))
    real = K.run_kernel

    def interrupted(inp, buf, step0, step1, row0, loop=None):
        if step1 > step0:  # a chunk of the run (not the compile call): Ctrl-C arrives
            raise KeyboardInterrupt
        return real(inp, buf, step0, step1, row0, loop)

    monkeypatch.setattr(K, "run_kernel", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, tmp_path / "o", workers=1, log=lambda m: None)
    assert not list((tmp_path / "o" / "points").glob("*.json"))  # resume reruns it

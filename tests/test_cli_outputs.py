"""The command line a user expects (issue 14): one-line errors with exit 2, crash-safe
outputs with provenance and status, Ctrl-C keeps the rows (exit 130), progress, --version,
list with variants, analyze without contact for a free-motion case and with units."""

import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
import xarray as xr
from typer.testing import CliRunner

from hydroftc.cli import app
from hydroftc.scenario import load_scenario

runner = CliRunner()
SRC = str(Path(__file__).resolve().parents[1] / "src")


def _invoke(*args):
    return runner.invoke(app, [str(a) for a in args], catch_exceptions=False)


def _one_line_error(res, *needles):
    assert res.exit_code == 2, (res.exit_code, res.output)
    err = res.stderr.strip()
    assert err.startswith("error: ") and "\n" not in err, err
    assert "Traceback" not in res.output
    for n in needles:
        assert n in err, (n, err)


@pytest.fixture(scope="module")
def variant_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "case1"
    res = _invoke("run", "case1", "--t-end", "0.05", "--no-plots", "--variant", "ftc_best",
                  "--out", out)
    return res, out


def test_run_writes_status_provenance_and_warnings(variant_run):
    res, out = variant_run
    assert res.exit_code == 0, res.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "ok" and list(m["variants"]) == ["ftc_best"]
    # the bundled faults start at 10 s and 20 s: after t_end = 0.05 s, so they never act
    assert any(w.startswith("faults.0.onset_s") for w in m["warnings"]), m["warnings"]
    assert "warning: faults.0.onset_s" in res.stderr
    p = m["provenance"]
    from hydroftc._version import __version__

    assert p["hydroftc_version"] == __version__
    assert p["seeds"] == {"noise.seed": 1}
    cmd = p["command"].split()
    assert cmd[:3] == ["hydroftc", "run", "case1"]
    assert cmd[cmd.index("--t-end") + 1] == "0.05" and "--no-plots" in cmd
    assert p["libraries"]["numpy"] and p["python"] and p["platform"]
    assert "git_commit" in p
    assert tomllib.loads(p["scenario_toml"])["time"]["t_end"] == 0.05
    ds = xr.open_dataset(out / "results.nc", engine="h5netcdf")
    try:
        prov = json.loads(ds.attrs["provenance"])
        assert ds.attrs["run_status"] == "ok"
        assert prov["hydroftc_version"] == __version__
        resolved = tomllib.loads(prov["scenario_toml"])
        assert resolved["time"]["t_end"] == 0.05
    finally:
        ds.close()
    # no temporary files left behind, and normal permissions
    assert not [f for f in out.iterdir() if f.name.startswith(".")]
    mask = os.umask(0)
    os.umask(mask)
    assert (out / "metrics.json").stat().st_mode & 0o777 == 0o666 & ~mask


def test_variant_run_saves_that_variant_only_and_is_rerunnable(variant_run):
    _, out = variant_run
    saved = tomllib.loads((out / "scenario.toml").read_text())
    assert list(saved["variants"]) == ["ftc_best"]
    sc = load_scenario(out / "scenario.toml")
    assert sc.time.t_end == 0.05 and list(sc.variants) == ["ftc_best"]


def test_progress_goes_to_stderr_when_not_a_terminal_and_quiet_silences_it(variant_run,
                                                                           tmp_path):
    res, _ = variant_run
    assert "case1:ftc_best: 100 %" in res.stderr
    assert res.stderr.count("case1:ftc_best: 100 %") == 1
    q = _invoke("run", "case1", "--t-end", "0.05", "--no-plots", "--variant", "no_ftc",
                "--quiet", "--out", tmp_path / "q")
    assert q.exit_code == 0 and "%" not in q.stderr


def test_first_run_announces_the_compile(variant_run, monkeypatch, tmp_path):
    import hydroftc.outputs as outputs

    assert outputs.kernel_is_cached()  # variant_run has compiled (or loaded) the kernel
    monkeypatch.setattr(outputs, "kernel_is_cached", lambda: False)
    res = _invoke("run", "case1", "--t-end", "0.05", "--no-plots", "--variant", "no_ftc",
                  "--out", tmp_path / "c")
    assert "compiling the simulation kernel (first run only, about" in res.stderr


def _toml(path: Path, **changes) -> Path:
    import tomli_w

    sc = load_scenario("case1").replace(**changes) if changes else load_scenario("case1")
    data = sc.model_dump(by_alias=True, exclude_none=True)
    path.write_text(tomli_w.dumps(data))
    return path


def test_invalid_inputs_exit_2_with_one_line(tmp_path):
    _one_line_error(_invoke("run", tmp_path), "is a directory")
    _one_line_error(_invoke("analyze", tmp_path), "is a directory")
    b = tmp_path / "b.toml"
    b.write_bytes(bytes(range(256)))
    _one_line_error(_invoke("run", b), "scenario:")
    u = tmp_path / "u.toml"
    u.write_text(_toml(tmp_path / "x.toml").read_text(), encoding="utf-16")
    _one_line_error(_invoke("run", u), "UTF-16")
    f = tmp_path / "file"
    f.write_text("x")
    _one_line_error(_invoke("run", "case1", "--t-end", "0.05", "--out", f), "--out", "not a dir")
    _one_line_error(_invoke("run", "case1", "--t-end", "0.05", "--out", f / "sub"),
                    "--out", "cannot write")
    for t_end, size in (("1e9", "PiB"), ("1e4", "GiB")):
        res = _invoke("run", "case1", "--t-end", t_end)
        _one_line_error(res, "too large", size, "--max-output-gib")
    esc = tmp_path / "esc.toml"
    esc.write_text(_toml(tmp_path / "y.toml").read_text().replace(
        'name = "case1"', 'name = "../../../escaped"'))
    _one_line_error(_invoke("run", esc, "--t-end", "0.05"), "name: must be an identifier")
    _one_line_error(_invoke("run", "case1", "--variant", "nope"), "--variant")


def test_limits_are_configurable(tmp_path):
    res = _invoke("run", "case1", "--t-end", "0.05", "--max-output-gib", "1e-6",
                  "--out", tmp_path)
    _one_line_error(res, "too large", "1e-06 GiB")
    _one_line_error(_invoke("run", "case1", "--max-run-hours", "-1"), "--max-run-hours")


def test_a_label_matplotlib_cannot_parse_is_plotted_as_text(tmp_path):
    sc_path = _toml(tmp_path / "m.toml", variants={
        "odd": {"label": r"$\badcmd{x}$ 50% _under", "estimator": "passthrough"}})
    res = _invoke("run", sc_path, "--t-end", "0.05", "--out", tmp_path / "o")
    assert res.exit_code == 0, res.output
    assert len(list((tmp_path / "o" / "figures").glob("*.png"))) >= 2


def test_version_list_and_help():
    from hydroftc._version import __version__

    res = _invoke("--version")
    assert res.exit_code == 0 and res.stdout.strip() == f"hydroftc {__version__}"
    res = _invoke("list")
    line = next(x for x in res.stdout.splitlines() if x.startswith("case1\t"))
    assert "variants: no_ftc, ftc_paper, ftc_best" in line
    for args in (["--help"], ["run", "--help"]):
        h = " ".join(_invoke(*args).stdout.split())
        assert "2 invalid input" in h and "3 a run diverged" in h and "130 interrupted" in h


def test_analyze_free_motion_says_nothing_about_contact_and_json_has_units():
    text = _invoke("analyze", "case1").stdout
    assert "contact" not in text.lower() and "free" in text
    rep = json.loads(_invoke("analyze", "case1", "--json").stdout)
    assert "contact" not in json.dumps({k: v for k, v in rep.items() if k != "units"})
    units = rep["units"]
    assert units["q_deg"] == "deg" and units["eigenvalues"] == "1/s"
    assert "?" not in units.values(), units
    # the same unit as the text: the worst pose's angles in deg
    q = rep["eso"]["free"]["q_deg"]
    assert f"q = ({q[0]:.1f}, {q[1]:.1f}) deg" in text
    rep2 = json.loads(_invoke("analyze", "case2", "--json").stdout)
    assert "contact" in rep2["eso"] and "?" not in rep2["units"].values()


def test_ctrl_c_keeps_rows_marks_interrupted_and_exits_130(tmp_path):
    out = tmp_path / "int"
    env = {**os.environ, "PYTHONPATH": SRC, "NUMBA_NUM_THREADS": "1"}
    proc = subprocess.Popen(
        # 100 s: long enough that the first progress line (after 5 s) comes mid-run with
        # the engine kernel (~2 us/step: a 20 s run could finish before it)
        [sys.executable, "-m", "hydroftc.cli", "run", "case1", "--t-end", "100", "--no-plots",
         "--variant", "no_ftc", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        # Ctrl-C's default action in the child even when the suite runs in a shell's
        # background (which ignores SIGINT, and Python keeps an ignored SIGINT ignored)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    # wait for the first progress line: the kernel is running
    t0 = time.monotonic()
    line = ""
    while "%" not in line and time.monotonic() - t0 < 120:
        line = proc.stderr.readline()
        if not line and proc.poll() is not None:
            break
    assert "%" in line and "100 %" not in line, line
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, (stdout, stderr)
    assert "Traceback" not in stderr
    last = [x for x in stderr.splitlines() if x.strip()][-1]
    assert last.startswith("interrupted at t = "), stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "interrupted" and m["variants"]["no_ftc"]["status"] == "interrupted"
    t_int = m["interrupted"]["time_s"]
    assert 0 < t_int < 100
    ds = xr.open_dataset(out / "results.nc", engine="h5netcdf")
    try:
        assert ds.attrs["run_status"] == "interrupted"
        q = ds.q.sel(variant="no_ftc")
        kept = q.sel(time=slice(0, t_int))
        assert bool(kept.notnull().all()) and kept.sizes["time"] > 10
        assert bool(q.sel(time=slice(t_int + 0.01, None)).isnull().all())
    finally:
        ds.close()


def test_an_interrupted_write_leaves_no_file(tmp_path):
    from hydroftc.outputs import atomic_path, write_netcdf_atomic, write_text_atomic

    target = tmp_path / "results.nc"

    class Boom:
        def to_netcdf(self, path, engine):
            Path(path).write_bytes(b"\x89HDF\r\n\x1a\n partial")
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_netcdf_atomic(Boom(), target)
    assert list(tmp_path.iterdir()) == []
    write_text_atomic(tmp_path / "metrics.json", "old")
    with pytest.raises(KeyboardInterrupt), atomic_path(tmp_path / "metrics.json") as tmp:
        tmp.write_text('{"status": "ok"')
        raise KeyboardInterrupt
    assert (tmp_path / "metrics.json").read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["metrics.json"]


def test_simulate_api_stops_at_ctrl_c_and_keeps_the_rows(variant_run, monkeypatch):
    """Through the Python API: KeyboardInterrupt between kernel chunks ends the run; the
    variant that was running keeps its rows, marked interrupted; later variants are not run."""
    import numpy as np

    from hydroftc.engine import kernel as K
    from hydroftc.engine.runner import simulate

    real = K.run_kernel
    calls = {"n": 0}

    def interrupted_kernel(inp, buf, step0, step1, row0, loop=None):
        calls["n"] += 1
        if calls["n"] == 12:  # the compile call, then 10 chunks, then Ctrl-C
            raise KeyboardInterrupt
        return real(inp, buf, step0, step1, row0, loop)

    monkeypatch.setattr(K, "run_kernel", interrupted_kernel)
    ds = simulate("case1", t_end=0.05)
    st = json.loads(ds.attrs["status"])
    assert list(st) == ["no_ftc"] and st["no_ftc"]["status"] == "interrupted"
    t_int = st["no_ftc"]["time"]
    q = ds.q.sel(variant="no_ftc").values
    t = ds.time.values
    assert 0 < t_int < 0.05
    assert np.isfinite(q[t <= t_int + 1e-12]).all()
    assert np.isnan(q[t > t_int + 1e-9]).all()

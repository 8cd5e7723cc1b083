"""The HTML report (issue 14): self-contained, verdicts against the paper's claims, and
rendered for real in headless Chromium (Debian's package, driven by Playwright).

In CI (``CI=true``) a missing browser or Playwright is a failure, not a skip.
"""

import json
import os
import re
import shutil
from pathlib import Path

import pytest
import tomli_w
from typer.testing import CliRunner

from hydroftc.cli import app
from hydroftc.report import CLAIMS, verdicts
from hydroftc.scenario import load_scenario

CHROMIUM = os.environ.get("HYDROFTC_CHROMIUM") or shutil.which("chromium") or \
    shutil.which("chromium-browser")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def test_verdicts_against_the_claims():
    metrics = {"variants": {
        "no_ftc": {"status": "ok", "joint_rmse_after_fault_deg": [10.0, 10.0]},
        "ftc_a": {"status": "ok", "joint_rmse_after_fault_deg": [0.1, 0.7],
                  "fault_estimate_rmse_deg": [0.1, 0.2], "force_rmse_N": None},
        "ftc_b": {"status": "diverged", "joint_rmse_after_fault_deg": None}}}
    v = verdicts(metrics)
    assert v["no_ftc"]["joint_rmse_after_fault_deg"] == "baseline"
    assert v["ftc_a"]["joint_rmse_after_fault_deg"] == "not met"  # the worst joint counts
    assert v["ftc_a"]["fault_estimate_rmse_deg"] == "met"
    assert v["ftc_a"]["force_rmse_N"] == "n/a"
    assert v["ftc_b"]["joint_rmse_after_fault_deg"] == "not met"
    # the scenario's feedback decides what is fault tolerant, not the name
    sc = {"variants": {"no_ftc": {"feedback": "estimated"}}}
    assert verdicts(metrics, sc)["no_ftc"]["joint_rmse_after_fault_deg"] == "not met"
    assert {k for k, *_ in CLAIMS} <= set(v["ftc_a"])


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A 0.05 s case-1 run with a fault at 0.02 s, written with --report."""
    root = tmp_path_factory.mktemp("report")
    sc = load_scenario("case1").replace(**{
        "time.save_every": 10, "faults.0.onset_s": 0.02, "faults.0.magnitude": 2.0})
    path = root / "s.toml"
    path.write_text(tomli_w.dumps(sc.model_dump(by_alias=True, exclude_none=True)))
    res = CliRunner().invoke(app, ["run", str(path), "--t-end", "0.05", "--no-plots",
                                   "--report", "--quiet", "--out", str(root / "run")])
    assert res.exit_code == 0, res.output
    return root / "run"


@pytest.fixture(scope="module")
def sweep_dir(run_dir, tmp_path_factory):
    """A folder of runs (as a sweep or benchmark writes them), with distinct metrics."""
    root = tmp_path_factory.mktemp("sweep")
    for k, scale in enumerate((0.2, 3.0, 40.0)):
        d = root / f"point{k}"
        d.mkdir()
        m = json.loads((run_dir / "metrics.json").read_text())
        for v in m["variants"].values():
            v["joint_rmse_deg"] = [scale, 2 * scale]
            v["fault_estimate_rmse_deg"] = [scale / 2, scale]
        (d / "metrics.json").write_text(json.dumps(m))
    res = CliRunner().invoke(app, ["report", str(root)])
    assert res.exit_code == 0, res.output
    return root


def test_report_is_self_contained(run_dir):
    html = (run_dir / "report.html").read_text()
    assert "<script src" not in html
    assert not re.search(r"<(link|img|iframe)[^>]+(href|src)=[\"']?https?:", html)
    from plotly.offline import get_plotlyjs

    js = get_plotlyjs()
    assert js[:500] in html and js[-500:] in html  # plotly.js embedded whole
    assert "Plotly.newPlot" in html
    assert "Metrics and verdicts against the paper" in html
    assert "Provenance" in html and "hydroftc_version" in html
    assert "Scenario (resolved)" in html and "[controller]" in html
    # metrics.json is still written last, after report.html
    assert (run_dir / "metrics.json").stat().st_mtime_ns >= \
        (run_dir / "report.html").stat().st_mtime_ns


def test_report_of_a_folder_without_results_is_exit_2(tmp_path):
    res = CliRunner().invoke(app, ["report", str(tmp_path)])
    assert res.exit_code == 2 and "not a run, sweep or benchmark folder" in res.stderr
    (tmp_path / "results.nc").write_bytes(b"\x89HDF\r\n\x1a\n truncated")
    res = CliRunner().invoke(app, ["report", str(tmp_path)])
    assert res.exit_code == 2 and "no metrics.json (an unfinished run)" in res.stderr
    (tmp_path / "metrics.json").write_text("{}")
    res = CliRunner().invoke(app, ["report", str(tmp_path)])
    assert res.exit_code == 2 and "results.nc cannot be read" in res.stderr
    assert not (tmp_path / "report.html").exists()


def _browser():
    try:
        from playwright.sync_api import sync_playwright
    except ImportError as err:
        if os.environ.get("CI") == "true":
            pytest.fail(f"CI: playwright is not installed ({err})")
        pytest.skip("playwright is not installed")
    if CHROMIUM is None or not Path(CHROMIUM).exists():
        if os.environ.get("CI") == "true":
            pytest.fail("CI: no chromium executable (apt-get install -y chromium)")
        pytest.skip("no chromium executable")
    return sync_playwright


FIG_STATE = """() => Object.keys(FIGS).map(id => {
  const gd = document.getElementById(id);
  return {id, data: gd.data.length, expected: FIGS[id].data.length,
          rendered: gd.querySelectorAll('g.trace, g.hm').length,
          visible: gd.data.filter(t => t.visible !== false).length,
          metas: gd.data.map(t => t.meta)};
})"""


def _load(page, path: Path):
    errors = []
    page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(path.resolve().as_uri())
    page.wait_for_function("window.hydroftcReady === true", timeout=30000)
    return errors


@pytest.mark.browser
def test_report_renders_in_headless_chromium_and_toggles_variants(run_dir, sweep_dir):
    sync_playwright = _browser()
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        try:
            page = browser.new_page(viewport={"width": 1300, "height": 900})
            # offline: any request that is not the file itself fails the test
            requests = []
            page.on("request", lambda r: requests.append(r.url))
            errors = _load(page, run_dir / "report.html")
            assert errors == []
            assert all(u.startswith("file://") for u in requests), requests
            figs = page.evaluate(FIG_STATE)
            ids = {f["id"] for f in figs}
            assert {"joint-joint2", "joint-joint3", "fault-encoder-joint2",
                    "pressure-joint2", "valve-joint2"} <= ids, ids
            for f in figs:
                assert f["data"] == f["expected"] > 0, f
                assert f["rendered"] == f["data"], f  # every trace drew its SVG group
            # the joint figures have 4 lines (desired, measured, real, est.) x 3 variants
            joint = next(f for f in figs if f["id"] == "joint-joint2")
            assert joint["data"] == 12
            # toggle the variant no_ftc off: its traces vanish from every figure
            page.click("#toggles input[value='no_ftc']")
            off = page.evaluate(FIG_STATE)
            for before, after in zip(figs, off, strict=True):
                n_var = before["metas"].count("no_ftc")
                assert n_var > 0
                assert after["visible"] == before["visible"] - n_var, (before, after)
                assert after["rendered"] == before["rendered"] - n_var, (before, after)
            page.click("#toggles input[value='no_ftc']")
            back = page.evaluate(FIG_STATE)
            assert [f["rendered"] for f in back] == [f["rendered"] for f in figs]
            shot = os.environ.get("HYDROFTC_REPORT_SCREENSHOT")
            if shot:
                page.screenshot(path=shot)

            errors = _load(page, sweep_dir / "report.html")
            assert errors == []
            sweep = {f["id"]: f for f in page.evaluate(FIG_STATE)}
            assert sweep["scoreboard"]["rendered"] == 1
            # 3 runs x 3 variants in the heatmap
            rows = page.evaluate("document.getElementById('scoreboard').data[0].y.length")
            assert rows == 9
            dist = sweep["dist-joint_rmse_deg"]
            assert dist["data"] == dist["rendered"] == 3  # one box per variant class
        finally:
            browser.close()

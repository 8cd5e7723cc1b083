"""The sensor-fault benchmark: scores on hand-made traces with known answers, the catalogue
(deterministic for a seed, every class), and a tiny end-to-end bench run."""

import json
import math

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from typer.testing import CliRunner

from hydroftc.analysis.metrics import compute_metrics
from hydroftc.bench import CLASSES, bench_spec, catalogue, score_runs, scoreboard
from hydroftc.cli import app
from hydroftc.sweeps import expand, flatten_metrics

DEG = math.pi / 180.0
JOINTS = ("joint2", "joint3")


def hand_ds(t_end=4.0, dt=1e-3):
    """Two joints, force sensor; all zero; sample k is t = k ms."""
    n = round(t_end / dt) + 1
    t = np.arange(n) * dt
    z = np.zeros((1, n, 2))
    za = np.zeros((1, n, 3))
    data = {k: (("variant", "time", "joint"), z.copy(), {"units": "rad"})
            for k in ("q", "q_desired", "fault_encoder", "fault_encoder_est")}
    data["fault_detected"] = (("variant", "time", "joint"), z.copy(), {"units": "1"})
    data |= {k: (("variant", "time", "axis"), za.copy(), {"units": "N"})
             for k in ("force", "force_desired", "fault_force", "fault_force_est")}
    data["force_fault_detected"] = (("variant", "time"), np.zeros((1, n)), {"units": "1"})
    return xr.Dataset(data, coords={"variant": ["est"], "time": t, "joint": list(JOINTS),
                                    "axis": ["x", "y", "z"]},
                      attrs={"dt": dt, "t_end": t_end, "status": json.dumps(
                          {"est": {"status": "ok", "message": "", "time": None}})})


def _score(ds, cls="enc_step", sensor="encoder", channels=(0,)):
    m = compute_metrics(ds)
    row = {"point": 0, "meta.class": cls, "meta.run": 0, "meta.sensor": sensor,
           "meta.channels": json.dumps(list(channels)), "t_end": float(ds.attrs["t_end"]),
           "variant": "est", **flatten_metrics(m["variants"]["est"], m["joints"])}
    return m["variants"]["est"], score_runs(pd.DataFrame([row])).iloc[0]


def test_a_flag_12_ms_after_the_onset_scores_12_ms():
    ds = hand_ds()
    ds["fault_encoder"].values[0, 1000:, 0] = 5 * DEG
    ds["fault_encoder_est"].values[0, 1000:, 0] = 4 * DEG  # 1 deg estimate error
    ds["fault_detected"].values[0, 1012:, 0] = 1.0
    m, s = _score(ds)
    assert m["detection_time_s"][0] == pytest.approx(0.012, abs=1e-12)
    assert s["detection_delay_s"] == pytest.approx(0.012, abs=1e-12)
    assert s["missed"] == 0.0 and s["false_alarms"] == 0 and s["isolation_errors"] == 0
    assert s["isolated"] == 1.0
    assert s["fault_rmse"] == pytest.approx(1.0) and s["fault_max_error"] == pytest.approx(1.0)


def test_flag_on_a_healthy_channel_is_a_false_alarm_and_an_isolation_error():
    ds = hand_ds()
    ds["fault_encoder"].values[0, 1000:, 0] = 5 * DEG  # joint2 faulty from 1 s
    ds["fault_detected"].values[0, 1500:1600, 1] = 1.0  # joint3 (healthy) flags at 1.5 s
    ds["fault_detected"].values[0, 300:400, 1] = 1.0  # ... and at 0.3 s, nothing faulty
    m, s = _score(ds)
    assert m["false_alarms"] == [0, 2]  # both are false alarms
    assert m["isolation_errors"] == 1  # only the one while joint2 is faulty
    assert m["isolated"] is False  # the first flag after the onset is on the wrong channel
    assert s["missed"] == 1.0 and math.isnan(s["detection_delay_s"])
    assert s["false_alarms_per_h"] == pytest.approx(2 / 4.0 * 3600)


def test_fault_free_run_scores_false_alarms_only():
    ds = hand_ds()
    ds["force_fault_detected"].values[0, 2000:2100] = 1.0
    m, s = _score(ds, cls="fault_free", sensor="none", channels=())
    assert m["force_false_alarms"] == 1 and m["isolation_errors"] == 0
    assert m["isolated"] is None
    assert math.isnan(s["missed"]) and s["false_alarms"] == 1


def test_two_faulty_joints_delay_is_the_later_detection():
    ds = hand_ds()
    ds["fault_encoder"].values[0, 1000:, :] = 3 * DEG
    ds["fault_detected"].values[0, 1010:, 0] = 1.0
    ds["fault_detected"].values[0, 1050:, 1] = 1.0
    _, s = _score(ds, cls="enc_two_joints", channels=(0, 1))
    assert s["detection_delay_s"] == pytest.approx(0.05, abs=1e-12) and s["missed"] == 0.0


def test_force_sensor_scores():
    ds = hand_ds()
    ds["fault_force"].values[0, 2000:, 2] = -4.0
    ds["fault_force_est"].values[0, 2000:, 2] = -3.0
    ds["force_fault_detected"].values[0, 2030:] = 1.0
    m, s = _score(ds, cls="force_step", sensor="force", channels=(2,))
    assert s["detection_delay_s"] == pytest.approx(0.03, abs=1e-12)
    assert s["fault_rmse"] == pytest.approx(1.0)  # from onset + 1 s: error 1 N throughout


def test_scoreboard_rates():
    scores = pd.DataFrame({"estimator": ["a"] * 4, "class": ["c"] * 4, "run": range(4),
                           "point": range(4), "diverged": [False, False, False, True],
                           "detection_delay_s": [0.1, 0.3, np.nan, np.nan],
                           "missed": [0.0, 0.0, 1.0, np.nan],
                           "false_alarms": [0, 1, 0, np.nan],
                           "false_alarms_per_h": [0.0, 3600.0, 0.0, np.nan],
                           "isolation_errors": [0, 1, 0, np.nan],
                           "isolated": [1.0, 0.0, np.nan, np.nan],
                           "fault_rmse": [1.0, 2.0, 3.0, np.nan],
                           "fault_max_error": [1.0, 2.0, 3.0, np.nan],
                           "tracking_rmse": [0.5] * 3 + [np.nan],
                           "force_rmse_N": [np.nan] * 4})
    b = scoreboard(scores).iloc[0]
    assert b["runs"] == 4 and b["diverged_rate"] == 0.25
    assert b["missed_rate"] == pytest.approx(1 / 3) and b["missed_n"] == 3
    assert b["detection_delay_median_s"] == pytest.approx(0.2)
    assert b["false_alarms_per_h"] == pytest.approx(1200.0)
    assert b["isolation_error_rate"] == pytest.approx(1 / 3)
    assert b["fault_rmse"] == pytest.approx(2.0)


# ---- the catalogue ---------------------------------------------------------------------

ISSUE_CLASSES = {
    "case1": {"fault_free", "enc_step", "enc_ramp", "enc_drift", "enc_sinusoid",
              "enc_intermittent", "enc_stuck", "enc_gain", "enc_noise", "enc_at_t0",
              "enc_two_joints", "pressure_offset", "pressure_drift"},
    "case2": {"fault_free", "force_step", "force_drift", "force_gain", "force_stuck",
              "pressure_offset", "pressure_drift", "enc_step"},
}


@pytest.mark.parametrize("machine", ["case1", "case2"])
def test_catalogue_is_deterministic_and_covers_every_class(machine):
    a = catalogue(machine, runs=2, seed=5, t_end=4.0)
    assert catalogue(machine, runs=2, seed=5, t_end=4.0) == a
    assert catalogue(machine, runs=2, seed=6, t_end=4.0) != a
    # more runs keep the first ones (one stream per class)
    b = catalogue(machine, runs=3, seed=5, t_end=4.0)
    assert [p for p in b if p["meta.run"] < 2] == a
    classes = [p["meta.class"] for p in a]
    assert set(classes) == ISSUE_CLASSES[machine] == set(CLASSES[machine])
    assert all(classes.count(c) == 2 for c in set(classes))
    for p in a:
        cls, faults = p["meta.class"], p["faults"]
        if cls == "fault_free":
            assert faults == []
            continue
        kind = {"offset": "step", "at_t0": "step", "two_joints": "step"}.get(
            cls.split("_", 1)[1], cls.split("_", 1)[1])
        assert faults[0]["kind"] == kind
        assert faults[0]["sensor"] == {"enc": "encoder", "force": "force",
                                       "pressure": "pressure"}[cls.split("_")[0]]
        if cls == "enc_at_t0":
            assert faults[0]["onset_s"] == 0.0
        else:
            assert all(1.2 <= f["onset_s"] <= 2.0 for f in faults)
        if cls == "enc_two_joints":
            assert len(faults) == 2 and {f["channel"] for f in faults} == {0, 1}
        assert 0.9 <= p["model_mismatch.mass_scale"] <= 1.1
    pts = expand(bench_spec(machine, runs=2, seed=5, t_end=4.0))  # every point validates
    assert len(pts) == len(a)
    assert all(set(pt.scenario.variants) == {"paper_eso", "jump_hold", "gravity_ekf", "hybrid"}
               for pt in pts)


def _bench_cli(tmp_path, *estimators):
    out = tmp_path / "b"
    opts = [a for e in estimators for a in ("--estimator", e)]
    r = CliRunner().invoke(app, ["bench", "faults", "--machine", "case1", "--runs", "1",
                                 "--t-end", "0.2", "--seed", "1", "--workers", "1",
                                 "--out", str(out), *opts])
    assert r.exit_code == 0, r.output
    board = pd.read_csv(out / "scoreboard.csv")
    names = estimators or ("paper_eso", "jump_hold", "gravity_ekf", "hybrid")
    assert len(board) == len(names) * len(CLASSES["case1"])
    assert set(board["estimator"]) == set(names)
    ff = board[board["class"] == "fault_free"]
    assert ff["missed_rate"].isna().all()
    assert (out / "heatmap.png").stat().st_size > 1000
    assert "| enc_stuck |" in r.output
    return board


def test_bench_cli_writes_scoreboard_and_heatmap(tmp_path):
    """The bundled estimators only: their kernel is the one the rest of the suite compiles
    for this arm (the default set adds the hybrid plug-in, a kernel of its own: below)."""
    _bench_cli(tmp_path, "paper_eso", "jump_hold", "gravity_ekf")
    r2 = CliRunner().invoke(app, ["bench", "faults", "--machine", "nope", "--out",
                                  str(tmp_path / "c")])
    assert r2.exit_code == 2 and "--machine" in r2.output


@pytest.mark.slow  # the hybrid kernel (a plug-in set of its own): a whole cold compile
def test_bench_cli_default_estimators_include_the_hybrid(tmp_path):
    from hydroftc.bench import DEFAULT_ESTIMATORS

    board = _bench_cli(tmp_path)
    assert set(board["estimator"]) == set(DEFAULT_ESTIMATORS)


def test_bench_estimator_option_picks_variants_and_marks_the_oracle(tmp_path):
    from hydroftc.bench import DEFAULT_ESTIMATORS, accepted_estimators, resolve_estimators

    assert list(resolve_estimators()) == list(DEFAULT_ESTIMATORS)
    assert "paper_eso_oracle" not in DEFAULT_ESTIMATORS  # no oracle unless asked for
    for name in accepted_estimators():  # every estimator a scenario accepts
        assert resolve_estimators([name])[name]["estimator"] == name
    oracle = resolve_estimators(["paper_eso_oracle"])["paper_eso_oracle"]
    assert oracle["estimator"] == "paper_eso" and oracle["model_state"] == "true"
    pts = expand(bench_spec("case1", runs=1, seed=0, t_end=0.2,
                            estimators=["paper_eso_oracle", "passthrough"]))
    assert all(list(p.scenario.variants) == ["paper_eso_oracle", "passthrough"] for p in pts)
    out = tmp_path / "b"
    r = CliRunner().invoke(app, ["bench", "faults", "--machine", "case1", "--runs", "1",
                                 "--t-end", "0.05", "--seed", "1", "--workers", "2",
                                 "--estimator", "paper_eso_oracle", "--estimator",
                                 "jump_hold", "--out", str(out)])
    assert r.exit_code == 0, r.output
    board = pd.read_csv(out / "scoreboard.csv")
    assert set(board["estimator"]) == {"paper_eso_oracle", "jump_hold"}
    assert board.groupby("estimator")["oracle"].all().to_dict() == {
        "paper_eso_oracle": True, "jump_hold": False}
    assert "| fault_free | paper_eso_oracle [oracle] |" in r.output
    assert "| fault_free | jump_hold |" in r.output and "[oracle]: reads" in r.output
    for bad in (["--estimator", "nope"], ["--estimator", "jump_hold", "--estimator",
                                          "jump_hold"]):
        r2 = CliRunner().invoke(app, ["bench", "faults", "--machine", "case1", "--out",
                                      str(tmp_path / "c"), *bad])
        assert r2.exit_code == 2 and "--estimator" in r2.output, r2.output


def test_bench_spec_fixes_nuisance_axes_and_selects_classes():
    full = catalogue("case1", runs=3, seed=2, t_end=4.0)
    spec = bench_spec("case1", runs=3, seed=2, t_end=4.0, estimators=["hybrid"],
                      overrides={"noise.encoder_deg": 0.05, "model_mismatch.mass_scale": 1.0},
                      classes=["enc_step", "fault_free"])
    assert {p["meta.class"] for p in spec.points} == {"enc_step", "fault_free"}
    assert len(spec.points) == 6
    assert all(p["noise.encoder_deg"] == 0.05 and p["model_mismatch.mass_scale"] == 1.0
               for p in spec.points)
    # the draws of a selected class are those of the full catalogue
    steps = [p for p in full if p["meta.class"] == "enc_step"]
    assert [p["faults"] for p in spec.points if p["meta.class"] == "enc_step"] == \
        [p["faults"] for p in steps]
    assert set(spec.set["variants"]) == {"hybrid"}
    with pytest.raises(ValueError, match="force_step"):
        bench_spec("case1", runs=1, classes=["force_step"])


# ---- ranges files, machines -------------------------------------------------------------

ISSUE13 = "benchmarks/catalogues/issue13.toml"

# sha256 of json.dumps(catalogue(...), sort_keys=True) computed with the catalogue before
# ranges files and scenario machines existed: the default draws must not change
DEFAULT_DIGESTS = {
    ("case1", 3, 0, None): "73ab130147639e7d6b9ac13c484f31beccf39dfe87b4a5b925a557acf4dda2d2",
    ("case2", 3, 7, 10.0): "ef74dccba49d50e1dd36cc0e61a512a7af5ff5d2bce609ccd429c0d46823486f",
    ("case1", 2, 5, 4.0): "e169cbfefbd214476cb8b362cfc4637a2b8518254aeb1434b4adb581a3cbd41a",
}


def _issue13_path():
    from pathlib import Path

    return Path(__file__).resolve().parent.parent / ISSUE13


@pytest.mark.parametrize("key", sorted(DEFAULT_DIGESTS, key=str))
def test_default_catalogue_is_unchanged(key):
    import hashlib

    from hydroftc.bench import load_ranges

    pts = catalogue(*key)
    digest = hashlib.sha256(json.dumps(pts, sort_keys=True).encode()).hexdigest()
    assert digest == DEFAULT_DIGESTS[key]
    assert catalogue(*key, ranges=None) == pts == catalogue(*key, ranges=load_ranges({}))


BAD_FILES = [  # (file text, what the message must name)
    ("[enc_rampp]\nmagnitude = [1.0, 2.0]\n", ["enc_rampp", "enc_ramp"]),
    ("[enc_ramp]\nfrequency_hz = [1.0, 2.0]\n", ["enc_ramp.frequency_hz", "unknown parameter"]),
    ("[enc_step]\nmagnitude = [\"+-\", 10.0, 1.0]\n", ["enc_step.magnitude", "low 10 > high 1"]),
    ("[enc_ramp]\nduration_s = [-1.0, 2.0]\n", ["enc_ramp.duration_s", "-1"]),
    ("[enc_ramp]\nduration_s = 0.0\n", ["enc_ramp.duration_s", "> 0"]),
    ("[enc_sinusoid]\nfrequency_hz = [\"a\", 2.0]\n", ["enc_sinusoid.frequency_hz",
                                                      "not a finite number"]),
    ("[enc_drift]\nmagnitude = true\n", ["enc_drift.magnitude", "bool"]),
    ("[enc_intermittent]\nduty = [0.5, 1.5]\n", ["enc_intermittent.duty", "<= 1"]),
    ("[enc_step]\nmagnitude = [\"+-\", -1.0, 2.0]\n", ["enc_step.magnitude", ">= 0"]),
    ("[enc_step]\nmagnitude = [1.0, 2.0, 3.0]\n", ["enc_step.magnitude"]),
    ("[nuisance]\n\"noise.encoder_dge\" = 0.05\n", ["nuisance.noise.encoder_dge",
                                                   "encoder_deg"]),
    ("[nuisance]\n\"model_mismatch.mass_scale\" = [1.1, 0.9]\n",
     ["nuisance.model_mismatch.mass_scale", "low 1.1 > high 0.9"]),
    ("[nuisance]\n\"faults.0.magnitude\" = 1.0\n", ["nuisance.faults.0.magnitude"]),
    ("onset_window = [0.5, 0.3]\n", ["onset_window", "low 0.5 > high 0.3"]),
    ("onset_window = [0.3, 1.5]\n", ["onset_window", "<= 1"]),
    ("classes = [\"enc_step\", \"enc_nope\"]\n", ["classes", "enc_nope"]),
    ("[enc_step\n", ["not valid TOML"]),
]


@pytest.mark.parametrize(("text", "names"), BAD_FILES, ids=[n[0] for _, n in BAD_FILES])
def test_a_bad_ranges_file_names_the_file_and_the_field(tmp_path, text, names):
    from hydroftc.bench import RangesError, load_ranges

    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(RangesError) as err:
        load_ranges(p)
    msg = str(err.value)
    assert msg.startswith(str(p)), msg
    for n in names:
        assert n in msg, msg


def test_ranges_classes_must_be_on_the_machine_and_cli_rejects_bad_files(tmp_path):
    from hydroftc.bench import load_ranges

    p = tmp_path / "c.toml"
    p.write_text('classes = ["force_step"]\n')
    with pytest.raises(ValueError, match=r"c\.toml: classes.*force_step"):
        catalogue("case1", runs=1, ranges=load_ranges(p))
    assert {q["meta.class"] for q in catalogue("case2", runs=1, ranges=p)} == {"force_step"}
    bad = tmp_path / "bad.toml"
    bad.write_text("[enc_ramp]\nduration_s = [2.0, 1.0]\n")
    for args, names in ((["--ranges", str(bad)], ["bad.toml", "enc_ramp.duration_s"]),
                        (["--ranges", str(tmp_path / "none.toml")], ["--ranges"]),
                        (["--machine", "case9"], ["--machine", "case9", "excavator_free"])):
        r = CliRunner().invoke(app, ["bench", "faults", "--out", str(tmp_path / "o"), *args])
        assert r.exit_code == 2, r.output
        for n in names:
            assert n in r.output, r.output
        assert not (tmp_path / "o").exists()  # nothing ran


def _within(x, spec):
    if isinstance(spec, float):
        return x == spec
    if spec[0] == "+-":
        return spec[1] <= abs(x) <= spec[2]
    return spec[0] <= x <= spec[1]


@pytest.mark.parametrize("machine", ["case1", "case2"])
def test_issue13_ranges_are_respected(machine):
    from hydroftc.bench import RANGES, load_ranges

    rg = load_ranges(_issue13_path())
    assert rg.ranges["enc_ramp"] == {"magnitude": ("+-", 1.0, 10.0), "duration_s": (0.5, 10.0)}
    assert rg.ranges["force_step"]["magnitude"] == ("+-", 2.0, 15.0)
    assert rg.ranges["enc_noise"] == RANGES["enc_noise"]  # not named: the default
    pts = catalogue(machine, runs=20, seed=3, t_end=10.0, ranges=rg)
    assert len(pts) == 20 * len(CLASSES[machine])
    for p in pts:
        assert p["noise.encoder_deg"] == 0.05 and p["model_mismatch.mass_scale"] == 1.0
        assert p["model_mismatch.leakage_scale"] == 1.0
        assert p["estimator_assumptions.encoder_noise_deg"] == 0.05
        assert 0.0 <= p["noise.force_N"] <= 0.1  # the default draw
        cls = p["meta.class"]
        for f in p["faults"]:
            for name, spec in rg.ranges[cls].items():
                assert _within(f[name], spec), (cls, name, f[name])
            if cls != "enc_at_t0":
                assert 3.0 <= f["onset_s"] <= 5.0
    by = {c: [p["faults"][0]["magnitude"] for p in pts if p["meta.class"] == c]
          for c in ("enc_gain", "enc_drift", "force_gain", "force_drift")}
    for c, spec in (("enc_gain", 0.05), ("enc_drift", 0.5), ("force_gain", 0.1),
                    ("force_drift", 2.0)):
        if c in CLASSES[machine]:
            assert max(map(abs, by[c])) <= spec
    # every point is a valid scenario
    assert len(expand(bench_spec(machine, runs=1, seed=3, t_end=10.0, ranges=rg,
                                 estimators=["hybrid"]))) == len(CLASSES[machine])


def test_ranges_file_fixes_a_nuisance_axis_without_moving_the_other_draws(tmp_path):
    p = tmp_path / "r.toml"
    p.write_text('onset_window = [0.1, 0.2]\n[nuisance]\n"model_mismatch.mass_scale" = 1.1\n'
                 '"noise.encoder_deg" = [0.04, 0.06]\n"model_mismatch.wall_stiffness_scale"'
                 ' = [0.8, 1.2]\n[enc_step]\nmagnitude = 4.0\n')
    a = catalogue("case1", runs=4, seed=1, t_end=10.0)
    b = catalogue("case1", runs=4, seed=1, t_end=10.0, ranges=p)
    for pa, pb in zip(a, b, strict=True):
        assert pb["model_mismatch.mass_scale"] == 1.1
        assert 0.04 <= pb["noise.encoder_deg"] <= 0.06
        assert 0.8 <= pb["model_mismatch.wall_stiffness_scale"] <= 1.2
        if pb["meta.class"] == "enc_step":  # a fixed parameter draws nothing
            assert pb["faults"][0]["magnitude"] == 4.0
        else:  # fixing or moving a nuisance axis keeps the stream of every other draw
            assert pb["noise.seed"] == pa["noise.seed"]
            assert pb["noise.force_N"] == pa["noise.force_N"]
            assert [f.get("magnitude") for f in pb["faults"]] == \
                [f.get("magnitude") for f in pa["faults"]]
        for f in pb["faults"]:
            assert f["onset_s"] == 0.0 or 1.0 <= f["onset_s"] <= 2.0


@pytest.mark.parametrize(("machine", "joints", "contact"), [
    ("case1", ("joint2", "joint3"), False), ("case2", ("joint2", "joint3"), True),
    ("excavator_free", ("boom", "arm", "bucket"), False),
    ("excavator_contact", ("boom", "arm", "bucket"), True),
    ("six_dof", tuple(f"joint{k}" for k in range(1, 7)), False)])
def test_machines_give_their_joints_and_classes(machine, joints, contact):
    from hydroftc.bench import CONTACT_CLASSES, FREE_CLASSES, load_machine

    m = load_machine(machine)
    assert m.joints == joints and m.contact is contact and m.force_axis == 2
    assert m.classes == (CONTACT_CLASSES if contact else FREE_CLASSES)
    if machine in CLASSES:
        assert list(m.classes) == CLASSES[machine]


@pytest.mark.parametrize("machine", ["excavator_free", "six_dof"])
def test_a_machine_with_more_joints_draws_channels_over_all_of_them(machine):
    from hydroftc.bench import load_machine

    n = load_machine(machine).n
    pts = catalogue(machine, runs=30, seed=0, t_end=10.0)
    enc = [c for p in pts if p["meta.sensor"] == "encoder"
           for c in json.loads(p["meta.channels"])]
    assert set(enc) == set(range(n))
    pres = {p["faults"][0]["channel"] for p in pts if p["meta.sensor"] == "pressure"}
    assert pres == set(range(n))
    for p in pts:
        if p["meta.class"] == "enc_two_joints":
            ch = [f["channel"] for f in p["faults"]]
            assert len(set(ch)) == 2 and all(0 <= c < n for c in ch)


def test_a_scenario_file_is_a_machine_and_scoring_uses_its_joints(tmp_path):
    from hydroftc.bench import load_machine, table_joints
    from hydroftc.scenario import load_scenario

    src = load_scenario("excavator_free")
    p = tmp_path / "exc.toml"
    import tomli_w

    p.write_bytes(tomli_w.dumps(json.loads(json.dumps(
        src.model_dump(by_alias=True, exclude_none=True), default=str))).encode())
    m = load_machine(str(p))
    assert m.joints == ("boom", "arm", "bucket") and m.name == str(p.resolve())
    spec = bench_spec(str(p), runs=1, seed=0, t_end=2.0, estimators=["jump_hold"])
    assert spec.base == str(p.resolve()) and len(expand(spec)) == len(m.classes)
    with pytest.raises(ValueError, match="--machine"):
        load_machine(str(tmp_path / "missing.toml"))
    # scoring reads the joints of the table (no case-1 default)
    ds = hand_ds().assign_coords(joint=["boom", "arm"])
    ds["fault_encoder"].values[0, 1000:, 1] = 5 * DEG
    ds["fault_detected"].values[0, 1010:, 1] = 1.0
    mt = compute_metrics(ds)
    row = {"point": 0, "meta.class": "enc_step", "meta.run": 0, "meta.sensor": "encoder",
           "meta.channels": json.dumps([1]), "t_end": 4.0, "variant": "est",
           **flatten_metrics(mt["variants"]["est"], mt["joints"])}
    table = pd.DataFrame([row])
    assert table_joints(table) == ("boom", "arm")
    s = score_runs(table).iloc[0]
    assert s["detection_delay_s"] == pytest.approx(0.01, abs=1e-12) and s["missed"] == 0.0

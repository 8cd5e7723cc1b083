"""Scenarios on the bundled machines beyond the paper's arm (short horizons), per-joint
gains and faults named by joint."""

import json

import numpy as np
import pytest
import xarray as xr

from hydroftc import load_scenario, simulate
from hydroftc.engine.runner import _fault_table, build_setup
from hydroftc.scenario import ScenarioError, check, parse_scenario


@pytest.mark.slow  # a whole 6-DOF kernel compile (~100 s cold on two cores); the 6-DOF
# physics is checked in the default tier by tests/test_engine.py
def test_six_dof_through_the_cli(tmp_path):
    """The 6-DOF arm (n = 6) runs 0.2 s through `hydroftc run`: every variant ok, and the
    real angles stay within 0.05 deg of the desired ones (no fault yet: it starts at 2 s)."""
    from typer.testing import CliRunner

    from hydroftc.cli import app

    out = tmp_path / "six"
    res = CliRunner().invoke(app, ["run", "six_dof", "--t-end", "0.2", "--no-plots",
                                   "--out", str(out)])
    assert res.exit_code == 0, res.output
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok"
    assert {v["status"] for v in metrics["variants"].values()} == {"ok"}
    ds = xr.open_dataset(out / "results.nc")
    assert ds.sizes["joint"] == 6
    assert list(ds.joint.values) == [f"joint{i}" for i in range(1, 7)]
    err = np.rad2deg(np.abs(ds.q - ds.q_desired)).max().item()
    assert err < 0.05
    ds.close()


@pytest.fixture(scope="module")
def excavator_short():
    """excavator_free with the boom fault moved to 0.1 s and the arm fault out of the run."""
    sc = load_scenario("excavator_free").replace(**{"faults.0.onset_s": 0.1,
                                                     "faults.1.onset_s": 10.0})
    return simulate(sc, t_end=0.5, variant=None)


@pytest.mark.slow  # the cylinder machine: a kernel of its own (~90 s cold)
def test_excavator_no_ftc_tracks_the_faulty_reading(excavator_short):
    """Without FTC the boom follows its faulty encoder: 0.3-0.4 s after the 3 deg step the
    real boom angle is off the desired by the fault (3 +- 0.3 deg); the others stay put."""
    d = excavator_short.sel(variant="no_ftc")
    e = np.rad2deg(d.q - d.q_desired).where(d.time >= 0.4)
    assert abs(float(e.sel(joint="boom").mean()) + 3.0) < 0.3
    assert float(np.abs(e.sel(joint="bucket")).max()) < 0.5


@pytest.mark.slow  # the cylinder machine: a kernel of its own (~90 s cold)
def test_excavator_ftc_best_keeps_the_real_angle(excavator_short):
    """With hydroftc's jump-hold observer the real boom angle stays within 0.05 deg of the
    desired through the fault, and the fault estimate is the fault within 0.05 deg."""
    d = excavator_short.sel(variant="ftc_best")
    e = np.rad2deg(d.q - d.q_desired)
    assert float(np.abs(e).max()) < 0.05
    f = np.rad2deg(d.fault_encoder_est - d.fault_encoder).sel(joint="boom").where(d.time > 0.2)
    assert float(np.abs(f).max()) < 0.05
    status = json.loads(excavator_short.attrs["status"])
    assert {v["status"] for v in status.values()} == {"ok"}


def test_per_joint_gains_reach_the_kernel():
    """A list gain arrives per joint in the kernel's FBSMC and ESO tables; a scalar is
    repeated for every joint."""
    sc = load_scenario("excavator_free").replace(**{"controller.gamma_delta": [1.0, 2.0, 3.0],
                                                    "observer.eta_f1": [4.0, 5.0, 6.0]})
    setup = build_setup(sc, t_end=0.01, variant="no_ftc")
    fb = setup.inputs["no_ftc"].fb
    np.testing.assert_array_equal(fb[:, 1], [8000.0, 1200.0, 200.0])  # k1 list
    np.testing.assert_array_equal(fb[:, 3], [120.0, 120.0, 120.0])  # k2 list
    np.testing.assert_array_equal(fb[:, 5], [1.0, 2.0, 3.0])  # gamma_delta list
    np.testing.assert_allclose(setup.inputs["no_ftc"].eso.c, np.array([4.0, 5.0, 6.0]) / 0.1)


@pytest.mark.parametrize("field,value", [("controller.k1", [1.0, 2.0]),
                                         ("observer.alpha1", [1.0, 2.0, 3.0, 4.0]),
                                         ("controller.lambda", [1.0])])
def test_gain_list_length_is_checked(field, value):
    sc = load_scenario("excavator_free")
    data = sc.model_dump(by_alias=True, exclude_none=True)
    sect, name = field.split(".")
    data[sect][name] = value
    with pytest.raises(ScenarioError, match=rf"^{sect}\.{name}: {len(value)} values .* 3 "):
        check(parse_scenario(data))


def test_fault_by_joint_name_is_the_fault_by_index():
    """``joint = "joint3"`` on the paper arm is ``channel = 1`` (index 0 = first ACTIVE
    joint, named "joint2"), for encoder and pressure faults."""
    sc = load_scenario("case1")
    by_index = sc.replace(**{"faults.1.channel": 1})
    data = sc.model_dump(by_alias=True, exclude_none=True)
    data["faults"][1].pop("channel")
    data["faults"][1]["joint"] = "joint3"
    data["faults"].append({"sensor": "pressure", "joint": "joint2", "chamber": 2,
                           "onset_s": 1.0, "magnitude": 1e5})
    by_name = parse_scenario(data)
    check(by_name)
    names = ("joint2", "joint3")
    ref = by_index.model_dump(by_alias=True, exclude_none=True)
    ref["faults"].append({"sensor": "pressure", "channel": 0, "chamber": 2, "onset_s": 1.0,
                          "magnitude": 1e5})
    np.testing.assert_array_equal(_fault_table(by_name, names),
                                  _fault_table(parse_scenario(ref), names))


@pytest.mark.parametrize("fault,match", [
    ({"sensor": "encoder", "channel": 0, "joint": "joint2"}, r"^faults\.0: .*exactly one"),
    ({"sensor": "encoder"}, r"^faults\.0: .*exactly one"),
    ({"sensor": "force", "joint": "joint2"}, r"^faults\.0: .*axis"),
    ({"sensor": "encoder", "joint": "joint1"}, r"^faults\.0\.joint: 'joint1' is not a joint"),
])
def test_fault_joint_errors(fault, match):
    data = load_scenario("case1").model_dump(by_alias=True, exclude_none=True)
    data["faults"] = [fault]
    with pytest.raises(ScenarioError, match=match):
        check(parse_scenario(data))


@pytest.fixture(scope="module")
def excavator_contact_short():
    """excavator_contact held on the ground (0.5 s): F_d = 200 N from the start, a -50 N
    force-sensor fault from 0.2 s."""
    sc = load_scenario("excavator_contact").replace(**{
        "trajectory.task.kind": "constant", "trajectory.task.start_m": [1.8, 0.0, -0.8],
        "trajectory.force.times_s": [0.0], "trajectory.force.values_N": [200.0],
        "faults": [{"sensor": "force", "channel": 2, "onset_s": 0.2, "magnitude": -50.0,
                    "gate": "force_desired", "ramp_time_s": 0.05}]})
    return simulate(sc, t_end=0.5)


@pytest.mark.slow  # the cylinder machine in contact: a kernel of its own (~90 s cold)
def test_excavator_contact_force_fault(excavator_contact_short):
    """In contact: the variants agree until the fault; then the force channel of (38)
    estimates the -50 N fault within 0.5 N from 0.3 s, and without FTC the machine presses
    harder (it reads 50 N less than it applies) than with FTC."""
    ds = excavator_contact_short.sel(axis="z")
    status = json.loads(excavator_contact_short.attrs["status"])
    assert {v["status"] for v in status.values()} == {"ok"}
    f = ds.force
    before = f.where(ds.time < 0.19)
    assert float(np.abs(before.sel(variant="no_ftc") - before.sel(variant="ftc_best")).max()) < 1.0
    assert float(f.sel(variant="ftc_best").where(ds.time < 0.19).max()) > 100.0  # in contact
    best = ds.sel(variant="ftc_best")
    err = (best.fault_force_est - best.fault_force).where(ds.time >= 0.3)
    assert float(np.abs(err).max()) < 0.5
    late = (f.sel(variant="no_ftc") - f.sel(variant="ftc_best")).where(ds.time >= 0.45)
    assert float(late.mean()) > 25.0


@pytest.mark.slow  # a kernel per cylinder machine (~90 s cold each)
@pytest.mark.parametrize("name", ["excavator_free", "excavator_contact"])
def test_cylinder_case_studies_through_the_cli(tmp_path, name):
    """The bundled cylinder case studies run through `hydroftc run` (0.1 s, every
    variant): exit 0, status ok for each variant, the machine's joint names in results.nc
    and the tracking error still small (no fault yet)."""
    from typer.testing import CliRunner

    from hydroftc.cli import app

    out = tmp_path / name
    res = CliRunner().invoke(app, ["run", name, "--t-end", "0.1", "--no-plots",
                                   "--out", str(out)])
    assert res.exit_code == 0, res.output
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "ok"
    assert set(metrics["variants"]) == set(load_scenario(name).variants)
    assert {v["status"] for v in metrics["variants"].values()} == {"ok"}
    ds = xr.open_dataset(out / "results.nc")
    assert list(ds.joint.values) == ["boom", "arm", "bucket"]
    assert np.rad2deg(np.abs(ds.q - ds.q_desired)).max().item() < 0.1  # 0.04 deg measured
    ds.close()

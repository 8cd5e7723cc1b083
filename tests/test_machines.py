"""Machines as data (model/machines.py, model/urdf.py): the description -> model path
against the hand-built paper arm, URDF against pinocchio's own parser, scenario arm fields
(names, files, inline tables, URDF) with field paths in errors, and the physics of the
bundled cylinder machine (hydraulic natural frequency, statics)."""

import copy
import dataclasses

import numpy as np
import pytest

from conftest import closed_valve_velocity, random_inertia, zero_crossing_omega
from hydroftc.model.arm import SerialArm
from hydroftc.model.hydraulics import (
    H_A1,
    H_A2,
    H_BETA,
    H_PS,
    H_PT,
    H_QMAX,
    H_QMIN,
    H_V10,
    H_V20,
    _geometry_py,
    actuator_table,
)
from hydroftc.model.library import paper_3dof
from hydroftc.model.machines import ArmSpec, build_model, get_model, list_models
from hydroftc.model.urdf import load_urdf_chain
from hydroftc.scenario import ScenarioError, check, load_scenario, parse_scenario

PAPER_SPEC = {
    "name": "paper-3dof",
    "links": [
        {"name": "joint1", "alpha_deg": 90.0, "mass_kg": 2.0, "locked_deg": 0.0,
         "inertia_kg_m2": [0.0025, 0.0025, 0.0025, 0, 0, 0]},
        {"a_m": 0.5, "mass_kg": 5.1, "com_m": [-0.25, 0, 0],
         "inertia_kg_m2": [0.5 * 5.1 * 0.03**2, 5.1 * (3 * 0.03**2 + 0.25) / 12,
                           5.1 * (3 * 0.03**2 + 0.25) / 12, 0, 0, 0]},
        {"a_m": 0.2, "mass_kg": 4.7, "com_m": [-0.1, 0, 0],
         "inertia_kg_m2": [0.5 * 4.7 * 0.03**2, 4.7 * (3 * 0.03**2 + 0.04) / 12,
                           4.7 * (3 * 0.03**2 + 0.04) / 12, 0, 0, 0]},
    ],
    "actuators": [
        {"kind": "rotary", "area_1": 2e-4, "area_2": 2e-4, "q_min_deg": -55.0,
         "q_max_deg": 145.0},
        {"kind": "rotary", "area_1": 1.2e-4, "area_2": 1.2e-4, "q_min_deg": -55.0,
         "q_max_deg": 145.0},
    ],
}


def test_paper_arm_as_data_is_the_paper_arm():
    """The dict description with the documented defaults (paper hydraulics, mid-range
    q_center, dead volume = swept volume to the range end + 20 cm^3) rebuilds the
    hand-written paper arm exactly: same chain, same actuator rows, same joint names."""
    ref = paper_3dof()
    got = build_model(ArmSpec.model_validate(PAPER_SPEC))
    assert got.joint_names == ref.joint_names == ("joint2", "joint3")
    for a, b in zip(got.arm.data, ref.arm.data, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(actuator_table(list(got.actuators)),
                               actuator_table(list(ref.actuators)), rtol=1e-12)


def test_mismatch_scales_match_the_paper_factory():
    """get_model's generic scaling is the paper factory's: masses, leakage, bulk modulus."""
    kw = dict(mass_scale=1.3, leakage_scale=4.0, bulk_modulus_scale=0.7)
    ref = paper_3dof(**kw)
    got = get_model("paper-3dof", **kw)
    np.testing.assert_allclose(got.arm.data.link, ref.arm.data.link, rtol=1e-12)
    np.testing.assert_allclose(actuator_table(list(got.actuators)),
                               actuator_table(list(ref.actuators)), rtol=1e-12)


# ---- URDF ------------------------------------------------------------------------------
def _xyz(v):
    return " ".join(f"{x:.17g}" for x in v)


def _link(name, m, com, rpy, I):
    if m is None:
        return f'<link name="{name}"/>'
    return (f'<link name="{name}"><inertial><origin xyz="{_xyz(com)}" rpy="{_xyz(rpy)}"/>'
            f'<mass value="{m:.17g}"/><inertia ixx="{I[0, 0]:.17g}" iyy="{I[1, 1]:.17g}" '
            f'izz="{I[2, 2]:.17g}" ixy="{I[0, 1]:.17g}" ixz="{I[0, 2]:.17g}" '
            f'iyz="{I[1, 2]:.17g}"/></inertial></link>')


def random_urdf(rng, n, aligned=False):
    """A chain base -> l1..ln -> tool (fixed, with mass) -> tip (fixed, massless), random
    origins and axes; ``aligned``: axes along x/y/z and quarter-turn rpy (parallel and
    intersecting axes, the special cases of the DH construction)."""
    parts = ['<robot name="r">', _link("base", 1.0, [0, 0, 0], [0, 0, 0], np.eye(3))]
    parent = "base"
    for i in range(n):
        if aligned:
            xyz = rng.choice([0.0, 0.3, -0.2], 3)
            rpy = rng.choice([0.0, np.pi / 2, -np.pi / 2], 3)
            axis = np.eye(3)[rng.integers(3)] * rng.choice([1.0, -1.0])
        else:
            xyz = rng.uniform(-0.4, 0.4, 3)
            rpy = rng.uniform(-np.pi, np.pi, 3)
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
        parts.append(_link(f"l{i}", rng.uniform(0.5, 5.0), rng.uniform(-0.2, 0.2, 3),
                           rng.uniform(-np.pi, np.pi, 3), random_inertia(rng)))
        parts.append(f'<joint name="j{i}" type="revolute"><parent link="{parent}"/>'
                     f'<child link="l{i}"/><origin xyz="{_xyz(xyz)}" rpy="{_xyz(rpy)}"/>'
                     f'<axis xyz="{_xyz(axis)}"/><limit lower="-2" upper="2.5" effort="1" '
                     'velocity="1"/></joint>')
        parent = f"l{i}"
    parts.append(_link("tool", 0.3, [0.05, 0, 0], [0, 0, 0], np.eye(3) * 1e-3))
    parts.append(f'<joint name="tool_fix" type="fixed"><parent link="{parent}"/>'
                 '<child link="tool"/><origin xyz="0.1 0.05 0.2" rpy="0.3 0 0.2"/></joint>')
    parts.append(_link("tip", None, None, None, None))
    parts.append('<joint name="tip_fix" type="fixed"><parent link="tool"/><child link="tip"/>'
                 '<origin xyz="0 0 0.15" rpy="0 0 0"/></joint>')
    parts.append("</robot>")
    return "\n".join(parts)


@pytest.mark.parametrize("n,aligned", [(3, False), (6, False), (4, True), (6, True)])
def test_urdf_chain_matches_pinocchio(rng, n, aligned):
    """The URDF -> standard DH conversion against pinocchio's URDF parser: mass matrix,
    gravity torque and tip position at random q (fixed joints merged, axes of any
    direction, parallel and intersecting axes)."""
    pin = pytest.importorskip("pinocchio")
    for _ in range(3):
        text = random_urdf(rng, n, aligned)
        chain = load_urdf_chain(text=text)
        assert chain.joint_names == tuple(f"j{i}" for i in range(n))
        np.testing.assert_allclose(chain.lower, -2.0)
        model = pin.buildModelFromXML(text)
        data = model.createData()
        fid = model.getFrameId("tip")
        for _ in range(4):
            q = rng.uniform(-np.pi, np.pi, n)
            M_ref = pin.crba(model, data, q)
            M_ref = np.triu(M_ref) + np.triu(M_ref, 1).T
            g_ref = pin.computeGeneralizedGravity(model, data, q)
            pin.forwardKinematics(model, data, q)
            pin.updateFramePlacements(model, data)
            np.testing.assert_allclose(chain.arm.mass_matrix(q), M_ref, rtol=1e-9, atol=1e-10)
            np.testing.assert_allclose(chain.arm.gravity_torque(q), g_ref, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(chain.arm.fk(q), data.oMf[fid].translation, atol=1e-12)


def test_urdf_refuses_prismatic_joints():
    text = random_urdf(np.random.default_rng(1), 2).replace('type="revolute"', 'type="prismatic"', 1)
    with pytest.raises(ValueError, match="prismatic"):
        load_urdf_chain(text=text)


def test_urdf_refuses_mimic_joints_and_moving_branches_with_mass():
    """A <mimic> joint on the chain is no independent DOF; a link with mass below a moving
    joint off the chain would move without being modelled: both refused, named. A massless
    moving branch (a sensor frame) and a branch on a fixed joint (merged) are accepted."""
    text = random_urdf(np.random.default_rng(3), 3)
    mimic = text.replace('<axis', '<mimic joint="j0" multiplier="1"/><axis', 2)
    mimic = mimic.replace('<mimic joint="j0" multiplier="1"/><axis', '<axis', 1)
    with pytest.raises(ValueError, match="joint 'j1' mimics another joint"):
        load_urdf_chain(text=mimic)
    I = np.eye(3) * 1e-3

    def branch(kind, mass):
        return text.replace("</robot>", (
            _link("side", mass, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], I)
            + f'<joint name="side_j" type="{kind}"><parent link="l1"/><child link="side"/>'
            '<origin xyz="0 0.1 0" rpy="0 0 0"/><axis xyz="0 0 1"/>'
            '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>'))

    with pytest.raises(ValueError, match="link 'side' hangs below a moving joint"):
        load_urdf_chain(text=branch("revolute", 0.5), tip_link="tip")
    free = load_urdf_chain(text=branch("revolute", None), tip_link="tip")
    ref = load_urdf_chain(text=text)
    q = np.array([0.3, -0.4, 0.5])
    np.testing.assert_allclose(free.arm.mass_matrix(q), ref.arm.mass_matrix(q), rtol=1e-12)
    fixed = load_urdf_chain(text=branch("fixed", 0.5), tip_link="tip")
    assert fixed.arm.mass_matrix(q)[0, 0] > ref.arm.mass_matrix(q)[0, 0]


def _scenario_dict(arm):
    return {"name": "m", "arm": arm, "time": {"t_end": 0.1},
            "trajectory": {"mode": "joint", "joint": [
                {"kind": "constant", "offset_deg": 10.0}, {"kind": "constant", "offset_deg": 20.0},
                {"kind": "constant", "offset_deg": -10.0}]}}


def test_urdf_machine_in_a_scenario_file(tmp_path, rng):
    """``arm = {urdf = "...", ...}`` with a path relative to the scenario file; a locked
    joint by name; the URDF joint names are the scenario's joint names."""
    import tomli_w

    (tmp_path / "robots").mkdir()
    (tmp_path / "robots" / "r.urdf").write_text(random_urdf(rng, 4))
    acts = [{"kind": "rotary", "area_1": 1e-4, "area_2": 1e-4} for _ in range(3)]
    data = _scenario_dict({"urdf": "robots/r.urdf", "locked_deg": {"j0": 0.0},
                           "actuators": acts, "name": "urdf-arm"})
    data["faults"] = [{"sensor": "encoder", "joint": "j2", "onset_s": 0.05, "magnitude": 1.0}]
    (tmp_path / "s.toml").write_text(tomli_w.dumps(data))
    sc = load_scenario(tmp_path / "s.toml")
    from hydroftc.scenario import arm_model, fault_joint

    model = arm_model(sc)
    assert model.joint_names == ("j1", "j2", "j3")
    assert fault_joint(sc.faults[0], model.joint_names) == 1
    # the joint range comes from the URDF limit
    assert model.actuators[0].q_min == pytest.approx(-2.0)


def test_machine_file_relative_to_the_scenario(tmp_path):
    """``arm = "machines/x.toml"``: read relative to the scenario and inlined, so the
    resolved scenario is self-contained; its name defaults to the file's stem."""
    import tomli_w

    (tmp_path / "machines").mkdir()
    spec = copy.deepcopy(PAPER_SPEC)
    del spec["name"]
    (tmp_path / "machines" / "twolink.toml").write_text(tomli_w.dumps(spec))
    data = _scenario_dict("machines/twolink.toml")
    data["trajectory"]["joint"] = data["trajectory"]["joint"][:2]
    data["trajectory"]["joint"][0]["offset_deg"] = 45.0
    (tmp_path / "s.toml").write_text(tomli_w.dumps(data))
    sc = load_scenario(tmp_path / "s.toml")
    assert isinstance(sc.arm, ArmSpec) and sc.arm.name == "twolink"
    again = parse_scenario(sc.model_dump(by_alias=True, exclude_none=True))
    assert again.arm == sc.arm
    data["arm"] = "machines/nothere.toml"
    (tmp_path / "s.toml").write_text(tomli_w.dumps(data))
    with pytest.raises(ScenarioError, match=r"^arm: .*nothere"):
        load_scenario(tmp_path / "s.toml")


@pytest.mark.parametrize("path,value,field", [
    (("links", 2, "mass_kg"), -1.0, "arm.links.2.mass_kg"),
    (("links", 1, "inertia_kg_m2"), [1.0, 0.1, 0.1, 0, 0, 0], "arm.links.1.inertia_kg_m2"),
    (("actuators", 1, "kind"), "linear", "arm.actuators.1.kind"),
    (("actuators", 0, "q_max_deg"), -80.0, "arm.actuators.0"),
    (("hydraulics",), {"supply_pressure_Pa": -1.0}, "arm.hydraulics.supply_pressure_Pa"),
])
def test_arm_errors_carry_the_field_path(path, value, field):
    spec = copy.deepcopy(PAPER_SPEC)
    node = spec
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    data = _scenario_dict(spec)
    data["trajectory"]["joint"] = data["trajectory"]["joint"][:2]
    with pytest.raises(ScenarioError, match="^" + field.replace(".", r"\.")):
        check(parse_scenario(data))


def test_dead_volume_error_names_the_actuator():
    """A chamber that empties inside the joint range names the actuator and its field."""
    spec = copy.deepcopy(PAPER_SPEC)
    spec["actuators"][1]["dead_volume_2_m3"] = 1e-6
    data = _scenario_dict(spec)
    data["trajectory"]["joint"] = data["trajectory"]["joint"][:2]
    with pytest.raises(ScenarioError, match=r"^arm\.actuators\.1\.dead_volume_2"):
        check(parse_scenario(data))


def test_unknown_machine_lists_the_bundled():
    with pytest.raises(ScenarioError, match="excavator-3dof"):
        check(parse_scenario(_scenario_dict("excavator-4dof")))


# ---- the bundled machines --------------------------------------------------------------
def test_bundled_machines_build():
    assert {"paper-3dof", "excavator-3dof", "puma560-hydraulic"} <= set(list_models())
    assert get_model("excavator-3dof").joint_names == ("boom", "arm", "bucket")
    assert get_model("puma560-hydraulic").arm.n == 6


def _grid(model, k=9):
    lo = [a.q_min for a in model.actuators]
    hi = [a.q_max for a in model.actuators]
    axes = [np.linspace(a, b, k) for a, b in zip(lo, hi, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, len(lo))


def test_excavator_holds_itself_everywhere_in_its_range():
    """Statics: at every pose of the joint-range grid, the cylinder force that holds the
    arm against gravity, x3 = G_j / J_a (5), is inside what the supply can give,
    [A1 P_t - A2 P_s, A1 P_s - A2 P_t], with a margin (at most 60 % of it), and no
    moment arm vanishes (the controller divides by J_a)."""
    model = get_model("excavator-3dof")
    tab = actuator_table(list(model.actuators))
    for r in tab:  # moment arms > 25 % of their maximum (module docstring)
        arms = np.abs([_geometry_py(r, q)[1] for q in np.linspace(r[H_QMIN], r[H_QMAX], 201)])
        assert np.min(arms) > 0.25 * np.max(arms)
    worst = 0.0
    for q in _grid(model):
        G = model.arm.gravity_torque(q)
        for j, r in enumerate(tab):
            _, ja = _geometry_py(r, q[j])
            x3 = G[j] / ja
            cap = r[H_A1] * r[H_PS] - r[H_A2] * r[H_PT] if x3 > 0 else \
                r[H_A2] * r[H_PS] - r[H_A1] * r[H_PT]
            worst = max(worst, abs(x3) / cap)
    assert 0.05 < worst < 0.6


EXCAVATOR_POSES = {"mid": [15.0, -95.0, -60.0], "stretched": [50.0, -50.0, -15.0],
                   "tucked": [-20.0, -140.0, -110.0]}


@pytest.mark.parametrize("pose", sorted(EXCAVATOR_POSES))
@pytest.mark.parametrize("joint", [0, 1, 2], ids=["boom", "arm", "bucket"])
def test_excavator_hydraulic_natural_frequency_per_joint(joint, pose):
    """The oil spring of each cylinder (boom, arm, bucket) with its valve closed, gravity
    off and the two other joints fixed: with A1 P1 = A2 P2 the geometric stiffness term
    vanishes and the joint sees K_h = beta (A1^2/V1 + A2^2/V2) J_a^2, J_a = dx_a/dq the
    cylinder's lever arm (for A1 = A2 = A: beta A^2 (1/V1 + 1/V2) J_a^2), so
    omega_h = sqrt(K_h / J), J = M(q0)[j, j] (J / J_a^2 is the mass reflected to the
    piston). Measured on the full plant RK4 (u = 0, leakage off) by the zero crossings of
    qd; within 2 % (and in fact 0.5 %). For the machine: a few Hz to a few tens of Hz, as
    mini excavators."""
    model = get_model("excavator-3dof")
    d = model.arm.data
    q0 = np.deg2rad(EXCAVATOR_POSES[pose])
    others = [k for k in range(3) if k != joint]
    arm1 = SerialArm(d._replace(gravity=np.zeros(3))).lock({k: q0[k] for k in others})
    assert arm1.n == 1
    tab = actuator_table([dataclasses.replace(model.actuators[joint], leakage=0.0)])
    r = tab[0]
    xa, ja = _geometry_py(r, q0[joint])
    v1, v2 = r[H_V10] + r[H_A1] * xa, r[H_V20] - r[H_A2] * xa
    J = arm1.mass_matrix(q0[joint:joint + 1])[0, 0]
    assert J == pytest.approx(model.arm.mass_matrix(q0)[joint, joint], rel=1e-12)
    omega = np.sqrt(r[H_BETA] * (r[H_A1] ** 2 / v1 + r[H_A2] ** 2 / v2) * ja**2 / J)
    assert 2 * np.pi * 2.0 < omega < 2 * np.pi * 100.0
    if joint == 0 and pose == "mid":
        assert omega < 2 * np.pi * 20.0  # the boom, mid-range
    dt = 2e-5 if omega > 2 * np.pi * 40 else 1e-4
    nstep = int(round(2.0 / dt))  # 2 s
    qd = closed_valve_velocity(arm1, tab, q0[joint], 1e-2, 50e5, 50e5 * r[H_A1] / r[H_A2],
                               dt, nstep)
    omega_meas, crossings = zero_crossing_omega(qd, dt)
    assert crossings >= 10
    assert omega_meas == pytest.approx(omega, rel=2e-2)
    assert omega_meas == pytest.approx(omega, rel=5e-3)
    # undamped (no leakage, no friction): the velocity amplitude stays at its start value
    assert np.max(np.abs(qd[-nstep // 4:])) == pytest.approx(1e-2, rel=1e-2)


def test_resolved_scenario_of_a_machine_file_reruns(tmp_path):
    """`hydroftc run` on a scenario whose arm is a machine file writes a scenario.toml
    that carries the machine inline: it loads from another folder to the same arm."""
    import tomli_w
    from typer.testing import CliRunner

    from hydroftc.cli import app

    src = tmp_path / "src"
    (src / "m").mkdir(parents=True)
    spec = copy.deepcopy(PAPER_SPEC)
    spec["name"] = "twolink"
    (src / "m" / "twolink.toml").write_text(tomli_w.dumps(spec))
    data = _scenario_dict("m/twolink.toml")
    data["trajectory"]["joint"] = [{"kind": "constant", "offset_deg": 45.0},
                                   {"kind": "constant", "offset_deg": 30.0}]
    data["faults"] = [{"sensor": "encoder", "joint": "joint3", "onset_s": 0.005,
                       "magnitude": 1.0}]
    (src / "s.toml").write_text(tomli_w.dumps(data))
    out = tmp_path / "out"
    res = CliRunner().invoke(app, ["run", str(src / "s.toml"), "--t-end", "0.01",
                                   "--no-plots", "--out", str(out)])
    assert res.exit_code == 0, res.output
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "s.toml").write_text((out / "scenario.toml").read_text())
    again = load_scenario(elsewhere / "s.toml")
    first = load_scenario(src / "s.toml")
    assert again.arm == first.arm and again.faults == first.faults


# ---- bad arms through the CLI: exit 2, one line naming the field ------------------------
def _excavator_spec():
    from hydroftc.model.machines import bundled_spec

    return copy.deepcopy(bundled_spec("excavator-3dof"))


def _cli_refuses(tmp_path, arm, *commands):
    """Write a scenario with ``arm`` (an inline table) and run each CLI command on it;
    return the one-line error of the first (every command must refuse it the same way)."""
    import tomli_w
    from typer.testing import CliRunner

    from hydroftc.cli import app

    data = _scenario_dict(arm)
    data["trajectory"]["joint"] = [{"kind": "constant", "offset_deg": v}
                                   for v in (15.0, -95.0, -60.0)]
    path = tmp_path / "s.toml"
    path.write_text(tomli_w.dumps(data))
    errs = []
    for cmd in commands or (["run", str(path), "--no-plots", "--out", str(tmp_path / "o")],
                            ["analyze", str(path)]):
        res = CliRunner().invoke(app, cmd)
        assert res.exit_code == 2, (res.exit_code, res.output)
        assert "Traceback" not in res.output
        err = res.stderr.strip()
        assert err.startswith("error: ") and "\n" not in err, err
        errs.append(err.removeprefix("error: "))
    assert len(set(errs)) == 1, errs
    assert not (tmp_path / "o").exists()
    return errs[0]


def test_the_excavator_as_an_inline_table_is_accepted(tmp_path):
    """The control for the bad arms below: the unmodified table passes `check` (so each
    refusal below comes from the one field changed)."""
    import tomli_w

    data = _scenario_dict(_excavator_spec())
    data["trajectory"]["joint"] = [{"kind": "constant", "offset_deg": v}
                                   for v in (15.0, -95.0, -60.0)]
    (tmp_path / "s.toml").write_text(tomli_w.dumps(data))
    sc = load_scenario(tmp_path / "s.toml")
    ref = get_model("excavator-3dof")
    got = get_model(sc.arm)
    np.testing.assert_array_equal(actuator_table(list(got.actuators)),
                                  actuator_table(list(ref.actuators)))


# field to change (on the excavator's table), its new value, the field the error must name
# and a word of the message
BAD_ARMS = {
    # diagonal positive, principal moments -0.5, 1, 2.5: not positive (semi)definite
    "non_pd_inertia": (("links", 2, "inertia_kg_m2"), [1.0, 1.0, 1.0, 1.5, 0.0, 0.0],
                       "arm.links.2.inertia_kg_m2", "positive semidefinite"),
    "triangle": (("links", 3, "inertia_kg_m2"), [1.0, 0.1, 0.1, 0.0, 0.0, 0.0],
                 "arm.links.3.inertia_kg_m2", "triangle inequality"),
    # the boom needs 0.452 m of stroke from q_min to q_max
    "stroke_too_short": (("actuators", 0, "stroke_m"), 0.40, "arm.actuators.0.q_max_deg",
                         "outside the cylinder's stroke"),
    # fully retracted longer than the pivot distance at q_min (0.431 m)
    "retracted_too_long": (("actuators", 0, "retracted_length_m"), 0.45,
                           "arm.actuators.0.q_min_deg", "shorter than fully retracted"),
    # the bucket cylinder's rod side sweeps A2 * 0.246 m = 3.1e-4 m^3 over the range (the
    # head side cannot empty: x_a >= 0 inside the stroke)
    "chamber_2_empties": (("actuators", 2, "dead_volume_2_m3"), 2e-4,
                          "arm.actuators.2.dead_volume_2_m3", "volume reaches zero"),
}


@pytest.mark.parametrize("case", sorted(BAD_ARMS))
def test_bad_arm_exits_2_naming_the_field(tmp_path, case):
    """Each physically wrong arm is refused by `hydroftc run` and `hydroftc analyze`:
    exit 2, one line starting with the field path, before any simulation."""
    path, value, field, words = BAD_ARMS[case]
    spec = _excavator_spec()
    node = spec
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    err = _cli_refuses(tmp_path, spec)
    assert err.startswith(field + ":"), err
    assert words in err, err


def test_joint_range_inside_the_stroke_is_accepted():
    """The stroke check is not an artefact of rounding: the boom's range needs 0.4522 m;
    a 0.4523 m stroke passes, 0.4521 m is refused, and a retracted length just below the
    length at q_min passes while the range then needs the stroke from there."""
    spec = _excavator_spec()
    spec["actuators"][0]["stroke_m"] = 0.4523
    build_model(ArmSpec.model_validate(spec))
    spec["actuators"][0]["stroke_m"] = 0.4521
    with pytest.raises(ValueError, match=r"^actuators\.0\.q_max_deg: 60\.00 deg"):
        build_model(ArmSpec.model_validate(spec))
    spec["actuators"][0]["stroke_m"] = 0.47
    spec["actuators"][0]["retracted_length_m"] = 0.42
    m = build_model(ArmSpec.model_validate(spec))
    assert m.actuators[0].retracted_length == 0.42
    spec["actuators"][0]["stroke_m"] = 0.46  # 0.42 + 0.46 < 0.8829 m at q_max
    with pytest.raises(ValueError, match=r"^actuators\.0\.q_max_deg"):
        build_model(ArmSpec.model_validate(spec))


def test_cylinder_with_a_negative_moment_arm_retracts_at_q_max():
    """A cylinder that shortens as q grows (q + phi in (180, 360) deg) is fully retracted
    at q_max: the default retracted length is the shortest over the range, x_a >= 0."""
    spec = _excavator_spec()
    spec["actuators"][0].update(phi_deg=-75.0, q_min_deg=-60.0, q_max_deg=30.0)
    del spec["actuators"][0]["stroke_m"]
    m = build_model(ArmSpec.model_validate(spec))
    r = actuator_table(list(m.actuators))[0]
    xa = np.array([_geometry_py(r, q)[0] for q in np.linspace(r[H_QMIN], r[H_QMAX], 101)])
    assert xa[-1] == pytest.approx(0.0, abs=1e-12) and np.all(xa >= -1e-12)
    assert np.all(np.diff(xa) < 0)


def _strip_inertia(text, link):
    head, _, rest = text.partition(f'<link name="{link}">')
    body, _, tail = rest.partition("</link>")
    import re

    return head + f'<link name="{link}">' + re.sub(r"<inertia [^>]*/>", "", body) + \
        "</link>" + tail


def _zero_inertia(text, link):
    head, _, rest = text.partition(f'<link name="{link}">')
    body, _, tail = rest.partition("</link>")
    import re

    body = re.sub(r"<inertia [^>]*/>", '<inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" '
                  'iyz="0"/>', body)
    return head + f'<link name="{link}">' + body + "</link>" + tail


def _no_inertial(text, link):
    head, _, rest = text.partition(f'<link name="{link}">')
    _, _, tail = rest.partition("</link>")
    return head + f'<link name="{link}"/>' + tail


def _bad_tensor(text, link):
    head, _, rest = text.partition(f'<link name="{link}">')
    body, _, tail = rest.partition("</link>")
    import re

    body = re.sub(r"<inertia [^>]*/>", '<inertia ixx="1" iyy="0.1" izz="0.1" ixy="0" ixz="0" '
                  'iyz="0"/>', body)
    return head + f'<link name="{link}">' + body + "</link>" + tail


def _no_mass(text, link):
    head, _, rest = text.partition(f'<link name="{link}">')
    body, _, tail = rest.partition("</link>")
    import re

    return head + f'<link name="{link}">' + re.sub(r"<mass [^>]*/>", "", body) + \
        "</link>" + tail


URDF_BAD = {
    "no_mass_element": (_no_mass, "has <inertial> without <mass"),
    "no_inertia_element": (_strip_inertia, "has a mass but no <inertia>"),
    "zero_inertia": (_zero_inertia, "has a zero inertia tensor"),
    "no_inertial": (_no_inertial, "has no <inertial> mass and inertia"),
    "not_a_rigid_body": (_bad_tensor, "triangle inequality"),
}


@pytest.mark.parametrize("case", sorted(URDF_BAD))
def test_urdf_without_inertia_exits_2_naming_the_link(tmp_path, case):
    """A URDF whose moving link has no inertia, a zero inertia tensor, no <inertial> at all
    or a tensor that is no rigid body's is refused through the CLI (exit 2, ``arm.urdf``,
    the link named) instead of giving zero (or wrong) inertial torques. The unmodified
    URDF is accepted (the control)."""
    mutate, words = URDF_BAD[case]
    text = random_urdf(np.random.default_rng(7), 3)
    (tmp_path / "r.urdf").write_text(text)
    acts = [{"kind": "rotary", "area_1": 1e-4, "area_2": 1e-4, "q_min_deg": -100.0,
             "q_max_deg": 100.0} for _ in range(3)]
    arm = {"urdf": str(tmp_path / "r.urdf"), "actuators": acts}
    data = _scenario_dict(arm)
    assert parse_scenario(data) is not None
    check(parse_scenario(data))  # the control
    (tmp_path / "r.urdf").write_text(mutate(text, "l1"))
    err = _cli_refuses(tmp_path, arm)
    assert err.startswith("arm.urdf: link 'l1'"), err
    assert words in err, err
    # the tool link (fixed below l2) is checked too, and a massless frame is not refused
    (tmp_path / "r.urdf").write_text(_zero_inertia(text, "tool"))
    with pytest.raises(ValueError, match="link 'tool' has a zero inertia tensor"):
        load_urdf_chain(tmp_path / "r.urdf")
    load_urdf_chain(text=_no_inertial(text, "tool"))


# ---- an arm in TOML = the same arm from SerialArm.from_dh = its URDF twin = pinocchio -----
def _random_dh_deg(rng, n):
    """A general standard-DH chain in the units of a machine file: every alpha, d, theta
    offset non-zero, COMs off every axis, full inertia tensors (products of inertia),
    viscous friction."""
    sign = rng.choice([-1.0, 1.0], n)
    return dict(a=rng.uniform(0.05, 0.6, n) * sign, alpha_deg=rng.uniform(10.0, 170.0, n) * sign,
                d=rng.uniform(0.05, 0.4, n) * rng.choice([-1.0, 1.0], n),
                off_deg=rng.uniform(10.0, 170.0, n) * rng.choice([-1.0, 1.0], n),
                mass=rng.uniform(0.5, 6.0, n), com=rng.uniform(-0.3, 0.3, (n, 3)),
                inertia=np.stack([(I + I.T) / 2 for I in (random_inertia(rng)
                                                          for _ in range(n))]),
                damping=rng.uniform(0.1, 2.0, n))


def _links_table(p, locked=None):
    locked = locked or {}
    return [{"name": f"j{i}", "a_m": float(p["a"][i]), "alpha_deg": float(p["alpha_deg"][i]),
             "d_m": float(p["d"][i]), "theta_offset_deg": float(p["off_deg"][i]),
             "mass_kg": float(p["mass"][i]), "com_m": [float(v) for v in p["com"][i]],
             "inertia_kg_m2": [float(p["inertia"][i][r, c]) for r, c in
                               ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))],
             "damping_N_m_s_per_rad": float(p["damping"][i]),
             **({"locked_deg": locked[i]} if i in locked else {})}
            for i in range(len(p["a"]))]


def _rotary(n):
    return [{"kind": "rotary", "area_1": 1e-4, "area_2": 1e-4, "q_min_deg": -170.0,
             "q_max_deg": 170.0} for _ in range(n)]


def _scenario_file(tmp_path, arm, n):
    import tomli_w

    data = _scenario_dict(arm)
    data["trajectory"]["joint"] = [{"kind": "constant", "offset_deg": 0.0}] * n
    path = tmp_path / "s.toml"
    path.write_text(tomli_w.dumps(data))
    return path


GRAVITY = (1.2, -0.7, -9.7)  # tilted: every component acts


def test_toml_arm_is_the_from_dh_arm(tmp_path, rng):
    """A general 5-link arm (non-zero alpha, d and theta offsets, off-axis COMs, full
    inertia tensors, friction, a tilted gravity, link 3 locked at 37 deg) written as a
    machine TOML file and read through a scenario gives bitwise the same M, C, G, J and
    fk as `SerialArm.from_dh` on the same numbers (rad = deg2rad of the file's degrees),
    at random q, qd; and the same damping."""
    import tomli_w

    from hydroftc.scenario import arm_model

    n = 5
    p = _random_dh_deg(rng, n)
    machine = {"name": "general", "gravity_m_per_s2": list(GRAVITY),
               "links": _links_table(p, locked={2: 37.0}), "actuators": _rotary(n - 1)}
    (tmp_path / "general.toml").write_text(tomli_w.dumps(machine))
    model = arm_model(load_scenario(_scenario_file(tmp_path, "general.toml", n - 1)))
    assert model.joint_names == ("j0", "j1", "j3", "j4")
    ref = SerialArm.from_dh(a=p["a"], alpha=np.deg2rad(p["alpha_deg"]), d=p["d"],
                            theta_offset=np.deg2rad(p["off_deg"]), mass=p["mass"],
                            com=p["com"], inertia=p["inertia"], gravity=GRAVITY,
                            damping=p["damping"]).lock({2: float(np.deg2rad(37.0))})
    got = model.arm
    assert got.n == ref.n == n - 1
    for a, b in zip(got.data, ref.data, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(got.joint_damping(), ref.joint_damping())
    assert np.all(got.joint_damping() > 0)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, n - 1)
        qd = rng.uniform(-2.0, 2.0, n - 1)
        np.testing.assert_array_equal(got.mass_matrix(q), ref.mass_matrix(q))
        np.testing.assert_array_equal(got.coriolis(q, qd), ref.coriolis(q, qd))
        np.testing.assert_array_equal(got.gravity_torque(q), ref.gravity_torque(q))
        np.testing.assert_array_equal(got.jacobian(q), ref.jacobian(q))
        np.testing.assert_array_equal(got.fk(q), ref.fk(q))
        # a non-trivial arm: every term is present
        assert np.min(np.abs(ref.coriolis(q, qd) @ qd)) > 0
        assert np.min(np.abs(ref.gravity_torque(q))) > 0


def _dh_urdf(p):
    """The URDF twin of a standard-DH chain: joint i (axis z of DH frame i-1, origin rpy =
    its theta offset) moves a massless rotor link, a fixed joint Tz(d) Tx(a) Rx(alpha)
    carries DH frame i, link ``f<i>`` with link i's mass, COM and inertia; the tip is the
    last DH frame's origin."""
    parts = ['<robot name="twin">', '<link name="base"/>']
    parent = "base"
    for i in range(len(p["a"])):
        I = p["inertia"][i]
        parts.append(f'<joint name="j{i}" type="revolute"><parent link="{parent}"/>'
                     f'<child link="r{i}"/><origin xyz="0 0 0" rpy="0 0 '
                     f'{np.deg2rad(p["off_deg"][i]):.17g}"/><axis xyz="0 0 1"/>'
                     '<limit lower="-2.9" upper="2.9" effort="1" velocity="1"/></joint>')
        parts.append(f'<link name="r{i}"/>')
        parts.append(f'<joint name="fix{i}" type="fixed"><parent link="r{i}"/>'
                     f'<child link="f{i}"/><origin xyz="{p["a"][i]:.17g} 0 {p["d"][i]:.17g}" '
                     f'rpy="{np.deg2rad(p["alpha_deg"][i]):.17g} 0 0"/></joint>')
        parts.append(_link(f"f{i}", p["mass"][i], p["com"][i], [0.0, 0.0, 0.0], I))
        parent = f"f{i}"
    parts.append("</robot>")
    return "\n".join(parts)


def test_toml_arm_and_its_urdf_twin_agree_with_pinocchio(tmp_path, rng):
    """The same general 5-DOF arm as a TOML machine (DH) and as a URDF file (each through
    a scenario) and pinocchio's model of that URDF: M (CRBA), C qd and inverse dynamics
    (RNEA), G, the tip's position Jacobian and fk agree to 1e-9 at random q, qd, qdd,
    with a tilted gravity."""
    pin = pytest.importorskip("pinocchio")
    import tomli_w

    from hydroftc.scenario import arm_model

    n = 5
    p = _random_dh_deg(rng, n)
    p["damping"] = np.zeros(n)  # pinocchio's RNEA has no joint friction
    text = _dh_urdf(p)
    (tmp_path / "twin.urdf").write_text(text)
    machine = {"name": "general", "gravity_m_per_s2": list(GRAVITY),
               "links": _links_table(p), "actuators": _rotary(n)}
    (tmp_path / "general.toml").write_text(tomli_w.dumps(machine))
    toml_arm = arm_model(load_scenario(_scenario_file(tmp_path, "general.toml", n))).arm
    twin = arm_model(load_scenario(_scenario_file(
        tmp_path, {"urdf": "twin.urdf", "gravity_m_per_s2": list(GRAVITY),
                   "actuators": _rotary(n)}, n)))
    assert twin.joint_names == tuple(f"j{i}" for i in range(n))
    urdf_arm = twin.arm
    model = pin.buildModelFromXML(text)
    model.gravity.linear = np.array(GRAVITY)
    data = model.createData()
    fid = model.getFrameId(f"f{n - 1}")
    tol = dict(rtol=1e-9, atol=1e-9)
    for _ in range(8):
        q = rng.uniform(-np.pi, np.pi, n)
        qd = rng.uniform(-2.0, 2.0, n)
        qdd = rng.uniform(-5.0, 5.0, n)
        M_ref = pin.crba(model, data, q)
        M_ref = np.triu(M_ref) + np.triu(M_ref, 1).T
        g_ref = pin.computeGeneralizedGravity(model, data, q)
        c_ref = pin.rnea(model, data, q, qd, np.zeros(n)) - g_ref
        tau_ref = pin.rnea(model, data, q, qd, qdd)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        J_ref = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        x_ref = data.oMf[fid].translation
        for arm in (toml_arm, urdf_arm):
            np.testing.assert_allclose(arm.mass_matrix(q), M_ref, **tol)
            np.testing.assert_allclose(arm.coriolis(q, qd) @ qd, c_ref, **tol)
            np.testing.assert_allclose(arm.gravity_torque(q), g_ref, **tol)
            np.testing.assert_allclose(arm.inverse_dynamics(q, qd, qdd), tau_ref, **tol)
            np.testing.assert_allclose(arm.jacobian(q), J_ref, **tol)
            np.testing.assert_allclose(arm.fk(q), x_ref, **tol)
        np.testing.assert_allclose(toml_arm.coriolis(q, qd), urdf_arm.coriolis(q, qd), **tol)

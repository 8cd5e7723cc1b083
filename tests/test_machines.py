"""Machines as data (model/machines.py, model/urdf.py): the description -> model path
against the hand-built paper arm, URDF against pinocchio's own parser, scenario arm fields
(names, files, inline tables, URDF) with field paths in errors, and the physics of the
bundled cylinder machine (hydraulic natural frequency, statics)."""

import copy
import dataclasses

import numpy as np
import pytest

from conftest import random_inertia
from hydroftc.model.arm import SerialArm
from hydroftc.model.environment import Wall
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
from hydroftc.model.plant import make_plant_work, nb_rk4_step, state_slices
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


def test_excavator_boom_hydraulic_natural_frequency():
    """The oil spring of the boom cylinder with the valve closed, gravity off and the arm
    and bucket fixed: K_h = beta (A1^2/V1 + A2^2/V2) J_a^2 (with A1 P1 = A2 P2, so the
    geometric stiffness term vanishes), omega_h = sqrt(K_h / J), J = M(q0)[0, 0]
    (full plant RK4, u = 0, leakage off). For the machine: a few Hz, as mini excavators."""
    model = get_model("excavator-3dof")
    d = model.arm.data
    # a 1-DOF arm: the boom carrying the arm and bucket rigidly at q_arm, q_bucket
    q0 = np.deg2rad([15.0, -90.0, -60.0])
    arm1 = SerialArm(d._replace(gravity=np.zeros(3))).lock({1: q0[1], 2: q0[2]})
    assert arm1.n == 1
    tab = actuator_table([dataclasses.replace(model.actuators[0], leakage=0.0)])
    r = tab[0]
    xa, ja = _geometry_py(r, q0[0])
    v1, v2 = r[H_V10] + r[H_A1] * xa, r[H_V20] - r[H_A2] * xa
    J = arm1.mass_matrix(q0[:1])[0, 0]
    omega = np.sqrt(r[H_BETA] * (r[H_A1] ** 2 / v1 + r[H_A2] ** 2 / v2) * ja**2 / J)
    assert 2 * np.pi * 2.0 < omega < 2 * np.pi * 20.0
    env = Wall(enabled=False).array()
    pw = make_plant_work(arm1.data, 1)
    sl = state_slices(1)
    x = np.zeros(4)
    x[sl["q"]] = q0[0]
    x[sl["qd"]] = 1e-2
    x[sl["p1"]] = 50e5
    x[sl["p2"]] = 50e5 * r[H_A1] / r[H_A2]
    u = np.zeros(1)
    dt = 1e-4
    nstep = 20000  # 2 s
    qd = np.empty(nstep + 1)
    qd[0] = x[1]
    for k in range(nstep):
        nb_rk4_step(arm1.data, tab, env, pw, x, u, dt)
        qd[k + 1] = x[1]
    assert pw.flag[0] == 0
    t = np.arange(nstep + 1) * dt
    s = np.sign(qd)
    idx = np.nonzero(s[:-1] * s[1:] < 0)[0]
    tz = t[idx] - qd[idx] * dt / (qd[idx + 1] - qd[idx])
    assert len(tz) >= 10
    period = 2 * (tz[-1] - tz[0]) / (len(tz) - 1)
    assert 2 * np.pi / period == pytest.approx(omega, rel=5e-3)
    # undamped (no leakage, no friction): the velocity amplitude stays at its start value
    assert np.max(np.abs(qd[-5000:])) == pytest.approx(1e-2, rel=1e-2)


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

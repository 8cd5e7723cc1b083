"""The slow encoder-fault limit set by model error (analysis/limits.py, issue 13 item 2)."""

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from hydroftc.analysis.limits import (
    PathSamples,
    Uncertainty,
    _noisy_bound,
    scenario_limit,
    sensitivities,
    slow_fault_limit,
)
from hydroftc.cli import app
from hydroftc.model.arm import L_COM, L_INERTIA, L_MASS, SerialArm
from hydroftc.model.library import paper_3dof
from hydroftc.scenario import load_scenario

M, L, G = 3.0, 0.8, 9.81
MASS_ONLY = Uncertainty(mass_rel=0.1, com_m=0.0, wall_stiffness_rel=0.0)


def pendulum() -> SerialArm:
    """Point mass m at distance l, joint axis horizontal: ``tau = m l^2 q'' + m g l cos q``."""
    return SerialArm.from_dh(a=[L], alpha=[0.0], d=[0.0], theta_offset=[0.0], mass=[M],
                             com=[[0.0, 0.0, 0.0]], inertia=np.zeros((1, 3, 3)),
                             gravity=(0.0, -G, 0.0))


def test_pendulum_model_is_the_closed_form():
    arm = pendulum()
    for q, qdd in ((0.3, 0.0), (1.1, 2.0), (-0.7, -1.5)):
        tau = arm.inverse_dynamics([q], [0.0], [qdd])[0]
        assert tau == pytest.approx(M * L**2 * qdd + M * G * L * np.cos(q), rel=1e-12)


def _const_path(q0, N=20):
    t = np.linspace(0.0, 1.0, N)
    return PathSamples.make(t, np.full((N, 1), q0))


# (a) zero uncertainty, zero limit
def test_zero_uncertainty_gives_zero_limit():
    z = Uncertainty(mass_rel=0.0, com_m=0.0, wall_stiffness_rel=0.0, wall_offset_m=0.0)
    r = slow_fault_limit(pendulum(), _const_path(0.6), uncertainty=z)
    assert r["limit"][0] == 0.0 and r["nominal_bias"][0] == 0.0
    sc = load_scenario("case1")
    rep = scenario_limit(sc, z, n_samples=41)
    assert rep["limit_deg"] == [0.0, 0.0] and rep["nominal_bias_deg"] == [0.0, 0.0]


# (b) linear in the half-widths
def test_limit_scales_linearly_with_the_half_width():
    sc = load_scenario("case1")
    base = Uncertainty(mass_rel=0.05, com_m=0.004)
    r1 = scenario_limit(sc, base, n_samples=41)
    r3 = scenario_limit(sc, base.scaled(3.0), n_samples=41)
    assert r1["limit_deg"][1] > 0.5  # the COM of the last link: a real limit
    for key in ("limit_deg", "nominal_bias_deg"):
        a, b = np.array(r1[key]), np.array(r3[key])
        np.testing.assert_allclose(b, 3.0 * a, rtol=1e-6, atol=1e-9)
    c = slow_fault_limit(pendulum(), _const_path(0.6), uncertainty=MASS_ONLY)
    d = slow_fault_limit(pendulum(), _const_path(0.6), uncertainty=MASS_ONLY.scaled(0.3))
    assert d["limit"][0] == pytest.approx(0.3 * c["limit"][0], rel=1e-9)


# (c) sensitivities against finite differences of the model torque
def _torque(arm, q, qd, qdd):
    return arm.inverse_dynamics(q, qd, qdd) + arm.joint_damping() * qd


def test_sensitivities_match_finite_differences_of_the_model_torque():
    model = paper_3dof()
    arm = model.arm
    rng = np.random.default_rng(3)
    N = 4
    q = rng.uniform(-1.0, 1.5, (N, 2))
    qd = rng.uniform(-1.0, 1.0, (N, 2))
    qdd = rng.uniform(-3.0, 3.0, (N, 2))
    path = PathSamples.make(np.arange(N) * 0.1, q, qd, qdd)
    unc = Uncertainty(mass_rel=0.1, com_m=0.01)
    s = sensitivities(arm, path, uncertainty=unc, actuators=model.actuators)
    Sf, St, names = s["S_f"], s["S_theta"], s["names"]
    h = 1e-6
    for k in range(N):
        for j in range(2):
            dq = np.zeros(2)
            dq[j] = h
            # an independent one-sided, second-order difference
            fd = (-3 * _torque(arm, q[k], qd[k], qdd[k]) + 4 * _torque(arm, q[k] + dq, qd[k],
                  qdd[k]) - _torque(arm, q[k] + 2 * dq, qd[k], qdd[k])) / (2 * h)
            np.testing.assert_allclose(Sf[k, :, j], fd, rtol=1e-5, atol=1e-6)
    # parameters: a finite change of the half-width against S_theta times it
    for c, name in enumerate(names):
        link = arm.data.link.copy()
        i = int(name.rsplit("link", 1)[1]) - 1
        if name.startswith("mass_scale"):
            link[i, L_MASS] *= 1.1
            link[i, L_INERTIA:L_INERTIA + 9] *= 1.1
            step = 0.1
        else:
            ax = "xyz".index(name.split("_")[1])
            link[i, L_COM + ax] += 0.01
            step = 0.01
        pert = SerialArm(arm.data._replace(link=link))
        for k in range(N):
            d = _torque(pert, q[k], qd[k], qdd[k]) - _torque(arm, q[k], qd[k], qdd[k])
            lin = St[k, :, c] * step
            # masses: exact (linear); COM: the quadratic parallel-axis term is O(step^2)
            tol = 1e-9 if name.startswith("mass") else 0.02 * (np.abs(d).max() + 1e-3)
            np.testing.assert_allclose(lin, d, atol=tol)


# (d) the single pendulum, closed forms
def test_pendulum_constant_pose_closed_form():
    e = 0.1
    for q0 in (0.3, 0.6, 1.2, -0.9):
        r = slow_fault_limit(pendulum(), _const_path(q0), uncertainty=MASS_ONLY)
        closed = e * M * G * L * abs(np.cos(q0)) / (M * G * L * abs(np.sin(q0)))
        # at one pose the fault and the mass are indistinguishable: any estimator errs so
        assert r["limit"][0] == pytest.approx(closed, rel=1e-6)
        assert r["nominal_bias"][0] == pytest.approx(closed, rel=1e-6)


def test_pendulum_sinusoidal_path_least_squares_average():
    e = 0.1
    t = np.linspace(0.0, 5.0, 201)
    w = 2 * np.pi * 0.2
    q = 0.6 + 0.5 * np.sin(w * t)
    qdd = -0.5 * w**2 * np.sin(w * t)
    # quasi-static samples: S_f = -m g l sin q, S_m = m g l cos q (per unit relative mass)
    Sf, Sm = -M * G * L * np.sin(q), M * G * L * np.cos(q)
    closed = e * abs(np.sum(Sf * Sm)) / np.sum(Sf * Sf)
    r = slow_fault_limit(pendulum(), PathSamples.make(t, q[:, None]), uncertainty=MASS_ONLY)
    assert r["nominal_bias"][0] == pytest.approx(closed, rel=1e-6)
    # along the path sin q and cos q are independent: fault and mass are separable
    assert r["limit"][0] == 0.0
    # with the inertial term: S_m = m (l^2 q'' + g l cos q), S_f unchanged (M constant)
    Sm = M * (L**2 * qdd + G * L * np.cos(q))
    closed = e * abs(np.sum(Sf * Sm)) / np.sum(Sf * Sf)
    path = PathSamples.make(t, q[:, None], (0.5 * w * np.cos(w * t))[:, None], qdd[:, None])
    r = slow_fault_limit(pendulum(), path, uncertainty=MASS_ONLY)
    assert r["nominal_bias"][0] == pytest.approx(closed, rel=1e-6)
    assert r["limit"][0] == 0.0
    # noise-free, even a 0.05 s window (3 samples) separates them: the exact bound is
    # discontinuous; with torque noise the short window cannot, the whole path can
    rw = slow_fault_limit(pendulum(), path, uncertainty=MASS_ONLY, window_s=0.05)
    assert rw["limit"][0] == 0.0
    kw = {"uncertainty": MASS_ONLY, "torque_noise_Nm": 0.1, "sample_rate_hz": 1000.0}
    short = slow_fault_limit(pendulum(), path, window_s=0.05, **kw)["limit_noisy"][0]
    whole = slow_fault_limit(pendulum(), path, **kw)["limit_noisy"][0]
    assert whole < 1e-3 < 0.5 < short  # rad
    # the noisy two-point bound: at one pose it is the exact limit plus the noise term
    c = slow_fault_limit(pendulum(), _const_path(0.6), **kw)
    noise_only = 0.5 * 0.1 / (M * G * L * np.sin(0.6) * np.sqrt(20 * 1000.0 * 1.0 / 19))
    assert c["limit_noisy"][0] == pytest.approx(c["limit"][0] + noise_only, rel=1e-3)
    # ten times the noise: ten times the noise term on the whole path (no parameter part)
    ten = slow_fault_limit(pendulum(), path, **{**kw, "torque_noise_Nm": 1.0})
    assert ten["limit_noisy"][0] == pytest.approx(10 * whole, rel=1e-3)


def _noisy_instances(seed: int = 7):
    """(p, s, Q, k2, closed-form maximum) of ``p v + s sqrt(k2 - v Q v)`` with the box
    inactive: the maximum is ``kappa sqrt(p Q^-1 p + s^2)`` at ``v* = kappa Q^-1 p /
    sqrt(p Q^-1 p + s^2)``, kappa chosen so that ``|v*|_inf = 0.9``. Q's eigenvalues span
    eight decades, as the whitened residual maps of the noisy limit do."""
    rng = np.random.default_rng(seed)
    for k in (1, 2, 3, 5):
        for _ in range(15):
            U = np.linalg.qr(rng.normal(size=(k, k)))[0]
            Q = U @ np.diag(10.0 ** rng.uniform(-4.0, 4.0, k)) @ U.T
            p = rng.normal(size=k)
            s = 10.0 ** rng.uniform(-3.0, 1.0)
            Qi_p = np.linalg.solve(Q, p)
            m = np.sqrt(p @ Qi_p + s * s)
            kappa = 0.9 / np.max(np.abs(Qi_p / m))
            yield p, s, Q, kappa**2, kappa * m


def test_noisy_bound_is_the_maximum_of_its_concave_program():
    """The noisy limit of a joint is a maximum over the parameter errors the data cannot
    rule out: `_noisy_bound` reaches it to 1e-6 where it is known in closed form. SLSQP on
    the root with finite differences, the method before, stalled near the ellipsoid:
    `hydroftc analyze case1 --com-uncertainty 0.01 --pressure-noise 2e4` gave 0.0042 deg
    for joint2, where 0.52 deg is reached."""
    for p, s, Q, k2, closed in _noisy_instances():
        k = p.size
        got = _noisy_bound(p, s, Q, k2, (np.zeros(k), np.sign(p) * 0.5))
        assert got == pytest.approx(closed, rel=1e-6), (k, got, closed)
    # the box active (k = 1): the unconstrained v* = 9.9995 is cut at v = 1
    got = _noisy_bound(np.array([1.0]), 0.1, np.array([[0.01]]), 1.0, (np.zeros(1),))
    assert got == pytest.approx(1.0 + 0.1 * np.sqrt(0.99), rel=1e-9)
    # no start inside the ellipsoid: nothing is feasible, -inf
    assert _noisy_bound(np.ones(1), 0.1, np.eye(1), 0.25, (np.ones(1),)) == -np.inf


def test_limit_never_exceeds_the_nominal_bias():
    sc = load_scenario("case1")
    r = scenario_limit(sc, Uncertainty(com_m=0.01), n_samples=41)
    assert all(a <= b + 1e-12 for a, b in zip(r["limit_deg"], r["nominal_bias_deg"], strict=True))
    # a perpendicular COM error of the last link rotates its gravity torque exactly as an
    # offset of its joint does: about atan(0.01 / 0.1) for the 0.1 m COM of link 3
    assert r["limit_deg"][1] == pytest.approx(np.degrees(np.arctan(0.01 / 0.1)), rel=0.05)


# (e) unobservable where S_f is singular
def test_pendulum_horizontal_is_unobservable():
    # tau = m g l cos q: d tau / dq = -m g l sin q = 0 at q = 0 (the pendulum horizontal)
    r = slow_fault_limit(pendulum(), _const_path(0.0), uncertainty=MASS_ONLY)
    assert not r["observable"][0]
    assert np.isinf(r["limit"][0]) and np.isinf(r["nominal_bias"][0])
    # a path that leaves q = 0 is observable again
    t = np.linspace(0, 1, 11)
    r = slow_fault_limit(pendulum(), PathSamples.make(t, np.linspace(0, 0.5, 11)[:, None]),
                         uncertainty=MASS_ONLY)
    assert r["observable"][0] and np.isfinite(r["limit"][0])


def test_cli_reports_an_unobservable_joint_in_words(tmp_path):
    text = (Path(__file__).resolve().parents[1] / "src/hydroftc/scenarios/case1.toml").read_text()
    # link 3 horizontal (joint2 = 45, joint3 = -45 deg): gravity gives joint 3 no gradient
    text = text.replace('kind = "sinusoid"', 'kind = "constant"')
    text = text.replace("offset_deg = 45.0\namplitude_deg = 30.0\nfrequency_hz = 0.2\n"
                        "phase_deg = 45.0", "offset_deg = -45.0")
    p = tmp_path / "flat.toml"
    p.write_text(text)
    res = CliRunner().invoke(app, ["analyze", str(p)], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    assert "joint3: unobservable" in res.stdout
    assert "joint2: any estimator (noise-free)" in res.stdout
    rep = json.loads(CliRunner().invoke(app, ["analyze", str(p), "--json"]).stdout)
    lim = rep["slow_fault_limit"]
    assert lim["observable"] == [True, False] and lim["limit_deg"][1] is None


# (f) the bundled cases through the CLI, with units and options
def test_cli_analyze_reports_the_limit_with_units_and_options():
    r = CliRunner()
    rep = json.loads(r.invoke(app, ["analyze", "case1", "--json"]).stdout)
    lim = rep["slow_fault_limit"]
    assert rep["units"]["limit_deg"] == "deg" and "?" not in rep["units"].values()
    assert lim["uncertainty"] == {"mass_rel": 0.1, "com_m": 0.0, "leakage_scale": 2.0}
    assert len(lim["limit_deg"]) == 2 and all(np.isfinite(lim["nominal_bias_deg"]))
    rep2 = json.loads(r.invoke(app, ["analyze", "case1", "--json", "--mass-uncertainty",
                                     "0.2"]).stdout)["slow_fault_limit"]
    np.testing.assert_allclose(rep2["nominal_bias_deg"], 2 * np.array(lim["nominal_bias_deg"]),
                               rtol=1e-6)
    text = r.invoke(app, ["analyze", "case2", "--wall-stiffness-uncertainty", "0.3"]).stdout
    assert "wall stiffness +-30 %" in text and "joint3: any estimator (noise-free)" in text
    res = r.invoke(app, ["analyze", "case1", "--mass-uncertainty", "-1"])
    assert res.exit_code == 2 and "--mass-uncertainty" in res.stderr


def test_leakage_does_not_enter_the_bound():
    sc = load_scenario("case1")
    a = scenario_limit(sc, Uncertainty(leakage_scale=1.0), n_samples=41)
    b = scenario_limit(sc, Uncertainty(leakage_scale=10.0), n_samples=41)
    assert a["limit_deg"] == b["limit_deg"] and a["nominal_bias_deg"] == b["nominal_bias_deg"]


def test_wall_row_sensitivities_match_finite_differences():
    model = paper_3dof()
    arm = model.arm
    q0 = np.radians([30.0, -20.0])
    nrm = np.array([0.0, 0.0, 1.0])
    K_e = 5000.0
    offset = float(nrm @ arm.fk(q0)) + 0.004  # 4 mm into the wall

    def wall_force(q):
        return K_e * max(0.0, offset - nrm @ arm.fk(q))

    F = wall_force(q0) * nrm
    path = PathSamples.make([0.0], q0[None, :], force=F[None, :])
    unc = Uncertainty(mass_rel=0.1, wall_stiffness_rel=0.2, wall_offset_m=0.002)
    s = sensitivities(arm, path, uncertainty=unc, K_e=K_e, nrm=nrm, wall=True)
    h = 1e-7
    for j in range(2):
        dq = np.zeros(2)
        dq[j] = h
        fd = (wall_force(q0 + dq) - wall_force(q0 - dq)) / (2 * h)
        assert s["S_f"][0, 2, j] == pytest.approx(fd, rel=1e-6)
        # the torque rows hold the measured force fixed: d/dq of -J^T F is in them
        tp = _torque(arm, q0 + dq, np.zeros(2), np.zeros(2)) - arm.jacobian(q0 + dq).T @ F
        tm = _torque(arm, q0 - dq, np.zeros(2), np.zeros(2)) - arm.jacobian(q0 - dq).T @ F
        np.testing.assert_allclose(s["S_f"][0, :2, j], (tp - tm) / (2 * h), rtol=1e-5)
    names = s["names"]
    St = s["S_theta"][0]
    assert St[2, names.index("wall_stiffness_scale")] == pytest.approx(wall_force(q0))
    assert St[2, names.index("wall_offset_m")] == pytest.approx(K_e)
    assert np.all(St[:2, names.index("wall_offset_m")] == 0.0)  # not in the torque rows

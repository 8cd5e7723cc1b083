"""Hydraulic actuator model, eqs. (5)-(7) and (10): orifice law, bulk-modulus law, leakage,
hydraulic stiffness, the x3 decomposition and cylinder geometry."""

import dataclasses

import numpy as np
import pytest

from conftest import closed_valve_velocity, zero_crossing_omega
from hydroftc.model.arm import SerialArm
from hydroftc.model.hydraulics import (
    H_A1,
    H_A2,
    H_BETA,
    H_CD,
    H_KV,
    H_PS,
    H_PT,
    H_RHO,
    H_UMAX,
    H_V10,
    H_V20,
    H_W,
    ActuatorSpec,
    actuator_table,
    nb_chamber_rates,
    nb_geometry,
    nb_valve_flows,
    nb_valve_x3_rate,
    nb_x3_terms,
)
from hydroftc.model.library import paper_rotary

QC = np.deg2rad(45.0)  # q_center of paper_rotary


def _volumes(row, q):
    xa = q - QC
    return row[H_V10] + row[H_A1] * xa, row[H_V20] - row[H_A2] * xa


def _orifice_k(row, u):
    """Cd w x_v sqrt(2/rho) of eq. (7) with x_v = K_v u."""
    return row[H_CD] * row[H_W] * row[H_KV] * u * np.sqrt(2.0 / row[H_RHO])


# ---- valve flows (7) -------------------------------------------------------------------


@pytest.mark.parametrize("p1,p2", [(30e5, 70e5), (62e5, 41e5), (5e5, 95e5)])
@pytest.mark.parametrize("u", [0.37, -0.52, 1.0, -1.0])
def test_orifice_flow_matches_eq7(u, p1, p2):
    """Turbulent orifice law (7): for x_v > 0 Q1 = Cd w x_v sqrt(2/rho (Ps - P1)),
    Q2 = Cd w x_v sqrt(2/rho (P2 - Pt)); for x_v < 0 Q1 = Cd w x_v sqrt(2/rho (P1 - Pt)),
    Q2 = Cd w x_v sqrt(2/rho (Ps - P2)) (both negative: chamber 1 drains, chamber 2 fills)."""
    tab = actuator_table([paper_rotary(2e-4)])
    r = tab[0]
    ps, pt = r[H_PS], r[H_PT]
    k = _orifice_k(r, u)
    if u > 0:
        q1_ref, q2_ref = k * np.sqrt(ps - p1), k * np.sqrt(p2 - pt)
    else:
        q1_ref, q2_ref = k * np.sqrt(p1 - pt), k * np.sqrt(ps - p2)
    q1, q2 = nb_valve_flows(tab, 0, u, p1, p2)
    assert q1 == pytest.approx(q1_ref, rel=1e-12)
    assert q2 == pytest.approx(q2_ref, rel=1e-12)
    # direction: positive spool fills chamber 1 and empties chamber 2
    assert np.sign(q1) == np.sign(u) and np.sign(q2) == np.sign(u)
    # order of magnitude of Table 2: at u = 1 V, 50 bar drop, ~ 120 L/min
    if u == 1.0 and p1 == 30e5:
        assert 1.0e-3 < q1 < 3.0e-3  # m^3/s


def test_valve_saturates_at_u_max():
    """The spool stroke is limited: x_v = K_v sat(u, u_max), so flows at |u| > u_max equal
    those at +-u_max, and below u_max the flow is linear in u (orifice area ~ x_v)."""
    tab = actuator_table([paper_rotary(2e-4)])
    umax = tab[0, H_UMAX]
    p1, p2 = 40e5, 60e5
    for sgn in (1.0, -1.0):
        ref = nb_valve_flows(tab, 0, sgn * umax, p1, p2)
        for u in (1.5 * umax, 7.0 * umax, 1e6):
            assert nb_valve_flows(tab, 0, sgn * u, p1, p2) == pytest.approx(ref, rel=1e-15)
        half = nb_valve_flows(tab, 0, sgn * 0.5 * umax, p1, p2)
        assert half == pytest.approx((0.5 * ref[0], 0.5 * ref[1]), rel=1e-12)


def test_signed_root_gives_back_flow():
    """With the pressure above supply (P1 > Ps, u > 0) the orifice passes flow backwards,
    Q1 = -Cd w x_v sqrt(2/rho (P1 - Ps)), instead of the NaN of sqrt of a negative number;
    likewise P2 < Pt reverses Q2."""
    tab = actuator_table([paper_rotary(2e-4)])
    r = tab[0]
    u = 0.4
    k = _orifice_k(r, u)
    p1 = r[H_PS] + 20e5
    p2 = r[H_PT] - 0.5e5  # below tank, above the cavitation floor (0)
    q1, q2 = nb_valve_flows(tab, 0, u, p1, p2)
    assert np.isfinite(q1) and np.isfinite(q2)
    assert q1 == pytest.approx(-k * np.sqrt(p1 - r[H_PS]), rel=1e-12)
    assert q2 == pytest.approx(-k * np.sqrt(r[H_PT] - p2), rel=1e-12)
    # negative spool: P1 < Pt sucks oil from the tank line into chamber 1
    q1n, _ = nb_valve_flows(tab, 0, -u, r[H_PT] - 0.5e5, 50e5)
    assert q1n == pytest.approx(-k * -np.sqrt(0.5e5), rel=1e-12)
    assert q1n > 0


def test_orifice_laminar_region_continuous():
    """Inside |dp| < dp_lam the law is linear and it joins the square-root law
    continuously at dp = dp_lam (flow through a closed orifice with dp = 0 is zero)."""
    tab = actuator_table([paper_rotary(2e-4)])
    r = tab[0]
    lam = 1e3
    u = 0.3
    k = _orifice_k(r, u)
    ps = r[H_PS]
    for eps in (1e-6, -1e-6):
        q1, _ = nb_valve_flows(tab, 0, u, ps - lam * (1 + eps), 50e5)
        assert q1 == pytest.approx(k * np.sqrt(lam), rel=1e-5)
    q1, _ = nb_valve_flows(tab, 0, u, ps - 0.25 * lam, 50e5)
    assert q1 == pytest.approx(k * 0.25 * lam / np.sqrt(lam), rel=1e-12)
    q1, _ = nb_valve_flows(tab, 0, u, ps, 50e5)
    assert q1 == 0.0


# ---- continuity (6) ----------------------------------------------------------------------


@pytest.mark.parametrize("q", [QC, QC + 0.9, QC - 1.3])
@pytest.mark.parametrize("qd", [0.7, -1.9])
def test_closed_valve_pressure_rates_bulk_modulus(q, qd):
    """Continuity (6) with the valve closed and no leakage: P1' = -beta/V1 A1 q',
    P2' = +beta/V2 A2 q' (the oil is compressed by the swept volume only)."""
    tab = actuator_table([paper_rotary(2e-4, leakage=0.0)])
    r = tab[0]
    v1, v2 = _volumes(r, q)
    r1, r2 = nb_chamber_rates(tab, 0, q, qd, 0.0, 40e5, 60e5)
    assert r1 == pytest.approx(-r[H_BETA] / v1 * r[H_A1] * qd, rel=1e-12)
    assert r2 == pytest.approx(r[H_BETA] / v2 * r[H_A2] * qd, rel=1e-12)


@pytest.mark.parametrize("q0,dq", [(QC + 0.4, 0.004), (QC - 1.0, -0.006)])
def test_closed_valve_compression_integrates_to_log_law(q0, dq):
    """Linear bulk modulus, dP/dV = -beta/V (isothermal): moving the closed actuator by dq
    changes the pressures by dP1 = -beta ln(V1(q+dq)/V1(q)), dP2 = -beta ln(V2(q+dq)/V2(q)).
    The rates of (6) are integrated numerically (RK4) along q(t) = q0 + qd t."""
    tab = actuator_table([paper_rotary(2e-4, leakage=0.0)])
    r = tab[0]
    qd = 0.5 * np.sign(dq)
    T = dq / qd
    nstep = 400
    h = T / nstep
    p = np.array([45e5, 55e5])

    def rate(t, p):
        return np.array(nb_chamber_rates(tab, 0, q0 + qd * t, qd, 0.0, p[0], p[1]))

    t = 0.0
    for _ in range(nstep):
        k1 = rate(t, p)
        k2 = rate(t + h / 2, p + h / 2 * k1)
        k3 = rate(t + h / 2, p + h / 2 * k2)
        k4 = rate(t + h, p + h * k3)
        p = p + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += h
    v1a, v2a = _volumes(r, q0)
    v1b, v2b = _volumes(r, q0 + dq)
    dp1 = -r[H_BETA] * np.log(v1b / v1a)
    dp2 = -r[H_BETA] * np.log(v2b / v2a)
    assert abs(dp1) > 5e5  # a real compression of several bar
    assert p[0] - 45e5 == pytest.approx(dp1, rel=1e-9)
    assert p[1] - 55e5 == pytest.approx(dp2, rel=1e-9)


@pytest.mark.parametrize("q", [QC, QC + 1.2])
def test_leakage_equalises_chambers_exponentially(q):
    """Internal leakage Q_l = C_leak (P1 - P2) at fixed q and closed valve gives
    dp' = -C_leak beta (1/V1 + 1/V2) dp, i.e. dp(t) = dp0 exp(-t/T) with
    T = 1/(C_leak beta (1/V1 + 1/V2)); and the oil mass V1 P1 + V2 P2 (linearised) is
    conserved since the leak only moves oil from one chamber to the other."""
    tab = actuator_table([paper_rotary(2e-4, leakage=2e-12)])
    r = tab[0]
    v1, v2 = _volumes(r, q)
    T = 1.0 / (2e-12 * r[H_BETA] * (1 / v1 + 1 / v2))
    p = np.array([70e5, 30e5])
    m0 = v1 * p[0] + v2 * p[1]
    nstep = 600
    h = 3 * T / nstep

    def rate(p):
        return np.array(nb_chamber_rates(tab, 0, q, 0.0, 0.0, p[0], p[1]))

    for k in range(1, nstep + 1):
        k1 = rate(p)
        k2 = rate(p + h / 2 * k1)
        k3 = rate(p + h / 2 * k2)
        k4 = rate(p + h * k3)
        p = p + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        if k % 100 == 0:
            dp_ref = 40e5 * np.exp(-k * h / T)
            assert p[0] - p[1] == pytest.approx(dp_ref, rel=1e-2)
            assert p[0] - p[1] == pytest.approx(dp_ref, rel=1e-7)
            assert v1 * p[0] + v2 * p[1] == pytest.approx(m0, rel=1e-12)


# ---- hydraulic stiffness ----------------------------------------------------------------


def _one_dof_arm():
    """One link rotating about the vertical base z axis: gravity gives no torque."""
    m, L, rad = 5.0, 0.5, 0.03
    inertia = np.diag([0.5 * m * rad**2, m * (3 * rad**2 + L**2) / 12, m * (3 * rad**2 + L**2) / 12])
    return SerialArm.from_dh(a=[L], alpha=[0.0], d=[0.0], theta_offset=[0.0], mass=[m],
                             com=[[-L / 2, 0.0, 0.0]], inertia=inertia[None],
                             gravity=(0.0, 0.0, -9.81))


@pytest.mark.parametrize("q0", [QC, QC + 1.0])
def test_hydraulic_natural_frequency(q0):
    """Oil-spring resonance of a closed rotary actuator: the trapped oil is a torsional
    spring K_h = beta A^2 (1/V1 + 1/V2), so small oscillations have
    omega_h = sqrt(beta A^2 (1/V1 + 1/V2) / J), J = M(q0) (full plant RK4, u = 0)."""
    arm = _one_dof_arm()
    assert abs(arm.gravity_torque([q0])[0]) < 1e-12
    tab = actuator_table([paper_rotary(2e-4, leakage=0.0)])
    r = tab[0]
    J = arm.mass_matrix([q0])[0, 0]
    v1, v2 = _volumes(r, q0)
    omega = np.sqrt(r[H_BETA] * r[H_A1] ** 2 * (1 / v1 + 1 / v2) / J)
    dt = 5e-6
    qd = closed_valve_velocity(arm, tab, q0, 0.02, 50e5, 50e5, dt, 20000)  # 0.1 s
    omega_meas, crossings = zero_crossing_omega(qd, dt)
    assert crossings >= 20
    assert omega_meas == pytest.approx(omega, rel=2e-2)
    assert omega_meas == pytest.approx(omega, rel=2e-3)
    # undamped (no leakage, no friction): the velocity amplitude stays at its start value
    assert np.max(np.abs(qd[-5000:])) == pytest.approx(0.02, rel=1e-3)


# ---- x3 decomposition (10) --------------------------------------------------------------


@pytest.mark.parametrize("u", [0.43, -0.61])
@pytest.mark.parametrize("q,qd,p1,p2", [(QC + 0.3, 0.8, 35e5, 62e5), (QC - 1.1, -1.4, 71e5, 22e5)])
def test_x3_terms_consistent_with_chamber_rates(u, q, qd, p1, p2):
    """x3 = A1 P1 - A2 P2 (8) obeys x3' = f + g u - x_l (9)-(10), so f, g (for the spool
    direction sign(u)) and x_l must reproduce A1 P1' - A2 P2' of (6); also g u equals
    psi1 Q1 + psi2 Q2 with the flows of (7)."""
    tab = actuator_table([paper_rotary(2e-4)])  # with leakage
    r = tab[0]
    r1, r2 = nb_chamber_rates(tab, 0, q, qd, u, p1, p2)
    x3d = r[H_A1] * r1 - r[H_A2] * r2
    f, g, xl, psi = nb_x3_terms(tab, 0, q, qd, p1, p2, np.sign(u))
    assert f + g * u - xl == pytest.approx(x3d, rel=1e-9)
    assert g > 0  # the valve input always pushes x3 in the direction of u
    assert xl * (p1 - p2) > 0  # leakage reduces |x3| drive towards equal pressures
    assert g * u == pytest.approx(nb_valve_x3_rate(tab, 0, q, u, p1, p2), rel=1e-12)
    v1, v2 = _volumes(r, q)
    assert psi == pytest.approx(r[H_BETA] * r[H_A1] / v1 + r[H_BETA] * r[H_A2] / v2, rel=1e-12)


# ---- parameter checks -------------------------------------------------------------------


def test_dead_volume_too_small_rejected():
    """A chamber volume V10 + A1 x_a (or V20 - A2 x_a) that reaches zero inside the joint
    range is unphysical (infinite stiffness, (6) divides by zero) and is rejected."""
    spec = paper_rotary(2e-4)
    small = 0.5 * spec.area_1 * (spec.q_max - spec.q_min) / 2  # half the swept half-range
    with pytest.raises(ValueError, match="dead_volume_1"):
        actuator_table([dataclasses.replace(spec, dead_volume_1=small)])
    with pytest.raises(ValueError, match="dead_volume_2"):
        actuator_table([dataclasses.replace(spec, dead_volume_2=small)])
    # just enough volume is accepted
    ok = spec.area_1 * (spec.q_max - spec.q_min) / 2 * 1.01
    actuator_table([dataclasses.replace(spec, dead_volume_1=ok, dead_volume_2=ok)])


def test_negative_area_rejected():
    """Piston areas are positive; a negative area_1 is a ValueError naming area_1."""
    spec = paper_rotary(2e-4)
    with pytest.raises(ValueError, match="area_1"):
        actuator_table([dataclasses.replace(spec, area_1=-2e-4)])
    with pytest.raises(ValueError, match="area_2"):
        actuator_table([dataclasses.replace(spec, area_2=0.0)])


# ---- cylinder geometry --------------------------------------------------------------------


def _cylinder():
    return ActuatorSpec(
        kind="cylinder", area_1=1.53e-3, area_2=1.04e-3, dead_volume_1=5e-5,
        dead_volume_2=3e-4, leakage=0.0, valve_gain=1.2e-3, discharge_coeff=0.62,
        area_gradient=0.024, oil_density=800.0, bulk_modulus=1.25e9,
        supply_pressure=100e5, tank_pressure=1e5, u_max=1.0, q_min=-0.3, q_max=2.0,
        r1=0.30, r2=0.12, phi=0.4)


def test_cylinder_geometry_jacobian_is_derivative():
    """Cylinder kinematics (law of cosines): L = sqrt(r1^2 + r2^2 - 2 r1 r2 cos(q + phi)),
    x_a = L - |r1 - r2|, and J_a = dx_a/dq equals the central finite difference of x_a."""
    tab = actuator_table([_cylinder()])
    r1, r2, phi = 0.30, 0.12, 0.4
    h = 1e-6
    for q in np.linspace(-0.3, 2.0, 17):
        xa, ja = nb_geometry(tab, 0, q)
        L = np.sqrt(r1**2 + r2**2 - 2 * r1 * r2 * np.cos(q + phi))
        assert xa == pytest.approx(L - abs(r1 - r2), rel=1e-12, abs=1e-15)
        fd = (nb_geometry(tab, 0, q + h)[0] - nb_geometry(tab, 0, q - h)[0]) / (2 * h)
        assert ja == pytest.approx(fd, rel=1e-7, abs=1e-10)
    # fully retracted when the pivots align (q + phi = 0): x_a = 0, J_a = 0
    xa, ja = nb_geometry(tab, 0, -phi)
    assert xa == pytest.approx(0.0, abs=1e-12) and ja == pytest.approx(0.0, abs=1e-9)


def test_cylinder_torque_uses_jacobian_in_x3():
    """For a cylinder the swept volume rate is A dx_a/dq q', so (6) and (10) carry J_a:
    A1 P1' - A2 P2' = f + g u - x_l with f = -(A1 psi1 + A2 psi2) J_a q'."""
    tab = actuator_table([_cylinder()])
    q, qd, u, p1, p2 = 0.9, 0.6, -0.2, 55e5, 35e5
    _, ja = nb_geometry(tab, 0, q)
    r = tab[0]
    r1, r2 = nb_chamber_rates(tab, 0, q, qd, u, p1, p2)
    f, g, xl, _ = nb_x3_terms(tab, 0, q, qd, p1, p2, -1.0)
    assert xl == 0.0
    assert r[H_A1] * r1 - r[H_A2] * r2 == pytest.approx(f + g * u, rel=1e-9)
    # closed valve: P1' = -beta/V1 A1 J_a q'
    xa, _ = nb_geometry(tab, 0, q)
    v1 = r[H_V10] + r[H_A1] * xa
    r1c, _ = nb_chamber_rates(tab, 0, q, qd, 0.0, p1, p2)
    assert r1c == pytest.approx(-r[H_BETA] / v1 * r[H_A1] * ja * qd, rel=1e-12)

"""Wall model (1), rigid-body energy balance of (4), joint locking of the paper arm and the
plant integrator (4)-(7)."""

import numpy as np
import pytest

from conftest import random_arm
from hydroftc.engine.layout import W_FLAG, make_work, pack_params, work_views
from hydroftc.engine.physics import plant_rhs, rk4_step
from hydroftc.engine.runner import initial_state
from hydroftc.model.environment import Wall, nb_contact_force
from hydroftc.model.hydraulics import actuator_table, nb_torque
from hydroftc.model.library import paper_3dof
from hydroftc.model.plant import state_slices


def _force(env, X, V):
    F = np.zeros(3)
    pen = nb_contact_force(env, np.asarray(X, float), np.asarray(V, float), F)
    return F, pen


# ---- wall (1) ------------------------------------------------------------------------------


@pytest.mark.parametrize("normal", [(0.0, 0.0, 1.0), (1.0, -2.0, 0.5)])
def test_contact_force_is_spring_on_penetration(normal):
    """Unilateral spring wall (1): F_ext = 0 off the wall (n.X > offset) and
    F_ext = K_e p n with penetration p = offset - n.X in contact (no damping/friction)."""
    Ke, off = 3.0e4, 0.12
    env = Wall(normal=normal, offset=off, stiffness=Ke).array()
    n = np.asarray(normal) / np.linalg.norm(normal)
    base = off * n + np.array([0.3, 0.2, -0.1]) - (np.array([0.3, 0.2, -0.1]) @ n) * n
    V = np.array([0.05, -0.02, 0.01])
    for d in (1e-3, 0.2, 5.0):  # free space
        F, pen = _force(env, base + d * n, V)
        assert np.all(F == 0.0) and pen == pytest.approx(-d)
    for p in (1e-5, 2e-3, 0.03):
        F, pen = _force(env, base - p * n, V)
        assert pen == pytest.approx(p, rel=1e-9)
        np.testing.assert_allclose(F, Ke * p * n, rtol=1e-9, atol=1e-12)
    disabled = Wall(normal=normal, offset=off, stiffness=Ke, enabled=False).array()
    F, _ = _force(disabled, base - 0.01 * n, V)
    assert np.all(F == 0.0)


def test_contact_damping_never_pulls(rng):
    """A damped wall pushes harder while the tool moves into it (f_n = K_e p + D_e |v_n|)
    but never pulls: when separating, even fast, f_n = K_e p >= 0 (no adhesion)."""
    Ke, De = 2.0e4, 5.0e3
    env = Wall(normal=(0.0, 0.0, 1.0), offset=0.0, stiffness=Ke, damping=De).array()
    X = np.array([0.4, 0.0, -1e-4])  # 0.1 mm in
    F, _ = _force(env, X, [0.0, 0.0, 10.0])  # separating at 10 m/s: K p - D v would be < 0
    assert F[2] == pytest.approx(Ke * 1e-4, rel=1e-9)
    F, _ = _force(env, X, [0.0, 0.0, -0.01])  # approaching
    assert F[2] == pytest.approx(Ke * 1e-4 + De * 0.01, rel=1e-9)
    for _ in range(200):
        X = np.array([0.0, 0.0, -rng.uniform(0, 1e-2)])
        V = rng.normal(scale=3.0, size=3)
        F, _ = _force(env, X, V)
        assert F[2] >= 0.0


def test_contact_friction_opposes_sliding():
    """Coulomb friction on the wall: the tangential force opposes the tangential velocity,
    |F_t| -> mu f_n when sliding fast compared with v_eps, and it does not change f_n."""
    Ke, mu, veps = 1.0e4, 0.3, 1e-3
    n = np.array([0.0, 0.6, 0.8])
    env = Wall(normal=n, offset=0.0, stiffness=Ke, friction=mu, v_eps=veps).array()
    p = 2e-3
    X = -p * n
    fn = Ke * p
    for vt in ([0.2, 0.0, 0.0], [0.0, 0.8, -0.6], [-0.5, -0.4, 0.3]):
        vt = np.asarray(vt)
        vt = vt - (vt @ n) * n  # tangential part
        F, _ = _force(env, X, vt + 0.0 * n)
        Ft = F - (F @ n) * n
        assert F @ n == pytest.approx(fn, rel=1e-9)
        assert Ft @ vt < 0
        np.testing.assert_allclose(np.cross(Ft, vt), 0.0, atol=1e-9 * fn)
        assert np.linalg.norm(Ft) == pytest.approx(mu * fn, rel=1e-4)
    # at rest no friction force; slow sliding gives a smoothed (smaller) force
    F, _ = _force(env, X, np.zeros(3))
    np.testing.assert_allclose(F, fn * n, rtol=1e-12)
    F, _ = _force(env, X, [veps, 0.0, 0.0])
    assert np.linalg.norm(F - (F @ n) * n) == pytest.approx(mu * fn / np.sqrt(2), rel=1e-9)


# ---- rigid body energy (4) -----------------------------------------------------------------


def test_passive_arm_conserves_energy(rng):
    """A passive, frictionless chain (tau = 0, D = 0) is conservative: kinetic + potential
    energy 0.5 qd^T M qd - sum m_i g.c_i stays constant along solutions of (4). RK4 over
    the engine's compiled (4) (`model_acceleration` with zero actuator state and force),
    5 s at dt = 1e-4, random 3-joint chain; the energy from SerialArm."""
    from hydroftc.engine.physics import model_acceleration
    from hydroftc.model.library import paper_rotary

    arm = random_arm(rng, 3)
    assert np.all(arm.joint_damping() == 0.0)
    q = rng.uniform(-1.0, 1.0, 3)
    qd = rng.uniform(-1.0, 1.0, 3)
    zero = np.zeros(3)
    dt = 1e-4
    E0 = sum(arm.energy(q, qd))
    p = pack_params(arm, actuator_table([paper_rotary(2e-4)] * 3), Wall(enabled=False).array())
    w = make_work(p)

    def acc(q, qd):
        out = np.zeros(3)
        model_acceleration(p, w, q, qd, zero, zero, out)
        return out

    kin_seen = []
    err = 0.0
    for k in range(int(round(5.0 / dt))):
        a1 = acc(q, qd)
        v2 = qd + dt / 2 * a1
        a2 = acc(q + dt / 2 * qd, v2)
        v3 = qd + dt / 2 * a2
        a3 = acc(q + dt / 2 * v2, v3)
        v4 = qd + dt * a3
        a4 = acc(q + dt * v3, v4)
        q = q + dt / 6 * (qd + 2 * v2 + 2 * v3 + v4)
        qd = qd + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        if k % 250 == 0:
            kin, pot = arm.energy(q, qd)
            kin_seen.append(kin)
            err = max(err, abs(kin + pot - E0))
    # the motion really exchanges kinetic and potential energy
    assert max(kin_seen) - min(kin_seen) > 0.5 * abs(E0)
    assert err <= 1e-6 * abs(E0)
    assert err <= 1e-10 * abs(E0)  # observed ~2e-14: RK4 at this dt is far more accurate


# ---- paper arm -----------------------------------------------------------------------------


def test_paper_arm_joint1_locked_planar_fk():
    """Joint 1 of the paper arm is locked (Section V-A): two DOF moving in the X-Z plane,
    X = (L2 cos q2 + L3 cos(q2 + q3), 0, L2 sin q2 + L3 sin(q2 + q3)), L2 = 0.5, L3 = 0.2."""
    model = paper_3dof()
    assert model.arm.n == 2
    c = np.deg2rad(45.0)
    X = model.arm.fk([c, c])
    np.testing.assert_allclose(
        X, [0.5 * np.cos(c) + 0.2 * np.cos(2 * c), 0.0, 0.5 * np.sin(c) + 0.2 * np.sin(2 * c)],
        atol=1e-12)
    for q in ([0.3, -0.7], [1.2, 0.4]):
        X = model.arm.fk(q)
        np.testing.assert_allclose(
            X, [0.5 * np.cos(q[0]) + 0.2 * np.cos(sum(q)), 0.0,
                0.5 * np.sin(q[0]) + 0.2 * np.sin(sum(q))], atol=1e-12)


def _paper_plant():
    model = paper_3dof()
    tab = actuator_table(list(model.actuators))
    return model, tab


def test_initial_state_is_static_equilibrium():
    """The runner's initial pressures hold the pose: actuator torque (5)
    A1 P1 - A2 P2 = G(q0), so with a closed valve q'' = 0 at t = 0 in (4), and the pressures
    only drift by leakage (P1' = -beta/V1 C_leak (P1 - P2))."""
    model, tab = _paper_plant()
    n = 2
    q0 = np.deg2rad([40.0, 30.0])
    x = initial_state(model, q0)
    sl = state_slices(n)
    G = model.arm.gravity_torque(q0)
    for j in range(n):
        tau = nb_torque(tab, j, q0[j], x[sl["p1"]][j], x[sl["p2"]][j])
        assert tau == pytest.approx(G[j], rel=1e-12)
    p = pack_params(model.arm, tab, Wall(enabled=False).array())
    dx = np.zeros(4 * n)
    plant_rhs(p, make_work(p), x, np.zeros(n), dx)
    np.testing.assert_allclose(dx[sl["qd"]], 0.0, atol=1e-9)
    # only leakage: P1' has the sign of P2 - P1
    dp = x[sl["p1"]] - x[sl["p2"]]
    assert np.all(dx[sl["p1"]] * dp < 0)


def test_plant_contact_force_enters_as_jacobian_transpose():
    """Virtual work: the wall force F_ext acts on the joints as J^T F_ext in (4), so the
    plant's q'' equals SerialArm.forward_dynamics with tau from (5) and f_ext from (1)."""
    model, tab = _paper_plant()
    n = 2
    q0 = np.deg2rad([30.0, 40.0])
    X0 = model.arm.fk(q0)
    wall = Wall(normal=(0.0, 0.0, 1.0), offset=X0[2] + 2e-3, stiffness=5e4, damping=300.0,
                friction=0.2)
    env = wall.array()
    x = initial_state(model, q0)
    sl = state_slices(n)
    x[sl["qd"]] = [0.1, -0.3]
    p = pack_params(model.arm, tab, env)
    w = make_work(p)
    dx = np.zeros(4 * n)
    plant_rhs(p, w, x, np.array([0.1, -0.2]), dx)
    V = model.arm.jacobian(q0) @ x[sl["qd"]]
    F, pen = _force(env, X0, V)
    assert pen == pytest.approx(2e-3)
    # relative to |F|: the engine snaps cos(pi/2) to 0 (engine.layout), so the lateral
    # component is 0 where the unsnapped reference has 3e-15 N
    np.testing.assert_allclose(work_views(p, w)["F"], F, rtol=1e-12,
                               atol=1e-12 * np.abs(F).max())
    tau = np.array([nb_torque(tab, j, q0[j], x[sl["p1"]][j], x[sl["p2"]][j]) for j in range(n)])
    ref = model.arm.forward_dynamics(q0, x[sl["qd"]], tau, f_ext=F)
    free = model.arm.forward_dynamics(q0, x[sl["qd"]], tau)
    assert np.linalg.norm(ref - free) > 1.0  # the contact matters
    np.testing.assert_allclose(dx[sl["qd"]], ref, rtol=1e-9, atol=1e-9)


def test_plant_rk4_fourth_order_convergence():
    """Classical RK4 is 4th order: open-loop plant (4)-(7) with a constant small valve input
    for 0.05 s; halving dt (4e-5, 2e-5, 1e-5) divides the error against a dt = 5e-6
    reference by ~16 (> 8 required)."""
    model, tab = _paper_plant()
    env = Wall(enabled=False).array()
    q0 = np.deg2rad([40.0, 30.0])
    x0 = initial_state(model, q0)
    u = np.array([0.02, -0.015])

    p = pack_params(model.arm, tab, env)

    def sim(dt, T=0.05):
        x = x0.copy()
        w = make_work(p)
        for _ in range(int(round(T / dt))):
            rk4_step(p, w, x, u, dt)
        assert w[int(p[W_FLAG])] == 0
        return x

    ref = sim(5e-6)
    # the input really moves the arm and the chambers
    assert np.max(np.abs(ref[0:2] - q0)) > 5e-3
    scale = np.r_[np.ones(4), 1e5 * np.ones(4)]  # rad, rad/s, bar
    errs = [np.max(np.abs((sim(dt) - ref) / scale)) for dt in (4e-5, 2e-5, 1e-5)]
    assert errs[0] / errs[1] > 8
    assert errs[1] / errs[2] > 8
    assert errs[2] < 1e-6

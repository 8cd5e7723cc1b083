"""The flat-array engine: generic physics == the model modules, generated == generic.

Tolerance: 1e-12 relative to the size of each compared quantity (pinocchio-style cross-checks
of one algorithm against another). The generated modules go to a temporary cache folder.
"""

import inspect
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import random_arm, random_inertia
from hydroftc.engine import codegen, physics
from hydroftc.engine.layout import (
    P_ACTIVE,
    P_HYD,
    P_LINK,
    P_WALL,
    W_FLAG,
    W_TAU_DIST,
    make_work,
    pack_params,
    structure_key,
    work_block,
    work_views,
)
from hydroftc.model.arm import (
    L_COM,
    L_DAMP,
    L_INERTIA,
    L_MASS,
    L_WIDTH,
    W_O,
    W_R,
    SerialArm,
)
from hydroftc.model.environment import E_OFFSET, E_ON, Wall, nb_contact_force
from hydroftc.model.hydraulics import (
    H_CLEAK,
    H_PMAX,
    H_PMIN,
    H_UMAX,
    N_H,
    ActuatorSpec,
    actuator_table,
    nb_chamber_rates,
    nb_geometry,
    nb_torque,
    nb_valve_x3_rate,
    nb_x3_terms,
)
from hydroftc.model.library import paper_3dof, paper_rotary

RTOL = 1e-12


def close(a, b, rtol=RTOL):
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    scale = max(np.max(np.abs(b)), 1e-300)
    assert np.max(np.abs(a - b)) <= rtol * scale, (np.max(np.abs(a - b)), scale)


def close_state(a, b, n, rtol=RTOL):
    """State vectors: each group (q, qd, P1, P2) relative to its own size."""
    for g in range(4):
        close(a[g * n:(g + 1) * n], b[g * n:(g + 1) * n], rtol)


@pytest.fixture(autouse=True, scope="module")
def _cache(tmp_path_factory):
    old = os.environ.get("HYDROFTC_CACHE")
    os.environ["HYDROFTC_CACHE"] = str(tmp_path_factory.mktemp("hydroftc_cache"))
    yield
    if old is None:
        os.environ.pop("HYDROFTC_CACHE")
    else:
        os.environ["HYDROFTC_CACHE"] = old


def cylinder(phi=1.0):
    return ActuatorSpec(kind="cylinder", area_1=1.5e-3, area_2=1.0e-3, dead_volume_1=1e-4,
                        dead_volume_2=3.5e-4, leakage=3e-12, valve_gain=1.2e-3,
                        discharge_coeff=0.62, area_gradient=0.024, oil_density=800.0,
                        bulk_modulus=1.4e9, supply_pressure=160e5, tank_pressure=2e5, u_max=1.0,
                        q_min=-1.0, q_max=1.0, r1=0.3, r2=0.1, phi=phi)


def contact_wall(offset=0.0):
    return Wall(normal=(0.0, 0.0, 1.0), offset=offset, stiffness=2e4, damping=80.0,
                friction=0.3, v_eps=1e-3, enabled=True)


def case(name):
    """(arm, actuator table, wall array, joint ranges) of the named test structure."""
    rng = np.random.default_rng(7)
    if name == "paper":
        m = paper_3dof()
        return m.arm, actuator_table(list(m.actuators)), Wall(enabled=False).array()
    if name == "paper_wall":
        m = paper_3dof()
        return m.arm, actuator_table(list(m.actuators)), contact_wall().array()
    if name == "planar6":
        arm = _planar(rng, 6)
        return arm, actuator_table([paper_rotary(2e-4)] * 6), Wall(enabled=False).array()
    if name == "spatial6_cyl":
        arm = random_arm(rng, 6)
        acts = [paper_rotary(2e-4), cylinder(0.9), paper_rotary(1.2e-4), cylinder(1.2),
                paper_rotary(1e-4), paper_rotary(1e-4)]
        return arm, actuator_table(acts), contact_wall().array()
    if name == "locked_mid":
        arm = random_arm(rng, 4).lock({0: 0.4, 2: -0.7})  # base fold and a locked link inside
        acts = [cylinder(1.0), paper_rotary(1e-4)]
        return arm, actuator_table(acts), contact_wall().array()
    raise KeyError(name)


def _planar(rng, n):
    return SerialArm.from_dh(a=rng.uniform(0.1, 0.5, n), alpha=np.zeros(n), d=np.zeros(n),
                             theta_offset=np.zeros(n), mass=rng.uniform(0.5, 5.0, n),
                             com=np.column_stack([rng.uniform(-0.2, 0.0, n), np.zeros(n),
                                                  np.zeros(n)]),
                             inertia=np.stack([random_inertia(rng) for _ in range(n)]),
                             gravity=(0.0, -9.81, 0.0), damping=rng.uniform(0.0, 2.0, n))


def random_state(rng, hyd):
    n = hyd.shape[0]
    q = rng.uniform(hyd[:, 22] + 0.1, hyd[:, 23] - 0.1)  # H_QMIN, H_QMAX
    qd = rng.uniform(-1.5, 1.5, n)
    p1 = rng.uniform(hyd[:, 12], hyd[:, 11])  # between P_t and P_s
    p2 = rng.uniform(hyd[:, 12], hyd[:, 11])
    u = rng.uniform(-1.5, 1.5, n)  # beyond u_max sometimes: saturation
    return np.concatenate([q, qd, p1, p2]), u


def reference_rhs(arm, hyd, env, x, u, tau_dist):
    """The plant right-hand side assembled from the model modules (arm, hydraulics, wall)."""
    n = arm.n
    q, qd, p1, p2 = x[:n], x[n:2 * n], x[2 * n:3 * n], x[3 * n:]
    M = arm.mass_matrix(q)
    h = arm.inverse_dynamics(q, qd, np.zeros(n))
    J = arm.jacobian(q)
    X = arm.fk(q)
    V = J @ qd
    F = np.zeros(3)
    nb_contact_force(env, X, V, F)
    dx = np.zeros(4 * n)
    tau = np.zeros(n)
    for i in range(n):
        tau[i] = nb_torque(hyd, i, q[i], p1[i], p2[i])
        dx[2 * n + i], dx[3 * n + i] = nb_chamber_rates(hyd, i, q[i], qd[i], u[i], p1[i], p2[i])
    dx[:n] = qd
    dx[n:2 * n] = np.linalg.solve(M, tau + J.T @ F - h - arm.joint_damping() * qd - tau_dist)
    return dx, X, V, F


def reference_rk4(arm, hyd, env, x, u, tau_dist, dt):
    k1 = reference_rhs(arm, hyd, env, x, u, tau_dist)[0]
    k2 = reference_rhs(arm, hyd, env, x + 0.5 * dt * k1, u, tau_dist)[0]
    k3 = reference_rhs(arm, hyd, env, x + 0.5 * dt * k2, u, tau_dist)[0]
    k4 = reference_rhs(arm, hyd, env, x + dt * k3, u, tau_dist)[0]
    out = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    n = arm.n  # the step ends with the projection onto [p_min, p_max] (model.plant)
    for c in range(2 * n):
        out[2 * n + c] = min(max(out[2 * n + c], hyd[c % n, H_PMIN]), hyd[c % n, H_PMAX])
    return out


def jacobian_dot_qd_reference(p, frames, qd):
    """``Jdot qd`` from the frames (axes z_i, origins o_i of the DH frames): the time
    derivative of ``v_N = sum_i z_i x (o_N - o_i) qd_i`` at zero joint acceleration,
    ``sum_i qd_i ((w_i x z_i) x (o_N - o_i) + z_i x (v_N - v_i))`` with ``w_i`` the angular
    velocity of frame i and ``v_i`` the velocity of its origin."""
    N = frames.shape[0] - 1
    oa = int(p[P_ACTIVE])
    rate = np.array([qd[int(p[oa + i])] if p[oa + i] >= 0 else 0.0 for i in range(N)])
    z = frames[:, W_R:W_R + 9].reshape(-1, 3, 3)[:, :, 2]
    o = frames[:, W_O:W_O + 3]
    omega = np.zeros((N + 1, 3))
    vel = np.zeros((N + 1, 3))
    for k in range(1, N + 1):
        omega[k] = sum((z[i] * rate[i] for i in range(k)), np.zeros(3))
        vel[k] = sum((np.cross(z[i], o[k] - o[i]) * rate[i] for i in range(k)), np.zeros(3))
    return sum((rate[i] * (np.cross(np.cross(omega[i], z[i]), o[N] - o[i])
                           + np.cross(z[i], vel[N] - vel[i])) for i in range(N)), np.zeros(3))


# ---- generic physics == model modules ------------------------------------------------------
@pytest.mark.parametrize("n", [2, 3, 6])
def test_generic_rigid_body_matches_model_arm(rng, n):
    for arm in (random_arm(rng, n), random_arm(rng, n + 2).lock({0: 0.3, n: -0.5})):
        hyd = actuator_table([paper_rotary(2e-4)] * n)
        p = pack_params(arm, hyd, Wall(enabled=False).array())
        w = make_work(p)
        v = work_views(p, w)
        for _ in range(3):
            q, qd, vv, a = (rng.uniform(-2, 2, n) for _ in range(4))
            physics.kinematics(p, w, q)
            physics.fk(p, w)
            physics.jacobian(p, w)
            physics.mass_matrix(p, w)
            physics.bias(p, w, qd)
            close(v["X"], arm.fk(q))
            close(v["J"], arm.jacobian(q))
            close(v["M"], arm.mass_matrix(q))
            close(v["H"], arm.inverse_dynamics(q, qd, np.zeros(n)))
            G = np.zeros(n)
            physics.gravity(p, w, G)
            close(G, arm.gravity_torque(q))
            out = np.zeros(n)
            physics.passivity_torque(p, w, qd, vv, a, out)
            ref = arm.mass_matrix(q) @ a + arm.coriolis(q, qd) @ vv + arm.gravity_torque(q)
            close(out, ref)
            jd = np.zeros(3)
            physics.jacobian_dot_qd(p, w, qd, jd)
            close(jd, jacobian_dot_qd_reference(p, v["FRAME"], qd))
            tau = np.zeros(n)
            physics.rnea(p, w, qd, a, True, tau)
            close(tau, arm.inverse_dynamics(q, qd, a))
            # LDL^T solve
            b = rng.normal(size=n)
            sol = np.zeros(n)
            physics.ldl_factor(p, w)
            physics.ldl_solve(p, w, b, sol)
            close(sol, np.linalg.solve(arm.mass_matrix(q), b))
            assert w[int(p[W_FLAG])] == 0.0


def test_joint_trig_near_is_cos_and_sin_to_rounding(rng):
    """The RK4's later stages take each joint angle's cos and sin by angle addition from
    the step's start (`physics.joint_trig_near`): within 2 ulp of `joint_trig` at the stage
    angle for every step up to NEAR_STEP (the truncated series of sin d and 1 - cos d
    included), exactly `joint_trig` above it (`hydroftc._trig.cos_sin_tab`, checked against
    libm in tests/test_trig.py), and the start's values when the angles did not move.
    Locked links keep their constant angle."""
    n = 3
    arm = random_arm(rng, n + 2).lock({0: 0.3, n: -0.5})
    p = pack_params(arm, actuator_table([paper_rotary(2e-4)] * n), Wall(enabled=False).array())
    w = make_work(p)
    trig, trig0 = work_block(p, "TRIG"), work_block(p, "TRIG0")
    step = physics.NEAR_STEP
    for d_max in (1e-9, 1e-5, 1e-3, 0.999 * step, step):
        for _ in range(20):
            q0 = rng.uniform(-4.0, 4.0, n)
            d = rng.uniform(-d_max, d_max, n)
            d[0] = d_max * rng.choice((-1.0, 1.0))  # the largest step of this row
            q = q0 + d
            physics.joint_trig(p, w, q0)
            w[trig0] = w[trig]
            physics.joint_trig(p, w, q)
            exact = w[trig].copy()
            w[trig] = np.nan
            physics.joint_trig_near(p, w, q, q0)
            assert np.max(np.abs(w[trig] - exact)) <= 4.5e-16, d_max
    # a larger step: joint_trig at the stage angle, bit for bit
    q0 = rng.uniform(-4.0, 4.0, n)
    q = q0 + np.array([1.01 * step, -0.3, 2.0])
    physics.joint_trig(p, w, q0)
    w[trig0] = w[trig]
    physics.joint_trig(p, w, q)
    exact = w[trig].copy()
    physics.joint_trig_near(p, w, q, q0)
    assert np.array_equal(w[trig], exact)
    # no step: the start's values, bit for bit
    physics.joint_trig(p, w, q0)
    w[trig0] = w[trig]
    w[trig] = np.nan
    physics.joint_trig_near(p, w, q0, q0)
    assert np.array_equal(w[trig], w[trig0])


@pytest.mark.parametrize("name", ["paper", "spatial6_cyl"])
def test_generic_fused_model_terms(rng, name):
    arm, hyd, env = case(name)
    n = arm.n
    p = pack_params(arm, hyd, env)
    w = make_work(p)
    for _ in range(3):
        x, _u = random_state(rng, hyd)
        q, qd = x[:n], x[n:2 * n]
        vv, a, x3, f = rng.normal(size=n), rng.normal(size=n), rng.normal(size=n), rng.normal(size=3)
        out = np.zeros(n)
        physics.controller_terms(p, w, q, qd, vv, a, out)
        close(out, arm.mass_matrix(q) @ a + arm.coriolis(q, qd) @ vv + arm.gravity_torque(q))
        close(work_views(p, w)["J"], arm.jacobian(q))
        physics.model_acceleration(p, w, q, qd, x3, f, out)
        dxdq = np.array([nb_geometry(hyd, i, q[i])[1] for i in range(n)])
        rhs = (dxdq * x3 + arm.jacobian(q).T @ f - arm.inverse_dynamics(q, qd, np.zeros(n))
               - arm.joint_damping() * qd)
        close(out, np.linalg.solve(arm.mass_matrix(q), rhs))
        # free motion (the kernel's choice for a zero force): the same numbers, to the bit,
        # without the Jacobian
        free = np.zeros(n)
        physics.controller_terms(p, w, q, qd, vv, a, out)
        physics.controller_terms_free(p, w, q, qd, vv, a, free)
        assert np.array_equal(free, out)
        physics.model_acceleration(p, w, q, qd, x3, np.zeros(3), out)
        physics.model_acceleration_free(p, w, q, qd, x3, free)
        assert np.array_equal(free, out)


def test_ldl_flags_a_matrix_that_is_not_positive_definite():
    arm, hyd, env = case("paper")
    p = pack_params(arm, hyd, env)
    w = make_work(p)
    work_views(p, w)["M"][:] = [[1.0, 2.0], [2.0, 1.0]]
    physics.ldl_factor(p, w)
    assert w[int(p[W_FLAG])] == 1.0


def test_generic_hydraulics_match_model_hydraulics(rng):
    arm, hyd, env = case("spatial6_cyl")
    p = pack_params(arm, hyd, env)
    for _ in range(20):
        x, u = random_state(rng, hyd)
        n = hyd.shape[0]
        for i in range(n):
            q, qd, p1, p2 = x[i], x[n + i], x[2 * n + i], x[3 * n + i]
            close(physics.geometry(p, i, q), nb_geometry(hyd, i, q))
            close(physics.chamber_rates(p, i, q, qd, u[i], p1, p2),
                  nb_chamber_rates(hyd, i, q, qd, u[i], p1, p2))
            close(physics.actuator_torque(p, i, q, p1, p2), nb_torque(hyd, i, q, p1, p2))
            for d in (1.0, 0.0, -1.0):
                close(physics.x3_terms(p, i, q, qd, p1, p2, d),
                      nb_x3_terms(hyd, i, q, qd, p1, p2, d))
            close(physics.valve_x3_rate(p, i, q, u[i], p1, p2),
                  nb_valve_x3_rate(hyd, i, q, u[i], p1, p2))
    # pressure limits: at p_min with falling rate the rate is 0 (same as the model)
    i = 0
    rates = physics.chamber_rates(p, i, 0.1, 0.0, -1.0, 0.0, hyd[i, 11])
    close(rates, nb_chamber_rates(hyd, i, 0.1, 0.0, -1.0, 0.0, hyd[i, 11]))


def test_orifice_factors_are_the_tables_own_and_give_the_same_flows(rng):
    """``p``'s orifice block (`layout.pack_params`, read by the valve terms instead of
    C_d, w and rho) holds ``C_d w sqrt(2 / rho)`` of each row to the bit, so the engine's
    valve flows equal the model's (which compute it from the columns) to the bit; a table
    without hydraulics (rho = 0, the offline rigid-body engine) packs nan, without a
    warning, as compiled code computed it before."""
    import warnings

    from hydroftc.engine.layout import P_ORIFICE
    from hydroftc.model.hydraulics import H_CD, H_RHO, H_W, N_H, nb_valve_flows

    arm, hyd, env = case("spatial6_cyl")
    p = pack_params(arm, hyd, env)
    o = int(p[P_ORIFICE])
    n = hyd.shape[0]
    for i in range(n):
        assert p[o + i] == hyd[i, H_CD] * hyd[i, H_W] * np.sqrt(2.0 / hyd[i, H_RHO])
    for _ in range(20):
        x, u = random_state(rng, hyd)
        for i in range(n):
            p1, p2 = x[2 * n + i], x[3 * n + i]
            assert physics.valve_flows(p, i, u[i], p1, p2) == nb_valve_flows(hyd, i, u[i], p1, p2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        p0 = pack_params(arm, np.zeros((n, N_H)), env)
    assert np.isnan(p0[int(p0[P_ORIFICE]):int(p0[P_ORIFICE]) + n]).all()


@pytest.mark.parametrize("name", ["paper", "paper_wall", "spatial6_cyl", "locked_mid"])
def test_generic_plant_matches_model_plant(rng, name):
    arm, hyd, env = case(name)
    n = arm.n
    p = pack_params(arm, hyd, env)
    w = make_work(p)
    v = work_views(p, w)
    contacts = 0
    for trial in range(6):
        x, u = random_state(rng, hyd)
        dist = rng.normal(size=n) if trial % 2 else np.zeros(n)
        v["TAU_DIST"][:] = dist
        if env[E_ON]:  # wall 2 cm above or below the end effector (a run-time value of p)
            env = env.copy()
            env[E_OFFSET] = arm.fk(x[:n])[2] + (0.02 if trial % 3 else -0.02)
            p[int(p[P_WALL]) + E_OFFSET] = env[E_OFFSET]
        dx = np.zeros(4 * n)
        physics.plant_rhs(p, w, x, u, dx)
        ref, X, V, F = reference_rhs(arm, hyd, env, x, u, dist)
        close_state(dx, ref, n)
        physics.plant_outputs(p, w, x)
        close(v["X"], X)
        close(v["V"], V)
        if np.any(F != 0):
            contacts += 1
            close(v["F"], F)
        else:
            assert np.all(v["F"] == 0)
        xs = x.copy()
        physics.rk4_step(p, w, xs, u, 1e-4)
        close_state(xs - x, reference_rk4(arm, hyd, env, x, u, dist, 1e-4) - x, n, 1e-10)
        close_state(xs, reference_rk4(arm, hyd, env, x, u, dist, 1e-4), n)
    if name != "paper":
        assert contacts > 0  # the wall force is exercised


# ---- generated == generic ------------------------------------------------------------------
def _compare_generated(name, rng, entry_points=None, trials=3):
    arm, hyd, env = case(name)
    n = arm.n
    p = pack_params(arm, hyd, env)
    mod = codegen.generated(p)
    assert codegen.HEADER in Path(mod.__file__).read_text()
    wa = make_work(p)
    wb = make_work(p)
    for trial in range(trials):
        x, u = random_state(rng, hyd)
        if env[E_ON]:  # the wall 2 cm above the end effector (contact), then 2 cm below
            p[int(p[P_WALL]) + E_OFFSET] = arm.fk(x[:n])[2] + (-0.02 if trial % 2 else 0.02)
        dist = rng.normal(size=n)
        for w in (wa, wb):
            w[work_block(p, "TAU_DIST")] = dist
        q, qd, vv, a = x[:n], x[n:2 * n], rng.normal(size=n), rng.normal(size=n)
        x3 = hyd[:, 1] * x[2 * n:3 * n] - hyd[:, 2] * x[3 * n:]  # A1 P1 - A2 P2
        f = rng.normal(size=3) * 20.0
        for fname, (kinds, wout) in codegen.ENTRY_POINTS.items():
            if entry_points is not None and fname not in entry_points:
                continue
            fn = getattr(physics, fname)
            names = list(inspect.signature(getattr(fn, "py_func", fn)).parameters)[2:]
            named = {"q": q, "qd": qd, "v": vv, "a": a, "x": x, "u": u, "x3": x3, "f": f,
                     "q0": x + rng.normal(size=4 * n) * 1e-3}
            arglist = []
            for an, kind in zip(names, kinds, strict=True):
                if kind == "scalar":
                    arglist.append(1e-4)
                elif kind.endswith("_out"):
                    arglist.append(np.zeros({"4n": 4 * n, "n": n, "3": 3}[kind.split("_")[0]]))
                else:
                    arglist.append(named[an].copy())
            arglist2 = [c.copy() if isinstance(c, np.ndarray) else c for c in arglist]
            # the same inputs in w (frames etc.) for both
            wb[:] = wa
            getattr(physics, fname)(p, wa, *arglist)
            getattr(mod, fname)(p, wb, *arglist2)
            for c1, c2, kind in zip(arglist, arglist2, kinds, strict=True):
                if kind.endswith("_out") or kind.endswith("inout"):
                    if kind.startswith("4n"):
                        close_state(c2, c1, n)
                    else:
                        close(c2, c1)
            for blk in wout:
                sl = work_block(p, blk)
                if blk == "FRAME":
                    # kinematics outputs: R, O, C, I columns
                    fa = work_views(p, wa)["FRAME"][:, :24]
                    fb = work_views(p, wb)["FRAME"][:, :24]
                    close(fb, fa)
                else:
                    close(wb[sl], wa[sl])
            wa[:] = wb  # continue from the same work state
    return p, mod


def test_generated_matches_generic_all_entry_points(rng):
    _compare_generated("paper", rng)


def test_generated_matches_generic_locked_joints_and_cylinder(rng):
    # the other entry points are covered by the paper arm (compile time)
    _compare_generated("locked_mid", rng, ("plant_outputs", "rk4_step", "model_acceleration"))


@pytest.mark.parametrize("name", ["planar6", "spatial6_cyl"])
def test_generated_plant_matches_generic_6dof(rng, name):
    # the plant only: compiling every entry point of a 6-DOF arm takes ~20 s
    _compare_generated(name, rng, ("plant_outputs", "plant_rhs", "rk4_step"))


def test_tracing_refuses_a_branch_on_a_run_time_value():
    """Every comparison of a traced run-time value raises (`codegen.Sym`), == and !=
    included: Python's default for those compares identities and would trace one side of a
    branch on a run-time value without a word."""
    g = codegen._Graph()
    x = g.node("ld", "p", 3)
    for branch in (lambda: x == 0.0, lambda: x != 0.0, lambda: x < 1.0, lambda: bool(x),
                   lambda: 0.0 == x):
        with pytest.raises(codegen.TracingError):
            branch()
    assert len({x, g.node("ld", "p", 3)}) == 2  # still hashable (by identity)


def test_generated_source_depends_on_structure_only():
    arm, hyd, env = case("paper")
    p = pack_params(arm, hyd, env)
    src = codegen.generate_source(p)
    q = p.copy()
    q[int(p[P_LINK]) + L_MASS] *= 1.7  # a mass
    q[int(p[P_LINK]) + L_WIDTH + L_MASS] *= 0.6
    q[int(p[P_HYD]) + H_CLEAK] *= 3.0  # leakage
    q[int(p[P_HYD]) + N_H + 10] *= 0.8  # bulk modulus of joint 2
    assert structure_key(q) == structure_key(p)
    assert codegen.generate_source(q) == src
    assert codegen.generated(q) is codegen.generated(p)
    # the module computes with the new values (run-time reads), as the generic code does
    mod = codegen.generated(q)
    x, u = random_state(np.random.default_rng(3), hyd)
    xa, xb = x.copy(), x.copy()
    wa, wb = make_work(q), make_work(q)
    physics.rk4_step(q, wa, xa, u, 1e-4)
    mod.rk4_step(q, wb, xb, u, 1e-4)
    close_state(xb, xa, 2)
    # a structural change gives another module
    arm2, hyd2, env2 = case("paper_wall")
    assert codegen.generate_source(pack_params(arm2, hyd2, env2)) != src


def test_structure_ignores_every_swept_value(rng):
    """Masses, COMs, inertias, damping, every hydraulic and wall value are not structure."""
    arm, hyd, env = case("spatial6_cyl")
    p = pack_params(arm, hyd, env)
    key = structure_key(p)
    ol, oh, ow = int(p[P_LINK]), int(p[P_HYD]), int(p[P_WALL])
    cols_link = [L_MASS, *range(L_COM, L_COM + 3), *range(L_INERTIA, L_INERTIA + 9), L_DAMP]
    for i in range(arm.n_links):
        for c in cols_link:
            q = p.copy()
            q[ol + i * L_WIDTH + c] += 0.1 + rng.uniform()
            assert structure_key(q) == key, (i, c)
    for j in range(arm.n):
        for c in range(1, N_H):
            if c in (14, 17) and p[oh + j * N_H + c] == 0.0:
                continue  # q_center, phi exactly 0: structural zeros
            q = p.copy()
            q[oh + j * N_H + c] *= 1.3
            assert structure_key(q) == key, (j, c)
    for c in range(E_ON):
        q = p.copy()
        q[ow + c] = q[ow + c] * 1.3 + 0.1
        assert structure_key(q) == key, c


def test_generated_tau_dist_and_flag():
    arm, hyd, env = case("paper")
    p = pack_params(arm, hyd, env)
    mod = codegen.generated(p)
    w = make_work(p)
    w[int(p[W_TAU_DIST])] = 5.0
    x, u = random_state(np.random.default_rng(4), hyd)
    xa, xb = x.copy(), x.copy()
    wa = w.copy()
    physics.rk4_step(p, wa, xa, u, 1e-4)
    mod.rk4_step(p, w, xb, u, 1e-4)
    close_state(xb, xa, 2)
    assert w[int(p[W_FLAG])] == 0.0


def test_handwritten_paper_plant_matches_generic():
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    try:
        import handwritten_paper_plant as hw
    finally:
        sys.path.pop(0)
    arm, hyd, env = case("paper")
    p = pack_params(arm, hyd, env)
    rng = np.random.default_rng(11)
    for _ in range(5):
        x, u = random_state(rng, hyd)
        wa, wb = make_work(p), make_work(p)
        wa[work_block(p, "TAU_DIST")] = wb[work_block(p, "TAU_DIST")] = rng.normal(size=2)
        xa, xb = x.copy(), x.copy()
        physics.rk4_step(p, wa, xa, u, 1e-4)
        hw.rk4_step(p, wb, xb, u, 1e-4)
        close_state(xb, xa, 2)


def test_generated_fastmath_contract_arcp_only():
    arm, hyd, env = case("paper")
    p = pack_params(arm, hyd, env)
    src = codegen.generate_source(p, fastmath=True)
    assert 'fastmath={"contract", "arcp"}' in src and "fastmath=True" not in src
    mod = codegen.generated(p, fastmath=True)
    assert mod is not codegen.generated(p) and codegen.matches(mod, p)
    x, u = random_state(np.random.default_rng(5), hyd)
    xa, xb = x.copy(), x.copy()
    physics.rk4_step(p, make_work(p), xa, u, 1e-4)
    mod.rk4_step(p, make_work(p), xb, u, 1e-4)
    close_state(xb, xa, 2)
    bad = x.copy()
    bad[1] = np.nan
    mod.rk4_step(p, make_work(p), bad, u, 1e-4)
    assert not np.all(np.isfinite(bad))


def test_rk4_step_projects_pressures_onto_the_limits(rng):
    """A step from chambers at the cavitation floor and the relief, with the valve driving
    them further: generic and generated `rk4_step` end exactly on ``[p_min, p_max]`` and
    agree with the model-module reference `reference_rk4` (which projects too) to 1e-12."""
    arm, hyd, env = case("paper")
    n = arm.n
    p = pack_params(arm, hyd, env)
    mod = codegen.generated(p)
    projected = 0
    for trial in range(4):
        x, u = random_state(rng, hyd)
        x[2 * n:3 * n] = hyd[:, H_PMIN] + 1.0  # P1 just above the floor, P2 just below relief
        x[3 * n:] = hyd[:, H_PMAX] - 1.0
        u[:] = -hyd[:, H_UMAX] if trial % 2 else hyd[:, H_UMAX]
        ref = reference_rk4(arm, hyd, env, x, u, np.zeros(n), 1e-3)
        for step in (physics.rk4_step, mod.rk4_step):
            xs = x.copy()
            step(p, make_work(p), xs, u, 1e-3)
            close_state(xs, ref, n, 1e-12)
            pr = xs[2 * n:].reshape(2, n)
            assert np.all(pr >= hyd[:, H_PMIN]) and np.all(pr <= hyd[:, H_PMAX])
            projected += int(np.sum((pr == hyd[:, H_PMIN]) | (pr == hyd[:, H_PMAX])))
    assert projected > 0  # the projection was exercised


def test_a_kernel_stage_called_from_python_raises_instead_of_crashing():
    """The stages have no CPython wrapper (hydroftc._jit.jit_stage): a call from Python
    must be a clear TypeError (without the guard numba would jump into it and crash)."""
    from hydroftc.engine import kernel

    with pytest.raises(TypeError, match="compiled stage"):
        kernel._levant(np.zeros((2, 3)), np.zeros(2), 1e-5, np.zeros(3), np.zeros(2))


def test_kernel_compile_sets_the_opt_level_and_restores_it(monkeypatch):
    """Also where a NUMBA_ variable changed since numba last read the environment: numba
    reloads its configuration at the start of every compile (``config.reload_config``),
    which must not put its own level back inside."""
    from numba.core import config

    from hydroftc import _jit

    before = int(config.OPT)
    level = 0 if before != 0 else 1
    monkeypatch.setattr(_jit, "KERNEL_OPT", level)
    monkeypatch.setenv("NUMBA_OPT", str(before))  # numba's level, newly in the environment
    with _jit.kernel_compile():
        config.reload_config()  # what each numba compile inside does first
        assert int(config.OPT) == level
    assert int(config.OPT) == before


def test_the_compile_build_makes_the_estimator_steps_calls(monkeypatch):
    """HYDROFTC_KERNEL_BUILD: "run" keeps kernel.py's inlined estimator steps, "compile"
    turns them into stage calls (hydroftc._jit); nothing else of the text changes."""
    from hydroftc.engine import codegen

    monkeypatch.setattr(codegen, "KERNEL_BUILD", "run")
    run = codegen.kernel_source(None)
    monkeypatch.setattr(codegen, "KERNEL_BUILD", "compile")
    comp = codegen.kernel_source(None)
    assert run.count("\n@jit_inline\n") >= 4 and comp.count("\n@jit_inline\n") == 0
    assert comp == run.replace("\n@jit_inline\n", "\n@jit_stage\n")


_INLINER_PROBE = """
import math, re
import numba as nb
import numpy as np
import hydroftc._jit  # sets LLVM's inliner threshold from HYDROFTC_INLINE_THRESHOLD

# a callee of about 40 branches and libm calls: above LLVM's own threshold (250), well below
# the run build's
src = "def callee(a, x):\\n    s = 0.0\\n" + "".join(
    f"    s += math.sin(x * {i + 1}.0) * a[{i % 4}] if s > {i}.0 else a[{(i + 1) % 4}] / (x + {i}.0)\\n"
    for i in range(40)) + "    return s\\n"
ns = {"math": math}
exec(src, ns)
callee = nb.njit(ns["callee"])


@nb.njit
def caller(a, x):
    return callee(a, x) + callee(a, 2.0 * x)


caller(np.ones(4), 0.5)
ir = caller.inspect_llvm(caller.signatures[0])
name = next(m for m in re.findall(r"define [^@]*@(\\S+)\\(", ir)
            if "caller" in m and "cpython" not in m)
start = ir.index("@" + name + "(")
print("inlined" if "callee" not in ir[start:ir.index("\\n}\\n", start)] else "called")
"""


@pytest.mark.parametrize("threshold, expected", [("0", "called"), (None, "inlined")])
def test_the_run_build_raises_the_inliner_threshold(tmp_path, threshold, expected):
    """HYDROFTC_INLINE_THRESHOLD (hydroftc._jit): the run build's default makes LLVM inline
    a callee that its own threshold (0: LLVM's) leaves a call, for every numba compile
    after hydroftc is imported."""
    import subprocess

    env = dict(os.environ, HYDROFTC_KERNEL_BUILD="run", NUMBA_CACHE_DIR=str(tmp_path))
    env.pop("HYDROFTC_INLINE_THRESHOLD", None)
    if threshold is not None:
        env["HYDROFTC_INLINE_THRESHOLD"] = threshold
    res = subprocess.run([sys.executable, "-c", _INLINER_PROBE], env=env, capture_output=True,
                         text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert res.stdout.split()[-1] == expected


def test_a_bad_inliner_threshold_names_the_variable():
    import subprocess

    env = dict(os.environ, HYDROFTC_INLINE_THRESHOLD="lots")
    res = subprocess.run([sys.executable, "-c", "import hydroftc._jit"], env=env,
                         capture_output=True, text=True, timeout=300)
    assert res.returncode != 0 and "HYDROFTC_INLINE_THRESHOLD='lots'" in res.stderr


def test_a_kernel_module_name_carries_a_non_default_build(monkeypatch):
    """A kernel compiled under another build or inliner threshold gets a module (and so a
    numba cache) of its own: numba's cache index does not key by either."""
    from hydroftc import _jit

    monkeypatch.setattr(codegen, "KERNEL_BUILD", "run")
    monkeypatch.setattr(codegen, "DEFAULT_INLINE_THRESHOLD", 10000)
    monkeypatch.setattr(codegen, "INLINE_THRESHOLD", 10000)
    assert codegen._build_salt() == ""
    monkeypatch.setattr(codegen, "INLINE_THRESHOLD", 0)
    assert codegen._build_salt() == "inline0"
    monkeypatch.setattr(codegen, "KERNEL_BUILD", "compile")
    monkeypatch.setattr(codegen, "DEFAULT_INLINE_THRESHOLD", 0)
    assert codegen._build_salt() == "compile"
    # a loop module over the generic kernel too (its stage module's name carries no build)
    from hydroftc.engine import kernel

    names = set()
    for threshold in (0, 10000):
        monkeypatch.setattr(codegen, "INLINE_THRESHOLD", threshold)
        names.add(codegen._loop_module(kernel, ("paper_eso",), True).__name__)
    assert len(names) == 2
    assert _jit.DEFAULT_INLINE_THRESHOLD == (10000 if _jit.KERNEL_BUILD == "run" else 0)


def _case1_setup(t_end=0.05, **changes):
    from hydroftc import load_scenario
    from hydroftc.engine.runner import build_setup
    return build_setup(load_scenario("case1").replace(**changes), t_end=t_end,
                       variant="ftc_paper")


def test_the_bounds_fast_path_passes_exactly_the_states_the_report_passes(monkeypatch):
    """`kernel._state_in_bounds` (one pass, every step) is True exactly when the detailed
    report `kernel._report_state` finds nothing (their Python sources, run here): for an
    in-bounds state and for each state entry made nan, +-inf or out of its range, and for
    the mass-matrix flag; with the angle bounds made infinite too (an infinite angle must
    still fail)."""
    from hydroftc.engine import kernel as K
    from hydroftc.model.hydraulics import H_PMAX, H_QMAX, H_QMIN, N_H

    setup = _case1_setup()
    inp = setup.inputs["ftc_paper"]
    n = setup.model.arm.n
    monkeypatch.setattr(K, "_hyd", K._hyd.py_func)  # stages call stages: Python all through
    fast = K._state_in_bounds.py_func
    report = K._report_state.py_func

    def agree(p, x, flag=0.0):
        wp = make_work(p)
        wp[int(p[W_FLAG])] = flag
        status, t_fail = np.zeros(3, dtype=np.int64), np.zeros(1)
        with np.errstate(invalid="ignore"):  # inf - inf, as compiled code computes it
            report(p, wp, x, status, t_fail, 0, 1e-5)
            ok = fast(p, wp, x)
        assert ok == (status[K.STATUS_CODE] == K.ST_OK), (x, flag, status)
        return ok

    x0 = setup.x0.copy()
    oh = int(inp.p[P_HYD])
    unlimited = inp.p.copy()  # no angle limits at all
    for j in range(n):
        unlimited[oh + j * N_H + H_QMIN], unlimited[oh + j * N_H + H_QMAX] = -np.inf, np.inf
    for p in (inp.p, unlimited):
        assert agree(p, x0)
        assert not agree(p, x0, flag=1.0)
        assert not agree(p, x0, flag=np.nan)
        for k in range(4 * n):
            for bad in (np.nan, np.inf, -np.inf):
                x = x0.copy()
                x[k] = bad
                assert not agree(p, x), (k, bad)
        for j in range(n):
            x = x0.copy()
            x[j] = 1e300 if p is unlimited else p[oh + j * N_H + H_QMAX] + 1e-9
            assert agree(p, x) == (p is unlimited)
            x = x0.copy()
            x[2 * n + j] = p[oh + j * N_H + H_PMAX] * (1 + 1e-12)
            assert not agree(p, x)


def test_exact_readings_fast_path_changes_no_sample():
    """The sensor stage's shortcut for runs without noise or reading-dependent faults
    (``SenseInput.exact_readings``) gives the same samples, to the bit, as its general
    path; the runner sets the flag only for such runs."""
    from hydroftc.engine import kernel as K
    from hydroftc.engine.runner import _buffers

    setup = _case1_setup(t_end=0.3, faults=[  # one additive fault on each kind of sensor
        {"sensor": "encoder", "channel": 1, "kind": "step", "onset_s": 0.1, "magnitude": 2.0},
        {"sensor": "pressure", "channel": 0, "chamber": 2, "kind": "ramp", "onset_s": 0.15,
         "magnitude": 3e5, "duration_s": 0.05},
        {"sensor": "force", "channel": 2, "kind": "step", "onset_s": 0.2, "magnitude": 5.0}])
    inp = setup.inputs["ftc_paper"]
    assert inp.sense.exact_readings
    noisy = _case1_setup(**{"noise.encoder_deg": 0.01}).inputs["ftc_paper"]
    stuck = _case1_setup(faults=[{"sensor": "force", "channel": 0, "kind": "stuck",
                                  "onset_s": 0.1}]).inputs["ftc_paper"]
    assert not noisy.sense.exact_readings and not stuck.sense.exact_readings
    general = inp._replace(sense=inp.sense._replace(exact_readings=False))
    outs = []
    for i in (inp, general):
        buf = _buffers(setup, i, "ftc_paper")
        rows = K.run_kernel(i, buf, 0, setup.n_steps + 1, 0, setup.loop)
        outs.append(buf.out[:rows].copy())
    assert outs[0].shape[0] > 100
    assert np.array_equal(outs[0], outs[1])

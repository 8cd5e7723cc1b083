"""Rigid-body model, eq. (4) and Properties 1-2: identities and a pinocchio cross-check."""

import numpy as np
import pytest

from conftest import random_arm
from hydroftc.model.arm import SerialArm

pin = pytest.importorskip("pinocchio")


def _rot(axis, ang):
    c, s = np.cos(ang), np.sin(ang)
    if axis == "z":
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _link_transform(a, alpha, d, off):
    """Rz(off) Tz(d) Tx(a) Rx(alpha) as (R, p)."""
    Rz = _rot("z", off)
    R = Rz @ _rot("x", alpha)
    p = Rz @ np.array([a, 0.0, d])
    return R, p


def pinocchio_model(arm: SerialArm):
    """Independent pinocchio model of the same DH chain."""
    model = pin.Model()
    model.gravity.linear = arm.gravity
    parent = 0
    prev = pin.SE3.Identity()
    for i in range(arm.n_links):
        jid = model.addJoint(parent, pin.JointModelRZ(), prev, f"j{i}")
        R, p = _link_transform(*arm.dh[i])
        T = pin.SE3(R, p)
        com_j = R @ arm.com[i] + p
        I_j = R @ arm.inertia[i] @ R.T
        model.appendBodyToJoint(jid, pin.Inertia(arm.mass[i], com_j, I_j), pin.SE3.Identity())
        parent = jid
        prev = T
    model.addFrame(pin.Frame("ee", parent, 0, prev, pin.FrameType.OP_FRAME))
    return model


@pytest.mark.parametrize("n", [2, 3, 5, 7])
def test_pinocchio_cross_check(rng, n):
    for _ in range(5):
        arm = random_arm(rng, n)
        model = pinocchio_model(arm)
        data = model.createData()
        q = rng.uniform(-np.pi, np.pi, n)
        qd = rng.uniform(-2, 2, n)
        M_ref = pin.crba(model, data, q)
        M_ref = np.triu(M_ref) + np.triu(M_ref, 1).T
        nle = pin.nonLinearEffects(model, data, q, qd)
        g_ref = pin.computeGeneralizedGravity(model, data, q)
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        fid = model.getFrameId("ee")
        x_ref = data.oMf[fid].translation
        J_ref = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)[:3]

        def close(a, b):
            scale = max(1.0, np.max(np.abs(b)))
            assert np.max(np.abs(a - b)) <= 1e-9 * scale

        close(arm.mass_matrix(q), M_ref)
        close(arm.gravity_torque(q), g_ref)
        close(arm.coriolis(q, qd) @ qd, nle - g_ref)
        close(arm.fk(q), x_ref)
        close(arm.jacobian(q), J_ref)


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6, 7])
def test_mass_matrix_spd_and_skew_property(rng, n):
    arm = random_arm(rng, n)
    for _ in range(4):
        q = rng.uniform(-np.pi, np.pi, n)
        qd = rng.uniform(-2, 2, n)
        M = arm.mass_matrix(q)
        assert np.allclose(M, M.T, atol=1e-14)
        assert np.linalg.eigvalsh(M)[0] > 0
        h = 1e-6
        Mdot = (arm.mass_matrix(q + h * qd) - arm.mass_matrix(q - h * qd)) / (2 * h)
        S = Mdot - 2 * arm.coriolis(q, qd)
        assert np.max(np.abs(S + S.T)) < 1e-7 * max(1.0, np.max(np.abs(Mdot)))
        # Christoffel C is the one whose product with qd is the velocity product
        assert np.allclose(arm.coriolis(q, qd) @ qd,
                           arm.inverse_dynamics(q, qd, np.zeros(n)) - arm.gravity_torque(q),
                           rtol=1e-10, atol=1e-10)


def test_jacobian_finite_differences(rng):
    for n in (2, 4, 6):
        arm = random_arm(rng, n)
        q = rng.uniform(-np.pi, np.pi, n)
        h = 1e-6
        Jfd = np.column_stack([(arm.fk(q + h * e) - arm.fk(q - h * e)) / (2 * h) for e in np.eye(n)])
        assert np.allclose(arm.jacobian(q), Jfd, atol=1e-8)


def test_forward_inverse_dynamics_roundtrip(rng):
    arm = random_arm(rng, 4)
    q, qd, qdd = (rng.uniform(-1, 1, 4) for _ in range(3))
    tau = arm.inverse_dynamics(q, qd, qdd)
    assert np.allclose(arm.forward_dynamics(q, qd, tau), qdd, atol=1e-10)


def test_locked_joint_equals_reduced_chain(rng):
    """Locking joint 0 of a chain whose first joint has no offset effect equals fixing it."""
    arm = random_arm(rng, 3)
    locked = arm.lock({0: 0.3})
    q = rng.uniform(-1, 1, 2)
    full_q = np.array([0.3, *q])
    assert locked.n == 2
    assert np.allclose(locked.fk(q), arm.fk(full_q))
    assert np.allclose(locked.mass_matrix(q), arm.mass_matrix(full_q)[1:, 1:])
    assert np.allclose(locked.gravity_torque(q), arm.gravity_torque(full_q)[1:])


@pytest.mark.parametrize(
    "field,kwargs",
    [
        ("inertia", {"inertia": np.zeros((2, 3))}),
        ("mass", {"mass": [1.0, -1.0]}),
        ("com", {"com": [[0, 0, np.nan], [0, 0, 0]]}),
        ("a", {"a": [0.5, np.inf]}),
    ],
)
def test_bad_input_names_the_parameter(field, kwargs):
    base = dict(a=[0.5, 0.2], alpha=[0, 0], d=[0, 0], theta_offset=[0, 0], mass=[1.0, 1.0],
                com=np.zeros((2, 3)), inertia=np.stack([np.eye(3) * 0.01] * 2))
    base.update(kwargs)
    with pytest.raises(ValueError, match=field):
        SerialArm.from_dh(**base)

"""The gravity-referenced EKF (hydroftc.estimation.ekf) on synthetic plants.

The plants are simulated here with the same arm (exact model: the engine's compiled (4) of
the `SerialArm`, RK4 at the EKF's step h = 1e-3 s, torque held over the step); the torque is a known input computed from the
TRUE state, so the fault does not disturb the plant and only the estimator sees it.

Measured (encoder noise 1e-4 rad, default `EkfGains`, this file's seeds):

* pendulum at q0 = 0.6 rad, 0.1 rad step at t = 1 s: |f_hat - f| < 1 % of the step for
  good after t = 3.09 s (2.09 s after the onset), 8e-5 rad mean error at 4.5..5 s; at
  q0 = 0 (dG/dq = 0) the error is still 0.049 rad (half the step) at 4.5..5 s, ~600x.
* paper 2-DOF arm, 10 deg on joint 1 at t = 1 s, sinusoid +-10 deg around (45, 45) deg:
  within 0.5 deg on both joints for good after t = 2.42 s (1.4 s after the onset), 0.014
  deg at 6 s; with the plant's masses +10 % the mean bias over 4..6 s is 7.3 and 6.6 deg
  (static prediction ``(dG/dq)^-1 0.1 G`` at the centre pose: 5.7 deg per joint), the known
  failure mode: the nominal gravity is the reference, not the true one.
"""

import numpy as np
import pytest

from hydroftc.engine.kernel import ekf_step
from hydroftc.engine.offline import model_arrays
from hydroftc.engine.offline import run_ekf_offline as run_offline
from hydroftc.engine.physics import model_acceleration
from hydroftc.estimation.ekf import EkfGains, make_ekf, reset
from hydroftc.model.arm import SerialArm
from hydroftc.model.library import paper_3dof

H = 1e-3
SIGMA_ENC = 1e-4  # rad


def pendulum() -> SerialArm:
    L, m, r = 0.5, 2.0, 0.03
    rod = np.diag([0.5 * m * r**2, m * (3 * r**2 + L**2) / 12, m * (3 * r**2 + L**2) / 12])
    return SerialArm.from_dh(a=[0.5], alpha=[0], d=[0], theta_offset=[0], mass=[2],
                             com=[[-0.25, 0, 0]], inertia=[rod], gravity=(0, -9.81, 0))


def simulate(plant, q0, qd0, t_end, ctrl, fault, sigma=SIGMA_ENC, tau_ext=None, seed=0):
    """RK4 at H with the torque ``ctrl(t, q, qd)`` held over each step.

    Returns y (N, n) = q + f + noise, tau (N, n) (the known input), f (N, n).
    ``tau_ext`` (n,) is an external generalised force acting on the plant only.
    """
    rng = np.random.default_rng(seed)
    n = plant.n
    N = int(round(t_end / H))
    q = np.array(q0, dtype=float)
    qd = np.array(qd0, dtype=float)
    ext = np.zeros(n) if tau_ext is None else np.asarray(tau_ext, dtype=float)
    Y, U, F = np.zeros((N, n)), np.zeros((N, n)), np.zeros((N, n))
    # (4) compiled: the engine's model acceleration of the bare arm (rotary actuators, so
    # J_a x3 = u; no wall), the same as SerialArm.forward_dynamics up to round-off
    p, w = model_arrays(plant)
    no_force = np.zeros(3)

    def fd(q, qd, u):
        out = np.zeros(n)
        model_acceleration(p, w, q, qd, u, no_force, out)
        return out
    for k in range(N):
        t = k * H
        tau = ctrl(t, q, qd)
        F[k] = fault(t)
        Y[k] = q + F[k] + sigma * rng.standard_normal(n)
        U[k] = tau
        u = tau + ext
        k1q, k1v = qd, fd(q, qd, u)
        k2q, k2v = qd + 0.5 * H * k1v, fd(q + 0.5 * H * k1q, qd + 0.5 * H * k1v, u)
        k3q, k3v = qd + 0.5 * H * k2v, fd(q + 0.5 * H * k2q, qd + 0.5 * H * k2v, u)
        k4q, k4v = qd + H * k3v, fd(q + H * k3q, qd + H * k3v, u)
        q = q + H / 6 * (k1q + 2 * k2q + 2 * k3q + k4q)
        qd = qd + H / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return Y, U, F


def settle_time(err, tol):
    """Time after which ``max_j |err|`` stays below tol (s); inf if it never does."""
    bad = np.nonzero(np.max(np.abs(err), axis=1) > tol)[0]
    if len(bad) == 0:
        return 0.0
    if bad[-1] == err.shape[0] - 1:
        return np.inf
    return (bad[-1] + 1) * H


def assert_spd(P):
    np.testing.assert_allclose(P, P.T, rtol=0, atol=1e-14 * max(1.0, np.abs(P).max()))
    assert np.linalg.eigvalsh(P).min() > 0.0
    assert np.all(np.isfinite(P))


PEND_FAULT = 0.1  # rad, step at t = 1 s
PEND_T = 5.0


def run_pendulum(q0, tau_ext=None, pass_ext=True):
    arm = pendulum()
    g0 = arm.gravity_torque([q0])

    def ctrl(t, q, qd):  # PD with gravity feed-forward on the TRUE state
        return g0 + 20.0 * (q0 - q) - 3.0 * qd

    def fault(t):
        return np.array([PEND_FAULT if t >= 1.0 else 0.0])

    y, tau, f = simulate(arm, [q0], [0.0], PEND_T, ctrl, fault, tau_ext=tau_ext)
    ext = None
    if tau_ext is not None and pass_ext:
        ext = np.tile(np.asarray(tau_ext, dtype=float), (y.shape[0], 1))
    out = run_offline(arm, y, tau, H, EkfGains(), sigma_enc=SIGMA_ENC, qd0=[0.0], tau_ext=ext)
    return out, f


@pytest.fixture(scope="module")
def pend_06():
    return run_pendulum(0.6)


def test_pendulum_fault_converges_where_gravity_makes_it_observable(pend_06):
    out, f = pend_06
    assert out["ok"].all()
    err = out["fault"] - f
    t_conv = settle_time(err, 0.01 * PEND_FAULT)
    print(f"\npendulum q0 = 0.6: within 1 % of the step after t = {t_conv:.3f} s "
          f"({t_conv - 1.0:.3f} s after the onset)")
    assert t_conv < 4.0  # measured 3.09 s: 2.09 s after the onset
    assert abs(err[-1, 0]) < 1e-3
    # before the onset the estimate stays at zero
    assert np.max(np.abs(err[int(0.5 / H):int(1.0 / H)])) < 1e-3
    assert_spd(out["P"])


def test_pendulum_degrades_where_observability_is_lost(pend_06):
    """At q0 = 0 the COM is horizontal: dG/dq = 0, the fault is not (linearly) observable."""
    out0, f0 = run_pendulum(0.0)
    out6, f6 = pend_06
    tail = slice(int((PEND_T - 0.5) / H), None)
    e0 = np.mean(np.abs(out0["fault"][tail] - f0[tail]))
    e6 = np.mean(np.abs(out6["fault"][tail] - f6[tail]))
    print(f"\nfault error at t = 4.5..5 s: q0 = 0: {e0:.2e} rad, q0 = 0.6: {e6:.2e} rad "
          f"(ratio {e0 / e6:.0f})")
    assert e0 > 5.0 * e6
    assert e0 > 0.1 * PEND_FAULT  # measured 0.049 rad: not converged
    # the filter knows: its fault standard deviation is larger where it cannot see f
    assert out0["fault_std"][-1, 0] > out6["fault_std"][-1, 0]
    assert_spd(out0["P"])


def test_external_torque_input_is_used():
    """A constant 0.5 N m external torque on the plant: estimate unbiased when the EKF is
    told (tau_ext), biased by ~ 0.5 / (dG/dq) when it is not."""
    ext = [0.5]
    out_in, f = run_pendulum(0.6, tau_ext=ext, pass_ext=True)
    out_no, _ = run_pendulum(0.6, tau_ext=ext, pass_ext=False)
    tail = slice(int((PEND_T - 0.5) / H), None)
    e_in = np.mean(np.abs(out_in["fault"][tail] - f[tail]))
    e_no = np.mean(np.abs(out_no["fault"][tail] - f[tail]))
    assert e_in < 1e-3
    assert e_no > 0.05  # 0.5 N m / 2.77 N m/rad = 0.18 rad
    assert_spd(out_in["P"])


FAULT_2DOF = np.deg2rad(10.0)
T_2DOF = 6.0


@pytest.fixture(scope="module")
def paper_runs():
    nom = paper_3dof().arm
    c = np.deg2rad([45.0, 45.0])
    amp = np.deg2rad([10.0, 10.0])
    w = 2 * np.pi / 5

    def fault(t):
        return np.array([FAULT_2DOF if t >= 1.0 else 0.0, 0.0])

    runs = {}
    for scale in (1.0, 1.1):
        plant = nom.with_masses(scale) if scale != 1.0 else nom

        def ctrl(t, q, qd, plant=plant):  # computed torque on the TRUE state and plant
            qr = c + amp * np.sin(w * t)
            vr = amp * w * np.cos(w * t)
            ar = -amp * w * w * np.sin(w * t)
            return plant.inverse_dynamics(q, qd, ar + 100.0 * (qr - q) + 20.0 * (vr - qd))

        y, tau, f = simulate(plant, c, amp * w, T_2DOF, ctrl, fault)
        out = run_offline(nom, y, tau, H, EkfGains(), sigma_enc=SIGMA_ENC, qd0=amp * w)
        runs[scale] = (out, f)
    return runs


def test_paper_arm_fault_estimate(paper_runs):
    out, f = paper_runs[1.0]
    assert out["ok"].all()
    err_deg = np.rad2deg(out["fault"] - f)
    t_conv = settle_time(err_deg, 0.5)
    print(f"\npaper 2-DOF: within 0.5 deg after t = {t_conv:.3f} s; final error "
          f"{err_deg[-1].round(4).tolist()} deg")
    assert t_conv < 3.5  # measured 2.42 s (1.42 s after the onset)
    assert np.max(np.abs(err_deg[int(3.5 / H):])) < 0.5
    assert_spd(out["P"])


def test_paper_arm_mass_mismatch_biases_the_estimate(paper_runs):
    """The known failure mode: plant masses +10 %, nominal model in the EKF."""
    out, f = paper_runs[1.1]
    tail = slice(int(4.0 / H), None)
    bias_deg = np.rad2deg(np.mean(np.abs(out["fault"][tail] - f[tail]), axis=0))
    print(f"\npaper 2-DOF, masses +10 %: mean |f_hat - f| over 4..6 s = "
          f"{bias_deg.round(2).tolist()} deg")
    assert bias_deg[0] > 0.5  # measured 7.3 and 6.6 deg
    assert bias_deg[1] > 0.5
    assert_spd(out["P"])


def test_jacobian_matches_numpy_forward_dynamics():
    """``da/dq`` and ``da/dqd`` of the step against central differences of
    `SerialArm.forward_dynamics` (and ``a0`` against forward_dynamics itself)."""
    arm = paper_3dof().arm
    n = arm.n
    params, state = make_ekf(EkfGains(), SIGMA_ENC, H, n, arm.joint_damping())
    q = np.array([0.7, -0.4])
    qd = np.array([0.3, -1.1])
    tau = np.array([12.0, 3.0])
    ext = np.array([0.5, -0.2])
    reset(state, q, qd, 0.01)
    p, w = model_arrays(arm)
    assert ekf_step(params, state, p, w, q, tau, ext)
    x_post = state.x.copy()
    assert ekf_step(params, state, p, w, q, tau, ext)  # predicts from x_post
    qh, vh = x_post[:n], x_post[n:2 * n]
    u = tau + ext
    np.testing.assert_allclose(state.a0, arm.forward_dynamics(qh, vh, u), rtol=1e-10,
                               atol=1e-10)
    e = 1e-6
    Jq = np.zeros((n, n))
    Jv = np.zeros((n, n))
    for j in range(n):
        d = np.zeros(n)
        d[j] = e
        Jq[:, j] = (arm.forward_dynamics(qh + d, vh, u) - arm.forward_dynamics(qh - d, vh, u)) / (2 * e)
        Jv[:, j] = (arm.forward_dynamics(qh, vh + d, u) - arm.forward_dynamics(qh, vh - d, u)) / (2 * e)
    np.testing.assert_allclose(state.dadq, Jq, rtol=1e-7, atol=1e-6)
    np.testing.assert_allclose(state.dadqd, Jv, rtol=1e-7, atol=1e-6)
    assert_spd(state.P)


def test_jacobian_every_reuses_the_jacobian_and_stays_close():
    """``jacobian_every = 10`` (the cost option for h = 1e-5 s) gives nearly the same
    estimate on the pendulum (2.8 s after a fault at 0.2 s, EKF at 1e-3 s)."""
    arm = pendulum()
    q0 = 0.6
    g0 = arm.gravity_torque([q0])
    y, tau, f = simulate(arm, [q0], [0.0], 3.0, lambda t, q, qd: g0 + 20.0 * (q0 - q) - 3.0 * qd,
                         lambda t: np.array([0.05 if t >= 0.2 else 0.0]))
    a = run_offline(arm, y, tau, H, EkfGains(), sigma_enc=SIGMA_ENC)
    b = run_offline(arm, y, tau, H, EkfGains(jacobian_every=10), sigma_enc=SIGMA_ENC)
    assert np.max(np.abs(a["fault"] - b["fault"])) < 2e-3
    assert abs(b["fault"][-1, 0] - 0.05) < 2e-3


@pytest.mark.parametrize("field", ["sigma_a", "sigma_f", "sigma_q", "r_floor", "fd_step"])
@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf])
def test_bad_gains_raise_naming_the_field(field, bad):
    with pytest.raises(ValueError, match=field):
        EkfGains(**{field: bad})


@pytest.mark.parametrize("bad", [0, -3, 2.5, True])
def test_bad_jacobian_every(bad):
    with pytest.raises(ValueError, match="jacobian_every"):
        EkfGains(jacobian_every=bad)


def test_make_ekf_and_reset_validate():
    arm = paper_3dof().arm
    with pytest.raises(ValueError, match="sigma_enc"):
        make_ekf(EkfGains(), -1.0, H, 2, arm.joint_damping())
    with pytest.raises(ValueError, match="h"):
        make_ekf(EkfGains(), 0.0, 0.0, 2, arm.joint_damping())
    with pytest.raises(ValueError, match="n"):
        make_ekf(EkfGains(), 0.0, H, 3, arm.joint_damping())
    params, state = make_ekf(EkfGains(), 0.0, H, 2, arm.joint_damping())
    with pytest.raises(ValueError, match="p_fault"):
        reset(state, [0.1, 0.2], [0.0, 0.0], 0.0)
    reset(state, [0.1, 0.2], None, np.deg2rad(20.0) ** 2, correlated=True)
    np.testing.assert_array_equal(state.x, [0.1, 0.2, 0, 0, 0, 0])
    assert state.P[0, 4] < 0 and state.P[0, 4] == state.P[4, 0]
    assert_spd(state.P)

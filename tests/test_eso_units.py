"""The paper's ESO (13)/(38) and the leakage ESO on synthetic single-joint signals with known
answers (no plant, no kernel)."""

import numpy as np
import pytest
from scipy.linalg import expm

from hydroftc.estimation.eso import (
    EsoGains,
    LeakageGains,
    discretise_eso,
    encoder_part_matrices,
    nb_eso_step,
    nb_leakage_step,
)

Q0 = 0.7  # true joint angle, rad (constant)
F_ENC = np.deg2rad(10.0)  # encoder step fault, rad
F_TRUE = np.array([0.0, 0.0, 30.0])  # true contact force, N (= the exact model's K_e p n)
F_OFF = np.array([-2.0, 1.5, 5.0])  # force-sensor offset fault, N


def _run_eso(g, h, T, y=Q0 + F_ENC, record_every=1):
    """Run nb_eso_step from x1_hat = q, x2_hat = xf1_hat = 0, xf2_hat = 0 with constant
    inputs: encoder y, exact model acceleration 0, F_m = F_true + offset, model force F_true."""
    P = discretise_eso(g, LeakageGains(n=1), h)
    z = np.array([[Q0, 0.0, 0.0]])
    zf2 = np.zeros(3)
    yy, acc = np.array([y]), np.zeros(1)
    fm = F_TRUE + F_OFF
    N = int(round(T / h))
    out_t, out_z, out_f = [0.0], [z[0].copy()], [zf2.copy()]
    for k in range(1, N + 1):
        nb_eso_step(P, z, zf2, yy, acc, fm, F_TRUE)
        if k % record_every == 0:
            out_t.append(k * h)
            out_z.append(z[0].copy())
            out_f.append(zf2.copy())
    return np.array(out_t), np.array(out_z), np.array(out_f)


def test_force_fault_estimate_converges_to_offset():
    """Force part of (13): with an exact wall model, F_m_hat - F_m = xf2_hat - f_ss2, so
    xf2_hat' = -eta_f2/sigma1^3 (xf2_hat - f_ss2): the estimate converges exponentially,
    xf2_hat(t) = f_ss2 (1 - exp(-eta_f2 t / sigma1^3)), to the sensor offset."""
    g = EsoGains(n=1)
    k = 200.0 / 0.1**3
    t, _, f = _run_eso(g, 1e-5, 2e-3)
    for i in (1, 2, 5, 10):
        np.testing.assert_allclose(f[i], F_OFF * (1 - np.exp(-k * t[i])), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(f[-1], F_OFF, rtol=0, atol=1e-6)


def test_force_fault_with_sign_term_finite_time():
    """(38) with the sign term: e' = -k e - k3 sign(e) has |e|(t) = (|e0| + r) exp(-k t) - r,
    r = k3/k, reaching e = 0 in the finite time ln(1 + |e0|/r)/k and staying there."""
    g = EsoGains(n=1, eta_f3=50.0)
    k, k3 = 200.0 / 0.1**3, 50.0 / 0.1**3
    r = k3 / k
    t, _, f = _run_eso(g, 2.5e-6, 1e-4)
    e0 = np.abs(F_OFF)
    for i in range(len(t)):
        mag = np.maximum((e0 + r) * np.exp(-k * t[i]) - r, 0.0)
        np.testing.assert_allclose(F_OFF - f[i], np.sign(F_OFF) * mag, atol=1e-9)
    t_reach = np.log(1 + e0.max() / r) / k
    assert np.all(f[t > t_reach + 2.5e-6] == F_OFF)  # exactly at the offset, no chattering


@pytest.mark.parametrize("eta_f3", [None, 50.0])
def test_eso_independent_of_step_size(eta_f3):
    """The exact ZOH discretisation solves the observer ODE exactly for held inputs, so the
    estimates at equal times do not depend on the observer step (h = 1e-5 vs 2.5e-6):
    encoder states and force-fault estimate agree to 1% of the fault size (in fact to
    rounding)."""
    g = EsoGains(n=1, eta_f3=eta_f3)
    ta, za, fa = _run_eso(g, 1e-5, 0.02)
    tb, zb, fb = _run_eso(g, 2.5e-6, 0.02, record_every=4)
    np.testing.assert_allclose(ta, tb, atol=1e-15)
    # during the fast force transient (t = 1e-5 .. 5e-5) and after
    assert np.max(np.abs(fa - fb)) <= 0.01 * np.max(np.abs(F_OFF))
    assert np.max(np.abs(za - zb)) <= 0.01 * F_ENC
    assert np.max(np.abs(fa - fb)) <= 1e-9 and np.max(np.abs(za - zb)) <= 1e-9
    assert np.max(np.abs(fa[1] - F_OFF)) > 0.1  # the compared window includes the transient


def _paper_roots(g):
    s, a1, a2, ef = g.sigma1, g.alpha1[0], g.alpha2[0], g.eta_f1[0]
    a = a1 / (s + ef)
    b = a2 / (s * (s + ef))
    c = ef / (s**2 * (s + ef))
    return a, b, c, np.sort(np.roots([1.0, a + c, b]).real)


def test_encoder_part_characteristic_polynomial():
    """Eliminating y_hat by (18) makes the encoder part linear with characteristic
    polynomial s (s^2 + (a + c) s + b), a = alpha1/(sigma1 + eta_f1),
    b = alpha2/(sigma1 (sigma1 + eta_f1)), c = eta_f1/(sigma1^2 (sigma1 + eta_f1)); the zero
    root is the unobservable split between a constant q and a constant encoder fault."""
    g = EsoGains(n=1)
    A, _ = encoder_part_matrices(g, 0)
    a, b, c, roots = _paper_roots(g)
    ev = np.sort(np.linalg.eigvals(A).real)
    np.testing.assert_allclose(ev, [roots[0], roots[1], 0.0], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(np.poly(A), [1.0, a + c, b, 0.0], rtol=1e-9, atol=1e-9)


def test_encoder_step_fault_response_is_linear_prediction():
    """Response of the ESO (13), paper gains, to a 10 deg encoder step at t = 0 (q constant,
    exact model acceleration 0): it is the solution expm(A t) z0 + int expm(A s) B u ds of
    the continuous 3x3 linear system (to 1e-6); the fault estimate rises quickly (fast root
    ~ -(a + c)) to ~ c/(a + c) of the fault and then decays at the slow root of
    s^2 + (a + c) s + b (the fault is absorbed into x1_hat: c x2_hat - b xf1_hat is an
    invariant, zero here, so xf1_hat -> 0 as x2_hat -> 0)."""
    g = EsoGains(n=1)  # paper gains, Section V-B1
    A, B = encoder_part_matrices(g, 0)
    a, b, c, roots = _paper_roots(g)
    h = 1e-3
    t, z, _ = _run_eso(g, h, 15.0)
    z0 = np.array([Q0, 0.0, 0.0])
    u = np.array([Q0 + F_ENC, 0.0])
    for tc in (0.002, 0.01, 0.05, 0.3, 2.0, 7.5, 15.0):
        aug = np.zeros((5, 5))
        aug[:3, :3] = A * tc
        aug[:3, 3:] = B * tc
        E = expm(aug)
        ref = E[:3, :3] @ z0 + E[:3, 3:] @ u
        i = int(round(tc / h))
        np.testing.assert_allclose(z[i], ref, rtol=0, atol=1e-6 * F_ENC)
    xf1 = z[:, 2]
    # quick rise (10 fast time constants ~ 0.1 s) to about c/(a+c) of the fault
    i = int(round(0.1 / h))
    assert xf1[i] == pytest.approx(c / (a + c) * F_ENC, rel=2e-2)
    # slow decay rate from a log fit over 5..15 s
    sel = (t >= 5.0) & (t <= 15.0)
    slope = np.polyfit(t[sel], np.log(xf1[sel]), 1)[0]
    assert slope == pytest.approx(roots[1], rel=0.1)
    assert slope == pytest.approx(roots[1], rel=1e-4)
    # invariant of the zero root
    np.testing.assert_allclose(c * z[:, 1] - b * z[:, 2], 0.0, atol=1e-10)
    # after the fast transient the estimates explain the reading: x1_hat + xf1_hat ~ y
    assert np.max(np.abs(z[100:, 0] + z[100:, 2] - (Q0 + F_ENC))) < 1e-3 * F_ENC


# ---- leakage ESO ---------------------------------------------------------------------------


def _run_leak(lg, h, T, x30, fgu, xl):
    """x3' = fgu - x_l integrated exactly (x3 linear in t), fed to nb_leakage_step."""
    P = discretise_eso(EsoGains(n=1), lg, h)
    zl = np.array([[x30, 0.0]])
    N = int(round(T / h))
    t = np.arange(N + 1) * h
    xlh = np.empty(N + 1)
    x3h = np.empty(N + 1)
    xlh[0], x3h[0] = 0.0, x30
    f = np.array([fgu])
    for k in range(N):
        nb_leakage_step(P, zl, np.array([x30 + (fgu - xl) * t[k]]), f)
        x3h[k + 1], xlh[k + 1] = zl[0]
    return t, x3h, xlh


def test_leakage_eso_double_pole():
    """Leakage ESO (bandwidth form): the error dynamics (x3_hat - x3, xl_hat - x_l) have the
    double pole -w, w = alpha3/sigma2 (s^2 + 2 w s + w^2), so the discrete transition
    matrix has the double eigenvalue exp(-w h)."""
    lg = LeakageGains(n=1)  # alpha3 = 1, sigma2 = 0.01: w = 100 1/s
    h = 1e-5
    P = discretise_eso(EsoGains(n=1), lg, h)
    ev = np.linalg.eigvals(P.Phi_l[0])
    np.testing.assert_allclose(ev.real, np.exp(-100.0 * h), rtol=1e-6)
    np.testing.assert_allclose(ev.imag, 0.0, atol=1e-6)


@pytest.mark.parametrize("fgu,xl", [(5.0, 5.0), (8.0, 5.0), (-3.0, 2.5)])
def test_leakage_eso_recovers_constant_leakage(fgu, xl):
    """Leakage ESO on x3' = f + g u - x_l with known f + g u and constant x_l: starting
    from x3_hat = x3, xl_hat = 0, the estimate follows the double-pole transient
    xl_hat = x_l (1 - (1 + w t) exp(-w t)) and converges to x_l (to 1e-6 relative after
    20 time constants 1/w; after 10 the transient (1 + w t) e^{-w t} is still 5e-4).
    With fgu = x_l (steady x3) the held input is exact and the transient matches to 1e-9;
    with a ramping x3 the zero-order hold of x3 adds an O(w h) lag."""
    lg = LeakageGains(n=1)
    w = 100.0
    h = 1e-5
    t, x3h, xlh = _run_leak(lg, h, 20.0 / w, 400.0, fgu, xl)
    ref = xl * (1 - (1 + w * t) * np.exp(-w * t))
    tol = 1e-9 if fgu == xl else 5 * w * h
    np.testing.assert_allclose(xlh, ref, rtol=0, atol=tol * abs(xl))
    i10 = int(round(10.0 / w / h))
    assert abs(xlh[i10] - xl) == pytest.approx(11 * np.exp(-10) * abs(xl), rel=0.01)
    assert xlh[-1] == pytest.approx(xl, rel=1e-6)
    # x3_hat tracks the measured x3: continuous error x_l t exp(-w t), plus a one-step lag
    x3_true = 400.0 + (fgu - xl) * t
    bound = abs(xl) * t * np.exp(-w * t) * (1 + tol) + abs(fgu - xl) * h + 1e-9
    assert np.all(np.abs(x3h - x3_true) <= bound)


def test_encoder_offset_estimated_in_contact_within_predicted_time():
    """A 1-DOF link held against a wall (exact model, no noise): the wall stiffness makes a
    constant encoder offset observable (A1 in contact is Hurwitz for n = 1, unlike free
    motion), and the ESO (13) estimates it to 1 % within 1.5x the time its slowest
    linearised mode predicts; the envelope of the error decays at that mode's rate (10 %).

    Gains alpha1 = 50, alpha2 = 5 (sigma1, eta_f1, eta_f2 as in the paper) give that mode a
    damping of 2.4 1/s. With the paper's alpha1 = alpha2 = 2 it is 0.099 1/s at this pose,
    and sampling the coupling at h removes about omega^2 h / 2 of it (0.034 1/s at
    h = 1e-5 s): the reason the paper's ESO rings in case 2 (docs/reproduction.md)."""
    import numba as nb

    from hydroftc.analysis import eso_error_matrix
    from hydroftc.estimation.eso import EsoGains, LeakageGains, discretise_eso, nb_eso_step
    from hydroftc.model.arm import SerialArm

    L, m = 0.5, 2.0
    rod = np.diag([1e-4, m * L**2 / 12, m * L**2 / 12])
    arm = SerialArm.from_dh(a=[L], alpha=[0.0], d=[0.0], theta_offset=[0.0], mass=[m],
                            com=[[-L / 2, 0.0, 0.0]], inertia=[rod], gravity=(0.0, 0.0, -9.81))
    q0, Ke, nrm = 0.3, 5000.0, np.array([0.0, -1.0, 0.0])
    X0 = arm.fk([q0])
    offset = 0.002 + nrm @ X0  # 2 mm penetration at the true pose
    F = Ke * (offset - nrm @ X0) * nrm
    g = EsoGains(1, 0.1, 50.0, 5.0, 4.0, 200.0)
    A = eso_error_matrix(arm, np.array([q0]), g.as_mapping(LeakageGains(1)), K_e=Ke, nrm=nrm,
                         in_contact=True, model_state="true")
    ev = np.linalg.eigvals(A)
    assert np.all(ev.real < 0)  # observable in contact for n = 1
    slow = float(np.max(ev.real))
    h, f1 = 1e-5, 0.01
    P = discretise_eso(g, LeakageGains(1), h)
    Minv = 1.0 / arm.mass_matrix([q0])[0, 0]
    Jn = arm.jacobian([q0])[:, 0]

    @nb.njit
    def run(z, zf2, n_steps, err):
        acc = np.zeros(1)
        fmodel = np.zeros(3)
        y = np.array([q0 + f1])
        for k in range(n_steps):
            q = z[0, 0]
            pen = offset - (nrm[0] * L * np.cos(q) + nrm[1] * L * np.sin(q))
            for r in range(3):
                fmodel[r] = Ke * max(pen, 0.0) * nrm[r]
            # exact model at the true state: M^-1 (tau - G) = -M^-1 J^T F, plus (13)'s
            # M^-1 J^T (F_m - xf2_hat) with F_m = F
            acc[0] = -Minv * (Jn[0] * zf2[0] + Jn[1] * zf2[1] + Jn[2] * zf2[2])
            nb_eso_step(P, z, zf2, y, acc, F, fmodel)
            err[k] = z[0, 2] - f1

    t_pred = np.log(100.0 * 3.0) / -slow  # to 1 %, from an excitation up to 3x the offset
    n_steps = int(1.5 * t_pred / h)
    err = np.empty(n_steps)
    run(np.array([[q0 + f1, 0.0, 0.0]]), F.copy(), n_steps, err)
    t = (np.arange(n_steps) + 1) * h
    assert np.all(np.abs(err[t >= 1.5 * t_pred - 1e-9]) < 0.01 * f1)
    late = t > 0.3 * t_pred
    env_t, env = t[late], np.abs(err[late])
    peaks = (env[1:-1] > env[:-2]) & (env[1:-1] >= env[2:])
    rate = np.polyfit(env_t[1:-1][peaks], np.log(env[1:-1][peaks]), 1)[0]
    assert abs(rate - slow) < 0.1 * abs(slow), (rate, slow)

"""ESO stability (16)-(26), Lyapunov bounds (45)-(50) and fault observability."""

import json

import numpy as np
import pytest

from hydroftc.analysis import (
    analyze,
    eso_bounds,
    eso_error_matrix,
    fault_augmented_linearization,
    format_report,
    hurwitz_report,
    leakage_error_matrix,
    lyapunov,
    observability,
    observability_matrix,
    scaled_eso_matrix,
    static_stiffness,
)
from hydroftc.model.arm import SerialArm

G0 = 9.81


def paper_arm() -> SerialArm:
    """The paper's 3-DOF arm (Table 1 lengths and masses, uniform rods), joint 1 locked."""
    L = np.array([0.0, 0.5, 0.2])
    m = np.array([2.0, 5.1, 4.7])
    com = [[-li / 2, 0.0, 0.0] for li in L]
    inertia = [
        np.diag([0.0, mi * li**2 / 12, mi * li**2 / 12]) for mi, li in zip(m, L, strict=True)
    ]
    arm = SerialArm.from_dh(
        a=L,
        alpha=[np.pi / 2, 0, 0],
        d=[0, 0, 0],
        theta_offset=[0, 0, 0],
        mass=m,
        com=com,
        inertia=inertia,
    )
    return arm.lock({0: 0.0})


def pendulum(m=3.0, l=0.8):
    """1-DOF pendulum, joint axis z0 horizontal (gravity along -y): G = m g (l/2) cos q."""
    inertia = np.diag([0.0, m * l**2 / 12, m * l**2 / 12])
    arm = SerialArm.from_dh(
        a=[l],
        alpha=[0.0],
        d=[0.0],
        theta_offset=[0.0],
        mass=[m],
        com=[[-l / 2, 0.0, 0.0]],
        inertia=[inertia],
        gravity=(0.0, -G0, 0.0),
    )
    I_tot = m * l**2 / 12 + m * (l / 2) ** 2
    return arm, m * G0 * l / 2, I_tot


def case1_gains(n=2, **kw):
    g = {
        "sigma1": 0.1,
        "alpha1": np.full(n, 2.0),
        "alpha2": np.full(n, 2.0),
        "eta_f1": np.full(n, 4.0),
        "eta_f2": np.full(3, 200.0),
        "alpha3": np.full(n, 1.0),
        "sigma2": 0.01,
    }
    g.update(kw)
    return g


Q_CASE1 = np.radians([45.0, 45.0])


# ---- Lyapunov --------------------------------------------------------------------------
def _random_hurwitz(rng, N):
    X = rng.normal(size=(N, N))
    ev = np.linalg.eigvals(X)
    return X - (ev.real.max() + rng.uniform(0.1, 2.0)) * np.eye(N)


@pytest.mark.parametrize("N", [2, 5, 9])
def test_lyapunov_solution_satisfies_equation(rng, N):
    for _ in range(5):
        A = _random_hurwitz(rng, N)
        res = lyapunov(A)
        assert res["exists"]
        P = res["P"]
        R = A.T @ P + P @ A + np.eye(N)
        scale = np.linalg.norm(A.T @ P) + np.linalg.norm(P @ A) + np.sqrt(N)
        assert np.linalg.norm(R) / scale < 1e-9
        assert res["residual"] < 1e-9
        np.testing.assert_allclose(P, P.T, atol=0)
        assert res["positive_definite"] and np.linalg.eigvalsh(P)[0] > 0
        # independent solve: (I kron A^T + A^T kron I) vec(P) = -vec(I)
        K = np.kron(np.eye(N), A.T) + np.kron(A.T, np.eye(N))
        P_ref = np.linalg.solve(K, -np.eye(N).reshape(-1, order="F")).reshape(N, N, order="F")
        assert np.max(np.abs(P - P_ref)) <= 1e-9 * np.max(np.abs(P_ref))


def test_lyapunov_on_stiff_matrices():
    """Stiff Hurwitz cases from this model: the bandwidth leakage ESO (Jordan blocks) and
    the case-1 ESO matrix shifted by -0.5 I (rates from 0.5 to 2e5 1/s)."""
    A = leakage_error_matrix(case1_gains(), form="bandwidth")
    res = lyapunov(A)
    assert res["exists"] and res["residual"] < 1e-9
    A = eso_error_matrix(paper_arm(), Q_CASE1, case1_gains()) - 0.5 * np.eye(9)
    res = lyapunov(A)
    assert res["exists"] and res["residual"] < 1e-9 and res["positive_definite"]


def test_non_hurwitz_has_no_P():
    for A in (
        np.array([[0.0, 1.0], [0.0, -1.0]]),  # zero eigenvalue
        np.array([[1.0, 0.0], [0.0, -1.0]]),  # unstable
        np.array([[0.0, 1.0], [-1.0, 0.0]]),  # centre
        leakage_error_matrix(case1_gains()),  # the as-written leakage ESO
    ):
        rep = hurwitz_report(A)
        assert not rep["hurwitz"]
        res = lyapunov(A)
        assert res["exists"] is False and "P" not in res and "not Hurwitz" in res["reason"]
        assert eso_bounds(np.zeros((9, 9)), 0.1)["exists"] is False


# ---- the ESO error matrix ----------------------------------------------------------------
def _joint_block_coefficients(g, i):
    s1, a1, a2, e1 = g["sigma1"], g["alpha1"][i], g["alpha2"][i], g["eta_f1"][i]
    a = a1 / (s1 + e1)
    b = a2 / (s1 * (s1 + e1))
    c = e1 / (s1**2 * (s1 + e1))
    return a, b, c


@pytest.mark.parametrize(
    "gains",
    [case1_gains(), case1_gains(alpha1=np.array([2.0, 3.0]), eta_f1=np.array([4.0, 6.0]))],
)
def test_case1_free_motion_singular_with_slow_mode(gains):
    """Case-1 gains, free motion, model at the true state: per joint the block of
    (x~1, x~2, x~f1) is [[-a, 1, -a], [-b, 0, -b], [-c, 0, -c]]: a zero eigenvalue
    (x~1 = -x~f1) and s^2 + (a + c) s + b for z = x~1 + x~f1."""
    arm = paper_arm()
    A = eso_error_matrix(arm, Q_CASE1, gains)
    n = 2
    rep = hurwitz_report(A)
    assert rep["singular"] and rep["n_zero"] == n and not rep["hurwitz"]
    ev = np.linalg.eigvals(A)
    slow_rates = []
    for i in range(n):
        a, b, c = _joint_block_coefficients(gains, i)
        idx = [i, n + i, 2 * n + i]
        blk = A[np.ix_(idx, idx)]
        ref = np.array([[-a, 1, -a], [-b, 0, -b], [-c, 0, -c]])
        np.testing.assert_allclose(blk, ref, rtol=1e-12, atol=0)
        # roots of s^2 + (a+c) s + b, cancellation-free
        p = a + c
        fast = -(p + np.sqrt(p * p - 4 * b)) / 2
        slow = b / fast
        slow_rates.append(-slow)
        for lam in (fast, slow):
            assert np.min(np.abs(ev - lam)) <= 1e-9 * abs(lam)
    # the slow mode near -alpha2 sigma1 / eta_f1 (~ -0.05 1/s for the paper's gains)
    assert rep["slowest_decaying"]["rate"] == pytest.approx(min(slow_rates), rel=1e-9)
    if np.all(gains["alpha1"] == 2.0):
        assert rep["slowest_decaying"]["rate"] == pytest.approx(0.0498, abs=2e-4)
        assert rep["slowest_decaying"]["time_constant"] == pytest.approx(20.09, abs=0.05)
    # the force-fault modes
    for lam in -gains["eta_f2"] / gains["sigma1"] ** 3:
        assert np.min(np.abs(ev - lam)) <= 1e-9 * abs(lam)


def test_scaled_form_eigenvalues_and_blocks():
    g = case1_gains()
    A = eso_error_matrix(paper_arm(), Q_CASE1, g, K_e=5000.0, in_contact=True)
    A1 = scaled_eso_matrix(A, g["sigma1"])
    ev = np.sort_complex(np.linalg.eigvals(A))
    ev1 = np.sort_complex(np.linalg.eigvals(A1))
    np.testing.assert_allclose(ev1, g["sigma1"] * ev, rtol=1e-8, atol=1e-9)
    D = g["sigma1"] / (g["sigma1"] + g["eta_f1"])
    np.testing.assert_allclose(np.diag(A1[:2, :2]), -g["alpha1"] * D, rtol=1e-12)
    np.testing.assert_allclose(A1[:2, 2:4], np.eye(2), rtol=1e-12)  # (1, 2) block: I


def _paper_eso_xhat_dot(arm, xhat, x1, f1, f2, g, K_e, nrm, offset, model_state):
    """Nonlinear ESO right-hand side, straight from the equations in stability.py.

    Truth: static pose x1 (qd = 0) held by tau = G - J^T F, faults f1, f2 constant.
    """
    n = arm.n
    xh1, xh2, xhf1, xhf2 = xhat[:n], xhat[n : 2 * n], xhat[2 * n : 3 * n], xhat[3 * n :]

    def wall(q):
        return K_e * max(0.0, offset - nrm @ arm.fk(q)) * nrm

    F = wall(x1)
    tau = arm.gravity_torque(x1) - arm.jacobian(x1).T @ F
    y, Fm = x1 + f1, F + f2
    s1 = g["sigma1"]
    e_y = (xh1 + xhf1 - y) / (1 + g["eta_f1"] / s1)
    qm, qdm = (x1, np.zeros(n)) if model_state == "true" else (xh1, xh2)
    Minv = np.linalg.inv(arm.mass_matrix(qm))
    a = Minv @ (tau - arm.coriolis(qm, qdm) @ qdm - arm.gravity_torque(qm))
    d1 = xh2 - g["alpha1"] / s1 * e_y
    d2 = a + Minv @ arm.jacobian(qm).T @ (Fm - xhf2) - g["alpha2"] / s1**2 * e_y
    d3 = -g["eta_f1"] / s1**3 * e_y
    d4 = -g["eta_f2"] / s1**3 * (wall(xh1) + xhf2 - Fm)
    return np.concatenate([d1, d2, d3, d4])


@pytest.mark.parametrize("model_state", ["true", "estimated"])
@pytest.mark.parametrize("in_contact", [False, True])
def test_error_matrix_matches_finite_differences_of_the_observer(model_state, in_contact):
    """A = d(e')/de = d(xhat')/d(xhat) at xhat = x (e = x - xhat, the truth is static)."""
    arm = paper_arm()
    g = case1_gains()
    q = np.radians([35.0, 50.0])
    nrm = np.array([0.0, 0.0, 1.0])
    K_e = 5000.0
    offset = arm.fk(q)[2] + (0.006 if in_contact else -0.05)  # 6 mm in, or 5 cm clear
    F0 = K_e * max(0.0, offset - nrm @ arm.fk(q)) * nrm
    f1, f2 = np.array([0.01, -0.02]), np.array([0.5, -1.0, 2.0])
    x = np.concatenate([q, np.zeros(2), f1, f2])
    N = x.size
    A_fd = np.zeros((N, N))
    h = 1e-6
    for j in range(N):
        d = np.zeros(N)
        d[j] = h
        fp = _paper_eso_xhat_dot(arm, x + d, q, f1, f2, g, K_e, nrm, offset, model_state)
        fm = _paper_eso_xhat_dot(arm, x - d, q, f1, f2, g, K_e, nrm, offset, model_state)
        A_fd[:, j] = (fp - fm) / (2 * h)
    A = eso_error_matrix(
        arm,
        q,
        g,
        K_e=K_e,
        nrm=nrm,
        in_contact=in_contact,
        model_state=model_state,
        contact_force=F0,
    )
    for r in range(N):
        scale = max(1.0, np.max(np.abs(A_fd[r])))
        assert np.max(np.abs(A[r] - A_fd[r])) <= 1e-6 * scale, r


def test_estimated_model_state_destabilises_case1():
    """Model terms at the estimate add -M^-1 dG/dq to x~2': unstable above horizontal."""
    arm = paper_arm()
    A_true = eso_error_matrix(arm, Q_CASE1, case1_gains())
    A_est = eso_error_matrix(arm, Q_CASE1, case1_gains(), model_state="estimated")
    dG = static_stiffness(arm, Q_CASE1)
    Minv = np.linalg.inv(arm.mass_matrix(Q_CASE1))
    np.testing.assert_allclose(
        A_est - A_true,
        np.block([[np.zeros((2, 9))], [-Minv @ dG, np.zeros((2, 7))], [np.zeros((5, 9))]]),
        atol=1e-12,
    )
    rep = hurwitz_report(A_est)
    assert rep["n_unstable"] >= 1 and rep["max_real"] > 1.0


def test_leakage_forms():
    g = case1_gains(alpha3=np.array([1.0, 2.0]), sigma2=0.01)
    a = g["alpha3"] / g["sigma2"]
    A = leakage_error_matrix(g)
    ev = np.sort(np.linalg.eigvals(A).real)
    ref = np.sort(np.concatenate([-a * (1 + np.sqrt(2)), -a * (1 - np.sqrt(2))]))
    np.testing.assert_allclose(ev, ref, rtol=1e-12)
    B = leakage_error_matrix(g, form="bandwidth")
    for i in range(2):  # (s + a)^2 per joint: trace -2a, determinant a^2
        blk = B[np.ix_([i, 2 + i], [i, 2 + i])]
        assert np.trace(blk) == pytest.approx(-2 * a[i], rel=1e-14)
        assert np.linalg.det(blk) == pytest.approx(a[i] ** 2, rel=1e-12)
    assert hurwitz_report(B)["hurwitz"] and not hurwitz_report(A)["hurwitz"]


# ---- observability ----------------------------------------------------------------------
def test_static_stiffness_pendulum():
    arm, mgl, _ = pendulum()
    for q in (0.0, 0.4, 1.3, -2.0):
        assert arm.gravity_torque([q])[0] == pytest.approx(mgl * np.cos(q), rel=1e-12)
        K = static_stiffness(arm, [q])
        assert K[0, 0] == pytest.approx(-mgl * np.sin(q), abs=1e-8 * mgl)


@pytest.mark.parametrize("q", [0.0, 0.7, -1.2, np.pi / 2])
def test_pendulum_observability_hand_computed(q):
    """x = (q, qd, f1), y = q + f1: A = [[0,1,0],[k,0,0],[0,0,0]], k = m g l_c sin q / I,
    O = [[1,0,1],[0,1,0],[k,0,0]], rank 3 iff k != 0 (G singular at q = 0)."""
    arm, mgl, I_tot = pendulum()
    k = mgl * np.sin(q) / I_tot
    A, C = fault_augmented_linearization(arm, [q])
    A_ref = np.array([[0.0, 1.0, 0.0], [k, 0.0, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(A, A_ref, atol=1e-8 * mgl / I_tot)
    np.testing.assert_array_equal(C, [[1.0, 0.0, 1.0]])
    O_ref = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0], [k, 0.0, 0.0]])
    np.testing.assert_allclose(observability_matrix(A, C), O_ref, atol=1e-8 * mgl / I_tot)
    res = observability(arm, [q])
    assert res["n_states"] == 3
    if q == 0.0:
        assert res["rank"] == 2 and not res["observable"] and res["weak"]
        d = res["unobservable_direction"]  # the offset and the angle trade one for one
        assert set(d) == {"q1", "f1_1"} and d["q1"] == pytest.approx(-d["f1_1"])
    else:
        assert res["rank"] == 3 and res["observable"] and not res["weak"]
        # normalised: w0^2 = S / I with S = mgl max(|cos q|, |sin q|), so k_s = k / w0^2
        ks = np.sin(q) / max(abs(np.cos(q)), abs(np.sin(q)))
        O_s = np.array([[1.0, 0.0, 1.0], [0.0, 1.0, 0.0], [ks, 0.0, 0.0]])
        sv = np.linalg.svd(O_s, compute_uv=False)
        assert res["min_singular_value"] == pytest.approx(sv[-1], rel=1e-6)


def test_pendulum_near_singular_pose_is_weak():
    arm, _, _ = pendulum()
    assert observability(arm, [1e-5])["weak"]
    assert observability(arm, [1e-5])["rank"] == 3


def test_contact_stiffness_restores_observability():
    """At q = 0 gravity gives no stiffness, but a wall with normal along J does."""
    arm, _, _ = pendulum()
    free = observability(arm, [0.0], K_e=5000.0, nrm=(0, 1, 0), in_contact=False)
    contact = observability(arm, [0.0], K_e=5000.0, nrm=(0, 1, 0), in_contact=True)
    assert free["rank"] == 2
    assert contact["n_states"] == 6 and contact["rank"] == 6 and not contact["weak"]
    A, C = fault_augmented_linearization(arm, [0.0], K_e=5000.0, nrm=(0, 1, 0), in_contact=True)
    assert C.shape == (4, 6) and A.shape == (6, 6)


# ---- analyze / report / validation --------------------------------------------------------
def test_analyze_contract_and_report():
    arm = paper_arm()
    poses = np.radians([[45.0, 45.0], [40.0, 50.0], [50.0, 40.0]])
    res = analyze(arm, poses, case1_gains(), K_e=5000.0, nrm=(0, 0, 1))
    json.dumps(res)  # plain floats, lists and bools
    for mode in ("free", "contact"):
        e = res["eso"][mode]
        assert {"eigenvalues", "hurwitz", "max_real"} <= set(e)
        assert all(len(v) == 2 for v in e["eigenvalues"])
        o = res["observability"][mode]
        assert {"rank", "n_states", "min_singular_value"} <= set(o)
    assert res["eso"]["free"]["singular"] and not res["eso"]["free"]["hurwitz"]
    assert res["eso"]["free"]["bounds"]["exists"] is False
    assert not res["leakage_eso"]["hurwitz"] and res["leakage_eso"]["bandwidth"]["hurwitz"]
    assert res["observability"]["free"]["n_states"] == 6
    assert res["observability"]["contact"]["n_states"] == 9
    assert len(res["poses"]) == 3
    text = format_report(res)
    assert "singular in free motion" in text and "time constant" in text
    assert "NOT stable" in text  # the as-written leakage ESO


def test_bounds_where_P_exists():
    """eso_bounds on a Hurwitz A1: gamma per (48) and the theorem's condition."""
    A1 = -np.eye(9)  # P1 = I/2
    b = eso_bounds(A1, 0.1, fault_rate_bound=(0.2, 3.0))
    assert b["exists"] and b["lambda_max_PtP"] == pytest.approx(0.25)
    m = 1 / 0.1 - 0.01 * 0.25
    assert b["margin"] == pytest.approx(m) and b["condition_holds"]
    assert b["gamma"] == pytest.approx(m / 0.5) and b["gamma_paper"] == pytest.approx(m / 2)
    assert b["Delta"] == pytest.approx(0.5 * 0.01 * (2 * 0.2**2 + 3.0**2))
    b = eso_bounds(-0.001 * np.eye(9), 0.1)  # P1 = 500 I: 10 - 0.01 * 250000 < 0
    assert b["exists"] and not b["condition_holds"] and b["gamma"] is None


@pytest.mark.parametrize(
    ("change", "name"),
    [
        ({"sigma1": 0.0}, "sigma1"),
        ({"sigma1": -0.1}, "sigma1"),
        ({"sigma2": float("nan")}, "sigma2"),
        ({"alpha1": np.array([2.0, -1.0])}, "alpha1"),
        ({"alpha2": np.array([2.0, 2.0, 2.0])}, "alpha2"),
        ({"eta_f1": np.array([4.0, np.inf])}, "eta_f1"),
        ({"eta_f2": np.array([200.0, 200.0])}, "eta_f2"),
        ({"alpha3": 1.0}, "alpha3"),
        ({"foo": 1.0}, "foo"),
        ({"eta_f2": "missing"}, "eta_f2"),
    ],
)
def test_bad_gains_name_the_gain(change, name):
    g = case1_gains()
    g.update(change)
    g = {k: v for k, v in g.items() if not (isinstance(v, str) and v == "missing")}
    with pytest.raises(ValueError, match=name):
        eso_error_matrix(paper_arm(), Q_CASE1, g)
    with pytest.raises(ValueError, match=name):
        analyze(paper_arm(), Q_CASE1, g, K_e=0.0, nrm=(0, 0, 1))


def test_bad_arguments():
    arm = paper_arm()
    with pytest.raises(ValueError, match="model_state"):
        eso_error_matrix(arm, Q_CASE1, case1_gains(), model_state="measured")
    with pytest.raises(ValueError, match="nrm"):
        eso_error_matrix(arm, Q_CASE1, case1_gains(), nrm=(0, 0, 0))
    with pytest.raises(ValueError, match="q"):
        eso_error_matrix(arm, [0.1, 0.2, 0.3], case1_gains())
    with pytest.raises(ValueError, match="form"):
        leakage_error_matrix(case1_gains(), form="paper")


def test_hurwitz_but_theorem_condition_fails():
    """Case-2 gains, model at the estimate, elbow-up contact pose (X = 0.45, Z = 0.4 m) at
    30 N: A1 is Hurwitz, P1 exists, but 1/sigma1 - sigma1^2 lmax(P1^T P1) < 0, so (48)-(50)
    give no decay rate."""
    arm = paper_arm()
    q = np.radians([23.5991266, 68.74619081])
    np.testing.assert_allclose(arm.fk(q)[[0, 2]], [0.45, 0.4], atol=1e-8)
    res = analyze(
        arm, q, case1_gains(), K_e=5000.0, nrm=(0, 0, 1), offset=0.406, model_state="estimated"
    )
    e = res["eso"]["contact"]
    assert res["poses"][0]["contact_force"][2] == pytest.approx(30.0, rel=1e-6)
    assert e["hurwitz"] and e["bounds"]["exists"] and e["bounds"]["P_positive_definite"]
    assert e["bounds"]["lyapunov_residual"] < 1e-9
    assert not e["bounds"]["condition_holds"] and e["bounds"]["gamma"] is None
    assert "condition fails" in format_report(res)


def test_impedance_force_loop_routh_matches_roots():
    """Routh-Hurwitz verdict of the PB-IC loop agrees with the polynomial roots; the paper's
    printed case-2 gains (B = 100) are unstable, B = 300 is stable."""
    from hydroftc.analysis.impedance import force_loop

    paper = force_loop(10, 100, 500, 4, 60, 5000)
    assert not paper["stable"] and paper["max_real"] > 0
    assert abs(paper["routh_margin"] - 100 * 20500 / (10 * 60 * 5000)) < 1e-12
    ours = force_loop(10, 300, 500, 4, 60, 5000)
    assert ours["stable"] and ours["max_real"] < 0

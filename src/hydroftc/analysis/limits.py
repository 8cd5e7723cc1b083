"""The limit set by model error: how well can ANY estimator know a slow encoder fault?

Setting (issue 13, item 2). The measured outputs are the encoder readings ``y = q + f``
(n,), the actuator forces from the pressure sensors ``x3 = A1 P1 - A2 P2`` (n,) (fault-free,
Assumption 3) and, where the scenario has a wall, the force sensor ``F_m`` (3,). The nominal
model links them through the torque balance (4) and the wall (1)::

    J_a(q) x3 = M(q) q'' + C(q, q') q' + G(q) + D q' - J(q)^T F      (n rows, N m)
    n . F     = K_e max(0, offset - n . X(q))                         (1 row, N; wall only)

A slow fault is (nearly) constant over the analysis window, so ``y' = q'`` and
``y'' = q''``: velocities and accelerations are known; the fault enters only through the
configuration. Write the residual of the model at a hypothesis ``(q, theta)`` as
``g(q, theta) = [tau(q, q', q''; theta) - J_a(q) x3 ;  K_e(theta) pen(q; theta)]``, zero at
the truth. A hypothesis ``(f', theta')`` explains the data of ``(f, theta)`` iff
``g(y - f', theta') = g(y - f, theta)`` at every sample; to first order along the path::

    S_f (f' - f) = S_theta (theta' - theta),     S_f = dg/dq,  S_theta = dg/dtheta

stacked over the window's samples: ``S_f`` is (N p, n), ``S_theta`` (N p, k) with
``p = n`` (+1 with a wall). ``S_f``: central differences of the model torque at fixed
``q', q'', F`` minus ``J_a'(q) x3`` (zero for rotary actuators), and ``-K_e n^T J`` on the
wall row while in contact. ``S_theta``: the dynamics are linear in each link's mass and
inertia, so the column of a relative mass scale is exact (torque of the link alone);
COM offsets enter quadratically (parallel axis) and their central difference is exact too;
wall stiffness ``K_e pen`` (relative) and wall offset ``K_e`` (per m) enter the wall row.

Parameter box: ``theta' - theta`` ranges over the differences of two admissible
parameter sets; with ``u = (theta' - theta) / 2`` in the box of half-widths ``h`` and
``e = (f' - f) / 2``, the two hypotheses ``theta_0 +- u`` with faults ``f_0 +- e`` give the
same outputs, so every estimator is wrong by at least ``|e_j|`` on one of them.

**The limit (any estimator).** ``L_j = max { |e_j| : S_f e = S_theta u, |u_i| <= h_i }``, a
linear program: with ``Pi`` the W-orthogonal projector on ``range(S_f)``,
``P = (S_f^T W S_f)^-1 S_f^T W S_theta`` and ``R = (I - Pi) W^(1/2) S_theta``, the
consistent ``u`` are the null space of ``R`` (``u = diag(h) Z z``; numerical null space:
singular values of ``R diag(h)`` below ``rtol`` times the largest of
``W^(1/2) S_theta diag(h)``) and ``e = P u``; ``L_j = max |(P diag(h) Z z)_j|`` subject to
``|Z z|_inf <= 1`` (`scipy.optimize.linprog`). It is a lower bound for every estimator
(the extreme pair is indistinguishable in the noise-free, linearised outputs) and it is
attained by the Chebyshev centre of the consistent set, so it is the limit of this model.
It is zero where the trajectory excites the parameters differently from the fault (then
a joint fault + parameter estimator identifies both, given enough time and little noise).

**The nominal-model bias.** An estimator that trusts the nominal parameters (gravity EKF,
any fault-only least-squares fit) converges to ``f + P dtheta``; its worst case over the
box is ``B_j = sum_i |P_ji| h_i`` (the exact L1 form of the box). ``L_j <= B_j``.

``W`` is the inverse noise covariance of the rows: torque rows ``1 / (J_a^2 (A1^2 + A2^2)
sigma_P^2)``, wall row ``1 / sigma_F^2``; the identity (SI units, N m and N) if either noise
is zero. ``L`` does not depend on ``W`` (an equality constraint); ``B`` does.

**With noise (two-point bound).** ``L`` is the noise-free limit and it is discontinuous:
a window of three samples of a moving pendulum already "separates" a fault from a mass
error. With the noise, two hypotheses whose mean outputs differ by less than the noise
cannot be told apart: with W whitened and scaled by the number of measurements each
analysis sample stands for (``sample_rate_hz * dt_sample``), the pair ``(f_0 +- e,
theta_0 +- u)`` is at Mahalanobis distance ``d = 2 |A e - B u|`` (``A = W^(1/2) S_f``,
``B = W^(1/2) S_theta``); for ``d <= 1`` every test between them errs with probability
``>= Phi(-1/2) = 31 %`` (Le Cam), so no estimator guarantees ``|f_hat_j - f_j| < |e_j|``
with confidence above 69 %. ``L^noise_j = max { |e_j| : |A e - B u| <= 1/2, |u_i| <= h_i }
= max_v (P v)_j + sigma_j sqrt(1/4 - |R v|^2)`` with ``u = diag(h) v``,
``sigma_j = sqrt((A^T A)^-1_jj)`` (a concave maximisation over the box, SLSQP from the LP
optimum; ``L^noise >= L + sigma_j / 2``). It is continuous, grows as the window shrinks
and reduces to the noise-only term ``sigma_j / 2`` at zero uncertainty. White noise at
the control rate is optimistic (real sensors are band-limited and correlated): treat it
as the floor it is.

Assumptions: (i) the fault is constant over the window (a drift of rate ``r`` adds an error
of order ``r T``, not counted); (ii) first-order linearisation in ``f`` and ``theta``;
(iii) the window is the whole trajectory or, with ``window_s``, every sliding window of
that length (the reported figure is the worst window: a guarantee must hold at all
times); (iv) only the mechanical channels above: the chamber-continuity equation (6) also
carries q (through the chamber volumes and ``A J_a(q) q'``), but it is usable only with a
trusted valve, bulk-modulus and leakage model; it is not used. Leakage enters (6) only,
not the torque balance (the pressure sensors measure the torque whatever the leakage), so
it does not limit the encoder-fault estimate in this bound (reported as such).
A path where the stacked ``S_f`` is singular (no torque gradient: a pendulum held
horizontal, ``tau = m g l cos q`` with ``d tau / dq = -m g l sin q = 0`` at ``q = 0``; the
paper arm with link 3 horizontal for joint 3) leaves the fault unobservable: every
figure is infinite there (None in JSON, "unobservable" in the text).

Shapes: n joints, N samples, k uncertain parameters; angles rad inside, deg in reports.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from hydroftc.model.arm import L_COM, L_INERTIA, L_MASS, SerialArm

from .observability import FD_STEP, _unit_normal

__all__ = ["PathSamples", "Uncertainty", "nominal_bias", "sensitivities",
           "slow_fault_limit", "scenario_path", "scenario_limit", "format_limit"]

#: relative null-space tolerance of ``R diag(h)`` (module docstring)
NULL_RTOL = 1e-6
#: relative singularity tolerance of ``W^(1/2) S_f`` (fault unobservable below it)
SINGULAR_RTOL = 1e-9


@dataclass(frozen=True)
class Uncertainty:
    """Half-widths of the parameter box (defaults: the mismatch targets of issue 13).

    mass_rel: each link's mass and inertia scale in ``[1 - x, 1 + x]``; com_m: each COM
    coordinate (link frame) ``+- y`` m; leakage_scale: plant ``C_leak`` up to ``k`` times
    nominal (does not enter the torque channel); wall_stiffness_rel: ``K_e (1 +- z)``;
    wall_offset_m: wall moved ``+- w`` m along its normal.
    """

    mass_rel: float = 0.10
    com_m: float = 0.0
    leakage_scale: float = 2.0
    wall_stiffness_rel: float = 0.20
    wall_offset_m: float = 0.0

    def __post_init__(self):
        for k, v in asdict(self).items():
            if not (np.isfinite(v) and v >= 0.0):
                raise ValueError(f"{k}: must be finite and >= 0, got {v!r}")

    def scaled(self, s: float) -> Uncertainty:
        """Every half-width times ``s`` (leakage factor kept)."""
        return Uncertainty(self.mass_rel * s, self.com_m * s, self.leakage_scale,
                           self.wall_stiffness_rel * s, self.wall_offset_m * s)


@dataclass(frozen=True)
class PathSamples:
    """Samples of the path: t (N,) s; q, qd, qdd (N, n) rad, rad/s, rad/s^2; force (N, 3) N,
    the force the wall applies on the end effector (zeros in free motion)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    force: np.ndarray

    @classmethod
    def make(cls, t, q, qd=None, qdd=None, force=None) -> PathSamples:
        q = np.atleast_2d(np.asarray(q, dtype=float))
        N = q.shape[0]
        t = np.asarray(t, dtype=float).reshape(N)
        z = np.zeros_like(q)
        qd = z if qd is None else np.asarray(qd, dtype=float).reshape(q.shape)
        qdd = z if qdd is None else np.asarray(qdd, dtype=float).reshape(q.shape)
        F = np.zeros((N, 3)) if force is None else np.asarray(force, dtype=float).reshape(N, 3)
        for name, a in (("t", t), ("q", q), ("qd", qd), ("qdd", qdd), ("force", F)):
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name}: non-finite samples")
        return cls(t, q, qd, qdd, F)


def _torque(arm: SerialArm, q, qd, qdd, F) -> np.ndarray:
    """Model torque ``M q'' + C q' + G + D q' - J^T F`` (n,), N m."""
    return arm.inverse_dynamics(q, qd, qdd) + arm.joint_damping() * qd - arm.jacobian(q).T @ F


def _with_link(arm: SerialArm, link: np.ndarray) -> SerialArm:
    return SerialArm(arm.data._replace(link=link))


def _ja(actuators, q) -> tuple[np.ndarray, np.ndarray]:
    """``J_a(q)`` (n,) and ``dJ_a/dq`` (n,) of the actuators (ones and zeros if none)."""
    n = q.shape[0]
    if actuators is None:
        return np.ones(n), np.zeros(n)
    from hydroftc.model.hydraulics import _geometry_py

    ja, dja = np.ones(n), np.zeros(n)
    for i, a in enumerate(actuators):
        r = a.row()
        ja[i] = _geometry_py(r, q[i])[1]
        dja[i] = (_geometry_py(r, q[i] + FD_STEP)[1] - _geometry_py(r, q[i] - FD_STEP)[1]) / (
            2 * FD_STEP)
    return ja, dja


def sensitivities(arm: SerialArm, path: PathSamples, *, uncertainty: Uncertainty,
                  K_e: float = 0.0, nrm=(0.0, 0.0, 1.0), wall: bool = False,
                  actuators=None, pressure_noise_Pa: float = 0.0,
                  force_noise_N: float = 0.0, torque_noise_Nm: float | None = None) -> dict:
    """``S_f`` (N, p, n), ``S_theta`` (N, p, k), half-widths ``h`` (k,), parameter names
    and row weights ``w`` (N, p) = diagonal of W (module docstring); ``p = n + wall``.

    ``torque_noise_Nm`` (if given) replaces the torque-row noise derived from the pressure
    noise and the actuator areas (for arms without actuators)."""
    n, N = arm.n, path.q.shape[0]
    p = n + (1 if wall else 0)
    nrm = _unit_normal(nrm)
    link0 = arm.data.link
    # parameter columns: per link mass scale, per link COM axis, wall stiffness, wall offset
    names, half, kinds = [], [], []
    if uncertainty.mass_rel > 0:
        for i in range(arm.n_links):
            names.append(f"mass_scale_link{i + 1}")
            half.append(uncertainty.mass_rel)
            kinds.append(("mass", i, 0))
    if uncertainty.com_m > 0:
        for i in range(arm.n_links):
            for ax in range(3):
                names.append(f"com_{'xyz'[ax]}_link{i + 1}")
                half.append(uncertainty.com_m)
                kinds.append(("com", i, ax))
    if wall and uncertainty.wall_stiffness_rel > 0:
        names.append("wall_stiffness_scale")
        half.append(uncertainty.wall_stiffness_rel)
        kinds.append(("K_e", 0, 0))
    if wall and uncertainty.wall_offset_m > 0:
        names.append("wall_offset_m")
        half.append(uncertainty.wall_offset_m)
        kinds.append(("offset", 0, 0))
    k = len(names)
    # perturbed arms (mass: the link alone, exact; COM: +- step, central difference)
    mass_arms, com_arms = {}, {}
    hc = 1e-3
    for kind, i, ax in kinds:
        if kind == "mass":
            link = link0.copy()
            keep = link[i].copy()
            link[:, L_MASS] = 0.0
            link[:, L_INERTIA:L_INERTIA + 9] = 0.0
            link[i] = keep
            mass_arms[i] = _with_link(arm, link)
        elif kind == "com":
            lp, lm = link0.copy(), link0.copy()
            lp[i, L_COM + ax] += hc
            lm[i, L_COM + ax] -= hc
            com_arms[(i, ax)] = (_with_link(arm, lp), _with_link(arm, lm))
    tq = pressure_noise_Pa if torque_noise_Nm is None else torque_noise_Nm
    noisy_rows = tq > 0 and (not wall or force_noise_N > 0)
    Sf = np.zeros((N, p, n))
    St = np.zeros((N, p, k))
    w = np.ones((N, p))
    for s in range(N):
        q, qd, qdd, F = path.q[s], path.qd[s], path.qdd[s], path.force[s]
        tau = _torque(arm, q, qd, qdd, F)
        ja, dja = _ja(actuators, q)
        x3 = tau / ja
        for j in range(n):
            dq = np.zeros(n)
            dq[j] = FD_STEP
            Sf[s, :n, j] = (_torque(arm, q + dq, qd, qdd, F)
                            - _torque(arm, q - dq, qd, qdd, F)) / (2 * FD_STEP)
            Sf[s, j, j] -= dja[j] * x3[j]
        Fn = float(nrm @ F)
        contact = wall and Fn > 0.0
        if contact:
            Sf[s, n, :] = -K_e * (nrm @ arm.jacobian(q))
        for c, (kind, i, ax) in enumerate(kinds):
            if kind == "mass":
                St[s, :n, c] = mass_arms[i].inverse_dynamics(q, qd, qdd)
            elif kind == "com":
                ap, am = com_arms[(i, ax)]
                St[s, :n, c] = (_torque(ap, q, qd, qdd, F) - _torque(am, q, qd, qdd, F)) / (2 * hc)
            elif kind == "K_e" and contact:
                St[s, n, c] = Fn  # K_e pen per unit relative stiffness
            elif kind == "offset" and contact:
                St[s, n, c] = K_e
        if noisy_rows:
            if torque_noise_Nm is not None:
                w[s, :n] = 1.0 / torque_noise_Nm**2
            elif actuators is not None:
                a12 = np.array([np.hypot(a.area_1, a.area_2) for a in actuators])
            else:
                a12 = np.ones(n)
            if torque_noise_Nm is None:
                w[s, :n] = 1.0 / (ja * a12 * pressure_noise_Pa) ** 2
            if wall:
                w[s, n] = 1.0 / force_noise_N**2
    weights = "noise" if noisy_rows else "identity"
    return {"S_f": Sf, "S_theta": St, "half_width": np.array(half, dtype=float),
            "names": names, "w": w, "weights": weights}


def _window_limit(Sf: np.ndarray, St: np.ndarray, h: np.ndarray, w: np.ndarray,
                  rtol: float, kappa: float | None = None):
    """(limit, nominal bias, observable, noisy limit or None), each (n,), rad, for stacked
    rows (module docstring); ``kappa``: the distinguishability radius in whitened units."""
    from scipy.optimize import linprog

    n = Sf.shape[1]
    sw = np.sqrt(w)[:, None]
    A = sw * Sf
    U, sv, Vt = np.linalg.svd(A, full_matrices=False)
    scale = sv[0] if sv.size else 0.0
    keep = sv > SINGULAR_RTOL * scale if scale > 0 else np.zeros(sv.shape, bool)
    null = Vt[~keep]  # fault directions with no output signature
    observable = np.ones(n, bool)
    for v in null:
        observable &= np.abs(v) <= 1e-6 * np.max(np.abs(v))
    if scale == 0.0:
        observable[:] = False
    k = St.shape[1]
    lim = np.zeros(n)
    bias = np.zeros(n)
    Uk = U[:, keep]
    Ainv = (Vt[keep].T / sv[keep])  # pseudo-inverse pieces: A^+ = Ainv Uk^T
    sig = np.sqrt(np.sum(Ainv**2, axis=1))  # sqrt((A^T A)^-1_jj), rad per whitened unit
    noisy = None if kappa is None else kappa * sig
    if k == 0 or not np.any(h > 0):
        for a in (lim, bias) + (() if noisy is None else (noisy,)):
            a[~observable] = np.inf
        return lim, bias, observable, noisy
    Bh = (sw * St) * h[None, :]  # weighted parameter effect, columns scaled by h
    P = Ainv @ (Uk.T @ Bh)  # (n, k): e = P v for u = h v
    bias[:] = np.sum(np.abs(P), axis=1)
    R = Bh - Uk @ (Uk.T @ Bh)
    ref = np.linalg.norm(Bh, 2)
    if ref > 0:
        _, svr, Vr = np.linalg.svd(R, full_matrices=True)
        svr_full = np.zeros(k)
        svr_full[:svr.size] = svr
        Z = Vr[svr_full <= rtol * ref].T  # (k, r): consistent parameter directions
    else:
        Z = np.eye(k)
    vstar = np.zeros((n, k))
    if Z.shape[1] > 0:
        PZ = P @ Z
        for j in range(n):
            # max (P Z z)_j over |Z z|_inf <= 1; the set is symmetric, so one sign suffices
            res = linprog(-PZ[j], A_ub=np.vstack([Z, -Z]), b_ub=np.ones(2 * k),
                          bounds=[(None, None)] * Z.shape[1], method="highs")
            if res.status == 0:
                lim[j] = -res.fun
                vstar[j] = np.clip(Z @ res.x, -1.0, 1.0)
    # below the numerical resolution of the null space: zero
    lim[lim <= 1e-7 * np.maximum(bias, np.finfo(float).tiny)] = 0.0
    if noisy is not None:
        RtR = R.T @ R
        k2 = kappa**2
        for j in range(n):
            if not observable[j]:
                continue
            noisy[j] = _noisy_bound(P[j], sig[j], RtR, k2,
                                    (vstar[j], np.sign(P[j]) * 0.5, np.zeros(k)))
    for a in (lim, bias) + (() if noisy is None else (noisy,)):
        a[~observable] = np.inf
    return lim, bias, observable, noisy


def _noisy_bound(p: np.ndarray, s: float, Q: np.ndarray, k2: float, starts) -> float:
    """``max p v + s sqrt(k2 - v Q v)`` over ``|v|_inf <= 1``, ``v Q v <= k2`` (Q = R^T R):
    the noisy limit of one joint (module docstring), from the best of SLSQP runs at `starts`.

    The function is concave, but the root's slope is infinite on the ellipsoid, where
    SLSQP's finite differences stalled: 0.0042 deg for case 1's joint2 with COM errors of
    1 cm and 2e4 Pa of pressure noise, where 0.52 deg is reached
    (`tests/test_limits.py`). So it is solved as the equivalent cone program in
    ``x = (v, t)``: ``max p v + s t`` subject to ``t^2 + v Q v <= k2``, ``|v| <= 1``,
    ``t >= 0``, with a linear objective and a smooth constraint (analytic gradients)."""
    from scipy.optimize import minimize

    k = p.size

    def value(v):
        return float(p @ v + s * np.sqrt(max(k2 - float(v @ Q @ v), 0.0)))

    c = -np.append(p, s)
    cons = [{"type": "ineq", "fun": lambda x: k2 - x[-1] ** 2 - float(x[:-1] @ Q @ x[:-1]),
             "jac": lambda x: -2.0 * np.append(Q @ x[:-1], x[-1])}]
    best = -np.inf
    for v0 in starts:
        r2 = float(v0 @ Q @ v0)
        if r2 > k2:
            continue
        best = max(best, value(v0))
        res = minimize(lambda x: float(c @ x), np.append(v0, np.sqrt(k2 - r2)),
                       jac=lambda x: c, method="SLSQP",
                       bounds=[(-1.0, 1.0)] * k + [(0.0, None)], constraints=cons,
                       options={"maxiter": 200, "ftol": 1e-12})
        v = np.clip(res.x[:-1], -1.0, 1.0)
        if float(v @ Q @ v) <= k2 * (1 + 1e-9):
            best = max(best, value(v))
    return best


def slow_fault_limit(arm: SerialArm, path: PathSamples, *,
                     uncertainty: Uncertainty | None = None, K_e: float = 0.0,
                     nrm=(0.0, 0.0, 1.0), wall: bool = False, actuators=None,
                     pressure_noise_Pa: float = 0.0, force_noise_N: float = 0.0,
                     window_s: float | None = None, rtol: float = NULL_RTOL,
                     sample_rate_hz: float | None = None, distinguish: float = 1.0,
                     torque_noise_Nm: float | None = None) -> dict:
    """Per-joint limit ``L`` and nominal-model bias ``B`` of a slow encoder fault (module doc).

    Returns ``limit`` and ``nominal_bias`` (n,) in rad (``inf`` where unobservable), the
    worst window's start ``window_start_s``, ``observable`` (n,) bool, the parameter names
    and half-widths, and the weighting used. ``window_s`` None: the whole path.

    With the noise levels given (``pressure_noise_Pa`` > 0, and ``force_noise_N`` > 0 with a
    wall) and ``sample_rate_hz`` (the rate of independent measurements), also
    ``limit_noisy`` (n,) rad: the two-point bound with the pair at Mahalanobis distance
    ``distinguish`` (default 1: any test between them errs with probability >= Phi(-1/2) =
    31 %); each analysis sample stands for ``sample_rate_hz * dt_sample`` measurements.
    """
    unc = Uncertainty() if uncertainty is None else uncertainty
    sens = sensitivities(arm, path, uncertainty=unc, K_e=K_e, nrm=nrm, wall=wall,
                         actuators=actuators, pressure_noise_Pa=pressure_noise_Pa,
                         force_noise_N=force_noise_N, torque_noise_Nm=torque_noise_Nm)
    Sf, St, w, h = sens["S_f"], sens["S_theta"], sens["w"], sens["half_width"]
    N, p, n = Sf.shape
    t = path.t
    if window_s is None or window_s >= t[-1] - t[0]:
        starts = [0]
        ends = [N]
    else:
        if not window_s > 0:
            raise ValueError(f"window_s: must be > 0, got {window_s!r}")
        ends_all = np.searchsorted(t, t + window_s * (1 + 1e-12), side="right")
        # complete windows only (a guarantee over T needs T of data)
        starts = [i for i in range(N) if t[i] + window_s <= t[-1] * (1 + 1e-12)] or [0]
        ends = [int(ends_all[i]) for i in starts]
    kappa = None
    if sens["weights"] == "noise" and sample_rate_hz is not None:
        if not (sample_rate_hz > 0 and distinguish > 0):
            raise ValueError("sample_rate_hz, distinguish: must be > 0")
        dt_s = (t[-1] - t[0]) / max(N - 1, 1) if N > 1 else 1.0 / sample_rate_hz
        w = w * max(sample_rate_hz * dt_s, 1.0)
        kappa = 0.5 * distinguish  # the pair theta_0 +- u: distance 2 |A e - B u|
    lim = np.zeros(n)
    bias = np.zeros(n)
    noisy = None if kappa is None else np.zeros(n)
    obs = np.ones(n, bool)
    worst = np.zeros(n)
    for a, b in zip(starts, ends, strict=True):
        k = St.shape[2]
        rows = (b - a) * p
        L, B, o, Ln = _window_limit(Sf[a:b].reshape(rows, n), St[a:b].reshape(rows, k), h,
                                    w[a:b].reshape(rows), rtol, kappa)
        upd = L > lim
        worst[upd] = t[a]
        lim = np.maximum(lim, L)
        bias = np.maximum(bias, B)
        if noisy is not None:
            noisy = np.maximum(noisy, Ln)
        obs &= o
    return {"limit": lim, "nominal_bias": bias, "limit_noisy": noisy, "observable": obs,
            "window_start_s": worst,
            "window_s": window_s, "names": sens["names"], "half_width": h,
            "weights": sens["weights"], "uncertainty": asdict(unc)}


def nominal_bias(*args, **kw) -> np.ndarray:
    """``B`` (n,) rad of `slow_fault_limit` alone."""
    return slow_fault_limit(*args, **kw)["nominal_bias"]


# ---- scenarios -----------------------------------------------------------------------
def scenario_path(sc, n_samples: int = 241):
    """(model, PathSamples, wall) of a scenario's desired path (nominal model).

    Joint mode: the desired joint path and its derivatives. Task mode: the desired
    end-effector path solved by damped least squares from `initial_pose` (as
    `hydroftc.analysis.scenario_inputs.analysis_inputs`), projected onto the wall where the path goes through it
    and pushed into it by ``|F_d| / K_e``; ``q', q''`` by differences of the samples; the
    contact force ``K_e pen n``.
    """
    from hydroftc.control.ik import solve_ik
    from hydroftc.control.trajectories import evaluate, reference_channels
    from hydroftc.engine.runner import initial_pose
    from hydroftc.scenario import arm_model

    model = arm_model(sc)
    arm = model.arm
    n = arm.n
    chans = reference_channels(sc.trajectory)
    ts = np.linspace(0.0, sc.time.t_end, n_samples)
    env = sc.environment
    wall = bool(env.enabled)
    nrm = np.asarray(env.normal, dtype=float) / np.linalg.norm(env.normal)
    if sc.trajectory.mode == "joint":
        ev = [evaluate(c, ts) for c in chans[:n]]
        q = np.stack([e[:, 0] for e in ev], axis=1)
        qd = np.stack([e[:, 1] for e in ev], axis=1)
        qdd = np.stack([e[:, 2] for e in ev], axis=1)
        force = np.zeros((n_samples, 3))
        if wall:
            for s in range(n_samples):
                pen = env.offset_m - nrm @ arm.fk(q[s])
                force[s] = env.stiffness_N_per_m * max(0.0, pen) * nrm
        return model, PathSamples.make(ts, q, qd, qdd, force), wall
    qk = initial_pose(sc, model, chans)
    X = np.stack([evaluate(chans[k], ts)[:, 0] for k in range(3)], axis=1)
    Fd = np.stack([evaluate(chans[3 + k], ts)[:, 0] for k in range(3)], axis=1)
    qs, force = [], np.zeros((n_samples, 3))
    for s in range(n_samples):
        Xs = X[s]
        if wall and Xs @ nrm <= env.offset_m:
            Ke = env.stiffness_N_per_m
            pen = float(np.linalg.norm(Fd[s])) / Ke if Ke > 0 else 0.0
            Xs = Xs + (env.offset_m - Xs @ nrm - pen) * nrm
            force[s] = Ke * pen * nrm
        qk = solve_ik(arm, Xs, qk)
        qs.append(qk.copy())
    q = np.array(qs)
    qd = np.gradient(q, ts, axis=0)
    qdd = np.gradient(qd, ts, axis=0)
    return model, PathSamples.make(ts, q, qd, qdd, force), wall


def scenario_limit(sc, uncertainty: Uncertainty | None = None, *,
                   window_s: float | None = None, n_samples: int = 241,
                   pressure_noise_Pa: float | None = None) -> dict:
    """The JSON-ready limit of a scenario (angles in deg): per joint ``limit_deg`` (any
    estimator), ``nominal_bias_deg`` (estimators trusting the nominal parameters), with the
    uncertainty box, the noise levels used for W and the window; ``limit_noisy_deg`` with a
    pressure noise (``pressure_noise_Pa``, default the scenario's ``noise.pressure_Pa``) at
    the control rate ``1 / (dt ctrl_every)``, else None."""
    model, path, wall = scenario_path(sc, n_samples)
    env = sc.environment
    noise_P = float(sc.noise.pressure_Pa if pressure_noise_Pa is None else pressure_noise_Pa)
    rate = 1.0 / (sc.time.dt * sc.time.ctrl_every)
    noise_F = float(max(sc.noise.force_N, sc.estimator_assumptions.force_noise_N))
    res = slow_fault_limit(model.arm, path, uncertainty=uncertainty,
                           K_e=env.stiffness_N_per_m if wall else 0.0, nrm=env.normal,
                           wall=wall, actuators=model.actuators, pressure_noise_Pa=noise_P,
                           force_noise_N=noise_F, window_s=window_s, sample_rate_hz=rate)

    def deg(v):
        return [float(np.degrees(x)) if np.isfinite(x) else None for x in v]

    unc = res["uncertainty"]
    box = {"mass_rel": unc["mass_rel"], "com_m": unc["com_m"],
           "leakage_scale": unc["leakage_scale"]}
    if wall:
        box.update(wall_stiffness_rel=unc["wall_stiffness_rel"],
                   wall_offset_m=unc["wall_offset_m"])
    return {
        "joints": list(model.joint_names),
        "limit_deg": deg(res["limit"]),
        "nominal_bias_deg": deg(res["nominal_bias"]),
        "limit_noisy_deg": None if res["limit_noisy"] is None else deg(res["limit_noisy"]),
        "pressure_noise_Pa": noise_P, "force_noise_N": noise_F, "sample_rate_hz": rate,
        "observable": [bool(x) for x in res["observable"]],
        "uncertainty": box,
        "parameters": res["names"],
        "window_s": window_s,
        "n_samples": int(n_samples),
        "weights": res["weights"],
        "leakage_enters_torque_balance": False,
    }


def format_limit(rep: dict) -> str:
    """Plain words for `scenario_limit`."""
    u = rep["uncertainty"]
    parts = [f"masses +-{100 * u['mass_rel']:g} %"]
    if u["com_m"] > 0:
        parts.append(f"COM +-{u['com_m']:g} m")
    parts.append(f"leakage x{u['leakage_scale']:g}")
    if "wall_stiffness_rel" in u:
        parts.append(f"wall stiffness +-{100 * u['wall_stiffness_rel']:g} %")
        if u["wall_offset_m"] > 0:
            parts.append(f"wall offset +-{u['wall_offset_m']:g} m")
    win = "the whole path" if rep["window_s"] is None else f"every {rep['window_s']:g} s window"
    out = [f"Slow encoder-fault limit set by model error ({', '.join(parts)}; {win}, "
           f"{rep['n_samples']} samples, weights: {rep['weights']}):"]
    for j, name in enumerate(rep["joints"]):
        if not rep["observable"][j]:
            out.append(f"  {name}: unobservable (no torque gradient along the path): no "
                       "estimator can bound a slow fault")
            continue
        lim = rep["limit_deg"][j]
        words = (" (the path separates the fault from the parameters: estimated jointly, "
                 "both are identifiable)" if lim == 0.0 else "")
        out.append(f"  {name}: any estimator (noise-free) >= {lim:.3g} deg{words}; an estimator "
                   f"trusting the nominal parameters up to {rep['nominal_bias_deg'][j]:.3g} deg")
        if rep.get("limit_noisy_deg") is not None:
            out.append(f"    with the sensor noise (pressure {rep['pressure_noise_Pa']:g} Pa at "
                       f"{rep['sample_rate_hz']:g} Hz): any estimator >= "
                       f"{rep['limit_noisy_deg'][j]:.3g} deg (31 % confidence, two-point bound)")
    out.append("  (leakage enters the chamber pressures only, not the torque balance: it "
               "does not limit this bound)")
    return "\n".join(out)

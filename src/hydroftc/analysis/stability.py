"""Linear stability of the ESO error dynamics, (16)-(26), and the Lyapunov bounds (45)-(50).

The ESO as hydroftc implements it, per joint ``i`` with diagonal gains (n joints, 3-axis
force sensor). Measurements ``y = x1 + f1`` (encoders), ``F_m = F + f2`` (force sensor);
the wall applies ``F = K_e max(0, offset - nrm . X) nrm`` on the end effector::

    e_y     = yhat - y = (I + eta_f1/sigma1)^-1 (xhat1 + xhatf1 - y)     (13) closed form, (18)
    xhat1'  = xhat2 - (alpha1/sigma1) e_y
    xhat2'  = a(.) + M^-1 J^T (F_m - xhatf2) - (alpha2/sigma1^2) e_y,
              a(q, qd) = M^-1(q) (tau - C(q, qd) qd - G(q))
    xhatf1' = -(eta_f1/sigma1^3) e_y
    Fhat_m  = K_e max(0, offset - nrm . fk(xhat1)) nrm + xhatf2
    xhatf2' = -(eta_f2/sigma1^3) (Fhat_m - F_m)      [(38) adds a sign term: not linear]

Errors ``x~ = x - xhat`` (paper convention), ``e = (x~1, x~2, x~f1, x~f2)`` in R^(3n+3).
With ``D = diag(sigma1 / (sigma1 + eta_f1))`` (so that ``e_y = -D (x~1 + x~f1)``) the
linearisation, derived from the equations above and not from the printed ``Xi`` entries
after (20) (which do not follow from (16) and (18))::

    x~1'  = x~2 - (alpha1/sigma1) D (x~1 + x~f1)
    x~2'  = Aq x~1 + Aqd x~2 - M^-1 J^T x~f2 - (alpha2/sigma1^2) D (x~1 + x~f1)
    x~f1' = -(eta_f1/sigma1^3) D (x~1 + x~f1) + h1
    x~f2' = -(eta_f2/sigma1^3) (x~f2 - K_e nrm nrm^T J x~1 [contact only]) + h2

``model_state="true"``: ``a`` and ``M^-1 J^T`` at the true ``x1, x2`` (as (13) writes them;
possible only in simulation) cancel exactly, ``Aq = Aqd = 0``, as (16) assumes.
``model_state="estimated"``: evaluated at ``xhat1, xhat2`` (what a real implementation
can do) they add ``Aq = -M^-1 d/dq (G - J^T F0)`` at a quasi-static pose (``qd = 0``,
``tau = G - J^T F0`` holds the pose, ``F0`` the contact force there) and ``Aqd = 0``
(``C(q, qd) qd`` is quadratic in ``qd``); see `hydroftc.analysis.observability.static_stiffness`.
Joint friction and the disturbance ``Delta`` enter as inputs, not in ``A``.

Eigenvalues reported as ``"eigenvalues"`` are those of this unscaled matrix: physical
rates in 1/s. The paper's scaled form (21), (23), ``eps1 = T e`` with
``T = diag(I, sigma1 I, sigma1^2 I, sigma1^2 I)``, ``eps1' = A1 eps1 / sigma1 + sigma1^2 H1``,
is ``A1 = sigma1 T A T^-1`` (eigenvalues ``sigma1`` times the physical ones), reported as
``"scaled_eigenvalues"``; the Lyapunov equation (26) and the bounds (45)-(50) use ``A1``.

Leakage ESO, last two lines of (13) (the paper's "(14)"), bandwidth form::

    xhat3' = f + g u - xhatl - (2 alpha3/sigma2) (xhat3 - x3)
    xhatl' = -(alpha3^2/sigma2^2) (xhat3 - x3)          "as_written"
    xhatl' = +(alpha3^2/sigma2^2) (xhat3 - x3)          "bandwidth"

With ``x3' = f + g u - x_l`` (12) the as-written sign gives
``x~l' = -(alpha3/sigma2)^2 x~3``, characteristic ``s^2 + 2a s - a^2`` (``a = alpha3/sigma2``):
roots ``-a (1 +- sqrt 2)``, one of them positive, whatever the gains. The sign that makes
the estimate move toward ``x_l`` gives ``(s + a)^2``, the double pole of the bandwidth form.
(The printed ``A2`` of (25), ``[[-2 alpha3, -I], [-alpha3, 0]]``, is not Hurwitz either.)
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import scipy.linalg

from hydroftc.model.arm import SerialArm

from .observability import _nonneg, _pose, _unit_normal, observability, static_stiffness

__all__ = [
    "GAIN_KEYS",
    "HURWITZ_RTOL",
    "analyze",
    "eso_bounds",
    "eso_error_matrix",
    "format_report",
    "hurwitz_report",
    "leakage_error_matrix",
    "lyapunov",
    "scaled_eso_matrix",
    "validate_gains",
]

#: Eigenvalues count as stable when ``Re < -tol`` and as zero when ``|lambda| <= tol``,
#: ``tol = HURWITZ_RTOL * max(1, |bal(A)|_F)`` with ``bal(A)`` the diagonally balanced
#: matrix (``scipy.linalg.matrix_balance``, as LAPACK's eigensolver balances): rounding in
#: the eigenvalues is about ``1e-16 |bal(A)|``, so this leaves seven digits of margin and
#: still resolves the paper's slow mode (0.05 1/s against |bal(A)|_F ~ 3.5e5 1/s,
#: tolerance ~ 3.5e-4 1/s). The unbalanced norm would not do: in contact the force row
#: ``eta_f2 K_e / sigma1^3 nrm nrm^T J`` reaches 5e8 1/s without moving any eigenvalue.
HURWITZ_RTOL = 1e-9

#: Gains: name -> shape (``"n"`` is per joint). ``eta_f3`` (Remark 6, (38)) is accepted
#: and ignored: the sign term is not part of the linear analysis.
GAIN_KEYS: dict[str, tuple] = {
    "sigma1": (),
    "alpha1": ("n",),
    "alpha2": ("n",),
    "eta_f1": ("n",),
    "eta_f2": (3,),
    "alpha3": ("n",),
    "sigma2": (),
}
_OPTIONAL_GAINS: dict[str, tuple] = {"eta_f3": (3,)}

_MODEL_STATES = ("true", "estimated")
_LEAKAGE_FORMS = ("as_written", "bandwidth")


# ---- gains ---------------------------------------------------------------------------
def validate_gains(gains: Mapping, n: int | None = None) -> dict:
    """Check the ESO gains mapping; return float / float-array copies.

    ``gains``: ``{"sigma1": s, "alpha1": (n,), "alpha2": (n,), "eta_f1": (n,),
    "eta_f2": (3,), "alpha3": (n,), "sigma2": s}`` (optional ``"eta_f3": (3,)``), all finite
    and > 0. ``n`` defaults to the length of ``alpha1``. A ValueError names the gain.
    """
    if not isinstance(gains, Mapping):
        raise ValueError(f"gains: expected a mapping, got {type(gains).__name__}")
    unknown = sorted(set(gains) - set(GAIN_KEYS) - set(_OPTIONAL_GAINS))
    if unknown:
        raise ValueError(f"gains: unknown gain(s) {unknown}; expected {sorted(GAIN_KEYS)}")
    for key in GAIN_KEYS:
        if key not in gains:
            raise ValueError(f"{key}: missing from gains")
    if n is None:
        n = int(np.size(gains["alpha1"]))
    out: dict = {}
    for key, spec in {**GAIN_KEYS, **_OPTIONAL_GAINS}.items():
        if key not in gains:
            continue
        shape = tuple(n if s == "n" else s for s in spec)
        try:
            arr = np.asarray(gains[key], dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{key}: must be numeric, got {gains[key]!r}") from None
        if arr.shape != shape:
            raise ValueError(f"{key}: expected shape {shape}, got {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{key}: must be finite, got {arr.tolist()}")
        if np.any(arr <= 0.0):
            raise ValueError(f"{key}: must be > 0, got {arr.tolist()}")
        out[key] = float(arr) if shape == () else arr.copy()
    return out


# ---- matrices --------------------------------------------------------------------------
def eso_error_matrix(
    arm: SerialArm,
    q,
    gains: Mapping,
    *,
    K_e: float = 0.0,
    nrm=(0.0, 0.0, 1.0),
    in_contact: bool = False,
    model_state: str = "true",
    contact_force=None,
) -> np.ndarray:
    """Linearised ESO error matrix ``A`` (3n+3, 3n+3), 1/s, state ``(x~1, x~2, x~f1, x~f2)``.

    Built from the module's equations, i.e. (13) -> (16) with (18) solved in closed form,
    at the joint pose ``q`` (n,) rad (static, ``qd = 0``). ``K_e`` N/m and the unit normal
    ``nrm`` (3,) enter only ``in_contact`` (linearised on the contact side of the wall);
    ``model_state`` is ``"true"`` or ``"estimated"``; ``contact_force`` F0 (3,) N, the wall
    force at the pose, matters only for ``"estimated"`` in contact (default 0).
    """
    q = _pose(arm, q)
    g = validate_gains(gains, arm.n)
    K_e = _nonneg("K_e", K_e)
    nrm = _unit_normal(nrm)
    if model_state not in _MODEL_STATES:
        raise ValueError(f"model_state: must be one of {_MODEL_STATES}, got {model_state!r}")
    n = arm.n
    s1 = g["sigma1"]
    D = s1 / (s1 + g["eta_f1"])  # (n,): e_y = -D (x~1 + x~f1)
    k1 = np.diag(g["alpha1"] / s1 * D)
    k2 = np.diag(g["alpha2"] / s1**2 * D)
    k3 = np.diag(g["eta_f1"] / s1**3 * D)
    kf = np.diag(g["eta_f2"] / s1**3)
    Minv = np.linalg.inv(arm.mass_matrix(q))
    J = arm.jacobian(q)
    i1, i2, i3, i4 = slice(0, n), slice(n, 2 * n), slice(2 * n, 3 * n), slice(3 * n, 3 * n + 3)
    A = np.zeros((3 * n + 3, 3 * n + 3))
    A[i1, i1] = -k1
    A[i1, i2] = np.eye(n)
    A[i1, i3] = -k1
    A[i2, i1] = -k2
    A[i2, i3] = -k2
    A[i2, i4] = -Minv @ J.T
    A[i3, i1] = -k3
    A[i3, i3] = -k3
    A[i4, i4] = -kf
    if in_contact:
        A[i4, i1] = kf @ (K_e * np.outer(nrm, nrm) @ J)
    if model_state == "estimated":
        F0 = contact_force if in_contact else None
        A[i2, i1] += -Minv @ static_stiffness(arm, q, contact_force=F0)
    return A


def scaled_eso_matrix(A: np.ndarray, sigma1: float) -> np.ndarray:
    """The paper's ``A1 = sigma1 T A T^-1``, ``T = diag(I, sigma1 I, sigma1^2 I, sigma1^2 I)``.

    With ``eps1 = T e`` (21), ``eps1' = A1 eps1 / sigma1 + sigma1^2 B1 H1`` (23).
    A: (3n+3, 3n+3) from `eso_error_matrix`; dimensionless result.
    """
    A = np.asarray(A, dtype=float)
    N = A.shape[0]
    if A.shape != (N, N) or (N - 3) % 3 != 0 or N < 6:
        raise ValueError(f"A: expected shape (3n+3, 3n+3), got {A.shape}")
    n = (N - 3) // 3
    t = np.concatenate([np.ones(n), np.full(n, sigma1), np.full(n + 3, sigma1**2)])
    return sigma1 * (t[:, None] * A / t[None, :])


def leakage_error_matrix(gains: Mapping, *, form: str = "as_written") -> np.ndarray:
    """Leakage-ESO error matrix (2n, 2n), 1/s, state ``(x~3, x~l)`` ((12), (13), (17)).

    ``form="as_written"``: ``xhatl' = -(alpha3/sigma2)^2 (xhat3 - x3)``, eigenvalues
    ``-(alpha3/sigma2)(1 +- sqrt 2)`` (a saddle); ``form="bandwidth"``: the opposite sign,
    double pole at ``-alpha3/sigma2`` (module docstring).
    """
    g = validate_gains(gains)
    if form not in _LEAKAGE_FORMS:
        raise ValueError(f"form: must be one of {_LEAKAGE_FORMS}, got {form!r}")
    a = g["alpha3"] / g["sigma2"]
    n = a.shape[0]
    A = np.zeros((2 * n, 2 * n))
    A[:n, :n] = np.diag(-2.0 * a)
    A[:n, n:] = -np.eye(n)
    A[n:, :n] = np.diag(-(a**2) if form == "as_written" else a**2)
    return A


# ---- Hurwitz and Lyapunov --------------------------------------------------------------
def _eig_list(ev: np.ndarray) -> list[list[float]]:
    return [[float(e.real), float(e.imag)] for e in ev]


def _sorted_eigenvalues(A: np.ndarray) -> np.ndarray:
    ev = np.linalg.eigvals(A)
    return ev[np.lexsort((-ev.imag, -ev.real))]  # slowest (largest real part) first


def hurwitz_report(A, *, rtol: float = HURWITZ_RTOL) -> dict:
    """Eigenvalues and stability verdict of ``x' = A x``.

    Returns ``eigenvalues`` ([[re, im], ...], slowest first, units of A), ``hurwitz``
    (``max_real < -tol``), ``max_real``, ``tol`` (`HURWITZ_RTOL`), ``n_zero``
    (eigenvalues with ``|lambda| <= tol``), ``singular`` (``n_zero > 0``), ``n_unstable``
    (``Re > tol``), ``slowest_rate`` (``-max_real``) and ``slowest_decaying`` (the
    eigenvalue with the largest real part among those with ``Re < -tol``, its rate and
    time constant ``1/rate``; None if none).
    """
    A = np.asarray(A, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] == 0:
        raise ValueError(f"A: expected a non-empty square matrix, got shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise ValueError("A: contains non-finite entries")
    ev = _sorted_eigenvalues(A)
    tol = rtol * max(1.0, float(np.linalg.norm(scipy.linalg.matrix_balance(A)[0])))
    max_real = float(ev.real.max())
    decaying = ev[ev.real < -tol]
    slow = None
    if decaying.size:
        e = decaying[np.argmax(decaying.real)]
        slow = {
            "eigenvalue": [float(e.real), float(e.imag)],
            "rate": float(-e.real),
            "time_constant": float(-1.0 / e.real),
        }
    return {
        "eigenvalues": _eig_list(ev),
        "hurwitz": bool(max_real < -tol),
        "max_real": max_real,
        "tol": tol,
        "n_zero": int(np.sum(np.abs(ev) <= tol)),
        "singular": bool(np.any(np.abs(ev) <= tol)),
        "n_unstable": int(np.sum(ev.real > tol)),
        "slowest_rate": -max_real,
        "slowest_decaying": slow,
    }


def lyapunov(A, *, rtol: float = HURWITZ_RTOL) -> dict:
    """Solve ``A^T P + P A = -I`` ((26)) when A is Hurwitz.

    scipy's ``solve_continuous_lyapunov(a, q)`` solves ``a X + X a^H = q``; it is called
    with ``a = A^T``, ``q = -I``. Returns ``exists``; if A is Hurwitz also ``P`` (ndarray,
    symmetrised), ``residual`` = ``|A^T P + P A + I|_F / (|A^T P|_F + |P A|_F + |I|_F)``,
    ``positive_definite``, ``eig_min``, ``eig_max`` and ``condition`` of P. If not, no P:
    ``{"exists": False, "reason": ...}``.
    """
    rep = hurwitz_report(A, rtol=rtol)
    if not rep["hurwitz"]:
        if rep["n_unstable"]:
            why = f"{rep['n_unstable']} eigenvalue(s) with positive real part"
        elif rep["n_zero"]:
            why = f"{rep['n_zero']} zero eigenvalue(s), singular"
        else:
            why = "eigenvalue(s) on the imaginary axis"
        return {
            "exists": False,
            "reason": f"A is not Hurwitz: {why}, max real part {rep['max_real']:.3g}",
        }
    A = np.asarray(A, dtype=float)
    N = A.shape[0]
    eye = np.eye(N)
    P = scipy.linalg.solve_continuous_lyapunov(A.T, -eye)
    P = 0.5 * (P + P.T)
    R = A.T @ P + P @ A + eye
    denom = np.linalg.norm(A.T @ P) + np.linalg.norm(P @ A) + np.linalg.norm(eye)
    w = np.linalg.eigvalsh(P)
    return {
        "exists": True,
        "P": P,
        "residual": float(np.linalg.norm(R) / denom),
        "positive_definite": bool(w[0] > 0.0),
        "eig_min": float(w[0]),
        "eig_max": float(w[-1]),
        "condition": float(w[-1] / w[0]) if w[0] > 0 else math.inf,
    }


def _fault_rate_bounds(fault_rate_bound) -> tuple[float, float]:
    b = np.atleast_1d(np.asarray(fault_rate_bound, dtype=float))
    if b.shape == (1,):
        b = np.array([b[0], b[0]])
    if b.shape != (2,) or not np.all(np.isfinite(b)) or np.any(b < 0):
        raise ValueError(
            "fault_rate_bound: expected a number or (encoder rad/s, force N/s) >= 0, "
            f"got {fault_rate_bound!r}"
        )
    return float(b[0]), float(b[1])


def eso_bounds(A1, sigma1: float, *, fault_rate_bound=(1.0, 1.0), rtol=HURWITZ_RTOL) -> dict:
    """Decay rate and ultimate bound of Theorem 1, (45)-(50), from the scaled ``A1``.

    With ``V = eps1^T P1 eps1 / 2`` (45) and ``B1 = I``, Young's inequality gives (48):
    ``V' <= -m/2 |eps1|^2 + Delta``, ``m = 1/sigma1 - sigma1^2 lambda_max(P1^T P1)`` (1/s),
    ``Delta = sigma1^2 |H1|^2 / 2``, ``|H1|^2 <= n fbar1^2 + fbar2^2`` (Assumption 5:
    ``|f1'|_inf <= fbar1`` rad/s, ``|f2'| <= fbar2`` N/s; ``fault_rate_bound`` is one number
    for both or the pair). The theorem needs ``m > 0`` (``condition_holds``). Reported:
    ``margin = m``; ``gamma_paper = m/2`` as printed in (50); ``gamma = m / lambda_max(P1)``,
    the rate that actually follows from (48) since ``|eps1|^2 >= 2 V / lambda_max(P1)``;
    ``V_ultimate = Delta / gamma`` and ``eps_ultimate = sqrt(2 V_ultimate / lambda_min(P1))``
    (limit of (50)). Only where P1 exists; else ``{"exists": False, "reason": ...}``.
    """
    A1 = np.asarray(A1, dtype=float)
    N = A1.shape[0]
    n = (N - 3) // 3
    fb1, fb2 = _fault_rate_bounds(fault_rate_bound)
    lyap = lyapunov(A1, rtol=rtol)
    if not lyap["exists"]:
        return {"exists": False, "reason": "A1" + lyap["reason"][1:]}
    P = lyap["P"]
    lam_pp = float(np.linalg.eigvalsh(P.T @ P)[-1])
    m = 1.0 / sigma1 - sigma1**2 * lam_pp
    H2 = n * fb1**2 + fb2**2
    delta = 0.5 * sigma1**2 * H2
    out = {
        "exists": True,
        "lyapunov_residual": lyap["residual"],
        "P_positive_definite": lyap["positive_definite"],
        "P_eig_min": lyap["eig_min"],
        "P_eig_max": lyap["eig_max"],
        "lambda_max_PtP": lam_pp,
        "margin": m,
        "condition_holds": bool(m > 0.0),
        "gamma_paper": 0.5 * m,
        "fault_rate_bound": [fb1, fb2],
        "Delta": delta,
    }
    if m > 0.0:
        gamma = m / lyap["eig_max"]
        V_ult = delta / gamma
        out.update(
            gamma=gamma,
            V_ultimate=V_ult,
            eps_ultimate=math.sqrt(2.0 * V_ult / lyap["eig_min"]),
        )
    else:
        out.update(
            gamma=None,
            V_ultimate=None,
            eps_ultimate=None,
            reason="1/sigma1 <= sigma1^2 lambda_max(P1^T P1): (48) gives no decay",
        )
    return out


# ---- the whole analysis ----------------------------------------------------------------
def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.bool_ | bool):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating | float):
        return float(x)
    return x


def _mode_entry(A: np.ndarray, sigma1: float, fault_rate_bound, rtol: float) -> dict:
    rep = hurwitz_report(A, rtol=rtol)
    A1 = scaled_eso_matrix(A, sigma1)
    rep["scaled_eigenvalues"] = _eig_list(_sorted_eigenvalues(A1))
    rep["scaled_hurwitz"] = hurwitz_report(A1, rtol=rtol)["hurwitz"]
    rep["bounds"] = eso_bounds(A1, sigma1, fault_rate_bound=fault_rate_bound, rtol=rtol)
    return rep


def _as_poses(arm: SerialArm, poses) -> np.ndarray:
    P = np.asarray(poses, dtype=float)
    if P.ndim == 1:
        P = P[None, :]
    if P.ndim != 2 or P.shape[1] != arm.n or P.shape[0] == 0:
        raise ValueError(f"poses: expected shape (n_poses, {arm.n}), got {np.shape(poses)}")
    if not np.all(np.isfinite(P)):
        raise ValueError("poses: non-finite joint angle")
    return P


def analyze(
    arm: SerialArm,
    poses,
    gains: Mapping,
    *,
    K_e: float,
    nrm: Sequence[float],
    offset: float | None = None,
    model_state: str = "true",
    fault_rate_bound=(1.0, 1.0),
    rtol: float = HURWITZ_RTOL,
) -> dict:
    """Stability of the ESO and leakage ESO and observability of the faults, per pose.

    Parameters
    ----------
    arm : SerialArm
    poses : (n_poses, n) or (n,) array
        Static joint poses, rad.
    gains : mapping
        ESO gains (`validate_gains`).
    K_e : float
        Wall stiffness, N/m.
    nrm : (3,)
        Wall normal (into free space).
    offset : float, optional
        Wall plane ``nrm . X = offset`` (m). Gives the contact force ``F0`` at each pose
        (penetration ``offset - nrm . fk(q)``); None puts the wall through the end
        effector at each pose (``F0 = 0``). The contact analysis is always linearised on
        the contact side; ``touching`` says whether the pose actually penetrates.
    model_state : {"true", "estimated"}
        Where the ESO evaluates its model terms (`eso_error_matrix`).
    fault_rate_bound : float or (2,)
        Bounds on ``|f1'|_inf`` (rad/s) and ``|f2'|`` (N/s) for ``Delta`` of (49).

    Returns
    -------
    dict (JSON-serialisable)
        ``eso``: ``free`` and ``contact``, each the worst pose (largest ``max_real``) with
        ``eigenvalues`` (1/s, unscaled), ``hurwitz``, ``max_real``, ``singular``,
        ``slowest_decaying``, ``scaled_eigenvalues`` (A1), ``bounds`` (`eso_bounds`),
        ``pose_index`` and ``q``; ``leakage_eso``: ``eigenvalues``, ``hurwitz`` for the
        as-written form, and ``bandwidth`` for the sign-corrected one; ``observability``:
        ``free`` and ``contact``, the worst pose (lowest rank, then smallest relative
        singular value) of `observability`; ``poses``: the per-pose detail; ``settings``.
    """
    P = _as_poses(arm, poses)
    g = validate_gains(gains, arm.n)
    K_e = _nonneg("K_e", K_e)
    nrm_u = _unit_normal(nrm)
    if offset is not None and not np.isfinite(float(offset)):
        raise ValueError(f"offset: must be finite, got {offset!r}")
    if model_state not in _MODEL_STATES:
        raise ValueError(f"model_state: must be one of {_MODEL_STATES}, got {model_state!r}")
    _fault_rate_bounds(fault_rate_bound)
    s1 = g["sigma1"]
    per_pose = []
    for q in P:
        X = arm.fk(q)
        pen = 0.0 if offset is None else float(offset) - float(nrm_u @ X)
        F0 = K_e * max(0.0, pen) * nrm_u
        modes = {}
        obs = {}
        for name, contact in (("free", False), ("contact", True)):
            A = eso_error_matrix(
                arm,
                q,
                g,
                K_e=K_e,
                nrm=nrm_u,
                in_contact=contact,
                model_state=model_state,
                contact_force=F0,
            )
            modes[name] = _mode_entry(A, s1, fault_rate_bound, rtol)
            obs[name] = observability(
                arm, q, K_e=K_e, nrm=nrm_u, in_contact=contact, contact_force=F0
            )
        per_pose.append(
            {
                "q": q.tolist(),
                "q_deg": np.degrees(q).tolist(),
                "end_effector": X.tolist(),
                "penetration": pen,
                "touching": bool(pen > 0.0),
                "contact_force": F0.tolist(),
                "eso": modes,
                "observability": obs,
            }
        )

    def worst_eso(mode):
        k = max(range(len(per_pose)), key=lambda i: per_pose[i]["eso"][mode]["max_real"])
        return {**per_pose[k]["eso"][mode], "pose_index": k, "q": per_pose[k]["q"]}

    def worst_obs(mode):
        def key(i):
            o = per_pose[i]["observability"][mode]
            return (o["rank"] - o["n_states"], o["relative_min_singular_value"])

        k = min(range(len(per_pose)), key=key)
        return {**per_pose[k]["observability"][mode], "pose_index": k, "q": per_pose[k]["q"]}

    leak = {}
    for form in _LEAKAGE_FORMS:
        rep = hurwitz_report(leakage_error_matrix(g, form=form), rtol=rtol)
        leak[form] = {
            "eigenvalues": rep["eigenvalues"],
            "hurwitz": rep["hurwitz"],
            "max_real": rep["max_real"],
        }
    result = {
        "eso": {"free": worst_eso("free"), "contact": worst_eso("contact")},
        "leakage_eso": {**leak["as_written"], "form": "as_written", "bandwidth": leak["bandwidth"]},
        "observability": {"free": worst_obs("free"), "contact": worst_obs("contact")},
        "poses": per_pose,
        "settings": {
            "model_state": model_state,
            "K_e": K_e,
            "nrm": nrm_u.tolist(),
            "offset": None if offset is None else float(offset),
            "gains": {k: v.tolist() if isinstance(v, np.ndarray) else v for k, v in g.items()},
            "fault_rate_bound": list(_fault_rate_bounds(fault_rate_bound)),
            "hurwitz_rtol": rtol,
            "eigenvalue_units": "1/s (unscaled error coordinates); scaled_eigenvalues: A1",
        },
    }
    for entry in (result["eso"]["free"], result["eso"]["contact"]):
        entry["bounds"] = {k: v for k, v in entry["bounds"].items() if k != "P"}
    for pose in per_pose:
        for mode in pose["eso"].values():
            mode["bounds"].pop("P", None)
    return _jsonable(result)


# ---- words -----------------------------------------------------------------------------
def _fmt_eig(e) -> str:
    re, im = e
    if abs(im) <= 1e-12 * max(1.0, abs(re)):
        return f"{re:.4g}"
    return f"{re:.4g}{'+' if im >= 0 else '-'}{abs(im):.4g}j"


def _eso_words(mode: str, e: dict, n: int) -> list[str]:
    where = "in free motion" if mode == "free" else "in contact"
    q = ", ".join(f"{np.degrees(v):.1f}" for v in e["q"])
    lines = [f"  {mode} (worst pose #{e['pose_index']}, q = ({q}) deg):"]
    eig = ", ".join(_fmt_eig(x) for x in e["eigenvalues"])
    lines.append(f"    eigenvalues [1/s]: {eig}")
    if e["n_unstable"]:
        lines.append(
            f"    A1 is NOT stable {where}: {e['n_unstable']} eigenvalue(s) with positive real "
            f"part, the largest at +{e['max_real']:.4g} 1/s (the error grows as "
            f"exp({e['max_real']:.3g} t))."
        )
    if e["singular"]:
        how = (
            "only x~1 + x~f1 is corrected"
            if mode == "free"
            else "the wall stiffness separates them only along J^T nrm"
        )
        lines.append(
            f"    A1 is singular {where}: the encoder fault is not separable from the joint "
            f"angle ({e['n_zero']} zero eigenvalue(s); {how})."
        )
    if e["hurwitz"]:
        lines.append(f"    A1 is Hurwitz {where}.")
    slow = e["slowest_decaying"]
    if slow is not None:
        lines.append(
            f"    slowest decaying mode at {_fmt_eig(slow['eigenvalue'])} 1/s, time constant "
            f"{slow['time_constant']:.4g} s."
        )
    b = e["bounds"]
    if not b["exists"]:
        lines.append(f"    Lyapunov (26): no P1 exists ({b['reason']}); Theorem 1 does not apply.")
    else:
        lines.append(
            f"    Lyapunov (26): P1 > 0 exists (relative residual {b['lyapunov_residual']:.1e}, "
            f"eigenvalues {b['P_eig_min']:.3g} .. {b['P_eig_max']:.3g})."
        )
        if b["condition_holds"]:
            lines.append(
                f"    Theorem 1 condition 1/sigma1 - sigma1^2 lmax(P1'P1) = {b['margin']:.4g} > 0:"
                f" gamma = {b['gamma']:.4g} 1/s (paper's (50) form: {b['gamma_paper']:.4g}),"
                f" ultimate |eps1| <= {b['eps_ultimate']:.3g} for fault rates "
                f"{b['fault_rate_bound']}."
            )
        else:
            lines.append(
                f"    Theorem 1 condition fails: 1/sigma1 - sigma1^2 lmax(P1'P1) = "
                f"{b['margin']:.4g} <= 0, so (48)-(50) give no decay rate (gamma <= 0)."
            )
    return lines


def format_report(result: Mapping) -> str:
    """Plain-words verdicts of an `analyze` result."""
    s = result["settings"]
    n = len(result["poses"][0]["q"])
    out = [
        f"ESO error dynamics (16)-(26), model terms at the {s['model_state']} state, "
        f"worst of {len(result['poses'])} pose(s); K_e = {s['K_e']:g} N/m, "
        f"nrm = {tuple(round(v, 4) for v in s['nrm'])}:"
    ]
    for mode in [m for m in ("free", "contact") if m in result["eso"]]:  # no wall: free only
        out += _eso_words(mode, result["eso"][mode], n)
    leak = result["leakage_eso"]
    out.append("Leakage ESO (17):")
    eig = ", ".join(_fmt_eig(x) for x in leak["eigenvalues"])
    if leak["hurwitz"]:
        out.append(f"  as written: Hurwitz, eigenvalues {eig} 1/s.")
    else:
        out.append(
            f"  as written (xhatl' = -(alpha3/sigma2)^2 (xhat3 - x3)): NOT stable, eigenvalues "
            f"{eig} 1/s: the leakage estimate moves away from the true leakage."
        )
    bw = leak["bandwidth"]
    eig = ", ".join(_fmt_eig(x) for x in bw["eigenvalues"])
    out.append(
        f"  sign-corrected bandwidth form: {'Hurwitz' if bw['hurwitz'] else 'NOT stable'}, "
        f"eigenvalues {eig} 1/s."
    )
    out.append("Observability of the faults (linearised fault-augmented plant):")
    for mode in [m for m in ("free", "contact") if m in result["observability"]]:
        o = result["observability"][mode]
        q = ", ".join(f"{np.degrees(v):.1f}" for v in o["q"])
        verdict = "observable" if o["observable"] else "NOT observable"
        line = (
            f"  {mode} (worst pose #{o['pose_index']}, q = ({q}) deg): rank {o['rank']} of "
            f"{o['n_states']}, {verdict}; normalised sigma_min = {o['min_singular_value']:.3g} "
            f"(relative {o['relative_min_singular_value']:.3g})"
        )
        if o["weak"] and o["observable"]:
            line += f", weakly observable (below {o['weak_threshold']:g})"
        if not o["observable"] or o["weak"]:
            d = ", ".join(f"{k}: {v:.3g}" for k, v in o["unobservable_direction"].items())
            line += f"; weakest direction {{{d}}}"
        out.append(line + ".")
    return "\n".join(out)

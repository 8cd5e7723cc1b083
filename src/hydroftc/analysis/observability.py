"""Observability of the sensor faults in the linearised, fault-augmented plant.

Where can a constant encoder offset ``f1`` (and force-sensor offset ``f2``) be told apart
from the true joint angle at all, whatever the observer? Linearise the arm (4) with the
fault model of (11) (``f' = 0``) at a static pose ``q0`` (``qd = 0``), the joint torque
being a known input that holds the pose (``tau = G(q0) - J^T F0``, ``F0`` the contact
force there)::

    states  x = (dq, dqd, f1)            free motion,  3n states
            x = (dq, dqd, f1, f2)        in contact,   3n + 3 states
    dq'  = dqd
    dqd' = -M^-1 (dG/dq - d(J^T F0)/dq) dq           (static stiffness, `static_stiffness`)
           - M^-1 J^T K_e nrm nrm^T J dq            (contact: dF = -K_e nrm nrm^T J dq)
    f'   = 0
    y    = dq + f1                                   (encoders, (9))
    F_m  = -K_e nrm nrm^T J dq + f2                  (force sensor, (9); contact only)

Only the model (gravity and, in contact, the wall stiffness) separates ``f1`` from ``q``:
the system is observable where ``M^-1 dG/dq`` (plus the contact stiffness) is
non-singular (docs PAPER_NOTES section 4). ``J`` is the position Jacobian (3, n), the wall
``F = K_e max(0, offset - nrm . X) nrm`` (`hydroftc.model.environment`); ``dG/dq`` and
``d(J^T F0)/dq`` are central finite differences.

Normalisation of the observability matrix (so that units do not decide the verdict):
time is scaled by ``w0 = sqrt(|M^-1|_2 S)`` with the stiffness scale
``S = max(|G(q0)|_2, |dG/dq|_2) + K_e |nrm^T J|^2`` (N m/rad; gravity torque and gravity
stiffness are the same size away from special poses, so ``S`` does not vanish where
``dG/dq`` does); velocities are measured in ``w0`` rad/s, forces in
``F_s = K_e |nrm^T J|_2`` N (per rad). The singular values of the Kalman matrix
``[C; C A; ...; C A^(N-1)]`` of the scaled pair are then dimensionless.
"""

from __future__ import annotations

import numpy as np

from hydroftc.model.arm import SerialArm

__all__ = [
    "RANK_RTOL",
    "WEAK_THRESHOLD",
    "fault_augmented_linearization",
    "observability",
    "observability_matrix",
    "static_stiffness",
]

#: Finite-difference step for ``dG/dq`` and ``d(J^T F)/dq`` (rad): ``eps^(1/3)``, the
#: optimum of central differences for O(1) derivatives.
FD_STEP = float(np.finfo(float).eps ** (1.0 / 3.0))
#: Rank tolerance relative to the largest singular value of the normalised matrix.
RANK_RTOL = 1e-9
#: "weak" when ``sigma_min / sigma_max`` of the normalised matrix is below this.
WEAK_THRESHOLD = 1e-3


def _vec3(name: str, value) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name}: expected a finite 3-vector, got {value!r}")
    return v


def _unit_normal(nrm) -> np.ndarray:
    v = _vec3("nrm", nrm)
    norm = float(np.linalg.norm(v))
    if norm == 0.0:
        raise ValueError("nrm: must be non-zero")
    return v / norm


def _nonneg(name: str, value) -> float:
    x = float(value)
    if not np.isfinite(x) or x < 0.0:
        raise ValueError(f"{name}: must be finite and >= 0, got {value!r}")
    return x


def _pose(arm: SerialArm, q) -> np.ndarray:
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.shape != (arm.n,) or not np.all(np.isfinite(q)):
        raise ValueError(f"q: expected {arm.n} finite joint angles, got {q.tolist()}")
    return q


def static_stiffness(arm: SerialArm, q, *, contact_force=None) -> np.ndarray:
    """``d/dq (G(q) - J(q)^T F0)`` at fixed ``F0``, (n, n) N m/rad, central differences.

    The Jacobian of the static torque balance: with ``tau = G - J^T F0`` holding the pose,
    ``qdd = -M^-1 static_stiffness(q) dq`` to first order (no wall-stiffness term; that is
    added separately). ``contact_force`` F0 (3,) N is the force the wall applies on the
    end effector (default 0, free motion: ``dG/dq`` only).
    """
    q = _pose(arm, q)
    F0 = np.zeros(3) if contact_force is None else _vec3("contact_force", contact_force)
    n = arm.n
    K = np.zeros((n, n))
    h = FD_STEP
    for j in range(n):
        dq = np.zeros(n)
        dq[j] = h
        gp = arm.gravity_torque(q + dq) - arm.jacobian(q + dq).T @ F0
        gm = arm.gravity_torque(q - dq) - arm.jacobian(q - dq).T @ F0
        K[:, j] = (gp - gm) / (2.0 * h)
    return K


def _contact_coupling(arm: SerialArm, q, K_e: float, nrm: np.ndarray) -> np.ndarray:
    """``dF/dq = -K_e nrm nrm^T J`` (3, n), N/rad, on the contact side of the wall."""
    return -K_e * np.outer(nrm, nrm) @ arm.jacobian(q)


def fault_augmented_linearization(
    arm: SerialArm,
    q,
    *,
    K_e: float = 0.0,
    nrm=(0.0, 0.0, 1.0),
    in_contact: bool = False,
    contact_force=None,
) -> tuple[np.ndarray, np.ndarray]:
    """The linearised fault-augmented plant ``(A, C)`` at the static pose ``q`` (module doc).

    Returns A (N, N) in 1/s and C (p, N), physical units, with ``N = 3n`` and ``p = n``
    in free motion, ``N = 3n + 3`` and ``p = n + 3`` in contact. State order
    ``(dq, dqd, f1[, f2])``; output order ``(y[, F_m])``.
    """
    q = _pose(arm, q)
    K_e = _nonneg("K_e", K_e)
    nrm = _unit_normal(nrm)
    n = arm.n
    Minv = np.linalg.inv(arm.mass_matrix(q))
    Kq = -Minv @ static_stiffness(arm, q, contact_force=contact_force if in_contact else None)
    if in_contact:
        dF = _contact_coupling(arm, q, K_e, nrm)
        Kq = Kq + Minv @ arm.jacobian(q).T @ dF
        N, p = 3 * n + 3, n + 3
    else:
        N, p = 3 * n, n
    A = np.zeros((N, N))
    A[0:n, n : 2 * n] = np.eye(n)
    A[n : 2 * n, 0:n] = Kq
    C = np.zeros((p, N))
    C[0:n, 0:n] = np.eye(n)
    C[0:n, 2 * n : 3 * n] = np.eye(n)
    if in_contact:
        C[n:, 0:n] = dF
        C[n:, 3 * n :] = np.eye(3)
    return A, C


def observability_matrix(A: np.ndarray, C: np.ndarray) -> np.ndarray:
    """Kalman observability matrix ``[C; C A; ...; C A^(N-1)]``, shape (p N, N)."""
    A = np.asarray(A, dtype=float)
    C = np.asarray(C, dtype=float)
    N = A.shape[0]
    if A.shape != (N, N) or C.ndim != 2 or C.shape[1] != N:
        raise ValueError(f"A, C: incompatible shapes {A.shape}, {C.shape}")
    blocks = [C]
    for _ in range(N - 1):
        blocks.append(blocks[-1] @ A)
    return np.vstack(blocks)


def _state_names(n: int, in_contact: bool) -> list[str]:
    names = [f"q{i + 1}" for i in range(n)] + [f"qd{i + 1}" for i in range(n)]
    names += [f"f1_{i + 1}" for i in range(n)]
    if in_contact:
        names += ["f2_x", "f2_y", "f2_z"]
    return names


def observability(
    arm: SerialArm,
    q,
    *,
    K_e: float = 0.0,
    nrm=(0.0, 0.0, 1.0),
    in_contact: bool = False,
    contact_force=None,
    weak_threshold: float = WEAK_THRESHOLD,
) -> dict:
    """Rank and conditioning of the fault-augmented linearisation at pose ``q``.

    Returns a JSON-ready dict: ``rank`` (numpy ``matrix_rank`` of the normalised matrix
    with ``tol = RANK_RTOL * sigma_max``), ``n_states``, ``observable`` (rank == n_states),
    ``min_singular_value`` and ``max_singular_value`` (normalised, dimensionless; module
    docstring), ``relative_min_singular_value`` (their ratio), ``weak`` (ratio below
    ``weak_threshold``, default 1e-3, or rank deficient), ``unobservable_direction`` (the
    right singular vector of the smallest singular value, by state name, in the
    normalised coordinates) and the scales ``w0`` (rad/s) and ``force_scale`` (N/rad).
    """
    q = _pose(arm, q)
    A, C = fault_augmented_linearization(
        arm, q, K_e=K_e, nrm=nrm, in_contact=in_contact, contact_force=contact_force
    )
    n = arm.n
    nrm_u = _unit_normal(nrm)
    Minv = np.linalg.inv(arm.mass_matrix(q))
    dG = static_stiffness(arm, q)
    jn = float(np.linalg.norm(nrm_u @ arm.jacobian(q)))
    S = max(float(np.linalg.norm(arm.gravity_torque(q))), float(np.linalg.norm(dG, 2)))
    F_s = 1.0
    if in_contact:
        S += float(K_e) * jn**2
        if K_e * jn > 0.0:
            F_s = float(K_e) * jn
    w0_sq = float(np.linalg.norm(Minv, 2)) * S
    w0 = float(np.sqrt(w0_sq)) if w0_sq > 0.0 else 1.0
    N = A.shape[0]
    # x = D x_s (x_s dimensionless), t = tau / w0; outputs y_s = E^-1 y
    d = np.ones(N)
    d[n : 2 * n] = w0
    e = np.ones(C.shape[0])
    if in_contact:
        d[3 * n :] = F_s
        e[n:] = F_s
    A_s = np.diag(1.0 / d) @ A @ np.diag(d) / w0
    C_s = np.diag(1.0 / e) @ C @ np.diag(d)
    O = observability_matrix(A_s, C_s)
    _, sv, Vt = np.linalg.svd(O)
    smax = float(sv[0])
    smin = float(sv[-1]) if sv.size == N else 0.0
    rank = int(np.linalg.matrix_rank(O, tol=RANK_RTOL * smax)) if smax > 0 else 0
    rel = smin / smax if smax > 0 else 0.0
    v = Vt[-1]
    v = v / v[np.argmax(np.abs(v))]
    names = _state_names(n, in_contact)
    direction = {names[i]: float(v[i]) for i in range(N) if abs(v[i]) > 1e-6}
    return {
        "rank": rank,
        "n_states": N,
        "observable": rank == N,
        "min_singular_value": smin,
        "max_singular_value": smax,
        "relative_min_singular_value": rel,
        "weak": bool(rank < N or rel < weak_threshold),
        "weak_threshold": float(weak_threshold),
        "unobservable_direction": direction,
        "w0": w0,
        "force_scale": F_s,
        "in_contact": bool(in_contact),
    }

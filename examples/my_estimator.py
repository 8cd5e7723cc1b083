"""A user's estimator added through the estimator interface (docs/estimators.md, "Adding an
estimator"): an alpha-beta tracker with jump attribution, registered as ``"alpha_beta"``.

Per joint it predicts the angle one control period ahead from its own angle and velocity
estimates, ``q_pred = q_hat + h qd_hat``, and compares the fault-corrected reading
``y - f_hat`` with it. A residual above the gate (a jump no bounded motion explains in one
period) is attributed to the encoder: ``f_hat += r``. Otherwise the tracker corrects its
estimates with the residual (gains ``a``, ``b``: a critically damped alpha-beta filter).
No model, no force estimate (the force reading is trusted: ``f2 = 0``). It is far simpler
than the bundled ``jump_hold`` observer (no confirmation over several samples, so one
noise outlier above the gate is taken for a fault); it shows the interface, nothing more.

Use it from Python::

    import my_estimator                      # registers "alpha_beta" on import
    sc = load_scenario("case1").replace(variants={
        "ab": {"estimator": "alpha_beta", "feedback": "estimated"}})
    ds = simulate(sc)

The module must be importable by name (a file on ``sys.path``, not ``__main__``): the
generated kernel imports ``my_estimator.alpha_beta_step``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from hydroftc.estimation import EstimatorContext, EstimatorSpec, jit, register_estimator


class AlphaBetaParams(NamedTuple):
    gate: np.ndarray  # (1,) jump gate, rad
    a: np.ndarray  # (1,) angle gain
    b: np.ndarray  # (1,) velocity gain


class AlphaBetaState(NamedTuple):
    q: np.ndarray  # (n,) angle estimate, rad
    qd: np.ndarray  # (n,) velocity estimate, rad/s
    fhat: np.ndarray  # (n,) encoder-fault estimate, rad


@jit
def alpha_beta_step(P, S, inp, k, h, out):
    """One control sample (the interface's signature); returns 0 (Status.OK)."""
    n = inp.y.shape[0]
    if k == 0:  # start from the first reading and the reference velocity
        for j in range(n):
            S.q[j] = inp.y[j]
            S.qd[j] = inp.v0[j]
            S.fhat[j] = 0.0
    gate = P.gate[0]
    for j in range(n):
        q_pred = S.q[j] + h * S.qd[j]
        r = inp.y[j] - S.fhat[j] - q_pred
        if abs(r) > gate:  # a jump: the encoder's, not the joint's
            S.fhat[j] += r
            r = 0.0
        S.q[j] = q_pred + P.a[0] * r
        S.qd[j] += P.b[0] / h * r
        out.q[j] = S.q[j]
        out.qd[j] = S.qd[j]
        out.f1[j] = S.fhat[j]
        out.y_hat[j] = S.q[j] + S.fhat[j]
        out.flag[j] = 1.0 if abs(S.fhat[j]) > gate else 0.0
    for c in range(3):
        out.f2[c] = 0.0
        out.f_model[c] = 0.0
    out.force_flag[0] = 0.0
    return 0


def make_alpha_beta(ctx: EstimatorContext):
    """Parameters from the scenario (the gate follows the assumed encoder noise, like the
    jump-hold observer's) and a zero state (the step starts it at k = 0)."""
    gate = max(6.0 * ctx.sigma_enc, np.deg2rad(ctx.scenario.jump_hold.r_min_deg))
    a = 0.2  # alpha-beta gains: b = a^2 / (2 - a) is critically damped
    params = AlphaBetaParams(np.array([gate]), np.array([a]), np.array([a * a / (2.0 - a)]))
    n = ctx.n
    return params, AlphaBetaState(np.zeros(n), np.zeros(n), np.zeros(n))


SPEC = register_estimator(EstimatorSpec(
    name="alpha_beta", step=alpha_beta_step, make=make_alpha_beta,
    description="alpha-beta tracker with jump attribution (examples/my_estimator.py)"),
    replace=True)

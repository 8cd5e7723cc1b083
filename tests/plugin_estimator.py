"""Plug-in estimators for tests/test_estimator_interface.py (registered on import)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from hydroftc.engine.kernel import model_wall_force
from hydroftc.estimation import EstimatorSpec, jit, register_estimator


class Thr(NamedTuple):
    thr: np.ndarray  # (1,) encoder flag threshold, rad
    force_thr: np.ndarray  # (1,) N


class FModel(NamedTuple):
    f_model: np.ndarray  # (3,)


@jit
def copy_passthrough_step(P, S, inp, k, h, out):
    """What the bundled passthrough does, written as a plug-in."""
    n = inp.y.shape[0]
    if k == 0:
        model_wall_force(inp.p_m, inp.wm, inp.y, S.f_model)
    for j in range(n):
        out.q[j] = inp.y[j]
        out.qd[j] = inp.qd_lev[j]
        out.f1[j] = 0.0
        out.y_hat[j] = inp.y[j]
        out.flag[j] = 0.0
    for c in range(3):
        out.f2[c] = 0.0
        out.f_model[c] = S.f_model[c]
    out.force_flag[0] = 0.0
    return 0


@jit
def oracle_probe_step(P, S, inp, k, h, out):
    """Reports the oracle fields as its estimates (NaN unless its variant is an oracle).
    Through a temporary array: a plug-in's step may allocate (the kernel calls it with
    numba's runtime on, `hydroftc._jit.jit_plugin`)."""
    q = np.empty(inp.y.shape[0])
    for j in range(inp.y.shape[0]):
        q[j] = inp.oracle_q[j]
    for j in range(inp.y.shape[0]):
        out.q[j] = q[j]
        out.qd[j] = inp.oracle_qd[j]
        out.f1[j] = 0.0
        out.y_hat[j] = inp.y[j]
        out.flag[j] = 0.0
    for c in range(3):
        out.f2[c] = 0.0
        out.f_model[c] = 0.0
    out.force_flag[0] = 0.0
    return 0


@jit
def failing_step(P, S, inp, k, h, out):
    """Passes the readings through, then reports a failure (code 99) at sample P[0]."""
    for j in range(inp.y.shape[0]):
        out.q[j] = inp.y[j]
        out.qd[j] = inp.qd_lev[j]
        out.f1[j] = 0.0
        out.y_hat[j] = inp.y[j]
    return 99 if k >= P.thr[0] else 0


def _make_copy(ctx):
    return Thr(np.ones(1), np.ones(1)), FModel(np.zeros(3))


def _make_fail(ctx):
    return Thr(np.array([5.0]), np.ones(1)), FModel(np.zeros(3))


COPY = register_estimator(EstimatorSpec("copy_passthrough", copy_passthrough_step, _make_copy,
                                        "passthrough as a plug-in (tests)"), replace=True)
PROBE = register_estimator(EstimatorSpec("oracle_probe", oracle_probe_step, _make_copy,
                                         "reads the oracle fields, not labelled oracle"),
                           replace=True)
PROBE_ORACLE = register_estimator(EstimatorSpec("oracle_probe_labelled", oracle_probe_step,
                                                _make_copy, "reads the oracle fields",
                                                oracle=True), replace=True)
FAIL = register_estimator(EstimatorSpec("failing", failing_step, _make_fail,
                                        "fails at its 5th sample (tests)"), replace=True)

"""The bundled estimators, registered through the estimator interface like a user's.

``paper_eso`` (the paper's robust ESO (13)/(38), `hydroftc.estimation.eso`), ``jump_hold``
(`hydroftc.estimation.detector`), ``gravity_ekf`` (`hydroftc.estimation.ekf`) and
``passthrough`` (no observer). Each is an `EstimatorSpec`: a ``make`` here that builds its
parameters and state from the scenario, and a step function with the interface's signature.
Their steps are defined in `hydroftc.engine.kernel` (``paper_eso_step`` ...), not here,
because they evaluate the nominal model with the kernel's physics, which a generated kernel
specialises per arm structure (a plug-in's step calls the generic engine physics); the
specs name them (``"hydroftc.engine.kernel:paper_eso_step"``), so this module does not
import the engine (tests check that `BUNDLED` is the kernel's `ESTIMATOR_SET`). They
call the compiled estimator functions unchanged (`nb_eso_step`, `nb_jump_hold_step`,
`nb_ekf_step`) and write the detector flags with `nb_detector_step` (``|fault estimate| >
threshold``, the thresholds of ``[jump_hold]`` and ``[estimator_assumptions]`` for all).

``jump_hold`` and ``gravity_ekf`` estimate the force-sensor fault with the force part (38)
of the paper's ESO at their own angle estimate (`nb_eso_force_step`: the force part alone,
which reads nothing of the encoder part; until the nineteenth stop of issue 10 the whole
`nb_eso_step` ran, its encoder part with a zero model input and unused).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .detector import DetectorParams, DetectorState, JumpHoldGains, make_detector
from .ekf import EkfGains, EkfParams, EkfState, make_ekf, reset
from .eso import MODEL_STATES, EsoDiscrete, EsoGains, LeakageGains, discretise_eso
from .interface import KERNEL_MODULE, EstimatorContext, EstimatorSpec, register_estimator

__all__ = ["BUNDLED", "EkfEstParams", "EkfEstState", "JumpHoldParams", "JumpHoldState",
           "PaperEsoParams", "PaperEsoState", "PassParams", "PassState", "detector_params",
           "eso_discrete"]


class PaperEsoParams(NamedTuple):
    eso: EsoDiscrete  # the ZOH discretisation of (13)/(38)
    det: DetectorParams  # detector thresholds (only thr, force_thr are read)
    model_state: np.ndarray  # int64 (1,): estimation.eso.MODEL_STATES of the variant


class PaperEsoState(NamedTuple):
    z: np.ndarray  # (n, 3) [x1_hat, x2_hat, xf1_hat]
    zf2: np.ndarray  # (3,) xf2_hat
    q_c: np.ndarray  # (n,) scratch: the model state of (13)
    qd_c: np.ndarray  # (n,)
    acc: np.ndarray  # (n,) model acceleration
    f_net: np.ndarray  # (3,) scratch


class JumpHoldParams(NamedTuple):
    eso: EsoDiscrete  # for its force part (38)
    det: DetectorParams


class JumpHoldState(NamedTuple):
    det: DetectorState  # the observer's own state
    zf2: np.ndarray  # (3,) force-fault estimate (38)
    q_c: np.ndarray  # (n,) scratch
    qd_c: np.ndarray
    acc: np.ndarray
    f_net: np.ndarray  # (3,)


class EkfEstParams(NamedTuple):
    ekf: EkfParams  # the EKF's own parameters (estimation/ekf.py)
    eso: EsoDiscrete  # for its force part (38)
    det: DetectorParams


class EkfEstState(NamedTuple):
    ekf: EkfState  # the EKF's own state (covariance reset by make; x set at k = 0)
    zf2: np.ndarray  # (3,) force-fault estimate (38)
    q_c: np.ndarray  # (n,) scratch
    tau_meas: np.ndarray  # (n,)
    tau_ext: np.ndarray  # (n,)


class PassParams(NamedTuple):
    det: DetectorParams


class PassState(NamedTuple):
    f_model: np.ndarray  # (3,) model wall force at the first reading


def eso_discrete(ctx: EstimatorContext) -> EsoDiscrete:
    """The ESO (13)/(38) and leakage ESO of the scenario's ``[observer]`` at period ctx.h."""
    ob = ctx.scenario.observer
    n = ctx.n
    eso_g = EsoGains(n, ob.sigma1, ob.alpha1, ob.alpha2, ob.eta_f1, ob.eta_f2,
                     None if ob.eta_f3 == 0 else np.full(3, ob.eta_f3))
    return discretise_eso(eso_g, LeakageGains(n, ob.alpha3, ob.sigma2), ctx.h)


def detector_params(ctx: EstimatorContext) -> DetectorParams:
    """The jump-hold observer's parameters; their thresholds flag every bundled estimator."""
    jh = ctx.scenario.jump_hold
    params, _ = make_detector(
        JumpHoldGains(jh.omega, jh.k_sigma, np.deg2rad(jh.r_min_deg), jh.n_confirm,
                      jh.force_threshold_N), ctx.sigma_enc, ctx.h, ctx.n, ctx.sigma_force)
    return params


def _model_state(ctx: EstimatorContext) -> int:
    from ..scenario import resolved_model_state

    ob = ctx.scenario.observer
    ms = resolved_model_state(ctx.variant, ob) if ctx.variant is not None else ob.model_state
    return MODEL_STATES[ms]


def _make_paper(ctx: EstimatorContext):
    n = ctx.n
    z = np.zeros
    params = PaperEsoParams(eso_discrete(ctx), detector_params(ctx),
                            np.array([_model_state(ctx)], dtype=np.int64))
    return params, PaperEsoState(z((n, 3)), z(3), z(n), z(n), z(n), z(3))


def _make_jump_hold(ctx: EstimatorContext):
    n = ctx.n
    z = np.zeros
    det = detector_params(ctx)
    _, det_state = make_detector(JumpHoldGains(), 0.0, ctx.h, n)
    return JumpHoldParams(eso_discrete(ctx), det), JumpHoldState(
        det_state, z(3), z(n), z(n), z(n), z(3))


def _make_ekf(ctx: EstimatorContext):
    n = ctx.n
    z = np.zeros
    sc = ctx.scenario
    ek = sc.ekf
    gains = EkfGains(sigma_a=ek.sigma_a, sigma_f=ek.sigma_f, jacobian_every=ek.jacobian_every)
    arm = ctx.model.arm
    ekf_params, ekf_state = make_ekf(gains, ctx.sigma_enc, ctx.h, n, arm.joint_damping())
    # covariance only: the step sets the EKF's state from the first readings (k = 0)
    reset(ekf_state, np.zeros(n), np.zeros(n), np.deg2rad(ek.fault_prior_deg) ** 2)
    params = EkfEstParams(ekf_params, eso_discrete(ctx), detector_params(ctx))
    state = EkfEstState(ekf_state, z(3), z(n), z(n), z(n))
    return params, state


def _make_pass(ctx: EstimatorContext):
    return PassParams(detector_params(ctx)), PassState(np.zeros(3))


#: The bundled estimators, in the order of a kernel's estimator set (kernel.ESTIMATOR_SET).
BUNDLED = (
    EstimatorSpec("paper_eso", f"{KERNEL_MODULE}:paper_eso_step", _make_paper,
                  "the paper's robust ESO (13)/(38); model terms at observer.model_state "
                  "(or the variant's): true (oracle), measured or estimated",
                  model_state=True),
    EstimatorSpec("jump_hold", f"{KERNEL_MODULE}:jump_hold_step", _make_jump_hold,
                  "hydroftc's jump-hold observer (estimation/detector.py), force part (38)"),
    EstimatorSpec("gravity_ekf", f"{KERNEL_MODULE}:gravity_ekf_step", _make_ekf,
                  "hydroftc's gravity-referenced EKF (estimation/ekf.py), force part (38)"),
    EstimatorSpec("passthrough", f"{KERNEL_MODULE}:passthrough_step", _make_pass,
                  "no observer: the readings and their Levant derivative, zero faults"),
)
for _spec in BUNDLED:
    register_estimator(_spec, replace=True)


def _make_hybrid(ctx: EstimatorContext):
    from .hybrid import make

    return make(ctx)


#: hydroftc's hybrid estimator (issue 13): jump-hold abrupt channel + identifying EKF slow
#: channel (estimation/hybrid.py); a step outside the kernel, called like a plug-in's.
HYBRID = register_estimator(EstimatorSpec(
    "hybrid", "hydroftc.estimation.hybrid:hybrid_step", _make_hybrid,
    "hydroftc's hybrid estimator: jump-hold abrupt channel + EKF slow channel with a "
    "first-order fault model and online mass-scale identification (estimation/hybrid.py)"),
    replace=True)

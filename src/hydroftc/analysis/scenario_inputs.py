"""Inputs of the stability analysis (`hydroftc.analysis.analyze`) from a scenario: the
nominal arm, operating poses along the desired path and the observer gains."""

from __future__ import annotations

import numpy as np

from ..control.ik import solve_ik
from ..control.trajectories import evaluate, reference_channels
from ..engine.runner import initial_pose
from ..scenario import Scenario, arm_model

__all__ = ["analysis_inputs"]


def analysis_inputs(sc: Scenario):
    """Arm, operating poses (rad) and gains of a scenario for `hydroftc.analysis.analyze`."""

    model = arm_model(sc)
    arm = model.arm
    n = arm.n
    chans = reference_channels(sc.trajectory)
    ts = np.linspace(0.0, sc.time.t_end, 13)
    if sc.trajectory.mode == "joint":
        poses = np.array([[evaluate(c, t)[0, 0] for c in chans] for t in ts])
    else:
        q = initial_pose(sc, model, chans)
        poses = []
        for t in ts:
            X = np.array([evaluate(chans[k], t)[0, 0] for k in range(3)])
            if sc.environment.enabled:
                nrm = np.asarray(sc.environment.normal) / np.linalg.norm(sc.environment.normal)
                X = X + max(0.0, sc.environment.offset_m - X @ nrm) * nrm
            q = solve_ik(arm, X, q)
            poses.append(q.copy())
        poses = np.array(poses)
    ob = sc.observer
    gains = {"sigma1": ob.sigma1, "alpha1": np.full(n, ob.alpha1),
             "alpha2": np.full(n, ob.alpha2), "eta_f1": np.full(n, ob.eta_f1),
             "eta_f2": np.full(3, ob.eta_f2), "alpha3": np.full(n, ob.alpha3),
             "sigma2": ob.sigma2}
    env = sc.environment
    kw = {"K_e": env.stiffness_N_per_m if env.enabled else 0.0, "nrm": env.normal,
          "offset": env.offset_m if env.enabled else None,
          "model_state": "estimated" if ob.model_state == "estimated" else "true"}
    return arm, poses, gains, kw

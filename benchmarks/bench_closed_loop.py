"""Closed-loop benchmark: case-1 set-up (30 s, dt = 1e-5, 3 million steps, one variant),
the kernel's wall time after compilation (metrics.json's wall_time_s), and the cost per
step for generic arms of n = 2, 4, 6 joints.

    .venv/bin/python benchmarks/bench_closed_loop.py [--t-end S] [--variant NAME]
    NUMBA_DISABLE_JIT=1 .venv/bin/python benchmarks/bench_closed_loop.py --t-end 0.02

The second line runs the same kernel uncompiled (one implementation of the physics).
"""

import argparse
import os

import numpy as np

from hydroftc import load_scenario
from hydroftc.simulate.runner import build_setup, run_variant


def case1(t_end: float, variant: str) -> float:
    sc = load_scenario("case1")
    setup = build_setup(sc, t_end=t_end, variant=variant)
    r = run_variant(setup, variant)
    us = r["wall_time_s"] / setup.n_steps * 1e6
    print(f"case1 {variant}: {setup.n_steps} steps in {r['wall_time_s']:.2f} s "
          f"= {us:.3f} us/step (status {r['status']})")
    return us


def generic(n: int, steps: int = 200_000) -> float:
    """A chain of n identical joints in a vertical plane with the paper's joint-3 actuator."""
    from hydroftc.model import library
    from hydroftc.model.arm import SerialArm

    L = 0.7 / n
    rod = library._rod_inertia(4.7 / n * 2, L, 0.03)
    arm = SerialArm.from_dh(a=[0.0] + [L] * n, alpha=[np.pi / 2] + [0.0] * n, d=[0.0] * (n + 1),
                            theta_offset=[0.0] * (n + 1), mass=[2.0] + [9.4 / n] * n,
                            com=[[0, 0, 0]] + [[-L / 2, 0, 0]] * n,
                            inertia=[np.eye(3) * 1e-3] + [rod] * n).lock({0: 0.0})
    acts = tuple(library.paper_rotary(1.2e-4) for _ in range(n))
    model = library.RobotModel(f"generic-{n}", arm, acts, tuple(f"j{i}" for i in range(n)))
    from hydroftc.scenario import JointTrajectory

    sc = load_scenario("case1")
    from hydroftc.model import machines

    orig = machines._MODELS.copy()
    machines._MODELS["paper-3dof"] = lambda: model  # same scenario machinery, n joints
    try:
        joints = [JointTrajectory(kind="sinusoid", offset_deg=45.0 if i == 0 else 10.0,
                                  amplitude_deg=10.0, frequency_hz=0.2) for i in range(n)]
        sc = sc.model_copy(update={"faults": [], "trajectory": sc.trajectory.model_copy(
            update={"joint": joints})})
        setup = build_setup(sc, t_end=steps * 1e-5, variant="ftc_paper")
        r = run_variant(setup, "ftc_paper")
    finally:
        machines._MODELS.clear()
        machines._MODELS.update(orig)
    us = r["wall_time_s"] / setup.n_steps * 1e6
    print(f"generic n={n}: {us:.3f} us/step (status {r['status']})")
    return us


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--t-end", type=float, default=30.0)
    p.add_argument("--variant", default="ftc_best")
    a = p.parse_args()
    case1(a.t_end, a.variant)
    if not os.environ.get("NUMBA_DISABLE_JIT"):
        for n in (2, 4, 6):
            generic(n)

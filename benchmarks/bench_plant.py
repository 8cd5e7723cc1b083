"""Plant-only benchmark: one RK4 step (four right-hand sides) of the paper's 2-DOF arm with
its rotary actuators (the engine's generated `rk4_step`). Prints microseconds per step.

    .venv/bin/python benchmarks/bench_plant.py [--steps N]
"""

import argparse
import time

import numba as nb
import numpy as np

from hydroftc.engine import codegen
from hydroftc.engine.layout import make_work, pack_params
from hydroftc.engine.runner import initial_state
from hydroftc.model.environment import Wall
from hydroftc.model.hydraulics import actuator_table
from hydroftc.model.library import paper_3dof

_P = pack_params(paper_3dof().arm, actuator_table(list(paper_3dof().actuators)),
                 Wall(enabled=False).array())
rk4_step = codegen.generated(_P).rk4_step  # the generated module's step


# not cached: numba's cache of this file would keep the generated module it was compiled
# against (frozen as a global), and that module's name changes with hydroftc's sources
@nb.njit(nogil=True, error_model="numpy", _nrt=False)
def _loop(p, w, x, u, dt, steps):
    for _ in range(steps):
        rk4_step(p, w, x, u, dt)


def main(steps: int = 1_000_000) -> float:
    model = paper_3dof()
    x = initial_state(model, np.deg2rad([45.0, 66.2]))
    p = _P
    w = make_work(p)
    u = np.array([0.002, -0.001])
    _loop(p, w, x.copy(), u, 1e-5, 1)  # compile / load cache
    best = np.inf
    for _ in range(3):
        xs = x.copy()
        t0 = time.perf_counter()
        _loop(p, w, xs, u, 1e-5, steps)
        best = min(best, time.perf_counter() - t0)
    us = best / steps * 1e6
    print(f"plant RK4 step, paper 2-DOF arm: {us:.3f} us/step (best of 3, {steps} steps)")
    return us


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=1_000_000)
    main(p.parse_args().steps)

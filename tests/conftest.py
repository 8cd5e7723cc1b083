import os

# The suite compiles many kernels and runs each briefly: their "compile" build (estimator
# steps as calls, LLVM -O1: 20-40 % less cold-compile CPU, bit-identical results;
# hydroftc._jit). Set before hydroftc is imported; an explicit HYDROFTC_KERNEL_BUILD wins.
os.environ.setdefault("HYDROFTC_KERNEL_BUILD", "compile")

import numpy as np
import pytest

from hydroftc.model.arm import SerialArm


def random_inertia(rng):
    """A random physically valid inertia tensor (triangle inequality holds)."""
    p = rng.uniform(0.01, 0.2, size=3)
    p = np.array([p[1] + p[2], p[0] + p[2], p[0] + p[1]])  # I_xx = b + c etc.
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return Q @ np.diag(p) @ Q.T


def random_arm(rng, n):
    return SerialArm.from_dh(
        a=rng.uniform(-0.6, 0.6, n),
        alpha=rng.uniform(-np.pi, np.pi, n),
        d=rng.uniform(-0.4, 0.4, n),
        theta_offset=rng.uniform(-np.pi, np.pi, n),
        mass=rng.uniform(0.5, 6.0, n),
        com=rng.uniform(-0.3, 0.3, (n, 3)),
        inertia=np.stack([random_inertia(rng) for _ in range(n)]),
        gravity=(0.0, 0.0, -9.81),
    )


def tree_paths(obj, prefix=()):
    """Every key/index path of a nested dict/list (a leaf's path included), depth first."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from tree_paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from tree_paths(v, (*prefix, i))
    yield prefix


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


def closed_valve_velocity(arm, tab, q0, qd0, p1, p2, dt, nstep):
    """Joint velocity ``qd[k]`` at ``t = k dt`` (k = 0..nstep) of a 1-DOF plant started at
    ``q0, qd0`` with chamber pressures ``p1, p2``, its valve closed (u = 0) and no wall: the
    plant's RK4 step (the engine's `rk4_step`). Asserts that M stayed positive definite."""
    from hydroftc.engine.layout import W_FLAG, make_work, pack_params
    from hydroftc.engine.physics import rk4_step
    from hydroftc.model.environment import Wall
    from hydroftc.model.plant import state_slices

    p = pack_params(arm, tab, Wall(enabled=False).array())
    w = make_work(p)
    sl = state_slices(1)
    x = np.zeros(4)
    x[sl["q"]], x[sl["qd"]], x[sl["p1"]], x[sl["p2"]] = q0, qd0, p1, p2
    u = np.zeros(1)
    qd = np.empty(nstep + 1)
    qd[0] = x[sl["qd"]][0]
    for k in range(nstep):
        rk4_step(p, w, x, u, dt)
        qd[k + 1] = x[sl["qd"]][0]
    assert w[int(p[W_FLAG])] == 0
    return qd


def zero_crossing_omega(x, dt):
    """(omega, number of zero crossings) of a sampled oscillation ``x[k] = x(k dt)``: the
    period is twice the mean spacing of the zero crossings, each found by linear
    interpolation between the samples around it."""
    x = np.asarray(x, dtype=float)
    t = np.arange(len(x)) * dt
    s = np.sign(x)
    idx = np.nonzero(s[:-1] * s[1:] < 0)[0]
    tz = t[idx] - x[idx] * dt / (x[idx + 1] - x[idx])
    if len(tz) < 2:
        return float("nan"), len(tz)
    period = 2 * (tz[-1] - tz[0]) / (len(tz) - 1)
    return 2 * np.pi / period, len(tz)

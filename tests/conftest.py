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


# Which kernel each worker of a parallel run compiles before its first test: the two that
# most test files need (the paper arm without and with the wall: a stage module each).
# Without this, both workers asked for the case-1 kernel within seconds of each other and
# one waited on its compile lock (and the other, later, on the case-2 one): 15.7 and 14.9 s
# of idle core in a cold run of the sixteenth stop, 14.2 s in one of the seventeenth, none
# with it (docs/performance.md, "Seventeenth stop").
PREWARM = ("case1", "case2")


@pytest.fixture(scope="session", autouse=True)
def _prewarm_kernels(request):
    """Worker k of a parallel run (pytest-xdist, two or more workers) of a session that
    collected the case studies compiles ``PREWARM[k % 2]``'s kernel first (a 1-ms run),
    so the two compile at once instead of one after the other. Nothing otherwise: a
    serial run, or a run of a few files, compiles only what its tests need."""
    worker = os.environ.get("PYTEST_XDIST_WORKER", "")
    count = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    files = {item.path.name for item in request.session.items}
    if not worker.startswith("gw") or count < 2 or "test_case_studies.py" not in files \
            or "test_kernel_equivalence.py" not in files:
        return
    from hydroftc import load_scenario
    from hydroftc.engine.runner import build_setup, run_variant

    setup = build_setup(load_scenario(PREWARM[int(worker[2:]) % 2]), t_end=1e-3)
    run_variant(setup, next(iter(setup.inputs)))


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

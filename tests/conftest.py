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


@pytest.fixture
def rng():
    return np.random.default_rng(12345)

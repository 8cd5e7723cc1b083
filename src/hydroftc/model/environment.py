"""Unilateral stiff wall, eq. (1), made unilateral and optionally damped and frictional.

Sign convention (used everywhere in hydroftc): ``F_ext`` is the force the environment
applies on the end effector, in the base frame. The wall is the plane ``n . X = offset``
with unit normal ``n`` pointing into free space; penetration ``p = offset - n . X``. In
contact (``p > 0``)::

    f_n   = K_e p + D_e max(0, -n . V)   (never negative: the wall only pushes)
    F_ext = f_n n - mu f_n v_t / sqrt(|v_t|^2 + v_eps^2)

so that ``F_ext . n = K_e p`` is positive when pressing (case 2: normal +Z, the desired
force ``F_d,z = 30 N`` means the wall pushes back with 30 N). The paper's (1) writes
``-K_e (X_a - X_e)`` and (4) puts ``J^T F_ext`` on the left; see docs/paper-deviations.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._jit import jit_inline

__all__ = ["Wall", "nb_contact_force", "E_N"]

E_NX, E_NY, E_NZ, E_OFFSET, E_KE, E_DE, E_MU, E_VEPS, E_ON = range(9)
E_N = 9


@dataclass(frozen=True)
class Wall:
    """A plane wall. ``enabled=False`` gives free motion (no contact anywhere)."""

    normal: tuple[float, float, float] = (0.0, 0.0, 1.0)
    offset: float = 0.0  # m
    stiffness: float = 0.0  # K_e, N/m
    damping: float = 0.0  # D_e, N s/m
    friction: float = 0.0  # Coulomb coefficient mu
    v_eps: float = 1e-3  # m/s, smoothing of the friction direction
    enabled: bool = True

    def array(self) -> np.ndarray:
        n = np.asarray(self.normal, dtype=float)
        if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) == 0:
            raise ValueError("normal: must be a finite non-zero 3-vector")
        for name in ("offset", "stiffness", "damping", "friction", "v_eps"):
            v = getattr(self, name)
            if not np.isfinite(v):
                raise ValueError(f"{name}: must be finite")
        for name in ("stiffness", "damping", "friction"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)}")
        if self.v_eps <= 0:
            raise ValueError("v_eps: must be > 0")
        n = n / np.linalg.norm(n)
        return np.array([n[0], n[1], n[2], self.offset, self.stiffness, self.damping,
                         self.friction, self.v_eps, 1.0 if self.enabled else 0.0])


@jit_inline
def nb_contact_force(env, X, V, F):
    """Write the contact force (3,) at end-effector position X and velocity V; return p."""
    F[0] = 0.0
    F[1] = 0.0
    F[2] = 0.0
    if env[E_ON] == 0.0:
        return 0.0
    nx, ny, nz = env[E_NX], env[E_NY], env[E_NZ]
    pen = env[E_OFFSET] - (nx * X[0] + ny * X[1] + nz * X[2])
    if pen <= 0.0:
        return pen
    vn = nx * V[0] + ny * V[1] + nz * V[2]
    fn = env[E_KE] * pen + env[E_DE] * max(0.0, -vn)
    if fn <= 0.0:
        return pen
    tx, ty, tz = V[0] - vn * nx, V[1] - vn * ny, V[2] - vn * nz
    scale = env[E_MU] * fn / np.sqrt(tx * tx + ty * ty + tz * tz + env[E_VEPS] ** 2)
    F[0] = fn * nx - scale * tx
    F[1] = fn * ny - scale * ty
    F[2] = fn * nz - scale * tz
    return pen

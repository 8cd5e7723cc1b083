"""The paper's robust ESO (13)/(38) and the matched leakage ESO ("(14)", last lines of (13)).

Observer state, per joint ``[x1_hat, x2_hat, xf1_hat]`` and the force fault ``xf2_hat`` (3,).
With ``c = eta_f1 / sigma1`` the algebraic equation of (13) for ``y_hat`` has the closed form

    y_hat - y = (x1_hat + xf1_hat - y) / (1 + c)                                (18)

so the encoder part is linear, per joint::

    x1_hat'  = x2_hat - alpha1/sigma1 (y_hat - y)
    x2_hat'  = a_model + M^-1 J^T (F_m - xf2_hat) - alpha2/sigma1^2 (y_hat - y)
    xf1_hat' = -eta_f1/sigma1^3 (y_hat - y)

and the force part::

    F_m_hat  = K_e pen(fk(x1_hat)) n + xf2_hat
    xf2_hat' = -eta_f2/sigma1^3 (F_m_hat - F_m) - eta_f3/sigma1^3 sign(F_m_hat - F_m)   (38)

``a_model = M^-1 (tau - C x2 - G)`` is the model acceleration; where it is evaluated is the
option `model_state`: ``"true"`` (the simulator's true x1, x2: what (13) literally writes,
possible only in simulation), ``"measured"`` (encoder reading and its Levant derivative) or
``"estimated"`` (x1_hat, x2_hat: what a real implementation can do). The estimated real
force fed back (``F_ext_hat``) is ``F_m - xf2_hat``.

Discretisation. The fast linear parts are integrated exactly over a control step h with
the inputs held (zero-order hold): the encoder part by the matrix exponential of its 3x3
system (inputs ``y`` and ``a_model + M^-1 J^T (F_m - xf2_hat)``), the force part by the
closed-form solution of ``e' = -k e - k3 sign(e)``. The paper's ``eta_f2/sigma1^3 = 2e5 1/s``
is therefore no stability limit, and the estimate does not depend on h.

Leakage ESO (bandwidth form, double pole at ``-alpha3/sigma2``)::

    x3_hat' = f + g u - xl_hat - 2 alpha3/sigma2 (x3_hat - x3)
    xl_hat' = +alpha3^2/sigma2^2 (x3_hat - x3)

The paper prints ``-alpha3/sigma2^2`` in (13) and ``alpha3^2/sigma2^2`` in (17). Because
``x_l`` enters ``x3'`` with a minus sign, the printed minus makes the error dynamics
``s^2 + 2 w s - w^2`` (one root at ``+0.41 w``, unstable for every gain); the plus sign gives
the intended double pole ``(s + w)^2``. See docs/paper-deviations.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from .._jit import jit
from .._validate import positive_gains, zoh

__all__ = [
    "EsoGains",
    "EsoDiscrete",
    "LeakageGains",
    "MODEL_STATES",
    "discretise_eso",
    "nb_eso_encoder_step",
    "nb_eso_force_step",
    "nb_eso_step",
    "nb_leakage_step",
]

MODEL_STATES = {"true": 0, "measured": 1, "estimated": 2}


@dataclass(frozen=True)
class EsoGains:
    """Gains of (13)/(38): sigma1 scalar, alpha1/alpha2/eta_f1 per joint, eta_f2/eta_f3 per axis."""

    n: int
    sigma1: float = 0.1
    alpha1: np.ndarray = field(default_factory=lambda: np.array(2.0))
    alpha2: np.ndarray = field(default_factory=lambda: np.array(2.0))
    eta_f1: np.ndarray = field(default_factory=lambda: np.array(4.0))
    eta_f2: np.ndarray = field(default_factory=lambda: np.array(200.0))
    eta_f3: np.ndarray | None = None  # None: (13) without the sign term of (38)

    def __post_init__(self):
        n = self.n
        object.__setattr__(self, "sigma1", float(positive_gains("sigma1", self.sigma1, ())))
        for name in ("alpha1", "alpha2", "eta_f1"):
            object.__setattr__(self, name, positive_gains(name, getattr(self, name), (n,)))
        object.__setattr__(self, "eta_f2", positive_gains("eta_f2", self.eta_f2, (3,)))
        if self.eta_f3 is not None:
            object.__setattr__(self, "eta_f3", positive_gains("eta_f3", self.eta_f3, (3,)))

    def as_mapping(self, leak: LeakageGains | None = None) -> dict:
        d = {"sigma1": self.sigma1, "alpha1": self.alpha1, "alpha2": self.alpha2,
             "eta_f1": self.eta_f1, "eta_f2": self.eta_f2}
        if leak is not None:
            d.update(alpha3=leak.alpha3, sigma2=leak.sigma2)
        return d


@dataclass(frozen=True)
class LeakageGains:
    n: int
    alpha3: np.ndarray = field(default_factory=lambda: np.array(1.0))
    sigma2: float = 0.01

    def __post_init__(self):
        object.__setattr__(self, "alpha3", positive_gains("alpha3", self.alpha3, (self.n,)))
        object.__setattr__(self, "sigma2", float(positive_gains("sigma2", self.sigma2, ())))


class EsoDiscrete(NamedTuple):
    """Exact ZOH discretisation of the linear parts, for the kernel."""

    Phi: np.ndarray  # (n, 3, 3) encoder part
    Gam: np.ndarray  # (n, 3, 2) inputs [y, acceleration]
    c: np.ndarray  # (n,) eta_f1 / sigma1
    kf2: np.ndarray  # (3,) eta_f2 / sigma1^3
    kf3: np.ndarray  # (3,) eta_f3 / sigma1^3 (zeros without the sign term)
    decay2: np.ndarray  # (3,) exp(-kf2 h): the force part's decay over one step
    Phi_l: np.ndarray  # (n, 2, 2) leakage ESO
    Gam_l: np.ndarray  # (n, 2, 2) inputs [x3, f + g u]
    h: float


def encoder_part_matrices(g: EsoGains, j: int) -> tuple[np.ndarray, np.ndarray]:
    """Continuous (A, B) of joint j's encoder part, state [x1, x2, xf1], input [y, acc]."""
    s = g.sigma1
    c = g.eta_f1[j] / s
    ka, kb, kc = g.alpha1[j] / s, g.alpha2[j] / s**2, g.eta_f1[j] / s**3
    r = 1.0 / (1.0 + c)  # d(y_hat - y)/d(x1_hat) = d/d(xf1_hat) = r, d/dy = -r
    A = np.array([[-ka * r, 1.0, -ka * r], [-kb * r, 0.0, -kb * r], [-kc * r, 0.0, -kc * r]])
    B = np.array([[ka * r, 0.0], [kb * r, 1.0], [kc * r, 0.0]])
    return A, B


def discretise_eso(g: EsoGains, lg: LeakageGains, h: float) -> EsoDiscrete:
    if not (np.isfinite(h) and h > 0):
        raise ValueError("dt: the observer step must be positive")
    n = g.n
    Phi = np.zeros((n, 3, 3))
    Gam = np.zeros((n, 3, 2))
    Phi_l = np.zeros((n, 2, 2))
    Gam_l = np.zeros((n, 2, 2))
    for j in range(n):
        A, B = encoder_part_matrices(g, j)
        Phi[j], Gam[j] = zoh(A, B, h)
        w = lg.alpha3[j] / lg.sigma2
        Al = np.array([[-2 * w, -1.0], [w**2, 0.0]])
        Bl = np.array([[2 * w, 1.0], [-(w**2), 0.0]])
        Phi_l[j], Gam_l[j] = zoh(Al, Bl, h)
    kf2 = g.eta_f2 / g.sigma1**3
    kf3 = np.zeros(3) if g.eta_f3 is None else g.eta_f3 / g.sigma1**3
    # math.exp: the C library's exp, which compiled code calls too (bit for bit the value
    # the step computed each sample before; a constant, so computed once here)
    decay2 = np.array([math.exp(-k * float(h)) for k in kf2])
    return EsoDiscrete(Phi, Gam, g.eta_f1 / g.sigma1, kf2, kf3, decay2, Phi_l, Gam_l,
                       float(h))




@jit
def nb_eso_step(P, z, zf2, y, acc, fm, f_model):
    """Advance the ESO by one step h (exact ZOH): its encoder part (13) and its force part
    (38), which do not read each other's state.

    z: (n, 3) [x1_hat, x2_hat, xf1_hat] per joint; zf2: (3,) force-fault estimate;
    y: (n,) encoder reading; acc: (n,) model acceleration incl. M^-1 J^T (F_m - xf2_hat);
    fm: (3,) measured force; f_model: (3,) K_e pen(fk(x1_hat)) n at the step start.
    """
    nb_eso_encoder_step(P, z, y, acc)
    nb_eso_force_step(P, zf2, fm, f_model)


@jit
def nb_eso_encoder_step(P, z, y, acc):
    """The encoder part (13) of `nb_eso_step`: z (n, 3), y and acc (n,)."""
    n = z.shape[0]
    for j in range(n):
        a0 = z[j, 0]
        a1 = z[j, 1]
        a2 = z[j, 2]
        for r in range(3):
            z[j, r] = (P.Phi[j, r, 0] * a0 + P.Phi[j, r, 1] * a1 + P.Phi[j, r, 2] * a2
                       + P.Gam[j, r, 0] * y[j] + P.Gam[j, r, 1] * acc[j])


@jit
def nb_eso_force_step(P, zf2, fm, f_model):
    """The force part (38) of `nb_eso_step`: zf2, fm, f_model (3,)."""
    for k in range(3):
        target = fm[k] - f_model[k]  # xf2_hat value that makes F_m_hat = F_m
        e0 = zf2[k] - target
        kk = P.kf2[k]
        decay = P.decay2[k]
        if P.kf3[k] > 0.0:
            r = P.kf3[k] / kk
            mag = (abs(e0) + r) * decay - r
            e1 = 0.0 if mag <= 0.0 else (mag if e0 > 0.0 else -mag)
        else:
            e1 = e0 * decay
        zf2[k] = target + e1


@jit
def nb_leakage_step(P, zl, x3, fgu):
    """Advance the leakage ESO: zl (n, 2) [x3_hat, xl_hat]; x3, fgu (n,)."""
    for j in range(zl.shape[0]):
        a0 = zl[j, 0]
        a1 = zl[j, 1]
        zl[j, 0] = P.Phi_l[j, 0, 0] * a0 + P.Phi_l[j, 0, 1] * a1 + P.Gam_l[j, 0, 0] * x3[j] \
            + P.Gam_l[j, 0, 1] * fgu[j]
        zl[j, 1] = P.Phi_l[j, 1, 0] * a0 + P.Phi_l[j, 1, 1] * a1 + P.Gam_l[j, 1, 0] * x3[j] \
            + P.Gam_l[j, 1, 1] * fgu[j]

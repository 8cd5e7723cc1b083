"""Hydraulic actuators: rotary actuators and cylinders, eqs. (5)-(7) and (10).

One row of the actuator table per active joint, columns named by the ``H_*`` constants
(the kernel receives the table as a float64 array; `ActuatorSpec` builds and checks rows).

Geometry ``x_a(q)`` and ``dx_a/dq`` (the paper's ``J_a``, ref. [12]):

* rotary: ``x_a = q - q_center`` (rad), ``dx_a/dq = 1``; ``A1 = A2 = A_r`` in m^3/rad.
* cylinder between a pivot on the previous link at distance ``r1`` from the joint axis and a
  pivot on the driven link at ``r2``; ``phi`` is the angle between the two pivot rays at
  ``q = 0``: ``L(q) = sqrt(r1^2 + r2^2 - 2 r1 r2 cos(q + phi))``, ``x_a = L - L_retracted``,
  ``dx_a/dq = r1 r2 sin(q + phi) / L``. Areas in m^2 (head ``A1``, rod side ``A2``).
  ``L_retracted`` defaults to ``|r1 - r2|`` (pivots aligned); `ActuatorSpec.retracted_length`
  sets it (the machines of `hydroftc.model.machines` put ``x_a = 0`` at the shortest length
  over the joint range, fully retracted, and check the range against ``stroke_m``).

Chamber continuity (6), with ``V1 = V10 + A1 x_a`` and ``V2 = V20 - A2 x_a``::

    P1' = beta / V1 (Q1 - A1 dx_a/dq q' - C_leak (P1 - P2))
    P2' = beta / V2 (-Q2 + A2 dx_a/dq q' + C_leak (P1 - P2))

Valve flows (7) with spool ``x_v = K_v u``, ``u`` saturated to ``+-u_max``. The paper's
``sqrt(P_s - P1)`` is replaced by the signed square root ``sign(dp) sqrt(|dp|)`` (identical
inside ``P_t <= P <= P_s``, and it models back-flow instead of taking the root of a negative
number), with a laminar linear region ``|dp| < dp_lam`` that keeps the flow Lipschitz.
Pressures are kept physical by a documented limit model: at ``p_min`` (cavitation: the
oil's vapour pressure, absolute) no further decrease and at ``p_max`` (port relief) no
further increase; the plant's RK4 step ends with a projection onto ``[p_min, p_max]``
(`hydroftc.model.plant`). Pressures above ``P_s`` below the relief are physical: a load
that drives the actuator compresses a chamber and pushes oil back through the P port.

Actuator force/torque (5): ``tau = dx_a/dq (A1 P1 - A2 P2)``; the paper's state
``x3 = A1 P1 - A2 P2`` (8) and its derivative ``x3' = f + g u - x_l`` (9)-(10).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._jit import jit, jit_inline

__all__ = [
    "ActuatorSpec",
    "actuator_table",
    "nb_geometry",
    "nb_valve_flows",
    "nb_chamber_rates",
    "nb_x3_terms",
]

# ---- column layout of the actuator table --------------------------------------------
H_KIND = 0  # 0 rotary, 1 cylinder
H_A1 = 1
H_A2 = 2
H_V10 = 3
H_V20 = 4
H_CLEAK = 5
H_KV = 6
H_CD = 7
H_W = 8  # orifice area gradient omega
H_RHO = 9
H_BETA = 10
H_PS = 11
H_PT = 12
H_UMAX = 13
H_QC = 14  # rotary: q where x_a = 0
H_R1 = 15
H_R2 = 16
H_PHI = 17
H_LRET = 18  # cylinder length at x_a = 0
H_DPLAM = 19
H_PMIN = 20
H_PMAX = 21
H_QMIN = 22  # joint range used for the volume check and the physical-bounds check
H_QMAX = 23
N_H = 24

KIND_ROTARY = 0
KIND_CYLINDER = 1


@dataclass(frozen=True)
class ActuatorSpec:
    """Parameters of one joint actuator and its servo valve (SI units)."""

    kind: str  # "rotary" or "cylinder"
    area_1: float  # A1: m^3/rad (rotary) or m^2 (cylinder head side)
    area_2: float  # A2: m^3/rad or m^2 (rod side)
    dead_volume_1: float  # V10, m^3
    dead_volume_2: float  # V20, m^3
    leakage: float  # C_leak, m^3/(s Pa)
    valve_gain: float  # K_v, m/V
    discharge_coeff: float  # C_d
    area_gradient: float  # omega, m
    oil_density: float  # rho, kg/m^3
    bulk_modulus: float  # beta, Pa
    supply_pressure: float  # P_s, Pa
    tank_pressure: float  # P_t, Pa
    u_max: float  # valve input limit, V
    q_min: float  # joint range, rad
    q_max: float
    q_center: float = 0.0  # rotary: angle at which both chambers hold their dead volume
    r1: float = 0.0  # cylinder pivots, m
    r2: float = 0.0
    phi: float = 0.0  # rad
    dp_laminar: float = 1.0e3  # Pa, width of the linear region of the orifice law
    p_min: float = 0.0  # Pa, cavitation floor
    p_max: float | None = None  # Pa, relief; default 1.5 P_s
    retracted_length: float | None = None  # cylinder length at x_a = 0, m; default |r1 - r2|

    def row(self) -> np.ndarray:
        r = np.zeros(N_H)
        kinds = {"rotary": KIND_ROTARY, "cylinder": KIND_CYLINDER}
        if self.kind not in kinds:
            raise ValueError(f"kind: must be 'rotary' or 'cylinder', got {self.kind!r}")
        r[H_KIND] = kinds[self.kind]
        r[H_A1], r[H_A2] = self.area_1, self.area_2
        r[H_V10], r[H_V20] = self.dead_volume_1, self.dead_volume_2
        r[H_CLEAK], r[H_KV], r[H_CD], r[H_W] = (
            self.leakage, self.valve_gain, self.discharge_coeff, self.area_gradient)
        r[H_RHO], r[H_BETA] = self.oil_density, self.bulk_modulus
        r[H_PS], r[H_PT], r[H_UMAX] = self.supply_pressure, self.tank_pressure, self.u_max
        r[H_QC], r[H_R1], r[H_R2], r[H_PHI] = self.q_center, self.r1, self.r2, self.phi
        r[H_DPLAM], r[H_PMIN] = self.dp_laminar, self.p_min
        r[H_PMAX] = 1.5 * self.supply_pressure if self.p_max is None else self.p_max
        r[H_QMIN], r[H_QMAX] = self.q_min, self.q_max
        if self.kind == "cylinder":
            # x_a = 0 at the given length; by default where the pivots align
            r[H_LRET] = (abs(self.r1 - self.r2) if self.retracted_length is None
                         else self.retracted_length)
        self._check(r)
        return r

    def _check(self, r: np.ndarray) -> None:
        names = {
            "area_1": H_A1, "area_2": H_A2, "dead_volume_1": H_V10, "dead_volume_2": H_V20,
            "valve_gain": H_KV, "discharge_coeff": H_CD, "area_gradient": H_W,
            "oil_density": H_RHO, "bulk_modulus": H_BETA, "supply_pressure": H_PS,
            "u_max": H_UMAX, "dp_laminar": H_DPLAM,
        }
        for name, col in names.items():
            if not (np.isfinite(r[col]) and r[col] > 0):
                raise ValueError(f"{name}: must be a positive finite number, got {r[col]}")
        for name, col in {"leakage": H_CLEAK, "tank_pressure": H_PT, "p_min": H_PMIN,
                          "q_min": H_QMIN, "q_max": H_QMAX, "q_center": H_QC,
                          "r1": H_R1, "r2": H_R2, "phi": H_PHI, "p_max": H_PMAX,
                          "retracted_length": H_LRET}.items():
            if not np.isfinite(r[col]):
                raise ValueError(f"{name}: must be finite, got {r[col]}")
        if r[H_CLEAK] < 0:
            raise ValueError("leakage: must be >= 0")
        if not r[H_PT] < r[H_PS]:
            raise ValueError("tank_pressure: must be below supply_pressure")
        if not r[H_PMIN] <= r[H_PT] < r[H_PS] < r[H_PMAX]:
            raise ValueError("p_max: need p_min <= P_t < P_s < p_max")
        if not r[H_QMIN] < r[H_QMAX]:
            raise ValueError("q_min: must be below q_max")
        if r[H_KIND] == KIND_CYLINDER and not (r[H_R1] > 0 and r[H_R2] > 0):
            raise ValueError("r1: cylinder pivot distances r1 and r2 must be > 0")
        # chamber volumes must stay positive over the whole joint range
        for q in np.linspace(r[H_QMIN], r[H_QMAX], 201):
            xa, _ = _geometry_py(r, q)
            if r[H_V10] + r[H_A1] * xa <= 0:
                raise ValueError(
                    f"dead_volume_1: chamber 1 volume reaches zero at q = {q:.3f} rad "
                    "inside the joint range")
            if r[H_V20] - r[H_A2] * xa <= 0:
                raise ValueError(
                    f"dead_volume_2: chamber 2 volume reaches zero at q = {q:.3f} rad "
                    "inside the joint range")


def actuator_table(specs: list[ActuatorSpec]) -> np.ndarray:
    """Stack actuator rows into the (n, N_H) table the kernel uses."""
    return np.stack([s.row() for s in specs])


def _geometry_py(r, q):
    if r[H_KIND] == KIND_ROTARY:
        return q - r[H_QC], 1.0
    c = np.cos(q + r[H_PHI])
    L = np.sqrt(r[H_R1] ** 2 + r[H_R2] ** 2 - 2 * r[H_R1] * r[H_R2] * c)
    return L - r[H_LRET], r[H_R1] * r[H_R2] * np.sin(q + r[H_PHI]) / max(L, 1e-12)




@jit_inline
def nb_geometry(hyd, i, q):
    """Actuator displacement ``x_a`` and ``dx_a/dq`` (the paper's ``J_a``) of joint i."""
    if hyd[i, H_KIND] == KIND_ROTARY:
        return q - hyd[i, H_QC], 1.0
    r1 = hyd[i, H_R1]
    r2 = hyd[i, H_R2]
    ang = q + hyd[i, H_PHI]
    L = np.sqrt(r1 * r1 + r2 * r2 - 2.0 * r1 * r2 * np.cos(ang))
    if L < 1e-12:
        L = 1e-12
    return L - hyd[i, H_LRET], r1 * r2 * np.sin(ang) / L


@jit_inline
def _signed_root(dp, dp_lam):
    """sign(dp) sqrt(|dp|), linear for |dp| < dp_lam (continuous at dp_lam)."""
    if dp >= dp_lam:
        return np.sqrt(dp)
    if dp <= -dp_lam:
        return -np.sqrt(-dp)
    return dp / np.sqrt(dp_lam)


@jit_inline
def saturate(u, umax):
    if u > umax:
        return umax
    if u < -umax:
        return -umax
    return u


@jit_inline
def nb_valve_flows(hyd, i, u, p1, p2):
    """Flows (7): ``Q1`` into chamber 1 and ``Q2`` out of chamber 2, m^3/s."""
    xv = hyd[i, H_KV] * saturate(u, hyd[i, H_UMAX])
    k = hyd[i, H_CD] * hyd[i, H_W] * np.sqrt(2.0 / hyd[i, H_RHO]) * xv
    lam = hyd[i, H_DPLAM]
    ps = hyd[i, H_PS]
    pt = hyd[i, H_PT]
    if xv > 0.0:
        return k * _signed_root(ps - p1, lam), k * _signed_root(p2 - pt, lam)
    return k * _signed_root(p1 - pt, lam), k * _signed_root(ps - p2, lam)


@jit_inline
def nb_chamber_rates(hyd, i, q, qd, u, p1, p2):
    """Chamber pressure rates (6) with the cavitation/relief limits; returns (P1', P2')."""
    xa, dxdq = nb_geometry(hyd, i, q)
    v1 = hyd[i, H_V10] + hyd[i, H_A1] * xa
    v2 = hyd[i, H_V20] - hyd[i, H_A2] * xa
    q1, q2 = nb_valve_flows(hyd, i, u, p1, p2)
    leak = hyd[i, H_CLEAK] * (p1 - p2)
    beta = hyd[i, H_BETA]
    r1 = beta / v1 * (q1 - hyd[i, H_A1] * dxdq * qd - leak)
    r2 = beta / v2 * (-q2 + hyd[i, H_A2] * dxdq * qd + leak)
    pmin = hyd[i, H_PMIN]
    pmax = hyd[i, H_PMAX]
    if (p1 <= pmin and r1 < 0.0) or (p1 >= pmax and r1 > 0.0):
        r1 = 0.0
    if (p2 <= pmin and r2 < 0.0) or (p2 >= pmax and r2 > 0.0):
        r2 = 0.0
    return r1, r2


@jit_inline
def nb_torque(hyd, i, q, p1, p2):
    """Joint torque (5): ``dx_a/dq (A1 P1 - A2 P2)``, N m."""
    _, dxdq = nb_geometry(hyd, i, q)
    return dxdq * (hyd[i, H_A1] * p1 - hyd[i, H_A2] * p2)


@jit
def nb_x3_terms(hyd, i, q, qd, p1, p2, direction):
    """Terms of ``x3' = f + g u - x_l`` (10) for joint i; returns (f, g, x_l, psi).

    ``g`` depends on the spool direction: it is evaluated for ``sign(u) = direction``
    (the controller passes the sign of the numerator of (31), which is the sign of u).
    """
    xa, dxdq = nb_geometry(hyd, i, q)
    a1 = hyd[i, H_A1]
    a2 = hyd[i, H_A2]
    beta = hyd[i, H_BETA]
    psi1 = beta * a1 / (hyd[i, H_V10] + a1 * xa)
    psi2 = beta * a2 / (hyd[i, H_V20] - a2 * xa)
    f = -(a1 * psi1 + a2 * psi2) * dxdq * qd
    k = hyd[i, H_CD] * hyd[i, H_W] * np.sqrt(2.0 / hyd[i, H_RHO]) * hyd[i, H_KV]
    lam = hyd[i, H_DPLAM]
    ps = hyd[i, H_PS]
    pt = hyd[i, H_PT]
    if direction >= 0.0:
        g = k * (psi1 * _signed_root(ps - p1, lam) + psi2 * _signed_root(p2 - pt, lam))
    else:
        g = k * (psi1 * _signed_root(p1 - pt, lam) + psi2 * _signed_root(ps - p2, lam))
    psi = psi1 + psi2
    xl = psi * hyd[i, H_CLEAK] * (p1 - p2)
    return f, g, xl, psi


@jit
def nb_valve_x3_rate(hyd, i, q, u, p1, p2):
    """The valve part ``g u = psi1 Q1 + psi2 Q2`` of ``x3'`` (10), with the actual flows (7)."""
    xa, _ = nb_geometry(hyd, i, q)
    a1 = hyd[i, H_A1]
    a2 = hyd[i, H_A2]
    psi1 = hyd[i, H_BETA] * a1 / (hyd[i, H_V10] + a1 * xa)
    psi2 = hyd[i, H_BETA] * a2 / (hyd[i, H_V20] - a2 * xa)
    q1, q2 = nb_valve_flows(hyd, i, u, p1, p2)
    return psi1 * q1 + psi2 * q2

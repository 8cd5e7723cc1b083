"""Flat layouts of the engine: one float64 parameter array ``p`` and one work array ``w``.

Compiled code takes only ``(p, w, ...)`` float64 arrays (no named tuples: reading an array out
of a tuple costs a reference-count pair, measured at ~75 % of the old kernel's step). Every
position in ``p`` and ``w`` has a name here; compiled code reads ``p[int(p[P_LINK]) + i *
L_WIDTH + L_MASS]``-style expressions, never bare numbers.

``p`` (parameters, read-only in compiled code)::

    p[0:P_HEADER]      header: sizes (n, N) and the offsets of every block below, stored as
                       exact integers in float64 (``int(p[P_LINK])`` is where the links start)
    p[P_LINK]   ...    N rows x L_WIDTH: one row per link, columns `hydroftc.model.arm.L_*`
                       (DH a m, alpha rad, d m, theta offset rad, cos/sin alpha, mass kg,
                       COM (3) m in link frame, inertia (9, row-major) kg m^2 about the COM
                       in link frame, locked angle rad, joint damping N m s/rad)
    p[P_ACTIVE] ...    N: index of link i's joint in q, or -1 when locked
    p[P_DAMP]   ...    n: viscous friction of the active joints, N m s/rad (eq. (4), D qd)
    p[P_HYD]    ...    n rows x N_H: actuator table, columns `hydroftc.model.hydraulics.H_*`
    p[P_ORIFICE] ...   n: orifice factor ``C_d w sqrt(2 / rho)`` of each valve (7), derived
                       from the table's columns here (a sqrt and a division fewer per use)
    p[P_WALL]   ...    E_N: wall, entries `hydroftc.model.environment.E_*`
    p[P_BASE]   ...    12: base orientation (row-major 3x3) and origin, m
    p[P_GRAV]   ...    3: gravity in the base frame, m/s^2

``w`` (work: buffers, inputs written by the caller, outputs; block offsets are in ``p``)::

    p[W_FRAME]  (N+1) x W_WIDTH  frames and link quantities, columns `hydroftc.model.arm.W_*`
    p[W_M]      n x n     joint-space inertia M(q), row-major
    p[W_LDL]    n x n     LDL^T factor of M: unit-lower L below the diagonal, D on it
    p[W_J]      3 x n     end-effector position Jacobian, row-major
    p[W_H]      n         bias h = C qd + G
    p[W_RHS]    n         right-hand side of the acceleration solve
    p[W_QDD]    n         joint accelerations
    p[W_X], p[W_V], p[W_F]   3 each: end-effector position m, velocity m/s, wall force N
    p[W_TAU]    n         actuator torque (5), N m
    p[W_TAU_DIST] n       disturbance torque (the paper's Delta), N m; an INPUT set by the caller
    p[W_K1..W_K4] 4n each RK4 stage derivatives
    p[W_XS]     4n        RK4 stage state
    p[W_Q], p[W_QD]  n each   copies of the state's q, qd
    p[W_TMP]    4 x n     scratch vectors (row r at ``int(p[W_TMP]) + r * n``)
    p[W_FLAG]   1         set to 1.0 when M was not positive definite (never cleared here)
    p[W_TRIG]   2 x N     cos, sin of each link's DH angle theta_i (`physics.joint_trig`)
    p[W_TRIG0]  2 x N     the same at the start of an RK4 step (`physics.joint_trig_near`)

Structure vs values. `pack_params` snaps cos/sin of alpha and the base rotation entries that
lie within 1e-15 of 0 or +-1 to those exact values (``cos(pi/2)`` is 6.1e-17 in floating
point); this changes results by O(1e-16) relative. The code generator treats as STRUCTURE
(baked into a specialised module) only: the header and the offsets, which joints are active,
the actuator kinds, whether the wall is on, and which of the geometric entries are
exactly 0 (DH a, d, theta offset, locked angle, actuator q_center and phi, base origin,
gravity) or exactly 0/+-1 (cos/sin alpha, base rotation). Everything else (masses, COMs,
inertias, damping, every hydraulic and wall value, non-zero geometry) stays a run-time read
of ``p``, so sweeps over those values reuse one compiled module; see `structure_entries`.
"""

from __future__ import annotations

import numpy as np

from ..model.arm import L_A, L_CA, L_D, L_OFF, L_QLOCK, L_SA, L_WIDTH, W_WIDTH, SerialArm
from ..model.arm import joint_damping as _joint_damping
from ..model.environment import E_N, E_ON
from ..model.hydraulics import H_CD, H_KIND, H_PHI, H_QC, H_RHO, H_W, N_H

__all__ = [
    "P_N", "P_NLINK", "P_LINK", "P_ACTIVE", "P_DAMP", "P_HYD", "P_WALL", "P_BASE", "P_GRAV",
    "P_SIZE", "P_ORIFICE", "W_FRAME", "W_M", "W_LDL", "W_J", "W_H", "W_RHS", "W_QDD", "W_X",
    "W_V", "W_F", "W_TAU", "W_TAU_DIST", "W_K1", "W_K2", "W_K3", "W_K4", "W_XS", "W_Q",
    "W_QD", "W_TMP", "W_FLAG", "W_TRIG", "W_TRIG0", "W_SIZE", "P_HEADER", "WORK_BLOCKS",
    "pack_params", "make_work", "work_block", "work_views", "structure_entries",
    "structure_key",
]

# ---- header of p: each entry holds a size or an offset (an exact integer) ------------------
P_N = 0  # number of active joints n
P_NLINK = 1  # number of links N (leading locked links are folded into the base)
P_LINK = 2  # offset of the link rows
P_ACTIVE = 3
P_DAMP = 4
P_HYD = 5
P_WALL = 6
P_BASE = 7
P_GRAV = 8
P_SIZE = 9  # len(p)
# offsets of the blocks of w
W_FRAME = 10
W_M = 11
W_LDL = 12
W_J = 13
W_H = 14
W_RHS = 15
W_QDD = 16
W_X = 17
W_V = 18
W_F = 19
W_TAU = 20
W_TAU_DIST = 21
W_K1 = 22
W_K2 = 23
W_K3 = 24
W_K4 = 25
W_XS = 26
W_Q = 27
W_QD = 28
W_TMP = 29
W_FLAG = 30
W_TRIG = 31
W_TRIG0 = 32
W_SIZE = 33  # len(w)
P_ORIFICE = 34
P_HEADER = 35

# (header entry, size as a function of n and N), in storage order
WORK_BLOCKS: dict[str, tuple[int, object]] = {
    "FRAME": (W_FRAME, lambda n, N: (N + 1) * W_WIDTH),
    "M": (W_M, lambda n, N: n * n),
    "LDL": (W_LDL, lambda n, N: n * n),
    "J": (W_J, lambda n, N: 3 * n),
    "H": (W_H, lambda n, N: n),
    "RHS": (W_RHS, lambda n, N: n),
    "QDD": (W_QDD, lambda n, N: n),
    "X": (W_X, lambda n, N: 3),
    "V": (W_V, lambda n, N: 3),
    "F": (W_F, lambda n, N: 3),
    "TAU": (W_TAU, lambda n, N: n),
    "TAU_DIST": (W_TAU_DIST, lambda n, N: n),
    "K1": (W_K1, lambda n, N: 4 * n),
    "K2": (W_K2, lambda n, N: 4 * n),
    "K3": (W_K3, lambda n, N: 4 * n),
    "K4": (W_K4, lambda n, N: 4 * n),
    "XS": (W_XS, lambda n, N: 4 * n),
    "Q": (W_Q, lambda n, N: n),
    "QD": (W_QD, lambda n, N: n),
    "TMP": (W_TMP, lambda n, N: 4 * n),
    "FLAG": (W_FLAG, lambda n, N: 1),
    "TRIG": (W_TRIG, lambda n, N: 2 * N),
    "TRIG0": (W_TRIG0, lambda n, N: 2 * N),
}

_SNAP = 1e-15


def _snap_unit(v: np.ndarray) -> np.ndarray:
    """Entries within 1e-15 of 0, 1 or -1 set to exactly that value."""
    out = np.array(v, dtype=float)
    for target in (0.0, 1.0, -1.0):
        out[np.abs(out - target) < _SNAP] = target
    return out


def _orifice_factors(hyd: np.ndarray) -> np.ndarray:
    """``C_d w sqrt(2 / rho)`` (n,) of the actuator table's valves, the order of operations of
    the compiled code that read the three columns before (the same bits); nan for a table
    without hydraulics (rho = 0: `hydroftc.engine.offline`), as that code computed."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return hyd[:, H_CD] * hyd[:, H_W] * np.sqrt(2.0 / hyd[:, H_RHO])


def pack_params(arm: SerialArm, actuators: np.ndarray, wall: np.ndarray) -> np.ndarray:
    """The flat parameter array ``p`` of an arm, its actuator table and its wall.

    arm: `hydroftc.model.arm.SerialArm` (N links, n active joints); actuators: (n, N_H) from
    `hydroftc.model.hydraulics.actuator_table`; wall: (E_N,) from
    `hydroftc.model.environment.Wall.array`. Returns a new float64 array; the layout is in
    the module docstring.
    """
    data = arm.data
    link = np.array(data.link, dtype=float)
    N = link.shape[0]
    n = int(np.sum(data.active >= 0))
    hyd = np.asarray(actuators, dtype=float)
    if hyd.shape != (n, N_H):
        raise ValueError(f"actuators: expected shape {(n, N_H)}, got {hyd.shape}")
    env = np.asarray(wall, dtype=float)
    if env.shape != (E_N,):
        raise ValueError(f"wall: expected shape {(E_N,)}, got {env.shape}")
    link[:, L_CA] = _snap_unit(link[:, L_CA])
    link[:, L_SA] = _snap_unit(link[:, L_SA])
    base = np.array(data.base, dtype=float)
    base[:9] = _snap_unit(base[:9])
    base[9:] = np.where(np.abs(base[9:]) < _SNAP, 0.0, base[9:])
    blocks = [
        (P_LINK, link.ravel()),
        (P_ACTIVE, np.asarray(data.active, dtype=float)),
        (P_DAMP, _joint_damping(data)),
        (P_HYD, hyd.ravel()),
        (P_ORIFICE, _orifice_factors(hyd)),
        (P_WALL, env),
        (P_BASE, base),
        (P_GRAV, np.asarray(data.gravity, dtype=float)),
    ]
    size = P_HEADER + sum(b.size for _, b in blocks)
    p = np.zeros(size)
    p[P_N] = n
    p[P_NLINK] = N
    off = P_HEADER
    for idx, block in blocks:
        p[idx] = off
        p[off:off + block.size] = block
        off += block.size
    p[P_SIZE] = size
    woff = 0
    for idx, size_of in WORK_BLOCKS.values():
        p[idx] = woff
        woff += size_of(n, N)
    p[W_SIZE] = woff
    return p


def make_work(p: np.ndarray) -> np.ndarray:
    """A zeroed work array ``w`` for the parameters ``p`` (its size depends on n and N)."""
    return np.zeros(int(p[W_SIZE]))


def work_block(p: np.ndarray, name: str) -> slice:
    """Slice of ``w`` holding block ``name`` (a key of `WORK_BLOCKS`)."""
    idx, size_of = WORK_BLOCKS[name]
    start = int(p[idx])
    return slice(start, start + size_of(int(p[P_N]), int(p[P_NLINK])))


def work_views(p: np.ndarray, w: np.ndarray) -> dict[str, np.ndarray]:
    """Named views of ``w``: 'M', 'LDL' (n, n), 'J' (3, n), 'FRAME' (N+1, W_WIDTH), others 1-D."""
    n = int(p[P_N])
    out = {name: w[work_block(p, name)] for name in WORK_BLOCKS}
    out["M"] = out["M"].reshape(n, n)
    out["LDL"] = out["LDL"].reshape(n, n)
    out["J"] = out["J"].reshape(3, n)
    out["FRAME"] = out["FRAME"].reshape(-1, W_WIDTH)
    return out


def structure_entries(p: np.ndarray) -> dict[int, float]:
    """The entries of ``p`` that a generated module bakes in, ``{index: value}``.

    Header and active-joint block: all. Actuator kind and wall on/off: all. DH a, d, theta
    offset, locked angle, actuator q_center and phi, base origin, gravity: only where exactly
    0. cos/sin alpha and base rotation: only where exactly 0, 1 or -1. Any other entry is read
    from ``p`` at run time by the generated code.
    """
    n = int(p[P_N])
    N = int(p[P_NLINK])
    baked: dict[int, float] = {i: float(p[i]) for i in range(P_HEADER)}
    oa = int(p[P_ACTIVE])
    for i in range(N):
        baked[oa + i] = float(p[oa + i])
    ol = int(p[P_LINK])
    for i in range(N):
        row = ol + i * L_WIDTH
        for c in (L_A, L_D, L_OFF, L_QLOCK):
            if p[row + c] == 0.0:
                baked[row + c] = 0.0
        for c in (L_CA, L_SA):
            if p[row + c] in (0.0, 1.0, -1.0):
                baked[row + c] = float(p[row + c])
    oh = int(p[P_HYD])
    for j in range(n):
        row = oh + j * N_H
        baked[row + H_KIND] = float(p[row + H_KIND])
        for c in (H_QC, H_PHI):
            if p[row + c] == 0.0:
                baked[row + c] = 0.0
    baked[int(p[P_WALL]) + E_ON] = float(p[int(p[P_WALL]) + E_ON])
    ob = int(p[P_BASE])
    for r in range(9):
        if p[ob + r] in (0.0, 1.0, -1.0):
            baked[ob + r] = float(p[ob + r])
    for r in range(9, 12):
        if p[ob + r] == 0.0:
            baked[ob + r] = 0.0
    og = int(p[P_GRAV])
    for r in range(3):
        if p[og + r] == 0.0:
            baked[og + r] = 0.0
    # -0.0 and 0.0 are the same structure
    return {k: (0.0 if v == 0.0 else v) for k, v in baked.items()}


def structure_key(p: np.ndarray) -> tuple[tuple[int, float], ...]:
    """Hashable form of `structure_entries`: equal keys give the same generated module."""
    return tuple(sorted(structure_entries(p).items()))

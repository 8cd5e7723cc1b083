"""The saved signals: names, shapes, units. The kernel writes rows of a (n_save, width)
array using the offsets this module computes; the runner turns them into a Dataset.

Each entry: (name, kind, units, long name); kind is "joint" (n,), "axis" (3,) or "scalar".
"""

from __future__ import annotations

import numpy as np

SIGNALS: list[tuple[str, str, str, str]] = [
    ("q", "joint", "rad", "real joint angle"),
    ("q_measured", "joint", "rad", "measured joint angle (encoder reading)"),
    ("q_est", "joint", "rad", "estimated real joint angle"),
    ("q_measured_est", "joint", "rad", "estimated measured joint angle"),
    ("q_desired", "joint", "rad", "desired joint angle (inner-loop reference)"),
    ("qd", "joint", "rad/s", "real joint velocity"),
    ("qd_est", "joint", "rad/s", "estimated joint velocity"),
    ("qd_measured", "joint", "rad/s", "Levant derivative of the encoder reading"),
    ("fault_encoder", "joint", "rad", "true encoder fault"),
    ("fault_encoder_est", "joint", "rad", "estimated encoder fault"),
    ("fault_detected", "joint", "1", "encoder fault flag of the detector"),
    ("p1", "joint", "Pa", "chamber 1 pressure"),
    ("p2", "joint", "Pa", "chamber 2 pressure"),
    ("p1_measured", "joint", "Pa", "chamber 1 pressure-sensor reading"),
    ("p2_measured", "joint", "Pa", "chamber 2 pressure-sensor reading"),
    ("u", "joint", "V", "valve input"),
    ("x3", "joint", "N m", "actuator torque state A1 P1 - A2 P2"),
    ("x3d", "joint", "N m", "virtual torque command (30)"),
    ("s1", "joint", "rad/s", "sliding variable s1 (27)"),
    ("s2", "joint", "N m", "torque error s2"),
    ("delta_hat", "joint", "N m", "adaptive disturbance estimate (29)"),
    ("leak", "joint", "N m/s", "true leakage term x_l"),
    ("leak_est", "joint", "N m/s", "estimated leakage term"),
    ("force", "axis", "N", "real contact force on the end effector"),
    ("force_measured", "axis", "N", "measured contact force"),
    ("force_measured_est", "axis", "N", "estimated measured contact force"),
    ("force_est", "axis", "N", "estimated real contact force"),
    ("force_desired", "axis", "N", "desired contact force"),
    ("fault_force", "axis", "N", "true force-sensor fault"),
    ("fault_force_est", "axis", "N", "estimated force-sensor fault"),
    ("force_fault_detected", "scalar", "1", "force-sensor fault flag of the detector"),
    ("ee_position", "axis", "m", "end-effector position"),
    ("ee_desired", "axis", "m", "desired end-effector position X_d"),
    ("ee_reference", "axis", "m", "impedance reference X_ref"),
]

# index of each signal in the offset array the kernel receives
IDX = {name: k for k, (name, *_rest) in enumerate(SIGNALS)}
(S_Q, S_QM, S_QE, S_QME, S_QDES, S_QD, S_QDE, S_QDM, S_F1, S_F1E, S_DET, S_P1, S_P2,
 S_P1M, S_P2M, S_U,
 S_X3, S_X3D, S_S1, S_S2, S_DH, S_LEAK, S_LEAKE, S_F, S_FM, S_FME, S_FE, S_FD, S_F2, S_F2E,
 S_FDET, S_X, S_XD, S_XREF) = range(len(SIGNALS))


def _size(kind: str, n: int) -> int:
    return {"joint": n, "axis": 3, "scalar": 1}[kind]


def offsets(n: int) -> tuple[np.ndarray, int]:
    """Start column of every signal and the row width, for n joints."""
    off = np.zeros(len(SIGNALS), dtype=np.int64)
    c = 0
    for k, (_, kind, _, _) in enumerate(SIGNALS):
        off[k] = c
        c += _size(kind, n)
    return off, c

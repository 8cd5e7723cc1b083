"""Sensor fault profiles and sensor models, eqs. (9), (40), (44).

Encoders read ``y = q + f_ss1 + noise``, the force sensor ``F_m = F_ext + f_ss2 + noise``,
pressure sensors are fault-free (Assumption 3) with optional noise.

Each fault is one row of a table (columns ``F_*``); the faults on one channel add up.
Profiles (``t' = t - onset``, zero before the onset and after ``end``):

* step: ``magnitude``
* ramp: ``magnitude * min(1, t' / duration)``
* sinusoid: ``magnitude * sin(2 pi frequency t')``
* drift: ``rate * t'`` (linear in time, unbounded)
* intermittent: ``magnitude`` while ``t' mod period < duty * period``

Gates: ``always``; ``force_desired`` (the paper's (44): faulty only while the desired force
is non-zero, the sensor reads its calibrated zero otherwise); ``contact`` (only while the end
effector touches the wall). After the gate a rate limiter with ``ramp_time`` (time to
reach ``|magnitude|``) makes the fault change continuously, as the paper requires for (44).
"""

from __future__ import annotations

import numpy as np

from ._jit import jit

__all__ = ["FAULT_KINDS", "GATES", "SENSORS", "fault_row", "nb_fault_values"]

SENSORS = {"encoder": 0, "force": 1}
FAULT_KINDS = {"step": 0, "ramp": 1, "sinusoid": 2, "drift": 3, "intermittent": 4}
GATES = {"always": 0, "force_desired": 1, "contact": 2}

(F_SENSOR, F_CHANNEL, F_KIND, F_GATE, F_ONSET, F_MAG, F_P1, F_P2, F_RAMP, F_END) = range(10)
N_F = 10


def fault_row(sensor: str, channel: int, kind: str, onset: float, magnitude: float = 0.0, *,
              duration: float = 0.0, frequency: float = 0.0, rate: float = 0.0,
              period: float = 0.0, duty: float = 0.5, gate: str = "always",
              ramp_time: float = 0.0, end: float = np.inf) -> np.ndarray:
    """One row of the fault table (SI units: rad for encoders, N for the force sensor)."""
    r = np.zeros(N_F)
    r[F_SENSOR] = SENSORS[sensor]
    r[F_CHANNEL] = channel
    r[F_KIND] = FAULT_KINDS[kind]
    r[F_GATE] = GATES[gate]
    r[F_ONSET] = onset
    r[F_MAG] = rate if kind == "drift" else magnitude
    if kind == "ramp":
        r[F_P1] = duration
    elif kind == "sinusoid":
        r[F_P1] = frequency
    elif kind == "intermittent":
        r[F_P1], r[F_P2] = period, duty
    r[F_RAMP] = ramp_time
    r[F_END] = end
    return r


@jit
def _profile(row, t):
    tp = t - row[F_ONSET]
    if tp < 0.0 or t >= row[F_END]:
        return 0.0
    kind = int(row[F_KIND])
    mag = row[F_MAG]
    if kind == 0:
        return mag
    if kind == 1:
        return mag * min(1.0, tp / row[F_P1]) if row[F_P1] > 0.0 else mag
    if kind == 2:
        return mag * np.sin(2.0 * np.pi * row[F_P1] * tp)
    if kind == 3:
        return mag * tp
    period = row[F_P1]
    return mag if (tp % period) < row[F_P2] * period else 0.0


@jit
def nb_fault_values(faults, state, t, dt, force_desired_on, in_contact, enc, force):
    """Add every fault's current value to `enc` (n,) and `force` (3,) (zeroed here).

    `state` (n_faults,) holds the rate limiters' outputs and is advanced by `dt`.
    """
    for j in range(enc.shape[0]):
        enc[j] = 0.0
    for j in range(3):
        force[j] = 0.0
    for k in range(faults.shape[0]):
        row = faults[k]
        v = _profile(row, t)
        gate = int(row[F_GATE])
        if (gate == 1 and not force_desired_on) or (gate == 2 and not in_contact):
            v = 0.0
        if row[F_RAMP] > 0.0:
            step = abs(row[F_MAG]) / row[F_RAMP] * dt
            d = v - state[k]
            if d > step:
                d = step
            elif d < -step:
                d = -step
            state[k] += d
            v = state[k]
        ch = int(row[F_CHANNEL])
        if row[F_SENSOR] == 0:
            enc[ch] += v
        else:
            force[ch] += v

"""Sensor fault profiles and sensor models, eqs. (9), (40), (44).

Encoders read ``y = q + f_ss1 + noise``, the force sensor ``F_m = F_ext + f_ss2 + noise``
and the chamber pressure sensors ``P_m = P + f_p + noise``. The paper assumes fault-free
pressure sensors (Assumption 3); hydroftc gives them the same fault kinds so that the
assumption can be tested. Pressure channels are ordered as the plant state:
``[P1 of joints 0..n-1, P2 of joints 0..n-1]`` (`pressure_channel`).

Noise is counter-based (`nb_normal`): sample ``k`` of stream ``s`` is a pure function of
``(seed, s, k)``, so the sequence does not depend on how a run is split into chunks or on
its horizon, and every sensor channel has its own stream (keys from numpy's
``SeedSequence.spawn``, `noise_keys`). The generator is SplitMix64 (Steele, Lea and
Flood 2014) evaluated at position ``k`` (it is a counter-based generator: state
``key + (k + 1) * gamma``, output a 64-bit mixer), with a Box-Muller transform.

Each fault is one row of a table (columns ``F_*``); the faults on one channel add up.
Profiles (``t' = t - onset``, zero before the onset and after ``end``):

* step: ``magnitude``
* ramp: ``magnitude * min(1, t' / duration)``
* sinusoid: ``magnitude * sin(2 pi frequency t')``
* drift: ``rate * t'`` (linear in time, unbounded)
* intermittent: ``magnitude`` while ``t' mod period < duty * period``

Kinds that depend on the reading (`nb_reading_fault`, applied by the sensor stage after the
additive profiles above, from the onset to ``end``; gate ``always``, no rate limit):

* gain: ``magnitude * true value`` (the reading is ``true * (1 + magnitude)``)
* noise: ``magnitude * w_k``, extra white noise from the fault row's own counter-based
  stream (the keys after the sensor channels' keys, `noise_keys`)
* stuck: the reading freezes at its value at the onset; the fault is
  ``held - true - regular noise`` (reading minus true value minus the channel's noise)

Gates: ``always``; ``force_desired`` (the paper's (44): faulty only while the desired force
is non-zero, the sensor reads its calibrated zero otherwise); ``contact`` (only while the end
effector touches the wall). After the gate a rate limiter with ``ramp_time`` (time to
reach ``|magnitude|``) makes the fault change continuously, as the paper requires for (44).
"""

from __future__ import annotations

import numpy as np

from ._jit import jit

__all__ = ["FAULT_KINDS", "FAULT_STATE_COLS", "GATES", "SENSORS", "fault_row",
           "nb_fault_values", "nb_normal", "nb_reading_fault", "noise_keys", "pressure_channel"]

SENSORS = {"encoder": 0, "force": 1, "pressure": 2}
# the reading-dependent kinds (stuck, gain, noise) come last: compiled code and
# reading_fault_channels test ``kind >= K_STUCK`` (a new additive kind goes before them)
FAULT_KINDS = {"step": 0, "ramp": 1, "sinusoid": 2, "drift": 3, "intermittent": 4,
               "stuck": 5, "gain": 6, "noise": 7}
# the codes by name, for compiled code (the fault table's F_SENSOR, F_KIND and F_GATE)
SENSOR_ENCODER, SENSOR_FORCE, SENSOR_PRESSURE = (SENSORS[s] for s in ("encoder", "force",
                                                                       "pressure"))
K_STEP, K_RAMP, K_SINUSOID, K_DRIFT, K_INTERMITTENT, K_STUCK, K_GAIN, K_NOISE = (
    FAULT_KINDS[k] for k in ("step", "ramp", "sinusoid", "drift", "intermittent", "stuck",
                             "gain", "noise"))
#: Columns of the fault state per row (``fault_state`` has ``FAULT_STATE_COLS * n_faults``
#: entries): rate limiter output, stuck-at "captured" flag, stuck-at held reading.
FAULT_STATE_COLS = 3
GATES = {"always": 0, "force_desired": 1, "contact": 2}
GATE_FORCE_DESIRED, GATE_CONTACT = GATES["force_desired"], GATES["contact"]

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


def pressure_channel(joint: int, chamber: int, n: int) -> int:
    """Index of the pressure sensor of ``chamber`` (1 or 2) of ``joint`` among the 2n."""
    if chamber not in (1, 2):
        raise ValueError(f"chamber: must be 1 or 2, got {chamber!r}")
    return (chamber - 1) * n + joint


#: Relative tolerance (in steps) with which a sample time counts as reaching an event time:
#: ``k * dt`` is computed in floating point, and an onset at 10 s must not slip by a step
#: because ``1e6 * 1e-5`` rounds below 10.
EVENT_TOL = 1e-9


@jit
def _profile(row, t):
    tp = t - row[F_ONSET]
    if tp < -EVENT_TOL * (1.0 + abs(row[F_ONSET])) or t >= row[F_END]:
        return 0.0
    if tp < 0.0:
        tp = 0.0
        return 0.0
    kind = int(row[F_KIND])
    mag = row[F_MAG]
    if kind >= K_STUCK:  # reading-dependent kinds: nb_reading_fault
        return 0.0
    if kind == K_STEP:
        return mag
    if kind == K_RAMP:
        return mag * min(1.0, tp / row[F_P1]) if row[F_P1] > 0.0 else mag
    if kind == K_SINUSOID:
        return mag * np.sin(2.0 * np.pi * row[F_P1] * tp)
    if kind == K_DRIFT:
        return mag * tp
    period = row[F_P1]  # K_INTERMITTENT
    return mag if (tp % period) < row[F_P2] * period else 0.0


@jit
def nb_fault_values(faults, state, t, dt, force_desired_on, in_contact, enc, force, pres):
    """Add every fault's current value to `enc` (n,), `force` (3,), `pres` (2n,) (zeroed here).

    `state` (n_faults,) holds the rate limiters' outputs and is advanced by `dt`.
    """
    n = enc.shape[0]
    # One loop for both: LLVM turns a loop that only zeroes one array into a call of
    # memset, and every float live in the caller is spilled around a call.
    for j in range(n):
        enc[j] = 0.0
        pres[j] = 0.0
        pres[n + j] = 0.0
    for j in range(3):
        force[j] = 0.0
    for k in range(faults.shape[0]):
        row = faults[k]
        v = _profile(row, t)
        gate = int(row[F_GATE])
        if (gate == GATE_FORCE_DESIRED and not force_desired_on) \
                or (gate == GATE_CONTACT and not in_contact):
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
        if row[F_SENSOR] == SENSOR_ENCODER:
            enc[ch] += v
        elif row[F_SENSOR] == SENSOR_FORCE:
            force[ch] += v
        else:
            pres[ch] += v


@jit
def _active(row, t):
    tp = t - row[F_ONSET]
    return not (tp < -EVENT_TOL * (1.0 + abs(row[F_ONSET])) or t >= row[F_END])


@jit
def nb_reading_fault(faults, state, keys, t, k, sensor, ch, truth, f, noise):
    """Fault value of channel `ch` of `sensor` (`SENSORS` code) after the reading-dependent
    kinds.

    `f` is the channel's additive fault (`nb_fault_values`), `truth` its true value and
    `noise` its regular noise sample at control sample `k`; the reading is then
    ``truth + result + noise``. Gain and extra noise add first, then a stuck-at fault
    freezes the reading at its value at the first active sample (held in `state`,
    ``FAULT_STATE_COLS * n_faults``). `keys` (n_faults,) uint64: the rows' noise streams.
    """
    nf = faults.shape[0]
    for r in range(nf):
        row = faults[r]
        if int(row[F_SENSOR]) != sensor or int(row[F_CHANNEL]) != ch:
            continue
        kind = int(row[F_KIND])
        if kind < K_STUCK or not _active(row, t):
            continue
        if kind == K_GAIN:
            f += row[F_MAG] * truth
        elif kind == K_NOISE:
            f += row[F_MAG] * nb_normal(keys[r], k)
    for r in range(nf):
        row = faults[r]
        if int(row[F_SENSOR]) != sensor or int(row[F_CHANNEL]) != ch \
                or int(row[F_KIND]) != K_STUCK or not _active(row, t):
            continue
        if state[nf + r] == 0.0:
            state[2 * nf + r] = truth + f + noise
            state[nf + r] = 1.0
        f = state[2 * nf + r] - truth - noise
    return f


def reading_fault_channels(faults: np.ndarray, n: int) -> np.ndarray:
    """int64 (3n + 3,): 1 for each sensor channel (encoders, P1, P2, force: the noise
    order) that a reading-dependent row (stuck, gain, noise) targets, else 0. The sense
    stage calls `nb_reading_fault` only for those: for any other channel it returns the
    additive fault as given, and the calls were about 14 % of a case-1 step."""
    mask = np.zeros(3 * n + 3, dtype=np.int64)
    first = {SENSOR_ENCODER: 0, SENSOR_PRESSURE: n, SENSOR_FORCE: 3 * n}
    for row in faults:
        if int(row[F_KIND]) >= K_STUCK:
            mask[first[int(row[F_SENSOR])] + int(row[F_CHANNEL])] = 1
    return mask


def noise_keys(seed: int, n_streams: int) -> np.ndarray:
    """One independent 64-bit key per noise stream, spawned from ``SeedSequence(seed)``.

    Child ``i`` does not depend on ``n_streams``, so appending streams (one per fault row of
    kind ``noise`` after the 3n + 3 sensor channels) leaves the sensor channels' noise as it was.
    """
    children = np.random.SeedSequence(seed).spawn(n_streams)
    return np.array([c.generate_state(1, np.uint64)[0] for c in children], dtype=np.uint64)


_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_ONE = np.uint64(1)


@jit
def _uniform(key, counter):
    """Uniform in (0, 1) at position `counter` (uint64) of the stream `key` (uint64)."""
    z = key + (counter + _ONE) * _GAMMA
    z = (z ^ (z >> _S30)) * _MIX1
    z = (z ^ (z >> _S27)) * _MIX2
    z = z ^ (z >> _S31)
    return ((z >> _S11) + 0.5) * (1.0 / 9007199254740992.0)


@jit
def nb_normal(key, k):
    """Standard normal sample number `k` (int >= 0) of the stream `key` (Box-Muller)."""
    c = np.uint64(2) * np.uint64(k)
    u1 = _uniform(key, c)
    u2 = _uniform(key, c + _ONE)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)

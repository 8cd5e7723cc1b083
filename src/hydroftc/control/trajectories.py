"""Reference signals with analytic first and second derivatives: (39), (42), (43) and more.

Every channel is a piecewise function of time stored as a table of segments, one row per
segment ``[t_start, kind, c0, c1, c2, c3, c4, c5]``; a segment holds from its ``t_start``
until the next one (the first segment also holds before its start). With
``tau = t - t_start``:

* kind 0, polynomial: ``sum_k c_k tau^k`` (constants, ramps, the cubic of (42), quintics);
* kind 1, sinusoid: ``c0 + c1 sin(c2 tau + c3)`` (the joint trajectory (39)).

`Channel` builders return such tables; `nb_eval` evaluates value, first and second
derivative inside the kernel without allocation.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .._jit import jit
from .._trig import cos_sin_tab

__all__ = [
    "Channel",
    "constant",
    "cubic_point_to_point",
    "evaluate",
    "nb_eval",
    "nb_eval_times",
    "piecewise_constant",
    "quintic_point_to_point",
    "ramp",
    "reference_channels",
    "sinusoid",
    "stack_channels",
]

SEG_WIDTH = 8
KIND_POLY = 0
KIND_SIN = 1

Channel = np.ndarray  # (n_segments, SEG_WIDTH)


def _seg(t0: float, kind: int, coeffs: Sequence[float]) -> np.ndarray:
    row = np.zeros(SEG_WIDTH)
    row[0], row[1] = t0, kind
    row[2 : 2 + len(coeffs)] = coeffs
    return row


def constant(value: float) -> Channel:
    return _seg(0.0, KIND_POLY, [value])[None, :]


def ramp(start: float, rate: float, t_start: float = 0.0, t_end: float | None = None) -> Channel:
    """``start`` until ``t_start``, then slope ``rate``; held after ``t_end``."""
    segs = [_seg(0.0, KIND_POLY, [start]), _seg(t_start, KIND_POLY, [start, rate])]
    if t_end is not None:
        segs.append(_seg(t_end, KIND_POLY, [start + rate * (t_end - t_start)]))
    return np.stack(segs)


def sinusoid(offset: float, amplitude: float, omega: float, phase: float = 0.0) -> Channel:
    """``offset + amplitude sin(omega t + phase)``, eq. (39)."""
    return _seg(0.0, KIND_SIN, [offset, amplitude, omega, phase])[None, :]


def cubic_point_to_point(x0: float, xf: float, tf: float, t0: float = 0.0) -> Channel:
    """The cubic of (42): ``x0 + 3 (xf-x0) tau^2/tf^2 - 2 (xf-x0) tau^3/tf^3``, then hold."""
    if tf <= 0:
        raise ValueError("tf: must be > 0")
    dx = xf - x0
    return np.stack([_seg(min(t0, 0.0), KIND_POLY, [x0]),
                     _seg(t0, KIND_POLY, [x0, 0.0, 3 * dx / tf**2, -2 * dx / tf**3]),
                     _seg(t0 + tf, KIND_POLY, [xf])])


def quintic_point_to_point(x0: float, xf: float, tf: float, t0: float = 0.0) -> Channel:
    """Rest-to-rest quintic (zero velocity and acceleration at both ends), then hold."""
    if tf <= 0:
        raise ValueError("tf: must be > 0")
    dx = xf - x0
    return np.stack([_seg(min(t0, 0.0), KIND_POLY, [x0]),
                     _seg(t0, KIND_POLY, [x0, 0, 0, 10 * dx / tf**3, -15 * dx / tf**4,
                                          6 * dx / tf**5]),
                     _seg(t0 + tf, KIND_POLY, [xf])])


def piecewise_constant(times: Sequence[float], values: Sequence[float]) -> Channel:
    """``values[k]`` from ``times[k]`` on (the desired-force schedule (43))."""
    if len(times) != len(values) or len(times) == 0:
        raise ValueError("times: need as many breakpoints as values, at least one")
    if np.any(np.diff(times) <= 0):
        raise ValueError("times: breakpoints must increase")
    return np.stack([_seg(t, KIND_POLY, [v]) for t, v in zip(times, values, strict=True)])


def stack_channels(channels: Sequence[Channel]) -> tuple[np.ndarray, np.ndarray]:
    """Pack channels into a (n_ch, max_seg, SEG_WIDTH) table and segment counts (n_ch,)."""
    m = max(c.shape[0] for c in channels)
    table = np.zeros((len(channels), m, SEG_WIDTH))
    counts = np.zeros(len(channels), dtype=np.int64)
    for i, c in enumerate(channels):
        table[i, : c.shape[0]] = c
        counts[i] = c.shape[0]
    return table, counts


@jit
def nb_eval(table, counts, ch, t):
    """Value, first and second derivative of channel `ch` at time `t`."""
    k = 0
    for s in range(1, counts[ch]):
        if t >= table[ch, s, 0]:
            k = s
    row = table[ch, k]
    tau = t - row[0]
    if row[1] == KIND_SIN:
        arg = row[4] * tau + row[5]
        ca, sa = cos_sin_tab(arg)  # inline, no libm call (hydroftc._trig)
        return (row[2] + row[3] * sa, row[3] * row[4] * ca, -row[3] * row[4] * row[4] * sa)
    v = 0.0
    d1 = 0.0
    d2 = 0.0
    for p in range(5, -1, -1):  # Horner for the polynomial and its derivatives
        c = row[2 + p]
        d2 = d2 * tau + 2.0 * d1
        d1 = d1 * tau + v
        v = v * tau + c
    return v, d1, d2


@jit
def nb_eval_times(table, counts, ch, ts, out):
    """`nb_eval` of channel `ch` at each time of ``ts``: row i of ``out`` (len(ts), 3) gets
    the value and the two derivatives at ``ts[i]``."""
    for i in range(ts.shape[0]):
        out[i, 0], out[i, 1], out[i, 2] = nb_eval(table, counts, ch, ts[i])


def evaluate(channel: Channel, t) -> np.ndarray:
    """Python helper: (len(t), 3) array of value, first and second derivative. One compiled
    call for all the times (a call of `nb_eval` per time cost about 85 us of dispatch each:
    the scenario check's 2001-point grid per channel was 0.35 s of a warm start)."""
    table, counts = stack_channels([channel])
    ts = np.ascontiguousarray(np.atleast_1d(np.asarray(t, dtype=float)))
    out = np.empty((ts.shape[0], 3))
    nb_eval_times(table, counts, 0, ts, out)
    return out


def reference_channels(tr) -> list[np.ndarray]:
    """The channels of a scenario's ``trajectory`` section (`hydroftc.scenario.Trajectory`):
    joint mode one per joint angle (rad); task mode X_d (3, m) then F_d (3, N)."""
    chans = []
    if tr.mode == "joint":
        for j in tr.joint:
            d = np.deg2rad
            if j.kind == "sinusoid":
                chans.append(sinusoid(d(j.offset_deg), d(j.amplitude_deg),
                                      2 * np.pi * j.frequency_hz, d(j.phase_deg)))
            elif j.kind == "constant":
                chans.append(constant(d(j.offset_deg)))
            else:
                f = quintic_point_to_point if j.kind == "quintic" else cubic_point_to_point
                chans.append(f(d(j.offset_deg), d(j.end_deg), j.duration_s, j.start_s))
        return chans
    task = tr.task
    end = task.end_m if task.end_m is not None else task.start_m
    for k in range(3):
        if task.kind == "constant":
            chans.append(constant(task.start_m[k]))
        else:
            f = quintic_point_to_point if task.kind == "quintic" else cubic_point_to_point
            chans.append(f(task.start_m[k], end[k], task.duration_s))
    for k in range(3):
        if "xyz"[k] == tr.force.axis:
            chans.append(piecewise_constant(tr.force.times_s, tr.force.values_N))
        else:
            chans.append(constant(0.0))
    return chans

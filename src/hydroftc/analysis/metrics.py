"""Performance metrics of a simulated scenario: the ``metrics.json`` contract.

:func:`compute_metrics` turns the results Dataset of `hydroftc.simulate` (dims
``variant``, ``time``, ``joint``, ``axis``; angles in rad, forces in N) into the plain-JSON
dictionary that ARCHITECTURE.md fixes, plus extra keys; :func:`summary_table` prints it.

Conventions (where the contract leaves room):

- Windows are closed on the left: ``t >= t0`` (with a tolerance of 1e-6 sample spacings).
- A diverged variant reports no figures: every RMS, maximum error, detection time and
  alarm count is ``None``; it keeps its ``status``, ``diverged_at_s`` and ``message`` (and
  its label, oracle flag and fault onsets). An RMS over the samples before a divergence
  would flatter the variant. Every RMS or maximum of a variant that completed is taken
  over the *finite* samples of its window; a window without finite samples gives ``None``.
- Encoder-fault onsets are found from the signal ``fault_encoder``: the first time
  ``|fault| > 0``, per variant and joint. A variant that diverged before a fault it would
  have seen (its signal stops, and another variant has an onset on that joint later than its
  last finite sample) takes the earliest onset of the other variants.
- The force "normal axis" is the axis with the largest ``|force_desired|`` over all
  variants and times. Force tracking counts samples with ``F_d != 0`` on that axis (the
  same as ``F_d > 0`` in the project's sign convention), excluding ``[t_c, t_c + 0.5 s)``
  after each step change ``t_c`` of ``F_d`` (a jump larger than 1e-3 of ``max |F_d|``, or a
  non-zero ``F_d`` at the first sample).
- The force-fault metrics use the same axis (or, when ``F_d`` is zero throughout, the axis
  with the largest ``|fault_force|``). The estimate error is scored over the whole run,
  also where the true fault is zero (a spurious estimate counts); it is ``None`` for a
  variant whose true force fault is zero throughout.
- Detection (flags ``fault_detected`` per joint, ``force_fault_detected`` for the force
  sensor; raised above 0.5). A *channel* is one joint's encoder, or the force sensor (its
  true fault is zero where every axis of ``fault_force`` is zero). A *rising edge* is a
  raised sample whose predecessor is not raised (a raised first sample counts).
  ``detection time`` = first rising edge at or after the channel's first onset, minus the
  onset: a flag that is still up from a false alarm before the onset is not a detection.
  ``false alarms`` = rising edges at samples where the channel's true fault is zero, over
  the whole run (before the onset and after a fault ended). A *fault episode* is a maximal
  run of samples where the channel's true fault is finite and non-zero; its duration runs
  from its first sample to the first sample after it (or one spacing past the last
  sample). An episode of at least 1 s is a *missed detection* unless the flag rises within
  it, or is up at its start continuously since a rising edge inside an earlier episode of
  the same channel (a detection that stayed latched).
- Oracle: ``oracle`` is read from the Dataset by :func:`variant_oracle` (attribute
  ``variant_oracle``, written by the runner from :func:`hydroftc.scenario.is_oracle`);
  ``False`` where the Dataset does not say.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import xarray as xr

__all__ = ["compute_metrics", "summary_table", "variant_oracle"]

#: Start of the tracking-error window, s (the contract's ``t >= 1 s``).
TRACKING_START_S = 1.0
#: Settling time left out after an encoder-fault onset, s.
FAULT_SETTLE_S = 1.0
#: Settling time left out after a step change of the desired force, s.
FORCE_SETTLE_S = 0.5
#: Relative size of a jump of ``F_d`` (to ``max |F_d|``) that counts as a change.
FORCE_CHANGE_RTOL = 1e-3
#: Value above which the 0/1 ``fault_detected`` flag counts as raised.
FLAG_THRESHOLD = 0.5
#: A fault episode at least this long that is never detected is a missed detection, s.
MISSED_MIN_S = 1.0

_DEG_UNITS = {"deg", "degree", "degrees", "°"}

#: Per-variant keys that a diverged variant reports as ``None``.
_FIGURES = (
    "joint_rmse_deg",
    "joint_rmse_after_fault_deg",
    "joint_rmse_after_own_fault_deg",
    "fault_estimate_rmse_deg",
    "fault_estimate_max_error_after_onset_deg",
    "force_rmse_N",
    "force_fault_estimate_rmse_N",
    "force_fault_estimate_max_error_N",
    "force_fault_estimate_rmse_while_active_N",
    "detection_time_s",
    "false_alarms",
    "missed_detections",
    "force_detection_time_s",
    "force_false_alarms",
    "force_missed_detections",
    "false_alarms_total",
    "missed_detections_total",
    "force_fault_estimate_rmse_after_onset_N",
    "force_fault_estimate_max_error_after_onset_N",
    "isolation_errors",
    "isolated",
)


# ----------------------------------------------------------------------------- helpers


def _json_attr(ds: xr.Dataset, name: str) -> dict[str, Any]:
    """A JSON-string (or dict) Dataset attribute as a dict; ``{}`` when absent or invalid."""
    raw = ds.attrs.get(name)
    if raw is None:
        return {}
    if isinstance(raw, Mapping):
        return dict(raw)
    try:
        val = json.loads(raw)
    except (TypeError, ValueError):
        return {}
    return val if isinstance(val, dict) else {}


def _num(x: Any) -> float | None:
    """A plain float, or ``None`` for NaN, inf or missing."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _rms(err: np.ndarray) -> float | None:
    """Root mean square over the finite samples of ``err``; ``None`` if there are none."""
    e = err[np.isfinite(err)]
    return float(np.sqrt(np.mean(e * e))) if e.size else None


def _maxabs(err: np.ndarray) -> float | None:
    """Max ``|err|`` over the finite samples; ``None`` if there are none."""
    e = err[np.isfinite(err)]
    return float(np.max(np.abs(e))) if e.size else None


def _deg_factor(da: xr.DataArray) -> float:
    """Factor turning ``da`` into degrees: 1 if its ``units`` say degrees, else 180/pi."""
    units = str(da.attrs.get("units", "rad")).strip().lower()
    return 1.0 if units in _DEG_UNITS else 180.0 / math.pi


def _get(ds: xr.Dataset, name: str, variant: str, dims: tuple[str, ...]) -> np.ndarray | None:
    """Values of ``ds[name]`` for one variant, transposed to ``dims``; ``None`` if absent."""
    if name not in ds.data_vars:
        return None
    da = ds[name].sel(variant=variant)
    return np.asarray(da.transpose(*dims).values, dtype=float)


def _first_onset(t: np.ndarray, f: np.ndarray) -> float | None:
    """First time ``|f| > 0`` (NaN ignored), s; ``None`` if never."""
    idx = np.flatnonzero(np.abs(np.nan_to_num(f, nan=0.0)) > 0.0)
    return float(t[idx[0]]) if idx.size else None


def _last_finite_time(t: np.ndarray, f: np.ndarray) -> float | None:
    idx = np.flatnonzero(np.isfinite(f))
    return float(t[idx[-1]]) if idx.size else None


def _encoder_onsets(ds: xr.Dataset, t: np.ndarray) -> dict[str, list[float | None]]:
    """Per variant, per joint: the first encoder-fault onset (s) or ``None`` (see module doc)."""
    variants = [str(v) for v in ds["variant"].values]
    n_j = ds.sizes["joint"]
    if "fault_encoder" not in ds.data_vars:
        return {v: [None] * n_j for v in variants}
    raw = {v: _get(ds, "fault_encoder", v, ("time", "joint")) for v in variants}
    own = {v: [_first_onset(t, raw[v][:, j]) for j in range(n_j)] for v in variants}
    out: dict[str, list[float | None]] = {}
    for v in variants:
        row = list(own[v])
        for j in range(n_j):
            if row[j] is not None or np.all(np.isfinite(raw[v][:, j])):
                continue
            last = _last_finite_time(t, raw[v][:, j])
            others = [own[w][j] for w in variants if w != v and own[w][j] is not None]
            if others and (last is None or min(others) > last):
                row[j] = min(others)
        out[v] = row
    return out


def _force_axis(ds: xr.Dataset) -> int | None:
    """Index of the axis with the largest ``|force_desired|``; ``None`` if all zero/absent."""
    if "force_desired" not in ds.data_vars:
        return None
    fd = np.abs(np.asarray(ds["force_desired"].transpose("variant", "time", "axis").values))
    peak = np.nanmax(np.where(np.isfinite(fd), fd, 0.0), axis=(0, 1))
    return int(np.argmax(peak)) if np.any(peak > 0) else None


def _fault_axis(ds: xr.Dataset) -> int | None:
    """Index of the axis with the largest ``|fault_force|``; ``None`` if all zero/absent."""
    if "fault_force" not in ds.data_vars:
        return None
    ff = np.abs(np.asarray(ds["fault_force"].transpose("variant", "time", "axis").values))
    peak = np.nanmax(np.where(np.isfinite(ff), ff, 0.0), axis=(0, 1))
    return int(np.argmax(peak)) if np.any(peak > 0) else None


def _force_mask(t: np.ndarray, fd: np.ndarray, tol: float) -> np.ndarray:
    """Samples where ``F_d != 0``, outside ``[t_c, t_c + 0.5 s)`` after each step change."""
    finite = np.isfinite(fd)
    fd0 = np.where(finite, fd, 0.0)
    scale = float(np.max(np.abs(fd0))) if fd0.size else 0.0
    if scale == 0.0:
        return np.zeros(t.shape, dtype=bool)
    jump = np.zeros(t.shape, dtype=bool)
    jump[1:] = np.abs(np.diff(fd)) > FORCE_CHANGE_RTOL * scale  # NaN compares False
    jump[0] = fd0[0] != 0.0
    changes = t[jump]
    keep = finite & (fd0 != 0.0)
    if changes.size:
        k = np.searchsorted(changes, t + tol, side="right") - 1  # last change at or before t
        has = k >= 0
        since = np.full(t.shape, np.inf)
        since[has] = t[has] - changes[k[has]]
        keep &= since >= FORCE_SETTLE_S - tol
    return keep


def _rising_edges(flag: np.ndarray) -> np.ndarray:
    """Indices where the 0/1 flag rises (NaN counts as 0; a raised first sample counts)."""
    up = np.nan_to_num(flag, nan=0.0) > FLAG_THRESHOLD
    prev = np.concatenate(([False], up[:-1]))
    return np.flatnonzero(up & ~prev)


def _episodes(active: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs of ``True`` in ``active`` as (first index, index after the last)."""
    a = np.concatenate(([False], active, [False])).astype(np.int8)
    d = np.diff(a)
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(),
                    strict=True))


def _channel_scores(
    t: np.ndarray,
    flag: np.ndarray,
    active: np.ndarray,
    zero: np.ndarray,
    onset: float | None,
    spacing: float,
    tol: float,
) -> tuple[float | None, int, int]:
    """Detection time [s], false alarms, missed detections of one channel (module doc).

    ``flag`` (time,) 0/1; ``active`` / ``zero``: samples where the channel's true fault is
    finite and non-zero / finite and zero; ``onset``: the channel's first onset [s] or
    ``None``.
    """
    edges = _rising_edges(flag)
    up = np.nan_to_num(flag, nan=0.0) > FLAG_THRESHOLD
    det = None
    if onset is not None:
        after = edges[t[edges] >= onset - tol]
        det = float(t[after[0]] - onset) if after.size else None
    false_alarms = int(np.sum(zero[edges]))
    eps = _episodes(active)
    missed = 0
    for k, (a, b) in enumerate(eps):
        end = t[b] if b < t.size else t[-1] + spacing
        if end - t[a] < MISSED_MIN_S - tol:
            continue
        hit = bool(np.any((edges >= a) & (edges < b)))
        if not hit and up[a]:  # latched since a rising edge inside an earlier episode?
            last = int(edges[edges <= a][-1])
            hit = any(a0 <= last < b0 for a0, b0 in eps[:k])
        missed += 0 if hit else 1
    return det, false_alarms, missed


def _isolation(t: np.ndarray, flags: list[np.ndarray], active: list[np.ndarray],
               zero: list[np.ndarray], tol: float) -> tuple[int, bool | None]:
    """Isolation errors and whether the first flag after the first onset is on a faulty
    channel (FDI benchmarks' isolation score).

    Channels ``c`` (encoders, force sensor): ``flags[c]`` 0/1, ``active[c]`` / ``zero[c]``
    where its true fault is non-zero / zero. An *isolation error* is a rising edge of a
    channel's flag at a sample where that channel is healthy and another one is faulty
    (it is also a false alarm). ``isolated``: ``None`` when no channel is ever faulty or
    no flag rises after the first onset; else whether the earliest rising edge at or after
    the first onset (over all channels) is on a channel that is faulty at that sample.
    """
    if not flags:
        return 0, None
    act = np.array(active)
    n_act = act.sum(axis=0)
    errors = 0
    first_edge: tuple[float, bool] | None = None
    onsets = np.flatnonzero(n_act > 0)
    t_on = float(t[onsets[0]]) if onsets.size else None
    for c, flag in enumerate(flags):
        edges = _rising_edges(flag)
        others = (n_act - act[c]) > 0
        errors += int(np.sum(zero[c][edges] & others[edges]))
        if t_on is not None:
            after = edges[t[edges] >= t_on - tol]
            if after.size and (first_edge is None or t[after[0]] < first_edge[0]):
                first_edge = (float(t[after[0]]), bool(act[c][after[0]]))
    return errors, (None if first_edge is None else first_edge[1])


def variant_oracle(ds: xr.Dataset) -> dict[str, bool]:
    """Per variant: does it read a plant-true quantity (an oracle, simulation only)?

    The one place that reads the flag from a results Dataset (attribute ``variant_oracle``,
    JSON ``{variant: bool}``, written by the runner from
    :func:`hydroftc.scenario.is_oracle`); ``False`` for a variant the Dataset does not
    mention. Figures and metrics use this helper.
    """
    raw = _json_attr(ds, "variant_oracle")
    return {str(v): bool(raw.get(str(v), False)) for v in ds["variant"].values}


# ------------------------------------------------------------------------------- public


def compute_metrics(ds: xr.Dataset) -> dict[str, Any]:
    """Metrics of one scenario run, in the ``metrics.json`` contract of ARCHITECTURE.md.

    Parameters
    ----------
    ds
        Results Dataset (coords ``variant``, ``time`` [s], ``joint``, ``axis``; angles in
        rad, forces in N; attrs ``scenario``, ``dt``, ``t_end``, ``status``, ``wall_time_s``,
        ``variant_labels``, ``variant_oracle``).

    Returns
    -------
    dict
        JSON-serialisable (plain floats, ints, strings, ``None`` for NaN). Top level:
        ``scenario``, ``status`` (``"diverged"`` if any variant diverged), ``dt`` [s],
        ``t_end`` [s], ``wall_time_s`` (sum over variants) [s], ``steps`` (round(t_end/dt)),
        ``variants``; extra: ``mode``, ``joints``, ``force_axis``. Per variant, the contract
        keys ``status``, ``joint_rmse_deg`` (per joint, t >= 1 s),
        ``joint_rmse_after_fault_deg`` (from the first onset over all joints + 1 s),
        ``fault_estimate_rmse_deg`` (per joint, from its onset + 1 s, whole run without),
        ``force_rmse_N``, ``force_fault_estimate_rmse_N`` (whole run, also where the true
        fault is zero); extra keys ``label``, ``oracle``, ``message``, ``diverged_at_s``,
        ``wall_time_s``, ``fault_onsets_s``, ``joint_rmse_after_own_fault_deg``,
        ``fault_estimate_max_error_after_onset_deg``, ``force_fault_onset_s``,
        ``force_fault_estimate_max_error_N`` (whole run),
        ``force_fault_estimate_rmse_while_active_N`` (only where the true fault is
        non-zero); when the Dataset has ``fault_detected``: ``detection_time_s``,
        ``false_alarms``, ``missed_detections`` (per joint); when it has
        ``force_fault_detected``: ``force_detection_time_s``, ``force_false_alarms``,
        ``force_missed_detections``; and ``false_alarms_total``,
        ``missed_detections_total`` (encoders plus force sensor), ``isolation_errors``
        and ``isolated`` (`_isolation`); ``force_fault_estimate_rmse_after_onset_N`` and
        ``force_fault_estimate_max_error_after_onset_N`` (from the force-fault onset +
        1 s to the end). A diverged variant has
        ``None`` for all of these figures. See the module docstring for the definitions.
    """
    t = np.asarray(ds["time"].values, dtype=float)
    spacing = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    tol = 1e-6 * spacing
    variants = [str(v) for v in ds["variant"].values]
    joints = [str(j) for j in ds["joint"].values]
    n_j = len(joints)
    axes = [str(a) for a in ds["axis"].values] if "axis" in ds.coords else []

    status_attr = _json_attr(ds, "status")
    wall_attr = _json_attr(ds, "wall_time_s")
    labels = _json_attr(ds, "variant_labels")
    oracle = variant_oracle(ds)
    dt = _num(ds.attrs.get("dt", spacing))
    t_end = _num(ds.attrs.get("t_end", t[-1] if t.size else 0.0))
    steps = round(t_end / dt) if dt and t_end is not None else None

    onsets = _encoder_onsets(ds, t)
    f_axis = _force_axis(ds)
    ff_axis = f_axis if f_axis is not None else _fault_axis(ds)

    out_variants: dict[str, Any] = {}
    for v in variants:
        m: dict[str, Any] = {}
        st = status_attr.get(v) if isinstance(status_attr.get(v), Mapping) else {}
        q = _get(ds, "q", v, ("time", "joint"))
        if st.get("status") in ("ok", "diverged"):
            m["status"] = st["status"]
        else:  # no status recorded: infer from non-finite samples
            m["status"] = "diverged" if q is not None and not np.all(np.isfinite(q)) else "ok"
        m["label"] = str(labels.get(v, v))
        m["oracle"] = oracle[v]
        m["message"] = str(st.get("message", ""))
        m["diverged_at_s"] = _num(st.get("time"))
        m["wall_time_s"] = _num(wall_attr.get(v))

        # --- joint tracking (deg)
        on = onsets[v]
        known = [o for o in on if o is not None]
        first = min(known) if known else None
        m["fault_onsets_s"] = on
        if q is not None and "q_desired" in ds.data_vars:
            fac = _deg_factor(ds["q"])
            err = (q - _get(ds, "q_desired", v, ("time", "joint"))) * fac
            m["joint_rmse_deg"] = [_rms(err[t >= TRACKING_START_S - tol, j]) for j in range(n_j)]
            if first is None:
                m["joint_rmse_after_fault_deg"] = None
            else:
                w = t >= first + FAULT_SETTLE_S - tol
                m["joint_rmse_after_fault_deg"] = [_rms(err[w, j]) for j in range(n_j)]
            m["joint_rmse_after_own_fault_deg"] = [
                None if on[j] is None else _rms(err[t >= on[j] + FAULT_SETTLE_S - tol, j])
                for j in range(n_j)
            ]
        else:
            m["joint_rmse_deg"] = None
            m["joint_rmse_after_fault_deg"] = None
            m["joint_rmse_after_own_fault_deg"] = None

        # --- encoder-fault estimation (deg)
        fe = _get(ds, "fault_encoder_est", v, ("time", "joint"))
        f_enc = _get(ds, "fault_encoder", v, ("time", "joint"))
        if first is None or fe is None:
            m["fault_estimate_rmse_deg"] = None
            m["fault_estimate_max_error_after_onset_deg"] = None
        else:
            fac = _deg_factor(ds["fault_encoder"])
            ferr = (fe - f_enc) * fac
            wins = [
                np.ones(t.shape, bool) if on[j] is None else t >= on[j] + FAULT_SETTLE_S - tol
                for j in range(n_j)
            ]
            m["fault_estimate_rmse_deg"] = [_rms(ferr[wins[j], j]) for j in range(n_j)]
            m["fault_estimate_max_error_after_onset_deg"] = [
                _maxabs(ferr[wins[j], j]) for j in range(n_j)
            ]

        # --- force tracking (N)
        m["force_rmse_N"] = None
        if f_axis is not None and "force" in ds.data_vars:
            fd = _get(ds, "force_desired", v, ("time", "axis"))[:, f_axis]
            f = _get(ds, "force", v, ("time", "axis"))[:, f_axis]
            mask = _force_mask(t, fd, tol)
            m["force_rmse_N"] = _rms((f - fd)[mask])

        # --- force-fault estimation (N): whole run, also where the true fault is zero
        m["force_fault_onset_s"] = None
        m["force_fault_estimate_rmse_N"] = None
        m["force_fault_estimate_max_error_N"] = None
        m["force_fault_estimate_rmse_while_active_N"] = None
        m["force_fault_estimate_rmse_after_onset_N"] = None
        m["force_fault_estimate_max_error_after_onset_N"] = None
        if ff_axis is not None and "fault_force_est" in ds.data_vars:
            ff = _get(ds, "fault_force", v, ("time", "axis"))[:, ff_axis]
            ffe = _get(ds, "fault_force_est", v, ("time", "axis"))[:, ff_axis]
            active = np.isfinite(ff) & (ff != 0.0)
            m["force_fault_onset_s"] = _first_onset(t, ff)
            if np.any(active):
                m["force_fault_estimate_rmse_N"] = _rms(ffe - ff)
                m["force_fault_estimate_max_error_N"] = _maxabs(ffe - ff)
                m["force_fault_estimate_rmse_while_active_N"] = _rms((ffe - ff)[active])
                w = t >= m["force_fault_onset_s"] + FAULT_SETTLE_S - tol
                m["force_fault_estimate_rmse_after_onset_N"] = _rms((ffe - ff)[w])
                m["force_fault_estimate_max_error_after_onset_N"] = _maxabs((ffe - ff)[w])

        # --- fault detection: encoders, force sensor
        totals_fa: list[int] = []
        totals_md: list[int] = []
        iso_flags: list[np.ndarray] = []
        iso_act: list[np.ndarray] = []
        iso_zero: list[np.ndarray] = []
        flag = _get(ds, "fault_detected", v, ("time", "joint"))
        if flag is not None:
            det: list[float | None] = []
            fa: list[int] = []
            md: list[int] = []
            for j in range(n_j):
                if f_enc is None:
                    fj = np.zeros(t.shape)
                else:
                    fj = f_enc[:, j]
                act = np.isfinite(fj) & (fj != 0.0)
                zero = np.isfinite(fj) & (fj == 0.0)
                d, a, k = _channel_scores(t, flag[:, j], act, zero, on[j], spacing, tol)
                iso_flags.append(flag[:, j])
                iso_act.append(act)
                iso_zero.append(zero)
                det.append(d)
                fa.append(a)
                md.append(k)
            m["detection_time_s"] = det
            m["false_alarms"] = fa
            m["missed_detections"] = md
            totals_fa += fa
            totals_md += md
        if "force_fault_detected" in ds.data_vars:
            fflag = np.asarray(ds["force_fault_detected"].sel(variant=v).values, dtype=float)
            if "fault_force" in ds.data_vars:
                fv = _get(ds, "fault_force", v, ("time", "axis"))
                fin = np.all(np.isfinite(fv), axis=1)
                zero = fin & np.all(fv == 0.0, axis=1)
                act = fin & ~zero
            else:
                zero = np.ones(t.shape, bool)
                act = ~zero
            onset = float(t[np.flatnonzero(act)[0]]) if np.any(act) else None
            d, a, k = _channel_scores(t, fflag, act, zero, onset, spacing, tol)
            iso_flags.append(fflag)
            iso_act.append(act)
            iso_zero.append(zero)
            m["force_detection_time_s"] = d
            m["force_false_alarms"] = a
            m["force_missed_detections"] = k
            totals_fa.append(a)
            totals_md.append(k)
        if flag is not None or "force_fault_detected" in ds.data_vars:
            m["false_alarms_total"] = int(sum(totals_fa))
            m["missed_detections_total"] = int(sum(totals_md))
            m["isolation_errors"], m["isolated"] = _isolation(t, iso_flags, iso_act,
                                                              iso_zero, tol)

        if m["status"] == "diverged":  # no figures: status, time and message only
            for key in _FIGURES:
                if key in m:
                    m[key] = None
        out_variants[v] = m

    walls = [w for w in (_num(x) for x in wall_attr.values()) if w is not None]
    return {
        "scenario": str(ds.attrs.get("scenario", "")),
        "status": (
            "diverged" if any(m["status"] == "diverged" for m in out_variants.values()) else "ok"
        ),
        "dt": dt,
        "t_end": t_end,
        "wall_time_s": float(sum(walls)) if walls else None,
        "steps": steps,
        "mode": str(ds.attrs.get("mode", "")),
        "joints": joints,
        "force_axis": axes[f_axis] if f_axis is not None and axes else None,
        "variants": out_variants,
    }


def _fmt(x: float | None, spec: str = ".3g") -> str:
    return "-" if x is None else format(x, spec)


def _fmt_count(x: int | None) -> str:
    return "-" if x is None else str(int(x))


def _fmt_list(xs: Sequence[float | None] | None) -> str:
    return "-" if xs is None else " / ".join(_fmt(x) for x in xs)


def summary_table(metrics: Mapping[str, Any]) -> str:
    """A plain-text table of :func:`compute_metrics` output, one row per variant.

    Columns: variant (``[oracle]`` appended when it reads a plant-true quantity), status
    (with the divergence time), tracking RMS per joint (t >= 1 s) [deg], tracking RMS after
    the first fault [deg], fault-estimate RMS per joint [deg], force RMS [N], force-fault
    estimate RMS [N], detection time per joint [s], force detection time [s], false alarms
    and missed detections (totals over encoders and force sensor), wall time [s]. ``-``
    marks a metric that does not apply, or every figure of a diverged variant. A footnote
    explains ``[oracle]`` when a row has it.
    """
    joints = metrics.get("joints") or []
    jl = f" ({'/'.join(joints)})" if joints else ""
    header = [
        "variant",
        "status",
        f"track RMS{jl} [deg]",
        "after fault [deg]",
        "fault est RMS [deg]",
        "force RMS [N]",
        "F-fault est RMS [N]",
        "detect [s]",
        "F detect [s]",
        "false alarms",
        "missed",
        "wall [s]",
    ]
    rows = [header]
    any_oracle = False
    for name, m in metrics.get("variants", {}).items():
        status = str(m.get("status", ""))
        if status == "diverged" and m.get("diverged_at_s") is not None:
            status += f" at {_fmt(m.get('diverged_at_s'))} s"
        any_oracle |= bool(m.get("oracle"))
        rows.append(
            [
                str(name) + (" [oracle]" if m.get("oracle") else ""),
                status,
                _fmt_list(m.get("joint_rmse_deg")),
                _fmt_list(m.get("joint_rmse_after_fault_deg")),
                _fmt_list(m.get("fault_estimate_rmse_deg")),
                _fmt(m.get("force_rmse_N")),
                _fmt(m.get("force_fault_estimate_rmse_N")),
                _fmt_list(m.get("detection_time_s")),
                _fmt(m.get("force_detection_time_s")),
                _fmt_count(m.get("false_alarms_total")),
                _fmt_count(m.get("missed_detections_total")),
                _fmt(m.get("wall_time_s"), ".2f"),
            ]
        )
    widths = [max(len(r[c]) for r in rows) for c in range(len(header))]
    lines = [
        f"scenario {metrics.get('scenario', '')}: status {metrics.get('status', '')}, "
        f"dt {metrics.get('dt')} s, t_end {metrics.get('t_end')} s, "
        f"{metrics.get('steps')} steps, wall {_fmt(metrics.get('wall_time_s'), '.2f')} s"
    ]
    for i, r in enumerate(rows):
        lines.append("  ".join(cell.ljust(w) for cell, w in zip(r, widths, strict=True)).rstrip())
        if i == 0:
            lines.append("  ".join("-" * w for w in widths))
    if any_oracle:
        lines.append(
            "[oracle]: reads the plant's true state (the paper's ESO with model_state "
            '"true"): possible only in simulation'
        )
    return "\n".join(lines)

"""Figures of a scenario run: equivalents of the paper's Figs. 4-10, and actuator signals.

Every function takes the results Dataset of `hydroftc.simulate` (coords ``variant``,
``time`` [s], ``joint``, ``axis``; angles in rad, forces in N, pressures in Pa) and returns
a :class:`matplotlib.figure.Figure` built with the object API (no pyplot, so no GUI
backend is touched and nothing is kept alive by pyplot). Line names and styles follow the
paper: desired (black solid), measured (blue dashed), real (red dash-dot), estimated
measured (green dotted), estimated real (purple solid). Angles are drawn in degrees and
pressures in bar. Lines are decimated to at most :data:`MAX_POINTS` samples (plain stride).

:func:`save_figures` writes the PNG files with stable names:

- mode ``"joint"`` (or any run with an encoder fault): ``fig4_5_tracking_<variant>.png``,
  ``fig6_faults.png``;
- mode ``"task"``: ``fig7_8_force_<variant>.png``, ``fig9_force_fault.png``,
  ``fig10_path.png``;
- always (when ``p1``, ``p2``, ``u`` exist): ``actuators.png``.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from .analysis.metrics import variant_oracle
from .outputs import atomic_path

__all__ = [
    "DPI",
    "MAX_POINTS",
    "fig_actuators",
    "fig_encoder_faults",
    "fig_force",
    "fig_force_fault",
    "fig_path",
    "fig_tracking",
    "figure_names",
    "make_figures",
    "save_figures",
    "wall_offset",
]

#: Resolution of the written PNG files, dots per inch.
DPI = 110
#: Most samples drawn per line (longer signals are strided).
MAX_POINTS = 20_000

_DESIRED = {"color": "black", "ls": "-", "label": "desired"}
_MEASURED = {"color": "tab:blue", "ls": "--", "label": "measured"}
_REAL = {"color": "tab:red", "ls": "-.", "label": "real"}
_EST_MEASURED = {"color": "tab:green", "ls": ":", "label": "estimated measured"}
_EST_REAL = {"color": "tab:purple", "ls": "-", "label": "estimated real"}
_ONSET = {"color": "0.35", "ls": "--", "lw": 1.0}
_DETECT = {"color": "tab:orange", "ls": ":", "lw": 1.4}
# Fig. 6 of the paper: real faults blue solid / red dash-dot, estimates green dotted /
# purple dashed; further joints continue the cycle.
_REAL_FAULT = [("tab:blue", "-"), ("tab:red", "-."), ("tab:brown", "-"), ("tab:olive", "-.")]
_EST_FAULT = [("tab:green", ":"), ("tab:purple", "--"), ("tab:cyan", ":"), ("tab:pink", "--")]
# Fig. 10: without FTC blue dashed, with FTC red dash-dot; further variants continue.
_VARIANT = [
    ("tab:blue", "--"),
    ("tab:red", "-."),
    ("tab:orange", ":"),
    ("tab:green", "-"),
    ("tab:brown", "--"),
    ("tab:pink", "-."),
]
_PA_PER_BAR = 1e5


# ----------------------------------------------------------------------------- helpers


def _labels(ds: xr.Dataset) -> dict[str, str]:
    raw = ds.attrs.get("variant_labels")
    try:
        lab = raw if isinstance(raw, Mapping) else json.loads(raw) if raw else {}
    except (TypeError, ValueError):
        lab = {}
    # user text is shown as plain text: '$' would start matplotlib math text
    return {str(v): str(lab.get(str(v), v)).replace("$", r"\$") for v in ds["variant"].values}


def _diverged_at(ds: xr.Dataset, variant: str) -> float | None:
    """Divergence time of ``variant`` [s] from the ``status`` attribute, else ``None``."""
    raw = ds.attrs.get("status", "{}")
    try:
        st = (raw if isinstance(raw, Mapping) else json.loads(raw)).get(variant, {})
    except (TypeError, ValueError, AttributeError):
        return None
    if not isinstance(st, Mapping) or st.get("status") != "diverged":
        return None
    t = st.get("time")
    return float(t) if isinstance(t, int | float) and math.isfinite(t) else math.nan


def _title(ds: xr.Dataset, variant: str) -> str:
    """Variant label, with ``[oracle]`` when it reads a plant-true quantity and
    ``(diverged at ... s)`` when it diverged."""
    label = _labels(ds)[variant] + (" [oracle]" if variant_oracle(ds)[variant] else "")
    td = _diverged_at(ds, variant)
    if td is None:
        return label
    return f"{label} (diverged)" if math.isnan(td) else f"{label} (diverged at {td:.3g} s)"


def _mark_divergence(ax: Axes, ds: xr.Dataset, variant: str, *, label: bool) -> None:
    td = _diverged_at(ds, variant)
    if td is not None and not math.isnan(td):
        ax.axvline(td, color="black", ls=(0, (1, 1)), lw=1.4, label="diverged" if label else None)


def _scenario(ds: xr.Dataset) -> str:
    return str(ds.attrs.get("scenario", "scenario"))


def _mode(ds: xr.Dataset) -> str:
    mode = ds.attrs.get("mode")
    if mode in ("joint", "task"):
        return str(mode)
    return "task" if _nonzero(ds, "force_desired") else "joint"


def _nonzero(ds: xr.Dataset, name: str) -> bool:
    if name not in ds.data_vars:
        return False
    return bool(np.any(np.abs(np.nan_to_num(np.asarray(ds[name].values), nan=0.0)) > 0))


def _stride(n: int) -> int:
    return max(1, math.ceil(n / MAX_POINTS))


def _time(ds: xr.Dataset) -> np.ndarray:
    t = np.asarray(ds["time"].values, dtype=float)
    return t[:: _stride(t.size)]


def _sig(ds: xr.Dataset, name: str, variant: str, **sel: Any) -> np.ndarray | None:
    """``ds[name]`` for one variant and selection, along time, decimated; None if absent."""
    if name not in ds.data_vars:
        return None
    da = ds[name].sel(variant=variant, **sel)
    y = np.asarray(da.values, dtype=float)
    return y[:: _stride(y.size)]


def _deg(ds: xr.Dataset, name: str) -> float:
    units = str(ds[name].attrs.get("units", "rad")).strip().lower() if name in ds else "rad"
    return 1.0 if units in ("deg", "degree", "degrees") else 180.0 / math.pi


def _onset(t: np.ndarray, f: np.ndarray | None) -> float | None:
    if f is None:
        return None
    idx = np.flatnonzero(np.abs(np.nan_to_num(f, nan=0.0)) > 0.0)
    return float(t[idx[0]]) if idx.size else None


def _rises(t: np.ndarray, flag: np.ndarray | None) -> np.ndarray:
    if flag is None:
        return np.empty(0)
    up = np.nan_to_num(flag, nan=0.0) > 0.5
    prev = np.concatenate(([False], up[:-1]))
    return t[up & ~prev]


def _plot(ax: Axes, t: np.ndarray, y: np.ndarray | None, scale: float = 1.0, **kw: Any) -> None:
    if y is not None:
        ax.plot(t, y * scale, lw=kw.pop("lw", 1.2), **kw)


def _paper_lines(ax: Axes, ax_e: Axes, t: np.ndarray, desired, measured, real, est_measured,
                 est_real, scale: float = 1.0) -> None:
    """The paper's five lines on `ax` and the two error curves on `ax_e`."""
    for y, style in ((desired, _DESIRED), (measured, _MEASURED), (real, _REAL),
                     (est_measured, _EST_MEASURED), (est_real, _EST_REAL)):
        _plot(ax, t, y, scale, **style)
    if real is not None and desired is not None:
        _plot(ax_e, t, real - desired, scale, color="tab:red", ls="-", label="real - desired")
    if est_real is not None and real is not None:
        _plot(ax_e, t, est_real - real, scale, color="tab:purple", ls="--",
              label="estimated real - real")


def _marks(
    ax: Axes, onsets: list[float], detections: np.ndarray, *, label: bool, what: str = "fault"
) -> None:
    """Vertical lines at fault onsets and detection instants (labelled once if ``label``)."""
    for i, x in enumerate(onsets):
        ax.axvline(x, **_ONSET, label=f"{what} onset" if label and i == 0 else None)
    for i, x in enumerate(detections):
        ax.axvline(x, **_DETECT, label="detection" if label and i == 0 else None)


def _legend(ax: Axes) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small", frameon=False)


def _finish_time_axis(ds: xr.Dataset, ax: Axes) -> None:
    t = np.asarray(ds["time"].values, dtype=float)
    if t.size > 1:
        ax.set_xlim(t[0], t[-1])
    ax.set_xlabel("time [s]")


def _axis_index(ds: xr.Dataset, name: str) -> int | None:
    axes = [str(a) for a in ds["axis"].values]
    return axes.index(name) if name in axes else None


def _normal_axis(ds: xr.Dataset) -> str:
    """The axis with the largest ``|force_desired|`` (else the largest force fault, else z)."""
    axes = [str(a) for a in ds["axis"].values]
    for name in ("force_desired", "fault_force", "force"):
        if _nonzero(ds, name):
            a = np.abs(np.nan_to_num(ds[name].transpose(..., "axis").values, nan=0.0))
            return axes[int(np.argmax(a.reshape(-1, len(axes)).max(axis=0)))]
    return "z" if "z" in axes else axes[-1]


def _new_figure(width: float, height: float) -> Figure:
    return Figure(figsize=(width, height), dpi=DPI, layout="constrained")


# ------------------------------------------------------------------------------ figures


def fig_tracking(ds: xr.Dataset, variant: str) -> Figure:
    """Fig. 4/5 equivalent: joint angles of one variant [deg] and their errors [deg].

    Per joint an angle panel (desired, measured, real, estimated measured, estimated real)
    and, below it, an error panel (real - desired, estimated real - real); shared time
    axis; the joint's encoder-fault onset (grey dashed) and the rising edges of
    ``fault_detected`` (orange dotted, when present) are marked.
    """
    joints = [str(j) for j in ds["joint"].values]
    n = len(joints)
    fig = _new_figure(11.0, 1.0 + 3.4 * n)
    axs = fig.subplots(2 * n, 1, sharex=True, height_ratios=[3.0, 1.4] * n, squeeze=False)[:, 0]
    t = _time(ds)
    k = _deg(ds, "q")
    for j, name in enumerate(joints):
        ax, ax_e = axs[2 * j], axs[2 * j + 1]
        sig = {
            key: _sig(ds, key, variant, joint=name)
            for key in (
                "q_desired",
                "q_measured",
                "q",
                "q_measured_est",
                "q_est",
                "fault_encoder",
                "fault_detected",
            )
        }
        _paper_lines(ax, ax_e, t, sig["q_desired"], sig["q_measured"], sig["q"],
                     sig["q_measured_est"], sig["q_est"], k)
        on = _onset(t, sig["fault_encoder"])
        onsets = [on] if on is not None else []
        det = _rises(t, sig["fault_detected"])
        _marks(ax, onsets, det, label=True)
        _marks(ax_e, onsets, det, label=False)
        _mark_divergence(ax, ds, variant, label=True)
        _mark_divergence(ax_e, ds, variant, label=False)
        ax_e.axhline(0.0, color="0.6", lw=0.6)
        ax.set_title(name, loc="left", fontsize="medium")
        ax.set_ylabel(f"{name} angle [deg]")
        ax_e.set_ylabel("error [deg]")
        _legend(ax)
        _legend(ax_e)
    _finish_time_axis(ds, axs[-1])
    fig.suptitle(
        f"{_scenario(ds)}, {_title(ds, variant)}: joint tracking and state estimation "
        "(Figs. 4/5 equivalent)"
    )
    return fig


def fig_encoder_faults(ds: xr.Dataset) -> Figure:
    """Fig. 6 equivalent: real encoder faults and their estimates [deg], one column per
    variant, with the estimation error (estimate - real) [deg] below; onsets marked."""
    variants = [str(v) for v in ds["variant"].values]
    joints = [str(j) for j in ds["joint"].values]
    nv = len(variants)
    fig = _new_figure(1.5 + 4.8 * nv, 6.5)
    axs = fig.subplots(2, nv, sharex=True, sharey="row", height_ratios=[3.0, 2.0], squeeze=False)
    t = _time(ds)
    k = _deg(ds, "fault_encoder")
    for c, v in enumerate(variants):
        ax, ax_e = axs[0, c], axs[1, c]
        for j, name in enumerate(joints):
            f = _sig(ds, "fault_encoder", v, joint=name)
            fe = _sig(ds, "fault_encoder_est", v, joint=name)
            rc, rl = _REAL_FAULT[j % len(_REAL_FAULT)]
            ec, el = _EST_FAULT[j % len(_EST_FAULT)]
            _plot(ax, t, f, k, color=rc, ls=rl, label=f"real fault {name}")
            _plot(ax, t, fe, k, color=ec, ls=el, label=f"estimated fault {name}")
            if f is not None and fe is not None:
                _plot(ax_e, t, fe - f, k, color=rc, ls=rl, label=f"error {name}")
            on = _onset(t, f)
            if on is not None:
                for a in (ax, ax_e):
                    a.axvline(on, **_ONSET, label="fault onset" if a is ax and j == 0 else None)
        ax_e.axhline(0.0, color="0.6", lw=0.6)
        ax.set_title(_title(ds, v), fontsize="medium")
        ax.set_ylabel("encoder fault [deg]")
        ax_e.set_ylabel("estimation error [deg]")
        _finish_time_axis(ds, ax_e)
    _legend(axs[0, -1])
    _legend(axs[1, -1])
    fig.suptitle(f"{_scenario(ds)}: real encoder faults and fault estimates (Fig. 6 equivalent)")
    return fig


def fig_force(ds: xr.Dataset, variant: str) -> Figure:
    """Fig. 7/8 equivalent: contact force of one variant on the normal axis [N] (desired,
    measured, real, estimated measured, estimated real) and the force errors [N] below
    (real - desired, estimated real - real); force-fault onset marked."""
    ax_name = _normal_axis(ds)
    fig = _new_figure(11.0, 6.5)
    ax, ax_e = fig.subplots(2, 1, sharex=True, height_ratios=[3.0, 1.6])
    t = _time(ds)
    sig = {
        key: _sig(ds, key, variant, axis=ax_name)
        for key in (
            "force_desired",
            "force_measured",
            "force",
            "force_measured_est",
            "force_est",
            "fault_force",
        )
    }
    _paper_lines(ax, ax_e, t, sig["force_desired"], sig["force_measured"], sig["force"],
                 sig["force_measured_est"], sig["force_est"])
    on = _onset(t, sig["fault_force"])
    onsets = [on] if on is not None else []
    _marks(ax, onsets, np.empty(0), label=True, what="force fault")
    _marks(ax_e, onsets, np.empty(0), label=False)
    _mark_divergence(ax, ds, variant, label=True)
    _mark_divergence(ax_e, ds, variant, label=False)
    ax_e.axhline(0.0, color="0.6", lw=0.6)
    ax.set_ylabel(f"force $F_{{{ax_name}}}$ [N]")
    ax_e.set_ylabel("force error [N]")
    _legend(ax)
    _legend(ax_e)
    _finish_time_axis(ds, ax_e)
    fig.suptitle(
        f"{_scenario(ds)}, {_title(ds, variant)}: contact force along {ax_name} "
        "(Figs. 7/8 equivalent)"
    )
    return fig


def fig_force_fault(ds: xr.Dataset) -> Figure:
    """Fig. 9 equivalent: (a) force-sensor fault on the normal axis and each variant's
    estimate [N]; (b) estimation error (estimate - real) [N]."""
    ax_name = _normal_axis(ds)
    variants = [str(v) for v in ds["variant"].values]
    fig = _new_figure(11.0, 6.5)
    ax, ax_e = fig.subplots(2, 1, sharex=True)
    t = _time(ds)
    real = {v: _sig(ds, "fault_force", v, axis=ax_name) for v in variants}
    finite = {v: 0 if f is None else int(np.sum(np.isfinite(f))) for v, f in real.items()}
    ref = max(variants, key=lambda v: finite[v])
    _plot(ax, t, real[ref], color="black", ls="-", lw=1.6, label="real fault")
    for i, v in enumerate(variants):
        color, ls = _VARIANT[i % len(_VARIANT)]
        f, fe = real[v], _sig(ds, "fault_force_est", v, axis=ax_name)
        if v != ref and f is not None and real[ref] is not None:
            both = np.isfinite(f) & np.isfinite(real[ref])
            if not np.allclose(f[both], real[ref][both]):
                _plot(ax, t, f, color=color, ls="-", lw=0.8, label=f"real fault, {_title(ds, v)}")
        _plot(ax, t, fe, color=color, ls=ls, label=f"estimated fault, {_title(ds, v)}")
        if f is not None and fe is not None:
            _plot(ax_e, t, fe - f, color=color, ls=ls, label=_title(ds, v))
    on = _onset(t, real[ref])
    onsets = [on] if on is not None else []
    _marks(ax, onsets, np.empty(0), label=True, what="force fault")
    _marks(ax_e, onsets, np.empty(0), label=False)
    ax_e.axhline(0.0, color="0.6", lw=0.6)
    _clip_to_fault(ax, ax_e, real[ref])
    ax.set_title("(a) magnitude of the force-sensor fault", loc="left", fontsize="medium")
    ax_e.set_title("(b) estimation error", loc="left", fontsize="medium")
    ax.set_ylabel(f"fault $f_{{ss2,{ax_name}}}$ [N]")
    ax_e.set_ylabel("estimation error [N]")
    _legend(ax)
    _legend(ax_e)
    _finish_time_axis(ds, ax_e)
    fig.suptitle(f"{_scenario(ds)}: force-sensor fault estimation (Fig. 9 equivalent)")
    return fig


def _clip_to_fault(ax, ax_e, fault) -> None:
    """Keep the axes on the scale of the real fault: an estimate that diverges (the paper's
    ESO off-loop) would otherwise flatten every other curve; the title says it is clipped."""
    if fault is None or not np.any(np.isfinite(fault)):
        return
    span = max(float(np.nanmax(np.abs(fault))), 1.0)
    lo, hi = ax.get_ylim()
    if hi - lo > 6 * span:
        ax.set_ylim(-2.0 * span, 2.0 * span)
        ax_e.set_ylim(-2.0 * span, 2.0 * span)
        ax.text(0.99, 0.02, "axes clipped to 2x the fault size", transform=ax.transAxes,
                ha="right", va="bottom", fontsize="small", color="0.4")


def wall_offset(ds: xr.Dataset) -> float | None:
    """Position of the wall along the normal axis [m].

    Taken from the Dataset attribute ``wall_offset`` when present; otherwise fitted from
    contact samples (normal force above 1 % of its peak) of all variants, as the intercept
    at zero force of the straight line ``X_n = offset - F_n / K_e`` (the mean contact
    position when the force hardly varies). ``None`` without contact.
    """
    if "wall_offset" in ds.attrs:
        return float(ds.attrs["wall_offset"])
    if "force" not in ds.data_vars or "ee_position" not in ds.data_vars:
        return None
    ax_name = _normal_axis(ds)
    f = np.asarray(ds["force"].sel(axis=ax_name).values, dtype=float).ravel()
    x = np.asarray(ds["ee_position"].sel(axis=ax_name).values, dtype=float).ravel()
    ok = np.isfinite(f) & np.isfinite(x)
    if not np.any(ok):
        return None
    peak = float(np.max(np.abs(f[ok])))
    contact = ok & (np.abs(f) > 0.01 * peak) if peak > 0 else np.zeros_like(ok)
    if np.sum(contact) < 2:
        return None
    fc, xc = f[contact], x[contact]
    if np.ptp(fc) <= 1e-6 * peak:
        return float(np.mean(xc))
    _slope, intercept = np.polyfit(fc, xc, 1)
    return float(intercept)


def fig_path(ds: xr.Dataset) -> Figure:
    """Fig. 10 equivalent: end-effector paths in the x-z plane [m]: desired trajectory
    ``X_d`` (black), the environment (green, see :func:`wall_offset`), one path per variant."""
    variants = [str(v) for v in ds["variant"].values]
    fig = _new_figure(9.0, 6.5)
    ax = fig.subplots()
    if "ee_desired" in ds.data_vars:
        counts = {
            v: int(np.isfinite(ds["ee_desired"].sel(variant=v).values).sum()) for v in variants
        }
        ref = max(variants, key=lambda v: counts[v])
        xd = _sig(ds, "ee_desired", ref, axis="x")
        zd = _sig(ds, "ee_desired", ref, axis="z")
        ax.plot(xd, zd, color="black", ls="-", lw=1.6, label="desired trajectory $X_d$")
    normal = _normal_axis(ds)
    off = wall_offset(ds)
    if off is not None and normal in ("x", "z"):
        line = ax.axhline if normal == "z" else ax.axvline
        line(off, color="tab:green", ls="-", lw=2.0, label=f"environment ({normal} = {off:.3g} m)")
    for i, v in enumerate(variants):
        color, ls = _VARIANT[i % len(_VARIANT)]
        x = _sig(ds, "ee_position", v, axis="x")
        z = _sig(ds, "ee_position", v, axis="z")
        if x is not None and z is not None:
            ax.plot(x, z, color=color, ls=ls, lw=1.4, label=f"end effector, {_title(ds, v)}")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.grid(True, lw=0.4, alpha=0.5)
    _legend(ax)
    fig.suptitle(f"{_scenario(ds)}: end-effector path in the x-z plane (Fig. 10 equivalent)")
    return fig


def fig_actuators(ds: xr.Dataset) -> Figure:
    """Chamber pressures ``p1``, ``p2`` [bar] and valve inputs ``u`` [V] per joint (rows)
    and variant (columns), on a shared time axis."""
    variants = [str(v) for v in ds["variant"].values]
    joints = [str(j) for j in ds["joint"].values]
    nv, nj = len(variants), len(joints)
    fig = _new_figure(1.5 + 4.6 * nv, 1.0 + 4.4 * nj)
    axs = fig.subplots(2 * nj, nv, sharex=True, sharey="row", squeeze=False)
    t = _time(ds)
    for c, v in enumerate(variants):
        for j, name in enumerate(joints):
            ax_p, ax_u = axs[2 * j, c], axs[2 * j + 1, c]
            _plot(
                ax_p,
                t,
                _sig(ds, "p1", v, joint=name),
                1 / _PA_PER_BAR,
                color="tab:blue",
                ls="-",
                label="$p_1$ (chamber 1)",
            )
            _plot(
                ax_p,
                t,
                _sig(ds, "p2", v, joint=name),
                1 / _PA_PER_BAR,
                color="tab:red",
                ls="--",
                label="$p_2$ (chamber 2)",
            )
            _plot(
                ax_u,
                t,
                _sig(ds, "u", v, joint=name),
                color="tab:green",
                ls="-",
                label="valve input $u$",
            )
            ax_p.set_ylabel(f"{name} pressure [bar]")
            ax_u.set_ylabel(f"{name} valve [V]")
            if j == 0:
                ax_p.set_title(_title(ds, v), fontsize="medium")
        _finish_time_axis(ds, axs[-1, c])
    _legend(axs[0, -1])
    _legend(axs[1, -1])
    fig.suptitle(f"{_scenario(ds)}: chamber pressures and valve inputs")
    return fig


# ---------------------------------------------------------------------------- assembly


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]", "_", name)


def _specs(ds: xr.Dataset) -> list[tuple[str, Callable[[], Figure]]]:
    variants = [str(v) for v in ds["variant"].values]
    specs: list[tuple[str, Callable[[], Figure]]] = []
    mode = _mode(ds)
    if mode == "joint" or _nonzero(ds, "fault_encoder"):
        for v in variants:
            specs.append((f"fig4_5_tracking_{_safe(v)}.png", lambda v=v: fig_tracking(ds, v)))
        if "fault_encoder" in ds.data_vars:
            specs.append(("fig6_faults.png", lambda: fig_encoder_faults(ds)))
    if mode == "task":
        for v in variants:
            specs.append((f"fig7_8_force_{_safe(v)}.png", lambda v=v: fig_force(ds, v)))
        if "fault_force" in ds.data_vars:
            specs.append(("fig9_force_fault.png", lambda: fig_force_fault(ds)))
        if "ee_position" in ds.data_vars:
            specs.append(("fig10_path.png", lambda: fig_path(ds)))
    if all(k in ds.data_vars for k in ("p1", "p2", "u")):
        specs.append(("actuators.png", lambda: fig_actuators(ds)))
    return specs


def figure_names(ds: xr.Dataset) -> list[str]:
    """File names :func:`save_figures` writes for ``ds``, in order."""
    return [name for name, _ in _specs(ds)]


def make_figures(ds: xr.Dataset) -> dict[str, Figure]:
    """All figures for ``ds``, keyed by their file name (see the module docstring)."""
    return {name: build() for name, build in _specs(ds)}


def save_figures(ds: xr.Dataset, outdir: str | Path, *, dpi: int = DPI) -> list[Path]:
    """Write every figure of ``ds`` as PNG into ``outdir`` (created if needed).

    Figures are built, saved and released one at a time. Returns the written paths in the
    order of :func:`figure_names`.
    """
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    for name, build in _specs(ds):
        fig = build()
        path = out / name
        with atomic_path(path) as tmp:  # an interrupted save leaves no truncated PNG
            fig.savefig(tmp, dpi=dpi, format="png")
        fig.clear()
        paths.append(path)
    return paths

"""One self-contained HTML report (``report.html``) for a run, sweep or benchmark folder.

``write_report(out_dir)`` reads ``results.nc`` and ``metrics.json`` of a run folder (or the
``metrics.json`` of every run below a sweep or benchmark folder) and writes one file that
works offline: plotly.js is embedded (no CDN), the figures are interactive (zoom, hover,
legend), and checkboxes show or hide each variant in every figure at once.

A run report has: the metrics table with verdicts against the paper's claims (the thresholds
of docs/reproduction.md), figures of joints, forces, faults and estimates, pressures and
valve inputs, the resolved scenario and the provenance. A sweep or benchmark report has the
scoreboard heatmap (runs x metrics) and the distribution of each metric per variant class.

Needs the optional extra ``report`` (plotly).
"""

from __future__ import annotations

import html
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from .outputs import write_text_atomic

__all__ = ["CLAIMS", "ReportError", "verdicts", "write_report"]

MAX_POINTS = 2000  # per trace: enough for the eye, keeps the page small

# The paper's claims (Section V) for the fault-tolerant variants, as thresholds on
# metrics.json quantities (docs/reproduction.md quotes them).
CLAIMS: list[tuple[str, str, float, str]] = [
    ("joint_rmse_after_fault_deg", "deg", 0.5,
     "with FTC the real angles follow the desired ones after a fault (Figs. 5-6)"),
    ("fault_estimate_rmse_deg", "deg", 0.5, "encoder faults are estimated (Fig. 6)"),
    ("force_rmse_N", "N", 1.5, "with FTC the real force tracks the desired one (Fig. 8)"),
    ("force_fault_estimate_rmse_N", "N", 0.5, "the force-sensor fault is estimated (Fig. 9)"),
]

VARIANT_COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b",
                  "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"]


class ReportError(ValueError):
    """The folder holds nothing a report can be made of; the message says what is missing."""


# ------------------------------------------------------------------------------ verdicts


def _worst(v: Any) -> float | None:
    if v is None:
        return None
    vals = [x for x in (v if isinstance(v, list) else [v])
            if isinstance(x, int | float) and math.isfinite(x)]
    return max(vals) if vals else None


def _is_ftc(name: str, variant_cfg: dict | None) -> bool:
    if variant_cfg and "feedback" in variant_cfg:
        return variant_cfg["feedback"] == "estimated"
    return name.startswith("ftc")


def verdicts(metrics: dict, scenario: dict | None = None) -> dict[str, dict[str, str]]:
    """``{variant: {metric: "met" | "not met" | "n/a" | "baseline"}}`` against `CLAIMS`:
    the worst joint (or axis) of each metric of a fault-tolerant variant must be below the
    threshold; variants that feed measurements to the controller are the baseline."""
    cfg = (scenario or {}).get("variants", {})
    out: dict[str, dict[str, str]] = {}
    for name, m in metrics.get("variants", {}).items():
        row = {}
        for key, _unit, limit, _text in CLAIMS:
            value = _worst(m.get(key))
            if not _is_ftc(name, cfg.get(name)):
                row[key] = "baseline"
            elif m.get("status") not in (None, "ok"):
                row[key] = "not met"
            elif value is None:
                row[key] = "n/a"
            else:
                row[key] = "met" if value < limit else "not met"
        out[name] = row
    return out


# ------------------------------------------------------------------------------ figures


def _stride(n: int) -> int:
    return max(1, math.ceil(n / MAX_POINTS))


def _clean(a: np.ndarray) -> list:
    return [None if not math.isfinite(x) else round(float(x), 6) for x in a]


def _traces_for(ds, signals: list[tuple[str, str, float, str]], index_dim: str | None,
                index: int | None, labels: dict[str, str]) -> list[dict]:
    """One trace per (variant, signal); traces carry ``meta = variant`` for the toggles."""
    t = ds["time"].values
    k = _stride(t.size)
    traces = []
    for vi, v in enumerate(ds["variant"].values):
        v = str(v)
        color = VARIANT_COLORS[vi % len(VARIANT_COLORS)]
        for sig, what, scale, dash in signals:
            if sig not in ds:
                continue
            da = ds[sig].sel(variant=v)
            if index_dim is not None:
                if index_dim not in da.dims:
                    continue
                da = da.isel({index_dim: index})
            y = np.asarray(da.values, dtype=float) * scale
            if not np.isfinite(y).any():
                continue
            traces.append({
                "type": "scatter", "mode": "lines", "x": _clean(t[::k]),
                "y": _clean(y[::k]), "name": f"{labels.get(v, v)}: {what}",
                "legendgroup": v, "meta": v,
                "line": {"color": color, "dash": dash, "width": 1.5},
                "hovertemplate": f"{html.escape(v)} {what}: %{{y:.4g}} at t = %{{x:.4g}} s"
                                 "<extra></extra>"})
    return traces


def _fig(title: str, ylabel: str, traces: list[dict]) -> dict:
    return {"data": traces, "layout": {
        "title": {"text": html.escape(title)}, "height": 420,
        "xaxis": {"title": {"text": "time [s]"}}, "yaxis": {"title": {"text": ylabel}},
        "legend": {"font": {"size": 10}}, "margin": {"t": 50, "b": 50},
        "hovermode": "closest"}}


def run_figures(ds) -> list[tuple[str, dict]]:
    """(id, plotly figure dict) of a run: joints, forces, faults and estimates, pressures,
    valve inputs."""
    deg = 180.0 / math.pi
    labels = _labels(ds)
    figs: list[tuple[str, dict]] = []
    joints = [str(j) for j in ds["joint"].values] if "joint" in ds.coords else []
    for j, name in enumerate(joints):
        figs.append((f"joint-{name}", _fig(
            f"{name}: joint angle", "angle [deg]",
            _traces_for(ds, [("q_desired", "desired", deg, "solid"),
                             ("q_measured", "measured", deg, "dash"),
                             ("q", "real", deg, "dashdot"),
                             ("q_est", "estimated real", deg, "dot")], "joint", j, labels))))
    axes = [str(a) for a in ds["axis"].values] if "axis" in ds.coords else []
    for a, name in enumerate(axes):
        sigs = ["force_desired", "force", "force_measured"]
        if any(s in ds and np.nanmax(np.abs(ds[s].isel(axis=a).values), initial=0) > 0
               for s in sigs):
            figs.append((f"force-{name}", _fig(
                f"contact force along {name}", "force [N]",
                _traces_for(ds, [("force_desired", "desired", 1.0, "solid"),
                                 ("force_measured", "measured", 1.0, "dash"),
                                 ("force", "real", 1.0, "dashdot"),
                                 ("force_est", "estimated real", 1.0, "dot")], "axis", a,
                            labels))))
    for j, name in enumerate(joints):
        figs.append((f"fault-encoder-{name}", _fig(
            f"{name}: encoder fault and estimate", "fault [deg]",
            _traces_for(ds, [("fault_encoder", "true fault", deg, "solid"),
                             ("fault_encoder_est", "estimated fault", deg, "dot")],
                        "joint", j, labels))))
    for a, name in enumerate(axes):
        if "fault_force" in ds and (np.nanmax(np.abs(ds["fault_force"].isel(axis=a).values),
                                              initial=0) > 0):
            figs.append((f"fault-force-{name}", _fig(
                f"force-sensor fault along {name} and estimate", "fault [N]",
                _traces_for(ds, [("fault_force", "true fault", 1.0, "solid"),
                                 ("fault_force_est", "estimated fault", 1.0, "dot")],
                            "axis", a, labels))))
    for j, name in enumerate(joints):
        figs.append((f"pressure-{name}", _fig(
            f"{name}: chamber pressures", "pressure [MPa]",
            _traces_for(ds, [("p1", "p1", 1e-6, "solid"), ("p2", "p2", 1e-6, "dash")],
                        "joint", j, labels))))
    for j, name in enumerate(joints):
        figs.append((f"valve-{name}", _fig(
            f"{name}: valve input", "u [V]",
            _traces_for(ds, [("u", "valve input", 1.0, "solid")], "joint", j, labels))))
    return [(i, f) for i, f in figs if f["data"]]


def _labels(ds) -> dict[str, str]:
    try:
        raw = json.loads(ds.attrs.get("variant_labels", "{}"))
    except (TypeError, ValueError):
        raw = {}
    return {str(v): str(raw.get(str(v), v)) for v in ds["variant"].values}


# ------------------------------------------------------------------------------ sweeps


def _collect_runs(root: Path) -> list[tuple[str, dict]]:
    runs = []
    for p in sorted(root.glob("*/metrics.json")) + sorted(root.glob("*/*/metrics.json")):
        try:
            runs.append((str(p.parent.relative_to(root)), json.loads(p.read_text())))
        except (OSError, ValueError):
            continue
    return runs


SCORE_KEYS = [(key, unit) for key, unit, _l, _t in CLAIMS] + [("joint_rmse_deg", "deg")]


def sweep_figures(runs: list[tuple[str, dict]]) -> list[tuple[str, dict]]:
    """The scoreboard heatmap (run:variant x metric, log10 colour) and, per metric, the
    distribution over runs for each variant class."""
    rows, z, text = [], [], []
    keys = [k for k, _ in SCORE_KEYS
            if any(_worst(m.get(k)) is not None for _, r in runs
                   for m in r.get("variants", {}).values())]
    per_class: dict[str, dict[str, list[float]]] = {k: {} for k in keys}
    for run, r in runs:
        for v, m in r.get("variants", {}).items():
            rows.append(f"{run}: {v}")
            zr, tr = [], []
            for k in keys:
                val = _worst(m.get(k))
                zr.append(None if val is None or val <= 0 else round(math.log10(val), 4))
                tr.append("-" if val is None else f"{val:.3g}")
                if val is not None:
                    per_class[k].setdefault(v, []).append(val)
            z.append(zr)
            text.append(tr)
    units = dict(SCORE_KEYS)
    heat = {"data": [{"type": "heatmap", "z": z, "x": [f"{k} [{units[k]}]" for k in keys],
                      "y": rows, "text": text, "texttemplate": "%{text}",
                      "colorscale": "RdYlGn", "reversescale": True,
                      "colorbar": {"title": {"text": "log10"}},
                      "hovertemplate": "%{y}<br>%{x}: %{text}<extra></extra>"}],
            "layout": {"title": {"text": "scoreboard (worst joint or axis)"},
                       "height": max(300, 30 * len(rows) + 150), "margin": {"l": 220}}}
    figs = [("scoreboard", heat)]
    for k in keys:
        traces = [{"type": "box", "y": vals, "name": v, "meta": v, "boxpoints": "all",
                   "marker": {"color": VARIANT_COLORS[i % len(VARIANT_COLORS)]}}
                  for i, (v, vals) in enumerate(sorted(per_class[k].items()))]
        figs.append((f"dist-{k}", {"data": traces, "layout": {
            "title": {"text": f"{k} per class"}, "height": 360,
            "yaxis": {"title": {"text": f"{k} [{units[k]}]"}, "type": "log"}}}))
    return figs


# ------------------------------------------------------------------------------ page


def _metrics_table(metrics: dict, scenario: dict | None) -> str:
    ver = verdicts(metrics, scenario)
    head = "".join(f"<th>{html.escape(k)} [{u}]<br><small>claim &lt; {lim:g}: "
                   f"{html.escape(t)}</small></th>" for k, u, lim, t in CLAIMS)
    rows = []
    for v, m in metrics.get("variants", {}).items():
        cells = []
        for k, _u, _lim, _t in CLAIMS:
            val = m.get(k)
            shown = ("-" if val is None else " / ".join(
                "-" if x is None else f"{x:.4g}" for x in (val if isinstance(val, list)
                                                           else [val])))
            verdict = ver[v][k]
            cells.append(f'<td class="{verdict.replace(" ", "-")}">{html.escape(shown)}'
                         f"<br><b>{verdict}</b></td>")
        rows.append(f"<tr><td>{html.escape(v)}</td><td>{html.escape(str(m.get('status')))}"
                    f"</td>{''.join(cells)}</tr>")
    return (f'<table id="metrics"><tr><th>variant</th><th>status</th>{head}</tr>'
            f"{''.join(rows)}</table>")


PAGE = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>
body {{ font-family: sans-serif; margin: 1.5em; max-width: 1300px; }}
table {{ border-collapse: collapse; font-size: 0.9em; }}
td, th {{ border: 1px solid #bbb; padding: 0.3em 0.6em; vertical-align: top; }}
td.met {{ background: #d8f3d8; }} td.not-met {{ background: #f8d7d7; }}
pre {{ background: #f4f4f4; padding: 0.8em; overflow-x: auto; font-size: 0.85em; }}
.fig {{ border-top: 1px solid #ddd; }}
#toggles label {{ margin-right: 1.2em; }}
</style>
<script>{plotly_js}</script>
</head><body>
<h1>{title}</h1>
<p>{subtitle}</p>
{body}
<script>
const FIGS = {figs_json};
function setVariant(v, on) {{
  for (const [id, fig] of Object.entries(FIGS)) {{
    const gd = document.getElementById(id);
    const idx = [];
    gd.data.forEach((t, i) => {{ if (t.meta === v) idx.push(i); }});
    if (idx.length) Plotly.restyle(gd, {{visible: on ? true : false}}, idx);
  }}
}}
Promise.all(Object.entries(FIGS).map(([id, fig]) =>
  Plotly.newPlot(id, fig.data, fig.layout, {{responsive: true, displaylogo: false}})))
  .then(() => {{
    document.querySelectorAll('#toggles input').forEach(cb =>
      cb.addEventListener('change', () => setVariant(cb.value, cb.checked)));
    window.hydroftcReady = true;
  }});
</script>
</body></html>
"""


def _page(title: str, subtitle: str, sections: list[str], figs: list[tuple[str, dict]],
          variants: list[str], tail: list[str] | None = None) -> str:
    from plotly.offline import get_plotlyjs

    toggles = ""
    if variants:
        toggles = ('<div id="toggles"><b>variants:</b> ' + "".join(
            f'<label><input type="checkbox" value="{html.escape(v)}" checked> '
            f"{html.escape(v)}</label>" for v in variants) + "</div>")
    divs = "".join(f'<div class="fig" id="{html.escape(i)}"></div>' for i, _ in figs)
    body = ("\n".join(sections) + toggles + f'<h2>Figures</h2><div id="figures">{divs}</div>'
            + "".join(tail or []))
    figs_json = json.dumps(dict(figs), allow_nan=False).replace("</", "<\\/")
    return PAGE.format(title=html.escape(title), subtitle=subtitle, body=body,
                       plotly_js=get_plotlyjs(), figs_json=figs_json)


def _pre(title: str, text: str) -> str:
    return f"<h2>{html.escape(title)}</h2><pre>{html.escape(text)}</pre>"


def write_report(out_dir: str | Path, *, ds=None, metrics: dict | None = None) -> Path:
    """Write ``out_dir/report.html`` (atomically) and return its path.

    A run folder (``results.nc`` + ``metrics.json``, or ``ds`` and ``metrics`` given) gets
    the run report; a folder of runs (``*/metrics.json``: a sweep or a benchmark) the
    scoreboard report. Raises `ReportError` when neither is there.
    """
    import tomllib

    import xarray as xr

    out = Path(out_dir)
    if ds is None and (out / "results.nc").exists():
        if metrics is None and not (out / "metrics.json").exists():
            raise ReportError(f"OUT_DIR: {str(out)!r} has results.nc but no metrics.json "
                              "(an unfinished run)")
        try:
            ds = xr.load_dataset(out / "results.nc", engine="h5netcdf")
        except (OSError, ValueError) as err:
            raise ReportError(f"OUT_DIR: results.nc cannot be read ({err})") from None
    if ds is not None:
        if metrics is None:
            try:
                metrics = json.loads((out / "metrics.json").read_text())
            except (OSError, ValueError) as err:
                raise ReportError(f"OUT_DIR: metrics.json cannot be read ({err})") from None
        prov = {k: v for k, v in (metrics.get("provenance") or {}).items()
                if k != "scenario_toml"}  # the scenario has its own section
        try:
            prov_full = json.loads(ds.attrs.get("provenance", "{}"))
        except (TypeError, ValueError):
            prov_full = {}
        sc_text = prov_full.get("scenario_toml") or (
            (out / "scenario.toml").read_text() if (out / "scenario.toml").exists() else "")
        try:
            scenario = tomllib.loads(sc_text) if sc_text else None
        except tomllib.TOMLDecodeError:
            scenario = None
        figs = run_figures(ds)
        variants = [str(v) for v in ds["variant"].values]
        warn = metrics.get("warnings") or []
        sections = [
            "<h2>Metrics and verdicts against the paper's claims</h2>",
            _metrics_table(metrics, scenario),
            ("<h3>Warnings</h3><ul>" + "".join(f"<li>{html.escape(w)}</li>" for w in warn)
             + "</ul>") if warn else "",
        ]
        tail = [_pre("Scenario (resolved)", sc_text),
                _pre("Provenance", json.dumps(prov, indent=2))]
        subtitle = (f"status <b>{html.escape(str(metrics.get('status')))}</b>, dt "
                    f"{metrics.get('dt')} s, t_end {metrics.get('t_end')} s")
        page = _page(f"hydroftc report: {metrics.get('scenario', out.name)}", subtitle,
                     sections, figs, variants, tail)
    else:
        runs = _collect_runs(out)
        if not runs:
            raise ReportError(f"OUT_DIR: {str(out)!r} has no results.nc and no */metrics.json "
                              "(not a run, sweep or benchmark folder)")
        figs = sweep_figures(runs)
        classes = sorted({v for _, r in runs for v in r.get("variants", {})})
        sections = [f"<p>{len(runs)} runs.</p>"]
        page = _page(f"hydroftc report: {out.name}", "sweep / benchmark", sections, figs,
                     classes)
    return write_text_atomic(out / "report.html", page)

"""Issue 13 item 1 targets per fault class, from a `hydroftc bench faults` folder (hybrid runs).

    python examples/issue13_targets.py out/v2-c1-nominal [ESTIMATOR]

Prints a markdown table: runs, diverged, fault-estimate and tracking RMS within
max(0.5 deg, 5 % of the peak), detection in time (abrupt 20 ms, slow 1 s after 3 x the gate),
runs with false alarms, force-fault RMS <= 0.5 N and force RMS <= 1.5 N (docs/estimators.md).
"""
import json, sys, glob, math
import numpy as np
from collections import defaultdict
THR = 0.3  # deg: the gate max(6 x 0.05, 0.3)
EST = sys.argv[2] if len(sys.argv) > 2 else "hybrid"
def peak(cls, f, t_end):
    m = abs(f.get("magnitude", 0.0))
    if cls == "enc_drift": return m * (t_end - f["onset_s"])
    if cls == "enc_gain": return m * 75.0
    if cls == "enc_noise": return 3 * m
    if cls == "enc_stuck": return 0.0
    return m
def t_exceed(cls, f):
    m = abs(f.get("magnitude", 0.0)); lim = 3 * THR
    if cls == "enc_ramp": return lim / (m / f["duration_s"]) if m > lim else None
    if cls == "enc_drift": return lim / m
    return 0.0
rows = defaultdict(list)
for fn in glob.glob(sys.argv[1] + "/points/*.json"):
    d = json.load(open(fn)); v = d["values"]; cls = v["meta.class"]
    m = d["metrics"]; t_end = m["t_end"] if m else None
    vm = m["variants"][EST] if m else None
    rows[cls].append((v, vm, t_end))
print(f"| class | runs | diverged | fault-est RMS ok | tracking ok | median fault-est RMS | median tracking RMS | detected in time | median delay s | false alarms (runs with any) | force-fault RMS ok | force RMS ok |")
print("|" + "---|" * 12)
for cls in sorted(rows):
    R = rows[cls]; n = len(R); div = 0; fok = []; tok = []; fr = []; tr = []; det = []; dl = []; fa = 0; ffok = []; frok = []
    for v, vm, t_end in R:
        if vm is None or vm["status"] != "ok": div += 1; continue
        if vm["false_alarms_total"]: fa += 1
        faults = v["faults"]
        if faults and faults[0]["sensor"] == "encoder":
            chans = [f["channel"] for f in faults]
            pk = max(peak(cls, f, t_end) for f in faults)
            bound = max(0.5, 0.05 * pk)
            fe = max(vm["fault_estimate_rmse_deg"][c] for c in chans)
            te = max(x for x in vm["joint_rmse_after_fault_deg"] if x is not None)
            fok.append(fe <= bound); tok.append(te <= bound); fr.append(fe); tr.append(te)
            dts = [vm["detection_time_s"][c] for c in chans]
            if any(x is None for x in dts): det.append(False); continue
            dt = max(dts); dl.append(dt)
            if cls in ("enc_ramp", "enc_drift", "enc_at_t0"):
                te_ = t_exceed(cls, faults[0]); det.append(te_ is not None and dt <= te_ + 1.0)
            elif cls in ("enc_noise", "enc_sinusoid", "enc_stuck"):
                det.append(dt <= 1.0)
            else:
                det.append(dt <= 0.02)
        elif faults and faults[0]["sensor"] == "force":
            ffok.append(vm["force_fault_estimate_rmse_N"] is not None and vm["force_fault_estimate_rmse_N"] <= 0.5)
            frok.append(vm["force_rmse_N"] is not None and vm["force_rmse_N"] <= 1.5)
            fr.append(vm["force_fault_estimate_rmse_N"]); tr.append(vm["force_rmse_N"])
            dl.append(vm["force_detection_time_s"] if vm["force_detection_time_s"] is not None else np.nan)
        else:
            if vm.get("force_rmse_N") is not None: tr.append(vm["force_rmse_N"]); frok.append(vm["force_rmse_N"] <= 1.5)
    f = lambda L: f"{sum(L)}/{len(L)}" if L else "-"
    med = lambda L: f"{np.nanmedian(L):.3g}" if L else "-"
    print(f"| {cls} | {n} | {div} | {f(fok)} | {f(tok)} | {med(fr)} | {med(tr)} | {f(det)} | {med(dl)} | {fa} | {f(ffok)} | {f(frok)} |")

"""Issue 13's targets per fault class, from a `hydroftc bench faults` output folder.

    python examples/issue13_targets.py out/bench-case1 [ESTIMATOR]

Prints a markdown table per class: runs, diverged, fault-estimate and tracking RMS within
max(0.5 deg, 5 % of the fault's peak), detection in time (abrupt: 20 ms; slow: 1 s after
the fault exceeds 3 x the detection gate), runs with false alarms, force-fault RMS <= 0.5 N
and force RMS <= 1.5 N (docs/estimators.md). It reads the point files' metrics only.
"""

from __future__ import annotations

import glob
import json
import sys
from collections import defaultdict

import numpy as np

GATE_DEG = 0.3  # the hybrid's encoder gate max(6 x 0.05 deg, 0.3 deg)
SLOW = ("enc_ramp", "enc_drift", "enc_at_t0")
SECOND_SCALE = ("enc_noise", "enc_sinusoid", "enc_stuck")  # flagged within 1 s


def fault_peak(cls: str, f: dict, t_end: float) -> float:
    """The largest |fault| of the run, deg (gain: at the case-1 path's ~75 deg)."""
    m = abs(f.get("magnitude", 0.0))
    if cls == "enc_drift":
        return m * (t_end - f["onset_s"])
    if cls == "enc_gain":
        return m * 75.0
    if cls == "enc_noise":
        return 3.0 * m
    return 0.0 if cls == "enc_stuck" else m


def time_to_exceed(cls: str, f: dict) -> float | None:
    """Seconds after the onset at which the fault exceeds 3 x the gate (None: never)."""
    m = abs(f.get("magnitude", 0.0))
    lim = 3.0 * GATE_DEG
    if cls == "enc_ramp":
        return lim / (m / f["duration_s"]) if m > lim else None
    if cls == "enc_drift":
        return lim / m
    return 0.0


def _frac(flags: list) -> str:
    return f"{sum(flags)}/{len(flags)}" if flags else "-"


def _median(values: list) -> str:
    return f"{np.nanmedian(values):.3g}" if values else "-"


def class_row(cls: str, runs: list) -> str:
    """One markdown row for the runs ``[(values, variant metrics, t_end)]`` of a class."""
    diverged = false_alarm_runs = 0
    fault_ok, track_ok, fault_rms, track_rms, in_time, delays = [], [], [], [], [], []
    force_fault_ok, force_ok = [], []
    for values, vm, t_end in runs:
        if vm is None or vm["status"] != "ok":
            diverged += 1
            continue
        false_alarm_runs += bool(vm["false_alarms_total"])
        faults = values["faults"]
        sensor = faults[0]["sensor"] if faults else None
        if sensor == "encoder":
            chans = [f["channel"] for f in faults]
            bound = max(0.5, 0.05 * max(fault_peak(cls, f, t_end) for f in faults))
            fe = max(vm["fault_estimate_rmse_deg"][c] for c in chans)
            te = max(x for x in vm["joint_rmse_after_fault_deg"] if x is not None)
            fault_ok.append(fe <= bound)
            track_ok.append(te <= bound)
            fault_rms.append(fe)
            track_rms.append(te)
            detections = [vm["detection_time_s"][c] for c in chans]
            if any(x is None for x in detections):
                in_time.append(False)
                continue
            delay = max(detections)
            delays.append(delay)
            if cls in SLOW:
                t_ex = time_to_exceed(cls, faults[0])
                in_time.append(t_ex is not None and delay <= t_ex + 1.0)
            else:
                in_time.append(delay <= (1.0 if cls in SECOND_SCALE else 0.02))
        elif sensor == "force":
            ffe, fe = vm["force_fault_estimate_rmse_N"], vm["force_rmse_N"]
            force_fault_ok.append(ffe is not None and ffe <= 0.5)
            force_ok.append(fe is not None and fe <= 1.5)
            fault_rms.append(ffe)
            track_rms.append(fe)
            d = vm["force_detection_time_s"]
            delays.append(d if d is not None else np.nan)
        elif vm.get("force_rmse_N") is not None:
            track_rms.append(vm["force_rmse_N"])
            force_ok.append(vm["force_rmse_N"] <= 1.5)
    return (f"| {cls} | {len(runs)} | {diverged} | {_frac(fault_ok)} | {_frac(track_ok)} | "
            f"{_median(fault_rms)} | {_median(track_rms)} | {_frac(in_time)} | "
            f"{_median(delays)} | {false_alarm_runs} | {_frac(force_fault_ok)} | "
            f"{_frac(force_ok)} |")


def main(argv: list[str]) -> int:
    folder = argv[0]
    estimator = argv[1] if len(argv) > 1 else "hybrid"
    by_class: dict[str, list] = defaultdict(list)
    for fn in glob.glob(folder + "/points/*.json"):
        with open(fn) as fh:
            d = json.load(fh)
        m = d["metrics"]
        by_class[d["values"]["meta.class"]].append(
            (d["values"], m["variants"][estimator] if m else None, m["t_end"] if m else None))
    print("| class | runs | diverged | fault-est RMS ok | tracking ok | median fault-est RMS "
          "| median tracking RMS | detected in time | median delay s | runs with false alarms "
          "| force-fault RMS ok | force RMS ok |")
    print("|" + "---|" * 12)
    for cls in sorted(by_class):
        print(class_row(cls, by_class[cls]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

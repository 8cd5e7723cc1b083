"""Issue 13's targets per fault class, from a `hydroftc bench faults` output folder.

    python examples/issue13_targets.py out/bench-case1 [ESTIMATOR]

Prints a markdown table per class: runs, diverged, fault-estimate and tracking RMS within
max(0.5 deg, 5 % of the fault's peak), detection in time (abrupt: 20 ms; slow: 1 s after
the fault exceeds 3 x the detection gate), runs with false alarms, force-fault RMS <= 0.5 N
and force RMS <= 1.5 N (docs/estimators.md). It reads the point files only: their metrics
and their scenario, from which it takes

- the hybrid's encoder gate ``max(6 sd, 0.3 deg)`` with the sd the estimators assume
  (``estimator_assumptions.encoder_noise_deg``);
- a gain fault's peak, ``|g|`` times the largest ``|q_d|`` of the faulty joint's reference
  from the onset to the end (joint mode; in task mode, where the joint path comes from the
  IK, it falls back to 75 deg, case 1's peak, and says so on stderr).

A slow fault (ramp, drift, at t = 0) that never exceeds 3 x the gate before the end of the
run has no detection deadline: it is left out of "detected in time" (the column counts the
runs it applies to).
"""

from __future__ import annotations

import glob
import json
import sys
from collections import defaultdict

import numpy as np

K_SIGMA, GATE_MIN_DEG = 6.0, 0.3  # the hybrid's encoder gate max(6 sd, 0.3 deg)
FALLBACK_PEAK_DEG = 75.0  # case 1's path peak (45 + 30 deg), for task-mode runs
SLOW = ("enc_ramp", "enc_drift", "enc_at_t0")
SECOND_SCALE = ("enc_noise", "enc_sinusoid", "enc_stuck")  # flagged within 1 s


def gate_deg(scenario: dict) -> float:
    """The hybrid's encoder gate for the noise the run's estimators assume, deg."""
    sd = (scenario.get("estimator_assumptions") or {}).get("encoder_noise_deg", 0.0127)
    return max(K_SIGMA * sd, GATE_MIN_DEG)


_WARNED = []


def path_peak_deg(scenario: dict, channel: int, onset: float, t_end: float) -> float:
    """The largest |q_d| of joint `channel` from `onset` to `t_end`, deg (joint mode)."""
    from hydroftc.control.trajectories import evaluate, reference_channels
    from hydroftc.scenario import parse_scenario

    sc = parse_scenario(scenario)
    if sc.trajectory.mode != "joint":
        if not _WARNED:
            _WARNED.append(True)
            print(f"task mode: gain-fault peak taken as {FALLBACK_PEAK_DEG} deg",
                  file=sys.stderr)
        return FALLBACK_PEAK_DEG
    ts = np.linspace(onset, t_end, 2001)
    q = evaluate(reference_channels(sc.trajectory)[channel], ts)[:, 0]
    return float(np.rad2deg(np.max(np.abs(q))))


def fault_peak(cls: str, f: dict, t_end: float, scenario: dict | None = None) -> float:
    """The largest |fault| of the run, deg (gain: |g| times the faulty joint's path peak)."""
    m = abs(f.get("magnitude", 0.0))
    if cls == "enc_drift":
        return m * (t_end - f["onset_s"])
    if cls == "enc_gain":
        peak = FALLBACK_PEAK_DEG if scenario is None else path_peak_deg(
            scenario, f["channel"], f["onset_s"], t_end)
        return m * peak
    if cls == "enc_noise":
        return 3.0 * m
    return 0.0 if cls == "enc_stuck" else m


def time_to_exceed(cls: str, f: dict, gate: float = GATE_MIN_DEG) -> float | None:
    """Seconds after the onset at which the fault exceeds 3 x the gate (None: never)."""
    m = abs(f.get("magnitude", 0.0))
    lim = 3.0 * gate
    if cls == "enc_ramp":
        return lim / (m / f["duration_s"]) if m > lim else None
    if cls == "enc_drift":
        return lim / m if m > 0 else None
    return 0.0


def _frac(flags: list) -> str:
    return f"{sum(flags)}/{len(flags)}" if flags else "-"


def _median(values: list) -> str:
    return f"{np.nanmedian(values):.3g}" if values else "-"


def class_row(cls: str, runs: list) -> str:
    """One markdown row for the runs ``[(values, variant metrics, t_end, scenario)]`` of a
    class."""
    diverged = false_alarm_runs = 0
    fault_ok, track_ok, fault_rms, track_rms, in_time, delays = [], [], [], [], [], []
    force_fault_ok, force_ok = [], []
    for values, vm, t_end, scenario in runs:
        if vm is None or vm["status"] != "ok":
            diverged += 1
            continue
        false_alarm_runs += bool(vm["false_alarms_total"])
        faults = values["faults"]
        sensor = faults[0]["sensor"] if faults else None
        if sensor == "encoder":
            chans = [f["channel"] for f in faults]
            bound = max(0.5, 0.05 * max(fault_peak(cls, f, t_end, scenario) for f in faults))
            fe = max(vm["fault_estimate_rmse_deg"][c] for c in chans)
            te = max(x for x in vm["joint_rmse_after_fault_deg"] if x is not None)
            fault_ok.append(fe <= bound)
            track_ok.append(te <= bound)
            fault_rms.append(fe)
            track_rms.append(te)
            t_ex = time_to_exceed(cls, faults[0], gate_deg(scenario)) if cls in SLOW \
                else 0.0
            detections = [vm["detection_time_s"][c] for c in chans]
            missed = any(x is None for x in detections)
            if not missed:
                delays.append(max(detections))
            if t_ex is None or faults[0]["onset_s"] + t_ex > t_end:
                continue  # a slow fault that never reaches 3 x the gate: no deadline
            if missed:
                in_time.append(False)
                continue
            delay = max(detections)
            if cls in SLOW:
                in_time.append(delay <= t_ex + 1.0)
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
            (d["values"], m["variants"][estimator] if m else None,
             m["t_end"] if m else None, d.get("scenario") or {}))
    print("| class | runs | diverged | fault-est RMS ok | tracking ok | median fault-est RMS "
          "| median tracking RMS | detected in time | median delay s | runs with false alarms "
          "| force-fault RMS ok | force RMS ok |")
    print("|" + "---|" * 12)
    for cls in sorted(by_class):
        print(class_row(cls, by_class[cls]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

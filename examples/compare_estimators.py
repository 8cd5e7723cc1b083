"""Comparison study of the fault estimators (docs/estimators.md).

Runs case 1 / case 2 and their perturbations with every estimator and prints one markdown
table: tracking RMS after the fault onset + 1 s, fault-estimate RMS, detection time,
failures. Regenerate the table in docs/estimators.md with

    .venv/bin/python examples/compare_estimators.py --workers 2 > out/compare.md

(about 25 minutes on 2 cores).
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor

ESTIMATORS = {
    "no estimation": {"estimator": "paper_eso", "feedback": "measured"},
    "paper ESO, true state": {"estimator": "paper_eso", "feedback": "estimated",
                              "model_state": "true"},
    "paper ESO, estimated state": {"estimator": "paper_eso", "feedback": "estimated",
                                   "model_state": "estimated"},
    "jump-hold (ours)": {"estimator": "jump_hold", "feedback": "estimated"},
    "gravity EKF (ours)": {"estimator": "gravity_ekf", "feedback": "estimated"},
}


def _step(channel, onset, mag, **kw):
    return {"sensor": "encoder", "channel": channel, "kind": "step", "onset_s": onset,
            "magnitude": mag, **kw}


CASES = {
    "case 1 (paper)": ("case1", {}, 22.0),
    "case 1, masses +10 %": ("case1", {"model_mismatch.mass_scale": 1.1}, 14.0),
    "case 1, masses -10 %": ("case1", {"model_mismatch.mass_scale": 0.9}, 14.0),
    "case 1, leakage x2": ("case1", {"model_mismatch.leakage_scale": 2.0}, 14.0),
    "case 1, bulk modulus -20 %": ("case1", {"model_mismatch.bulk_modulus_scale": 0.8}, 14.0),
    "case 1, encoder noise 0.05 deg": ("case1", {"noise.encoder_deg": 0.05}, 14.0),
    "case 1, 2 deg fault": ("case1", {"faults": [_step(0, 10.0, 2.0)]}, 14.0),
    "case 1, 20 deg fault": ("case1", {"faults": [_step(0, 10.0, 20.0)]}, 14.0),
    "case 1, onset at rest (11.25 s)": ("case1", {"faults": [_step(0, 11.25, 10.0)]}, 15.0),
    "case 1, ramp 10 deg over 2 s": ("case1", {"faults": [
        {"sensor": "encoder", "channel": 0, "kind": "ramp", "onset_s": 10.0,
         "magnitude": 10.0, "duration_s": 2.0}]}, 16.0),
    "case 1, drift 1 deg/s": ("case1", {"faults": [
        {"sensor": "encoder", "channel": 0, "kind": "drift", "onset_s": 10.0,
         "magnitude": 1.0, "end_s": 14.0}]}, 16.0),
    "weak pose (link 2 near horizontal)": ("case1", {
        "trajectory.joint.0.offset_deg": 5.0, "trajectory.joint.0.amplitude_deg": 5.0,
        "faults": [_step(0, 10.0, 10.0)]}, 14.0),
    "case 2 (paper)": ("case2", {}, 20.0),
}


def run_one(job):
    from hydroftc import load_scenario, simulate
    from hydroftc.analysis.metrics import compute_metrics

    case, est = job
    name, changes, t_end = CASES[case]
    sc = load_scenario(name)
    variants = {"v": {"label": est, **ESTIMATORS[est]}}
    sc = sc.replace(variants=variants, **changes)
    ds = simulate(sc, t_end=t_end)
    m = compute_metrics(ds)["variants"]["v"]
    return case, est, m


def _fmt(x, digits=3):
    if x is None:
        return "-"
    if isinstance(x, list):
        vals = [v for v in x if v is not None]
        return "-" if not vals else f"{max(vals):.{digits}g}"
    return f"{x:.{digits}g}"


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", default=None, help="also write the raw metrics here")
    a = p.parse_args()
    jobs = [(c, e) for c in CASES for e in ESTIMATORS]
    with ProcessPoolExecutor(a.workers) as ex:
        results = list(ex.map(run_one, jobs))
    if a.json:
        with open(a.json, "w") as fh:
            json.dump([{"case": c, "estimator": e, "metrics": m} for c, e, m in results], fh,
                      indent=1)
    print("| case | estimator | tracking RMS after onset + 1 s [deg] | encoder-fault "
          "estimate RMS [deg] | force RMS [N] | force-fault estimate RMS [N] | detection "
          "[s] | false alarms | failure |")
    print("|---|---|---|---|---|---|---|---|---|")
    for c, e, m in results:
        track = m.get("joint_rmse_after_own_fault_deg") or m.get("joint_rmse_deg")
        fails = []
        if m["status"] != "ok":
            fails.append("diverged")
        t = [v for v in (track or []) if v is not None]
        if m.get("force_rmse_N") is not None:  # contact case: the paper's Figs. 8-9 claims
            if m["force_rmse_N"] > 1.5:
                fails.append("force > 1.5 N")
            ff = m.get("force_fault_estimate_rmse_N")
            if ff is not None and ff > 0.5:
                fails.append("force-fault estimate > 0.5 N")
        elif t and max(t) > 0.5:
            fails.append("tracking > 0.5 deg")
        fe = [v for v in (m.get("fault_estimate_rmse_deg") or []) if v is not None]
        if fe and max(fe) > 0.5:
            fails.append("estimate > 0.5 deg")
        det = m.get("detection_time_s")
        det_s = "-" if not det or all(v is None for v in det) else _fmt(
            [v for v in det if v is not None])
        name = e + (" [oracle]" if m.get("oracle") else "")  # reads the plant's true state
        print(f"| {c} | {name} | {_fmt(track)} | {_fmt(m.get('fault_estimate_rmse_deg'))} | "
              f"{_fmt(m.get('force_rmse_N'))} | {_fmt(m.get('force_fault_estimate_rmse_N'))} "
              f"| {det_s} | {m.get('false_alarms_total', '-')} | {', '.join(fails) or 'none'} |")


if __name__ == "__main__":
    main()

"""Where a sweep point's time goes beyond the kernel (in-process, warm kernel).

    PYTHONPATH=src .venv/bin/python benchmarks/profile_sweep_point.py [T_END]

Six case-1 catalogue points (variant ``jump_hold``), each step of `run_point` and of the
client's file write timed alone; the first point also loads the kernel and xarray, so the
medians are over the other five.
"""

import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from hydroftc.analysis.metrics import compute_metrics
from hydroftc.bench import catalogue
from hydroftc.engine.runner import build_setup, run_variant, to_dataset
from hydroftc.scenario import parse_scenario
from hydroftc.sweeps import SweepSpec, _scenario_json, _write_result, expand


def main() -> None:
    t_end = float(sys.argv[1]) if len(sys.argv) > 1 else 10.0
    pts = catalogue("case1", runs=1, seed=0, t_end=t_end)
    spec = SweepSpec(base="case1", mode="list", points=pts, set={
        "time.t_end": t_end,
        "variants": {"jump_hold": {"estimator": "jump_hold", "feedback": "estimated"}}})
    points = expand(spec)
    tmp = Path(tempfile.mkdtemp())
    (tmp / "points").mkdir()
    rows = []
    for k, p in enumerate(points[:6]):
        T: dict[str, float] = {}

        def timed(name, f, *a, _T=T):
            t0 = time.perf_counter()
            r = f(*a)
            _T[name] = time.perf_counter() - t0
            return r

        js = timed("to_json", _scenario_json, p.scenario)
        sc = timed("parse", lambda s: parse_scenario(json.loads(s)), js)
        setup = timed("build_setup", build_setup, sc)
        res = timed("run_variant", lambda s: {n: run_variant(s, n) for n in s.inputs}, setup)
        T["kernel"] = sum(r["wall_time_s"] for r in res.values())
        ds = timed("to_dataset", to_dataset, setup, res)
        m = timed("metrics", compute_metrics, ds)
        timed("write", _write_result, tmp, p, {"status": m["status"], "metrics": m,
                                               "message": "", "point_wall_time_s": 0.0,
                                               "traces": None})
        rows.append(T)
        print(k, p.values["meta.class"],
              " ".join(f"{a}={b * 1e3:.1f}ms" for a, b in T.items()), flush=True)
    med = {a: float(np.median([r[a] for r in rows[1:]])) for a in rows[0]}
    print("median (points 2..6):", " ".join(f"{a}={b * 1e3:.1f}ms" for a, b in med.items()))
    over = sum(v for a, v in med.items() if a not in ("kernel", "run_variant")) \
        + med["run_variant"] - med["kernel"]
    print(f"overhead beyond the kernel: {over * 1e3:.1f} ms "
          f"({100 * over / med['kernel']:.1f} % of the kernel's {med['kernel']:.2f} s)")


if __name__ == "__main__":
    main()

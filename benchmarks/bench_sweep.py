"""Sweep throughput: points per minute with 1 and 2 workers on the case-1 catalogue, and
the per-point overhead beyond the simulation itself.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_sweep.py [--runs R] [--t-end S]

Each point is one catalogue scenario (`hydroftc.bench.catalogue`, case 1) with one variant
(``jump_hold``). ``workers = 1`` runs the points in-process (no pool); ``workers = 2`` a
spawn-context process pool, pool start-up (imports, loading the compiled kernel from the
on-disk cache) included. The overhead per point is the point's wall time in its worker
(parse, set-up, kernel, metrics) minus the kernel's time (``wall_time_s`` of the metrics).
Output folders go to a temporary directory.
"""

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from hydroftc.bench import catalogue
from hydroftc.sweeps import SweepSpec, sweep


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=1, help="runs per fault class")
    ap.add_argument("--t-end", type=float, default=1.0)
    args = ap.parse_args()
    pts = catalogue("case1", runs=args.runs, seed=0, t_end=args.t_end)
    spec = SweepSpec(base="case1", mode="list", points=pts,
                     set={"time.t_end": args.t_end, "variants": {"jump_hold": {
                         "estimator": "jump_hold", "feedback": "estimated"}}})
    ppm = {}
    with tempfile.TemporaryDirectory() as tmp:
        for w in (1, 2):
            t0 = time.perf_counter()
            res = sweep(spec, Path(tmp) / f"w{w}", workers=w, log=lambda m: None)
            el = time.perf_counter() - t0
            ppm[w] = res.ran / el * 60
            tab = res.table
            sim = tab["wall_time_s"].to_numpy(float)
            point = tab["point_wall_time_s"].to_numpy(float)
            over = point - sim
            busy = point.sum() / (w * el)
            print(f"  workers busy {100 * busy:.0f} % of the elapsed time (pool start-up and "
                  f"dispatch are the rest); load average {os.getloadavg()[0]:.1f} on "
                  f"{os.cpu_count()} cores")
            print(f"  overhead per point: median {np.median(over):.3f} s, first point "
                  f"{over[0]:.3f} s (includes loading the kernel in a fresh worker)")
            print(f"workers={w}: {res.ran} points of {args.t_end:g} s in {el:.1f} s = "
                  f"{ppm[w]:.1f} points/min; kernel {sim.mean():.2f} s/point, "
                  f"overhead beyond it {over.mean():.3f} s/point "
                  f"({100 * over.mean() / sim.mean():.1f} % of this run"
                  + (f"; end to end {el / res.ran - sim.mean():.3f} s/point)" if w == 1
                     else ")"))
    print(f"parallel efficiency with 2 workers: {100 * ppm[2] / (2 * ppm[1]):.0f} %")


if __name__ == "__main__":
    main()

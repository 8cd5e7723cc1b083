"""Sweep throughput: points per minute with 1 and 2 workers on the case-1 catalogue, and
the per-point overhead beyond the simulation itself.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_sweep.py \
        [--runs R] [--t-end S] [--repeats K] [--configs 1:threads,2:threads,2:processes]

Each point is one catalogue scenario (`hydroftc.bench.catalogue`, case 1) with one variant
(``jump_hold``). Every measurement runs in a fresh interpreter (so each pays the loading
of the compiled kernel from numba's disk cache once, as a real sweep does), timed from the
`sweep` call to its return (expansion, runs, point files, tables); the configurations are
interleaved and repeated, and min and median are printed with the load average. A
configuration is ``workers:pool[:method]``: ``1:threads`` runs in the calling thread,
``2:threads`` two threads of one process (`hydroftc.engine.runner.iter_batch`, the kernel
releasing the GIL), ``2:processes`` a spawn-context pool of two processes (pool start-up
included), ``2:threads:prange`` one `run_batch` call per chunk of points (prange over the
runs; its subprocess gets NUMBA_NUM_THREADS = workers, the others 1).

CPU time (this process and the pool's processes, `resource.getrusage`) per point is
printed too: on a machine shared with other jobs the wall-clock efficiency measures the
free cores as much as hydroftc, while "CPU s/point with 1 worker / with 2" is the cost of
running in parallel (pool start-up, kernel loads, GIL waits), whatever the load.

Overhead per point: the point's wall time in its worker (set-up, kernel, Dataset, metrics)
minus the kernel's time (``wall_time_s``), as a median and a mean (the mean carries the
first point's kernel load); "end to end": ``(elapsed * workers - kernel time) / points``,
i.e. everything that is not the kernel, idle workers at the end of the sweep included.
Output folders go to a temporary directory.
"""

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _cpu() -> float:
    """CPU seconds of this process and of its finished children (the process pool)."""
    a = resource.getrusage(resource.RUSAGE_SELF)
    b = resource.getrusage(resource.RUSAGE_CHILDREN)
    return a.ru_utime + a.ru_stime + b.ru_utime + b.ru_stime


def one(args) -> None:
    import numpy as np

    from hydroftc.bench import catalogue
    from hydroftc.sweeps import SweepSpec, sweep

    pts = catalogue("case1", runs=args.runs, seed=0, t_end=args.t_end)
    spec = SweepSpec(base="case1", mode="list", points=pts,
                     set={"time.t_end": args.t_end, "variants": {"jump_hold": {
                         "estimator": "jump_hold", "feedback": "estimated"}}})
    with tempfile.TemporaryDirectory() as tmp:
        c0 = _cpu()
        t0 = time.perf_counter()
        res = sweep(spec, Path(tmp) / "o", workers=args.workers, pool=args.pool,
                    method=args.method, log=lambda m: None)
        el = time.perf_counter() - t0
        cpu = _cpu() - c0
    tab = res.table
    sim = tab["wall_time_s"].to_numpy(float)
    point = tab["point_wall_time_s"].to_numpy(float)
    over = point - sim
    print(json.dumps({"ran": res.ran, "elapsed": el, "ppm": res.ran / el * 60,
                      "kernel_mean": float(sim.mean()), "over_median": float(np.median(over)),
                      "over_mean": float(over.mean()), "over_first": float(over[0]),
                      "e2e": float((el * args.workers - sim.sum()) / res.ran),
                      "cpu_per_point": cpu / res.ran, "cpu_per_wall": cpu / el,
                      "load": os.getloadavg()[0]}))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=2, help="runs per fault class")
    ap.add_argument("--t-end", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--configs", default="1:threads,2:threads,2:processes")
    ap.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--workers", type=int, default=1, help=argparse.SUPPRESS)
    ap.add_argument("--pool", default="threads", help=argparse.SUPPRESS)
    ap.add_argument("--method", default="threads", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.one:
        one(args)
        return
    configs = []
    for c in args.configs.split(","):
        w, pool, *m = c.split(":")
        configs.append((int(w), pool, m[0] if m else "threads"))
    res: dict = {c: [] for c in configs}
    print(f"{args.runs} runs per class x 13 classes, t_end {args.t_end:g} s, "
          f"{os.cpu_count()} cores; {args.repeats} repeats, interleaved")
    for rep in range(args.repeats):
        for c in configs:
            w, pool, method = c
            up = os.getloadavg()[0]
            # numba threads only where prange uses them
            env = {**os.environ, "NUMBA_NUM_THREADS": str(w if method == "prange" else 1)}
            out = subprocess.run(
                [sys.executable, __file__, "--one", "--runs", str(args.runs), "--t-end",
                 str(args.t_end), "--workers", str(w), "--pool", pool, "--method", method],
                capture_output=True, text=True, check=True, env=env).stdout
            r = json.loads(out.strip().splitlines()[-1])
            r["load_before"] = up
            res[c].append(r)
            print(f"  rep {rep} {w}:{pool}:{method}: {r['ppm']:.1f} points/min, kernel "
                  f"{r['kernel_mean']:.3f} s/point, overhead median {r['over_median']:.3f}"
                  f" mean {r['over_mean']:.3f} s (first {r['over_first']:.3f}), end to end "
                  f"{r['e2e']:.3f} s/point; CPU {r['cpu_per_point']:.3f} s/point, "
                  f"{r['cpu_per_wall']:.2f} cores busy; load {up:.1f} -> {r['load']:.1f}",
                  flush=True)

    def stat(c, k):
        v = [r[k] for r in res[c]]
        return min(v), statistics.median(v), max(v)

    print("\nsummary (min / median / max over the repeats)")
    for c in configs:
        w, pool, method = c
        p, k = stat(c, "ppm"), stat(c, "kernel_mean")
        om, oa, e = stat(c, "over_median"), stat(c, "over_mean"), stat(c, "e2e")
        cp, cw = stat(c, "cpu_per_point"), stat(c, "cpu_per_wall")
        print(f"{w}:{pool}:{method}: points/min {p[0]:.1f} / {p[1]:.1f} / {p[2]:.1f}; "
              f"kernel s/point {k[0]:.3f} / {k[1]:.3f}; overhead per point median "
              f"{om[1]:.3f} s, mean {oa[1]:.3f} s ({100 * oa[1] / k[1]:.1f} % of the kernel),"
              f" end to end {e[1]:.3f} s ({100 * e[1] / k[1]:.1f} %); CPU s/point "
              f"{cp[0]:.3f} / {cp[1]:.3f}, cores busy {cw[1]:.2f} [medians]")
    base = [c for c in configs if c[0] == 1]
    if base:
        b = base[0]
        for c in configs:
            if c[0] > 1:
                med = stat(c, "ppm")[1] / (c[0] * stat(b, "ppm")[1])
                best = stat(c, "ppm")[2] / (c[0] * stat(b, "ppm")[2])
                pairs = [r["ppm"] / (c[0] * q["ppm"]) for r, q in zip(res[c], res[b],
                                                                       strict=True)]
                cpu = stat(b, "cpu_per_point")[0] / stat(c, "cpu_per_point")[0]
                print(f"parallel efficiency {c[0]}:{c[1]}:{c[2]} vs 1 worker: median/median "
                      f"{100 * med:.0f} %, max/max {100 * best:.0f} %, per repeat "
                      + ", ".join(f"{100 * x:.0f} %" for x in pairs)
                      + f"; in CPU time (min CPU s/point, 1 worker / this) {100 * cpu:.0f} %")


if __name__ == "__main__":
    main()

"""The batched kernel entry point `run_batch` (prange over whole runs): compile time it
adds and its disk-cache behaviour across processes.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_batch.py

Removes the cached `run_batch` of the case-1 generated kernel (not `run_loop`'s), then runs
two fresh interpreters one after the other; each builds a case-1 set-up (0.01 s horizon),
times the first `run_loop` call (loaded from the cache) and the first `run_batch` call (a
compile in the first interpreter, a cache load in the second) and prints both functions'
``stats.cache_hits`` / ``stats.cache_misses``. Throughput of prange against the thread
pool: ``benchmarks/bench_sweep.py --configs 1:threads,2:threads,2:threads:prange``.
"""

import json
import subprocess
import sys
import time
from pathlib import Path


def probe() -> None:
    import numba
    from numba.typed import List

    from hydroftc.engine import kernel as K
    from hydroftc.engine.runner import _buffers, build_setup
    from hydroftc.scenario import load_scenario

    sc = load_scenario("case1").replace(**{"time.t_end": 0.01})
    setup = build_setup(sc)
    names = list(setup.inputs)
    bufs = [_buffers(setup, setup.inputs[n]) for n in names]
    t0 = time.perf_counter()
    K.run_kernel(setup.inputs[names[0]], bufs[0], 0, 0, 0, setup.loop)
    t_loop = time.perf_counter() - t0
    inps, bl = List(), List()
    for n, b in zip(names, bufs, strict=True):
        inps.append(setup.inputs[n])
        bl.append(b)
    rows = __import__("numpy").zeros(len(names), dtype="int64")
    t0 = time.perf_counter()
    setup.batch(inps, bl, rows)
    t_batch = time.perf_counter() - t0

    def st(d):
        return {"hits": sum(d.stats.cache_hits.values()),
                "misses": sum(d.stats.cache_misses.values())}

    print(json.dumps({"first_run_loop_s": t_loop, "first_run_batch_s": t_batch,
                      "run_loop": st(setup.loop), "run_batch": st(setup.batch),
                      "cache_path": setup.batch._cache._cache_path,
                      "module": setup.batch.py_func.__module__,
                      "threads": numba.get_num_threads(),
                      "threading_layer": numba.threading_layer()}, default=str))


def main() -> None:
    if "--probe" in sys.argv:
        probe()
        return
    # find and remove run_batch's cache entries (a first probe loads/compiles everything)
    first = json.loads(subprocess.run([sys.executable, __file__, "--probe"], check=True,
                                      capture_output=True, text=True).stdout.splitlines()[-1])
    folder = Path(first["cache_path"])
    gone = [p for p in folder.glob(f"{first['module']}.run_batch-*")
            if p.suffix in (".nbi", ".nbc")]
    for p in gone:
        p.unlink()
    print(f"removed {len(gone)} cached run_batch files in {folder}")
    for label in ("compile run_batch", "load run_batch from the cache"):
        r = json.loads(subprocess.run([sys.executable, __file__, "--probe"], check=True,
                                      capture_output=True, text=True).stdout.splitlines()[-1])
        print(f"{label}: first run_loop call {r['first_run_loop_s']:.2f} s "
              f"(hits {r['run_loop']['hits']}, misses {r['run_loop']['misses']}); first "
              f"run_batch call {r['first_run_batch_s']:.2f} s (hits {r['run_batch']['hits']},"
              f" misses {r['run_batch']['misses']}); {r['threads']} numba threads, "
              f"layer {r['threading_layer']}")


if __name__ == "__main__":
    main()

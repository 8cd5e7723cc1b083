"""Where a cold compile of a case-1 run goes: numba's LLVM phases, per compiled function.

Run in a fresh interpreter with empty caches, e.g.::

    D=$(mktemp -d); HYDROFTC_KERNEL_BUILD=compile NUMBA_CACHE_DIR=$D/nb HYDROFTC_CACHE=$D/h \
        NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/profile_compile.py --top 15

Prints the process's CPU time, the thread CPU time of numba's codegen phases (function
passes on each new function's IR, the final module's passes after its callees are linked
in, machine code), the largest ones per function, and the size of ``run_loop``'s IR as
numba lowered it (before any LLVM pass) with its reference-count calls. A diagnostic: it
wraps private methods of ``numba.core.codegen`` (numba 0.68), which a numba release may
rename; the wrappers only time, they change nothing compiled.
"""

from __future__ import annotations

import argparse
import collections
import resource
import time

from numba.core import codegen as cg

PHASES = {  # method of numba's code library -> what it is
    "_optimize_functions": "function passes on a new function's IR",
    "_optimize_final_module": "module passes after linking the callees",
    "_finalize_specific": "machine code (MCJIT)",
}
total = collections.defaultdict(float)
per_function = collections.defaultdict(float)
raw_ir: list[str] = []


def _timed(cls, name):
    method = getattr(cls, name)

    def wrapper(self, *args, **kwargs):
        if name == "_optimize_functions" and self.name == "run_loop":
            raw_ir.append(str(args[0]))
        t0 = time.thread_time()
        try:
            return method(self, *args, **kwargs)
        finally:
            dt = time.thread_time() - t0
            total[name] += dt
            per_function[(name, self.name)] += dt

    setattr(cls, name, wrapper)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", default="case1")
    ap.add_argument("--variant", default="ftc_paper")
    ap.add_argument("--top", type=int, default=15)
    args = ap.parse_args()
    for name in ("_optimize_functions", "_optimize_final_module"):
        _timed(cg.CPUCodeLibrary, name)
    _timed(cg.JITCodeLibrary, "_finalize_specific")
    t0 = time.perf_counter()
    from hydroftc import load_scenario
    from hydroftc._jit import KERNEL_BUILD
    from hydroftc.engine.runner import build_setup, run_variant

    setup = build_setup(load_scenario(args.case), t_end=1e-3, variant=args.variant)
    run_variant(setup, args.variant)
    r = resource.getrusage(resource.RUSAGE_SELF)
    print(f"{args.case} {args.variant}, build {KERNEL_BUILD!r}: {time.perf_counter() - t0:.1f} s "
          f"wall, {r.ru_utime + r.ru_stime:.1f} s CPU (imports, code generation, compile, run)")
    for name, what in PHASES.items():
        print(f"  {total[name]:6.2f} s  {what}")
    print(f"largest {args.top} (thread CPU s, phase, function):")
    for (name, fn), dt in sorted(per_function.items(), key=lambda kv: -kv[1])[:args.top]:
        print(f"  {dt:6.2f}  {name:24s} {fn}")
    if raw_ir:
        big = max(raw_ir, key=len)
        print(f"run_loop as lowered by numba: {len(big) / 1e6:.1f} MB of IR, "
              f"{big.count(chr(10))} lines, {big.count('@NRT_incref')} incref and "
              f"{big.count('@NRT_decref')} decref calls")


if __name__ == "__main__":
    main()

"""Where a closed-loop step goes: `perf` samples of one variant's run, with numba's code named.

numba's JIT code has no symbols that `perf` can read, so this script writes the perf map
that `perf` looks for (``/tmp/perf-<pid>.map``): for every numba library loaded from the
on-disk cache it takes the object code, reads its function symbols and sizes with ``nm``,
and locates them with the library's ``get_pointer_to_function``. It then runs the loop
while ``perf record`` samples this process and prints the top of ``perf report``::

    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/profile_step.py [--scenario case1]
        [--variant ftc_paper] [--seconds 30] [--top 25]

Needs Linux ``perf`` (and permission to sample its own process) and binutils ``nm``.
A diagnostic: it wraps a private method of numba's code library (numba 0.68) to see the
object code, which a numba release may rename; nothing compiled changes. The first call
fills the caches (a cold compile); the profiled run loads them. This is how the reference
counting (41 % of a case-1 step) was found: docs/performance.md, "Sixth stop".
"""

from __future__ import annotations

import argparse
import collections
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time

from numba.core import codegen as _cg

_LIBRARIES = []  # (library, object code) of every library numba loads from its cache
_unserialize = _cg.CPUCodeLibrary._unserialize.__func__


def _recording_unserialize(cls, codegen, state):
    lib = _unserialize(cls, codegen, state)
    if state[1] == "object":
        _LIBRARIES.append((lib, state[2][0]))
    return lib


_cg.CPUCodeLibrary._unserialize = classmethod(_recording_unserialize)


def _symbols(obj: bytes) -> list[tuple[int, int, str]]:
    """(offset, size, name) of the functions defined in an object file's bytes."""
    with tempfile.NamedTemporaryFile(suffix=".o") as f:
        f.write(obj)
        f.flush()
        out = subprocess.run(["nm", "-S", "--defined-only", f.name], capture_output=True,
                             text=True, check=True).stdout
    syms = []
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[2] in "tTwW":
            syms.append((int(parts[0], 16), int(parts[1], 16), parts[3]))
    return syms


def write_perf_map() -> int:
    """Write /tmp/perf-<pid>.map for the libraries loaded so far; returns the symbols."""
    count = 0
    with open(f"/tmp/perf-{os.getpid()}.map", "w") as out:
        for lib, obj in _LIBRARIES:
            syms = _symbols(obj)
            # a symbol defined in several libraries (NRT helpers, linked-in callees)
            # resolves to one of them: the load address is the one most symbols agree on
            bases = collections.Counter()
            for off, _, name in syms:
                try:
                    bases[lib.get_pointer_to_function(name) - off] += 1
                except Exception:
                    continue
            if not bases:
                continue
            base = bases.most_common(1)[0][0]
            for off, size, name in syms:
                out.write(f"{base + off:x} {size:x} {name[:300]}\n")
                count += 1
    return count


def _short(sym: str) -> str:
    """numba's mangled name (``_ZN<len><part>...B<n>v<n>...``) as ``module.function``."""
    if not sym.startswith("_ZN"):
        return sym[:70]
    sym = re.split(r"B\d+v\d+", sym[3:])[0]
    parts = []
    while sym and sym[0].isdigit():
        m = re.match(r"\d+", sym)
        k = int(m.group())
        parts.append(sym[m.end():m.end() + k])
        sym = sym[m.end() + k:]
    parts = ["kernel" if p.startswith("hydroftc_kernel_") else p for p in parts]
    return ".".join(parts)[:70]


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="case1")
    ap.add_argument("--variant", default="ftc_paper")
    ap.add_argument("--seconds", type=float, default=30.0, help="simulated time")
    ap.add_argument("--top", type=int, default=25)
    args = ap.parse_args(argv)
    for tool in ("perf", "nm"):
        if shutil.which(tool) is None:
            sys.exit(f"profile_step: needs `{tool}` on PATH")

    from hydroftc import load_scenario
    from hydroftc.engine.runner import _buffers, build_setup

    def setup_and_load():
        setup = build_setup(load_scenario(args.scenario), t_end=args.seconds,
                            variant=args.variant)
        inp = setup.inputs[args.variant]
        setup.loop(inp, _buffers(setup, inp), 0, 0, 0)
        return setup, inp

    setup, inp = setup_and_load()
    if not any(lib.name.endswith("run_loop") for lib, _ in _LIBRARIES):
        # the kernel was compiled in this process, not loaded: again, from the caches
        subprocess.run([sys.executable, *sys.argv], check=True)
        return
    print(f"perf map: {write_perf_map()} symbols of {len(_LIBRARIES)} numba libraries")
    fd, data = tempfile.mkstemp(suffix=".perf.data")
    os.close(fd)
    buf = _buffers(setup, inp)
    rec = subprocess.Popen(["perf", "record", "-q", "-o", data, "-p", str(os.getpid())],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(0.5)  # perf attaches
    t0 = time.perf_counter()
    setup.loop(inp, buf, 0, setup.n_steps + 1, 0)
    wall = time.perf_counter() - t0
    rec.send_signal(signal.SIGINT)
    rec.wait()
    print(f"{args.scenario} {args.variant}: {setup.n_steps} steps, "
          f"{wall / setup.n_steps * 1e6:.3f} us/step (under perf)")
    rep = subprocess.run(["perf", "report", "-i", data, "--no-children", "--sort", "sym",
                          "--stdio"], capture_output=True, text=True).stdout
    shown = 0
    for ln in rep.splitlines():
        parts = ln.split()
        if not parts or not parts[0].endswith("%"):
            continue
        print(f"{parts[0]:>8}  {_short(parts[-1])}")
        shown += 1
        if shown >= args.top:
            break
    os.unlink(data)


if __name__ == "__main__":
    main()

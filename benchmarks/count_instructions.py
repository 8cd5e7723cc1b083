"""Instructions per closed-loop step, counted by valgrind's callgrind, for the kernel and the
yardstick: a count does not move with the load of a shared machine, as timings do.

    .venv/bin/python benchmarks/count_instructions.py [--variant ftc_paper] [--seconds 0.03]
        [--yardstick ../shared/reference/scalar_case1.py]

Prints, per plant step, the instructions of numba's compiled code, of libm (sin, cos, pow,
tanh, ...) and of the rest (the Python around the loop: about 250 a step at 0.03 s, less
for longer runs), for both. Needs valgrind (``valgrind``, ``callgrind_control``,
``callgrind_annotate``).

How: valgrind emulates a CPU without AVX-512, and numba's cache keys by the CPU, so a
child under valgrind would compile everything again under emulation (about 15 minutes).
This script asks valgrind's CPU first and compiles natively for it (``NUMBA_CPU_NAME``,
``NUMBA_CPU_FEATURES``, caches in ``$HYDROFTC_CACHE/callgrind``), then runs each loop
under callgrind with instrumentation off until the loop starts (``callgrind_control -i
on`` / ``off`` around it). The counts are of that CPU's code: close to, not equal to, what
the native AVX-512 build executes. docs/performance.md ("Eighth stop, continued")
gives the counts and an ablation by stage made with it.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from yardstick import DEFAULT_PATH, load_yardstick

TOOLS = ("valgrind", "callgrind_control", "callgrind_annotate")
_CPU = ("import llvmlite.binding as b, json; "
        "print(json.dumps([b.get_host_cpu_name(), b.get_host_cpu_features().flatten()]))")


def _toggle(state: str) -> None:
    subprocess.run(["callgrind_control", "-i", state, str(os.getpid())], check=True,
                   capture_output=True)


def _child(target: str, seconds: float, variant: str, yardstick: str, counted: bool) -> None:
    """The loop to count (run under callgrind when `counted`; natively to fill the caches)."""
    if target == "kernel":
        from hydroftc import load_scenario
        from hydroftc.engine.runner import _buffers, build_setup
        setup = build_setup(load_scenario("case1"), t_end=seconds, variant=variant)
        inp = setup.inputs[variant]
        setup.loop(inp, _buffers(setup, inp), 0, 0, 0)
        buf = _buffers(setup, inp)

        def loop():
            setup.loop(inp, buf, 0, setup.n_steps + 1, 0)
        steps = setup.n_steps
    else:
        import contextlib
        import io
        with contextlib.redirect_stdout(io.StringIO()):
            ys = load_yardstick(Path(yardstick))  # runs its own 30 s once, uncounted

        def loop():
            ys["run"](seconds, 1e-5, 10 * ys["D2R"])
        steps = int(seconds / 1e-5)  # as the yardstick counts them
    if counted:
        _toggle("on")
    loop()
    if counted:
        _toggle("off")
    print(json.dumps({"steps": steps}))


def _split(annotated: str) -> dict[str, int]:
    """Instructions by where they ran: numba's JIT code (no object file), libm, the rest."""
    out = {"compiled": 0, "libm": 0, "rest": 0}
    for ln in annotated.splitlines():
        m = re.match(r"\s*([\d,]+) \(\s*[\d.]+%\)\s+(.*)", ln)
        if not m or "PROGRAM TOTALS" in m.group(2):
            continue
        where, n = m.group(2), int(m.group(1).replace(",", ""))
        if where.endswith("[???]"):
            out["compiled"] += n
        elif "libm.so" in where or "/sysdeps/" in where:
            out["libm"] += n
        else:
            out["rest"] += n
    return out


def count(target: str, env: dict, args) -> dict[str, float]:
    """Per-step instructions of `target` ("kernel" or "yardstick")."""
    child = [sys.executable, __file__, "--child", target, "--variant", args.variant,
             "--yardstick", str(args.yardstick)]
    subprocess.run([*child, "--seconds", "0.001"], env=env, check=True, capture_output=True)
    with tempfile.TemporaryDirectory() as tmp:
        cg = Path(tmp) / "callgrind.out"
        res = subprocess.run(["valgrind", "--tool=callgrind", "--instr-atstart=no",
                              "--cache-sim=no", f"--callgrind-out-file={cg}", *child,
                              "--seconds", str(args.seconds), "--counted"],
                             env=env, check=True, capture_output=True, text=True)
        steps = json.loads(res.stdout.strip().splitlines()[-1])["steps"]
        annotated = subprocess.run(["callgrind_annotate", "--threshold=100", str(cg)],
                                   check=True, capture_output=True, text=True).stdout
    return {k: v / steps for k, v in _split(annotated).items()}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--variant", default="ftc_paper")
    ap.add_argument("--seconds", type=float, default=0.03, help="simulated time counted")
    ap.add_argument("--yardstick", type=Path, default=DEFAULT_PATH)
    ap.add_argument("--child", choices=("kernel", "yardstick"), help=argparse.SUPPRESS)
    ap.add_argument("--counted", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        _child(args.child, args.seconds, args.variant, str(args.yardstick), args.counted)
        return
    missing = [t for t in TOOLS if shutil.which(t) is None]
    if missing:
        sys.exit(f"count_instructions: needs {', '.join(missing)} on PATH (valgrind)")
    cpu, features = json.loads(subprocess.run(
        ["valgrind", "-q", sys.executable, "-c", _CPU], check=True, capture_output=True,
        text=True).stdout.strip().splitlines()[-1])
    from hydroftc.engine.cache import cache_dir
    caches = cache_dir().parent / "callgrind"
    env = dict(os.environ, NUMBA_CPU_NAME=cpu, NUMBA_CPU_FEATURES=features,
               HYDROFTC_CACHE=str(caches / "hydroftc"), NUMBA_CACHE_DIR=str(caches / "numba"),
               NUMBA_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", PYTHONHASHSEED="0")
    print(f"valgrind's CPU: {cpu}; counting {args.seconds} s of case 1 ({args.variant}) "
          "and of the yardstick, instructions per plant step:")
    rows = {"kernel": count("kernel", env, args)}
    if args.yardstick.exists():
        rows["yardstick"] = count("yardstick", env, args)
    for name, c in rows.items():
        total = c["compiled"] + c["libm"]
        print(f"{name:>9}: compiled {c['compiled']:7.0f}  libm {c['libm']:6.0f}  "
              f"= {total:7.0f}   (rest {c['rest']:.0f})")
    if len(rows) == 2:
        k, y = rows["kernel"], rows["yardstick"]
        print(f"ratio kernel / yardstick (compiled + libm): "
              f"{(k['compiled'] + k['libm']) / (y['compiled'] + y['libm']):.2f}")


if __name__ == "__main__":
    main()

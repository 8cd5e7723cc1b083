"""Instructions per closed-loop step, counted by valgrind's callgrind, for the kernel and the
yardstick: a count does not move with the load of a shared machine, as timings do.

    .venv/bin/python benchmarks/count_instructions.py [--variant ftc_paper] [--seconds 0.03]
        [--yardstick ../shared/reference/scalar_case1.py] [--annotate run_loop.txt]
        [--front-end]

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

``--front-end`` also simulates the instruction cache and the branch predictor (callgrind's
``--cache-sim``, ``--branch-sim``: a 32 KiB 8-way L1i as on the Xeons measured) and prints
L1i misses and mispredicted conditional branches per step. A count ratio is a time ratio
only when both loops retire instructions at the same rate; the kernel's step is about
25 KB of straight-line code, most of it run once a step (no loop the CPU's decoded-uop
cache could hold), while the yardstick's libm loops are small: docs/performance.md,
"Thirteenth stop", measures the difference with this option and ``--annotate``.

``--annotate FILE`` also writes the kernel's ``run_loop`` disassembled (``objdump``), each
instruction with the times it ran per step, and prints the instructions that ran most by
opcode. LLVM inlines the whole step into ``run_loop``, so this is the one view of where
its instructions go; the calls into libm (``sincos``, ``pow``, ``tanh``) show as
relocations and mark the stages. It needs binutils (``objdump``, ``nm``) and reads the
object code of numba's cached library as `profile_step` does. The wrap-around of signed
indices (`hydroftc.engine.physics._at`) was found this way (docs/performance.md, "Ninth
stop").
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
# callgrind's events with --front-end: instructions, L1i misses, mispredicted conditional
# branches
FRONT_END_EVENTS = ("Ir", "I1mr", "Bcm")
_CPU = ("import llvmlite.binding as b, json; "
        "print(json.dumps([b.get_host_cpu_name(), b.get_host_cpu_features().flatten()]))")


def _toggle(state: str) -> None:
    subprocess.run(["callgrind_control", "-i", state, str(os.getpid())], check=True,
                   capture_output=True)


def _child(target: str, seconds: float, variant: str, yardstick: str, counted: bool,
           objdir: str | None = None) -> None:
    """The loop to count (run under callgrind when `counted`; natively to fill the caches).
    With `objdir`, the kernel's run_loop object code and where it is loaded go there."""
    if target == "kernel":
        if objdir:
            import profile_step  # records the object code of each library numba loads
        from hydroftc import load_scenario
        from hydroftc.engine.runner import _buffers, build_setup
        setup = build_setup(load_scenario("case1"), t_end=seconds, variant=variant)
        inp = setup.inputs[variant]
        setup.loop(inp, _buffers(setup, inp), 0, 0, 0)
        buf = _buffers(setup, inp)

        def loop():
            setup.loop(inp, buf, 0, setup.n_steps + 1, 0)
        steps = setup.n_steps
        if objdir:
            _save_run_loop(profile_step, Path(objdir))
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


def _save_run_loop(profile_step, objdir: Path) -> None:
    """run_loop's object file and {offset, size, address} (json) into `objdir`."""
    for lib, obj in profile_step._LIBRARIES:
        for off, size, name in profile_step._symbols(obj):
            if name.startswith("_ZN") and "8run_loop" in name and "cpython" not in name:
                (objdir / "run_loop.o").write_bytes(obj)
                (objdir / "run_loop.json").write_text(json.dumps({
                    "offset": off, "size": size,
                    "address": lib.get_pointer_to_function(name)}))
                return
    raise RuntimeError("run_loop was compiled, not loaded from numba's cache")


def _self_costs(cg: Path, lo: int, hi: int) -> dict[int, int]:
    """Instructions run at each address in [lo, hi), from a callgrind file written with
    ``--dump-instr=yes`` (its positions: an address, absolute or relative, and a line)."""
    costs: dict[int, int] = {}
    addr = 0
    after_call = False
    for ln in cg.read_text().splitlines():
        if ln.startswith("calls="):
            after_call = True  # the next cost line is the call's inclusive cost
            continue
        if not ln or ln[0] not in "0123456789+-*":
            continue
        parts = ln.split()
        pos = parts[0]
        if pos.startswith("0x"):
            addr = int(pos, 16)
        elif pos[0] in "+-":
            step = pos[1:]
            step_value = int(step, 16) if step.startswith("0x") else int(step)
            addr += step_value if pos[0] == "+" else -step_value
        if after_call:
            after_call = False
            continue
        if len(parts) >= 3 and lo <= addr < hi:
            costs[addr] = costs.get(addr, 0) + int(parts[2])
    return costs


def annotate(cg: Path, objdir: Path, steps: int, out: Path) -> None:
    """Write run_loop's disassembly with instructions per step; print the top opcodes."""
    where = json.loads((objdir / "run_loop.json").read_text())
    off, size, base = where["offset"], where["size"], where["address"]
    costs = _self_costs(cg, base, base + size)
    asm = subprocess.run(["objdump", "-dr", "--no-show-raw-insn", f"--start-address={off}",
                          f"--stop-address={off + size}", str(objdir / "run_loop.o")],
                         check=True, capture_output=True, text=True).stdout
    by_op: dict[str, float] = {}
    rows = []
    with out.open("w") as f:
        f.write("# instructions per step, offset, instruction (relocations: libm calls)\n")
        for ln in asm.splitlines():
            m = re.match(r"\s*([0-9a-f]+):\s+(\S+)(.*)", ln)
            if not m:
                continue
            c = costs.get(base - off + int(m.group(1), 16), 0) / steps
            if not m.group(2).startswith("R_X86"):
                by_op[m.group(2)] = by_op.get(m.group(2), 0.0) + c
                rows.append((int(m.group(1), 16), c))
            f.write(f"{c:8.2f} {m.group(1):>6}: {m.group(2)}{m.group(3)}\n")
    total = sum(by_op.values())
    top = sorted(by_op.items(), key=lambda kv: -kv[1])[:12]
    # bytes of code decoded a step: each instruction's length times the times it ran
    ends = [a for a, _ in rows[1:]] + [off + size]
    code_bytes = sum(c * (end - a) for (a, c), end in zip(rows, ends, strict=True))
    print(f"run_loop: {total:.0f} instructions ({code_bytes:.0f} bytes of code) a step, "
          f"annotated in {out}; most run: "
          + ", ".join(f"{op} {c:.0f}" for op, c in top))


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
        listing = args.annotate if target == "kernel" else None
        extra = ["--objdir", tmp] if listing else []
        sim = "yes" if args.front_end else "no"
        res = subprocess.run(["valgrind", "--tool=callgrind", "--instr-atstart=no",
                              f"--cache-sim={sim}", f"--branch-sim={sim}",
                              f"--dump-instr={'yes' if listing else 'no'}",
                              f"--callgrind-out-file={cg}", *child, *extra,
                              "--seconds", str(args.seconds), "--counted"],
                             env=env, check=True, capture_output=True, text=True)
        steps = json.loads(res.stdout.strip().splitlines()[-1])["steps"]
        out = {}
        for event in FRONT_END_EVENTS if args.front_end else ("Ir",):
            annotated = subprocess.run(
                ["callgrind_annotate", "--threshold=100", f"--show={event}",
                 f"--sort={event}", str(cg)],
                check=True, capture_output=True, text=True).stdout
            split = _split(annotated)
            out[event] = {k: v / steps for k, v in split.items()}
        if listing:
            annotate(cg, Path(tmp), steps, listing)
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--variant", default="ftc_paper")
    ap.add_argument("--seconds", type=float, default=0.03, help="simulated time counted")
    ap.add_argument("--yardstick", type=Path, default=DEFAULT_PATH)
    ap.add_argument("--front-end", action="store_true",
                    help="also simulate the L1i cache and the branch predictor")
    ap.add_argument("--annotate", type=Path, metavar="FILE",
                    help="write run_loop's disassembly with instructions per step")
    ap.add_argument("--child", choices=("kernel", "yardstick"), help=argparse.SUPPRESS)
    ap.add_argument("--counted", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--objdir", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        _child(args.child, args.seconds, args.variant, str(args.yardstick), args.counted,
               args.objdir)
        return
    missing = [t for t in TOOLS + (("objdump", "nm") if args.annotate else ())
               if shutil.which(t) is None]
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
    for name, events in rows.items():
        c = events["Ir"]
        total = c["compiled"] + c["libm"]
        print(f"{name:>9}: compiled {c['compiled']:7.0f}  libm {c['libm']:6.0f}  "
              f"= {total:7.0f}   (rest {c['rest']:.0f})")
        if args.front_end:
            i1, bcm = events["I1mr"], events["Bcm"]
            print(f"{'':>9}  L1i misses {i1['compiled'] + i1['libm']:.1f}, mispredicted "
                  f"branches {bcm['compiled'] + bcm['libm']:.1f} a step (compiled + libm)")
    if len(rows) == 2:
        k, y = rows["kernel"]["Ir"], rows["yardstick"]["Ir"]
        print(f"ratio kernel / yardstick (compiled + libm): "
              f"{(k['compiled'] + k['libm']) / (y['compiled'] + y['libm']):.2f}")


if __name__ == "__main__":
    main()

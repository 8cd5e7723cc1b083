"""Closed-loop benchmark (issue 10): case-1 us/step against the yardstick in the same
process, cold compile and warm start, and the per-step cost for n = 2, 3, 6 and a
cylinder arm.

    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/bench_closed_loop.py \
        [--t-end 30] [--repeats 3] [--variant ftc_paper] [--yardstick PATH] [--skip-compile] [--skip-case1]

* case 1: the compiled loop only (`SimulationSetup.loop`, compiled before the timing),
  ``--repeats`` runs of ``--t-end`` s at dt = 1e-5 s; min and median us/step. The
  yardstick `scalar_case1.py` (default: ``../shared/reference/scalar_case1.py`` beside the
  repository; a hand-unrolled scalar loop of case 1, run here, never copied) is timed the
  same way, interleaved with the kernel's runs, and the ratio is kernel / yardstick.
* cold compile: a fresh interpreter with empty caches (``NUMBA_CACHE_DIR`` and
  ``HYDROFTC_CACHE`` in a temporary folder), wall time from start to the end of a first
  (1 ms) case-1 run; warm start: the same again with those caches filled.
* n = 2, 3, 6: a planar chain of n joints with the paper's joint-3 actuator (`ftc_paper`,
  0.5 s); the cylinder arm: the n = 3 chain with cylinder actuators.
"""

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path

import numpy as np
from yardstick import DEFAULT_PATH, load_yardstick

from hydroftc import load_scenario
from hydroftc.engine.runner import _buffers, build_setup


def _loop_us(setup, name: str) -> float:
    """us/step of one run of the compiled loop (compiled before the timing)."""
    inp = setup.inputs[name]
    setup.loop(inp, _buffers(setup, inp), 0, 0, 0)
    buf = _buffers(setup, inp)
    t0 = time.perf_counter()
    setup.loop(inp, buf, 0, setup.n_steps + 1, 0)
    wall = time.perf_counter() - t0
    status = int(buf.status[0])
    steps = setup.n_steps if status == 0 else int(buf.status[1])
    return wall / max(steps, 1) * 1e6, status


def case1(t_end: float, variant: str, repeats: int, yardstick: Path | None) -> None:
    setup = build_setup(load_scenario("case1"), t_end=t_end, variant=variant)
    ys = None
    if yardstick is not None and yardstick.exists():
        # as `python scalar_case1.py` does: compiles, runs its own 30 s once and prints
        # its line (numba's cache of it in hydroftc's cache, not beside it: yardstick.py)
        ys = types.SimpleNamespace(**load_yardstick(yardstick))
    ours, theirs = [], []
    for _ in range(repeats):
        us, status = _loop_us(setup, variant)
        ours.append(us)
        if ys is not None:
            t0 = time.perf_counter()
            ys.run(t_end, 1e-5, 10 * np.pi / 180)
            theirs.append((time.perf_counter() - t0) / (t_end / 1e-5) * 1e6)
    print(f"case1 {variant}, {setup.n_steps} steps x {repeats}: min {min(ours):.3f} "
          f"median {statistics.median(ours):.3f} us/step (status {status})")
    if theirs:
        print(f"yardstick {yardstick.name}: min {min(theirs):.3f} median "
              f"{statistics.median(theirs):.3f} us/step; ratio (min/min) "
              f"{min(ours) / min(theirs):.2f}, (median/median) "
              f"{statistics.median(ours) / statistics.median(theirs):.2f}")
    else:
        print("yardstick not found: pass --yardstick PATH")


FIRST_STEP = """
import time
t0 = time.perf_counter()
from hydroftc import load_scenario
from hydroftc.engine.runner import build_setup, run_variant
setup = build_setup(load_scenario("case1"), t_end=1e-3, variant="{variant}")
run_variant(setup, "{variant}")
print(time.perf_counter() - t0)
"""


def compile_times(variant: str) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(tmp) / "numba"),
                   HYDROFTC_CACHE=str(Path(tmp) / "hydroftc"))
        code = FIRST_STEP.format(variant=variant)
        for label in ("cold compile (empty caches)", "warm start (caches filled)"):
            t0 = time.perf_counter()
            res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                 text=True)
            if res.returncode != 0:
                raise RuntimeError(res.stderr)
            out = res.stdout
            total = time.perf_counter() - t0
            print(f"{label}: {total:.1f} s to the first step "
                  f"({float(out.strip().splitlines()[-1]):.1f} s inside Python)")


def generic(n: int, *, cylinders: bool = False, t_end: float = 0.5, repeats: int = 3) -> None:
    """A chain of n joints in a vertical plane (first link locked), `ftc_paper`."""
    from hydroftc.model import library
    from hydroftc.model.arm import SerialArm
    from hydroftc.model.hydraulics import ActuatorSpec
    from hydroftc.scenario import JointTrajectory

    L = 0.7 / n
    rod = library._rod_inertia(4.7 / n * 2, L, 0.03)
    arm = SerialArm.from_dh(a=[0.0] + [L] * n, alpha=[np.pi / 2] + [0.0] * n, d=[0.0] * (n + 1),
                            theta_offset=[0.0] * (n + 1), mass=[2.0] + [9.4 / n] * n,
                            com=[[0, 0, 0]] + [[-L / 2, 0, 0]] * n,
                            inertia=[np.eye(3) * 1e-3] + [rod] * n).lock({0: 0.0})
    if cylinders:
        acts = tuple(ActuatorSpec(
            kind="cylinder", area_1=1.5e-3, area_2=1.0e-3, dead_volume_1=1e-4,
            dead_volume_2=3.5e-4, leakage=3e-12, valve_gain=1.2e-3, discharge_coeff=0.62,
            area_gradient=0.024, oil_density=800.0, bulk_modulus=1.4e9,
            supply_pressure=160e5, tank_pressure=2e5, u_max=1.0, q_min=-1.0, q_max=1.4,
            r1=0.3, r2=0.1, phi=1.0) for _ in range(n))
    else:
        acts = tuple(library.paper_rotary(1.2e-4) for _ in range(n))
    model = library.RobotModel(f"generic-{n}", arm, acts, tuple(f"j{i}" for i in range(n)))
    sc = load_scenario("case1")
    from hydroftc.model import machines

    orig = machines._MODELS.copy()
    machines._MODELS["paper-3dof"] = lambda: model  # same scenario machinery, n joints
    try:
        joints = [JointTrajectory(kind="sinusoid", offset_deg=45.0 if i == 0 else 10.0,
                                  amplitude_deg=10.0, frequency_hz=0.2) for i in range(n)]
        sc = sc.model_copy(update={"faults": [], "trajectory": sc.trajectory.model_copy(
            update={"joint": joints})})
        setup = build_setup(sc, t_end=t_end, variant="ftc_paper")
        runs = [_loop_us(setup, "ftc_paper") for _ in range(repeats)]
        status = runs[-1][1]
    finally:
        machines._MODELS.clear()
        machines._MODELS.update(orig)
    kind = "cylinders" if cylinders else "rotary"
    us = [r[0] for r in runs]
    print(f"generic n={n} ({kind}): min {min(us):.3f} median {statistics.median(us):.3f} "
          f"us/step (status {status})")


if __name__ == "__main__":
    p = argparse.ArgumentParser()
    p.add_argument("--t-end", type=float, default=30.0)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--variant", default="ftc_paper")
    p.add_argument("--yardstick", type=Path, default=DEFAULT_PATH)
    p.add_argument("--skip-compile", action="store_true")
    p.add_argument("--skip-case1", action="store_true")
    a = p.parse_args()
    if not a.skip_case1:
        case1(a.t_end, a.variant, a.repeats, a.yardstick)
    if not a.skip_compile:
        compile_times(a.variant)
    for n in (2, 3, 6):
        generic(n, repeats=a.repeats)
    generic(3, cylinders=True, repeats=a.repeats)

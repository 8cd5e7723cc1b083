"""Plant RK4 step, per variant and arm, in us/step (min and median over repeats), issue 10.

Variants (the old named-tuple plant ``model.plant.nb_rk4_step`` is gone since issue 10's
last step): ``generic`` = `hydroftc.engine.physics.rk4_step` (flat arrays, any n), ``generated`` = the module of
`hydroftc.engine.codegen.generated` for the arm's structure, ``hand`` = the hand-written paper
arm (`handwritten_paper_plant.py`, paper arm only), ``gen+fm`` = generated with
``fastmath={"contract", "arcp"}``. Arms: the paper arm (n = 2), planar nR
arms with rotary actuators (n = 2, 3, 6), a spatial 6-DOF arm with 2 cylinders and a wall in
contact. Every variant is first checked against the generic one (1e-12 relative per state
group). Cold and warm compile times of the generic and generated code are measured in
subprocesses with fresh cache folders. With ``--yardstick FILE`` the scalar case-1 yardstick
runs in this process and the ratios to it are printed.

    PYTHONPATH=src python benchmarks/bench_engine.py [--yardstick scalar_case1.py]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numba as nb
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import handwritten_paper_plant as hw  # noqa: E402
from yardstick import load_yardstick  # noqa: E402

from hydroftc.engine import codegen, physics  # noqa: E402
from hydroftc.engine.layout import make_work, pack_params  # noqa: E402
from hydroftc.model.arm import SerialArm  # noqa: E402
from hydroftc.model.environment import Wall  # noqa: E402
from hydroftc.model.hydraulics import ActuatorSpec, actuator_table  # noqa: E402
from hydroftc.model.library import paper_3dof, paper_rotary  # noqa: E402

DT = 1e-5


@nb.njit(nogil=True)
def _loop(step, p, w, x, u, dt, steps):
    for _ in range(steps):
        step(p, w, x, u, dt)


def _rod(m, length, r=0.03):
    return np.diag([0.5 * m * r**2, m * (3 * r**2 + length**2) / 12, m * (3 * r**2 + length**2) / 12])


def planar_arm(n: int):
    """A planar nR arm (all alpha = 0) of uniform rods, vertical plane, rotary actuators."""
    lengths = np.linspace(0.5, 0.2, n)
    masses = np.linspace(5.0, 1.0, n)
    com = np.column_stack([-lengths / 2, np.zeros(n), np.zeros(n)])
    arm = SerialArm.from_dh(a=lengths, alpha=np.zeros(n), d=np.zeros(n), theta_offset=np.zeros(n),
                            mass=masses, com=com,
                            inertia=np.stack([_rod(m, ln) for m, ln in zip(masses, lengths,
                                                                          strict=True)]),
                            gravity=(0.0, -9.81, 0.0))
    return arm, actuator_table([paper_rotary(2e-4)] * n), Wall(enabled=False).array()


def cylinder(phi):
    return ActuatorSpec(kind="cylinder", area_1=1.5e-3, area_2=1.0e-3, dead_volume_1=1e-4,
                        dead_volume_2=3.5e-4, leakage=3e-12, valve_gain=1.2e-3,
                        discharge_coeff=0.62, area_gradient=0.024, oil_density=800.0,
                        bulk_modulus=1.4e9, supply_pressure=160e5, tank_pressure=2e5, u_max=1.0,
                        q_min=-1.0, q_max=1.0, r1=0.3, r2=0.1, phi=phi)


def spatial6_cylinders():
    """A 3-D 6-DOF arm (PUMA-like DH: alpha = +-pi/2, some a, d = 0), cylinders on joints 2, 3,
    a wall below the end effector (in contact)."""
    a = [0.0, 0.43, 0.02, 0.0, 0.0, 0.0]
    alpha = [np.pi / 2, 0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, 0.0]
    d = [0.0, 0.0, 0.15, 0.43, 0.0, 0.06]
    masses = [8.0, 6.0, 3.0, 1.5, 1.0, 0.5]
    lengths = [0.2, 0.43, 0.2, 0.43, 0.1, 0.06]
    com = [[0.0, -0.05, 0.0], [-0.2, 0.0, 0.05], [0.0, 0.0, 0.03], [0.0, -0.1, 0.0],
           [0.0, 0.0, 0.02], [0.0, 0.0, -0.02]]
    arm = SerialArm.from_dh(a=a, alpha=alpha, d=d, theta_offset=np.zeros(6), mass=masses,
                            com=com, inertia=np.stack([_rod(m, ln) for m, ln in zip(
                                masses, lengths, strict=True)]), gravity=(0.0, 0.0, -9.81))
    acts = [paper_rotary(2e-4), cylinder(0.9), cylinder(1.2), paper_rotary(1e-4),
            paper_rotary(1e-4), paper_rotary(1e-4)]
    return arm, actuator_table(acts), None


def _state(arm, hyd, q0):
    n = arm.n
    x = np.zeros(4 * n)
    x[:n] = q0
    x[n:2 * n] = 0.1
    x[2 * n:3 * n] = 0.5 * (hyd[:, 11] + hyd[:, 12]) + 2e5
    x[3 * n:] = 0.5 * (hyd[:, 11] + hyd[:, 12]) - 2e5
    return x


def arms():
    out = {}
    m = paper_3dof()
    out["paper n=2"] = (m.arm, actuator_table(list(m.actuators)), Wall(enabled=False).array(),
                        np.deg2rad([45.0, 66.2]))
    for n in (2, 3, 6):
        arm, hyd, env = planar_arm(n)
        out[f"planar n={n}"] = (arm, hyd, env, np.full(n, 0.3))
    arm, hyd, _ = spatial6_cylinders()
    q0 = np.array([0.2, 0.3, -0.4, 0.3, 0.5, 0.1])
    z = arm.fk(q0)[2]
    env = Wall(normal=(0, 0, 1), offset=z + 0.005, stiffness=2e4, damping=80.0, friction=0.3,
               enabled=True).array()
    out["spatial n=6, 2 cyl, wall"] = (arm, hyd, env, q0)
    return out


def _time(fn, steps, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(steps)
        ts.append((time.perf_counter() - t0) / steps * 1e6)
    return float(np.min(ts)), float(np.median(ts))


def _check(a, b, n, what):
    for g in range(4):
        sa, sb = a[g * n:(g + 1) * n], b[g * n:(g + 1) * n]
        err = np.max(np.abs(sa - sb)) / max(np.max(np.abs(sb)), 1e-300)
        if err > 1e-12:
            raise AssertionError(f"{what}: state group {g} differs by {err:.2e} relative")


def bench_arm(label, arm, hyd, env, q0, repeats):
    n = arm.n
    p = pack_params(arm, hyd, env)
    x0 = _state(arm, hyd, q0)
    u = np.linspace(0.002, -0.001, n)
    mod = codegen.generated(p)
    variants = {"generic": physics.rk4_step, "generated": mod.rk4_step,
                "gen+fm": codegen.generated(p, fastmath=True).rk4_step}
    if label.startswith("paper"):
        variants["hand"] = hw.rk4_step
    # agreement over 200 steps (each variant from the same start)
    ref = x0.copy()
    _loop(physics.rk4_step, p, make_work(p), ref, u, DT, 200)
    results = {}
    for name, step in variants.items():
        x = x0.copy()
        _loop(step, p, make_work(p), x, u, DT, 200)
        _check(x, ref, n, f"{label} {name}")
    # timing: about 0.1 s per repeat
    for name, step in variants.items():
        w = make_work(p)
        x = x0.copy()
        t0 = time.perf_counter()
        _loop(step, p, w, x, u, DT, 1000)
        per = max((time.perf_counter() - t0) / 1000, 1e-8)
        steps = int(min(max(0.1 / per, 1000), 2_000_000))
        results[name] = _time(lambda s, step=step, w=w, x=x: _loop(step, p, w, x, u, DT, s),
                              steps, repeats)
    return results


_COLD = r"""
import time, sys
t0 = time.perf_counter()
import numpy as np
from hydroftc.engine import codegen, physics
from hydroftc.engine.layout import make_work, pack_params
from hydroftc.model.environment import Wall
from hydroftc.model.hydraulics import actuator_table
from hydroftc.model.library import paper_3dof
m = paper_3dof()
p = pack_params(m.arm, actuator_table(list(m.actuators)), Wall(enabled=False).array())
x = np.zeros(8); x[:2] = 0.7; x[4:6] = 5e6; x[6:] = 5e6
u = np.zeros(2)
t1 = time.perf_counter()
physics.rk4_step(p, make_work(p), x.copy(), u, 1e-5)
t2 = time.perf_counter()
mod = codegen.generated(p)
mod.rk4_step(p, make_work(p), x.copy(), u, 1e-5)
t3 = time.perf_counter()
# the rest of what a case-1 loop needs from the engine
w = make_work(p)
q, v = x[:2].copy(), np.full(2, 0.1)
mod.plant_outputs(p, w, x)
mod.controller_terms(p, w, q, v, v, v, np.zeros(2))
mod.model_acceleration(p, w, q, v, v, np.zeros(3), np.zeros(2))
mod.fk(p, w)
t4 = time.perf_counter()
print(f"{t1 - t0:.3f} {t2 - t1:.3f} {t3 - t2:.3f} {t4 - t3:.3f}")
"""


def compile_times():
    """Seconds (import, generic rk4_step, generated rk4_step, other generated functions of a
    case-1 loop), cold (fresh numba and generator caches) and warm (the same caches again)."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, HYDROFTC_CACHE=str(Path(tmp) / "gen"),
                   NUMBA_CACHE_DIR=str(Path(tmp) / "numba"))
        for label in ("cold", "warm"):
            r = subprocess.run([sys.executable, "-c", _COLD], env=env, capture_output=True,
                               text=True, check=True)
            out[label] = [float(v) for v in r.stdout.split()]
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--yardstick", type=Path, default=None,
                    help="scalar_case1.py: run in this process, report ratios to it")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--no-compile", action="store_true", help="skip the compile-time subprocesses")
    args = ap.parse_args()
    print(f"numba {nb.__version__}, NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS')}")
    yard = None
    if args.yardstick is not None:
        g = load_yardstick(args.yardstick)  # prints its own line (compile, 30 s run)
        run = g["run"]
        ts = []
        for _ in range(3):
            t0 = time.perf_counter()
            run(3.0, 1e-5, g["D2R"] * 10)
            ts.append((time.perf_counter() - t0) / 3e5 * 1e6)
        yard = min(ts)
        print(f"yardstick scalar case-1 closed loop: {yard:.3f} us/step (min of 3 x 3e5 steps)")
    rows = []
    for label, (arm, hyd, env, q0) in arms().items():
        t0 = time.perf_counter()
        res = bench_arm(label, arm, hyd, env, q0, args.repeats)
        rows.append((label, res))
        print(f"[{label}: checked and timed in {time.perf_counter() - t0:.1f} s]", flush=True)
    print()
    print(f"plant RK4 step, us/step, min / median of {args.repeats} repeats (dt = {DT})")
    hand = rows[0][1].get("hand")
    hdr = f"{'arm':28s} {'variant':10s} {'min':>8s} {'median':>8s} {'/hand':>7s}"
    hdr += f" {'/yardstick':>10s}" if yard else ""
    print(hdr)
    for label, res in rows:
        for name in ("generic", "generated", "gen+fm", "hand"):
            if name not in res:
                continue
            mn, md = res[name]
            line = f"{label:28s} {name:10s} {mn:8.3f} {md:8.3f}"
            line += f" {mn / hand[0]:7.2f}" if label.startswith("paper") else f" {'':7s}"
            line += f" {mn / yard:10.2f}" if yard else ""
            print(line)
    if not args.no_compile:
        ct = compile_times()
        print()
        print("paper arm compile, s (subprocess; cold = fresh numba and generator caches):")
        for label, (imp, gen_c, gen_g, rest) in ct.items():
            print(f"  {label}: import {imp:.2f}, generic rk4_step {gen_c:.2f}, "
                  f"generated (trace + write + compile) rk4_step {gen_g:.2f}, "
                  f"+ plant_outputs, controller_terms, model_acceleration, fk {rest:.2f}")


if __name__ == "__main__":
    main()

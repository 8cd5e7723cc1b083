"""Build the kernel's input from a scenario, run every variant, return an xarray Dataset.

    ds = simulate(scenario, *, dt=None, t_end=None, variant=None)

`scenario` is a `Scenario`, a bundled name or a TOML path. The Dataset has dims
``(variant, time, joint | axis)``, every signal of `signals.SIGNALS` with units, the run
status per variant as variables ``status`` (`hydroftc.engine.status.Status` code),
``message`` and ``t_fail`` (s, NaN when completed) over ``variant``, and the same in
``ds.attrs["status"]`` (JSON, read by the metrics and the report). A run that diverges stops where
it diverged; its remaining samples are NaN and its status says when and which state.
``ds.attrs["variant_oracle"]`` (JSON ``{variant: bool}``, `scenario.is_oracle`) says which
variants read a plant-true quantity.
"""

from __future__ import annotations

import contextlib
import copy
import json
import math
import time as _time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .. import _jit
from .._jit import kernel_compile
from ..control.fbsmc import X3D_DOT_METHODS, FbsmcGains
from ..control.ik import solve_ik
from ..control.impedance import ImpedanceGains
from ..control.trajectories import (
    reference_channels,
    stack_channels,
)
from ..engine import codegen
from ..engine.cache import compile_lock
from ..engine.layout import make_work, pack_params, work_block
from ..engine.status import Status
from ..estimation.ekf import EkfGains
from ..estimation.eso import EsoGains, LeakageGains, discretise_eso
from ..estimation.interface import (
    EstimatorContext,
    EstimatorInput,
    EstimatorOutput,
    get_estimator,
)
from ..estimation.levant import levant_gains, nb_levant_line_gains
from ..faults import (
    FAULT_STATE_COLS,
    fault_row,
    noise_keys,
    pressure_channel,
    reading_fault_channels,
)
from ..model.environment import Wall
from ..model.hydraulics import actuator_table
from ..model.library import RobotModel
from ..model.machines import get_model
from ..model.plant import state_slices
from ..scenario import (
    Scenario,
    ScenarioError,
    arm_model,
    check_indices,
    fault_joint,
    is_oracle,
    load_scenario,
)
from . import kernel as K
from . import signals as S

if TYPE_CHECKING:  # xarray (with pandas) is 40 % of the import: loaded once results exist
    import xarray as xr

__all__ = ["BATCH_METHODS", "SimulationSetup", "build_setup", "initial_pose", "initial_state",
           "iter_batch", "run_variant", "simulate", "simulate_batch", "to_dataset"]

AXES = ("x", "y", "z")
KERNELS = ("generated", "generic")


def _fault_table(sc: Scenario, joint_names: tuple[str, ...]) -> np.ndarray:
    rows = []
    n = len(joint_names)
    for f in sc.faults:
        # gain magnitudes are relative (dimensionless); the others carry the sensor's unit
        scale = np.deg2rad(1.0) if f.sensor == "encoder" and f.kind != "gain" else 1.0
        channel = f.channel if f.sensor == "force" else fault_joint(f, joint_names)
        if f.sensor == "pressure":
            channel = pressure_channel(channel, f.chamber, n)
        rows.append(fault_row(
            f.sensor, channel, f.kind, f.onset_s, f.magnitude * scale,
            duration=f.duration_s, frequency=f.frequency_hz, rate=f.magnitude * scale,
            period=f.period_s, duty=f.duty, gate=f.gate, ramp_time=f.ramp_time_s,
            end=f.end_s))
    return np.array(rows).reshape(len(rows), -1) if rows else np.zeros((0, 10))


def _wall(sc: Scenario, *, plant: bool) -> Wall:
    """The wall as the plant has it (with `model_mismatch`) or as the observers model it."""
    e = sc.environment
    mm = sc.model_mismatch
    stiffness = e.stiffness_N_per_m * (mm.wall_stiffness_scale if plant else 1.0)
    offset = e.offset_m + (mm.wall_offset_m if plant else 0.0)
    return Wall(normal=e.normal, offset=offset, stiffness=stiffness,
                damping=e.damping_N_s_per_m, friction=e.friction, enabled=e.enabled)


def with_time(sc: Scenario, *, dt: float | None = None, t_end: float | None = None,
              arm_checks: bool = True) -> Scenario:
    """`sc` with a new plant step and/or horizon. A new ``dt`` keeps the scenario's control
    and output periods (``dt * ctrl_every``, ``dt * save_every``): the step is a numerical
    setting, the controller's sampling period a property of the system studied, so a
    convergence study in dt changes only the integration error. ``arm_checks``: see
    `Scenario.replace` (`build_setup` leaves them to whoever built the scenario)."""
    t = sc.time
    changes: dict = {}
    if t_end is not None:
        changes["time.t_end"] = t_end
    if dt is not None:
        counts = {}
        for field in ("ctrl_every", "save_every"):
            period = t.dt * getattr(t, field)
            k = round(period / dt)
            if k < 1 or abs(k * dt - period) > 1e-9 * period:
                raise ScenarioError(
                    f"time.dt: {dt:g} s does not divide the {field.split('_')[0]} period "
                    f"{period:g} s (dt * {field} of the scenario); choose dt = period / k")
            counts[f"time.{field}"] = k
        changes.update({"time.dt": dt, **counts})
    return sc.replace(arm_checks=arm_checks, **changes) if changes else sc


def initial_state(model: RobotModel, q0: np.ndarray, G: np.ndarray | None = None) -> np.ndarray:
    """Plant state at rest at q0 with the chamber pressures that hold it against gravity.

    G: the gravity torque at q0 (n,) N m if the caller has it (`build_setup` evaluates it
    with the kernel's own compiled functions); default ``model.arm.gravity_torque(q0)``."""
    n = model.arm.n
    x = np.zeros(4 * n)
    sl = state_slices(n)
    x[sl["q"]] = q0
    if G is None:
        G = model.arm.gravity_torque(q0)
    tab = actuator_table(list(model.actuators))
    from ..model.hydraulics import H_A1, H_A2, H_PS, H_PT, _geometry_py

    for j in range(n):
        r = tab[j]
        _, dxdq = _geometry_py(r, q0[j])
        x3 = G[j] / dxdq
        mid = 0.5 * (r[H_PS] + r[H_PT])
        delta = (x3 - (r[H_A1] - r[H_A2]) * mid) / (r[H_A1] + r[H_A2])
        x[sl["p1"]][j] = np.clip(mid + delta, r[H_PT], r[H_PS])
        x[sl["p2"]][j] = np.clip(mid - delta, r[H_PT], r[H_PS])
    return x


def initial_pose(sc: Scenario, model: RobotModel, chans) -> np.ndarray:
    n = model.arm.n
    if sc.trajectory.mode == "joint":
        from ..control.trajectories import evaluate

        return np.array([evaluate(c, 0.0)[0, 0] for c in chans[:n]])
    from ..control.trajectories import evaluate

    X0 = np.array([evaluate(chans[k], 0.0)[0, 0] for k in range(3)])
    q = np.array([0.5 * (a.q_min + a.q_max) for a in model.actuators])
    q = solve_ik(model.arm, X0, q)  # from the middle of the joint ranges
    if np.linalg.norm(X0 - model.arm.fk(q)) > 1e-8:
        raise ScenarioError(f"trajectory.task.start_m: {X0.tolist()} m is out of reach")
    return q


@dataclass
class SimulationSetup:
    scenario: Scenario
    plant: RobotModel
    model: RobotModel
    n_steps: int
    n_save: int
    x0: np.ndarray
    inputs: dict  # variant name -> KernelInput
    width: int
    ekf_gains: EkfGains
    loop: Callable | None = None  # the compiled run_loop (a generated kernel's, or generic)
    batch: Callable | None = None  # the same module's run_batch (prange over whole runs)
    estimators: tuple[str, ...] = K.ESTIMATOR_SET  # the kernel's estimator set
    est_states: dict | None = None  # variant -> tuple of initial estimator states

    def estimator_params(self, variant: str, name: str | None = None):
        """The parameters of estimator ``name`` (default: the variant's) in its input."""
        name = self.scenario.variants[variant].estimator if name is None else name
        if name not in self.estimators:
            raise KeyError(f"estimator {name!r} is not in this kernel's set {self.estimators} "
                           "(build_setup(..., estimators=...) adds it)")
        return self.inputs[variant].est_params[self.estimators.index(name)]


def kernel_estimators(used, policy: str | None = None) -> tuple[str, ...]:
    """The estimator set of a kernel that runs the estimators ``used`` (names): the bundled
    ones in `kernel.ESTIMATOR_SET` order, all of them or only those used (``policy``,
    default `hydroftc._jit.KERNEL_SET`), then the plug-ins among ``used``, sorted. A
    smaller set compiles faster; each distinct set is its own kernel (cached)."""
    used = set(used)
    policy = _jit.KERNEL_SET if policy is None else policy
    if policy not in _jit.KERNEL_SETS:
        raise ValueError(f"policy: {policy!r} is not one of {_jit.KERNEL_SETS}")
    bundled = tuple(e for e in K.ESTIMATOR_SET if policy == "all" or e in used)
    return bundled + tuple(sorted(used - set(K.ESTIMATOR_SET)))


def build_setup(sc: Scenario, *, dt: float | None = None, t_end: float | None = None,
                variant: str | None = None, kernel: str = "generated",
                estimators=None) -> SimulationSetup:
    """Everything a run needs. kernel: "generated" (the closed loop over the straight-line
    physics of the arm's structure, `hydroftc.engine.codegen.generated_kernel`) or
    "generic" (the same stages over the generic engine physics, for any arm).
    ``estimators``: names the kernel holds besides the variants' own (`kernel_estimators`:
    a batch passes the union of its points' bundled ones, so they share one kernel)."""
    if kernel not in KERNELS:
        raise ValueError(f"kernel: {kernel!r} is not one of {KERNELS}")
    sc = with_time(sc, dt=dt, t_end=t_end, arm_checks=False)
    if variant is not None and variant not in sc.variants:
        raise ScenarioError(f"variant: {variant!r} is not one of {sorted(sc.variants)}")
    mm = sc.model_mismatch
    model = arm_model(sc)
    plant = get_model(model, mass_scale=mm.mass_scale, leakage_scale=mm.leakage_scale,
                      bulk_modulus_scale=mm.bulk_modulus_scale)
    n = model.arm.n
    check_indices(sc, n)  # every path into the kernel: a bad index would write out of bounds
    t = sc.time
    n_steps = int(round(t.t_end / t.dt))
    h = t.dt * t.ctrl_every
    chans = reference_channels(sc.trajectory)
    traj, counts = stack_channels(chans)
    q0 = initial_pose(sc, model, chans)
    ob = sc.observer
    # per-joint gains: a scalar or a list of n (the gain classes broadcast and check them)
    eso_g = EsoGains(n, ob.sigma1, ob.alpha1, ob.alpha2, ob.eta_f1, ob.eta_f2,
                     None if ob.eta_f3 == 0 else np.full(3, ob.eta_f3))
    leak_g = LeakageGains(n, ob.alpha3, ob.sigma2)
    eso_d = discretise_eso(eso_g, leak_g, h)
    c = sc.controller
    fb = FbsmcGains(n, c.lam, c.k1, c.eta1, c.delta, c.k2, c.eta2, c.gamma_delta, c.x3d_dot,
                    c.x3d_filter_tau_s)
    im = sc.impedance
    imp = ImpedanceGains(*(np.full(3, v) for v in (im.D, im.B, im.K, im.KP, im.KI))).array()
    assumed = sc.estimator_assumptions
    sigma_enc_assumed = np.deg2rad(assumed.encoder_noise_deg)
    wall_plant = _wall(sc, plant=True).array()
    wall_model = _wall(sc, plant=False).array()
    off, width = S.offsets(n)
    ek = sc.ekf
    ekf_gains = EkfGains(sigma_a=ek.sigma_a, sigma_f=ek.sigma_f,
                         jacobian_every=ek.jacobian_every)
    # one noise stream per sensor channel: encoders (n), pressures P1, P2 (2n), force (3)
    # then one per fault row (kind "noise"); the first 3n + 3 do not depend on the faults
    keys = noise_keys(sc.noise.seed, 3 * n + 3 + len(sc.faults))
    nz = sc.noise
    sigma = np.concatenate([np.full(n, np.deg2rad(nz.encoder_deg)),
                            np.full(2 * n, nz.pressure_Pa), np.full(3, nz.force_N)])
    inv_dt = 1.0 / t.dt
    steps_per_s = float(round(inv_dt)) if abs(inv_dt - round(inv_dt)) < 1e-9 * inv_dt else 0.0
    lam = levant_gains(ob.levant_order)
    line_gains = np.zeros(lam.shape[0])
    nb_levant_line_gains(lam, float(ob.levant_lipschitz), line_gains)
    p_plant = pack_params(plant.arm, actuator_table(list(plant.actuators)), wall_plant)
    p_model = pack_params(model.arm, actuator_table(list(model.actuators)), wall_model)
    faults = _fault_table(sc, model.joint_names)
    rf = reading_fault_channels(faults, n)
    inputs = {}
    names = [variant] if variant is not None else list(sc.variants)
    # the kernel's estimator set: of all the scenario's variants (one kernel per scenario,
    # whichever variant runs) and of `estimators` (a batch's union)
    est_set = kernel_estimators({v.estimator for v in sc.variants.values()}
                                | set(estimators or ()))
    specs = [get_estimator(e) for e in est_set]
    est_states = {}
    for name in names:
        v = sc.variants[name]
        ctx = EstimatorContext(scenario=sc, model=model, p_m=p_model, n=n, h=h,
                               sigma_enc=float(sigma_enc_assumed),
                               sigma_force=float(assumed.force_noise_N), variant=v)
        made = [_make_estimator(spec, ctx) for spec in specs]
        est_states[name] = tuple(m[1] for m in made)
        fbk = 1 if v.feedback == "estimated" else 0
        cfg = np.zeros(K.N_CONFIG, dtype=np.int64)
        cfg[K.C_STEPS] = n_steps
        cfg[K.C_CTRL_EVERY] = t.ctrl_every
        cfg[K.C_SAVE_EVERY] = t.save_every
        cfg[K.C_MODE] = K.MODE_JOINT if sc.trajectory.mode == "joint" else K.MODE_TASK
        cfg[K.C_ORACLE] = 1 if is_oracle(v, ob) else 0
        cfg[K.C_RQ] = cfg[K.C_RQD] = cfg[K.C_RF] = fbk
        cfg[K.C_X3D] = X3D_DOT_METHODS[c.x3d_dot]
        cfg[K.C_IK_ITERS] = 3
        cfg[K.C_ESTIMATOR] = est_set.index(v.estimator)
        st = np.zeros(K.N_SETTINGS)
        st[K.R_DT] = t.dt
        st[K.R_IK_MU] = 1e-4
        st[K.R_IK_TOL] = 1e-9
        st[K.R_DELTA] = c.delta
        st[K.R_X3D_TAU] = c.x3d_filter_tau_s
        st[K.R_LEVANT_L] = ob.levant_lipschitz
        st[K.R_STEPS_PER_S] = steps_per_s
        inputs[name] = K.KernelInput(
            p_plant, p_model, traj, counts, eso_d, fb.array(), imp,
            lam, line_gains, tuple(m[0] for m in made), cfg, st, off,
            K.SenseInput(p_plant, faults, keys, sigma, rf,
                         bool(not (np.any(sigma > 0.0) or np.any(rf != 0)))))
    n_save = n_steps // t.save_every + 1
    # the task-mode outer loop (PB-IC, IK) only for a task-mode scenario (under either
    # policy: a joint- and a task-mode scenario of one arm differ in the wall, most often,
    # hence in structure, so they rarely share a kernel anyway)
    mod = codegen.kernel_module(p_plant, p_model, est_set, generated=kernel == "generated",
                                outer_loop=sc.trajectory.mode == "task")
    # G(q0) = bias at qd = 0 with the kernel's kinematics and bias (compiled for the loop
    # anyway: no separate compile of SerialArm's named-tuple functions at start-up)
    w = make_work(p_plant)
    with _compiling(mod.initial_bias):
        mod.initial_bias(p_plant, w, np.ascontiguousarray(q0, dtype=float))
    x0 = initial_state(plant, q0, G=w[work_block(p_plant, "H")].copy())
    if sc.trajectory.mode == "joint":  # start on the trajectory: zero initial tracking error
        from ..control.trajectories import evaluate

        x0[n:2 * n] = [evaluate(c, 0.0)[0, 1] for c in chans[:n]]
    return SimulationSetup(sc, plant, model, n_steps, n_save, x0, inputs, width, ekf_gains,
                           mod.run_loop, mod.run_batch, est_set, est_states)


def _make_estimator(spec, ctx: EstimatorContext) -> tuple:
    try:
        made = spec.make(ctx)
    except ScenarioError:
        raise
    except Exception as err:  # a plug-in's make: say whose
        raise ScenarioError(f"variants.{_variant_name(ctx)}.estimator: {spec.name!r}: its "
                            f"make failed ({type(err).__name__}: {err})") from err
    if not (isinstance(made, tuple) and len(made) == 2):
        raise ScenarioError(f"variants.{_variant_name(ctx)}.estimator: {spec.name!r}: make "
                            "must return (params, state)")
    return made


def _variant_name(ctx: EstimatorContext) -> str:
    for k, v in ctx.scenario.variants.items():
        if v is ctx.variant:
            return k
    return "?"


@contextlib.contextmanager
def _compiling(dispatcher):
    """Around the first call of a kernel's function: `kernel_compile` (the build's LLVM
    level) and, when this process has not compiled or loaded it yet, `cache.compile_lock`
    on its module, so processes that start the same kernel at once compile it once. Not
    on a loop module's stage module (`codegen.loop_source`), whose stages its first compile
    compiles too: a process starting another kernel of the structure would then idle for
    the whole loop compile (measured, cold test suite on two workers: 3 min 33 s with that
    lock, 3 min 01 s without; docs/performance.md, "Sixteenth stop")."""
    fn = getattr(dispatcher, "py_func", dispatcher)
    with contextlib.ExitStack() as stack:
        if not getattr(dispatcher, "signatures", ()):
            stack.enter_context(compile_lock(fn.__module__))
        stack.enter_context(kernel_compile())
        yield


def _buffers(setup: SimulationSetup, inp, variant: str | None = None) -> K.KernelBuffers:
    """Fresh buffers for a run of input ``inp`` (of ``variant``: found by identity when
    not given), with fresh copies of its estimators' initial states."""
    if variant is None:
        variant = next(k for k, v in setup.inputs.items() if v is inp)
    n = setup.model.arm.n
    order = inp.levant_lambdas.shape[0] - 1
    z = np.zeros
    x = setup.x0.copy()
    wp = make_work(inp.p)
    wm = make_work(inp.p_m)
    pm = z(2 * n)
    u = z(n)
    sig = z((K.N_SIG, n))
    ax = z((K.N_AX, 3))
    sense = K.SenseBuffers(x=x, wp=wp, fault_state=z(FAULT_STATE_COLS * inp.sense.faults.shape[0]), pm=pm,
                           fp=z(2 * n))
    nan = np.full(n, np.nan)
    est_in = EstimatorInput(
        y=sig[K.SIG_Y], qd_lev=sig[K.SIG_QD_M], pm=pm, x3m=sig[K.SIG_X3M], fm=ax[K.AX_FM],
        u=u, v0=z(n), p_m=inp.p_m, wm=wm, oracle_q=nan, oracle_qd=nan.copy())
    est_out = EstimatorOutput(
        q=sig[K.SIG_Q_E], qd=sig[K.SIG_QD_E], f1=sig[K.SIG_F1_E], y_hat=sig[K.SIG_Y_E],
        f2=z(3), f_model=ax[K.AX_FMODEL], flag=z(n), force_flag=z(1))
    return K.KernelBuffers(
        x=x, wp=wp, wm=wm, u=u, pm=pm,
        zl=z((n, 2)), lev=z((n, order + 1)), imp_st=z(9),
        est_states=copy.deepcopy(setup.est_states[variant]), est_in=est_in, est_out=est_out,
        ik_A=z((n, n)), ik_L=z((n, n)), mem=z((K.N_MEM, n)),
        sig=sig, ax=ax, scr=z((K.N_SCR, n)), scr3=z((K.N_SCR3, 3)),
        out=np.full((setup.n_save, setup.width), np.nan),
        status=np.zeros(3, dtype=np.int64), t_fail=z(1), sense=sense)


def _state_name(setup: SimulationSetup, index: int) -> str:
    n = setup.model.arm.n
    names = setup.model.joint_names
    for key, sl in state_slices(n).items():
        if sl.start <= index < sl.stop:
            return f"{key}[{names[index - sl.start]}]"
    return f"state[{index}]"


def run_variant(setup: SimulationSetup, name: str,
                progress: Callable[[float], None] | None = None) -> dict:
    """Run one variant; returns buffers' output rows, status and wall time.

    Ctrl-C (KeyboardInterrupt) between kernel chunks returns the rows simulated so far
    with status ``"interrupted"`` and the time reached in ``time``.
    """
    inp = setup.inputs[name]
    buf = _buffers(setup, inp, name)
    loop = setup.loop
    with _compiling(loop):  # compile (or load the cache) outside the timing
        K.run_kernel(inp, buf, 0, 0, 0, loop)
    chunk = max(1, setup.n_steps // 50)
    chunk = (chunk // inp.config[K.C_SAVE_EVERY] + 1) * inp.config[K.C_SAVE_EVERY] \
        * inp.config[K.C_CTRL_EVERY]
    row = 0
    wall = 0.0
    step = 0
    try:
        while step <= setup.n_steps:
            t0 = _time.perf_counter()
            row = K.run_kernel(inp, buf, step, step + chunk, row, loop)
            wall += _time.perf_counter() - t0
            step += chunk
            if progress is not None:
                progress(min(1.0, step / max(setup.n_steps, 1)))
            if buf.status[K.STATUS_CODE] != K.ST_OK:
                break
    except KeyboardInterrupt:
        t_int = max(row - 1, 0) * float(inp.settings[K.R_DT]) * int(inp.config[K.C_SAVE_EVERY])
        st = Status.INTERRUPTED
        return {"out": buf.out[:max(row, 1)], "rows": row, "status": st.label, "code": st,
                "message": f"{st.message} at t = {t_int:.6g} s", "time": t_int,
                "wall_time_s": wall}
    return _result(setup, buf, row, wall)


def _result(setup: SimulationSetup, buf, row: int, wall: float) -> dict:
    """A finished run's output rows, status, message and wall time (`run_variant`)."""
    st = Status.of(int(buf.status[K.STATUS_CODE]))
    if st is Status.OK:
        message = st.message
        t_fail = None
    else:
        t_fail = float(buf.t_fail[0])
        state = _state_name(setup, int(buf.status[K.STATUS_INDEX])) if st in (
            Status.NONFINITE, Status.BOUNDS) else ""
        message = f"{st.message} at t = {t_fail:.6g} s" + (f" ({state})" if state else "") + \
            f"; state = {np.array2string(buf.x, precision=4)}"
    return {"out": buf.out[:max(row, 1)], "rows": row, "status": st.label, "code": st,
            "message": message, "time": t_fail, "wall_time_s": wall}


def to_dataset(setup: SimulationSetup, results: dict) -> xr.Dataset:
    import xarray as xr

    n = setup.model.arm.n
    off, _ = S.offsets(n)
    t = np.arange(setup.n_save) * setup.scenario.time.dt * setup.scenario.time.save_every
    names = list(results)
    data = {}
    for k, (sig, kind, units, long_name) in enumerate(S.SIGNALS):
        size = {"joint": n, "axis": 3, "scalar": 1}[kind]
        arr = np.full((len(names), setup.n_save, size), np.nan)
        for v, name in enumerate(names):
            out = results[name]["out"]
            rows = results[name]["rows"]
            arr[v, :rows] = out[:rows, off[k]:off[k] + size]
        dims = ("variant", "time") + ({"joint": ("joint",), "axis": ("axis",),
                                       "scalar": ()}[kind])
        values = arr if kind != "scalar" else arr[..., 0]
        data[sig] = xr.Variable(dims, values, {"units": units, "long_name": long_name})
    codes = [int(results[k].get("code", Status.OK)) for k in names]
    data["status"] = xr.Variable(("variant",), np.array(codes, dtype=np.int64), {
        "long_name": "run status (hydroftc.engine.status.Status)",
        "flag_values": np.array([int(s) for s in Status], dtype=np.int64),
        "flag_meanings": " ".join(s.name.lower() for s in Status)})
    data["message"] = xr.Variable(("variant",), np.array([results[k]["message"] for k in names],
                                                         dtype=str), {"long_name": "run status message"})
    data["t_fail"] = xr.Variable(("variant",), np.array(
        [np.nan if results[k]["time"] is None or codes[i] == Status.OK else results[k]["time"]
         for i, k in enumerate(names)], dtype=float),
        {"units": "s", "long_name": "time the run stopped (NaN: completed)"})
    sc = setup.scenario
    ds = xr.Dataset(data, coords={"variant": names, "time": ("time", t, {"units": "s"}),
                                  "joint": list(setup.model.joint_names), "axis": list(AXES)})
    ds.attrs.update(
        scenario=sc.name, dt=sc.time.dt, t_end=sc.time.t_end, mode=sc.trajectory.mode,
        status=json.dumps({k: {"status": r["status"], "message": r["message"], "time": r["time"]}
                           for k, r in results.items()}),
        wall_time_s=json.dumps({k: r["wall_time_s"] for k, r in results.items()}),
        variant_labels=json.dumps({k: sc.variants[k].label or k for k in names}),
        # read it with hydroftc.analysis.metrics.variant_oracle
        variant_oracle=json.dumps({k: is_oracle(sc.variants[k], sc.observer) for k in names}),
        wall_offset=sc.environment.offset_m if sc.environment.enabled else np.nan,
        steps=setup.n_steps,
        control_period_s=sc.time.dt * sc.time.ctrl_every,
    )
    return ds


def simulate(scenario: Scenario | str, *, dt: float | None = None, t_end: float | None = None,
             variant: str | None = None,
             progress: Callable[[str, float], None] | None = None,
             estimators=None) -> xr.Dataset:
    """Run the scenario's variants (or one) and return the results as a Dataset.
    ``estimators``: more estimators for its kernel to hold (`build_setup`)."""
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    setup = build_setup(sc, dt=dt, t_end=t_end, variant=variant, estimators=estimators)
    results = {}
    for name in setup.inputs:
        cb = (lambda f, _n=name: progress(_n, f)) if progress is not None else None
        results[name] = run_variant(setup, name, cb)
        if results[name]["status"] == "interrupted":  # Ctrl-C: keep what ran, stop there
            break
    return to_dataset(setup, results)


# ----------------------------------------------------------------------------- batches

#: How `simulate_batch` runs its points: ``"threads"`` (a thread pool; each thread runs
#: whole points as `simulate` does, the compiled kernel releasing the GIL: ``nogil``) or
#: ``"prange"`` (all setups first, then every run of every point in one `run_batch` call,
#: ``prange`` over the runs, then the Datasets).
BATCH_METHODS = ("threads", "prange")


def _scenario(s) -> Scenario:
    return s if isinstance(s, Scenario) else load_scenario(s)


class _Cancelled(Exception):
    """Raised between kernel chunks in a batch's worker thread after an interrupt."""


def _simulate_one(sc, dt, t_end, finish, stop, estimators):
    def check(_name, _f):
        if stop.is_set():
            raise _Cancelled

    t0 = _time.perf_counter()
    ds = simulate(sc, dt=dt, t_end=t_end, progress=check, estimators=estimators)
    res = ds if finish is None else finish(ds)
    return res, _time.perf_counter() - t0


def _iter_threads(scs, dt, t_end, workers, finish, estimators):
    import threading
    from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait

    stop = threading.Event()
    if workers == 1:  # no pool: the calling thread
        for i, sc in enumerate(scs):
            t0 = _time.perf_counter()
            try:
                res, sec = _simulate_one(sc, dt, t_end, finish, stop, estimators)
            except Exception as err:  # noqa: BLE001 (handed to the caller)
                res, sec = err, _time.perf_counter() - t0
            yield i, res, sec
        return
    ex = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="hydroftc-batch")
    finished = False
    try:
        pending = {ex.submit(_simulate_one, sc, dt, t_end, finish, stop, estimators): i
                   for i, sc in enumerate(scs)}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                i = pending.pop(f)
                err = f.exception()
                yield (i, err, math.nan) if err is not None else (i, *f.result())
        finished = True
    finally:  # interrupted: drop the queued points, stop those in flight at their next chunk
        if not finished:
            stop.set()
        ex.shutdown(wait=finished, cancel_futures=True)


def _iter_prange(scs, dt, t_end, workers, finish, estimators):
    import numba
    from numba.typed import List

    setups: dict[int, SimulationSetup] = {}
    sec: dict[int, float] = {}
    for i, sc in enumerate(scs):
        t0 = _time.perf_counter()
        try:
            setups[i] = build_setup(sc, dt=dt, t_end=t_end, estimators=estimators)
        except Exception as err:  # noqa: BLE001
            yield i, err, _time.perf_counter() - t0
            continue
        sec[i] = _time.perf_counter() - t0
    # one run_batch call per compiled module and numba type of the runs' arguments
    groups: dict = {}
    bufs: dict = {}
    for i, setup in setups.items():
        for name, inp in setup.inputs.items():
            buf = _buffers(setup, inp)
            with _compiling(setup.loop):  # compile or load outside the batch
                K.run_kernel(inp, buf, 0, 0, 0, setup.loop)
            bufs[(i, name)] = buf
            key = (id(setup.batch), numba.typeof(inp), numba.typeof(buf))
            groups.setdefault(key, []).append((i, name))
    results: dict[int, dict] = {i: {} for i in setups}
    for runs in groups.values():
        inps, bl = List(), List()
        for i, name in runs:
            inps.append(setups[i].inputs[name])
            bl.append(bufs[(i, name)])
        rows = np.zeros(len(runs), dtype=np.int64)
        batch = setups[runs[0][0]].batch
        prev = numba.get_num_threads()
        numba.set_num_threads(max(1, min(workers, numba.config.NUMBA_NUM_THREADS)))
        t0 = _time.perf_counter()
        try:
            batch(inps, bl, rows)
        finally:
            numba.set_num_threads(prev)
        # the batch's time, shared out: each run's part of the threads' time
        wall = (_time.perf_counter() - t0) * min(workers, len(runs)) / len(runs)
        for k, (i, name) in enumerate(runs):
            results[i][name] = _result(setups[i], bufs[(i, name)], int(rows[k]), wall)
            sec[i] += wall
    for i, setup in setups.items():
        t0 = _time.perf_counter()
        try:
            ds = to_dataset(setup, {name: results[i][name] for name in setup.inputs})
            res = ds if finish is None else finish(ds)
        except Exception as err:  # noqa: BLE001
            res = err
        yield i, res, sec[i] + _time.perf_counter() - t0


def iter_batch(scenarios, *, dt: float | None = None, t_end: float | None = None,
               workers: int | None = None, method: str = "threads",
               finish: Callable | None = None):
    """Run many scenarios in this process; yield ``(index, result, seconds)`` as each
    finishes.

    ``result`` is the point's Dataset (exactly what `simulate` returns for it, but for
    the timing attribute ``wall_time_s``), or ``finish(ds)`` when `finish` is given (run
    in the worker thread, e.g. the metrics), or the exception the point raised (the other
    points go on); ``seconds`` is the point's wall time in its worker (set-up, kernel,
    Dataset, `finish`; with ``"prange"`` the kernel part is its share of the batch).
    `workers`: threads (default 1); `method`: one of `BATCH_METHODS`. Interrupted (Ctrl-C
    in the caller, or the generator closed), the queued points are dropped and those in
    flight stop at their next kernel chunk.
    Points sharing an arm structure and trajectory mode share one compiled kernel
    (compiled or loaded from numba's cache once per process), which holds the bundled
    estimators of all the points."""
    if method not in BATCH_METHODS:
        raise ValueError(f"method: {method!r} is not one of {BATCH_METHODS}")
    workers = max(1, int(workers or 1))
    scs = [_scenario(s) for s in scenarios]
    # the points' bundled estimators, so points of one arm structure share one kernel (a
    # plug-in stays with its own points: its make need not suit the others)
    estimators = {v.estimator for sc in scs for v in sc.variants.values()} \
        & set(K.ESTIMATOR_SET)
    it = _iter_threads if method == "threads" else _iter_prange
    yield from it(scs, dt, t_end, workers, finish, estimators)


def simulate_batch(scenarios, *, dt: float | None = None, t_end: float | None = None,
                   workers: int | None = None, method: str = "threads") -> list[xr.Dataset]:
    """`simulate` for many scenarios in one call: the Datasets in the order given (each
    equal to a one-at-a-time `simulate`, but for the timing attribute ``wall_time_s``);
    the first point that raises raises here. See `iter_batch`."""
    out: list = [None] * len(scenarios)
    for i, res, _ in iter_batch(scenarios, dt=dt, t_end=t_end, workers=workers,
                                method=method):
        if isinstance(res, BaseException):
            raise res
        out[i] = res
    return out

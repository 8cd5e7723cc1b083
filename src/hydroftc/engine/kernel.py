"""The closed loop of Fig. 2 in one numba-compiled loop with no allocation per step.

`run_loop` is a short loop over named stages. Per control step (every ``ctrl_every`` plant
steps): `_references`; `_sense` (sensors (9) with faults and noise); `_actuator_states`;
`_start_loop` (first sample only); estimate: `_levant` (Levant differentiator,
Remark 1), the oracle fields (`_oracle_state`, oracle variants only) and the dispatch to
the variant's estimator (a marked block of `run_loop`) (`hydroftc.estimation.interface`: a compiled
``step(params, state, inp, k, h, out)``; the bundled ones, `paper_eso_step` (the robust ESO
(13)/(38): `nb_eso_encoder_step`, `nb_eso_force_step`), `jump_hold_step`, `gravity_ekf_step` and `passthrough_step`,
are defined in this file because they call its physics); `_reconfigure` (the switch of
Fig. 2); `_outer_loop` (PB-IC (2)-(3) and the inverse
kinematics `_ik`, task mode); `_inner_controller` (FBSMC (27)-(31)) and the leakage ESO. Per
plant step: `_save_row` (decimated), `_plant_step` (RK4 of the plant with the valve input
held), `_check_state` (physical bounds).

Physics. The plant and the nominal model are evaluated by the engine (`hydroftc.engine`) on
flat arrays: ``inp.p`` / ``buf.wp`` (plant parameters and work) and ``inp.p_m`` /
``buf.wm`` (nominal model). This file is also the template of the generated kernels:
`hydroftc.engine.codegen.generated_kernel` copies it into a module after the straight-line
physics of an arm structure, dropping the block of generic physics imports marked below, so
the same stages call the specialised functions (``rk4_step``, ``plant_outputs``,
``controller_terms``, ``controller_terms_free``, ``model_acceleration``,
``model_acceleration_free``, ``kinematics``, ``fk``, ``jacobian``,
``jacobian_dot_qd``, ``mass_matrix``, ``bias``). Every model evaluation of the estimators
and the controller is a stage of this file for that reason: the inverse kinematics `_ik`
and the EKF's model `_ekf_model` (the filter's algebra stays in `hydroftc.estimation.ekf`,
like the ESO's and the detector's). Compiled as it stands, this module is the generic
engine path (any arm, no code generation).

Estimators. The estimators a kernel can run are its estimator set: the bundled ones in
`ESTIMATOR_SET` order, then the registered plug-ins its scenario's variants use. Their
parameters and states are the tuples ``inp.est_params`` / ``buf.est_states`` (one entry per
estimator of the set; ``config[C_ESTIMATOR]`` is the variant's index), so every variant
of a scenario runs one compiled kernel. The dispatch (a block marked in `run_loop`) has one
branch per estimator of the bundled set. Another set's kernel is a loop module written by
`hydroftc.engine.codegen.loop_source`: `run_loop` and the functions after it, with that
set's dispatch (and the plug-ins' steps imported), over the stages of this file's copy for
the arm structure; so everything before `run_loop` is shared by every kernel of a
structure, and only `run_loop` and what follows it may differ between kernels.

Layouts. ``buf.sig`` (N_SIG, n) holds the controller's per-joint signals of the last control
step (rows `SIG_*`, saved with the plant state), ``buf.ax`` (N_AX, 3) its 3-vectors (rows
`AX_*`), ``buf.mem`` (N_MEM, n) the controller's memory between steps (rows `MEM_*`),
``buf.scr`` (N_SCR, n) and ``buf.scr3`` (N_SCR3, 3) scratch (rows `SCR_*`, `SCR3_*`, one
meaning each). ``inp.config`` (int64, `C_*`) and ``inp.settings`` (float64, `R_*`) carry
the scenario's integer modes and real settings.

What the controller may see: only the `_sense` stage reads the plant (state ``x``, its
outputs in ``wp``, the plant's parameters ``p`` and the fault table); it writes the sensor
readings ``y`` (encoders), ``pm`` (chamber pressures), ``fm`` (force sensor). Observers,
the reconfiguration switch and the controllers work on those readings and on the nominal
model (``p_m``) only; besides `_sense`, the plant state is touched by the plant step, the
bounds check and the saving of outputs (tests check this on the source). Noise sample ``k``
(the control-step index) of each sensor channel is a function of the seed, the channel and
``k`` only (`faults.nb_normal`), so a run gives the same samples however it is split into
chunks.
"""

from __future__ import annotations

import sys
from typing import NamedTuple

import numpy as np
from numba import prange

from hydroftc._jit import jit, jit_alloc, jit_inline, jit_loop, jit_parallel, jit_stage, unlikely
from hydroftc._linalg import cholesky_apply, cholesky_factor
from hydroftc._trig import tanh_tab
from hydroftc.control.fbsmc import nb_sign
from hydroftc.control.ik import nb_dls_solve
from hydroftc.control.impedance import nb_impedance_step
from hydroftc.control.trajectories import nb_eval
from hydroftc.engine import physics as _physics
from hydroftc.engine import signals as S
from hydroftc.engine.layout import P_HYD, P_WALL, W_F, W_FLAG, W_H, W_J, W_M, W_X
from hydroftc.engine.physics import _at, geometry, valve_command, x3_drift, x3_terms
from hydroftc.engine.status import Status
from hydroftc.estimation.detector import nb_detector_step, nb_jump_hold_step
from hydroftc.estimation.ekf import nb_ekf_begin, nb_ekf_step
from hydroftc.estimation.eso import nb_eso_encoder_step, nb_eso_force_step, nb_leakage_step
from hydroftc.estimation.levant import nb_levant_step_gains
from hydroftc.faults import (
    SENSOR_ENCODER,
    SENSOR_FORCE,
    SENSOR_PRESSURE,
    nb_fault_values,
    nb_normal,
    nb_reading_fault,
)
from hydroftc.model.environment import E_KE, E_NX, E_NY, E_NZ, E_OFFSET, E_ON
from hydroftc.model.hydraulics import H_A1, H_A2, H_PMAX, H_PMIN, H_QMAX, H_QMIN, N_H

# ---- generic physics (a generated kernel replaces this block with its own functions) ----
bias = _physics.bias
controller_terms = _physics.controller_terms
controller_terms_free = _physics.controller_terms_free
fk = _physics.fk
jacobian = _physics.jacobian
jacobian_dot_qd = _physics.jacobian_dot_qd
kinematics = _physics.kinematics
mass_matrix = _physics.mass_matrix
model_acceleration = _physics.model_acceleration
model_acceleration_free = _physics.model_acceleration_free
plant_outputs = _physics.plant_outputs
rk4_step = _physics.rk4_step
N_JOINTS = 0  # any joint count (a generated kernel states its arm's: `run_loop`)
# ---- end of generic physics ----

# configuration integers (indices into KernelInput.config)
C_STEPS, C_CTRL_EVERY, C_SAVE_EVERY, C_MODE, C_ORACLE, C_RQ, C_RQD, C_RF, C_X3D, \
    C_IK_ITERS, C_ESTIMATOR = range(11)
# C_ORACLE: 1 when the variant is labelled oracle (scenario.is_oracle): the kernel then fills
# the oracle fields of EstimatorInput with the true state (NaN otherwise);
# C_ESTIMATOR: the variant's estimator, an index into the kernel's estimator set
N_CONFIG = 11
MODE_JOINT = 0
MODE_TASK = 1
# model_state of (13) (estimation.eso.MODEL_STATES): true (oracle), measured, estimated
MS_TRUE, MS_MEASURED, MS_ESTIMATED = range(3)
# real-valued settings (indices into KernelInput.settings)
# R_STEPS_PER_S: 1/dt when that is an integer (then t = step / (1/dt) is exact), else 0
R_DT, R_IK_MU, R_IK_TOL, R_DELTA, R_X3D_TAU, R_LEVANT_L, R_STEPS_PER_S = range(7)
N_SETTINGS = 7
# the bundled estimators (hydroftc.estimation.bundled), in the order of a kernel's set;
# "passthrough": the estimates are the measurements (encoder reading, its Levant derivative,
# zero encoder and force faults: no observer runs); with feedback "estimated" it must
# reproduce feedback "measured" exactly,
# which tests that the reconfiguration switch is the only difference between variants.
ESTIMATOR_SET = ("paper_eso", "jump_hold", "gravity_ekf", "passthrough")
# whether run_loop has the task-mode outer loop (PB-IC and IK): a generated kernel for a
# joint-mode scenario (a loop module, hydroftc.engine.codegen.loop_source) has it False
OUTER_LOOP = True
# status codes (hydroftc.engine.status.Status)
ST_OK = int(Status.OK)
ST_NONFINITE = int(Status.NONFINITE)
ST_BOUNDS = int(Status.BOUNDS)
ST_IK = int(Status.IK)
ST_MASS = int(Status.MASS)
ST_ESTIMATOR = int(Status.ESTIMATOR)
# buf.status entries
STATUS_CODE, STATUS_STEP, STATUS_INDEX = range(3)

# rows of buf.sig (n per row): the controller's signals of the last control step
SIG_Y, SIG_QD_M, SIG_Q_E, SIG_QD_E, SIG_F1_E, SIG_Y_E, SIG_X1D, SIG_X2D, SIG_DX2D, SIG_X3M, \
    SIG_X3D, SIG_S1, SIG_S2, SIG_F1 = range(14)
N_SIG = 14
# rows of buf.ax (3 per row)
AX_FM, AX_F2, AX_FMODEL, AX_XD, AX_FD, AX_XREF, AX_DXREF, AX_DDXREF, AX_FC = range(9)
N_AX = 9
# rows of buf.mem (n per row): controller memory
MEM_X3D_PREV, MEM_X3D_DOT, MEM_DELTA_HAT, MEM_Q_REF = range(4)
N_MEM = 4
# rows of buf.scr (n per row) and buf.scr3 (3 per row): scratch
SCR_Q_C, SCR_QD_C, SCR_ACC, SCR_TMP, SCR_HVEC, SCR_FGU, SCR_TAU_MEAS, SCR_TAU_EXT = range(8)
N_SCR = 8
SCR3_IMP_ACC, SCR3_IK_E, SCR3_F_NET = range(3)
N_SCR3 = 3
# columns of inp.fb (n, 5): FBSMC gains of (27)-(31) (control.fbsmc.FbsmcGains.array)
FB_LAM, FB_K1, FB_ETA1, FB_K2, FB_ETA2, FB_GAMMA = range(6)  # FbsmcGains.array columns


class SenseInput(NamedTuple):
    """What the sensors read of the plant's definition (the `_sense` stage only)."""

    p: np.ndarray  # plant parameters (hydroftc.engine.layout)
    faults: np.ndarray  # (n_faults, 10) fault table (hydroftc.faults)
    noise_keys: np.ndarray  # uint64 (3n + 3 + n_faults,): encoders, P1, P2, force, fault rows
    noise_sigma: np.ndarray  # (3n + 3,) standard deviations: rad, Pa, N (same order)
    reading_faults: np.ndarray  # int64 (3n + 3,): 1 where a stuck / gain / noise row acts
    exact_readings: bool  # no noise and no reading_faults: each reading = truth + fault


class SenseBuffers(NamedTuple):
    """The plant's state and work as the sensors see them, and the sensor buffers."""

    x: np.ndarray  # (4n,) plant state (the array of KernelBuffers.x)
    wp: np.ndarray  # plant work (the array of KernelBuffers.wp)
    fault_state: np.ndarray  # (FAULT_STATE_COLS * n_faults,)
    pm: np.ndarray  # (2n,) measured chamber pressures [P1 (n), P2 (n)], Pa
    fp: np.ndarray  # (2n,) true pressure-sensor faults, Pa


class KernelInput(NamedTuple):
    p: np.ndarray  # plant parameters (hydroftc.engine.layout.pack_params)
    p_m: np.ndarray  # nominal-model parameters (observers, controller, IK)
    traj: np.ndarray
    traj_counts: np.ndarray
    eso: tuple  # EsoDiscrete (the leakage ESO; the paper's ESO has its own in est_params)
    fb: np.ndarray  # (n, 6) FBSMC gains, columns FB_*
    imp: np.ndarray  # (5, 3) impedance gains
    levant_lambdas: np.ndarray  # (order+1,) Levant gains lambda_i
    levant_line_gains: np.ndarray  # (order+1,) -lambda_i L^(1/p), nb_levant_line_gains
    est_params: tuple  # parameters of each estimator of the kernel's set (interface)
    config: np.ndarray  # int64 (N_CONFIG,)
    settings: np.ndarray  # float64 (N_SETTINGS,)
    sig_off: np.ndarray  # int64 signal offsets
    sense: SenseInput


class KernelBuffers(NamedTuple):
    x: np.ndarray  # (4n,) plant state, in/out
    wp: np.ndarray  # plant work (hydroftc.engine.layout.make_work)
    wm: np.ndarray  # nominal-model work
    u: np.ndarray  # (n,) valve inputs, V
    pm: np.ndarray  # (2n,) pressure-sensor readings (the array of SenseBuffers.pm), Pa
    zl: np.ndarray  # (n, 2) leakage ESO
    lev: np.ndarray  # (n, order+1) Levant states
    imp_st: np.ndarray  # (9,) impedance filter
    est_states: tuple  # state of each estimator of the kernel's set (fresh per run)
    est_in: tuple  # EstimatorInput: views of sig, ax, pm, u, wm and its own v0, oracle_q/qd
    est_out: tuple  # EstimatorOutput: views of sig's *_E rows, ax's FMODEL; f2, flags own
    ik_A: np.ndarray  # (n, n) IK scratch
    ik_L: np.ndarray  # (n, n)
    mem: np.ndarray  # (N_MEM, n) controller memory
    sig: np.ndarray  # (N_SIG, n) signals of the last control step
    ax: np.ndarray  # (N_AX, 3)
    scr: np.ndarray  # (N_SCR, n) scratch
    scr3: np.ndarray  # (N_SCR3, 3) scratch
    out: np.ndarray  # (n_save, width)
    status: np.ndarray  # int64 (3,): code, step, state index
    t_fail: np.ndarray  # (1,)
    sense: SenseBuffers  # x, wp, fault_state, pm, fp (shared arrays)


@jit_stage
def _hyd(p, j, col):
    """Actuator-table entry ``col`` (`hydroftc.model.hydraulics.H_*`) of joint j in ``p``."""
    return _at(p, int(p[P_HYD]) + j * N_H + col)


@jit_stage
def _nonzero3(v):
    """Whether a 3-vector (a force, N) has an entry other than 0 (a nan counts as one)."""
    return v[0] != 0.0 or v[1] != 0.0 or v[2] != 0.0


@jit_stage
def _wall_on(params):
    """Whether the environment of ``params`` (the plant's or the nominal model's) has a wall."""
    return _at(params, int(params[P_WALL]) + E_ON) != 0.0


@jit_stage
def _plant_outputs(inp, buf, x):
    """End-effector position X (3,) m and contact force F (3,) N of the plant state x (views
    into the plant work; also leaves V and J there)."""
    wp = buf.wp
    plant_outputs(inp.p, wp, x)
    ox = int(inp.p[W_X])
    oF = int(inp.p[W_F])
    return wp[ox:ox + 3], wp[oF:oF + 3]


@jit_stage
def _references(traj, counts, mode, t, sig, ax):
    """Trajectory at t: joint mode x1d, x2d, x2d' (rows of sig); task mode X_d, its two
    derivatives and F_d (rows of ax). Returns whether a desired force is on."""
    fd_on = False
    if mode == MODE_JOINT:
        for j in range(sig.shape[1]):
            sig[SIG_X1D, j], sig[SIG_X2D, j], sig[SIG_DX2D, j] = nb_eval(traj, counts, j, t)
    else:
        for k in range(3):
            ax[AX_XD, k], ax[AX_DXREF, k], ax[AX_DDXREF, k] = nb_eval(traj, counts, k, t)
            ax[AX_FD, k] = nb_eval(traj, counts, 3 + k, t)[0]
            if ax[AX_FD, k] != 0.0:
                fd_on = True
    return fd_on


@jit_stage
def _sense(inp, buf, k, t, h, fd_on, y, fm, f1, f2):
    """Sensors (9) at control sample `k` (time t): the only stage that reads the plant.

    Writes the readings ``y`` (n,) rad, ``buf.pm`` (2n,) Pa, ``fm`` (3,) N, and the true
    faults ``f1`` (n,), ``f2`` (3,), ``buf.fp`` (2n,) for the outputs.
    """
    x = buf.x
    n = y.shape[0]
    if _wall_on(inp.p):
        _, F = _plant_outputs(inp, buf, x)
    else:  # no wall: F = 0, which the plant leaves in its work (skips kinematics and fk)
        oF = int(inp.p[W_F])
        F = buf.wp[oF:oF + 3]
    in_contact = _nonzero3(F)
    nb_fault_values(inp.faults, buf.fault_state, t, h, fd_on, in_contact, f1, f2, buf.fp)
    keys = inp.noise_keys
    sig = inp.noise_sigma
    rf = inp.reading_faults  # faults.reading_fault_channels
    fkeys = keys[3 * n + 3:]  # one stream per fault row (kind "noise")
    fs = buf.fault_state
    if inp.exact_readings:  # the same sums as below, without the per-channel tests
        for j in range(n):
            y[j] = x[j] + f1[j]
        for c in range(2 * n):
            buf.pm[c] = x[2 * n + c] + buf.fp[c]
        for a in range(3):
            fm[a] = F[a] + f2[a]
        return
    for j in range(n):
        e = sig[j] * nb_normal(keys[j], k) if sig[j] > 0.0 else 0.0
        if rf[j]:
            f1[j] = nb_reading_fault(inp.faults, fs, fkeys, t, k, SENSOR_ENCODER, j, x[j], f1[j],
                                     e)
        y[j] = x[j] + f1[j]
        if sig[j] > 0.0:
            y[j] += e
    for c in range(2 * n):
        s = n + c
        e = sig[s] * nb_normal(keys[s], k) if sig[s] > 0.0 else 0.0
        if rf[s]:
            buf.fp[c] = nb_reading_fault(inp.faults, fs, fkeys, t, k, SENSOR_PRESSURE, c,
                                         x[2 * n + c], buf.fp[c], e)
        buf.pm[c] = x[2 * n + c] + buf.fp[c]
        if sig[s] > 0.0:
            buf.pm[c] += e
    for a in range(3):
        s = 3 * n + a
        e = sig[s] * nb_normal(keys[s], k) if sig[s] > 0.0 else 0.0
        if rf[s]:
            f2[a] = nb_reading_fault(inp.faults, fs, fkeys, t, k, SENSOR_FORCE, a, F[a], f2[a], e)
        fm[a] = F[a] + f2[a]
        if sig[s] > 0.0:
            fm[a] += e


@jit_stage
def _oracle_state(x, q, qd):
    """The paper's (13) as written evaluates its model at the TRUE x1, x2: an oracle that
    only a simulation has (``model_state = "true"``; such variants are labelled oracle)."""
    n = q.shape[0]
    for j in range(n):
        q[j] = x[j]
        qd[j] = x[n + j]


@jit_stage
def _actuator_states(p_m, pm, x3m):
    """Measured actuator states ``x3 = A1 P1 - A2 P2`` (10) (n,) N or N m, nominal areas."""
    n = x3m.shape[0]
    for j in range(n):
        x3m[j] = _hyd(p_m, j, H_A1) * pm[j] - _hyd(p_m, j, H_A2) * pm[n + j]


@jit_stage
def _start_loop(mode, sig, lev, zl, q_ref, v0):
    """First control sample: the Levant differentiator and the leakage ESO start from the
    first readings and the reference velocity ``v0`` (joint mode; 0 in task mode, written
    for the estimators, which start themselves at k = 0); the IK from the encoder readings."""
    n = sig.shape[1]
    y = sig[SIG_Y]
    for j in range(n):
        v0[j] = sig[SIG_X2D, j] if mode == MODE_JOINT else 0.0
        lev[j, 0] = y[j]
        lev[j, 1] = v0[j]
        if lev.shape[1] > 2 and mode == MODE_JOINT:
            lev[j, 2] = sig[SIG_DX2D, j]
        zl[j, 0] = sig[SIG_X3M, j]
        q_ref[j] = y[j]


@jit_stage
def _levant(lev, y, h, line_gains, qd_m):
    """Levant differentiator (Remark 1) of each encoder reading; qd_m (n,) rad/s.
    line_gains: ``-lambda_i L^(1/p)`` per line (`nb_levant_line_gains`, computed once)."""
    for j in range(y.shape[0]):
        nb_levant_step_gains(lev[j], y[j], h, line_gains)
        qd_m[j] = lev[j, 1]


@jit_stage
def _model_accel(p_m, wm, q, qd, x3m, fm, zf2, f_net, out):
    """Nominal-model acceleration ``M^-1 (J_a x3 + J^T (f_m - xf2_hat) - C qd - G - D qd)``
    (n,) rad/s^2 (eqs. (4)-(5)); False when M is not positive definite."""
    for k in range(3):
        f_net[k] = fm[k] - zf2[k]
    if not _nonzero3(f_net):
        model_acceleration_free(p_m, wm, q, qd, x3m, out)  # J^T f = 0: no Jacobian
    else:
        model_acceleration(p_m, wm, q, qd, x3m, f_net, out)
    return wm[int(p_m[W_FLAG])] == 0.0


@jit_stage
def model_wall_force(p_m, wm, q, out):
    """Wall force of the nominal environment at fk(q): ``K_e max(0, pen) n`` (3,) N (the
    model force of (38); plug-in estimators call it too: `hydroftc.estimation.hybrid`)."""
    for k in range(3):
        out[k] = 0.0
    if not _wall_on(p_m):
        return
    ow = int(p_m[P_WALL])
    kinematics(p_m, wm, q)
    fk(p_m, wm)
    ox = int(p_m[W_X])
    nx, ny, nz = _at(p_m, ow + E_NX), _at(p_m, ow + E_NY), _at(p_m, ow + E_NZ)
    pen = _at(p_m, ow + E_OFFSET) - (nx * wm[ox] + ny * wm[ox + 1] + nz * wm[ox + 2])
    if pen > 0.0:
        ke = _at(p_m, ow + E_KE)
        out[0] = ke * pen * nx
        out[1] = ke * pen * ny
        out[2] = ke * pen * nz


# ---- bundled estimators: the step functions of hydroftc.estimation.bundled --------------
# (defined here because they evaluate the nominal model with this module's physics, which a
# generated kernel specialises; parameters and states: the named tuples of bundled.py).
# Inlined into run_loop (numba IR, `jit_inline`): as real calls they ran 15-18 % slower
# per step (the arrays of their tuples passed one by one), measured without reference
# counting. The "compile" kernel build (hydroftc._jit: the test suite) makes them real
# calls, which cuts the cold compile; a plug-in's step is always a real call, through a
# function with numba's runtime on (`jit_plugin`, written by codegen.estimate_source).


@jit_inline
def _eso_steps(eso, z, zf2, inp, acc, out):
    """The paper's ESO: one step of (13)/(38) (`nb_eso_step`: the encoder part, then
    `_eso_force_part`)."""
    nb_eso_encoder_step(eso, z, inp.y, acc)
    _eso_force_part(eso, zf2, inp, out)


@jit_inline
def _eso_force_part(eso, zf2, inp, out):
    """The force part (38) alone (it reads nothing of the encoder part; also the part the
    estimators that estimate the angles themselves run), with the model force
    ``out.f_model`` at the estimator's angle estimate before the step; ``out.f2`` = the
    force-fault estimate."""
    nb_eso_force_step(eso, zf2, inp.fm, out.f_model)
    for k in range(3):
        out.f2[k] = zf2[k]


@jit_inline
def _start_eso(z, zf2, inp):
    """The ESO (13)/(38) at the first sample: the reading, the reference velocity, no
    encoder fault, the force fault equal to the force reading (no wall force assumed)."""
    for j in range(z.shape[0]):
        z[j, 0] = inp.y[j]
        z[j, 1] = inp.v0[j]
        z[j, 2] = 0.0
    _start_force_part(zf2, inp)


@jit_inline
def _start_force_part(zf2, inp):
    """The force part (38) at the first sample: the force fault equal to the reading."""
    for k in range(3):
        zf2[k] = inp.fm[k]


@jit_inline
def paper_eso_step(P, st, inp, k, h, out):
    """The paper's robust ESO (13)/(38) (`hydroftc.estimation.eso`): its model terms at the
    state of ``P.model_state`` (true: the oracle fields; measured: the readings and their
    Levant derivative; estimated: its own estimates), its model force at its own angle
    estimate. Flags: `nb_detector_step`. Returns a `Status` code."""
    z = st.z
    zf2 = st.zf2
    q_c = st.q_c
    qd_c = st.qd_c
    n = z.shape[0]
    if unlikely(k == 0):
        _start_eso(z, zf2, inp)
    ms = P.model_state[0]
    for j in range(n):
        if ms == MS_TRUE:
            q_c[j] = inp.oracle_q[j]
            qd_c[j] = inp.oracle_qd[j]
        elif ms == MS_MEASURED:
            q_c[j] = inp.y[j]
            qd_c[j] = inp.qd_lev[j]
        else:
            q_c[j] = z[j, 0]
            qd_c[j] = z[j, 1]
    if unlikely(not _model_accel(inp.p_m, inp.wm, q_c, qd_c, inp.x3m, inp.fm, zf2, st.f_net,
                                 st.acc)):
        return ST_MASS
    for j in range(n):
        q_c[j] = z[j, 0]
    model_wall_force(inp.p_m, inp.wm, q_c, out.f_model)
    _eso_steps(P.eso, z, zf2, inp, st.acc, out)
    eso_c = P.eso.c
    for j in range(n):
        out.q[j] = z[j, 0]
        out.qd[j] = z[j, 1]
        out.f1[j] = z[j, 2]
        c = eso_c[j]
        out.y_hat[j] = (z[j, 0] + z[j, 2] + c * inp.y[j]) / (1.0 + c)
    nb_detector_step(P.det, out, out.f1, out.f2)
    return ST_OK


@jit_stage
def _difference_column(D, j, acc, sign, inv2):
    """Column j of a central difference into D: the + evaluation ``acc`` first (sign > 0),
    then the - one (the column becomes ``(a+ - a-) * inv2``)."""
    for i in range(acc.shape[0]):
        D[i, j] = acc[i] if sign > 0.0 else (D[i, j] - acc[i]) * inv2


@jit_stage
def _ekf_model(ekf, ekf_st, p_m, wm, full):
    """The EKF's model (estimation/ekf.py) on the nominal model: ``a0 = a(x_q, x_qd, u)``
    with ``u = ekf_st.u_prev`` and, if ``full``, the central differences ``da/dq``, ``da/dqd``
    (into ``ekf_st``). 2n + 1 kinematics / mass-matrix / Cholesky evaluations (q
    perturbations); the qd perturbations reuse the nominal configuration's factor. Returns
    False if a mass matrix is not positive definite."""
    n = ekf_st.u_prev.shape[0]
    eps = ekf.fd[0]
    inv2 = 0.5 / eps
    x_hat = ekf_st.x
    u = ekf_st.u_prev
    qb = ekf_st.qb
    qdb = ekf_st.qdb
    Mm = ekf_st.M
    LM = ekf_st.LM
    rhs = ekf_st.rhs
    acc = ekf_st.acc
    a0 = ekf_st.a0
    dadq = ekf_st.dadq
    dadqd = ekf_st.dadqd
    damp = ekf.damp
    oM = int(p_m[W_M])
    oh = int(p_m[W_H])
    ok = True
    n_pos = 2 * n + 1 if full else 1
    for k in range(n_pos):
        jq = (k - 1) // 2  # perturbed joint (k >= 1)
        sq = 1.0 if (k % 2 == 1) else -1.0
        for i in range(n):
            qb[i] = x_hat[i]
        if k >= 1:
            qb[jq] += sq * eps
        kinematics(p_m, wm, qb)
        mass_matrix(p_m, wm)
        for i in range(n):
            for j in range(n):
                Mm[i, j] = wm[oM + i * n + j]
        if not cholesky_factor(Mm, LM):
            ok = False
            break
        n_vel = 2 * n + 1 if (k == 0 and full) else 1
        for m in range(n_vel):
            jv = (m - 1) // 2
            sv = 1.0 if (m % 2 == 1) else -1.0
            for i in range(n):
                qdb[i] = x_hat[n + i]
            if m >= 1:
                qdb[jv] += sv * eps
            bias(p_m, wm, qdb)
            for i in range(n):
                rhs[i] = u[i] - wm[oh + i] - damp[i] * qdb[i]
            cholesky_apply(LM, rhs, acc)
            if unlikely(k == 0):
                if m == 0:
                    for i in range(n):
                        a0[i] = acc[i]
                else:
                    _difference_column(dadqd, jv, acc, sv, inv2)
            else:
                _difference_column(dadq, jq, acc, sq, inv2)
    return ok


@jit
def ekf_step(ekf, ekf_st, p_m, wm, y, tau_meas, tau_ext):
    """One step of the gravity EKF (`hydroftc.estimation.ekf`) with its model evaluated on
    the nominal model ``(p_m, wm)`` (`_ekf_model`): y, tau_meas, tau_ext (n,). Returns
    False when a mass matrix or the innovation covariance was not positive definite. The
    offline re-run's step (`hydroftc.engine.offline`); `_ekf` makes the same three calls."""
    mode = nb_ekf_begin(ekf, ekf_st)
    ok = True
    if mode != 0:
        ok = _ekf_model(ekf, ekf_st, p_m, wm, mode == 1)
    return nb_ekf_step(ekf, ekf_st, mode, ok, y, tau_meas, tau_ext)


@jit_inline
def jump_hold_step(P, st, inp, k, h, out):
    """The project's jump-hold observer (estimation/detector.py) with the force part (38)
    of the paper's ESO at its angle estimate (the ESO's encoder part runs with a zero model
    input and is not used); model acceleration at (y - f_hat, qd_hat). Returns a `Status`
    code."""
    ds = st.det
    zj = ds.zj
    y = inp.y
    n = y.shape[0]
    if unlikely(k == 0):
        _start_force_part(st.zf2, inp)
        for j in range(n):
            zj[j, 0] = y[j]
            zj[j, 1] = inp.v0[j]
    q_c = st.q_c
    qd_c = st.qd_c
    for j in range(n):
        q_c[j] = zj[j, 0]
    model_wall_force(inp.p_m, inp.wm, q_c, out.f_model)
    _eso_force_part(P.eso, st.zf2, inp, out)
    for j in range(n):
        q_c[j] = y[j] - ds.fhat[j]
        qd_c[j] = zj[j, 1]
    if unlikely(not _model_accel(inp.p_m, inp.wm, q_c, qd_c, inp.x3m, inp.fm, st.zf2,
                                 st.f_net, st.acc)):
        return ST_MASS
    nb_jump_hold_step(P.det, ds, y, st.acc)
    for j in range(n):
        out.q[j] = zj[j, 0]
        out.qd[j] = zj[j, 1]
        out.f1[j] = ds.fhat[j]
        out.y_hat[j] = out.q[j] + out.f1[j]
    nb_detector_step(P.det, out, out.f1, out.f2)
    return ST_OK


@jit_inline
def gravity_ekf_step(P, st, inp, k, h, out):
    """The project's gravity-referenced EKF (estimation/ekf.py; its own parameters and state
    ``P.ekf``, ``st.ekf``), with the joint torques ``J_a x3`` of the pressure sensors and
    ``J^T (f_m - xf2_hat)`` at its angle estimate, and the force part (38) of the paper's
    ESO at its angle estimate. Returns a `Status` code."""
    y = inp.y
    n = y.shape[0]
    ekf_x = st.ekf.x
    if unlikely(k == 0):
        _start_force_part(st.zf2, inp)
        for j in range(n):
            ekf_x[j] = y[j]
            ekf_x[n + j] = inp.v0[j]
            ekf_x[2 * n + j] = 0.0
    q_c = st.q_c
    for j in range(n):
        q_c[j] = ekf_x[j]
    model_wall_force(inp.p_m, inp.wm, q_c, out.f_model)
    _eso_force_part(P.eso, st.zf2, inp, out)
    code = _ekf(P.ekf, st.ekf, inp.p_m, inp.wm, y, inp.x3m, inp.fm, st.zf2,
                q_c, st.tau_meas, st.tau_ext)
    if unlikely(code != ST_OK):
        return code
    for j in range(n):
        out.q[j] = ekf_x[j]
        out.qd[j] = ekf_x[n + j]
        out.f1[j] = ekf_x[2 * n + j]
        out.y_hat[j] = out.q[j] + out.f1[j]
    nb_detector_step(P.det, out, out.f1, out.f2)
    return ST_OK


@jit_inline
def _ekf(ekf, ekf_st, p_m, wm, y, x3m, fm, zf2, q_c, tau_meas, tau_ext):
    """One step of the EKF (estimation/ekf.py) with the joint torques ``J_a x3`` of the
    pressure sensors and ``J^T (f_m - xf2_hat)`` at its angle estimate. Returns a `Status`
    code."""
    n = y.shape[0]
    for j in range(n):
        q_c[j] = ekf_st.x[j]
    kinematics(p_m, wm, q_c)
    jacobian(p_m, wm)
    oj = int(p_m[W_J])
    for j in range(n):
        _, dxdq = geometry(p_m, j, q_c[j])
        tau_meas[j] = dxdq * x3m[j]
        v = 0.0
        for k in range(3):
            v += wm[oj + k * n + j] * (fm[k] - zf2[k])
        tau_ext[j] = v
    # the steps of `ekf_step`, called here directly (one compiled layer less)
    mode = nb_ekf_begin(ekf, ekf_st)
    ok = True
    if mode != 0:
        ok = _ekf_model(ekf, ekf_st, p_m, wm, mode == 1)
    if not nb_ekf_step(ekf, ekf_st, mode, ok, y, tau_meas, tau_ext):
        return ST_MASS
    return ST_OK


@jit_inline
def passthrough_step(P, st, inp, k, h, out):
    """No observer: the estimates are the readings and their Levant derivative, zero
    encoder and force faults. ``out.f_model``: the model wall force at the first reading
    (what the kernel reported before the estimator interface). Returns a `Status` code."""
    n = inp.y.shape[0]
    if unlikely(k == 0):
        model_wall_force(inp.p_m, inp.wm, inp.y, st.f_model)
    for j in range(n):
        out.q[j] = inp.y[j]
        out.qd[j] = inp.qd_lev[j]
        out.f1[j] = 0.0
        out.y_hat[j] = inp.y[j]
    for c in range(3):
        out.f2[c] = 0.0
        out.f_model[c] = st.f_model[c]
    nb_detector_step(P.det, out, out.f1, out.f2)
    return ST_OK




@jit_stage
def _reconfigure(cfg, sig, ax, f2_hat, q_c, qd_c):
    """The switch of Fig. 2: estimated or measured angle, velocity, force to the controller
    (the estimated force: the reading minus the force-fault estimate ``f2_hat``)."""
    for j in range(q_c.shape[0]):
        q_c[j] = sig[SIG_Q_E, j] if cfg[C_RQ] else sig[SIG_Y, j]
        qd_c[j] = sig[SIG_QD_E, j] if cfg[C_RQD] else sig[SIG_QD_M, j]
    use_est = cfg[C_RF] != 0
    for k in range(3):
        ax[AX_FC, k] = ax[AX_FM, k] - f2_hat[k] if use_est else ax[AX_FM, k]


@jit_stage
def _ik(p_m, wm, X, Xd, Xdd, q, qd, qdd, mu, max_iter, tol, A, L, b, dq, e):
    """Inverse kinematics of the nominal model (`hydroftc.control.ik`): damped Newton
    iterations for q (n,) (in/out, warm start) to reach X (3,) m, then qd = J# Xd and
    qdd = J# (Xdd - Jdot qd). Uses fk, J and Jdot qd of the engine on ``wm``; A, L (n, n),
    b, dq (n,), e (3,) scratch. Returns the final residual norm (m)."""
    n = q.shape[0]
    ox = int(p_m[W_X])
    oj = int(p_m[W_J])
    J = wm[oj:oj + 3 * n]
    res = 0.0
    for _ in range(max_iter):
        kinematics(p_m, wm, q)
        fk(p_m, wm)
        res = 0.0
        for r in range(3):
            e[r] = X[r] - wm[ox + r]
            res += e[r] * e[r]
        res = np.sqrt(res)
        if res < tol:
            break
        jacobian(p_m, wm)
        nb_dls_solve(J, e, mu, A, L, b, dq)
        for i in range(n):
            q[i] += dq[i]
    kinematics(p_m, wm, q)
    fk(p_m, wm)
    res = 0.0
    for r in range(3):
        res += (X[r] - wm[ox + r]) ** 2
    res = np.sqrt(res)
    jacobian(p_m, wm)
    nb_dls_solve(J, Xd, mu, A, L, b, qd)
    jacobian_dot_qd(p_m, wm, qd, e)  # leaves the frames and J as they are
    for r in range(3):
        e[r] = Xdd[r] - e[r]
    nb_dls_solve(J, e, mu, A, L, b, qdd)
    return res


@jit_stage
def _outer_loop(imp, imp_st, p_m, wm, cfg, st, h, sig, ax, mem, scr, scr3, ik_A, ik_L):
    """Task mode: PB-IC (2)-(3) shapes the reference X_ref, IK gives x1d, x2d, x2d' (rows
    of sig). Returns a `Status` code (IK when the target is out of reach)."""
    imp_acc = scr3[SCR3_IMP_ACC]
    nb_impedance_step(imp, imp_st, ax[AX_FC], ax[AX_FD], h, imp_acc)
    for k in range(3):
        ax[AX_XREF, k] = ax[AX_XD, k] + imp_st[k]
        ax[AX_DXREF, k] += imp_st[3 + k]
        ax[AX_DDXREF, k] += imp_acc[k]
    q_ref = mem[MEM_Q_REF]
    res = _ik(p_m, wm, ax[AX_XREF], ax[AX_DXREF], ax[AX_DDXREF], q_ref, sig[SIG_X2D],
              sig[SIG_DX2D], st[R_IK_MU], cfg[C_IK_ITERS], st[R_IK_TOL], ik_A, ik_L,
              scr[SCR_TMP], scr[SCR_ACC], scr3[SCR3_IK_E])
    if not res < 1e3 * st[R_IK_TOL] + 1e-6:
        return ST_IK
    for j in range(q_ref.shape[0]):
        sig[SIG_X1D, j] = q_ref[j]
    return ST_OK


@jit_stage
def _inner_controller(p_m, wm, fb, cfg, st, h, first, sig, ax, mem, scr, pm, zl, u):
    """FBSMC (27)-(31): sliding surfaces s1, s2, the desired actuator state x3d and the
    valve input u (n,) V; then the leakage ESO's prediction input ``f + g u``."""
    n = u.shape[0]
    q_c = scr[SCR_Q_C]
    qd_c = scr[SCR_QD_C]
    acc = scr[SCR_ACC]
    tmp = scr[SCR_TMP]
    hvec = scr[SCR_HVEC]
    fgu = scr[SCR_FGU]
    s1v = sig[SIG_S1]
    x3d_prev = mem[MEM_X3D_PREV]
    x3d_dot = mem[MEM_X3D_DOT]
    delta_hat = mem[MEM_DELTA_HAT]
    F_c = ax[AX_FC]
    for j in range(n):
        e1 = q_c[j] - sig[SIG_X1D, j]
        e2 = qd_c[j] - sig[SIG_X2D, j]
        lam = fb[j, FB_LAM]
        s1v[j] = e2 + lam * e1
        acc[j] = sig[SIG_DX2D, j] - lam * e2  # x2s'
        tmp[j] = sig[SIG_X2D, j] - lam * e1  # x2s
    # M x2s' + C x2s + G, and J for J^T F_c unless F_c = 0 (free motion: no Jacobian)
    free = not _nonzero3(F_c)
    if free:
        controller_terms_free(p_m, wm, q_c, qd_c, tmp, acc, hvec)
    else:
        controller_terms(p_m, wm, q_c, qd_c, tmp, acc, hvec)
    oj = int(p_m[W_J])
    for j in range(n):
        tau_d = hvec[j] + delta_hat[j] - fb[j, FB_K1] * s1v[j] \
            - fb[j, FB_ETA1] * tanh_tab(s1v[j] / st[R_DELTA])
        if not free:
            for k in range(3):
                tau_d -= wm[oj + k * n + j] * F_c[k]
        f_j, dxdq, psi1, psi2 = x3_drift(p_m, j, q_c[j], qd_c[j])
        x3d = tau_d / dxdq
        if first:
            x3d_prev[j] = x3d
        if cfg[C_X3D] == 0:
            raw = (x3d - x3d_prev[j]) / h
            tau_f = st[R_X3D_TAU]
            if tau_f > 0.0:
                x3d_dot[j] += (raw - x3d_dot[j]) * h / (tau_f + h)
            else:
                x3d_dot[j] = raw
        else:
            x3d_dot[j] = 0.0
        x3d_prev[j] = x3d
        sig[SIG_X3D, j] = x3d
        s2 = sig[SIG_X3M, j] - x3d
        sig[SIG_S2, j] = s2
        p1 = pm[j]  # the valve terms (31) use the pressure sensors
        p2 = pm[n + j]
        num = -f_j + zl[j, 1] + x3d_dot[j] - fb[j, FB_K2] * s2 \
            - fb[j, FB_ETA2] * nb_sign(s2) - dxdq * s1v[j]
        # u = sat(num / g) (31), and g u for the leakage ESO, which predicts over the
        # coming step with the input just chosen
        u[j], gu = valve_command(p_m, j, num, psi1, psi2, p1, p2)
        delta_hat[j] += -fb[j, FB_GAMMA] * s1v[j] * h  # (29), per-joint gain
        fgu[j] = f_j + gu


@jit_stage
def _plant_step(p, wp, x, u, dt):
    """One RK4 step of the plant (4)-(7), (1) with the valve input u held (ZOH); ends with
    the pressures projected onto [p_min, p_max] (`hydroftc.engine.physics.rk4_step`)."""
    rk4_step(p, wp, x, u, dt)


@jit_stage
def _state_in_bounds(p, wp, x):
    """Whether a plant state passes every check of `_check_state`: joint angles in
    [q_min, q_max] and pressures in [p_min, p_max] (a comparison with nan is False, so
    ``lo <= v <= hi`` fails for nan, and the pressure limits are finite: `ActuatorSpec`),
    angles and velocities finite (the sum of ``v * 0`` is 0 only then: an infinite angle
    passes infinite bounds), and the mass-matrix flag clear. One pass, no report: the
    step's common case."""
    n = x.shape[0] // 4
    ok = wp[int(p[W_FLAG])] == 0.0
    zero = 0.0  # inf * 0 and nan * 0 are nan
    for k in range(2 * n):
        zero += x[k] * 0.0
    ok &= zero == 0.0
    for j in range(n):
        pmin = _hyd(p, j, H_PMIN)
        pmax = _hyd(p, j, H_PMAX)
        ok &= _hyd(p, j, H_QMIN) <= x[j] <= _hyd(p, j, H_QMAX)
        ok &= pmin <= x[2 * n + j] <= pmax
        ok &= pmin <= x[3 * n + j] <= pmax
    return ok


@jit_stage
def _check_state(p, wp, x, status, t_fail, step, dt):
    """Physical-bounds check after a plant step: `_state_in_bounds`, and `_report_state`
    only when that fails."""
    if unlikely(not _state_in_bounds(p, wp, x)):
        _report_state(p, wp, x, status, t_fail, step, dt)


@jit_stage
def _report_state(p, wp, x, status, t_fail, step, dt):
    """What failed: sets ``status`` (code, step, state index) and ``t_fail`` (1,) s; the
    first non-finite entry, else the first angle out of range (or the last pressure), and
    the mass-matrix flag over both."""
    n = x.shape[0] // 4
    for k in range(4 * n):
        if not np.isfinite(x[k]):
            status[STATUS_CODE] = ST_NONFINITE
            status[STATUS_INDEX] = k
            break
    if status[STATUS_CODE] == ST_OK:
        for j in range(n):
            if x[j] < _hyd(p, j, H_QMIN) or x[j] > _hyd(p, j, H_QMAX):
                status[STATUS_CODE] = ST_BOUNDS
                status[STATUS_INDEX] = j
                break
            for c in (2, 3):
                pr = x[c * n + j]  # exact: the plant step keeps p in [p_min, p_max]
                if pr < _hyd(p, j, H_PMIN) or pr > _hyd(p, j, H_PMAX):
                    status[STATUS_CODE] = ST_BOUNDS
                    status[STATUS_INDEX] = c * n + j
    if wp[int(p[W_FLAG])] != 0.0:
        status[STATUS_CODE] = ST_MASS
    if unlikely(status[STATUS_CODE] != ST_OK):
        status[STATUS_STEP] = step + 1
        t_fail[0] = (step + 1) * dt


@jit_stage
def _save_row(sense_in, sense_buf, b, sig, ax, eout, u, mem, zl, out, row, mode):
    """Write output row `row` of ``out`` (columns at the offsets ``b``, `signals`): the
    plant state at this step (``sense_buf.x``) and the controller's signals of the last
    control step (true quantities are recorded here, never fed back)."""
    x = sense_buf.x
    p = sense_in.p
    n = u.shape[0]
    X, F = _plant_outputs(sense_in, sense_buf, x)
    for j in range(n):
        out[row, b[S.S_Q] + j] = x[j]
        out[row, b[S.S_QM] + j] = sig[SIG_Y, j]
        out[row, b[S.S_QE] + j] = sig[SIG_Q_E, j]
        out[row, b[S.S_QME] + j] = sig[SIG_Y_E, j]
        out[row, b[S.S_QDES] + j] = sig[SIG_X1D, j]
        out[row, b[S.S_QD] + j] = x[n + j]
        out[row, b[S.S_QDE] + j] = sig[SIG_QD_E, j]
        out[row, b[S.S_QDM] + j] = sig[SIG_QD_M, j]
        out[row, b[S.S_F1] + j] = sig[SIG_F1, j]
        out[row, b[S.S_F1E] + j] = sig[SIG_F1_E, j]
        out[row, b[S.S_DET] + j] = eout.flag[j]
        out[row, b[S.S_P1] + j] = x[2 * n + j]
        out[row, b[S.S_P2] + j] = x[3 * n + j]
        out[row, b[S.S_P1M] + j] = sense_buf.pm[j]
        out[row, b[S.S_P2M] + j] = sense_buf.pm[n + j]
        out[row, b[S.S_U] + j] = u[j]
        out[row, b[S.S_X3] + j] = sig[SIG_X3M, j]
        out[row, b[S.S_X3D] + j] = sig[SIG_X3D, j]
        out[row, b[S.S_S1] + j] = sig[SIG_S1, j]
        out[row, b[S.S_S2] + j] = sig[SIG_S2, j]
        out[row, b[S.S_DH] + j] = mem[MEM_DELTA_HAT, j]
        _, _, xl, _ = x3_terms(p, j, x[j], x[n + j], x[2 * n + j], x[3 * n + j], 1.0)
        out[row, b[S.S_LEAK] + j] = xl
        out[row, b[S.S_LEAKE] + j] = zl[j, 1]
    zf2 = eout.f2
    for k in range(3):
        out[row, b[S.S_F] + k] = F[k]
        out[row, b[S.S_FM] + k] = ax[AX_FM, k]
        out[row, b[S.S_FME] + k] = ax[AX_FMODEL, k] + zf2[k]
        out[row, b[S.S_FE] + k] = ax[AX_FM, k] - zf2[k]
        out[row, b[S.S_FD] + k] = ax[AX_FD, k]
        out[row, b[S.S_F2] + k] = ax[AX_F2, k]
        out[row, b[S.S_F2E] + k] = zf2[k]
        out[row, b[S.S_X] + k] = X[k]
        out[row, b[S.S_XD] + k] = ax[AX_XD, k]
        out[row, b[S.S_XREF] + k] = ax[AX_XREF, k] if mode == MODE_TASK else ax[AX_XD, k]
    out[row, b[S.S_FDET]] = eout.force_flag[0]


@jit_alloc
def initial_bias(p, w, q):
    """``kinematics`` at q, then ``bias`` at qd = 0 into w's H block: G(q) for the initial
    pressures (`hydroftc.engine.runner.build_setup`), with this module's physics (compiled
    for the loop anyway). Callable from Python, unlike the stages; allocates its zero
    velocity, hence numba's runtime on (`hydroftc._jit.jit_alloc`)."""
    kinematics(p, w, q)
    bias(p, w, np.zeros(q.shape[0]))


@jit_stage
def _fail(status, t_fail, code, step, t):
    """Record a failure of a control-step stage at ``step`` (time t, s)."""
    status[STATUS_CODE] = code
    status[STATUS_STEP] = step
    t_fail[0] = t


@jit_loop
def run_loop(inp, buf, step0, step1, row0):
    """Run plant steps ``step0 <= step < step1`` of ``config[C_STEPS]``; returns rows saved,
    or -1 without running when the buffers do not fit the kernel's joint count
    (`_plant_views`; `run_kernel` raises then).

    All loop state lives in `buf` (and noise depends on the step index only), so a run can
    be split into chunks (progress reporting) without changing a single sample. Every
    field of `inp` and `buf` is read here, before the loop, and the stages get arrays (or
    the small tuples of the estimators and the sensors): every array a call takes is
    passed as its seven to nine fields, unless LLVM inlines the call, which the run
    build's inliner threshold makes it do for all of them (`hydroftc._jit`). Compiled
    without numba's runtime (`jit_loop`, `jit_stage`, and ``_nrt=False`` stated by every
    function it calls but the plug-in trampolines), so no view or tuple field costs an
    atomic reference-count pair: those were about 40 % of a case-1 step before (perf), and
    numba refuses an allocation here at compile time (`hydroftc._jit`). One way out
    instead of four made the loop 5-10 % slower.
    """
    cfg = inp.config
    st = inp.settings
    dt = st[R_DT]
    steps_per_s = st[R_STEPS_PER_S]
    ctrl_every = cfg[C_CTRL_EVERY]
    save_every = cfg[C_SAVE_EVERY]
    n_steps = cfg[C_STEPS]
    h = dt * ctrl_every
    mode = cfg[C_MODE]
    eid = cfg[C_ESTIMATOR]
    oracle = cfg[C_ORACLE] != 0
    # parameters of the nominal model, the estimators and the controllers
    p_m = inp.p_m
    traj = inp.traj
    traj_counts = inp.traj_counts
    eso = inp.eso
    est_params = inp.est_params
    fb = inp.fb
    imp = inp.imp
    line_gains = inp.levant_line_gains
    sig_off = inp.sig_off
    # loop state
    u = buf.u
    zl = buf.zl
    lev = buf.lev
    imp_st = buf.imp_st
    est_states = buf.est_states
    einp = buf.est_in
    eout = buf.est_out
    f2_hat = eout.f2
    v0 = einp.v0
    oracle_q = einp.oracle_q
    oracle_qd = einp.oracle_qd
    mem = buf.mem
    q_ref = mem[MEM_Q_REF]
    # signals of the last control step, scratch and work
    pm = buf.pm
    sig = buf.sig
    ax = buf.ax
    scr = buf.scr
    scr3 = buf.scr3
    wm = buf.wm
    ik_A = buf.ik_A
    ik_L = buf.ik_L
    status = buf.status
    t_fail = buf.t_fail
    out = buf.out
    n_rows = out.shape[0]
    y = sig[SIG_Y]
    qd_m = sig[SIG_QD_M]
    x3m = sig[SIG_X3M]
    f1 = sig[SIG_F1]
    fm = ax[AX_FM]
    f2 = ax[AX_F2]
    q_c = scr[SCR_Q_C]
    qd_c = scr[SCR_QD_C]
    fgu = scr[SCR_FGU]
    row = row0
    # kc = step // ctrl_every, ctrl_phase = step % ctrl_every, save_phase = step % save_every,
    # counted instead of divided: an integer division is 26 cycles (4 a step were)
    kc = step0 // ctrl_every
    ctrl_phase = step0 % ctrl_every
    save_phase = step0 % save_every
    # the joint count: in a kernel generated for an arm structure a literal (N_JOINTS), so
    # past this check LLVM knows every buffer's joint dimension, unrolls the loops over
    # joints and folds the row offsets (250 of 4450 instructions a case-1 step,
    # docs/performance.md); in the generic kernel the buffers' own
    n = N_JOINTS if N_JOINTS > 0 else u.shape[0]
    p_plant, wp, x, sense_in, sense_buf, fits = _plant_views(inp, buf, n)
    if unlikely(not fits):
        return -1
    for step in range(step0, min(step1, n_steps + 1)):
        first = step == 0
        t = step / steps_per_s if steps_per_s > 0.0 else step * dt
        if ctrl_phase == 0:
            # ---- references and sensors ----------------------------------------------
            fd_on = _references(traj, traj_counts, mode, t, sig, ax)
            _sense(sense_in, sense_buf, kc, t, h, fd_on, y, fm, f1, f2)
            _actuator_states(p_m, pm, x3m)
            if unlikely(first):
                _start_loop(mode, sig, lev, zl, q_ref, v0)
            # ---- estimate (the variant's estimator; plant truth only for oracles) -------
            _levant(lev, y, h, line_gains, qd_m)
            if oracle:
                _oracle_state(x, oracle_q, oracle_qd)
            # ---- estimator dispatch (a generated kernel replaces this block for its set) ----
            # one branch per estimator of the set (static tuple indices): the call gets only
            # that estimator's params and state (the whole tuples would pass every array of
            # every estimator, each sample)
            if eid == 0:
                code = paper_eso_step(est_params[0], est_states[0], einp, kc, h, eout)
            elif eid == 1:
                code = jump_hold_step(est_params[1], est_states[1], einp, kc, h, eout)
            elif eid == 2:
                code = gravity_ekf_step(est_params[2], est_states[2], einp, kc, h, eout)
            elif eid == 3:
                code = passthrough_step(est_params[3], est_states[3], einp, kc, h, eout)
            else:
                code = ST_ESTIMATOR
            # ---- end of estimator dispatch ----
            if unlikely(code != ST_OK):
                _fail(status, t_fail, code, step, t)
                break
            # ---- reconfigure ------------------------------------------------------------
            _reconfigure(cfg, sig, ax, f2_hat, q_c, qd_c)
            # ---- outer loop (task mode; a kernel for joint mode drops this block) ----------
            if mode == MODE_TASK:
                code = _outer_loop(imp, imp_st, p_m, wm, cfg, st, h, sig, ax, mem, scr, scr3,
                                   ik_A, ik_L)
                if unlikely(code != ST_OK):
                    _fail(status, t_fail, code, step, t)
                    break
            # ---- end of outer loop ----
            # ---- inner controller and the leakage ESO ------------------------------------
            _inner_controller(p_m, wm, fb, cfg, st, h, first, sig, ax, mem, scr, pm, zl, u)
            nb_leakage_step(eso, zl, x3m, fgu)
        # ---- save, plant step, check ---------------------------------------------------
        if save_phase == 0 and row < n_rows:
            _save_row(sense_in, sense_buf, sig_off, sig, ax, eout, u, mem, zl, out, row, mode)
            row += 1
        if step == n_steps:
            break
        _plant_step(p_plant, wp, x, u, dt)
        _check_state(p_plant, wp, x, status, t_fail, step, dt)
        if unlikely(status[STATUS_CODE] != ST_OK):
            break
        ctrl_phase += 1
        if ctrl_phase == ctrl_every:
            ctrl_phase = 0
            kc += 1
        save_phase += 1
        if save_phase == save_every:
            save_phase = 0
    return row


@jit_stage
def _plant_views(inp, buf, n):
    """The plant's side of the loop, taken out of `inp` and `buf` once: its parameters and
    work, its state, and the sensors' views (only the sense, plant-step, check, save and
    oracle stages get them); and whether every joint dimension of the loop's buffers and
    of the FBSMC gains is n and every Cartesian one 3 (the estimators' own arrays are not
    checked). One stage for both: a second stage over the whole input and buffer types
    cost about 1.5 s of a cold case-1 compile (docs/performance.md). After `run_loop`, so that
    each loop module has its own: it takes the whole input and buffer types of its
    estimator set, which with a plug-in name the plug-in's module, and numba's cache index
    of a stage module's function is read whole by every kernel over that module (a
    process without the plug-in could not read it: ModuleNotFoundError)."""
    sb = buf.sense
    ei = buf.est_in
    eo = buf.est_out
    fits = (buf.x.shape[0] == 4 * n and sb.x.shape[0] == 4 * n and sb.pm.shape[0] == 2 * n
            and sb.fp.shape[0] == 2 * n
            and buf.u.shape[0] == n and ei.u.shape[0] == n and buf.pm.shape[0] == 2 * n
            and ei.pm.shape[0] == 2 * n and buf.zl.shape[0] == n and buf.lev.shape[0] == n
            and buf.mem.shape[1] == n and buf.sig.shape[1] == n and buf.scr.shape[1] == n
            and inp.fb.shape[0] == n and ei.y.shape[0] == n and ei.qd_lev.shape[0] == n
            and ei.x3m.shape[0] == n and ei.v0.shape[0] == n and ei.oracle_q.shape[0] == n
            and ei.oracle_qd.shape[0] == n and eo.q.shape[0] == n and eo.qd.shape[0] == n
            and eo.f1.shape[0] == n and eo.y_hat.shape[0] == n and eo.flag.shape[0] == n
            and eo.f2.shape[0] == 3 and eo.f_model.shape[0] == 3 and ei.fm.shape[0] == 3
            and buf.ax.shape[1] == 3 and buf.scr3.shape[1] == 3 and buf.ik_A.shape[0] == n
            and buf.ik_A.shape[1] == n and buf.ik_L.shape[0] == n and buf.ik_L.shape[1] == n)
    return inp.p, buf.wp, buf.x, inp.sense, sb, fits


@jit_parallel
def run_batch(inputs, buffers, rows):
    """Run whole runs ``inputs[i]`` on ``buffers[i]`` (numba typed lists of one
    `KernelInput` / `KernelBuffers` type each, i.e. one arm structure), ``prange`` over
    the runs; ``rows[i]`` gets the rows saved (-1: buffers that do not fit, as `run_loop`;
    the runner passes each run through `run_kernel` first, which raises for those). Each
    run is `run_loop` over all its steps on its own buffers (the inputs are only read), so
    every run is bit-identical to a one-at-a-time run. Threads: ``numba.set_num_threads`` (at most NUMBA_NUM_THREADS)."""
    for k in prange(len(inputs)):
        i = np.intp(k)  # the parfor index may be unsigned; the typed list wants intp
        inp = inputs[i]
        rows[i] = run_loop(inp, buffers[i], 0, inp.config[C_STEPS] + 1, 0)


def run_kernel(inp, buf, step0, step1, row0, loop=None):
    """Run `loop` (a compiled ``run_loop``: a generated kernel's, or by default this
    module's generic-engine one) over plant steps ``step0 <= step < step1``; returns rows
    saved. The runner calls this, with ``loop = setup.loop``. A task-mode input on a kernel
    built without the outer loop (`OUTER_LOOP`) raises instead of running, and so do
    buffers whose joint count is not the kernel's (the loop runs no step then)."""
    loop = run_loop if loop is None else loop
    module = sys.modules[getattr(loop, "py_func", loop).__module__]
    if inp.config[C_MODE] == MODE_TASK and not module.OUTER_LOOP:
        raise ValueError("a task-mode run on a kernel built for joint mode (no outer loop): "
                         "build the setup from the task-mode scenario")
    rows = loop(inp, buf, step0, step1, row0)
    if rows < 0:
        n = getattr(module, "N_JOINTS", 0) or buf.u.shape[0]
        raise ValueError(f"the buffers do not fit the kernel: each joint dimension must be "
                         f"{n} (KernelBuffers, EstimatorInput/Output, KernelInput.fb) and "
                         "each Cartesian one 3; build them with the setup's own arm")
    return rows

"""The closed loop of Fig. 2 in one numba-compiled loop with no allocation per step.

Per control step (every ``ctrl_every`` plant steps): sensors with faults and noise (9),
Levant differentiator (Remark 1), observers (13)/(38) and the leakage ESO, the
reconfiguration switch, the outer loop (trajectory, or PB-IC (2)-(3) and inverse
kinematics), the FBSMC (27)-(31). Per plant step: RK4 of the plant with the valve input held,
physical-bounds checks, decimated saving.

Everything the loop needs arrives in `KernelInput` (parameters as flat arrays, integer mode
flags) and `KernelBuffers` (work arrays allocated once by the runner).

What the controller may see: only the `_sense` stage reads the plant (state ``x``, its
outputs in ``pw``, the plant's parameters ``inp.arm``/``inp.hyd``/``inp.env`` and the
fault table); it writes the sensor readings ``y`` (encoders), ``pm`` (chamber pressures),
``fm`` (force sensor). Observers, the reconfiguration switch and the controllers work on
those readings and on the nominal model (``*_m``) only; besides `_sense`, the plant state
is touched by the plant step, the bounds check and the saving of outputs (tests check
this on the source). Noise sample ``k`` (the control-step index) of each sensor channel is
a function of the seed, the channel and ``k`` only (`faults.nb_normal`), so a run gives
the same samples however it is split into chunks.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .._jit import jit, jit_entry
from ..control.fbsmc import nb_sign
from ..control.ik import nb_ik_step
from ..control.impedance import nb_impedance_step
from ..control.trajectories import nb_eval
from ..estimation.detector import nb_detector_step, nb_jump_hold_step
from ..estimation.ekf import nb_ekf_step
from ..estimation.eso import nb_eso_step, nb_leakage_step
from ..estimation.levant import nb_levant_step
from ..faults import nb_fault_values, nb_normal, nb_reading_fault
from ..model.arm import (
    nb_bias,
    nb_cholesky_solve,
    nb_fk,
    nb_jacobian,
    nb_kinematics,
    nb_mass_matrix,
    nb_passivity_torque,
)
from ..model.environment import E_KE, E_NX, E_NY, E_NZ, E_OFFSET, E_ON, nb_contact_force
from ..model.hydraulics import (
    H_A1,
    H_A2,
    H_PMAX,
    H_PMIN,
    H_QMAX,
    H_QMIN,
    H_UMAX,
    nb_geometry,
    nb_valve_x3_rate,
    nb_x3_terms,
    saturate,
)
from ..model.plant import nb_rk4_step
from . import signals as S

# configuration integers (indices into KernelInput.config)
C_STEPS, C_CTRL_EVERY, C_SAVE_EVERY, C_MODE, C_MODEL_STATE, C_RQ, C_RQD, C_RF, C_X3D, \
    C_IK_ITERS, C_ESTIMATOR = range(11)
N_CONFIG = 11
MODE_JOINT = 0
MODE_TASK = 1
# real-valued settings (indices into KernelInput.settings)
# R_STEPS_PER_S: 1/dt when that is an integer (then t = step / (1/dt) is exact), else 0
R_DT, R_IK_MU, R_IK_TOL, R_DELTA, R_GAMMA_DELTA, R_X3D_TAU, R_LEVANT_L, \
    R_STEPS_PER_S = range(8)
N_SETTINGS = 8
# estimators
EST_PAPER, EST_JUMP_HOLD, EST_EKF, EST_PASS = range(4)
# "passthrough": the estimates are the measurements (encoder reading, its Levant derivative,
# zero encoder and force faults: no observer runs); with feedback "estimated" it must
# reproduce feedback "measured" exactly,
# which tests that the reconfiguration switch is the only difference between variants.
ESTIMATORS = {"paper_eso": EST_PAPER, "jump_hold": EST_JUMP_HOLD, "gravity_ekf": EST_EKF,
              "passthrough": EST_PASS}
# status codes
ST_OK, ST_NONFINITE, ST_BOUNDS, ST_IK, ST_MASS = range(5)


class KernelInput(NamedTuple):
    arm: tuple  # ArmData of the plant
    hyd: np.ndarray
    env: np.ndarray
    arm_m: tuple  # ArmData of the nominal model (observer, controller, IK)
    hyd_m: np.ndarray
    env_m: np.ndarray
    traj: np.ndarray
    traj_counts: np.ndarray
    faults: np.ndarray
    eso: tuple  # EsoDiscrete
    fb: np.ndarray  # (n, 6) FBSMC gains (FbsmcGains.array)
    imp: np.ndarray  # (5, 3) impedance gains
    levant_lambdas: np.ndarray
    det: tuple  # DetectorParams
    ekf: tuple  # EkfParams
    config: np.ndarray  # int64 (N_CONFIG,)
    settings: np.ndarray  # float64 (N_SETTINGS,)
    sig_off: np.ndarray  # int64 signal offsets
    damp_m: np.ndarray  # (n,) joint friction of the nominal model
    noise_keys: np.ndarray  # uint64 (3n + 3 + n_faults,): encoders, pressures P1, P2, force, fault rows
    noise_sigma: np.ndarray  # (3n + 3,) standard deviations: rad, Pa, N (same order)


class KernelBuffers(NamedTuple):
    pw: tuple  # PlantWork of the plant
    wk_m: tuple  # ArmWork for the model evaluations
    wk_ik: tuple  # ArmWork for inverse kinematics
    x: np.ndarray  # (4n,) plant state, in/out
    u: np.ndarray  # (n,)
    z: np.ndarray  # (n, 3) ESO encoder part
    zf2: np.ndarray  # (3,)
    zl: np.ndarray  # (n, 2) leakage ESO
    lev: np.ndarray  # (n, order+1) Levant states
    imp_st: np.ndarray  # (9,) impedance filter
    det_st: tuple  # DetectorState
    ekf_st: tuple  # EkfState (reset by the runner)
    wk_ekf: tuple  # ArmWork for the EKF
    fault_state: np.ndarray  # (FAULT_STATE_COLS * n_faults,)
    pm: np.ndarray  # (2n,) measured chamber pressures [P1 (n), P2 (n)], Pa
    fp: np.ndarray  # (2n,) true pressure-sensor faults, Pa
    M: np.ndarray  # (n, n)
    C: np.ndarray
    L: np.ndarray
    J: np.ndarray  # (3, n)
    vn: np.ndarray  # (14, n) scratch vectors
    ve: np.ndarray  # (6, n) selected estimates, x3d, J^T F_c
    v3: np.ndarray  # (12, 3) scratch 3-vectors
    ctrl: np.ndarray  # (6, n) controller memory: x3d_prev, x3d_dot_f, delta_hat, q_ref...
    out: np.ndarray  # (n_save, width)
    status: np.ndarray  # int64 (3,): code, step, state index
    t_fail: np.ndarray  # (1,)


@jit
def _put(out, row, off, idx, vec, m):
    base = off[idx]
    for k in range(m):
        out[row, base + k] = vec[k]


@jit
def _plant_outputs(inp, pw, x, n):
    """End-effector position X, velocity V and contact force F of the plant state x."""
    for j in range(n):
        pw.q[j] = x[j]
    nb_kinematics(inp.arm, pw.q, pw.arm)
    nb_fk(inp.arm, pw.arm, pw.X)
    nb_jacobian(inp.arm, pw.arm, pw.J)
    for r in range(3):
        v = 0.0
        for j in range(n):
            v += pw.J[r, j] * x[n + j]
        pw.V[r] = v
    nb_contact_force(inp.env, pw.X, pw.V, pw.F)


@jit
def _model_acceleration(inp, buf, q, qd, x3m, fm, out):
    """Nominal-model acceleration ``M^-1 (tau - C qd - G - D qd + J^T (F_m - xf2_hat))``."""
    n = q.shape[0]
    wk = buf.wk_m
    hvec = buf.vn[9]
    rhs = buf.vn[8]
    nb_kinematics(inp.arm_m, q, wk)
    nb_mass_matrix(inp.arm_m, wk, buf.M)
    nb_bias(inp.arm_m, wk, qd, hvec)
    nb_jacobian(inp.arm_m, wk, buf.J)
    for j in range(n):
        jtf = 0.0
        for k in range(3):
            jtf += buf.J[k, j] * (fm[k] - buf.zf2[k])
        _, dxdq = nb_geometry(inp.hyd_m, j, q[j])
        rhs[j] = dxdq * x3m[j] + jtf - hvec[j] - inp.damp_m[j] * qd[j]
    return nb_cholesky_solve(buf.M, rhs, out, buf.L)


@jit
def _model_force(inp, buf, q, out):
    """Wall force of the nominal environment at fk(q): ``K_e max(0, pen) n`` (3,)."""
    for k in range(3):
        out[k] = 0.0
    env = inp.env_m
    if env[E_ON] == 0.0:
        return
    p = buf.v3[11]
    nb_kinematics(inp.arm_m, q, buf.wk_m)
    nb_fk(inp.arm_m, buf.wk_m, p)
    pen = env[E_OFFSET] - (env[E_NX] * p[0] + env[E_NY] * p[1] + env[E_NZ] * p[2])
    if pen > 0.0:
        out[0] = env[E_KE] * pen * env[E_NX]
        out[1] = env[E_KE] * pen * env[E_NY]
        out[2] = env[E_KE] * pen * env[E_NZ]


@jit
def _sense(inp, buf, k, t, h, fd_on, y, fm, f1, f2):
    """Sensors (9) at control sample `k` (time t): the only stage that reads the plant.

    Writes the readings ``y`` (n,) rad, ``buf.pm`` (2n,) Pa, ``fm`` (3,) N, and the true
    faults ``f1`` (n,), ``f2`` (3,), ``buf.fp`` (2n,) for the outputs.
    """
    x = buf.x
    pw = buf.pw
    n = y.shape[0]
    _plant_outputs(inp, pw, x, n)
    in_contact = pw.F[0] != 0.0 or pw.F[1] != 0.0 or pw.F[2] != 0.0
    nb_fault_values(inp.faults, buf.fault_state, t, h, fd_on, in_contact, f1, f2, buf.fp)
    keys = inp.noise_keys
    sig = inp.noise_sigma
    fkeys = keys[3 * n + 3:]  # one stream per fault row (kind "noise")
    fs = buf.fault_state
    for j in range(n):
        e = sig[j] * nb_normal(keys[j], k) if sig[j] > 0.0 else 0.0
        f1[j] = nb_reading_fault(inp.faults, fs, fkeys, t, k, 0, j, x[j], f1[j], e)
        y[j] = x[j] + f1[j]
        if sig[j] > 0.0:
            y[j] += e
    for c in range(2 * n):
        s = n + c
        e = sig[s] * nb_normal(keys[s], k) if sig[s] > 0.0 else 0.0
        buf.fp[c] = nb_reading_fault(inp.faults, fs, fkeys, t, k, 2, c, x[2 * n + c],
                                     buf.fp[c], e)
        buf.pm[c] = x[2 * n + c] + buf.fp[c]
        if sig[s] > 0.0:
            buf.pm[c] += e
    for a in range(3):
        s = 3 * n + a
        e = sig[s] * nb_normal(keys[s], k) if sig[s] > 0.0 else 0.0
        f2[a] = nb_reading_fault(inp.faults, fs, fkeys, t, k, 1, a, pw.F[a], f2[a], e)
        fm[a] = pw.F[a] + f2[a]
        if sig[s] > 0.0:
            fm[a] += e


@jit
def _oracle_state(buf, j, q, qd):
    """The paper's (13) as written evaluates its model at the TRUE x1, x2: an oracle that
    only a simulation has (``model_state = "true"``; such variants are labelled oracle)."""
    q[j] = buf.x[j]
    qd[j] = buf.x[buf.u.shape[0] + j]


@jit
def _check_state(inp, buf, step, dt):
    """Physical-bounds check after a plant step; sets ``buf.status`` and ``buf.t_fail``."""
    x = buf.x
    n = buf.u.shape[0]
    for k in range(4 * n):
        if not np.isfinite(x[k]):
            buf.status[0] = ST_NONFINITE
            buf.status[2] = k
            break
    if buf.status[0] == ST_OK:
        for j in range(n):
            if x[j] < inp.hyd[j, H_QMIN] or x[j] > inp.hyd[j, H_QMAX]:
                buf.status[0] = ST_BOUNDS
                buf.status[2] = j
                break
            for c in (2, 3):
                p = x[c * n + j]  # exact: the plant step keeps p in [p_min, p_max]
                if p < inp.hyd[j, H_PMIN] or p > inp.hyd[j, H_PMAX]:
                    buf.status[0] = ST_BOUNDS
                    buf.status[2] = c * n + j
    if buf.pw.flag[0] != 0:
        buf.status[0] = ST_MASS
    if buf.status[0] != ST_OK:
        buf.status[1] = step + 1
        buf.t_fail[0] = (step + 1) * dt


@jit
def _save_row(inp, buf, row, mode, y, f1, f2, fm, x1d, x3m, fmodel, Fd, Xd, Xref):
    """Write output row `row`: the plant state at this step and the controller's signals
    of the last control step (true quantities are recorded here, never fed back)."""
    x = buf.x
    pw = buf.pw
    out = buf.out
    n = y.shape[0]
    b = inp.sig_off
    _plant_outputs(inp, pw, x, n)
    q_e = buf.ve[0]
    qd_e = buf.ve[1]
    f1_e = buf.ve[2]
    y_e = buf.ve[3]
    x3d_val = buf.ve[4]
    qd_m = buf.vn[1]
    delta_hat = buf.ctrl[2]
    s1v = buf.ctrl[4]
    s2v = buf.ctrl[5]
    for j in range(n):
        out[row, b[S.S_Q] + j] = x[j]
        out[row, b[S.S_QM] + j] = y[j]
        out[row, b[S.S_QE] + j] = q_e[j]
        out[row, b[S.S_QME] + j] = y_e[j]
        out[row, b[S.S_QDES] + j] = x1d[j]
        out[row, b[S.S_QD] + j] = x[n + j]
        out[row, b[S.S_QDE] + j] = qd_e[j]
        out[row, b[S.S_QDM] + j] = qd_m[j]
        out[row, b[S.S_F1] + j] = f1[j]
        out[row, b[S.S_F1E] + j] = f1_e[j]
        out[row, b[S.S_DET] + j] = buf.det_st.flag[j]
        out[row, b[S.S_P1] + j] = x[2 * n + j]
        out[row, b[S.S_P2] + j] = x[3 * n + j]
        out[row, b[S.S_P1M] + j] = buf.pm[j]
        out[row, b[S.S_P2M] + j] = buf.pm[n + j]
        out[row, b[S.S_U] + j] = buf.u[j]
        out[row, b[S.S_X3] + j] = x3m[j]
        out[row, b[S.S_X3D] + j] = x3d_val[j]
        out[row, b[S.S_S1] + j] = s1v[j]
        out[row, b[S.S_S2] + j] = s2v[j]
        out[row, b[S.S_DH] + j] = delta_hat[j]
        _, _, xl, _ = nb_x3_terms(inp.hyd, j, x[j], x[n + j], x[2 * n + j],
                                  x[3 * n + j], 1.0)
        out[row, b[S.S_LEAK] + j] = xl
        out[row, b[S.S_LEAKE] + j] = buf.zl[j, 1]
    for k in range(3):
        out[row, b[S.S_F] + k] = pw.F[k]
        out[row, b[S.S_FM] + k] = fm[k]
        out[row, b[S.S_FME] + k] = fmodel[k] + buf.zf2[k]
        out[row, b[S.S_FE] + k] = fm[k] - buf.zf2[k]
        out[row, b[S.S_FD] + k] = Fd[k]
        out[row, b[S.S_F2] + k] = f2[k]
        out[row, b[S.S_F2E] + k] = buf.zf2[k]
        out[row, b[S.S_X] + k] = pw.X[k]
        out[row, b[S.S_XD] + k] = Xd[k]
        out[row, b[S.S_XREF] + k] = Xref[k] if mode == MODE_TASK else Xd[k]
    out[row, b[S.S_FDET]] = buf.det_st.force_flag[0]


@jit_entry
def run_kernel(inp, buf, step0, step1, row0):
    """Run plant steps ``step0 <= step < step1`` of ``config[C_STEPS]``; returns rows saved.

    All loop state lives in `buf` (and noise depends on the step index only), so a run can
    be split into chunks (progress reporting) without changing a single sample.
    """
    cfg = inp.config
    st = inp.settings
    n = buf.u.shape[0]
    dt = st[R_DT]
    steps_per_s = st[R_STEPS_PER_S]
    ctrl_every = cfg[C_CTRL_EVERY]
    save_every = cfg[C_SAVE_EVERY]
    h = dt * ctrl_every
    mode = cfg[C_MODE]
    # named scratch vectors
    y = buf.vn[0]
    qd_m = buf.vn[1]
    q_c = buf.vn[2]
    qd_c = buf.vn[3]
    x1d = buf.vn[4]
    x2d = buf.vn[5]
    dx2d = buf.vn[6]
    acc = buf.vn[7]
    tmp = buf.vn[8]
    hvec = buf.vn[9]
    f1 = buf.vn[10]
    x3m = buf.vn[11]
    fgu = buf.vn[12]  # f + g u of each joint for the leakage ESO
    tau_meas = buf.vn[13]  # joint torque from the pressure sensors (EKF input)
    tau_ext = buf.ve[5]  # J^T F_c (EKF input)
    pm = buf.pm
    fm = buf.v3[0]
    f2 = buf.v3[1]  # true force-sensor fault
    F_c = buf.v3[8]  # force fed to the controller
    imp_acc = buf.v3[9]
    ik_e = buf.v3[10]
    q_e = buf.ve[0]
    qd_e = buf.ve[1]
    f1_e = buf.ve[2]
    y_e = buf.ve[3]
    fmodel = buf.v3[2]
    Xd = buf.v3[3]
    Fd = buf.v3[4]
    Xref = buf.v3[5]
    dXref = buf.v3[6]
    ddXref = buf.v3[7]
    x3d_prev = buf.ctrl[0]
    x3d_dot = buf.ctrl[1]
    delta_hat = buf.ctrl[2]
    q_ref = buf.ctrl[3]
    s1v = buf.ctrl[4]
    s2v = buf.ctrl[5]
    n_steps = cfg[C_STEPS]
    row = row0
    x3d_val = buf.ve[4]
    for step in range(step0, min(step1, n_steps + 1)):
        first = step == 0
        t = step / steps_per_s if steps_per_s > 0.0 else step * dt
        if step % ctrl_every == 0:
            # ---- references --------------------------------------------------------
            fd_on = False
            if mode == MODE_JOINT:
                for j in range(n):
                    x1d[j], x2d[j], dx2d[j] = nb_eval(inp.traj, inp.traj_counts, j, t)
            else:
                for k in range(3):
                    Xd[k], dXref[k], ddXref[k] = nb_eval(inp.traj, inp.traj_counts, k, t)
                    Fd[k] = nb_eval(inp.traj, inp.traj_counts, 3 + k, t)[0]
                    if Fd[k] != 0.0:
                        fd_on = True
            # ---- sensors (the only stage that reads the plant) -------------------------
            _sense(inp, buf, step // ctrl_every, t, h, fd_on, y, fm, f1, f2)
            for j in range(n):
                x3m[j] = inp.hyd_m[j, H_A1] * pm[j] - inp.hyd_m[j, H_A2] * pm[n + j]
            if first:  # estimators start from the first readings and the reference velocity
                for j in range(n):
                    v0 = x2d[j] if mode == MODE_JOINT else 0.0
                    buf.z[j, 0] = y[j]
                    buf.z[j, 1] = v0
                    buf.det_st.zj[j, 0] = y[j]
                    buf.det_st.zj[j, 1] = v0
                    buf.lev[j, 0] = y[j]
                    buf.lev[j, 1] = v0
                    if buf.lev.shape[1] > 2 and mode == MODE_JOINT:
                        buf.lev[j, 2] = dx2d[j]
                    buf.zl[j, 0] = x3m[j]
                    buf.ekf_st.x[j] = y[j]
                    buf.ekf_st.x[n + j] = v0
                    buf.ekf_st.x[2 * n + j] = 0.0
                    q_ref[j] = y[j]  # IK starts from the encoder readings
                for k in range(3):
                    buf.zf2[k] = 0.0 if cfg[C_ESTIMATOR] == EST_PASS else fm[k]
            for j in range(n):
                nb_levant_step(buf.lev[j], y[j], h, st[R_LEVANT_L], inp.levant_lambdas)
                qd_m[j] = buf.lev[j, 1]
            # ---- robust ESO (13)/(38) ---------------------------------------------
            # its encoder part needs the model acceleration; skipped when another estimator
            # feeds the loop (its force part below serves every estimator)
            paper = cfg[C_ESTIMATOR] == EST_PAPER
            ms = cfg[C_MODEL_STATE]
            for j in range(n):
                if ms == 0:
                    _oracle_state(buf, j, q_c, qd_c)
                elif ms == 1:
                    q_c[j] = y[j]
                    qd_c[j] = qd_m[j]
                else:
                    q_c[j] = buf.z[j, 0]
                    qd_c[j] = buf.z[j, 1]
            if paper and not _model_acceleration(inp, buf, q_c, qd_c, x3m, fm, acc):
                buf.status[0] = ST_MASS
                buf.status[1] = step
                buf.t_fail[0] = t
                break
            if not paper:
                for j in range(n):
                    acc[j] = 0.0  # the unused encoder part of (13) just holds
            ours = cfg[C_ESTIMATOR] == EST_JUMP_HOLD
            ekf = cfg[C_ESTIMATOR] == EST_EKF
            # model force K_e pen(fk(q_hat)) n at the selected estimator's angle estimate
            for j in range(n):
                if ours:
                    q_e[j] = buf.det_st.zj[j, 0]
                elif ekf:
                    q_e[j] = buf.ekf_st.x[j]
                else:
                    q_e[j] = buf.z[j, 0]
            _model_force(inp, buf, q_e, fmodel)
            if cfg[C_ESTIMATOR] != EST_PASS:
                nb_eso_step(inp.eso, buf.z, buf.zf2, y, acc, fm, fmodel)
            # ---- the project's jump-hold observer (estimation/detector.py) ---------
            if ours:
                for j in range(n):
                    q_c[j] = y[j] - buf.det_st.fhat[j]
                    qd_c[j] = buf.det_st.zj[j, 1]
                if not _model_acceleration(inp, buf, q_c, qd_c, x3m, fm, acc):
                    buf.status[0] = ST_MASS
                    buf.status[1] = step
                    buf.t_fail[0] = t
                    break
                nb_jump_hold_step(inp.det, buf.det_st, y, acc)
            # ---- the project's gravity-referenced EKF (estimation/ekf.py) ----------
            if ekf:
                for j in range(n):
                    q_c[j] = buf.ekf_st.x[j]
                nb_kinematics(inp.arm_m, q_c, buf.wk_m)
                nb_jacobian(inp.arm_m, buf.wk_m, buf.J)
                for j in range(n):
                    _, dxdq = nb_geometry(inp.hyd_m, j, q_c[j])
                    tau_meas[j] = dxdq * x3m[j]
                    v = 0.0
                    for k in range(3):
                        v += buf.J[k, j] * (fm[k] - buf.zf2[k])
                    tau_ext[j] = v
                if not nb_ekf_step(inp.ekf, buf.ekf_st, inp.arm_m, buf.wk_ekf, y, tau_meas,
                                   tau_ext):
                    buf.status[0] = ST_MASS
                    buf.status[1] = step
                    buf.t_fail[0] = t
                    break
            # selected estimates: q_est, qd_est, fault_est, y_hat
            passthrough = cfg[C_ESTIMATOR] == EST_PASS
            for j in range(n):
                if passthrough:
                    q_e[j] = y[j]
                    qd_e[j] = qd_m[j]
                    f1_e[j] = 0.0
                    y_e[j] = y[j]
                elif ekf:
                    q_e[j] = buf.ekf_st.x[j]
                    qd_e[j] = buf.ekf_st.x[n + j]
                    f1_e[j] = buf.ekf_st.x[2 * n + j]
                    y_e[j] = q_e[j] + f1_e[j]
                elif ours:
                    q_e[j] = buf.det_st.zj[j, 0]
                    qd_e[j] = buf.det_st.zj[j, 1]
                    f1_e[j] = buf.det_st.fhat[j]
                    y_e[j] = q_e[j] + f1_e[j]
                else:
                    q_e[j] = buf.z[j, 0]
                    qd_e[j] = buf.z[j, 1]
                    f1_e[j] = buf.z[j, 2]
                    c = inp.eso.c[j]
                    y_e[j] = (buf.z[j, 0] + buf.z[j, 2] + c * y[j]) / (1.0 + c)
            nb_detector_step(inp.det, buf.det_st, f1_e, buf.zf2)
            # ---- reconfiguration -----------------------------------------------------
            for j in range(n):
                q_c[j] = q_e[j] if cfg[C_RQ] else y[j]
                qd_c[j] = qd_e[j] if cfg[C_RQD] else qd_m[j]
            for k in range(3):
                F_c[k] = fm[k] - buf.zf2[k] if (cfg[C_RF] and not passthrough) else fm[k]
            # ---- outer loop: PB-IC and IK ---------------------------------------------
            if mode == MODE_TASK:
                nb_impedance_step(inp.imp, buf.imp_st, F_c, Fd, h, imp_acc)
                for k in range(3):
                    Xref[k] = Xd[k] + buf.imp_st[k]
                    dXref[k] += buf.imp_st[3 + k]
                    ddXref[k] += imp_acc[k]
                res = nb_ik_step(inp.arm_m, buf.wk_ik, Xref, dXref, ddXref, q_ref, x2d, dx2d,
                                 st[R_IK_MU], cfg[C_IK_ITERS], st[R_IK_TOL], buf.J, buf.C,
                                 buf.L, tmp, acc, ik_e)
                if not res < 1e3 * st[R_IK_TOL] + 1e-6:
                    buf.status[0] = ST_IK
                    buf.status[1] = step
                    buf.t_fail[0] = t
                    break
                for j in range(n):
                    x1d[j] = q_ref[j]
            # ---- FBSMC (27)-(31) -------------------------------------------------------
            wk = buf.wk_m
            for j in range(n):
                e1 = q_c[j] - x1d[j]
                e2 = qd_c[j] - x2d[j]
                lam = inp.fb[j, 0]
                s1v[j] = e2 + lam * e1
                acc[j] = dx2d[j] - lam * e2  # x2s'
                tmp[j] = x2d[j] - lam * e1  # x2s
            nb_kinematics(inp.arm_m, q_c, wk)
            nb_jacobian(inp.arm_m, wk, buf.J)
            nb_passivity_torque(inp.arm_m, wk, qd_c, tmp, acc, hvec)  # M x2s' + C x2s + G
            for j in range(n):
                tau_d = hvec[j] + delta_hat[j] - inp.fb[j, 1] * s1v[j] \
                    - inp.fb[j, 2] * np.tanh(s1v[j] / st[R_DELTA])
                for k in range(3):
                    tau_d -= buf.J[k, j] * F_c[k]
                _, dxdq = nb_geometry(inp.hyd_m, j, q_c[j])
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
                x3d_val[j] = x3d
                s2v[j] = x3m[j] - x3d
                p1 = pm[j]  # the valve terms (31) use the pressure sensors
                p2 = pm[n + j]
                f_j, _, _, _ = nb_x3_terms(inp.hyd_m, j, q_c[j], qd_c[j], p1, p2, 1.0)
                num = -f_j + buf.zl[j, 1] + x3d_dot[j] - inp.fb[j, 3] * s2v[j] \
                    - inp.fb[j, 4] * nb_sign(s2v[j]) - dxdq * s1v[j]
                _, g_j, _, _ = nb_x3_terms(inp.hyd_m, j, q_c[j], qd_c[j], p1, p2, num)
                buf.u[j] = saturate(num / g_j if g_j > 0.0 else 0.0, inp.hyd_m[j, H_UMAX])
                delta_hat[j] += -inp.fb[j, 5] * s1v[j] * h  # (29), per-joint gain
                # leakage ESO predicts over the coming step with the input just chosen
                fgu[j] = f_j + nb_valve_x3_rate(inp.hyd_m, j, q_c[j], buf.u[j], p1, p2)
            nb_leakage_step(inp.eso, buf.zl, x3m, fgu)
        # ---- save (state at t, controller signals of the last control step) -----------
        if step % save_every == 0 and row < buf.out.shape[0]:
            _save_row(inp, buf, row, mode, y, f1, f2, fm, x1d, x3m, fmodel, Fd, Xd, Xref)
            row += 1
        if step == n_steps:
            break
        # ---- plant step and physical-bounds check ------------------------------------------
        nb_rk4_step(inp.arm, inp.hyd, inp.env, buf.pw, buf.x, buf.u, dt)
        _check_state(inp, buf, step, dt)
        if buf.status[0] != ST_OK:
            break
    return row

"""The engine: the physics on flat arrays, and straight-line code generated from it per arm.

Modules:

* `layout`: ``p = pack_params(arm, actuators, wall)`` (float64 parameters; header of sizes and
  block offsets, then link rows, active joints, damping, actuator table, wall, base, gravity)
  and ``w = make_work(p)`` (float64 work: frames, M, its LDL^T factor, J, h, ..., RK4 stages,
  the disturbance input TAU_DIST and the FLAG output); `work_views` names the blocks of w,
  `structure_entries` lists what a generated module bakes in.
* `physics`: the generic implementation for any n, numba-compiled, ``(p, w, ...)`` float64
  arguments only: `physics.kinematics` (`joint_trig`: cos and sin from
  `hydroftc._trig`, then `frames`), `joint_trig_near` (the RK4's later stages: angle
  addition from the step's start), `fk`, `jacobian`, `jacobian_dot_qd`, `rnea`, `bias`, `gravity`,
  `passivity_torque`, `mass_matrix`, `ldl_factor`, `ldl_solve`, the per-joint actuator
  functions (`geometry`, `valve_flows`, `chamber_rates`, `actuator_torque`, `x3_terms`,
  `valve_x3_rate`), `wall_force`, `plant_outputs`, `plant_rhs`, `rk4_step`, and the fused
  `controller_terms` and `model_acceleration`.
* `codegen`: ``mod = codegen.generated(p)`` returns a module with the same functions (the
  keys of `codegen.ENTRY_POINTS`, same arguments, same outputs) specialised to the structure
  of ``p``; e.g. ``mod.rk4_step(p, w, x, u, dt)``. Values that sweeps vary stay run-time
  reads of ``p``: one module serves a Monte Carlo over masses or leakage.

The closed loop (`hydroftc.engine.kernel`) calls these functions by their global names;
``codegen.generated_kernel(p, p_m, estimators)`` writes a stage module per arm structure
(the generated physics followed by a copy of that kernel) and, for an estimator set or mode
other than the bundled set with the task-mode outer loop, a loop module over it (only
``run_loop`` and what follows it, every other name imported from the stage module), so
numba caches the whole loop on disk and the kernels of one structure share their stages
and physics (passing the generated dispatchers as arguments instead defeats numba's cache:
the loop would recompile in every process). `status.Status` is the run status of the kernel and runner.
"""

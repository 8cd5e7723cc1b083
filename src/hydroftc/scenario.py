"""Scenario files (TOML): schema, loading and validation. Bundled: ``case1``, ``case2``, ...

Units are in the field names (``_s``, ``_deg``, ``_m``, ``_N``) or stated here: encoder
fault magnitudes are in degrees (deg/s for drift rates), force faults in N (N/s). Every
error names the field path (``faults.0.onset_s: ...``). `load_scenario` parses and checks
the schema; `check` adds the checks that need the arm (joint indices, reach, joint range).
"""

from __future__ import annotations

import difflib
import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Discriminator,
    Field,
    Tag,
    ValidationError,
    field_validator,
    model_validator,
)

from .control.trajectories import evaluate, reference_channels
from .model.machines import ArmSpec, UrdfArmSpec

__all__ = ["Scenario", "ScenarioError", "arm_model", "check", "check_indices", "fault_joint",
           "is_oracle", "list_scenarios", "load_scenario", "parse_scenario", "resolve_arm",
           "resolved_model_state", "scenario_warnings"]

# strict: TOML's true/false and strings are refused where a number is expected (an int is
# still accepted for a float field, ``t_end = 30``)
Pos = Annotated[float, Field(gt=0, allow_inf_nan=False, strict=True)]
NonNeg = Annotated[float, Field(ge=0, allow_inf_nan=False, strict=True)]
Finite = Annotated[float, Field(allow_inf_nan=False, strict=True)]
Count = Annotated[int, Field(ge=1, strict=True)]
Flag = Annotated[bool, Field(strict=True)]
Text = Annotated[str, Field(strict=True)]
# a scenario name is an identifier: it names the output folder out/<name>
Name = Annotated[str, Field(strict=True, pattern=r"^[A-Za-z_][A-Za-z0-9_-]{0,63}$")]
# a per-joint gain: one value for every joint, or a list of n values (joint order of the
# arm's joint_names; the length is checked against the arm in `check`)
Gain = Pos | Annotated[list[Pos], Field(min_length=1)]
PER_JOINT_GAINS = {"controller": ("lambda", "k1", "eta1", "k2", "eta2", "gamma_delta"),
                   "observer": ("alpha1", "alpha2", "eta_f1", "alpha3")}


def _arm_kind(v) -> str:
    if isinstance(v, str):
        return "name"
    if isinstance(v, UrdfArmSpec) or (isinstance(v, dict) and "urdf" in v):
        return "urdf"
    return "table"


# the machine: a bundled name (`hydroftc.model.machines.list_models`), an inline table
# (`ArmSpec`) or a URDF chain with its actuators (`UrdfArmSpec`); a path to a machine TOML
# file is read by `load_scenario` (relative to the scenario file) and inlined
ArmField = Annotated[
    Annotated[str, Tag("name")] | Annotated[ArmSpec, Tag("table")]
    | Annotated[UrdfArmSpec, Tag("urdf")],
    Discriminator(_arm_kind)]


class ScenarioError(ValueError):
    """Invalid scenario; the message starts with the offending field path."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class TimeSettings(_Model):
    t_end: Pos = Field(30.0, description="horizon, s")
    dt: Pos = Field(1e-5, description="plant RK4 step, s")
    ctrl_every: Count = Field(1,
        description=("controller and observers sample every ctrl_every plant steps (control "
        "period dt * ctrl_every)"))
    save_every: Count = Field(100,
        description="output every save_every plant steps")

    @model_validator(mode="after")
    def _dt_below_t_end(self):
        if self.dt >= self.t_end:
            raise ValueError(f"dt ({self.dt}) must be smaller than t_end ({self.t_end})")
        if self.dt * self.ctrl_every >= self.t_end:
            raise ValueError("ctrl_every * dt must be smaller than t_end")
        return self


class ModelMismatch(_Model):
    """Plant parameters relative to the controller's nominal model (1 = exact model).

    The nominal model (observers, controller, IK) uses the scenario's values; the plant
    uses them changed as below: masses, leakage and bulk modulus scaled, and the wall's
    stiffness scaled and its offset moved by ``wall_offset_m`` along its normal.
    """

    mass_scale: Pos = Field(1.0, description="plant link masses and inertias / nominal")
    leakage_scale: Pos = Field(1.0, description="plant C_leak / nominal, (6)")
    bulk_modulus_scale: Pos = Field(1.0, description="plant bulk modulus beta / nominal, (6)")
    wall_stiffness_scale: Pos = Field(1.0, description="plant wall stiffness K_e / nominal, (1)")
    wall_offset_m: Finite = Field(0.0, description="plant wall moved along its normal, m")


class JointTrajectory(_Model):
    kind: Literal["sinusoid", "constant", "quintic", "cubic"] = Field("sinusoid",
        description=("sinusoid q = offset + amplitude sin(2 pi f t + phase), (39); constant; "
        "quintic or cubic point to point"))
    offset_deg: Finite = Field(0.0,
        description="sinusoid offset / constant value / start of a move, deg")
    amplitude_deg: Finite = Field(0.0, description="sinusoid amplitude, deg")
    frequency_hz: NonNeg = Field(0.0, description="sinusoid frequency, Hz")
    phase_deg: Finite = Field(0.0, description="sinusoid phase, deg")
    end_deg: Finite = Field(0.0, description="quintic / cubic target, deg")
    start_s: NonNeg = Field(0.0, description="quintic / cubic start time, s")
    duration_s: Pos = Field(1.0, description="quintic / cubic duration, s")


class TaskTrajectory(_Model):
    kind: Literal["cubic", "quintic", "constant"] = Field("cubic",
        description="end-effector path X_d(t), (42): cubic or quintic point to point, or constant")
    start_m: tuple[Finite, Finite, Finite] = Field(description="X_d(0), base frame, m")
    end_m: tuple[Finite, Finite, Finite] | None = Field(None,
        description="X_d at the end of the move, m (default start_m)")
    duration_s: Pos = Field(10.0, description="duration of the move, s (the paper's t_f)")


class ForceSchedule(_Model):
    axis: Literal["x", "y", "z"] = Field("z",
        description="axis of the desired contact force F_d, (43)")
    times_s: list[NonNeg] = Field([0.0], description="switching times of F_d, s (increasing)")
    values_N: list[Finite] = Field([0.0],
        description="F_d from each switching time on, N (positive: pressing)")

    @model_validator(mode="after")
    def _shape(self):
        if len(self.times_s) != len(self.values_N) or not self.times_s:
            raise ValueError("times_s and values_N need the same, non-zero length")
        if any(b <= a for a, b in zip(self.times_s, self.times_s[1:], strict=False)):
            raise ValueError("times_s must increase")
        return self


class Trajectory(_Model):
    mode: Literal["joint", "task"] = Field("joint",
        description=("joint: one joint trajectory per active joint; task: end-effector path "
        "with impedance control (2)-(3) and IK"))
    joint: list[JointTrajectory] = Field([],
        description="one entry per active joint, in the arm's joint order")
    task: TaskTrajectory | None = Field(None, description="the task-space path (mode 'task')")
    force: ForceSchedule = Field(ForceSchedule(),
        description="the desired contact force (mode 'task')")

    @model_validator(mode="after")
    def _mode(self):
        if self.mode == "joint" and not self.joint:
            raise ValueError("mode 'joint' needs one [[trajectory.joint]] entry per joint")
        if self.mode == "task" and self.task is None:
            raise ValueError("mode 'task' needs [trajectory.task]")
        return self


class Environment(_Model):
    enabled: Flag = Field(False, description="a unilateral wall, (1)")
    normal: tuple[Finite, Finite, Finite] = Field((0.0, 0.0, 1.0),
        description="wall normal, base frame (pointing away from the wall)")
    offset_m: Finite = Field(0.0, description="wall plane n . X = offset_m, m")
    stiffness_N_per_m: NonNeg = Field(0.0, description="K_e, N/m, (1)")
    damping_N_s_per_m: NonNeg = Field(0.0, description="wall damping, N s/m (the paper: 0)")
    friction: NonNeg = Field(0.0,
        description="Coulomb friction coefficient along the wall (the paper: 0)")

    @model_validator(mode="after")
    def _normal(self):
        if np.linalg.norm(self.normal) == 0:
            raise ValueError("normal must be non-zero")
        if self.enabled and self.stiffness_N_per_m <= 0:
            raise ValueError("stiffness_N_per_m must be > 0 when the wall is enabled")
        return self


class Fault(_Model):
    """One sensor fault. Encoder and pressure faults name their joint by exactly one of
    ``channel`` (the joint index, 0 = the first ACTIVE joint) or ``joint`` (its name in the
    arm's ``joint_names``: the paper arm's first active joint is ``"joint2"``); force faults
    give ``channel`` = the axis 0..2. Pressure faults also name the ``chamber`` (1: head side
    A1, 2: rod side A2). Magnitudes: deg (encoder), N (force), Pa (pressure); drift rates
    per second. ``stuck``: the reading freezes at its value at the onset (no magnitude);
    ``gain``: reading = true * (1 + magnitude), magnitude dimensionless; ``noise``: extra
    white noise of standard deviation ``magnitude`` from the onset. These three take gate
    ``always`` and no ``ramp_time_s``."""

    sensor: Literal["encoder", "force", "pressure"] = Field(
        description=("encoder (y = x1 + f_ss1, (10)), force (F_m = F_ext + f_ss2) or pressure "
        "(chamber reading)"))
    channel: Annotated[int, Field(ge=0, strict=True)] | None = Field(None,
        description=("joint index (0 = first ACTIVE joint) for encoder and pressure faults; "
        "axis 0..2 for force faults"))
    joint: Text | None = Field(None,
        description=("joint name (the arm's joint_names, e.g. 'joint2' for the paper arm's "
        "first active joint) instead of channel"))
    chamber: Literal[1, 2] | None = Field(None,
        description="pressure faults: 1 head side (A1), 2 rod side (A2)")
    kind: Literal["step", "ramp", "sinusoid", "drift", "intermittent", "stuck", "gain",
                  "noise"] = Field("step",
        description=("fault profile, (40) and (44); stuck (reading frozen), gain (reading "
                     "scaled by 1 + magnitude), noise (extra noise of sd magnitude)"))
    onset_s: NonNeg = Field(0.0, description="fault onset, s")
    magnitude: Finite = Field(0.0,
        description="deg (encoder), N (force) or Pa (pressure); drift: per s")
    duration_s: NonNeg = Field(0.0, description="ramp: time to reach the magnitude, s")
    frequency_hz: NonNeg = Field(0.0, description="sinusoid frequency, Hz")
    period_s: NonNeg = Field(0.0, description="intermittent period, s")
    duty: Annotated[float, Field(gt=0, le=1, strict=True)] = Field(0.5,
        description="intermittent: fraction of the period the fault is on")
    gate: Literal["always", "force_desired", "contact"] = Field("always",
        description="always; force_desired: only while F_d != 0 (44); contact: only in contact")
    ramp_time_s: NonNeg = Field(0.0, description="rate limit: time to reach |magnitude|, s")
    end_s: Annotated[float, Field(gt=0, strict=True)] = Field(float("inf"),
        description="fault end, s (default never)")

    @model_validator(mode="after")
    def _params(self):
        if self.sensor == "force" and (self.channel is None or self.joint is not None):
            raise ValueError("a force fault needs channel (the axis 0, 1 or 2) and no joint")
        if self.sensor != "force" and (self.channel is None) == (self.joint is None):
            raise ValueError(f"an {self.sensor} fault needs exactly one of channel (joint "
                             "index) and joint (joint name)")
        if self.sensor == "force" and self.channel > 2:
            raise ValueError("channel of a force fault is an axis: 0, 1 or 2")
        if (self.sensor == "pressure") != (self.chamber is not None):
            raise ValueError("chamber (1 or 2) is needed for a pressure fault, and only there")
        if self.kind == "ramp" and self.duration_s <= 0:
            raise ValueError("duration_s must be > 0 for a ramp fault")
        if self.kind == "sinusoid" and self.frequency_hz <= 0:
            raise ValueError("frequency_hz must be > 0 for a sinusoid fault")
        if self.kind == "intermittent" and self.period_s <= 0:
            raise ValueError("period_s must be > 0 for an intermittent fault")
        if self.kind in ("stuck", "gain", "noise"):
            if self.gate != "always" or self.ramp_time_s != 0.0:
                raise ValueError(f"a {self.kind} fault takes gate 'always' and no ramp_time_s")
            if self.kind == "noise" and self.magnitude < 0:
                raise ValueError("magnitude (standard deviation) of a noise fault must be >= 0")
        if self.end_s <= self.onset_s:
            raise ValueError("end_s must be after onset_s")
        return self


class Noise(_Model):
    """The noise the simulated sensors produce (white, Gaussian, one sample per control
    step, an independent stream per sensor channel spawned from ``seed``)."""

    encoder_deg: NonNeg = Field(0.0, description="encoder noise standard deviation, deg")
    force_N: NonNeg = Field(0.0, description="force sensor noise standard deviation, N")
    pressure_Pa: NonNeg = Field(0.0, description="pressure sensor noise standard deviation, Pa")
    seed: Annotated[int, Field(ge=0, lt=2**31, strict=True)] = Field(1,
        description="seed of the per-channel noise streams")


class EstimatorAssumptions(_Model):
    """The sensor noise the estimators are tuned for, which need not be the noise the
    simulation injects (``[noise]``): the jump-hold gate ``max(k_sigma sd, r_min)`` and the
    EKF's ``R`` use ``encoder_noise_deg``; the force-fault flag threshold is
    ``max(force_threshold_N, k_sigma force_noise_N)``. Defaults are datasheet-like: an
    8192-count/rev encoder (quantisation step 0.044 deg, sd 0.044/sqrt(12) = 0.0127 deg)
    and a 6-axis force/torque sensor with 0.05 N noise."""

    encoder_noise_deg: NonNeg = Field(0.0127,
        description="encoder noise the estimators assume, deg (standard deviation)")
    force_noise_N: NonNeg = Field(0.05, description="force sensor noise the estimators assume, N")


class Observer(_Model):
    sigma1: Pos = Field(0.1, description="sigma1 of the ESO (13)")
    alpha1: Gain = Field(2.0, description="alpha1, (13); per joint")
    alpha2: Gain = Field(2.0, description="alpha2, (13); per joint")
    eta_f1: Gain = Field(4.0, description="eta_f1, encoder-fault gain of (13); per joint")
    eta_f2: Pos = Field(200.0, description="eta_f2, force-fault gain of (13)/(38)")
    eta_f3: NonNeg = Field(0.0, description="eta_f3, sign term of (38); 0: (13) without it")
    # state at which the paper ESO's model terms are evaluated; "true" (what (13) writes)
    # reads the plant's true x1, x2, only possible in simulation: an oracle (is_oracle)
    model_state: Literal["true", "measured", "estimated"] = Field("measured",
        description=("where the ESO's model terms are evaluated: true (what (13) writes; "
        "oracle), measured or estimated"))
    alpha3: Gain = Field(1.0,
        description="alpha3 of the leakage ESO ('(14)'), double pole at -alpha3/sigma2; per joint")
    sigma2: Pos = Field(0.01, description="sigma2 of the leakage ESO")
    levant_lipschitz: Pos = Field(20.0,
        description="Levant differentiator's bound on |q'''|, rad/s^3 (Remark 1)")
    levant_order: Annotated[int, Field(ge=1, le=5, strict=True)] = Field(2,
        description="Levant differentiator order")


class JumpHold(_Model):
    omega: Pos = Field(60.0, description="jump-hold observer bandwidth, rad/s (ours)")
    k_sigma: Pos = Field(6.0, description="jump gate in noise standard deviations")
    r_min_deg: Pos = Field(0.3, description="smallest jump gate, deg")
    n_confirm: Count = Field(20, description="samples that confirm a jump")
    force_threshold_N: Pos = Field(1.0, description="force-fault flag threshold, N")


class Ekf(_Model):
    """The project's gravity-referenced EKF (estimation/ekf.py)."""

    sigma_a: Pos = Field(0.5, description="model (acceleration) uncertainty, rad/s^2/sqrt(Hz)")
    sigma_f: Pos = Field(0.1, description="fault random walk, rad/sqrt(s)")
    jacobian_every: Count = Field(10,
        description="control steps between Jacobian updates")
    fault_prior_deg: Pos = Field(20.0, description="prior standard deviation of the fault, deg")


class Controller(_Model):
    lam: Gain = Field(1000.0, alias="lambda",
        description="lambda of the sliding surface s1 = e2 + lambda e1, 1/s, (27); per joint")
    k1: Gain = Field(120.0, description="K1, N m s/rad, (30); per joint")
    eta1: Gain = Field(0.5, description="eta1, N m, (30); per joint")
    delta: Pos = Field(1e-4, description="boundary layer of tanh(s1/delta), rad/s, (30)")
    k2: Gain = Field(120.0, description="K2, 1/s, (31); per joint")
    eta2: Gain = Field(0.5, description="eta2, x3 units/s (N/s for a cylinder), (31); per joint")
    gamma_delta: Gain = Field(1.0,
        description="gain of the adaptive law Delta_hat' = -gamma_delta s1, (29); per joint")
    x3d_dot: Literal["difference", "none"] = Field("difference",
        description="how x3d' of (31) is obtained: backward difference, or none (0)")
    x3d_filter_tau_s: NonNeg = Field(0.0,
        description="low-pass time constant of the difference, s (0: raw)")
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)


class Impedance(_Model):
    D: Pos = Field(10.0, description="D_m, kg, (2)")
    B: NonNeg = Field(100.0, description="B_m, N s/m, (2)")
    K: NonNeg = Field(500.0, description="K_m, N/m, (2)")
    KP: NonNeg = Field(4.0, description="K_Pf, (3)")
    KI: NonNeg = Field(60.0, description="K_If, 1/s, (3)")
    eta_f: NonNeg = Field(0.5,
        description="the paper's case-2 eta_f: in no equation, recorded and unused")


class Variant(_Model):
    label: Text = Field("", description="legend text")
    estimator: str = Field("paper_eso",
        description=("a registered estimator (hydroftc.estimation.interface): paper_eso "
                     "(13)/(38), jump_hold or gravity_ekf (ours), passthrough, or a "
                     "plug-in's name (docs/estimators.md, 'Adding an estimator')"))
    feedback: Literal["measured", "estimated"] = Field("measured",
        description="what the controller reads: measured signals (no FTC) or estimated (FTC)")
    model_state: Literal["true", "measured", "estimated"] | None = Field(None,
        description="overrides observer.model_state for this variant")


    @field_validator("estimator")
    @classmethod
    def _registered(cls, v: str) -> str:
        from .estimation.interface import estimator_names

        names = estimator_names()
        if v not in names:
            close = difflib.get_close_matches(v, names, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(f"{v!r} is not a registered estimator{hint}; registered: "
                             f"{', '.join(names)}")
        return v


def resolved_model_state(variant: Variant, observer: Observer) -> str:
    """The ESO model state a variant runs with: its own, else the observer's."""
    return variant.model_state or observer.model_state


def is_oracle(variant: Variant, observer: Observer) -> bool:
    """Does the variant read a plant-true quantity (possible only in simulation)?

    The one rule, used by the runner (Dataset attribute ``variant_oracle``), and through it
    by the metrics, the summary table and the figure titles. True exactly when the
    estimator is registered as an oracle (`EstimatorSpec.oracle`), or follows the model
    state (`EstimatorSpec.model_state`: ``paper_eso``) and the ESO's model terms are evaluated at the true state
    (``model_state`` ``"true"``, the variant's or else the observer's): that ESO's
    estimates (state, encoder fault and, through its angle estimate, the force fault)
    then carry the plant's true x1, x2, whether they feed the loop (``feedback =
    "estimated"``) or are only reported and flagged (``"measured"``). With ``jump_hold``,
    ``gravity_ekf`` or ``passthrough`` the ESO's encoder part is not evaluated (its
    acceleration input is held at zero) and its force part uses the selected estimator's
    angle estimate (the held ESO's own with ``passthrough``), so ``model_state`` reads
    nothing true and such a variant is not an oracle.
    """
    from .estimation.interface import get_estimator

    spec = get_estimator(variant.estimator)
    return spec.oracle or (spec.model_state
                           and resolved_model_state(variant, observer) == "true")


class Scenario(_Model):
    name: Name = Field(description="scenario name (output folder out/<name>)")
    description: Text = Field("", description="one line")
    arm: ArmField = Field("paper-3dof",
        description=("the machine: a bundled name, a machine TOML file (relative to the "
        "scenario), an inline [arm] table or {urdf = ..., actuators = [...]}"))
    time: TimeSettings = Field(TimeSettings(), description="time settings")
    model_mismatch: ModelMismatch = Field(ModelMismatch(),
        description="plant vs the controller's nominal model")
    trajectory: Trajectory = Field(description="desired motion and force")
    environment: Environment = Field(Environment(), description="the wall")
    faults: list[Fault] = Field([], description="sensor faults")
    noise: Noise = Field(Noise(), description="sensor noise injected")
    estimator_assumptions: EstimatorAssumptions = Field(EstimatorAssumptions(),
        description="sensor noise the estimators assume")
    observer: Observer = Field(Observer(),
        description="ESO (13)/(38), leakage ESO, Levant differentiator")
    jump_hold: JumpHold = Field(JumpHold(), description="hydroftc's jump-hold observer (ours)")
    ekf: Ekf = Field(Ekf(), description="hydroftc's gravity-referenced EKF (ours)")
    controller: Controller = Field(Controller(), description="FBSMC (27)-(31)")
    impedance: Impedance = Field(Impedance(),
        description="position-based impedance control (2)-(3)")
    variants: dict[str, Variant] = Field({"no_ftc": Variant()},
        description="named variants that share everything else")

    @model_validator(mode="after")
    def _variants(self):
        if not self.variants:
            raise ValueError("variants: at least one variant is needed")
        return self

    def replace(self, *, arm_checks: bool = True, **changes) -> Scenario:
        """A copy with top-level or dotted fields changed, validated like `load_scenario`.

        ``sc.replace(**{"controller.k1": 80.0, "faults.0.onset_s": 2.0})``. A path that
        does not exist raises `ScenarioError` with the closest valid name. With
        ``arm_checks=False`` only the schema is checked, not `check` (joint range, reach):
        for deliberately unphysical scenarios; indices are still checked before a run.
        """
        data = self.model_dump(by_alias=True)
        for key, value in changes.items():
            _set_path(data, key, value)
        sc = parse_scenario(data)
        if arm_checks:
            check(sc)
        return sc


def _set_path(data: dict, key: str, value) -> None:
    """Set ``data[a][b][0][c] = value`` for ``key = "a.b.0.c"``; unknown names raise
    `ScenarioError` with the closest valid name (difflib)."""
    node = data
    parts = key.split(".")
    for depth, p in enumerate(parts):
        here = ".".join(parts[:depth + 1])
        last = depth == len(parts) - 1
        if isinstance(node, list):
            if not p.isdigit() or int(p) >= len(node):
                raise ScenarioError(f"{here}: no such entry ({len(node)} entries: "
                                    f"0..{len(node) - 1})")
            if last:
                node[int(p)] = value
            else:
                node = node[int(p)]
            continue
        if not isinstance(node, dict):
            raise ScenarioError(f"{here}: {'.'.join(parts[:depth])} has no fields")
        if p not in node and not (last and depth == 1 and parts[0] == "variants"):
            close = difflib.get_close_matches(p, [str(k) for k in node], n=1, cutoff=0.6)
            hint = f"; did you mean {'.'.join([*parts[:depth], close[0]])!r}?" if close else \
                f" (valid: {', '.join(sorted(map(str, node)))})"
            raise ScenarioError(f"{here}: no such field{hint}")
        if last:
            node[p] = value
        else:
            if node[p] is None:
                node[p] = {}
            node = node[p]


_UNION_TAG = re.compile(r"(constrained-)?(float|int|str|bool)|(list|tuple)\[.*\]")


def _format(err: ValidationError) -> str:
    e = err.errors()[0]
    parts = list(e["loc"])
    if len(parts) > 1 and parts[0] == "arm" and parts[1] in ("name", "table", "urdf"):
        del parts[1]  # the discriminator's tag is no field
    # nor is the member of a union (a per-joint gain: ``constrained-float`` or
    # ``list[constrained-float]``)
    parts = [p for p in parts if not (isinstance(p, str) and _UNION_TAG.fullmatch(p))]
    # a key that is not a plain name (blank, dotted, odd characters) is shown quoted
    loc = ".".join(str(p) if re.fullmatch(r"[\w\-]+", str(p)) else repr(str(p))
                   for p in parts) or "scenario"
    msg = e["msg"].removeprefix("Value error, ")
    if e["type"] == "string_pattern_mismatch" and loc == "name":
        msg = ("must be an identifier (letters, digits, '_' and '-', starting with a letter "
               f"or '_', at most 64 characters), got {e.get('input')!r}")
    elif e["type"] in ("float_type", "int_type", "bool_type", "string_type"):
        msg = f"{msg}, got {type(e.get('input')).__name__} {e.get('input')!r}"[:200]
    return f"{loc}: {msg}".replace("\n", " ")


def parse_scenario(data: dict) -> Scenario:
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise ScenarioError(_format(err)) from None


def _bundled() -> dict[str, Path]:
    root = resources.files("hydroftc") / "scenarios"
    return {p.name.removesuffix(".toml"): Path(str(p)) for p in root.iterdir()
            if p.name.endswith(".toml")}


def list_scenarios() -> list[tuple[str, str]]:
    """(name, description) of the bundled scenarios."""
    out = []
    for name, path in sorted(_bundled().items()):
        with open(path, "rb") as fh:
            out.append((name, tomllib.load(fh).get("description", "")))
    return out


def _read_toml(path: Path) -> dict:
    """Parse a TOML file; every way a file can be unreadable is a one-line ScenarioError."""
    if path.is_dir():
        raise ScenarioError(f"scenario: {str(path)!r} is a directory, not a TOML file")
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise ScenarioError(f"scenario: cannot read {str(path)!r} ({err.strerror})") from None
    head = raw[:256]
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")) or (
            len(head) >= 8 and max(head[0::2].count(0), head[1::2].count(0)) > len(head) // 4):
        raise ScenarioError(f"scenario: {str(path)!r} looks UTF-16 encoded; TOML must be "
                            "UTF-8 (save it as UTF-8)")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ScenarioError(f"scenario: {str(path)!r} is not UTF-8 text (byte {err.start}: "
                            "a binary file?)") from None
    if "\x00" in text:
        raise ScenarioError(f"scenario: {str(path)!r} contains NUL bytes (a binary file?)")
    try:
        return tomllib.loads(text.removeprefix("\ufeff"))
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"scenario: not valid TOML ({err})".replace("\n", " ")) from None


def load_scenario(path_or_name: str | Path) -> Scenario:
    """Load a bundled scenario by name or a TOML file, then `check` it."""
    bundled = _bundled()
    path = bundled.get(str(path_or_name), Path(path_or_name))
    if not path.exists():
        raise ScenarioError(f"scenario: no bundled scenario or file named {str(path_or_name)!r}"
                            f" (bundled: {', '.join(sorted(bundled))})")
    data = _read_toml(path)
    resolve_arm(data, path.parent)
    scenario = parse_scenario(data)
    check(scenario)
    return scenario


def resolve_arm(data: dict, base_dir: Path) -> None:
    """Inline the machine of ``data["arm"]`` when it is a path to a machine TOML file
    (relative to ``base_dir``, the scenario's folder), and make a URDF path absolute, so
    that the resolved scenario is self-contained. Bundled names stay names."""
    from .model.machines import list_models, load_machine_file

    arm = data.get("arm")
    if isinstance(arm, str) and arm not in list_models():
        p = Path(arm) if Path(arm).is_absolute() else base_dir / arm
        if not p.is_file():
            raise ScenarioError(f"arm: {arm!r} is no bundled machine ({', '.join(list_models())})"
                                f" and no machine file (looked for {str(p)!r})")
        try:
            table = load_machine_file(p)
        except ValueError as err:
            raise ScenarioError(f"arm: {err}") from None
        table.setdefault("name", p.stem)
        data["arm"] = table
    elif isinstance(arm, dict) and isinstance(arm.get("urdf"), str) \
            and not Path(arm["urdf"]).is_absolute():
        data["arm"] = {**arm, "urdf": str((base_dir / arm["urdf"]).resolve())}


def fault_joint(f: Fault, joint_names: tuple[str, ...] | list[str]) -> int:
    """The joint index of an encoder or pressure fault (its ``channel`` or ``joint``)."""
    if f.joint is not None:
        return list(joint_names).index(f.joint)
    return int(f.channel)


def arm_model(sc: Scenario):
    """The nominal `RobotModel` of the scenario's arm; errors as `ScenarioError` ``arm...``."""
    from .model.machines import get_model

    try:
        return get_model(sc.arm)
    except ValueError as err:
        msg = str(err)
        raise ScenarioError(msg if msg.startswith("arm") else f"arm.{msg}") from None


def check(sc: Scenario) -> None:
    """Checks that need the arm: joint counts, indices and names, per-joint gain lengths,
    joint range, reach."""
    model = arm_model(sc)
    n = model.arm.n
    for section, names in PER_JOINT_GAINS.items():
        for name in names:
            v = getattr(getattr(sc, section), "lam" if name == "lambda" else name)
            if isinstance(v, list) and len(v) != n:
                raise ScenarioError(f"{section}.{name}: {len(v)} values for an arm with {n} "
                                    f"active joints {list(model.joint_names)} (give one value "
                                    "or one per joint)")
    for k, f in enumerate(sc.faults):
        if f.joint is not None and f.joint not in model.joint_names:
            raise ScenarioError(f"faults.{k}.joint: {f.joint!r} is not a joint of arm "
                                f"{model.name!r} (joints: {', '.join(model.joint_names)}; "
                                "index 0 is the first active joint)")
    check_indices(sc, n)
    _check_limits(sc)
    if sc.trajectory.mode == "joint":
        table = reference_channels(sc.trajectory)
        ts = np.linspace(0.0, sc.time.t_end, 2001)
        for j, ch in enumerate(table):
            q = evaluate(ch, ts)[:, 0]
            spec = model.actuators[j]
            if np.min(q) <= spec.q_min or np.max(q) >= spec.q_max:
                raise ScenarioError(
                    f"trajectory.joint.{j}: leaves the joint range "
                    f"[{np.rad2deg(spec.q_min):.1f}, {np.rad2deg(spec.q_max):.1f}] deg")
    else:
        chans = reference_channels(sc.trajectory)
        ts = np.linspace(0.0, sc.time.t_end, 2001)
        X = np.stack([evaluate(chans[k], ts)[:, 0] for k in range(3)], axis=1)
        if sc.environment.enabled:  # the wall stops the end effector at its surface
            nrm = np.asarray(sc.environment.normal) / np.linalg.norm(sc.environment.normal)
            pen = sc.environment.offset_m - X @ nrm
            X = X + np.maximum(pen, 0.0)[:, None] * nrm[None, :]
        base = model.arm.base_position
        reach = float(np.sum(np.abs(model.arm.dh[:, 0])) + np.sum(np.abs(model.arm.dh[:, 2])))
        dist = np.linalg.norm(X - base, axis=1)
        if np.max(dist) >= 0.98 * reach:
            k = int(np.argmax(dist))
            raise ScenarioError(
                f"trajectory.task: the path point {np.round(X[k], 3).tolist()} m at "
                f"t = {ts[k]:.2f} s is {dist[k]:.3f} m from the shoulder, beyond the reach "
                f"{reach:.3f} m of arm {model.name!r}")


def check_indices(sc: Scenario, n: int) -> None:
    """Every index the compiled kernel will use is in range (a bad one would write outside
    its arrays): joint trajectory count, fault channels (joints 0..n-1, axes 0..2)."""
    if sc.trajectory.mode == "joint" and len(sc.trajectory.joint) != n:
        raise ScenarioError(f"trajectory.joint: {len(sc.trajectory.joint)} entries for an arm "
                            f"with {n} active joints")
    for k, f in enumerate(sc.faults):
        if f.sensor in ("encoder", "pressure") and f.channel is not None \
                and not 0 <= f.channel < n:
            raise ScenarioError(f"faults.{k}.channel: joint {f.channel} does not exist "
                                f"(the arm has {n} active joints: 0..{n - 1})")
        if f.sensor == "force" and not 0 <= f.channel < 3:
            raise ScenarioError(f"faults.{k}.channel: axis {f.channel} does not exist "
                                "(force axes 0, 1, 2)")


GAIN_LIMIT = 1e9  # no gain of a physical loop comes near; above it float arithmetic is lost
ENCODER_FAULT_LIMIT_DEG = 360.0  # one revolution (deg, or deg/s for a drift)
FORCE_FAULT_LIMIT_N = 1e5
PRESSURE_FAULT_LIMIT_PA = 1e8  # 1000 bar, several times any supply pressure


def _check_limits(sc: Scenario) -> None:
    """Values that pass the schema but are far outside any physical range are refused."""
    for section in ("controller", "observer", "impedance", "jump_hold", "ekf"):
        model = getattr(sc, section)
        for fname, info in type(model).model_fields.items():
            v = getattr(model, fname)
            if isinstance(v, list):  # a per-joint gain
                v = max((abs(x) for x in v if isinstance(x, float)), default=0.0)
            if isinstance(v, float) and abs(v) > GAIN_LIMIT:
                raise ScenarioError(f"{section}.{info.alias or fname}: {v:g} is above "
                                    f"{GAIN_LIMIT:g}, outside any physical range")
    for k, f in enumerate(sc.faults):
        lim, unit = {"encoder": (ENCODER_FAULT_LIMIT_DEG, "deg"),
                     "force": (FORCE_FAULT_LIMIT_N, "N"),
                     "pressure": (PRESSURE_FAULT_LIMIT_PA, "Pa")}[f.sensor]
        if abs(f.magnitude) > lim:
            raise ScenarioError(f"faults.{k}.magnitude: |{f.magnitude:g}| {unit}"
                                f"{'/s' if f.kind == 'drift' else ''} is above {lim:g}, "
                                "not a sensor fault this model can represent")
    t = sc.time
    n_steps = int(round(t.t_end / t.dt))
    if t.save_every > n_steps:
        raise ScenarioError(f"time.save_every: {t.save_every} is more than the run's "
                            f"{n_steps} steps (t_end / dt): only the initial sample would be saved")


def scenario_warnings(sc: Scenario) -> list[str]:
    """Things that are valid but probably not what was meant, one sentence each, starting
    with the field path. The CLI prints them and records them in metrics.json."""
    out = []
    t_end = sc.time.t_end
    for k, f in enumerate(sc.faults):
        if f.onset_s >= t_end:
            out.append(f"faults.{k}.onset_s: the fault starts at {f.onset_s:g} s, at or after "
                       f"t_end = {t_end:g} s: it never acts")
        if f.sensor == "force" and sc.trajectory.mode == "joint":
            out.append(f"faults.{k}.sensor: a force-sensor fault in joint mode has no effect "
                       "(the force loop runs in task mode only)")
    if sc.environment.enabled and sc.trajectory.mode == "joint":
        out.append("environment.enabled: a wall in joint mode; the joint controller ignores "
                   "contact forces (use trajectory.mode = 'task' for impedance control)")
    n_save = int(round(t_end / sc.time.dt)) // sc.time.save_every + 1
    if n_save < 10:
        out.append(f"time.save_every: only {n_save} samples are saved")
    return out

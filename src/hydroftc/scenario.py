"""Scenario files (TOML): schema, loading and validation. Bundled: ``case1``, ``case2``, ...

Units are in the field names (``_s``, ``_deg``, ``_m``, ``_N``) or stated here: encoder
fault magnitudes are in degrees (deg/s for drift rates), force faults in N (N/s). Every
error names the field path (``faults.0.onset_s: ...``). `load_scenario` parses and checks
the schema; `check` adds the checks that need the arm (joint indices, reach, joint range).
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

__all__ = ["Scenario", "ScenarioError", "check", "is_oracle", "list_scenarios",
           "load_scenario", "resolved_model_state"]

Pos = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNeg = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]


class ScenarioError(ValueError):
    """Invalid scenario; the message starts with the offending field path."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class TimeSettings(_Model):
    t_end: Pos = 30.0
    dt: Pos = 1e-5
    ctrl_every: Annotated[int, Field(ge=1)] = 1
    save_every: Annotated[int, Field(ge=1)] = 100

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

    mass_scale: Pos = 1.0
    leakage_scale: Pos = 1.0
    bulk_modulus_scale: Pos = 1.0
    wall_stiffness_scale: Pos = 1.0
    wall_offset_m: Finite = 0.0


class JointTrajectory(_Model):
    kind: Literal["sinusoid", "constant", "quintic", "cubic"] = "sinusoid"
    offset_deg: Finite = 0.0  # sinusoid offset / constant value / start of a move
    amplitude_deg: Finite = 0.0
    frequency_hz: NonNeg = 0.0
    phase_deg: Finite = 0.0
    end_deg: Finite = 0.0  # quintic / cubic target
    start_s: NonNeg = 0.0
    duration_s: Pos = 1.0


class TaskTrajectory(_Model):
    kind: Literal["cubic", "quintic", "constant"] = "cubic"
    start_m: tuple[Finite, Finite, Finite]
    end_m: tuple[Finite, Finite, Finite] | None = None
    duration_s: Pos = 10.0


class ForceSchedule(_Model):
    axis: Literal["x", "y", "z"] = "z"
    times_s: list[NonNeg] = [0.0]
    values_N: list[Finite] = [0.0]

    @model_validator(mode="after")
    def _shape(self):
        if len(self.times_s) != len(self.values_N) or not self.times_s:
            raise ValueError("times_s and values_N need the same, non-zero length")
        if any(b <= a for a, b in zip(self.times_s, self.times_s[1:], strict=False)):
            raise ValueError("times_s must increase")
        return self


class Trajectory(_Model):
    mode: Literal["joint", "task"] = "joint"
    joint: list[JointTrajectory] = []
    task: TaskTrajectory | None = None
    force: ForceSchedule = ForceSchedule()

    @model_validator(mode="after")
    def _mode(self):
        if self.mode == "joint" and not self.joint:
            raise ValueError("mode 'joint' needs one [[trajectory.joint]] entry per joint")
        if self.mode == "task" and self.task is None:
            raise ValueError("mode 'task' needs [trajectory.task]")
        return self


class Environment(_Model):
    enabled: bool = False
    normal: tuple[Finite, Finite, Finite] = (0.0, 0.0, 1.0)
    offset_m: Finite = 0.0
    stiffness_N_per_m: NonNeg = 0.0
    damping_N_s_per_m: NonNeg = 0.0
    friction: NonNeg = 0.0

    @model_validator(mode="after")
    def _normal(self):
        if np.linalg.norm(self.normal) == 0:
            raise ValueError("normal must be non-zero")
        if self.enabled and self.stiffness_N_per_m <= 0:
            raise ValueError("stiffness_N_per_m must be > 0 when the wall is enabled")
        return self


class Fault(_Model):
    """One sensor fault. ``channel``: the joint index (0 = first active joint) for encoder
    and pressure faults, the axis 0..2 for the force sensor; pressure faults also name the
    ``chamber`` (1: head side A1, 2: rod side A2). Magnitudes: deg (encoder), N (force),
    Pa (pressure); drift rates per second. ``stuck``: the reading freezes at its value at
    the onset (no magnitude); ``gain``: reading = true * (1 + magnitude), magnitude
    dimensionless; ``noise``: extra white noise of standard deviation ``magnitude`` from
    the onset. These three take gate ``always`` and no ``ramp_time_s``."""

    sensor: Literal["encoder", "force", "pressure"]
    channel: Annotated[int, Field(ge=0)]
    chamber: Literal[1, 2] | None = None
    kind: Literal["step", "ramp", "sinusoid", "drift", "intermittent", "stuck", "gain",
                  "noise"] = "step"
    onset_s: NonNeg = 0.0
    magnitude: Finite = 0.0  # deg (encoder), N (force) or Pa (pressure); drift: per s
    duration_s: NonNeg = 0.0  # ramp: time to reach the magnitude
    frequency_hz: NonNeg = 0.0  # sinusoid
    period_s: NonNeg = 0.0  # intermittent
    duty: Annotated[float, Field(gt=0, le=1)] = 0.5
    gate: Literal["always", "force_desired", "contact"] = "always"
    ramp_time_s: NonNeg = 0.0  # rate limit: time to reach |magnitude|
    end_s: Annotated[float, Field(gt=0)] = float("inf")

    @model_validator(mode="after")
    def _params(self):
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

    encoder_deg: NonNeg = 0.0  # standard deviation
    force_N: NonNeg = 0.0
    pressure_Pa: NonNeg = 0.0
    seed: Annotated[int, Field(ge=0, lt=2**31)] = 1


class EstimatorAssumptions(_Model):
    """The sensor noise the estimators are tuned for, which need not be the noise the
    simulation injects (``[noise]``): the jump-hold gate ``max(k_sigma sd, r_min)`` and the
    EKF's ``R`` use ``encoder_noise_deg``; the force-fault flag threshold is
    ``max(force_threshold_N, k_sigma force_noise_N)``. Defaults are datasheet-like: an
    8192-count/rev encoder (quantisation step 0.044 deg, sd 0.044/sqrt(12) = 0.0127 deg)
    and a 6-axis force/torque sensor with 0.05 N noise."""

    encoder_noise_deg: NonNeg = 0.0127
    force_noise_N: NonNeg = 0.05


class Observer(_Model):
    sigma1: Pos = 0.1
    alpha1: Pos = 2.0
    alpha2: Pos = 2.0
    eta_f1: Pos = 4.0
    eta_f2: Pos = 200.0
    eta_f3: NonNeg = 0.0  # 0: (13) without the sign term of (38)
    # state at which the paper ESO's model terms are evaluated; "true" (what (13) writes)
    # reads the plant's true x1, x2, only possible in simulation: an oracle (is_oracle)
    model_state: Literal["true", "measured", "estimated"] = "measured"
    alpha3: Pos = 1.0
    sigma2: Pos = 0.01
    levant_lipschitz: Pos = 20.0
    levant_order: Annotated[int, Field(ge=1, le=5)] = 2


class JumpHold(_Model):
    omega: Pos = 60.0
    k_sigma: Pos = 6.0
    r_min_deg: Pos = 0.3
    n_confirm: Annotated[int, Field(ge=1)] = 20
    force_threshold_N: Pos = 1.0


class Ekf(_Model):
    """The project's gravity-referenced EKF (estimation/ekf.py)."""

    sigma_a: Pos = 0.5  # rad/s^2/sqrt(Hz), model (acceleration) uncertainty
    sigma_f: Pos = 0.1  # rad/sqrt(s), fault random walk
    jacobian_every: Annotated[int, Field(ge=1)] = 10
    fault_prior_deg: Pos = 20.0


class Controller(_Model):
    lam: Pos = Field(1000.0, alias="lambda")
    k1: Pos = 120.0
    eta1: Pos = 0.5
    delta: Pos = 1e-4
    k2: Pos = 120.0
    eta2: Pos = 0.5
    gamma_delta: Pos = 1.0
    x3d_dot: Literal["difference", "none"] = "difference"
    x3d_filter_tau_s: NonNeg = 0.0
    model_config = ConfigDict(extra="forbid", frozen=True, populate_by_name=True)


class Impedance(_Model):
    D: Pos = 10.0
    B: NonNeg = 100.0
    K: NonNeg = 500.0
    KP: NonNeg = 4.0
    KI: NonNeg = 60.0
    eta_f: NonNeg = 0.5  # the paper's case-2 eta_f: in no equation, recorded and unused


class Variant(_Model):
    label: str = ""
    estimator: Literal["paper_eso", "jump_hold", "gravity_ekf", "passthrough"] = "paper_eso"
    feedback: Literal["measured", "estimated"] = "measured"
    model_state: Literal["true", "measured", "estimated"] | None = None  # None: observer's


def resolved_model_state(variant: Variant, observer: Observer) -> str:
    """The ESO model state a variant runs with: its own, else the observer's."""
    return variant.model_state or observer.model_state


def is_oracle(variant: Variant, observer: Observer) -> bool:
    """Does the variant read a plant-true quantity (possible only in simulation)?

    The one rule, used by the runner (Dataset attribute ``variant_oracle``), and through it
    by the metrics, the summary table and the figure titles. True exactly when the
    estimator is ``paper_eso`` and the ESO's model terms are evaluated at the true state
    (``model_state`` ``"true"``, the variant's or else the observer's): that ESO's
    estimates (state, encoder fault and, through its angle estimate, the force fault)
    then carry the plant's true x1, x2, whether they feed the loop (``feedback =
    "estimated"``) or are only reported and flagged (``"measured"``). With ``jump_hold``,
    ``gravity_ekf`` or ``passthrough`` the ESO's encoder part is not evaluated (its
    acceleration input is held at zero) and its force part uses the selected estimator's
    angle estimate (the held ESO's own with ``passthrough``), so ``model_state`` reads
    nothing true and such a variant is not an oracle.
    """
    return variant.estimator == "paper_eso" and resolved_model_state(variant, observer) == "true"


class Scenario(_Model):
    name: str
    description: str = ""
    arm: Literal["paper-3dof"] = "paper-3dof"
    time: TimeSettings = TimeSettings()
    model_mismatch: ModelMismatch = ModelMismatch()
    trajectory: Trajectory
    environment: Environment = Environment()
    faults: list[Fault] = []
    noise: Noise = Noise()
    estimator_assumptions: EstimatorAssumptions = EstimatorAssumptions()
    observer: Observer = Observer()
    jump_hold: JumpHold = JumpHold()
    ekf: Ekf = Ekf()
    controller: Controller = Controller()
    impedance: Impedance = Impedance()
    variants: dict[str, Variant] = {"no_ftc": Variant()}

    @model_validator(mode="after")
    def _variants(self):
        if not self.variants:
            raise ValueError("variants: at least one variant is needed")
        return self

    def replace(self, **changes) -> Scenario:
        """A copy with top-level or dotted fields changed, validated again."""
        data = self.model_dump(by_alias=True)
        for key, value in changes.items():
            node = data
            parts = key.split(".")
            for p in parts[:-1]:
                node = node[int(p)] if isinstance(node, list) else node[p]
            node[parts[-1]] = value
        return parse_scenario(data)


def _format(err: ValidationError) -> str:
    e = err.errors()[0]
    loc = ".".join(str(p) for p in e["loc"]) or "scenario"
    msg = e["msg"].removeprefix("Value error, ")
    return f"{loc}: {msg}"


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


def load_scenario(path_or_name: str | Path) -> Scenario:
    """Load a bundled scenario by name or a TOML file, then `check` it."""
    bundled = _bundled()
    path = bundled.get(str(path_or_name), Path(path_or_name))
    if not path.exists():
        raise ScenarioError(f"scenario: no bundled scenario or file named {str(path_or_name)!r}"
                            f" (bundled: {', '.join(sorted(bundled))})")
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as err:
        raise ScenarioError(f"scenario: not valid TOML ({err})") from None
    scenario = parse_scenario(data)
    check(scenario)
    return scenario


def check(sc: Scenario) -> None:
    """Checks that need the arm: joint counts and indices, joint range, reach."""
    from .model.library import get_model

    model = get_model(sc.arm)
    n = model.arm.n
    if sc.trajectory.mode == "joint" and len(sc.trajectory.joint) != n:
        raise ScenarioError(f"trajectory.joint: {len(sc.trajectory.joint)} entries for an arm "
                            f"with {n} active joints")
    for k, f in enumerate(sc.faults):
        if f.sensor in ("encoder", "pressure") and f.channel >= n:
            raise ScenarioError(f"faults.{k}.channel: joint {f.channel} does not exist "
                                f"(the arm has {n} active joints: 0..{n - 1})")
    if sc.trajectory.mode == "joint":
        from .simulate.runner import reference_channels

        table = reference_channels(sc, n)
        from .control.trajectories import evaluate

        ts = np.linspace(0.0, sc.time.t_end, 2001)
        for j, ch in enumerate(table):
            q = evaluate(ch, ts)[:, 0]
            spec = model.actuators[j]
            if np.min(q) <= spec.q_min or np.max(q) >= spec.q_max:
                raise ScenarioError(
                    f"trajectory.joint.{j}: leaves the joint range "
                    f"[{np.rad2deg(spec.q_min):.1f}, {np.rad2deg(spec.q_max):.1f}] deg")
    else:
        from .control.trajectories import evaluate
        from .simulate.runner import reference_channels

        chans = reference_channels(sc, n)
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
                f"{reach:.3f} m of arm {sc.arm!r}")

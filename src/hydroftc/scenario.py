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
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

__all__ = ["Scenario", "ScenarioError", "check", "check_indices", "is_oracle",
           "list_scenarios", "load_scenario", "parse_scenario", "resolved_model_state",
           "scenario_warnings"]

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


class ScenarioError(ValueError):
    """Invalid scenario; the message starts with the offending field path."""


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class TimeSettings(_Model):
    t_end: Pos = 30.0
    dt: Pos = 1e-5
    ctrl_every: Count = 1
    save_every: Count = 100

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
    enabled: Flag = False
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
    Pa (pressure); drift rates per second."""

    sensor: Literal["encoder", "force", "pressure"]
    channel: Annotated[int, Field(ge=0, strict=True)]
    chamber: Literal[1, 2] | None = None
    kind: Literal["step", "ramp", "sinusoid", "drift", "intermittent"] = "step"
    onset_s: NonNeg = 0.0
    magnitude: Finite = 0.0  # deg (encoder), N (force) or Pa (pressure); drift: per s
    duration_s: NonNeg = 0.0  # ramp: time to reach the magnitude
    frequency_hz: NonNeg = 0.0  # sinusoid
    period_s: NonNeg = 0.0  # intermittent
    duty: Annotated[float, Field(gt=0, le=1, strict=True)] = 0.5
    gate: Literal["always", "force_desired", "contact"] = "always"
    ramp_time_s: NonNeg = 0.0  # rate limit: time to reach |magnitude|
    end_s: Annotated[float, Field(gt=0, strict=True)] = float("inf")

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
        if self.end_s <= self.onset_s:
            raise ValueError("end_s must be after onset_s")
        return self


class Noise(_Model):
    """The noise the simulated sensors produce (white, Gaussian, one sample per control
    step, an independent stream per sensor channel spawned from ``seed``)."""

    encoder_deg: NonNeg = 0.0  # standard deviation
    force_N: NonNeg = 0.0
    pressure_Pa: NonNeg = 0.0
    seed: Annotated[int, Field(ge=0, lt=2**31, strict=True)] = 1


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
    levant_order: Annotated[int, Field(ge=1, le=5, strict=True)] = 2


class JumpHold(_Model):
    omega: Pos = 60.0
    k_sigma: Pos = 6.0
    r_min_deg: Pos = 0.3
    n_confirm: Count = 20
    force_threshold_N: Pos = 1.0


class Ekf(_Model):
    """The project's gravity-referenced EKF (estimation/ekf.py)."""

    sigma_a: Pos = 0.5  # rad/s^2/sqrt(Hz), model (acceleration) uncertainty
    sigma_f: Pos = 0.1  # rad/sqrt(s), fault random walk
    jacobian_every: Count = 10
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
    label: Text = ""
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
    name: Name
    description: Text = ""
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


def _format(err: ValidationError) -> str:
    e = err.errors()[0]
    # a key that is not a plain name (blank, dotted, odd characters) is shown quoted
    loc = ".".join(str(p) if re.fullmatch(r"[\w\-]+", str(p)) else repr(str(p))
                   for p in e["loc"]) or "scenario"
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
    scenario = parse_scenario(data)
    check(scenario)
    return scenario


def check(sc: Scenario) -> None:
    """Checks that need the arm: joint counts and indices, joint range, reach."""
    from .model.library import get_model

    model = get_model(sc.arm)
    n = model.arm.n
    check_indices(sc, n)
    _check_limits(sc)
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


def check_indices(sc: Scenario, n: int) -> None:
    """Every index the compiled kernel will use is in range (a bad one would write outside
    its arrays): joint trajectory count, fault channels (joints 0..n-1, axes 0..2)."""
    if sc.trajectory.mode == "joint" and len(sc.trajectory.joint) != n:
        raise ScenarioError(f"trajectory.joint: {len(sc.trajectory.joint)} entries for an arm "
                            f"with {n} active joints")
    for k, f in enumerate(sc.faults):
        if f.sensor in ("encoder", "pressure") and not 0 <= f.channel < n:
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

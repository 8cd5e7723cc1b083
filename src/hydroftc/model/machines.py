"""Machines as data: TOML/dict or URDF -> `RobotModel`, and the bundled machines.

    get_model("excavator-3dof")                    # a bundled machine
    get_model(ArmSpec.model_validate(table))       # an [arm] table of a scenario
    get_model(spec, mass_scale=1.2)                # the plant of a model-mismatch study

A machine description (`ArmSpec`) is a standard-DH chain (``[[links]]``, angles in deg),
the shared hydraulic constants (``[hydraulics]``) and one actuator per active joint
(``[[actuators]]``, rotary or cylinder, each may override any hydraulic constant). A
`UrdfArmSpec` takes the chain from a URDF file (`hydroftc.model.urdf`) and the actuators
from the table. Joint names: ``links[i].name`` or ``"joint<i+1>"`` (the paper's numbering:
its arm's first active joint is ``"joint2"``), URDF joint names for URDF machines; index 0
is always the first ACTIVE joint.

Defaults an actuator may leave out: ``q_center_deg`` (rotary) the middle of the joint
range; ``retracted_length_m`` (cylinder) the shortest pivot distance over the range (at
``q_min`` when the moment arm is positive), so ``x_a >= 0`` over the range; ``stroke_m``
(cylinder) the length change over the range. A cylinder whose length over the joint range
leaves ``[retracted_length_m, retracted_length_m + stroke_m]`` is refused, naming the joint
limit (``actuators.<k>.q_min_deg`` or ``q_max_deg``) that lies outside the stroke; dead volumes the swept volume to the end of the range plus
``hydraulics.line_volume_m3`` (the paper arm's rule: ``A_r * 1.745 rad + 20 cm^3``).

Bundled machines
================

``paper-3dof``: the paper's arm, `hydroftc.model.library` (Tables 1-2 and the values the
paper omits; joint 1 locked).

``excavator-3dof``: a 1.5-2 t class mini excavator's digging arm, boom-arm-bucket driven by
three cylinders, swing locked at 0 (like the paper's joint 1), in the base X-Z plane. The
values are representative of the class (no single machine's data sheet), chosen as below;
`docs/machines.md` has the same table.

=========================  =======================  ============================================
Parameter                  Value                    Source / reason
=========================  =======================  ============================================
swing (link 1)             a 0.1 m, d 0.35 m        boom foot 0.1 m ahead of the swing axis,
                           alpha 90 deg, locked 0   0.35 m above the base frame (upper frame)
boom (link 2)              1.75 m, 95 kg            boom length and mass of 1.5-2 t machines
arm / stick (link 3)       0.95 m, 45 kg            stick length/mass of the class
bucket (link 4)            0.45 m, 35 kg            tip radius of a ~0.04 m^3 bucket, empty
COMs                       mid-link (bucket 0.6 L)  uniform beams; bucket mass near the tip
inertias                   box beams (see table)    I = m (L^2 + h^2)/12, h = 0.2/0.15/0.3 m
joint ranges               boom -30..60 deg,        typical reach/dig-depth envelope, narrowed
                           arm -150..-40 deg,       so that each cylinder's moment arm stays
                           bucket -120..0 deg       > 25 % of its maximum (no toggle point)
cylinders (bore/rod)       70/40, 60/35, 55/30 mm   boom/arm/bucket cylinders of the class
pivots r1, r2              0.35/0.60, 0.30/0.35,    strokes 0.45, 0.40, 0.25 m over the ranges
                           0.25/0.15 m              (bucket linkage replaced by a direct lever)
strokes (stroke_m)         0.46, 0.41, 0.25 m       the ranges use 0.452, 0.401, 0.246 m from
                                                    full retraction at q_min (checked)
phi                        75, 190, 150 deg         q + phi in [45, 135], [40, 150], [30, 150]
supply pressure P_s        210 bar                  main relief of the class: 200-240 bar
tank pressure P_t          2 bar                    return line back-pressure
relief p_max               250 bar                  port reliefs above the main relief
oil                        850 kg/m^3, 1.0 GPa      ISO VG 46; effective beta with hoses
valve                      K_v 1e-3 m/V, u 1 V,     proportional valve: 1 mm spool stroke and
                           omega 8 mm, C_d 0.62     ~27 L/min at 35 bar per land (pump ~36 L/min)
leakage                    5e-13 m^3/(s Pa)         ~0.06 L/min at 20 bar across the piston seal
line volume                2e-4 m^3 per chamber     ~1.5 m of 1/2 inch hose
gravity                    9.81 m/s^2, -Z           standard
=========================  =======================  ============================================

Assumptions (rtb style): rigid links, the bucket linkage is a direct cylinder lever, valve
dynamics neglected (as the paper), no joint friction, no payload.

``puma560-hydraulic``: the PUMA 560's kinematics and link inertial parameters (standard
DH, Corke, "A robotics toolbox for MATLAB", 1996, after Armstrong et al. 1986 and
Corke & Armstrong-Helouvry 1994: robotics-toolbox ``Puma560``), driven by rotary hydraulic
actuators of the paper's kind (Table 2 fluid and valve), a 6-DOF test of the n-DOF code.

=========================  =======================  ============================================
Parameter                  Value                    Source / reason
=========================  =======================  ============================================
DH a                       0, 0.4318, 0.0203, 0,    rtb Puma560 (standard DH)
                           0, 0 m
DH d                       0, 0, 0.15005, 0.4318,   rtb Puma560
                           0, 0 m
DH alpha                   90, 0, -90, 90, -90, 0   rtb Puma560
masses                     (1), 17.4, 4.8, 0.82,    rtb Puma560; link 1's mass is not given
                           0.34, 0.09 kg            there and has no effect (COM on joint 1's
                                                    axis): 1 kg
COMs, inertias             rtb Puma560 values       Armstrong 1986 / Corke 1994, except two
                                                    that are not rigid bodies (triangle
                                                    inequality): link 1 [0, 0.35, 0] ->
                                                    [0.175, 0.35, 0.175] (only Iyy, about
                                                    joint 1's axis, acts), link 3 Izz
                                                    0.0125 -> 0.020 kg m^2
rotary A_r                 2e-4, 2e-4, 1e-4, 2e-5,  torque at 100 bar: 2000/2000/1000/200/200/
                           2e-5, 2e-5 m^3/rad       200 N m, above the gravity and inertial
                                                    loads of the arm (~40 N m at joint 2)
joint ranges               200 deg each: joint 2    inside the rotary actuators' swept volume
                           -10..190, joint 3        (+-100 deg about the centre), centred on
                           -190..10, others +-100   the ready pose qr = (0, 90, -90, 0, 0, 0)
wrist rotor inertia        2e-3 kg m^2 (links 4-6)  ours: a vane rotor of a ~200 N m rotary
                                                    actuator, a disc about the joint axis
                                                    (rtb's wrist has 4e-5 kg m^2 about joint
                                                    6: the oil spring would ring at ~3 kHz)
fluid, valve               paper Table 2            as the paper's rotary actuators
=========================  =======================  ============================================
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from .arm import SerialArm
from .hydraulics import ActuatorSpec
from .library import RobotModel, paper_3dof

__all__ = ["ActuatorModel", "ArmSpec", "HydraulicsSpec", "LinkSpec", "UrdfArmSpec",
           "bundled_spec", "build_model", "get_model", "list_models", "load_machine_file",
           "scaled"]

Pos = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNeg = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = tuple[Finite, Finite, Finite]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class LinkSpec(_Model):
    """One link of a standard-DH chain (``A_i = Rz(theta) Tz(d) Tx(a) Rx(alpha)``,
    ``theta = q + theta_offset``), with its inertial parameters in link frame i."""

    name: str | None = Field(None, description="joint name (default 'joint<i+1>')")
    a_m: Finite = Field(0.0, description="DH a, m")
    alpha_deg: Finite = Field(0.0, description="DH alpha, deg")
    d_m: Finite = Field(0.0, description="DH d, m")
    theta_offset_deg: Finite = Field(0.0, description="DH theta offset, deg")
    mass_kg: Pos = Field(description="link mass, kg")
    com_m: Vec3 = Field((0.0, 0.0, 0.0), description="centre of mass in link frame i, m")
    inertia_kg_m2: tuple[Finite, Finite, Finite, Finite, Finite, Finite] = Field(
        (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        description="[Ixx, Iyy, Izz, Ixy, Ixz, Iyz] about the COM in link frame i, kg m^2")
    damping_N_m_s_per_rad: NonNeg = Field(0.0, description="viscous joint friction, N m s/rad")
    locked_deg: Finite | None = Field(None, description="lock the joint at this angle, deg "
                                      "(no DOF; the paper locks joint 1 at 0)")

    @field_validator("inertia_kg_m2")
    @classmethod
    def _inertia(cls, v):
        ev = np.linalg.eigvalsh(_inertia(v))
        tol = 1e-12 * max(1.0, float(np.max(np.abs(ev))))
        if ev[0] < -tol:
            raise ValueError(f"principal moments {np.round(ev, 6).tolist()}: a negative one, "
                             "the tensor must be positive semidefinite")
        if ev[0] + ev[1] < ev[2] - tol:
            raise ValueError(f"principal moments {np.round(ev, 6).tolist()} violate the "
                             "triangle inequality (not a rigid body)")
        return v


class HydraulicsSpec(_Model):
    """Hydraulic constants shared by a machine's actuators, eqs. (6)-(7) (defaults: the
    paper's Table 2 and its omitted values, `hydroftc.model.library`)."""

    supply_pressure_Pa: Pos = Field(100e5, description="P_s, Pa, (7)")
    tank_pressure_Pa: NonNeg = Field(1e5, description="P_t, Pa, (7)")
    valve_gain_m_per_V: Pos = Field(1.2e-3, description="K_v: spool x_v = K_v u, m/V")
    discharge_coeff: Pos = Field(0.62, description="C_d, (7)")
    area_gradient_m: Pos = Field(0.024, description="orifice area gradient omega, m, (7)")
    oil_density_kg_per_m3: Pos = Field(800.0, description="rho, kg/m^3, (7)")
    bulk_modulus_Pa: Pos = Field(1.25e9, description="beta, Pa, (6)")
    leakage_m3_per_s_Pa: NonNeg = Field(2e-12, description="C_leak, m^3/(s Pa), (6)")
    u_max_V: Pos = Field(1.0, description="valve input limit, V")
    dp_laminar_Pa: Pos = Field(1e3, description="orifice law linear below this drop, Pa")
    p_min_Pa: NonNeg = Field(0.0, description="cavitation floor, Pa (absolute)")
    p_max_Pa: Pos | None = Field(None, description="port relief, Pa (default 1.5 P_s)")
    line_volume_m3: Pos = Field(2e-5, description="volume between valve and chamber added to "
                                "a default dead volume, m^3")


_HYD = tuple(HydraulicsSpec.model_fields)
_OVERRIDE = "overrides the machine's [hydraulics] value for this actuator (same unit)"


class ActuatorModel(_Model):
    """The actuator of one active joint, eq. (5): rotary (``x_a = q - q_center``) or a
    cylinder between pivots at ``r1`` (previous link) and ``r2`` (driven link),
    ``L = sqrt(r1^2 + r2^2 - 2 r1 r2 cos(q + phi))``. Any hydraulic constant of
    `HydraulicsSpec` may be given here to override the machine's."""

    kind: Literal["rotary", "cylinder"] = Field(
        description="rotary (x_a = q - q_center) or cylinder between two pivots, (5)-(6)")
    area_1: Pos = Field(description="A1: m^3/rad (rotary) or head-side area m^2 (cylinder)")
    area_2: Pos = Field(description="A2: m^3/rad (rotary) or rod-side area m^2 (cylinder)")
    q_min_deg: Finite | None = Field(None, description="joint range, deg (URDF: its limit)")
    q_max_deg: Finite | None = Field(None, description="joint range, deg (URDF: its limit)")
    q_center_deg: Finite | None = Field(None, description="rotary: angle with x_a = 0, deg "
                                        "(default mid-range)")
    r1_m: Pos | None = Field(None, description="cylinder: pivot distance on the previous link, m")
    r2_m: Pos | None = Field(None, description="cylinder: pivot distance on the driven link, m")
    phi_deg: Finite = Field(0.0, description="cylinder: angle between the pivot rays at q = 0, deg")
    retracted_length_m: Pos | None = Field(None, description="cylinder: pivot-to-pivot "
                                           "length fully retracted (x_a = 0), m (default: the "
                                           "shortest length over the joint range)")
    stroke_m: Pos | None = Field(None, description="cylinder: piston stroke, m; the joint "
                                 "range must keep the length inside [retracted_length_m, "
                                 "retracted_length_m + stroke_m] (default: the length change "
                                 "over the range)")
    dead_volume_1_m3: Pos | None = Field(None, description="V10, m^3 (default: swept volume "
                                         "to the range end + line_volume_m3)")
    dead_volume_2_m3: Pos | None = Field(None, description="V20, m^3 (default as V10)")
    supply_pressure_Pa: Pos | None = Field(None, description=_OVERRIDE)
    tank_pressure_Pa: NonNeg | None = Field(None, description=_OVERRIDE)
    valve_gain_m_per_V: Pos | None = Field(None, description=_OVERRIDE)
    discharge_coeff: Pos | None = Field(None, description=_OVERRIDE)
    area_gradient_m: Pos | None = Field(None, description=_OVERRIDE)
    oil_density_kg_per_m3: Pos | None = Field(None, description=_OVERRIDE)
    bulk_modulus_Pa: Pos | None = Field(None, description=_OVERRIDE)
    leakage_m3_per_s_Pa: NonNeg | None = Field(None, description=_OVERRIDE)
    u_max_V: Pos | None = Field(None, description=_OVERRIDE)
    dp_laminar_Pa: Pos | None = Field(None, description=_OVERRIDE)
    p_min_Pa: NonNeg | None = Field(None, description=_OVERRIDE)
    p_max_Pa: Pos | None = Field(None, description=_OVERRIDE)
    line_volume_m3: Pos | None = Field(None, description=_OVERRIDE)

    @model_validator(mode="after")
    def _kind(self):
        if self.kind == "cylinder" and (self.r1_m is None or self.r2_m is None):
            raise ValueError("r1_m and r2_m are needed for a cylinder")
        if self.kind == "rotary" and any(v is not None for v in (
                self.r1_m, self.r2_m, self.retracted_length_m, self.stroke_m)):
            raise ValueError("r1_m, r2_m, retracted_length_m, stroke_m are for cylinders only")
        if (self.q_min_deg is not None and self.q_max_deg is not None
                and not self.q_min_deg < self.q_max_deg):
            raise ValueError("q_min_deg must be below q_max_deg")
        return self


class _MachineBase(_Model):
    name: str = Field("custom", description="machine name (results, messages)")
    description: str = Field("", description="one line")
    gravity_m_per_s2: Vec3 = Field((0.0, 0.0, -9.81), description="gravity, base frame, m/s^2")
    hydraulics: HydraulicsSpec = Field(HydraulicsSpec(),
                                       description="constants shared by the actuators")
    actuators: list[ActuatorModel] = Field(description="one per active joint, in order")


class ArmSpec(_MachineBase):
    """A machine as data: standard-DH ``links`` and one actuator per unlocked link."""

    links: Annotated[list[LinkSpec], Field(min_length=1)] = Field(
        description="the chain from the base, standard DH; locked links have no DOF")

    @model_validator(mode="after")
    def _counts(self):
        active = [i for i, link in enumerate(self.links) if link.locked_deg is None]
        if not active:
            raise ValueError("links: at least one joint must not be locked")
        if len(self.actuators) != len(active):
            raise ValueError(f"actuators: {len(self.actuators)} given for {len(active)} "
                             "active (unlocked) joints")
        names = [link.name or f"joint{i + 1}" for i, link in enumerate(self.links)]
        if len(set(names)) != len(names):
            raise ValueError("links: joint names must be unique")
        for k, i in enumerate(active):
            act = self.actuators[k]
            if act.q_min_deg is None or act.q_max_deg is None:
                raise ValueError(f"actuators.{k}: q_min_deg and q_max_deg are needed "
                                 f"(joint {names[i]!r})")
        return self


class UrdfArmSpec(_MachineBase):
    """A machine whose chain comes from a URDF file; the actuators come from this table."""

    urdf: str = Field(description="URDF file, relative to the scenario (or machine) file")
    base_link: str | None = Field(None, description="default: the tree's root")
    tip_link: str | None = Field(None, description="end effector link (default: the only leaf)")
    locked_deg: dict[str, Finite] = Field({}, description="joint name -> locked angle, deg")


# ---- building ------------------------------------------------------------------------
def _hyd(act: ActuatorModel, hyd: HydraulicsSpec, key: str):
    v = getattr(act, key)
    return getattr(hyd, key) if v is None else v


def _actuator(act: ActuatorModel, hyd: HydraulicsSpec, q_min: float, q_max: float,
              where: str) -> ActuatorSpec:
    """An `ActuatorSpec` (SI) with the documented defaults filled in; range in rad."""
    g = {k: _hyd(act, hyd, k) for k in _HYD}
    kw = dict(kind=act.kind, area_1=act.area_1, area_2=act.area_2,
              leakage=g["leakage_m3_per_s_Pa"], valve_gain=g["valve_gain_m_per_V"],
              discharge_coeff=g["discharge_coeff"], area_gradient=g["area_gradient_m"],
              oil_density=g["oil_density_kg_per_m3"], bulk_modulus=g["bulk_modulus_Pa"],
              supply_pressure=g["supply_pressure_Pa"], tank_pressure=g["tank_pressure_Pa"],
              u_max=g["u_max_V"], q_min=q_min, q_max=q_max, dp_laminar=g["dp_laminar_Pa"],
              p_min=g["p_min_Pa"], p_max=g["p_max_Pa"])
    qs = np.linspace(q_min, q_max, 401)
    if act.kind == "rotary":
        qc = 0.5 * (q_min + q_max) if act.q_center_deg is None else np.deg2rad(act.q_center_deg)
        kw["q_center"] = float(qc)
        xa = qs - qc
    else:
        r1, r2, phi = act.r1_m, act.r2_m, float(np.deg2rad(act.phi_deg))
        lengths = np.sqrt(r1**2 + r2**2 - 2 * r1 * r2 * np.cos(qs + phi))
        arm_ = r1 * r2 * np.sin(qs + phi) / lengths
        if np.any(arm_ * arm_[0] <= 0) or np.min(np.abs(arm_)) < 0.05 * np.max(np.abs(arm_)):
            raise ValueError(f"{where}: the cylinder's moment arm dx_a/dq passes through (or "
                             "near) zero inside the joint range (a toggle point: q + phi "
                             "must stay inside (0, 180) deg or (180, 360) deg)")
        lret = float(np.min(lengths)) if act.retracted_length_m is None \
            else act.retracted_length_m
        stroke = float(np.max(lengths)) - lret if act.stroke_m is None else act.stroke_m
        _check_stroke(lengths, lret, stroke, q_min, q_max, where)
        kw.update(r1=r1, r2=r2, phi=phi, retracted_length=float(lret))
        xa = lengths - lret
    line = g["line_volume_m3"]
    v1 = act.dead_volume_1_m3 if act.dead_volume_1_m3 is not None else \
        act.area_1 * max(0.0, -float(np.min(xa))) + line
    v2 = act.dead_volume_2_m3 if act.dead_volume_2_m3 is not None else \
        act.area_2 * max(0.0, float(np.max(xa))) + line
    spec = ActuatorSpec(dead_volume_1=float(v1), dead_volume_2=float(v2), **kw)
    try:
        spec.row()
    except ValueError as err:
        field, _, msg = str(err).partition(":")
        raise ValueError(f"{where}.{_SPEC_FIELD.get(field, field)}:{msg}") from None
    return spec


# `ActuatorSpec` field -> the field of the machine description it comes from
_SPEC_FIELD = {"dead_volume_1": "dead_volume_1_m3", "dead_volume_2": "dead_volume_2_m3",
               "p_max": "p_max_Pa", "tank_pressure": "tank_pressure_Pa"}


def _check_stroke(lengths: np.ndarray, lret: float, stroke: float, q_min: float,
                  q_max: float, where: str) -> None:
    """The cylinder's length over the joint range (``lengths`` from q_min to q_max,
    monotonic) stays inside its stroke ``[lret, lret + stroke]``; else the joint limit that
    leaves it is named."""
    tol = 1e-9 * max(1.0, lret + stroke)
    ends = {"q_min_deg": (q_min, lengths[0]), "q_max_deg": (q_max, lengths[-1])}
    for field, (q, length) in ends.items():
        if length < lret - tol:
            raise ValueError(
                f"{where}.{field}: {np.rad2deg(q):.2f} deg needs the cylinder at "
                f"{length:.4f} m, shorter than fully retracted ({lret:.4f} m, "
                "retracted_length_m): the joint limit is outside the cylinder's stroke")
        if length > lret + stroke + tol:
            raise ValueError(
                f"{where}.{field}: {np.rad2deg(q):.2f} deg needs the cylinder at "
                f"{length:.4f} m, longer than fully extended ({lret + stroke:.4f} m = "
                f"retracted_length_m {lret:.4f} + stroke_m {stroke:.4f}): the joint limit is "
                "outside the cylinder's stroke")


def _inertia(t) -> np.ndarray:
    ixx, iyy, izz, ixy, ixz, iyz = t
    return np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])


def build_model(spec: ArmSpec | UrdfArmSpec, *, base_dir: Path | None = None) -> RobotModel:
    """The `RobotModel` of a machine description (URDF paths relative to ``base_dir``)."""
    if isinstance(spec, UrdfArmSpec):
        from .urdf import load_urdf_chain

        path = Path(spec.urdf)
        if not path.is_absolute() and base_dir is not None:
            path = base_dir / path
        try:
            chain = load_urdf_chain(path, base_link=spec.base_link, tip_link=spec.tip_link,
                                    gravity=spec.gravity_m_per_s2)
        except ValueError as err:
            raise ValueError(f"urdf: {err}".replace("urdf: urdf: ", "urdf: ")) from None
        names = list(chain.joint_names)
        for jn in spec.locked_deg:
            if jn not in names:
                raise ValueError(f"locked_deg.{jn}: no such joint (joints: {names})")
        arm = chain.arm
        locks = {names.index(j): float(np.deg2rad(v)) for j, v in spec.locked_deg.items()}
        if locks:
            arm = arm.lock(locks)
        active = [i for i in range(len(names)) if i not in locks]
        if len(spec.actuators) != len(active):
            raise ValueError(f"actuators: {len(spec.actuators)} given for {len(active)} "
                             "active joints of the URDF chain")
        acts = []
        for k, i in enumerate(active):
            a = spec.actuators[k]
            lo = np.deg2rad(a.q_min_deg) if a.q_min_deg is not None else chain.lower[i]
            hi = np.deg2rad(a.q_max_deg) if a.q_max_deg is not None else chain.upper[i]
            if not (np.isfinite(lo) and np.isfinite(hi)):
                raise ValueError(f"actuators.{k}.q_min_deg: joint {names[i]!r} has no URDF "
                                 "limit; give q_min_deg and q_max_deg")
            acts.append(_actuator(a, spec.hydraulics, float(lo), float(hi), f"actuators.{k}"))
        return RobotModel(spec.name, arm, tuple(acts), tuple(names[i] for i in active))
    L = spec.links
    arm = SerialArm.from_dh(
        a=[link.a_m for link in L], alpha=np.deg2rad([link.alpha_deg for link in L]),
        d=[link.d_m for link in L], theta_offset=np.deg2rad([link.theta_offset_deg for link in L]),
        mass=[link.mass_kg for link in L], com=[link.com_m for link in L],
        inertia=np.stack([_inertia(link.inertia_kg_m2) for link in L]),
        gravity=spec.gravity_m_per_s2, damping=[link.damping_N_m_s_per_rad for link in L])
    locks = {i: float(np.deg2rad(link.locked_deg)) for i, link in enumerate(L)
             if link.locked_deg is not None}
    if locks:
        arm = arm.lock(locks)
    active = [i for i, link in enumerate(L) if link.locked_deg is None]
    acts = tuple(_actuator(spec.actuators[k], spec.hydraulics,
                           float(np.deg2rad(spec.actuators[k].q_min_deg)),
                           float(np.deg2rad(spec.actuators[k].q_max_deg)), f"actuators.{k}")
                 for k in range(len(active)))
    names = tuple(L[i].name or f"joint{i + 1}" for i in active)
    return RobotModel(spec.name, arm, acts, names)


def scaled(model: RobotModel, *, mass_scale: float = 1.0, leakage_scale: float = 1.0,
           bulk_modulus_scale: float = 1.0) -> RobotModel:
    """The same machine with masses/inertias, leakage and bulk modulus scaled (the plant of
    a model-mismatch study, `hydroftc.scenario.ModelMismatch`)."""
    arm = model.arm.with_masses(mass_scale) if mass_scale != 1.0 else model.arm
    acts = tuple(replace(a, leakage=a.leakage * leakage_scale,
                         bulk_modulus=a.bulk_modulus * bulk_modulus_scale)
                 for a in model.actuators)
    return RobotModel(model.name, arm, acts, model.joint_names)


# ---- bundled machines ----------------------------------------------------------------
def _box(m: float, length: float, h: float) -> list[float]:
    """Inertia of a box beam along x (length, square section h): [Ixx, Iyy, Izz, 0, 0, 0]."""
    return [m * h * h / 6.0, m * (length**2 + h**2) / 12.0, m * (length**2 + h**2) / 12.0,
            0.0, 0.0, 0.0]


def _bore(d: float) -> float:
    return float(np.pi * d * d / 4.0)


EXCAVATOR_3DOF = {
    "name": "excavator-3dof",
    "description": "1.5-2 t mini excavator digging arm: boom, arm, bucket cylinders; swing "
                   "locked",
    "links": [
        {"name": "swing", "a_m": 0.1, "alpha_deg": 90.0, "d_m": 0.35, "mass_kg": 300.0,
         "locked_deg": 0.0},
        {"name": "boom", "a_m": 1.75, "mass_kg": 95.0, "com_m": [-0.875, 0.0, 0.0],
         "inertia_kg_m2": _box(95.0, 1.75, 0.2)},
        {"name": "arm", "a_m": 0.95, "mass_kg": 45.0, "com_m": [-0.475, 0.0, 0.0],
         "inertia_kg_m2": _box(45.0, 0.95, 0.15)},
        {"name": "bucket", "a_m": 0.45, "mass_kg": 35.0, "com_m": [-0.18, 0.0, 0.0],
         "inertia_kg_m2": _box(35.0, 0.45, 0.3)},
    ],
    "hydraulics": {"supply_pressure_Pa": 210e5, "tank_pressure_Pa": 2e5, "p_max_Pa": 250e5,
                   "oil_density_kg_per_m3": 850.0, "bulk_modulus_Pa": 1.0e9,
                   "valve_gain_m_per_V": 1e-3, "area_gradient_m": 0.008,
                   "discharge_coeff": 0.62, "leakage_m3_per_s_Pa": 5e-13, "u_max_V": 1.0,
                   "dp_laminar_Pa": 1e4, "line_volume_m3": 2e-4},
    "actuators": [
        {"kind": "cylinder", "area_1": _bore(0.070), "area_2": _bore(0.070) - _bore(0.040),
         "r1_m": 0.35, "r2_m": 0.60, "phi_deg": 75.0, "q_min_deg": -30.0, "q_max_deg": 60.0,
         "stroke_m": 0.46},
        {"kind": "cylinder", "area_1": _bore(0.060), "area_2": _bore(0.060) - _bore(0.035),
         "r1_m": 0.30, "r2_m": 0.35, "phi_deg": 190.0, "q_min_deg": -150.0,
         "q_max_deg": -40.0, "stroke_m": 0.41},
        {"kind": "cylinder", "area_1": _bore(0.055), "area_2": _bore(0.055) - _bore(0.030),
         "r1_m": 0.25, "r2_m": 0.15, "phi_deg": 150.0, "q_min_deg": -120.0, "q_max_deg": 0.0,
         "stroke_m": 0.25},
    ],
}


WRIST_ROTOR_INERTIA = 2e-3  # kg m^2, vane rotor of a ~200 N m rotary actuator


def _plus_rotor(inertia: list[float], axis: int) -> list[float]:
    """A wrist link's inertia plus its actuator's rotor (a disc about the joint axis,
    ``axis`` = 1 (y) or 2 (z) of the link frame)."""
    disc = [WRIST_ROTOR_INERTIA / 2] * 3
    disc[axis] = WRIST_ROTOR_INERTIA
    return [a + b for a, b in zip(inertia, disc, strict=True)] + [0.0, 0.0, 0.0]


def _puma_rotary(area: float, lo: float, hi: float) -> dict:
    return {"kind": "rotary", "area_1": area, "area_2": area, "q_min_deg": lo, "q_max_deg": hi}


PUMA560_HYDRAULIC = {
    "name": "puma560-hydraulic",
    "description": "PUMA 560 kinematics and inertias (rtb Puma560) with rotary hydraulic "
                   "actuators of the paper's kind",
    "links": [
        {"a_m": 0.0, "alpha_deg": 90.0, "d_m": 0.0, "mass_kg": 1.0,
         "inertia_kg_m2": [0.175, 0.35, 0.175, 0.0, 0.0, 0.0]},
        {"a_m": 0.4318, "alpha_deg": 0.0, "d_m": 0.0, "mass_kg": 17.4,
         "com_m": [-0.3638, 0.006, 0.2275], "inertia_kg_m2": [0.13, 0.524, 0.539, 0, 0, 0]},
        {"a_m": 0.0203, "alpha_deg": -90.0, "d_m": 0.15005, "mass_kg": 4.8,
         "com_m": [-0.0203, -0.0141, 0.070], "inertia_kg_m2": [0.066, 0.086, 0.020, 0, 0, 0]},
        {"a_m": 0.0, "alpha_deg": 90.0, "d_m": 0.4318, "mass_kg": 0.82,
         "com_m": [0.0, 0.019, 0.0], "inertia_kg_m2": _plus_rotor([1.8e-3, 1.3e-3, 1.8e-3], 1)},
        {"a_m": 0.0, "alpha_deg": -90.0, "d_m": 0.0, "mass_kg": 0.34,
         "com_m": [0.0, 0.0, 0.0], "inertia_kg_m2": _plus_rotor([0.3e-3, 0.4e-3, 0.3e-3], 1)},
        {"a_m": 0.0, "alpha_deg": 0.0, "d_m": 0.0, "mass_kg": 0.09,
         "com_m": [0.0, 0.0, 0.032], "inertia_kg_m2": _plus_rotor([0.15e-3, 0.15e-3, 0.04e-3], 2)},
    ],
    "actuators": [
        _puma_rotary(2e-4, -100.0, 100.0),
        _puma_rotary(2e-4, -10.0, 190.0),
        _puma_rotary(1e-4, -190.0, 10.0),
        _puma_rotary(2e-5, -100.0, 100.0),
        _puma_rotary(2e-5, -100.0, 100.0),
        _puma_rotary(2e-5, -100.0, 100.0),
    ],
}

_BUNDLED_SPECS = {"excavator-3dof": EXCAVATOR_3DOF, "puma560-hydraulic": PUMA560_HYDRAULIC}
_MODELS: dict[str, Callable[[], RobotModel]] = {
    "paper-3dof": paper_3dof,
    **{k: (lambda _k=k: build_model(ArmSpec.model_validate(_BUNDLED_SPECS[_k])))
       for k in _BUNDLED_SPECS},
}


def list_models() -> list[str]:
    """Names of the bundled machines."""
    return sorted(_MODELS)


def bundled_spec(name: str) -> dict:
    """The description (dict, `ArmSpec` layout) of a bundled machine other than the paper's."""
    return _BUNDLED_SPECS[name]


def load_machine_file(path: str | Path) -> dict:
    """Read a machine TOML file: the table of an `ArmSpec` or a `UrdfArmSpec` (a relative
    ``urdf`` path is taken relative to the machine file and made absolute)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as err:
        raise ValueError(f"cannot read machine file {str(path)!r} ({err.strerror})") from None
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"machine file {str(path)!r} is not valid TOML ({err})") from None
    if "urdf" in data and not Path(data["urdf"]).is_absolute():
        data["urdf"] = str((path.parent / data["urdf"]).resolve())
    return data


def get_model(name_or_spec: str | ArmSpec | UrdfArmSpec | RobotModel, *,
              mass_scale: float = 1.0, leakage_scale: float = 1.0,
              bulk_modulus_scale: float = 1.0) -> RobotModel:
    """A bundled machine by name, or the model of a machine description, optionally with
    the model-mismatch scales of the plant."""
    if isinstance(name_or_spec, RobotModel):
        model = name_or_spec
    elif isinstance(name_or_spec, ArmSpec | UrdfArmSpec):
        model = build_model(name_or_spec)
    else:
        name = str(name_or_spec)
        if name not in _MODELS:
            raise ValueError(f"arm: unknown machine {name!r}; bundled: {list_models()}")
        model = _MODELS[name]()
    if (mass_scale, leakage_scale, bulk_modulus_scale) == (1.0, 1.0, 1.0):
        return model
    return scaled(model, mass_scale=mass_scale, leakage_scale=leakage_scale,
                  bulk_modulus_scale=bulk_modulus_scale)

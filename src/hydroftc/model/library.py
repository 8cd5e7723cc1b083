"""The paper's arm (Tables 1-2): ``get_model("paper-3dof")``; other machines: `hydroftc.model.machines`.

Paper 3-DOF hydraulic arm, joint 1 locked at 0 (Section V-A), so n = 2 and the arm moves in
the base X-Z plane. Standard DH, shoulder (joint 2 axis) at the base origin.

=====================  ===================  ===================================================
Parameter              Value                Source / reason
=====================  ===================  ===================================================
m1, m2, m3             2, 5.1, 4.7 kg       Table 1 (m1 is the locked base link: no dynamics)
L (link 2, link 3)     0.5, 0.2 m           Table 1 (DH a2, a3)
DH alpha1, d1          pi/2, 0 m            ours: joint 1 vertical, joints 2-3 horizontal
                                            (Fig. 3 missing); shoulder at the origin
COM of link i          (-L_i/2, 0, 0)       ours: uniform rods (Table 1 gives none)
inertia of link i      solid rod r = 3 cm   ours: I_xx = m r^2/2, I_yy = I_zz = m(3r^2+L^2)/12
link 1 geometry        a = 0, r = 5 cm      ours; irrelevant while joint 1 is locked
P_s, P_t               100 bar, 1 bar       Table 2
K_v                    1.2e-3 m/V           Table 2
omega                  0.024 m              Table 2 (printed "m^2"; an area gradient is m)
rho, beta              800 kg/m^3, 1.25 GPa Table 2
A_r (joints 2, 3)      2e-4, 1.2e-4 m^3/rad Table 2
A31, A32 (joint 1)     1.53e-3, 1.04e-3 m^2 Table 2; cylinder of the locked joint, not simulated
C_d                    0.62                 ours: sharp-edged orifice
C_leak                 2e-12 m^3/(s Pa)     ours: ~0.12 L/min at 10 bar, typical vane leakage
joint range            45 deg +- 100 deg    ours: covers case 1 (15..75 deg) and case 2 IK
V10 = V20              A_r * 1.745 + 2e-5   ours: chamber volume at mid-range = swept half
                                            range + 20 cm^3 dead volume, so no chamber
                                            empties inside the joint range
valve input limit      +-1 V                ours: 1.2 mm spool stroke, ~120 L/min at 50 bar
dp_laminar             1 kPa                ours: orifice law linear below 1 kPa
p_min, p_max           0 Pa, 150 bar        ours: cavitation floor, relief at 1.5 P_s
joint friction         0                    paper: none
=====================  ===================  ===================================================

Initial pressures: the runner starts each joint at the chamber pressures that hold the
initial pose against gravity with ``P1 + P2 = P_s + P_t`` (a balanced valve), see
`hydroftc.engine.runner`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .arm import SerialArm
from .hydraulics import ActuatorSpec

__all__ = ["RobotModel", "get_model", "list_models", "paper_3dof"]


@dataclass(frozen=True, eq=False)
class RobotModel:
    """An arm with one actuator per active joint."""

    name: str
    arm: SerialArm
    actuators: tuple[ActuatorSpec, ...]
    joint_names: tuple[str, ...]

    def __post_init__(self):
        if len(self.actuators) != self.arm.n:
            raise ValueError(
                f"actuators: {len(self.actuators)} given for {self.arm.n} active joints")
        if len(self.joint_names) != self.arm.n:
            raise ValueError("joint_names: one name per active joint")


def _rod_inertia(m: float, length: float, radius: float) -> np.ndarray:
    return np.diag([0.5 * m * radius**2, m * (3 * radius**2 + length**2) / 12.0,
                    m * (3 * radius**2 + length**2) / 12.0])


def paper_3dof_arm(gravity=(0.0, 0.0, -9.81)) -> SerialArm:
    """The full 3-DOF chain of the paper (joint 1 not locked)."""
    lengths = np.array([0.0, 0.5, 0.2])
    masses = np.array([2.0, 5.1, 4.7])
    com = np.array([[0.0, 0.0, 0.0], [-0.25, 0.0, 0.0], [-0.1, 0.0, 0.0]])
    inertia = np.stack([
        np.diag([0.5 * 2.0 * 0.05**2, 0.5 * 2.0 * 0.05**2, 0.5 * 2.0 * 0.05**2]),
        _rod_inertia(5.1, 0.5, 0.03),
        _rod_inertia(4.7, 0.2, 0.03),
    ])
    return SerialArm.from_dh(a=lengths, alpha=[np.pi / 2, 0.0, 0.0], d=[0.0, 0.0, 0.0],
                             theta_offset=[0.0, 0.0, 0.0], mass=masses, com=com,
                             inertia=inertia, gravity=gravity)


def paper_rotary(area: float, *, leakage: float = 2e-12, bulk_modulus: float = 1.25e9,
                 u_max: float = 1.0) -> ActuatorSpec:
    half_range = np.deg2rad(100.0)
    v0 = area * half_range + 2e-5
    centre = np.deg2rad(45.0)
    return ActuatorSpec(
        kind="rotary", area_1=area, area_2=area, dead_volume_1=v0, dead_volume_2=v0,
        leakage=leakage, valve_gain=1.2e-3, discharge_coeff=0.62, area_gradient=0.024,
        oil_density=800.0, bulk_modulus=bulk_modulus, supply_pressure=100e5,
        tank_pressure=1e5, u_max=u_max, q_min=centre - half_range, q_max=centre + half_range,
        q_center=centre, p_min=0.0, p_max=150e5, dp_laminar=1e3)


def paper_3dof(*, mass_scale: float = 1.0, leakage_scale: float = 1.0,
               bulk_modulus_scale: float = 1.0) -> RobotModel:
    """The paper's arm with joint 1 locked (n = 2); scales support model-mismatch studies."""
    arm = paper_3dof_arm().lock({0: 0.0})
    if mass_scale != 1.0:
        arm = arm.with_masses(mass_scale)
    acts = tuple(paper_rotary(a, leakage=2e-12 * leakage_scale,
                              bulk_modulus=1.25e9 * bulk_modulus_scale) for a in (2e-4, 1.2e-4))
    return RobotModel("paper-3dof", arm, acts, ("joint2", "joint3"))


def list_models() -> list[str]:
    """The bundled machines (`hydroftc.model.machines.list_models`)."""
    from .machines import list_models as _list

    return _list()


def get_model(name_or_spec, **scales) -> RobotModel:
    """`hydroftc.model.machines.get_model` (kept here for existing imports)."""
    from .machines import get_model as _get

    return _get(name_or_spec, **scales)

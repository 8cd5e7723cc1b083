"""Trajectories (39), (42), (43); impedance control (2)-(3); inverse kinematics; the
backstepping sliding-mode controller (27)-(31)."""

from .fbsmc import FbsmcGains as FbsmcGains
from .ik import planar_2link_ik as planar_2link_ik
from .impedance import ImpedanceGains as ImpedanceGains
from .trajectories import constant as constant
from .trajectories import cubic_point_to_point as cubic_point_to_point
from .trajectories import evaluate as evaluate
from .trajectories import piecewise_constant as piecewise_constant
from .trajectories import quintic_point_to_point as quintic_point_to_point
from .trajectories import ramp as ramp
from .trajectories import sinusoid as sinusoid

__all__ = [
    "FbsmcGains",
    "ImpedanceGains",
    "constant",
    "cubic_point_to_point",
    "evaluate",
    "piecewise_constant",
    "planar_2link_ik",
    "quintic_point_to_point",
    "ramp",
    "sinusoid",
]

"""hydroftc: sensor-fault estimation and fault-tolerant control of n-DOF hydraulic arms.

Reproduces and extends Truong et al., "A Robust Observer for Sensor Faults Estimation on
n-DOF Manipulator in Constrained Framework Environment" (IEEE Access).
"""

from ._version import __version__ as __version__
from .engine.runner import simulate as simulate
from .scenario import Scenario as Scenario
from .scenario import load_scenario as load_scenario
from .sweeps import sweep as sweep

__all__ = ["Scenario", "__version__", "load_scenario", "simulate", "sweep"]

"""hydroftc: sensor-fault estimation and fault-tolerant control of n-DOF hydraulic arms.

Reproduces and extends Truong et al., "A Robust Observer for Sensor Faults Estimation on
n-DOF Manipulator in Constrained Framework Environment" (IEEE Access).
"""

from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _version

try:
    __version__ = _version("hydroftc")
except PackageNotFoundError:  # pragma: no cover (source tree without installation)
    __version__ = "0+unknown"

from .scenario import Scenario as Scenario  # noqa: E402
from .scenario import load_scenario as load_scenario  # noqa: E402
from .simulate.runner import simulate as simulate  # noqa: E402
from .sweep import sweep as sweep  # noqa: E402

__all__ = ["Scenario", "__version__", "load_scenario", "simulate", "sweep"]

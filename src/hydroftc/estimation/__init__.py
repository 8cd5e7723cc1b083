"""Estimators: the paper's robust ESO (13)/(38) and leakage ESO, Levant's differentiator,
and the project's own jump-hold observer and gravity-referenced EKF."""

from .detector import JumpHoldGains as JumpHoldGains
from .ekf import EkfGains as EkfGains
from .eso import EsoGains as EsoGains
from .eso import LeakageGains as LeakageGains
from .levant import levant_differentiate as levant_differentiate

__all__ = ["EkfGains", "EsoGains", "JumpHoldGains", "LeakageGains", "levant_differentiate"]

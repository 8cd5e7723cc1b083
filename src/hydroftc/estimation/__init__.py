"""Estimators: the paper's robust ESO (13)/(38) and leakage ESO, Levant's differentiator,
and the project's own jump-hold observer and gravity-referenced EKF; the estimator
interface through which a user adds one (`register_estimator`, docs/estimators.md)."""

from .._jit import jit_alloc as jit  # plug-in steps may allocate (docs/estimators.md)
from .detector import JumpHoldGains as JumpHoldGains
from .ekf import EkfGains as EkfGains
from .eso import EsoGains as EsoGains
from .eso import LeakageGains as LeakageGains
from .interface import EstimatorContext as EstimatorContext
from .interface import EstimatorInput as EstimatorInput
from .interface import EstimatorOutput as EstimatorOutput
from .interface import EstimatorSpec as EstimatorSpec
from .interface import estimator_names as estimator_names
from .interface import get_estimator as get_estimator
from .interface import register_estimator as register_estimator
from .levant import levant_differentiate as levant_differentiate

__all__ = ["EkfGains", "EsoGains", "EstimatorContext", "EstimatorInput", "EstimatorOutput",
           "EstimatorSpec", "JumpHoldGains", "LeakageGains", "estimator_names",
           "get_estimator", "jit", "levant_differentiate", "register_estimator"]

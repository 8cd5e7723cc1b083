"""Stability of the observers ((16)-(26), (45)-(50)), observability of the faults and the
slow-fault limit set by model error (`limits`)."""

from .limits import Uncertainty as Uncertainty
from .limits import scenario_limit as scenario_limit
from .limits import slow_fault_limit as slow_fault_limit
from .observability import fault_augmented_linearization as fault_augmented_linearization
from .observability import observability as observability
from .observability import observability_matrix as observability_matrix
from .observability import static_stiffness as static_stiffness
from .stability import analyze as analyze
from .stability import eso_bounds as eso_bounds
from .stability import eso_error_matrix as eso_error_matrix
from .stability import format_report as format_report
from .stability import hurwitz_report as hurwitz_report
from .stability import leakage_error_matrix as leakage_error_matrix
from .stability import lyapunov as lyapunov
from .stability import scaled_eso_matrix as scaled_eso_matrix
from .stability import validate_gains as validate_gains

__all__ = [
    "analyze",
    "eso_bounds",
    "eso_error_matrix",
    "fault_augmented_linearization",
    "format_report",
    "hurwitz_report",
    "leakage_error_matrix",
    "lyapunov",
    "observability",
    "observability_matrix",
    "scaled_eso_matrix",
    "scenario_limit",
    "slow_fault_limit",
    "static_stiffness",
    "Uncertainty",
    "validate_gains",
]

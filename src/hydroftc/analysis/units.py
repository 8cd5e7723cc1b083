"""Units of every quantity in the report of `hydroftc.analysis.analyze`, and the JSON form
``hydroftc analyze --json`` prints: angles in deg (as in the text), a ``units`` table."""

from __future__ import annotations

import math
from typing import Any

__all__ = ["UNITS", "with_units"]

UNITS: dict[str, str] = {
    # eigen-analysis (each eigenvalue is [real, imaginary])
    "eigenvalues": "1/s", "eigenvalue": "1/s", "max_real": "1/s", "tol": "1/s",
    "slowest_rate": "1/s", "rate": "1/s", "time_constant": "s",
    "scaled_eigenvalues": "1 (time scaled by the ESO bandwidth)",
    "n_zero": "count", "n_unstable": "count", "rank": "count", "n_states": "count",
    "pose_index": "index",
    # observability (normalised coordinates, analysis/observability.py)
    "min_singular_value": "1 (normalised)", "max_singular_value": "1 (normalised)",
    "relative_min_singular_value": "1", "weak_threshold": "1",
    "unobservable_direction": "1 (unit vector in normalised coordinates)",
    "w0": "rad/s", "force_scale": "N/rad",
    # poses
    "q_deg": "deg", "end_effector": "m", "penetration": "m", "contact_force": "N",
    # settings and gains of (13), (14), (17)
    "K_e": "N/m", "nrm": "1 (wall normal)", "offset": "m", "sigma1": "s", "alpha1": "1",
    "alpha2": "1", "eta_f1": "1", "eta_f2": "s^2 (eta_f2 / sigma1^3 in 1/s)", "alpha3": "1",
    "sigma2": "s", "fault_rate_bound": "[rad/s, N/s]", "hurwitz_rtol": "1",
    # the Lyapunov bounds (49)-(50)
    "radius": "normalised error", "bound": "normalised error",
    # impedance force loop (2)-(3)
    "routh_margin": "1", "roots": "1/s", "characteristic": "polynomial coefficients (s^-k)",
    # slow encoder-fault limit set by model error (analysis/limits.py)
    "limit_deg": "deg", "nominal_bias_deg": "deg", "mass_rel": "1 (relative half-width)",
    "com_m": "m (half-width)", "leakage_scale": "1 (factor on C_leak)",
    "wall_stiffness_rel": "1 (relative half-width)", "wall_offset_m": "m (half-width)",
    "window_s": "s", "n_samples": "count", "limit_noisy_deg": "deg",
    "pressure_noise_Pa": "Pa (standard deviation)", "force_noise_N": "N (standard deviation)",
    "sample_rate_hz": "Hz",
}
NAMED_VECTORS = {"unobservable_direction"}


def _convert(obj: Any, seen: set[str]) -> Any:
    if isinstance(obj, dict):
        out = {}
        for k, v in obj.items():
            if k == "q" and isinstance(v, list) and all(isinstance(x, float | int) for x in v):
                out["q_deg"] = [math.degrees(x) for x in v]
                seen.add("q_deg")
                continue
            if k == "q" and "q_deg" in obj:
                continue  # poses carry both; keep the deg one, as the text does
            if k in NAMED_VECTORS:  # one quantity with named components
                out[k] = v
                seen.add(str(k))
                continue
            out[k] = _convert(v, seen)
            if _numeric(v):
                seen.add(str(k))
        return out
    if isinstance(obj, list):
        return [_convert(x, seen) for x in obj]
    return obj


def _numeric(v: Any) -> bool:
    if isinstance(v, bool):
        return False
    if isinstance(v, int | float):
        return True
    if isinstance(v, list):
        return any(_numeric(x) for x in v)
    return False


def with_units(report: dict) -> dict:
    """The report with angles in deg and a top-level ``units`` table covering every numeric
    key (``"?"`` would mark one this table does not know; tests check there is none)."""
    seen: set[str] = set()
    out = _convert(report, seen)
    out["units"] = {k: UNITS.get(k, "?") for k in sorted(seen)}
    return out

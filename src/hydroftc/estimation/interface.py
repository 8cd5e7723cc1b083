"""The estimator interface: how an estimator (bundled or a user's) plugs into the closed loop.

An estimator is a numba-compiled step function with a fixed signature, its parameters and
state (any numba-typeable values: float64 arrays, or named tuples of them), and a Python
``make`` function that builds both from the scenario. It is registered under a name, which
a variant selects with ``estimator = "NAME"``; the kernel needs no edit.

Step signature (called once per control sample k, every h seconds)::

    @hydroftc.estimation.jit          # module level, importable: the generated kernel imports it
    def step(params, state, inp: EstimatorInput, k: int, h: float,
             out: EstimatorOutput) -> int:   # a hydroftc.engine.status.Status code (0: ok)

* ``inp`` holds what a real controller has: the sensor readings of sample k (encoders,
  their Levant derivative, chamber pressures, actuator states, force sensor), the valve
  input applied over the last period and the nominal model (flat engine arrays, on which
  ``hydroftc.engine.physics`` functions evaluate M, C, G, J, the wall force ...). The plant
  state is not in it (tests check the kernel's source); the oracle fields are filled only
  for variants labelled oracle (the paper's (13) at the true state) and are NaN otherwise.
* ``out``: the estimator writes every field each sample: angle, velocity, encoder-fault,
  force-fault estimates, the estimated reading, the model force at its angle estimate and
  its detection flags.
* ``k == 0``: the first sample; the estimator initialises its state from ``inp`` (the
  kernel does not know its state layout).

Register with `register_estimator` (`EstimatorSpec`); `get_estimator` and
`estimator_names` are what the scenario check and the runner use.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

__all__ = [
    "EstimatorContext",
    "EstimatorInput",
    "EstimatorOutput",
    "EstimatorSpec",
    "estimator_names",
    "get_estimator",
    "register_estimator",
]


class EstimatorInput(NamedTuple):
    """What the estimator may read at control sample k (n joints)."""

    y: np.ndarray  # (n,) encoder readings, rad
    qd_lev: np.ndarray  # (n,) Levant derivative of y (Remark 1), rad/s
    pm: np.ndarray  # (2n,) chamber-pressure readings [P1 (n), P2 (n)], Pa
    x3m: np.ndarray  # (n,) measured actuator states A1 P1 - A2 P2 (nominal areas) (10), N | N m
    fm: np.ndarray  # (3,) force-sensor reading, N
    u: np.ndarray  # (n,) valve input applied over the last control period, V
    v0: np.ndarray  # (n,) reference joint velocity at t = 0 (task mode: 0), rad/s
    p_m: np.ndarray  # nominal-model parameters (hydroftc.engine.layout.pack_params)
    wm: np.ndarray  # nominal-model work (hydroftc.engine.layout.make_work): scratch
    oracle_q: np.ndarray  # (n,) TRUE angles for oracle variants only; NaN otherwise
    oracle_qd: np.ndarray  # (n,) TRUE velocities for oracle variants only; NaN otherwise


class EstimatorOutput(NamedTuple):
    """What the estimator writes at every sample (read by the switch, the detector outputs
    and the saved signals)."""

    q: np.ndarray  # (n,) angle estimate, rad
    qd: np.ndarray  # (n,) velocity estimate, rad/s
    f1: np.ndarray  # (n,) encoder-fault estimate, rad
    y_hat: np.ndarray  # (n,) estimated encoder reading, rad
    f2: np.ndarray  # (3,) force-sensor fault estimate, N
    f_model: np.ndarray  # (3,) model wall force at the angle estimate, N
    flag: np.ndarray  # (n,) encoder-fault flags (0 or 1)
    force_flag: np.ndarray  # (1,) force-sensor fault flag (0 or 1)


@dataclass(frozen=True)
class EstimatorContext:
    """What `EstimatorSpec.make` gets to build parameters and state."""

    scenario: Any  # hydroftc.scenario.Scenario (the resolved scenario)
    model: Any  # hydroftc.model.library.RobotModel: the NOMINAL model
    p_m: np.ndarray  # its packed parameters
    n: int  # joints
    h: float  # control period, s
    sigma_enc: float  # encoder noise the estimators assume (rad, estimator_assumptions)
    sigma_force: float  # force noise the estimators assume, N
    variant: Any = None  # hydroftc.scenario.Variant being built (None: outside a variant)


@dataclass(frozen=True)
class EstimatorSpec:
    """A registered estimator.

    step: the compiled step function (signature in the module docstring), defined at module
    level so that the generated kernel can import it by ``step.__module__`` and its name;
    or the string ``"module:name"`` naming it (resolved when a kernel is built: the
    bundled specs name the steps in `hydroftc.engine.kernel` this way, so that the
    estimation layer does not import the engine).
    make: ``make(ctx: EstimatorContext) -> (params, state)``; the state is a fresh value
    per run (the kernel mutates it).
    oracle: whether it reads the oracle fields (then its variants are labelled oracle).
    model_state: whether it follows the variant's ``model_state`` (``observer.model_state``
    unless the variant sets it; like the paper's ESO): its variants are labelled oracle
    when that is ``"true"``.
    """

    name: str
    step: Callable | str
    make: Callable[[EstimatorContext], tuple]
    description: str = ""
    oracle: bool = False
    model_state: bool = False

    @property
    def in_kernel(self) -> bool:
        """A bundled step defined in `hydroftc.engine.kernel` (a generated kernel has its own
        copy, over its specialised physics); a plug-in's step is imported."""
        return self.import_path[0] == KERNEL_MODULE

    def resolve_step(self) -> Callable:
        """The step function (imported when `step` names it)."""
        if isinstance(self.step, str):
            mod, attr = self.import_path
            fn = getattr(importlib.import_module(mod), attr, None)
            if fn is None:
                raise ValueError(f"estimator {self.name!r}: {mod} has no {attr}")
            return fn
        return self.step

    @property
    def import_path(self) -> tuple[str, str]:
        """(module, attribute) by which a generated kernel imports the step function."""
        if isinstance(self.step, str):
            mod, sep, attr = self.step.partition(":")
            if not (sep and mod and attr.isidentifier()) or mod == "__main__":
                raise ValueError(f"estimator {self.name!r}: step {self.step!r} is not "
                                 "'module:name' of an importable module")
            return mod, attr
        mod = self.step.__module__
        attr = getattr(self.step, "__name__", None) or self.step.py_func.__name__
        if mod == "__main__":
            raise ValueError(f"estimator {self.name!r}: its step function is defined in "
                             "__main__; define it in an importable module")
        if getattr(importlib.import_module(mod), attr, None) is not self.step:
            raise ValueError(f"estimator {self.name!r}: {mod}.{attr} is not its step function")
        return mod, attr


KERNEL_MODULE = "hydroftc.engine.kernel"
#: Environment variable: modules (comma-separated) imported before a registry lookup, so
#: that a process started by a sweep (spawned workers) registers the same plug-ins.
#: `register_estimator` appends a plug-in's module to it.
MODULES_ENV = "HYDROFTC_ESTIMATOR_MODULES"

_REGISTRY: dict[str, EstimatorSpec] = {}


def register_estimator(spec: EstimatorSpec, *, replace: bool = False) -> EstimatorSpec:
    """Make ``spec.name`` usable as ``estimator = "NAME"`` in a variant (a name taken by
    another spec is refused unless ``replace``; the bundled names always are)."""
    if "hydroftc.estimation.bundled" not in sys.modules:
        _load_bundled()  # the bundled names first (and never replaced by a plug-in)
    if not spec.name.isidentifier():
        raise ValueError(f"estimator name {spec.name!r}: use letters, digits and _")
    old = _REGISTRY.get(spec.name)
    if old is not None and old is not spec and (
            not replace or (old.in_kernel and not spec.in_kernel)):
        raise ValueError(f"estimator {spec.name!r} is already registered")
    if not callable(spec.make):
        raise ValueError(f"estimator {spec.name!r}: make must be a function of an "
                         "EstimatorContext returning (params, state)")
    mod, _ = spec.import_path  # fails early when a kernel could not import it
    _REGISTRY[spec.name] = spec
    if mod != KERNEL_MODULE:
        mods = [m for m in os.environ.get(MODULES_ENV, "").split(",") if m]
        if mod not in mods:
            os.environ[MODULES_ENV] = ",".join([*mods, mod])
    return spec


def get_estimator(name: str) -> EstimatorSpec:
    """The registered estimator ``name`` (KeyError lists the registered names)."""
    _load_bundled()
    try:
        return _REGISTRY[name]
    except KeyError:
        raise KeyError(f"estimator {name!r} is not registered (registered: "
                       f"{', '.join(estimator_names())})") from None


def estimator_names() -> list[str]:
    """Registered estimator names (the bundled ones first)."""
    _load_bundled()
    return list(_REGISTRY)


def _load_bundled() -> None:
    # the bundled estimators register themselves on import (hydroftc.estimation.bundled);
    # plug-in modules named in $HYDROFTC_ESTIMATOR_MODULES too (spawned sweep workers)
    importlib.import_module("hydroftc.estimation.bundled")
    for mod in os.environ.get(MODULES_ENV, "").split(","):
        if mod and mod not in sys.modules:
            importlib.import_module(mod)

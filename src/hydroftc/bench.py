"""The sensor-fault benchmark: a seeded fault catalogue by class, FDI scores, scoreboard.

    res = bench_faults("out/bench", machine="case1", runs=20, seed=0)
    res.scoreboard   # estimator x fault class: detection delay, missed rate, ...

`catalogue` draws ``runs`` scenarios per fault class (`CLASSES`, ranges in `RANGES`) on a
machine (`load_machine`: a bundled scenario or a scenario file; the faults go on its
active joints and its contact-force axis, the classes follow from what it has:
`machine_classes`): the machine's scenario with its faults replaced by the drawn ones, and
with drawn noise and model mismatch (`NUISANCE`). A ranges file (`load_ranges`, TOML,
``--ranges``) replaces ranges, nuisance axes, the onset window and the classes. Every estimator of hydroftc runs on each
(`DEFAULT_ESTIMATORS` of `ESTIMATOR_VARIANTS`, all with ``feedback = "estimated"``;
``estimators=`` picks others, the oracle ``paper_eso_oracle`` among them). The runs go
through `sweep`
(local pool or Dask, resumable); `score_runs` turns the per-run metrics
(`analysis.metrics.compute_metrics`) into the benchmark's scores per run and
`scoreboard` aggregates them per estimator x class. docs/benchmark.md defines every
class, range and score.

Onsets are drawn in ``[0.3, 0.5] * t_end`` by default (class ``enc_at_t0``: at 0), so a run has at
least half its horizon after the onset; ``t_end`` defaults to the machine's horizon.
"""

from __future__ import annotations

import difflib
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .sweeps import SweepSpec, binomial_ci, sweep

__all__ = ["CLASSES", "CONTACT_CLASSES", "DEFAULT_ESTIMATORS", "ESTIMATOR_VARIANTS",
           "FREE_CLASSES", "KIND_PARAMS", "NUISANCE", "RANGES", "BenchResult",
           "CatalogueRanges", "Machine", "RangesError", "accepted_estimators", "bench_spec",
           "bench_faults", "catalogue", "default_ranges", "heatmap", "load_machine",
           "load_ranges", "machine_classes", "parse_ranges", "resolve_estimators",
           "score_runs", "scoreboard", "table_joints"]

#: The named estimator variants of the benchmark: variant name -> variant (all feed their
#: estimates back). ``paper_eso`` runs the paper's ESO with its model at the measured state
#: (``model_state = "measured"``: reads nothing plant-true); ``paper_eso_oracle`` is the
#: paper's own configuration, its ESO's model at the TRUE state (``model_state =
#: "true"``): an oracle (`hydroftc.scenario.is_oracle`), possible only in simulation, and
#: marked ``[oracle]`` in the scoreboard.
ESTIMATOR_VARIANTS: dict[str, dict[str, str]] = {
    "paper_eso": {"label": "paper ESO (13), model at the measured state",
                  "estimator": "paper_eso", "feedback": "estimated",
                  "model_state": "measured"},
    "jump_hold": {"label": "hydroftc jump-hold observer", "estimator": "jump_hold",
                  "feedback": "estimated"},
    "gravity_ekf": {"label": "hydroftc gravity-referenced EKF", "estimator": "gravity_ekf",
                    "feedback": "estimated"},
    "paper_eso_oracle": {"label": "paper ESO (13), model at the true state [oracle]",
                         "estimator": "paper_eso", "feedback": "estimated",
                         "model_state": "true"},
    "hybrid": {"label": "hydroftc hybrid estimator (jump-hold + identifying EKF)",
               "estimator": "hybrid", "feedback": "estimated"},
}

#: What ``bench faults`` runs without ``--estimator``: the bundled estimators, no oracle.
DEFAULT_ESTIMATORS: tuple[str, ...] = ("paper_eso", "jump_hold", "gravity_ekf", "hybrid")


def accepted_estimators() -> tuple[str, ...]:
    """The estimator names a scenario variant accepts (``Variant.estimator``).

    The one place the benchmark asks which estimators exist: the registry
    (`hydroftc.estimation.interface.estimator_names`), plug-ins included."""
    from .estimation.interface import estimator_names

    return tuple(estimator_names())


def resolve_estimators(names=None) -> dict[str, dict[str, str]]:
    """Variant name -> variant for `names` (default `DEFAULT_ESTIMATORS`), in order; a
    mapping variant name -> variant is taken as it is.

    A name is one of `ESTIMATOR_VARIANTS` (e.g. ``paper_eso_oracle``) or any estimator
    the scenario accepts (`accepted_estimators`), which runs as ``{"estimator": name,
    "feedback": "estimated"}`` with the scenario's observer settings. Raises ValueError
    naming ``--estimator`` for anything else or for a repeated name."""
    if isinstance(names, dict):  # variant name -> variant, as given
        return dict(names)
    if isinstance(names, str):
        names = [names]
    names = list(DEFAULT_ESTIMATORS if names is None or len(names) == 0 else names)
    accepted = accepted_estimators()
    out: dict[str, dict[str, str]] = {}
    for n in names:
        if n in out:
            raise ValueError(f"--estimator: {n!r} given twice")
        if n in ESTIMATOR_VARIANTS:
            out[n] = dict(ESTIMATOR_VARIANTS[n])
        elif n in accepted:
            out[n] = {"label": n, "estimator": n, "feedback": "estimated"}
        else:
            raise ValueError(f"--estimator: {n!r} is not one of "
                             f"{sorted(set(ESTIMATOR_VARIANTS) | set(accepted))}")
    return out

#: Fault classes per machine (case1: free motion; case2: contact with the wall). Any other
#: scenario gets the list of its kind (`machine_classes`): free motion (joint mode) the
#: case-1 list, contact (task mode with the wall enabled) the case-2 list.
CLASSES: dict[str, list[str]] = {
    "case1": ["fault_free", "enc_step", "enc_ramp", "enc_drift", "enc_sinusoid",
              "enc_intermittent", "enc_stuck", "enc_gain", "enc_noise", "enc_at_t0",
              "enc_two_joints", "pressure_offset", "pressure_drift"],
    "case2": ["fault_free", "force_step", "force_drift", "force_gain", "force_stuck",
              "pressure_offset", "pressure_drift", "enc_step"],
}
FREE_CLASSES: tuple[str, ...] = tuple(CLASSES["case1"])
CONTACT_CLASSES: tuple[str, ...] = tuple(CLASSES["case2"])

#: Documented ranges of the drawn fault parameters (uniform; a sign is drawn with equal
#: probability where a range says "+-"). Units: deg, deg/s (encoders), N, N/s (force), Pa,
#: Pa/s (pressure); gain is relative.
RANGES: dict[str, dict[str, Any]] = {
    "enc_step": {"magnitude": ("+-", 2.0, 10.0)},
    "enc_ramp": {"magnitude": ("+-", 2.0, 10.0), "duration_s": (0.5, 2.0)},
    "enc_drift": {"magnitude": ("+-", 0.5, 3.0)},
    "enc_sinusoid": {"magnitude": (2.0, 10.0), "frequency_hz": (0.5, 5.0)},
    "enc_intermittent": {"magnitude": ("+-", 2.0, 10.0), "period_s": (0.2, 1.0),
                         "duty": (0.3, 0.7)},
    "enc_stuck": {},
    "enc_gain": {"magnitude": ("+-", 0.02, 0.1)},
    "enc_noise": {"magnitude": (0.1, 1.0)},
    "enc_at_t0": {"magnitude": ("+-", 2.0, 10.0)},
    "enc_two_joints": {"magnitude": ("+-", 2.0, 10.0)},
    "force_step": {"magnitude": ("+-", 2.0, 10.0)},
    "force_drift": {"magnitude": ("+-", 0.5, 3.0)},
    "force_gain": {"magnitude": ("+-", 0.05, 0.2)},
    "force_stuck": {},
    "pressure_offset": {"magnitude": ("+-", 2e5, 1e6)},
    "pressure_drift": {"magnitude": ("+-", 5e4, 2e5)},
    "fault_free": {},
}

#: Nuisance axes drawn for every run (fault-free runs included): noise and model error.
NUISANCE: dict[str, tuple[float, float]] = {
    "noise.encoder_deg": (0.0, 0.02),
    "noise.force_N": (0.0, 0.1),
    "model_mismatch.mass_scale": (0.9, 1.1),
    "model_mismatch.leakage_scale": (0.5, 2.0),
}

_KINDS = {"step": "step", "ramp": "ramp", "drift": "drift", "sinusoid": "sinusoid",
          "intermittent": "intermittent", "stuck": "stuck", "gain": "gain",
          "noise": "noise", "at_t0": "step", "two_joints": "step", "offset": "step"}
ONSET_WINDOW = (0.3, 0.5)  # fraction of t_end


def _draw(rng: np.random.Generator, spec: tuple) -> float:
    if spec[0] == "+-":
        return float(rng.choice([-1.0, 1.0]) * rng.uniform(spec[1], spec[2]))
    return float(rng.uniform(spec[0], spec[1]))


@dataclass(frozen=True)
class Machine:
    """A benchmark machine: a scenario (bundled name or TOML file) and what the catalogue
    draws on it. ``joints``: the arm's active joints (``joint_names`` of its model; the
    fault channels 0..n-1 are these, case1/case2: ``joint2``, ``joint3``); ``contact``:
    task mode against an enabled wall (the force sensor is in the loop); ``force_axis``:
    the index of the contact-force axis (``trajectory.force.axis``); ``classes``: the
    fault classes it runs (`machine_classes`)."""

    name: str  # as given: bundled name or file path
    scenario: Any
    joints: tuple[str, ...]
    contact: bool
    force_axis: int
    classes: tuple[str, ...]

    @property
    def n(self) -> int:
        return len(self.joints)


def machine_classes(joints: tuple[str, ...] | int, contact: bool) -> tuple[str, ...]:
    """The fault classes of a machine: contact machines run `CONTACT_CLASSES` (fault-free,
    the force classes, the pressure classes, ``enc_step``), free-motion machines
    `FREE_CLASSES` (``enc_two_joints`` only with two or more active joints)."""
    n = joints if isinstance(joints, int) else len(joints)
    if contact:
        return CONTACT_CLASSES
    return tuple(c for c in FREE_CLASSES if c != "enc_two_joints" or n >= 2)


def load_machine(machine) -> Machine:
    """`Machine` of a bundled scenario name (`hydroftc.scenario.list_scenarios`) or a
    scenario TOML file; a `Machine` is returned as it is. Raises ValueError naming
    ``--machine`` for anything else (the scenario's own error appended)."""
    from .scenario import ScenarioError, arm_model, list_scenarios, load_scenario

    if isinstance(machine, Machine):
        return machine
    name = str(machine)
    bundled = [n for n, _ in list_scenarios()]
    if name not in bundled and not Path(name).is_file():
        raise ValueError(f"--machine: {name!r} is neither a bundled scenario "
                         f"({', '.join(bundled)}) nor a scenario file")
    try:
        sc = load_scenario(name)
        joints = tuple(arm_model(sc).joint_names)
    except ScenarioError as err:
        raise ValueError(f"--machine: {name!r}: {err}") from None
    contact = bool(sc.environment.enabled and sc.trajectory.mode == "task")
    return Machine(name=name if name in bundled else str(Path(name).resolve()),
                   scenario=sc, joints=joints, contact=contact,
                   force_axis="xyz".index(sc.trajectory.force.axis),
                   classes=machine_classes(joints, contact))


# -------------------------------------------------------------- ranges files (TOML)

#: The parameters a class's fault kind takes (what a ranges file may set per class).
KIND_PARAMS: dict[str, tuple[str, ...]] = {
    "step": ("magnitude",), "ramp": ("magnitude", "duration_s"), "drift": ("magnitude",),
    "sinusoid": ("magnitude", "frequency_hz"),
    "intermittent": ("magnitude", "period_s", "duty"), "stuck": (), "gain": ("magnitude",),
    "noise": ("magnitude",), "none": ()}


def class_kind(cls: str) -> str:
    """The fault kind of a class (``"none"`` for ``fault_free``)."""
    return "none" if cls == "fault_free" else _KINDS[cls.split("_", 1)[1]]


@dataclass(frozen=True)
class CatalogueRanges:
    """What a ranges file (`load_ranges`) changes: the per-class parameter ranges (merged
    over `RANGES`), the nuisance axes (merged over `NUISANCE`; a value is a range
    ``(a, b)`` or a fixed number), the onset window (fraction of ``t_end``) and the
    classes to run (None: all of the machine). ``source``: the file, for messages."""

    ranges: dict[str, dict[str, Any]]
    nuisance: dict[str, Any]
    onset_window: tuple[float, float] = (0.3, 0.5)
    classes: tuple[str, ...] | None = None
    source: str = "defaults"


def default_ranges() -> CatalogueRanges:
    """The catalogue's documented ranges (`RANGES`, `NUISANCE`, `ONSET_WINDOW`)."""
    return CatalogueRanges(ranges={c: dict(r) for c, r in RANGES.items()},
                           nuisance=dict(NUISANCE), onset_window=tuple(ONSET_WINDOW))


class RangesError(ValueError):
    """An invalid ranges file; the message starts with the file and the field path."""


def _is_num(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _param_bounds(cls: str, param: str) -> tuple[float | None, bool, float | None]:
    """(lower bound, lower bound exclusive, upper bound) of a fault parameter's values."""
    if param in ("duration_s", "period_s", "frequency_hz"):
        return 0.0, True, None
    if param == "duty":
        return 0.0, True, 1.0
    if param == "magnitude" and cls.endswith("_noise"):
        return 0.0, False, None  # a standard deviation
    return None, False, None


def _range_value(where: str, v, bounds=(None, False, None)) -> Any:
    """A checked range: ``["+-", a, b]`` (0 <= a <= b), ``[a, b]`` (a <= b) or a number;
    values within `bounds`. Returns the tuple form (or the number)."""
    lo_b, excl, hi_b = bounds

    def within(x, what):
        if lo_b is not None and (x <= lo_b if excl else x < lo_b):
            raise RangesError(f"{where}: {what} {x:g} must be {'>' if excl else '>='} "
                              f"{lo_b:g}")
        if hi_b is not None and x > hi_b:
            raise RangesError(f"{where}: {what} {x:g} must be <= {hi_b:g}")

    if _is_num(v):
        within(float(v), "value")
        return float(v)
    if not isinstance(v, list | tuple):
        raise RangesError(f"{where}: expected a number, [low, high] or [\"+-\", low, high], "
                          f"got {type(v).__name__} {v!r}")
    signed = len(v) == 3 and v[0] == "+-"
    nums = list(v[1:] if signed else v)
    if len(nums) != 2 or (len(v) == 3 and not signed):
        raise RangesError(f"{where}: expected [low, high] or [\"+-\", low, high], got {v!r}")
    for x in nums:
        if not _is_num(x):
            raise RangesError(f"{where}: {x!r} is not a finite number (in {v!r})")
    lo, hi = float(nums[0]), float(nums[1])
    if lo > hi:
        raise RangesError(f"{where}: low {lo:g} > high {hi:g}")
    if signed:
        if lo < 0:
            raise RangesError(f"{where}: a \"+-\" range takes magnitudes >= 0, got low {lo:g}")
        within(lo, "low")
        return ("+-", lo, hi)
    within(lo, "low")
    within(hi, "high")
    return (lo, hi)


def parse_ranges(data: dict, source: str = "ranges") -> CatalogueRanges:
    """Check a ranges table (the parsed TOML of `load_ranges`) and merge it over the
    defaults. Every error is a `RangesError` naming `source` and the field: an unknown
    class or parameter of a class, a range with low > high, a negative or zero duration,
    period or frequency, a duty outside (0, 1], a non-number, an unknown nuisance path,
    a bad ``onset_window`` or ``classes``."""
    from .scenario import ScenarioError, _set_path

    out = default_ranges()
    ranges, nuisance = out.ranges, out.nuisance
    onset, classes = out.onset_window, None
    for key, val in data.items():
        where = f"{source}: {key}"
        if key == "onset_window":
            w = _range_value(where, val, (0.0, False, 1.0))
            if not isinstance(w, tuple) or w[0] == "+-":
                raise RangesError(f"{where}: expected [low, high] (fractions of t_end), "
                                  f"got {val!r}")
            onset = w
        elif key == "classes":
            if not isinstance(val, list) or not val or \
                    not all(isinstance(c, str) for c in val):
                raise RangesError(f"{where}: expected a non-empty list of class names, "
                                  f"got {val!r}")
            unknown = [c for c in val if c not in RANGES]
            if unknown:
                raise RangesError(f"{where}: unknown class {unknown[0]!r} (classes: "
                                  f"{', '.join(RANGES)})")
            classes = tuple(val)
        elif key == "nuisance":
            if not isinstance(val, dict):
                raise RangesError(f"{where}: expected a table of dot paths")
            for path, v in val.items():
                w = f"{where}.{path}"
                if path == "noise.seed":
                    raise RangesError(f"{w}: drawn per run (the seed of the noise streams); "
                                      "it cannot be set")
                top = path.split(".", 1)[0]
                if top in ("faults", "variants", "arm", "time", "trajectory", "name"):
                    raise RangesError(f"{w}: not a nuisance axis (use --set or the "
                                      "catalogue's own options)")
                try:  # the path must exist in a scenario (checked on a blank copy)
                    _set_path(_template(), path, 0.0)
                except ScenarioError as err:
                    raise RangesError(f"{where}.{err}") from None
                nuisance[path] = _range_value(w, v, (0.0, False, None))
                if isinstance(nuisance[path], tuple) and nuisance[path][0] == "+-":
                    raise RangesError(f"{w}: a nuisance axis takes [low, high] or a number")
        elif key in RANGES:
            if not isinstance(val, dict):
                raise RangesError(f"{where}: expected a table of parameter ranges, got "
                                  f"{type(val).__name__} {val!r}")
            allowed = KIND_PARAMS[class_kind(key)]
            merged = dict(ranges[key])
            for param, v in val.items():
                if param not in allowed:
                    raise RangesError(f"{where}.{param}: unknown parameter of class {key!r} "
                                      f"(kind {class_kind(key)!r} takes: "
                                      f"{', '.join(allowed) or 'none'})")
                merged[param] = _range_value(f"{where}.{param}", v, _param_bounds(key, param))
            ranges[key] = merged
        else:
            close = difflib.get_close_matches(key, [*RANGES, "nuisance", "onset_window",
                                                    "classes"], n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise RangesError(f"{where}: unknown class or section{hint} (classes: "
                              f"{', '.join(RANGES)}; sections: nuisance, onset_window, "
                              "classes)")
    return CatalogueRanges(ranges=ranges, nuisance=nuisance, onset_window=tuple(onset),
                           classes=classes, source=source)


_TEMPLATE: list[dict] = []


def _template() -> dict:
    """A scenario's fields (the dot paths a nuisance axis may name), a fresh copy."""
    if not _TEMPLATE:
        from .scenario import load_scenario

        _TEMPLATE.append(load_scenario("case2").model_dump(by_alias=True))
    return json.loads(json.dumps(_TEMPLATE[0], default=str))


def load_ranges(ranges) -> CatalogueRanges:
    """A ranges file (TOML; the format is in docs/benchmark.md) checked and merged over the
    defaults; None gives `default_ranges`; a `CatalogueRanges` or a dict (a parsed file)
    is taken as it is / checked. Errors: `RangesError` naming the file and the field."""
    from .scenario import ScenarioError, _read_toml

    if ranges is None:
        return default_ranges()
    if isinstance(ranges, CatalogueRanges):
        return ranges
    if isinstance(ranges, dict):
        return parse_ranges(ranges)
    path = Path(ranges)
    if not path.is_file():
        raise RangesError(f"--ranges: no such file {str(path)!r}")
    try:
        data = _read_toml(path)
    except ScenarioError as err:
        raise RangesError(f"{path}: {str(err).removeprefix('scenario: ')}") from None
    return parse_ranges(data, source=str(path))


def _classes(m: Machine, rg: CatalogueRanges, classes) -> list[str]:
    """The classes to run, in the machine's order: `classes` (``--class``) or the ranges
    file's ``classes`` or all of the machine's; a class the machine lacks is an error."""
    chosen, where = (classes, "classes") if classes is not None else (
        rg.classes, f"{rg.source}: classes")
    if chosen is None:
        return list(m.classes)
    unknown = [c for c in chosen if c not in m.classes]
    if unknown:
        raise ValueError(f"{where}: {unknown} not in {m.name}'s {list(m.classes)}")
    return [c for c in m.classes if c in chosen]


def catalogue(machine="case1", runs: int = 20, seed: int = 0,
              t_end: float | None = None, ranges=None,
              classes: list[str] | None = None) -> list[dict[str, Any]]:
    """The catalogue's points (sweep ``list`` mode): faults, nuisance values and ``meta.*``
    columns (class, sensor, faulty channels, onset). Deterministic for a seed: class ``k``
    (its index in the machine's class list) draws from ``default_rng([seed, k])``, so the
    runs of a class do not depend on the other classes or on a larger ``runs`` (the first
    ``runs`` draws are the same).

    `machine`: a bundled scenario name or a scenario file (`load_machine`): the fault
    channels are drawn over its active joints, the force faults on its contact axis.
    `ranges`: a ranges file (`load_ranges`; None: `RANGES`, `NUISANCE`, `ONSET_WINDOW`).
    A nuisance axis of `NUISANCE` consumes its draw also when the file fixes it (so fixing
    one keeps every other draw); the file's other nuisance axes draw from
    ``default_rng([seed, k, 1])``; a fixed fault parameter draws nothing. `classes` (or
    else the ranges file's ``classes``): only those classes are drawn (each from its own
    stream, so their draws are unchanged)."""
    m = load_machine(machine)
    rg = load_ranges(ranges)
    base = m.scenario
    horizon = float(t_end if t_end is not None else base.time.t_end)
    n = m.n
    window = rg.onset_window
    extra = {k: v for k, v in rg.nuisance.items() if k not in NUISANCE}
    run_classes = set(_classes(m, rg, classes))
    points = []
    for k, cls in enumerate(m.classes):
        if cls not in run_classes:
            continue
        rng = np.random.default_rng([seed, k])
        rng_extra = np.random.default_rng([seed, k, 1]) if extra else None
        for r in range(runs):
            p: dict[str, Any] = {}
            for key in NUISANCE:  # each consumes its draw, also when fixed
                spec = rg.nuisance[key]
                v = float(rng.uniform(*(spec if isinstance(spec, tuple) else NUISANCE[key])))
                p[key] = v if isinstance(spec, tuple) else float(spec)
            for key, spec in extra.items():
                p[key] = float(rng_extra.uniform(*spec)) if isinstance(spec, tuple) \
                    else float(spec)
            p["noise.seed"] = int(rng.integers(0, 2**31 - 1))
            onset = 0.0 if cls == "enc_at_t0" else round(
                float(rng.uniform(*window)) * horizon, 4)
            faults: list[dict[str, Any]] = []
            channels: list[int] = []
            sensor = "none"
            if cls != "fault_free":
                sensor_key, kind_key = cls.split("_", 1)
                sensor = {"enc": "encoder", "force": "force", "pressure": "pressure"}[
                    sensor_key]
                kind = _KINDS[kind_key]
                f: dict[str, Any] = {"sensor": sensor, "kind": kind, "onset_s": onset}
                for name, spec in rg.ranges[cls].items():
                    f[name] = _draw(rng, spec) if isinstance(spec, tuple) else float(spec)
                if sensor == "encoder":
                    ch = int(rng.integers(0, n))
                elif sensor == "force":
                    ch = m.force_axis
                else:
                    ch = int(rng.integers(0, n))
                    f["chamber"] = int(rng.integers(1, 3))
                f["channel"] = ch
                channels = [ch]
                faults.append(f)
                if cls == "enc_two_joints":
                    if n == 2:
                        other = 1 - ch
                    else:  # another active joint, uniformly
                        other = int(rng.integers(0, n - 1))
                        other += other >= ch
                    mag = rg.ranges[cls]["magnitude"]
                    faults.append({"sensor": "encoder", "kind": "step", "channel": other,
                                   "onset_s": round(float(rng.uniform(*window))
                                                    * horizon, 4),
                                   "magnitude": _draw(rng, mag) if isinstance(mag, tuple)
                                   else float(mag)})
                    channels = sorted([ch, other])
            p["faults"] = faults
            p["meta.class"] = cls
            p["meta.run"] = r
            p["meta.sensor"] = sensor
            p["meta.channels"] = json.dumps(channels)
            p["meta.onset_s"] = onset if faults else None
            points.append(p)
    return points


def bench_spec(machine="case1", runs: int = 20, seed: int = 0,
               t_end: float | None = None, estimators=None,
               overrides: dict[str, Any] | None = None,
               classes: list[str] | None = None, ranges=None) -> SweepSpec:
    """The catalogue as a sweep spec (list mode; the estimators as variants:
    `resolve_estimators`). overrides: dot paths set in every point after the draws (e.g.
    ``{"noise.encoder_deg": 0.05, "model_mismatch.mass_scale": 1.0}`` fixes a nuisance
    axis); classes: only these classes of the machine (their draws are unchanged; they
    replace a ranges file's ``classes``); ranges: a ranges file (`load_ranges`), checked
    before anything is drawn."""
    m = load_machine(machine)
    rg = load_ranges(ranges)
    fixed: dict[str, Any] = {"variants": resolve_estimators(estimators)}
    if t_end is not None:
        fixed["time.t_end"] = float(t_end)
    points = catalogue(m, runs, seed, t_end, rg, classes)
    for p in points:
        p.update(overrides or {})
    return SweepSpec(base=m.name, mode="list", set=fixed, points=points,
                     group_by=["meta.class"])


# ----------------------------------------------------------------------------- scores


def _num(x: Any) -> float | None:
    if x is None:
        return None
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _oracle(r) -> bool:
    """The run's ``oracle`` metric (the variant reads plant-true quantities)."""
    v = r.get("oracle")
    if isinstance(v, str):
        return v.lower() == "true"
    return bool(v) if v is not None and not (isinstance(v, float) and math.isnan(v)) \
        else False


def table_joints(table) -> tuple[str, ...]:
    """The joint names of a sweep table, in channel order (from its per-joint columns
    ``joint_rmse_deg_<joint>``, written in the arm's joint order)."""
    pre = "joint_rmse_deg_"
    return tuple(c[len(pre):] for c in table.columns if str(c).startswith(pre))


def score_runs(table, joints: tuple[str, ...] | None = None):
    """The benchmark's scores, one row per (run, estimator), from a sweep table.

    `joints`: the machine's active joints in channel order (``Machine.joints``; channel
    ``c`` of a fault is ``joints[c]``); None: read from the table (`table_joints`).

    Columns: ``class``, ``estimator``, ``run``, ``oracle`` (the variant reads plant-true
    quantities, `hydroftc.scenario.is_oracle`), ``diverged`` (bool), ``detection_delay_s``
    (the faulty channel's first rising flag at or after the onset, minus the onset; with
    two faulty channels the later of the two; NaN when missed or not monitored),
    ``missed`` (1.0 a monitored fault never flagged, 0.0 flagged, NaN for fault-free or
    unmonitored runs: the estimators flag encoders and the force sensor, not pressure
    sensors), ``false_alarms`` (rising flags where that channel's true fault is zero, all
    channels), ``false_alarms_per_h`` (per hour of run time), ``isolation_errors``,
    ``isolated`` (1.0 / 0.0 / NaN), ``fault_rmse`` and ``fault_max_error`` (estimate vs
    true fault of the faulty channel from its onset + 1 s: deg for encoders, N for the
    force sensor), ``tracking_rmse`` (mean joint RMSE in deg, t >= 1 s) and
    ``force_rmse_N`` (contact). A diverged run has NaN figures.
    """
    import pandas as pd

    if joints is None:
        joints = table_joints(table)
    rows = []
    for _, r in table.iterrows():
        cls = r["meta.class"]
        sensor = r["meta.sensor"]
        chans = json.loads(r["meta.channels"]) if isinstance(r["meta.channels"], str) else []
        t_end = _num(r.get("t_end")) or float("nan")
        diverged = r["status"] != "ok"
        row: dict[str, Any] = {"class": cls, "estimator": r["variant"],
                               "run": int(r["meta.run"]), "point": int(r["point"]),
                               "oracle": _oracle(r), "diverged": bool(diverged)}
        nan = float("nan")
        delay = nan
        missed = nan
        fe = fmax = nan
        if not diverged and sensor == "encoder":
            ds = [_num(r.get(f"detection_time_s_{joints[c]}")) for c in chans]
            missed = 1.0 if any(d is None for d in ds) else 0.0
            delay = max(ds) if missed == 0.0 else nan
            fe = float(np.mean([_num(r.get(f"fault_estimate_rmse_deg_{joints[c]}")) or nan
                                for c in chans]))
            fmax = float(np.max([_num(r.get(
                f"fault_estimate_max_error_after_onset_deg_{joints[c]}")) or nan
                for c in chans]))
        elif not diverged and sensor == "force":
            d = _num(r.get("force_detection_time_s"))
            missed = 1.0 if d is None else 0.0
            delay = d if d is not None else nan
            fe = _num(r.get("force_fault_estimate_rmse_after_onset_N")) or nan
            fmax = _num(r.get("force_fault_estimate_max_error_after_onset_N")) or nan
        fa = _num(r.get("false_alarms_total")) if not diverged else None
        iso = r.get("isolated")
        track = [_num(r.get(f"joint_rmse_deg_{j}")) for j in joints]
        row.update(
            detection_delay_s=delay, missed=missed,
            false_alarms=nan if fa is None else fa,
            false_alarms_per_h=nan if fa is None else fa / t_end * 3600.0,
            isolation_errors=nan if diverged else (_num(r.get("isolation_errors")) or 0.0),
            isolated=nan if diverged or iso is None or (isinstance(iso, float)
                                                       and math.isnan(iso))
            else float(bool(iso)),
            fault_rmse=fe, fault_max_error=fmax,
            tracking_rmse=nan if diverged or any(x is None for x in track)
            else float(np.mean(track)),
            force_rmse_N=nan if diverged else (_num(r.get("force_rmse_N")) or nan))
        rows.append(row)
    return pd.DataFrame(rows)


def _rate(x) -> tuple[float, int, float, float]:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    k = int(np.sum(x > 0.5))
    lo, hi = binomial_ci(k, x.size)
    return (k / x.size if x.size else math.nan, x.size, lo, hi)


def scoreboard(scores):
    """Aggregate per estimator x class: ``oracle``, ``runs``, ``diverged_rate``, ``missed_rate`` (with
    Wilson 95 % bounds), median and mean ``detection_delay_s`` (detected runs),
    ``false_alarms_per_h`` (mean), ``isolation_error_rate`` (runs with at least one),
    ``isolated_rate``, mean ``fault_rmse``, ``fault_max_error``, ``tracking_rmse``,
    ``force_rmse_N``."""
    import pandas as pd

    rows = []
    for (est, cls), g in scores.groupby(["estimator", "class"], sort=False):
        miss, n_m, lo, hi = _rate(g["missed"])
        div, _, _, _ = _rate(g["diverged"].astype(float))
        iso_err, _, _, _ = _rate((g["isolation_errors"] > 0).astype(float).where(
            g["isolation_errors"].notna()))
        isolated, _, _, _ = _rate(g["isolated"])
        d = g["detection_delay_s"].to_numpy(float)
        d = d[np.isfinite(d)]

        def mean(c, _g=g):
            v = _g[c].to_numpy(float)
            v = v[np.isfinite(v)]
            return float(v.mean()) if v.size else math.nan

        oracle = bool(g["oracle"].any()) if "oracle" in g.columns else False
        rows.append({"estimator": est, "class": cls, "oracle": oracle, "runs": len(g),
                     "diverged_rate": div, "missed_rate": miss, "missed_n": n_m,
                     "missed_ci_low": lo, "missed_ci_high": hi,
                     "detection_delay_median_s": float(np.median(d)) if d.size else math.nan,
                     "detection_delay_mean_s": float(d.mean()) if d.size else math.nan,
                     "false_alarms_per_h": mean("false_alarms_per_h"),
                     "isolation_error_rate": iso_err, "isolated_rate": isolated,
                     "fault_rmse": mean("fault_rmse"),
                     "fault_max_error": mean("fault_max_error"),
                     "tracking_rmse": mean("tracking_rmse"),
                     "force_rmse_N": mean("force_rmse_N")})
    return pd.DataFrame(rows)


def markdown_table(board) -> str:
    """The scoreboard as a Markdown table (one row per estimator x class)."""
    def f(x, spec=".3g"):
        return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)

    head = ("| class | estimator | runs | diverged | missed (95 % CI) | delay median s | "
            "FA/h | isol. err | fault RMSE | fault max | tracking RMSE deg | force RMSE N |")
    lines = [head, "|" + "---|" * 12]
    for _, r in board.sort_values(["class", "estimator"]).iterrows():
        miss = "-" if math.isnan(r["missed_rate"]) else (
            f"{r['missed_rate']:.2f} ({r['missed_ci_low']:.2f}-{r['missed_ci_high']:.2f})")
        est = r["estimator"] + (" [oracle]" if r.get("oracle", False) else "")
        lines.append(f"| {r['class']} | {est} | {r['runs']} | "
                     f"{f(r['diverged_rate'], '.2f')} | {miss} | "
                     f"{f(r['detection_delay_median_s'])} | {f(r['false_alarms_per_h'])} | "
                     f"{f(r['isolation_error_rate'], '.2f')} | {f(r['fault_rmse'])} | "
                     f"{f(r['fault_max_error'])} | {f(r['tracking_rmse'])} | "
                     f"{f(r['force_rmse_N'])} |")
    if "oracle" in board.columns and board["oracle"].any():
        lines.append("")
        lines.append("[oracle]: reads the plant's true state (the paper's ESO with "
                     "model_state = \"true\"), possible only in simulation.")
    return "\n".join(lines)


def heatmap(board, path: str | Path | None = None):
    """Estimator x class heatmaps (diverged rate, missed rate, median detection delay,
    fault-estimate RMSE; a blank cell: not defined, e.g. every run diverged or no fault);
    returns the figure and saves it to `path` when given."""
    from matplotlib.figure import Figure

    panels = [("diverged_rate", "diverged-run rate", "Reds"),
              ("missed_rate", "missed-detection rate", "viridis_r"),
              ("detection_delay_median_s", "median detection delay [s]", "magma_r"),
              ("fault_rmse", "fault-estimate RMSE (deg | N)", "cividis_r")]
    ests = list(dict.fromkeys(board["estimator"]))
    oracles = set(board.loc[board["oracle"], "estimator"]) if "oracle" in board.columns \
        else set()
    classes = list(dict.fromkeys(board["class"]))
    fig = Figure(figsize=(1.0 + 0.75 * len(classes), 1.2 + 1.1 * len(ests) * len(panels)),
                 layout="constrained")
    axes = fig.subplots(len(panels), 1, squeeze=False)[:, 0]
    for ax, (col, title, cmap) in zip(axes, panels, strict=True):
        grid = np.full((len(ests), len(classes)), np.nan)
        for _, r in board.iterrows():
            grid[ests.index(r["estimator"]), classes.index(r["class"])] = r[col]
        im = ax.imshow(grid, cmap=cmap, aspect="auto")
        ax.set_xticks(range(len(classes)), classes, rotation=45, ha="right", fontsize=8)
        ax.set_yticks(range(len(ests)), [e + (" [oracle]" if e in oracles else "")
                                         for e in ests], fontsize=8)
        ax.set_title(title, fontsize=9)
        for i in range(len(ests)):
            for j in range(len(classes)):
                if np.isfinite(grid[i, j]):
                    ax.text(j, i, f"{grid[i, j]:.2g}", ha="center", va="center", fontsize=7,
                            color="k", bbox={"boxstyle": "round,pad=0.15", "fc": "w",
                                             "ec": "none", "alpha": 0.7})
        fig.colorbar(im, ax=ax, shrink=0.8)
    if path is not None:
        fig.savefig(path, dpi=120)
    return fig


@dataclass
class BenchResult:
    """What `bench_faults` returns."""

    table: Any  # the sweep table (per run and estimator, metrics)
    scores: Any  # `score_runs`
    scoreboard: Any  # `scoreboard`
    markdown: str
    sweep: Any  # SweepResult


def bench_faults(out: str | Path, *, machine="case1", runs: int = 20, seed: int = 0,
                 t_end: float | None = None, estimators=None,
                 workers: int | None = None, pool: str = "threads",
                 dask: str | None = None, log: Callable[[str], None] | None = None,
                 progress: Callable[[int, int, float | None], None] | None = None,
                 overrides: dict[str, Any] | None = None,
                 classes: list[str] | None = None, ranges=None) -> BenchResult:
    """Run the catalogue (resumable) and write ``scores.parquet``, ``scoreboard.csv``,
    ``scoreboard.md`` and ``heatmap.png`` into `out` next to the sweep's files.

    `machine`: a bundled scenario name or a scenario file (`load_machine`); `estimators`:
    names (`resolve_estimators`; default `DEFAULT_ESTIMATORS`); `ranges`: a ranges file
    (`load_ranges`), checked before anything runs."""
    out = Path(out)
    m = load_machine(machine)
    rg = load_ranges(ranges)
    spec = bench_spec(m, runs, seed, t_end, estimators, overrides, classes, rg)
    res = sweep(spec, out, workers=workers, pool=pool, dask=dask, log=log,
                progress=progress)
    table = res.table
    scores = score_runs(table, joints=m.joints)
    if res.points and len(scores):  # from the variants, also for runs without metrics
        from .scenario import is_oracle

        sc = res.points[0].scenario
        oracles = {v for v, var in sc.variants.items() if is_oracle(var, sc.observer)}
        scores["oracle"] = scores["oracle"] | scores["estimator"].isin(oracles)
    board = scoreboard(scores)
    md = markdown_table(board)
    scores.to_parquet(out / "scores.parquet", index=False)
    board.to_csv(out / "scoreboard.csv", index=False)
    label = Path(m.name).stem if Path(m.name).is_absolute() else m.name
    src = "" if ranges is None else f", ranges {Path(rg.source).name}"
    (out / "scoreboard.md").write_text(
        f"# Scoreboard: {label}, {runs} runs per class, seed {seed}{src}\n\n{md}\n")
    heatmap(board, out / "heatmap.png")
    return BenchResult(table, scores, board, md, res)

"""Parameter sweeps and Monte Carlo: spec, expansion, execution, resume, table, statistics.

    result = hydroftc.sweep("spec.toml", "out/sweep", workers=2)
    result.table   # pandas DataFrame: one row per (point, variant), swept values as columns
    result.stats   # per-group statistics (mean, std, percentiles, confidence intervals)

A spec (TOML) names a base scenario, fixed changes (``[set]``) and axes over any scenario
field by dot path (``Scenario.replace``)::

    base = "case1"                     # bundled name or TOML path (relative to the spec)
    variants = ["no_ftc", "ftc_best"]  # default: all of the base scenario's
    mode = "grid"                      # "grid" (product), "random" (samples) or "list"
    samples = 20                       # random mode: number of points
    seed = 0                           # random mode: the draws' seed (recorded)
    group_by = ["model_mismatch.mass_scale"]  # default: the list-valued axes

    [set]
    "time.t_end" = 4.0

    [axes]
    "model_mismatch.mass_scale" = [0.9, 1.0, 1.1]      # a list of values
    "noise.seed" = {range = [0, 100]}                   # integers a..b-1 (step optional)
    "faults.0.magnitude" = {uniform = [1, 10]}          # random mode only
    "faults.0.onset_s" = {linspace = [1, 2, 3]}         # a, b, number of values

``mode = "list"`` takes explicit points instead of axes: ``[[points]]`` tables whose keys
are dot paths (keys starting with ``meta.`` are labels: table columns, not applied). Grid mode allows lists, ranges and linspaces; random mode draws a list or
range value uniformly among its values, a ``uniform`` or ``loguniform`` value in [a, b),
a ``normal = [mean, sd]`` value. Every point is resolved and validated (`check` included)
before anything runs; errors name the axis and the field (`SweepSpecError`).

Each point is identified by the SHA-256 of its resolved scenario (``model_dump``, JSON,
sorted keys) and ``hydroftc.__version__``; its result goes to ``points/<hash>.json``
(temporary file, fsync, ``os.replace``), so a sweep that is killed loses only the points
in flight, and running it again skips the finished ones. With ``save_traces`` the full
Dataset goes to ``traces/<hash>.nc`` before the point's JSON. The executor (`POOLS`) is by
default threads of the calling process: the points of one machine go to
`hydroftc.engine.runner.iter_batch` in one call (``simulate`` + ``compute_metrics`` per
point in each thread, the kernel without the GIL, loaded once per process); on request a
local process pool (spawn context) or a Dask ``distributed`` cluster, which run `run_point`
per point. The client writes the files, so the table does not depend on the executor
(only the ``wall_time_s`` columns do).
"""

from __future__ import annotations

import contextlib
import hashlib
import itertools
import json
import math
import os
import sys
import time
import tomllib
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .scenario import Scenario, ScenarioError, check, load_scenario

__all__ = ["Point", "SweepResult", "SweepSpec", "SweepSpecError", "binomial_ci",
           "bootstrap_ci", "expand", "group_stats", "load_spec", "point_hash", "run_point",
           "sweep", "tidy_table"]

#: Columns that depend on the machine and the load, not on the point (left out when two
#: tables are compared).
TIMING_COLUMNS = ("wall_time_s", "point_wall_time_s")
#: Prefix of point keys that are only recorded as table columns (labels), not applied.
META = "meta."
_AXIS_KINDS = ("range", "linspace", "uniform", "loguniform", "normal")


class SweepSpecError(ValueError):
    """Invalid sweep spec; the message starts with the offending key (``axes.<path>``)."""


class SweepSpec(BaseModel):
    """A sweep spec (see the module docstring)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    base: str
    variants: list[str] | None = None
    mode: Literal["grid", "random", "list"] = "grid"
    samples: int | None = Field(None, ge=1)
    seed: int = Field(0, ge=0)
    group_by: list[str] | None = None
    set: dict[str, Any] = {}
    axes: dict[str, Any] = {}
    points: list[dict[str, Any]] = []


@dataclass(frozen=True)
class Point:
    """One resolved sweep point: its index, swept values, scenario and identity hash."""

    index: int
    values: dict[str, Any]
    scenario: Scenario
    hash: str


@dataclass
class SweepResult:
    """What `sweep` returns: the tidy table, the statistics and the run counts."""

    table: Any  # pandas.DataFrame
    stats: Any  # pandas.DataFrame
    out: Path
    total: int
    skipped: int
    ran: int
    failed: int
    diverged: int
    points: list[Point] = field(default_factory=list)


# ----------------------------------------------------------------------------- spec


def _flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested TOML tables to dot paths; a table with an axis keyword is a leaf."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping) and not (set(v) & set(_AXIS_KINDS)):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def load_spec(path: str | Path) -> tuple[SweepSpec, Path]:
    """Read a spec TOML; returns the spec and the folder relative paths start from."""
    path = Path(path)
    if not path.exists():
        raise SweepSpecError(f"spec: no file {str(path)!r}")
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as err:
        raise SweepSpecError(f"spec: not valid TOML ({err})") from None
    return parse_spec(data), path.parent


def parse_spec(data: Mapping[str, Any]) -> SweepSpec:
    """Validate a spec given as a dict (dot paths may be nested tables)."""
    data = dict(data)
    for key in ("axes", "set"):
        if isinstance(data.get(key), Mapping):
            data[key] = _flatten(data[key])
    if isinstance(data.get("points"), list):
        data["points"] = [_flatten(p) if isinstance(p, Mapping) else p for p in data["points"]]
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as err:
        e = err.errors()[0]
        loc = ".".join(str(p) for p in e["loc"]) or "spec"
        raise SweepSpecError(f"{loc}: {e['msg']}") from None
    if spec.mode == "random" and spec.samples is None:
        raise SweepSpecError("samples: random mode needs the number of samples")
    if spec.mode == "list" and not spec.points:
        raise SweepSpecError("points: list mode needs [[points]] tables")
    if spec.mode != "list" and spec.points:
        raise SweepSpecError(f"points: only in list mode (mode is {spec.mode!r})")
    if spec.mode == "list" and spec.axes:
        raise SweepSpecError("axes: list mode takes [[points]], not axes")
    return spec


def _axis_values(name: str, spec_value: Any, mode: str) -> tuple[str, Any]:
    """('list', values) for discrete axes, (kind, params) for distributions."""
    where = f"axes.{name}"
    if isinstance(spec_value, list):
        if not spec_value:
            raise SweepSpecError(f"{where}: empty list")
        return "list", list(spec_value)
    if not isinstance(spec_value, Mapping) or len(spec_value) != 1:
        raise SweepSpecError(f"{where}: expected a list of values or one of "
                             f"{{{', '.join(k + ' = [...]' for k in _AXIS_KINDS)}}}")
    (kind, args), = spec_value.items()
    if kind not in _AXIS_KINDS:
        raise SweepSpecError(f"{where}: unknown axis kind {kind!r} (one of {_AXIS_KINDS})")
    if not isinstance(args, list) or not all(isinstance(a, int | float) for a in args):
        raise SweepSpecError(f"{where}.{kind}: expected a list of numbers")
    if kind == "range":
        if len(args) not in (2, 3) or not all(isinstance(a, int) for a in args):
            raise SweepSpecError(f"{where}.range: expected [start, stop] or [start, stop, step]"
                                 " integers")
        vals = list(range(*args))
        if not vals:
            raise SweepSpecError(f"{where}.range: {args} is empty")
        return "list", vals
    if kind == "linspace":
        if len(args) != 3 or not isinstance(args[2], int) or args[2] < 1:
            raise SweepSpecError(f"{where}.linspace: expected [start, stop, number]")
        return "list", [float(v) for v in np.linspace(args[0], args[1], args[2])]
    if len(args) != 2:
        raise SweepSpecError(f"{where}.{kind}: expected two numbers")
    if mode != "random":
        raise SweepSpecError(f"{where}.{kind}: random draws need mode = \"random\" "
                             f"(mode is {mode!r})")
    a, b = float(args[0]), float(args[1])
    if kind in ("uniform", "loguniform") and not a < b:
        raise SweepSpecError(f"{where}.{kind}: needs low < high, got {args}")
    if kind == "loguniform" and a <= 0:
        raise SweepSpecError(f"{where}.loguniform: needs low > 0")
    if kind == "normal" and b < 0:
        raise SweepSpecError(f"{where}.normal: needs sd >= 0")
    return kind, (a, b)


def _py(v: Any) -> Any:
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    return v


def expand_values(spec: SweepSpec) -> list[dict[str, Any]]:
    """The swept values of every point, in order (grid: last axis fastest)."""
    if spec.mode == "list":
        return [dict(p) for p in spec.points]
    axes = {name: _axis_values(name, v, spec.mode) for name, v in spec.axes.items()}
    if not axes:
        return [{}] if spec.mode == "grid" else [{} for _ in range(spec.samples or 1)]
    names = list(axes)
    if spec.mode == "grid":
        return [dict(zip(names, combo, strict=True))
                for combo in itertools.product(*(axes[n][1] for n in names))]
    rng = np.random.default_rng(spec.seed)
    out = []
    for _ in range(spec.samples):
        p = {}
        for n in names:
            kind, par = axes[n]
            if kind == "list":
                p[n] = _py(par[int(rng.integers(len(par)))])
            elif kind == "uniform":
                p[n] = float(rng.uniform(*par))
            elif kind == "loguniform":
                p[n] = float(np.exp(rng.uniform(np.log(par[0]), np.log(par[1]))))
            else:
                p[n] = float(rng.normal(*par))
        out.append(p)
    return out


def _apply(base: Scenario, changes: Mapping[str, Any], where: Callable[[str], str]) -> Scenario:
    """`base` with dot-path changes; errors name the key (``where(key)``) and the field."""
    data = base.model_dump(by_alias=True)
    for key, value in changes.items():
        node: Any = data
        parts = key.split(".")
        try:
            for p in parts[:-1]:
                node = node[int(p)] if isinstance(node, list) else node[p]
            if isinstance(node, list):
                node[int(parts[-1])] = value
            elif isinstance(node, dict):
                node[parts[-1]] = value
            else:
                raise TypeError
        except (KeyError, IndexError, ValueError, TypeError):
            raise SweepSpecError(f"{where(key)}: the scenario has no field {key!r}") from None
    from .scenario import parse_scenario

    try:
        sc = parse_scenario(data)
        check(sc)
    except ScenarioError as err:
        raise SweepSpecError(f"{where(next(iter(changes), 'set'))}: {err}") from None
    return sc


def point_hash(sc: Scenario) -> str:
    """SHA-256 (hex, 20 digits) of the resolved scenario and the package version."""
    from . import __version__

    blob = json.dumps({"scenario": sc.model_dump(by_alias=True), "version": __version__},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def resolve_base(spec: SweepSpec, root: Path | None = None) -> Scenario:
    """The base scenario with ``set`` applied and the variants restricted."""
    name = spec.base
    if root is not None and (root / name).exists():
        name = str(root / name)
    try:
        base = load_scenario(name)
    except ScenarioError as err:
        raise SweepSpecError(f"base: {err}") from None
    if spec.variants is not None:
        unknown = [v for v in spec.variants if v not in base.variants]
        if unknown or not spec.variants:
            raise SweepSpecError(f"variants: {unknown or '[]'} not among the base scenario's "
                                 f"{sorted(base.variants)}")
    if spec.set:
        base = _apply(base, spec.set, lambda k: f"set.{k}")
    if spec.variants is not None:
        base = base.replace(variants={v: base.variants[v].model_dump(by_alias=True)
                                      for v in spec.variants})
    return base


def expand(spec: SweepSpec, root: Path | None = None) -> list[Point]:
    """Every point of the spec, resolved and validated (nothing runs)."""
    base = resolve_base(spec, root)
    points = []
    for i, values in enumerate(expand_values(spec)):
        if spec.mode == "list":
            def where(k, _i=i):
                return f"points.{_i}.{k}"
        else:
            def where(k):
                return f"axes.{k}"
        changes = {k: v for k, v in values.items() if not k.startswith(META)}
        try:
            sc = _apply(base, changes, where) if changes else base
        except SweepSpecError:
            # find the axis that is wrong on its own, so that the error names it
            for key, value in changes.items():
                _apply(base, {key: value}, where)
            raise
        points.append(Point(i, values, sc, point_hash(sc)))
    return points


# ----------------------------------------------------------------------------- running


def run_point(scenario_json: str, save_traces: bool = False) -> dict[str, Any]:
    """Run one point (``simulate`` + ``compute_metrics``) in whatever process calls it.

    Takes the resolved scenario as JSON (small, picklable, executor-agnostic). Returns
    ``{"status", "metrics", "message", "point_wall_time_s", "traces"}``: ``status`` is
    ``"ok"``, ``"diverged"`` or ``"failed"`` (an exception, its text in ``message``);
    ``traces`` is the Dataset when `save_traces`, else None.
    """
    t0 = time.perf_counter()
    from .analysis.metrics import compute_metrics
    from .engine.runner import simulate
    from .scenario import parse_scenario

    try:
        sc = parse_scenario(json.loads(scenario_json))
        ds = simulate(sc)
        _raise_if_interrupted(ds)
        metrics = compute_metrics(ds)
        status, message = metrics["status"], ""
    except Exception as err:  # recorded with its reason, never silently dropped
        return {"status": "failed", "metrics": None, "message": f"{type(err).__name__}: {err}",
                "point_wall_time_s": time.perf_counter() - t0, "traces": None}
    return {"status": status, "metrics": metrics, "message": message,
            "point_wall_time_s": time.perf_counter() - t0,
            "traces": ds if save_traces else None}


def _scenario_json(sc: Scenario) -> str:
    """JSON that round-trips every value (``end_s = inf`` as ``Infinity``, not null)."""
    return json.dumps(sc.model_dump(by_alias=True))


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _write_result(out: Path, point: Point, result: Mapping[str, Any]) -> bytes:
    """Write the point's file (and traces); returns the JSON written."""
    from . import __version__

    if result.get("traces") is not None:
        tr = out / "traces" / f"{point.hash}.nc"
        tmp = tr.with_name(f".{tr.name}.{os.getpid()}.tmp")
        result["traces"].to_netcdf(tmp, engine="h5netcdf")
        os.replace(tmp, tr)
    rec = {"hash": point.hash, "version": __version__, "values": point.values,
           "status": result["status"], "message": result["message"],
           "point_wall_time_s": result["point_wall_time_s"], "metrics": result["metrics"],
           "scenario": point.scenario.model_dump(by_alias=True)}
    blob = json.dumps(rec, indent=1, default=str).encode()
    _atomic_write(out / "points" / f"{point.hash}.json", blob)
    return blob


def _read_result(out: Path, point: Point) -> dict[str, Any] | None:
    p = out / "points" / f"{point.hash}.json"
    if not p.exists():
        return None
    try:
        return json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return None  # unreadable: run again


def _worker_env() -> None:
    """Make spawned workers import this hydroftc (and keep numba single-threaded)."""
    src = str(Path(__file__).resolve().parent.parent)
    pp = os.environ.get("PYTHONPATH", "")
    if src not in pp.split(os.pathsep):
        os.environ["PYTHONPATH"] = src + (os.pathsep + pp if pp else "")
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")


def _default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover (not Linux)
        return max(1, os.cpu_count() or 1)


#: The local executors: ``"threads"`` (default: `workers` threads in the calling process
#: running the points through `hydroftc.engine.runner.iter_batch`, the compiled kernel
#: releasing the GIL; one kernel load per process) and ``"processes"`` (a spawn-context
#: process pool of `workers` processes, one point at a time each, `run_point`).
POOLS = ("threads", "processes")


def _machine_key(sc: Scenario) -> str:
    """Points with the same key share one compiled kernel (the arm's structure)."""
    return json.dumps(sc.model_dump(by_alias=True).get("arm"), sort_keys=True, default=str)


def _raise_if_interrupted(ds) -> None:
    """A run stopped by Ctrl-C (in this thread) is not a result: never record it (it would
    read as diverged and a resume would skip it); stop the sweep instead."""
    if any(v.get("status") == "interrupted" for v in json.loads(ds.attrs["status"]).values()):
        raise KeyboardInterrupt


def _finish_point(save_traces: bool) -> Callable:
    """What a batch's worker thread does with a point's Dataset: the metrics."""
    def finish(ds):
        from .analysis.metrics import compute_metrics

        _raise_if_interrupted(ds)
        metrics = compute_metrics(ds)
        return {"status": metrics["status"], "metrics": metrics, "message": "",
                "traces": ds if save_traces else None}
    return finish


def _iter_batches(todo: Sequence[Point], workers: int, save_traces: bool, method: str,
                  chunk: int | None):
    """(point, result) in completion order: the points grouped by machine (one compiled
    kernel each), each group run by `iter_batch` with `workers` threads (``chunk``
    points per call; default: the whole group for ``"threads"``, ``4 * workers`` for
    ``"prange"``, which returns a call's points together at its end)."""
    from .engine.runner import iter_batch

    groups: dict[str, list[Point]] = {}
    for p in todo:
        groups.setdefault(_machine_key(p.scenario), []).append(p)
    finish = _finish_point(save_traces)
    for pts in groups.values():
        size = chunk or (len(pts) if method == "threads" else 4 * workers)
        for a in range(0, len(pts), size):
            part = pts[a:a + size]
            it = iter_batch([p.scenario for p in part], workers=workers, method=method,
                            finish=finish)
            try:
                for i, res, sec in it:
                    if isinstance(res, BaseException):
                        res = {"status": "failed", "metrics": None,
                               "message": f"{type(res).__name__}: {res}", "traces": None}
                    yield part[i], {**res, "point_wall_time_s": sec}
            finally:
                it.close()


def _iter_local(todo: Sequence[Point], workers: int, save_traces: bool,
                pool: str = "threads", method: str = "threads", chunk: int | None = None):
    """(point, result) in completion order from the local executor (`POOLS`)."""
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    if pool not in POOLS:
        raise SweepSpecError(f"pool: {pool!r} is not one of {POOLS}")
    if pool == "threads" or workers == 1:  # in-process: no pool start-up
        yield from _iter_batches(todo, workers, save_traces, method, chunk)
        return
    _worker_env()
    ex = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"))
    finished = False
    try:
        pending = {ex.submit(run_point, _scenario_json(p.scenario),
                             save_traces): p for p in todo}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                yield pending.pop(f), f.result()
        finished = True
    finally:  # interrupted: drop the queued points, do not wait for those in flight
        ex.shutdown(wait=finished, cancel_futures=True)


def _iter_dask(todo: Sequence[Point], address: str, save_traces: bool, workers: int | None):
    """(point, result) in completion order from a Dask distributed cluster."""
    from distributed import Client, LocalCluster, as_completed

    _worker_env()
    cluster = None
    if address == "local":
        cluster = LocalCluster(n_workers=workers or 2, threads_per_worker=1,
                               processes=True, dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(address)
    try:
        futs = {}
        for p in todo:
            f = client.submit(run_point, _scenario_json(p.scenario),
                              save_traces, key=f"hydroftc-point-{p.hash}", pure=False)
            futs[f] = p
        for f in as_completed(list(futs)):
            yield futs[f], f.result()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def sweep(spec: str | Path | SweepSpec | Mapping[str, Any], out: str | Path, *,
          workers: int | None = None, dask: str | None = None, save_traces: bool = False,
          pool: str = "threads", method: str = "threads", chunk: int | None = None,
          progress: Callable[[int, int, float | None], None] | None = None,
          log: Callable[[str], None] | None = None, root: str | Path | None = None,
          ) -> SweepResult:
    """Run a sweep (resuming by default) and return its table and statistics.

    Parameters
    ----------
    spec
        A spec TOML path, a `SweepSpec` or a dict of one.
    out
        Output folder: ``sweep.json`` (manifest), ``points/``, ``runs.parquet``,
        ``stats.parquet``, ``stats.csv``; ``traces/`` with `save_traces`.
    workers
        Local executor size (default: the usable cores): threads of this process with
        ``pool="threads"``, processes with ``pool="processes"``; with ``dask="local"`` the
        number of LocalCluster workers (default 2).
    dask
        None (local executor), ``"local"`` (a LocalCluster) or a scheduler address.
    pool, method, chunk
        The local executor (`POOLS`); with threads, how `iter_batch` runs a chunk of
        points (``"threads"`` or ``"prange"``) and how many points go in one call.
    progress
        Called as ``progress(done, total, eta_s)`` after every finished point.
    log
        Called with one-line messages (skipped points, failures); default: stderr.
    """
    from . import __version__
    from .engine.runner import BATCH_METHODS

    if pool not in POOLS:
        raise SweepSpecError(f"pool: {pool!r} is not one of {POOLS}")
    if method not in BATCH_METHODS:
        raise SweepSpecError(f"method: {method!r} is not one of {BATCH_METHODS}")
    log = log or (lambda s: print(s, file=sys.stderr))
    base_root = Path(root) if root is not None else None
    if isinstance(spec, str | Path):
        spec, spec_root = load_spec(spec)
        base_root = base_root or spec_root
    elif not isinstance(spec, SweepSpec):
        spec = parse_spec(spec)
    points = expand(spec, base_root)
    out = Path(out)
    (out / "points").mkdir(parents=True, exist_ok=True)
    if save_traces:
        (out / "traces").mkdir(exist_ok=True)
    manifest = {"version": __version__, "spec": spec.model_dump(), "n_points": len(points),
                "points": [{"index": p.index, "hash": p.hash, "values": p.values}
                           for p in points]}
    _atomic_write(out / "sweep.json", json.dumps(manifest, indent=1, default=str).encode())

    records: dict[str, dict] = {}
    todo = []
    for p in points:
        rec = _read_result(out, p)
        if rec is not None and (not save_traces or (out / "traces" / f"{p.hash}.nc").exists()):
            records[p.hash] = rec
        else:
            todo.append(p)
    unique_todo = list({p.hash: p for p in todo}.values())
    skipped = len(points) - len(todo)
    log(f"sweep: {len(points)} points, {skipped} already finished (skipped), "
        f"{len(unique_todo)} to run")
    n_workers = workers if workers is not None else (None if dask else _default_workers())
    if dask:
        it = _iter_dask(unique_todo, dask, save_traces, n_workers)
    else:
        it = _iter_local(unique_todo, n_workers or 1, save_traces, pool, method, chunk)
    t0 = time.perf_counter()
    done = 0
    failed = 0
    if progress is not None:
        progress(0, len(unique_todo), None)
    for p, res in it:
        records[p.hash] = json.loads(_write_result(out, p, res))  # as a resume reads it
        done += 1
        if res["status"] == "failed":
            failed += 1
            log(f"sweep: point {p.index} ({p.hash}) failed: {res['message']}")
        if progress is not None:
            el = time.perf_counter() - t0
            progress(done, len(unique_todo), el / done * (len(unique_todo) - done))
    table = tidy_table(points, records)
    stats = group_stats(table, group_by(spec, table))
    _atomic_parquet(table, out / "runs.parquet")
    _atomic_parquet(stats, out / "stats.parquet")
    _atomic_write(out / "stats.csv", stats.to_csv(index=False).encode())
    diverged = int((table["status"] == "diverged").sum()) if len(table) else 0
    return SweepResult(table, stats, out, len(points), skipped, done, failed, diverged, points)


def _atomic_parquet(df, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    df.to_parquet(tmp, index=False)
    os.replace(tmp, path)


# ----------------------------------------------------------------------------- table


def _cell(v: Any) -> Any:
    """A table cell: scalars as they are, anything else as JSON text."""
    if v is None or isinstance(v, bool | int | float | str):
        return v
    return json.dumps(v, sort_keys=True, default=str)


def flatten_metrics(vm: Mapping[str, Any], joints: Sequence[str]) -> dict[str, Any]:
    """One variant's metrics as flat columns: per-joint lists become ``<key>_<joint>``."""
    row: dict[str, Any] = {}
    for k, v in vm.items():
        if k in ("label",):
            continue
        if isinstance(v, list) and len(v) == len(joints) and \
                all(x is None or isinstance(x, int | float) for x in v):
            for j, x in zip(joints, v, strict=True):
                row[f"{k}_{j}"] = x
        else:
            row[k] = _cell(v)
    return row


def tidy_table(points: Sequence[Point], records: Mapping[str, Mapping[str, Any]]):
    """One row per (point, variant), in point order; swept values first."""
    import pandas as pd

    rows = []
    for p in points:
        rec = records.get(p.hash)
        if rec is None:
            continue
        base = {"point": p.index, "hash": p.hash, **{k: _cell(v) for k, v in p.values.items()},
                "t_end": p.scenario.time.t_end}
        m = rec.get("metrics")
        if rec["status"] == "failed" or m is None:
            for v in p.scenario.variants:
                rows.append({**base, "variant": v, "status": "failed",
                             "message": rec.get("message", ""),
                             "point_wall_time_s": rec.get("point_wall_time_s")})
            continue
        for v, vm in m["variants"].items():
            rows.append({**base, "variant": v, **flatten_metrics(vm, m.get("joints", [])),
                         "point_wall_time_s": rec.get("point_wall_time_s")})
    df = pd.DataFrame(rows)
    for col in df.columns:  # parquet needs one type per column
        if df[col].dtype == object:
            vals = [x for x in df[col] if x is not None and not (isinstance(x, float)
                                                                  and math.isnan(x))]
            if vals and not all(isinstance(x, str) for x in vals) and \
                    not all(isinstance(x, int | float) and not isinstance(x, bool)
                            for x in vals) and not all(isinstance(x, bool) for x in vals):
                df[col] = [None if x is None else str(x) for x in df[col]]
            elif vals and all(isinstance(x, int | float) and not isinstance(x, bool)
                              for x in vals):
                df[col] = pd.to_numeric(df[col], errors="coerce").astype(float)
    return df


def group_by(spec: SweepSpec, table) -> list[str]:
    """The grouping columns: the spec's ``group_by``, else the variant and list axes."""
    if spec.group_by is not None:
        missing = [c for c in spec.group_by if c not in table.columns]
        if missing:
            raise SweepSpecError(f"group_by: {missing} are not columns of the table")
        cols = list(spec.group_by)
    else:
        cols = [a for a, v in spec.axes.items() if isinstance(v, list)] \
            if spec.mode == "grid" else []
    return ["variant"] + [c for c in cols if c != "variant"]


# ----------------------------------------------------------------------------- statistics


def binomial_ci(k: int, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval (95 % by default) of a rate ``k / n``; (nan, nan) for n = 0."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    den = 1 + z * z / n
    c = (p + z * z / (2 * n)) / den
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (max(0.0, c - h), min(1.0, c + h))


def bootstrap_ci(x: np.ndarray, *, n_boot: int = 1000, level: float = 0.95,
                 seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean (seeded, so tables are reproducible)."""
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return (math.nan, math.nan)
    if x.size == 1:
        return (float(x[0]), float(x[0]))
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, x.size, (n_boot, x.size))].mean(axis=1)
    a = (1 - level) / 2
    return (float(np.quantile(means, a)), float(np.quantile(means, 1 - a)))


#: Per-run events whose rate gets a binomial (Wilson) interval: name -> column, test.
RATE_EVENTS: dict[str, tuple[str, Callable[[Any], bool]]] = {
    "diverged_rate": ("status", lambda s: s == "diverged"),
    "failed_rate": ("status", lambda s: s == "failed"),
    "missed_detection_rate": ("missed_detections_total", lambda v: v is not None and v > 0),
    "false_alarm_run_rate": ("false_alarms_total", lambda v: v is not None and v > 0),
}


def group_stats(table, by: Iterable[str]):
    """Long-format statistics per group and metric.

    Columns: the group keys, ``metric``, ``n`` (finite values), ``mean``, ``std`` (ddof 1),
    ``p05``, ``p50``, ``p95``, ``ci_low``, ``ci_high``, ``ci``: numeric metrics get a
    bootstrap interval of the mean; the rates in `RATE_EVENTS` (fraction of runs) a Wilson
    interval, with ``n`` the runs counted.
    """
    import pandas as pd

    by = [b for b in by if b in table.columns]
    if table.empty:
        return pd.DataFrame(columns=[*by, "metric", "n", "mean", "std", "p05", "p50", "p95",
                                     "ci_low", "ci_high", "ci"])
    skip = set(by) | {"point", "hash", *TIMING_COLUMNS}
    numeric = [c for c in table.columns if c not in skip
               and pd.api.types.is_numeric_dtype(table[c]) and not
               pd.api.types.is_bool_dtype(table[c])]
    rows = []
    for key, g in table.groupby(by, sort=True, dropna=False):
        key = key if isinstance(key, tuple) else (key,)
        head = dict(zip(by, key, strict=True))
        for c in numeric:
            x = g[c].to_numpy(float)
            x = x[np.isfinite(x)]
            if x.size == 0:
                continue
            lo, hi = bootstrap_ci(x)
            rows.append({**head, "metric": c, "n": int(x.size), "mean": float(x.mean()),
                         "std": float(x.std(ddof=1)) if x.size > 1 else math.nan,
                         "p05": float(np.quantile(x, 0.05)), "p50": float(np.median(x)),
                         "p95": float(np.quantile(x, 0.95)), "ci_low": lo, "ci_high": hi,
                         "ci": "bootstrap95"})
        for name, (col, test) in RATE_EVENTS.items():
            if col not in g.columns:
                continue
            vals = [None if (isinstance(v, float) and math.isnan(v)) else v for v in g[col]]
            if col != "status":
                vals = [v for v in vals if v is not None]
            n = len(vals)
            k = sum(1 for v in vals if test(v))
            lo, hi = binomial_ci(k, n)
            rows.append({**head, "metric": name, "n": n, "mean": k / n if n else math.nan,
                         "std": math.nan, "p05": math.nan, "p50": math.nan, "p95": math.nan,
                         "ci_low": lo, "ci_high": hi, "ci": "wilson95"})
    return pd.DataFrame(rows)


def compare_tables(a, b) -> bool:
    """Do two sweep tables agree in everything but the timing columns?"""
    cols = [c for c in a.columns if c not in TIMING_COLUMNS]
    if sorted(cols) != sorted(c for c in b.columns if c not in TIMING_COLUMNS):
        return False
    with contextlib.suppress(Exception):
        import pandas.testing as pdt

        pdt.assert_frame_equal(a[cols].reset_index(drop=True), b[cols].reset_index(drop=True))
        return True
    return False

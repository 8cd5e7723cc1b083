"""The ``hydroftc`` command (contract in ARCHITECTURE.md): list, run, analyze, report, schema,
sweep, bench, cache.

Exit codes: 0 success; 2 invalid input (one line naming the field, no traceback);
3 a run diverged (recorded in metrics.json, results kept); 130 interrupted (Ctrl-C: the
rows simulated so far are kept, marked ``interrupted``).
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import typer

from ._version import __version__
from .scenario import Scenario, ScenarioError, list_scenarios, load_scenario, scenario_warnings

EXIT_CODES = ("Exit codes: 0 success; 2 invalid input (one line naming the field); "
              "3 a run diverged (recorded in metrics.json); 130 interrupted (Ctrl-C, the rows "
              "so far are kept).")

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Sensor-fault estimation and fault-tolerant control of hydraulic arms.\n\n"
                  + EXIT_CODES)

EXIT_INVALID, EXIT_DIVERGED, EXIT_INTERRUPTED = 2, 3, 130


def _version(value: bool):
    if value:
        typer.echo(f"hydroftc {__version__}")
        raise typer.Exit(0)


@app.callback()
def _main(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True,
                                       help="print the version and exit")):
    """Sensor-fault estimation and fault-tolerant control of hydraulic arms."""


def _fail(msg: str, code: int = EXIT_INVALID):
    typer.echo(f"error: {' '.join(str(msg).split())}", err=True)
    raise typer.Exit(code)


def _load(name: str) -> Scenario:
    try:
        return load_scenario(name)
    except ScenarioError as err:
        _fail(str(err))


@app.command("list")
def list_cmd():
    """The bundled scenarios, one per line, name first, then the variants."""
    for name, desc in list_scenarios():
        variants = ", ".join(load_scenario(name).variants)
        typer.echo(f"{name}\tvariants: {variants}\t{desc}")


class _Progress:
    """A rich bar on a terminal; otherwise one line on stderr every ``every_s`` seconds
    (and at the end of each variant); nothing with ``--quiet``."""

    def __init__(self, quiet: bool, every_s: float = 5.0):
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self.every_s = every_s
        self._bar = None

    def __enter__(self):
        if not self.quiet and self.tty:
            from rich.progress import Progress

            self._bar = Progress(transient=True)
            self._bar.__enter__()
        return self

    def __exit__(self, *exc):
        if self._bar is not None:
            self._bar.__exit__(*exc)

    def callback(self, label: str, t_end: float):
        if self.quiet:
            return None
        if self._bar is not None:
            task = self._bar.add_task(label, total=1.0)
            return lambda f: self._bar.update(task, completed=f)
        state = {"last": time.monotonic(), "done": False}

        def report(f: float):
            now = time.monotonic()
            if state["done"]:
                return
            if now - state["last"] >= self.every_s or f >= 1.0:
                state["last"], state["done"] = now, f >= 1.0
                typer.echo(f"{label}: {100 * f:.0f} % (t = {f * t_end:.4g} of {t_end:g} s)",
                           err=True)
        return report

    def note(self, text: str):
        if not self.quiet:
            typer.echo(text, err=True)


def _check_outdir(outdir: Path) -> None:
    if outdir.exists() and not outdir.is_dir():
        _fail(f"--out: {str(outdir)!r} exists and is not a directory")
    try:
        outdir.mkdir(parents=True, exist_ok=True)
        fd, probe = __import__("tempfile").mkstemp(prefix=".probe", dir=outdir)
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        _fail(f"--out: cannot write into {str(outdir)!r} ({err.strerror or err})")


def _default_outdir(sc: Scenario) -> Path:
    # the name is an identifier (scenario.Name), so this stays below out/
    out = Path("out") / sc.name
    if Path("out").resolve() not in out.resolve().parents:  # defence in depth
        _fail(f"name: {sc.name!r} does not give a folder inside out/")
    return out


@app.command(help="Run SCENARIO (bundled name or TOML file): results.nc, metrics.json, "
             "scenario.toml, figures/ (and report.html with --report).\n\n" + EXIT_CODES)
def run(ctx: typer.Context, scenario: str,
        out: Path = typer.Option(None, "--out", help="output folder (default out/<name>)"),
        dt: float = typer.Option(None, "--dt", help="plant step, s"),
        t_end: float = typer.Option(None, "--t-end", help="horizon, s"),
        variant: str = typer.Option(None, "--variant", help="run only this variant"),
        no_plots: bool = typer.Option(False, "--no-plots", help="skip the figures"),
        report: bool = typer.Option(False, "--report", help="also write report.html"),
        quiet: bool = typer.Option(False, "--quiet", "-q", help="no progress output"),
        max_output_gib: float = typer.Option(
            2.0, "--max-output-gib", envvar="HYDROFTC_MAX_OUTPUT_GIB",
            help="refuse runs whose output would exceed this size (GiB)"),
        max_run_hours: float = typer.Option(
            12.0, "--max-run-hours", envvar="HYDROFTC_MAX_RUN_HOURS",
            help="refuse runs estimated to take longer (hours)")):
    try:
        code = _run(scenario, out, dt, t_end, variant, no_plots, report, quiet,
                    max_output_gib, max_run_hours, _command_line(ctx))
    except KeyboardInterrupt:
        typer.echo("interrupted; the output folder holds no finished run (no metrics.json; "
                   "files are written atomically)", err=True)
        raise typer.Exit(EXIT_INTERRUPTED) from None
    if code:
        raise typer.Exit(code)


def _command_line(ctx) -> list[str]:
    """``hydroftc <command> ARGS --option value ...`` as given (also when called in-process,
    where sys.argv is someone else's): the arguments and the options not left at default."""
    argv = ["hydroftc", ctx.info_name or ""]
    for param in ctx.command.params:
        src = ctx.get_parameter_source(param.name)
        if getattr(src, "name", "") not in ("COMMANDLINE", "ENVIRONMENT"):
            continue
        value = ctx.params[param.name]
        if param.param_type_name == "argument":
            argv.append(str(value))
        elif getattr(param, "is_flag", False):
            argv += [param.opts[0]] if value else []
        else:
            argv += [param.opts[0], str(value)]
    return argv


def _run(scenario, out, dt, t_end, variant, no_plots, report, quiet, max_output_gib,
         max_run_hours, argv) -> int:
    import tomli_w

    from .analysis.metrics import compute_metrics, summary_table
    from .engine.runner import build_setup, run_variant, to_dataset, with_time
    from .outputs import (
        COMPILE_SECONDS,
        estimate_run,
        kernel_is_cached,
        provenance,
        write_json_atomic,
        write_netcdf_atomic,
        write_text_atomic,
    )

    for opt, v in (("--max-output-gib", max_output_gib), ("--max-run-hours", max_run_hours)):
        if not v > 0:
            _fail(f"{opt}: must be > 0, got {v:g}")
    sc = _load(scenario)
    try:
        sc = with_time(sc, dt=dt, t_end=t_end)  # a new dt keeps the control period
        if variant is not None and variant not in sc.variants:
            raise ScenarioError(f"--variant: {variant!r} is not one of {sorted(sc.variants)}")
        if variant is not None:  # the saved scenario records this variant only
            sc = sc.replace(variants={variant: sc.variants[variant].model_dump()})
    except (ScenarioError, ValueError) as err:
        _fail(str(err))
    est = estimate_run(sc)
    if est["output_bytes"] > max_output_gib * 2**30 or est["seconds"] > max_run_hours * 3600:
        _fail(f"time: the run is too large: {est.text()}; the limits are "
              f"{max_output_gib:g} GiB (--max-output-gib) and {max_run_hours:g} h "
              "(--max-run-hours); shorten t_end or raise dt / save_every")
    try:
        setup = build_setup(sc, variant=variant)
    except (ScenarioError, ValueError) as err:
        _fail(str(err))
    outdir = out if out is not None else _default_outdir(sc)
    _check_outdir(outdir)
    warnings = scenario_warnings(sc)
    for w in warnings:
        typer.echo(f"warning: {w}", err=True)
    with contextlib.suppress(FileNotFoundError):  # no stale 'finished' marker during the run
        (outdir / "metrics.json").unlink()
    results = {}
    interrupted = None
    with _Progress(quiet) as prog:
        if est["seconds"] > 30:
            prog.note(f"estimate: {est.text()}")
        if not kernel_is_cached():
            prog.note("compiling the simulation kernel (first run only, about "
                      f"{COMPILE_SECONDS} s)")
        for name in setup.inputs:
            r = run_variant(setup, name, prog.callback(f"{sc.name}:{name}", sc.time.t_end))
            results[name] = r
            if r["status"] == "interrupted":
                interrupted = (name, r["time"])
                break
    scenario_toml = tomli_w.dumps(_toml_ready(sc.model_dump(by_alias=True, exclude_none=True)))
    prov = provenance(scenario_toml, seeds={"noise.seed": sc.noise.seed}, argv=argv)
    status = "interrupted" if interrupted else (
        "ok" if all(r["status"] == "ok" for r in results.values()) else "diverged")
    ds = to_dataset(setup, results)
    ds.attrs.update(run_status=status, warnings=json.dumps(warnings),
                    provenance=json.dumps(prov), hydroftc_version=prov["hydroftc_version"],
                    git_commit=prov["git_commit"] or "", command=prov["command"])
    if interrupted:
        ds.attrs.update(interrupted_variant=interrupted[0], interrupted_time_s=interrupted[1])
    write_netcdf_atomic(ds, outdir / "results.nc")
    write_text_atomic(outdir / "scenario.toml", scenario_toml)
    metrics = compute_metrics(ds)
    for name, r in results.items():
        if r["status"] == "interrupted":
            metrics["variants"][name]["status"] = "interrupted"
            metrics["variants"][name]["interrupted_time_s"] = r["time"]
    metrics["status"] = status if status != "ok" else metrics["status"]
    if interrupted:
        metrics["interrupted"] = {"variant": interrupted[0], "time_s": interrupted[1],
                                  "not_run": [v for v in setup.inputs if v not in results]}
    metrics["warnings"] = warnings
    metrics["provenance"] = prov  # with the resolved scenario (TOML text)
    if not no_plots and not interrupted:
        from .plots import save_figures

        save_figures(ds, outdir / "figures")
    if report and not interrupted:
        from .report import write_report

        write_report(outdir, ds=ds, metrics=metrics)
    write_json_atomic(outdir / "metrics.json", metrics)  # last: marks a finished output
    if interrupted:
        typer.echo(f"interrupted at t = {interrupted[1]:.4g} s in variant {interrupted[0]}; "
                   f"the rows so far are in {outdir}", err=True)
        return EXIT_INTERRUPTED
    typer.echo(summary_table(metrics))
    typer.echo(f"results in {outdir}")
    if metrics["status"] != "ok":
        for name, r in results.items():
            if r["status"] != "ok":
                typer.echo(f"variant {name} diverged: {r['message']}", err=True)
        return EXIT_DIVERGED
    return 0


@app.command("report")
def report_cmd(out_dir: Path = typer.Argument(..., help="a run, sweep or benchmark folder")):
    """Write OUT_DIR/report.html: one self-contained page (works offline)."""
    try:
        from .report import ReportError, write_report
    except ImportError as err:
        _fail(f"report: needs the optional extra 'report' (pip install hydroftc[report]): {err}")
    if not out_dir.is_dir():
        _fail(f"OUT_DIR: {str(out_dir)!r} is not a directory")
    try:
        path = write_report(out_dir)
    except ReportError as err:
        _fail(str(err))
    typer.echo(f"report in {path}")


@app.command()
def schema(as_json: bool = typer.Option(False, "--json", help="print the JSON schema")):
    """The scenario reference: every field, its type, unit, default and equation
    (docs/scenario-reference.md is this output)."""
    from .reference import scenario_reference, scenario_schema

    if as_json:
        typer.echo(json.dumps(scenario_schema(), indent=2))
    else:
        typer.echo(scenario_reference())


def _toml_ready(obj):
    if isinstance(obj, dict):
        return {k: _toml_ready(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_toml_ready(v) for v in obj]
    return obj


@app.command()
def analyze(scenario: str, as_json: bool = typer.Option(False, "--json",
                                                         help="print the JSON report"),
            mass_uncertainty: float = typer.Option(
                0.10, "--mass-uncertainty",
                help="slow-fault limit: each link's mass and inertia +- this fraction"),
            com_uncertainty: float = typer.Option(
                0.0, "--com-uncertainty",
                help="slow-fault limit: each COM coordinate +- this, m"),
            leakage_factor: float = typer.Option(
                2.0, "--leakage-factor",
                help="slow-fault limit: plant leakage up to this factor (not in the torque "
                     "balance: reported, no effect)"),
            wall_stiffness_uncertainty: float = typer.Option(
                0.20, "--wall-stiffness-uncertainty",
                help="slow-fault limit: wall stiffness +- this fraction (scenarios with a wall)"),
            wall_offset_uncertainty: float = typer.Option(
                0.0, "--wall-offset-uncertainty",
                help="slow-fault limit: wall position +- this along its normal, m"),
            window: float = typer.Option(
                None, "--window",
                help="slow-fault limit over every window of this length, s (default: the "
                     "whole path)"),
            pressure_noise: float = typer.Option(
                None, "--pressure-noise",
                help="slow-fault limit with this pressure-sensor noise, Pa (default: the "
                     "scenario's noise.pressure_Pa; 0: noise-free only)")):
    """Stability (A1, A2, Lyapunov, bounds) and observability at the scenario's poses, and
    the slow encoder-fault limit set by model error (docs/estimators.md).

    Angles are in deg in the text and in the JSON (``q_deg``, ``limit_deg``); ``units`` in
    the JSON gives the unit of every quantity. Contact is analysed only when the scenario
    has a wall."""
    from .analysis import analyze as run_analysis
    from .analysis import format_report
    from .analysis.limits import Uncertainty, format_limit, scenario_limit
    from .analysis.scenario_inputs import analysis_inputs

    sc = _load(scenario)
    try:
        arm, poses, gains, kw = analysis_inputs(sc)
        report = run_analysis(arm, poses, gains, **kw)
    except (ScenarioError, ValueError) as err:
        _fail(str(err))
    if not sc.environment.enabled:
        report = _without_contact(report)
    opts = (("--mass-uncertainty", mass_uncertainty), ("--com-uncertainty", com_uncertainty),
            ("--leakage-factor", leakage_factor),
            ("--wall-stiffness-uncertainty", wall_stiffness_uncertainty),
            ("--wall-offset-uncertainty", wall_offset_uncertainty))
    for opt, v in opts:
        if not (np.isfinite(v) and v >= 0):
            _fail(f"{opt}: must be finite and >= 0, got {v:g}")
    if pressure_noise is not None and not (np.isfinite(pressure_noise) and pressure_noise >= 0):
        _fail(f"--pressure-noise: must be finite and >= 0, got {pressure_noise:g}")
    if window is not None and not (np.isfinite(window) and window > 0):
        _fail(f"--window: must be > 0 s, got {window:g}")
    try:
        unc = Uncertainty(mass_rel=mass_uncertainty, com_m=com_uncertainty,
                          leakage_scale=leakage_factor,
                          wall_stiffness_rel=wall_stiffness_uncertainty,
                          wall_offset_m=wall_offset_uncertainty)
        report["slow_fault_limit"] = scenario_limit(sc, unc, window_s=window,
                                                    pressure_noise_Pa=pressure_noise)
    except (ScenarioError, ValueError) as err:
        _fail(str(err))
    text_extra = "\n" + format_limit(report["slow_fault_limit"])
    if sc.trajectory.mode == "task" and sc.environment.enabled:
        from .analysis.impedance import force_loop

        im = sc.impedance
        fl = force_loop(im.D, im.B, im.K, im.KP, im.KI, sc.environment.stiffness_N_per_m)
        report["impedance_force_loop"] = fl
        verdict = "stable" if fl["stable"] else "UNSTABLE"
        text_extra += (f"\nImpedance force loop (2)-(3) on the wall, perfect inner loop: {verdict}; "
                      f"Routh margin B(K+KP Ke)/(D KI Ke) = {fl['routh_margin']:.3g} "
                      f"(> 1 needed), slowest root real part {fl['max_real']:.3g} 1/s.")
        paper = force_loop(10.0, 100.0, 500.0, 4.0, 60.0, 5000.0)
        text_extra += (f"\nWith the paper's printed gains (B = 100) the margin is "
                       f"{paper['routh_margin']:.3g}: "
                       + ("stable." if paper["stable"] else "unstable."))
    if as_json:
        from .analysis.units import with_units

        typer.echo(json.dumps(with_units(report), indent=2))
    else:
        typer.echo(format_report(report) + text_extra)


def _without_contact(report):
    """The report without its contact mode (a scenario with no wall has no contact)."""
    out = {}
    for k, v in report.items():
        if k in ("contact", "contact_force", "in_contact", "touching", "penetration"):
            continue
        if isinstance(v, dict):
            out[k] = _without_contact(v)
        elif isinstance(v, list):
            out[k] = [_without_contact(x) if isinstance(x, dict) else x for x in v]
        else:
            out[k] = v
    return out


@app.command("sweep")
def sweep_cmd(spec: Path,
              out: Path = typer.Option(..., "--out", help="output folder (resumes there)"),
              workers: int = typer.Option(None, "--workers", help="local executor size "
                                          "(default: the cores): threads of this process "
                                          "(--pool threads) or processes; Dask "
                                          "LocalCluster workers"),
              pool: str = typer.Option("threads", "--pool",
                                       help="local executor: threads (one process, the "
                                            "kernel runs without the GIL) or processes "
                                            "(a spawn pool)"),
              dask: str = typer.Option(None, "--dask", help="scheduler address, or 'local' "
                                       "for a LocalCluster"),
              save_traces: bool = typer.Option(False, "--save-traces",
                                               help="also write traces/<hash>.nc per point")):
    """Run a sweep SPEC.toml: points/<hash>.json, runs.parquet, stats.parquet/.csv."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    from .sweeps import SweepSpecError, sweep

    if workers is not None and workers < 1:
        _fail("--workers: must be >= 1")
    with Progress(*Progress.get_default_columns()[:-1], MofNCompleteColumn(), BarColumn(),
                  TimeRemainingColumn(), transient=False) as bar:
        task = bar.add_task("sweep", total=None)

        def prog(done, total, eta):
            bar.update(task, completed=done, total=total)

        try:
            res = sweep(spec, out, workers=workers, dask=dask, save_traces=save_traces,
                        pool=pool, progress=prog,
                        log=lambda m: bar.console.print(m, markup=False))
        except SweepSpecError as err:
            _fail(str(err))
        except KeyboardInterrupt:
            typer.echo("interrupted: finished points are kept; run again to resume", err=True)
            raise typer.Exit(130) from None
    typer.echo(f"{res.total} points: {res.skipped} skipped (already finished), {res.ran} run, "
               f"{res.failed} failed, {res.diverged} diverged rows; table in {out}/runs.parquet")


bench_app = typer.Typer(no_args_is_help=True, help="Benchmarks: the sensor-fault catalogue.")
app.add_typer(bench_app, name="bench")


@bench_app.command("faults")
def bench_faults_cmd(
        out: Path = typer.Option(..., "--out", help="output folder (resumes there)"),
        machine: str = typer.Option("case1", "--machine",
                                    help="bundled scenario name (case1, case2, "
                                         "excavator_free, excavator_contact, six_dof) or "
                                         "a scenario TOML file: its active joints carry "
                                         "the faults; contact machines (task mode, wall) "
                                         "run the force classes"),
        runs: int = typer.Option(20, "--runs", help="runs per fault class"),
        seed: int = typer.Option(0, "--seed", help="seed of the catalogue generator"),
        t_end: float = typer.Option(None, "--t-end", help="horizon of every run, s"),
        estimator: list[str] = typer.Option(
            None, "--estimator",
            help="estimator variant to run (repeatable; default: paper_eso, jump_hold, "
                 "gravity_ekf, hybrid): a benchmark variant (paper_eso_oracle: the paper's "
                 "ESO at the true state, an oracle) or any registered estimator"),
        workers: int = typer.Option(None, "--workers",
                                    help="local executor size (threads; see sweep --pool)"),
        pool: str = typer.Option("threads", "--pool", help="local executor: threads or "
                                                            "processes"),
        dask: str = typer.Option(None, "--dask", help="scheduler address or 'local'"),
        set_: list[str] = typer.Option(None, "--set",
                                       help="KEY=VALUE dot path set in every run after the "
                                            "draws, e.g. noise.encoder_deg=0.05 (repeat)"),
        classes: list[str] = typer.Option(None, "--class",
                                          help="only this fault class (repeat)"),
        ranges: Path = typer.Option(None, "--ranges",
                                    help="TOML file overriding the per-class parameter "
                                         "ranges, the nuisance axes, the onset window and "
                                         "the classes (docs/benchmark.md)")):
    """The sensor-fault catalogue on a machine and its scoreboard (estimator x class)."""
    from .bench import bench_faults, load_machine, load_ranges
    from .sweeps import SweepSpecError

    if runs < 1:
        _fail("--runs: must be >= 1")
    overrides = {}
    for item in set_ or []:
        key, sep, val = item.partition("=")
        if not sep or not key:
            _fail(f"--set: {item!r} is not KEY=VALUE")
        try:
            overrides[key] = json.loads(val)
        except json.JSONDecodeError:
            overrides[key] = val
    try:  # the machine and the ranges file are checked before anything runs
        mach = load_machine(machine)
        rg = load_ranges(ranges) if ranges is not None else None
        res = bench_faults(out, machine=mach, runs=runs, seed=seed, t_end=t_end,
                           estimators=estimator or None, workers=workers, pool=pool,
                           dask=dask, log=lambda m: typer.echo(m, err=True),
                           overrides=overrides or None,
                           classes=list(classes) if classes else None, ranges=rg)
    except (SweepSpecError, ScenarioError, ValueError) as err:
        _fail(str(err))
    typer.echo(res.markdown)
    typer.echo(f"scoreboard in {out}/scoreboard.csv, heatmap in {out}/heatmap.png")


cache_app = typer.Typer(no_args_is_help=True,
                        help="The cache of generated modules and their numba code "
                             "($HYDROFTC_CACHE/engine, default ~/.cache/hydroftc/engine).")
app.add_typer(cache_app, name="cache")


def _when(t: float) -> str:
    stamp = time.strftime("%Y-%m-%d %H:%M", time.localtime(t))
    return f"{stamp} ({(time.time() - t) / 86400:.1f} days ago)"


def _cache_summary():
    """One line: the folder, its modules and their size; returns the modules (LRU first)."""
    from .engine.cache import cache_dir, cached_modules
    from .outputs import _human_bytes

    mods = cached_modules()
    with_py = sum(m.py is not None for m in mods)
    line = f"{cache_dir()}: {with_py} modules, {_human_bytes(sum(m.size for m in mods))}"
    if len(mods) > with_py:
        line += f" (and numba files of {len(mods) - with_py} modules without their .py)"
    typer.echo(line)
    return mods


def _cache_remove(remove, dry_run: bool) -> None:
    """Run ``remove(dry_run)`` (`prune_cache` or `clear_cache`): one line per module it
    removes (name, size, last use), a total, then the folder after."""
    from .engine.cache import cached_modules
    from .outputs import _human_bytes

    before = {m.name: m for m in cached_modules()}
    try:
        paths = remove(dry_run)
    except OSError as err:
        _fail(f"cache: {err}")
    names = {p.name.partition(".")[0] for p in paths if not p.name.startswith(".")}
    gone = sorted((before[n] for n in names & set(before)), key=lambda m: m.last_use)
    for m in gone:
        typer.echo(f"{m.name}\t{_human_bytes(m.size)}\tlast used {_when(m.last_use)}")
    tmp = sum(p.name.startswith(".") for p in paths)
    typer.echo(f"{'would remove' if dry_run else 'removed'} {len(gone)} modules "
               f"({_human_bytes(sum(m.size for m in gone))}, {len(paths) - tmp} files)"
               + (f" and {tmp} stale temporary files" if tmp else ""))
    _cache_summary()


@cache_app.command("info")
def cache_info_cmd():
    """The cache folder, its modules, their size (numba's files included), last uses."""
    mods = _cache_summary()
    if mods:
        typer.echo(f"least recently used: {_when(mods[0].last_use)}")
        typer.echo(f"most recently used: {_when(mods[-1].last_use)}")


@cache_app.command("prune")
def cache_prune_cmd(
        max_age_days: float = typer.Option(30.0, "--max-age-days",
                                           help="remove the modules not used for this many "
                                                "days"),
        max_gb: float = typer.Option(2.0, "--max-gb",
                                     help="then the least recently used ones while the "
                                          "folder exceeds this size, GiB"),
        dry_run: bool = typer.Option(False, "--dry-run",
                                     help="list what would go, remove nothing")):
    """Remove the old generated modules and their numba files.

    Done automatically, with the defaults, when a run writes a new module
    (HYDROFTC_CACHE_PRUNE=0 turns that off)."""
    from .engine.cache import prune_cache

    for opt, v in (("--max-age-days", max_age_days), ("--max-gb", max_gb)):
        if not (np.isfinite(v) and v >= 0):
            _fail(f"{opt}: must be finite and >= 0, got {v:g}")
    _cache_remove(lambda dry: prune_cache(max_age_days, int(max_gb * 2**30), dry), dry_run)


@cache_app.command("clear")
def cache_clear_cmd(dry_run: bool = typer.Option(False, "--dry-run",
                                                 help="list what would go, remove nothing")):
    """Remove every generated module and its numba files.

    They are rebuilt on use: a compile of about a minute per arm structure."""
    from .engine.cache import clear_cache

    _cache_remove(clear_cache, dry_run)


if __name__ == "__main__":
    app()

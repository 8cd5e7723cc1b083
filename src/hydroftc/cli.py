"""The ``hydroftc`` command (contract in ARCHITECTURE.md): list, run, analyze, sweep, bench.

Exit codes: 0 success; 2 invalid input (one line naming the field, no traceback);
3 a run diverged (recorded in metrics.json, results kept).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import typer

from .scenario import Scenario, ScenarioError, list_scenarios, load_scenario

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="Sensor-fault estimation and fault-tolerant control of hydraulic arms.")


def _fail(msg: str, code: int = 2):
    typer.echo(f"error: {msg}", err=True)
    raise typer.Exit(code)


def _load(name: str) -> Scenario:
    try:
        return load_scenario(name)
    except ScenarioError as err:
        _fail(str(err))


@app.command("list")
def list_cmd():
    """The bundled scenarios, one per line, name first."""
    for name, desc in list_scenarios():
        typer.echo(f"{name}\t{desc}")


@app.command()
def run(scenario: str,
        out: Path = typer.Option(None, "--out", help="output folder (default out/<name>)"),
        dt: float = typer.Option(None, "--dt", help="plant step, s"),
        t_end: float = typer.Option(None, "--t-end", help="horizon, s"),
        variant: str = typer.Option(None, "--variant", help="run only this variant"),
        no_plots: bool = typer.Option(False, "--no-plots", help="skip the figures")):
    """Run SCENARIO (bundled name or TOML file): results.nc, metrics.json, scenario.toml,
    figures/."""
    import tomli_w
    from rich.progress import Progress

    from .analysis.metrics import compute_metrics, summary_table
    from .simulate.runner import build_setup, run_variant, to_dataset

    sc = _load(scenario)
    try:
        setup = build_setup(sc, dt=dt, t_end=t_end, variant=variant)
        sc = setup.scenario
    except (ScenarioError, ValueError) as err:
        _fail(str(err))
    outdir = out if out is not None else Path("out") / sc.name
    outdir.mkdir(parents=True, exist_ok=True)
    results = {}
    with Progress(transient=True) as bar:
        for name in setup.inputs:
            task = bar.add_task(f"{sc.name}:{name}", total=1.0)
            results[name] = run_variant(setup, name,
                                        lambda f, _t=task: bar.update(_t, completed=f))
    ds = to_dataset(setup, results)
    ds.to_netcdf(outdir / "results.nc", engine="h5netcdf")
    metrics = compute_metrics(ds)
    (outdir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    (outdir / "scenario.toml").write_text(tomli_w.dumps(_toml_ready(
        sc.model_dump(by_alias=True, exclude_none=True))))
    if not no_plots:
        from .plots import save_figures

        save_figures(ds, outdir / "figures")
    typer.echo(summary_table(metrics))
    typer.echo(f"results in {outdir}")
    if metrics["status"] != "ok":
        for name, r in results.items():
            if r["status"] != "ok":
                typer.echo(f"variant {name} diverged: {r['message']}", err=True)
        raise typer.Exit(3)


def _toml_ready(obj):
    if isinstance(obj, dict):
        return {k: _toml_ready(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_toml_ready(v) for v in obj]
    return obj


@app.command()
def analyze(scenario: str, as_json: bool = typer.Option(False, "--json",
                                                         help="print the JSON report")):
    """Stability (A1, A2, Lyapunov, bounds) and observability at the scenario's poses."""
    from .analysis import analyze as run_analysis
    from .analysis import format_report

    sc = _load(scenario)
    try:
        arm, poses, gains, kw = analysis_inputs(sc)
        report = run_analysis(arm, poses, gains, **kw)
    except (ScenarioError, ValueError) as err:
        _fail(str(err))
    text_extra = ""
    if sc.trajectory.mode == "task" and sc.environment.enabled:
        from .analysis.impedance import force_loop

        im = sc.impedance
        fl = force_loop(im.D, im.B, im.K, im.KP, im.KI, sc.environment.stiffness_N_per_m)
        report["impedance_force_loop"] = fl
        verdict = "stable" if fl["stable"] else "UNSTABLE"
        text_extra = (f"\nImpedance force loop (2)-(3) on the wall, perfect inner loop: {verdict}; "
                      f"Routh margin B(K+KP Ke)/(D KI Ke) = {fl['routh_margin']:.3g} "
                      f"(> 1 needed), slowest root real part {fl['max_real']:.3g} 1/s.")
        paper = force_loop(10.0, 100.0, 500.0, 4.0, 60.0, 5000.0)
        text_extra += (f"\nWith the paper's printed gains (B = 100) the margin is "
                       f"{paper['routh_margin']:.3g}: "
                       + ("stable." if paper["stable"] else "unstable."))
    if as_json:
        typer.echo(json.dumps(report, indent=2))
    else:
        typer.echo(format_report(report) + text_extra)


def analysis_inputs(sc: Scenario):
    """Arm, operating poses (rad) and gains of a scenario for `hydroftc.analysis.analyze`."""
    from .control.trajectories import evaluate
    from .model.library import get_model
    from .simulate.runner import reference_channels

    model = get_model(sc.arm)
    arm = model.arm
    n = arm.n
    chans = reference_channels(sc, n)
    ts = np.linspace(0.0, sc.time.t_end, 13)
    if sc.trajectory.mode == "joint":
        poses = np.array([[evaluate(c, t)[0, 0] for c in chans] for t in ts])
    else:
        from .simulate.runner import initial_pose

        q = initial_pose(sc, model, chans)
        poses = []
        for t in ts:
            X = np.array([evaluate(chans[k], t)[0, 0] for k in range(3)])
            if sc.environment.enabled:
                nrm = np.asarray(sc.environment.normal) / np.linalg.norm(sc.environment.normal)
                X = X + max(0.0, sc.environment.offset_m - X @ nrm) * nrm
            for _ in range(50):
                J = arm.jacobian(q)
                q = q + np.linalg.solve(J.T @ J + 1e-8 * np.eye(n), J.T @ (X - arm.fk(q)))
            poses.append(q.copy())
        poses = np.array(poses)
    ob = sc.observer
    gains = {"sigma1": ob.sigma1, "alpha1": np.full(n, ob.alpha1),
             "alpha2": np.full(n, ob.alpha2), "eta_f1": np.full(n, ob.eta_f1),
             "eta_f2": np.full(3, ob.eta_f2), "alpha3": np.full(n, ob.alpha3),
             "sigma2": ob.sigma2}
    env = sc.environment
    kw = {"K_e": env.stiffness_N_per_m if env.enabled else 0.0, "nrm": env.normal,
          "offset": env.offset_m if env.enabled else None,
          "model_state": "estimated" if ob.model_state == "estimated" else "true"}
    return arm, poses, gains, kw


@app.command("sweep")
def sweep_cmd(spec: Path,
              out: Path = typer.Option(..., "--out", help="output folder (resumes there)"),
              workers: int = typer.Option(None, "--workers", help="local pool size "
                                          "(default: the cores); Dask LocalCluster workers"),
              dask: str = typer.Option(None, "--dask", help="scheduler address, or 'local' "
                                       "for a LocalCluster"),
              save_traces: bool = typer.Option(False, "--save-traces",
                                               help="also write traces/<hash>.nc per point")):
    """Run a sweep SPEC.toml: points/<hash>.json, runs.parquet, stats.parquet/.csv."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    from .sweep import SweepSpecError, sweep

    if workers is not None and workers < 1:
        _fail("--workers: must be >= 1")
    with Progress(*Progress.get_default_columns()[:-1], MofNCompleteColumn(), BarColumn(),
                  TimeRemainingColumn(), transient=False) as bar:
        task = bar.add_task("sweep", total=None)

        def prog(done, total, eta):
            bar.update(task, completed=done, total=total)

        try:
            res = sweep(spec, out, workers=workers, dask=dask, save_traces=save_traces,
                        progress=prog, log=lambda m: bar.console.print(m, markup=False))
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
                                    help="bundled base scenario: case1 (free motion, "
                                         "encoders) or case2 (contact, force sensor)"),
        runs: int = typer.Option(20, "--runs", help="runs per fault class"),
        seed: int = typer.Option(0, "--seed", help="seed of the catalogue generator"),
        t_end: float = typer.Option(None, "--t-end", help="horizon of every run, s"),
        workers: int = typer.Option(None, "--workers", help="local pool size"),
        dask: str = typer.Option(None, "--dask", help="scheduler address or 'local'")):
    """The sensor-fault catalogue on a bundled machine and its scoreboard (estimator x class)."""
    from .bench import bench_faults
    from .sweep import SweepSpecError

    if runs < 1:
        _fail("--runs: must be >= 1")
    try:
        res = bench_faults(out, machine=machine, runs=runs, seed=seed, t_end=t_end,
                           workers=workers, dask=dask, log=lambda m: typer.echo(m, err=True))
    except (SweepSpecError, ScenarioError, ValueError) as err:
        _fail(str(err))
    typer.echo(res.markdown)
    typer.echo(f"scoreboard in {out}/scoreboard.csv, heatmap in {out}/heatmap.png")


if __name__ == "__main__":
    app()

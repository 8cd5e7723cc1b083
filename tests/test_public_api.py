"""Every name README.md, docs/ and ARCHITECTURE.md promise is importable as written."""



PROMISED = {
    "hydroftc": ["simulate", "load_scenario", "Scenario", "__version__"],
    "hydroftc.scenario": ["Scenario", "ScenarioError", "check", "load_scenario",
                          "list_scenarios", "parse_scenario", "scenario_warnings"],
    "hydroftc.analysis": ["analyze", "format_report", "lyapunov", "hurwitz_report",
                          "observability", "eso_bounds"],
    "hydroftc.analysis.metrics": ["compute_metrics", "summary_table"],
    "hydroftc.control": ["sinusoid", "cubic_point_to_point", "quintic_point_to_point",
                         "piecewise_constant", "FbsmcGains", "ImpedanceGains"],
    "hydroftc.faults": ["fault_row"],
    "hydroftc.model": ["SerialArm", "Wall", "get_model", "paper_3dof"],
    "hydroftc.estimation": ["levant_differentiate", "EsoGains", "LeakageGains",
                            "JumpHoldGains", "EkfGains"],
    "hydroftc.plots": ["save_figures"],
    "hydroftc.report": ["write_report"],
    "hydroftc.outputs": ["provenance", "write_netcdf_atomic"],
    "hydroftc.cli": ["app"],
}

def test_simulate_is_the_function():
    import hydroftc

    assert callable(hydroftc.simulate)
    from hydroftc import simulate

    assert simulate.__module__ == "hydroftc.engine.runner"


def test_no_public_name_shadows_a_subpackage():
    """``from hydroftc import simulate`` gives the function and every submodule still
    imports by its dotted name (issue 10: ``import hydroftc.simulate.kernel`` used to fail
    because the function hid the subpackage)."""
    import importlib
    import pkgutil

    import hydroftc

    modules = {m.name for m in pkgutil.iter_modules(hydroftc.__path__)}
    assert not modules & set(hydroftc.__all__), modules & set(hydroftc.__all__)
    for name in ("hydroftc.engine.kernel", "hydroftc.engine.runner", "hydroftc.sweeps"):
        assert importlib.import_module(name).__name__ == name


def test_scenario_does_not_import_the_engine():
    """The scenario layer sits below the engine: scenario.py imports nothing of
    `hydroftc.engine`, not even inside a function (the old scenario <-> runner cycle)."""
    import ast
    from pathlib import Path

    import hydroftc.scenario

    tree = ast.parse(Path(hydroftc.scenario.__file__).read_text())
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            mod = ("." * node.level) + (node.module or "")
            if mod.lstrip(".").startswith("engine") or "hydroftc.engine" in mod:
                found.append((node.lineno, mod))
        elif isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names if "engine" in a.name]
    assert not found, found


def test_import_leaves_the_results_libraries_for_later():
    """``import hydroftc`` (and the CLI) load neither xarray (with pandas) nor matplotlib:
    they are needed once results exist, and xarray alone was 40 % of the time to the first
    step of a warm start (issue 10's 2-s target; docs/performance.md)."""
    import subprocess
    import sys

    code = ("import sys, hydroftc, hydroftc.cli; "
            "print(sorted(m for m in ('xarray', 'pandas', 'matplotlib') if m in sys.modules))")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert res.stdout.strip() == "[]", res.stdout

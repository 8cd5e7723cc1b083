"""Every name README.md, docs/ and ARCHITECTURE.md promise is importable as written."""

import importlib

import pytest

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
    "hydroftc.estimation": ["levant_differentiate", "EsoGains", "LeakageGains",
                            "JumpHoldGains", "EkfGains"],
    "hydroftc.plots": ["save_figures"],
    "hydroftc.report": ["write_report"],
    "hydroftc.outputs": ["provenance", "write_netcdf_atomic"],
    "hydroftc.cli": ["app"],
}

# Promised by README ("hydroftc.model: generic n-DOF serial arm ..."); pending the machine
# files of the arm issue. strict: the test fails once they are re-exported, so the marker
# is removed then.
NOT_YET = {
    "hydroftc.model": ["SerialArm", "Wall", "get_model", "paper_3dof"],
}


@pytest.mark.parametrize("module,name", [(m, n) for m, ns in PROMISED.items() for n in ns])
def test_promised_name_is_importable(module, name):
    mod = importlib.import_module(module)
    assert hasattr(mod, name), f"from {module} import {name} fails"
    if module in ("hydroftc", "hydroftc.control") and name != "__version__":
        assert name in mod.__all__


@pytest.mark.xfail(strict=True, reason="estimation/ and model/ __init__ re-exports pending "
                                       "(owned by other engineers)")
@pytest.mark.parametrize("module,name", [(m, n) for m, ns in NOT_YET.items() for n in ns])
def test_promised_name_pending_in_other_packages(module, name):
    mod = importlib.import_module(module)
    assert hasattr(mod, name), f"from {module} import {name} fails"


def test_simulate_is_the_function():
    import hydroftc

    assert callable(hydroftc.simulate)
    from hydroftc import simulate

    assert simulate.__module__ == "hydroftc.simulate.runner"

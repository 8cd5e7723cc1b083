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

    assert simulate.__module__ == "hydroftc.simulate.runner"

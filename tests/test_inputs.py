"""Hardened inputs (issue 14): strict types, `replace` validated like `load_scenario`,
misspelled paths, identifiers as names, refused and warned values, unreadable files."""

import pytest

from hydroftc.scenario import (
    Scenario,
    ScenarioError,
    check_indices,
    load_scenario,
    scenario_warnings,
)


@pytest.fixture(scope="module")
def case1():
    return load_scenario("case1")


@pytest.mark.parametrize("change,field", [
    ({"controller.k1": True}, r"controller\.k1: .*bool"),
    ({"time.dt": "1e-5"}, r"time\.dt: .*str"),
    ({"time.save_every": 10.0}, r"time\.save_every"),
    ({"environment.enabled": 1}, r"environment\.enabled"),
    ({"faults.0.channel": 1.0}, r"faults\.0\.channel"),
    ({"variants.no_ftc.label": 3}, r"variants\.no_ftc\.label"),
])
def test_strict_types_refuse_bools_and_strings_for_numbers(case1, change, field):
    with pytest.raises(ScenarioError, match=field):
        case1.replace(**change)


def test_ints_are_still_accepted_for_float_fields(case1):
    sc = case1.replace(**{"time.t_end": 30, "controller.k1": 80})
    assert sc.time.t_end == 30.0 and isinstance(sc.controller.k1, float)


def test_replace_runs_the_arm_checks_of_load_scenario(case1):
    # a joint channel of 7 ran silently (out-of-bounds write); 1e8 crashed the process
    for channel in (7, 10**8):
        with pytest.raises(ScenarioError, match=r"faults\.0\.channel: joint"):
            case1.replace(**{"faults.0.channel": channel})
    with pytest.raises(ScenarioError, match=r"trajectory\.joint\.0: leaves the joint range"):
        case1.replace(**{"trajectory.joint.0.amplitude_deg": 150.0})
    # schema only, on request (deliberately unphysical runs)
    sc = case1.replace(arm_checks=False, **{"trajectory.joint.0.amplitude_deg": 150.0})
    assert sc.trajectory.joint[0].amplitude_deg == 150.0


def test_kernel_entry_validates_indices_even_without_replace(case1):
    """A Scenario built around the validators (model_construct) is still stopped before the
    kernel: build_setup calls check_indices."""
    from hydroftc.engine.runner import build_setup

    bad_fault = case1.faults[0].model_copy(update={"channel": 7})
    sc = case1.model_copy(update={"faults": [bad_fault]})
    with pytest.raises(ScenarioError, match=r"faults\.0\.channel"):
        check_indices(sc, 2)
    with pytest.raises(ScenarioError, match=r"faults\.0\.channel"):
        build_setup(sc)
    force = case1.faults[0].model_copy(update={"sensor": "force", "channel": 5})
    with pytest.raises(ScenarioError, match=r"axis 5"):
        check_indices(case1.model_copy(update={"faults": [force]}), 2)


@pytest.mark.parametrize("path,suggestion", [
    ("controler.k1", "controller"),
    ("controller.k_1", "controller.k1"),
    ("observer.sigma_1", "observer.sigma1"),
])
def test_misspelled_path_names_the_closest_field(case1, path, suggestion):
    with pytest.raises(ScenarioError, match=f"did you mean '{suggestion}'"):
        case1.replace(**{path: 1.0})


def test_bad_list_index_is_a_scenario_error(case1):
    with pytest.raises(ScenarioError, match=r"faults\.5: no such entry"):
        case1.replace(**{"faults.5.channel": 0})


@pytest.mark.parametrize("name", ["../../../escaped", "a/b", "", "x" * 65, "..", "/abs"])
def test_scenario_name_is_an_identifier(case1, name):
    with pytest.raises(ScenarioError, match="name: must be an identifier"):
        case1.replace(name=name)


@pytest.mark.parametrize("change,field", [
    ({"controller.lambda": 1e30}, r"controller\.lambda: 1e\+30 is above"),
    ({"faults.0.magnitude": 1e6}, r"faults\.0\.magnitude: .*deg"),
    ({"time.save_every": 10**7}, r"time\.save_every: .* more than the run"),
])
def test_unphysical_values_are_refused_with_the_reason(case1, change, field):
    with pytest.raises(ScenarioError, match=field):
        case1.replace(**change)


def test_warnings(case1):
    assert scenario_warnings(case1) == []
    sc = case1.replace(faults=[*case1.model_dump()["faults"],
                               {"sensor": "force", "channel": 2, "magnitude": 1.0}])
    sc = sc.replace(**{"faults.0.onset_s": 31.0, "environment.enabled": True,
                       "environment.stiffness_N_per_m": 1000.0})
    w = scenario_warnings(sc)
    assert any(x.startswith("faults.0.onset_s") and "never acts" in x for x in w)
    assert any(x.startswith("faults.2.sensor") and "joint mode" in x for x in w)
    assert any(x.startswith("environment.enabled") for x in w)


def _write(tmp_path, name, data: bytes):
    p = tmp_path / name
    p.write_bytes(data)
    return p


def test_unreadable_files_are_one_line_scenario_errors(tmp_path):
    text = load_scenario("case1")
    import tomli_w

    toml = tomli_w.dumps(text.model_dump(by_alias=True, exclude_none=True))
    cases = {
        "dir": (tmp_path, "is a directory"),
        "bin": (_write(tmp_path, "b.toml", bytes(range(256)) * 4), "UTF|binary"),
        "utf16": (_write(tmp_path, "u.toml", toml.encode("utf-16")), "UTF-16"),
        "utf16be": (_write(tmp_path, "ube.toml", toml.encode("utf-16-be")), "UTF-16"),
        "garbage": (_write(tmp_path, "g.toml", b"name = = 3\n[x"), "not valid TOML"),
    }
    for key, (path, msg) in cases.items():
        with pytest.raises(ScenarioError, match=msg) as err:
            load_scenario(path)
        assert "\n" not in str(err.value), key
    # a UTF-8 BOM is fine
    sc = load_scenario(_write(tmp_path, "bom.toml", b"\xef\xbb\xbf" + toml.encode()))
    assert isinstance(sc, Scenario) and sc.name == "case1"


def test_odd_extra_keys_are_named_quoted(case1):
    from hydroftc.scenario import parse_scenario

    data = case1.model_dump(by_alias=True)
    data[" "] = 1
    with pytest.raises(ScenarioError, match=r"^' ': Extra inputs"):
        parse_scenario(data)
    data.pop(" ")
    data["observer"]["a.b"] = 1
    with pytest.raises(ScenarioError, match=r"^observer\.'a\.b': Extra inputs"):
        parse_scenario(data)

"""Scenario validation: invalid input fails before running, naming the field."""

import copy

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import tree_paths
from hydroftc.scenario import ScenarioError, check, load_scenario, parse_scenario


@pytest.fixture(scope="module")
def valid():
    return load_scenario("case1").model_dump(by_alias=True, exclude_none=True)


def _set(data, path, value):
    node = data
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value


@pytest.mark.parametrize(
    "path,value,field",
    [
        (("environment", "stiffness_N_per_m"), -1.0, "environment.stiffness_N_per_m"),
        (("faults", 0, "channel"), 7, "faults.0.channel"),
        (("time", "dt"), 100.0, "time"),
        (("observer", "sigma1"), 0.0, "observer.sigma1"),
        (("controller", "k1"), float("nan"), "controller.k1"),
        (("faults", 0, "kind"), "explode", "faults.0.kind"),
    ],
)
def test_bad_values_name_the_field(valid, path, value, field):
    data = copy.deepcopy(valid)
    _set(data, path, value)
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        check(parse_scenario(data))


def test_unknown_key_is_rejected(valid):
    data = copy.deepcopy(valid)
    data["observer"]["sigma_one"] = 0.1
    with pytest.raises(ScenarioError, match=r"observer\.sigma_one"):
        parse_scenario(data)


def test_unreachable_task_path_is_rejected():
    sc = load_scenario("case2")
    with pytest.raises(ScenarioError, match="trajectory.task"):
        check(sc.replace(**{"trajectory.task.end_m": [0.85, 0.0, -0.2]}))


junk = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                 st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=5),
                 st.lists(st.integers(), max_size=3), st.dictionaries(st.text(max_size=3),
                                                                      st.integers(), max_size=2))


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_random_corruptions_never_traceback(valid, data):
    """Any corruption of any field either validates or raises ScenarioError (one line)."""
    paths = [p for p in tree_paths(valid) if p]
    corrupted = copy.deepcopy(valid)
    for _ in range(data.draw(st.integers(1, 3))):
        path = data.draw(st.sampled_from(paths))
        try:
            _set(corrupted, path, data.draw(junk))
        except (KeyError, IndexError, TypeError):
            continue
    try:
        check(parse_scenario(corrupted))
    except ScenarioError as err:
        assert "\n" not in str(err)

"""Reliability fuzz (issue 14): mutate the bundled scenarios (types, values, missing and
extra keys, encodings), load each through `load_scenario` and simulate 0.05 s. Every
example must end in success, a ScenarioError naming a field (the CLI's exit 2) or a reported
divergence: never another exception, never a crash.

200 examples by default; 2000 in the slow-marked test (``pytest -m slow tests/test_fuzz.py``).
With ``HYDROFTC_FUZZ_COUNTS=FILE`` the outcome counts are written to FILE (JSON), as quoted
in docs/reliability.md.
"""

import collections
import copy
import json
import math
import os
import re
import tomllib
from importlib import resources

import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import tree_paths
from hydroftc.engine.runner import simulate
from hydroftc.scenario import ScenarioError, load_scenario

BUNDLED = {}
for _name in ("case1", "case2"):
    with (resources.files("hydroftc") / "scenarios" / f"{_name}.toml").open("rb") as _fh:
        BUNDLED[_name] = tomllib.load(_fh)

KNOWN = {"scenario", "name", "time", "trajectory", "environment", "faults", "noise",
         "observer", "controller", "impedance", "variants", "jump_hold", "ekf",
         "model_mismatch", "arm", "description"}
MAX_STEPS = 5000  # 0.05 s at the bundled dt = 1e-5 s
FIELD = re.compile(r"^\S.{0,200}?: \S")  # "faults.0.channel: ..." / "scenario: ..."


def _get(data, path):
    for p in path:
        data = data[p]
    return data


junk = st.one_of(
    st.booleans(), st.integers(-(10**9), 10**9), st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0, 0.0, -1, 1e30, 1e-30]),
    st.text(max_size=6), st.sampled_from(["1e-5", "true", "encoder", "step", "joint", "z"]),
    st.lists(st.one_of(st.integers(-5, 5), st.floats(-1e3, 1e3)), max_size=4),
    st.dictionaries(st.text(min_size=1, max_size=4), st.integers(), max_size=2))


@st.composite
def mutated(draw):
    base = draw(st.sampled_from(sorted(BUNDLED)))
    data = copy.deepcopy(BUNDLED[base])
    kinds = []
    for _ in range(draw(st.integers(1, 3))):
        paths = [p for p in tree_paths(data) if p]
        path = draw(st.sampled_from(paths))
        parent = _get(data, path[:-1])
        op = draw(st.sampled_from(["type", "value", "scale", "delete", "extra"]))
        kinds.append(op)
        if op in ("type", "value"):
            parent[path[-1]] = draw(junk)
        elif op == "scale":
            old = parent[path[-1]]
            if isinstance(old, int | float) and not isinstance(old, bool):
                parent[path[-1]] = old * draw(st.sampled_from([-1, 0, 1e-3, 0.5, 2, 10, 1e6]))
        elif op == "delete":
            del parent[path[-1]]
        elif isinstance(parent, dict):
            parent[draw(st.text(min_size=1, max_size=8))] = draw(junk)
    encoding = draw(st.sampled_from(["utf-8"] * 6 + ["utf-8-sig", "utf-16", "utf-16-le",
                                                      "latin-1", "truncated", "binary"]))
    return base, data, kinds, encoding, draw(st.randoms(use_true_random=False))


def _bytes(data, encoding, rnd) -> bytes:
    text = tomli_w.dumps(data)
    if encoding == "latin-1":
        return (text + '\n# comment: caf\u00e9 d\u00e9j\u00e0\n').encode("latin-1", "replace")
    if encoding == "truncated":
        return text[: rnd.randrange(len(text) + 1)].encode()
    if encoding == "binary":
        return bytes(rnd.randrange(256) for _ in range(rnd.randrange(1, 300)))
    return text.encode(encoding)


COUNTS: collections.Counter = collections.Counter()


def _one(tmp_path, example) -> str:
    """Run one example; returns its outcome: ok, scenario_error or diverged."""
    base, data, kinds, encoding, rnd = example
    path = tmp_path / "fuzz.toml"
    path.write_bytes(_bytes(data, encoding, rnd))
    try:
        sc = load_scenario(path)
        t_end = min(0.05, MAX_STEPS * sc.time.dt)  # keep tiny dt mutations cheap
        sc = sc.replace(**{"time.t_end": t_end})
        ds = simulate(sc)
    except ScenarioError as err:
        msg = str(err)
        assert "\n" not in msg and FIELD.match(msg), msg
        section = msg.split(":")[0].split(".")[0]
        COUNTS[f"error:{section if section in KNOWN else 'other (extra key)'}"] += 1
        return "scenario_error"
    status = json.loads(ds.attrs["status"])
    assert set(status) == set(sc.variants)
    states = {s["status"] for s in status.values()}
    assert states <= {"ok", "diverged"}, status
    for s in status.values():
        if s["status"] == "diverged":
            assert "t =" in s["message"] and math.isfinite(s["time"]), s
    return "diverged" if "diverged" in states else "ok"


def _record(outcome: str, example) -> None:
    COUNTS[outcome] += 1
    COUNTS["examples"] += 1
    COUNTS[f"encoding:{example[3]}"] += 1
    out = os.environ.get("HYDROFTC_FUZZ_COUNTS")
    if out:
        with open(out, "w") as fh:
            json.dump(dict(sorted(COUNTS.items())), fh, indent=1)


def _fuzz(tmp_path, example):
    _record(_one(tmp_path, example), example)


fast = settings(max_examples=200, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.function_scoped_fixture])
slow = settings(fast, max_examples=2000, derandomize=False)


@fast
@given(example=mutated())
def test_fuzz_bundled_scenarios(tmp_path, example):
    _fuzz(tmp_path, example)


@pytest.mark.slow
@slow
@given(example=mutated())
def test_fuzz_bundled_scenarios_long(tmp_path, example):
    _fuzz(tmp_path, example)

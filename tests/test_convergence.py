"""Step-size convergence of the bundled case studies (issue 9, item 6): every metric at
dt = 1e-5 s and dt / 2 agrees within 2 % (or 1e-3 of its unit near zero). The control and
output periods stay fixed (`simulate(dt=...)` keeps them): only the integration error of the
plant changes. Slow: about 6 min on a 2-core machine.
"""

import json
import math
import os

import pytest

from hydroftc import simulate
from hydroftc.analysis.metrics import compute_metrics

#: keys that are not results of the simulated system
SKIP = {"label", "message", "wall_time_s", "status", "oracle"}
RTOL = 0.02
ATOL = 1e-3


def _leaves(obj, path=""):
    if isinstance(obj, dict):
        for k, v in obj.items():
            if k not in SKIP:
                yield from _leaves(v, f"{path}.{k}" if path else k)
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _leaves(v, f"{path}.{i}")
    elif isinstance(obj, bool) or obj is None or isinstance(obj, str):
        yield path, obj
    else:
        yield path, float(obj)


def compare(case: str, dt: float = 1e-5):
    """Metrics of `case` at dt and dt/2; returns rows (key, coarse, fine, ok)."""
    m = {h: compute_metrics(simulate(case, dt=h))["variants"] for h in (dt, dt / 2)}
    a, b = dict(_leaves(m[dt])), dict(_leaves(m[dt / 2]))
    rows = []
    for key in sorted(set(a) | set(b)):
        x, y = a.get(key), b.get(key)
        if isinstance(x, float) and isinstance(y, float):
            ok = abs(x - y) <= max(RTOL * abs(y), ATOL) or (math.isnan(x) and math.isnan(y))
        else:
            ok = x == y
        rows.append((key, x, y, ok))
    return rows


@pytest.mark.slow
@pytest.mark.parametrize("case", ["case1", "case2"])
def test_every_metric_converges_in_the_step_size(case):
    rows = compare(case)
    out = os.environ.get("HYDROFTC_CONVERGENCE_OUT")
    if out:
        with open(os.path.join(out, f"{case}.json"), "w") as fh:
            json.dump(rows, fh, indent=1)
    bad = [r for r in rows if not r[3]]
    assert not bad, bad

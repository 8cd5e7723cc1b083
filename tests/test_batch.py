"""The batched entry point: `simulate_batch` (thread pool of nogil kernel calls, or one
`run_batch` call with prange over the runs) gives every point's Dataset bit for bit as a
one-at-a-time `simulate` does, diverged runs and per-point errors included."""

import numpy as np
import pytest
import xarray as xr

from hydroftc.engine.runner import iter_batch, simulate, simulate_batch
from hydroftc.scenario import load_scenario


def _points():
    base = load_scenario("case1").replace(**{"time.t_end": 0.05})
    pts = [base.replace(**{"noise.seed": s, "noise.encoder_deg": 0.01}) for s in (1, 2, 3)]
    # a run that leaves the joint range early (the paper's ESO at the measured state
    # under a large model error), so a batch holds runs of different lengths
    pts.append(base.replace(**{"model_mismatch.mass_scale": 1.1,
                               "model_mismatch.leakage_scale": 2.0, "time.t_end": 0.05}))
    return pts


def _same(a: xr.Dataset, b: xr.Dataset) -> None:
    a, b = a.copy(), b.copy()
    a.attrs.pop("wall_time_s")  # timing: the only thing that may differ
    b.attrs.pop("wall_time_s")
    xr.testing.assert_identical(a, b)
    for v in a.data_vars:  # bit for bit, NaN where NaN
        np.testing.assert_array_equal(a[v].values, b[v].values)


# prange (kept for comparison; the sweep uses threads) compiles run_batch for the parallel
# target, about 40 s cold on two cores: the slow tier (pytest -m slow)
@pytest.mark.parametrize("method", ["threads", pytest.param("prange", marks=pytest.mark.slow)])
def test_batch_equals_one_at_a_time(method):
    pts = _points()
    ref = [simulate(sc) for sc in pts]
    got = simulate_batch(pts, workers=2, method=method)
    assert len(got) == len(pts)
    for a, b in zip(ref, got, strict=True):
        _same(a, b)
    # the noise seeds differ, so the runs differ: the comparison above can fail
    assert not np.array_equal(ref[0].q_measured.values, ref[1].q_measured.values)


# prange (kept for comparison; the sweep uses threads) compiles run_batch for the parallel
# target, about 40 s cold on two cores: the slow tier (pytest -m slow)
@pytest.mark.parametrize("method", ["threads", pytest.param("prange", marks=pytest.mark.slow)])
def test_iter_batch_reports_a_failing_point_and_goes_on(method, monkeypatch):
    from hydroftc.engine import runner

    pts = _points()[:3]
    real = runner.build_setup

    def build(sc, **kw):
        if sc.noise.seed == 2:
            raise RuntimeError("boom")
        return real(sc, **kw)

    monkeypatch.setattr(runner, "build_setup", build)
    got = {i: r for i, r, _ in iter_batch(pts, workers=2, method=method,
                                          finish=lambda ds: int(ds.sizes["time"]))}
    assert set(got) == {0, 1, 2}
    assert isinstance(got[1], RuntimeError) and str(got[1]) == "boom"
    assert got[0] == got[2] > 1
    with pytest.raises(RuntimeError, match="boom"):
        simulate_batch(pts, workers=2, method=method)


def test_unknown_method_is_refused():
    with pytest.raises(ValueError, match="method"):
        simulate_batch([], method="nope")

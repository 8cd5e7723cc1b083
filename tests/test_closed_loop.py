"""Closed loop (issue: control and kernel): tracking, contact force, divergence reporting."""

import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from hydroftc import load_scenario, simulate
from hydroftc._jit import unlikely


def _rms_deg(ds, variant, t0):
    d = ds.sel(variant=variant)
    e = np.rad2deg(d.q - d.q_desired).where(ds.time >= t0)
    return np.sqrt((e**2).mean("time")).values


@pytest.fixture(scope="module")
def fault_free_case1():
    sc = load_scenario("case1").replace(faults=[])
    return simulate(sc, t_end=2.5)


def test_fault_free_free_motion_tracking(fault_free_case1):
    """Paper gains on the paper's arm: tracking RMS < 0.05 deg after 1 s, u within limits."""
    ds = fault_free_case1
    for v in ds.variant.values:
        assert json.loads(ds.attrs["status"])[v]["status"] == "ok"
        assert np.all(_rms_deg(ds, v, 1.0) < 0.05), (v, _rms_deg(ds, v, 1.0))
        assert float(np.abs(ds.u.sel(variant=v)).max()) < 1.0  # below the 1 V saturation


def _scale_add(a, b):  # a loop that LLVM's loop vectorizer takes (numba's default)
    for i in range(a.shape[0]):
        a[i] += 2.0 * b[i]


def _optimized_ir(dispatcher):
    """The optimized LLVM IR of every compiled signature of `dispatcher`, also for code
    loaded from numba's disk cache, whose ``inspect_llvm`` returns an empty module: the
    module numba keeps to link into callers (numba 0.68 internals)."""
    return "".join(str(cres.library._get_module_for_linking())
                   for cres in dispatcher.overloads.values())


def test_compiled_code_has_no_vectorized_loops(fault_free_case1, monkeypatch):
    """hydroftc compiles with LLVM's loop vectorizer off (`hydroftc._jit`, "No loop
    vectorizer"): the case-1 kernel's loop has no vector loop (the vectorizer names its
    blocks ``vector.body``), nor has a hydroftc ``jit`` function of a loop that numba's
    default vectorizes, also where a NUMBA_ variable changed since numba last read the
    environment (numba reloads its configuration at the start of that compile); a plain
    numba function compiled after them still is vectorized, so the switch is restored for
    the user's own code."""
    import numba as nb
    from numba.core import config

    from hydroftc._jit import jit
    from hydroftc.engine.runner import build_setup

    setup = build_setup(load_scenario("case1"), t_end=1e-3)  # the fixture's kernel
    kernel_ir = _optimized_ir(setup.loop)
    assert re.search(r"^define .*run_loop", kernel_ir, re.M)  # the loop's code itself
    assert "vector.body" not in kernel_ir
    before = config.LOOP_VECTORIZE
    ours, plain = jit(_scale_add), nb.njit(_scale_add)
    a, b = np.zeros(64), np.arange(64.0)
    monkeypatch.setenv("NUMBA_LOOP_VECTORIZE", "1")  # numba's default, newly in the environment
    ours(a, b)
    plain(a, b)
    np.testing.assert_array_equal(a, 4.0 * b)
    assert config.LOOP_VECTORIZE == before
    assert re.search(r"^define .*_scale_add", _optimized_ir(ours), re.M)
    assert "vector.body" not in _optimized_ir(ours)
    assert "vector.body" in _optimized_ir(plain)


def _first_positive_hinted(a):
    for i in range(a.shape[0]):
        if unlikely(a[i] > 0.0):
            return i
    return -1


def _first_positive(a):
    for i in range(a.shape[0]):
        if a[i] > 0.0:
            return i
    return -1


def test_unlikely_gives_its_branch_a_low_weight_and_changes_no_value():
    """`hydroftc._jit.unlikely` (the kernel's failure and first-sample branches): compiled,
    its branch gets LLVM branch weights that make it cold (``llvm.expect`` lowered, none
    left in the code), one weight more than the same function without it has; the values
    are the same; called from Python it returns its argument."""
    from hydroftc._jit import jit

    hinted, plain = jit(_first_positive_hinted), jit(_first_positive)
    for a in (np.array([-1.0, 0.0, 2.0, 3.0]), np.array([-1.0, np.nan]), np.zeros(0)):
        assert hinted(a) == plain(a) == _first_positive_hinted(a)
    assert unlikely(True) is True and unlikely(False) is False
    ir_hinted, ir_plain = _optimized_ir(hinted), _optimized_ir(plain)
    assert "llvm.expect" not in ir_hinted
    assert ir_hinted.count("branch_weights") == ir_plain.count("branch_weights") + 1
    weights = [(int(a), int(b)) for a, b in
               re.findall(r'!"branch_weights", !"expected", i32 (\d+), i32 (\d+)', ir_hinted)]
    assert any(b > 100 * a for a, b in weights), weights


def _entry(a, k):
    return a[k]


def _caller_of(callee):
    """A plain numba function that calls ``callee`` with the constants 1 and 2."""
    import numba as nb

    @nb.njit
    def caller(a):
        return callee(a, 1) + callee(a, 2)

    return caller


def _entry_too(a, k):
    return a[k]


def test_constant_arguments_compile_one_signature_in_the_compile_build(monkeypatch):
    """In the "compile" build a hydroftc function called from compiled code with two
    different constants compiles once, for ``int64`` (`hydroftc._jit`, "One signature per
    call type"); in the "run" build, as with numba's own dispatcher, once per constant
    (``Literal[int](1)``, ``Literal[int](2)``)."""
    import numba as nb

    from hydroftc import _jit

    a = np.arange(4.0)
    monkeypatch.setattr(_jit, "KERNEL_BUILD", "compile")
    ours = _jit.jit(_entry)
    assert _caller_of(ours)(a) == 3.0
    # compiled callers compile the twin (`hydroftc._jit`, "A twin for compiled callers")
    assert ours.compiled_twin().signatures == [(nb.float64[::1], nb.int64)]
    monkeypatch.setattr(_jit, "KERNEL_BUILD", "run")
    ours_run, plain = _jit.jit(_entry_too), nb.njit(_entry)
    assert _caller_of(ours_run)(a) == 3.0 == _caller_of(plain)(a)
    for signatures in (ours_run.compiled_twin().signatures, plain.signatures):
        assert sorted(str(s[1]) for s in signatures) == ["Literal[int](1)", "Literal[int](2)"]



def _typed_sites(a, m, k):  # nine float64 products, array reads of three kinds
    x = a[0] * a[1] + a[2] * a[3] - a[k] * a[k + 1]
    y = m[0, 1] * m[1, 0] + m[k, k] * x
    z = (x * y) * (y * x) / (1.0 + x * x)
    if bool(z > 0.0) and a[2] <= a[3]:
        z = -z
    return z * 2.0 + k


def _typing(dispatcher):
    """Every variable's type and every call site's signature of the one compiled signature."""
    (cres,) = dispatcher.overloads.values()
    ann = cres.type_annotation
    return ({k: str(v) for k, v in ann.typemap.items()},
            sorted((str(k), str(v)) for k, v in ann.calltypes.items()))


def test_a_hydroftc_compile_types_each_call_type_once_and_as_numba_does(monkeypatch):
    """While a hydroftc dispatcher compiles, numba's typing of a function type on plain
    argument types runs once per (function, argument types) and is reused at every other
    site (`hydroftc._jit`, "One typing per call type"): numba resolves ``float64 * float64``
    at most once for the nine products here (none if an earlier compile of this process
    did), a plain ``numba.njit`` compile of the same function once per site as before;
    both give the same type to every variable and the same signature to every call
    site, and the same result."""
    import operator

    import numba as nb

    from hydroftc import _jit

    resolved = {"n": 0}
    numba_resolve = _jit._numba_get_call_type

    def counting(self, context, args, kws):
        if self.key[0] is operator.mul and tuple(args) == (nb.float64, nb.float64):
            resolved["n"] += 1
        return numba_resolve(self, context, args, kws)

    monkeypatch.setattr(_jit, "_numba_get_call_type", counting)
    a, m = np.array([0.3, -1.2, 0.7, 2.1, 0.4]), np.arange(9.0).reshape(3, 3) / 7.0
    # the options of ``_jit.jit`` without its disk cache: a cache hit would compile nothing
    # (a second run of the suite in one checkout, numba's cache beside the test file)
    options = dict(_jit.jit(_typed_sites).targetoptions)
    ours = _jit.Dispatcher(py_func=_typed_sites, locals={}, targetoptions=options)
    assert ours(a, m, 1) == _typed_sites(a, m, 1)
    by_ours, resolved["n"] = resolved["n"], 0
    plain = nb.njit(_typed_sites)
    assert plain(a, m, 1) == ours(a, m, 1)
    assert by_ours <= 1 and resolved["n"] >= 9
    assert _typing(ours) == _typing(plain)
    assert _jit._memo_depth == 0  # off again after the compiles


_STAGED = textwrap.dedent("""
    from hydroftc._jit import jit, jit_stage


    @jit_stage
    def affine(x, k):
        return k * x + 1.0


    @jit
    def first_caller(x):
        return affine(x, 3.0) - affine(-x, 0.5)


    @jit
    def second_caller(x):
        return affine(x, -2.0) * affine(x, 0.25)
""")
_STAGED_FROM_CACHE = textwrap.dedent("""
    import sys
    sys.path.insert(0, sys.argv[1])
    import staged
    value = staged.second_caller(2.0)
    print(value, sum(staged.affine.stats.cache_hits.values()))
""")


def test_a_stage_gets_no_machine_code_and_its_callers_run_its_code(tmp_path, monkeypatch):
    """A stage's library (`hydroftc._jit`, "No machine code for a stage") goes through
    neither numba's module passes nor the engine's machine code, its caller's library
    through both; the caller runs the stage's code as linked in, and the disk cache keeps
    the stage as LLVM bitcode: a new process loads it from there (a cache hit) to compile
    another caller, which computes the same as Python. Asking the library for the stage's
    own address emits its machine code then."""
    import importlib

    from hydroftc import _jit

    (tmp_path / "staged.py").write_text(_STAGED)
    finalized, optimized = [], []
    numba_finalize, numba_optimize = _jit._numba_finalize_final_module, \
        _jit._numba_optimize_final_module

    def finalizing(lib):
        finalized.append(lib.name)
        return numba_finalize(lib)

    def optimizing(lib):
        optimized.append(lib.name)
        return numba_optimize(lib)

    monkeypatch.setattr(_jit, "_numba_finalize_final_module", finalizing)
    monkeypatch.setattr(_jit, "_numba_optimize_final_module", optimizing)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "staged", raising=False)  # and gone again at teardown
    staged = importlib.import_module("staged")
    assert staged.first_caller(2.0) == (3.0 * 2.0 + 1.0) - (0.5 * -2.0 + 1.0)
    assert "first_caller" in finalized and "first_caller" in optimized
    assert "affine" not in finalized and "affine" not in optimized
    (sig,) = staged.affine.signatures
    lib = staged.affine.overloads[sig].library
    assert lib._without_machine_code
    assert lib.serialize_using_object_code()[1] == "bitcode"

    out = subprocess.run([sys.executable, "-c", _STAGED_FROM_CACHE, str(tmp_path)],
                         capture_output=True, text=True, timeout=120, check=True).stdout
    value, hits = out.split()
    assert float(value) == (-2.0 * 2.0 + 1.0) * (0.25 * 2.0 + 1.0) and int(hits) == 1

    (name,) = [f.name for f in lib.get_defined_functions() if "affine" in f.name]
    assert lib.get_pointer_to_function(name) != 0 and not lib._without_machine_code
    assert "affine" in finalized


_TWINNED = textwrap.dedent("""
    from hydroftc._jit import jit


    @jit
    def square_plus(x):
        return x * x + 1.0


    @jit
    def caller(x):
        return square_plus(x) - square_plus(-2.0 * x)


    @jit
    def later_caller(x):
        return 2.0 * square_plus(x)


    @jit
    def new_process_caller(x):
        return square_plus(x) / 4.0
""")
_TWINNED_FROM_CACHE = textwrap.dedent("""
    import sys
    sys.path.insert(0, sys.argv[1])
    import twinned as m
    value = m.new_process_caller(2.0)
    twin = m.square_plus.compiled_twin()
    print(value, sum(twin.stats.cache_hits.values()), sum(twin.stats.cache_misses.values()),
          len(m.square_plus.signatures))
""")


def test_a_function_only_compiled_code_calls_gets_no_cpython_wrapper(tmp_path, monkeypatch):
    """A ``jit`` function that a compiled caller compiles goes to its twin (`hydroftc._jit`,
    "A twin for compiled callers"): no CPython wrapper, no machine code of its own, its own
    disk cache; the caller computes what Python does. Once Python has called the function,
    a later compiled caller links that compile (the twin compiles nothing more); a new
    process loads the twin from its cache (a hit) for a new caller, without compiling the
    Python-callable dispatcher."""
    import importlib

    (tmp_path / "twinned.py").write_text(_TWINNED)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "twinned", raising=False)  # and gone again at teardown
    m = importlib.import_module("twinned")

    def square_plus(x):
        return x * x + 1.0

    assert m.caller(3.0) == square_plus(3.0) - square_plus(-6.0)
    twin = m.square_plus.compiled_twin()
    assert m.square_plus.signatures == [] and len(twin.signatures) == 1
    lib = twin.overloads[twin.signatures[0]].library
    assert lib._without_machine_code
    assert not [f.name for f in lib.get_defined_functions() if "cpython" in f.name]
    caller_lib = m.caller.overloads[m.caller.signatures[0]].library
    assert [f.name for f in caller_lib.get_defined_functions() if "cpython" in f.name]
    assert Path(twin._cache._cache_file._index_path).name.endswith("-compiled.nbi")
    assert Path(twin._cache._cache_file._index_path).exists()

    assert m.square_plus(3.0) == square_plus(3.0) and len(m.square_plus.signatures) == 1
    misses = sum(twin.stats.cache_misses.values())
    assert m.later_caller(3.0) == 2.0 * square_plus(3.0)
    assert sum(twin.stats.cache_misses.values()) == misses and len(twin.signatures) == 1

    out = subprocess.run([sys.executable, "-c", _TWINNED_FROM_CACHE, str(tmp_path)],
                         capture_output=True, text=True, timeout=120, check=True).stdout
    value, hits, new_misses, python_compiles = out.split()
    assert float(value) == square_plus(2.0) / 4.0
    assert (int(hits), int(new_misses), int(python_compiles)) == (1, 0, 0)


_PURE_PYTHON_RUN = textwrap.dedent("""
    import sys, types
    import numpy as np
    from numba.core import config
    from hydroftc import load_scenario, simulate
    from hydroftc.engine import kernel
    assert config.DISABLE_JIT and isinstance(kernel.run_loop, types.FunctionType)
    sc = load_scenario("case1").replace(**{"time.save_every": 1})
    ds = simulate(sc, t_end=float(sys.argv[2]))
    np.savez(sys.argv[1], run_status=ds.attrs["status"], **{k: ds[k].values for k in ds.data_vars})
""")


def test_the_engine_runs_in_pure_python_and_equals_the_compiled_run(tmp_path):
    """NUMBA_DISABLE_JIT=1 (numba's decorators and hydroftc._jit.jit_stage return the
    Python functions): a case-1 run of 2 ms (200 plant steps, every row saved, the three
    variants) in a subprocess with an empty HYDROFTC_CACHE, its generated kernel module
    included, equals the compiled run of this process (about 2 s for the subprocess).

    1e-12 of each signal's size, not bit-identity: np.tanh of a float (pure Python: NumPy's
    own tanh) and libm's tanh (compiled code) differ in the last bit for about a quarter of
    arguments (5530 of 20000 normal draws, NumPy 2.4.6), and the boundary layer
    tanh(s1 / delta) of (28) is in the tanh's unsaturated range in no_ftc: there x3d, s2, u
    and leak_est differ by up to 4e-15 of their size within the 200 steps. Measured: with
    numpy.tanh replaced by math.tanh in the subprocess, every signal is bit-identical."""
    t_end = 0.002
    out = tmp_path / "pure_python.npz"
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1", "HYDROFTC_CACHE": str(tmp_path / "cache"),
           "PYTHONPATH": str(Path(__file__).resolve().parent.parent / "src")}
    res = subprocess.run([sys.executable, "-c", _PURE_PYTHON_RUN, str(out), str(t_end)],
                         env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-3000:]
    engine = tmp_path / "cache" / "engine"
    assert list(engine.glob("hydroftc_kernel_*.py"))  # the generated kernel ran
    assert not list(engine.rglob("*.nb[ic]"))  # and nothing was compiled
    py = np.load(out)
    sc = load_scenario("case1").replace(**{"time.save_every": 1})
    ds = simulate(sc, t_end=t_end)
    assert ds.sizes["time"] == 201
    assert str(py["run_status"]) == ds.attrs["status"]
    assert all(s["status"] == "ok" for s in json.loads(ds.attrs["status"]).values())
    for k in ds.data_vars:
        a, b = py[k], ds[k].values
        if b.dtype.kind != "f":
            assert np.array_equal(a, b), k
            continue
        assert np.array_equal(np.isnan(a), np.isnan(b)), k
        scale = max(float(np.nanmax(np.abs(b), initial=0.0)), 1e-300)
        assert np.nanmax(np.abs(a - b), initial=0.0) <= 1e-12 * scale, (k, scale)


def test_buffers_of_another_joint_count_are_refused_before_any_step():
    """The case-1 kernel, generated for the paper's 2-joint arm, states its joint count
    (``N_JOINTS``, which lets LLVM unroll its loops over joints); buffers with a joint or a
    Cartesian dimension that is not the kernel's raise, naming the count, and the loop
    runs no step on them (the compiled code has no bounds checks: it would read and write
    past their ends). The setup's own buffers run."""
    from hydroftc.engine import kernel as K
    from hydroftc.engine.runner import _buffers, build_setup

    setup = build_setup(load_scenario("case1"), t_end=1e-3)  # the first test's kernel
    assert sys.modules[setup.loop.py_func.__module__].N_JOINTS == 2
    inp = setup.inputs["ftc_paper"]
    good = _buffers(setup, inp)
    eout = good.est_out
    for bad in (good._replace(u=np.zeros(3)), good._replace(sig=np.zeros((K.N_SIG, 1))),
                good._replace(est_out=eout._replace(f2=np.zeros(2)))):
        x0 = bad.x.copy()
        with pytest.raises(ValueError, match="joint dimension must be 2"):
            K.run_kernel(inp, bad, 0, 10, 0, setup.loop)
        np.testing.assert_array_equal(bad.x, x0)
        assert bad.status[K.STATUS_CODE] == K.ST_OK
    assert K.run_kernel(inp, good, 0, 10, 0, setup.loop) == 1
    assert not np.array_equal(good.x, setup.x0)


def test_sliding_surface_lyapunov_decreases_after_transient():
    """V12 = 1/2 s1^T M s1 + 1/2 s2^T s2 (the s1, s2 part of (32)) after a disturbance: a
    2 deg encoder step (the loop sees it until the detector absorbs it) kicks V12 up; it then
    decays: on a 2-ms grid it falls over the next 30 ms, and within 0.2 s it is back in the
    ultimately bounded ball it held before the disturbance (Theorem 3: UUB, not zero)."""
    from hydroftc.model.library import paper_3dof

    sc = load_scenario("case1").replace(**{
        "time.save_every": 10,
        "faults": [{"sensor": "encoder", "channel": 0, "kind": "step", "onset_s": 0.3,
                    "magnitude": 2.0}]})
    ds = simulate(sc, t_end=0.6, variant="ftc_best").sel(variant="ftc_best")
    arm = paper_3dof().arm
    s1, s2, q, t = ds.s1.values, ds.s2.values, ds.q.values, ds.time.values
    V = np.array([0.5 * s1[k] @ arm.mass_matrix(q[k]) @ s1[k] + 0.5 * s2[k] @ s2[k]
                  for k in range(len(t))])
    after = t >= 0.3
    k_peak = int(np.argmax(np.where(after, V, -np.inf)))
    grid = V[k_peak:k_peak + 300:20]  # every 2 ms for 30 ms
    assert np.all(np.diff(grid) < 0), grid
    before = V[(t > 0.1) & (t < 0.3)].max()
    assert V[k_peak] > 3 * before
    assert V[(t > 0.5)].max() < 1.5 * before


def test_fault_free_contact_force_tracking():
    """Case-2 set-up without fault: force RMS < 1 N over constant-force phases (0.5 s
    settling left out)."""
    from hydroftc.analysis.metrics import compute_metrics

    sc = load_scenario("case2").replace(faults=[])
    ds = simulate(sc, t_end=9.0, variant="ftc_paper")
    m = compute_metrics(ds)["variants"]["ftc_paper"]
    assert m["status"] == "ok"
    assert m["force_rmse_N"] < 1.0, m["force_rmse_N"]


@pytest.mark.parametrize("change,state", [
    ({"trajectory.joint.0.amplitude_deg": 150.0}, "q[joint2]"),  # reference past the range
    ({"model_mismatch.leakage_scale": 1e5}, "p"),  # absurd leakage: RK4 at 1e-5 s blows up
])
def test_diverging_run_reports_time_state_and_keeps_partial_data(change, state):
    """A run that leaves its physical bounds stops with status diverged, the time and the
    state; the samples before are kept (such scenarios pass the schema, not the physics)."""
    sc = load_scenario("case1").replace(arm_checks=False, **change)
    ds = simulate(sc, t_end=1.0, variant="no_ftc")
    st = json.loads(ds.attrs["status"])["no_ftc"]
    assert st["status"] == "diverged"
    assert 0 < st["time"] < 1.0
    assert "t =" in st["message"] and "state =" in st["message"] and state in st["message"]
    q = ds.q.sel(variant="no_ftc").values
    finite = np.isfinite(q[:, 0])
    assert finite[0] and not finite[-1]
    assert np.all(finite[ds.time.values < st["time"] - 1e-3])


def test_switch_is_the_only_difference_between_variants():
    """With estimates equal to the measurements ("passthrough"), feedback "estimated" and
    "measured" give the same trajectories to 1e-6 rad, with the case-1 faults present."""
    sc = load_scenario("case1").replace(variants={
        "measured": {"estimator": "passthrough", "feedback": "measured"},
        "estimated": {"estimator": "passthrough", "feedback": "estimated"},
        "paper_measured": {"estimator": "paper_eso", "feedback": "measured"}},
        faults=[{"sensor": "encoder", "channel": 0, "kind": "step", "onset_s": 0.5,
                 "magnitude": 10.0}])
    ds = simulate(sc, t_end=1.5)
    a = ds.q.sel(variant="measured").values
    b = ds.q.sel(variant="estimated").values
    assert np.max(np.abs(a - b)) < 1e-6
    # and the estimator running alongside does not touch a measured-feedback loop
    c = ds.q.sel(variant="paper_measured").values
    assert np.max(np.abs(a - c)) < 1e-6


def test_case1_metrics_converge_in_the_step_size():
    """Case-1 metrics at dt = 1e-5 and 5e-6 agree within 2 % (joint 2, fault at 5 s: the
    same phase of the 0.2-Hz reference as the bundled 10 s, long after the 1-s start-up
    transient; the full-horizon version is tests/test_convergence.py, slow tier)."""
    from hydroftc.analysis.metrics import compute_metrics

    sc = load_scenario("case1").replace(faults=[{
        "sensor": "encoder", "channel": 0, "kind": "step", "onset_s": 5.0,
        "magnitude": 10.0}], variants={
        "no_ftc": {"estimator": "paper_eso", "feedback": "measured"},
        "ftc_paper": {"estimator": "paper_eso", "feedback": "estimated"}})
    m = {}
    for dt, every in ((1e-5, 100), (5e-6, 200)):
        s = sc.replace(**{"time.dt": dt, "time.save_every": every})
        m[dt] = compute_metrics(simulate(s, t_end=8.0))["variants"]
    for v in ("no_ftc", "ftc_paper"):
        for key in ("joint_rmse_after_own_fault_deg", "fault_estimate_rmse_deg"):
            a, b = m[1e-5][v][key][0], m[5e-6][v][key][0]
            assert abs(a - b) <= 0.02 * abs(b), (v, key, a, b)

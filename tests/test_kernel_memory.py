"""The closed loop without reference counting (`hydroftc._jit.jit_loop`, `jit_stage`):
`run_loop` and its stages are compiled with numba's runtime (NRT) off, so no array view
they make costs an atomic reference-count pair. These tests check what that must keep
true: nothing is allocated per step, and a caller that does count references (a compiled
function with NRT on, as `run_batch` is) gets every reference back."""

import ast
from pathlib import Path

import numba as nb
import numpy as np
import pytest
from numba.core.runtime import _nrt_python, rtsys

from hydroftc._jit import jit_loop, jit_stage
from hydroftc.engine import kernel as K
from hydroftc.engine.runner import _buffers, build_setup
from hydroftc.scenario import load_scenario


@pytest.fixture(scope="module")
def setup():
    sc = load_scenario("case2").replace(**{"noise.encoder_deg": 0.02, "noise.force_N": 0.1})
    return build_setup(sc, t_end=0.02)


@pytest.fixture(autouse=True)
def _nrt_stats():
    """NRT's allocation counters (off unless NUMBA_NRT_STATS=1; numba's own tests switch
    them like this)."""
    was_on = _nrt_python.memsys_stats_enabled()
    _nrt_python.memsys_enable_stats()
    yield
    if not was_on:
        _nrt_python.memsys_disable_stats()


def _live(stats) -> tuple[int, int]:
    """(allocations - frees, meminfo allocations - meminfo frees)"""
    return stats.alloc - stats.free, stats.mi_alloc - stats.mi_free


def test_loop_and_stages_are_compiled_without_nrt(setup):
    # the generated module's loop and stages, and the decorators themselves
    assert setup.loop.targetoptions["_nrt"] is False
    assert K._sense.targetoptions["_nrt"] is False
    assert jit_loop(lambda: None).targetoptions["_nrt"] is False
    assert jit_stage(lambda: None).targetoptions["_nrt"] is False


@pytest.mark.parametrize("variant", ["ftc_paper", "ftc_best"])
def test_loop_allocates_nothing_per_step(setup, variant):
    inp = setup.inputs[variant]
    buf = _buffers(setup, inp, variant)
    K.run_kernel(inp, buf, 0, 0, 0, setup.loop)  # compile / load outside the count
    counts = []
    for steps in (10, 1000):
        buf = _buffers(setup, inp, variant)
        before = rtsys.get_allocation_stats()
        K.run_kernel(inp, buf, 0, steps, 0, setup.loop)
        after = rtsys.get_allocation_stats()
        assert buf.status[K.STATUS_CODE] == K.ST_OK
        counts.append((after.alloc - before.alloc, after.mi_alloc - before.mi_alloc))
    # 100 times the steps, the same allocations: none per step (and none at all here)
    assert counts[0] == counts[1] == (0, 0)


# slow tier: compiling a caller of the loop links the loop's IR into it and optimises it
# again (about 15 s), the cost of the prange entry point's compile too
@pytest.mark.slow
def test_a_counting_caller_gets_every_reference_back(setup):
    """A compiled caller with NRT on (as `run_batch`) wraps each array in a meminfo and
    releases it after the call: if the loop kept or leaked a reference, the meminfos of
    its inputs would never be freed."""
    loop = setup.loop

    @nb.njit(nogil=True)
    def counting_caller(inp, buf, step1):
        return loop(inp, buf, 0, step1, 0)

    inp = setup.inputs["ftc_paper"]
    counting_caller(inp, _buffers(setup, inp, "ftc_paper"), 0)  # compile
    buf = _buffers(setup, inp, "ftc_paper")
    before = _live(rtsys.get_allocation_stats())
    rows = counting_caller(inp, buf, 500)
    after = _live(rtsys.get_allocation_stats())
    assert rows == (500 - 1) // inp.config[K.C_SAVE_EVERY] + 1  # steps 0..499
    assert np.isfinite(buf.out[:rows]).any()
    assert after == before



def _returned_views(fn: ast.FunctionDef) -> list[str]:
    """Return values of ``fn`` that are (or hold) an argument, a slice or a tuple field:
    the ways a numba function hands back an array it did not allocate."""
    # the parameters used as arrays (indexed somewhere): a returned scalar is harmless
    params = {a.arg for a in fn.args.args} & {
        n.value.id for n in ast.walk(fn)
        if isinstance(n, ast.Subscript) and isinstance(n.value, ast.Name)}
    found = []
    for r in ast.walk(fn):
        if not isinstance(r, ast.Return) or r.value is None:
            continue
        values = r.value.elts if isinstance(r.value, ast.Tuple) else [r.value]
        for v in values:
            if (isinstance(v, ast.Name) and v.id in params) or isinstance(v, ast.Attribute) \
                    or (isinstance(v, ast.Subscript) and isinstance(v.slice, ast.Slice)):
                found.append(ast.unparse(v))
    return found


def test_only_stages_return_arrays():
    """Functions without the runtime are called by callers that count references (Python,
    `run_batch`, `jit_alloc` and `jit_plugin` functions). Arrays taken as arguments are
    borrowed either way; a returned view is not (a counting caller would release a
    reference that a callee without the runtime never took). So only the stages
    (`jit_stage`: compiled callers without the runtime, always) may return a view."""
    root = Path(K.__file__).parents[1]
    checked, offenders = 0, []
    for path in sorted(root.rglob("*.py")):
        for fn in ast.walk(ast.parse(path.read_text())):
            if not isinstance(fn, ast.FunctionDef):
                continue
            decos = {ast.unparse(d) for d in fn.decorator_list}
            if not decos & {"jit", "jit_alloc", "jit_inline", "jit_plugin",
                            "jit_loop"}:
                continue
            checked += 1
            offenders += [f"{path.name}:{fn.name} returns {v}" for v in _returned_views(fn)]
    assert checked > 80
    assert not offenders
    # the check sees what it is meant to see
    bad = ast.parse("def f(a, b, c, u):\n    c[0] = u\n    return a[1:], b.x, c, u").body[0]
    assert _returned_views(bad) == ["a[1:]", "b.x", "c"]


def test_every_compiled_function_states_the_runtime_flag():
    """Every numba function of the package sets ``_nrt`` itself: off, except the few that
    allocate (`jit_alloc`) and the parallel entry point (prange needs the runtime). Left
    unset, numba gives a callee the flag of whichever caller compiles it first, and
    neither its overloads nor its disk cache key by the flag: a function that a Python
    caller compiled first (runtime on) then served the loop with reference counting
    (measured: the gravity EKF 15-20 % slower per step, depending on what ran first)."""
    import importlib
    import pkgutil

    from numba.core.registry import CPUDispatcher

    import hydroftc

    runtime_on = {"hydroftc.engine.kernel.initial_bias", "hydroftc.engine.kernel.run_batch",
                  "hydroftc.estimation.hybrid._ekf_block"}
    flags = {}
    for mod in pkgutil.walk_packages(hydroftc.__path__, "hydroftc."):
        m = importlib.import_module(mod.name)
        for name, obj in vars(m).items():
            if isinstance(obj, CPUDispatcher) and obj.py_func.__module__ == m.__name__:
                flags[f"{m.__name__}.{name}"] = obj.targetoptions.get("_nrt")
    assert len(flags) > 80
    assert runtime_on <= set(flags)
    assert {k: v for k, v in flags.items() if v is not (k in runtime_on)} == {}

"""Issue 13 item 3: the estimator interface (hydroftc.estimation.interface).

A user's estimator (a compiled step function with the interface's signature, its params
and state, registered under a name) runs in a variant without editing the kernel; the
bundled estimators go through the same interface (their results are unchanged:
tests/test_kernel_equivalence.py).
"""

import ast
import inspect
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from numba.core import event as numba_event

import plugin_estimator  # noqa: F401  (registers the test plug-ins)
from hydroftc import load_scenario, simulate
from hydroftc.engine import codegen
from hydroftc.engine import kernel as K
from hydroftc.engine.runner import build_setup
from hydroftc.engine.status import Status
from hydroftc.estimation import (
    EstimatorInput,
    EstimatorSpec,
    estimator_names,
    get_estimator,
    jit,
    register_estimator,
)
from hydroftc.scenario import ScenarioError, is_oracle

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
STEP = {"sensor": "encoder", "channel": 1, "kind": "step", "onset_s": 0.1, "magnitude": 2.0}


@pytest.fixture(scope="module")
def plugin_runs():
    """case1 with an encoder step at 0.1 s: the bundled passthrough and the test plug-ins
    in one scenario (one kernel for the set bundled + plug-ins)."""
    if str(EXAMPLES) not in sys.path:
        sys.path.insert(0, str(EXAMPLES))
    import my_estimator  # noqa: F401

    est = ("passthrough", "copy_passthrough", "oracle_probe", "oracle_probe_labelled",
           "failing", "alpha_beta")
    sc = load_scenario("case1").replace(
        faults=[STEP], variants={e: {"estimator": e, "feedback": "estimated"} for e in est},
        **{"time.save_every": 10})
    setup = build_setup(sc, t_end=0.3)
    return sc, setup, simulate(sc, t_end=0.3)


def test_a_plugin_passthrough_reproduces_the_bundled_one_exactly(plugin_runs):
    _, setup, ds = plugin_runs
    assert setup.estimators[:4] == K.ESTIMATOR_SET
    assert set(setup.estimators[4:]) == {"copy_passthrough", "oracle_probe",
                                         "oracle_probe_labelled", "failing", "alpha_beta"}
    a, b = ds.sel(variant="passthrough"), ds.sel(variant="copy_passthrough")
    for name in ds.data_vars:
        if name in ("message",):
            continue
        assert np.array_equal(a[name].values, b[name].values, equal_nan=True), name


def test_the_oracle_fields_are_filled_only_for_oracle_variants(plugin_runs):
    sc, _, ds = plugin_runs
    assert not is_oracle(sc.variants["oracle_probe"], sc.observer)
    assert is_oracle(sc.variants["oracle_probe_labelled"], sc.observer)
    assert json.loads(ds.attrs["variant_oracle"])["oracle_probe_labelled"] is True
    probe = ds.sel(variant="oracle_probe")
    assert np.all(np.isnan(probe.q_est.values))  # NaN: no plant truth without the label
    labelled = ds.sel(variant="oracle_probe_labelled")
    np.testing.assert_array_equal(labelled.q_est.values, labelled.q.values)


def test_a_failing_step_stops_its_run_with_the_estimator_status(plugin_runs):
    sc, _, ds = plugin_runs
    st = json.loads(ds.attrs["status"])["failing"]
    assert st["status"] == "diverged" and "estimator" in st["message"]
    assert int(ds.status.sel(variant="failing")) == int(Status.ESTIMATOR)
    h = sc.time.dt * sc.time.ctrl_every
    assert st["time"] == pytest.approx(5 * h)  # at its sample k = 5
    for v in ("passthrough", "alpha_beta"):
        assert json.loads(ds.attrs["status"])[v]["status"] == "ok"


def test_the_example_estimator_finds_an_encoder_step(plugin_runs):
    """examples/my_estimator.py: the 2 deg step at 0.1 s is attributed to the encoder
    within one control sample and the angle estimate follows the true angle."""
    _, _, ds = plugin_runs
    d = ds.sel(variant="alpha_beta")
    t = ds.time.values
    after = t >= 0.1 + 1e-3
    f_est = d.fault_encoder_est.values[:, 1]
    np.testing.assert_allclose(f_est[after], np.deg2rad(2.0), atol=np.deg2rad(0.05))
    assert np.all(f_est[t < 0.1 - 1e-9] == 0.0)
    assert np.all(d.fault_detected.values[after, 1] == 1.0)
    err = np.abs(d.q_est.values[after] - d.q.values[after])
    assert np.max(err) < np.deg2rad(0.1)


def test_an_unknown_estimator_names_the_field_and_the_registered_ones():
    sc = load_scenario("case1")
    with pytest.raises(ScenarioError, match=r"variants\.no_ftc\.estimator") as err:
        sc.replace(**{"variants.no_ftc.estimator": "jump_hodl"})
    msg = str(err.value)
    for name in K.ESTIMATOR_SET:
        assert name in msg
    assert "did you mean 'jump_hold'" in msg


def test_registration_refuses_a_step_defined_in_main():
    def step(P, S, inp, k, h, out):
        return 0

    step.__module__ = "__main__"
    with pytest.raises(ValueError, match="__main__"):
        register_estimator(EstimatorSpec("from_main", jit(step), lambda ctx: ((), ())))
    assert "from_main" not in estimator_names()
    with pytest.raises(ValueError, match="letters"):
        register_estimator(EstimatorSpec("not a name", plugin_estimator.failing_step,
                                         lambda ctx: ((), ())))
    with pytest.raises(ValueError, match="already registered"):
        register_estimator(EstimatorSpec("jump_hold", plugin_estimator.failing_step,
                                         lambda ctx: ((), ())))


def test_the_bundled_estimators_are_registered_specs_with_kernel_steps():
    from hydroftc.estimation.bundled import BUNDLED

    names = estimator_names()
    assert tuple(names[:4]) == K.ESTIMATOR_SET == tuple(b.name for b in BUNDLED)
    for name in K.ESTIMATOR_SET:
        spec = get_estimator(name)
        assert spec.in_kernel and getattr(K, spec.import_path[1]) is spec.resolve_step()
    assert get_estimator("paper_eso").model_state
    assert not get_estimator("copy_passthrough").in_kernel
    with pytest.raises(KeyError, match="registered"):
        get_estimator("nope")


def test_the_static_trust_check_covers_the_bundled_steps():
    """tests/test_trust.py checks every function of the kernel's source but the sensor,
    plant, check, save and oracle stages: the bundled steps and run_loop (the dispatch) are
    among them, and the interface's input holds no plant state."""
    tree = ast.parse(inspect.getsource(K))
    funcs = {f.name for f in tree.body if isinstance(f, ast.FunctionDef)}
    for name in K.ESTIMATOR_SET:
        assert get_estimator(name).import_path[1] in funcs
    assert "run_loop" in funcs
    assert not {"x", "wp", "p", "faults", "f1", "f2"} & set(EstimatorInput._fields)
    # a generated dispatch for a set with plug-ins imports their steps, calls the rest
    imports, dispatch = codegen.estimate_source(K.ESTIMATOR_SET + ("copy_passthrough",))
    assert "from plugin_estimator import copy_passthrough_step as _plugin_4" in imports
    # called through a function with numba's runtime on: the loop runs without it
    assert "@jit_plugin\ndef _plugin_step_4(P, st, inp, k, h, out):\n" \
        "    return _plugin_4(P, st, inp, k, h, out)" in imports
    assert "code = paper_eso_step(est_params[0], est_states[0], einp, kc, h, eout)" in dispatch
    assert "code = _plugin_step_4(est_params[4], est_states[4], einp, kc, h, eout)" in dispatch
    text = codegen.loop_source("hydroftc.engine.kernel", K.ESTIMATOR_SET + ("copy_passthrough",))
    assert dispatch in text and imports in text
    compile(text, "kernel", "exec")


def test_bench_takes_registered_estimator_names():
    from hydroftc.bench import (
        DEFAULT_ESTIMATORS,
        ESTIMATOR_VARIANTS,
        bench_spec,
        resolve_estimators,
    )

    v = resolve_estimators(["copy_passthrough", "jump_hold"])
    assert v["jump_hold"] == ESTIMATOR_VARIANTS["jump_hold"]
    assert v["copy_passthrough"] == {"label": "copy_passthrough",
                                     "estimator": "copy_passthrough", "feedback": "estimated"}
    assert bench_spec("case1", 1, 0, 1.0).set["variants"] == {
        k: ESTIMATOR_VARIANTS[k] for k in DEFAULT_ESTIMATORS}


@pytest.mark.slow  # its own plug-in kernel set (alpha_beta + jump_hold): a whole compile
def test_the_example_runs_through_the_fault_benchmark(tmp_path, plugin_runs):
    """examples/bench_my_estimator.py with tiny settings (1 run per class, 0.4 s, in
    process): the plug-in is scored next to jump_hold."""
    import bench_my_estimator

    assert bench_my_estimator.main([str(tmp_path / "b"), "--runs", "1", "--t-end", "0.4",
                                    "--workers", "1"]) == 0
    board = (tmp_path / "b" / "scoreboard.md").read_text()
    assert "alpha_beta" in board and "jump_hold" in board


@pytest.mark.slow  # compiles a second whole kernel (generic physics), ~100 s cold
def test_the_generic_kernel_runs_a_plugin_like_the_generated_one():
    """kernel = "generic" (no code generation): the kernel's text with the dispatch block
    of the set, over the generic engine physics; equal to the generated kernel to 1e-12."""
    from hydroftc.engine import runner

    sc = load_scenario("case1").replace(
        faults=[STEP], variants={"cp": {"estimator": "copy_passthrough",
                                        "feedback": "estimated"}},
        **{"time.save_every": 10})
    out = {}
    for kernel in ("generated", "generic"):
        setup = runner.build_setup(sc, t_end=0.15, kernel=kernel)
        assert setup.loop.__module__.startswith("hydroftc_kernel_")  # a written module
        out[kernel] = runner.run_variant(setup, "cp")
    a, b = out["generated"], out["generic"]
    assert a["status"] == b["status"] == "ok" and a["rows"] == b["rows"]
    np.testing.assert_allclose(b["out"], a["out"], rtol=1e-12, atol=1e-12)


def test_the_kernels_of_one_structure_share_its_stage_module():
    """`codegen.generated_kernel`: the bundled set with the task-mode outer loop is the
    structure's stage module itself; any other set or mode is a loop module over it, which
    defines only the loop functions and `_plant_views` (the stage that takes the set's
    whole input and buffer types) and takes every other name it reads from the stage
    module (the same objects: their compiled code is shared). Nothing is compiled here."""
    setup_p = build_setup(load_scenario("case1"), t_end=0.01).inputs["ftc_paper"].p
    stages = codegen.generated_kernel(setup_p)
    assert not hasattr(stages, "STAGES_MODULE") and stages.OUTER_LOOP is True
    loops = [codegen.generated_kernel(setup_p, None, ("paper_eso",), outer_loop=False),
             codegen.generated_kernel(setup_p, None, K.ESTIMATOR_SET, outer_loop=False),
             codegen.generated_kernel(setup_p, None, ("jump_hold", "copy_passthrough"))]
    assert len({m.__name__ for m in loops}) == 3
    for mod, outer in zip(loops, (False, False, True), strict=True):
        assert mod.STAGES_MODULE == stages.__name__ and mod.OUTER_LOOP is outer
        own = {k for k, v in vars(mod).items()
               if getattr(v, "__module__", None) == mod.__name__}
        loop_functions = {"run_loop", "_plant_views", "run_batch", "run_kernel"}
        assert own <= loop_functions | {k for k in own if k.startswith("_plugin_step_")}, own
        assert loop_functions <= own
        shared = [k for k, v in vars(mod).items() if getattr(stages, k, None) is v]
        assert {"_sense", "_plant_step", "_save_row", "_inner_controller", "initial_bias"} \
            <= set(shared)
        src = Path(mod.__file__).read_text()
        assert ("code = _outer_loop(" in src) is outer


def test_a_plugin_kernel_leaves_its_stage_module_cache_readable_without_the_plugin(
        plugin_runs):
    """numba's cache index of a function is read whole, by unpickling, whenever a process
    looks for a compiled signature of it; a signature that holds a plug-in's types names the
    plug-in's module. After the plug-in kernel of the fixture has run, no index of the
    case-1 stage module's functions names a plug-in module (a process without it on its
    path, running a bundled kernel of the same arm, would fail with ModuleNotFoundError);
    the index of the plug-in kernel's own `_plant_views` does."""
    _, setup, _ = plugin_runs
    loop = sys.modules[setup.loop.py_func.__module__]
    stages = sys.modules[loop.STAGES_MODULE]

    def index(disp):  # the function's index and its compiled twin's (`hydroftc._jit`)
        twin = getattr(disp, "_twin", None)
        paths = [Path(d._cache._cache_file._index_path) for d in (disp, twin) if d is not None]
        return b"".join(path.read_bytes() for path in paths if path.exists())

    plugin_modules = [b"plugin_estimator", b"my_estimator"]
    assert any(m in index(loop._plant_views) for m in plugin_modules)
    stage_functions = [v for v in vars(stages).values()
                       if getattr(v, "__module__", None) == stages.__name__
                       and hasattr(v, "_cache")]
    assert sum(bool(index(f)) for f in stage_functions) >= 10  # the stages the run compiled
    for f in stage_functions:
        assert not any(m in index(f) for m in plugin_modules), f.py_func.__name__


def test_a_new_process_registers_the_plugins_named_in_the_environment():
    """$HYDROFTC_ESTIMATOR_MODULES (register_estimator appends its module): how spawned
    sweep workers and the command line find a plug-in."""
    import os
    import subprocess

    from hydroftc.estimation.interface import MODULES_ENV

    assert "plugin_estimator" in os.environ[MODULES_ENV].split(",")
    code = ("from hydroftc.scenario import load_scenario; "
            "sc = load_scenario('case1').replace(**{'variants.no_ftc.estimator': "
            "'alpha_beta'}); print(sc.variants['no_ftc'].estimator)")
    src = str(Path(__file__).resolve().parent.parent / "src")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([src, str(EXAMPLES)]),
           MODULES_ENV: "my_estimator"}
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0 and res.stdout.strip() == "alpha_beta", res.stderr
    env[MODULES_ENV] = ""
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode != 0 and "variants.no_ftc.estimator" in res.stderr


def test_an_unimportable_plugin_module_in_the_environment_is_reported_not_fatal(monkeypatch):
    """A process started from one that registered a plug-in inherits its module name in
    $HYDROFTC_ESTIMATOR_MODULES but may not see its folder (a CLI run elsewhere, a test
    subprocess): the bundled estimators still load, with a warning naming the module, and
    asking for the missing estimator names the module in the error."""
    from hydroftc.estimation.interface import MODULES_ENV, estimator_names, get_estimator

    monkeypatch.setenv(MODULES_ENV, "hydroftc_no_such_plugin_module_7f3")
    with pytest.warns(RuntimeWarning, match="hydroftc_no_such_plugin_module_7f3"):
        names = estimator_names()
    assert {"paper_eso", "jump_hold", "gravity_ekf", "passthrough"} <= set(names)
    with pytest.raises(KeyError, match="not importable here"):
        get_estimator("an_estimator_of_that_module")


def test_kernel_estimators_hold_the_bundled_ones_used_or_all_then_the_plug_ins():
    from hydroftc.engine.runner import kernel_estimators

    used = {"copy_passthrough", "jump_hold", "alpha_beta", "paper_eso"}
    assert kernel_estimators(used, "used") == ("paper_eso", "jump_hold", "alpha_beta",
                                                "copy_passthrough")
    assert kernel_estimators(used, "all") == K.ESTIMATOR_SET + ("alpha_beta",
                                                                "copy_passthrough")
    assert kernel_estimators({"passthrough"}, "used") == ("passthrough",)
    with pytest.raises(ValueError, match="policy"):
        kernel_estimators(used, "some")


def test_a_kernel_with_fewer_estimators_gives_the_same_run(monkeypatch):
    """The "used" policy (the run build's default) compiles a kernel with only the
    estimators a scenario uses: its dispatch indices differ from the full set's, its
    results must not (every signal equal to the last bit). A joint-mode scenario's kernel
    has no task-mode outer loop; a task-mode input on it raises instead of running."""
    import sys

    from hydroftc import _jit
    from hydroftc.engine import codegen
    from hydroftc.engine.runner import _buffers

    sc = load_scenario("case1").replace(**{"time.t_end": 0.3, "noise.encoder_deg": 0.02})
    sc = sc.model_copy(update={"variants": {"ftc_paper": sc.variants["ftc_paper"]}})
    monkeypatch.setattr(_jit, "KERNEL_SET", "all")
    full = build_setup(sc)
    monkeypatch.setattr(_jit, "KERNEL_SET", "used")
    small = build_setup(sc)
    assert full.estimators == K.ESTIMATOR_SET and small.estimators == ("paper_eso",)
    assert small.loop is not full.loop  # two kernels
    a = simulate(sc, estimators=K.ESTIMATOR_SET)  # the full set, in any build
    # the second kernel of the arm compiles its loop only: its stages and physics are the
    # first one's (one stage module per structure; none compiled here on a warm cache), but
    # for _plant_views, which takes the whole input and buffer tuples
    # (their estimator tuples' types are the set's)
    compiled = []

    class Compiles(numba_event.Listener):
        def on_start(self, event):
            # not numba's own overloads: the first new caller in a process compiles them
            # (``min``'s impl for the new loop, where another process compiled the full
            # kernel into the shared cache and this one only loaded it)
            fn = event.data["dispatcher"].py_func
            if not fn.__module__.startswith("numba."):
                compiled.append(fn.__name__)

        def on_end(self, event):
            pass

    with numba_event.install_listener("numba:compile", Compiles()):
        b = simulate(sc)  # "used": paper_eso only
    assert set(compiled) <= {"run_loop", "_plant_views"}, compiled
    for v in a.data_vars:
        np.testing.assert_array_equal(a[v].values, b[v].values)
    with pytest.raises(KeyError, match="gravity_ekf"):
        small.estimator_params("ftc_paper", "gravity_ekf")
    # case 1 is joint mode: neither kernel has the outer loop (the generic one has)
    def module(setup):
        return sys.modules[setup.loop.py_func.__module__]

    assert module(full).OUTER_LOOP is False and module(small).OUTER_LOOP is False
    assert K.OUTER_LOOP is True
    call = "code = _outer_loop("  # the call in run_loop (the stage is still defined)
    assert call in codegen.loop_source("hydroftc.engine.kernel", ("paper_eso",))
    assert call not in codegen.loop_source("hydroftc.engine.kernel", ("paper_eso",), False)
    inp = small.inputs["ftc_paper"]
    cfg = inp.config.copy()
    cfg[K.C_MODE] = K.MODE_TASK
    with pytest.raises(ValueError, match="joint mode"):
        K.run_kernel(inp._replace(config=cfg), _buffers(small, inp), 0, 1, 0, small.loop)

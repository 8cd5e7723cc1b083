"""The numba decorators of hydroftc's compiled code.

``error_model="numpy"`` lets divisions follow IEEE rules instead of raising (no branch per
division in the inner loop; a division by zero shows up as a non-finite state, which the
kernel reports); ``cache=True`` keeps later starts fast.

``jit`` functions can be called from Python and from compiled code (a call from compiled
code goes to the function's twin: "A twin for compiled callers" below). ``jit_stage`` is
for the kernel's stages (`hydroftc.engine.kernel`), which only compiled code calls: numba
then builds no CPython wrapper for them, which is most of the cold compile of a function
that takes named tuples of arrays (it would unbox and box every array). Measured on the
cold case-1 compile with the estimator steps as real calls (the "compile" build below): 45
s with wrappers, 32-38 s without; `_save_row` alone 5.1 s -> 1.0 s. Calling a stage from
Python raises a TypeError (without the guard it would crash the interpreter).

**Kernel builds** (``HYDROFTC_KERNEL_BUILD``): ``"run"`` (default) inlines the bundled
estimator steps into ``run_loop`` (numba IR) at numba's level (-O3 unless ``NUMBA_OPT``): the fastest loop.
``"compile"`` makes those steps real calls (`jit_stage`) and optimises at -O1
(``kernel_compile``): for work that compiles many kernels and runs each briefly (the test
suite sets it). Measured on case 1 (2-s runs, min of 3, three alternated rounds on a loaded
2-core machine; cold compiles one process each): "run" 1.95-2.03 / 2.07-2.13 / 3.68-3.78
us/step for the paper ESO / jump-hold / gravity EKF and about 60 s cold compile (40-43 s
since `run_loop` reads its named tuples before the loop only: docs/performance.md);
"compile" 2.05-2.20 / 2.25-2.39 / 4.65-4.88 us/step (+7 / +10 / +28 %: a call passed every
array of the estimator's named tuples with a reference-count pair) and about 30 s; since
the loop runs without reference counting (below), "run" 0.92 / 0.87-0.90 / 2.20 and
"compile" 1.05-1.08 / 1.03 / 2.51-2.54 us/step, cold compiles 29 and 21.5 s. Results are
bit-identical (no fast-math: LLVM may not reassociate). A generated kernel's module name
includes the build, so numba caches each build apart.

**Without numba's runtime** (``_nrt=False``): ``jit``, ``jit_inline``, ``jit_loop`` (the
kernel's ``run_loop``) and ``jit_stage`` compile without NRT, numba's reference counting.
Every array view and every array taken out of a named tuple otherwise costs an atomic
incref / decref pair (a call that numba's pruning pass leaves in place across the stages'
branches): perf put 40 % of a case-1 step in ``NRT_incref`` / ``NRT_decref``; without them
the step took 0.49-0.58x the time and the cold compile of the ``run`` build went 42 -> 29 s
(docs/performance.md). numba refuses an allocation in such a function at compile time.
The flag is set on every decorator, not left to numba's inheritance from the caller:
a callee takes the flag of whoever compiles it first, and neither numba's overloads nor
its disk cache key by it, so a function that a Python caller (a test) compiled first with
the runtime on then served the loop with reference counting, measured 2.2-2.4 instead of
1.9-2.0 us/step for the gravity EKF (docs/performance.md, "Seventh stop"). Code that
allocates uses ``jit_alloc`` (runtime on): `kernel.initial_bias`, the hybrid estimator's
EKF block, and ``hydroftc.estimation.jit``, the decorator for plug-in estimators, which
may allocate. Arrays from Python arrive without a meminfo, and a caller that counts
(``run_batch``, a ``jit_alloc`` function) lends its references; a function without the
runtime must not return a view to such a caller, so only the stages return arrays
(`tests/test_kernel_memory.py` checks it on the sources). ``jit_plugin`` (``_nrt=True``)
is the trampoline through which the loop calls a plug-in estimator's step
(`hydroftc.engine.codegen` writes one per plug-in). ``_nrt`` is a private numba option
(numba's own tests and maintainers use it); `tests/test_kernel_memory.py` checks that it
is in effect and that no reference is lost.

**No loop vectorizer.** Every decorator here compiles through `Dispatcher`, which turns
LLVM's loop vectorizer off for the compile (`scalar_loops`; numba's default is on, and
numba's cache does not key by it, hence per function, not per process: a user's own numba
code keeps it). The kernel's loops run over the joints (n = 2 to 6) or the fault rows,
shorter than one vector of doubles: a vectorized copy of such a loop never runs, and its
trip-count and overlap checks, its vector body and its remainder loop are code that the
step must branch around. Measured on case 1 (`ftc_paper`, docs/performance.md,
"Fourteenth stop"): per step, 4539 -> 4435 instructions, 25 095 -> 24 676 bytes of code
decoded, 101.9 -> 54.0 L1i misses and 6.2 -> 5.1 mispredicted branches (callgrind); 11
alternated rounds of 3-s runs, min of 5 each: 0.93-1.69 against 1.06-1.73 us, faster in
10 of them with the vectorizer off for the whole process, and against the previous code
five of six (in the quiet ones 1.08 / 1.21 -> 0.95 / 0.94 us). Results are bit-identical:
without fast-math the vectorizer may not reorder a floating-point sum, so it only ever
copied loops. numba reloads its configuration from the environment at the start of a
compile where a NUMBA_ variable changed since its last reload (a test's ``setenv``, a
user's ``os.environ``), which put the vectorizer back on for that compile, and numba's
level back for a ``kernel_compile``: found as a test that failed after another had
changed the environment; both now reload before they set numba's value.

**One signature per call type** (the "compile" build). numba types a constant argument of a
call from compiled code as a literal (``Literal[int](3)``) and compiles the callee once per
value: `engine.kernel._hyd` six times (one per actuator-table column),
`faults.nb_reading_fault` three times (one per sensor), `estimation.levant._gain_line` four
times, about 1 s of a cold case-1 compile on machine 3 and more in every further kernel. In
the "compile" build `Dispatcher` types such calls with the argument types (``int64``), so
each callee compiles once; no hydroftc function needs a literal argument (a tuple index,
say). The "run" build keeps numba's literals: without them the case-1 loop ran 8 more
instructions a step and was about 3 % slower in alternated runs (docs/performance.md,
"Fifteenth stop"). Results are bit-identical either way.

**No cfunc wrappers.** numba gives every function a C-ABI wrapper besides the CPython one,
for its use as a first-class function value (passed as an argument, ``numba.cfunc``);
hydroftc calls every compiled function by its name, so no decorator here builds one
(``no_cfunc_wrapper=True``). Measured on a cold case-1 run (`run` build, fresh caches,
three alternated rounds): 27.9 / 24.9 / 29.2 s with the wrappers, 24.7 / 23.3 / 26.8 s
without (docs/performance.md, "Sixteenth stop").

**No machine code for a stage.** numba finalises every function's library on its own: it
runs LLVM's module passes on it, then has the JIT engine emit its machine code; a caller
links the callee's optimised module in (``linkonce_odr``) and runs the module passes again
on the whole. Only compiled code calls a stage (`jit_stage`), always with its module
linked in, so its own passes and machine code served nothing but the engine's symbol
table, through which a call that LLVM had not inlined went to the stage's separately
compiled copy. While a stage compiles (`Dispatcher`), its library is final without either:
the engine gets only a module of its environment globals, whose address numba writes next
(``set_env``); its callers optimise its IR where they link it; the disk cache keeps it as
LLVM bitcode (numba's other kind of entry) instead of object code; asking it for a
function's address emits its machine code then (nothing in hydroftc asks). Measured on
machine 3 (fresh caches): a cold case-1 run no longer spends 0.8-1.1 s on the stages'
module passes and 0.7 s on their machine code ("run" build; 1.6-1.8 s and 1.7 s in the
"compile" build), and ``run_loop``'s module passes took no longer (1.8-2.2 s either way);
two alternated pairs of cold test suites took 160 and 150 s (user 282 and 265 s) against
176 and 159 s (user 315 and 283 s). The loop's code changes: for ``ftc_paper`` 4448
instructions a step instead of 4435 and 19.5 L1i misses instead of 54.0
(``benchmarks/count_instructions.py --front-end``), the same time in alternated rounds;
``ftc_best`` faster in all four rounds (0.543-0.568 against 0.577-0.624 us). Every result
is bit-identical (docs/performance.md, "Eighteenth stop").

**A twin for compiled callers.** numba compiles a function for a compiled caller as it
does for Python: with a CPython wrapper (the unboxing and boxing of every argument and
result), the library's module passes and its machine code, none of which the caller uses
(it links the callee's LLVM module in and optimises it there). A `Dispatcher` sends a call
from compiled code whose signature Python has not compiled to its `compiled_twin`: a
`StageDispatcher` of the same function and options (no wrapper; no machine code, as a
stage), made on first use, with a disk cache of its own (index ``<name>-compiled.nbi``:
numba's cache does not key by the wrapper, and a cached entry without one would crash a
Python call). A signature that Python compiled first (or loaded from the cache) serves
compiled callers as before, so nothing compiles twice in that order; Python calling a
signature that only the twin has compiles it again, with the wrapper (tests do, a run does
not). ``run_loop`` (``jit_loop``) has no twin: ``run_batch`` links the compile that Python
made, or loaded from the cache. Measured on machine 3 (cold first step of case 1, fresh
caches, alternated): 15.2-16.6 s against 18.0-18.8 s in five rounds (`ftc_paper`,
`ftc_best`); the loop runs 4153 instructions a step instead of 4170 (the callees' IR is
optimised once, in ``run_loop``'s module) and was as fast or faster in nine alternated
rounds; every result of both case studies is bit-identical (docs/performance.md,
"Twentieth stop").

**One typing per call type.** numba types every call site on its own: for ``a * b`` on two
float64 it tries each template of ``operator.mul`` in turn (the NumPy ufunc rules first,
which look up a ufunc loop before they find that no argument is an array) and builds an
error message for each one that fails; an array ``getitem`` goes through every overload
of ``operator.getitem``. The generated physics is thousands of such sites: in the
generated ``plant_rhs`` of a 6-DOF arm, 9495 typings took 2.5 of its 5.6 s of compile, and
a case-1 kernel ("compile" build) spent 3.4 s typing 7627 operators and 2.7 s typing 1111
array reads. While a `Dispatcher` here compiles (`memo_call_types`), the result of
typing a numba function type on plain argument types (numbers, booleans, arrays, slices,
None and tuples of them, literals included as their own types) is looked up in a table per
typing context, keyed by the function type, the target and the argument types; any other
call is typed as numba does. The table holds what numba computed: the same signature and
the same implementation key (numba's typing templates are functions of the argument
types; a function type that gains templates is a new type, hence a new key). A case-1
compile makes about 10 000 typings, of which numba now resolves about 400. Measured on
machine 3 (fresh caches, alternated): the generated ``plant_rhs`` of the 6-DOF arm compiles
in 3.6 s against 6.0 s; a cold case-1 run, 0.7-7 s shorter in every pair of two windows
(docs/performance.md, "Seventeenth stop"). A compile outside hydroftc's dispatchers (a
user's own ``numba.njit``) is typed as before.

``jit_parallel`` (``parallel=True``) is for the batched entry point only
(`hydroftc.engine.kernel.run_batch`: ``prange`` over independent runs); it is compiled
only when called, so a single run never pays for it.
"""

import functools
import hashlib
import os
import threading
import weakref
from contextlib import contextmanager
from pathlib import Path

import llvmlite.binding as llvm
import llvmlite.ir as llvmir
from numba.core import cgutils, config, sigutils, types
from numba.core.caching import IndexDataCacheFile, NullCache
from numba.core.codegen import JITCodeLibrary
from numba.core.compiler_lock import global_compiler_lock
from numba.core.registry import CPUDispatcher
from numba.core.target_extension import get_local_target
from numba.core.types.functions import BaseFunction
from numba.extending import intrinsic, overload


@functools.cache
def package_hash() -> str:
    """Hash of every source file of the hydroftc package, once per process (reading the
    ~50 files takes about 10 ms)."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def _package_stamped(dispatcher):
    """The dispatcher with its disk cache keyed by `package_hash` as well.

    numba checks a cached function against the stamp of its own file only, not the
    files of the functions it calls, whose compiled code it links in. So after an edit of
    `hydroftc._trig`, say, a cached function of `engine.physics` would still run the old
    `tanh_tab`. The index file stores the stamp and is discarded when it differs
    (``numba.core.caching.IndexDataCacheFile``). Any edit of the package now recompiles
    what runs next, as the generated kernels' names already did (`engine.codegen`).
    ``tests/test_codegen_cache.py`` checks the attribute this relies on."""
    cache_file = getattr(getattr(dispatcher, "_cache", None), "_cache_file", None)
    if cache_file is not None:  # None: NUMBA_DISABLE_JIT, or no cache
        cache_file._source_stamp = (cache_file._source_stamp, package_hash())
    return dispatcher


@contextmanager
def scalar_loops():
    """Compile in here with LLVM's loop vectorizer off (numba's ``config.LOOP_VECTORIZE``,
    read when each pass pipeline is built); nested uses and threads are safe (numba's
    re-entrant compiler lock is held, as every numba compile holds it). Module docstring,
    "No loop vectorizer"."""
    with global_compiler_lock:
        # numba reloads its configuration from the environment at the start of a compile
        # (``CompilerBase``) where a NUMBA_ variable changed since its last reload, which
        # would put the default back in here: reloaded first, that reload finds no change
        config.reload_config()
        old = config.LOOP_VECTORIZE
        config.LOOP_VECTORIZE = 0
        try:
            yield
        finally:
            config.LOOP_VECTORIZE = old


# ---- one typing per call type (module docstring) --------------------------------------------
_memo_depth = 0  # > 0 while a hydroftc dispatcher compiles (under numba's compiler lock)
# typing context -> {(function type, target, argument types): (signature, implementation key)}
_call_types: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
# numba's own method (also when this module is executed again, as a reload would)
_numba_get_call_type = getattr(BaseFunction.get_call_type, "numba_get_call_type",
                               BaseFunction.get_call_type)


def _plain(t) -> bool:
    """Whether a numba type is one whose typing results the memo may reuse."""
    if isinstance(t, types.Number | types.Boolean | types.Array | types.SliceType
                  | types.NoneType):
        return True
    return isinstance(t, types.BaseTuple) and all(_plain(x) for x in t)


def _memo_get_call_type(self, context, args, kws):
    """`BaseFunction.get_call_type` through the memo, while `memo_call_types` is on."""
    if _memo_depth == 0 or kws or not all(_plain(a) for a in args):
        return _numba_get_call_type(self, context, args, kws)
    table = _call_types.setdefault(context, {})
    key = (self, get_local_target(context), tuple(args))
    hit = table.get(key)
    if hit is None:  # numba raises when no template matches: nothing stored
        sig = _numba_get_call_type(self, context, args, kws)
        hit = table[key] = (sig, self._impl_keys[sig.args])
    else:  # what numba's own resolution leaves on the function type, for the lowering
        self._impl_keys[hit[0].args] = hit[1]
    return hit[0]


_memo_get_call_type.numba_get_call_type = _numba_get_call_type
BaseFunction.get_call_type = _memo_get_call_type


@contextmanager
def memo_call_types():
    """Compile in here with the typing memo on (module docstring, "One typing per call
    type"); nested uses are counted, and numba's re-entrant compiler lock is held."""
    global _memo_depth
    with global_compiler_lock:
        _memo_depth += 1
        try:
            yield
        finally:
            _memo_depth -= 1


# ---- no machine code for a stage (module docstring) ------------------------------------------
# what each hydroftc compile in progress compiles: a stage's qualname, or None (under numba's
# compiler lock, so one thread at a time)
_compiling: list = []


def _numba_method(name):
    """numba's own `JITCodeLibrary` method (also when this module is executed again)."""
    method = getattr(JITCodeLibrary, name)
    return getattr(method, "numba_method", method)


_numba_optimize_final_module = _numba_method("_optimize_final_module")
_numba_finalize_final_module = _numba_method("_finalize_final_module")
_numba_get_pointer_to_function = _numba_method("get_pointer_to_function")
_numba_serialize_using_object_code = _numba_method("serialize_using_object_code")


def _of_the_stage_compiling(library) -> bool:
    """Whether ``library`` is the one numba builds for the stage being compiled."""
    return bool(_compiling) and _compiling[-1] == library.name


def _optimize_final_module(self):
    """`JITCodeLibrary._optimize_final_module`, except for the library of the stage being
    compiled: its callers' module passes optimise it, once, where it is linked in."""
    if not _of_the_stage_compiling(self):
        _numba_optimize_final_module(self)


def _finalize_final_module(self):
    """`JITCodeLibrary._finalize_final_module` without adding the module to the JIT engine
    (so without machine code) for the library of the stage being compiled (not one loaded
    with object code from numba's cache); it stays final, ready for linking into callers."""
    if not _of_the_stage_compiling(self) or getattr(self, "_compiled_object", None):
        return _numba_finalize_final_module(self)
    self._finalize_dynamic_globals()
    self._verify_declare_only_symbols()
    # numba writes the address of each function's environment into its global
    # (``set_env``), in the engine, right after this; a caller's linked copy of the global
    # resolves to the engine's. So the engine gets a module of this library's new
    # environment globals, and nothing else.
    engine = self._codegen._engine
    envs = [gv for gv in self._final_module.global_variables
            if "NumbaEnv" in gv.name and not engine.is_symbol_defined(gv.name)]
    if envs:
        module = self._codegen._create_empty_module(f"{self.name}.environments")
        for gv in envs:
            env = llvmir.GlobalVariable(module, llvmir.IntType(8).as_pointer(), gv.name)
            env.linkage = "common"
            env.initializer = llvmir.Constant(env.type.pointee, None)
        self._environment_module = llvm.parse_assembly(str(module))
        self._codegen._add_module(self._environment_module)
        engine.finalize_object()
    self._finalized = True
    self._without_machine_code = True


def _get_pointer_to_function(self, name):
    """`JITCodeLibrary.get_pointer_to_function`, emitting the machine code of a stage's
    library first if it defines ``name`` (nothing in hydroftc asks: a stage has no
    CPython wrapper to point to)."""
    if getattr(self, "_without_machine_code", False):
        if not any(f.name == name and not f.is_declaration
                   for f in self._final_module.functions):
            return 0
        self._without_machine_code = False
        self._finalized = False
        _numba_finalize_final_module(self)
    return _numba_get_pointer_to_function(self, name)


def _serialize_using_object_code(self):
    """`JITCodeLibrary.serialize_using_object_code`; a stage's library without machine
    code goes to the disk cache as its LLVM bitcode, numba's other kind of entry."""
    if getattr(self, "_without_machine_code", False):
        return self.serialize_using_bitcode()
    return _numba_serialize_using_object_code(self)


for _ours, _numba in ((_optimize_final_module, _numba_optimize_final_module),
                      (_finalize_final_module, _numba_finalize_final_module),
                      (_get_pointer_to_function, _numba_get_pointer_to_function),
                      (_serialize_using_object_code, _numba_serialize_using_object_code)):
    _ours.numba_method = _numba
    setattr(JITCodeLibrary, _numba.__name__, _ours)


@contextmanager
def _compiling_stage(qualname):
    """Compile in here: the library numba builds for ``qualname`` (a stage's name, or None)
    gets no machine code; nested compiles push their own entry."""
    with global_compiler_lock:
        _compiling.append(qualname)
        try:
            yield
        finally:
            _compiling.pop()


class Dispatcher(CPUDispatcher):
    """numba's CPU dispatcher, compiling every signature under `scalar_loops` and
    `memo_call_types`; in the "compile" kernel build, one signature for a call from
    compiled code whatever constants it passes (module docstring, "One signature per call
    type"); a call from compiled code that Python has not compiled goes to the function's
    `compiled_twin` (module docstring, "A twin for compiled callers")."""

    _stage = False
    _twins = True  # False: compiled callers use this dispatcher's own compiles
    _twin = None

    def compile(self, sig):
        stage = self.py_func.__qualname__ if self._stage else None
        with scalar_loops(), memo_call_types(), _compiling_stage(stage):
            return super().compile(sig)

    def get_call_template(self, args, kws):
        if KERNEL_BUILD == "compile":
            args = [types.unliteral(a) for a in args]
            kws = {k: types.unliteral(v) for k, v in kws.items()}
        if self._twins and self._can_compile:
            _, folded = self.fold_argument_types(args, kws)
            if tuple(folded) not in self.overloads:
                return self.compiled_twin().get_call_template(args, kws)
        return super().get_call_template(args, kws)

    def get_overload(self, sig):
        """The compiled function of ``sig`` that a compiled caller links: this dispatcher's
        where Python compiled it, else its twin's (as `get_call_template` chose)."""
        args, _ = sigutils.normalize_signature(sig)
        if self._twin is not None and tuple(args) not in self.overloads:
            return self._twin.get_overload(sig)
        return super().get_overload(sig)

    def compiled_twin(self):
        """The dispatcher of the same function and options without a CPython wrapper and
        without machine code of its own (`StageDispatcher`), made on first use, with its
        own disk cache (numba's cache does not key by the wrapper)."""
        if self._twin is None:
            twin = StageDispatcher(py_func=self.py_func, locals=self.locals,
                                   targetoptions=dict(self.targetoptions,
                                                      no_cpython_wrapper=True))
            if not isinstance(self._cache, NullCache):
                twin.enable_caching()
                own = twin._cache._cache_file
                twin._cache._cache_file = IndexDataCacheFile(
                    own._cache_path, twin._cache._impl.filename_base + "-compiled",
                    own._source_stamp)
                _package_stamped(twin)
            self._twin = twin
        return self._twin


class StageDispatcher(Dispatcher):
    """A dispatcher without a CPython wrapper (``jit_stage``, and `Dispatcher.
    compiled_twin`): compiled callers only, which link its LLVM module in; its library
    gets no machine code of its own (module docstring, "No machine code for a stage")."""

    _stage = True
    _twins = False

    def __call__(self, *args, **kwargs):
        raise TypeError(f"{self.py_func.__module__}.{self.py_func.__qualname__} is a "
                        "compiled stage: only compiled code can call it")


def decorator(dispatcher=Dispatcher, twins=True, **options):
    """What ``numba.njit(cache=True, nogil=True, error_model="numpy", **options)`` does
    (``numba.core.decorators._jit``), with `dispatcher` for numba's CPU dispatcher and the
    disk cache keyed by `package_hash`; with ``NUMBA_DISABLE_JIT`` the plain Python
    function, as numba's own decorators return. The generated physics modules
    (`hydroftc.engine.codegen`) take their ``jit`` from here too."""
    targetoptions = {"nopython": True, "boundscheck": None, "nogil": True,
                     "error_model": "numpy", "no_cfunc_wrapper": True, **options}

    def decorate(fn):
        if config.DISABLE_JIT:
            return fn
        disp = dispatcher(py_func=fn, locals={}, targetoptions=dict(targetoptions))
        disp._twins = disp._twins and twins
        disp.enable_caching()
        return _package_stamped(disp)

    return decorate


jit = decorator(_nrt=False)
jit_alloc = decorator(_nrt=True)
jit_inline = decorator(inline="always", _nrt=False)
jit_loop = decorator(twins=False, _nrt=False)  # run_batch links the one Python compiled
jit_plugin = decorator(_nrt=True)
jit_parallel = decorator(twins=False, parallel=True, _nrt=True)
# ``jit`` without the CPython wrapper (module docstring)
jit_stage = decorator(StageDispatcher, no_cpython_wrapper=True, _nrt=False)



@intrinsic
def _expect_false(typingctx, cond):
    """``cond``, which LLVM is told is almost always false (``llvm.expect``): its branch's
    code goes after the hot path (block placement), out of the way of the instruction
    cache."""
    if not isinstance(cond, types.Boolean):
        return None

    def codegen(context, builder, signature, args):
        i1 = llvmir.IntType(1)
        fn = cgutils.get_or_insert_function(builder.module, llvmir.FunctionType(i1, [i1, i1]),
                                            "llvm.expect.i1")
        return builder.call(fn, [args[0], llvmir.Constant(i1, 0)])

    return types.boolean(cond), codegen


def unlikely(cond):
    """``if unlikely(failed):`` for a branch that a run takes at most once (a failure, the
    first sample): in compiled code `_expect_false` (inlined, numba's ``overload``), so
    LLVM lays the branch's code out after the hot path; called from Python, ``cond``."""
    return cond


@overload(unlikely, inline="always")
def _unlikely_compiled(cond):
    if isinstance(cond, types.Boolean):
        return lambda cond: _expect_false(cond)
    return None


KERNEL_BUILDS = ("run", "compile")
KERNEL_BUILD = os.environ.get("HYDROFTC_KERNEL_BUILD", "run")
if KERNEL_BUILD not in KERNEL_BUILDS:
    raise ValueError(f"HYDROFTC_KERNEL_BUILD={KERNEL_BUILD!r}: not one of {KERNEL_BUILDS}")
# LLVM level of a kernel's module passes: "run" keeps numba's (NUMBA_OPT, default 3)
KERNEL_OPT = None if KERNEL_BUILD == "run" else 1
# Which bundled estimators a kernel holds (``HYDROFTC_KERNEL_SET``; `engine.runner.
# kernel_estimators`): "used" (the "run" build's default) those the scenario's variants
# use, so a case-1 run compiles three of the four, no EKF (cold compile 25-44 % shorter,
# 18.7-29.6 s CPU in three windows of the shared 2-core machine: docs/performance.md);
# "all" (the "compile" build's) every bundled one: one kernel per arm structure, for work
# that runs many scenarios briefly (the test suite).
KERNEL_SETS = ("used", "all")
KERNEL_SET = os.environ.get("HYDROFTC_KERNEL_SET", "used" if KERNEL_BUILD == "run" else "all")
if KERNEL_SET not in KERNEL_SETS:
    raise ValueError(f"HYDROFTC_KERNEL_SET={KERNEL_SET!r}: not one of {KERNEL_SETS}")
# LLVM's inliner threshold (``HYDROFTC_INLINE_THRESHOLD``; 0 leaves LLVM's own, 250 at
# -O3): 10000 in the "run" build, so LLVM inlines the stages, the straight-line physics and
# the small per-joint functions into ``run_loop`` (a call passed every array as seven to
# nine words, about 600 stack words a step). Measured on case 1 (`ftc_paper`, ratio to the
# yardstick in the same process; docs/performance.md, "Eighth stop"): LLVM's own 2.53-2.65x,
# 400 the same, 600-3000 2.2-2.3x, 10000-100000 1.76-1.86x, with the same cold compile
# within the machine's noise. An LLVM option holds for the whole process: every numba
# compile after hydroftc is imported uses it. numba's cache does not key by it (a
# generated kernel's module name does: `hydroftc.engine.codegen`).
DEFAULT_INLINE_THRESHOLD = 10000 if KERNEL_BUILD == "run" else 0
_threshold = os.environ.get("HYDROFTC_INLINE_THRESHOLD", str(DEFAULT_INLINE_THRESHOLD))
if not _threshold.isdigit():
    raise ValueError(f"HYDROFTC_INLINE_THRESHOLD={_threshold!r}: not a whole number >= 0")
INLINE_THRESHOLD = int(_threshold)
if INLINE_THRESHOLD > 0:
    llvm.set_option("", f"-inline-threshold={INLINE_THRESHOLD}")
_opt_lock = threading.Lock()


@contextmanager
def kernel_compile():
    """Compile (or load from the cache) in here: numba's ``config.OPT`` is ``KERNEL_OPT``
    for the compiles that start inside (module docstring). One thread at a time: numba
    compiles one function at a time anyway."""
    if KERNEL_OPT is None:
        yield
        return
    with _opt_lock:
        config.reload_config()  # as in `scalar_loops`: no reload inside puts numba's back
        if KERNEL_OPT == int(config.OPT):
            yield
            return
        old = config.OPT
        config.OPT = type(old)(KERNEL_OPT)
        try:
            yield
        finally:
            config.OPT = old

"""The cache of generated modules (hydroftc.engine.cache): use records, pruning by age and
by size (least recently used first), the automatic prune, the ``hydroftc cache`` commands.
Fake modules and numba files in a temporary HYDROFTC_CACHE: nothing is compiled."""

import os
import sys
import time
import types

import pytest
from typer.testing import CliRunner

from hydroftc.cli import app
from hydroftc.engine import cache, codegen

DAY = 86400.0


@pytest.fixture
def folder(tmp_path, monkeypatch):
    monkeypatch.setenv("HYDROFTC_CACHE", str(tmp_path))
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("HYDROFTC_CACHE_PRUNE", "1")
    monkeypatch.setattr(cache, "_auto_pruned", False)
    d = tmp_path / "engine"
    (d / "__pycache__").mkdir(parents=True)
    return d


def name(i: int, kind: str = "gen") -> str:
    return f"hydroftc_{kind}_{i:020x}"


def fake_module(folder, modname, days_ago, py_bytes=100, cache_bytes=(200, 300),
                cache_folder=None):
    """``<modname>.py`` last used ``days_ago`` days ago and numba-like cache files of it;
    returns every path made (the .py first)."""
    t = time.time() - days_ago * DAY
    py = folder / f"{modname}.py"
    py.write_bytes(b"#" * py_bytes)
    paths = [py]
    where = folder / "__pycache__" if cache_folder is None else cache_folder
    for k, size in enumerate(cache_bytes):
        ext = "nbi" if k == 0 else f"{k}.nbc"
        f = where / f"{modname}.run_loop-{873 + k}.py311.{ext}"
        f.write_bytes(b"x" * size)
        paths.append(f)
    for p in paths:
        os.utime(p, (t, t))
    return paths


def existing(paths):
    return [p for p in paths if p.exists()]


def test_prune_by_age_removes_exactly_the_old_modules_and_their_files(folder):
    old = fake_module(folder, name(1), 40) + fake_module(folder, name(2, "kernel"), 31)
    young = fake_module(folder, name(3), 29) + fake_module(folder, name(4, "kernel"), 0.5)
    other = [folder / "notes.txt", folder / "__pycache__" / "other.cpython-311.pyc",
             folder / "hydroftc_gen_short.py"]  # not the generator's: never touched
    for p in other:
        p.write_text("keep")
        os.utime(p, (time.time() - 100 * DAY,) * 2)
    removed = cache.prune_cache(max_age_days=30, max_bytes=None)
    assert sorted(removed) == sorted(old)
    assert existing(old) == []
    assert existing(young) == young
    assert existing(other) == other


def test_prune_by_size_removes_the_least_recently_used_first(folder):
    mods = {i: fake_module(folder, name(i), days) for i, days in [(1, 3), (2, 1), (3, 4),
                                                                  (4, 2)]}
    assert cache.cached_modules()[0].size == 600  # .py and its two cache files
    removed = cache.prune_cache(max_age_days=None, max_bytes=1300)  # 2400 B: two go
    assert removed == mods[3] + mods[1]  # 4 and 3 days ago, in that order
    assert existing(mods[2] + mods[4]) == mods[2] + mods[4]
    assert sum(m.size for m in cache.cached_modules()) == 1200


def test_prune_by_age_then_by_size(folder):
    mods = {i: fake_module(folder, name(i), days) for i, days in [(1, 50), (2, 3), (3, 2),
                                                                  (4, 1)]}
    removed = cache.prune_cache(max_age_days=30, max_bytes=1200)
    assert removed == mods[1] + mods[2]  # the old one, then the least recent of the rest
    assert [m.name for m in cache.cached_modules()] == [name(3), name(4)]


def test_a_module_loaded_in_this_process_is_kept(folder, monkeypatch):
    a = fake_module(folder, name(1), 60)
    b = fake_module(folder, name(2), 50)
    monkeypatch.setitem(codegen._loaded, name(1), types.ModuleType(name(1)))
    assert cache.prune_cache(max_age_days=30) == b
    assert cache.clear_cache() == []
    assert existing(a) == a


def test_dry_run_lists_and_removes_nothing(folder):
    paths = fake_module(folder, name(1), 40) + fake_module(folder, name(2), 10)
    listed = cache.prune_cache(max_age_days=30, dry_run=True)
    assert listed == paths[:3]
    assert existing(paths) == paths
    assert cache.clear_cache(dry_run=True) == paths
    assert existing(paths) == paths
    assert cache.prune_cache(max_age_days=30) == listed


def test_vanished_files_are_no_error(folder, monkeypatch):
    paths = fake_module(folder, name(1), 40)
    (folder / f"{name(2)}.py").symlink_to(folder / "gone.py")  # stat: FileNotFoundError
    scan = cache._scan

    def racing_scan(d):  # another process removes a file after the listing
        out = scan(d)
        paths[1].unlink()
        return out

    monkeypatch.setattr(cache, "_scan", racing_scan)
    removed = cache.prune_cache(max_age_days=30)
    assert removed == [paths[0], paths[2]]  # what this call removed
    assert existing(paths) == []


def test_cache_files_without_their_py_and_stale_temp_files(folder):
    orphan = fake_module(folder, name(1), 40)[1:]
    (folder / f"{name(1)}.py").unlink()
    tmp_old, tmp_new = folder / f".{name(2)}.1234.tmp", folder / f".{name(3)}.99.tmp"
    for p, days in ((tmp_old, 2), (tmp_new, 0.1)):
        p.write_text("partial")
        os.utime(p, (time.time() - days * DAY,) * 2)
    assert [m.py for m in cache.cached_modules()] == [None]
    assert sorted(cache.prune_cache()) == sorted([tmp_old, *orphan])
    assert tmp_new.exists()


def test_numba_cache_dir_is_pruned_too(folder, monkeypatch, tmp_path):
    from numba.core.caching import UserProvidedCacheLocator

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    sub = UserProvidedCacheLocator.get_suitable_cache_subpath(str(folder / "m.py"))
    assert cache.numba_dirs(folder)[1] == tmp_path / "numba" / sub  # numba's own layout
    elsewhere = tmp_path / "numba" / sub
    elsewhere.mkdir(parents=True)
    paths = fake_module(folder, name(1), 40, cache_folder=elsewhere)
    assert cache.prune_cache() == paths
    assert existing(paths) == []


def test_touch_sets_the_last_use_and_keeps_the_mtime(folder):
    paths = fake_module(folder, name(1), 40)
    mtime = paths[0].stat().st_mtime_ns
    cache.touch(paths[0])
    assert paths[0].stat().st_mtime_ns == mtime  # numba's and Python's caches stay valid
    assert time.time() - cache.cached_modules()[0].last_use < 60
    assert cache.prune_cache() == []
    cache.touch(folder / "absent.py")  # no error


@pytest.fixture
def clean_loaded():
    before_loaded, before_sys = dict(codegen._loaded), set(sys.modules)
    yield
    for d in (codegen._loaded, sys.modules):
        for k in [k for k in d if k.startswith("hydroftc_gen_0000")]:
            del d[k]
    assert dict(codegen._loaded) == before_loaded and set(sys.modules) >= before_sys


def test_loading_records_use_and_a_new_module_prunes_once(folder, monkeypatch, clean_loaded):
    old1 = fake_module(folder, name(1), 40)
    old2 = fake_module(folder, name(2), 40)
    reused = fake_module(folder, name(3), 40, cache_bytes=())
    (folder / f"{name(3)}.py").write_text("STRUCTURE = None\n")
    os.utime(reused[0], (time.time() - 40 * DAY,) * 2)
    mtime = reused[0].stat().st_mtime_ns
    touched = []  # (on a relatime mount the import's read alone sets the atime too)
    monkeypatch.setattr(codegen, "touch", lambda p: (touched.append(p), cache.touch(p)))
    codegen._load_module(name(3), lambda: pytest.fail("exists: not written again"), None)
    assert touched == [reused[0]]
    assert time.time() - cache.cached_modules()[-1].last_use < 60  # its use recorded
    assert cache.cached_modules()[-1].name == name(3)
    assert reused[0].stat().st_mtime_ns == mtime
    assert not cache._auto_pruned  # an existing module: no prune
    assert existing(old1 + old2) == old1 + old2
    codegen._load_module(name(4), lambda: "STRUCTURE = None\n", None)  # new: prunes
    assert cache._auto_pruned
    assert existing(old1 + old2) == []
    assert existing(reused) == reused  # loaded (and touched)
    assert (folder / f"{name(4)}.py").exists()
    again = fake_module(folder, name(5), 40)
    codegen._load_module(name(6), lambda: "STRUCTURE = None\n", None)
    assert existing(again) == again  # once per process


def test_threads_loading_a_stage_and_its_loop_module_at_once_get_one_of_each(folder,
                                                                           clean_loaded):
    """A sweep's threads start their setups at once: each loads the structure's stage
    module, then a loop module that imports names from it (`codegen.loop_source`). A module
    sits in sys.modules while it executes, so without `codegen._load_lock` one thread's
    loop module imported from another thread's half-executed copy of the stage module
    ("cannot import name '_fail'", measured in a two-thread sweep)."""
    import threading

    stage, loop = name(7), name(8)
    stage_src = "import time\ntime.sleep(0.3)  # a stage module defines ~100 functions\n" \
        "STRUCTURE = None\nVALUE = object()\n"
    loop_src = f"from {stage} import VALUE\nSTRUCTURE = None\n"
    start = threading.Barrier(2)
    got, errors = [], []

    def load():
        start.wait()
        try:
            s = codegen._load_module(stage, lambda: stage_src, None)
            lp = codegen._load_module(loop, lambda: loop_src, None)
            got.append((s, lp))
        except Exception as err:  # noqa: BLE001  (reported below)
            errors.append(err)

    threads = [threading.Thread(target=load) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    (s1, l1), (s2, l2) = got
    assert s1 is s2 and l1 is l2 and l1.VALUE is s1.VALUE
    assert sys.modules[stage] is s1


def test_auto_prune_can_be_turned_off(folder, monkeypatch):
    paths = fake_module(folder, name(1), 40)
    monkeypatch.setenv("HYDROFTC_CACHE_PRUNE", "0")
    cache.auto_prune()
    assert existing(paths) == paths
    monkeypatch.setenv("HYDROFTC_CACHE_PRUNE", "1")
    cache.auto_prune()
    assert existing(paths) == []


def test_cli_info_prune_clear(folder):
    old = fake_module(folder, name(1), 40)
    young = fake_module(folder, name(2, "kernel"), 2)
    other = folder / "notes.txt"
    other.write_text("keep")
    r = CliRunner().invoke(app, ["cache", "info"])
    assert r.exit_code == 0, r.output
    assert f"{folder}: 2 modules, 1.17 KiB" in r.output
    assert "(40.0 days ago)" in r.output and "(2.0 days ago)" in r.output
    r = CliRunner().invoke(app, ["cache", "prune", "--dry-run"])
    assert r.exit_code == 0, r.output
    assert name(1) in r.output and name(2, "kernel") not in r.output
    assert "would remove 1 modules (600 B, 3 files)" in r.output
    assert existing(old) == old
    r = CliRunner().invoke(app, ["cache", "prune", "--max-age-days", "1"])
    assert r.exit_code == 0, r.output
    assert "removed 2 modules" in r.output and f"{folder}: 0 modules, 0 B" in r.output
    assert existing(old + young) == []
    again = fake_module(folder, name(3), 0)
    r = CliRunner().invoke(app, ["cache", "clear"])
    assert r.exit_code == 0, r.output
    assert "removed 1 modules" in r.output
    assert existing(again) == [] and other.exists()


def test_cli_prune_by_size_and_invalid_options(folder):
    fake_module(folder, name(1), 2, py_bytes=2**20)
    fake_module(folder, name(2), 1, py_bytes=2**20)
    r = CliRunner().invoke(app, ["cache", "prune", "--max-gb", "0.0015"])  # 1.5 MiB
    assert r.exit_code == 0, r.output
    assert [m.name for m in cache.cached_modules()] == [name(2)]
    for opt in ("--max-gb", "--max-age-days"):
        r = CliRunner().invoke(app, ["cache", "prune", opt, "-1"])
        assert r.exit_code == 2
        assert f"error: {opt}: must be finite and >= 0" in r.output


def test_compile_lock_waits_for_another_process_and_is_pruned_with_its_module(folder):
    """`cache.compile_lock`: while another process holds a module's lock, a second
    acquisition waits for its release (or goes on after ``wait_s``); the lock file is one
    of the module's files, pruned with it."""
    import subprocess

    mod = name(7, "kernel")
    holder = subprocess.Popen(
        [sys.executable, "-c",
         "import sys, time\nfrom hydroftc.engine.cache import compile_lock\n"
         f"with compile_lock({mod!r}):\n    print('held', flush=True)\n    time.sleep(1.5)\n"],
        stdout=subprocess.PIPE, text=True, env=os.environ.copy())
    try:
        assert holder.stdout.readline().strip() == "held"
        t0 = time.monotonic()
        with cache.compile_lock(mod, wait_s=0.3):  # gives up waiting: goes on without it
            gave_up = time.monotonic() - t0
        t0 = time.monotonic()
        with cache.compile_lock(mod):  # waits for the holder's release
            waited = time.monotonic() - t0
    finally:
        holder.wait(timeout=30)
    assert 0.25 < gave_up < 1.0
    assert waited > 0.5  # the holder slept 1.5 s after saying so
    with cache.compile_lock(mod):  # free now: at once
        pass
    paths = fake_module(folder, mod, 40)
    lock = folder / f"{mod}.lock"
    assert lock.exists() and lock in cache.cached_modules()[0].files
    assert sorted(cache.prune_cache(max_age_days=30)) == sorted(paths + [lock])
    assert not lock.exists()


@pytest.mark.slow  # one cold compile of case 1's kernel, and a load of it
def test_two_processes_starting_one_kernel_compile_it_once(tmp_path):
    """Two processes that start the same (uncompiled) kernel at once: one compiles
    ``run_loop``, the other waits on the module's lock and loads numba's cache."""
    import subprocess

    code = (
        "import numba.core.event as ev\n"
        "compiled = []\n"
        "class L(ev.Listener):\n"
        "    def on_start(self, e): pass\n"
        "    def on_end(self, e):\n"
        "        d = e.data.get('dispatcher')\n"
        "        if d is not None and d.py_func.__name__ == 'run_loop': compiled.append(1)\n"
        "ev.register('numba:compile', L())\n"
        "from hydroftc import load_scenario, simulate\n"
        "simulate(load_scenario('case1'), t_end=0.001, variant='ftc_paper')\n"
        "print('compiled' if compiled else 'loaded')\n")
    env = dict(os.environ, HYDROFTC_CACHE=str(tmp_path / "h"),
               NUMBA_CACHE_DIR=str(tmp_path / "nb"), HYDROFTC_KERNEL_BUILD="run",
               NUMBA_NUM_THREADS="1")
    procs = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                              text=True, env=env) for _ in range(2)]
    outs = sorted(p.communicate(timeout=600)[0].strip() for p in procs)
    assert all(p.returncode == 0 for p in procs)
    assert outs == ["compiled", "loaded"]


def test_numba_caches_a_jit_function_under_the_package_hash(tmp_path):
    """numba checks a cached function against its own file only, not the files of the
    callees it links in; hydroftc's decorators add the package's hash to the stamp of the
    index file, so an edit anywhere in hydroftc discards the cache (`hydroftc._jit`), and
    an unchanged package hits it in the next process."""
    import pickle
    import subprocess

    from hydroftc._jit import package_hash

    (tmp_path / "stamped_mod.py").write_text(
        "from hydroftc._jit import jit\n\n\n@jit\ndef f(x):\n    return x + 1.0\n")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "nb"),
               PYTHONPATH=os.pathsep.join([str(tmp_path), os.environ.get("PYTHONPATH", "")]))
    code = ("import stamped_mod as m; m.f(1.0); "
            "print(sum(m.f.stats.cache_hits.values()), sum(m.f.stats.cache_misses.values()))")
    runs = [subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                           text=True, check=True).stdout.split() for _ in range(2)]
    assert runs == [["0", "1"], ["1", "0"]]  # compiled, then loaded
    (index,) = (tmp_path / "nb").rglob("*.nbi")
    with index.open("rb") as fh:
        pickle.load(fh)  # numba's version
        stamp, _ = pickle.loads(fh.read())
    assert stamp[1] == package_hash()

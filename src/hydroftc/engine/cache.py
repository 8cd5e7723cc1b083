"""The folder of the generated modules (`hydroftc.engine.codegen`) and its pruning.

A module's name hashes the package sources, so every code change leaves the old modules
and their numba files behind. Loading a module records its use (`touch`); `prune_cache`
removes the modules not used for ``max_age_days``, then the least recently used ones while
the folder exceeds ``max_bytes``. `hydroftc.engine.codegen` calls `auto_prune` (the
defaults, once per process) when it writes a new module; ``HYDROFTC_CACHE_PRUNE=0`` turns
that off.

"Last use" is the access time of the module's ``.py`` (or its modification time if later):
`touch` sets the access time and leaves the modification time alone, as Python's bytecode
cache is keyed on it, and so is numba's cache index up to the versions that stamp the
source by its content (numba PR #10659; 0.68.1 does, ``numba>=0.59`` is allowed): a new
mtime there would recompile every function of the module (about a minute) on each start.

A module's files: ``<folder>/<name>.py`` and every entry of numba's cache folders whose
name starts with ``<name>.`` (``__pycache__``, or numba's folder for ``<folder>`` under
``NUMBA_CACHE_DIR``): numba's ``.nbi``/``.nbc`` and Python's ``.pyc``.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

DEFAULT_MAX_AGE_DAYS = 30.0
DEFAULT_MAX_BYTES = 2 * 2**30
TMP_MAX_AGE_S = 86400.0  # a writer's ".<name>.<pid>.tmp" older than this was left by a crash
_NAME = re.compile(r"hydroftc_(gen|kernel)_[0-9a-f]{20}")
_TMP = re.compile(r"\.(hydroftc_(gen|kernel)_[0-9a-f]{20})\.\d+\.tmp")


def cache_dir() -> Path:
    """Folder of the generated modules: ``$HYDROFTC_CACHE/engine`` or ``~/.cache/hydroftc/engine``."""
    root = os.environ.get("HYDROFTC_CACHE")
    base = Path(root) if root else Path.home() / ".cache" / "hydroftc"
    return base / "engine"


def numba_dirs(folder: Path) -> list[Path]:
    """The folders where numba (and Python's bytecode cache) keep the compiled code of the
    modules in ``folder``: its ``__pycache__``, and with ``NUMBA_CACHE_DIR`` numba's folder
    for it there (``<dirname>_<sha1 of the absolute path>``, numba's
    ``get_suitable_cache_subpath``)."""
    dirs = [folder / "__pycache__"]
    if os.environ.get("NUMBA_CACHE_DIR"):
        path = os.path.abspath(folder)
        sub = f"{os.path.basename(path)}_{hashlib.sha1(path.encode()).hexdigest()}"
        dirs.append(Path(os.environ["NUMBA_CACHE_DIR"]) / sub)
    return dirs


COMPILE_WAIT_S = 900.0  # longest wait for another process's compile before compiling anyway


@contextlib.contextmanager
def compile_lock(name: str, wait_s: float = COMPILE_WAIT_S):
    """Hold ``<cache_dir>/<name>.lock`` (an exclusive ``flock``) while compiling module
    ``name``: processes that start the same kernel at once (a test run's workers, a
    sweep's process pool, Dask workers on one machine) compile it once; the others wait,
    then load numba's cache. Measured: the two workers of a cold test run both compiled
    the case-1 kernel, at the same time (23 and 16 s of CPU). After ``wait_s`` (a hung holder) it goes on
    without the lock; a holder that dies releases it. No lock where ``fcntl`` is missing
    (Windows) or the folder is not writable."""
    try:
        import fcntl
    except ImportError:
        yield
        return
    folder = cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(folder / f"{name}.lock", os.O_RDWR | os.O_CREAT, 0o644)
    except OSError:
        yield
        return
    try:
        deadline = time.monotonic() + wait_s
        locked = False
        while True:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                locked = True
                break
            except BlockingIOError:
                if time.monotonic() > deadline:
                    break
                time.sleep(0.1)
        try:
            yield
        finally:
            if locked:
                fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def touch(path: Path) -> None:
    """Record a use of the module at ``path``: access time now, modification time kept
    (module docstring). A read-only cache is no error."""
    with contextlib.suppress(OSError):
        os.utime(path, ns=(time.time_ns(), path.stat().st_mtime_ns))


@dataclass
class CachedModule:
    """A generated module: its ``.py`` (None when only cache files are left) and the
    cache files of it; ``last_use`` in seconds since the epoch, ``size`` in bytes."""

    name: str
    py: Path | None = None
    files: list[Path] = field(default_factory=list)
    last_use: float = 0.0
    size: int = 0


def _scan(folder: Path) -> tuple[list[CachedModule], list[tuple[Path, float]]]:
    """The modules of ``folder``, least recently used first, and the writers' temporary
    files with their modification times. Files that vanish meanwhile are left out."""
    mods: dict[str, CachedModule] = {}
    tmps = []
    for d in [folder, *numba_dirs(folder)]:
        try:
            entries = list(os.scandir(d))
        except OSError:  # no such folder (yet), or unreadable
            continue
        for e in entries:
            name, _, rest = e.name.partition(".")
            try:
                if d == folder:
                    if rest == "py" and _NAME.fullmatch(name):
                        st = e.stat()
                        m = mods.setdefault(name, CachedModule(name))
                        m.py, m.size = Path(e.path), m.size + st.st_size
                        m.last_use = max(st.st_atime, st.st_mtime)
                    elif rest == "lock" and _NAME.fullmatch(name):  # compile_lock's
                        mods.setdefault(name, CachedModule(name)).files.append(Path(e.path))
                    elif _TMP.fullmatch(e.name):
                        tmps.append((Path(e.path), e.stat().st_mtime))
                elif _NAME.fullmatch(name) and e.is_file():
                    st = e.stat()
                    m = mods.setdefault(name, CachedModule(name))
                    m.files.append(Path(e.path))
                    m.size += st.st_size
                    if m.py is None:  # cache files only: their newest write is the last use
                        m.last_use = max(m.last_use, st.st_mtime)
            except FileNotFoundError:  # removed by another process
                continue
    for m in mods.values():
        m.files.sort()
    return sorted(mods.values(), key=lambda m: (m.last_use, m.name)), sorted(tmps)


def cached_modules(folder: Path | None = None) -> list[CachedModule]:
    """The generated modules in ``folder`` (default `cache_dir`), least recently used first."""
    return _scan(cache_dir() if folder is None else folder)[0]


def _in_use() -> set[str]:
    from . import codegen

    # copies first: another thread may import meanwhile (a sweep's thread pool)
    return set(codegen._loaded.copy()) | set(sys.modules.copy())


def _remove(paths, dry_run: bool) -> list[Path]:
    done = []
    for path in paths:
        try:
            if not dry_run:
                path.unlink()
            done.append(path)
        except FileNotFoundError:  # another process was first
            pass
    return done


def _prune(dry_run: bool, select) -> list[Path]:
    """Remove the modules for which ``select(module, total_bytes)`` is true, least recently
    used first (never one loaded in this process), and the stale temporary files."""
    mods, tmps = _scan(cache_dir())
    keep = _in_use()
    now = time.time()
    removed = _remove([p for p, mtime in tmps if now - mtime > TMP_MAX_AGE_S], dry_run)
    total = sum(m.size for m in mods)
    for m in mods:
        if m.name not in keep and select(m, total):
            removed += _remove([m.py] if m.py is not None else [], dry_run)
            removed += _remove(m.files, dry_run)
            total -= m.size
    return removed


def prune_cache(max_age_days: float | None = DEFAULT_MAX_AGE_DAYS,
                max_bytes: int | None = DEFAULT_MAX_BYTES, dry_run: bool = False) -> list[Path]:
    """Remove the generated modules (each with its cache files) not used for
    ``max_age_days`` days, then, while the folder's modules and their cache files exceed
    ``max_bytes``, the least recently used ones; and writers' temporary files older than a
    day. ``None`` disables a limit. A module loaded in this process is never removed.
    Returns the paths removed (with ``dry_run``: that would be removed; nothing is)."""
    cutoff = None if max_age_days is None else time.time() - 86400.0 * max_age_days
    # least recently used first: the aged-out modules go first, then the others by size
    return _prune(dry_run, lambda m, total: (cutoff is not None and m.last_use < cutoff)
                  or (max_bytes is not None and total > max_bytes))


def clear_cache(dry_run: bool = False) -> list[Path]:
    """Remove every generated module and its cache files (but those loaded in this process)
    and the temporary files older than a day (younger ones may be a writer's at work)."""
    return _prune(dry_run, lambda m, total: True)


_auto_pruned = False


def auto_prune() -> None:
    """`prune_cache` with the defaults, at most once per process; off with
    ``HYDROFTC_CACHE_PRUNE=0``. Errors (a read-only cache) are ignored."""
    global _auto_pruned
    if _auto_pruned or os.environ.get("HYDROFTC_CACHE_PRUNE", "1").strip() == "0":
        return
    _auto_pruned = True
    with contextlib.suppress(OSError):
        prune_cache()

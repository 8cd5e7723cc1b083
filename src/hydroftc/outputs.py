"""What comes out of a run: crash-safe files, provenance, and the size of a run beforehand.

Every output is written to a temporary file in the destination folder and renamed into
place (``os.replace`` is atomic on POSIX and Windows), so an interrupted write leaves either
the old file or none, never a truncated one. ``metrics.json`` is written last and records
the run's ``status``: a folder without it holds no finished run.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import platform
import shlex
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from importlib import metadata
from pathlib import Path
from typing import Any

from ._version import __version__

__all__ = ["RunEstimate", "atomic_path", "estimate_run", "git_commit", "provenance",
           "write_json_atomic", "write_netcdf_atomic", "write_text_atomic"]

LIBRARIES = ("numpy", "scipy", "numba", "xarray", "h5netcdf", "h5py", "pydantic",
             "matplotlib", "typer", "plotly")
US_PER_STEP = 2.0  # closed loop, paper arm, one variant (docs/performance.md: 0.8-2.0 us/step, EKF slowest)
BYTES_PER_VALUE = 8


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; on success rename it to ``path``, on any
    error (KeyboardInterrupt included) delete it and leave ``path`` untouched."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual mode
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomic(path: str | Path, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_json_atomic(path: str | Path, obj: Any) -> Path:
    return write_text_atomic(path, json.dumps(obj, indent=2, allow_nan=False,
                                              default=_json_default))


def _json_default(o):
    try:
        import numpy as np

        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
    except ImportError:  # pragma: no cover
        pass
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_netcdf_atomic(ds, path: str | Path) -> Path:
    """``ds.to_netcdf`` (h5netcdf) through a temporary file."""
    with atomic_path(path) as tmp:
        ds.to_netcdf(tmp, engine="h5netcdf")
    return Path(path)


def git_commit(start: str | Path | None = None) -> str | None:
    """The commit of the checkout holding the package source (``+dirty`` with local
    changes), or None when it is not run from a git checkout."""
    here = Path(start) if start is not None else Path(__file__).resolve().parent
    if not any((p / ".git").exists() for p in (here, *here.parents)):
        return None
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True,
                             text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=here, capture_output=True, text=True, timeout=10,
                               check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return sha + ("+dirty" if dirty else "") if sha else None


def _lib_versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for name in LIBRARIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def provenance(scenario_toml: str, *, seeds: dict[str, int],
               argv: list[str] | None = None) -> dict[str, Any]:
    """What produced an output: package version, git commit (from a checkout), the fully
    resolved scenario (TOML text), seeds, platform, library versions, command line, time."""
    return {
        "hydroftc_version": __version__,
        "git_commit": git_commit(),
        "command": _command(sys.argv if argv is None else argv),
        "created_utc": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "seeds": seeds,
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "machine": platform.machine(),
        "libraries": _lib_versions(),
        "scenario_toml": scenario_toml,
    }


def _command(argv: list[str]) -> str:
    """The command line as the user typed it (``hydroftc ...`` for the CLI)."""
    if argv and (argv[0].endswith(("cli.py", "hydroftc", "__main__.py"))):
        argv = ["hydroftc", *argv[1:]]
    return shlex.join(argv)


class RunEstimate(dict):
    """``steps``, ``rows``, ``output_bytes`` (all variants, in memory and on disk) and
    ``seconds`` (simulation time, compiled kernel) of a run, before it starts."""

    def text(self) -> str:
        return (f"{self['steps']:.3g} steps x {self['variants']} variant(s): about "
                f"{_human_bytes(self['output_bytes'])} of output and "
                f"{_human_seconds(self['seconds'])} of simulation")


def estimate_run(sc, n_variants: int | None = None) -> RunEstimate:
    """Output size and run time of scenario ``sc`` (a `Scenario`) before running it."""
    from .engine.signals import offsets
    from .model.library import get_model

    n = get_model(sc.arm).arm.n
    _, width = offsets(n)
    t = sc.time
    steps = round(t.t_end / t.dt)
    rows = steps // t.save_every + 1
    nv = len(sc.variants) if n_variants is None else n_variants
    return RunEstimate(steps=steps, rows=rows, variants=nv,
                       output_bytes=rows * width * BYTES_PER_VALUE * nv,
                       seconds=steps * nv * US_PER_STEP * 1e-6 * max(1.0, n / 2))


def _human_bytes(b: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if b < 1024 or unit == "PiB":
            return f"{b:.3g} {unit}"
        b /= 1024
    return f"{b:.3g} EiB"  # pragma: no cover


def _human_seconds(s: float) -> str:
    if s < 120:
        return f"{s:.3g} s"
    if s < 2 * 3600:
        return f"{s / 60:.3g} min"
    if s < 3 * 86400:
        return f"{s / 3600:.3g} h"
    return f"{s / 86400:.3g} days"


COMPILE_SECONDS = 25  # cold compile of a generated closed-loop kernel (17-21 s case 1, 25 s case 2, 2 cores)


def kernel_is_cached() -> bool:
    """True when numba's disk cache holds a compiled generated closed-loop kernel
    (`hydroftc.engine.codegen.generated_kernel`; a later start loads it in about a
    second); False before the first run."""
    from .engine.cache import cache_dir, numba_dirs

    return any(d.is_dir() and any(d.glob("hydroftc_kernel_*.run_loop-*.nbi"))
               for d in numba_dirs(cache_dir()))

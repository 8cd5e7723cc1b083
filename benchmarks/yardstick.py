"""Load the yardstick (``../shared/reference/scalar_case1.py``) in this process without
writing beside it.

`runpy.run_path` runs its module-level code (it compiles, runs its own 30 s once and prints
its line). Its ``cache=True`` would put numba's cache in a ``__pycache__`` beside the file:
in the shared folder, which is read-only for this project, and keyed to run_path's module
name, so that a later ``python scalar_case1.py`` fails to load it. numba picks the cache
folder when a function is decorated, so numba's cache folder is set to one in hydroftc's cache
(``$HYDROFTC_CACHE/yardstick``) for the time of the load.
"""

from __future__ import annotations

import runpy
from pathlib import Path

from numba.core import config

from hydroftc.engine.cache import cache_dir

#: where the yardstick lies: ``../shared/reference/scalar_case1.py`` beside the repository
DEFAULT_PATH = Path(__file__).resolve().parents[2] / "shared" / "reference" / "scalar_case1.py"


def load_yardstick(path: Path) -> dict:
    """The yardstick's globals (``run``, ``D2R``, ...), its numba cache in
    ``$HYDROFTC_CACHE/yardstick``."""
    old = config.CACHE_DIR
    config.CACHE_DIR = str(cache_dir().parent / "yardstick")  # beside the engine's
    try:
        return runpy.run_path(str(path))
    finally:
        config.CACHE_DIR = old

"""Run the user's estimator of examples/my_estimator.py through the fault benchmark.

    PYTHONPATH=src .venv/bin/python examples/bench_my_estimator.py out/bench_alpha_beta \
        --runs 2 --t-end 3 --workers 1

`hydroftc.bench.bench_faults` with ``estimators=["alpha_beta", "jump_hold"]``: the plug-in
next to a bundled estimator, scored alike (docs/benchmark.md); prints the scoreboard. The
spawned sweep workers import ``my_estimator`` again (`register_estimator` put its module
in ``$HYDROFTC_ESTIMATOR_MODULES``), so the folder of this file must be importable there:
it is, because it is on ``sys.path`` here and the workers inherit ``PYTHONPATH``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))
# spawned workers find my_estimator through PYTHONPATH
os.environ["PYTHONPATH"] = os.pathsep.join(
    [str(HERE)] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])

import my_estimator  # noqa: E402  (registers "alpha_beta")

from hydroftc.bench import bench_faults  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="output folder (resumable)")
    ap.add_argument("--machine", default="case1", help="case1 or case2")
    ap.add_argument("--runs", type=int, default=2, help="runs per fault class")
    ap.add_argument("--t-end", type=float, default=3.0, help="horizon, s")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    res = bench_faults(a.out, machine=a.machine, runs=a.runs, seed=a.seed, t_end=a.t_end,
                       workers=a.workers, estimators=[my_estimator.SPEC.name, "jump_hold"])
    print(res.markdown)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

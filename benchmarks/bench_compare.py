"""Two source trees of headingctl side by side, in one run: batch speed and first-run cost.

For each tree (``--old`` and ``--new``, paths to a checkout's ``src`` folder) this runs, in
fresh interpreters taking turns (old, new, old, new, …, so that the machine's drift over the
run falls on both alike):

(a) the batch engine on the benchmark grid of ``bench_batch.py`` (dynamic bicycle + DC motor +
    double-loop P, 20° step, 5 s at 1 ms), kernels already compiled: the median of the
    rounds' times, and new / old;
(b) with an empty kernel cache (a fresh ``NUMBA_CACHE_DIR``), the first batch of 64 scenarios
    (what a first ``sweep`` or ``design`` pays to compile), and
(c) with an empty kernel cache, the first ``headingctl design --speeds 4 10 20 --json``, end
    to end, as a new user runs it after installing.

Usage::

    python benchmarks/bench_compare.py --old /path/to/old/src --new src [--scenarios N]
        [--rounds R] [--skip-design]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_TIMED = r"""
import sys, time
import numpy as np
from headingctl.control import inner_gain_critical
from headingctl.paper import paper_setup
from headingctl.sim.batch import simulate_batch
try:
    from headingctl.params import LoopParams
except ImportError:  # trees before LoopParams moved beside the other parameter records
    from headingctl.control.loop import LoopParams

n, mode = int(sys.argv[1]), sys.argv[2]
setup = paper_setup()
ka = inner_gain_critical(setup.actuator)
base = setup.bicycle() if callable(setup.bicycle) else setup.bicycle  # a method in older trees
speeds, kps, f = np.linspace(2.0, 25.0, 25), np.geomspace(0.03, 2.0, 40), np.linspace(0.7, 1.3, 10)
V, K, F, R = (a.ravel()[:n] for a in np.meshgrid(speeds, kps, f, f, indexing="ij"))
params = LoopParams.from_setup(setup, V,
    cornering_stiffness_front_axle=base.cornering_stiffness_front_axle * F,
    cornering_stiffness_rear_axle=base.cornering_stiffness_rear_axle * R)
t0 = time.perf_counter()
simulate_batch(params.take(slice(0, 64)), kp=K[:64], inner_gain=ka)
first = time.perf_counter() - t0
if mode == "first":
    print(first)
else:
    t0 = time.perf_counter()
    simulate_batch(params, kp=K, inner_gain=ka)
    print(time.perf_counter() - t0)
"""


def _python(src: str, args: list[str], env: dict[str, str]) -> float:
    out = subprocess.run(
        [sys.executable, "-c", _TIMED, *args], env=env, capture_output=True, text=True
    )
    if out.returncode:
        sys.exit(f"{src}: the timed run failed:\n{out.stderr}")
    return float(out.stdout.strip().splitlines()[-1])


def _env(src: str, cache: str | None = None) -> dict[str, str]:
    env = dict(os.environ, PYTHONPATH=str(Path(src).resolve()))
    if cache is not None:
        env["NUMBA_CACHE_DIR"] = cache
    return env


def _design(src: str, cache: str) -> float:
    env = _env(src, cache)
    t0 = time.perf_counter()
    cmd = "import sys; from headingctl.cli import main; sys.argv[0] = 'headingctl'; main()"
    subprocess.run(
        [sys.executable, "-c", cmd, "design", "--speeds", "4", "10", "20", "--json"],
        env=env,
        check=True,
        capture_output=True,
    )
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--old", required=True, help="the old tree's src folder")
    ap.add_argument("--new", required=True, help="the new tree's src folder")
    ap.add_argument("--scenarios", type=int, default=100_000)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--skip-design", action="store_true")
    a = ap.parse_args()
    trees = {"old": a.old, "new": a.new}
    with tempfile.TemporaryDirectory() as tmp:
        first: dict[str, float] = {}
        design: dict[str, float] = {}
        for name, src in trees.items():  # (b), (c): each with caches of its own, empty
            first[name] = _python(src, ["64", "first"], _env(src, f"{tmp}/{name}-b"))
            if not a.skip_design:
                design[name] = _design(src, f"{tmp}/{name}-c")
        warm: dict[str, list[float]] = {k: [] for k in trees}
        for _ in range(a.rounds):  # (a), compiled kernels from (b)'s caches
            for name, src in trees.items():
                warm[name].append(
                    _python(src, [str(a.scenarios), "warm"], _env(src, f"{tmp}/{name}-b"))
                )
    med = {k: statistics.median(v) for k, v in warm.items()}
    print(
        f"(a) batch of {a.scenarios} scenarios, compiled (median of {a.rounds} rounds, taking "
        "turns):"
    )
    for k in trees:
        print(f"    {k}: {med[k]:7.2f} s   rounds {', '.join(f'{x:.2f}' for x in warm[k])}")
    print(f"    new / old = {med['new'] / med['old']:.3f}")
    print("(b) first batch of 64 scenarios, empty kernel cache:")
    for k in trees:
        print(f"    {k}: {first[k]:7.1f} s")
    if design:
        print("(c) first `headingctl design --speeds 4 10 20 --json`, empty caches:")
        for k in trees:
            print(f"    {k}: {design[k]:7.1f} s")


if __name__ == "__main__":
    main()

"""The fast backend's code-generation tricks, each on and off, in one run.

The tricks of :mod:`headingctl.sim.backends.llvm` (LLVM ``freeze`` on the lane selects, the
SLP vectoriser during compilation, a 64-byte-aligned stack frame) are chosen by the
environment variable ``HEADINGCTL_FAST_TRICKS``. This runs the batch of ``bench_batch.py``
(``--scenarios`` of its grid, compiled kernels) with each set in fresh interpreters taking
turns, each set with a kernel cache of its own, and prints each set's median time against
the set in use. A trick is kept only where its row shows it pays on the machine at hand.

Usage::

    python benchmarks/bench_tricks.py [--scenarios N] [--rounds R]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
from pathlib import Path

from bench_compare import _python

SETS = ("freeze,slp", "slp", "freeze", "none", "freeze,slp,aligned_frame")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, default=100_000)
    ap.add_argument("--rounds", type=int, default=3)
    a = ap.parse_args()
    src = str(Path(__file__).resolve().parents[1] / "src")
    times: dict[str, list[float]] = {s: [] for s in SETS}
    with tempfile.TemporaryDirectory() as tmp:

        def env(s: str) -> dict[str, str]:
            return dict(
                os.environ, PYTHONPATH=src, NUMBA_CACHE_DIR=f"{tmp}/{s}", HEADINGCTL_FAST_TRICKS=s
            )

        for s in SETS:  # compile each set once, into its own cache
            _python(src, ["64", "first"], env(s))
        for _ in range(a.rounds):
            for s in SETS:
                times[s].append(_python(src, [str(a.scenarios), "warm"], env(s)))
    ref = statistics.median(times[SETS[0]])
    print(f"batch of {a.scenarios} scenarios, compiled, median of {a.rounds} rounds (turns):")
    for s in SETS:
        m = statistics.median(times[s])
        print(f"  {s:28s} {m:7.2f} s  {m / ref:6.3f} x the set in use ({SETS[0]})")


if __name__ == "__main__":
    main()

"""A 10^3-scenario follow sweep against the loop of single-scenario follow runs.

The sweep: ISO 3888-2 (W = 1.5 m: the paper gives no width), the paper's vehicle on the
default (dynamic) plant with the DC motor, the paper's 20 m/s gains (Kp 1.2, Kr 0.2 s, Ka
critical damping), the default tracker (pure pursuit, k = 0.3 s) at 50 Hz, over 40 entry
speeds (5-12 m/s) x 25 lookaheads L0 (1-10 m, log-spaced): 1000 scenarios, written by
``headingctl.sweep.run_sweep`` to a Parquet table (the same as ``headingctl sweep``).

Against it, in the same run:

* the library loop: ``headingctl.follow.follow`` called once per scenario in one process,
  on an evenly spaced subset of the same scenarios (every ``--every``-th), half of it run
  before the sweeps and half after, scaled to 10^3; each run's figures are checked against
  the sweep's row for that scenario (equal, bit for bit);
* the command-line loop: ``headingctl follow --json`` as a new process per scenario (what
  a shell loop over the scenarios does), on a smaller subset (``--cli``), scaled.

The sweep runs in this process (a loop over each chunk's rows: the tracker closes the
loop around the vehicle's position at every tracker sample, which the batch engine cannot
do) and, with ``--workers N``, also on a local Dask cluster of N worker processes (its
table checked equal to the in-process one). Usage::

    python benchmarks/bench_follow.py [--workers N] [--every 21] [--cli 5]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from headingctl.control import CascadedP
from headingctl.follow import follow
from headingctl.follow_sweep import FOLLOW_METRICS, follow_row, setup_for
from headingctl.sweep import PARAM_FIELDS, load_config, plan, run_sweep

CONFIG = """
[loop]
plant = "dynamic"
actuator = "motor"
kp = 1.2
yaw_rate_gain = 0.2
chunk_size = 25

[follow]
course = "iso3888-2"
width = 1.5
tracker = "pure-pursuit"

[grid]
speed = {{ start = 5.0, stop = 12.0, num = {speeds} }}
lookahead_base = {{ geomspace = [1.0, 10.0], num = {lookaheads} }}
"""


#: What the ``headingctl`` console script runs.
ENTRY = "import sys; from headingctl.cli import main; sys.exit(main(sys.argv[1:]))"


def same(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--workers", type=int, default=None, help="also the sweep on N Dask worker processes"
    )
    ap.add_argument(
        "--every", type=int, default=21, help="library loop: every k-th scenario"
    )  # 21: prime to the 25 lookaheads, so the subset meets all of them
    ap.add_argument("--cli", type=int, default=5, help="command-line loop: this many scenarios")
    ap.add_argument("--speeds", type=int, default=40, help="speeds of the grid")
    ap.add_argument("--lookaheads", type=int, default=25, help="lookaheads of the grid")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "follow.toml").write_text(
            CONFIG.format(speeds=args.speeds, lookaheads=args.lookaheads)
        )
        cfg = load_config(folder / "follow.toml")
        pl = plan(cfg)
        n = len(pl)
        # warm up: the kernels compiled and the course laid out once, outside the timings
        cols = pl.columns
        spec = cfg.follow
        assert spec is not None

        def single(i: int) -> dict:
            values = {f: float(cols[f][i]) for f in PARAM_FIELDS}
            r = follow(
                setup_for(cfg.setup, values),
                "iso3888-2",
                speed=values["speed"],
                controller=CascadedP(
                    kp=float(cols["kp"][i]),
                    inner_gain=float(cols["inner_gain"][i]),
                    yaw_rate_gain=float(cols["yaw_rate_gain"][i]),
                ),
                tracker="pure-pursuit",
                tracker_options={"lookahead_base": float(cols["lookahead_base"][i])},
                vehicle_width=1.5,
            )
            return follow_row(r)

        single(0)
        subset = list(range(0, n, args.every))
        # the loop takes turns with the sweeps: half its runs before, half after
        first, second = subset[0::2], subset[1::2]
        rows: dict[int, dict] = {}
        t0 = time.perf_counter()
        rows.update({i: single(i) for i in first})
        t_loop = time.perf_counter() - t0
        sweeps = []
        for workers in (None, args.workers) if args.workers else (None,):
            out = folder / f"follow-{workers}.parquet"
            t0 = time.perf_counter()
            run_sweep(pl, out, workers=workers)
            sweeps.append((workers, time.perf_counter() - t0))
        table = pq.read_table(folder / "follow-None.parquet").to_pydict()
        if args.workers:
            other = pq.read_table(folder / f"follow-{args.workers}.parquet").to_pydict()
            assert all(same(a, b) for k in table for a, b in zip(table[k], other[k], strict=True))
        t0 = time.perf_counter()
        rows.update({i: single(i) for i in second})
        t_loop += time.perf_counter() - t0
        equal = all(same(rows[i][k], table[k][i]) for i in subset for k in FOLLOW_METRICS)

        cli = list(np.linspace(0, n - 1, args.cli).round().astype(int))
        env = {**os.environ}
        t0 = time.perf_counter()
        for i in cli:
            res = subprocess.run(
                [
                    sys.executable, "-c", ENTRY, "follow", "--course", "iso3888-2",
                    "--width", "1.5", "--speed", repr(float(cols["speed"][i])),
                    "--kp", "1.2", "--yaw-rate-gain", "0.2",
                    "--lookahead-base", repr(float(cols["lookahead_base"][i])), "--json",
                ],
                capture_output=True, text=True, env=env, check=True,
            )  # fmt: skip
            d = json.loads(res.stdout)
            assert d["max_cross_track_error"] == table["max_cross_track_error"][i], i
        t_cli = time.perf_counter() - t0

    per_sweep = sweeps[0][1] / n
    passed = sum(bool(x) for x in table["passed"])
    print(
        f"{n} scenarios: ISO 3888-2, {args.speeds} speeds 5-12 m/s x {args.lookaheads} "
        f"lookaheads 1-10 m; {passed} pass"
    )
    head = ("method", "scenarios", "time [s]", "per scenario [s]", "x 1000 [s]", "/ sweep")
    print(f"{head[0]:<44} {head[1]:>9} {head[2]:>9} {head[3]:>17} {head[4]:>11} {head[5]:>8}")
    lines = [(f"sweep ({f'{w} Dask workers' if w else 'in process'})", n, t) for w, t in sweeps]
    lines += [
        ("library loop: follow() per scenario", len(subset), t_loop),
        ("command-line loop: headingctl follow", len(cli), t_cli),
    ]
    for name, k, t in lines:
        per = t / k
        print(
            f"{name:<44} {k:>9} {t:>9.1f} {per:>17.3f} {per * 1000:>11.0f} {per / per_sweep:>8.2f}"
        )
    print(f"the library loop's {len(subset)} runs equal their sweep rows: {equal}")
    print(f"load average before the end: {os.getloadavg()[0]:.2f} ({os.cpu_count()} cores)")


if __name__ == "__main__":
    main()

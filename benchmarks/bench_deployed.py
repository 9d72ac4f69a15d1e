"""The batch engine's deployed backend against a loop of single deployed runs.

The paper's vehicle at 10 m/s, the 2019 design's neighbourhood (Kp 1.2, Kr 0.2 s), 20°
step, 5 s at 1 ms, over the robustness box of ``design --robust`` (nominal, 16 corners,
seeded samples), with one sample of delay, a 12-bit motor encoder and gyro noise: per
scenario, the deployed batch (``simulate_batch(..., deployment=...)``), a loop of
``simulate_deployed`` runs, and the ideal sampled controller on the batch engine's
general kernel, at 100 Hz and 1 kHz. Rounds take turns; the median is printed.

    python3 benchmarks/bench_deployed.py [--rounds 3]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
import warnings

from headingctl.control import CascadedP, inner_gain_critical
from headingctl.control.deployment import Deployment
from headingctl.design import Cases
from headingctl.paper import paper_setup
from headingctl.sim import Scenario
from headingctl.sim.batch import simulate_batch
from headingctl.sim.deployed import simulate_deployed

SETUP = paper_setup()
KA = inner_gain_critical(SETUP.actuator)
DEPLOYMENT = Deployment(
    delay_samples=1, quantize_motor_angle=2 * math.pi / 4096, noise_yaw_rate=0.005, seed=1
)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    warnings.simplefilter("ignore")  # 100 Hz is below 20 x the inner loop's bandwidth
    for rate, count in ((100.0, 33), (1000.0, 4)):
        params = Cases(samples=16).params(SETUP, 10.0).take(slice(0, count))
        S = len(params)
        kw = dict(kp=1.2, yaw_rate_gain=0.2, inner_gain=KA, sample_rate=rate)

        def batch(params=params, kw=kw) -> None:
            simulate_batch(params, deployment=DEPLOYMENT, **kw)

        def singles(params=params, rate=rate) -> None:
            for i in range(len(params)):
                sc = Scenario(
                    setup=params.setup_at(i),
                    speed=10.0,
                    sample_rate=rate,
                    controller=CascadedP(kp=1.2, yaw_rate_gain=0.2, inner_gain=KA),
                )
                simulate_deployed(sc, DEPLOYMENT.for_scenario(i))

        def ideal(params=params, kw=kw) -> None:
            simulate_batch(params, **kw)

        runs = {"deployed batch": batch, "loop of simulate_deployed": singles, "ideal": ideal}
        for f in runs.values():  # compile and warm up
            f()
        times: dict[str, list[float]] = {k: [] for k in runs}
        for _ in range(args.rounds):
            for name, f in runs.items():
                t = time.perf_counter()
                f()
                times[name].append((time.perf_counter() - t) / S)
        print(f"{rate:g} Hz, {S} scenarios of 5 s:")
        for name, ts in times.items():
            print(f"  {name:28s} {statistics.median(ts) * 1e3:9.3f} ms per scenario")


if __name__ == "__main__":
    main()

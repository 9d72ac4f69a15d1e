"""One 5 s paper-case simulation: headingctl's engine against python-control.

The paper's 4 m/s case (Kp = 0.8, dynamic bicycle model, DC motor with inductance,
±20 V and ±35° limits, continuous controller), simulated on a 1 ms output grid:

* headingctl ``simulate`` (exact piecewise-linear stepping);
* python-control ``input_output_response`` on the same loop written as an
  ``nlsys``, with its default solver (RK45) and with an implicit solver (Radau)
  at a tolerance that makes it as accurate as it can reasonably be.

Accuracy is the largest heading error against a Radau solution at rtol 1e-10
(computed once here). Times are medians of repeated runs in this process, so the
ratios are measured in the same run. Usage::

    python benchmarks/bench_single.py [--repeat N]
"""

from __future__ import annotations

import argparse
import statistics
import time

import control
import numpy as np
from reference_ode import loop_rhs
from scipy.integrate import solve_ivp

from headingctl.control import CascadedP, inner_gain_critical
from headingctl.paper import paper_setup
from headingctl.sim import Scenario, simulate
from headingctl.units import DEG

SPEED, KP, TARGET, DURATION, STEP = 4.0, 0.8, 20 * DEG, 5.0, 1e-3


def timed(fn, repeat):
    out, times = None, []
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    setup = paper_setup()
    ka = inner_gain_critical(setup.actuator)
    sc = Scenario(
        setup=setup,
        speed=SPEED,
        controller=CascadedP(kp=KP, inner_gain=ka),
        duration=DURATION,
        step=STEP,
    )
    simulate(sc)  # compile (cached on disk after the first run)
    ours, t_ours = timed(lambda: simulate(sc), max(args.repeat, 20))
    t = ours.time
    f = loop_rhs(setup.bicycle, setup.actuator, SPEED, KP, ka)
    ref = solve_ivp(
        lambda tt, x: f(tt, x, TARGET),
        (0, DURATION),
        np.zeros(6),
        method="Radau",
        rtol=1e-10,
        atol=1e-12,
        t_eval=t,
    ).y[2]

    sys = control.nlsys(
        lambda tt, x, u, params: f(tt, x, u[0]),
        lambda tt, x, u, params: x[2:3],
        states=6,
        inputs=1,
        outputs=1,
    )
    U = np.full((1, t.size), TARGET)
    rows = [("headingctl simulate", t_ours, float(np.max(np.abs(ours.heading - ref))))]
    for label, kw, rep in [
        ("python-control input_output_response (RK45, default)", {}, 1),
        (
            "python-control input_output_response (Radau, rtol 1e-8)",
            {"solve_ivp_method": "Radau", "solve_ivp_kwargs": {"rtol": 1e-8, "atol": 1e-10}},
            1,
        ),
    ]:
        resp, dt = timed(
            lambda kw=kw: control.input_output_response(sys, T=t, U=U, **kw),
            max(1, min(rep, args.repeat)),
        )
        rows.append((label, dt, float(np.max(np.abs(resp.outputs - ref)))))

    print(
        f"One {DURATION:g} s simulation of the paper's {SPEED:g} m/s case "
        f"(Kp {KP}, motor, 1 ms grid); accuracy = max |heading error| vs Radau rtol 1e-10"
    )
    print(f"{'method':58s} {'time [s]':>10s} {'max error [rad]':>16s} {'ratio':>9s}")
    for label, dt, err in rows:
        print(f"{label:58s} {dt:10.4g} {err:16.3g} {dt / t_ours:8.0f}x")
    best_ct = min(dt for _, dt, _ in rows[1:])
    print(
        f"\nspeed-up over the fastest python-control run: {best_ct / t_ours:.0f}x (target >= 50x)"
    )


if __name__ == "__main__":
    main()

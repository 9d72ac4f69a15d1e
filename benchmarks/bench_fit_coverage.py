"""Coverage of ``headingctl fit``'s 95 % intervals over many noise realisations.

The axle stiffnesses are fitted (the ``stiffness`` stage: output-error on the linear
bicycle, each log's gyro and accelerometer biases and initial state as nuisance) to one
noise-free log with fresh seeded noise each time, and the share of seeds whose interval
holds the true value is counted. For 95 % intervals it should lie in 90-98 % (over 200
seeds a binomial count of 95 % has a standard deviation of 3 seeds, 1.5 %).

Two sources of the noise-free log, both with the stiffnesses off the paper's (front
−25 %, rear +25 %), 10 m/s:

* ``independent``: the linear bicycle integrated here from its force balances by scipy's
  ``solve_ivp`` (DOP853, rtol 1e-10), a random piecewise-linear steering, 2.5 s at 50 Hz;
* ``simulator``: the project's simulator (``headingctl.simulate``, motor and P + yaw-rate
  control following a heading series), 4 s at 50 Hz.

Noise: gyro σ_r = 0.005 rad/s with a bias of 0.01 rad/s, accelerometer σ_a = 0.05 m/s²
(white, Gaussian). Also printed: the mean relative error of the estimates (their bias)
and the ratio of the estimates' scatter over the seeds to the standard error the fit
reports (1 if the intervals are as wide as they should be). Usage::

    python benchmarks/bench_fit_coverage.py [--seeds 200] [--source independent|simulator|both]
"""

from __future__ import annotations

import argparse
import time
import warnings

import numpy as np
from scipy.integrate import solve_ivp

import headingctl as hc
from headingctl.fit import fit_stage, log_from_arrays

SETUP = hc.paper_setup()
CF0, CR0 = SETUP.axle_stiffness
TRUTH = (0.75 * CF0, 1.25 * CR0)
SPEED = 10.0
SIGMA_R, SIGMA_A, BIAS = 0.005, 0.05, 0.01


def independent_log() -> dict[str, np.ndarray]:
    """The linear bicycle from its force balances, integrated by solve_ivp (from rest)."""
    v = SETUP.vehicle
    m, iz, lf, lr = v.mass, v.yaw_inertia, v.lf, v.lr
    cf, cr = TRUTH
    t = np.arange(0.0, 2.5, 0.02)
    knots = np.arange(0.0, t[-1] + 0.25, 0.25)
    values = np.random.default_rng(1).uniform(-0.05, 0.05, knots.size)
    values[0] = 0.0
    delta = np.interp(t, knots, values)

    def forces(tt, x):
        d = np.interp(tt, t, delta)
        return cf * (d - (x[0] + lf * x[1]) / SPEED), -cr * (x[0] - lr * x[1]) / SPEED

    def rhs(tt, x):
        fyf, fyr = forces(tt, x)
        return [(fyf + fyr) / m - SPEED * x[1], (lf * fyf - lr * fyr) / iz]

    sol = solve_ivp(
        rhs,
        (t[0], t[-1]),
        [0.0, 0.0],
        t_eval=t,
        method="DOP853",
        rtol=1e-10,
        atol=1e-12,
        max_step=0.02,
    )
    ay = np.array([sum(forces(tt, x)) / m for tt, x in zip(t, sol.y.T, strict=True)])
    return {
        "time": t,
        "speed": np.full(t.size, SPEED),
        "steering_angle": delta,
        "yaw_rate": sol.y[1],
        "lateral_acceleration": ay,
    }


def simulator_log() -> dict[str, np.ndarray]:
    """The project's simulator on the vehicle with the true stiffnesses, closed loop."""
    import dataclasses

    tires = dataclasses.replace(
        SETUP.tires, method="given", front_axle=TRUTH[0], rear_axle=TRUTH[1]
    )
    setup = dataclasses.replace(SETUP, tires=tires)
    assert np.allclose(setup.axle_stiffness, TRUTH)
    ka = hc.inner_gain_critical(setup.actuator)
    ref = hc.Reference(
        kind="series", times=[0.0, 1.0, 2.0, 3.0], values=np.radians([6.0, -5.0, 8.0, -3.0])
    )
    run = hc.simulate(
        hc.Scenario(
            setup=setup,
            speed=SPEED,
            reference=ref,
            duration=4.0,
            step=0.02,
            controller=hc.CascadedP(kp=0.3, inner_gain=ka, yaw_rate_gain=0.1),
        )
    )
    return {
        "time": run.time,
        "speed": np.full(run.time.size, SPEED),
        "steering_angle": run.steering_angle,
        "yaw_rate": run.yaw_rate,
        "lateral_acceleration": run.lateral_acceleration,
    }


def coverage(base: dict[str, np.ndarray], seeds: int) -> dict[str, object]:
    hits = np.zeros(2, dtype=int)
    errors, stds = [], []
    for seed in range(seeds):
        g = np.random.default_rng(1000 + seed)
        n = base["time"].size
        sig = dict(base)
        sig["yaw_rate"] = base["yaw_rate"] + BIAS + g.normal(0.0, SIGMA_R, n)
        sig["lateral_acceleration"] = base["lateral_acceleration"] + g.normal(0.0, SIGMA_A, n)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            res = fit_stage("stiffness", [log_from_arrays(sig)], SETUP)
        row, srow = [], []
        for k, (name, truth) in enumerate(
            zip(
                ("cornering_stiffness_front_axle", "cornering_stiffness_rear_axle"),
                TRUTH,
                strict=True,
            )
        ):
            e = res.estimate(name)
            hits[k] += e.ci_low <= truth <= e.ci_high
            row.append(e.value / truth - 1.0)
            srow.append(e.std / truth)
        errors.append(row)
        stds.append(srow)
    err, sd = np.array(errors), np.array(stds)
    return {
        "hits": hits,
        "share": hits / seeds,
        "bias": err.mean(axis=0),
        "scatter_over_se": err.std(axis=0, ddof=1) / np.sqrt(np.mean(sd**2, axis=0)),
        "se": np.sqrt(np.mean(sd**2, axis=0)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--source", choices=("independent", "simulator", "both"), default="both")
    args = ap.parse_args()
    sources = ("independent", "simulator") if args.source == "both" else (args.source,)
    print(
        f"truth: C_f = {TRUTH[0]:.6g} N/rad (paper −25 %), C_r = {TRUTH[1]:.6g} N/rad "
        f"(paper +25 %); {SPEED:g} m/s; σ_r = {SIGMA_R} rad/s, bias {BIAS} rad/s, "
        f"σ_a = {SIGMA_A} m/s²; {args.seeds} seeds"
    )
    ok = True
    for source in sources:
        base = independent_log() if source == "independent" else simulator_log()
        t0 = time.perf_counter()
        c = coverage(base, args.seeds)
        dt = time.perf_counter() - t0
        for k, axle in enumerate(("front", "rear")):
            share = float(c["share"][k])
            inside = 0.90 <= share <= 0.98
            ok &= inside
            print(
                f"{source:<11} {axle:<5}: covered {c['hits'][k]}/{args.seeds} = "
                f"{share:.1%} ({'inside' if inside else 'OUTSIDE'} 90-98 %), mean error "
                f"{c['bias'][k]:+.3%}, standard error {c['se'][k]:.3%}, scatter / "
                f"standard error {c['scatter_over_se'][k]:.3f}"
            )
        print(f"{source:<11} {dt:.1f} s ({dt / args.seeds * 1e3:.0f} ms per fit)")
    raise SystemExit(0 if ok else 1)


if __name__ == "__main__":
    main()

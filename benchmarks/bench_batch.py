"""Batch engine on 10^5 scenarios against python-control and the machine's arithmetic peak.

The family: dynamic bicycle model + DC motor (with inductance, ±20 V, ±35°) + the double-loop
P controller, continuous controller, 20° step, 5 s at 1 ms. The grid: 25 speeds (2-25 m/s) ×
40 outer gains (0.03-2, geometric) × 10 front × 10 rear cornering-stiffness factors (0.7-1.3):
100 000 scenarios. All figures are measured in this one run:

(a) python-control ``input_output_response`` (default solver) on a few of the same scenarios,
    its time per scenario extrapolated to the whole grid;
(b) python-control ``forced_response`` of the linearised loop (no saturation) likewise;
(c) a float64 matrix multiply (numpy, all cores) as the machine's arithmetic peak, and the
    share of it the engine reaches, counting the flops one scenario-step needs.

Each method's accuracy (largest heading error on the sampled scenarios, rad) is against a
Radau solution at rtol 1e-10. Usage::

    python benchmarks/bench_batch.py [--scenarios N] [--sample K]
"""

from __future__ import annotations

import argparse
import time
import warnings

import control
import numpy as np
from reference_ode import loop_rhs
from scipy.integrate import solve_ivp

from headingctl.control import CascadedP, inner_gain_critical
from headingctl.control.loop import assemble
from headingctl.paper import paper_setup
from headingctl.params import LoopParams
from headingctl.sim.batch import simulate_batch
from headingctl.units import DEG

TARGET, DURATION, STEP = 20 * DEG, 5.0, 1e-3


def grid(n_total: int):
    speeds = np.linspace(2.0, 25.0, 25)
    kps = np.geomspace(0.03, 2.0, 40)
    f = np.linspace(0.7, 1.3, 10)
    V, K, F, R = (a.ravel() for a in np.meshgrid(speeds, kps, f, f, indexing="ij"))
    return V[:n_total], K[:n_total], F[:n_total], R[:n_total]


def peak_gflops(n: int = 3000, repeat: int = 5) -> float:
    """The median of ``repeat`` timed n x n float64 products (numpy, all cores) [GFLOP/s]."""
    a, b = np.random.default_rng(0).random((2, n, n))
    a @ b
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        a @ b
        ts.append(time.perf_counter() - t0)
    time.sleep(1.0)  # the product's threads idle again before anything else is timed
    return 2 * n**3 / float(np.median(ts)) / 1e9


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, default=100_000)
    ap.add_argument("--sample", type=int, default=4, help="scenarios timed with python-control")
    args = ap.parse_args()
    setup = paper_setup()
    ka = inner_gain_critical(setup.actuator)
    base = setup.bicycle
    V, K, F, R = grid(args.scenarios)
    S = V.size
    params = LoopParams.from_setup(
        setup,
        V,
        cornering_stiffness_front_axle=base.cornering_stiffness_front_axle * F,
        cornering_stiffness_rear_axle=base.cornering_stiffness_rear_axle * R,
    )
    simulate_batch(params.take(slice(0, 64)), kp=K[:64], inner_gain=ka)  # compile / load cache
    # the median of three runs: this machine's timings vary by several per cent run to run.
    # The peak is measured before, between and after them, and the largest taken: a share
    # of a peak measured while the machine was slow would flatter the engine
    runs, peaks = [], [peak_gflops()]
    for _ in range(3):
        t0 = time.perf_counter()
        res = simulate_batch(params, kp=K, inner_gain=ka, duration=DURATION, step=STEP)
        runs.append(time.perf_counter() - t0)
        peaks.append(peak_gflops())
    t_batch = float(np.median(runs))

    rng = np.random.default_rng(1)
    pick = rng.choice(S, size=min(args.sample, S), replace=False)
    t = np.arange(round(DURATION / STEP) + 1) * STEP
    err_ours, err_io, err_fr, t_io, t_fr = [], [], [], [], []
    for i in pick:
        p = params.take(int(i))
        from dataclasses import replace

        b = replace(
            base,
            cornering_stiffness_front_axle=float(p.cornering_stiffness_front_axle[0]),
            cornering_stiffness_rear_axle=float(p.cornering_stiffness_rear_axle[0]),
        )
        f = loop_rhs(b, setup.actuator, float(V[i]), float(K[i]), ka)
        ref = solve_ivp(
            lambda tt, x, f=f: f(tt, x, TARGET),
            (0, DURATION),
            np.zeros(6),
            method="Radau",
            rtol=1e-10,
            atol=1e-12,
            t_eval=t,
        ).y[2]
        ours = simulate_batch(p, kp=K[i : i + 1], inner_gain=ka, trace_every=1)
        err_ours.append(np.max(np.abs(ours.traces[0, :, 0] - ref)))
        sys = control.nlsys(
            lambda tt, x, u, params, f=f: f(tt, x, u[0]),
            lambda tt, x, u, params: x[2:3],
            states=6,
            inputs=1,
            outputs=1,
        )
        t1 = time.perf_counter()
        io = control.input_output_response(sys, T=t, U=np.full((1, t.size), TARGET))
        t_io.append(time.perf_counter() - t1)
        err_io.append(np.max(np.abs(io.outputs - ref)))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loop = assemble(p, controller=CascadedP(kp=float(K[i]), inner_gain=ka), warn=False)
        lay = loop.layout
        x = [
            lay.index(nm)
            for nm in (
                "lateral_velocity",
                "yaw_rate",
                "heading",
                "motor_current",
                "motor_speed",
                "motor_angle",
            )
        ]
        M = loop.mode_matrices()[0, 4]  # both channels linear: the linearised loop
        lin = control.ss(M[np.ix_(x, x)], M[x, lay.index("reference")][:, None], np.eye(6)[2:3], 0)
        t1 = time.perf_counter()
        fr = control.forced_response(lin, T=t, U=np.full(t.size, TARGET))
        t_fr.append(time.perf_counter() - t1)
        err_fr.append(np.max(np.abs(fr.outputs - ref)))

    per = t_batch / S
    io_total, fr_total = np.mean(t_io) * S, np.mean(t_fr) * S
    nx, nch = 6, 2
    # a scenario-step as the kernel takes it: each new state is nx products and nx additions
    # (nx - 1 between the products, one for the constant column); each channel one step
    # ahead likewise (its coupling to the earlier channels is folded into its row once per
    # mode, not computed per step). A fused multiply-add counts as two.
    flops = 2 * nx * nx + 2 * nch * nx
    gf = flops * S * (t.size - 1) / t_batch / 1e9
    peak = max(peaks)
    print(
        f"{S} scenarios × {t.size - 1} steps (dynamic + motor + double loop, 5 s at 1 ms); "
        f"python-control timed on {len(pick)} of them"
    )
    print(
        f"{'method':52s} {'time for all':>14s} {'max error [rad]':>16s} {'ratio':>10s} "
        f"{'target':>8s}"
    )
    print(
        f"{'headingctl batch engine (median of 3 runs)':52s} {t_batch:12.2f} s "
        f"{max(err_ours):16.2e} {'1x':>10s} {'':>8s}"
    )
    print(
        f"{'(a) control.input_output_response (extrapolated)':52s} {io_total:12.0f} s "
        f"{max(err_io):16.2e} {io_total / t_batch:9.0f}x {'>= 1e4x':>8s}"
    )
    print(
        f"{'(b) control.forced_response, linear (extrapolated)':52s} {fr_total:12.0f} s "
        f"{max(err_fr):16.2e} {fr_total / t_batch:9.0f}x {'>= 100x':>8s}"
    )
    print(
        f"(c) float64 matmul peak {peak:.1f} GFLOP/s (the largest of "
        f"{', '.join(f'{p:.1f}' for p in peaks)}); engine {gf:.1f} GFLOP/s counting "
        f"{flops} flops per scenario-step = {100 * gf / peak:.1f} % of peak (target >= 30 %)"
    )
    # what the metrics compute per step besides: lateral acceleration (v̇_y + V r reads v_y,
    # r and the steering angle: 3 products, 2 additions), the normalised heading and the
    # error (2), and the error integral's sum (1); the peak steering angle and rate are
    # peaks of motor states, scaled once at the end
    full = flops + 5 + 2 + 1
    print(
        f"    counting also the outputs the metrics read ({full} flops): "
        f"{100 * gf * full / flops / peak:.1f} % of peak"
    )
    print(
        f"    (runs: {', '.join(f'{r:.2f} s' for r in runs)}; {per * 1e6:.1f} us per scenario; "
        f"stable {np.mean(res.metrics['stable']):.1%}, "
        f"settled {np.mean(res.metrics['settled']):.1%}; forced_response ignores the "
        "saturations, hence its error)"
    )


if __name__ == "__main__":
    main()

"""The nonlinear plant in the batch engine against scipy and CommonRoad, per scenario.

One run times, on the same closed loop (paper vehicle with Hewson's stiffness, Fiala
tires at μ 0.9, DC motor, double loop with K_p 0.705, K_r 0.170 (the issue's 20 m/s design) and the
critical inner gain, a 20°
step, 5 s at 1 ms, speeds 4-20 m/s):

- ``batch``: :func:`headingctl.sim.batch.simulate_batch` with ``plant="nonlinear"`` on
  ``--scenarios`` scenarios (the nonlinear backend, numba's threads);
- ``LSODA``, ``Radau``: scipy's ``solve_ivp`` on the loop written out below (Python
  right-hand side, the saturations as clips, output on the 1 ms grid), at ``--rtol``;
- ``CommonRoad``: ``vehicle_dynamics_st`` of ``commonroad-vehicle-models`` (linear tires,
  its own model) closed with the same controller and motor and integrated by
  ``scipy.integrate.odeint`` at its default tolerances, as its users do;

the scipy and CommonRoad rows on ``--ivp-scenarios`` of the batch's speeds. The error of
each is its largest heading error against a tight Radau solution (rtol 1e-10, atol 1e-12)
of its own model; the batch's on the same speeds, through :func:`~headingctl.sim.simulate`
(each scenario of a batch is its single run, tests/test_nonlinear_batch.py).

Run: ``PYTHONPATH=src python3 benchmarks/bench_nonlinear.py``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numba
import numpy as np
from scipy.integrate import odeint, solve_ivp

from headingctl.control import CascadedP, inner_gain_critical
from headingctl.models.single_track import SingleTrackParams, derivatives
from headingctl.paper import paper_setup
from headingctl.params import LoopParams
from headingctl.sim import Scenario, simulate
from headingctl.sim.batch import simulate_batch
from headingctl.units import DEG

TARGET = 20.0 * DEG
KP, KR = 0.705, 0.170  # the p-yawrate design at 20 m/s
MU = 0.9
DURATION = 5.0
STEP = 1e-3


def _setup():
    s = paper_setup()
    return dataclasses.replace(s, tires=dataclasses.replace(s.tires, friction=MU))


def loop_rhs(setup, speed):
    """f(t, x) of the closed loop on our plant: x = (v_y, r, θ, i, ω, θ_m)."""
    a = setup.actuator
    sp = SingleTrackParams.from_bicycle(setup.bicycle, friction=MU, tire=setup.tires.model)
    N, ka = a.gear_ratio, inner_gain_critical(a)

    def f(t, x):
        vy, r, th, i, w, thm = x
        dc = min(max(KP * (TARGET - th) - KR * r, -a.steering_limit), a.steering_limit)
        u = min(max(ka * (N * dc - thm), -a.voltage_limit), a.voltage_limit)
        dx = derivatives([vy, r, th, 0.0, 0.0, speed], [thm / N, 0.0], sp)
        return [
            dx[0],
            dx[1],
            r,
            (u - a.resistance * i - a.back_emf_constant * w) / a.inductance,
            (a.torque_constant * i - a.viscous_friction * w) / a.rotor_inertia,
            w,
        ]

    return f, 6, 2


def commonroad_params(setup):
    """A CommonRoad parameter set for the paper's vehicle (the mapping of
    tests/test_single_track.py: μ = p_dy1, C_S = −p_ky1 / p_dy1 per unit load, the same
    for both axles; here C_S keeps the total stiffness, (C_f + C_r) / (μ m g))."""
    from vehiclemodels.parameters_vehicle1 import parameters_vehicle1

    p = parameters_vehicle1()
    b = setup.bicycle
    g = 9.81
    c_s = (b.cornering_stiffness_front_axle + b.cornering_stiffness_rear_axle) / (MU * b.mass * g)
    p.m, p.I_z, p.a, p.b, p.h_s = b.mass, b.yaw_inertia, b.lf, b.lr, 0.0
    p.tire.p_dy1, p.tire.p_ky1 = MU, -c_s * MU
    # the actuator limits act upstream (controller and motor): their steering limits wide
    p.steering.min, p.steering.max, p.steering.v_min, p.steering.v_max = -1.5, 1.5, -100, 100
    return p


def commonroad_rhs(setup, speed):
    """f(x, t) of the same controller and motor closing CommonRoad's vehicle_dynamics_st:
    x = (s_x, s_y, δ, v, ψ, r, β, i, ω, θ_m), its steering rate input ω / N."""
    from vehiclemodels.vehicle_dynamics_st import vehicle_dynamics_st

    a = setup.actuator
    p = commonroad_params(setup)
    N, ka = a.gear_ratio, inner_gain_critical(a)

    def f(x, t):
        th, r = x[4], x[5]
        i, w, thm = x[7], x[8], x[9]
        dc = min(max(KP * (TARGET - th) - KR * r, -a.steering_limit), a.steering_limit)
        u = min(max(ka * (N * dc - thm), -a.voltage_limit), a.voltage_limit)
        fv = vehicle_dynamics_st(x[:7], [w / N, 0.0], p)
        return [
            *fv,
            (u - a.resistance * i - a.back_emf_constant * w) / a.inductance,
            (a.torque_constant * i - a.viscous_friction * w) / a.rotor_inertia,
            w,
        ]

    x0 = np.zeros(10)
    x0[3] = speed
    return f, x0, 4


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, default=2000)
    ap.add_argument("--ivp-scenarios", type=int, default=3)
    ap.add_argument("--rtol", type=float, default=1e-6, help="solve_ivp's rtol (atol 1e-3 of it)")
    args = ap.parse_args()
    setup = _setup()
    ka = inner_gain_critical(setup.actuator)
    speeds = np.linspace(4.0, 20.0, args.scenarios)
    t = np.arange(round(DURATION / STEP) + 1) * STEP
    pick = np.linspace(0, args.scenarios - 1, args.ivp_scenarios).round().astype(int)

    params = LoopParams.from_setup(setup, speeds)
    # compile (and warm) first: the batch's time is the run's, not numba's
    simulate_batch(
        params.take(pick[:1]),
        kp=KP,
        inner_gain=ka,
        yaw_rate_gain=KR,
        plant="nonlinear",
        duration=0.1,
    )
    t_batch, res = _timed(
        lambda: simulate_batch(
            params, kp=KP, inner_gain=ka, yaw_rate_gain=KR, plant="nonlinear", duration=DURATION
        )
    )
    stable = int(np.count_nonzero(res.metrics.stable))

    rows = {"batch": [], "LSODA": [], "Radau": [], "CommonRoad": []}
    tight = {"method": "Radau", "rtol": 1e-10, "atol": 1e-12, "t_eval": t}
    for k in pick:
        v = float(speeds[k])
        c = CascadedP(kp=KP, inner_gain=ka, yaw_rate_gain=KR)
        r = simulate(Scenario(setup=setup, speed=v, controller=c, plant="nonlinear"))
        f, nx, ih = loop_rhs(setup, v)
        ref = solve_ivp(f, (0.0, DURATION), np.zeros(nx), **tight).y[ih]
        rows["batch"].append((t_batch / args.scenarios, np.max(np.abs(r.heading - ref))))
        for method in ("LSODA", "Radau"):
            kw = {"method": method, "rtol": args.rtol, "atol": 1e-3 * args.rtol, "t_eval": t}
            dt, sol = _timed(
                lambda f=f, kw=kw, nx=nx: solve_ivp(f, (0.0, DURATION), np.zeros(nx), **kw)
            )
            rows[method].append((dt, np.max(np.abs(sol.y[ih] - ref))))
        g, x0, jh = commonroad_rhs(setup, v)
        cref = solve_ivp(lambda tt, x, g=g: g(x, tt), (0.0, DURATION), x0, **tight).y[jh]
        dt, y = _timed(lambda g=g, x0=x0: odeint(g, x0, t))
        rows["CommonRoad"].append((dt, np.max(np.abs(y[:, jh] - cref))))

    base = np.mean([x[0] for x in rows["batch"]])
    print(
        f"nonlinear plant (Fiala, μ {MU}), motor, 20° step, {DURATION:g} s at {STEP * 1e3:g} ms, "
        f"speeds 4-20 m/s; batch of {args.scenarios} on {numba.get_num_threads()} threads, "
        f"the others on {args.ivp_scenarios} of its speeds (solve_ivp rtol {args.rtol:g}); "
        f"{stable} of {args.scenarios} stable, peak friction use up to "
        f"{np.nanmax(res.metrics.peak_friction_use_front_axle):.2f}"
    )
    print(f"{'method':<40} {'time / scenario':>16} {'batch faster':>13} {'max heading error':>18}")
    names = {
        "batch": "headingctl batch (nonlinear)",
        "LSODA": "scipy solve_ivp LSODA",
        "Radau": "scipy solve_ivp Radau",
        "CommonRoad": "CommonRoad vehicle_dynamics_st + odeint",
    }
    for key, label in names.items():
        dt = np.mean([x[0] for x in rows[key]])
        err = max(x[1] for x in rows[key])
        print(f"{label:<40} {dt * 1e3:>13.2f} ms {dt / base:>12.0f}× {err:>15.1e} rad")


if __name__ == "__main__":
    main()

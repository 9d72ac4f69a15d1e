"""Write the example drives for ``headingctl fit``: fit-drive-10mps.csv and fit-drive-15mps.csv.

Each is a 15 s drive logged at 100 Hz, made by the project's simulator on the paper's
vehicle with its axle stiffnesses off the paper's values — front +25 %, rear −25 % (the
"true" vehicle the fit should find) — under P + yaw-rate heading control with the DC
motor, the controller digital at 100 Hz (so the logged motor voltage is held over each
sample, as a real drive's command is). The heading follows a step, a steady left-hand
circle, a steady right-hand one and a return (a lateral acceleration of about ±1.1 m/s²),
at 10 and 15 m/s. Sensor errors are then added, seeded:

* gyro: white noise σ_r = 0.005 rad/s and a bias of +0.01 rad/s (0.57 deg/s);
* accelerometer: white noise σ_a = 0.05 m/s²;
* motor encoder: white noise σ_θ = 0.05 rad on the motor angle; the steering angle
  column is that motor angle over the gear ratio (as a logger would compute it).

Run from the repository's root: ``python3 examples/make_fit_logs.py``; the files are the
same bytes every time.
"""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np

import headingctl as hc

SPEEDS = (10.0, 15.0)
RATE = 100.0  # Hz: the controller's and the logger's
DURATION = 15.0
SIGMA_R, BIAS_R, SIGMA_A, SIGMA_THETA = 0.005, 0.01, 0.05, 0.05
A_Y = 1.1  # m/s², on the steady circles


def true_setup() -> hc.Setup:
    """The paper's vehicle with C_f × 1.25 and C_r × 0.75."""
    paper = hc.paper_setup()
    cf, cr = paper.axle_stiffness
    tires = dataclasses.replace(
        paper.tires, method="given", front_axle=1.25 * cf, rear_axle=0.75 * cr
    )
    return dataclasses.replace(paper, tires=tires)


def drive(setup: hc.Setup, speed: float, seed: int) -> dict[str, np.ndarray]:
    r = A_Y / speed  # yaw rate of the steady circles, rad/s
    times = [0.0, 1.5, 1.6, 3.5, 7.5, 9.0, 13.0]
    heading = [0.0, 0.0, 0.1, 0.1, 0.1 + 4 * r, 0.1 + 4 * r, 0.1]
    ka = hc.inner_gain_critical(setup.actuator)
    run = hc.simulate(
        hc.Scenario(
            setup=setup,
            speed=speed,
            reference=hc.Reference(kind="series", times=times, values=heading),
            duration=DURATION,
            step=1.0 / RATE,
            sample_rate=RATE,
            controller=hc.CascadedP(kp=0.5, inner_gain=ka, yaw_rate_gain=0.2),
        )
    )
    g = np.random.default_rng(seed)
    n = run.time.size
    theta = run.motor_angle + g.normal(0.0, SIGMA_THETA, n)
    return {
        "time_s": run.time,
        "speed_m_per_s": np.full(n, speed),
        "steering_angle_rad": theta / setup.actuator.gear_ratio,
        "yaw_rate_rad_per_s": run.yaw_rate + BIAS_R + g.normal(0.0, SIGMA_R, n),
        "lateral_acceleration_m_per_s2": run.lateral_acceleration + g.normal(0.0, SIGMA_A, n),
        "motor_voltage_V": run.motor_voltage,
        "motor_angle_rad": theta,
    }


def main() -> None:
    setup = true_setup()
    here = Path(__file__).resolve().parent
    for k, speed in enumerate(SPEEDS):
        cols = drive(setup, speed, seed=100 + k)
        path = here / f"fit-drive-{speed:.0f}mps.csv"
        with path.open("w", newline="", encoding="utf-8") as fh:
            w = csv.writer(fh, lineterminator="\n")
            w.writerow(list(cols))
            for row in zip(*cols.values(), strict=True):
                w.writerow([f"{x:.7g}" for x in row])
        print(f"wrote {path} ({path.stat().st_size / 1e3:.0f} kB)")
    cf, cr = setup.axle_stiffness
    print(f"true stiffnesses: C_f = {cf:.6g} N/rad, C_r = {cr:.6g} N/rad per axle")


if __name__ == "__main__":
    main()

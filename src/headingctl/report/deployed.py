"""The report's section on the controller as deployed: what delay, an encoder and noise do.

The paper's controller is continuous (its Simulink model). On a vehicle it runs at a
sample rate, and sees a computation delay, a quantised motor encoder and sensor noise.
:func:`deployment_effects` simulates the paper's three cases (its K_p at 4, 10 and
20 m/s, dynamic plant, motor) with the digital controller at :data:`RATE`, ideal and
with each effect alone (:class:`~headingctl.control.deployment.Deployment`), and gives
the change of overshoot and settling time each effect makes against the ideal digital
controller. Fifteen short runs, about 2 s.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..analysis.metrics import step_metrics
from ..control import CascadedP
from ..control.deployment import Deployment
from ..params import Setup
from ..sim import Scenario
from ..sim.deployed import simulate_deployed

__all__ = ["EFFECTS", "RATE", "DeploymentEffect", "deployment_effects"]

#: The controller's sample rate [Hz] (the rate of the exported controller in the README).
RATE = 100.0
#: A 12-bit motor encoder: one count, rad at the motor shaft.
ENCODER_12_BIT = 2.0 * math.pi / 4096
#: Typical MEMS gyro noise [rad/s rms]: 0.1 °/s, a noise density of 0.014 °/s/√Hz (as a
#: BMI088's) over the 50 Hz a 100 Hz controller sees.
GYRO_NOISE = math.radians(0.1)
#: Typical heading noise [rad rms]: 0.1°, a dual-antenna GNSS heading's.
HEADING_NOISE = math.radians(0.1)
#: The effects, one at a time: label -> deployment.
EFFECTS: dict[str, Deployment] = {
    "ideal digital": Deployment(),
    "1 sample of delay": Deployment(delay_samples=1),
    "12-bit motor encoder": Deployment(quantize_motor_angle=ENCODER_12_BIT),
    "gyro noise 0.1 °/s rms": Deployment(noise_yaw_rate=GYRO_NOISE, seed=0),
    "heading noise 0.1° rms": Deployment(noise_heading=HEADING_NOISE, seed=0),
}


@dataclass(frozen=True, slots=True, kw_only=True)
class DeploymentEffect:
    """One paper case with one deployment effect, against the ideal digital controller.

    Attributes
    ----------
    speed : float [m/s]
    kp : float [rad/rad]
    effect : str
        A key of :data:`EFFECTS`.
    deployment : dict
        Its fields (SI).
    overshoot_percent, settling_time : float or None [%, s]
        ``None`` where the run does not settle (or is unstable).
    settled : bool
    overshoot_change : float or None [percentage points]
        Against the ideal digital controller.
    settling_change : float or None [s]
    max_heading_difference : float [rad]
        Largest |θ − θ_ideal| over the run.
    voltage_saturated_fraction : float [0-1]
    """

    speed: float
    kp: float
    effect: str
    deployment: dict[str, Any]
    overshoot_percent: float | None
    settling_time: float | None
    settled: bool
    overshoot_change: float | None
    settling_change: float | None
    max_heading_difference: float
    voltage_saturated_fraction: float | None


def _diff(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None else a - b


def deployment_effects(
    setup: Setup,
    cases: Sequence[tuple[float, float]],
    *,
    inner_gain: float,
    horizon: dict[float, float],
) -> tuple[DeploymentEffect, ...]:
    """Each effect of :data:`EFFECTS` on each case ``(speed, kp)``, digital at :data:`RATE`.

    Parameters
    ----------
    setup : Setup
    cases : sequence of (speed [m/s], kp [rad/rad])
    inner_gain : float [V/rad]
    horizon : dict of speed -> duration [s]
    """
    out = []
    for speed, kp in cases:
        sc = Scenario(
            setup=setup,
            speed=speed,
            controller=CascadedP(kp=kp, inner_gain=inner_gain),
            duration=horizon[speed],
            sample_rate=RATE,
        )
        ideal = None
        for label, dep in EFFECTS.items():
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # the sampling warning: the section says it
                run = simulate_deployed(sc, dep)
            m = step_metrics(run)
            if ideal is None:
                ideal = (run, m)
            out.append(
                DeploymentEffect(
                    speed=speed,
                    kp=kp,
                    effect=label,
                    deployment=dep.describe(),
                    overshoot_percent=m.overshoot_percent,
                    settling_time=m.settling_time,
                    settled=bool(m.settled),
                    overshoot_change=_diff(m.overshoot_percent, ideal[1].overshoot_percent),
                    settling_change=_diff(m.settling_time, ideal[1].settling_time),
                    max_heading_difference=float(np.max(np.abs(run.heading - ideal[0].heading))),
                    voltage_saturated_fraction=m.voltage_saturated_fraction,
                )
            )
    return tuple(out)

"""The digital controller as deployed: a computation delay, quantised and noisy measurements.

The ideal sampled controller (``simulate --sample-rate``) reads the exact signals at
each sample instant and applies its command at once. A controller on a vehicle does
not: its encoder and heading sensor resolve a step q, its heading sensor and gyro are
noisy, and its command arrives some samples late. A :class:`Deployment` describes
those departures, and :class:`DeployedChannel` applies them, in one place each:

1. **measuring** (:meth:`DeployedChannel.measure`): to each measured signal its sensor's
   noise is added (seeded Gaussian, ``noise_heading`` [rad rms] on the heading,
   ``noise_yaw_rate`` [rad/s rms] on the yaw rate), then the reading is quantised to
   its sensor's step (``quantize_heading``, ``quantize_motor_angle`` [rad]: the nearest
   multiple, so within q/2). Noise comes first because a sensor digitises what its
   element senses, noise included: a reading always lies on its sensor's grid.
2. **applying** (:meth:`DeployedChannel.apply`): the command computed at sample k acts
   from sample k + N on (``delay_samples`` = N), through a first-in first-out queue of
   N commands; before the first command arrives the drive is at 0 V.

The speed and the reference are the controller's own numbers and are not touched.

**Noise in a batch.** Each scenario of a batch (:func:`~headingctl.sim.simulate_batch`,
``sweep``, ``design --robust``) draws its own noise: scenario i of a batch whose
deployment has seed s runs the deployment :meth:`Deployment.for_scenario` (i) gives, whose
seed is :func:`scenario_seed` (s, i) — the first 62 bits of the state of numpy's
``SeedSequence(s, spawn_key=(i,))`` (the i-th child ``SeedSequence(s).spawn`` gives). It
is a whole number, so ``simulate --seed`` with it re-runs the scenario alone, and a
sweep writes it in its ``noise_seed`` column.

A deployment whose every effect is off (:attr:`Deployment.ideal`) is the ideal sampled
controller, and :func:`headingctl.sim.deployed.simulate_deployed` runs exactly
``simulate`` for it.

Examples
--------
>>> import math
>>> d = Deployment(delay_samples=1, quantize_motor_angle=2 * math.pi / 4096)
>>> d.ideal, d.delay_samples
(False, 1)
>>> print(d)
Deployment(1 sample of delay; motor angle quantised to 0.001534 rad)
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .. import ranges
from .streaming import Command, ControllerStatus, Measurements

__all__ = ["DeployedChannel", "Deployment", "scenario_seed"]

#: Each field's range (0: the effect is off).
_RANGES = {
    "delay_samples": ranges.DELAY_SAMPLES,
    "quantize_motor_angle": ranges.QUANTIZE_MOTOR_ANGLE,
    "quantize_heading": ranges.QUANTIZE_HEADING,
    "noise_heading": ranges.NOISE_HEADING,
    "noise_yaw_rate": ranges.NOISE_YAW_RATE,
    "seed": ranges.SEED,
}

#: The command held before the first computed one arrives (a delayed controller).
IDLE = Command(motor_voltage=0.0, steering_command=0.0, status=ControllerStatus.OK)


def quantize(x: float, step: float) -> float:
    """``x`` rounded to the nearest multiple of ``step`` (ties to even); ``x`` if step is 0."""
    return x if step == 0.0 else step * round(x / step)


def scenario_seed(seed: int, index: int) -> int:
    """The noise seed of scenario ``index`` of a batch deployed with ``seed``.

    The first 62 bits of the state of ``numpy.random.SeedSequence(seed,
    spawn_key=(index,))`` (its first 64-bit word shifted right by 2): numpy's
    ``index``-th child of ``SeedSequence(seed)``, so the scenarios' streams are
    independent, and each is a whole number below 2^62 that :class:`Deployment` takes
    as its seed (:data:`~headingctl.ranges.SEED`).

    Examples
    --------
    >>> scenario_seed(0, 0) == scenario_seed(0, 0) != scenario_seed(0, 1)
    True
    """
    ranges.SEED.check("seed", seed)
    ranges.SEED.check("index", index)
    child = np.random.SeedSequence(int(seed), spawn_key=(int(index),))
    return int(child.generate_state(1, np.uint64)[0] >> np.uint64(2))


@dataclass(frozen=True, slots=True, kw_only=True)
class Deployment:
    """How the digital controller meets the vehicle (every effect 0: the ideal controller).

    Attributes
    ----------
    delay_samples : int
        N, the computation delay in whole samples: the command of sample k acts from
        sample k + N on.
    quantize_motor_angle : float [rad]
        The motor encoder's step at the motor shaft (2π / 4096 for 12 bits); 0: exact.
    quantize_heading : float [rad]
        The heading sensor's step; 0: exact.
    noise_heading : float [rad]
        Standard deviation of the heading sensor's white Gaussian noise.
    noise_yaw_rate : float [rad/s]
        Standard deviation of the gyro's white Gaussian noise.
    seed : int
        Of the noise (numpy's ``default_rng``): a run is the same for the same seed.

    Raises
    ------
    RangeError
        A field outside its range (:mod:`headingctl.ranges`), named as the field.
    """

    delay_samples: int = 0
    quantize_motor_angle: float = 0.0
    quantize_heading: float = 0.0
    noise_heading: float = 0.0
    noise_yaw_rate: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name, rng in _RANGES.items():
            object.__setattr__(self, name, rng.check(name, getattr(self, name)))

    @property
    def noisy(self) -> bool:
        """Whether a sensor is noisy (the seed matters)."""
        return self.noise_heading > 0.0 or self.noise_yaw_rate > 0.0

    @property
    def ideal(self) -> bool:
        """No delay, no quantisation, no noise: the ideal sampled controller."""
        return (
            self.delay_samples == 0
            and self.quantize_motor_angle == 0.0
            and self.quantize_heading == 0.0
            and not self.noisy
        )

    def effects(self) -> list[str]:
        """The effects that are on, in words with units."""
        out = []
        n = self.delay_samples
        if n:
            out.append(f"{n} sample{'s' if n != 1 else ''} of delay")
        if self.quantize_motor_angle:
            out.append(f"motor angle quantised to {self.quantize_motor_angle:.4g} rad")
        if self.quantize_heading:
            out.append(f"heading quantised to {self.quantize_heading:.4g} rad")
        if self.noise_heading:
            out.append(f"heading noise {self.noise_heading:.4g} rad rms")
        if self.noise_yaw_rate:
            out.append(f"yaw-rate noise {self.noise_yaw_rate:.4g} rad/s rms")
        if self.noisy:
            out.append(f"seed {self.seed}")
        return out

    def __str__(self) -> str:
        return f"Deployment({'; '.join(self.effects()) or 'ideal'})"

    def describe(self) -> dict[str, Any]:
        """The fields as JSON (SI units)."""
        return {name: getattr(self, name) for name in _RANGES}

    def for_scenario(self, index: int) -> Deployment:
        """This deployment for scenario ``index`` of a batch: its noise seeded by
        :func:`scenario_seed` (seed, index); itself if no sensor is noisy."""
        if not self.noisy:
            return self
        return replace(self, seed=scenario_seed(self.seed, index))

    def channel(self) -> DeployedChannel:
        """A fresh measuring and applying stage for one run (its noise from ``seed``)."""
        return DeployedChannel(self)


@dataclass(slots=True)
class DeployedChannel:
    """One run's sensors and command queue: :meth:`measure` before, :meth:`apply` after.

    Created by :meth:`Deployment.channel`; the state (the random generator, the queue)
    belongs to one run, so two runs of one deployment are the same.
    """

    deployment: Deployment
    _rng: np.random.Generator = field(init=False, repr=False)
    _queue: deque[Command] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        d = self.deployment
        self._rng = np.random.default_rng(d.seed)
        self._queue = deque([IDLE] * d.delay_samples)

    def measure(self, m: Measurements) -> Measurements:
        """What the sensors read at a sample instant whose true signals are ``m``."""
        d = self.deployment
        if not (d.noisy or d.quantize_heading or d.quantize_motor_angle):
            return m  # exact sensors
        heading, yaw_rate = m.heading, m.yaw_rate
        if d.noisy:
            # both draws every sample, so each sensor's sequence is the same whichever
            # others are noisy
            e_heading, e_rate = self._rng.standard_normal(2)
            if d.noise_heading:
                heading += d.noise_heading * float(e_heading)
            if d.noise_yaw_rate:
                yaw_rate += d.noise_yaw_rate * float(e_rate)
        return replace(
            m,
            heading=quantize(heading, d.quantize_heading),
            yaw_rate=yaw_rate,
            motor_angle=quantize(m.motor_angle, d.quantize_motor_angle),
        )

    def apply(self, command: Command) -> Command:
        """The command that acts from this sample on, given the one just computed."""
        if not self._queue:
            return command
        self._queue.append(command)
        return self._queue.popleft()

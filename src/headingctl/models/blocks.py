"""The interfaces of the loop's blocks: plants and steering actuators.

A **plant** turns the front-wheel angle δ [rad] into the vehicle's motion. It declares
its states and gives, for S scenarios at once, its linear model

    ẋ = A x + B δ,        y = C x + D δ   for each output y,

with every output of :data:`PLANT_OUTPUTS` (yaw rate, lateral velocity, lateral
acceleration) and a state ``"heading"``.

A **steering actuator** turns its input u (a motor voltage, or the steering angle
itself) into the front-wheel angle:

    ẋ_a = A x_a + B u,     δ = C x_a + D u,

with its own outputs (the motor's current, speed and angle), the limit of its input,
and, where the controller has to close a position loop around it, the measured
position and its scale per radian of steering.

The loop assembly (:func:`headingctl.control.loop.assemble`), both engines, the linear
analysis and the time-optimal bound use nothing but these, so a new plant or actuator
is one file with one class, plus one line in its registry
(:data:`headingctl.models.plants.PLANTS`, :data:`headingctl.models.actuators.ACTUATORS`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

__all__ = [
    "PLANT_OUTPUTS",
    "ActuatorLinear",
    "Plant",
    "PlantInputs",
    "PlantLinear",
    "Signal",
    "SteeringActuator",
]

#: Outputs every plant provides, besides its heading state.
PLANT_OUTPUTS = ("yaw_rate", "lateral_velocity", "lateral_acceleration")


@dataclass(frozen=True, slots=True)
class Signal:
    """A signal linear in a block's states x and its input u: y = C x + D u, S scenarios.

    Attributes
    ----------
    C : ndarray, shape (S, n)
    D : ndarray, shape (S,)
    """

    C: np.ndarray
    D: np.ndarray


@dataclass(frozen=True, slots=True, kw_only=True)
class PlantInputs:
    """The figures a bicycle plant reads, for S scenarios (arrays of shape (S,), SI).

    :class:`~headingctl.params.LoopParams` has these fields too (and the actuator's), so a
    plant takes either.

    Attributes
    ----------
    speed : [m/s]
    mass : [kg]
    yaw_inertia : [kg m^2]
    lf, lr : [m]
    cornering_stiffness_front_axle, cornering_stiffness_rear_axle : [N/rad per axle]
    """

    speed: np.ndarray
    mass: np.ndarray
    yaw_inertia: np.ndarray
    lf: np.ndarray
    lr: np.ndarray
    cornering_stiffness_front_axle: np.ndarray
    cornering_stiffness_rear_axle: np.ndarray

    def __len__(self) -> int:
        return int(np.shape(self.speed)[0])

    @property
    def wheelbase(self) -> np.ndarray:
        """l = lf + lr, m."""
        return self.lf + self.lr

    @classmethod
    def from_bicycle(cls, bicycle: Any, speed: float) -> PlantInputs:
        """One scenario: a :class:`~headingctl.params.BicycleParams` at ``speed``."""
        b = bicycle

        def one(x: float) -> np.ndarray:
            return np.array([float(x)])

        return cls(
            speed=one(speed),
            mass=one(b.mass),
            yaw_inertia=one(b.yaw_inertia),
            lf=one(b.lf),
            lr=one(b.lr),
            cornering_stiffness_front_axle=one(b.cornering_stiffness_front_axle),
            cornering_stiffness_rear_axle=one(b.cornering_stiffness_rear_axle),
        )


@dataclass(frozen=True, slots=True)
class PlantLinear:
    """A plant's linear model in the front-wheel angle δ, for S scenarios.

    Attributes
    ----------
    A : ndarray, shape (S, n, n)
    B : ndarray, shape (S, n)
        ẋ = A x + B δ.
    outputs : dict of str to Signal
        At least :data:`PLANT_OUTPUTS`, each y = C x + D δ.
    """

    A: np.ndarray
    B: np.ndarray
    outputs: dict[str, Signal]


@dataclass(frozen=True, slots=True)
class ActuatorLinear:
    """A steering actuator's linear model in its input u, for S scenarios.

    Attributes
    ----------
    A : ndarray, shape (S, m, m)
    B : ndarray, shape (S, m)
        ẋ_a = A x_a + B u.
    steering_angle : Signal
        δ = C x_a + D u.
    steering_rate : Signal or None
        dδ/dt = C x_a, where δ is a state of the actuator; ``None`` where δ follows
        the input (D ≠ 0), so that it jumps with it.
    outputs : dict of str to Signal
        Further signals (``motor_current``, ``motor_speed``, ``motor_angle`` …).
    """

    A: np.ndarray
    B: np.ndarray
    steering_angle: Signal
    steering_rate: Signal | None
    outputs: dict[str, Signal]


class Plant(Protocol):
    """What the loop assembly needs of a plant.

    Attributes
    ----------
    name : str
        The key in its registry and the command line's ``--plant`` value.
    description : str
        One line for help texts and reports.
    states : tuple of str
        State names in order; one of them is ``"heading"`` [rad].
    """

    name: str
    description: str
    states: tuple[str, ...]

    def check(self, params: Any) -> None:
        """Raise :class:`~headingctl.errors.ParameterError` for scenarios it cannot run."""
        ...

    def linear(self, params: Any) -> PlantLinear:
        """The linear model of the scenarios in ``params`` (a :class:`LoopParams`)."""
        ...

    def critical_speed(self, params: Any) -> np.ndarray:
        """Speed [m/s] from which the plant is unstable in open loop, shape (S,); inf if none."""
        ...


class SteeringActuator(Protocol):
    """What the loop assembly needs of a steering actuator.

    Attributes
    ----------
    name : str
        The key in its registry and the command line's ``--actuator`` value.
    description : str
    states : tuple of str
    input : str
        The signal that drives it (``"motor_voltage"`` [V], or ``"steering_angle"``
        [rad] for an actuator the wheel follows at once).
    position : str or None
        The measured position a controller closes its inner loop on
        (``"motor_angle"``); ``None`` if the actuator needs no position loop.
    """

    name: str
    description: str
    states: tuple[str, ...]
    input: str
    position: str | None

    def linear(self, params: Any) -> ActuatorLinear:
        """The linear model of the scenarios in ``params``."""
        ...

    def input_limit(self, params: Any) -> np.ndarray:
        """±limit of the input, shape (S,), in the input's unit."""
        ...

    def position_scale(self, params: Any) -> np.ndarray:
        """Measured position per radian of steering, shape (S,) (the gear ratio N)."""
        ...

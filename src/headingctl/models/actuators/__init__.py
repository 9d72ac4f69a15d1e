"""The steering actuators, by name (see :mod:`headingctl.models.blocks` for the interface)."""

from __future__ import annotations

from ...registry import Registry
from ..blocks import SteeringActuator
from .ideal import IdealSteering
from .motor import DCMotorSteering

__all__ = ["ACTUATORS", "DCMotorSteering", "IdealSteering", "run_label"]

#: The steering actuators, by name; the first is the default.
ACTUATORS: Registry[SteeringActuator] = Registry("actuator")
ACTUATORS.add(DCMotorSteering())
ACTUATORS.add(IdealSteering())


def run_label(plant: str, actuator: str) -> str:
    """A run as the paper names it: "dynamic, with actuator" (an actuator with states of its
    own) or "kinematic, without actuator" (the wheel follows the command at once)."""
    return f"{plant}, {'with' if ACTUATORS[actuator].states else 'without'} actuator"

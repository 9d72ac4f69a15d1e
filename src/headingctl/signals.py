"""The named signals of a heading loop and their SI units.

Plants, actuators and controllers declare their states and outputs by these names;
the engines, results, CSV files and plots look the units up here, so a signal has
one name and one unit everywhere.
"""

from __future__ import annotations

__all__ = ["UNITS", "unit"]

#: Signal name -> SI unit (angles in rad).
UNITS: dict[str, str] = {
    "time": "s",
    "reference": "rad",
    "reference_rate": "rad/s",
    "heading": "rad",
    "yaw_rate": "rad/s",
    "lateral_velocity": "m/s",
    "lateral_acceleration": "m/s^2",
    "steering_command": "rad",
    "steering_angle": "rad",
    "steering_rate": "rad/s",
    "motor_voltage": "V",
    "motor_current": "A",
    "motor_speed": "rad/s",
    "motor_angle": "rad",
    "integral_action": "rad",
    "one": "-",
}


def unit(name: str) -> str:
    """The SI unit of signal ``name`` ("-" for one not listed)."""
    return UNITS.get(name, "-")

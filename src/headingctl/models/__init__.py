"""Plant and actuator models: dynamic and kinematic bicycle, DC-motor actuator."""

from .actuator import (
    motor_state_space,
    motor_tf_full,
    motor_tf_reduced,
    wheel_tf_full,
    wheel_tf_reduced,
)
from .bicycle import (
    characteristic_speed,
    critical_speed,
    dynamic_matrices,
    dynamic_state_space,
    heading_tf,
    is_neutral_steer,
    kinematic_heading_tf,
    kinematic_yaw_rate_tf,
    understeer_gradient,
    yaw_rate_tf,
)
from .lti import StateSpace, TransferFunction

__all__ = [
    "StateSpace",
    "TransferFunction",
    "characteristic_speed",
    "critical_speed",
    "dynamic_matrices",
    "dynamic_state_space",
    "heading_tf",
    "is_neutral_steer",
    "kinematic_heading_tf",
    "kinematic_yaw_rate_tf",
    "motor_state_space",
    "motor_tf_full",
    "motor_tf_reduced",
    "understeer_gradient",
    "wheel_tf_full",
    "wheel_tf_reduced",
    "yaw_rate_tf",
]

"""The DC-motor steering actuator with its gear train, paper eqs. (17)-(19)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..actuator import motor_ab
from ..blocks import ActuatorLinear, Signal

__all__ = ["DCMotorSteering"]


@dataclass(frozen=True, slots=True)
class DCMotorSteering:
    """A DC motor with inductance driving the front wheels through a gear train.

    States (i [A], ω_m [rad/s], θ_m [rad]) of eqs. (17)-(18), input the terminal
    voltage V [V] (limited to ±V_max), front-wheel angle δ = θ_m / N and steering
    rate δ̇ = ω_m / N, N the total gear ratio. A controller closes its inner loop on
    the measured motor angle θ_m = N δ.

    Examples
    --------
    >>> from headingctl.params import LoopParams
    >>> from headingctl.paper import paper_setup
    >>> p = LoopParams.from_setup(paper_setup(), [4.0])
    >>> m = DCMotorSteering()
    >>> float(m.input_limit(p)[0]), round(float(m.position_scale(p)[0]), 2)
    (20.0, 3554.46)
    """

    name: str = "motor"
    description: str = "DC motor with inductance and gear train (paper eqs. 17-19)"
    states: tuple[str, ...] = ("motor_current", "motor_speed", "motor_angle")
    input: str = "motor_voltage"
    position: str | None = "motor_angle"

    def linear(self, params: Any) -> ActuatorLinear:
        p = params
        S = len(p)
        A, B = motor_ab(
            p.resistance,
            p.inductance,
            p.torque_constant,
            p.back_emf_constant,
            p.rotor_inertia,
            p.viscous_friction,
        )  # paper eqs. (17)-(18)
        A = np.ascontiguousarray(np.broadcast_to(A, (S, 3, 3)))
        B = np.ascontiguousarray(np.broadcast_to(B, (S, 3)))
        e = np.eye(3)
        zero = np.zeros(S)
        inv_n = 1.0 / p.gear_ratio

        def row(k: int, scale: np.ndarray | float = 1.0) -> np.ndarray:
            return np.outer(np.broadcast_to(scale, (S,)), e[k])

        return ActuatorLinear(
            A=A,
            B=B,
            steering_angle=Signal(row(2, inv_n), zero.copy()),  # δ = θ_m / N
            steering_rate=Signal(row(1, inv_n), zero.copy()),  # δ̇ = ω_m / N
            outputs={
                "motor_current": Signal(row(0), zero.copy()),
                "motor_speed": Signal(row(1), zero.copy()),
                "motor_angle": Signal(row(2), zero.copy()),
            },
        )

    def input_limit(self, params: Any) -> np.ndarray:
        return np.asarray(params.voltage_limit, dtype=float)

    def position_scale(self, params: Any) -> np.ndarray:
        return np.asarray(params.gear_ratio, dtype=float)

"""The ideal steering actuator: the front wheel takes the command at once."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..blocks import ActuatorLinear, Signal

__all__ = ["IdealSteering"]


@dataclass(frozen=True, slots=True)
class IdealSteering:
    """δ = u: no states, the (limited) steering command is the front-wheel angle.

    The paper's "without actuator" runs (Figs. 6-11). The steering angle jumps with
    the command, so its rate is not a signal of this actuator (``steering_rate`` is
    ``None``; the engines differentiate the command where it is continuous).
    """

    name: str = "ideal"
    description: str = "ideal: the front wheel follows the command at once"
    states: tuple[str, ...] = ()
    input: str = "steering_angle"
    position: str | None = None

    def linear(self, params: Any) -> ActuatorLinear:
        S = len(params)
        return ActuatorLinear(
            A=np.zeros((S, 0, 0)),
            B=np.zeros((S, 0)),
            steering_angle=Signal(np.zeros((S, 0)), np.ones(S)),
            steering_rate=None,
            outputs={},
        )

    def input_limit(self, params: Any) -> np.ndarray:
        return np.asarray(params.steering_limit, dtype=float)

    def position_scale(self, params: Any) -> np.ndarray:
        return np.ones(len(params))

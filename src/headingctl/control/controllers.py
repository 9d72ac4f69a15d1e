"""Controllers: each turns a loop layout into saturated channels (cascade order).

The plant and engine code never look inside a controller; a new structure
(feed-forward, schedules, …) is a new class with ``channels`` and ``describe``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import ParameterError
from .loop import Channel, Layout

__all__ = ["CascadedP"]


def _positive(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value) \
            or value <= 0:
        raise ParameterError(name, value, "a finite number > 0")


@dataclass(frozen=True, slots=True, kw_only=True)
class CascadedP:
    """Double-loop proportional heading controller (paper section IV), numbered steps.

    1. Outer loop: steering command δ_c = sat(K_p (θ_ref − θ) − K_r r, ±δ_max).
       With ``yaw_rate_gain = 0`` this is the paper's H = K_p.
    2. Inner loop (motor actuator only): motor-angle command N δ_c, voltage
       V = sat(K_a (N δ_c − θ_m), ±V_max).
    With the ideal actuator the front wheel takes δ_c directly.

    Attributes
    ----------
    kp : float [rad/rad]
        Outer gain K_p, front-wheel angle per heading error.
    inner_gain : float [V/rad]
        K_a, volts per radian of motor-angle error (see
        :func:`~headingctl.control.inner.inner_gain_critical` for the default rule).
    yaw_rate_gain : float [rad/(rad/s)]
        K_r ≥ 0, yaw-rate feedback (0: the paper's controller).
    """

    kp: float
    inner_gain: float
    yaw_rate_gain: float = 0.0

    def __post_init__(self) -> None:
        _positive("kp", self.kp)
        _positive("inner_gain", self.inner_gain)
        kr = self.yaw_rate_gain
        if isinstance(kr, bool) or not isinstance(kr, int | float) or not math.isfinite(kr) \
                or kr < 0:
            raise ParameterError("yaw_rate_gain", kr, "a finite number >= 0 s")

    def channels(self, layout: Layout) -> list[Channel]:
        """The steering-command channel, then (motor only) the voltage channel."""
        w = self.kp * (layout.unit("reference") - layout.unit("heading"))  # step 1
        if self.yaw_rate_gain:
            w = w - self.yaw_rate_gain * layout.yaw_rate_row()
        outer = Channel("steering_command", w, (), layout.steering_limit)
        if layout.actuator == "ideal":
            return [outer]
        ka = self.inner_gain  # step 2
        inner = Channel("motor_voltage", -ka * layout.unit("motor_angle"),
                        (ka * layout.gear_ratio,), layout.voltage_limit)
        return [outer, inner]

    def describe(self) -> dict[str, float | str]:
        return {"structure": "p" if not self.yaw_rate_gain else "p-yawrate", "kp": self.kp,
                "inner_gain": self.inner_gain, "yaw_rate_gain": self.yaw_rate_gain}

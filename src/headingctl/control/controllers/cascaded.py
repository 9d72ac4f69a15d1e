"""The double-loop (cascaded) proportional heading controller of the paper, section IV."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ... import ranges
from ...errors import ParameterError
from ...ranges import Range
from ..law import ControlContext, ControlLaw

__all__ = ["CascadedP", "gain_array", "plain"]


def gain_array(name: str, value: Any, size: int, gain: Range) -> np.ndarray:
    """``value`` (a scalar or S values) checked against ``gain`` and broadcast to shape (S,)."""
    a = gain.check_array(name, value)
    try:
        return np.broadcast_to(a, (size,))
    except ValueError:
        raise ParameterError(name, a.shape, f"a number or {size} numbers") from None


def plain(x: Any) -> Any:
    """A gain as JSON: a float for a scalar, a list for an array."""
    a = np.asarray(x)
    return float(a) if a.ndim == 0 else a.tolist()


@dataclass(frozen=True, slots=True, kw_only=True)
class CascadedP:
    """Double-loop proportional heading controller (paper section IV), numbered steps.

    1. Outer loop: steering command δ_c = sat(K_p (θ_ref − θ) − K_r r, ±δ_max).
       With ``yaw_rate_gain = 0`` this is the paper's H = K_p.
    2. Inner loop, where the actuator needs one (the DC motor): motor-angle command
       N δ_c, voltage V = sat(K_a (N δ_c − θ_m), ±V_max).
    With the ideal actuator the front wheel takes δ_c directly.

    Gains are scalars, or arrays of shape (S,) to run S scenarios at once.

    Attributes
    ----------
    kp : float [rad/rad]
        Outer gain K_p, front-wheel angle per heading error.
    inner_gain : float [V/rad]
        K_a, volts per radian of motor-angle error (see
        :func:`~headingctl.control.inner.inner_gain_critical` for the default rule).
    yaw_rate_gain : float [rad/(rad/s)]
        K_r ≥ 0, yaw-rate feedback (0: the paper's controller).

    Examples
    --------
    >>> CascadedP(kp=0.8, inner_gain=1.6).describe()["structure"]
    'p'
    """

    kp: Any
    inner_gain: Any
    yaw_rate_gain: Any = 0.0
    name: ClassVar[str] = "cascaded-p"

    def __post_init__(self) -> None:
        ranges.KP.check_array("kp", self.kp)
        ranges.INNER_GAIN.check_array("inner_gain", self.inner_gain)
        ranges.YAW_RATE_GAIN.check_array("yaw_rate_gain", self.yaw_rate_gain)

    def law(self, context: ControlContext) -> ControlLaw:
        S = context.size
        kp = gain_array("kp", self.kp, S, ranges.KP)
        kr = gain_array("yaw_rate_gain", self.yaw_rate_gain, S, ranges.YAW_RATE_GAIN)
        measured = ["reference", "heading"] + (["yaw_rate"] if np.any(kr) else [])
        inner = context.position is not None
        if inner:
            measured.append(context.position)
        nm = len(measured)
        K = 2 if inner else 1
        D = np.zeros((S, K, nm))
        F = np.zeros((S, K, K))
        D[:, 0, 0], D[:, 0, 1] = kp, -kp  # step 1: K_p (θ_ref − θ)
        if "yaw_rate" in measured:
            D[:, 0, 2] = -kr  # − K_r r
        limits = [context.steering_limit]
        channels = ["steering_command"]
        if inner:  # step 2: V = K_a (N δ_c − θ_m)
            ka = gain_array("inner_gain", self.inner_gain, S, ranges.INNER_GAIN)
            F[:, 1, 0] = ka * context.position_scale
            D[:, 1, nm - 1] = -ka
            limits.append(context.input_limit)
            channels.append(context.actuator_input)
        return ControlLaw(
            states=(),
            measured=tuple(measured),
            channels=tuple(channels),
            A=np.zeros((S, 0, 0)),
            B=np.zeros((S, 0, nm)),
            E=np.zeros((S, 0, K)),
            C=np.zeros((S, K, 0)),
            D=D,
            F=F,
            limits=np.stack(limits, axis=1),
        )

    def describe(self) -> dict[str, Any]:
        structure = "p-yawrate" if np.any(np.asarray(self.yaw_rate_gain)) else "p"
        return {
            "structure": structure,
            "kp": plain(self.kp),
            "inner_gain": plain(self.inner_gain),
            "yaw_rate_gain": plain(self.yaw_rate_gain),
        }

"""A cascaded PI heading controller with back-calculation anti-windup at the steering limit."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ... import ranges
from ..law import ControlContext, ControlLaw
from .cascaded import CascadedP, gain_array, plain

__all__ = ["CascadedPI"]


@dataclass(frozen=True, slots=True, kw_only=True)
class CascadedPI:
    """The cascaded controller with a PI outer loop, numbered steps.

    1. Outer loop: v = K_p e + I − K_r r with e = θ_ref − θ, steering command
       δ_c = sat(v, ±δ_max), and the integral action I [rad] driven by
       dI/dt = K_i e + (δ_c − v) / T_t.
       While δ_c is not limited the second term is zero and I = K_i ∫ e dt; at the
       limit it pulls I back at the rate 1/T_t (back-calculation anti-windup, Åström &
       Hägglund, *Advanced PID Control*, 2006, sec. 3.5), so that the command leaves
       the limit as soon as the error asks for less.
    2. Inner loop as :class:`~headingctl.control.cascaded.CascadedP`.

    Attributes
    ----------
    kp : float [rad/rad]
    ki : float [rad/(rad s)]
        Integral gain K_i > 0 (the integral time is T_i = K_p / K_i).
    inner_gain : float [V/rad]
    yaw_rate_gain : float [rad/(rad/s)]
    tracking_time : float [s], optional
        T_t of the anti-windup; default T_i = K_p / K_i.

    Examples
    --------
    >>> c = CascadedPI(kp=0.8, ki=0.4, inner_gain=1.6)
    >>> c.describe()["tracking_time"]
    2.0
    """

    kp: Any
    ki: Any
    inner_gain: Any
    yaw_rate_gain: Any = 0.0
    tracking_time: Any = None
    name: ClassVar[str] = "cascaded-pi"

    def __post_init__(self) -> None:
        ranges.INTEGRAL_GAIN.check_array("ki", self.ki)
        if self.tracking_time is not None:
            ranges.TRACKING_TIME.check_array("tracking_time", self.tracking_time)
        self._p()  # validates kp, inner_gain, yaw_rate_gain

    def _p(self) -> CascadedP:
        return CascadedP(kp=self.kp, inner_gain=self.inner_gain, yaw_rate_gain=self.yaw_rate_gain)

    def _tracking(self, S: int) -> np.ndarray:
        if self.tracking_time is None:
            return gain_array("kp", self.kp, S, ranges.KP) / gain_array(
                "ki", self.ki, S, ranges.INTEGRAL_GAIN
            )
        return gain_array("tracking_time", self.tracking_time, S, ranges.TRACKING_TIME)

    def law(self, context: ControlContext) -> ControlLaw:
        p = self._p().law(context)
        S = context.size
        kp = gain_array("kp", self.kp, S, ranges.KP)
        ki = gain_array("ki", self.ki, S, ranges.INTEGRAL_GAIN)
        kr = gain_array("yaw_rate_gain", self.yaw_rate_gain, S, ranges.YAW_RATE_GAIN)
        tt = self._tracking(S)
        K, nm = len(p.channels), len(p.measured)
        ix = p.measured.index
        # dI/dt = K_i e + (q_0 − v)/T_t, v = K_p e + I − K_r r
        A = (-1.0 / tt)[:, None, None] * np.ones((S, 1, 1))
        B = np.zeros((S, 1, nm))
        B[:, 0, ix("reference")] = ki - kp / tt
        B[:, 0, ix("heading")] = -(ki - kp / tt)
        if "yaw_rate" in p.measured:
            B[:, 0, ix("yaw_rate")] = kr / tt
        E = np.zeros((S, 1, K))
        E[:, 0, 0] = 1.0 / tt
        C = np.zeros((S, K, 1))
        C[:, 0, 0] = 1.0  # v includes I
        return ControlLaw(
            states=("integral_action",),
            measured=p.measured,
            channels=p.channels,
            A=A,
            B=B,
            E=E,
            C=C,
            D=p.D,
            F=p.F,
            limits=p.limits,
        )

    def describe(self) -> dict[str, Any]:
        d = self._p().describe()
        sizes = [np.size(x) for x in (self.kp, self.ki, self.tracking_time) if x is not None]
        tt = self._tracking(max(sizes))
        return {
            **d,
            "structure": "pi",
            "ki": plain(self.ki),
            "tracking_time": float(tt[0])
            if max(sizes) == 1 and np.ndim(self.kp) == 0
            else tt.tolist(),
        }

"""The actuator's input held at a value commanded from outside the loop (an external controller)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ...errors import ParameterError
from ..law import ControlContext, ControlLaw

__all__ = ["HeldInput"]


@dataclass(frozen=True, slots=True, kw_only=True)
class HeldInput:
    """No controller of its own: the actuator's input is whatever the reference says.

    Its one channel is the actuator's input, u = sat(s θ_ref, ±u_max): with the digital
    engine, ``advance(state, reference=u / s, duration=1 / f)`` holds u for one sample,
    so a controller outside the simulation — the streaming controller, compiled C code,
    a rig — closes the loop one sample at a time
    (:func:`headingctl.export.inloop.run_in_loop`). The limit is the actuator's own
    (the drive cannot exceed its supply); within it the value passes unchanged.

    Attributes
    ----------
    scale : float
        s, the input per unit of reference (V per "rad" for the motor). A power of two,
        so that u / s × s = u exactly; 1 unless the input's limit exceeds what a
        reference may be (ten turns, 62.8).

    Examples
    --------
    >>> HeldInput().describe()
    {'structure': 'held', 'scale': 1.0}
    """

    scale: float = 1.0
    name: ClassVar[str] = "held-input"

    def __post_init__(self) -> None:
        s = self.scale
        if (
            isinstance(s, bool)
            or not isinstance(s, int | float)
            or not math.isfinite(s)
            or s <= 0
            or math.frexp(s)[0] != 0.5
        ):
            raise ParameterError("scale", s, "a power of two > 0")

    def law(self, context: ControlContext) -> ControlLaw:
        S = context.size
        D = np.full((S, 1, 1), float(self.scale))
        return ControlLaw(
            states=(),
            measured=("reference",),
            channels=(context.actuator_input,),
            A=np.zeros((S, 0, 0)),
            B=np.zeros((S, 0, 1)),
            E=np.zeros((S, 0, 1)),
            C=np.zeros((S, 1, 0)),
            D=D,
            F=np.zeros((S, 1, 1)),
            limits=np.asarray(context.input_limit, float).reshape(S, 1),
        )

    def describe(self) -> dict[str, Any]:
        return {"structure": "held", "scale": float(self.scale)}

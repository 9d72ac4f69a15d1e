"""The kinematic bicycle model, paper eq. (26): r = (V / l) δ."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ...errors import ParameterError
from ..blocks import PlantLinear, Signal

__all__ = ["KinematicBicycle"]


@dataclass(frozen=True, slots=True)
class KinematicBicycle:
    """Heading of a vehicle whose wheels roll without slip: θ̇ = r = (V/l) δ.

    State θ [rad]. Outputs: yaw rate r = (V/l) δ, lateral velocity 0 (no side slip)
    and lateral acceleration a_y = V r = (V²/l) δ; all three follow δ at once.

    Examples
    --------
    >>> from headingctl.params import LoopParams
    >>> from headingctl.paper import paper_setup
    >>> lin = KinematicBicycle().linear(LoopParams.from_setup(paper_setup(), [4.0]))
    >>> round(float(lin.outputs["lateral_acceleration"].D[0]), 3)  # V² / l
    8.29
    """

    #: The point whose position the engines give (it does not slip): ``"rear axle"``
    #: (the other plants' is the CG), for path trackers that need the axles' positions.
    reference_point: ClassVar[str] = "rear axle"

    name: str = "kinematic"
    description: str = "kinematic bicycle, no tire slip (paper eq. 26)"
    states: tuple[str, ...] = ("heading",)

    def check(self, params: Any) -> None:
        bad = np.flatnonzero(~(np.asarray(params.speed) > 0))
        if bad.size:
            k = int(bad[0])
            raise ParameterError(
                f"speed[{k}]" if len(params) > 1 else "speed",
                float(params.speed[k]),
                "> 0 m/s (at rest the heading cannot change)",
            )

    def critical_speed(self, params: Any) -> np.ndarray:
        """No tires, no yaw mode: stable at every speed (inf)."""
        return np.full(len(params), np.inf)

    def linear(self, params: Any) -> PlantLinear:
        p = params
        S = len(p)
        gain = p.speed / p.wheelbase  # paper eq. (26)
        zero = np.zeros((S, 1))
        outputs = {
            "yaw_rate": Signal(zero.copy(), gain.copy()),
            "lateral_velocity": Signal(zero.copy(), np.zeros(S)),
            "lateral_acceleration": Signal(zero.copy(), p.speed * gain),
        }
        return PlantLinear(A=np.zeros((S, 1, 1)), B=gain[:, None].copy(), outputs=outputs)

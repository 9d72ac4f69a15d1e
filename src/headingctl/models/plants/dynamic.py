"""The dynamic (linear single-track) bicycle model, paper eqs. (12)-(16)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ...errors import ParameterError
from ...params import BicycleParams
from ..bicycle import dynamic_ab, warn_if_critical
from ..blocks import PlantLinear, Signal

__all__ = ["DynamicBicycle"]


@dataclass(frozen=True, slots=True)
class DynamicBicycle:
    """Lateral velocity, yaw rate and heading of the linear bicycle with linear tires.

    States (v_y [m/s], r [rad/s], θ [rad]): the 2 × 2 model of paper eq. (14)
    (corrected; see :func:`~headingctl.models.bicycle.dynamic_matrices`) and θ̇ = r.
    Outputs: yaw rate r, lateral velocity v_y and lateral acceleration
    a_y = v̇_y + V r (the second row of the force balance, eq. (7)).

    Examples
    --------
    >>> from headingctl.params import LoopParams
    >>> from headingctl.paper import paper_setup
    >>> lin = DynamicBicycle().linear(LoopParams.from_setup(paper_setup(), [4.0]))
    >>> lin.A.shape, sorted(lin.outputs)
    ((1, 3, 3), ['lateral_acceleration', 'lateral_velocity', 'yaw_rate'])
    """

    name: str = "dynamic"
    description: str = "linear dynamic bicycle (paper eq. 14, corrected)"
    states: tuple[str, ...] = ("lateral_velocity", "yaw_rate", "heading")

    def check(self, params: Any) -> None:
        bad = np.flatnonzero(~(np.asarray(params.speed) > 0))
        if bad.size:
            k = int(bad[0])
            raise ParameterError(
                f"speed[{k}]" if len(params) > 1 else "speed",
                float(params.speed[k]),
                "> 0 m/s for the dynamic model",
            )

    def critical_speed(self, params: Any) -> np.ndarray:
        """Speed [m/s] from which the open-loop yaw mode is unstable, per scenario (inf if none).

        V_crit² = C_f C_r l² / (m (C_f lf − C_r lr)) for an oversteering vehicle
        (C_f lf > C_r lr); an understeering or neutral one has none.
        """
        p = params
        cf, cr = p.cornering_stiffness_front_axle, p.cornering_stiffness_rear_axle
        num = cf * p.lf - cr * p.lr
        with np.errstate(divide="ignore", invalid="ignore"):
            vc2 = np.where(num > 0, cf * cr * p.wheelbase**2 / (p.mass * num), np.inf)
        return np.sqrt(vc2)

    def warn_critical(self, params: Any) -> None:
        """One :class:`~headingctl.errors.CriticalSpeedWarning` for the first scenario at or
        above its critical speed (an oversteering vehicle is unstable in open loop there)."""
        p = params
        bad = np.flatnonzero(p.speed >= self.critical_speed(p))
        if bad.size:
            k = int(bad[0])
            warn_if_critical(
                BicycleParams(
                    mass=float(p.mass[k]),
                    yaw_inertia=float(p.yaw_inertia[k]),
                    lf=float(p.lf[k]),
                    lr=float(p.lr[k]),
                    cornering_stiffness_front_axle=float(p.cornering_stiffness_front_axle[k]),
                    cornering_stiffness_rear_axle=float(p.cornering_stiffness_rear_axle[k]),
                ),
                float(p.speed[k]),
                stacklevel=5,
            )

    def linear(self, params: Any) -> PlantLinear:
        p = params
        S = len(p)
        Ap, Bp = dynamic_ab(
            p.mass,
            p.yaw_inertia,
            p.lf,
            p.lr,
            p.cornering_stiffness_front_axle,
            p.cornering_stiffness_rear_axle,
            p.speed,
        )  # paper eqs. (12)-(14)
        A = np.zeros((S, 3, 3))
        A[:, :2, :2] = Ap
        A[:, 2, 1] = 1.0  # θ̇ = r
        B = np.zeros((S, 3))
        B[:, :2] = Bp
        zero = np.zeros(S)
        e = np.eye(3)
        # a_y = v̇_y + V r, with v̇_y = A[0] x + B[0] δ
        ay = A[:, 0].copy()
        ay[:, 1] += p.speed
        outputs = {
            "yaw_rate": Signal(np.broadcast_to(e[1], (S, 3)).copy(), zero.copy()),
            "lateral_velocity": Signal(np.broadcast_to(e[0], (S, 3)).copy(), zero.copy()),
            "lateral_acceleration": Signal(ay, B[:, 0].copy()),
        }
        return PlantLinear(A=A, B=B, outputs=outputs)

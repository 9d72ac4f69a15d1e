"""Dynamic and kinematic bicycle models (paper eqs. (12)-(16), (26)).

Sign conventions: δ > 0 steers left, r > 0 is a left (counter-clockwise)
yaw, v_y > 0 points left; linear tires, F_y = C α with C per axle.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from .. import ranges
from ..errors import CriticalSpeedWarning
from ..params import BicycleParams, understeer_gradient_of
from .lti import StateSpace, TransferFunction

__all__ = [
    "characteristic_speed",
    "critical_speed",
    "dynamic_ab",
    "dynamic_matrices",
    "dynamic_state_space",
    "heading_tf",
    "is_neutral_steer",
    "kinematic_heading_tf",
    "kinematic_yaw_rate_tf",
    "understeer_gradient",
    "warn_if_critical",
    "yaw_rate_tf",
]


#: Largest speed the models accept, m/s (:data:`headingctl.ranges.SPEED`).
MAX_SPEED = ranges.SPEED.high


def _check_speed(speed: float) -> None:
    ranges.SPEED.check("speed", speed)


def understeer_gradient(p: BicycleParams) -> float:
    """Understeer gradient K = (m/l)(lr/C_f − lf/C_r), rad/(m/s²).

    K > 0 understeer, K = 0 neutral steer, K < 0 oversteer. Multiplied by g
    it is Wong's K_us = W_f/C_f − W_r/C_r (rad per g), with W the static
    axle loads.
    """
    if is_neutral_steer(p):
        return 0.0  # the two terms differ by rounding only
    return understeer_gradient_of(
        p.mass, p.lf, p.lr, p.cornering_stiffness_front_axle, p.cornering_stiffness_rear_axle
    )


#: Relative size of lr/C_f − lf/C_r against lr/C_f + lf/C_r below which a
#: vehicle counts as neutral steer: only rounding separates the two terms.
NEUTRAL_RTOL = 1e-9


def is_neutral_steer(p: BicycleParams) -> bool:
    """Whether lr/C_f = lf/C_r up to rounding (K = 0: neither over- nor understeer)."""
    a = p.lr / p.cornering_stiffness_front_axle
    b = p.lf / p.cornering_stiffness_rear_axle
    return abs(a - b) <= NEUTRAL_RTOL * (a + b)


def critical_speed(p: BicycleParams) -> float | None:
    """Speed at which an oversteering vehicle's yaw mode turns unstable, m/s.

    V_crit = sqrt(−l / K) = sqrt(C_f C_r l² / (m (C_f lf − C_r lr))): where
    ω_n² of eq. (15) — the determinant of A — crosses zero. ``None`` unless
    the vehicle oversteers.
    """
    k = understeer_gradient(p)
    return math.sqrt(-p.wheelbase / k) if k < 0 and not is_neutral_steer(p) else None


def characteristic_speed(p: BicycleParams) -> float | None:
    """Speed at which an understeering vehicle's yaw gain is half the kinematic one, m/s.

    V_ch = sqrt(l / K); ``None`` unless the vehicle understeers.
    """
    k = understeer_gradient(p)
    return math.sqrt(p.wheelbase / k) if k > 0 and not is_neutral_steer(p) else None


def dynamic_matrices(p: BicycleParams, speed: float) -> tuple[np.ndarray, np.ndarray]:
    """A (2×2) and B (2×1) of the dynamic bicycle model, states (v_y, r).

    Parameters
    ----------
    p : BicycleParams
    speed : float [m/s]
        Longitudinal speed v_x > 0.

    Returns
    -------
    A : ndarray, shape (2, 2)
    B : ndarray, shape (2, 1)

    Notes
    -----
    From the force and moment balances (paper eqs. (12)-(13))

        m v̇_y + (C_f + C_r)/v_x · v_y + (m v_x + (C_f lf − C_r lr)/v_x) r = C_f δ
        I_z ṙ + (C_f lf − C_r lr)/v_x · v_y + (C_f lf² + C_r lr²)/v_x · r = C_f lf δ

    so that

        A = [[−(C_f + C_r)/(m v_x),      −v_x − (C_f lf − C_r lr)/(m v_x)],
             [−(C_f lf − C_r lr)/(I_z v_x), −(C_f lf² + C_r lr²)/(I_z v_x)]]
        B = [[C_f/m], [C_f lf/I_z]].

    The paper's eq. (14) is misprinted twice over: its left-hand side lacks
    the time derivative ([v̇_y, ṙ]); the first printing puts l_r v_x and
    l_x v_x where I_z v_x belongs in the second row, and the second printing
    replaces A[1,1] by −(C_f lf − C_r lr)/(m v_x), a copy of a term of the
    first row. The form above is the one eqs. (12)-(13) give, and the one
    whose transfer function is eq. (15).
    """
    _check_speed(speed)
    A, B = dynamic_ab(
        p.mass,
        p.yaw_inertia,
        p.lf,
        p.lr,
        p.cornering_stiffness_front_axle,
        p.cornering_stiffness_rear_axle,
        float(speed),
    )
    return A, B[:, None]


def dynamic_ab(m, iz, lf, lr, cf, cr, vx):  # type: ignore[no-untyped-def]
    """Array kernel of :func:`dynamic_matrices`: arguments broadcast, results (..., 2, 2), (..., 2).

    Parameters are m [kg], I_z [kg m²], lf, lr [m], C_f, C_r [N/rad per axle], v_x [m/s]
    (scalars or arrays of one shape); the formulas are those of paper eqs. (12)-(13).
    """
    m, iz, lf, lr, cf, cr, vx = np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (m, iz, lf, lr, cf, cr, vx))
    )
    A = np.empty((*m.shape, 2, 2))
    A[..., 0, 0] = -(cf + cr) / (m * vx)
    A[..., 0, 1] = -vx - (cf * lf - cr * lr) / (m * vx)
    A[..., 1, 0] = -(cf * lf - cr * lr) / (iz * vx)
    A[..., 1, 1] = -(cf * lf**2 + cr * lr**2) / (iz * vx)  # paper eq. (14), corrected
    B = np.stack([cf / m, cf * lf / iz], axis=-1)
    return A, B


def warn_if_critical(p: BicycleParams, speed: float, *, stacklevel: int = 2) -> None:
    """Warn (:class:`~headingctl.errors.CriticalSpeedWarning`) at or above the critical speed."""
    vc = critical_speed(p)
    if vc is not None and speed >= vc:
        warnings.warn(
            f"speed {speed:g} m/s is at or above the critical speed {vc:.2f} m/s: "
            "the oversteering vehicle is unstable in open loop",
            CriticalSpeedWarning,
            stacklevel=stacklevel,
        )


def dynamic_state_space(p: BicycleParams, speed: float) -> StateSpace:
    """The dynamic bicycle model with yaw rate as output (paper eq. (14), corrected).

    Warns with :class:`~headingctl.errors.CriticalSpeedWarning` at or above
    the critical speed.
    """
    A, B = dynamic_matrices(p, speed)
    warn_if_critical(p, speed, stacklevel=3)
    return StateSpace(
        A=A,
        B=B,
        C=[[0.0, 1.0]],
        D=[[0.0]],
        states=("lateral_velocity", "yaw_rate"),
        inputs=("steering_angle",),
        outputs=("yaw_rate",),
    )


def yaw_rate_tf(p: BicycleParams, speed: float) -> TransferFunction:
    """Yaw rate over front-wheel angle, G_δ^r(s) (paper eq. (15)), closed form.

    G = (a_r1 s + a_r2) / (s² + 2ζω_n s + ω_n²) with
    a_r1 = C_f lf / I_z, a_r2 = C_f C_r l / (m I_z v_x),
    2ζω_n = (m (C_f lf² + C_r lr²) + I_z (C_f + C_r)) / (m I_z v_x),
    ω_n² = C_f C_r l² / (m I_z v_x²) − (C_f lf − C_r lr) / I_z.
    """
    _check_speed(speed)
    m, iz, lf, lr = p.mass, p.yaw_inertia, p.lf, p.lr
    cf, cr = p.cornering_stiffness_front_axle, p.cornering_stiffness_rear_axle
    vx, l = float(speed), lf + lr
    ar1 = cf * lf / iz
    ar2 = cf * cr * l / (m * iz * vx)
    two_zeta_wn = (m * (cf * lf**2 + cr * lr**2) + iz * (cf + cr)) / (m * iz * vx)
    wn2 = cf * cr * l**2 / (m * iz * vx**2) - (cf * lf - cr * lr) / iz
    return TransferFunction(num=[ar1, ar2], den=[1.0, two_zeta_wn, wn2])


def heading_tf(p: BicycleParams, speed: float) -> TransferFunction:
    """Heading over front-wheel angle, G_δ^θ(s) = G_δ^r(s)/s (paper eq. (16))."""
    return yaw_rate_tf(p, speed).integrated()


def kinematic_yaw_rate_tf(wheelbase: float, speed: float) -> TransferFunction:
    """Kinematic model r = (V/l) δ (paper eq. (26)), a pure gain."""
    ranges.WHEELBASE.check("wheelbase", wheelbase)
    _check_speed(speed)
    return TransferFunction(num=[speed / wheelbase], den=[1.0])


def kinematic_heading_tf(wheelbase: float, speed: float) -> TransferFunction:
    """Kinematic heading response θ/δ = V/(l s)."""
    return kinematic_yaw_rate_tf(wheelbase, speed).integrated()

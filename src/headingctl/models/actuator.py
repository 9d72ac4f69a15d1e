"""DC-motor steering actuator (paper eqs. (17)-(20)).

Motor:  J θ̈_m + b θ̇_m = K_t i           (eq. 17)
        L di/dt + R i = V − K_b θ̇_m      (eq. 18)
Front-wheel angle δ = θ_m / N with N the total gear ratio.
"""

from __future__ import annotations

import numpy as np

from ..params import Actuator
from .lti import StateSpace, TransferFunction

__all__ = [
    "motor_ab",
    "motor_state_space",
    "motor_tf_full",
    "motor_tf_reduced",
    "wheel_tf_full",
    "wheel_tf_reduced",
]


def motor_state_space(a: Actuator) -> StateSpace:
    """Motor states (i, ω_m, θ_m) driven by the terminal voltage.

    ẋ = [[−R/L, −K_b/L, 0], [K_t/J, −b/J, 0], [0, 1, 0]] x + [[1/L], [0], [0]] V.
    Outputs: motor angle and front-wheel angle θ_m/N.
    """
    A, B = motor_ab(
        a.resistance,
        a.inductance,
        a.torque_constant,
        a.back_emf_constant,
        a.rotor_inertia,
        a.viscous_friction,
    )
    C = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0 / a.gear_ratio]])
    return StateSpace(
        A=A,
        B=B[:, None],
        C=C,
        D=np.zeros((2, 1)),
        states=("motor_current", "motor_speed", "motor_angle"),
        inputs=("motor_voltage",),
        outputs=("motor_angle", "steering_angle"),
    )


def motor_ab(R, L, kt, kb, J, b):  # type: ignore[no-untyped-def]
    """Array kernel of :func:`motor_state_space`: A (..., 3, 3) and B (..., 3), states (i, ω, θ).

    Arguments broadcast: R [ohm], L [H], K_t [N m/A], K_b [V s/rad], J [kg m²],
    b [N m s/rad]; paper eqs. (17)-(18).
    """
    R, L, kt, kb, J, b = np.broadcast_arrays(
        *(np.asarray(x, dtype=float) for x in (R, L, kt, kb, J, b))
    )
    A = np.zeros((*R.shape, 3, 3))
    A[..., 0, 0] = -R / L  # L di/dt = V − R i − K_b ω   (18)
    A[..., 0, 1] = -kb / L
    A[..., 1, 0] = kt / J  # J ω̇ = K_t i − b ω          (17)
    A[..., 1, 1] = -b / J
    A[..., 2, 1] = 1.0
    B = np.zeros((*R.shape, 3))
    B[..., 0] = 1.0 / L
    return A, B


def motor_tf_full(a: Actuator) -> TransferFunction:
    """Motor angle over voltage with inductance (paper eq. (19), corrected).

    θ_m/V = K_t / (s [(L s + R)(J s + b) + K_t K_b]).

    Notes
    -----
    The paper prints the denominator as (L s + R)(J s + b) K_t + K_b, which is
    dimensionally inconsistent and would give a DC speed gain of about
    1 rad/s/V; eq. (20), derived from it, has the gain 302/9.164 = 32.95
    rad/s/V = K_t/(R b + K_t K_b), which is the form above.
    """
    R, L, kt, kb, J, b = (
        a.resistance,
        a.inductance,
        a.torque_constant,
        a.back_emf_constant,
        a.rotor_inertia,
        a.viscous_friction,
    )
    den = np.polymul([L, R], [J, b]) + np.array([0.0, 0.0, kt * kb])
    return TransferFunction(num=[kt], den=np.append(den, 0.0))


def motor_tf_reduced(a: Actuator) -> TransferFunction:
    """Motor angle over voltage with L → 0 (paper eq. (20)).

    θ_m/V = K_t / (s (R J s + R b + K_t K_b)); the paper prints it scaled by
    10^4 as 302 / (s (0.044 s + 9.164)).
    """
    R, kt, kb, J, b = (
        a.resistance,
        a.torque_constant,
        a.back_emf_constant,
        a.rotor_inertia,
        a.viscous_friction,
    )
    return TransferFunction(num=[kt], den=[R * J, R * b + kt * kb, 0.0])


def wheel_tf_full(a: Actuator) -> TransferFunction:
    """Front-wheel angle over voltage, full model: eq. (19) / N."""
    return motor_tf_full(a).scaled(1.0 / a.gear_ratio)


def wheel_tf_reduced(a: Actuator) -> TransferFunction:
    """Front-wheel angle over voltage, reduced model: eq. (20) / N."""
    return motor_tf_reduced(a).scaled(1.0 / a.gear_ratio)

"""Inner (steering-motor position) loop: gain rules on the full motor model.

With V = K_a (θ_m,ref − θ_m) on the motor of eq. (19), the inner loop's
characteristic polynomial is

    L J s³ + (L b + R J) s² + (R b + K_t K_b) s + K_t K_a = 0.
"""

from __future__ import annotations

import math

import numpy as np

from ..params import Actuator

__all__ = ["inner_characteristic_polynomial", "inner_gain_critical", "inner_gain_stability_limit"]


def inner_characteristic_polynomial(a: Actuator, inner_gain: float) -> np.ndarray:
    """Coefficients (highest power first) of the inner loop's characteristic polynomial."""
    R, L, kt, kb, J, b = (a.resistance, a.inductance, a.torque_constant, a.back_emf_constant,
                          a.rotor_inertia, a.viscous_friction)
    return np.array([L * J, L * b + R * J, R * b + kt * kb, kt * inner_gain])


def inner_gain_critical(a: Actuator) -> float:
    """The default inner gain K_a, V per rad of motor-angle error: critical damping.

    The rule: the largest K_a for which the inner loop (full motor model,
    with inductance) has only real poles — the breakaway point of its root
    locus between the poles at 0 and −1/τ_m. It is the fastest position loop
    that does not overshoot the steering command while unsaturated.

    Notes
    -----
    On the locus K_a(s) = −s (L J s² + (L b + R J) s + R b + K_t K_b) / K_t,
    the breakaway point solves dK_a/ds = 0:
    3 L J s² + 2 (L b + R J) s + (R b + K_t K_b) = 0, taking the root nearer
    zero. For the paper's motor s = −109.3 rad/s and K_a = 1.635 V/rad
    (5810 V per rad of front-wheel angle: any steering error above 0.2°
    saturates the 20 V drive).
    """
    c3, c2, c1, _ = inner_characteristic_polynomial(a, 0.0)
    disc = (2 * c2) ** 2 - 4 * (3 * c3) * c1
    s = (-2 * c2 + math.sqrt(disc)) / (2 * 3 * c3)  # the root nearer zero
    return -s * (c3 * s**2 + c2 * s + c1) / a.torque_constant


def inner_gain_stability_limit(a: Actuator) -> float:
    """The K_a above which the inner loop is unstable (Routh–Hurwitz on the cubic), V/rad.

    K_a,max = (L b + R J)(R b + K_t K_b) / (L J K_t).
    """
    c3, c2, c1, _ = inner_characteristic_polynomial(a, 0.0)
    return c2 * c1 / (c3 * a.torque_constant)

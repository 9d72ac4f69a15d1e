"""Inner (steering-motor position) loop: gain rules on the full motor model.

With V = K_a (θ_m,ref − θ_m) on the motor of eq. (19), the inner loop's
characteristic polynomial is

    L J s³ + (L b + R J) s² + (R b + K_t K_b) s + K_t K_a = 0.
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import ParameterError
from ..params import Actuator

__all__ = [
    "inner_characteristic_polynomial",
    "inner_gain_critical",
    "inner_gain_stability_limit",
    "warn_inner_loop",
]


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
    if disc <= 0:
        # the locus has no breakaway point: the motor's own poles are (nearly) complex
        raise ParameterError(
            "actuator", f"L = {a.inductance:g} H, J = {a.rotor_inertia:g} kg m^2",
            "a motor whose inner loop has a real breakaway point, (L b + R J)^2 > "
            "3 L J (R b + K_t K_b), for the default inner-gain rule; check the units of "
            "inductance and rotor inertia, or give the inner gain explicitly")
    s = (-2 * c2 + math.sqrt(disc)) / (2 * 3 * c3)  # the root nearer zero
    return -s * (c3 * s**2 + c2 * s + c1) / a.torque_constant


def inner_gain_stability_limit(a: Actuator) -> float:
    """The K_a above which the inner loop is unstable (Routh–Hurwitz on the cubic), V/rad.

    K_a,max = (L b + R J)(R b + K_t K_b) / (L J K_t).
    """
    c3, c2, c1, _ = inner_characteristic_polynomial(a, 0.0)
    return c2 * c1 / (c3 * a.torque_constant)


def warn_inner_loop(a: Actuator, inner_gain: float, *, step: float | None = None) -> None:
    """Warn when the inner loop is unstable, or when a time step under-samples the motor.

    Parameters
    ----------
    a : Actuator
    inner_gain : float [V/rad]
    step : float [s], optional
        Output resolution; peaks of current and voltage are read at the grid
        points, so a step above half the mechanical time constant misses them.
    """
    import warnings

    limit = inner_gain_stability_limit(a)
    if inner_gain >= limit:
        warnings.warn(f"inner gain {inner_gain:g} V/rad is at or above the inner loop's "
                      f"stability limit {limit:.4g} V/rad: the steering motor will oscillate",
                      UserWarning, stacklevel=2)
    if step is not None and step > a.mechanical_time_constant / 2:
        warnings.warn(f"step {step:g} s exceeds half the motor's mechanical time constant "
                      f"({a.mechanical_time_constant:.3g} s): peaks of current, voltage and "
                      "steering rate are read at the grid points and may be missed",
                      UserWarning, stacklevel=2)

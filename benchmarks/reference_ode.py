"""The closed loop written out from the paper's equations, for scipy and python-control.

Independent of headingctl's assembly: the benchmarks time python-control on it and use a
tight Radau solution of it as the accuracy reference.
"""

from __future__ import annotations

import numpy as np


def loop_rhs(bicycle, actuator, speed: float, kp: float, ka: float):
    """f(t, x, ref) for x = (v_y, r, θ, i, ω, θ_m): eqs. (12)-(13), (17)-(18), the double loop."""
    p, a = bicycle, actuator
    m, iz, lf, lr = p.mass, p.yaw_inertia, p.lf, p.lr
    cf, cr = p.cornering_stiffness_front_axle, p.cornering_stiffness_rear_axle
    N, V = a.gear_ratio, speed

    def f(t, x, ref):
        vy, r, th, i, w, thm = x
        d = thm / N
        dc = min(max(kp * (ref - th), -a.steering_limit), a.steering_limit)
        u = min(max(ka * (N * dc - thm), -a.voltage_limit), a.voltage_limit)
        return np.array(
            [
                (-(cf + cr) / V * vy - (m * V + (cf * lf - cr * lr) / V) * r + cf * d) / m,
                (-(cf * lf - cr * lr) / V * vy - (cf * lf**2 + cr * lr**2) / V * r + cf * lf * d)
                / iz,
                r,
                (u - a.resistance * i - a.back_emf_constant * w) / a.inductance,
                (a.torque_constant * i - a.viscous_friction * w) / a.rotor_inertia,
                w,
            ]
        )

    return f

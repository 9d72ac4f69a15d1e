"""Inner-loop gain rules on the full motor model, and engine properties over physical ranges."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from headingctl.control import (
    CascadedP,
    inner_characteristic_polynomial,
    inner_gain_critical,
    inner_gain_stability_limit,
)
from headingctl.paper import paper_setup
from headingctl.sim import Scenario, simulate

PAPER = paper_setup()


def test_critical_gain_is_the_breakaway_point(paper):
    a = paper.actuator
    ka = inner_gain_critical(a)
    below = np.roots(inner_characteristic_polynomial(a, 0.999 * ka))
    above = np.roots(inner_characteristic_polynomial(a, 1.001 * ka))
    assert np.all(np.abs(below.imag) < 1e-9 * np.abs(below).max())  # all real
    assert np.any(np.abs(above.imag) > 1.0)  # a complex pair appears
    assert ka == pytest.approx(1.6345, rel=1e-4)  # documented value for the paper's motor


def test_stability_limit_is_routh_hurwitz(paper):
    a = paper.actuator
    kmax = inner_gain_stability_limit(a)
    assert np.roots(inner_characteristic_polynomial(a, 0.999 * kmax)).real.max() < 0
    assert np.roots(inner_characteristic_polynomial(a, 1.001 * kmax)).real.max() > 0


@given(kp=st.floats(0.05, 3.0), speed=st.floats(2.0, 25.0), kr=st.floats(0.0, 0.2),
       plant=st.sampled_from(["dynamic", "kinematic"]))
def test_no_run_turns_the_wheel_faster_than_the_motor_allows(kp, speed, kr, plant):
    paper = PAPER
    ctrl = CascadedP(kp=kp, inner_gain=inner_gain_critical(paper.actuator), yaw_rate_gain=kr)
    r = simulate(Scenario(setup=paper, speed=speed, controller=ctrl, plant=plant, duration=3.0))
    assert np.max(np.abs(r.steering_rate)) <= paper.actuator.max_steering_rate * (1 + 1e-9)
    assert np.max(np.abs(r.motor_voltage)) <= paper.actuator.voltage_limit
    assert np.all(np.abs(r.steering_command) <= paper.actuator.steering_limit)


@given(R=st.floats(0.05, 5.0), L=st.floats(1e-5, 1e-2), kt=st.floats(0.005, 0.5),
       J=st.floats(1e-6, 1e-3), b=st.floats(0.0, 1e-3))
def test_default_inner_gain_rule_gives_real_poles_or_a_clear_error(R, L, kt, J, b):
    from dataclasses import replace

    from headingctl.errors import ParameterError

    a = replace(PAPER.actuator, resistance=R, inductance=L, torque_constant=kt,
                back_emf_constant=kt, rotor_inertia=J, viscous_friction=b)
    try:
        ka = inner_gain_critical(a)
    except ParameterError as e:
        assert "inner gain" in str(e)
        return
    roots = np.roots(inner_characteristic_polynomial(a, 0.999 * ka))
    assert np.all(np.abs(roots.imag) <= 1e-6 * np.abs(roots).max())
    assert np.all(roots.real < 0)

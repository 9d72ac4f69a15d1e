"""Bicycle and actuator models: python-control as oracle, closed forms, invariants."""

from __future__ import annotations

import itertools
import math

import control
import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from headingctl.models import (
    critical_speed,
    dynamic_matrices,
    dynamic_state_space,
    heading_tf,
    kinematic_heading_tf,
    motor_state_space,
    motor_tf_full,
    motor_tf_reduced,
    understeer_gradient,
    wheel_tf_full,
    yaw_rate_tf,
)
from headingctl.params import BicycleParams
from headingctl.units import GRAVITY

from .conftest import bicycle_params


def _monic(num, den):
    """Monic form of python-control's coefficients, dropping leading round-off terms."""
    num, den = np.atleast_1d(np.squeeze(num)), np.atleast_1d(np.squeeze(den))
    num = np.where(np.abs(num) < 1e-12 * np.abs(num).max(), 0.0, num)
    return np.trim_zeros(num / den[0], "f"), den / den[0]


@pytest.mark.parametrize("speed", [0.5, 4.0, 10.0, 20.0, 27.0])
def test_state_space_to_tf_agrees_with_python_control(paper, speed):
    # Reference: python-control's ss2tf of the same A, B, C, D (rtol 1e-9).
    p = paper.bicycle
    ss = dynamic_state_space(p, speed)
    ref = control.ss2tf(ss.to_control())
    num, den = _monic(ref.num[0][0], ref.den[0][0])
    ours = yaw_rate_tf(p, speed)
    np.testing.assert_allclose(ours.den, den, rtol=1e-9)
    np.testing.assert_allclose(ours.num, num, rtol=1e-9)
    np.testing.assert_allclose(ss.transfer_function().num, ours.num, rtol=1e-9)


@given(p=bicycle_params(), speed=st.floats(0.5, 40.0))
def test_closed_form_eq15_equals_state_space(p, speed):
    # Eq. (15)'s coefficients are the state-space model's transfer function for any vehicle.
    A, B = dynamic_matrices(p, speed)
    tf = yaw_rate_tf(p, speed)
    np.testing.assert_allclose(tf.den, np.poly(A), rtol=1e-9)
    # numerator of C (sI - A)^-1 B with C = [0 1]: B1 s + (A10 B0 - A00 B1)
    np.testing.assert_allclose(tf.num, [B[1, 0], A[1, 0] * B[0, 0] - A[0, 0] * B[1, 0]], rtol=1e-9)


def test_eq25_holds_at_5_m_per_s_with_the_papers_stiffness(paper):
    # Eq. (25): G = (232.227 s + 9819.75) / (s (s^2 + 131.87 s + 3667.68)), with Table 2 and
    # C = 132600 N/rad per axle. It holds at V = 5 m/s (at 4 m/s the constant is 12274.7).
    p = BicycleParams(
        mass=924.0,
        yaw_inertia=748.0,
        lf=1.31,
        lr=0.62,
        cornering_stiffness_front_axle=132600.0,
        cornering_stiffness_rear_axle=132600.0,
    )
    tf = heading_tf(p, 5.0)
    assert tf.num == pytest.approx([232.227, 9819.75], abs=1e-2)  # printed truncated
    assert tf.den[1] == pytest.approx(131.87, abs=5e-3)
    # ω_n² evaluates to 3668.11 with these inputs: the paper's 3667.68 is 0.012 % low, more
    # than its rounding; the other three coefficients agree to the printed digits.
    assert tf.den[2] == pytest.approx(3668.11, abs=5e-3)
    assert tf.den[2] == pytest.approx(3667.68, rel=2e-4)
    assert tf.den[3] == 0.0
    assert heading_tf(p, 4.0).num[1] == pytest.approx(12274.7, abs=0.1)


@given(p=bicycle_params(), speed=st.floats(1.0, 30.0))
def test_steady_yaw_gain_is_textbook_form(p, speed):
    # Gillespie (1992) eq. (6-14): r/δ = V / (l + K V²) with K the understeer gradient.
    k = understeer_gradient(p)
    if critical_speed(p) is not None and speed >= 0.99 * critical_speed(p):
        return
    gain = yaw_rate_tf(p, speed)(0.0)
    assert gain == pytest.approx(speed / (p.wheelbase + k * speed**2), rel=1e-9)


@pytest.mark.parametrize("speed", [4.0, 10.0, 20.0])
def test_steady_yaw_gain_tends_to_kinematic_as_stiffness_grows(paper, speed):
    p0 = paper.bicycle
    kin = speed / p0.wheelbase
    errors = []
    for scale in (1.0, 10.0, 100.0):  # up to 1.3e7 N/rad, within the physical range
        p = BicycleParams(
            mass=p0.mass,
            yaw_inertia=p0.yaw_inertia,
            lf=p0.lf,
            lr=p0.lr,
            cornering_stiffness_front_axle=scale * p0.cornering_stiffness_front_axle,
            cornering_stiffness_rear_axle=scale * p0.cornering_stiffness_rear_axle,
        )
        errors.append(abs(yaw_rate_tf(p, speed)(0.0) - kin) / kin)
    # K ∝ 1/C, so the relative error falls tenfold per decade of stiffness
    assert errors[-1] < 1e-2 * errors[0] * 1.01
    assert all(b < a for a, b in itertools.pairwise(errors))


@given(
    m=st.floats(300, 3000),
    l=st.floats(1.5, 4.0),
    frac=st.floats(0.3, 0.7),
    mu=st.floats(5.0, 30.0),
    speed=st.floats(1.0, 40.0),
)
def test_stiffness_proportional_to_axle_load_is_exactly_neutral(m, l, frac, mu, speed):
    lf, lr = frac * l, (1 - frac) * l
    cf, cr = mu * GRAVITY * m * lr / l, mu * GRAVITY * m * lf / l
    p = BicycleParams(
        mass=m,
        yaw_inertia=0.2 * m * l**2,
        lf=lf,
        lr=lr,
        cornering_stiffness_front_axle=cf,
        cornering_stiffness_rear_axle=cr,
    )
    scale = m / l * (lr / cf)
    assert abs(understeer_gradient(p)) <= 1e-12 * scale
    assert critical_speed(p) is None
    # neutral steer: the steady yaw-rate gain equals the kinematic V/l at every speed
    assert yaw_rate_tf(p, speed)(0.0) == pytest.approx(speed / l, rel=1e-9)


@given(p=bicycle_params(oversteer=True))
def test_critical_speed_is_where_the_open_loop_pole_crosses_zero(p):
    vc = critical_speed(p)
    assert vc is not None
    assume(1.02 * vc <= 100.0)  # the models' speed range
    A = dynamic_matrices(p, vc)[0]
    scale = abs(np.trace(A)) ** 2
    assert abs(np.linalg.det(A)) <= 1e-9 * scale
    below = np.linalg.eigvals(dynamic_matrices(p, 0.98 * vc)[0]).real.max()
    above = np.linalg.eigvals(dynamic_matrices(p, 1.02 * vc)[0]).real.max()
    assert below < 0 < above


@given(p=bicycle_params(oversteer=False), speed=st.floats(0.5, 80.0))
def test_understeering_vehicle_is_stable_at_every_speed(p, speed):
    assert critical_speed(p) is None
    assert np.linalg.eigvals(dynamic_matrices(p, speed)[0]).real.max() < 0


def test_heading_tf_is_yaw_rate_tf_over_s(paper):
    p = paper.bicycle
    g_r, g_th = yaw_rate_tf(p, 10.0), heading_tf(p, 10.0)
    s = np.array([0.3 + 1j, 2.0, -5 + 7j])
    np.testing.assert_allclose(g_th(s), g_r(s) / s, rtol=1e-12)


def test_kinematic_model_eq26(paper):
    l = paper.vehicle.wheelbase
    tf = kinematic_heading_tf(l, 4.0)
    assert tf.num.tolist() == [4.0 / l] and tf.den.tolist() == [1.0, 0.0]


def test_actuator_state_space_agrees_with_eq19_via_python_control(paper):
    ss = motor_state_space(paper.actuator)
    ref = control.ss2tf(control.ss(ss.A, ss.B, ss.C[:1], ss.D[:1]))
    num, den = _monic(ref.num[0][0], ref.den[0][0])
    tf = motor_tf_full(paper.actuator)
    np.testing.assert_allclose(tf.den, den, rtol=1e-9, atol=1e-9 * abs(den).max())
    np.testing.assert_allclose(tf.num, num, rtol=1e-9)


def test_full_actuator_tends_to_reduced_as_inductance_vanishes(paper):
    from dataclasses import replace

    a = paper.actuator
    red = motor_tf_reduced(a)
    s = np.array([1.0j, 10.0j, 100.0j])
    errs = [
        np.max(np.abs(motor_tf_full(replace(a, inductance=a.inductance * f))(s) / red(s) - 1))
        for f in (1.0, 0.1, 0.0125)
    ]  # down to 1.03 µH, the physical range's end
    # the first-order error term is τ_e s: it falls tenfold with L
    assert errs[1] == pytest.approx(errs[0] / 10, rel=0.05)
    assert errs[2] == pytest.approx(errs[1] / 8, rel=0.05)


def test_wheel_tf_is_motor_tf_over_gear_ratio(paper):
    a = paper.actuator
    np.testing.assert_allclose(
        wheel_tf_full(a).num * a.gear_ratio, motor_tf_full(a).num, rtol=1e-14
    )


def test_motor_speed_response_is_overdamped_so_rate_bound_is_a_maximum(paper):
    # The max steering rate is a true bound only if the speed response has real poles.
    poles = motor_tf_full(paper.actuator).poles
    nonzero = poles[np.abs(poles) > 0]
    assert np.all(np.abs(nonzero.imag) == 0) and np.all(nonzero.real < 0)


def test_monic_denominators(paper):
    p, a = paper.bicycle, paper.actuator
    for tf in (yaw_rate_tf(p, 4), heading_tf(p, 4), motor_tf_full(a), motor_tf_reduced(a)):
        assert tf.den[0] == 1.0
        assert all(math.isfinite(c) for c in tf.num)

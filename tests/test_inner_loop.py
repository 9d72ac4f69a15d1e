"""Inner-loop gain rules on the full motor model, and engine properties over physical ranges.

The design and report functions are checked against closed forms (Vieta's relations for the
damping, the half-power quadratic for the bandwidth) and against python-control.
"""

from __future__ import annotations

import math
from dataclasses import replace

import control
import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from headingctl.control import (
    CascadedP,
    InnerLoopReport,
    inner_bandwidth,
    inner_characteristic_polynomial,
    inner_damping,
    inner_gain_critical,
    inner_gain_for,
    inner_gain_stability_limit,
    inner_loop_report,
)
from headingctl.errors import ParameterError
from headingctl.models.actuator import motor_tf_full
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


@given(
    kp=st.floats(0.05, 3.0),
    speed=st.floats(2.0, 25.0),
    kr=st.floats(0.0, 0.2),
    plant=st.sampled_from(["dynamic", "kinematic"]),
)
def test_no_run_turns_the_wheel_faster_than_the_motor_allows(kp, speed, kr, plant):
    paper = PAPER
    ctrl = CascadedP(kp=kp, inner_gain=inner_gain_critical(paper.actuator), yaw_rate_gain=kr)
    r = simulate(Scenario(setup=paper, speed=speed, controller=ctrl, plant=plant, duration=3.0))
    assert np.max(np.abs(r.steering_rate)) <= paper.actuator.max_steering_rate * (1 + 1e-9)
    assert np.max(np.abs(r.motor_voltage)) <= paper.actuator.voltage_limit
    assert np.all(np.abs(r.steering_command) <= paper.actuator.steering_limit)


@given(a=st.deferred(lambda: motors()))
def test_default_inner_gain_rule_gives_real_poles_or_a_clear_error(a):
    try:
        ka = inner_gain_critical(a)
    except ParameterError as e:
        assert "inner gain" in str(e)
        return
    roots = np.roots(inner_characteristic_polynomial(a, 0.999 * ka))
    assert np.all(np.abs(roots.imag) <= 1e-6 * np.abs(roots).max())
    assert np.all(roots.real < 0)


# --- inner-loop design to a damping or bandwidth target, and its report ---------------------

#: Half power, |T| = 1/√2, in dB (python-control's bandwidth drops exactly 3 dB by default).
HALF_POWER_DB = 20 * math.log10(1 / math.sqrt(2))


@st.composite
def motors(draw):
    """Small DC motors, K_b = K_t (SI), drawn by their time constants so that every one is
    physical (headingctl.ranges): τ_e = L/R from 30 µs to 20 ms, τ_m from 1 to 100 ms."""
    R = draw(st.floats(0.05, 5.0))
    kt = draw(st.floats(0.01, 0.5))
    b = draw(st.floats(0.0, 1e-3))
    L = draw(st.floats(3e-5, 2e-2)) * R
    J = draw(st.floats(1e-3, 0.1)) * (R * b + kt * kt) / R
    return replace(
        PAPER.actuator,
        resistance=R,
        inductance=L,
        torque_constant=kt,
        back_emf_constant=kt,
        rotor_inertia=J,
        viscous_friction=b,
    )


def _has_breakaway(a) -> bool:
    c3, c2, c1, _ = inner_characteristic_polynomial(a, 0.0)
    return c2**2 > 3 * c3 * c1 * (1 + 1e-6)


def _damping_gain_closed_form(a, zeta: float) -> float:
    """K_a for damping ζ from Vieta's relations (independent of the brentq solution).

    With u = −Re of the pair, s = c₂/c₃, q = c₁/c₃: ζ² (q − 2us + 4u²) = u², a quadratic in
    u; its root in (0, u_b) gives the pair, p = 2u − s the real pole and
    K_t K_a = −c₃ p (q − 2us + 4u²).
    """
    c3, c2, c1, _ = inner_characteristic_polynomial(a, 0.0)
    s, q = c2 / c3, c1 / c3
    ub = (s - math.sqrt(s * s - 3 * q)) / 3  # the breakaway point
    u = [
        r.real
        for r in np.roots([1 - 4 * zeta**2, 2 * zeta**2 * s, -(zeta**2) * q])
        if abs(r.imag) < 1e-9 * abs(r) and 0 < r.real <= ub * (1 + 1e-9)
    ]
    assert len(u) == 1
    u0 = u[0]
    return -c3 * (2 * u0 - s) * (q - 2 * u0 * s + 4 * u0**2) / a.torque_constant


def _bandwidth_gain_closed_form(a, w: float) -> float:
    """K_a with |T_act(jω)| = 1/√2: k² + 2c₂ω² k − ω²[c₂²ω² + (c₁ − c₃ω²)²] = 0, k > 0."""
    c3, c2, c1, _ = inner_characteristic_polynomial(a, 0.0)
    x = w * w
    return (-c2 * x + math.sqrt(2 * c2**2 * x**2 + x * (c1 - c3 * x) ** 2)) / a.torque_constant


def test_paper_motor_design_numbers():
    a = PAPER.actuator
    assert inner_gain_for(a, damping=1.0) == inner_gain_critical(a)  # the existing rule, exactly
    k07 = inner_gain_for(a, damping=0.7)
    assert k07 == pytest.approx(3.2353, rel=1e-4)  # the value quoted in the report
    assert inner_damping(a, k07) == pytest.approx(0.7, rel=1e-12)
    assert k07 == pytest.approx(_damping_gain_closed_form(a, 0.7), rel=1e-10)
    r = inner_loop_report(a, inner_gain_critical(a))
    assert isinstance(r, InnerLoopReport)
    assert r.gain_margin == pytest.approx(71.539, rel=1e-4)
    assert r.gain_margin_db == pytest.approx(37.091, abs=1e-3)
    assert r.phase_margin == pytest.approx(75.899, abs=1e-3)
    assert r.gain_crossover == pytest.approx(52.420, rel=1e-4)
    assert r.phase_crossover == pytest.approx(898.265, rel=1e-5)
    assert r.bandwidth == pytest.approx(70.355, rel=1e-4)
    assert r.stable_range == pytest.approx((0.0, 116.93), rel=1e-4)
    assert r.gain_per_wheel_angle == pytest.approx(inner_gain_critical(a) * a.gear_ratio)
    assert r.damping == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("ka", [0.3, 1.6345088518776043, 3.2, 20.0, 100.0])
def test_inner_report_agrees_with_python_control(ka):
    a = PAPER.actuator
    loop = ka * motor_tf_full(a).to_control()  # broken at the motor voltage
    gm, pm, wpc, wgc = control.margin(loop)
    r = inner_loop_report(a, ka)
    assert (r.gain_margin, r.phase_margin, r.phase_crossover, r.gain_crossover) == pytest.approx(
        (gm, pm, wpc, wgc), rel=1e-6
    )
    closed = control.feedback(loop, 1)
    assert r.bandwidth == pytest.approx(control.bandwidth(closed, dbdrop=HALF_POWER_DB), rel=1e-6)
    ref = np.sort_complex(control.poles(closed))
    got = np.sort_complex(np.array(r.poles))
    # near the breakaway the pair is a near-double root: compare each pole to its nearest
    assert np.max(np.min(np.abs(got[:, None] - ref[None, :]), axis=1) / np.abs(ref).max()) < 1e-6
    assert r.gain_margin == pytest.approx(inner_gain_stability_limit(a) / ka, rel=1e-12)
    assert r.stable


def test_inner_report_beyond_the_stability_limit():
    a = PAPER.actuator
    r = inner_loop_report(a, 1.2 * inner_gain_stability_limit(a))
    assert not r.stable
    assert math.isnan(r.bandwidth)
    assert r.gain_margin < 1 and r.gain_margin_db < 0 and r.phase_margin < 0
    assert r.damping < 0
    assert math.isnan(inner_bandwidth(a, 1.2 * inner_gain_stability_limit(a)))


def test_bandwidth_target_round_trips_on_the_paper_motor():
    a = PAPER.actuator
    for wb in (5.0, 70.0, 300.0, 1000.0, 1371.0):
        k = inner_gain_for(a, bandwidth=wb)
        assert inner_bandwidth(a, k) == pytest.approx(wb, rel=1e-10)
        assert k == pytest.approx(_bandwidth_gain_closed_form(a, wb), rel=1e-9)
        assert 0 < k < inner_gain_stability_limit(a)
    crit = inner_gain_critical(a)
    assert inner_gain_for(a, bandwidth=inner_bandwidth(a, crit)) == pytest.approx(crit, rel=1e-10)


@pytest.mark.parametrize(
    "kwargs, needle",
    [
        ({}, "exactly one target"),
        ({"damping": 0.7, "bandwidth": 50.0}, "exactly one target"),
        ({"damping": 0.0}, "(0, 1]"),
        ({"damping": 1.2}, "(0, 1]"),
        ({"damping": float("nan")}, "(0, 1]"),
        ({"damping": True}, "(0, 1]"),
        ({"bandwidth": -1.0}, "> 0 rad/s"),
        ({"bandwidth": float("inf")}, "> 0 rad/s"),
        ({"bandwidth": 1400.0}, "(0, 1371.82) rad/s"),
        ({"bandwidth": 1e5}, "K_a < 116.931 V/rad"),
    ],
)
def test_unreachable_targets_are_refused_clearly(kwargs, needle):
    with pytest.raises(ParameterError) as e:
        inner_gain_for(PAPER.actuator, **kwargs)
    assert needle in str(e.value)


def test_damping_target_on_a_motor_without_breakaway_point():
    # a large inductance (τ_e = 16 ms against τ_m = 4.8 ms) makes the motor's own poles
    # complex: no real breakaway point
    a = replace(PAPER.actuator, inductance=5e-3)
    assert not _has_breakaway(a)
    with pytest.raises(ParameterError, match="no real breakaway"):
        inner_gain_for(a, damping=0.7)
    k = inner_gain_for(a, bandwidth=5.0)  # the bandwidth rule needs no breakaway point
    assert inner_bandwidth(a, k) == pytest.approx(5.0, rel=1e-10)


@given(a=motors(), zeta=st.floats(0.05, 0.99))
def test_damping_design_matches_the_closed_form(a, zeta):
    assume(_has_breakaway(a))
    k = inner_gain_for(a, damping=zeta)
    assert inner_gain_critical(a) <= k < inner_gain_stability_limit(a)
    assert inner_damping(a, k) == pytest.approx(zeta, abs=1e-9)
    assert k == pytest.approx(_damping_gain_closed_form(a, zeta), rel=1e-7)
    poles = np.roots(inner_characteristic_polynomial(a, k))
    pair = poles[np.abs(poles.imag) > 0]
    assert pair.size == 2 and poles.real.max() == pytest.approx(pair.real[0])  # pair dominant


@given(a=motors(), frac=st.floats(1e-3, 0.999))
def test_bandwidth_design_matches_the_closed_form(a, frac):
    # an underdamped motor's bandwidth can jump with the gain (refused, see inner_gain_for)
    assume(a.is_overdamped)
    wmax = inner_bandwidth(a, inner_gain_stability_limit(a) * (1 - 1e-12))
    wb = frac * wmax
    k = inner_gain_for(a, bandwidth=wb)
    assert inner_bandwidth(a, k) == pytest.approx(wb, rel=1e-8)
    assert k == pytest.approx(_bandwidth_gain_closed_form(a, wb), rel=1e-7)


@given(a=motors())
def test_damping_falls_and_bandwidth_rises_with_the_gain(a):
    kmax = inner_gain_stability_limit(a)
    lo = inner_gain_critical(a) if _has_breakaway(a) else 1e-3 * kmax
    ks = np.linspace(lo, kmax, 40)[1:-1]
    z = np.array([inner_damping(a, k) for k in ks])
    w = np.array([inner_bandwidth(a, k) for k in np.linspace(1e-3 * kmax, kmax, 40)[:-1]])
    assert np.all(np.diff(w) > 0)
    if _has_breakaway(a):  # the monotonicity that makes brentq's root unique
        assert np.all(np.diff(z) < 0)


@given(a=motors(), frac=st.floats(0.01, 0.99))
def test_inner_margins_are_consistent(a, frac):
    kmax = inner_gain_stability_limit(a)
    r = inner_loop_report(a, frac * kmax)
    c3, c2, c1, k = inner_characteristic_polynomial(a, frac * kmax)
    wc = r.gain_crossover
    loop = k / (1j * wc * (c3 * (1j * wc) ** 2 + c2 * 1j * wc + c1))
    assert abs(loop) == pytest.approx(1.0, rel=1e-8)
    assert r.phase_margin == pytest.approx(180 + math.degrees(np.angle(loop)), abs=1e-7)
    assert r.gain_margin == pytest.approx(1 / frac, rel=1e-12)
    assert 0 < r.phase_margin < 90 and r.stable

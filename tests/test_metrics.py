"""Step metrics: MATLAB's documented example, python-control's step_info, closed forms."""

from __future__ import annotations

import warnings

import control
import numpy as np
import pytest

from headingctl.analysis import step_characteristics, step_metrics
from headingctl.errors import CriticalSpeedWarning
from headingctl.models import heading_tf
from headingctl.sim import simulate
from headingctl.units import DEG

from .test_sim import TARGET, scenario


def test_matlab_stepinfo_documented_example():
    # MATLAB "Numeric Values of Time-Domain System Characteristics": H = tf([8 18 32],[1 6 14 24])
    # RiseTime 0.2087, SettlingTime 3.4972, Overshoot 26.5302, Peak 1.6871, PeakTime 0.5987.
    t = np.linspace(0.0, 10.0, 100_001)  # dt = 1e-4
    y = control.step_response(control.tf([8, 18, 32], [1, 6, 14, 24]), T=t).outputs
    c = step_characteristics(t, y, final_value=32 / 24)
    # MATLAB prints 4 decimals of figures taken from its own sampled response: 1e-4.
    assert c.rise_time == pytest.approx(0.2087, abs=1e-4)
    assert c.settling_time == pytest.approx(3.4972, abs=1e-4)
    # Peak and overshoot are read at MATLAB's samples, which straddle the flat top: its
    # Peak 1.6871 at 0.5987 s is 1.5e-4 below the true maximum 1.68725 at 0.608 s.
    assert c.peak == pytest.approx(1.6871, abs=2e-4)
    assert c.overshoot_percent == pytest.approx(26.5302, abs=2e-4 / (32 / 24) * 100)
    assert c.peak_time == pytest.approx(0.5987, abs=0.01)


@pytest.mark.parametrize(("speed", "kp"), [(4.0, 0.8), (20.0, 0.08), (20.0, 0.3)])
def test_metrics_match_python_control_step_info_on_linear_loops(paper, speed, kp):
    # python-control takes the sample at/after a crossing; we interpolate: agree to one step.
    r = simulate(scenario(paper, speed=speed, kp=kp, actuator="ideal", duration=8.0))
    m = step_metrics(r)
    info = control.step_info(r.heading, T=r.time, yfinal=TARGET)
    dt = r.step
    assert m.rise_time == pytest.approx(info["RiseTime"], abs=dt)
    assert m.settling_time == pytest.approx(info["SettlingTime"], abs=dt)
    assert m.overshoot_percent == pytest.approx(info["Overshoot"], abs=1e-9)
    loop = control.feedback(kp * heading_tf(paper.bicycle, speed).to_control(), 1)
    exact = control.step_info(loop, T=r.time)  # from the transfer function itself
    assert m.overshoot_percent == pytest.approx(exact["Overshoot"], abs=1e-6)


def test_first_order_closed_forms(paper):
    # Kinematic + ideal: θ = θr (1 − e^{−t/τ}). Rise 10–90 % = τ ln 9; 2 % settling = τ ln 50;
    # IAE = θr τ (1 − e^{−T/τ}); no overshoot; steering peaks at Kp θr.
    kp, speed = 0.8, 4.0
    r = simulate(
        scenario(paper, kp=kp, speed=speed, plant="kinematic", actuator="ideal", step=1e-4)
    )
    tau = paper.vehicle.wheelbase / (kp * speed)
    m = step_metrics(r)
    assert m.rise_time == pytest.approx(tau * np.log(9), abs=1e-6)
    assert m.settling_time == pytest.approx(tau * np.log(50), abs=1e-6)
    iae = TARGET * tau * (1 - np.exp(-5.0 / tau))
    assert m.iae == pytest.approx(iae, rel=1e-7)  # trapezoid error ~ (dt/τ)² / 12
    assert m.overshoot_percent == 0.0
    assert m.peak_steering_angle == pytest.approx(kp * TARGET, rel=1e-12)
    assert m.peak_steering_rate is None  # the ideal steering jumps at t = 0
    assert m.peak_voltage is None and m.voltage_saturated_fraction is None
    assert m.steady_state_error == pytest.approx(TARGET * np.exp(-5.0 / tau), rel=1e-9)


def test_motor_metrics_come_from_the_signals(paper):
    r = simulate(scenario(paper))
    m = step_metrics(r)
    assert m.peak_voltage == pytest.approx(paper.actuator.voltage_limit, rel=1e-12)
    assert m.voltage_saturated_fraction == pytest.approx(np.mean(r.voltage_limited))
    assert 0 < m.voltage_saturated_fraction < 1
    assert m.peak_steering_rate <= paper.actuator.max_steering_rate * (1 + 1e-12)
    assert m.peak_current == pytest.approx(np.max(np.abs(r.motor_current)))
    assert m.stable and m.settled


def test_unsettled_run_is_flagged_not_reported(paper):
    m = step_metrics(simulate(scenario(paper, duration=1.0)))
    assert m.stable and not m.settled
    assert m.settling_time is None and m.steady_state_error is None
    assert "not settled" in m.reason


def test_limit_cycle_is_flagged(paper):
    m = step_metrics(simulate(scenario(paper, kp=20.0, duration=30.0)))
    assert m.stable and not m.settled and "oscillation" in m.reason


def test_diverging_run_is_flagged_with_no_numbers(paper):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CriticalSpeedWarning)
        r = simulate(scenario(paper, speed=35.0, kp=0.01, actuator="ideal"))
    m = step_metrics(r)
    assert not m.stable and not m.settled and "diverged" in m.reason
    numbers = [
        v
        for k, v in m.as_dict().items()
        if k not in ("stable", "settled", "reason", "convention", "band")
    ]
    assert all(v is None for v in numbers)


def test_critical_speed_warns_when_assembling(paper):
    with pytest.warns(CriticalSpeedWarning, match="critical speed"):
        simulate(scenario(paper, speed=30.0, duration=0.1))


def test_target_and_matlab_conventions_differ_only_by_the_final_value():
    # A response that settles 3 % short of the target: settled for MATLAB, not for "target".
    t = np.linspace(0, 10, 10_001)
    y = 0.97 * (1 - np.exp(-t))
    target = step_characteristics(t, y, final_value=1.0)
    matlab = step_characteristics(t, y, final_value=y[-1])
    assert not target.settled and target.settling_time is None
    assert matlab.settled
    # band around y_f = y(10) = 0.97 (1 − e^-10): e^-t = 0.02 (1 − e^-10) + e^-10
    expected = -np.log(0.02 * (1 - np.exp(-10)) + np.exp(-10))
    assert matlab.settling_time == pytest.approx(expected, abs=1e-6)


def test_negative_steps_are_measured_in_their_direction(paper):
    from headingctl.sim import Reference

    up = step_metrics(simulate(scenario(paper, speed=20.0, kp=0.3)))
    down = step_metrics(
        simulate(scenario(paper, speed=20.0, kp=0.3, reference=Reference.step(-20 * DEG)))
    )
    assert down.overshoot_percent == pytest.approx(up.overshoot_percent, rel=1e-9)
    assert down.settling_time == pytest.approx(up.settling_time, rel=1e-9)


def test_slow_digital_controller_is_flagged_as_chattering(paper):
    m = step_metrics(simulate(scenario(paper, sample_rate=5.0)))
    assert not m.settled and "actuator limit cycle" in m.reason


def test_series_reference_with_a_late_change_is_judged_on_its_own_terms(paper):
    from headingctl.sim import Reference

    ref = Reference(kind="series", times=[0.0, 4.0, 4.001], values=[10 * DEG, 10 * DEG, 20 * DEG])
    m = step_metrics(simulate(scenario(paper, reference=ref, duration=10.0)))
    assert m.stable and m.settled


def test_reference_that_returns_to_zero_is_not_called_divergent(paper):
    from headingctl.sim import Reference

    ref = Reference(kind="series", times=[0.0, 3.0, 3.001], values=[10 * DEG, 10 * DEG, 0.0])
    m = step_metrics(simulate(scenario(paper, reference=ref, duration=8.0)))
    assert m.stable and m.settled
    assert m.rise_time is None and m.overshoot_percent is None  # no net step

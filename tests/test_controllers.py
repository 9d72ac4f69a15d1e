"""Controllers described over measured signals: the cascaded P and the PI with anti-windup.

Oracles: the closed-loop transfer functions the laws imply on the kinematic plant with the
ideal actuator (exact: the engine steps the linear loop with matrix exponentials), the law's
own evaluation of its channels, and the anti-windup's defining property.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from headingctl.control import CONTROLLERS, CascadedP, CascadedPI, inner_gain_critical
from headingctl.control.law import ControlContext
from headingctl.control.loop import assemble
from headingctl.errors import ParameterError
from headingctl.paper import paper_setup
from headingctl.params import LoopParams
from headingctl.sim import Reference, Scenario, simulate
from headingctl.sim.stepping import advance, start

PAPER = paper_setup()
KA = inner_gain_critical(PAPER.actuator)
L = PAPER.bicycle.wheelbase


def _run(
    controller,
    *,
    speed=4.0,
    step_deg=5.0,
    duration=6.0,
    actuator="ideal",
    plant="kinematic",
    sample_rate=None,
):
    return simulate(
        Scenario(
            setup=PAPER,
            speed=speed,
            plant=plant,
            actuator=actuator,
            controller=controller,
            reference=Reference.step(math.radians(step_deg)),
            duration=duration,
            sample_rate=sample_rate,
        )
    )


def test_registry_holds_both_controllers():
    assert CONTROLLERS.names() == ("cascaded-p", "cascaded-pi", "held-input")
    assert CONTROLLERS["cascaded-pi"] is CascadedPI


def test_cascaded_p_follows_its_closed_loop_transfer_function():
    # kinematic plant, ideal actuator, unsaturated: θ̇ = (V/l) K_p (θ_ref − θ), a first order
    speed, kp = 4.0, 0.5
    r = _run(CascadedP(kp=kp, inner_gain=KA), speed=speed)
    assert not r.steering_limited.any()
    a = kp * speed / L
    np.testing.assert_allclose(
        r.heading, math.radians(5.0) * (1 - np.exp(-a * r.time)), rtol=0, atol=1e-10
    )


def test_cascaded_pi_follows_its_closed_loop_transfer_function():
    # δ = K_p e + K_i ∫e (unsaturated, so the anti-windup term is zero), θ̇ = g δ / K_p with
    # g = K_p V/l: θ/θ_ref = (g s + g K_i/K_p) / (s² + g s + g K_i/K_p)
    speed, kp, ki = 4.0, 0.5, 0.2
    r = _run(CascadedPI(kp=kp, ki=ki, inner_gain=KA), speed=speed, duration=12.0)
    assert not r.steering_limited.any()
    v = speed / L
    num, den = [v * kp, v * ki], [1.0, v * kp, v * ki]
    _, y = signal.step((num, den), T=r.time)
    np.testing.assert_allclose(r.heading, math.radians(5.0) * y, rtol=0, atol=1e-9)


def test_the_law_evaluates_its_channels_in_cascade_order():
    # the motor's two channels: δ_c = sat(K_p e − K_r r), V = sat(K_a (N δ_c − θ_m))
    p = LoopParams.from_setup(PAPER, [10.0])
    c = CascadedP(kp=1.2, inner_gain=KA, yaw_rate_gain=0.2)
    loop = assemble(p, controller=c)
    law = c.law(
        ControlContext(
            size=1,
            measurable=("reference", "heading", "yaw_rate", "motor_angle"),
            steering_limit=p.steering_limit,
            actuator_input="motor_voltage",
            input_limit=p.voltage_limit,
            position="motor_angle",
            position_scale=p.gear_ratio,
        )
    )
    assert law.channels == loop.layout.channels == ("steering_command", "motor_voltage")
    m = np.array([[0.3, 0.1, 0.05, 100.0]])  # reference, heading, yaw rate, motor angle
    q = law.outputs(np.zeros((1, 0)), m)
    dc = 1.2 * (0.3 - 0.1) - 0.2 * 0.05
    volt = float(np.clip(KA * (p.gear_ratio[0] * dc - 100.0), -20.0, 20.0))
    np.testing.assert_allclose(q[0], [dc, volt], rtol=1e-15)


def _integral(controller, step_deg, duration):
    sc = Scenario(
        setup=PAPER,
        speed=4.0,
        plant="kinematic",
        actuator="ideal",
        controller=controller,
        reference=Reference.step(math.radians(step_deg)),
        duration=duration,
    )
    _, piece = advance(start(sc), reference=sc.reference, duration=duration)
    return piece


def test_anti_windup_keeps_the_integral_action_within_the_limit():
    # a large step holds the steering command at its limit for seconds. With T_t = T_i =
    # K_p/K_i the integral obeys dI/dt = K_i e + (δ_c − v) K_i/K_p = (K_i/K_p)(δ_max − I)
    # there (v = K_p e + I): it rises towards δ_max and never beyond. Without anti-windup
    # (a tracking time far beyond the run) it integrates the large error and winds up.
    big, kw = 120.0, {"kp": 1.5, "ki": 0.6, "inner_gain": KA}
    lim = PAPER.actuator.steering_limit
    aw = _integral(CascadedPI(**kw), big, 15.0)
    free = _integral(CascadedPI(**kw, tracking_time=1e4), big, 15.0)
    sat = aw.Q[:, 0] == lim
    assert sat[:500].all()  # saturated for the first half second at least
    i_aw, i_free = aw.signal("integral_action"), free.signal("integral_action")
    t = aw.time[sat & (aw.time < 1.0)]
    # while saturated: I = δ_max (1 − exp(−t K_i/K_p)), to the engine's accuracy
    np.testing.assert_allclose(
        i_aw[sat & (aw.time < 1.0)], lim * (1 - np.exp(-t * 0.4)), rtol=0, atol=1e-9
    )
    assert i_aw.max() <= lim + 1e-9
    # without: I = K_i ∫e dt, about K_i e_0² / (2 V δ_max / l) = 1.0 rad by the time the
    # heading closes the gap at its largest rate: beyond the limit, which anti-windup forbids
    assert i_free.max() > 1.5 * lim

    def overshoot(piece):
        return piece.heading.max() / math.radians(big) - 1.0

    assert overshoot(aw) < 0.5 * overshoot(free), (overshoot(aw), overshoot(free))


def test_a_pi_state_is_a_state_of_the_loop():
    loop = assemble(
        LoopParams.from_setup(PAPER, [4.0]), controller=CascadedPI(kp=0.8, ki=0.3, inner_gain=KA)
    )
    assert "integral_action" in loop.layout.states
    assert loop.layout.controller_states == ("integral_action",)


def test_a_digital_pi_is_refused_not_simulated_as_continuous():
    with pytest.raises(ParameterError, match="sample_rate"):
        _run(CascadedPI(kp=0.8, ki=0.3, inner_gain=KA), sample_rate=100.0)


@pytest.mark.parametrize(
    "kw, field",
    [
        ({"ki": 0.0}, "ki"),
        ({"ki": float("nan")}, "ki"),
        ({"tracking_time": -1.0}, "tracking_time"),
        ({"kp": 0.0}, "kp"),
    ],
)
def test_bad_pi_gains_name_the_gain(kw, field):
    args = {"kp": 0.8, "ki": 0.3, "inner_gain": KA, **kw}
    with pytest.raises(ParameterError) as info:
        CascadedPI(**args)
    assert info.value.field.startswith(field)

"""The stepping API: a run advanced in pieces is the whole run, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from headingctl.control import CascadedP, inner_gain_critical
from headingctl.errors import ParameterError
from headingctl.paper import paper_setup
from headingctl.sim import Reference, Scenario, simulate
from headingctl.sim.stepping import advance, start

PAPER = paper_setup()
KA = inner_gain_critical(PAPER.actuator)


def _scenario(**kw):
    base = {
        "setup": PAPER,
        "speed": 10.0,
        "duration": 2.0,
        "controller": CascadedP(kp=1.2, inner_gain=KA, yaw_rate_gain=0.2),
        "reference": Reference.ramp(0.35, 0.7),
    }
    return Scenario(**{**base, **kw})


@pytest.mark.parametrize("sample_rate", [None, 50.0])
@pytest.mark.parametrize("actuator", ["motor", "ideal"])
def test_pieces_of_whole_steps_are_the_whole_run_bit_for_bit(sample_rate, actuator):
    sc = _scenario(sample_rate=sample_rate, actuator=actuator)
    whole = simulate(sc)
    state = start(sc)
    h = state.step
    heading, voltage, switches = [], [], 0
    for n in (1, 7, 250, 3, 1, 1738):  # 2000 steps in pieces of every size, across samples
        state, piece = advance(state, reference=sc.reference, duration=n * h)
        first = 0 if not heading else 1  # each piece repeats the last point of the one before
        heading.append(piece.heading[first:])
        voltage.append(piece.Q[first:, -1])
        switches += piece.switches
    assert state.steps == 2000 and state.time == pytest.approx(2.0, abs=1e-12)
    assert np.array_equal(np.concatenate(heading), whole.heading)
    drive = whole.motor_voltage if actuator == "motor" else whole.steering_command
    assert np.array_equal(np.concatenate(voltage), drive)
    assert switches == whole.switches


def test_a_held_reference_is_a_step_at_the_start_of_the_piece():
    sc = _scenario(reference=Reference.step(0.35))
    whole = simulate(sc)
    state, piece = advance(start(sc), reference=0.35, duration=2.0)
    assert np.array_equal(piece.heading, whole.heading)
    # and a new value later is a step there: the heading has not moved yet at that point
    state, more = advance(state, reference=0.0, duration=0.5)
    assert more.time[0] == pytest.approx(2.0) and more.heading[0] == whole.heading[-1]
    assert more.heading[-1] < more.heading[0]


def test_a_state_can_be_advanced_twice_the_same_way():
    st = start(_scenario())
    a_state, a = advance(st, reference=0.2, duration=0.3)
    b_state, b = advance(st, reference=0.2, duration=0.3)
    assert np.array_equal(a.Z, b.Z) and a_state.steps == b_state.steps == 300


@pytest.mark.parametrize("duration", [0.0, -0.1, 0.0015, float("nan")])
def test_a_duration_that_is_not_whole_steps_is_refused(duration):
    with pytest.raises(ParameterError, match="duration"):
        advance(start(_scenario()), reference=0.2, duration=duration)

"""The streaming controller (``headingctl.Controller``) computes what the simulated digital
controller computes, refuses what it must with the documented status codes, and closes the
simulated loop sample by sample exactly as ``simulate(Scenario(sample_rate=f))`` does.

Oracles: the digital engine's own channel evaluation (``kernels.mode_code`` on the loop's
W, C_q and limits, the function the engine calls at every sample), the schedule's
``GainSchedule.gains_at``, and ``simulate`` itself.
"""

from __future__ import annotations

import math
import re
import warnings
from pathlib import Path

import numpy as np
import pytest

import headingctl as hc
from headingctl.control import CONTROLLERS, CascadedP, inner_gain_critical
from headingctl.control.controllers.held import HeldInput
from headingctl.control.loop import assemble
from headingctl.control.streaming import (
    INPUTS,
    ControllerStatus,
    Measurements,
    StreamingController,
)
from headingctl.design import load_schedule
from headingctl.errors import ParameterError
from headingctl.export.inloop import run_in_loop
from headingctl.params import LoopParams
from headingctl.ranges import RangeError
from headingctl.sim import Scenario, kernels, simulate
from headingctl.sim.stepping import advance, start

ROOT = Path(__file__).resolve().parents[1]
SCHEDULE = ROOT / "examples" / "paper-vehicle-schedule.toml"
PAPER = hc.paper_setup()
KA = inner_gain_critical(PAPER.actuator)
RATE = 250.0  # above 20 x the inner loop's bandwidth: no sampling warning


def _schedule_controller(rate: float = RATE) -> StreamingController:
    return StreamingController.from_schedule(SCHEDULE, PAPER, sample_rate=rate)


def _random_measurements(
    rng, size: int, ctrl: StreamingController, speeds: tuple[float, float] = (2.0, 25.0)
) -> list[Measurements]:
    """Measurements over every regime: the heading error small (the steering command
    inside its limit) or large (at it), the motor angle near the commanded one (the
    voltage inside its limit) or anywhere (at it)."""
    n = ctrl.law.position_scale
    out = []
    for _ in range(size):
        heading = rng.uniform(-4.0, 4.0)
        error = rng.normal(0.0, 0.1) if rng.random() < 0.7 else rng.uniform(-1.0, 1.0)
        base = Measurements(
            heading=heading,
            yaw_rate=rng.uniform(-1.0, 1.0),
            motor_angle=0.0,
            speed=rng.uniform(*speeds),
            reference=heading + error,
        )
        dc = ctrl.update(base).steering_command  # the first channel reads no motor angle
        theta_m = (
            n * dc + rng.normal(0.0, 8.0) if rng.random() < 0.6 else n * rng.uniform(-0.7, 0.7)
        )
        out.append(
            Measurements(
                heading=base.heading,
                yaw_rate=base.yaw_rate,
                motor_angle=theta_m,
                speed=base.speed,
                reference=base.reference,
            )
        )
    return out


def _engine_channels(loop, m: Measurements) -> np.ndarray:
    """The digital engine's channel outputs at a sample with these measurements.

    The loop's state z carries the measured signals (heading, yaw rate and motor angle are
    states of the dynamic plant and the motor; the reference is a state of the loop), and
    ``kernels.mode_code`` is what ``run_digital`` evaluates at every sample.
    """
    lay = loop.layout
    z = np.zeros(len(lay.states))
    for name in ("heading", "yaw_rate", "motor_angle", "reference"):
        z[lay.index(name)] = getattr(m, name)
    z[lay.index("one")] = 1.0
    q = np.zeros(loop.W.shape[1])
    kernels.mode_code(z, loop.W[0], loop.Cq[0], loop.limits[0], q, z.shape[0], q.shape[0])
    return q


@pytest.mark.parametrize("kr", [0.0, 0.35])
def test_an_update_is_the_digital_engines_channel_evaluation(kr):
    ctrl = StreamingController.from_gains(PAPER, kp=1.3, yaw_rate_gain=kr, sample_rate=RATE)
    loop = assemble(
        LoopParams.from_setup(PAPER, [10.0]),
        controller=CascadedP(kp=1.3, yaw_rate_gain=kr, inner_gain=KA),
    )
    rng = np.random.default_rng(1)
    saturated = [0, 0]
    for m in _random_measurements(rng, 400, ctrl):
        cmd = ctrl.update(m)
        q = _engine_channels(loop, m)
        # the engine sums W z in the state's order, the controller term by term: the two
        # roundings differ by at most a few units in the last place of the largest term
        scale0 = 1.3 * (abs(m.reference) + abs(m.heading)) + kr * abs(m.yaw_rate)
        np.testing.assert_allclose(cmd.steering_command, q[0], rtol=0, atol=8e-16 * scale0)
        scale1 = KA * (abs(m.motor_angle) + PAPER.actuator.gear_ratio * abs(q[0]))
        np.testing.assert_allclose(
            cmd.motor_voltage, q[1], rtol=0, atol=8e-16 * scale1 + 6000 * KA * 8e-16 * scale0
        )
        assert cmd.status is ControllerStatus.OK
        saturated[0] += abs(q[0]) == PAPER.actuator.steering_limit
        saturated[1] += abs(q[1]) == PAPER.actuator.voltage_limit
    # every regime was met: each limit engaged in some updates and not in others
    assert 0 < saturated[0] < 400 and 0 < saturated[1] < 400, saturated


def test_the_schedule_is_interpolated_as_gain_schedule_gains_at_does():
    ctrl = _schedule_controller()
    sched = load_schedule(SCHEDULE)
    rng = np.random.default_rng(2)
    speeds = [
        *rng.uniform(2.0, 25.0, 500),
        *sched.speeds,
        2.0 - 5e-10,
        25.0 + 5e-10,
        *(0.5 * (sched.speeds[1:] + sched.speeds[:-1])),
    ]
    for v in speeds:
        g = ctrl.gains_at(float(v))
        kp, kr = sched.gains_at(float(v))
        # math.exp against numpy's exp: at most an ulp apart (equal with glibc's libm)
        assert g["kp"] == pytest.approx(kp, rel=2.3e-16, abs=0)
        assert g["yaw_rate_gain"] == kr
        assert g["inner_gain"] == sched.inner_gain


@pytest.mark.parametrize(
    "v", [2.0 - 2e-9, 2.0 - 1e-9 + 1e-12, 1.0, 25.0 + 2e-9, 25.0 + 1e-9 - 1e-12, 30.0, 0.0, -3.0]
)
def test_a_speed_outside_the_schedule_is_refused_exactly_where_gains_at_refuses_it(v):
    ctrl = _schedule_controller()
    try:
        load_schedule(SCHEDULE).gains_at(v)
        refused = False
    except RangeError:
        refused = True
    cmd = ctrl.update(
        Measurements(heading=0.0, yaw_rate=0.0, motor_angle=0.0, speed=v, reference=0.2)
    )
    if refused:
        assert cmd.status is ControllerStatus.SPEED_OUT_OF_RANGE
        assert (cmd.motor_voltage, cmd.steering_command) == (0.0, 0.0)
    else:
        assert cmd.ok and cmd.motor_voltage == 20.0


@pytest.mark.parametrize("name", INPUTS)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("kind", ["fixed", "schedule"])
def test_a_nonfinite_input_gives_status_2_and_zero_volts(name, bad, kind):
    ctrl = (
        _schedule_controller()
        if kind == "schedule"
        else StreamingController.from_gains(PAPER, kp=0.8, sample_rate=RATE)
    )
    good = {"heading": 0.1, "yaw_rate": 0.0, "motor_angle": 0.0, "speed": 10.0, "reference": 0.3}
    assert ctrl.update(good).ok
    cmd = ctrl.update({**good, name: bad})
    assert cmd.status is ControllerStatus.NONFINITE_INPUT and cmd.status == 2
    assert (cmd.motor_voltage, cmd.steering_command) == (0.0, 0.0)


def test_finite_inputs_that_overflow_give_status_3():
    ctrl = StreamingController.from_gains(PAPER, kp=2.0, sample_rate=RATE)
    # K_p θ_ref − K_p θ = inf − inf: NaN, which no limit can clamp
    cmd = ctrl.update(
        Measurements(heading=1e308, yaw_rate=0.0, motor_angle=0.0, speed=1.0, reference=1e308)
    )
    assert cmd.status is ControllerStatus.NONFINITE_RESULT
    assert (cmd.motor_voltage, cmd.steering_command) == (0.0, 0.0)
    # large but representable: the limits hold
    cmd = ctrl.update(
        Measurements(heading=-1e308, yaw_rate=0.0, motor_angle=0.0, speed=1.0, reference=1e308)
    )
    assert cmd.ok and cmd.steering_command == PAPER.actuator.steering_limit


def test_measurements_are_numbers_and_a_mapping_needs_exactly_their_keys():
    ctrl = StreamingController.from_gains(PAPER, kp=0.8, sample_rate=RATE)
    with pytest.raises(ParameterError, match=r"Measurements\.speed"):
        Measurements(heading=0.0, yaw_rate=0.0, motor_angle=0.0, speed="fast", reference=0.0)
    with pytest.raises(ParameterError, match=r"Measurements\.heading"):
        Measurements(heading=True, yaw_rate=0.0, motor_angle=0.0, speed=1.0, reference=0.0)
    with pytest.raises(ParameterError, match="missing reference"):
        ctrl.update({"heading": 0.0, "yaw_rate": 0.0, "motor_angle": 0.0, "speed": 1.0})
    with pytest.raises(ParameterError, match="unknown velocity"):
        ctrl.update(
            {
                "heading": 0.0,
                "yaw_rate": 0.0,
                "motor_angle": 0.0,
                "speed": 1.0,
                "reference": 0.0,
                "velocity": 2.0,
            }
        )


def test_gains_and_rates_are_checked_and_named():
    with pytest.raises(RangeError, match="kp"):
        StreamingController.from_gains(PAPER, kp=-1.0, sample_rate=RATE)
    with pytest.raises(RangeError, match="yaw_rate_gain"):
        StreamingController.from_gains(PAPER, kp=1.0, yaw_rate_gain=-0.1, sample_rate=RATE)
    with pytest.raises(RangeError, match="sample_rate"):
        StreamingController.from_gains(PAPER, kp=1.0, sample_rate=0.5)
    with pytest.raises(RangeError, match="speed"):
        _schedule_controller().gains_at(26.0)


def _vehicle(tmp_path: Path) -> Path:
    text = (ROOT / "examples" / "paper-vehicle.toml").read_text(encoding="utf-8")
    text = text.replace("voltage_limit = 20.0", "voltage_limit = 12.0")
    text = text.replace("steering_limit_deg = 35.0", "steering_limit_deg = 28.0")
    text = text.replace("gear_ratios = [156.0, 1.47, 15.5]", "gear_ratios = [100.0, 2.0, 10.0]")
    p = tmp_path / "vehicle.toml"
    p.write_text(text, encoding="utf-8")
    return p


def test_the_limits_and_the_gear_ratio_are_the_vehicle_files_as_simulated(tmp_path):
    setup = hc.load_setup(_vehicle(tmp_path))
    ka = inner_gain_critical(setup.actuator)
    ctrl = StreamingController.from_gains(setup, kp=0.9, yaw_rate_gain=0.2, sample_rate=500.0)
    loop = assemble(
        LoopParams.from_setup(setup, [8.0]),
        controller=CascadedP(kp=0.9, yaw_rate_gain=0.2, inner_gain=ka),
    )
    law = ctrl.law
    assert [c.name for c in law.channels] == list(loop.layout.channels)
    assert [c.limit for c in law.channels] == list(loop.limits[0])  # exactly, in cascade order
    assert law.channels[0].limit == math.radians(28.0) and law.channels[1].limit == 12.0
    assert law.position_scale == 2000.0
    big = ctrl.update(
        Measurements(heading=0.0, yaw_rate=0.0, motor_angle=0.0, speed=8.0, reference=2.0)
    )
    assert big.steering_command == math.radians(28.0) and big.motor_voltage == 12.0


def test_a_schedule_for_another_vehicle_and_a_replaced_inner_gain_are_warned_about(tmp_path):
    setup = hc.load_setup(_vehicle(tmp_path))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ctrl = StreamingController.from_schedule(SCHEDULE, setup, sample_rate=500.0, inner_gain=1.0)
    text = " | ".join(str(w.message) for w in caught)
    assert "designed for built-in paper vehicle" in text, text
    assert "replaces the schedule's Ka" in text, text
    assert ctrl.gains_at(10.0)["inner_gain"] == 1.0


def test_the_controller_and_its_records_are_exported_from_headingctl():
    assert hc.Controller is StreamingController
    assert hc.Measurements is Measurements and hc.ControllerStatus is ControllerStatus
    # the protocol every controller of the loop follows keeps its name in control.law
    from headingctl.control.law import Controller as Protocol

    assert Protocol is not hc.Controller


# ------------------------------------------------------- the held input and the loop with it


def test_the_held_input_is_a_registered_controller_that_holds_the_commanded_voltage():
    assert CONTROLLERS["held-input"] is HeldInput
    sc = Scenario(setup=PAPER, speed=5.0, controller=HeldInput(), sample_rate=100.0, duration=1.0)
    state = start(sc)
    assert state.loop.layout.channels == ("motor_voltage",)
    for v in (3.25, -25.0, 7.0):
        state, piece = advance(state, reference=v, duration=0.01)
        held = piece.Q[:-1, 0]  # the last point is the next sample's
        assert np.all(held == float(np.clip(v, -20.0, 20.0)))  # the drive's limit holds
    with pytest.raises(ParameterError, match="power of two"):
        HeldInput(scale=3.0)


def _scenario(ctrl: StreamingController, speed: float, **kw) -> Scenario:
    g = ctrl.gains_at(speed)
    return Scenario(
        setup=ctrl.setup,
        speed=speed,
        sample_rate=ctrl.sample_rate,
        controller=CascadedP(
            kp=g["kp"], yaw_rate_gain=g["yaw_rate_gain"], inner_gain=g["inner_gain"]
        ),
        **kw,
    )


@pytest.mark.parametrize("speed", [2.0, 9.3, 25.0])
def test_the_streaming_controller_in_the_loop_equals_simulate(speed):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # 100 Hz is below 20 x the inner loop's bandwidth
        ctrl = _schedule_controller(rate=100.0 if speed == 9.3 else RATE)
        sc = _scenario(ctrl, speed)
    run = run_in_loop(ctrl.update, sc)
    ref = simulate(sc)
    np.testing.assert_array_equal(run.time, ref.time)
    assert np.max(np.abs(run.heading - ref.heading)) <= 1e-9
    assert np.max(np.abs(run.motor_voltage - ref.motor_voltage)) <= 1e-6
    assert ref.voltage_limited.any() and not ref.voltage_limited.all()
    assert np.all(run.statuses == 0)


def test_a_controller_one_sample_late_is_not_the_simulated_one():
    # the comparison above can fail: the same controller with one sample of delay
    ctrl = StreamingController.from_gains(PAPER, kp=0.8, sample_rate=RATE)
    sc = _scenario(ctrl, 6.0, duration=3.0)
    pending = [hc.Command(motor_voltage=0.0, steering_command=0.0, status=ControllerStatus.OK)]

    def late(m):
        pending.append(ctrl.update(m))
        return pending.pop(0)

    run = run_in_loop(late, sc)
    assert np.max(np.abs(run.heading - simulate(sc).heading)) > 1e-4


def _section_python(title: str) -> str:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme.split(f"## {title}", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert blocks, f"the README's {title!r} section has no Python example"
    return "\n".join(blocks)


def test_the_readmes_streaming_example_runs(capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the example runs the paper's 100 Hz
        exec(compile(_section_python("The controller on the vehicle"), "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert "OK" in out and "SPEED_OUT_OF_RANGE" in out and "NONFINITE_INPUT" in out

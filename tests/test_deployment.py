"""Simulation as deployed: a computation delay, quantised and noisy measurements.

Oracles: ``simulate`` itself (an ideal deployment is the ideal sampled controller), a
sampled-data loop stepped here by hand from the loop's matrices (one sample of delay),
the quantiser's definition (within q/2, on the grid) and the noise's (seeded, its
standard deviation).
"""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest
from scipy.linalg import expm

import headingctl as hc
from headingctl.cli import main
from headingctl.control import CascadedP, inner_gain_critical
from headingctl.control.controllers.held import HeldInput
from headingctl.control.deployment import Deployment
from headingctl.control.loop import assemble
from headingctl.control.streaming import Measurements, StreamingController
from headingctl.errors import ParameterError
from headingctl.export.inloop import run_in_loop
from headingctl.params import LoopParams
from headingctl.ranges import RangeError
from headingctl.sim import Scenario, simulate
from headingctl.sim.deployed import sample_by_sample, simulate_deployed

from .test_io_contract import one_error_line

PAPER = hc.paper_setup()
KA = inner_gain_critical(PAPER.actuator)
RATE = 250.0  # above 20 x the inner loop's bandwidth: no sampling warning
ENCODER_12_BIT = 2.0 * math.pi / 4096  # rad at the motor shaft
SIGNALS = (
    "time", "reference", "heading", "yaw_rate", "lateral_velocity", "steering_command",
    "steering_angle", "steering_rate", "lateral_acceleration", "motor_voltage",
    "motor_current", "motor_angle", "steering_limited", "voltage_limited",
)  # fmt: skip


def _scenario(speed=10.0, kp=1.2, kr=0.3, rate=RATE, **kw) -> Scenario:
    return Scenario(
        setup=PAPER,
        speed=speed,
        sample_rate=rate,
        controller=CascadedP(kp=kp, yaw_rate_gain=kr, inner_gain=KA),
        **kw,
    )


def _controller(sc: Scenario) -> StreamingController:
    c = sc.controller
    return StreamingController.from_gains(
        PAPER, kp=c.kp, yaw_rate_gain=c.yaw_rate_gain, inner_gain=c.inner_gain,
        sample_rate=sc.sample_rate,
    )  # fmt: skip


# ----------------------------------------------------------------- the ideal deployment


def test_an_ideal_deployment_is_plain_simulate_exactly():
    sc = _scenario()
    ref = simulate(sc)
    for d in (None, Deployment(), Deployment(delay_samples=0, quantize_heading=0.0, seed=7)):
        run = simulate_deployed(sc, d)
        for name in SIGNALS:
            np.testing.assert_array_equal(getattr(run, name), getattr(ref, name), err_msg=name)


def test_the_sample_by_sample_path_with_no_effect_on_is_simulate_to_rounding():
    # the path the effects take, forced with none of them on: every signal as simulate's
    # (the controllers differ by the rounding of their sums, amplified at the voltage by
    # K_a N, about 5800 V/rad; test_streaming's bound)
    sc = _scenario(speed=6.0)
    ref = simulate(sc)
    run = sample_by_sample(sc, Deployment())
    assert np.max(np.abs(run.heading - ref.heading)) <= 1e-9
    assert np.max(np.abs(run.motor_angle - ref.motor_angle)) <= 1e-6
    assert np.max(np.abs(run.motor_voltage - ref.motor_voltage)) <= 1e-6
    np.testing.assert_array_equal(run.reference, ref.reference)
    np.testing.assert_array_equal(run.voltage_limited, ref.voltage_limited)
    assert ref.voltage_limited.any() and not ref.voltage_limited.all()
    assert hc.step_metrics(run).as_dict() == pytest.approx(hc.step_metrics(ref).as_dict())


def test_the_command_with_every_effect_at_zero_is_plain_simulate_exactly(tmp_path, capsys):
    base = ["simulate", "--speed", "8", "--kp", "1.1", "--sample-rate", "250", "--json"]
    assert main([*base, "--csv", str(tmp_path / "plain.csv")]) == 0
    plain = json.loads(capsys.readouterr().out)
    zero = ["--delay-samples", "0", "--quantize-motor-angle", "0", "--quantize-heading", "0",
            "--noise-heading", "0", "--noise-yaw-rate", "0", "--seed", "5"]  # fmt: skip
    assert main([*base, *zero, "--csv", str(tmp_path / "zero.csv")]) == 0
    deployed = json.loads(capsys.readouterr().out)
    assert deployed["inputs"].pop("deployment") == {
        "delay_samples": 0, "quantize_motor_angle": 0.0, "quantize_heading": 0.0,
        "noise_heading": 0.0, "noise_yaw_rate": 0.0, "seed": 5,
    }  # fmt: skip
    assert plain["inputs"].pop("deployment") is None
    assert deployed == plain
    assert (tmp_path / "zero.csv").read_bytes() == (tmp_path / "plain.csv").read_bytes()


# ------------------------------------------------------------------------------- delay


def _by_hand_one_sample_late(sc: Scenario, samples: int) -> np.ndarray:
    """The heading at each sample of the loop with the command one sample late, stepped
    here from the loop's own matrices: z_{k+1} = Φ z_k + Γ u_{k-1}, u_{-1} = 0 V."""
    loop = assemble(LoopParams.from_setup(PAPER, sc.speed), controller=HeldInput(),
                    plant=sc.plant, actuator=sc.actuator)  # fmt: skip
    A, B = loop.A[0], loop.Bq[0]
    n, T = A.shape[0], 1.0 / sc.sample_rate
    big = np.zeros((n + 1, n + 1))
    big[:n, :n], big[:n, n:] = A, B
    E = expm(big * T)
    Phi, Gam = E[:n, :n], E[:n, n]
    row = {k: loop.signals[k].c[0] for k in ("heading", "yaw_rate", "motor_angle")}
    c = sc.controller
    lim_d, lim_v = PAPER.actuator.steering_limit, PAPER.actuator.voltage_limit
    N = PAPER.actuator.gear_ratio
    z = np.zeros(n)
    z[loop.layout.index("one")] = 1.0
    target = sc.reference.final_value
    heading, pending = [], 0.0
    for _ in range(samples + 1):
        heading.append(z @ row["heading"])
        dc = np.clip(c.kp * (target - z @ row["heading"]) - c.yaw_rate_gain * (z @ row["yaw_rate"]),
                     -lim_d, lim_d)  # fmt: skip
        v = np.clip(c.inner_gain * (N * dc - z @ row["motor_angle"]), -lim_v, lim_v)
        z = Phi @ z + Gam * pending  # the previous sample's command acts now
        pending = v
    return np.array(heading)


def test_one_sample_of_delay_equals_the_loop_stepped_by_hand():
    # one output step per sample, so that the run's grid points are the samples
    sc = _scenario(speed=6.0, step=1.0 / RATE, duration=1.2)
    run = simulate_deployed(sc, Deployment(delay_samples=1))
    samples = round(sc.duration * RATE)
    by_hand = _by_hand_one_sample_late(sc, samples)
    assert run.heading.shape == by_hand.shape
    np.testing.assert_allclose(run.heading, by_hand, rtol=0, atol=1e-9)
    # the delay is visible: the ideal loop is another run
    assert np.max(np.abs(simulate(sc).heading - by_hand)) > 1e-4
    # and the command that acts is the one computed a sample before
    assert run.motor_voltage[0] == 0.0 and run.motor_voltage[1] == PAPER.actuator.voltage_limit


def test_a_delay_of_n_samples_shifts_the_commands_by_n():
    sc = _scenario(duration=1.0)
    ctrl = _controller(sc)
    run = run_in_loop(ctrl.update, sc, Deployment(delay_samples=3))
    nsub = sc.grid()[2]
    acting = run.motor_voltage[::nsub]  # at the sample instants
    computed = np.array([c.motor_voltage for c in run.commands])
    np.testing.assert_array_equal(acting[:3], 0.0)
    np.testing.assert_array_equal(acting[3:], computed[: len(acting) - 3])


# ------------------------------------------------------------------------ quantisation


def _true_at_samples(run, sc: Scenario, name: str) -> np.ndarray:
    nsub = sc.grid()[2]
    return getattr(run, name)[::nsub][: len(run.measurements)]


@pytest.mark.parametrize(
    ("field", "signal", "q"),
    [("quantize_motor_angle", "motor_angle", ENCODER_12_BIT * 64),
     ("quantize_heading", "heading", math.radians(0.5))],
)  # fmt: skip
def test_a_quantised_measurement_is_on_its_grid_and_within_half_a_step(field, signal, q):
    sc = _scenario(duration=2.0)
    run = run_in_loop(_controller(sc).update, sc, Deployment(**{field: q}))
    measured = np.array([getattr(m, signal) for m in run.measurements])
    true = _true_at_samples(run, sc, signal)
    err = np.abs(measured - true)
    # q round(x / q): the rounding to the grid, then one rounding of the product
    assert np.all(err <= q / 2 + 2 * np.finfo(float).eps * np.abs(true))
    np.testing.assert_allclose(measured / q, np.round(measured / q), rtol=0, atol=1e-9)
    assert np.max(err) > q / 4  # the measurement was quantised, not passed through
    # the other measurements are the true ones
    other = "heading" if signal == "motor_angle" else "motor_angle"
    np.testing.assert_array_equal(
        [getattr(m, other) for m in run.measurements], _true_at_samples(run, sc, other)
    )


def test_a_12_bit_encoder_moves_the_response_by_little_but_not_nothing():
    sc = _scenario(duration=3.0)
    ref = simulate(sc)
    run = simulate_deployed(sc, Deployment(quantize_motor_angle=ENCODER_12_BIT))
    diff = np.max(np.abs(run.heading - ref.heading))
    # half a count at the motor is q / (2 N) at the wheel: 2e-7 rad
    assert 0.0 < diff < 1e-3


# ------------------------------------------------------------------------------- noise


def test_noise_is_deterministic_per_seed_and_has_its_standard_deviation():
    sc = _scenario(duration=4.0)
    d = Deployment(noise_heading=2e-3, noise_yaw_rate=5e-3, seed=3)

    def errors(dep):
        run = run_in_loop(_controller(sc).update, sc, dep)
        out = {}
        for s in ("heading", "yaw_rate"):
            out[s] = np.array([getattr(m, s) for m in run.measurements]) - _true_at_samples(
                run, sc, s
            )
        return run, out

    run1, e1 = errors(d)
    run2, e2 = errors(d)
    np.testing.assert_array_equal(run1.heading, run2.heading)
    np.testing.assert_array_equal(e1["heading"], e2["heading"])
    _, e3 = errors(Deployment(noise_heading=2e-3, noise_yaw_rate=5e-3, seed=4))
    assert np.max(np.abs(e3["heading"] - e1["heading"])) > 1e-4
    n = e1["heading"].size  # 1001 samples
    for s, sigma in (("heading", 2e-3), ("yaw_rate", 5e-3)):
        # the sample standard deviation of n normal draws is within 5 of its own
        # standard deviations, sigma / sqrt(2 n), and the mean within 5 sigma / sqrt(n)
        assert abs(np.std(e1[s]) - sigma) <= 5 * sigma / math.sqrt(2 * n), s
        assert abs(np.mean(e1[s])) <= 5 * sigma / math.sqrt(n), s
    # each sensor's sequence is its own: the heading's is the same without gyro noise
    _, e4 = errors(Deployment(noise_heading=2e-3, seed=3))
    np.testing.assert_allclose(e4["heading"], e1["heading"], rtol=0, atol=1e-15)
    # the command is deterministic too
    a = simulate_deployed(sc, d)
    b = simulate_deployed(sc, d)
    np.testing.assert_array_equal(a.motor_voltage, b.motor_voltage)


# -------------------------------------------------------------------- refusing clearly


def test_the_record_names_the_field_its_value_and_range():
    with pytest.raises(RangeError, match=r"delay_samples = 1.5: must be a whole number"):
        Deployment(delay_samples=1.5)
    with pytest.raises(RangeError, match=r"noise_yaw_rate = -0.1: must be .* \[0, 1\] rad/s"):
        Deployment(noise_yaw_rate=-0.1)
    with pytest.raises(RangeError, match=r"quantize_motor_angle = nan"):
        Deployment(quantize_motor_angle=math.nan)
    d = Deployment(delay_samples=2, noise_heading=1e-3, seed=9)
    with pytest.raises(AttributeError):
        d.delay_samples = 3  # frozen
    assert str(d) == "Deployment(2 samples of delay; heading noise 0.001 rad rms; seed 9)"


def test_a_deployment_needs_a_digital_controller_and_the_motor():
    with pytest.raises(ParameterError, match="sample_rate"):
        simulate_deployed(_scenario(rate=None), Deployment(delay_samples=1))
    with pytest.raises(ParameterError, match="actuator"):
        simulate_deployed(_scenario(actuator="ideal"), Deployment(delay_samples=1))


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--delay-samples", "1"],
         "--delay-samples applies only with --sample-rate: a computation delay"),
        (["--noise-yaw-rate", "0.01"], "--noise-yaw-rate applies only with --sample-rate"),
        (["--sample-rate", "100", "--seed", "2"],
         "--seed applies only with --noise-heading or --noise-yaw-rate"),
        (["--sample-rate", "100", "--actuator", "ideal", "--quantize-heading", "0.01"],
         "--quantize-heading applies only with --actuator motor"),
        (["--sample-rate", "100", "--compare", "--delay-samples", "1"],
         "--compare and --delay-samples cannot be used together"),
        (["--sample-rate", "100", "--delay-samples", "-1"],
         "--delay-samples = -1: must be a whole number in [0, 10000] samples"),
        (["--sample-rate", "100", "--quantize-heading", "1"],
         "--quantize-heading = 1.0: must be a finite number in [0, 0.174533] rad"),
    ],
)  # fmt: skip
def test_simulate_refuses_what_the_deployment_cannot_mean(extra, message, capsys):
    assert main(["simulate", "--speed", "10", "--kp", "1", *extra]) == 2
    assert message in one_error_line(capsys)


def test_the_text_output_says_what_is_deployed(capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main(["simulate", "--speed", "10", "--kp", "1", "--sample-rate", "250",
                     "--duration", "1", "--delay-samples", "1", "--quantize-motor-angle",
                     str(ENCODER_12_BIT)])  # fmt: skip
    assert code == 0
    out = capsys.readouterr().out
    assert "deployed: 1 sample of delay; motor angle quantised to 0.001534 rad" in out


def test_measurements_keep_speed_and_reference():
    ch = Deployment(quantize_heading=0.1, noise_yaw_rate=0.2, seed=1).channel()
    m = Measurements(heading=0.26, yaw_rate=0.0, motor_angle=1.0, speed=7.0, reference=0.3)
    out = ch.measure(m)
    assert (out.speed, out.reference, out.motor_angle) == (7.0, 0.3, 1.0)
    assert out.heading == pytest.approx(0.3) and out.yaw_rate != 0.0

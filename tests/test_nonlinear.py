"""The nonlinear single-track plant in the single-scenario engine: against a tight Radau
solution, the linear limit, the stepping API, speed profiles and low speed."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from headingctl.control import CascadedP, inner_gain_critical
from headingctl.errors import CriticalSpeedWarning, ParameterError
from headingctl.models.plants import PLANTS, DynamicBicycle, NonlinearSingleTrack
from headingctl.models.single_track import SingleTrackParams, derivatives
from headingctl.models.tires import Fiala, Linear, MagicFormula
from headingctl.paper import paper_setup
from headingctl.params import LoopParams
from headingctl.sim import Reference, Scenario, simulate
from headingctl.sim.profile import SpeedProfile
from headingctl.sim.stepping import advance, start
from headingctl.units import DEG, GRAVITY

PAPER = paper_setup()
KA = inner_gain_critical(PAPER.actuator)
TARGET = 20.0 * DEG


def _setup(*, model=None, friction=None, cg_height=None):
    s = PAPER
    tires = s.tires
    if model is not None:
        tires = dataclasses.replace(tires, model=model)
    if friction is not None:
        tires = dataclasses.replace(tires, friction=friction)
    vehicle = (
        s.vehicle if cg_height is None else dataclasses.replace(s.vehicle, cg_height=cg_height)
    )
    return dataclasses.replace(s, tires=tires, vehicle=vehicle)


def _scenario(setup=PAPER, **kw):
    kp = kw.pop("kp", 0.705)
    kr = kw.pop("kr", 0.170)
    kw.setdefault("speed", 20.0)
    kw.setdefault("plant", "nonlinear")
    return Scenario(setup=setup, controller=CascadedP(kp=kp, inner_gain=KA, yaw_rate_gain=kr), **kw)


# -- the plant --------------------------------------------------------------------------


def test_the_plant_is_registered_and_configured_by_the_setup():
    plant = PLANTS["nonlinear"]
    assert isinstance(plant, NonlinearSingleTrack) and plant.tire == Fiala()
    assert plant.states == DynamicBicycle().states
    mf = MagicFormula(shape=1.5)
    assert plant.for_setup(_setup(model=mf)).tire == mf
    assert getattr(PLANTS["dynamic"], "derivatives", None) is None


@pytest.mark.parametrize("speed", [1.0, 4.0, 20.0])
def test_above_the_floor_the_linearisation_is_the_dynamic_bicycle(speed):
    p = LoopParams.from_setup(PAPER, [speed])
    a, b = NonlinearSingleTrack().linear(p), DynamicBicycle().linear(p)
    np.testing.assert_array_equal(a.A, b.A)
    np.testing.assert_array_equal(a.B, b.B)
    for name, sig in b.outputs.items():
        np.testing.assert_array_equal(a.outputs[name].C, sig.C)
        np.testing.assert_array_equal(a.outputs[name].D, sig.D)


@pytest.mark.parametrize("speed", [0.1, 0.5, 4.0, 20.0])
def test_the_linearisation_is_the_jacobian_of_the_derivatives(speed):
    # central differences of a smooth function: error ~ eps^2 f''' ~ 1e-10 relative.
    # Linear tires: Fiala's brush curve has a |tan α| tan α term, not twice differentiable
    # at 0, whose central difference is off by C eps / (3 μ F_z); every model's slope at
    # zero is C_α (tests/test_tires.py), which is what the linearisation uses.
    plant = NonlinearSingleTrack(tire=Linear())
    p = LoopParams.from_setup(PAPER, [speed])
    lin = plant.linear(p)
    eps = 1e-7
    x0, d0 = np.zeros((1, 3)), np.zeros(1)
    jac = np.empty((3, 4))
    for k in range(4):
        x1, x2, d1, d2 = x0.copy(), x0.copy(), d0.copy(), d0.copy()
        if k < 3:
            x1[0, k] += eps
            x2[0, k] -= eps
        else:
            d1 += eps
            d2 -= eps
        jac[:, k] = (plant.derivatives(x1, d1, p) - plant.derivatives(x2, d2, p))[0] / (2 * eps)
    scale = np.abs(lin.A[0]).max()
    np.testing.assert_allclose(jac[:, :3], lin.A[0], rtol=0, atol=1e-6 * scale)
    np.testing.assert_allclose(jac[:, 3], lin.B[0], rtol=1e-6)


def test_derivatives_are_the_single_track_models(paper):
    rng = np.random.default_rng(3)
    plant = NonlinearSingleTrack(tire=MagicFormula())
    speeds = rng.uniform(0.2, 30.0, 50)
    p = LoopParams.from_setup(_setup(cg_height=0.5), speeds)
    x = rng.normal(0.0, [1.0, 0.5, 1.0], (50, 3))
    delta, ax = rng.normal(0.0, 0.2, 50), rng.normal(0.0, 3.0, 50)
    got = plant.derivatives(x, delta, p, acceleration=ax)
    for k in range(0, 50, 7):
        sp = plant.single_track(p, k)
        want = derivatives([x[k, 0], x[k, 1], x[k, 2], 0.0, 0.0, speeds[k]], [delta[k], ax[k]], sp)
        np.testing.assert_allclose(got[k], want[:3], rtol=1e-13, atol=1e-12)


# -- against a tight Radau solution of the same closed loop ----------------------------------


def _radau(setup, speed, kp, kr, actuator, duration, t_eval, sample_rate=None):
    """The closed loop written out (saturations as clips), integrated by scipy's Radau."""
    b, a = setup.bicycle, setup.actuator
    sp = SingleTrackParams.from_bicycle(b, friction=setup.tires.friction, tire=setup.tires.model)
    N = a.gear_ratio
    motor = actuator == "motor"

    def command(x):
        return float(np.clip(kp * (TARGET - x[2]) - kr * x[1], -a.steering_limit, a.steering_limit))

    def drive(x):  # the voltage, or the steering angle of the ideal actuator
        dc = command(x)
        return (
            float(np.clip(KA * (N * dc - x[5]), -a.voltage_limit, a.voltage_limit)) if motor else dc
        )

    def f(t, x, held=None):
        vy, r, th = x[:3]
        u = drive(x) if held is None else held
        d = x[5] / N if motor else u
        dx = derivatives([vy, r, th, 0.0, 0.0, speed], [d, 0.0], sp)
        out = [dx[0], dx[1], r]
        if motor:
            i, w = x[3], x[4]
            out += [
                (u - a.resistance * i - a.back_emf_constant * w) / a.inductance,
                (a.torque_constant * i - a.viscous_friction * w) / a.rotor_inertia,
                w,
            ]
        return [*out, dx[3], dx[4]]

    nx = 8 if motor else 5
    kw = {"method": "Radau", "rtol": 1e-10, "atol": 1e-12}
    if sample_rate is None:
        sol = solve_ivp(f, (0.0, duration), np.zeros(nx), t_eval=t_eval, **kw)
        assert sol.success
        return sol.y
    ts = 1.0 / sample_rate
    x = np.zeros(nx)
    out = np.empty((nx, t_eval.size))
    k = 0
    nsamples = round(duration / ts)
    for s in range(nsamples):
        t0, t1 = s * ts, (s + 1) * ts
        held = drive(x)
        sel = (t_eval >= t0 - 1e-12) & (t_eval < t1 - 1e-12)
        sol = solve_ivp(
            lambda t, y, u=held: f(t, y, u), (t0, t1), x, t_eval=np.append(t_eval[sel], t1), **kw
        )
        assert sol.success
        out[:, k : k + sel.sum()] = sol.y[:, :-1]
        k += sel.sum()
        x = sol.y[:, -1]
    out[:, k:] = x[:, None]
    return out


@pytest.mark.parametrize(
    ("speed", "kp", "kr", "actuator", "rate", "duration"),
    [
        (20.0, 0.705, 0.170, "motor", None, 2.5),  # today's 20 m/s design: both axles saturate
        (10.0, 1.0, 0.1, "ideal", None, 2.5),  # the wheel steps: the front axle saturates
        (10.0, 1.0, 0.1, "motor", 50.0, 1.5),  # a digital controller (zero-order hold)
    ],
)
def test_the_engine_matches_a_tight_radau_solution(speed, kp, kr, actuator, rate, duration):
    # Radau at rtol 1e-10, atol 1e-12 is good to about 1e-10 rad here; the engine promises
    # 1e-6 rad in heading (and is about 1e-9 rad off in practice).
    r = simulate(
        _scenario(speed=speed, kp=kp, kr=kr, actuator=actuator, sample_rate=rate, duration=duration)
    )
    y = _radau(PAPER, speed, kp, kr, actuator, duration, r.time, rate)
    assert np.max(np.abs(r.heading - y[2])) < 1e-6
    assert np.max(np.abs(r.yaw_rate - y[1])) < 1e-6
    assert np.max(np.abs(r.x_position - y[-2])) < 1e-6 * speed * duration
    assert np.max(np.abs(r.y_position - y[-1])) < 1e-6 * speed * duration
    # it is a run at the grip limit: the nonlinearity is what it tests
    assert max(r.friction_use_front_axle.max(), r.friction_use_rear_axle.max()) > 0.7


# -- the linear limit ---------------------------------------------------------------------


def _pair(target_deg, speed=10.0):
    setup = _setup(model=Linear(), friction=2.0)
    ref = Reference.step(target_deg * DEG)
    kw = {
        "speed": speed,
        "kp": 0.6,
        "kr": 0.05,
        "actuator": "ideal",
        "reference": ref,
        "duration": 3.0,
        "step": 2e-3,
    }
    return (
        simulate(_scenario(setup, plant="nonlinear", **kw)),
        simulate(_scenario(setup, plant="dynamic", **kw)),
    )


def test_with_linear_tires_and_a_small_step_the_plant_is_the_dynamic_bicycle():
    # With linear tires the plant differs from the linear bicycle only by atan z − z
    # (= −z³/3) in the slip angles and cos δ − 1 (= −δ²/2) in the front force
    # (models/single_track.py): relatively O(angle²). So the heading difference, over the
    # step, is at most about δ_max² (twice the δ²/2 term, which dominates: the slip angles
    # are smaller than δ), and it grows with the cube of the step (the response is linear
    # in the step, the relative difference quadratic): doubling the step multiplies the
    # difference by 8.
    nl1, lin1 = _pair(1.0)
    nl2, lin2 = _pair(2.0)
    assert not (nl1.steering_limited.any() or nl2.steering_limited.any())
    d1 = np.max(np.abs(nl1.heading - lin1.heading))
    d2 = np.max(np.abs(nl2.heading - lin2.heading))
    delta_max = np.max(np.abs(nl1.steering_angle))
    assert 0.0 < d1 <= delta_max**2 * 1.0 * DEG
    assert 7.0 < d2 / d1 < 9.0
    # and the linear plant's own lateral acceleration is the same to that order
    assert np.max(np.abs(nl1.lateral_acceleration - lin1.lateral_acceleration)) <= (
        delta_max**2 * np.max(np.abs(lin1.lateral_acceleration))
    )


# -- the stepping API and positions --------------------------------------------------------


@pytest.mark.parametrize(("actuator", "rate"), [("motor", None), ("ideal", 50.0)])
def test_pieces_of_whole_steps_are_the_whole_nonlinear_run_bit_for_bit(actuator, rate):
    sc = _scenario(
        speed=12.0,
        actuator=actuator,
        sample_rate=rate,
        duration=1.0,
        reference=Reference.ramp(0.35, 0.4),
    )
    whole = simulate(sc)
    state = start(sc)
    h = state.step
    heading, xs, ys = [], [], []
    for n in (1, 7, 250, 3, 739):
        state, piece = advance(state, reference=sc.reference, duration=n * h)
        first = 0 if not heading else 1
        heading.append(piece.heading[first:])
        xs.append(piece.x_position[first:])
        ys.append(piece.y_position[first:])
    assert state.steps == 1000
    assert np.array_equal(np.concatenate(heading), whole.heading)
    assert np.array_equal(np.concatenate(xs), whole.x_position)
    assert np.array_equal(np.concatenate(ys), whole.y_position)
    assert state.x_position == whole.x_position[-1] and state.y_position == whole.y_position[-1]


@pytest.mark.parametrize(
    ("plant", "actuator", "rate"),
    [
        ("dynamic", "motor", None),
        ("dynamic", "ideal", None),
        ("kinematic", "motor", None),
        ("kinematic", "ideal", 50.0),
    ],
)
def test_positions_of_the_linear_plants_are_fourth_order_and_join(plant, actuator, rate):
    # The corrected trapezoidal rule is of fourth order: halving the step divides its error
    # by about 16. Against a fine reference (0.125 ms, error ~4^-4 of the 0.5 ms run's),
    # the 1 ms and 0.5 ms runs' errors must fall by 8 at least (the motor's kinks, where a
    # limit switches between grid points, cost some order locally).
    kw = {
        "speed": 8.0,
        "plant": plant,
        "actuator": actuator,
        "duration": 2.0,
        "sample_rate": rate,
        "kp": 1.0,
        "kr": 0.1 if plant == "dynamic" else 0.0,
    }
    runs = [simulate(_scenario(step=h, **kw)) for h in (2e-3, 1e-3, 2.5e-4)]
    fine = runs[2]
    errs = [
        max(
            np.max(np.abs(r.x_position - fine.x_position[::s])),
            np.max(np.abs(r.y_position - fine.y_position[::s])),
        )
        for r, s in zip(runs[:2], (8, 4), strict=True)
    ]
    # (or both at rounding: a digital kinematic run turns at a constant rate between samples,
    # which the rule integrates to rounding)
    assert errs[1] < max(errs[0] / 8.0, 1e-12)
    assert errs[1] < 1e-6
    # heading along X at the start: the position advances along X at the speed
    r = runs[1]
    assert r.x_position[0] == 0.0 and r.y_position[0] == 0.0
    assert r.x_position[1] == pytest.approx(8.0 * 1e-3, rel=1e-3)
    # and pieces join bit for bit
    sc = _scenario(step=1e-3, **kw)
    state = start(sc)
    xs = []
    for n in (3, 997, 1000):
        state, piece = advance(state, reference=sc.reference, duration=n * 1e-3)
        xs.append(piece.x_position[0 if not xs else 1 :])
    assert np.array_equal(np.concatenate(xs), r.x_position)


# -- speed profiles, load transfer, low speed ----------------------------------------------


def test_a_linear_plant_refuses_a_speed_profile_naming_the_field():
    prof = SpeedProfile.constant_acceleration(1.0)
    with pytest.raises(ParameterError) as info:
        _scenario(plant="dynamic", speed_profile=prof)
    assert info.value.field == "acceleration" and "nonlinear" in str(info.value)
    table = SpeedProfile.table([0.0, 1.0], [20.0, 10.0], field="speed_csv")
    with pytest.raises(ParameterError) as info:
        _scenario(plant="kinematic", speed_profile=table)
    assert info.value.field == "speed_csv"
    # a table must start at the run's speed; an acceleration must keep the speed in range
    with pytest.raises(ParameterError, match="speed at 0 s"):
        _scenario(speed=12.0, speed_profile=table)
    with pytest.raises(ParameterError, match="top speed"):
        _scenario(speed=90.0, speed_profile=SpeedProfile.constant_acceleration(5.0))


def test_braking_follows_the_profile_and_moves_load_to_the_front():
    h = 0.5
    setup = _setup(cg_height=h)
    a = -4.0
    r = simulate(
        _scenario(
            setup,
            speed=10.0,
            kp=0.8,
            kr=0.1,
            duration=1.0,
            speed_profile=SpeedProfile.constant_acceleration(a),
        )
    )
    np.testing.assert_allclose(r.longitudinal_speed, 10.0 + a * r.time, rtol=0, atol=1e-12)
    b = PAPER.bicycle
    m, l = b.mass, b.lf + b.lr
    np.testing.assert_allclose(
        r.normal_load_front_axle, m * (GRAVITY * b.lr - a * h) / l, rtol=1e-12
    )
    np.testing.assert_allclose(
        r.normal_load_rear_axle, m * (GRAVITY * b.lf + a * h) / l, rtol=1e-12
    )
    # the distance run is the integral of the speed (the heading bends the path a little)
    assert r.x_position[-1] <= 10.0 * 1.0 + a / 2 + 1e-9
    assert math.hypot(r.x_position[-1], r.y_position[-1]) == pytest.approx(8.0, rel=1e-2)


def test_a_speed_table_is_followed_between_its_rows():
    prof = SpeedProfile.table([0.0, 0.5, 1.0], [10.0, 14.0, 14.0])
    r = simulate(_scenario(speed=10.0, kp=0.8, kr=0.1, duration=1.2, speed_profile=prof))
    np.testing.assert_allclose(
        r.longitudinal_speed, np.interp(r.time, prof.times, prof.speeds), rtol=0, atol=1e-12
    )


@pytest.mark.parametrize("actuator", ["motor", "ideal"])
def test_braking_to_a_standstill_divides_by_no_vanishing_speed(actuator):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a division by zero or an overflow would warn
        with np.errstate(all="raise"):
            r = simulate(
                _scenario(
                    speed=2.0,
                    kp=0.8,
                    kr=0.1,
                    actuator=actuator,
                    duration=2.0,
                    speed_profile=SpeedProfile.constant_acceleration(-2.0),
                )
            )
    assert np.all(np.isfinite(r.heading)) and np.all(np.isfinite(r.lateral_velocity))
    stopped = r.time >= 1.0
    assert np.all(r.longitudinal_speed[stopped] == 0.0)
    # at rest the vehicle neither turns nor moves: the heading holds once it has stopped
    late = r.time >= 1.2
    assert np.ptp(r.heading[late]) < 1e-3 * np.ptp(r.heading)
    assert np.ptp(r.x_position[late]) < 1e-6


def test_a_slow_run_is_finite_and_turns_at_the_kinematic_rate():
    # at 0.3 m/s, under v0, the plant follows the kinematic single track (models notes)
    r = simulate(_scenario(speed=0.3, kp=0.8, kr=0.0, actuator="ideal", duration=3.0))
    k = simulate(
        _scenario(speed=0.3, kp=0.8, kr=0.0, actuator="ideal", duration=3.0, plant="kinematic")
    )
    assert np.all(np.isfinite(r.heading))
    assert np.max(np.abs(r.heading - k.heading)) < 0.05 * TARGET


@pytest.mark.parametrize("tire", [Linear(), Fiala(), MagicFormula(shape=1.6, curvature=-0.5)])
def test_the_compiled_body_is_the_single_track_model(tire):
    # the engine's compiled transcription of single_track_rhs (see sim/nonlinear.py): equal
    # to rounding (libm and LLVM may round the transcendental functions differently)
    from headingctl.models.single_track import single_track_rhs
    from headingctl.sim.nonlinear import _body, _tire_code

    plant = NonlinearSingleTrack(tire=tire)
    p = LoopParams.from_setup(_setup(cg_height=0.45), [10.0])
    args = plant.kernel_arguments(p, 0)
    par = np.array(args[:11])
    rng = np.random.default_rng(5)
    for _ in range(50):
        vy, r, psi, vx = (
            rng.uniform(-3, 3),
            rng.uniform(-1, 1),
            rng.uniform(-3, 3),
            rng.uniform(-1, 30),
        )
        delta, ax = rng.uniform(-0.6, 0.6), rng.uniform(-5, 5)
        got = _body(vy, r, psi, vx, delta, ax, par, _tire_code(tire))
        ref = single_track_rhs(vy, r, psi, vx, delta, ax, *args)
        # the derivatives, then a_y, the axle forces and loads (the batch engine's metrics)
        want = [ref[i] for i in (0, 1, 3, 4, 6, 9, 10, 11, 12)]
        np.testing.assert_allclose(got, want, rtol=1e-13, atol=1e-9)


# -- the grip limit holds on every run -------------------------------------------------------


@settings(max_examples=30, deadline=None)
@given(
    speed=st.floats(1.0, 30.0),
    mu=st.floats(0.3, 1.2),
    log_kp=st.floats(-2.0, math.log10(200.0)),
    lead=st.floats(0.0, 2.0),
    target_deg=st.floats(5.0, 90.0),
    actuator=st.sampled_from(["motor", "ideal"]),
    tire=st.sampled_from([Fiala(), MagicFormula()]),
)
def test_no_run_on_the_nonlinear_plant_exceeds_mu_g(
    speed, mu, log_kp, lead, target_deg, actuator, tire
):
    # Over the physical ranges of speed and μ, the design search's gain ranges (K_p from
    # 0.01 to 200, lead time K_r / K_p up to 2 s) and targets up to 90°: a saturating tire
    # carries at most μ F_z and F_zf + F_zr = m g, so |a_y| ≤ μ g at every instant; the
    # 1 % allows for transients (the model bounds it exactly, to rounding).
    kp = 10.0**log_kp
    setup = _setup(model=tire, friction=mu)
    with warnings.catch_warnings():
        # the paper's vehicle oversteers: above 27.8 m/s it is unstable in open loop
        warnings.simplefilter("ignore", CriticalSpeedWarning)
        r = simulate(
            _scenario(
                setup,
                speed=speed,
                kp=kp,
                kr=kp * lead,
                actuator=actuator,
                reference=Reference.step(target_deg * DEG),
                duration=3.0,
                step=2e-3,
            )
        )
    assert np.all(np.isfinite(r.lateral_acceleration))
    assert np.max(np.abs(r.lateral_acceleration)) <= 1.01 * mu * GRAVITY
    assert max(r.friction_use_front_axle.max(), r.friction_use_rear_axle.max()) <= 1.0 + 1e-9


@pytest.mark.parametrize(("actuator", "rate"), [("motor", None), ("ideal", None)])
def test_the_memory_estimate_bounds_a_nonlinear_run(actuator, rate):
    import tracemalloc

    from headingctl.sim.engine import memory_estimate

    sc = _scenario(speed=10.0, kp=1.0, kr=0.1, actuator=actuator, sample_rate=rate, duration=20.0)
    simulate(_scenario(speed=10.0, kp=1.0, kr=0.1, actuator=actuator, duration=0.1))  # warm
    tracemalloc.start()
    try:
        simulate(sc)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak <= memory_estimate(sc) <= 2.0 * peak

"""Closed-loop engine: closed forms, python-control and tight-tolerance oracles, invariants."""

from __future__ import annotations

import itertools
import math

import control
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.signal import cont2discrete

from headingctl.control import CascadedP, inner_gain_critical
from headingctl.errors import ParameterError
from headingctl.models import dynamic_matrices, heading_tf, motor_state_space
from headingctl.sim import Reference, Scenario, simulate
from headingctl.units import DEG

TARGET = 20.0 * DEG


def scenario(paper, **kw):
    kw.setdefault("speed", 4.0)
    kp = kw.pop("kp", 0.8)
    kr = kw.pop("kr", 0.0)
    ka = kw.pop("ka", inner_gain_critical(paper.actuator))
    return Scenario(setup=paper, controller=CascadedP(kp=kp, inner_gain=ka, yaw_rate_gain=kr), **kw)


@pytest.mark.parametrize(("speed", "kp"), [(4.0, 0.8), (10.0, 0.1), (20.0, 0.08), (2.0, 1.5)])
def test_kinematic_ideal_is_first_order_closed_form(paper, speed, kp):
    # θ̇ = (V/l) Kp (θ_ref − θ): θ = θ_ref (1 − exp(−t/τ)), τ = l/(Kp V). Unsaturated: Kp·20° < 35°.
    r = simulate(scenario(paper, speed=speed, kp=kp, plant="kinematic", actuator="ideal"))
    tau = paper.vehicle.wheelbase / (kp * speed)
    exact = TARGET * (1.0 - np.exp(-r.time / tau))
    np.testing.assert_allclose(r.heading, exact, rtol=0, atol=1e-9)
    assert r.switches == 0 and not r.steering_limited.any()


@pytest.mark.parametrize(("speed", "kp"), [(4.0, 0.8), (10.0, 0.1), (20.0, 0.08)])
def test_dynamic_ideal_matches_python_control_feedback_loop(paper, speed, kp):
    # Reference: python-control's response of feedback(Kp G_θ, 1) to the step (exact for LTI).
    r = simulate(scenario(paper, speed=speed, kp=kp, actuator="ideal"))
    g = heading_tf(paper.bicycle, speed).to_control()
    loop = control.feedback(kp * g, 1)
    ref = control.forced_response(loop, T=r.time, U=np.full_like(r.time, TARGET))
    np.testing.assert_allclose(r.heading, ref.outputs, rtol=0, atol=1e-6)
    # the ideal steering jumps to Kp × target at t = 0
    assert np.max(np.abs(r.steering_angle)) == pytest.approx(kp * TARGET, rel=1e-12)
    assert r.steering_jumps


def _reference_ode(paper, speed, kp, ka, kr=0.0):
    """The loop written out from the paper's equations, for scipy's implicit solver."""
    p, a = paper.bicycle, paper.actuator
    m, iz, lf, lr = p.mass, p.yaw_inertia, p.lf, p.lr
    cf, cr = p.cornering_stiffness_front_axle, p.cornering_stiffness_rear_axle
    N, V = a.gear_ratio, speed

    def f(t, x):
        vy, r, th, i, w, thm = x
        d = thm / N
        dc = np.clip(kp * (TARGET - th) - kr * r, -a.steering_limit, a.steering_limit)
        u = np.clip(ka * (N * dc - thm), -a.voltage_limit, a.voltage_limit)
        dvy = (-(cf + cr) / V * vy - (m * V + (cf * lf - cr * lr) / V) * r + cf * d) / m  # (12)
        dr = (
            -(cf * lf - cr * lr) / V * vy - (cf * lf**2 + cr * lr**2) / V * r + cf * lf * d
        ) / iz  # (13)
        di = (u - a.resistance * i - a.back_emf_constant * w) / a.inductance  # (18)
        dw = (a.torque_constant * i - a.viscous_friction * w) / a.rotor_inertia  # (17)
        return [dvy, dr, r, di, dw, w]

    return f


@pytest.mark.parametrize(
    ("speed", "kp", "kr"),
    [
        (4.0, 0.8, 0.0),  # the paper's 4 m/s case: voltage saturates
        (4.0, 3.0, 0.0),  # steering command saturates at 35° too
        (20.0, 0.3, 0.05),  # with yaw-rate feedback
    ],
)
def test_continuous_engine_matches_tight_tolerance_solution(paper, speed, kp, kr):
    # Radau at rtol 1e-9: its own error is ~1e-10 rad here, so 1e-8 leaves a wide margin
    # below the 1e-6 rad the engine promises.
    ka = inner_gain_critical(paper.actuator)
    r = simulate(scenario(paper, speed=speed, kp=kp, kr=kr, duration=3.0))
    sol = solve_ivp(
        _reference_ode(paper, speed, kp, ka, kr),
        (0.0, 3.0),
        np.zeros(6),
        method="Radau",
        rtol=1e-9,
        atol=1e-11,
        t_eval=r.time,
    )
    assert sol.success
    np.testing.assert_allclose(r.heading, sol.y[2], rtol=0, atol=1e-8)
    np.testing.assert_allclose(
        r.motor_angle, sol.y[5], rtol=0, atol=1e-8 * paper.actuator.gear_ratio
    )
    assert r.switches >= 2


@pytest.mark.parametrize("speed", [4.0, 10.0, 20.0])
@pytest.mark.parametrize("which", ["engine", "fast path"])
def test_ladder_is_exp_to_rounding_in_every_mode(paper, speed, which):
    # The ladder squares its series level up js times, which multiplies rounding by up to
    # 2^js; js is what it takes to bring the balanced ||M h||_1 within 1/32 (below 8 here:
    # js <= 8, bound 2^8 n u = 5e-13 for n = 9 states). Unbalanced, js reached the depth cap
    # of 20 and the top of the ladder was only good to 2e-11. Compared where the error means
    # something for every state: in the balanced coordinates of scipy's own gebal. The
    # fast path carries its own copy (state size a literal, compiled with the batch
    # kernel's vectoriser settings), on the reduced loop: it must be as good.
    import numba
    from scipy.linalg import expm, matrix_balance

    from headingctl.control.loop import assemble
    from headingctl.params import LoopParams
    from headingctl.sim.kernels import ladder, ladder_into, ladder_scratch
    from headingctl.sim.stepping import LADDER_DEPTH

    params = LoopParams.from_setup(paper, np.array([speed]))
    loop = assemble(
        params,
        controller=CascadedP(
            kp=0.8, inner_gain=inner_gain_critical(paper.actuator), yaw_rate_gain=0.05
        ),
        warn=False,
    )
    if which == "fast path":
        loop = loop.fold_reference(0.3)

        @numba.njit
        def ladder(M, h, J, out):  # the state size a constant, as the fast kernel has it
            ladder_into(M, h, J, out, ladder_scratch(7), 7)

    h, J = 1e-3, LADDER_DEPTH
    for M in loop.mode_matrices()[0]:
        n = M.shape[0]
        out = np.zeros((J + 1, n, n))
        ladder(np.ascontiguousarray(M), h, J, out)
        B, (sc, _) = matrix_balance(M, permute=False, separate=True)
        js = max(0, math.ceil(math.log2(np.abs(B * h).sum(axis=0).max() * 32)))
        for j in range(J + 1):
            E = expm(M * h * 2.0**-j)
            err = (out[j] - E) / sc[:, None] * sc[None, :]
            scale = np.abs(E / sc[:, None] * sc[None, :]).max()
            assert np.abs(err).max() <= 2**js * n * np.finfo(float).eps * scale, j


def test_fast_path_channels_and_products_are_the_engines():
    # The fast path's matrix-vector product and mode code (compiled for constant sizes, x
    # held in registers) must be the engine's to rounding: their sums are balanced trees,
    # and compiled into the batch kernel their products may be fused into FMAs, so each sum
    # is within 2 n u sum|a_i x_i| of the engine's (both within n u of the exact one); the codes
    # must be the same, as no channel drawn here is that close to its limit. A wrong index
    # or a missing term fails this.
    import numba

    from headingctl.sim import kernels

    n, K = 7, 2

    @numba.njit
    def engine(L, z, W, Cq, lim, y, q):  # sizes read off the arrays, as the engine has them
        kernels._matvec_at(L, 0, 1, z, y, z.shape[0])
        return kernels.mode_code(z, W, Cq, lim, q, z.shape[0], W.shape[0])

    @numba.njit
    def constant(L, z, W, Cq, lim, y, q):  # sizes constants, as the fast kernel has them
        kernels._matvec_at(L, 0, 1, z, y, 7)
        return kernels.mode_code(z, W, Cq, lim, q, 7, 2)

    u = np.finfo(float).eps / 2
    rng = np.random.default_rng(7)
    for trial in range(200):
        A = rng.standard_normal((n, n)) * 10.0 ** rng.integers(-6, 7, (n, n))
        z = rng.standard_normal(n) * 10.0 ** rng.integers(-3, 4, n)
        if trial == 0:
            z[3] = np.nan  # a non-finite state: linear mode, NaN channels, in both
        W = rng.standard_normal((K, n))
        Cq = np.tril(rng.standard_normal((K, K)), -1)
        lim = np.abs(rng.standard_normal(K)) * 10.0 ** rng.integers(-2, 3, K)
        y1, y2 = np.empty(n), np.empty(n)
        L = np.stack([np.zeros((n, n)), A])[None]  # the product reads L[0, 1] in place
        q1, q2 = np.empty(K), np.empty(K)
        codes = engine(L, z, W, Cq, lim, y1, q1), constant(L, z, W, Cq, lim, y2, q2)
        bound = 2 * n * u * (np.abs(A) @ np.abs(z))
        assert np.array_equal(np.isnan(y1), np.isnan(y2))
        ok = ~np.isnan(y1)
        assert np.all(np.abs(y1 - y2)[ok] <= bound[ok])
        assert codes[0] == codes[1]
        qb = 2 * (n + K) * u * (np.abs(W) @ np.abs(z) + np.abs(Cq) @ np.abs(q1))
        assert np.array_equal(np.isnan(q1), np.isnan(q2))
        ok = ~np.isnan(q1)
        assert np.all(np.abs(q1 - q2)[ok] <= qb[ok])


def test_ladder_of_a_non_finite_matrix_returns_non_finite_levels():
    # balancing scales rows and columns until their norms match; an infinite entry has no
    # such scale, and the ladder must still return (the run is then flagged as diverged)
    from headingctl.sim.kernels import ladder

    out = np.zeros((21, 2, 2))
    ladder(np.array([[0.0, 1.0], [np.inf, -1.0]]), 1e-3, 20, out)
    assert not np.all(np.isfinite(out[0]))


def test_steering_rate_never_exceeds_the_actuator_bound_and_reaches_it(paper):
    bound = paper.actuator.max_steering_rate
    r = simulate(scenario(paper))
    assert np.max(np.abs(r.steering_rate)) <= bound * (1 + 1e-12)
    # after ~10 mechanical time constants of saturated voltage the wheel turns at the bound
    tau = paper.actuator.mechanical_time_constant
    sat = r.voltage_limited & (r.time > 10 * tau)
    assert sat.sum() > 100
    first = np.argmax(r.voltage_limited)
    run = np.flatnonzero(~r.voltage_limited[first:])[0] + first  # end of the first saturated run
    assert abs(r.steering_rate[run - 1]) == pytest.approx(bound, rel=1e-4)


@pytest.mark.parametrize("plant", ["dynamic", "kinematic"])
def test_digital_converges_to_continuous_as_sample_rate_rises(paper, plant):
    cont = simulate(scenario(paper, plant=plant, step=1.0 / 3200))
    errors = []
    for rate in (100.0, 200.0, 400.0, 800.0):
        dig = simulate(scenario(paper, plant=plant, step=1.0 / 3200, sample_rate=rate))
        assert dig.step == pytest.approx(1 / 3200)
        errors.append(np.max(np.abs(dig.heading - cont.heading)))
    ratios = [a / b for a, b in itertools.pairwise(errors)]
    # a zero-order hold delays the loop by half a sample: first-order convergence
    assert all(1.6 < q < 2.5 for q in ratios), (errors, ratios)


def test_digital_is_exact_for_the_sampled_data_system(paper):
    # Independent: discretise the open-loop plant + motor with scipy, iterate the sampled
    # controller by hand (saturations included) and compare at the sample instants.
    speed, kp, rate = 4.0, 0.8, 50.0
    ka = inner_gain_critical(paper.actuator)
    a = paper.actuator
    Av, Bv = dynamic_matrices(paper.bicycle, speed)
    ms = motor_state_space(a)
    A = np.zeros((6, 6))
    A[:2, :2] = Av
    A[2, 1] = 1.0
    A[3:, 3:] = ms.A
    A[:2, 5] = Bv[:, 0] / a.gear_ratio
    B = np.zeros((6, 1))
    B[3:, 0] = ms.B[:, 0]
    Ad, Bd, *_ = cont2discrete((A, B, np.eye(6), np.zeros((6, 1))), 1.0 / rate, method="zoh")
    x = np.zeros(6)
    heading = [0.0]
    for _ in range(250):
        dc = np.clip(kp * (TARGET - x[2]), -a.steering_limit, a.steering_limit)
        u = np.clip(ka * (a.gear_ratio * dc - x[5]), -a.voltage_limit, a.voltage_limit)
        x = Ad @ x + Bd[:, 0] * u
        heading.append(x[2])
    r = simulate(scenario(paper, sample_rate=rate, step=1.0 / rate))
    np.testing.assert_allclose(r.heading, heading, rtol=0, atol=1e-12)


def test_zoh_step_invariance_holds_for_any_output_step(paper):
    # Splitting a sample period into sub-steps must not change the samples (to rounding;
    # below ~40 Hz the sampled inner loop chatters and amplifies rounding, so 50 Hz).
    coarse = simulate(scenario(paper, sample_rate=50.0, step=0.02))
    fine = simulate(scenario(paper, sample_rate=50.0, step=0.02 / 7))
    np.testing.assert_allclose(fine.heading[::7], coarse.heading, rtol=0, atol=1e-12)


def test_ideal_actuator_still_obeys_the_steering_limit(paper):
    r = simulate(scenario(paper, kp=5.0, actuator="ideal"))
    assert np.max(np.abs(r.steering_angle)) == pytest.approx(
        paper.actuator.steering_limit, rel=1e-12
    )
    assert r.steering_limited[0]


def test_ramp_reference_is_tracked_and_recorded(paper):
    ref = Reference.ramp(TARGET, 2.0)
    r = simulate(scenario(paper, reference=ref, duration=6.0, kp=0.8))
    np.testing.assert_allclose(r.reference, ref.sample(r.time), rtol=0, atol=1e-12)
    assert abs(r.heading[-1] - TARGET) < 0.02 * TARGET


def test_outputs_are_read_only_records(paper):
    r = simulate(scenario(paper, duration=0.5))
    with pytest.raises(ValueError):
        r.heading[0] = 1.0


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"duration": 0.0}, "duration"),
        ({"duration": -1.0}, "duration"),
        ({"step": 0.0}, "step"),
        ({"sample_rate": 0.0}, "sample_rate"),
        ({"sample_rate": -5.0}, "sample_rate"),
        ({"speed": 0.0}, "speed"),
        ({"speed": -4.0}, "speed"),
        ({"duration": 1e5, "step": 1e-3}, "duration / step"),
    ],
)
def test_bad_scenarios_are_refused_before_any_work(paper, kw, field):
    with pytest.raises(ParameterError) as info:
        scenario(paper, **kw)
    assert info.value.field == field


@pytest.mark.parametrize(
    ("kw", "field"), [({"kp": 0.0}, "kp"), ({"kp": -1.0}, "kp"), ({"ka": 0.0}, "inner_gain")]
)
def test_bad_gains_are_refused(paper, kw, field):
    with pytest.raises(ParameterError) as info:
        scenario(paper, **kw)
    assert info.value.field == field


def test_zero_target_is_refused():
    with pytest.raises(ParameterError):
        Reference.step(0.0)


@pytest.mark.parametrize("plant", ["dynamic", "kinematic"])
def test_zero_speed_is_refused_for_both_plants(paper, plant):
    # at rest the heading cannot follow any command: 'stable' with 100 % final error
    with pytest.raises(ParameterError, match=r"speed = 0.0: must be .* in \[0.1, 100\]"):
        scenario(paper, speed=0.0, plant=plant, duration=0.5)

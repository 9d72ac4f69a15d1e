"""The time-optimal settling bound (headingctl.design.bound).

Closed forms are derived here, independently of the module, for the kinematic
plant θ̇ = (V/l) δ, δ̇ = u, |u| ≤ ρ, |δ| ≤ δ_max: with a = V ρ / l it is a
double integrator in θ with |θ̈| ≤ a and |θ̇| ≤ V δ_max / l.

Tolerances come from the discretisation, not from fitting: a piecewise-constant
rate on the dt grid is one particular continuous rate history, so (with the band
exact, band = 0) the discrete optimum can only be later than the continuous one,
and the continuous bang-bang profile rounded to whole samples and scaled down in
amplitude to land exactly shows it is at most 2 dt later (see each test).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.signal import cont2discrete

from headingctl.analysis import step_metrics
from headingctl.control import CascadedP, inner_gain_critical
from headingctl.design import TimeOptimalBound, setup_time_optimal_bound, time_optimal_bound
from headingctl.design.bound import MAX_SAMPLES
from headingctl.errors import ParameterError
from headingctl.models.bicycle import dynamic_matrices
from headingctl.paper import paper_setup
from headingctl.sim import Scenario, simulate
from headingctl.units import DEG

from .conftest import bicycle_params

STEP = 20.0 * DEG
#: LP feasibility (1e-9 of the scaled rows) plus re-simulation rounding, rad.
LP_SLACK = 1e-7


def kinematic(
    speed, wheelbase, rate, step, *, angle=1.5, band=0.0, terminal="rest", horizon=None, dt=5e-3
):
    """Kinematic bound with a horizon long enough for the rest-to-rest move."""
    if horizon is None:  # long enough for the rest-to-rest move to (1 + band) Δθ
        far = step * (1 + band)
        move = (
            triangle(speed, wheelbase, rate, far)
            if triangle_peak(speed, wheelbase, rate, far) <= angle
            else trapezoid(speed, wheelbase, rate, angle, far)
        )
        # short: band 0 is decided by full-horizon programmes (see time_optimal_bound)
        dt = max(dt, (move + 0.25) / 1500)  # and small; the tolerances follow dt
        horizon = move + 0.25 + 4 * dt
    return time_optimal_bound(
        None,
        speed,
        step=step,
        steering_rate_limit=rate,
        steering_limit=angle,
        plant="kinematic",
        wheelbase=wheelbase,
        band=band,
        horizon=horizon,
        dt=dt,
        terminal=terminal,
    )


def triangle(speed, wheelbase, rate, step):
    """Rest-to-rest time with the rate limit alone: accelerate for T/2, brake for T/2.

    θ = 2 · a (T/2)² / 2 = a T²/4, so T = 2 sqrt(Δθ/a) = 2 sqrt(Δθ l / (V ρ)).
    """
    return 2.0 * math.sqrt(abs(step) * wheelbase / (speed * rate))


def trapezoid(speed, wheelbase, rate, angle, step):
    """Rest-to-rest time when δ_max binds: ramp at ρ to δ_max, hold, ramp down.

    The two ramps (τ = δ_max/ρ each) together cover (V/l) δ_max τ, the hold
    (T − 2τ) covers (V/l) δ_max (T − 2τ): Δθ = (V/l) δ_max (T − δ_max/ρ), so
    T = Δθ l / (V δ_max) + δ_max / ρ. It applies when the triangle's peak
    δ = ρ T_tri / 2 = sqrt(Δθ l ρ / V) exceeds δ_max (then T ≥ 2τ).
    """
    return abs(step) * wheelbase / (speed * angle) + angle / rate


def triangle_peak(speed, wheelbase, rate, step):
    return math.sqrt(abs(step) * wheelbase * rate / speed)


def augmented(plant, speed, *, bicycle=None, wheelbase=None):
    """Continuous (A, B, i_theta, i_delta, rest states) with the rate as input, built here."""
    if plant == "dynamic":
        A2, B2 = dynamic_matrices(bicycle, speed)
        A = np.zeros((4, 4))
        A[:2, :2], A[:2, 3], A[2, 1] = A2, B2[:, 0], 1.0
        return A, np.array([[0.0], [0.0], [0.0], [1.0]]), 2, 3, (0, 1, 3)
    return np.array([[0.0, speed / wheelbase], [0.0, 0.0]]), np.array([[0.0], [1.0]]), 0, 1, (1,)


def assert_extremal(b: TimeOptimalBound, A, B, i_theta, i_delta, rest):
    """Re-simulate the returned rates through an independent ZOH and check every constraint."""
    assert b.feasible and math.isfinite(b.time)
    n = round(b.horizon / b.dt)
    N = b.samples
    assert N is not None and 1 <= N <= n
    assert b.time == pytest.approx(N * b.dt, abs=1e-12)
    np.testing.assert_allclose(b.t, np.arange(n + 1) * b.dt, atol=1e-12)
    assert b.steering_rate.shape == (n,) and b.heading.shape == b.steering_angle.shape == (n + 1,)
    Ad, Bd, *_ = cont2discrete(
        (A, B, np.eye(A.shape[0]), np.zeros((A.shape[0], 1))), b.dt, method="zoh"
    )
    X = np.zeros((n + 1, A.shape[0]))
    for k in range(n):
        X[k + 1] = Ad @ X[k] + Bd[:, 0] * b.steering_rate[k]
    np.testing.assert_allclose(b.heading, X[:, i_theta], atol=1e-9)
    np.testing.assert_allclose(b.steering_angle, X[:, i_delta], atol=1e-9)
    assert np.all(np.abs(b.steering_rate) <= b.steering_rate_limit * (1 + 1e-12))
    assert np.all(np.abs(X[:, i_delta]) <= b.steering_limit + LP_SLACK)
    err = np.abs(X[:, i_theta] - b.step)
    assert np.all(err[N:] <= b.band * abs(b.step) + LP_SLACK)  # in the band to the end
    # minimal: the witness is outside the band the sample before (else N - 1 were feasible)
    assert err[N - 1] > b.band * abs(b.step)
    if b.terminal == "rest":
        assert np.all(np.abs(X[-1, list(rest)]) <= 1e-6)


# ---------------------------------------------------------------------------
# 1. closed form: the rate limit alone (triangle), band 0, arrival at rest


@pytest.mark.parametrize(
    ("speed", "wheelbase", "rate", "step"),
    [
        (4.0, 1.93, 0.18542800933718254, STEP),  # the paper's vehicle and actuator
        (10.0, 2.5, 0.5, 0.2),
        (20.0, 3.0, 1.0, 45 * DEG),
        (1.5, 4.0, 0.1, 10 * DEG),
    ],
)
def test_kinematic_triangle_closed_form(speed, wheelbase, rate, step):
    # terminal "rest" with band 0 is arrival at rest, held (see time_optimal_bound). The
    # discrete optimum is ≥ T (it is one continuous history) and ≤ T + 2 dt: the triangle
    # with each half rounded up to whole samples (N ≤ 2 ceil(T / 2dt) < T/dt + 2) reaches
    # at least Δθ, and scaling its rate down lands exactly on Δθ within both limits.
    b = kinematic(speed, wheelbase, rate, step)
    T = triangle(speed, wheelbase, rate, step)
    assert T - 1e-6 <= b.time <= T + 2 * b.dt
    assert_extremal(b, *augmented("kinematic", speed, wheelbase=wheelbase))
    # δ goes up and back to 0 by the arrival at rate ≤ ρ: its peak is at most ρ T_bound / 2,
    # and at least the mean (V/l)⁻¹ Δθ / T_bound
    peak = np.max(np.abs(b.steering_angle))
    assert step * wheelbase / (speed * b.time) - 1e-9 <= peak <= rate * b.time / 2 + 1e-9
    assert np.all(np.abs(b.steering_angle[b.samples :]) <= 1e-9)  # arrived at rest, held


@settings(max_examples=12)
@given(
    speed=st.floats(1.0, 30.0),
    wheelbase=st.floats(1.5, 4.0),
    rate=st.floats(0.05, 2.0),
    step_deg=st.floats(5.0, 60.0),
)
def test_kinematic_triangle_closed_form_over_physical_ranges(speed, wheelbase, rate, step_deg):
    step = step_deg * DEG
    assume(triangle_peak(speed, wheelbase, rate, step) < 0.9 * 1.5)  # δ_max = 1.5 must not bind
    b = kinematic(speed, wheelbase, rate, step)
    T = triangle(speed, wheelbase, rate, step)
    assert T - 1e-6 <= b.time <= T + 2 * b.dt


# ---------------------------------------------------------------------------
# 2. closed form: the angle limit binds (trapezoid)


@pytest.mark.parametrize(
    ("speed", "wheelbase", "rate", "angle", "step"),
    [
        (10.0, 2.5, 0.5, 0.05, 0.35),
        (4.0, 1.93, 0.18542800933718254, 0.1, STEP),  # paper actuator, a tighter angle limit
        (25.0, 3.5, 1.5, 0.02, 30 * DEG),
    ],
)
def test_kinematic_trapezoid_closed_form(speed, wheelbase, rate, angle, step):
    # discrete ≥ continuous as above; ≤ T + 2 dt: ramps of m = ceil(τ/dt) samples at
    # δ_max/(m dt) ≤ ρ and a hold of h samples cover (V/l) δ_max (m + h) dt, enough with
    # h = ceil((T − τ)/dt − m); then N = 2m + h < T/dt + 2 and scaling down lands on Δθ.
    assert triangle_peak(speed, wheelbase, rate, step) > angle  # the limit does bind
    b = kinematic(speed, wheelbase, rate, step, angle=angle)
    T = trapezoid(speed, wheelbase, rate, angle, step)
    assert T - 1e-6 <= b.time <= T + 2 * b.dt
    assert_extremal(b, *augmented("kinematic", speed, wheelbase=wheelbase))
    # the angle limit binds: in T' = N dt from rest to rest at rates ≤ ρ, a peak p covers at
    # most (V/l) p (T' − p/ρ), which must reach Δθ; at T' = T the smallest such p is δ_max
    A, Tn = step * wheelbase / speed, b.time
    p_min = (rate * Tn - math.sqrt((rate * Tn) ** 2 - 4 * rate * A)) / 2
    assert p_min - 1e-9 <= np.max(np.abs(b.steering_angle)) <= angle + 1e-9


@settings(max_examples=10)
@given(
    speed=st.floats(1.0, 30.0),
    wheelbase=st.floats(1.5, 4.0),
    rate=st.floats(0.05, 2.0),
    step_deg=st.floats(5.0, 60.0),
    fraction=st.floats(0.2, 0.9),
)
def test_kinematic_trapezoid_closed_form_over_physical_ranges(
    speed, wheelbase, rate, step_deg, fraction
):
    step = step_deg * DEG
    angle = fraction * triangle_peak(speed, wheelbase, rate, step)
    assume(1e-3 < angle < 1.5)
    T = trapezoid(speed, wheelbase, rate, angle, step)
    assume(T < 15.0)  # a horizon the programme handles at a few-ms resolution
    b = kinematic(speed, wheelbase, rate, step, angle=angle)
    assert T - 1e-6 <= b.time <= T + 2 * b.dt


# ---------------------------------------------------------------------------
# 2b. closed form with a band: the time the rest-to-rest move to (1 + band)Δθ enters it


def band_closed_form(speed, wheelbase, rate, step, band):
    """First instant from which θ can stay in [L, H] = [(1 − b)Δθ, (1 + b)Δθ] (rate limit only).

    To stay below H the heading's stopping point S = θ + θ̇²/(2a) must stay ≤ H,
    and S only grows while θ̇ ≥ 0, so θ is largest at every instant on the
    greedy path: full acceleration until S = H, then full braking (which keeps
    S = H) — the rest-to-rest triangle to H, of length 2 sqrt(H/a). It passes L
    with (H − L) still to go, a braking time sqrt(2 (H − L)/a) before its end.
    """
    a = speed * rate / wheelbase
    H, L = (1 + band) * step, (1 - band) * step
    return 2 * math.sqrt(H / a) - math.sqrt(2 * (H - L) / a)


@pytest.mark.parametrize("terminal", ["free", "rest"])
@pytest.mark.parametrize(("speed", "band"), [(4.0, 0.02), (10.0, 0.02), (20.0, 0.02), (10.0, 0.1)])
def test_kinematic_band_closed_form(speed, band, terminal):
    # With band > 0 the band is met at the samples only (a relaxation of the continuous
    # problem, by O(a dt²) in θ, far below a sample in time here), so the discrete entry
    # is within a sample or two of the continuous one either way.
    s = paper_setup()
    b = setup_time_optimal_bound(s, speed, plant="kinematic", band=band, terminal=terminal)
    T = band_closed_form(speed, s.vehicle.wheelbase, s.actuator.max_steering_rate, STEP, band)
    assert abs(b.time - T) <= 2 * b.dt
    assert_extremal(b, *augmented("kinematic", speed, wheelbase=s.vehicle.wheelbase))


# ---------------------------------------------------------------------------
# 3. monotonicity (exact for the discrete problem: its feasible sets are nested)


def paper_bound(speed=10.0, **kw):
    s = paper_setup()
    args = {
        "step": STEP,
        "steering_rate_limit": s.actuator.max_steering_rate,
        "steering_limit": s.actuator.steering_limit,
        **kw,
    }
    return time_optimal_bound(s.bicycle, speed, **args)


@pytest.mark.parametrize("plant", ["dynamic", "kinematic"])
def test_non_increasing_in_band(plant):
    n = [paper_bound(plant=plant, band=b).samples for b in (0.0, 0.005, 0.02, 0.05, 0.2)]
    assert n == sorted(n, reverse=True)
    assert n[0] > n[-1]


@pytest.mark.parametrize("plant", ["dynamic", "kinematic"])
def test_non_increasing_in_rate_limit(plant):
    rho = paper_setup().actuator.max_steering_rate
    n = [
        paper_bound(plant=plant, steering_rate_limit=f * rho).samples
        for f in (0.5, 0.8, 1.0, 1.5, 3.0)
    ]
    assert n == sorted(n, reverse=True)
    assert n[0] > n[-1]


@pytest.mark.parametrize("plant", ["dynamic", "kinematic"])
def test_larger_step_is_not_shorter(plant):
    # scaling a witness for Δθ₂ by Δθ₁/Δθ₂ < 1 keeps both limits and the relative band
    n = [paper_bound(plant=plant, step=d * DEG).samples for d in (2.0, 5.0, 10.0, 20.0, 40.0)]
    assert n == sorted(n)
    assert n[0] < n[-1]


@pytest.mark.parametrize("speed", [4.0, 10.0, 20.0])
@pytest.mark.parametrize("plant", ["dynamic", "kinematic"])
def test_free_is_not_longer_than_rest(plant, speed):
    free = paper_bound(speed, plant=plant, terminal="free")
    rest = paper_bound(speed, plant=plant, terminal="rest")
    assert free.time <= rest.time
    assert_extremal(
        rest,
        *augmented(
            plant, speed, bicycle=paper_setup().bicycle, wheelbase=paper_setup().vehicle.wheelbase
        ),
    )


@pytest.mark.parametrize("speed", [4.0, 10.0, 20.0])
def test_band_zero_free_is_rest_or_one_sample_less(speed):
    # Kinematic, band 0: θ_{k+1} = θ_k forces δ_{k+1} = −δ_k after the entry, so "free" may
    # hold the heading by alternating δ = ±ε with |u| = 2ε/dt ≤ ρ; bringing ε to 0 takes one
    # more sample (and a scaling down of the whole history by a factor < 1 to land on Δθ
    # exactly), so rest ≤ free + 1.
    free = paper_bound(speed, plant="kinematic", band=0.0, horizon=2.5)
    rest = paper_bound(speed, plant="kinematic", band=0.0, terminal="rest", horizon=2.5)
    assert rest.samples - 1 <= free.samples <= rest.samples
    assert_extremal(free, *augmented("kinematic", speed, wheelbase=paper_setup().vehicle.wheelbase))


@settings(max_examples=6)
@given(p=bicycle_params(oversteer=False), speed=st.floats(2.0, 30.0), rate=st.floats(0.1, 1.0))
def test_invariants_over_vehicles(p, speed, rate):
    args = {"step": STEP, "steering_rate_limit": rate, "steering_limit": 35 * DEG}
    free = time_optimal_bound(p, speed, **args)
    rest = time_optimal_bound(p, speed, **args, terminal="rest")
    wide = time_optimal_bound(p, speed, **args, band=0.05)
    assert wide.time <= free.time <= rest.time
    if free.feasible:
        assert_extremal(free, *augmented("dynamic", speed, bicycle=p))


# ---------------------------------------------------------------------------
# 4. the dynamic plant on the paper's vehicle


@pytest.mark.parametrize("speed", [4.0, 10.0, 20.0])
def test_paper_vehicle_dynamic_bound(speed):
    s = paper_setup()
    b = setup_time_optimal_bound(s, speed)
    assert b.feasible and 0 < b.time < b.horizon
    assert b.step == STEP and b.band == 0.02 and b.horizon == pytest.approx(5.0)
    assert b.steering_rate_limit == s.actuator.max_steering_rate
    assert b.steering_limit == s.actuator.steering_limit
    assert_extremal(b, *augmented("dynamic", speed, bicycle=s.bicycle))


def test_dynamic_close_to_kinematic_at_low_speed():
    # At 4 m/s the tires' lag (poles at −51 and −114 1/s) and slip are small: the yaw rate
    # follows V/l · δ within a few tens of ms, so the dynamic bound is the kinematic one
    # to within a few samples (measured 1.650 s against 1.660 s). The gap grows with speed
    # as the slightly oversteering vehicle's yaw gain departs from V/l.
    gap = {}
    for v in (4.0, 20.0):
        dyn = setup_time_optimal_bound(paper_setup(), v)
        kin = setup_time_optimal_bound(paper_setup(), v, plant="kinematic")
        gap[v] = abs(dyn.time - kin.time) / kin.time
    assert gap[4.0] < 0.10
    assert gap[4.0] < gap[20.0]


@pytest.mark.parametrize(("speed", "kps"), [(4.0, (0.5, 0.8, 1.2)), (20.0, (0.05, 0.08, 0.12))])
def test_no_simulated_controller_beats_the_bound(speed, kps):
    # The cascaded P loop with the DC motor (voltage-limited: |δ̇| ≤ max_steering_rate,
    # |δ| ≤ 35°) on the dynamic plant, 5 s, 2 % band: its settling time cannot be shorter
    # (up to the about-dt effects of sampling in the bound and the interpolation in metrics).
    s = paper_setup()
    b = setup_time_optimal_bound(s, speed)
    for kp in kps:
        c = CascadedP(kp=kp, inner_gain=inner_gain_critical(s.actuator))
        m = step_metrics(simulate(Scenario(setup=s, speed=speed, controller=c)))
        if m.settling_time is not None:
            assert m.settling_time >= b.time - 2 * b.dt


# ---------------------------------------------------------------------------
# symmetry, unreachable steps, the record


@pytest.mark.parametrize("plant", ["dynamic", "kinematic"])
def test_negative_step_is_the_mirror_image(plant):
    right = setup_time_optimal_bound(paper_setup(), 10.0, step=-STEP, plant=plant)
    left = setup_time_optimal_bound(paper_setup(), 10.0, step=STEP, plant=plant)
    assert right.time == left.time and right.step == -STEP
    np.testing.assert_array_equal(right.heading, -left.heading)
    np.testing.assert_array_equal(right.steering_rate, -left.steering_rate)
    assert_extremal(
        right,
        *augmented(
            plant, 10.0, bicycle=paper_setup().bicycle, wheelbase=paper_setup().vehicle.wheelbase
        ),
    )


def test_unreachable_step_is_infinite_not_an_error():
    # 2 sqrt(Δθ l / (V ρ)) = 2 sqrt(1 · 4 / 0.05) ≈ 17.9 s ≫ 5 s
    b = kinematic(1.0, 4.0, 0.05, 1.0, band=0.02, terminal="free", horizon=5.0)
    assert not b.feasible and b.time == math.inf and b.samples is None
    assert b.t.size == b.heading.size == b.steering_angle.size == b.steering_rate.size == 0
    # and just out of reach of a short horizon, for the dynamic plant
    assert not paper_bound(4.0, horizon=1.0).feasible
    assert paper_bound(4.0, horizon=2.0).feasible


def test_record_is_frozen_and_read_only():
    b = setup_time_optimal_bound(paper_setup(), 10.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        b.time = 0.0  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        b.heading[0] = 1.0
    assert b.plant == "dynamic" and b.terminal == "free" and b.speed == 10.0
    assert "heading" not in repr(b)  # arrays stay out of the repr


def test_setup_convenience_matches_explicit_call():
    s = paper_setup()
    a, b = (
        setup_time_optimal_bound(s, 20.0, plant="kinematic"),
        paper_bound(20.0, plant="kinematic"),
    )
    assert a == b
    np.testing.assert_array_equal(a.heading, b.heading)


def test_horizon_rounds_down_to_whole_samples():
    b = paper_bound(10.0, horizon=3.0, dt=0.007)  # 428.57 samples → 428
    assert b.horizon == pytest.approx(428 * 0.007) and b.t.size == 429


# ---------------------------------------------------------------------------
# 5. bad input


@pytest.mark.parametrize(
    ("override", "field"),
    [
        ({"steering_rate_limit": -0.1}, "steering_rate_limit"),
        ({"steering_rate_limit": 0.0}, "steering_rate_limit"),
        ({"steering_rate_limit": math.nan}, "steering_rate_limit"),
        ({"steering_limit": 0.0}, "steering_limit"),
        ({"steering_limit": 1.6}, "steering_limit"),
        ({"band": 1.0}, "band"),
        ({"band": -0.01}, "band"),
        ({"band": "2%"}, "band"),
        ({"dt": 5.0}, "dt"),
        ({"dt": 6.0}, "dt"),
        ({"dt": 0.0}, "dt"),
        ({"dt": 5.0 / (MAX_SAMPLES + 10)}, "dt"),
        ({"horizon": 0.0}, "horizon"),
        ({"horizon": -1.0}, "horizon"),
        ({"horizon": math.inf}, "horizon"),
        ({"step": 0.0}, "step"),
        ({"step": 4.0}, "step"),
        ({"step": math.nan}, "step"),
        ({"step": True}, "step"),
        ({"speed": 0.0}, "speed"),
        ({"speed": -4.0}, "speed"),
        ({"speed": 100.0}, "speed"),  # far above the critical speed: the LP would be hopeless
        ({"plant": "bicycle"}, "plant"),
        ({"terminal": "stop"}, "terminal"),
        ({"bicycle": None}, "bicycle"),  # the dynamic plant needs one
        ({"bicycle": "paper"}, "bicycle"),
        ({"wheelbase": 2.5}, "wheelbase"),  # disagrees with the bicycle's 1.93 m
        ({"wheelbase": -1.0}, "wheelbase"),
        ({"plant": "kinematic", "bicycle": None}, "wheelbase"),  # kinematic without a wheelbase
        ({"plant": "kinematic", "bicycle": None, "wheelbase": 0.0}, "wheelbase"),
    ],
)
def test_bad_input_raises_parameter_error(override, field):
    s = paper_setup()
    args = {
        "bicycle": s.bicycle,
        "speed": 10.0,
        "step": STEP,
        "steering_rate_limit": s.actuator.max_steering_rate,
        "steering_limit": s.actuator.steering_limit,
        **override,
    }
    with pytest.raises(ParameterError) as info:
        time_optimal_bound(args.pop("bicycle"), args.pop("speed"), **args)
    e = info.value
    assert e.field == field
    assert e.allowed and field in str(e) and "must be" in str(e)
    if field in override:
        v = override[field]
        assert e.value is v or e.value == v or (isinstance(v, float) and math.isnan(v))


def test_setup_convenience_rejects_bad_input():
    with pytest.raises(ParameterError) as info:
        setup_time_optimal_bound("paper", 10.0)  # type: ignore[arg-type]
    assert info.value.field == "setup"
    with pytest.raises(ParameterError) as info:
        setup_time_optimal_bound(paper_setup(), 10.0, band=1.5)
    assert info.value.field == "band"

"""The time-optimal bound with grip (headingctl.design.grip_bound).

Tolerances come from the discretisations, not from fitting:

* the LP bound of :mod:`headingctl.design.bound` is exact for rates held over its samples,
  so it lies in [T*, T* + 2 dt] of the continuous optimum T* (tests/test_bound.py);
* the collocation bound moves by less than 0.5 ms when its intervals are halved (the
  module notes); :data:`COLLOCATION` allows twice that;
* a simulation's settling time is read on a 1 ms grid (:data:`GRID`).
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from headingctl.design.bound import setup_time_optimal_bound
from headingctl.errors import HeadingctlError, ParameterError
from headingctl.models.single_track import SingleTrackParams, single_track_rhs
from headingctl.models.tires import Fiala, Linear, MagicFormula
from headingctl.paper import paper_setup
from headingctl.units import DEG, GRAVITY

casadi = pytest.importorskip(
    "casadi", reason='the grip-aware bound needs CasADi: pip install "headingctl[optimal]"'
)

from headingctl.design import grip_bound as gb  # noqa: E402 (after the skip)

STEP = 20.0 * DEG
#: The LP bound's sample time, s.
DT = 5e-3
#: The collocation bound's resolution, s (twice what halving its intervals moves it by).
COLLOCATION = 1e-3
#: Sample time on which simulated settling times are read, s.
GRID = 1e-3
#: How far the collocation trajectory may stray outside the band between its points when
#: re-simulated, as a share of the step: its local error at 60 intervals per phase
#: (measured 2e-5 on the paper's vehicle; the extremal trajectory rides the band's edge).
BAND_SLACK = 1e-4


@pytest.fixture(scope="module")
def setup():
    return paper_setup()


def lp_rest(setup, speed, step=STEP):
    """Today's LP bound with the same terminal condition (at rest in the band)."""
    return setup_time_optimal_bound(setup, speed, step=step, terminal="rest", dt=DT).time


# ---------------------------------------------------------------------------
# agreement with the LP bound where grip does not bind


@pytest.mark.parametrize(
    ("speed", "step"), [(4.0, STEP), (10.0, STEP), (20.0, STEP), (20.0, 1.0 * DEG)]
)
def test_agrees_with_the_lp_bound_on_the_linear_plant(setup, speed, step):
    """With linear tires and the small-angle form the plant *is* the linear dynamic bicycle:
    the two bounds solve the same problem, and differ by their discretisations only.

    A 1° step at 20 m/s settles its tires longer than it approaches (the settling phase is
    lengthened: at most as long as the approach, the bound was 0.252 s, 17 % over)."""
    b = gb.grip_bound(setup, speed, step, friction=2.0, tire=Linear(), small_angle=True)
    lp = lp_rest(setup, speed, step)
    if step < STEP:
        assert b.settling_intervals > b.intervals
    assert b.feasible and b.status == "Solve_Succeeded"
    assert lp - 2 * DT - COLLOCATION <= b.time <= lp + COLLOCATION
    assert b.time == pytest.approx(lp, rel=0.01)
    assert b.binding == "steering rate"
    assert b.grip_elasticity == 0.0  # μ does not enter a linear tire
    assert b.steering_rate_limit == setup.actuator.max_steering_rate
    assert b.steering_limit == setup.actuator.steering_limit


@pytest.mark.parametrize(("speed", "step"), [(4.0, 5.0 * DEG), (4.0, STEP), (10.0, STEP)])
def test_full_plant_agrees_where_the_tires_stay_near_linear(setup, speed, step):
    """The plant itself (Fiala, atan slip angles, cos δ) with ample grip: within 1 % where
    no axle uses more than 40 % of its grip (the Fiala force is then within 15 % of
    linear at the peak slip, less on the way)."""
    b = gb.grip_bound(setup, speed, step, friction=2.0)
    assert b.tire == "fiala" and not b.small_angle
    assert max(b.peak_friction_use_front_axle, b.peak_friction_use_rear_axle) < 0.4
    assert b.time == pytest.approx(lp_rest(setup, speed, step), rel=0.01)
    assert b.binding == "steering rate"


def test_longer_than_the_lp_bound_where_grip_binds(setup):
    """μ 0.8 at 20 m/s: the linear bound needs 1.42 g; the grip-aware one stays within μ g."""
    mu = 0.8
    b = gb.grip_bound(setup, 20.0, STEP, friction=mu)
    lp = lp_rest(setup, 20.0)
    assert b.time > lp + COLLOCATION
    assert b.time > 1.2 * lp  # 0.891 s against 0.705 s
    assert b.peak_lateral_acceleration <= mu * GRAVITY * (1 + 1e-12)
    assert np.all(np.abs(b.lateral_acceleration) <= mu * GRAVITY * (1 + 1e-12))
    assert np.all(b.friction_use_front_axle <= 1 + 1e-12)
    assert np.all(b.friction_use_rear_axle <= 1 + 1e-12)
    assert b.binding == "grip"
    assert b.grip_elasticity > b.rate_elasticity > 0
    assert b.grip_share > 0  # an axle reaches 0.99 μ F_z for part of the approach
    # the linear bound's own trajectory needs more than the road has
    linear = gb.grip_bound(setup, 20.0, STEP, friction=mu, tire=Linear(), small_angle=True)
    assert linear.peak_lateral_acceleration > 1.3 * GRAVITY
    assert linear.peak_friction_use_front_axle > 1


def test_magic_formula_tires(setup):
    """The Magic Formula's force falls past its peak; the bound still keeps |a_y| ≤ μ g."""
    mu = 0.8
    b = gb.grip_bound(setup, 20.0, STEP, friction=mu, tire=MagicFormula())
    assert b.feasible and b.tire == "magic-formula"
    assert b.peak_lateral_acceleration <= mu * GRAVITY * (1 + 1e-12)
    assert b.binding == "grip"
    assert b.time > lp_rest(setup, 20.0) + COLLOCATION


def test_elasticities_are_the_derivatives_of_the_bound(setup):
    """The multipliers' dT/dp against re-solved bounds (forward differences of 0.1 %: their
    truncation error is about half the step times the relative curvature, < 1e-3 here)."""
    mu, eps = 0.9, 1e-3
    rho = setup.actuator.max_steering_rate
    p = SingleTrackParams.from_bicycle(setup.bicycle)
    limits = {"steering_rate_limit": rho, "steering_limit": setup.actuator.steering_limit}
    b = gb.grip_bound(p, 20.0, STEP, friction=mu, **limits)
    faster = gb.grip_bound(
        p, 20.0, STEP, friction=mu, **{**limits, "steering_rate_limit": rho * (1 + eps)}
    )
    grippier = gb.grip_bound(p, 20.0, STEP, friction=mu * (1 + eps), **limits)
    for e, other in ((b.rate_elasticity, faster), (b.grip_elasticity, grippier)):
        fd = -(other.time - b.time) / (eps * b.time)
        assert e == pytest.approx(fd, rel=0.02, abs=1e-3)
    assert b.angle_elasticity == pytest.approx(0.0, abs=1e-6)  # δ stays far below 35°


# ---------------------------------------------------------------------------
# against direct simulations of the nonlinear plant


def plant(p: SingleTrackParams, speed: float):
    """(v̇_y, ṙ, ψ̇) of the single-track plant at constant speed, scalar states."""
    args, kernel, shape = p.kernel_arguments(), p.tire.kernel, p.tire.kernel_arguments()

    def f(vy, r, psi, delta):
        out = single_track_rhs(vy, r, psi, speed, delta, 0.0, *args, kernel, shape, False)
        return out[0], out[1], out[2]

    return f


def settling(t, heading, step, band=0.02):
    """First grid time from which the heading stays in the band (``inf``: not by the end)."""
    out = np.flatnonzero(np.abs(heading / step - 1.0) > band)
    if out.size == 0:
        return 0.0
    return math.inf if out[-1] == t.size - 1 else float(t[out[-1] + 1])


def saturated_steering(p, speed, rate, angle, kp, kr, *, servo=200.0, duration=5.0):
    """Settling time of a saturated law at the actuator's limits, by solve_ivp.

    The angle command δ_c = sat_δmax(kp (Δθ − ψ) − kr r) is followed at the full steering
    rate, δ̇ = ρ sat(servo (δ_c − δ)) (a bang-bang rate servo with a 5 ms boundary layer),
    so |δ| ≤ δ_max and |δ̇| ≤ ρ hold throughout.
    """
    f = plant(p, speed)

    def rhs(t, y):
        vy, r, psi, delta = y
        command = min(max(kp * (STEP - psi) - kr * r, -angle), angle)
        return [*f(vy, r, psi, delta), rate * min(max(servo * (command - delta), -1.0), 1.0)]

    sol = solve_ivp(rhs, (0.0, duration), np.zeros(4), rtol=1e-7, atol=1e-9, dense_output=True)
    assert sol.success
    t = np.arange(0.0, duration + GRID / 2, GRID)
    return settling(t, sol.sol(t)[2], STEP)


@pytest.mark.parametrize(("speed", "mu"), [(4.0, 0.9), (10.0, 0.9), (20.0, 0.8)])
def test_not_beaten_by_saturated_steering_on_the_nonlinear_plant(setup, speed, mu):
    """No run of the plant under the actuator's limits settles before the bound (a family of
    saturated laws at several gains; some of them settle within 1.1-1.9 × the bound)."""
    rate, angle = setup.actuator.max_steering_rate, setup.actuator.steering_limit
    b = gb.grip_bound(setup, speed, STEP, friction=mu)
    p = SingleTrackParams.from_bicycle(setup.bicycle, friction=mu, tire=Fiala())
    times = [
        saturated_steering(p, speed, rate, angle, kp, kr)
        for kp in (0.2, 0.5, 1.0)
        for kr in (0.05, 0.1, 0.2)
    ]
    assert np.isfinite(times).any()  # the competition settles
    assert min(times) >= b.time - GRID - COLLOCATION


@pytest.mark.parametrize(("speed", "mu"), [(10.0, 0.9), (20.0, 0.8)])
def test_the_bound_is_attained_on_the_plant(setup, speed, mu):
    """The bound's steering-rate history, integrated by solve_ivp (Radau, tight), enters the
    band at the bound, stays in it, and ends at rest: the bound is the plant's, not the
    collocation's."""
    b = gb.grip_bound(setup, speed, STEP, friction=mu)
    p = SingleTrackParams.from_bicycle(setup.bicycle, friction=mu, tire=Fiala())
    f = plant(p, speed)
    # the grid: each interval's last collocation point is its end (Radau)
    edges = b.t[:: gb.DEGREE]
    rates = b.steering_rate[1 :: gb.DEGREE]
    y = np.zeros(4)
    t_all, psi_all = [0.0], [0.0]
    for k, u in enumerate(rates):
        sol = solve_ivp(
            lambda t, y, u=u: [*f(*y), u],
            (edges[k], edges[k + 1]),
            y,
            method="Radau",
            rtol=1e-10,
            atol=1e-12,
            dense_output=True,
        )
        tt = np.linspace(edges[k], edges[k + 1], 11)[1:]
        t_all.extend(tt)
        psi_all.extend(sol.sol(tt)[2])
        y = sol.y[:, -1]
    t_all, psi_all = np.array(t_all), np.array(psi_all)
    err = np.abs(psi_all / STEP - 1.0)
    assert np.all(err[t_all >= b.time - 1e-9] <= b.band + BAND_SLACK)
    h = b.time / b.intervals
    assert np.all(err[t_all <= b.time - h] > b.band)  # not in the band an interval earlier
    vy, r, _, delta = y
    assert abs(delta) <= 1e-9 and abs(r) <= 1e-5 and abs(vy) <= 1e-5  # at rest
    assert b.rest_time == pytest.approx(edges[-1])


# ---------------------------------------------------------------------------
# the record and the call


def test_mirrored_for_a_step_to_the_right(setup):
    left = gb.grip_bound(setup, 10.0, STEP, friction=0.9)
    right = gb.grip_bound(setup, 10.0, -STEP, friction=0.9)
    assert right.time == left.time and right.binding == left.binding
    np.testing.assert_array_equal(right.heading, -left.heading)
    np.testing.assert_array_equal(right.steering_rate, -left.steering_rate)
    np.testing.assert_array_equal(right.lateral_acceleration, -left.lateral_acceleration)
    np.testing.assert_array_equal(right.friction_use_front_axle, left.friction_use_front_axle)


def test_cached_and_deterministic(setup):
    kw = {"friction": 0.8}
    first = gb.grip_bound(setup, 20.0, STEP, **kw)
    assert gb.grip_bound(setup, 20.0, STEP, **kw) is first  # identical calls: the cache
    gb._solve.cache_clear()
    gb.grip_bound(setup, 4.0, STEP, **kw)  # another solve on the same programme in between
    again = gb.grip_bound(setup, 20.0, STEP, **kw)
    assert again is not first and again == first
    for name in ("t", "heading", "steering_rate", "friction_use_rear_axle"):
        np.testing.assert_array_equal(getattr(again, name), getattr(first, name))
    assert not first.heading.flags.writeable
    with pytest.raises(dataclasses.FrozenInstanceError):
        first.time = 0.0  # type: ignore[misc]


def test_infeasible_within_the_horizon(setup):
    """20° at 10 m/s takes 1.0 s: not within a 0.9 s horizon."""
    b = gb.grip_bound(setup, 10.0, STEP, friction=0.9, horizon=0.9)
    assert not b.feasible and b.time == math.inf and "Infeasible" in b.status
    assert b.binding == "" and b.t.size == 0 and b.peak_lateral_acceleration is None
    assert "not solved" in repr(b)


def test_silent_and_casadi_imported_only_when_solving():
    """``import headingctl`` (and the module) import no CasADi; IPOPT prints nothing (its
    banner included, printed once per process: hence a fresh one); numpy mode restored."""
    code = (
        "import sys, headingctl\n"
        "from headingctl.design import grip_bound as gb\n"
        "assert 'casadi' not in sys.modules\n"
        "from headingctl.paper import paper_setup\n"
        "b = gb.grip_bound(paper_setup(), 10.0, friction=0.9)\n"
        "import casadi\n"
        "assert b.feasible and casadi.GlobalOptions.getNumpyMode() == 0\n"
    )
    run = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout == "" and run.stderr == ""


def test_without_casadi(setup, monkeypatch):
    monkeypatch.setitem(sys.modules, "casadi", None)  # import casadi raises ImportError
    # a programme not built yet in this process (intervals=11), so CasADi is asked for
    with pytest.raises(HeadingctlError, match=r'pip install "headingctl\[optimal\]"'):
        gb.grip_bound(setup, 10.0, friction=0.9, intervals=11)


@pytest.mark.parametrize(
    ("args", "kwargs", "name"),
    [
        ((0.0,), {"friction": 0.9}, "speed"),
        ((math.nan,), {"friction": 0.9}, "speed"),
        ((10.0, 0.0), {"friction": 0.9}, "target"),
        ((10.0, 4.0), {"friction": 0.9}, "target"),
        ((10.0,), {"friction": 0.0}, "friction"),
        ((10.0,), {"friction": 2.5}, "friction"),
        ((10.0,), {"friction": 0.9, "tire": "fiala"}, "tire"),
        ((10.0,), {"friction": 0.9, "band": 0.0}, "band"),
        ((10.0,), {"friction": 0.9, "horizon": -1.0}, "horizon"),
        ((10.0,), {"friction": 0.9, "intervals": 5}, "intervals"),
        ((10.0,), {"friction": 0.9, "intervals": 60.0}, "intervals"),
        ((10.0,), {"friction": 0.9, "small_angle": 1}, "small_angle"),
        ((10.0,), {"friction": 0.9, "steering_rate_limit": 0.2}, "steering_rate_limit"),
        ((10.0,), {"friction": 0.9, "steering_limit": 0.5}, "steering_limit"),
    ],
)
def test_bad_input_names_the_argument(setup, args, kwargs, name):
    with pytest.raises(ParameterError) as err:
        gb.grip_bound(setup, *args, **kwargs)
    assert err.value.field == name


def test_bad_input_with_a_plant_record(setup):
    p = SingleTrackParams.from_bicycle(setup.bicycle)
    with pytest.raises(ParameterError) as err:
        gb.grip_bound(p, 10.0, friction=0.9, steering_limit=0.6)
    assert err.value.field == "steering_rate_limit"
    with pytest.raises(ParameterError) as err:
        gb.grip_bound(p, 10.0, friction=0.9, steering_rate_limit=-1.0, steering_limit=0.6)
    assert err.value.field == "steering_rate_limit"
    with pytest.raises(ParameterError) as err:
        gb.grip_bound(p, 10.0, friction=0.9, steering_rate_limit=0.2, steering_limit=2.0)
    assert err.value.field == "steering_limit"
    with pytest.raises(ParameterError) as err:
        gb.grip_bound(setup.bicycle, 10.0, friction=0.9)
    assert err.value.field == "setup_or_params"

"""The nonlinear single-track plant: CommonRoad parity, linear limit, low speed, integrated runs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from headingctl.errors import ParameterError
from headingctl.models.bicycle import dynamic_ab, understeer_gradient
from headingctl.models.single_track import (
    SingleTrackParams,
    derivatives,
    outputs,
    single_track_rhs,
)
from headingctl.models.tires import Fiala, Linear, MagicFormula
from headingctl.paper import paper_setup
from headingctl.params import BicycleParams
from headingctl.ranges import show

from .conftest import bicycle_params

EPS = np.finfo(float).eps
G = 9.80665


def paper_plant(**kw) -> SingleTrackParams:
    """The paper's vehicle with Hewson's stiffness (132.6 kN/rad per axle): it oversteers."""
    return SingleTrackParams.from_bicycle(paper_setup().bicycle, **kw)


def state(vy=0.0, r=0.0, psi=0.0, X=0.0, Y=0.0, vx=10.0):
    return np.array([vy, r, psi, X, Y, vx])


# ---------------------------------------------------------------------------------------------
# CommonRoad parity
# ---------------------------------------------------------------------------------------------


def commonroad_params(cp) -> SingleTrackParams:
    """Ours from a CommonRoad parameter set (the mapping of the module docstring)."""
    mu = cp.tire.p_dy1
    c_s = -cp.tire.p_ky1 / cp.tire.p_dy1  # C_Sf = C_Sr, per unit load [1/rad]
    g = 9.81
    l = cp.a + cp.b
    return SingleTrackParams(
        mass=cp.m,
        yaw_inertia=cp.I_z,
        lf=cp.a,
        lr=cp.b,
        cornering_stiffness_front_axle=mu * c_s * cp.m * g * cp.b / l,
        cornering_stiffness_rear_axle=mu * c_s * cp.m * g * cp.a / l,
        friction=mu,
        cg_height=cp.h_s,
        tire=Linear(),
        gravity=g,
        stiffness_load_exponent=1.0,
    )


@pytest.mark.parametrize("vehicle", [1, 2, 3])
def test_commonroad_single_track_parity(vehicle):
    """vehicle_dynamics_st against ours at 120 random states and inputs per vehicle.

    Their dynamics are ours with small_angle=True under v_x = v, v_y = v β (their β̇ is our
    v̇_y / v_x); their position kinematics are ours (the plant) under v_x = v cos β,
    v_y = v sin β. Both sides compute the same sums in another order: the tolerance is a few
    ulps of the sum of the magnitudes of the terms (C |δ|, C |β|, C l |r| / v, v |r|).
    """
    pytest.importorskip(
        "vehiclemodels",
        reason="the test oracle commonroad-vehicle-models is "
        "not installed (pip install -e '.[test]')",
    )
    import importlib

    cr = importlib.import_module(f"vehiclemodels.parameters_vehicle{vehicle}")
    from vehiclemodels.vehicle_dynamics_st import vehicle_dynamics_st

    cp = getattr(cr, f"parameters_vehicle{vehicle}")()
    p = commonroad_params(cp)
    rng = np.random.default_rng(vehicle)
    lon = cp.longitudinal
    for _ in range(120):
        v = rng.uniform(2.0, lon.v_max - 1.0)
        beta = rng.uniform(-0.4, 0.4)
        r = rng.uniform(-1.5, 1.5)
        delta = rng.uniform(0.95 * cp.steering.min, 0.95 * cp.steering.max)
        psi = rng.uniform(-math.pi, math.pi)
        sx, sy = rng.uniform(-100.0, 100.0, 2)
        a_top = lon.a_max * min(1.0, lon.v_switch / v)  # their acceleration limit at speed v
        a = rng.uniform(-0.95 * lon.a_max, 0.95 * a_top)
        steer_rate = rng.uniform(0.9 * cp.steering.v_min, 0.9 * cp.steering.v_max)
        f = vehicle_dynamics_st([sx, sy, delta, v, psi, r, beta], [steer_rate, a], cp)
        assert f[2] == steer_rate and f[3] == a  # their input constraints did not act

        ours = derivatives(state(v * beta, r, psi, sx, sy, v), [delta, a], p, small_angle=True)
        out = outputs(state(v * beta, r, psi, sx, sy, v), [delta, a], p, small_angle=True)
        # stiffness at the actual load (theirs: μ C_S F_z), and the size of each sum's terms
        fz0f, fz0r = p.static_normal_loads
        cf = p.cornering_stiffness_front_axle * out.normal_load_front_axle / fz0f
        cr_ = p.cornering_stiffness_rear_axle * out.normal_load_rear_axle / fz0r
        tf = cf * (abs(delta) + abs(beta) + p.lf * abs(r) / v)
        tr = cr_ * (abs(beta) + p.lr * abs(r) / v)
        tol = 32 * EPS
        assert abs(ours[1] - f[5]) <= tol * (p.lf * tf + p.lr * tr) / p.yaw_inertia  # yaw acc.
        assert abs(ours[0] / v - f[6]) <= tol * ((tf + tr) / (p.mass * v) + abs(r))  # β̇
        assert ours[5] == f[3] and ours[2] == f[4]  # v̇ = a, ψ̇ = r

        exact = derivatives(
            state(v * math.sin(beta), r, psi, sx, sy, v * math.cos(beta)), [delta, a], p
        )
        assert abs(exact[3] - f[0]) <= 8 * EPS * v and abs(exact[4] - f[1]) <= 8 * EPS * v


# ---------------------------------------------------------------------------------------------
# Kinematics and forces
# ---------------------------------------------------------------------------------------------


@given(
    vy=st.floats(-15.0, 15.0),
    r=st.floats(-3.0, 3.0),
    vx=st.floats(1.0, 40.0),
    delta=st.floats(-0.6, 0.6),
)
def test_slip_angles_are_the_full_kinematics(vy, r, vx, delta):
    """α_f = δ − atan2(v_y + l_f r, v_x), α_r = −atan2(v_y − l_r r, v_x) wherever the wheels roll
    forward faster than v₀ (below, the denominator is floored, see the low-speed tests)."""
    p = paper_plant()
    long_f = vx * math.cos(delta) + (vy + p.lf * r) * math.sin(delta)
    if long_f < p.regularization_speed:
        return
    out = outputs(state(vy, r, 0.0, 0.0, 0.0, vx), [delta, 0.0], p)
    af = delta - math.atan2(vy + p.lf * r, vx)
    ar = -math.atan2(vy - p.lr * r, vx)
    assert out.slip_angle_front == pytest.approx(af, abs=8 * EPS * (1 + abs(af)))
    assert out.slip_angle_rear == pytest.approx(ar, abs=8 * EPS * (1 + abs(ar)))


@given(
    vy=st.floats(-10.0, 10.0),
    r=st.floats(-2.0, 2.0),
    psi=st.floats(-4.0, 4.0),
    vx=st.floats(1.0, 40.0),
    delta=st.floats(-0.7, 0.7),
    ax=st.floats(-6.0, 6.0),
    k=st.floats(0.0, 1.0),
    tire=st.sampled_from([Linear(), Fiala(), MagicFormula()]),
)
def test_derivatives_are_the_body_equations_with_the_tire_records_forces(
    vy, r, psi, vx, delta, ax, k, tire
):
    """m (v̇_y + v_x r) = F_yf cos δ + F_yr, I_z ṙ = l_f F_yf cos δ − l_r F_yr, Ẋ, Ẏ, ψ̇, v̇_x as
    stated, with F_y = tire.force(α, C₀ (F_z/F_z0)^k, μ, F_z) from the tire record's own method."""
    p = paper_plant(cg_height=0.5, tire=tire, stiffness_load_exponent=k, friction=0.7)
    x = state(vy, r, psi, 3.0, -4.0, vx)
    f = derivatives(x, [delta, ax], p)
    out = outputs(x, [delta, ax], p)
    fz0f, fz0r = p.static_normal_loads
    ff = tire.force(
        out.slip_angle_front,
        p.cornering_stiffness_front_axle * (out.normal_load_front_axle / fz0f) ** k,
        0.7,
        out.normal_load_front_axle,
    )
    fr = tire.force(
        out.slip_angle_rear,
        p.cornering_stiffness_rear_axle * (out.normal_load_rear_axle / fz0r) ** k,
        0.7,
        out.normal_load_rear_axle,
    )
    assert out.lateral_force_front_axle == ff and out.lateral_force_rear_axle == fr
    scale = abs(ff) + abs(fr)
    side = ff * math.cos(delta) + fr
    inertial = p.mass * abs(vx * r)
    assert p.mass * (f[0] + vx * r) == pytest.approx(side, abs=8 * EPS * (scale + inertial))
    assert out.lateral_acceleration == pytest.approx(side / p.mass, abs=8 * EPS * scale / p.mass)
    assert p.yaw_inertia * f[1] == pytest.approx(
        p.lf * ff * math.cos(delta) - p.lr * fr, abs=8 * EPS * 2 * scale
    )
    assert f[2] == r and f[5] == ax
    speed = 4 * EPS * (vx + abs(vy))
    assert f[3] == pytest.approx(vx * math.cos(psi) - vy * math.sin(psi), abs=speed)
    assert f[4] == pytest.approx(vx * math.sin(psi) + vy * math.cos(psi), abs=speed)


@given(
    vy=st.floats(-20.0, 20.0),
    r=st.floats(-4.0, 4.0),
    vx=st.floats(-5.0, 45.0),
    delta=st.floats(-0.7, 0.7),
    ax=st.floats(-10.0, 10.0),
    mu=st.floats(0.05, 1.5),
    h=st.floats(0.0, 1.0),
    tire=st.sampled_from([Fiala(), MagicFormula(), MagicFormula(shape=1.9, curvature=-2.0)]),
)
def test_saturating_tires_keep_lateral_acceleration_within_mu_g_at_every_state(
    vy, r, vx, delta, ax, mu, h, tire
):
    """|F_y| ≤ μ F_z per axle and F_zf + F_zr = m g, so |a_y| ≤ μ g whatever the state."""
    p = paper_plant(friction=mu, cg_height=h, tire=tire)
    out = outputs(state(vy, r, 0.3, 0.0, 0.0, vx), [delta, ax], p)
    assert out.friction_use_front_axle <= 1 + 8 * EPS
    assert out.friction_use_rear_axle <= 1 + 8 * EPS
    assert abs(out.lateral_acceleration) <= mu * G * (1 + 8 * EPS)


def test_normal_loads_transfer_with_acceleration():
    p = paper_plant(cg_height=0.5)
    m, l = p.mass, p.wheelbase
    ax = np.array([-4.0, 0.0, 3.0])
    x = np.tile(state(), (3, 1))
    u = np.stack([np.zeros(3), ax], axis=-1)
    out = outputs(x, u, p)
    front, rear = out.normal_load_front_axle, out.normal_load_rear_axle
    np.testing.assert_allclose(front, m * (G * p.lr - ax * 0.5) / l, rtol=1e-15)
    np.testing.assert_allclose(rear, m * (G * p.lf + ax * 0.5) / l, rtol=1e-15)
    np.testing.assert_allclose(
        out.normal_load_front_axle + out.normal_load_rear_axle, m * G, rtol=1e-15
    )
    # braking hard enough lifts the rear axle: its load is 0, not negative, and so is its force
    lifted = outputs(state(vy=0.5, r=0.2), [0.1, -G * p.lf / 0.5 * 1.2], p)
    assert lifted.normal_load_rear_axle == 0.0
    assert lifted.lateral_force_rear_axle == 0.0 and lifted.friction_use_rear_axle == 0.0
    assert lifted.normal_load_front_axle == m * G
    wheelie = outputs(state(vy=0.5, r=0.2), [0.1, G * p.lr / 0.5 * 1.2], p)
    assert wheelie.normal_load_front_axle == 0.0 and wheelie.normal_load_rear_axle == m * G


def test_stiffness_follows_the_load_with_its_exponent():
    base = paper_plant(cg_height=0.5, tire=Linear())
    x, u = state(vy=0.1, r=0.05), [0.02, 3.0]
    for k in (0.0, 0.5, 1.0):
        p = SingleTrackParams(**{**_fields(base), "stiffness_load_exponent": k})
        out = outputs(x, u, p)
        ratio = (out.normal_load_front_axle / p.static_normal_loads[0]) ** k
        c = p.cornering_stiffness_front_axle * ratio
        assert out.lateral_force_front_axle == pytest.approx(c * out.slip_angle_front, rel=1e-14)


def _fields(p: SingleTrackParams) -> dict:
    return {name: getattr(p, name) for name in p.__dataclass_fields__}


def test_batch_equals_rows():
    rng = np.random.default_rng(5)
    x = np.column_stack(
        [
            rng.uniform(-2, 2, 50),
            rng.uniform(-1, 1, 50),
            rng.uniform(-3, 3, 50),
            rng.uniform(-9, 9, 50),
            rng.uniform(-9, 9, 50),
            rng.uniform(0, 30, 50),
        ]
    )
    u = np.column_stack([rng.uniform(-0.5, 0.5, 50), rng.uniform(-3, 3, 50)])
    p = paper_plant(cg_height=0.4)
    batch = derivatives(x, u, p)
    assert batch.shape == (50, 6)
    for i in range(50):
        np.testing.assert_array_equal(batch[i], derivatives(x[i], u[i], p))
    # one input row for all states broadcasts
    tiled = np.tile(u[0], (50, 1))
    np.testing.assert_array_equal(derivatives(x, u[0], p), derivatives(x, tiled, p))


# ---------------------------------------------------------------------------------------------
# The linear limit
# ---------------------------------------------------------------------------------------------


def _linear_bicycle(p: SingleTrackParams, vy, r, vx, delta):
    A, B = dynamic_ab(
        p.mass,
        p.yaw_inertia,
        p.lf,
        p.lr,
        p.cornering_stiffness_front_axle,
        p.cornering_stiffness_rear_axle,
        vx,
    )
    return A @ np.array([vy, r]) + B * delta, np.abs(A) @ np.abs([vy, r]) + np.abs(B * delta)


@given(
    b=bicycle_params(),
    vx=st.floats(1.0, 60.0),
    vy=st.floats(-3.0, 3.0),
    r=st.floats(-1.0, 1.0),
    delta=st.floats(-0.6, 0.6),
)
def test_small_angle_plant_is_the_linear_dynamic_bicycle(b, vx, vy, r, delta):
    """With linear tires, a_x = 0 and small_angle=True the plant is paper eqs. (12)-(14) exactly,
    at any angle (so the flag replaces exactly atan z → z and cos δ → 1, and nothing else)."""
    p = SingleTrackParams.from_bicycle(b, tire=Linear())
    lin, scale = _linear_bicycle(p, vy, r, vx, delta)
    f = derivatives(state(vy, r, 0.0, 0.0, 0.0, vx), [delta, 0.0], p, small_angle=True)
    np.testing.assert_allclose(f[:2], lin, rtol=0, atol=32 * EPS * scale.max())


def _neglected_terms_bound(p: SingleTrackParams, vy, r, vx, delta):
    """Bound on (full − linear) for (v̇_y, ṙ): the terms the linear bicycle drops.

    With z_f = (v_y + l_f r)/v_x, z_r = (v_y − l_r r)/v_x and α_lin = δ − z_f:
    atan z − z = −z³/3 + ..., |·| ≤ |z|³/3; cos δ − 1, |·| ≤ δ²/2; so
    |F_yf cos δ − C_f α_lin| ≤ C_f (|z_f|³/3 + |α_lin| δ²/2) and |F_yr − C_r (−z_r)| ≤ C_r |z_r|³/3.
    """
    zf, zr = (vy + p.lf * r) / vx, (vy - p.lr * r) / vx
    df = p.cornering_stiffness_front_axle * (abs(zf) ** 3 / 3 + abs(delta - zf) * delta**2 / 2)
    dr = p.cornering_stiffness_rear_axle * abs(zr) ** 3 / 3
    return np.array([(df + dr) / p.mass, (p.lf * df + p.lr * dr) / p.yaw_inertia])


@given(
    b=bicycle_params(),
    vx=st.floats(2.0, 60.0),
    vy=st.floats(-1.0, 1.0),
    r=st.floats(-1.0, 1.0),
    delta=st.floats(-1.0, 1.0),
    size=st.floats(1e-4, 0.05),
)
def test_plant_agrees_with_the_linear_bicycle_to_the_neglected_terms(b, vx, vy, r, delta, size):
    """Friction limit lifted (linear tires), small angles (|δ|, |z| ≤ size ≤ 0.05 rad): the
    full plant and dynamic_ab differ by no more than the bound on the dropped terms, O(angle³)
    against derivatives of O(angle)."""
    p = SingleTrackParams.from_bicycle(b, tire=Linear())
    # scale the angles to the drawn size: |δ| ≤ size, |z_f|, |z_r| ≤ size
    zmax = max(abs(vy + p.lf * r), abs(vy - p.lr * r), 1e-300) / vx
    k = size / max(zmax, abs(delta), 1e-300)
    vy, r, delta = vy * k, r * k, delta * k
    lin, scale = _linear_bicycle(p, vy, r, vx, delta)
    f = derivatives(state(vy, r, 0.0, 0.0, 0.0, vx), [delta, 0.0], p)[:2]
    bound = _neglected_terms_bound(p, vy, r, vx, delta)
    assert np.all(np.abs(f - lin) <= bound * (1 + 1e-6) + 64 * EPS * scale.max())


def test_fiala_with_the_friction_limit_lifted_is_the_linear_limit_too():
    """μ → ∞: Fiala's C tan α (1 − |s| + s²/3) → C tan α, which is C α to O(α³)."""
    b = paper_setup().bicycle
    for size in (1e-3, 1e-2):
        vy, r, vx, delta = 0.3 * size * 10, -0.5 * size, 10.0, size
        p = SingleTrackParams.from_bicycle(b, tire=Fiala(), friction=3.0)
        huge = SingleTrackParams.from_bicycle(b, tire=Linear())
        lin, scale = _linear_bicycle(huge, vy, r, vx, delta)
        f = derivatives(state(vy, r, 0.0, 0.0, 0.0, vx), [delta, 0.0], p)[:2]
        out = outputs(state(vy, r, 0.0, 0.0, 0.0, vx), [delta, 0.0], p)
        # extra terms of the tire: C (tan α − α) ≤ C |α|³/3 (1 + α²), and C |tan α| |s|
        extra = []
        for c, a, fz in (
            (b.cornering_stiffness_front_axle, out.slip_angle_front, out.normal_load_front_axle),
            (b.cornering_stiffness_rear_axle, out.slip_angle_rear, out.normal_load_rear_axle),
        ):
            s = c * abs(math.tan(a)) / (3 * p.friction * fz)
            extra.append(c * (abs(a) ** 3 / 3 * (1 + a**2) + abs(math.tan(a)) * s))
        bound = _neglected_terms_bound(huge, vy, r, vx, delta) + np.array(
            [(extra[0] + extra[1]) / b.mass, (b.lf * extra[0] + b.lr * extra[1]) / b.yaw_inertia]
        )
        assert np.all(np.abs(f - lin) <= bound + 64 * EPS * scale.max())


def test_difference_from_the_linear_bicycle_grows_as_the_angle_squared():
    """Relative difference (full − linear) / linear for the angles scaled by ε: O(ε²), so halving
    ε divides it by 4 (to O(ε²) itself); at 0.3 rad it is percent-size."""
    p = paper_plant(tire=Linear())
    vx = 10.0

    def relative(eps):
        vy, r, delta = 0.4 * eps * vx, -0.3 * eps * vx / p.wheelbase, eps
        lin, _ = _linear_bicycle(p, vy, r, vx, delta)
        f = derivatives(state(vy, r, 0.0, 0.0, 0.0, vx), [delta, 0.0], p)[:2]
        return np.abs(f - lin) / np.abs(lin)

    for eps in (0.04, 0.02, 0.01):
        ratio = relative(eps) / relative(eps / 2)
        assert np.all((ratio > 3.8) & (ratio < 4.2)), (eps, ratio)
    assert np.all(relative(0.3) > 1e-2) and np.all(relative(0.01) < 1e-4)


# ---------------------------------------------------------------------------------------------
# Low speed
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("tire", [Linear(), Fiala(), MagicFormula()], ids=repr)
def test_derivatives_are_finite_and_continuously_differentiable_through_standstill(tire):
    """Along v_x ∈ [−2 v₀, 2 v₀] through 0 (and where the front wheel's own speed crosses 0):
    second differences shrink 4× when the step halves — a C¹ function with bounded second
    derivative — where a switch (a jump) or a plain max(|v|, v₀) floor (a kink) shrink 1× or 2×."""
    p = paper_plant(tire=tire)
    v0 = p.regularization_speed

    def second_differences(h):
        vx = np.arange(-2 * v0, 2 * v0 + h / 2, h)
        x = np.stack(
            [
                np.full_like(vx, 0.3),
                np.full_like(vx, 0.4),
                np.zeros_like(vx),
                np.zeros_like(vx),
                np.zeros_like(vx),
                vx,
            ],
            axis=-1,
        )
        f = derivatives(x, [0.5, 0.0], p)
        assert np.all(np.isfinite(f))
        return np.abs(f[2:] - 2 * f[1:-1] + f[:-2]).max(axis=0)

    d1, d2 = second_differences(1e-3), second_differences(5e-4)
    moving = d1 > 0  # ψ̇ = r and v̇_x = a_x do not depend on v_x
    assert np.all(d1[moving] / d2[moving] > 3.5), d1 / np.where(d2 > 0, d2, 1)


def test_a_still_vehicle_stays_still_whatever_the_steering():
    p = paper_plant()
    for delta in (-0.6, 0.0, 0.3):
        assert np.all(derivatives(state(vx=0.0), [delta, 0.0], p) == 0.0)


def test_at_low_speed_the_plant_settles_on_the_kinematic_single_track():
    """Below v₀ the tires hold each wheel on its rolling direction: the steady state is the
    kinematic bicycle (CG reference) r = v_x tan δ / l, v_y = l_r r, up to the slip that
    carries the centripetal force, |α| ≈ m a_y / C per axle, i.e. v_lat ≈ d(v) m a_y / C."""
    p = paper_plant()
    vx, delta = 0.4, 0.3
    sol = solve_ivp(
        lambda t, y: derivatives(y.T, [delta, 0.0], p).T,
        (0.0, 5.0),
        state(vx=vx),
        method="Radau",
        rtol=1e-10,
        atol=1e-12,
        vectorized=True,
    )
    vy, r = sol.y[0, -1], sol.y[1, -1]
    r_kin = vx * math.tan(delta) / p.wheelbase
    v0 = p.regularization_speed
    d = vx + (vx - v0) ** 2 / (2 * v0)
    slip = (
        d
        * p.mass
        * vx
        * r_kin
        / min(p.cornering_stiffness_front_axle, p.cornering_stiffness_rear_axle)
    )
    assert abs(r - r_kin) <= 2 * slip / p.wheelbase
    assert abs(vy - p.lr * r) <= 2 * slip


# ---------------------------------------------------------------------------------------------
# Integrated runs
# ---------------------------------------------------------------------------------------------


def _run(p, vx, delta, t_end, rtol=1e-10):
    """Radau with tight tolerances; vectorised calls make its finite-difference Jacobian cheap."""
    return solve_ivp(
        lambda t, y: derivatives(y.T, [delta, 0.0], p).T,
        (0.0, t_end),
        state(vx=vx),
        method="Radau",
        rtol=rtol,
        atol=rtol,
        dense_output=True,
        vectorized=True,
    )


def test_constant_steer_on_fiala_tires_stays_within_mu_g():
    """20 m/s, 6° step held for 3 s, μ = 0.8: the oversteering paper vehicle saturates and
    spins, and its lateral acceleration never exceeds μ g (+1 % allowed for transients). On
    linear tires the same run demands far more, so the check can fail."""
    mu = 0.8
    p = paper_plant(friction=mu, tire=Fiala())
    sol = _run(p, 20.0, math.radians(6.0), 3.0)
    t = np.union1d(sol.t, np.linspace(0.0, 3.0, 3001))
    ay = outputs(sol.sol(t).T, [math.radians(6.0), 0.0], p).lateral_acceleration
    assert np.abs(ay).max() <= mu * G * 1.01
    assert np.abs(ay).max() >= 0.95 * mu * G  # it did reach the limit
    lin = paper_plant(friction=mu, tire=Linear())
    sol = _run(lin, 20.0, math.radians(6.0), 3.0, rtol=1e-8)
    ay = outputs(sol.y.T, [math.radians(6.0), 0.0], lin).lateral_acceleration
    assert np.abs(ay).max() > 2 * mu * G


@pytest.mark.parametrize("case", ["oversteer", "neutral", "understeer"])
def test_steady_circle_radius_is_the_understeer_gradient_formula(case):
    """Steady turning, linear tires, small angles: yaw balance l_f F_yf = l_r F_yr and lateral
    balance F_yf + F_yr = m v r give F_yf = m v r l_r / l, F_yr = m v r l_f / l; the slip angles
    α_f = δ − (v_y + l_f r)/v, α_r = −(v_y − l_r r)/v give α_f − α_r = δ − l r / v, so

        δ = l r / v + F_yf / C_f − F_yr / C_r = (l + K v²) r / v,  K = (m/l)(l_r/C_f − l_f/C_r),

    and R = v / r = (l + K v²) / δ. On Fiala tires the stiffness at a_y is C (1 − |s|) to
    first order, s = F_y / (3 μ F_z) = a_y / (3 μ g) on both axles, so R moves by
    K v² / (l + K v²) · a_y / (3 μ g); other terms are O(angle²) ~ 1e-5 here."""
    b = paper_setup().bicycle
    c = b.cornering_stiffness_front_axle
    cf, cr = {
        "oversteer": (c, c),
        "neutral": (50000.0, 50000.0 * b.lf / b.lr),
        "understeer": (c, 2.5 * c),
    }[case]
    b = BicycleParams(
        mass=b.mass,
        yaw_inertia=b.yaw_inertia,
        lf=b.lf,
        lr=b.lr,
        cornering_stiffness_front_axle=cf,
        cornering_stiffness_rear_axle=cr,
    )
    mu, v, ay = 0.8, 10.0, 0.3
    K = understeer_gradient(b)
    l = b.wheelbase
    delta = (l + K * v**2) * ay / v**2  # steer for a_y ≈ 0.3 m/s² on a radius ≈ 333 m
    p = SingleTrackParams.from_bicycle(b, friction=mu, tire=Fiala())
    sol = _run(p, v, delta, 30.0)
    y = sol.y[:, -1]
    assert np.abs(derivatives(y, [delta, 0.0], p)[:2]).max() < 1e-9  # steady
    speed = math.hypot(y[5], y[0])
    radius = speed / y[1]
    # the path itself: a circle fitted to the last 10 s of X, Y has that radius
    X, Y = sol.sol(np.linspace(20.0, 30.0, 400))[3:5]
    (xc, yc, c0), *_ = np.linalg.lstsq(
        np.column_stack([2 * X, 2 * Y, np.ones_like(X)]), X**2 + Y**2, rcond=None
    )
    assert math.sqrt(c0 + xc**2 + yc**2) == pytest.approx(radius, rel=1e-6)
    formula = (l + K * v**2) / delta
    softening = K * v**2 / (l + K * v**2) * ay / (3 * mu * G)  # Fiala's first-order shift of R
    assert radius == pytest.approx(formula, rel=1.2 * abs(softening) + 1e-4)
    # and the shift is that softening: what is left is O(s²) + O(angle²), < 1e-4 here
    assert radius == pytest.approx(formula * (1 + softening), rel=1e-4)


# ---------------------------------------------------------------------------------------------
# Parameters, shapes, compilation
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("change", "field", "allowed"),
    [
        ({"mass": -1.0}, "SingleTrackParams.mass", "[10, 100000] kg"),
        ({"friction": 0.0}, "SingleTrackParams.friction", "(0, 3]"),
        ({"friction": float("nan")}, "SingleTrackParams.friction", "(0, 3]"),
        ({"cg_height": -0.1}, "SingleTrackParams.cg_height", "[0, 10) m"),
        ({"stiffness_load_exponent": 2.0}, "SingleTrackParams.stiffness_load_exponent", "[0, 1]"),
        ({"regularization_speed": 0.0}, "SingleTrackParams.regularization_speed", "(0, 10] m/s"),
        ({"gravity": True}, "SingleTrackParams.gravity", "(0, 100] m/s^2"),
        (
            {"tire": "fiala"},
            "SingleTrackParams.tire",
            "one of ('linear', 'fiala', 'magic-formula')",
        ),
    ],
)
def test_bad_parameters_name_field_value_and_range(change, field, allowed):
    with pytest.raises(ParameterError) as err:
        paper_plant(**change)
    value = next(iter(change.values()))
    # a number is shown as the range check shows it, anything else as Python writes it
    assert str(err.value).startswith((f"{field} = {show(value)}", f"{field} = {value!r}"))
    assert allowed in str(err.value)


def test_bad_shapes_are_refused():
    p = paper_plant()
    with pytest.raises(ParameterError, match=r"^x = \(5,\): must be an array whose last axis"):
        derivatives(np.zeros(5), [0.0, 0.0], p)
    with pytest.raises(ParameterError, match=r"^u = \(\): must be"):
        derivatives(state(), 0.0, p)
    with pytest.raises(ParameterError, match="SingleTrackParams record"):
        derivatives(state(), [0.0, 0.0], paper_setup().bicycle)


def test_outputs_are_read_only():
    out = outputs(state(vy=0.1), [0.1, 0.0], paper_plant())
    with pytest.raises(ValueError, match="read-only"):
        out.lateral_acceleration[...] = 0.0


def test_numba_compiles_the_scalar_kernel_and_gives_the_same_numbers():
    """``numba.njit`` compiles the plant's kernel for floats, with a jitted tire kernel passed in
    (one specialisation per tire model and flag, about a second each), and it agrees with numpy
    to a few ulps (libm and LLVM's intrinsics may round transcendental functions differently)."""
    numba = pytest.importorskip("numba")
    rhs = numba.njit(single_track_rhs)
    rng = np.random.default_rng(11)
    # both branches of the kernel, a tire without and one with shape arguments
    cases = [(Fiala(), False), (MagicFormula(shape=1.6, curvature=-0.5), True)]
    for tire, small in cases:
        kernel = numba.njit(type(tire).kernel)
        p = paper_plant(tire=tire, cg_height=0.45, stiffness_load_exponent=0.7)
        for _ in range(25):
            vy, r, psi, vx = (
                rng.uniform(-3, 3),
                rng.uniform(-1, 1),
                rng.uniform(-3, 3),
                rng.uniform(-1, 30),
            )
            delta, ax = rng.uniform(-0.6, 0.6), rng.uniform(-5, 5)
            args = (vy, r, psi, vx, delta, ax, *p.kernel_arguments())
            jit = rhs(*args, kernel, tire.kernel_arguments(), small)
            ref = single_track_rhs(*args, type(tire).kernel, tire.kernel_arguments(), small)
            assert all(isinstance(v, float) for v in jit)
            np.testing.assert_allclose(jit, ref, rtol=1e-13, atol=1e-12)

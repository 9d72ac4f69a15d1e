"""Path following around the heading loop (headingctl.follow): closed forms and contracts."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from headingctl.control import CascadedP, inner_gain_critical
from headingctl.courses import circle, iso3888_2, offset
from headingctl.errors import HeadingctlError, ParameterError
from headingctl.follow import follow, plant_geometry
from headingctl.models.plants import PLANTS
from headingctl.paper import paper_setup
from headingctl.trackers import TRACKERS

SETUP = paper_setup()
L = SETUP.vehicle.wheelbase
KA = inner_gain_critical(SETUP.actuator)
# with the ideal actuator and Kp = 1 the wheel angle is δ = ψ_ref − ψ: a tracker that gives
# ψ_ref = ψ + δ_law then commands its own steering law δ_law at each of its samples
UNIT_P = CascadedP(kp=1.0, inner_gain=1.0)


def test_stanley_on_a_straight_line_decays_as_exp_minus_k_t():
    """Kinematic plant (reference point: the rear axle), ideal actuator, k_s = 0.

    The front axle, l ahead of the rear, moves sideways at ẏ_f = V sin ψ + l ψ̇ cos ψ with
    ψ̇ = V δ / l, so ẏ_f = V (ψ + δ) to second order in the angles. Stanley's δ makes
    ψ + δ = ψ_ref = −atan(k e_f(t_n) / V), held over each tracker sample: ė_f = −k e_f(t_n)
    to second order, e_f(t_n) = e₀ (1 − k T)^n. Against exp(−k t) that differs by the
    hold, k² T t / 2 · exp(−k t) to first order in k T, plus the neglected terms of
    relative size (k e₀ / V)² (atan and sin to third order): the tolerance is their sum.
    """
    V, k, e0, rate = 5.0, 1.0, 0.05, 500.0
    T = 1.0 / rate
    r = follow(
        SETUP,
        offset(e0, length=30.0),
        speed=V,
        controller=UNIT_P,
        plant="kinematic",
        actuator="ideal",
        tracker="stanley",
        tracker_options={"gain": k, "softening": 0.0},
        tracker_rate=rate,
        duration=2.0,
    )
    ef = r.y + L * np.sin(r.heading)  # the front axle's offset from the path (the X axis)
    t = r.time
    closed = np.exp(-k * t)
    tol = k * k * T * t / 2 * closed + (k * e0 / V) ** 2
    assert r.time[-1] == pytest.approx(2.0)
    assert np.all(np.abs(ef / e0 - closed) <= tol)
    # and the hold is what makes the difference: the discrete closed form is closer still
    at = np.searchsorted(t, r.tracker_time)
    n = np.round(r.tracker_time / T)
    assert np.max(np.abs(ef[at] / e0 - (1 - k * T) ** n)) < (k * e0 / V) ** 2


def test_pure_pursuit_on_a_circle_settles_at_the_steering_angle_of_its_geometry():
    """Kinematic plant, ideal actuator, a P heading loop of gain Kp, pure pursuit at rate 1/T.

    Steady state: the rear axle P runs on a circle of radius R_v about the path circle's
    centre C, heading along its tangent. The goal point G lies on the path circle (radius R)
    at |PG| = L_d = L0 + k V; the angle between PC and PG is 90° − η (η from the heading
    to G), so R² = R_v² + L_d² − 2 R_v L_d sin η:

        sin η = (R_v² + L_d² − R²) / (2 R_v L_d).

    The loop: at each sample ψ_ref = ψ + η, then δ = Kp (ψ_ref − ψ) and ψ̇ = V δ / l, so
    over the sample u = ψ − ψ_n obeys u̇ = a (η − u), a = V Kp / l: the heading turns by
    η (1 − e^{−aT}) per sample, which on the circle is V T / R_v:

        η (1 − e^{−aT}) / T = V / R_v.

    The two fix R_v and η; the steering angle at each sample is Kp η. The only neglected
    term: between samples the curvature is not constant, so the samples' circle and the
    heading there differ from the arc's by relative O(a T · V T / R) ≈ 2e-4 (the
    tolerance). Without the loop's dynamics (δ = atan(l/R) on the path itself) the angle
    would be 0.128 rad, 2 % off.
    """
    V, R, kp, T = 4.0, 15.0, 1.0, 0.02
    pp = TRACKERS["pure-pursuit"]
    Ld = pp.lookahead_base + pp.lookahead_gain * V
    a = V * kp / L

    def sin_eta(rv: float) -> float:
        return (rv**2 + Ld**2 - R**2) / (2 * rv * Ld)

    rv = brentq(
        lambda rv: math.asin(sin_eta(rv)) * (1 - math.exp(-a * T)) / T - V / rv,
        R - 1.0,
        R + 1.0,
        xtol=1e-14,
    )
    eta = math.asin(sin_eta(rv))
    r = follow(
        SETUP,
        circle(R),
        speed=V,
        controller=CascadedP(kp=kp, inner_gain=1.0),
        plant="kinematic",
        actuator="ideal",
        tracker="pure-pursuit",
        tracker_rate=1 / T,
        duration=15.0,
    )
    samples = np.searchsorted(r.time, r.tracker_time)
    late = samples[r.tracker_time > 10.0]
    assert late.size > 200
    tol = 2 * a * T * V * T / R
    np.testing.assert_allclose(r.steering_angle[late], kp * eta, rtol=tol)
    radius = np.hypot(r.x[late], r.y[late] - R)  # the circle's centre is (0, R)
    np.testing.assert_allclose(radius, rv, rtol=tol)
    assert abs(kp * eta - math.atan(L / R)) > 10 * tol * kp * eta


@pytest.mark.parametrize("name", TRACKERS.names())
def test_a_straight_path_with_zero_offset_gives_zero_error_to_rounding(name):
    r = follow(
        SETUP,
        offset(0.0, length=20.0),
        speed=10.0,
        controller=CascadedP(kp=1.2, inner_gain=KA, yaw_rate_gain=0.2),
        tracker=name,
    )
    m = r.metrics
    assert m.completed and not m.lost and m.passed is None
    assert m.max_cross_track_error < 1e-12 and m.max_heading_error < 1e-12
    assert m.peak_steering_angle < 1e-12
    assert r.x[-1] >= 20.0 and m.completion_time == pytest.approx(2.0, abs=0.02)


def test_every_plant_and_a_digital_loop_follow_a_circle():
    """A loose check of the wiring: each plant, the motor, continuous and digital heading
    loop, holds a 20 m circle at 6 m/s within 0.5 m (pure pursuit's steady error there is a
    few tenths: its goal point lies inside the curve)."""
    ctrl = CascadedP(kp=1.2, inner_gain=KA, yaw_rate_gain=0.2)
    for plant, rate in (("dynamic", None), ("nonlinear", None), ("kinematic", 100.0)):
        r = follow(
            SETUP,
            "circle:20",
            speed=6.0,
            controller=ctrl,
            plant=plant,
            sample_rate=rate,
            duration=8.0,
        )
        late = r.time > 5.0
        assert np.max(np.abs(r.cross_track_error[late])) < 0.5, plant
        assert r.inputs["reference_point"] == getattr(PLANTS[plant], "reference_point", "cg")
    assert not r.time.flags.writeable and not r.cross_track_error.flags.writeable


def test_the_kinematic_plant_is_followed_from_its_rear_axle():
    g = plant_geometry(PLANTS["kinematic"], SETUP.vehicle)
    assert (g.lf, g.lr) == (pytest.approx(L), 0.0)
    g = plant_geometry(PLANTS["dynamic"], SETUP.vehicle)
    assert (g.lf, g.lr) == (SETUP.vehicle.lf, SETUP.vehicle.lr)


def test_iso_course_verdict_and_json_record():
    course = iso3888_2(1.5)
    r = follow(
        SETUP,
        course,
        speed=8.0,
        controller=CascadedP(kp=1.2, inner_gain=KA, yaw_rate_gain=0.2),
        vehicle_width=1.5,
    )
    m = r.metrics
    assert isinstance(m.passed, bool) and m.completed
    assert m.passed == (m.first_cone_hit is None and m.first_lane_exit is None)
    assert r.footprint.width == 1.5
    assert set(m.as_dict()) >= {
        "passed",
        "max_cross_track_error",
        "rms_cross_track_error",
        "peak_lateral_acceleration",
        "first_cone_hit",
    }


def test_bad_input_names_what_is_wrong():
    ctrl = CascadedP(kp=1.0, inner_gain=KA)
    with pytest.raises(HeadingctlError, match=r"iso3888-2 is laid out from the vehicle's"):
        follow(SETUP, "iso3888-2", speed=5.0, controller=ctrl)
    with pytest.raises(ParameterError, match="tracker_rate"):
        follow(SETUP, "circle:20", speed=5.0, controller=ctrl, tracker_rate=30.0)
    with pytest.raises(ParameterError, match="one of pure-pursuit, stanley, heading-xte"):
        follow(SETUP, "circle:20", speed=5.0, controller=ctrl, tracker="lqr")
    with pytest.raises(HeadingctlError, match="gains"):
        follow(SETUP, "circle:20", speed=5.0)

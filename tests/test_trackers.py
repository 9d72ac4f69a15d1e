"""Trackers: closed forms of pure pursuit, Stanley and heading-plus-cross-track, the registry."""

from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from headingctl import trackers
from headingctl.courses import circle, offset
from headingctl.errors import ParameterError
from headingctl.paths import Path
from headingctl.trackers import (
    TRACKERS,
    Geometry,
    HeadingXte,
    PurePursuit,
    Stanley,
    TrackerCommand,
    make_tracker,
    param,
)

GEOMETRY = Geometry(lf=1.31, lr=0.62)  # the paper's vehicle, pose at the CG


# ------------------------------------------------------------------ pure pursuit
@pytest.mark.parametrize("direction", ["left", "right"])
@pytest.mark.parametrize("speed", [0.0, 5.0, 15.0])
@pytest.mark.parametrize("theta", [0.0, 1.3, 4.4])
def test_pure_pursuit_on_a_circle_steers_the_circles_kinematic_angle(direction, speed, theta):
    # Rear axle on the circle, heading along it. The goal point is on the circle at chord
    # L_d from the rear axle; the chord–tangent angle is half the arc's central angle, so
    # sin η = L_d / (2R), and δ = atan(2 l sin η / L_d) = atan(l / R): the steady angle of a
    # kinematic bicycle on radius R, whatever the lookahead. The path is within 2e-11 m of
    # the circle and the goal point is solved to 1e-13 m; δ's sensitivity to the goal
    # point is about l / L_d² < 1 per m, so 1e-9 rad covers it.
    R = 20.0
    sign = 1.0 if direction == "left" else -1.0
    path = circle(R, direction=direction).path
    l, lr = GEOMETRY.wheelbase, GEOMETRY.lr
    psi = sign * theta
    xr, yr = R * math.sin(theta), sign * R * (1 - math.cos(theta))
    x, y = xr + lr * math.cos(psi), yr + lr * math.sin(psi)
    tr = PurePursuit(lookahead_base=2.0, lookahead_gain=0.3)
    cmd = tr.command(path, x, y, psi, speed, geometry=GEOMETRY)
    ld = 2.0 + 0.3 * speed
    assert cmd.steering == pytest.approx(sign * math.atan(l / R), abs=1e-9)
    assert cmd.heading_ref - psi == pytest.approx(sign * math.asin(ld / (2 * R)), abs=1e-9)
    assert abs(cmd.cross_track_error) < 1e-9


def test_pure_pursuit_aims_at_the_path_when_off_it():
    # 1 m left of a straight path: the goal point at L_d = 5 m from the rear axle on the
    # path is at angle η = −asin(1/5): ψ_ref = ψ + η, δ = atan(2 l sin η / L_d).
    path = offset(0.0, length=200.0).path
    l = GEOMETRY.wheelbase
    cmd = PurePursuit(lookahead_base=5.0, lookahead_gain=0.0).command(
        path, 10.0 + GEOMETRY.lr, 1.0, 0.0, 8.0, geometry=GEOMETRY
    )
    eta = -math.asin(1 / 5)
    assert cmd.heading_ref == pytest.approx(eta, abs=1e-12)
    assert cmd.steering == pytest.approx(math.atan(2 * l * math.sin(eta) / 5.0), abs=1e-12)
    assert cmd.cross_track_error == pytest.approx(1.0, abs=1e-12)


# ------------------------------------------------------------------ on the path: no correction
@pytest.mark.parametrize("name", sorted(TRACKERS.names()))
def test_on_a_straight_path_with_zero_offset_there_is_nothing_to_correct(name):
    # A straight path at 0.7 rad through (1, 2); the vehicle on it, aligned: every point
    # the laws use (rear axle, CG, front axle) is on the path. ψ_ref = ψ_path and δ = 0
    # to rounding (coordinates of ~100 m carry errors of ~1e-14 m).
    a = 0.7
    path = Path.from_waypoints([1.0, 1.0 + 200 * math.cos(a)], [2.0, 2.0 + 200 * math.sin(a)])
    x, y = 1.0 + 60 * math.cos(a), 2.0 + 60 * math.sin(a)
    cmd = TRACKERS[name].command(path, x, y, a, 12.0, geometry=GEOMETRY)
    assert isinstance(cmd, TrackerCommand)
    assert abs(cmd.heading_ref - a) < 1e-12
    assert cmd.steering is None or abs(cmd.steering) < 1e-12
    assert abs(cmd.cross_track_error) < 1e-12


@pytest.mark.parametrize("name", sorted(TRACKERS.names()))
def test_left_of_the_path_every_law_turns_right(name):
    path = offset(0.0, length=200.0).path
    cmd = TRACKERS[name].command(path, 20.0, 0.5, 0.0, 10.0, geometry=GEOMETRY)
    assert cmd.cross_track_error > 0
    assert cmd.heading_ref < 0
    assert cmd.steering is None or cmd.steering < 0


@pytest.mark.parametrize("name", sorted(TRACKERS.names()))
def test_heading_reference_stays_within_pi_of_an_unwrapped_heading(name):
    path = offset(0.0, length=200.0).path
    psi = 10 * math.pi + 0.1  # five turns already driven
    cmd = TRACKERS[name].command(path, 20.0, 0.5, psi, 10.0, geometry=GEOMETRY)
    assert abs(cmd.heading_ref - psi) < math.pi


# ------------------------------------------------------------------ Stanley: exp(−k t)
def _stanley_run(gain: float, softening: float, speed: float, e0: float, duration: float):
    # Kinematic bicycle, pose at the rear axle (lr = 0, lf = l), ideal steering δ = law.
    l = GEOMETRY.wheelbase
    geo = Geometry(lf=l, lr=0.0)
    path = offset(0.0, length=300.0).path
    law = Stanley(gain=gain, softening=softening)

    def rhs(_t, z):
        x, y, psi = z
        d = law.command(path, x, y, psi, speed, geometry=geo).steering
        return [speed * math.cos(psi), speed * math.sin(psi), speed * math.tan(d) / l]

    t = np.linspace(0.0, duration, 400)
    sol = solve_ivp(
        rhs, (0.0, duration), [0.0, e0, 0.0], t_eval=t, rtol=1e-10, atol=1e-13, method="DOP853"
    )
    assert sol.success
    _x, y, psi = sol.y
    ef = y + l * np.sin(psi)  # the front axle's cross-track error (path: y = 0)
    delta = np.array([law.command(path, *z, speed, geometry=geo).steering for z in sol.y.T])
    return t, ef, delta


@pytest.mark.parametrize("softening", [0.0, 0.5])
def test_stanley_on_a_straight_line_decays_at_k_v_over_ks_plus_v(softening):
    # Front axle: p_f = p + l t(ψ), so ṗ_f = (V / cos δ) t(ψ + δ) (kinematic bicycle).
    # With ψ_path = 0 the law makes ψ + δ = −atan(q), q = k e_f / (k_s + V), hence
    #   ė_f = −(V / cos δ) q / √(1 + q²) = −λ f e_f,  λ = k V / (k_s + V),
    #   f = 1 / (cos δ √(1 + q²)) ∈ [1/√(1 + q0²), 1/cos δ_max]   (|q| ≤ q0: e_f decays).
    # So |ln(e_f/e0) + λ t| ≤ λ ε t with ε = max(1/cos δ_max − 1, 1 − 1/√(1 + q0²)) —
    # about 5e-5 here — plus the integration error (rtol 1e-10). For k_s = 0, λ = k:
    # e_f = e0 exp(−k t); for k_s > 0 the rate is k V/(k_s + V), ≈ k only for k_s ≪ V.
    k, v, e0 = 1.0, 10.0, 0.05
    lam = k * v / (softening + v)
    t, ef, delta = _stanley_run(k, softening, v, e0, 5.0 / lam)
    q0 = k * e0 / (softening + v)
    eps = max(1 / math.cos(np.max(np.abs(delta))) - 1, 1 - 1 / math.sqrt(1 + q0**2))
    assert eps < 1e-4
    err = np.abs(np.log(ef / e0) + lam * t)
    assert np.all(err <= lam * eps * t + 1e-8)
    if softening > 0:  # the softening's factor is seen: exp(−k t) is off by far more
        assert np.max(np.abs(np.log(ef / e0) + k * t)) > 100 * np.max(lam * eps * t)


# ------------------------------------------------------------------ heading-xte: exp(−k t)
def test_heading_xte_with_the_heading_held_decays_at_rate_k():
    # Heading held at ψ_ref (an ideal heading loop) on the path y = 0:
    #   ė = V sin(ψ_ref) = −V sin(atan(k e / V)) = −k e / √(1 + (k e/V)²),
    # linearised ė = −k e, e = e0 exp(−k t); the factor 1/√(1 + (ke/V)²) ∈ [1/√(1+q0²), 1]
    # bounds |ln(e/e0) + k t| ≤ k t (1 − 1/√(1 + q0²)), q0 = k e0 / V.
    k, v, e0 = 0.8, 6.0, 0.2
    path = offset(0.0, length=300.0).path
    law = HeadingXte(gain=k, min_speed=1.0)

    def rhs(_t, z):
        ref = law.command(path, z[0], z[1], 0.0, v, geometry=GEOMETRY).heading_ref
        return [v * math.cos(ref), v * math.sin(ref)]

    t = np.linspace(0.0, 6.0 / k, 300)
    sol = solve_ivp(rhs, (0.0, t[-1]), [0.0, e0], t_eval=t, rtol=1e-10, atol=1e-13, method="DOP853")
    e = sol.y[1]
    q0 = k * e0 / v
    bound = k * t * (1 - 1 / math.sqrt(1 + q0**2)) + 1e-8
    assert np.all(np.abs(np.log(e / e0) + k * t) <= bound)


def test_heading_xte_at_standstill_uses_the_floor_speed():
    path = offset(0.0, length=100.0).path
    law = HeadingXte(gain=0.5, min_speed=2.0)
    at0 = law.command(path, 10.0, 1.0, 0.0, 0.0, geometry=GEOMETRY).heading_ref
    assert at0 == pytest.approx(-math.atan(0.5 * 1.0 / 2.0), abs=1e-12)
    slow = law.command(path, 10.0, 1.0, 0.0, 1.5, geometry=GEOMETRY).heading_ref
    assert slow == at0  # below V_min the law acts as if at V_min: continuous, finite
    # Stanley at standstill without softening is still defined
    cmd = Stanley(gain=1.0, softening=0.0).command(path, 10.0, 1.0, 0.0, 0.0, geometry=GEOMETRY)
    assert cmd.steering == pytest.approx(-math.pi / 2, abs=1e-12)


# ------------------------------------------------------------------ the registry
def test_every_registered_tracker_has_documented_valid_defaults():
    for tracker in TRACKERS:
        cls, name = type(tracker), tracker.name
        assert cls.name == name
        d = cls().describe()
        assert d["name"] == name
        for f in dataclasses.fields(cls):
            info = d["parameters"][f.name]
            assert info["value"] == f.default and info["unit"] and info["doc"]
            assert info["range"].startswith("a finite number")
            with pytest.raises(ParameterError, match=rf"{cls.__name__}\.{f.name} = -1"):
                cls(**{f.name: -1.0})


def test_make_tracker_refuses_unknown_names_and_options():
    assert make_tracker("stanley", {"gain": 2.0}) == Stanley(gain=2.0)
    with pytest.raises(ParameterError, match="one of pure-pursuit, stanley, heading-xte"):
        make_tracker("lqr")
    with pytest.raises(ParameterError, match="one of gain, softening"):
        make_tracker("stanley", {"lookahead_base": 3.0})


def test_a_new_tracker_is_one_class_and_one_registry_line(monkeypatch):
    @dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
    class PathHeading(trackers.Described):
        """Follow the path's heading only (a toy)."""

        name: ClassVar[str] = "path-heading"
        bias: float = param(0.0, "rad", "added to the heading", ge=-1, le=1)

        def command(self, path, x, y, psi, speed, *, geometry, near=None):
            c = path.closest(x, y, near=near)
            return TrackerCommand(c.heading + self.bias, None, c.s, c.e, c.heading)

    monkeypatch.setattr(TRACKERS, "_items", dict(TRACKERS._items))  # undone after the test
    TRACKERS.add(PathHeading())
    t = make_tracker("path-heading", {"bias": 0.1})
    cmd = t.command(offset(0.0).path, 5.0, 1.0, 0.0, 3.0, geometry=GEOMETRY)
    assert cmd.heading_ref == pytest.approx(0.1)
    assert t.describe()["parameters"]["bias"]["range"] == "a finite number in [-1, 1] rad"


def test_speed_and_geometry_are_checked():
    path = offset(0.0).path
    with pytest.raises(ParameterError, match=r"speed = -1.*>= 0 m/s"):
        Stanley().command(path, 0.0, 0.0, 0.0, -1.0, geometry=GEOMETRY)
    with pytest.raises(ParameterError, match=r"Geometry.lf = 0"):
        Geometry(lf=0.0, lr=1.0)
    assert Geometry.of(GEOMETRY).wheelbase == pytest.approx(1.93)

"""Courses: the ISO lane changes against the standards' tables, the footprint check, the rest."""

from __future__ import annotations

import math

import numpy as np
import pytest

from headingctl.courses import (
    Footprint,
    circle,
    course_from_spec,
    figure_eight,
    iso3888_1,
    iso3888_2,
    offset,
    sine,
)
from headingctl.errors import ParameterError
from headingctl.paths import PathError

# ------------------------------------------------------------------ the standards' tables
# ISO 3888-2:2011, Passenger cars — Test track for a severe lane-change manoeuvre —
# Part 2: Obstacle avoidance, Table 1 (total length 61 m): section lengths 12, 13.5, 11,
# 12.5, 12 m; lane widths 1.1 W + 0.25 m (section 1), W + 1 m (section 3, offset 1 m),
# 1.3 W + 0.25 m but at least 3 m (section 5); sections 2 and 4 have no lane.
# The widths below are worked out by hand for each W.
ISO3888_2 = {
    1.6: [(12.0, 2.01), (13.5, None), (11.0, 2.6), (12.5, None), (12.0, 3.0)],
    1.85: [(12.0, 2.285), (13.5, None), (11.0, 2.85), (12.5, None), (12.0, 3.0)],
    # a vehicle wide enough for 1.3 W + 0.25 m to exceed the 3 m floor
    2.4: [(12.0, 2.89), (13.5, None), (11.0, 3.4), (12.5, None), (12.0, 3.37)],
}
# ISO 3888-1:1999, Passenger cars — Test track for a severe lane-change manoeuvre —
# Part 1: Double lane-change, Table 1 (110 m): 15, 30, 25, 25, 15 m; lane widths
# 1.1 W + 0.25 m, 1.2 W + 0.25 m (section 3, lane offset 3.5 m), 1.3 W + 0.25 m.
ISO3888_1 = {
    1.6: [(15.0, 2.01), (30.0, None), (25.0, 2.17), (25.0, None), (15.0, 2.33)],
    1.85: [(15.0, 2.285), (30.0, None), (25.0, 2.47), (25.0, None), (15.0, 2.655)],
}


def _table(course):
    return [(s.length, s.width) for s in course.sections]


@pytest.mark.parametrize("width", sorted(ISO3888_2))
def test_iso3888_2_sections_are_the_standards_table(width):
    c = iso3888_2(width)
    assert c.length == 61.0 and c.sections[0].start == 0.0 and c.sections[-1].end == 61.0
    for (length, w), (want_len, want_w) in zip(_table(c), ISO3888_2[width], strict=True):
        assert length == pytest.approx(want_len, abs=1e-12)
        assert (w is None) == (want_w is None)
        if w is not None:
            assert w == pytest.approx(want_w, abs=1e-12)
    lane1, lane3, lane5 = (c.sections[i].limits for i in (0, 2, 4))
    assert c.sections[0].lane_center == 0.0
    assert lane3[0] - lane1[1] == pytest.approx(1.0, abs=1e-12)  # 1 m offset, limit to limit
    assert lane5[0] == pytest.approx(lane1[0], abs=1e-12)  # exit lane's outer limit in line


@pytest.mark.parametrize("width", sorted(ISO3888_1))
def test_iso3888_1_sections_are_the_standards_table(width):
    c = iso3888_1(width)
    assert c.length == 110.0 and c.sections[-1].end == 110.0
    for (length, w), (want_len, want_w) in zip(_table(c), ISO3888_1[width], strict=True):
        assert length == pytest.approx(want_len, abs=1e-12)
        assert (w is None) == (want_w is None)
        if w is not None:
            assert w == pytest.approx(want_w, abs=1e-12)
    lane1, lane3, lane5 = (c.sections[i].limits for i in (0, 2, 4))
    assert lane3[0] - lane1[0] == pytest.approx(3.5, abs=1e-12)  # lane offset 3.5 m
    assert lane5[0] == pytest.approx(lane1[0], abs=1e-12)


def test_a_right_hand_lane_change_mirrors_the_course():
    left, right = iso3888_2(1.8), iso3888_2(1.8, direction="right")
    for a, b in zip(left.sections, right.sections, strict=True):
        assert (a.lane_center is None) == (b.lane_center is None)
        if a.lane_center is not None:
            assert b.lane_center == pytest.approx(-a.lane_center, abs=1e-12)
    assert np.allclose(right.path.y, -left.path.y, atol=1e-12)


def test_course_record_as_the_json_gives_it():
    d = iso3888_2(1.85).to_dict()
    assert set(d) == {"name", "length", "sections"} and d["name"] == "iso3888-2"
    assert d["sections"][1] == {"start": 12.0, "end": 25.5, "lane_center": None, "width": None}
    assert set(d["sections"][2]) == {"start", "end", "lane_center", "width"}


@pytest.mark.parametrize("build", [iso3888_1, iso3888_2])
def test_cones_are_tangent_to_the_lane_limits_and_close_the_lane_ends(build):
    c = build(1.85, cone_spacing=3.0, cone_radius=0.15)
    for k, sec in enumerate(c.sections):
        cones = [q for q in c.cones if q.section == k]
        if not sec.gated:
            assert cones == []
            continue
        right, left = sec.limits
        for side, y in (("left", left + 0.15), ("right", right - 0.15)):
            xs = sorted(q.x for q in cones if q.side == side)
            assert all(q.y == pytest.approx(y, abs=1e-12) for q in cones if q.side == side)
            assert xs[0] == sec.start and xs[-1] == pytest.approx(sec.end, abs=1e-12)
            assert np.max(np.diff(xs)) <= 3.0 + 1e-12
            assert len(xs) == math.ceil(sec.length / 3.0) + 1


@pytest.mark.parametrize("build", [iso3888_1, iso3888_2])
def test_reference_path_holds_each_lane_centre_and_is_c2(build):
    c = build(1.85)
    p = c.path
    assert p.at(0.0).x == pytest.approx(-20.0) and c.start.x == -20.0
    for sec in c.sections:
        if not sec.gated:
            continue
        s = p.s[(p.x >= sec.start) & (p.x <= sec.end)]
        pt = p.at(s)
        assert np.max(np.abs(pt.y - sec.lane_center)) < 1e-12
        assert np.max(np.abs(pt.heading)) < 1e-12 and np.max(np.abs(pt.curvature)) < 1e-12
    # continuous curvature: between samples κ changes by no more than max|dκ/ds| · h,
    # dκ/ds ≈ y''' = rise · S'''(u)/span³ with |S'''| <= 60 on the smoothstep
    spans = [
        (b.start - a.end, b.lane_center - a.lane_center)
        for a, b in zip(c.sections[::2], c.sections[2::2], strict=False)
    ]
    kprime = max(60 * abs(rise) / span**3 for span, rise in spans)
    assert np.max(np.abs(np.diff(p.curvature))) <= 1.2 * kprime * p.spacing


# ------------------------------------------------------------------ the footprint check
def _straight_run(x0: float, y0: float, speed: float, duration: float, dt: float = 0.01):
    t = np.arange(0.0, duration, dt)
    return t, x0 + speed * t, np.full_like(t, y0), np.zeros_like(t)


def test_driving_the_lane_centres_passes():
    for build in (iso3888_1, iso3888_2):
        c = build(1.85)
        s = np.arange(0.0, c.path.length, 0.2)
        pt = c.path.at(s)
        r = c.check_footprint(Footprint(length=4.0, width=1.85), s / 10.0, pt.x, pt.y, pt.heading)
        assert r.passed and r.completed
        assert r.first_cone_hit is None and r.first_lane_exit is None and r.cones_hit == ()


def test_driving_straight_on_misses_lane_3_and_fails():
    # Straight along y = 0 at 10 m/s from x = -20 m: the 4 m long body's front reaches
    # lane 3 (x = 25.5 m, entirely left of it) at t = (25.5 - 2 + 20)/10 = 4.35 s; its
    # right limit is then w1/2 + 1 = 2.1425 m left of the body's left side at 0.925 m, so
    # no cone is touched, but the lane is missed: an exit to the right by 2.1425 + 0.925.
    c = iso3888_2(1.85)
    fp = Footprint(length=4.0, width=1.85)
    r = c.check_footprint(fp, *_straight_run(-20.0, 0.0, 10.0, 12.0))
    assert not r.passed and r.completed and r.first_cone_hit is None
    ex = r.first_lane_exit
    assert ex.section == 2 and ex.side == "right"
    step = c.cone_radius / 2 / 10.0  # the check's sub-step in time
    assert 4.35 - step <= ex.time <= 4.35 + 1e-12
    assert ex.excursion == pytest.approx(2.1425 + 0.925, abs=1e-9)


def test_first_cone_hit_is_found_at_the_closed_form_instant():
    # Driving along lane 1's left limit, the body overlaps the first left cone (centre at
    # x = 0, r = 0.15 m outside the limit) as soon as its front reaches x = -r:
    # t = (-0.15 - 2 - (-20))/10 = 1.785 s, known to within one sub-step (r/2 of travel).
    c = iso3888_2(1.85)
    left = c.sections[0].limits[1]
    r = c.check_footprint(Footprint(length=4.0, width=1.85), *_straight_run(-20.0, left, 10.0, 6.0))
    hit = r.first_cone_hit
    assert not r.passed and hit is not None
    assert (hit.cone.x, hit.cone.side, hit.cone.section) == (0.0, "left", 0)
    assert c.cones[hit.cone_index] == hit.cone
    step = c.cone_radius / 2 / 10.0
    assert 1.785 - 1e-9 <= hit.time <= 1.785 + step
    assert hit.x == pytest.approx(-20.0 + 10.0 * hit.time, abs=1e-9)
    # every left cone of lane 1 is touched, in order along x
    lane1_left = [k for k, q in enumerate(c.cones) if q.section == 0 and q.side == "left"]
    assert list(r.cones_hit[: len(lane1_left)]) == lane1_left


def test_a_cone_cannot_slip_between_two_far_apart_poses():
    # Two poses 8 m apart straddle the first left cone; the sub-steps still find it.
    c = iso3888_2(1.85)
    left = c.sections[0].limits[1]
    r = c.check_footprint(
        Footprint(length=4.0, width=1.85), [0.0, 0.8], [-4.0, 4.0], [left, left], [0.0, 0.0]
    )
    assert r.first_cone_hit is not None and r.first_cone_hit.cone.x == 0.0


def test_a_run_that_stops_short_is_not_completed():
    c = iso3888_2(1.85)
    s = np.arange(0.0, 60.0, 0.2)  # the path starts 20 m before the entry: ends at x = 40
    pt = c.path.at(s)
    r = c.check_footprint(Footprint(length=4.0, width=1.85), s / 10, pt.x, pt.y, pt.heading)
    assert not r.completed and not r.passed and r.first_lane_exit is None


def test_footprint_needs_a_course_with_lanes():
    with pytest.raises(PathError, match="no lanes"):
        circle(10.0).check_footprint(Footprint(length=4, width=2), [0], [0], [0], [0])


# ------------------------------------------------------------------ the other courses
def test_circle_has_constant_curvature_and_closes():
    for direction, sign in (("left", 1.0), ("right", -1.0)):
        c = circle(20.0, direction=direction)
        assert c.path.closed and c.length == pytest.approx(2 * math.pi * 20.0, rel=1e-12)
        assert np.allclose(c.path.curvature, sign / 20.0, rtol=0, atol=1e-12)
        assert c.path.turning == pytest.approx(sign * 2 * math.pi, abs=1e-12)
        assert (c.start.x, c.start.y, c.start.heading) == (0.0, 0.0, 0.0)


def test_figure_eight_crosses_itself_with_tightest_radius_r():
    c = figure_eight(10.0)
    p = c.path
    assert p.closed and p.turning == pytest.approx(0.0, abs=1e-12)
    # the tightest radius is at the lobes' ends, maybe between samples: near an end
    # κ = 3 r/a² ≈ 3/a − 3 s²/a³ (a = 3R), so the samples' largest κ is below 1/R by at most
    # ½ κ'' (h/2)², a fraction h²/(4a²) of it
    a, h = 30.0, p.spacing
    kmax = np.max(np.abs(p.curvature))
    assert 0 <= 1 / 10.0 - kmax <= 1.1 * h**2 / (4 * a**2) / 10.0
    half = p.at(p.length / 2)
    assert math.hypot(half.x, half.y) < 1e-9  # back through the origin at s = L/2
    # at right angles to the first pass, straight there
    assert abs(math.cos(half.heading - p.heading[0])) < 1e-9 and abs(half.curvature) < 1e-9
    assert p.heading[0] == pytest.approx(0.0, abs=1e-12)


def test_sine_and_offset_courses():
    A, L = 1.5, 30.0
    c = sine(A, L)
    p = c.path
    assert np.max(np.abs(p.y - A * np.sin(2 * math.pi * p.x / L))) < 1e-12
    k = 2 * math.pi / L
    # at a peak (δ from it) κ = A k² sin / (1 + (A k cos)²)^1.5 ≈ A k² (1 − (k²/2 + 1.5 A²k⁴) δ²)
    # and the nearest sample is within δ = h/2 of it
    kmax = np.max(np.abs(p.curvature))
    deficit = (k**2 / 2 + 1.5 * A**2 * k**4) * (p.spacing / 2) ** 2
    assert 0 <= A * k * k - kmax <= A * k * k * deficit
    assert c.start.heading == pytest.approx(math.atan(A * k))
    o = offset(-2.5)
    assert (o.start.y, o.path.closest(o.start.x, o.start.y).e) == (-2.5, -2.5)


def test_course_specs():
    assert course_from_spec("circle:20").length == pytest.approx(2 * math.pi * 20)
    assert course_from_spec(" offset:1.5 ").start.y == 1.5
    assert course_from_spec("iso3888-1", vehicle_width=1.6).length == 110.0
    for spec, what in (
        ("oval:3", "one of"),
        ("circle", "circle:R"),
        ("sine:1", "sine:A,L"),
        ("circle:abc", "'abc'"),
        ("circle:-3", "circle radius R = -3"),
        ("iso3888-2", "vehicle width"),
    ):
        with pytest.raises(ParameterError, match=what):
            course_from_spec(spec)


def test_bad_widths_are_refused_with_the_range():
    with pytest.raises(ParameterError, match=r"vehicle_width = -1.*\(0, 5\] m"):
        iso3888_2(-1.0)
    with pytest.raises(ParameterError, match="direction"):
        iso3888_1(1.8, direction="up")

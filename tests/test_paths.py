"""Paths: nearest point, interpolation, waypoint files and the drivability checks."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from headingctl.courses import circle, figure_eight
from headingctl.errors import ParameterError
from headingctl.fileio import FileAccessError
from headingctl.paths import Path, PathError, PathWarning, check_drivable
from headingctl.units import DEG, GRAVITY


def _circle(radius: float, spacing: float = 0.05) -> Path:
    return circle(radius, spacing=spacing).path


def _write(tmp_path, text: str, name: str = "wp.csv", bom: bool = False):
    p = tmp_path / name
    p.write_bytes((b"\xef\xbb\xbf" if bom else b"") + text.encode("utf-8"))
    return p


# ------------------------------------------------------------------ nearest point
@pytest.mark.parametrize("r", [15.0, 20.0, 26.0])
@pytest.mark.parametrize("theta", [0.0, 0.4, 2.5, 4.0, 6.1])
def test_closest_on_a_circle_is_the_radial_foot(r, theta):
    # Counter-clockwise circle, centre (0, R): the point at radius r and polar angle θ
    # (measured as the path's own angle) has s = R θ, e = R − r (inside is left) and
    # heading θ. The Hermite curve is within h⁴/(384 R³) = 2e-11 m of the circle
    # (cubic Hermite interpolation bound, |x''''| ≤ 1/R³), so 1e-9 covers it.
    R = 20.0
    p = _circle(R)
    x, y = r * math.sin(theta), R - r * math.cos(theta)
    c = p.closest(x, y)
    assert c.s == pytest.approx(R * theta, abs=1e-9)
    assert c.e == pytest.approx(R - r, abs=1e-9)
    assert c.heading == pytest.approx(theta, abs=1e-9)


def test_cross_track_error_is_positive_left_of_the_path():
    east = Path.from_waypoints([0.0, 10.0], [0.0, 0.0])
    west = Path.from_waypoints([10.0, 0.0], [0.0, 0.0])
    assert east.closest(5.0, 1.0).e == pytest.approx(1.0, abs=1e-12)
    assert west.closest(5.0, 1.0).e == pytest.approx(-1.0, abs=1e-12)
    assert west.closest(5.0, 1.0).heading == pytest.approx(math.pi, abs=1e-12)


def test_at_is_exact_at_samples_and_within_the_hermite_bound_between():
    R, h = 20.0, 0.05
    p = _circle(R, h)
    s = (np.arange(p.s.size - 1) + 0.5) * p.spacing
    pt = p.at(s)
    bound = p.spacing**4 / (384 * R**3) + 1e-12 * R
    assert np.max(np.abs(pt.x - R * np.sin(s / R))) <= bound
    assert np.max(np.abs(pt.y - R * (1 - np.cos(s / R)))) <= bound
    # ψ = s/R is linear in s: the Hermite form with slope κ reproduces it to rounding
    assert np.max(np.abs(pt.heading - s / R)) <= 1e-12
    assert np.max(np.abs(pt.curvature - 1 / R)) <= 1e-12
    assert p.at(0.0).x == 0.0 and p.at(0.0).speed is None


def test_figure_eight_with_a_hint_stays_on_the_branch_through_the_crossing():
    # The lemniscate crosses itself at the origin, at s = 0 and s = L/2, at right angles.
    # A point 0.3 m left of one branch, 0.2 m past the crossing, is nearer to the other
    # branch (0.2 m away): without a hint the search jumps branches, with one it does not.
    p = figure_eight(10.0).path
    half = p.length / 2
    assert math.hypot(*p.at(half)[:2]) < 1e-9
    on = p.at(half + 0.2)
    qx, qy = on.x - 0.3 * math.sin(on.heading), on.y + 0.3 * math.cos(on.heading)
    assert abs(p.closest(qx, qy).s - half) > 1.0  # the other branch
    hinted = p.closest(qx, qy, near=half + 0.1)
    assert hinted.s == pytest.approx(half + 0.2, abs=1e-6)
    assert hinted.e == pytest.approx(0.3, abs=1e-6)
    # and a drive along that offset line through the crossing keeps to its branch
    near = half - 3.0
    for s in np.arange(half - 3.0, half + 3.0, 0.1):
        pt = p.at(s)
        q = (pt.x - 0.3 * math.sin(pt.heading), pt.y + 0.3 * math.cos(pt.heading))
        c = p.closest(*q, near=near)
        assert c.s == pytest.approx(s, abs=1e-6)
        near = c.s


def test_closed_path_s_and_heading_run_on_over_laps():
    R = 10.0
    p = _circle(R)
    near, prev = 0.0, None
    for s in np.arange(0.0, 2.5 * p.length, 1.0):
        q = p.at(s)
        c = p.closest(q.x, q.y, near=near)
        assert c.s == pytest.approx(s, abs=1e-9)
        assert c.heading == pytest.approx(s / R, abs=1e-9)  # unwrapped over laps
        if prev is not None:
            assert c.s > prev
        near = prev = c.s
    assert p.closest(0.0, 0.0).s == pytest.approx(0.0, abs=1e-9)  # no hint: [0, L)


def test_open_path_continues_straight_beyond_its_ends():
    p = Path.from_waypoints([0.0, 5.0, 10.0], [0.0, 1.0, 0.0])
    end = p.at(p.length)
    beyond = p.at(p.length + 7.0)
    assert beyond.x == pytest.approx(end.x + 7 * math.cos(end.heading), abs=1e-12)
    assert beyond.y == pytest.approx(end.y + 7 * math.sin(end.heading), abs=1e-12)
    assert beyond.curvature == 0.0 and beyond.heading == end.heading
    c = p.closest(beyond.x - 2 * math.sin(end.heading), beyond.y + 2 * math.cos(end.heading))
    assert c.s == pytest.approx(p.length + 7.0, abs=1e-9)
    assert c.e == pytest.approx(2.0, abs=1e-9)


def test_a_stale_hint_falls_back_to_the_whole_path():
    p = Path.from_waypoints([0.0, 200.0], [0.0, 0.0])
    c = p.closest(100.0, 1.0, near=10.0, window=5.0)  # 90 m away: found at the window's edge
    assert c.s == pytest.approx(100.0, abs=1e-9)
    loop = _circle(20.0)
    q = loop.at(100.0)
    c = loop.closest(q.x, q.y, near=10.0, window=5.0)  # on the lap nearest to the hint
    assert c.s == pytest.approx(100.0 - loop.length, abs=1e-9)


def test_path_is_immutable():
    p = _circle(5.0)
    with pytest.raises(ValueError, match="read-only"):
        p.x[0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.closed = False


def test_path_record_refuses_bad_samples():
    s = np.linspace(0, 1, 11)
    z = np.zeros_like(s)
    with pytest.raises(ParameterError, match=r"Path\.s"):
        Path(s=s**2, x=s, y=z, heading=z, curvature=z)
    with pytest.raises(ParameterError, match=r"Path\.heading"):
        Path(s=s, x=s, y=z, heading=np.where(s > 0.5, 4.0, 0.0), curvature=z)
    with pytest.raises(ParameterError, match=r"Path\.closed"):
        Path(s=s, x=s, y=z, heading=z, curvature=z, closed=True)


# ------------------------------------------------------------------ waypoints
def test_csv_with_bom_and_speed_passes_through_the_waypoints(tmp_path):
    xs = [0.0, 10.0, 20.0, 30.0, 40.0]
    ys = [0.0, 2.0, 0.0, -2.0, 0.0]
    vs = [5.0, 6.0, 7.0, 8.0, 9.0]
    rows = "\n".join(f"{x}, {y}, {v}" for x, y, v in zip(xs, ys, vs, strict=True))
    f = _write(tmp_path, "x_m, y_m, speed_m_per_s\n" + rows + "\n\n", bom=True)
    p = Path.from_csv(f)
    assert not p.closed and p.source == str(f)
    for x, y, v, s in zip(xs, ys, vs, p.waypoint_s, strict=True):
        c = p.closest(x, y)
        # smoothing 0 interpolates; the resampled Hermite curve is within ~h⁴|c''''| of
        # the spline (1e-8 m here)
        assert abs(c.e) < 1e-6
        assert c.s == pytest.approx(s, abs=1e-6)
        # the profile is linear in s between waypoints, sampled and linear between samples:
        # at a waypoint (a kink) off the sample grid it is off by at most slope × spacing
        slope = np.max(np.abs(np.diff(vs) / np.diff(p.waypoint_s)))
        assert p.at(s).speed == pytest.approx(v, abs=slope * p.spacing)
    assert p.waypoint_lines == (2, 3, 4, 5, 6)
    # arc length is uniform and s increases
    assert np.allclose(np.diff(p.s), p.spacing, rtol=0, atol=1e-9)


def test_csv_columns_in_any_order_and_comments(tmp_path):
    f = _write(tmp_path, "# a comment\ny_m,x_m\n0,0\n1,5\n0,10\n")
    p = Path.from_csv(f)
    assert p.at(0.0).x == pytest.approx(0.0) and p.at(p.length).x == pytest.approx(10.0)
    assert p.waypoint_lines == (3, 4, 5)


@pytest.mark.parametrize(
    ("text", "where", "what"),
    [
        ("x_m,y_m\n0,0\n1,nan\n2,0\n", "line 3", "y_m = nan"),
        ("x_m,y_m\n0,0\ninf,1\n2,0\n", "line 3", "x_m = inf"),
        ("x_m,y_m\n0,0\n1,1\n1,1\n2,0\n", "lines 3 and 4", "repeats"),
        ("x_m,y_m\n0,0\n", "", "at least 2"),
        ("x_m,y_m,z_m\n0,0,0\n1,1,1\n", "line 1", "'z_m'"),
        ("x_m\n0\n1\n", "line 1", "'y_m' missing"),
        ("x_m,x_m,y_m\n0,0,0\n1,1,1\n", "line 1", "named twice"),
        ("x_m,y_m\n0,0\n1,2,3\n", "line 3", "3 fields"),
        ("x_m,y_m\n0,0\n1,abc\n", "line 3", "'abc' is not a number"),
        ("x_m,y_m,speed_m_per_s\n0,0,1\n1,1,-2\n2,0,1\n", "line 3", "must be >= 0"),
        ("\n\n", "", "empty"),
    ],
)
def test_csv_errors_name_the_file_and_line(tmp_path, text, where, what):
    f = _write(tmp_path, text)
    with pytest.raises(PathError) as e:
        Path.from_csv(f)
    msg = str(e.value)
    assert msg.startswith(f"{f}: ")
    assert where in msg and what in msg


def test_csv_unreadable_files_are_one_line_errors(tmp_path):
    with pytest.raises(FileAccessError, match="no such file"):
        Path.from_csv(tmp_path / "missing.csv")
    bad = tmp_path / "latin1.csv"
    bad.write_bytes(b"x_m,y_m\n0,0\n1,\xe9\n")
    with pytest.raises(FileAccessError, match="line 3: is not UTF-8"):
        Path.from_csv(bad)


def test_closed_waypoints_make_a_periodic_spline_whose_curvature_converges(tmp_path):
    # Waypoints on a circle, last = first: a closed path (periodic cubic spline). The
    # spline's curvature error is O(h²) in the waypoint spacing h: doubling the number of
    # waypoints divides it by about 4 (3 to 5 allows for the next-order term).
    R = 20.0
    errs = []
    for n in (24, 48):
        th = np.linspace(0, 2 * np.pi, n + 1)
        rows = "\n".join(f"{R * math.sin(t)!r},{R * (1 - math.cos(t))!r}" for t in th)
        p = Path.from_csv(_write(tmp_path, "x_m,y_m\n" + rows + "\n", f"c{n}.csv"))
        assert p.closed
        assert p.turning == pytest.approx(2 * math.pi, abs=1e-12)
        assert len(p.waypoint_s) == n  # the closing repeat is not a waypoint of its own
        errs.append(float(np.max(np.abs(p.curvature - 1 / R))))
    assert 3.0 < errs[0] / errs[1] < 5.0


def test_smoothing_keeps_the_rms_distance_of_the_waypoints_within_sigma():
    # FITPACK's bound sum(d²) <= m σ² means the waypoints' RMS distance from the curve is
    # at most σ; the curve also takes out most of the noise.
    rng = np.random.default_rng(0)
    x = np.linspace(0, 50, 51)
    y = 0.05 * rng.standard_normal(x.size)
    for sigma in (0.0, 0.05):
        p = Path.from_waypoints(x, y, smoothing=sigma)
        d = np.array([p.closest(a, b).e for a, b in zip(x, y, strict=True)])
        assert math.sqrt(np.mean(d**2)) <= sigma + 1e-6
    assert np.max(np.abs(p.at(p.s).y)) < np.max(np.abs(y))


# ------------------------------------------------------------------ drivability
def test_curvature_beyond_the_steering_limit_is_an_error_naming_the_lines(tmp_path):
    # κ_max = tan(δ_max)/l: a circle just tighter is refused, just wider is accepted.
    l, dmax = 1.93, 35 * DEG
    r_min = l / math.tan(dmax)
    th = np.linspace(0, 2 * np.pi, 73)
    for factor, ok in ((0.98, False), (1.02, True)):
        R = r_min * factor
        rows = "\n".join(f"{R * math.sin(t)!r},{R * (1 - math.cos(t))!r}" for t in th)
        f = _write(tmp_path, "x_m,y_m\n" + rows + "\n", f"r{factor}.csv")
        p = Path.from_csv(f)
        if ok:
            assert check_drivable(p, wheelbase=l, steering_limit=dmax) == []
        else:
            with pytest.raises(PathError) as e:
                check_drivable(p, wheelbase=l, steering_limit=dmax)
            msg = str(e.value)
            assert msg.startswith(f"{f}: lines 2-")
            assert "beyond the limit 35.0°" in msg and f"radius {r_min:.3g} m" in msg


def test_lateral_acceleration_above_the_grip_is_a_warning():
    R, mu = 20.0, 0.9
    p = _circle(R)
    v_max = math.sqrt(mu * GRAVITY * R)
    assert (
        check_drivable(p, wheelbase=2.0, steering_limit=0.6, speed=0.99 * v_max, friction=mu) == []
    )
    with pytest.warns(PathWarning, match="exceeds the grip") as w:
        check_drivable(p, wheelbase=2.0, steering_limit=0.6, speed=1.01 * v_max, friction=mu)
    assert f"highest speed on that radius {v_max:.3g} m/s" in str(w[0].message)


def test_speed_profile_is_checked_where_it_is_fast():
    x = np.linspace(0, 60, 13)
    y = 3 * np.sin(x / 60 * 2 * np.pi)
    slow = Path.from_waypoints(x, y, speed=np.full(x.size, 2.0))
    fast = Path.from_waypoints(x, y, speed=np.full(x.size, 30.0))
    assert check_drivable(slow, wheelbase=2.0, steering_limit=0.6, friction=0.8) == []
    with pytest.warns(PathWarning, match="waypoints"):
        check_drivable(fast, wheelbase=2.0, steering_limit=0.6, friction=0.8)


def test_understeer_makes_the_steering_check_depend_on_speed():
    # δ = atan(l κ) + K V² κ: R = 10 m, l = 2 m, K = 0.005 rad/(m/s²): 11.3° at rest,
    # 11.3° + 0.005·100/10 rad = 14.2° at 10 m/s; a 13° limit allows the first only.
    p = _circle(10.0)
    kw = dict(wheelbase=2.0, steering_limit=13 * DEG, understeer_gradient=0.005)
    assert check_drivable(p, speed=1.0, **kw) == []
    with pytest.raises(PathError, match="at 10 m/s"):
        check_drivable(p, speed=10.0, **kw)

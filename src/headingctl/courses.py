"""Test courses: the ISO severe lane changes laid out from the vehicle's width, and simple paths.

Every course is a :class:`Course`: a name, a length, its sections (lanes marked by cones,
or open track between them), the cones, the reference :class:`~headingctl.paths.Path` and
the pose the vehicle starts from. Coordinates: x along the course from its entry [m], y to
the left [m]; the entry lane's centre is y = 0. A lane change to the left (the default)
moves to y > 0; ``direction="right"`` mirrors the course.

The ISO courses
---------------
Dimensions from the standards' tables (their figures place the cones; the track limits are
tangential to the cones' base circles, ISO 3888-2:2011 §4.2), W the vehicle width:

ISO 3888-1 (double lane change, 110 m)::

    section  length  lane width      lateral position
    1        15 m    1.1 W + 0.25 m  entry lane, centre y = 0
    2        30 m    (open)
    3        25 m    1.2 W + 0.25 m  lane offset 3.5 m (see below)
    4        25 m    (open)
    5        15 m    1.3 W + 0.25 m  exit lane, its outer limit in line with lane 1's

ISO 3888-2 (obstacle avoidance, 61 m)::

    section  length  lane width                         lateral position
    1        12 m    1.1 W + 0.25 m                     entry lane, centre y = 0
    2        13.5 m  (open)
    3        11 m    W + 1 m                            1 m beside lane 1 (see below)
    4        12.5 m  (open)
    5        12 m    1.3 W + 0.25 m, but at least 3 m   exit lane, outer limit in line

Lane offsets as laid out here (for a lane change to the left; "outer" is the right-hand
side, the side the vehicle leaves from):

- ISO 3888-2: lane 3's right limit lies 1 m to the left of lane 1's left limit, so
  lane 3's centre is at y = w1/2 + 1 + w3/2.
- ISO 3888-1: lane 3's right limit lies 3.5 m to the left of lane 1's right limit,
  y = −w1/2 + 3.5 + w3/2 (a lateral move of about 3.5 m, one traffic lane). This is a
  reading of the standard's figure; other layouts exist (Project Chrono's puts lane 3's
  right limit 3.5 m left of lane 1's *centre*). Confirm against the figure of the
  edition in use.
- Both: the exit lane's right limit is in line with lane 1's right limit (its centre at
  y = (w5 − w1)/2).

The reference path goes through the lanes' centres: straight along each lane (heading 0,
curvature 0 there), and across each open section by the quintic smoothstep
y = y_a + (y_b − y_a)(10u³ − 15u⁴ + 6u⁵), u the fraction of the open section covered.
Its slope and curvature are zero at both ends, so heading and curvature are continuous
(the path is C², its curvature continuous): the lane-centre line a driver is asked to
hold, not the racing line that cuts the corners. It starts ``approach`` metres before the
entry, where the vehicle starts, and runs on ``runout`` metres past the exit.

Cones stand along both limits of every lane, evenly spaced no more than ``cone_spacing``
apart, the first and the last at the lane's ends, their centres ``cone_radius`` outside
the limit. The standards' figures fix the exact cone positions; the spacing here is a
parameter.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import HeadingctlError, ParameterError
from .paths import DEFAULT_SPACING, Path, PathError
from .ranges import Range

__all__ = [
    "CONE_RADIUS",
    "CONE_SPACING",
    "COURSES",
    "Cone",
    "ConeHit",
    "Course",
    "Footprint",
    "FootprintResult",
    "LaneExit",
    "Pose",
    "Section",
    "circle",
    "course_from_spec",
    "figure_eight",
    "iso3888_1",
    "iso3888_2",
    "offset",
    "sine",
]

#: Radius of a cone's base circle, m (a 500 mm traffic cone has a base about 0.3 m across).
CONE_RADIUS = 0.15
#: Largest spacing of the cones along a lane limit, m.
CONE_SPACING = 3.0
#: Straight run before the entry of the ISO courses, where the vehicle starts, m.
APPROACH = 20.0
#: Straight run past their exit, m.
RUNOUT = 20.0
#: Length of the offset-straight course, m.
STRAIGHT_LENGTH = 100.0


def _num(name: str, value: Any, unit: str, **bounds: float) -> float:
    return Range(unit, **bounds).check(name, value)


def _side(direction: str) -> float:
    if direction not in ("left", "right"):
        raise ParameterError("direction", direction, "'left' or 'right'")
    return 1.0 if direction == "left" else -1.0


@dataclass(frozen=True, slots=True, kw_only=True)
class Pose:
    """A planar pose: position [m] and heading [rad, counter-clockwise from X]."""

    x: float
    y: float
    heading: float


@dataclass(frozen=True, slots=True, kw_only=True)
class Section:
    """A stretch of the course along x: a lane between cones, or open track.

    Attributes
    ----------
    start, end : float [m]
        x from the course's entry.
    lane_center : float [m] or None
        y of the lane's middle; None for an open section.
    width : float [m] or None
        Lane width between the limits; None for an open section.
    """

    start: float
    end: float
    lane_center: float | None = None
    width: float | None = None

    @property
    def length(self) -> float:
        """end − start, m."""
        return self.end - self.start

    @property
    def gated(self) -> bool:
        """Whether the section is a lane marked by cones."""
        return self.width is not None

    @property
    def limits(self) -> tuple[float, float]:
        """(right, left) lane limits, y [m]."""
        if self.width is None or self.lane_center is None:
            raise HeadingctlError("an open section has no lane limits")
        return self.lane_center - self.width / 2, self.lane_center + self.width / 2

    def to_dict(self) -> dict[str, float | None]:
        """``{start, end, lane_center, width}`` [m] (null for an open section's lane)."""
        return {
            "start": self.start,
            "end": self.end,
            "lane_center": self.lane_center,
            "width": self.width,
        }


@dataclass(frozen=True, slots=True, kw_only=True)
class Cone:
    """A cone: the centre of its base [m], the section it marks and the lane limit's side."""

    x: float
    y: float
    section: int
    side: str


@dataclass(frozen=True, slots=True, kw_only=True)
class Footprint:
    """The vehicle's outline seen from above: a rectangle.

    Attributes
    ----------
    length, width : float [m]
        Overall length and width of the body.
    offset : float [m]
        How far ahead of the pose's reference point (the point whose x, y the simulation
        gives, e.g. the CG) the rectangle's centre lies.
    """

    length: float
    width: float
    offset: float = 0.0

    def __post_init__(self) -> None:
        _num("Footprint.length", self.length, "m", gt=0, le=30)
        _num("Footprint.width", self.width, "m", gt=0, le=5)
        _num("Footprint.offset", self.offset, "m", ge=-15, le=15)

    @property
    def reach(self) -> float:
        """Largest distance from the reference point to a corner, m."""
        return math.hypot(abs(self.offset) + self.length / 2, self.width / 2)

    def corners(self, x: np.ndarray, y: np.ndarray, heading: np.ndarray) -> np.ndarray:
        """Corners (front-left, front-right, rear-right, rear-left), shape (T, 4, 2) [m]."""
        a, b = self.length / 2, self.width / 2
        bx = np.array([a, a, -a, -a]) + self.offset
        by = np.array([b, -b, -b, b])
        c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]
        return np.stack([x[:, None] + bx * c - by * s, y[:, None] + bx * s + by * c], axis=-1)


@dataclass(frozen=True, slots=True, kw_only=True)
class ConeHit:
    """The first contact with a cone.

    Attributes
    ----------
    time : float [s]
        First checked instant at which the footprint overlaps the cone's base.
    cone_index : int
        Index into :attr:`Course.cones`.
    cone : Cone
    x, y, heading : float [m, m, rad]
        The vehicle's pose then.
    """

    time: float
    cone_index: int
    cone: Cone
    x: float
    y: float
    heading: float


@dataclass(frozen=True, slots=True, kw_only=True)
class LaneExit:
    """The first time the footprint crosses a lane limit inside a lane's section.

    Attributes
    ----------
    time : float [s]
    section : int
        Index into :attr:`Course.sections`.
    side : {"left", "right"}
    excursion : float [m]
        How far beyond the limit the footprint reached then.
    """

    time: float
    section: int
    side: str
    excursion: float


@dataclass(frozen=True, slots=True, kw_only=True)
class FootprintResult:
    """The footprint against a course's cones and lanes.

    Attributes
    ----------
    passed : bool
        Completed, no cone touched and the footprint within every lane's limits
        throughout its section.
    completed : bool
        The whole footprint got past the end of the last section.
    first_cone_hit : ConeHit or None
    cones_hit : tuple of int
        Every cone touched, in the order first touched.
    first_lane_exit : LaneExit or None
    """

    passed: bool
    completed: bool
    first_cone_hit: ConeHit | None
    cones_hit: tuple[int, ...]
    first_lane_exit: LaneExit | None


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Course:
    """A test course.

    Attributes
    ----------
    name : str
        ``"iso3888-2"``, ``"circle"``, …
    length : float [m]
        From the entry to the exit (the ISO courses), or the path's length.
    path : Path
        The reference path, in the course's coordinates.
    start : Pose
        Where the vehicle starts.
    sections : tuple of Section
        Empty for a course without lanes.
    cones : tuple of Cone
    cone_radius : float [m]
    standard : str
        The standard the layout follows, if any.
    vehicle_width : float [m] or None
        The width the lanes were laid out for.
    """

    name: str
    length: float
    path: Path
    start: Pose
    sections: tuple[Section, ...] = ()
    cones: tuple[Cone, ...] = ()
    cone_radius: float = 0.0
    standard: str = ""
    vehicle_width: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """``{name, length, sections: [{start, end, lane_center, width}]}`` [m]."""
        return {
            "name": self.name,
            "length": self.length,
            "sections": [s.to_dict() for s in self.sections],
        }

    def check_footprint(
        self,
        footprint: Footprint,
        time: np.ndarray,
        x: np.ndarray,
        y: np.ndarray,
        heading: np.ndarray,
    ) -> FootprintResult:
        """Drive the footprint over the course: which cone it hits first, and whether it passes.

        Parameters
        ----------
        footprint : Footprint
        time, x, y, heading : array [s, m, m, rad]
            The pose of the footprint's reference point over time (time increasing).

        Returns
        -------
        FootprintResult

        Notes
        -----
        Between two given poses the motion is interpolated linearly (heading unwrapped)
        and checked at sub-steps over which no point of the footprint moves more than half
        a cone radius, so a cone cannot slip between two checks; the first contact time is
        then known to within one sub-step. A cone is touched when the rectangle comes
        closer than the cone's radius to its centre (distance from the centre to the
        nearest point of the rectangle). A lane limit is crossed when the part of the
        rectangle inside a lane's section (between its first and last cone in x) reaches
        beyond the limit; that part is the rectangle clipped by the section's two lines
        x = start and x = end, whose extreme y lies at a corner or where an edge crosses
        one of them.
        """
        if not any(s.gated for s in self.sections):
            raise PathError(
                f"course {self.name} has no lanes or cones to check a footprint against"
            )
        t, px, py, ph = _poses(time, x, y, heading)
        step = max(self.cone_radius, 0.05) / 2
        t, px, py, ph = _densify(t, px, py, ph, footprint.reach, step)
        corners = footprint.corners(px, py, ph)
        completed = bool(np.any(np.all(corners[:, :, 0] >= self.sections[-1].end, axis=1)))
        hit = _cone_contacts(self, footprint, px, py, ph)
        first_cone = None
        order: tuple[int, ...] = ()
        if hit.size:
            first_k = np.where(hit.any(axis=0), hit.argmax(axis=0), hit.shape[0])
            touched = np.flatnonzero(first_k < hit.shape[0])
            touched = touched[np.argsort(first_k[touched], kind="stable")]
            order = tuple(int(c) for c in touched)
            if order:
                c, k = order[0], int(first_k[order[0]])
                first_cone = ConeHit(
                    time=float(t[k]),
                    cone_index=c,
                    cone=self.cones[c],
                    x=float(px[k]),
                    y=float(py[k]),
                    heading=float(ph[k]),
                )
        exit_ = _first_lane_exit(self.sections, corners, t)
        passed = completed and first_cone is None and exit_ is None
        return FootprintResult(
            passed=passed,
            completed=completed,
            first_cone_hit=first_cone,
            cones_hit=order,
            first_lane_exit=exit_,
        )


def _poses(time: Any, x: Any, y: Any, heading: Any) -> tuple[np.ndarray, ...]:
    arrs = [np.asarray(a, dtype=float).ravel() for a in (time, x, y, heading)]
    n = arrs[0].size
    for name, a in zip(("time", "x", "y", "heading"), arrs, strict=True):
        if a.size != n or n == 0:
            raise ParameterError(name, f"{a.size} values", f"{n} values, as many as time (>= 1)")
        if not np.all(np.isfinite(a)):
            raise ParameterError(name, "non-finite values", "finite numbers")
    if np.any(np.diff(arrs[0]) <= 0):
        raise ParameterError("time", "not increasing", "strictly increasing times in s")
    arrs[3] = np.unwrap(arrs[3])
    return tuple(arrs)


def _densify(
    t: np.ndarray, x: np.ndarray, y: np.ndarray, h: np.ndarray, reach: float, step: float
) -> tuple[np.ndarray, ...]:
    """Insert linearly interpolated poses so no footprint point moves more than ``step``."""
    if t.size == 1:
        return t, x, y, h
    move = np.hypot(np.diff(x), np.diff(y)) + np.abs(np.diff(h)) * reach
    n = np.maximum(1, np.ceil(move / step).astype(np.int64))
    seg = np.repeat(np.arange(t.size - 1), n)
    frac = (np.arange(seg.size) - np.repeat(np.cumsum(n) - n, n)) / np.repeat(n, n)
    out = []
    for a in (t, x, y, h):
        v = a[seg] + frac * (a[seg + 1] - a[seg])
        out.append(np.append(v, a[-1]))
    return tuple(out)


def _cone_contacts(
    course: Course, fp: Footprint, x: np.ndarray, y: np.ndarray, h: np.ndarray
) -> np.ndarray:
    """Boolean (T, cones): the footprint overlaps the cone's base at each instant."""
    if not course.cones:
        return np.zeros((x.size, 0), dtype=bool)
    cx = np.array([c.x for c in course.cones])
    cy = np.array([c.y for c in course.cones])
    a, b, r2 = fp.length / 2, fp.width / 2, course.cone_radius**2
    out = np.empty((x.size, cx.size), dtype=bool)
    for lo in range(0, x.size, 2048):  # blocks keep the (T, cones) temporaries small
        sl = slice(lo, lo + 2048)
        c, s = np.cos(h[sl])[:, None], np.sin(h[sl])[:, None]
        dx, dy = cx - x[sl, None], cy - y[sl, None]
        bx = dx * c + dy * s - fp.offset
        by = dy * c - dx * s
        qx, qy = np.clip(bx, -a, a), np.clip(by, -b, b)
        out[sl] = (bx - qx) ** 2 + (by - qy) ** 2 < r2
    return out


def _first_lane_exit(
    sections: tuple[Section, ...], corners: np.ndarray, t: np.ndarray
) -> LaneExit | None:
    best: LaneExit | None = None
    cx, cy = corners[:, :, 0], corners[:, :, 1]
    nx, ny = np.roll(cx, -1, axis=1), np.roll(cy, -1, axis=1)
    for k, sec in enumerate(sections):
        if not sec.gated:
            continue
        lower, upper = sec.limits
        cand = [np.where((cx >= sec.start) & (cx <= sec.end), cy, np.nan)]
        for line in (sec.start, sec.end):
            dx = nx - cx
            with np.errstate(divide="ignore", invalid="ignore"):
                u = (line - cx) / dx
            ok = (dx != 0) & (u >= 0) & (u <= 1)
            cand.append(np.where(ok, cy + u * (ny - cy), np.nan))
        ys = np.concatenate(cand, axis=1)
        inside = np.any(np.isfinite(ys), axis=1)
        with np.errstate(invalid="ignore"):
            top = np.where(inside, np.nanmax(np.where(inside[:, None], ys, 0.0), axis=1), -np.inf)
            bot = np.where(inside, np.nanmin(np.where(inside[:, None], ys, 0.0), axis=1), np.inf)
        out = inside & ((top > upper) | (bot < lower))
        if np.any(out):
            i = int(np.argmax(out))
            if best is None or t[i] < best.time:
                left = top[i] - upper
                right = lower - bot[i]
                side, exc = ("left", left) if left >= right else ("right", right)
                best = LaneExit(time=float(t[i]), section=k, side=side, excursion=float(exc))
    return best


# ---------------------------------------------------------------------- the ISO courses
def _smoothstep(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """S(u) = 10u³ − 15u⁴ + 6u⁵ and its first two derivatives (S', S'' vanish at 0 and 1)."""
    u = np.clip(u, 0.0, 1.0)
    s = u**3 * (10 - 15 * u + 6 * u**2)
    d1 = 30 * u**2 * (1 - u) ** 2
    d2 = 60 * u * (1 - u) * (1 - 2 * u)
    return s, d1, d2


def _lane_centre_curve(sections: tuple[Section, ...]) -> Callable[[np.ndarray], tuple]:
    """The curve (x, y(x)) through the lanes' centres, smoothsteps across open sections."""
    gated = [s for s in sections if s.gated]

    def curve(u: np.ndarray) -> tuple[np.ndarray, ...]:
        u = np.asarray(u, dtype=float)
        y = np.full_like(u, gated[0].lane_center)
        d1, d2 = np.zeros_like(u), np.zeros_like(u)
        for a, b in itertools.pairwise(gated):
            span, rise = b.start - a.end, b.lane_center - a.lane_center
            s, s1, s2 = _smoothstep((u - a.end) / span)
            here = u >= a.end
            y = np.where(here, a.lane_center + rise * s, y)
            d1 = np.where(here, rise * s1 / span, d1)
            d2 = np.where(here, rise * s2 / span**2, d2)
        return u, y, np.ones_like(u), d1, np.zeros_like(u), d2

    return curve


def _lane_change(
    name: str,
    standard: str,
    vehicle_width: float,
    layout: list[tuple[float, float | None, float | None]],
    *,
    approach: float,
    runout: float,
    cone_radius: float,
    cone_spacing: float,
    spacing: float,
) -> Course:
    approach = _num("approach", approach, "m", ge=0, le=1000)
    runout = _num("runout", runout, "m", ge=0, le=1000)
    cone_radius = _num("cone_radius", cone_radius, "m", ge=0, le=1)
    cone_spacing = _num("cone_spacing", cone_spacing, "m", gt=0, le=100)
    sections, x0 = [], 0.0
    for length, centre, width in layout:
        sections.append(Section(start=x0, end=x0 + length, lane_center=centre, width=width))
        x0 += length
    cones = []
    for k, sec in enumerate(sections):
        if not sec.gated:
            continue
        n = math.ceil(sec.length / cone_spacing - 1e-9) + 1
        xs = np.linspace(sec.start, sec.end, n)
        right, left = sec.limits
        for side, yc in (("left", left + cone_radius), ("right", right - cone_radius)):
            cones.extend(Cone(x=float(xc), y=yc, section=k, side=side) for xc in xs)
    secs = tuple(sections)
    path = Path.from_curve(
        _lane_centre_curve(secs),
        -approach,
        x0 + runout,
        spacing=spacing,
        name=f"{name} lane centres, W = {vehicle_width:g} m",
    )
    start = Pose(x=-approach, y=float(secs[0].lane_center or 0.0), heading=0.0)
    return Course(
        name=name,
        length=x0,
        path=path,
        start=start,
        sections=secs,
        cones=tuple(cones),
        cone_radius=cone_radius,
        standard=standard,
        vehicle_width=vehicle_width,
    )


def iso3888_1(
    vehicle_width: float,
    *,
    direction: str = "left",
    approach: float = APPROACH,
    runout: float = RUNOUT,
    cone_radius: float = CONE_RADIUS,
    cone_spacing: float = CONE_SPACING,
    spacing: float = DEFAULT_SPACING,
) -> Course:
    """ISO 3888-1 double lane change (110 m), laid out for a vehicle ``vehicle_width`` wide.

    Parameters
    ----------
    vehicle_width : float [m]
        W, the vehicle's overall width.
    direction : {"left", "right"}
        Side of the first lane change.
    approach, runout : float [m]
        Straight path before the entry (the vehicle starts there) and after the exit.
    cone_radius, cone_spacing : float [m]
    spacing : float [m]
        Sample spacing of the reference path.

    Notes
    -----
    See the module notes for the table and how the lanes are placed.
    """
    w = _num("vehicle_width", vehicle_width, "m", gt=0, le=5)
    side = _side(direction)
    w1, w3, w5 = 1.1 * w + 0.25, 1.2 * w + 0.25, 1.3 * w + 0.25
    c3 = side * (-w1 / 2 + 3.5 + w3 / 2)  # lane 3's right limit 3.5 m left of lane 1's
    c5 = side * (w5 - w1) / 2  # exit lane's outer limit in line with lane 1's
    layout = [
        (15.0, 0.0, w1),
        (30.0, None, None),
        (25.0, c3, w3),
        (25.0, None, None),
        (15.0, c5, w5),
    ]
    return _lane_change(
        "iso3888-1",
        "ISO 3888-1 double lane change",
        w,
        layout,
        approach=approach,
        runout=runout,
        cone_radius=cone_radius,
        cone_spacing=cone_spacing,
        spacing=spacing,
    )


def iso3888_2(
    vehicle_width: float,
    *,
    direction: str = "left",
    approach: float = APPROACH,
    runout: float = RUNOUT,
    cone_radius: float = CONE_RADIUS,
    cone_spacing: float = CONE_SPACING,
    spacing: float = DEFAULT_SPACING,
) -> Course:
    """ISO 3888-2 obstacle avoidance (61 m), laid out for a vehicle ``vehicle_width`` wide.

    Parameters are those of :func:`iso3888_1`.

    Examples
    --------
    >>> c = iso3888_2(1.85)
    >>> [s.length for s in c.sections], c.length
    ([12.0, 13.5, 11.0, 12.5, 12.0], 61.0)
    >>> [round(s.width, 3) for s in c.sections if s.gated]
    [2.285, 2.85, 3.0]
    """
    w = _num("vehicle_width", vehicle_width, "m", gt=0, le=5)
    side = _side(direction)
    w1, w3, w5 = 1.1 * w + 0.25, w + 1.0, max(1.3 * w + 0.25, 3.0)
    c3 = side * (w1 / 2 + 1.0 + w3 / 2)  # lane 3's right limit 1 m left of lane 1's left
    c5 = side * (w5 - w1) / 2  # exit lane's outer limit in line with lane 1's
    layout = [
        (12.0, 0.0, w1),
        (13.5, None, None),
        (11.0, c3, w3),
        (12.5, None, None),
        (12.0, c5, w5),
    ]
    return _lane_change(
        "iso3888-2",
        "ISO 3888-2 obstacle avoidance",
        w,
        layout,
        approach=approach,
        runout=runout,
        cone_radius=cone_radius,
        cone_spacing=cone_spacing,
        spacing=spacing,
    )


# ---------------------------------------------------------------------- simple courses
def offset(
    distance: float, *, length: float = STRAIGHT_LENGTH, spacing: float = DEFAULT_SPACING
) -> Course:
    """A straight path along X from the origin; the vehicle starts ``distance`` to its left.

    Parameters
    ----------
    distance : float [m]
        D, the initial cross-track error (> 0 left of the path, < 0 right); 0 starts on it.
    length : float [m]
    """
    d = _num("offset distance D", distance, "m", ge=-100, le=100)
    length = _num("length", length, "m", gt=0, le=1e5)

    def curve(u: np.ndarray) -> tuple[np.ndarray, ...]:
        z, one = np.zeros_like(u), np.ones_like(u)
        return u, z, one, z, z, z

    path = Path.from_curve(curve, 0.0, length, spacing=spacing, name=f"straight, {length:g} m")
    return Course(name="offset", length=length, path=path, start=Pose(x=0.0, y=d, heading=0.0))


def circle(radius: float, *, direction: str = "left", spacing: float = DEFAULT_SPACING) -> Course:
    """A closed circle of radius R through the origin, driven from there along +X.

    Parameters
    ----------
    radius : float [m]
        R.
    direction : {"left", "right"}
        Counter-clockwise (centre at (0, R), κ = 1/R) or clockwise (centre (0, −R)).
    """
    r = _num("circle radius R", radius, "m", gt=0, le=1e4)
    sgn = _side(direction)

    def curve(u: np.ndarray) -> tuple[np.ndarray, ...]:
        c, s = np.cos(u), np.sin(u)
        return r * s, sgn * r * (1 - c), r * c, sgn * r * s, -r * s, sgn * r * c

    path = Path.from_curve(
        curve, 0.0, 2 * math.pi, spacing=spacing, closed=True, name=f"circle R = {r:g} m"
    )
    return Course(
        name="circle", length=path.length, path=path, start=Pose(x=0.0, y=0.0, heading=0.0)
    )


def figure_eight(radius: float, *, spacing: float = DEFAULT_SPACING) -> Course:
    """A figure eight crossing itself at the origin, whose tightest radius is R.

    The lemniscate of Bernoulli (x, y) = a (cos t, sin t cos t)/(1 + sin² t), a = 3R,
    turned by 45° so that it leaves the origin along +X. Its curvature, 3 r/a² at distance
    r from the centre, grows smoothly from 0 at the crossing (where the branches meet at
    right angles) to 1/R at the lobes' ends; the path's total turning is 0.

    Parameters
    ----------
    radius : float [m]
        R, the smallest radius of curvature (at the ends of the lobes).
    """
    r = _num("figure-eight radius R", radius, "m", gt=0, le=1e4)
    a = 3.0 * r
    rot_c, rot_s = math.cos(math.pi / 4), math.sin(math.pi / 4)

    def curve(u: np.ndarray) -> tuple[np.ndarray, ...]:
        s, c = np.sin(u), np.cos(u)
        d = 1 + s * s
        x, y = a * c / d, a * s * c / d
        dx, dy = a * s * (s * s - 3) / d**2, a * (1 - 3 * s * s) / d**2
        ddx = a * c * (-(s**4) + 12 * s * s - 3) / d**3
        ddy = -a * (14 * np.sin(2 * u) + 3 * np.sin(4 * u)) / (4 * d**3)
        out = []
        for px, py in ((x, y), (dx, dy), (ddx, ddy)):
            out += [rot_c * px - rot_s * py, rot_s * px + rot_c * py]
        return tuple(out)

    path = Path.from_curve(
        curve,
        -math.pi / 2,
        1.5 * math.pi,
        spacing=spacing,
        closed=True,
        name=f"figure eight, tightest radius {r:g} m",
    )
    return Course(
        name="figure-eight", length=path.length, path=path, start=Pose(x=0.0, y=0.0, heading=0.0)
    )


def sine(
    amplitude: float, wavelength: float, *, periods: float = 2.0, spacing: float = DEFAULT_SPACING
) -> Course:
    """y = A sin(2π x / L) for ``periods`` wavelengths, driven from the origin.

    Parameters
    ----------
    amplitude : float [m]
        A (> 0 starts to the left).
    wavelength : float [m]
        L.
    periods : float
        How many wavelengths long.
    """
    amp = _num("sine amplitude A", amplitude, "m", ge=-1e3, le=1e3)
    wl = _num("sine wavelength L", wavelength, "m", gt=0, le=1e5)
    periods = _num("periods", periods, "-", gt=0, le=1000)
    k = 2 * math.pi / wl

    def curve(u: np.ndarray) -> tuple[np.ndarray, ...]:
        s, c = np.sin(k * u), np.cos(k * u)
        return (u, amp * s, np.ones_like(u), amp * k * c, np.zeros_like(u), -amp * k * k * s)

    path = Path.from_curve(
        curve, 0.0, periods * wl, spacing=spacing, name=f"sine A = {amp:g} m, L = {wl:g} m"
    )
    return Course(
        name="sine",
        length=path.length,
        path=path,
        start=Pose(x=0.0, y=0.0, heading=math.atan(amp * k)),
    )


#: Course builders by name, with the positional numbers their spec takes
#: (``"circle:20"``, ``"sine:1.5,30"``); the ISO courses take the vehicle width instead.
COURSES: dict[str, tuple[Callable[..., Course], tuple[str, ...]]] = {
    "iso3888-1": (iso3888_1, ()),
    "iso3888-2": (iso3888_2, ()),
    "circle": (circle, ("R",)),
    "figure-eight": (figure_eight, ("R",)),
    "sine": (sine, ("A", "L")),
    "offset": (offset, ("D",)),
}


def course_from_spec(spec: str, *, vehicle_width: float | None = None, **options: Any) -> Course:
    """Build a course from its spec, ``NAME`` or ``NAME:N1,N2`` (``"circle:20"``, SI units).

    Parameters
    ----------
    spec : str
        One of ``iso3888-1``, ``iso3888-2``, ``circle:R``, ``figure-eight:R``,
        ``sine:A,L``, ``offset:D``.
    vehicle_width : float [m], optional
        Required by the ISO courses, which are laid out from it.
    **options
        Passed to the builder (``direction``, ``spacing``, …).

    Examples
    --------
    >>> course_from_spec("sine:1.5,30").path.name
    'sine A = 1.5 m, L = 30 m'
    """
    name, _, args = str(spec).partition(":")
    name = name.strip()
    forms = ", ".join(n + (":" + ",".join(a) if a else "") for n, (_, a) in COURSES.items())
    if name not in COURSES:
        raise ParameterError("course", spec, f"one of {forms}")
    build, argnames = COURSES[name]
    form = name + (":" + ",".join(argnames) if argnames else "")
    texts = [a.strip() for a in args.split(",")] if args.strip() else []
    if len(texts) != len(argnames):
        raise ParameterError("course", spec, f"of the form {form} (numbers in SI units)")
    values = []
    for n, text in zip(argnames, texts, strict=True):
        try:
            values.append(float(text))
        except ValueError:
            raise ParameterError(f"course {form}: {n}", text, "a number") from None
    if not argnames:
        if vehicle_width is None:
            raise ParameterError(
                "vehicle width", None, f"given (m): course {name} is laid out from it"
            )
        return build(vehicle_width, **options)
    return build(*values, **options)

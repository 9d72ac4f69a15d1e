"""Paths to follow: an immutable record sampled uniformly in arc length, read from waypoints.

A :class:`Path` holds the arc length s [m], the position X, Y [m], the heading ψ [rad,
unwrapped, counter-clockwise from the X axis] and the curvature κ [1/m, > 0 turning left]
at samples spaced uniformly in s, and optionally a speed profile [m/s]. Between samples it
is a cubic Hermite curve: X and Y take the samples' values with the slopes (cos ψ, sin ψ),
ψ takes the slope κ, and κ and the speed are linear; so :meth:`Path.at` is exact at the
samples and smooth between them.

Sign convention of the cross-track error: ``e > 0`` when the point lies to the **left** of
the path (looking along increasing s), ``e = (q − p(s))·n`` with ``n = (−sin ψ, cos ψ)``.
A law that steers back to the path therefore turns right (δ < 0) for e > 0.

An open path is continued beyond its ends along its end tangents (straight, κ = 0), so a
tracker near an end, or looking ahead past it, still has a reference: ``s`` is then < 0
or > :attr:`Path.length`. A closed path repeats itself: ``s`` beyond the length wraps, and
the heading grows by the path's total turning per lap (2π for a circle, 0 for a figure
eight), so it stays continuous over laps.

Waypoints (:meth:`Path.from_waypoints`, :meth:`Path.from_csv`) are joined by a parametric
cubic B-spline, ``scipy.interpolate.splprep`` (FITPACK; ``per=1`` when closed), on the
chord-length parameter. The smoothing rule: FITPACK's ``s = m σ²`` for m waypoints, so the
RMS distance of the waypoints from the curve is at most σ (``smoothing``, m); σ = 0 (the
default) interpolates, the curve passes through every waypoint. The spline is then
resampled at uniform arc length (the arc length integrated by 6-point Gauss–Legendre
quadrature on a fine parameter grid, each sample placed by Newton's method), and ψ, κ are
taken from the spline's first and second derivatives at the samples.
"""

from __future__ import annotations

import csv
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path as FilePath
from typing import Any, NamedTuple

import numpy as np
from scipy.interpolate import splev, splprep

from .errors import HeadingctlError, ParameterError
from .fileio import read_text
from .ranges import Range
from .units import DEG, GRAVITY

# the arguments' ranges (headingctl.ranges): generous, as these functions serve any vehicle
_COORDINATE = Range("m", label="a coordinate")
_WHEELBASE = Range("m", gt=0.0, lt=100.0)
_STEERING_LIMIT = Range("rad", gt=0.0, lt=math.pi / 2)
_SPEED = Range("m/s", ge=0.0)
_FRICTION = Range("-", gt=0.0, le=3.0)
_UNDERSTEER_GRADIENT = Range("rad/(m/s^2)")

__all__ = [
    "DEFAULT_SPACING",
    "DEFAULT_WINDOW",
    "Closest",
    "Path",
    "PathError",
    "PathPoint",
    "PathWarning",
    "check_drivable",
    "wrap_angle",
]

#: Default spacing of a path's samples, m. The Hermite curve between samples is then
#: within h⁴ |κ|³ / 384 ≈ 2e-11 m of a circle of radius 5 m (the interpolation bound).
DEFAULT_SPACING = 0.05
#: Default half-width of :meth:`Path.closest`'s search around its hint, m.
DEFAULT_WINDOW = 10.0
#: Consecutive waypoints closer than this are the same point, m.
REPEAT_TOLERANCE = 1e-6

#: Columns a waypoint CSV may have (SI units in the names).
X_COLUMN, Y_COLUMN, SPEED_COLUMN = "x_m", "y_m", "speed_m_per_s"


class PathError(HeadingctlError):
    """A path that cannot be built or cannot be driven (named by file and line where known)."""


class PathWarning(UserWarning):
    """A path that can be steered but not held at the given speed (lateral grip)."""


def wrap_angle(a: float) -> float:
    """``a`` [rad] wrapped into [−π, π)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _frozen(a: object) -> np.ndarray:
    arr = np.array(a, dtype=float, ndmin=1)
    arr.setflags(write=False)
    return arr


class PathPoint(NamedTuple):
    """A point of a path (floats, or arrays for an array of s)."""

    x: float
    y: float
    heading: float
    curvature: float
    speed: float | None


class Closest(NamedTuple):
    """The point of a path nearest to a given point.

    Attributes
    ----------
    s : float [m]
        Arc length of the nearest point.
    e : float [m]
        Cross-track error of the given point, > 0 left of the path.
    heading : float [rad]
        Path heading at ``s`` (unwrapped).
    """

    s: float
    e: float
    heading: float


#: The curve a path is sampled from: u -> (x, y, x', y', x'', y'') as arrays.
Curve = Callable[[np.ndarray], tuple[np.ndarray, ...]]

# 6-point Gauss-Legendre rule on [-1, 1]: exact for polynomials of degree 11.
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(6)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Path:
    """A path sampled uniformly in arc length (immutable; arrays are read-only).

    Attributes
    ----------
    s : ndarray [m]
        Arc length, ``0, h, 2h, …, length``.
    x, y : ndarray [m]
        Position.
    heading : ndarray [rad]
        ψ, counter-clockwise from the X axis, unwrapped (no jumps of 2π).
    curvature : ndarray [1/m]
        κ = dψ/ds, > 0 turning left.
    speed : ndarray [m/s], optional
        Speed profile, if the path has one.
    closed : bool
        The path is a loop: its last sample is its first.
    name : str
        What the path is (``"circle R = 20 m"``).
    source : str
        Where it came from (a file path), for messages.
    waypoint_s : ndarray [m], optional
        Arc length of each waypoint it was built from.
    waypoint_lines : tuple of int
        The file line of each waypoint, if read from a file.

    Examples
    --------
    >>> t = np.linspace(0.0, 2 * np.pi, 2001)
    >>> p = Path(s=10 * t, x=10 * np.sin(t), y=10 * (1 - np.cos(t)), heading=t,
    ...          curvature=np.full_like(t, 0.1), closed=True)
    >>> c = p.closest(0.0, 1.0)   # 1 m inside the circle: 9 m left of the path
    >>> round(c.s, 9), round(c.e, 9), round(c.heading, 9)
    (0.0, 1.0, 0.0)
    """

    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    curvature: np.ndarray
    speed: np.ndarray | None = None
    closed: bool = False
    name: str = ""
    source: str = ""
    waypoint_s: np.ndarray | None = None
    waypoint_lines: tuple[int, ...] = ()
    _cos: np.ndarray = field(init=False, repr=False)
    _sin: np.ndarray = field(init=False, repr=False)
    _h: float = field(init=False, repr=False)
    _turn: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        names = ("s", "x", "y", "heading", "curvature")
        for n in names:
            object.__setattr__(self, n, _frozen(getattr(self, n)))
        size = self.s.size
        for n in names:
            a = getattr(self, n)
            if a.ndim != 1 or a.size != size:
                raise ParameterError(
                    f"Path.{n}",
                    f"{a.size} values",
                    f"a 1-D array of {size} values, as many as Path.s",
                )
            if not np.all(np.isfinite(a)):
                raise ParameterError(f"Path.{n}", "non-finite values", "finite numbers")
        if size < 2:
            raise ParameterError("Path.s", f"{size} samples", "at least 2 samples")
        h = np.diff(self.s)
        if self.s[0] != 0.0 or np.any(h <= 0) or np.ptp(h) > 1e-9 * h.mean():
            raise ParameterError(
                "Path.s", self.s[:3].tolist(), "uniformly spaced and increasing from 0 m"
            )
        if np.any(np.abs(np.diff(self.heading)) >= math.pi):
            raise ParameterError(
                "Path.heading",
                "a jump of π or more between samples",
                "unwrapped (continuous) angles in rad",
            )
        if self.speed is not None:
            object.__setattr__(self, "speed", _frozen(self.speed))
            v = self.speed
            if v.shape != self.s.shape or not np.all(np.isfinite(v)) or np.any(v < 0):
                raise ParameterError(
                    "Path.speed", "a bad profile", f"{size} finite numbers >= 0 m/s, one per sample"
                )
        if self.waypoint_s is not None:
            object.__setattr__(self, "waypoint_s", _frozen(self.waypoint_s))
        object.__setattr__(self, "waypoint_lines", tuple(self.waypoint_lines))
        if self.closed:
            scale = max(1.0, float(np.max(np.hypot(self.x, self.y))))
            gap = math.hypot(self.x[-1] - self.x[0], self.y[-1] - self.y[0])
            turns = (self.heading[-1] - self.heading[0]) / (2 * math.pi)
            if gap > 1e-9 * scale or abs(turns - round(turns)) > 1e-9:
                raise ParameterError(
                    "Path.closed", True, "a path whose last sample is its first, same tangent"
                )
        object.__setattr__(self, "_cos", _frozen(np.cos(self.heading)))
        object.__setattr__(self, "_sin", _frozen(np.sin(self.heading)))
        object.__setattr__(self, "_h", float(self.s[-1]) / (size - 1))
        object.__setattr__(self, "_turn", float(self.heading[-1] - self.heading[0]))

    # ------------------------------------------------------------------ geometry
    @property
    def length(self) -> float:
        """Arc length of the path (one lap if closed), m."""
        return float(self.s[-1])

    @property
    def spacing(self) -> float:
        """Arc length between samples, m."""
        return self._h

    @property
    def turning(self) -> float:
        """Total heading change along the path (per lap), rad."""
        return self._turn

    def _segment(self, j: Any, t: Any, lap: Any) -> tuple[Any, ...]:
        """The Hermite curve on interval ``j`` at fraction ``t`` (ints/floats or arrays alike)."""
        h = self._h
        t2 = t * t
        t3 = t2 * t
        h00, h10 = 2 * t3 - 3 * t2 + 1, (t3 - 2 * t2 + t) * h
        h01, h11 = -2 * t3 + 3 * t2, (t3 - t2) * h
        k, c, sn, j1 = self.curvature, self._cos, self._sin, j + 1
        x = h00 * self.x[j] + h10 * c[j] + h01 * self.x[j1] + h11 * c[j1]
        y = h00 * self.y[j] + h10 * sn[j] + h01 * self.y[j1] + h11 * sn[j1]
        psi = h00 * self.heading[j] + h10 * k[j] + h01 * self.heading[j1] + h11 * k[j1]
        psi = psi + lap * self._turn
        kap = (1 - t) * k[j] + t * k[j1]
        v = None if self.speed is None else (1 - t) * self.speed[j] + t * self.speed[j1]
        return x, y, psi, kap, v

    def _point(self, s: float) -> tuple[float, float, float, float]:
        """x, y, ψ, κ at one arc length (the scalar form of :meth:`_eval`, for speed)."""
        L, h, last = float(self.s[-1]), self._h, self.s.size - 1
        lap = 0.0
        if self.closed:
            lap = math.floor(s / L)
            s = s - lap * L
        elif s < 0.0 or s > L:
            end = 0 if s < 0.0 else last
            d = s - float(self.s[end])
            return (
                float(self.x[end] + d * self._cos[end]),
                float(self.y[end] + d * self._sin[end]),
                float(self.heading[end]),
                0.0,
            )
        j = min(max(int(s / h), 0), last - 1)
        t = min(max((s - float(self.s[j])) / h, 0.0), 1.0)
        x, y, psi, kap, _v = self._segment(j, t, lap)
        return float(x), float(y), float(psi), float(kap)

    def _eval(self, s: np.ndarray) -> tuple[np.ndarray, ...]:
        """x, y, ψ, κ, speed at the arc lengths ``s`` (arrays), see the module notes."""
        s = np.asarray(s, dtype=float)
        L, last = self.length, self.s.size - 1
        if self.closed:
            lap = np.floor(s / L)
            sm = s - lap * L
        else:
            lap = np.zeros_like(s)
            sm = np.clip(s, 0.0, L)
        j = np.clip((sm / self.spacing).astype(np.int64), 0, last - 1)
        t = np.clip((sm - self.s[j]) / self.spacing, 0.0, 1.0)
        x, y, psi, kap, v = self._segment(j, t, lap)
        if not self.closed:
            # straight continuation along the end tangents
            for end, beyond in ((0, s < 0.0), (last, s > L)):
                if np.any(beyond):
                    d = s - self.s[end]
                    x = np.where(beyond, self.x[end] + d * self._cos[end], x)
                    y = np.where(beyond, self.y[end] + d * self._sin[end], y)
                    psi = np.where(beyond, self.heading[end], psi)
                    kap = np.where(beyond, 0.0, kap)
        return x, y, psi, kap, v

    def at(self, s: float | np.ndarray) -> PathPoint:
        """Position, heading, curvature and speed at arc length ``s`` [m] (a float or an array).

        ``speed`` is None for a path without a speed profile.
        """
        arr = np.asarray(s, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ParameterError("s", s, "finite arc lengths in m")
        x, y, psi, kap, v = self._eval(np.atleast_1d(arr))
        if arr.ndim == 0:
            return PathPoint(
                float(x[0]),
                float(y[0]),
                float(psi[0]),
                float(kap[0]),
                None if v is None else float(v[0]),
            )
        return PathPoint(x, y, psi, kap, v)

    def closest(
        self, x: float, y: float, *, near: float | None = None, window: float = DEFAULT_WINDOW
    ) -> Closest:
        """The point of the path nearest to (x, y) [m].

        Parameters
        ----------
        x, y : float [m]
        near : float [m], optional
            The arc length found last time. The search then looks only within ``window``
            of it, so a path that comes back near itself (a closed course, a figure eight
            crossing itself) is followed along the branch being driven. If the nearest
            sample in the window lies on the window's edge (the point moved farther than
            the window since), the whole path is searched instead.
        window : float [m]
            Half-width of that search.

        Returns
        -------
        Closest
            ``(s, e, heading)``: arc length, cross-track error (> 0 left of the path) and
            the path heading there. With ``near`` on a closed path, ``s`` is on the lap of
            ``near`` (continuous with it); without, in [0, length).

        Notes
        -----
        The nearest sample is found by brute force over the candidates, then the foot of
        the perpendicular is refined by Newton's method on (q − p(s))·t(s) = 0 (step
        ``along / (1 − κ e)``, each step kept within one sample spacing, except on the
        straight continuation of an open path's ends), on the Hermite curve of :meth:`at`;
        it converges to rounding in two or three steps.
        """
        x, y = _COORDINATE.check("x", x), _COORDINATE.check("y", y)
        n = self.s.size
        h = self._h

        def d2(idx: np.ndarray | slice) -> np.ndarray:
            return (self.x[idx] - x) ** 2 + (self.y[idx] - y) ** 2

        i = None
        if near is not None:
            if not math.isfinite(near) or not (math.isfinite(window) and window > 0):
                raise ParameterError(
                    "near/window", (near, window), "a finite arc length and a window > 0 m"
                )
            k = int(window / h) + 1
            distinct = n - 1 if self.closed else n
            if 2 * k + 1 < distinct:
                if self.closed:
                    c = round((near % self.length) / h)
                    idx = (c + np.arange(-k, k + 1)) % (n - 1)
                    pos = int(np.argmin(d2(idx)))
                    edge = pos in (0, idx.size - 1)
                    i = None if edge else int(idx[pos])
                else:
                    c = min(max(round(near / h), 0), n - 1)
                    lo, hi = max(0, c - k), min(n, c + k + 1)
                    pos = lo + int(np.argmin(d2(slice(lo, hi))))
                    edge = (pos == lo and lo > 0) or (pos == hi - 1 and hi < n)
                    i = None if edge else pos
        if i is None:
            i = int(np.argmin(d2(slice(0, n - 1) if self.closed else slice(None))))
        s, L = float(self.s[i]), self.length
        tol = 1e-12 * max(1.0, L)
        for _ in range(12):
            px, py, psi, kap = self._point(s)
            c, sn = math.cos(psi), math.sin(psi)
            dx, dy = x - px, y - py
            along = dx * c + dy * sn
            e = dy * c - dx * sn
            denom = 1.0 - kap * e
            step = along / denom if denom > 1e-3 else along
            outward = not self.closed and ((s <= 0.0 and step < 0) or (s >= L and step > 0))
            if not outward:  # off the ends the path is straight: Newton's step is exact
                step = min(max(step, -h), h)
            s += step
            if abs(step) <= tol:
                break
        if self.closed:
            s = s % self.length
            if near is not None:
                s += round((near - s) / self.length) * self.length
        px, py, psi, _k = self._point(s)
        e = (y - py) * math.cos(psi) - (x - px) * math.sin(psi)
        return Closest(s, e, psi)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_curve(
        cls,
        curve: Curve,
        u_start: float,
        u_end: float,
        *,
        spacing: float = DEFAULT_SPACING,
        closed: bool = False,
        name: str = "",
        source: str = "",
    ) -> Path:
        """Sample a parametric curve at uniform arc length.

        Parameters
        ----------
        curve : callable
            ``curve(u) -> (x, y, x', y', x'', y'')`` for an array ``u``, derivatives with
            respect to u (any regular parametrisation: |c'(u)| > 0).
        u_start, u_end : float
            Parameter range.
        spacing : float [m]
            Target sample spacing; the actual one divides the length evenly.
        closed : bool
            The curve is a loop over [u_start, u_end].
        """
        _check_spacing(spacing)
        s_k, u_k, _arc = _arc_parametrise(curve, u_start, u_end, spacing)
        x, y, dx, dy, ddx, ddy = curve(u_k)
        speed = np.hypot(dx, dy)
        heading = np.unwrap(np.arctan2(dy, dx))
        curvature = (dx * ddy - dy * ddx) / speed**3
        if closed:
            x, y = x.copy(), y.copy()
            x[-1], y[-1] = x[0], y[0]  # the same point, to rounding
            turns = round((heading[-1] - heading[0]) / (2 * math.pi))
            heading[-1] = heading[0] + 2 * math.pi * turns
            curvature[-1] = curvature[0]
        return cls(
            s=s_k,
            x=x,
            y=y,
            heading=heading,
            curvature=curvature,
            closed=closed,
            name=name,
            source=source,
        )

    @classmethod
    def from_waypoints(
        cls,
        x: Sequence[float],
        y: Sequence[float],
        speed: Sequence[float] | None = None,
        *,
        closed: bool | None = None,
        smoothing: float = 0.0,
        spacing: float = DEFAULT_SPACING,
        name: str = "",
        source: str = "",
        lines: Sequence[int] = (),
    ) -> Path:
        """A smooth path through (or near) waypoints, resampled at uniform arc length.

        Parameters
        ----------
        x, y : sequence of float [m]
            Waypoints in driving order.
        speed : sequence of float [m/s], optional
            Speed at each waypoint; linear in arc length between them.
        closed : bool, optional
            The waypoints form a loop. By default a path is closed when its last waypoint
            repeats its first (that repeat is then dropped).
        smoothing : float [m]
            σ, the RMS distance allowed between waypoints and curve (0: through them).
        spacing : float [m]
            Sample spacing.
        name, source : str
            For messages: what the path is and where it came from.
        lines : sequence of int
            The file line of each waypoint (for messages); by default waypoints are
            named by their number, from 1.

        Raises
        ------
        PathError
            Non-finite values, a repeated waypoint, too few waypoints, a negative speed.
        """
        _check_spacing(spacing)
        if (
            isinstance(smoothing, bool)
            or not isinstance(smoothing, int | float)
            or not math.isfinite(smoothing)
            or smoothing < 0
        ):
            raise ParameterError("smoothing", smoothing, "a finite number >= 0 m")
        px = np.asarray(x, dtype=float).ravel()
        py = np.asarray(y, dtype=float).ravel()
        pv = None if speed is None else np.asarray(speed, dtype=float).ravel()
        where = _Where(source or "waypoints", lines)
        if px.size != py.size or (pv is not None and pv.size != px.size):
            raise PathError(
                f"{where.src}: as many x, y (and speed) values needed: "
                f"{px.size}, {py.size}" + ("" if pv is None else f", {pv.size}")
            )
        for col, arr in ((X_COLUMN, px), (Y_COLUMN, py), (SPEED_COLUMN, pv)):
            if arr is None:
                continue
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                i = int(bad[0])
                raise PathError(where.one(i, f"{col} = {float(arr[i]):g}: must be a finite number"))
        if pv is not None and np.any(pv < 0):
            i = int(np.flatnonzero(pv < 0)[0])
            raise PathError(where.one(i, f"{SPEED_COLUMN} = {pv[i]:g}: must be >= 0 m/s"))
        step = np.hypot(np.diff(px), np.diff(py))
        rep = np.flatnonzero(step < REPEAT_TOLERANCE)
        ends_repeat = px.size >= 2 and math.hypot(px[-1] - px[0], py[-1] - py[0]) < REPEAT_TOLERANCE
        if rep.size:
            i = int(rep[0])
            raise PathError(
                where.two(
                    i,
                    i + 1,
                    f"waypoint ({px[i]:g}, {py[i]:g}) m repeats "
                    "the previous one; remove the repeat",
                )
            )
        if closed is None:
            closed = bool(ends_repeat and px.size > 2)
        if closed and ends_repeat:
            px, py = px[:-1], py[:-1]
            pv = None if pv is None else pv[:-1]
            lines = tuple(lines)[:-1]
            where = _Where(where.src, lines)
        need = 3 if closed else 2
        if px.size < need:
            kind = "a closed path" if closed else "a path"
            raise PathError(
                f"{where.src}: {kind} needs at least {need} distinct waypoints, got {px.size}"
            )
        if closed:
            # FITPACK's periodic fit reads the loop with its first point repeated at the end
            px, py = np.append(px, px[0]), np.append(py, py[0])
            if pv is not None:
                pv = np.append(pv, pv[0])
        m = px.size
        k = min(3, m - 1)
        tck, u = splprep([px, py], s=m * smoothing**2, k=k, per=int(closed), quiet=1)

        def curve(uu: np.ndarray) -> tuple[np.ndarray, ...]:
            x0, y0 = splev(uu, tck)
            x1, y1 = splev(uu, tck, der=1)
            if k >= 2:
                x2, y2 = splev(uu, tck, der=2)
            else:
                x2, y2 = np.zeros_like(uu), np.zeros_like(uu)
            return (
                np.asarray(x0),
                np.asarray(y0),
                np.asarray(x1),
                np.asarray(y1),
                np.asarray(x2),
                np.asarray(y2),
            )

        s_k, u_k, arc = _arc_parametrise(curve, float(u[0]), float(u[-1]), spacing)
        x0, y0, dx, dy, ddx, ddy = curve(u_k)
        sp = np.hypot(dx, dy)
        if np.any(sp <= 0):
            raise PathError(
                f"{where.src}: the spline through the waypoints has a cusp; check their order"
            )
        heading = np.unwrap(np.arctan2(dy, dx))
        curvature = (dx * ddy - dy * ddx) / sp**3
        if closed:
            x0, y0 = x0.copy(), y0.copy()
            x0[-1], y0[-1] = x0[0], y0[0]
            turns = round((heading[-1] - heading[0]) / (2 * math.pi))
            heading[-1] = heading[0] + 2 * math.pi * turns
            curvature[-1] = curvature[0]
        wp_s = arc(np.asarray(u, dtype=float))
        v_k = None if pv is None else np.interp(s_k, wp_s, pv)
        if closed:
            wp_s = wp_s[:-1]
        return cls(
            s=s_k,
            x=x0,
            y=y0,
            heading=heading,
            curvature=curvature,
            speed=v_k,
            closed=bool(closed),
            name=name,
            source=source,
            waypoint_s=wp_s,
            waypoint_lines=tuple(lines),
        )

    @classmethod
    def from_csv(
        cls,
        path: str | FilePath,
        *,
        closed: bool | None = None,
        smoothing: float = 0.0,
        spacing: float = DEFAULT_SPACING,
    ) -> Path:
        """Read waypoints from a CSV file and build the path (see :meth:`from_waypoints`).

        The file is UTF-8 (a byte-order mark is accepted), with a header naming the columns
        ``x_m``, ``y_m`` and optionally ``speed_m_per_s`` (any order, SI units). Blank
        lines and lines starting with ``#`` are skipped. Every problem is reported as
        ``FILE: line N: …`` (the line as a text editor numbers it).
        """
        p = FilePath(path)
        text = read_text(p, what="a waypoint CSV file", bom=True)
        rows = [
            (n, r)
            for n, r in enumerate(csv.reader(text.splitlines()), start=1)
            if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")
        ]
        if not rows:
            raise PathError(f"{p}: empty; expected a header '{X_COLUMN},{Y_COLUMN}' and rows")
        hline, header = rows[0][0], [c.strip() for c in rows[0][1]]
        allowed = (X_COLUMN, Y_COLUMN, SPEED_COLUMN)
        for c in header:
            if c not in allowed:
                raise PathError(
                    f"{p}: line {hline}: column {c!r} is not one of {', '.join(allowed)}"
                )
        if len(set(header)) != len(header):
            raise PathError(f"{p}: line {hline}: a column is named twice: {','.join(header)}")
        for c in (X_COLUMN, Y_COLUMN):
            if c not in header:
                raise PathError(
                    f"{p}: line {hline}: column {c!r} missing; the header must "
                    f"name {X_COLUMN},{Y_COLUMN} (and optionally {SPEED_COLUMN})"
                )
        cols: dict[str, list[float]] = {c: [] for c in header}
        lines: list[int] = []
        for n, row in rows[1:]:
            if len(row) != len(header):
                raise PathError(
                    f"{p}: line {n}: {len(row)} fields, expected {len(header)} ({','.join(header)})"
                )
            for c, cell in zip(header, row, strict=True):
                try:
                    v = float(cell)
                except ValueError:
                    raise PathError(
                        f"{p}: line {n}: {c} = {cell.strip()!r} is not a number"
                    ) from None
                cols[c].append(v)
            lines.append(n)
        return cls.from_waypoints(
            cols[X_COLUMN],
            cols[Y_COLUMN],
            cols.get(SPEED_COLUMN),
            closed=closed,
            smoothing=smoothing,
            spacing=spacing,
            name=p.name,
            source=str(p),
            lines=lines,
        )

    def stretch(self, mask: np.ndarray) -> str:
        """Where the first run of True samples of ``mask`` lies, in words (for messages).

        Names the waypoints' file lines around it when the path was read from a file.
        """
        idx = np.flatnonzero(mask)
        if idx.size == 0:
            return ""
        a = int(idx[0])
        gaps = np.flatnonzero(np.diff(idx) > 1)
        b = int(idx[gaps[0]]) if gaps.size else int(idx[-1])
        s0, s1 = float(self.s[a]), float(self.s[b])
        at = f"s = {s0:.2f} m" if b == a else f"s = {s0:.2f}-{s1:.2f} m"
        if self.waypoint_s is not None and len(self.waypoint_s):
            ws = np.asarray(self.waypoint_s)
            lo = max(int(np.searchsorted(ws, s0, side="right")) - 1, 0)
            hi = min(int(np.searchsorted(ws, s1, side="left")), ws.size - 1)
            names = self.waypoint_lines or tuple(range(1, ws.size + 1))
            word = "line" if self.waypoint_lines else "waypoint"
            where = f"{word} {names[lo]}" if lo == hi else f"{word}s {names[lo]}-{names[hi]}"
            at = f"{where} ({at})"
        src = self.source or self.name or "path"
        return f"{src}: {at}"


class _Where:
    """Names waypoints in messages: by file line when known, else by number from 1."""

    def __init__(self, src: str, lines: Sequence[int]) -> None:
        self.src = src
        self.lines = tuple(lines)

    def name(self, i: int) -> str:
        return str(self.lines[i]) if self.lines else str(i + 1)

    def one(self, i: int, msg: str) -> str:
        word = "line" if self.lines else "waypoint"
        return f"{self.src}: {word} {self.name(int(i))}: {msg}"

    def two(self, i: int, j: int, msg: str) -> str:
        word = "lines" if self.lines else "waypoints"
        return f"{self.src}: {word} {self.name(i)} and {self.name(j)}: {msg}"


def _check_spacing(spacing: float) -> None:
    if (
        isinstance(spacing, bool)
        or not isinstance(spacing, int | float)
        or not math.isfinite(spacing)
        or not 1e-4 <= spacing <= 10.0
    ):
        raise ParameterError("spacing", spacing, "a finite number in [0.0001, 10] m")


def _arc_parametrise(
    curve: Curve, u0: float, u1: float, spacing: float
) -> tuple[np.ndarray, np.ndarray, Callable[[np.ndarray], np.ndarray]]:
    """Uniform arc-length samples of a curve: (s_k, u_k, s(u)).

    The arc length s(u) = ∫|c'| is integrated by 6-point Gauss–Legendre quadrature on a
    fine grid of the parameter (at least 4096 intervals, and at least one per sample); the
    parameter of each sample is first interpolated, then corrected by two Newton steps
    u ← u − (s(u) − s_k)/|c'(u)|, which settle it to rounding.
    """

    def speed(u: np.ndarray) -> np.ndarray:
        _x, _y, dx, dy, _ddx, _ddy = curve(u)
        return np.hypot(dx, dy)

    probe = np.linspace(u0, u1, 4097)
    px, py = curve(probe)[:2]
    rough = float(np.sum(np.hypot(np.diff(px), np.diff(py))))
    m = max(4096, math.ceil(rough / spacing))
    grid = np.linspace(u0, u1, m + 1)

    def gauss(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        mid, half = (a + b) / 2, (b - a) / 2
        q = mid[:, None] + half[:, None] * _GL_NODES[None, :]
        return (speed(q.ravel()).reshape(q.shape) * _GL_WEIGHTS).sum(axis=1) * half

    cum = np.concatenate([[0.0], np.cumsum(gauss(grid[:-1], grid[1:]))])
    length = float(cum[-1])
    if not length > 0:
        raise PathError("the path has zero length")

    def arc(u: np.ndarray) -> np.ndarray:
        j = np.clip(np.searchsorted(grid, u, side="right") - 1, 0, m - 1)
        return cum[j] + gauss(grid[j], u)

    count = max(1, round(length / spacing))
    s_k = np.linspace(0.0, length, count + 1)
    u_k = np.interp(s_k, cum, grid)
    for _ in range(2):
        u_k = u_k - (arc(u_k) - s_k) / speed(u_k)
    u_k[0], u_k[-1] = u0, u1
    return s_k, u_k, arc


def check_drivable(
    path: Path,
    *,
    wheelbase: float,
    steering_limit: float,
    speed: float | None = None,
    friction: float | None = None,
    understeer_gradient: float = 0.0,
    gravity: float = GRAVITY,
) -> list[str]:
    """Check that a vehicle can steer the path and, optionally, hold it at speed.

    Parameters
    ----------
    path : Path
    wheelbase : float [m]
        l.
    steering_limit : float [rad]
        δ_max, the front-wheel angle limit.
    speed : float [m/s], optional
        The speed to check at; by default the path's own speed profile (and only the
        speed-free kinematic check without either).
    friction : float [-], optional
        Tire-road friction coefficient μ; when given, the lateral acceleration V² |κ| is
        checked against μ g.
    understeer_gradient : float [rad/(m/s²)]
        K of the linear bicycle model (``models.bicycle.understeer_gradient``); 0 checks
        the kinematic limit.
    gravity : float [m/s²]

    Returns
    -------
    list of str
        The warnings issued (also raised as :class:`PathWarning`).

    Raises
    ------
    PathError
        Where the steady steering angle the curvature needs, δ = atan(l κ) + K V² κ
        (kinematic geometry plus the understeer term), exceeds δ_max; with K = 0 this is
        |κ| > κ_max = tan(δ_max)/l at any speed. The message names the first such stretch
        (file lines of the waypoints around it) and the tightest radius allowed.
    """
    wheelbase = _WHEELBASE.check("wheelbase", wheelbase)
    steering_limit = _STEERING_LIMIT.check("steering_limit", steering_limit)
    if speed is not None:
        speed = _SPEED.check("speed", speed)
    if friction is not None:
        friction = _FRICTION.check("friction", friction)
    understeer_gradient = _UNDERSTEER_GRADIENT.check("understeer_gradient", understeer_gradient)
    kappa = np.abs(path.curvature)
    v = (
        np.full_like(kappa, float(speed))
        if speed is not None
        else (np.asarray(path.speed) if path.speed is not None else np.zeros_like(kappa))
    )
    needed = np.arctan(wheelbase * kappa) + understeer_gradient * v**2 * kappa
    over = needed > steering_limit
    if np.any(over):
        i = int(np.argmax(np.where(over, kappa, -1.0)))
        kmax = math.tan(steering_limit) / wheelbase
        at_speed = f" at {v[i]:g} m/s" if understeer_gradient != 0.0 else ""
        raise PathError(
            f"{path.stretch(over)}: curvature {kappa[i]:.4g} 1/m (radius {1 / kappa[i]:.3g} m) "
            f"needs a steering angle of {needed[i] / DEG:.1f}°{at_speed}, beyond the limit "
            f"{steering_limit / DEG:.1f}° (wheelbase {wheelbase:g} m: kinematic limit "
            f"κ_max = tan(δ_max)/l = {kmax:.4g} 1/m, radius {1 / kmax:.3g} m)"
        )
    issued: list[str] = []
    if friction is not None:
        ay = v**2 * kappa
        grip = friction * gravity
        over = ay > grip
        if np.any(over):
            i = int(np.argmax(np.where(over, ay, -1.0)))
            msg = (
                f"{path.stretch(over)}: lateral acceleration V² κ = {ay[i]:.3g} m/s² at "
                f"{v[i]:g} m/s (radius {1 / kappa[i]:.3g} m) exceeds the grip μ g = "
                f"{grip:.3g} m/s² (μ = {friction:g}); highest speed on that radius "
                f"{math.sqrt(grip / kappa[i]):.3g} m/s"
            )
            warnings.warn(msg, PathWarning, stacklevel=2)
            issued.append(msg)
    return issued

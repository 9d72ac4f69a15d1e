"""Path trackers: laws that turn the vehicle's pose and the path into a heading reference.

Each tracker gives the heading reference ψ_ref for the designed heading loop, and, where
the law is naturally a steering law (pure pursuit, Stanley), also the front-wheel angle δ
it would command, so that it can drive the steering directly too.

Conventions
-----------
- Pose (X, Y, ψ): the position [m] of the vehicle's reference point (the CG in the bicycle
  models) and its heading [rad, counter-clockwise from the X axis]. The laws find their
  own points from :class:`Geometry`: the rear axle lr behind it, the front axle lf ahead.
- Cross-track error e [m] > 0 when the point is **left** of the path
  (:meth:`headingctl.paths.Path.closest`), heading error ψ_path − ψ wrapped to [−π, π).
- δ > 0 steers left (ψ grows), as in :mod:`headingctl.models.bicycle`. A law steering back
  to the path therefore turns right for e > 0: the laws below carry a minus sign in front
  of e that the textbook forms (which measure e positive to the right) do not.
- ψ_ref is returned within π of the vehicle's own (unwrapped) heading, so the heading
  loop's error ψ_ref − ψ never jumps by 2π.
- Speed V [m/s] ≥ 0 (forward driving). The laws do not clip δ: the steering limit is the
  actuator's.

Laws (the parameters, their defaults and ranges are in each record's docstring):

pure pursuit (R. C. Coulter, CMU-RI-TR-92-01, 1992)
    Lookahead L_d = L0 + k V. The goal point is the first point of the path ahead of the
    rear axle's nearest point at distance L_d from the rear axle; η is the angle from the
    vehicle's heading to it; the arc through the rear axle and the goal point needs
    δ = atan(2 l sin η / L_d). As a heading reference: the line of sight to the goal point,
    ψ_ref = ψ + η.
Stanley (G. M. Hoffmann et al., ACC 2007; S. Thrun et al., J. Field Robotics 2006)
    At the front axle: δ = (ψ_path − ψ) − atan(k e_f / (k_s + V)), e_f the front axle's
    cross-track error, k_s > 0 a softening speed that keeps the law finite at V → 0. As a
    heading reference: ψ_ref = ψ + δ = ψ_path − atan(k e_f / (k_s + V)).
heading plus cross-track ("heading-xte")
    ψ_ref = ψ_path − atan(k e / max(V, V_min)) at the reference point; V_min > 0 keeps the
    correction finite and continuous in e as V → 0 (it then acts as if driving at V_min).
    With the heading held at ψ_ref, ė = V sin(ψ_ref − ψ_path) = −k e / √(1 + (k e/V)²):
    e decays as exp(−k t) while k |e| ≪ V.

Adding a tracker is one frozen record class (deriving :class:`Described`, parameters
declared with :func:`param`, a ``name`` and a ``command`` method) and one line that adds
its default instance to :data:`TRACKERS` (a :class:`headingctl.registry.Registry`, like
the plants and controllers); nothing else tests for a tracker's name. A parameter
declared with ``tune = (lo, hi)`` is one that :func:`headingctl.tuning.tune_tracker`
(``headingctl follow --tune``) searches; each built-in tracker declares one, the gain that
sets how hard it steers back at a given speed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, field, fields
from typing import Any, ClassVar, NamedTuple, Protocol

import numpy as np
from scipy.optimize import brentq

from .errors import ParameterError
from .paths import Path, wrap_angle
from .ranges import Range
from .registry import Registry

__all__ = [
    "TRACKERS",
    "Described",
    "Geometry",
    "HeadingXte",
    "PurePursuit",
    "Stanley",
    "Tracker",
    "TrackerCommand",
    "heading_xte",
    "heading_xte_reference",
    "make_tracker",
    "param",
    "pure_pursuit",
    "pure_pursuit_steering",
    "stanley",
    "stanley_steering",
]


def param(
    default: Any,
    unit: str,
    doc: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    tune: tuple[float, float] | None = None,
) -> Any:
    """Declare a tracker parameter: its default (``MISSING``: required), unit, range, meaning.

    ``tune = (lo, hi)`` declares it tunable (:func:`headingctl.tuning.tune_tracker`) over
    [lo, hi] (SI), a part of its valid range that holds its default; a parameter without
    ``tune`` is held at its value while the tunable ones are searched.
    """
    valid = Range(unit, gt=gt, ge=ge, lt=lt, le=le)
    if tune is not None:
        lo, hi = (float(x) for x in tune)
        if not (lo < hi and valid.contains(lo) and valid.contains(hi)):
            raise ValueError(f"tune = {tune!r}: must be (lo, hi), lo < hi, within {valid}")
        if default is not MISSING and not lo <= default <= hi:
            raise ValueError(f"tune = {tune!r}: must hold the default {default!r}")
        tune = (lo, hi)
    meta = {"range": valid, "unit": unit, "doc": doc, "tune": tune}
    return field(default=default, metadata=meta)


def _validate(obj: Any) -> None:
    cls = type(obj).__name__
    for f in fields(obj):
        if "range" in f.metadata:
            f.metadata["range"].check(f"{cls}.{f.name}", getattr(obj, f.name))


_SPEED = Range("m/s", ge=0.0)


def _speed(v: float) -> float:
    return _SPEED.check("speed", v)


class TrackerCommand(NamedTuple):
    """What a tracker gives for one pose.

    Attributes
    ----------
    heading_ref : float [rad]
        ψ_ref for the heading loop, within π of the vehicle's heading.
    steering : float [rad] or None
        The front-wheel angle the law commands (None for a law that is not a steering law).
    s : float [m]
        Arc length of the nearest path point to the law's own point (rear axle, front axle
        or reference point); pass it back as ``near`` next time.
    cross_track_error : float [m]
        That point's cross-track error (> 0 left of the path).
    path_heading : float [rad]
        Path heading at ``s``.
    """

    heading_ref: float
    steering: float | None
    s: float
    cross_track_error: float
    path_heading: float


@dataclass(frozen=True, slots=True, kw_only=True)
class Geometry:
    """Where the axles are relative to the pose's reference point.

    Attributes
    ----------
    lf : float [m]
        Reference point to front axle (> 0).
    lr : float [m]
        Reference point to rear axle (≥ 0; 0 when the pose is the rear axle's).
    """

    lf: float = param(MISSING, "m", "reference point to front axle", gt=0, le=20)
    lr: float = param(MISSING, "m", "reference point to rear axle", ge=0, le=20)

    def __post_init__(self) -> None:
        _validate(self)

    @property
    def wheelbase(self) -> float:
        """l = lf + lr, m."""
        return self.lf + self.lr

    @classmethod
    def of(cls, vehicle: Any) -> Geometry:
        """From a record with ``lf``, ``lr`` (a :class:`~headingctl.params.Vehicle`): pose at CG."""
        return cls(lf=vehicle.lf, lr=vehicle.lr)


class Tracker(Protocol):
    """What every tracker offers (the registry :data:`TRACKERS` holds a default instance each)."""

    name: ClassVar[str]

    def command(
        self,
        path: Path,
        x: float,
        y: float,
        psi: float,
        speed: float,
        *,
        geometry: Geometry,
        near: float | None = None,
    ) -> TrackerCommand: ...

    def describe(self) -> dict[str, Any]: ...

    def tunable(self) -> dict[str, tuple[float, float]]: ...


class Described:
    """``describe()`` for a parameter record: name, and each parameter's value and range."""

    __slots__ = ()

    def describe(self) -> dict[str, Any]:
        """``{"name": …, "parameters": {field: {value, unit, range, doc}}}``."""
        out: dict[str, Any] = {}
        for f in fields(self):  # type: ignore[arg-type]
            meta = dict(f.metadata)
            out[f.name] = {
                "value": getattr(self, f.name),
                "default": f.default,
                "unit": meta["unit"],
                "range": meta["range"].describe(),
                "tune": None if meta.get("tune") is None else list(meta["tune"]),
                "doc": meta["doc"],
            }
        return {"name": type(self).name, "parameters": out}  # type: ignore[attr-defined]

    def tunable(self) -> dict[str, tuple[float, float]]:
        """The tunable parameters, in declaration order: ``{name: (lo, hi)}`` (SI)."""
        return {
            f.name: f.metadata["tune"]
            for f in fields(self)  # type: ignore[arg-type]
            if f.metadata.get("tune") is not None
        }


def _near_heading(target: float, psi: float) -> float:
    """``target`` shifted by whole turns to lie within π of ``psi``."""
    return psi + wrap_angle(target - psi)


# ---------------------------------------------------------------------- scalar laws
def pure_pursuit_steering(eta: float, distance: float, wheelbase: float) -> float:
    """δ = atan(2 l sin η / d) [rad]: the arc from the rear axle to a goal point.

    The goal point lies at distance d [m] from the rear axle, at angle η [rad] from the
    heading; the circle through the rear axle, tangent to the heading, through the goal
    point has curvature 2 sin η / d, and a kinematic bicycle of wheelbase l [m] drives it
    with δ = atan(l κ).
    """
    return math.atan(2.0 * wheelbase * math.sin(eta) / distance)


def stanley_steering(
    heading_error: float, cross_track_error: float, speed: float, gain: float, softening: float
) -> float:
    """δ = (ψ_path − ψ) − atan(k e_f / (k_s + V)) [rad] (e_f > 0 left of the path).

    ``atan2`` keeps it defined (±π/2 for e ≠ 0, 0 on the path) when k_s + V = 0.
    """
    return heading_error - math.atan2(gain * cross_track_error, softening + speed)


def heading_xte_reference(
    path_heading: float, cross_track_error: float, speed: float, gain: float, min_speed: float
) -> float:
    """ψ_ref = ψ_path − atan(k e / max(V, V_min)) [rad] (e > 0 left of the path)."""
    return path_heading - math.atan(gain * cross_track_error / max(speed, min_speed))


# ---------------------------------------------------------------------- laws on a path
def _goal_point(
    path: Path, s0: float, xr: float, yr: float, lookahead: float
) -> tuple[float, float, float]:
    """The first point ahead of s0 at distance ``lookahead`` from (xr, yr): (s, x, y).

    Scans the path forward from s0 in blocks of samples for the first sample at least
    ``lookahead`` away, then solves |p(s) − r| = L_d by Brent's method in the last interval.
    If the path starts farther than L_d away (the rear axle is off the path by more than
    the lookahead) or no point is found within a lap (a closed path inside the circle of
    radius L_d), the point at arc length L_d ahead of s0 is used instead.
    """
    h = path.spacing

    def dist(s: float) -> float:
        px, py, _psi, _k = path._point(s)
        return math.hypot(px - xr, py - yr) - lookahead

    if dist(s0) >= 0.0:
        s1 = s0 + lookahead
    else:
        limit = s0 + (
            path.length if path.closed else max(path.length - s0, 0.0) + 2.0 * lookahead + 1.0
        )
        block = max(16, int(2.0 * lookahead / h) + 2)
        a = s0
        s1 = None
        while a < limit and s1 is None:
            grid = a + h * np.arange(1, block + 1)
            x, y = path._eval(grid)[:2]
            over = np.flatnonzero(np.hypot(x - xr, y - yr) >= lookahead)
            if over.size:
                k = int(over[0])
                lo = a if k == 0 else float(grid[k - 1])
                s1 = brentq(dist, lo, float(grid[k]), xtol=1e-13, rtol=4 * np.finfo(float).eps)
            a = float(grid[-1])
        if s1 is None:
            s1 = s0 + lookahead
    px, py, _psi, _k = path._point(s1)
    return s1, px, py


def pure_pursuit(
    path: Path,
    x: float,
    y: float,
    psi: float,
    speed: float,
    *,
    geometry: Geometry,
    lookahead_base: float,
    lookahead_gain: float,
    near: float | None = None,
) -> TrackerCommand:
    """Pure pursuit from the rear axle (see the module notes).

    Parameters
    ----------
    path : Path
    x, y, psi : float [m, m, rad]
        Pose of the reference point.
    speed : float [m/s]
    geometry : Geometry
    lookahead_base, lookahead_gain : float [m, s]
        L0 and k of L_d = L0 + k V.
    near : float [m], optional
        Last call's ``s``.

    Returns
    -------
    TrackerCommand
        ψ_ref = ψ + η (line of sight to the goal point), δ = atan(2 l sin η / d) with d the
        goal point's distance (L_d, unless the fallback of :func:`_goal_point` applied);
        ``s`` and the error are the rear axle's.
    """
    v = _speed(speed)
    c, sn = math.cos(psi), math.sin(psi)
    xr, yr = x - geometry.lr * c, y - geometry.lr * sn
    near_pt = path.closest(xr, yr, near=near)
    ld = lookahead_base + lookahead_gain * v
    _s1, gx, gy = _goal_point(path, near_pt.s, xr, yr, ld)
    dx, dy = gx - xr, gy - yr
    eta = wrap_angle(math.atan2(dy, dx) - psi)
    delta = pure_pursuit_steering(eta, math.hypot(dx, dy), geometry.wheelbase)
    return TrackerCommand(psi + eta, delta, near_pt.s, near_pt.e, near_pt.heading)


def stanley(
    path: Path,
    x: float,
    y: float,
    psi: float,
    speed: float,
    *,
    geometry: Geometry,
    gain: float,
    softening: float,
    near: float | None = None,
) -> TrackerCommand:
    """Stanley at the front axle (see the module notes).

    Returns
    -------
    TrackerCommand
        δ = (ψ_path − ψ) − atan(k e_f / (k_s + V)), ψ_ref = ψ + δ; ``s`` and the error
        are the front axle's.
    """
    v = _speed(speed)
    xf, yf = x + geometry.lf * math.cos(psi), y + geometry.lf * math.sin(psi)
    near_pt = path.closest(xf, yf, near=near)
    delta = stanley_steering(wrap_angle(near_pt.heading - psi), near_pt.e, v, gain, softening)
    return TrackerCommand(
        _near_heading(psi + delta, psi), delta, near_pt.s, near_pt.e, near_pt.heading
    )


def heading_xte(
    path: Path,
    x: float,
    y: float,
    psi: float,
    speed: float,
    *,
    gain: float,
    min_speed: float,
    near: float | None = None,
) -> TrackerCommand:
    """Heading plus cross-track at the reference point (see the module notes).

    Returns
    -------
    TrackerCommand
        ψ_ref = ψ_path − atan(k e / max(V, V_min)); no steering command.
    """
    v = _speed(speed)
    near_pt = path.closest(x, y, near=near)
    ref = heading_xte_reference(near_pt.heading, near_pt.e, v, gain, min_speed)
    return TrackerCommand(_near_heading(ref, psi), None, near_pt.s, near_pt.e, near_pt.heading)


# ---------------------------------------------------------------------- the records
@dataclass(frozen=True, slots=True, kw_only=True)
class PurePursuit(Described):
    """Pure pursuit: steer on the arc to a goal point L_d = L0 + k V ahead of the rear axle.

    Attributes
    ----------
    lookahead_base : float [m], default 2.0, in (0, 100]; tuned over [0.5, 20]
        L0, the lookahead at standstill.
    lookahead_gain : float [s], default 0.3, in [0, 10]
        k, the lookahead added per m/s (a preview time). Not tuned: at one speed the law
        depends on L0 and k only through L_d = L0 + k V, so L0 alone spans it.
    """

    name: ClassVar[str] = "pure-pursuit"
    lookahead_base: float = param(
        2.0, "m", "L0, lookahead at standstill", gt=0, le=100, tune=(0.5, 20.0)
    )
    lookahead_gain: float = param(0.3, "s", "k, lookahead per m/s of speed", ge=0, le=10)

    def __post_init__(self) -> None:
        _validate(self)

    def command(
        self,
        path: Path,
        x: float,
        y: float,
        psi: float,
        speed: float,
        *,
        geometry: Geometry,
        near: float | None = None,
    ) -> TrackerCommand:
        """See :func:`pure_pursuit`."""
        return pure_pursuit(
            path,
            x,
            y,
            psi,
            speed,
            geometry=geometry,
            lookahead_base=self.lookahead_base,
            lookahead_gain=self.lookahead_gain,
            near=near,
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class Stanley(Described):
    """Stanley: heading error plus atan of the front axle's cross-track error.

    Attributes
    ----------
    gain : float [1/s], default 1.0, in (0, 50]; tuned over [0.1, 20]
        k. On a straight path the front axle's error decays as exp(−k V t / (k_s + V)).
    softening : float [m/s], default 1.0, in [0, 50]
        k_s, keeps the correction finite at low speed. Not tuned: at one speed the law
        depends on k and k_s only through k / (k_s + V), so k alone spans it.
    """

    name: ClassVar[str] = "stanley"
    gain: float = param(1.0, "1/s", "k, cross-track gain", gt=0, le=50, tune=(0.1, 20.0))
    softening: float = param(1.0, "m/s", "k_s, softening speed", ge=0, le=50)

    def __post_init__(self) -> None:
        _validate(self)

    def command(
        self,
        path: Path,
        x: float,
        y: float,
        psi: float,
        speed: float,
        *,
        geometry: Geometry,
        near: float | None = None,
    ) -> TrackerCommand:
        """See :func:`stanley`."""
        return stanley(
            path,
            x,
            y,
            psi,
            speed,
            geometry=geometry,
            gain=self.gain,
            softening=self.softening,
            near=near,
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class HeadingXte(Described):
    """Heading plus cross-track: ψ_ref = ψ_path − atan(k e / max(V, V_min)).

    Attributes
    ----------
    gain : float [1/s], default 0.5, in (0, 50]; tuned over [0.05, 10]
        k: with the heading held at ψ_ref, e decays as exp(−k t) while k |e| ≪ V.
    min_speed : float [m/s], default 1.0, in (0, 100]
        V_min, the speed the law assumes below it (finite correction at V → 0). Not
        tuned: above V_min the law does not depend on it.
    """

    name: ClassVar[str] = "heading-xte"
    gain: float = param(0.5, "1/s", "k, cross-track gain", gt=0, le=50, tune=(0.05, 10.0))
    min_speed: float = param(1.0, "m/s", "V_min, floor of the speed in k e / V", gt=0, le=100)

    def __post_init__(self) -> None:
        _validate(self)

    def command(
        self,
        path: Path,
        x: float,
        y: float,
        psi: float,
        speed: float,
        *,
        geometry: Geometry,
        near: float | None = None,
    ) -> TrackerCommand:
        """See :func:`heading_xte` (``geometry`` is not used: the law acts at the pose)."""
        return heading_xte(
            path, x, y, psi, speed, gain=self.gain, min_speed=self.min_speed, near=near
        )


#: The trackers by name, each as its instance with the default parameters. A new tracker:
#: its class, and one ``TRACKERS.add(NewTracker())`` line.
TRACKERS: Registry[Any] = Registry("tracker")
TRACKERS.add(PurePursuit())
TRACKERS.add(Stanley())
TRACKERS.add(HeadingXte())


def make_tracker(name: str, options: Mapping[str, float] | None = None) -> Any:
    """The tracker ``name`` with ``options`` (parameter name → value, SI) over its defaults.

    Raises
    ------
    ParameterError
        An unknown tracker or option, or a value out of its range.
    """
    if name not in TRACKERS:
        raise ParameterError("tracker", name, f"one of {', '.join(TRACKERS.names())}")
    cls = type(TRACKERS[name])
    known = [f.name for f in fields(cls)]
    for key in options or {}:
        if key not in known:
            raise ParameterError(f"{name} option", key, f"one of {', '.join(known)}")
    return cls(**dict(options or {}))

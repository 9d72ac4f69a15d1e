"""Path following: a path tracker around the designed heading loop, on a course.

:func:`follow` drives one vehicle over a course (:mod:`headingctl.courses`) or a path
(:mod:`headingctl.paths`) at a constant speed. At every tracker sample (``tracker_rate``,
50 Hz by default) the tracker (:mod:`headingctl.trackers`) reads the vehicle's pose and
gives the heading reference ψ_ref; the heading loop — plant, actuator and controller as in
``simulate``, continuous or digital — is then advanced to the next sample with ψ_ref held
(:func:`headingctl.sim.stepping.advance`), so the loop sees a staircase reference, as a
tracker running on a computer gives it. Every plant works (kinematic, dynamic,
nonlinear): the engines give the position of the vehicle for each of them.

Frames
------
The engine starts the vehicle at (0, 0) heading along its X axis with every state at rest;
the course starts it at its pose (x₀, y₀, ψ₀) (:attr:`headingctl.courses.Course.start`).
The world pose is the engine's turned by ψ₀ and moved to (x₀, y₀); the heading loop's
reference is ψ_ref − ψ₀. The pose is the plant's reference point: the CG for the dynamic
and nonlinear plants, the rear axle for the kinematic plant (the point that does not
slip: its ``reference_point``); the trackers find their own points (front or rear axle)
from it (:class:`headingctl.trackers.Geometry`).

Errors and metrics
------------------
The cross-track error e (> 0 left of the path) and the heading error ψ_path − ψ are those
of the reference point, on the engine's whole output grid: the nearest path point is found
at each tracker sample (:meth:`Path.closest`) and refined at every grid point by Newton's
method on the path's Hermite curve, to rounding. Peaks of the actuator's signals are read
on the output grid, as ``simulate``'s. The footprint (a rectangle, :class:`Footprint`) is
driven over the ISO courses' cones and lanes by :meth:`Course.check_footprint`, which
interpolates between poses so no cone slips between two checks.

A run ends when the footprint has left the ISO course's last lane behind it (or the
reference point has covered the path, ``laps`` times around a closed one), when the
vehicle is more than :data:`LOST_DISTANCE` from the path (``lost``), or at ``duration``.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from .courses import Course, Footprint, FootprintResult, Pose, course_from_spec
from .errors import HeadingctlError, ParameterError
from .paths import Path
from .ranges import Range
from .trackers import TRACKERS, Geometry, make_tracker

__all__ = [
    "DEFAULT_TRACKER_RATE",
    "LOST_DISTANCE",
    "OVERHANG",
    "FollowMetrics",
    "FollowResult",
    "MaxSpeed",
    "default_footprint",
    "failure",
    "find_max_speed",
    "follow",
    "passes",
    "plant_geometry",
]

#: Default rate of the tracker, Hz: 20 ms between path look-ups, ten times faster than
#: the heading loop's bandwidth of a few rad/s.
DEFAULT_TRACKER_RATE = 50.0
#: A vehicle farther than this from the path has lost it: the run ends there, m.
LOST_DISTANCE = 10.0
#: Body overhang ahead of the front and behind the rear axle of the default footprint, m
#: (a small car's: about 0.6-0.8 m in front, 0.5-0.7 m behind).
OVERHANG = 0.6
#: Spacing of the poses handed to the footprint check, s (it interpolates between them).
FOOTPRINT_SPACING = 0.01

_TRACKER_RATE = Range("Hz", gt=0.0, le=1e4)
_LAPS = Range("-", gt=0.0, le=100.0)


def plant_geometry(plant: Any, vehicle: Any) -> Geometry:
    """Where the axles are from the point whose position the engine gives for ``plant``.

    A plant declares that point as ``reference_point`` (``"rear axle"``: the kinematic
    bicycle, whose point without slip it is); otherwise it is the CG.
    """
    if getattr(plant, "reference_point", "cg") == "rear axle":
        return Geometry(lf=vehicle.wheelbase, lr=0.0)
    return Geometry(lf=vehicle.lf, lr=vehicle.lr)


def default_footprint(vehicle: Any, geometry: Geometry, width: float) -> Footprint:
    """The body as a rectangle: the wheelbase plus :data:`OVERHANG` at each end, ``width`` wide.

    Centred on the wheelbase's middle, which lies (lf − lr)/2 ahead of the reference point.
    """
    return Footprint(
        length=vehicle.wheelbase + 2.0 * OVERHANG,
        width=width,
        offset=(geometry.lf - geometry.lr) / 2.0,
    )


@dataclass(frozen=True, slots=True, kw_only=True)
class FollowMetrics:
    """How well a run followed its course (SI units; None where a figure does not apply).

    Attributes
    ----------
    max_cross_track_error, rms_cross_track_error : float [m]
        Of the reference point, over the run.
    max_heading_error, rms_heading_error : float [rad]
        |ψ_path − ψ| at the nearest path point.
    peak_lateral_acceleration : float [m/s²]
    peak_steering_angle : float [rad]
    peak_steering_rate : float or None [rad/s]
        None where the steering angle jumps (the ideal actuator, at each tracker sample).
    voltage_saturated_fraction : float or None [-]
        Share of the run with the motor at its voltage limit (None: no motor).
    steering_saturated_fraction : float [-]
        Share of the run with the steering command at ±δ_max.
    peak_friction_use_front_axle, peak_friction_use_rear_axle : float [-]
        |F_y| / (μ F_z); the linear model's estimate on a linear plant (above 1: the run
        needs more grip than the road gives).
    friction_use_estimated : bool
    completion_time : float or None [s]
        ISO courses: from the reference point crossing the entry (x = 0) to its crossing
        the exit (x = length); other courses: time to cover the path (``laps`` times).
        None if not completed.
    completed : bool
    lost : bool
        The run ended with the vehicle more than :data:`LOST_DISTANCE` from the path.
    passed : bool or None
        ISO courses: completed, no cone touched, the footprint inside every lane; None
        for a course without lanes.
    first_cone_hit : dict or None
        ``{x, y}`` [m] of the first cone touched, with ``time`` [s], ``section`` (index
        of the course's sections), ``side``.
    first_lane_exit : dict or None
        ``{time, section, side, excursion}`` [s, -, -, m].
    """

    max_cross_track_error: float
    rms_cross_track_error: float
    max_heading_error: float
    rms_heading_error: float
    peak_lateral_acceleration: float
    peak_steering_angle: float
    peak_steering_rate: float | None
    voltage_saturated_fraction: float | None
    steering_saturated_fraction: float
    peak_friction_use_front_axle: float
    peak_friction_use_rear_axle: float
    friction_use_estimated: bool
    completion_time: float | None
    completed: bool
    lost: bool
    passed: bool | None
    first_cone_hit: dict[str, Any] | None
    first_lane_exit: dict[str, Any] | None

    def as_dict(self) -> dict[str, Any]:
        """The metrics under their field names (the ``--json`` keys)."""
        return {f: getattr(self, f) for f in self.__dataclass_fields__}


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class FollowResult:
    """One run over a course (immutable; arrays are read-only), SI units.

    Attributes
    ----------
    time : ndarray [s]
    x, y : ndarray [m]
        Position of the reference point in the course's frame.
    heading, heading_reference : ndarray [rad]
        ψ and the tracker's ψ_ref (held between tracker samples).
    steering_angle : ndarray [rad]
    steering_rate : ndarray [rad/s]
        Meaningless where ``metrics.peak_steering_rate`` is None (the steering jumps).
    motor_voltage : ndarray or None [V]
    lateral_acceleration : ndarray [m/s²]
    cross_track_error : ndarray [m]
        > 0 left of the path.
    heading_error : ndarray [rad]
        ψ_path − ψ, wrapped to [−π, π).
    path_s : ndarray [m]
        Arc length of the nearest path point.
    tracker_time : ndarray [s]
        The tracker's sample instants.
    metrics : FollowMetrics
    course : Course
    footprint : Footprint
    footprint_result : FootprintResult or None
        None for a course without lanes.
    simulation : SimulationResult
        The heading loop's run (the engine's frame: starting at (0, 0) along X).
    inputs : dict
        What the run was (speed, tracker and its parameters, plant, gains, rates).
    wall_time : float [s]
        How long the run took.
    """

    time: np.ndarray
    x: np.ndarray
    y: np.ndarray
    heading: np.ndarray
    heading_reference: np.ndarray
    steering_angle: np.ndarray
    steering_rate: np.ndarray
    motor_voltage: np.ndarray | None
    lateral_acceleration: np.ndarray
    cross_track_error: np.ndarray
    heading_error: np.ndarray
    path_s: np.ndarray
    tracker_time: np.ndarray
    metrics: FollowMetrics
    course: Course
    footprint: Footprint
    footprint_result: FootprintResult | None
    simulation: Any = field(repr=False)
    inputs: dict[str, Any] = field(default_factory=dict)
    wall_time: float = 0.0

    def __post_init__(self) -> None:
        for name in (
            "time",
            "x",
            "y",
            "heading",
            "heading_reference",
            "steering_angle",
            "steering_rate",
            "motor_voltage",
            "lateral_acceleration",
            "cross_track_error",
            "heading_error",
            "path_s",
            "tracker_time",
        ):
            a = getattr(self, name)
            if a is not None:
                a = np.array(a, dtype=float)
                a.setflags(write=False)
                object.__setattr__(self, name, a)

    def __repr__(self) -> str:
        m = self.metrics
        verdict = "" if m.passed is None else (", passed" if m.passed else ", failed")
        return (
            f"FollowResult({self.course.name}, {self.inputs.get('speed', 0):g} m/s, "
            f"{self.inputs.get('tracker', {}).get('name', '')}: max |e| "
            f"{m.max_cross_track_error:.3g} m, peak a_y {m.peak_lateral_acceleration:.3g} m/s²"
            f"{verdict})"
        )

    #: The columns of :meth:`to_csv` and their units.
    CSV_COLUMNS: tuple[tuple[str, str], ...] = (
        ("time", "s"),
        ("x", "m"),
        ("y", "m"),
        ("heading", "rad"),
        ("heading_reference", "rad"),
        ("steering_angle", "rad"),
        ("steering_rate", "rad_per_s"),
        ("motor_voltage", "V"),
        ("lateral_acceleration", "m_per_s2"),
        ("cross_track_error", "m"),
        ("heading_error", "rad"),
        ("path_s", "m"),
    )

    def csv_text(self) -> str:
        """The signals as CSV text (SI units in the column names; repr of each float)."""
        cols = [(f"{n}_{u}", getattr(self, n)) for n, u in self.CSV_COLUMNS]
        cols = [(n, a) for n, a in cols if a is not None]
        lines = [",".join(n for n, _ in cols)]
        block = np.column_stack([a for _, a in cols])
        lines += [",".join(repr(float(v)) for v in row) for row in block]
        return "\n".join(lines) + "\n"


def _course(
    course: Course | Path | str, setup: Any, vehicle_width: float | None
) -> tuple[Course, float | None]:
    width = vehicle_width if vehicle_width is not None else setup.vehicle.width
    if isinstance(course, Course):
        return course, width
    if isinstance(course, Path):
        p = course.at(0.0)
        return Course(
            name=course.name or "path",
            length=course.length,
            path=course,
            start=Pose(x=p.x, y=p.y, heading=p.heading),
        ), width
    if isinstance(course, str):
        name = course.partition(":")[0].strip()
        if name.startswith("iso") and width is None:
            raise HeadingctlError(
                f"course {name} is laid out from the vehicle's overall width: give "
                "[vehicle] width (m) in the parameter file, or the width"
            )
        return course_from_spec(course, vehicle_width=width), width
    raise ParameterError("course", course, "a Course, a Path or a course spec such as circle:20")


def _controller(setup: Any, speed: float, controller: Any, schedule: Any) -> Any:
    from .control import CascadedP

    if controller is not None and schedule is not None:
        raise HeadingctlError("give the controller or the gain schedule, not both")
    if controller is not None:
        return controller
    if schedule is None:
        raise HeadingctlError("give the controller's gains (a controller or a gain schedule)")
    kp, kr, ka = schedule.gains_for(speed, setup)
    return CascadedP(kp=kp, inner_gain=ka, yaw_rate_gain=kr)


def _world(pose: Pose, xe: np.ndarray, ye: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c, s = math.cos(pose.heading), math.sin(pose.heading)
    return pose.x + c * xe - s * ye, pose.y + s * xe + c * ye


def _refine(path: Path, x: np.ndarray, y: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, ...]:
    """Nearest path points by Newton's method from guesses ``s``: (s, e, ψ_path)."""
    h = path.spacing
    for _ in range(6):
        px, py, psi, kap, _v = path._eval(s)
        c, sn = np.cos(psi), np.sin(psi)
        dx, dy = x - px, y - py
        along = dx * c + dy * sn
        e = dy * c - dx * sn
        denom = 1.0 - kap * e
        step = np.where(denom > 1e-3, along / np.where(denom > 1e-3, denom, 1.0), along)
        s = s + np.clip(step, -h, h)
    px, py, psi, _kap, _v = path._eval(s)
    e = (y - py) * np.cos(psi) - (x - px) * np.sin(psi)
    return s, e, psi


def _join(pieces: list[Any]) -> Any:
    """One piece from consecutive pieces: each boundary point taken from the later piece
    (the signals just after the tracker's new reference)."""
    from .sim.stepping import Piece

    def cat(get: Callable[[Any], Any]) -> Any:
        parts = [get(p) for p in pieces]
        if parts[0] is None:
            return None
        return np.concatenate([a[:-1] for a in parts[:-1]] + [parts[-1]])

    last = pieces[-1]
    outs = None
    if last.plant_outputs is not None:
        outs = {k: cat(lambda p, k=k: p.plant_outputs[k]) for k in last.plant_outputs}
    return Piece(
        time=cat(lambda p: p.time),
        Z=cat(lambda p: p.Z),
        Q=cat(lambda p: p.Q),
        codes=cat(lambda p: p.codes),
        switches=sum(p.switches for p in pieces),
        loop=last.loop,
        x_position=cat(lambda p: p.x_position),
        y_position=cat(lambda p: p.y_position),
        residual=cat(lambda p: p.residual),
        plant_outputs=outs,
    )


def _run_length(course: Course, footprint: Footprint, laps: float) -> tuple[float, str]:
    """How far the reference point goes along the path: (arc length to reach, rule)."""
    path = course.path
    if any(s.gated for s in course.sections):
        return math.inf, "iso"
    if path.closed:
        return laps * path.length, "laps"
    return path.length, "open"


def follow(
    setup: Any,
    course: Course | Path | str,
    *,
    speed: float,
    controller: Any = None,
    schedule: Any = None,
    tracker: str | Any = "pure-pursuit",
    tracker_options: Mapping[str, float] | None = None,
    plant: str = "dynamic",
    actuator: str = "motor",
    tracker_rate: float = DEFAULT_TRACKER_RATE,
    step: float = 1e-3,
    sample_rate: float | None = None,
    friction: float | None = None,
    footprint: Footprint | None = None,
    vehicle_width: float | None = None,
    laps: float = 1.0,
    duration: float | None = None,
) -> FollowResult:
    """Drive a course with a path tracker around the heading loop.

    Parameters
    ----------
    setup : Setup
    course : Course, Path or str
        A course (:mod:`headingctl.courses`), a path (driven from its start along it), or
        a course spec (``"iso3888-2"``, ``"circle:20"``, ``"sine:1.5,30"``, ``"offset:0.5"``).
    speed : float [m/s]
        Constant speed V.
    controller : Controller, optional
        The heading controller (``CascadedP(kp=…, inner_gain=…, yaw_rate_gain=…)``), or:
    schedule : GainSchedule, optional
        Its gains at ``speed``.
    tracker : str or tracker record
        A registered tracker (:data:`headingctl.trackers.TRACKERS`): ``"pure-pursuit"``,
        ``"stanley"``, ``"heading-xte"``, or a tracker record.
    tracker_options : mapping, optional
        The tracker's parameters (SI) over its defaults, with a tracker name.
    plant, actuator : str
        As :class:`headingctl.sim.Scenario`.
    tracker_rate : float [Hz]
        How often the tracker computes ψ_ref; its period must be a whole number of output
        steps.
    step : float [s]
        Output step of the engine.
    sample_rate : float [Hz], optional
        Digital heading controller (zero-order hold) at this rate; None: continuous.
    friction : float [-], optional
        μ, replacing the set-up's.
    footprint : Footprint, optional
        Default :func:`default_footprint` with the vehicle width.
    vehicle_width : float [m], optional
        W for the ISO courses and the footprint, replacing ``[vehicle] width``.
    laps : float
        Laps of a closed path.
    duration : float [s], optional
        Longest run; default 1.5 × the time to cover the course at ``speed``, plus 5 s.

    Returns
    -------
    FollowResult

    Raises
    ------
    ParameterError, HeadingctlError
        A bad argument, naming it (as the library calls it).
    """
    from .analysis.grip import grip_use
    from .models.plants import PLANTS
    from .sim.engine import Scenario, _result
    from .sim.stepping import advance, start

    wall0 = _time.perf_counter()
    if friction is not None:
        setup = replace(setup, tires=replace(setup.tires, friction=friction))
    course, width = _course(course, setup, vehicle_width)
    ctrl = _controller(setup, speed, controller, schedule)
    trk = make_tracker(tracker, tracker_options) if isinstance(tracker, str) else tracker
    if tracker_options and not isinstance(tracker, str):
        raise HeadingctlError("tracker_options apply to a tracker given by name")
    rate = _TRACKER_RATE.check("tracker_rate", tracker_rate)
    laps = _LAPS.check("laps", laps)
    plant_obj = PLANTS.resolve(plant)
    geometry = plant_geometry(plant_obj, setup.vehicle)
    if footprint is None:
        fp_width = width if width is not None else course.vehicle_width
        if fp_width is None:
            fp_width = 0.0
        footprint = default_footprint(setup.vehicle, geometry, fp_width) if fp_width > 0 else None
    path = course.path
    reach, rule = _run_length(course, footprint or Footprint(length=1.0, width=1.0), laps)
    if rule == "iso":
        distance = (course.length - course.start.x) + (footprint.reach if footprint else 0) + 5
    else:
        distance = reach
    if duration is None:
        duration = 1.5 * distance / max(float(speed), 0.1) + 5.0
    sc = Scenario(
        setup=setup,
        speed=speed,
        controller=ctrl,
        plant=plant,
        actuator=actuator,
        duration=duration,
        step=step,
        sample_rate=sample_rate,
    )
    h = sc.grid()[0]
    period = 1.0 / rate
    n_per = round(period / h)
    if n_per < 1 or abs(n_per * h - period) > 1e-9 * period:
        raise ParameterError(
            "tracker_rate",
            tracker_rate,
            f"a rate whose period is a whole number of output steps of {h:g} s "
            f"(e.g. {1.0 / (max(n_per, 1) * h):g} Hz)",
        )
    if getattr(trk, "name", None) not in TRACKERS:
        raise ParameterError("tracker", trk, f"one of {', '.join(TRACKERS.names())}")
    st = start(sc)
    head_row = st.loop.signals["heading"]
    pose0 = course.start
    near_t: float | None = None
    near_r: float | None = None
    pieces: list[Any] = []
    t_s: list[float] = []
    s_ref: list[float] = []
    refs: list[float] = []
    theta = 0.0
    lost = False
    end_x = (
        course.sections[-1].end + (footprint.reach if footprint else 0.0) + 1.0
        if rule == "iso"
        else 0.0
    )
    s_start = path.closest(pose0.x, pose0.y).s
    total_steps = round(duration / h)
    while st.steps < total_steps:
        xw, yw = _world(pose0, np.array([st.x_position]), np.array([st.y_position]))
        X, Y, psi = float(xw[0]), float(yw[0]), pose0.heading + theta
        near = path.closest(X, Y, near=near_r)
        near_r = near.s
        t_s.append(st.time)
        s_ref.append(near.s)
        if not (math.isfinite(X) and math.isfinite(Y) and math.isfinite(psi)):
            lost = True
            break
        if abs(near.e) > LOST_DISTANCE:
            lost = True
            break
        if rule == "iso" and end_x <= X:
            break
        if rule != "iso" and near.s - s_start >= reach:
            break
        cmd = trk.command(path, X, Y, psi, float(speed), geometry=geometry, near=near_t)
        near_t = cmd.s
        ref = cmd.heading_ref - pose0.heading
        refs.append(cmd.heading_ref)
        n = min(n_per, total_steps - st.steps)
        st, piece = advance(st, reference=ref, duration=n * h)
        pieces.append(piece)
        theta = float(st.z @ head_row.c[0] + st.q @ head_row.d[0])
    if not pieces:
        raise HeadingctlError("the run ended before it started (the start is off the path)")
    joined = _join(pieces)
    sim_sc = replace(sc, duration=max(float(joined.time[-1]), 10 * h))
    sim = _result(sim_sc, joined, h, sc.grid()[2])
    t = sim.time
    X, Y = _world(pose0, sim.x_position, sim.y_position)
    psi = pose0.heading + sim.heading
    # the nearest path point: at the tracker samples, then refined on the grid
    ts = np.array(t_s[: len(pieces) + 1])
    ss = np.array(s_ref[: len(pieces) + 1])
    s_grid, e, psi_path = _refine(path, X, Y, np.interp(t, ts, ss))
    heading_error = (psi_path - psi + math.pi) % (2 * math.pi) - math.pi
    ref_grid = np.repeat(np.array(refs), [p.time.size - 1 for p in pieces])
    ref_grid = np.append(ref_grid, refs[-1])
    # the footprint against cones and lanes
    fres = None
    if footprint is not None and any(s.gated for s in course.sections):
        k = max(1, round(FOOTPRINT_SPACING / h))
        idx = np.unique(np.append(np.arange(0, t.size, k), t.size - 1))
        fres = course.check_footprint(footprint, t[idx], X[idx], Y[idx], psi[idx])
    # completion
    if rule == "iso":
        completed = bool(fres.completed) if fres is not None else bool(X[-1] >= course.length)
        completion_time = None
        if X.max() >= course.length and X.max() > 0 and not lost:
            t_in = float(np.interp(0.0, X, t)) if X[0] < 0 else 0.0
            k_out = int(np.argmax(course.length <= X))
            completion_time = (
                float(np.interp(course.length, X[k_out - 1 : k_out + 1], t[k_out - 1 : k_out + 1]))
                - t_in
            )
    else:
        done = np.flatnonzero(s_grid - s_start >= reach - 1e-9)
        completed = bool(done.size) and not lost
        completion_time = float(t[done[0]]) if completed else None
    if lost:
        completed = False
    g = grip_use(sim)
    # the ideal actuator's wheel jumps with the reference at every tracker sample
    rate_defined = "steering_rate" in joined.loop.signals
    volt = sim.motor_voltage
    cone = None
    lane = None
    passed = None
    if fres is not None:
        passed = bool(fres.passed) and not lost
        if fres.first_cone_hit is not None:
            c = fres.first_cone_hit
            cone = {
                "x": c.cone.x,
                "y": c.cone.y,
                "time": c.time,
                "section": c.cone.section,
                "side": c.cone.side,
            }
        if fres.first_lane_exit is not None:
            ex = fres.first_lane_exit
            lane = {
                "time": ex.time,
                "section": ex.section,
                "side": ex.side,
                "excursion": ex.excursion,
            }
    metrics = FollowMetrics(
        max_cross_track_error=float(np.max(np.abs(e))),
        rms_cross_track_error=float(np.sqrt(np.mean(e**2))),
        max_heading_error=float(np.max(np.abs(heading_error))),
        rms_heading_error=float(np.sqrt(np.mean(heading_error**2))),
        peak_lateral_acceleration=float(np.max(np.abs(sim.lateral_acceleration))),
        peak_steering_angle=float(np.max(np.abs(sim.steering_angle))),
        peak_steering_rate=float(np.max(np.abs(sim.steering_rate))) if rate_defined else None,
        voltage_saturated_fraction=None
        if sim.voltage_limited is None
        else float(np.mean(sim.voltage_limited)),
        steering_saturated_fraction=float(np.mean(sim.steering_limited)),
        peak_friction_use_front_axle=g.peak_friction_use_front_axle,
        peak_friction_use_rear_axle=g.peak_friction_use_rear_axle,
        friction_use_estimated=g.estimated,
        completion_time=completion_time,
        completed=completed,
        lost=lost,
        passed=passed,
        first_cone_hit=cone,
        first_lane_exit=lane,
    )
    inputs = {
        "vehicle": setup.source,
        "course": course.name,
        "speed": float(speed),
        "tracker": trk.describe(),
        "tracker_rate": rate,
        "plant": plant_obj.name,
        "actuator": actuator,
        "controller": ctrl.describe(),
        "step": h,
        "sample_rate": sample_rate,
        "friction": setup.tires.friction,
        "tire_model": setup.tires.model.name,
        "vehicle_width": width,
        "footprint": None
        if footprint is None
        else {"length": footprint.length, "width": footprint.width, "offset": footprint.offset},
        "reference_point": getattr(plant_obj, "reference_point", "cg"),
    }
    return FollowResult(
        time=t,
        x=X,
        y=Y,
        heading=psi,
        heading_reference=ref_grid,
        steering_angle=sim.steering_angle,
        steering_rate=sim.steering_rate,
        motor_voltage=volt,
        lateral_acceleration=sim.lateral_acceleration,
        cross_track_error=e,
        heading_error=heading_error,
        path_s=s_grid,
        tracker_time=np.array(t_s[: len(pieces)]),
        metrics=metrics,
        course=course,
        footprint=footprint,
        footprint_result=fres,
        simulation=sim,
        inputs=inputs,
        wall_time=_time.perf_counter() - wall0,
    )


#: Friction use at or above which an axle of the nonlinear plant is at the grip limit.
GRIP_LIMIT_USE = 0.98
#: Default tolerance of :func:`find_max_speed`, m/s.
SPEED_TOLERANCE = 0.1


def passes(result: FollowResult) -> bool:
    """Whether a run passes: the course's verdict (ISO) or completed without getting lost,
    and, on a linear plant, within the grip (its tires have no limit of their own)."""
    m = result.metrics
    ok = m.passed if m.passed is not None else (m.completed and not m.lost)
    if m.friction_use_estimated:
        ok = ok and max(m.peak_friction_use_front_axle, m.peak_friction_use_rear_axle) <= 1.0
    return bool(ok)


def failure(result: FollowResult) -> str:
    """What went wrong in a run, in a few words (empty if nothing did).

    The course's failure first (the first cone touched, the first lane exit, the path
    lost, the course not completed), then the limits reached that explain it: the grip
    (an axle at :data:`GRIP_LIMIT_USE` of μ F_z on the nonlinear plant, above it on a
    linear one), the steering angle limit, the motor's voltage limit.
    """
    m = result.metrics
    parts = []
    if m.first_cone_hit is not None:
        c = m.first_cone_hit
        parts.append(
            f"cone hit at x = {c['x']:.1f} m, y = {c['y']:.2f} m (section {c['section'] + 1}, "
            f"{c['side']} limit) at {c['time']:.2f} s"
        )
    elif m.first_lane_exit is not None:
        e = m.first_lane_exit
        parts.append(
            f"left lane {e['section'] + 1} by {1e3 * e['excursion']:.1f} mm on the {e['side']} "
            f"at {e['time']:.2f} s"
        )
    if m.lost:
        parts.append(f"lost the path (more than {LOST_DISTANCE:g} m off)")
    elif not m.completed:
        parts.append("did not complete the course")
    use = {"front": m.peak_friction_use_front_axle, "rear": m.peak_friction_use_rear_axle}
    limit = 1.0 if m.friction_use_estimated else GRIP_LIMIT_USE
    grip = [a for a, u in use.items() if u > limit or (not m.friction_use_estimated and u >= limit)]
    if grip:
        what = (
            "needs more grip than the road gives"
            if m.friction_use_estimated
            else "at the grip limit"
        )
        parts.append(
            f"{' and '.join(grip)} axle{'s' if len(grip) > 1 else ''} {what} "
            f"(peak friction use {max(use[a] for a in grip):.2f})"
        )
    if m.steering_saturated_fraction > 0:
        parts.append(
            f"steering at its limit {100 * m.steering_saturated_fraction:.1f} % of the run"
        )
    if m.voltage_saturated_fraction:
        parts.append(
            f"motor voltage at its limit {100 * m.voltage_saturated_fraction:.1f} % of the run"
        )
    return "; ".join(parts) if not passes(result) else ""


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class MaxSpeed:
    """The highest entry speed at which a course is passed (:func:`find_max_speed`).

    Attributes
    ----------
    max_speed : float or None [m/s]
        The highest speed found to pass (None: not even the lowest speed passes).
    fails_above : str or None
        What fails at the lowest failing speed found (None: the highest speed passes).
    failing_speed : float or None [m/s]
        That speed (within ``tolerance`` above ``max_speed``).
    tolerance : float [m/s]
    low, high : float [m/s]
        The range searched.
    runs : tuple of (speed, passed, what failed)
        Every run, in order.
    at_max_speed, above : FollowResult or None
        The runs at ``max_speed`` and at ``failing_speed``.
    wall_time : float [s]
    """

    max_speed: float | None
    fails_above: str | None
    failing_speed: float | None
    tolerance: float
    low: float
    high: float
    runs: tuple[tuple[float, bool, str], ...]
    at_max_speed: FollowResult | None
    above: FollowResult | None
    wall_time: float

    def as_dict(self) -> dict[str, Any]:
        """``max_speed``, ``fails_above`` and the search (the ``--json`` keys)."""
        return {
            "max_speed": self.max_speed,
            "fails_above": self.fails_above,
            "failing_speed": self.failing_speed,
            "tolerance": self.tolerance,
            "speed_range": [self.low, self.high],
            "runs": [{"speed": v, "passed": p, "failure": f or None} for v, p, f in self.runs],
            "wall_time": self.wall_time,
        }


def find_max_speed(
    setup: Any,
    course: Course | Path | str,
    *,
    low: float | None = None,
    high: float | None = None,
    tolerance: float = SPEED_TOLERANCE,
    schedule: Any = None,
    controller: Any = None,
    **options: Any,
) -> MaxSpeed:
    """Bisect on the entry speed for the highest at which the course is passed (:func:`passes`).

    Parameters
    ----------
    setup, course
        As :func:`follow`.
    low, high : float [m/s], optional
        The range searched; by default the gain schedule's speed range (with a schedule),
        or 2–40 m/s.
    tolerance : float [m/s]
        The bisection stops when the passing and the failing speed are this close.
    schedule, controller
        The gains: a schedule gives them at each speed tried; a controller is used as is.
    **options
        Passed to :func:`follow` (tracker, plant, friction, …).

    Notes
    -----
    Bisection assumes that a course passed at a speed is passed at every lower one. It
    costs about log2((high − low) / tolerance) + 2 runs (10 for 2–25 m/s at 0.1 m/s).
    """
    wall0 = _time.perf_counter()
    tol = Range("m/s", gt=0.0, le=10.0).check("speed_tolerance", tolerance)
    if schedule is not None:
        lo_d, hi_d = float(schedule.speeds[0]), float(schedule.speeds[-1])
    else:
        lo_d, hi_d = 2.0, 40.0
    lo = lo_d if low is None else low
    hi = hi_d if high is None else high
    from . import ranges as _ranges

    _ranges.SPEED.check("speed range low", lo)
    _ranges.SPEED.check("speed range high", hi)
    if not lo < hi:
        raise ParameterError("speed range", f"{lo:g}:{hi:g}", "LOW:HIGH with LOW < HIGH (m/s)")
    if schedule is not None and (lo < lo_d - 1e-9 or hi > hi_d + 1e-9):
        raise ParameterError(
            "speed range", f"{lo:g}:{hi:g}", f"within the schedule's {lo_d:g}:{hi_d:g} m/s"
        )
    runs: list[tuple[float, bool, str]] = []

    def run(v: float) -> tuple[bool, FollowResult]:
        r = follow(setup, course, speed=v, schedule=schedule, controller=controller, **options)
        ok = passes(r)
        runs.append((v, ok, failure(r)))
        return ok, r

    ok_lo, r_lo = run(lo)
    if not ok_lo:
        return MaxSpeed(
            max_speed=None,
            fails_above=failure(r_lo),
            failing_speed=lo,
            tolerance=tol,
            low=lo,
            high=hi,
            runs=tuple(runs),
            at_max_speed=None,
            above=r_lo,
            wall_time=_time.perf_counter() - wall0,
        )
    ok_hi, r_hi = run(hi)
    if ok_hi:
        return MaxSpeed(
            max_speed=hi,
            fails_above=None,
            failing_speed=None,
            tolerance=tol,
            low=lo,
            high=hi,
            runs=tuple(runs),
            at_max_speed=r_hi,
            above=None,
            wall_time=_time.perf_counter() - wall0,
        )
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        ok, r = run(mid)
        if ok:
            lo, r_lo = mid, r
        else:
            hi, r_hi = mid, r
    return MaxSpeed(
        max_speed=lo,
        fails_above=failure(r_hi),
        failing_speed=hi,
        tolerance=tol,
        low=runs[0][0],
        high=runs[1][0],
        runs=tuple(runs),
        at_max_speed=r_lo,
        above=r_hi,
        wall_time=_time.perf_counter() - wall0,
    )

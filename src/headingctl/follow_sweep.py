"""Follow scenarios in sweep configs: the ``[follow]`` section and its rows.

A sweep config with a ``[follow]`` section (:func:`headingctl.sweep.load_config`) sweeps
:func:`headingctl.follow.follow` runs instead of step responses: the course (``course``,
a course spec, or ``path``, a waypoint CSV relative to the config), the tracker and its
options, the speed, and over them the grid and the Monte Carlo draws of the sweep — the
speed, the tracker's parameters (by their names: ``gain``, ``lookahead_base``, …), the
heading loop's gains and any vehicle parameter (:data:`headingctl.sweep.SWEEPABLE`).

Each row is one :func:`~headingctl.follow.follow` run of its scenario, with the set-up
:func:`setup_for` gives for the row's parameters: the same call ``headingctl follow``
makes, so a row equals the single run. A chunk is a loop over its rows (the tracker
closes the loop around the vehicle's position at every tracker sample, which the batch
engine's precomputed references cannot do); chunks run in parallel on Dask's worker
processes with ``--workers`` or ``--scheduler``, as a step sweep's do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from .errors import HeadingctlError, ParameterError
from .params import LoopParams, Setup

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "FOLLOW_KEYS",
    "FOLLOW_METRICS",
    "FollowSpec",
    "compute_follow_chunk",
    "follow_row",
    "setup_for",
]

#: Scenarios per chunk of a follow sweep by default (a follow run takes about 0.5-1 s:
#: a chunk is a few seconds of work, one task and one file).
DEFAULT_CHUNK_SIZE = 16
#: The keys of ``[follow]`` besides the tracker's parameters.
FOLLOW_KEYS = (
    "course",
    "path",
    "smoothing",
    "tracker",
    "speed",
    "tracker_rate",
    "width",
    "laps",
    "duration",
)
#: The columns of a follow row (the ``follow --json`` figures, flattened) and their units.
FOLLOW_METRICS: dict[str, str] = {
    "max_cross_track_error": "m",
    "rms_cross_track_error": "m",
    "max_heading_error": "rad",
    "rms_heading_error": "rad",
    "peak_lateral_acceleration": "m/s^2",
    "peak_steering_angle": "rad",
    "peak_steering_rate": "rad/s",
    "voltage_saturated_fraction": "-",
    "steering_saturated_fraction": "-",
    "peak_friction_use_front_axle": "-",
    "peak_friction_use_rear_axle": "-",
    "friction_use_estimated": "bool",
    "completion_time": "s",
    "completed": "bool",
    "lost": "bool",
    "passed": "bool",
    "passes": "bool",
    "first_cone_hit_x": "m",
    "first_cone_hit_y": "m",
    "first_cone_hit_time": "s",
    "failure": "text",
}
_BOOLS = ("friction_use_estimated", "completed", "lost", "passed", "passes")


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class FollowSpec:
    """A sweep's ``[follow]`` section, parsed and checked.

    Attributes
    ----------
    course : Course or Path
        What every scenario follows (a path is driven from its start along it).
    course_key : str
        ``"course"`` or ``"path"``: which key of ``[follow]`` gave it.
    course_text : str
        Its value as written (a course spec, or the waypoint file as given).
    path_text : str or None
        The waypoint file's text (None for a built-in course), for the sweep's digest.
    tracker : str
    params : tuple of str
        The tracker's parameters, in declaration order: each is a column of the table.
    fixed : dict of str to float
        The tracker's parameters given in ``[follow]`` (SI); the rest are its defaults.
    units : dict of str to str
        The unit of each tracker parameter.
    speed : float or None [m/s]
        The speed where it is not swept.
    tracker_rate : float [Hz]
    width : float or None [m]
        W for the ISO courses and the footprint (None: the vehicle file's).
    laps : float
    duration : float or None [s]
        Longest run (None: :func:`~headingctl.follow.follow`'s default).
    """

    course: Any
    course_key: str
    course_text: str
    path_text: str | None
    tracker: str
    params: tuple[str, ...]
    fixed: dict[str, float]
    units: dict[str, str]
    speed: float | None
    tracker_rate: float
    width: float | None
    laps: float
    duration: float | None

    def describe(self) -> dict[str, Any]:
        """What the section says, for the table's metadata and the manifest."""
        return {
            self.course_key: self.course_text,
            "tracker": self.tracker,
            "tracker_options": dict(self.fixed),
            "speed": self.speed,
            "tracker_rate": self.tracker_rate,
            "width": self.width,
            "laps": self.laps,
            "duration": self.duration,
        }


def parse_follow(
    r: Any,
    section: dict[str, Any],
    config: Path,
    setup: Setup,
    *,
    step: float,
    sample_rate: float | None,
    toml: Any,
    number: Any,
) -> FollowSpec:
    """Read ``[follow]`` (errors name the config file and the key, as written).

    ``r`` is the sweep's reader (``fail``, ``unknown``); ``toml`` and ``number`` its
    helpers for showing a value and reading a finite number.
    """
    from . import ranges
    from .courses import course_from_spec
    from .fileio import FileAccessError, read_text
    from .follow import _LAPS, _TRACKER_RATE, DEFAULT_TRACKER_RATE
    from .paths import Path as PathRecord
    from .sim.engine import MAX_STEPS, output_grid
    from .trackers import TRACKERS

    name = section.get("tracker", "pure-pursuit")
    if name not in TRACKERS.names():
        raise r.fail(
            f"[follow] tracker = {toml(name)}",
            "must be " + " or ".join(f'"{n}"' for n in TRACKERS.names()),
        )
    trk = TRACKERS[name]
    params = tuple(f.name for f in fields(trk))
    described = trk.describe()["parameters"]
    others = sorted({f.name for t in TRACKERS for f in fields(t)} - set(params))
    for key in section:
        if key in others:
            users = [t.name for t in TRACKERS if key in {f.name for f in fields(t)}]
            raise r.fail(
                f"[follow] {key}",
                f"applies only with tracker = {' or '.join(repr(u) for u in users)}: "
                f"the {name} tracker has no {key}",
            )
    r.unknown("follow", section, {*FOLLOW_KEYS, *params})

    def value(key: str, rng: Any, default: Any) -> Any:
        if key not in section:
            return default
        x = number(section[key])
        if x is None or not rng.contains(x):
            raise r.fail(f"[follow] {key} = {toml(section[key])}", f"must be {rng.describe()}")
        return x

    # what is followed
    if ("course" in section) == ("path" in section):
        raise r.fail(
            "[follow] course" if "course" not in section else "[follow] path",
            "give what to follow: course = SPEC (iso3888-2, circle:R, …) or path = FILE.csv, "
            "one of them",
        )
    if "smoothing" in section and "path" not in section:
        raise r.fail("[follow] smoothing", "applies only with path = FILE.csv")
    width = value("width", ranges.VEHICLE_WIDTH, None)
    path_text = None
    if "course" in section:
        spec = section["course"]
        shown = f"[follow] course = {toml(spec)}"
        if not isinstance(spec, str):
            raise r.fail(shown, 'must be a course spec such as "iso3888-2" or "circle:20"')
        w = width if width is not None else setup.vehicle.width
        try:
            course = course_from_spec(spec, vehicle_width=w)
        except ParameterError as e:
            if e.field == "vehicle width":
                raise r.fail(
                    shown,
                    "is laid out from the vehicle's overall width: give [follow] width (m) "
                    "or [vehicle] width in the vehicle file",
                ) from None
            raise r.fail(shown, f"{e}") from None
    else:
        p = section["path"]
        shown = f"[follow] path = {toml(p)}"
        if not isinstance(p, str) or not p:
            raise r.fail(shown, "must be the path of a waypoint CSV file")
        smoothing = value("smoothing", ranges.Range("m", ge=0.0), 0.0)
        pp = Path(p)
        pp = pp if pp.is_absolute() else config.parent / pp
        try:
            path_text = read_text(pp, what="a waypoint CSV file", bom=True)
            course = PathRecord.from_csv(pp, smoothing=smoothing)
        except FileAccessError as e:
            raise r.fail(
                shown, f"{e} (a relative path is taken from the config's folder)"
            ) from None
        except HeadingctlError as e:
            raise r.fail(shown, f"{e}") from None
        spec = p
    # the tracker's options held fixed
    fixed: dict[str, float] = {}
    for key in params:
        if key in section:
            fixed[key] = value(key, _param_range(trk, key), None)
    speed = value("speed", ranges.SPEED, None)
    rate = value("tracker_rate", _TRACKER_RATE, DEFAULT_TRACKER_RATE)
    laps = value("laps", _LAPS, 1.0)
    duration = value("duration", ranges.Range("s", gt=0.0), None)
    h = output_grid(1.0, step, sample_rate)[0]
    n_per = round(1.0 / rate / h)
    if n_per < 1 or abs(n_per * h - 1.0 / rate) > 1e-9 / rate:
        raise r.fail(
            f"[follow] tracker_rate = {toml(section.get('tracker_rate', rate))}",
            f"must be a rate whose period is a whole number of output steps of {h:g} s "
            f"([loop] step; e.g. {1.0 / (max(n_per, 1) * h):g} Hz)",
        )
    if duration is not None and duration / h > MAX_STEPS:
        raise r.fail(
            f"[follow] duration = {toml(section['duration'])}",
            f"gives {duration / h:.3g} steps per run; at most {MAX_STEPS} are allowed",
        )
    return FollowSpec(
        course=course,
        course_key="course" if "course" in section else "path",
        course_text=spec,
        path_text=path_text,
        tracker=name,
        params=params,
        fixed=fixed,
        units={k: described[k]["unit"] for k in params},
        speed=speed,
        tracker_rate=rate,
        width=width,
        laps=laps,
        duration=duration,
    )


def _param_range(tracker: Any, key: str) -> Any:
    return next(f.metadata["range"] for f in fields(tracker) if f.name == key)


def check_tracker_values(spec: FollowSpec, key: str, values: np.ndarray) -> tuple[int, str] | None:
    """The first of ``values`` out of the tracker parameter ``key``'s range, and the range."""
    from .trackers import TRACKERS

    rng = _param_range(TRACKERS[spec.tracker], key)
    bad = np.flatnonzero(~rng.mask(np.asarray(values, dtype=float)))
    return None if bad.size == 0 else (int(bad[0]), rng.describe())


def setup_for(setup: Setup, values: dict[str, float]) -> Setup:
    """The set-up whose loop parameters are ``values`` (every LoopParams field but ``speed``).

    The records of ``setup`` are kept where a value equals theirs, and each field that
    differs is replaced: the body's (mass, yaw inertia, lf, lr, CG height, 0 meaning
    none), the actuator's (the gear train as one stage where the total ratio differs),
    μ, and the axle stiffnesses (as ``"given"`` ones where they differ from what the
    tires' method gives for the new body — a swept mass changes no stiffness, as in the
    step sweeps, whose rows hold the stiffness columns).

    Raises
    ------
    ParameterError
        A record refuses the values (a figure derived from several of them).
    """
    base = LoopParams.from_setup(setup, 1.0)

    def differs(f: str) -> bool:
        return float(values[f]) != float(getattr(base, f)[0])

    v = setup.vehicle
    body = {f: float(values[f]) for f in ("mass", "yaw_inertia", "lf", "lr") if differs(f)}
    if differs("cg_height"):
        body["cg_height"] = None if values["cg_height"] == 0.0 else float(values["cg_height"])
    vehicle = replace(v, **body) if body else v
    a = setup.actuator
    act = {
        f: float(values[f])
        for f in (
            "resistance",
            "inductance",
            "torque_constant",
            "back_emf_constant",
            "rotor_inertia",
            "viscous_friction",
            "voltage_limit",
            "steering_limit",
        )
        if differs(f)
    }
    if differs("gear_ratio"):
        act["gear_ratios"] = (float(values["gear_ratio"]),)
    actuator = replace(a, **act) if act else a
    tires = setup.tires
    if differs("friction"):
        tires = replace(tires, friction=float(values["friction"]))
    out = (
        replace(setup, vehicle=vehicle, tires=tires, actuator=actuator)
        if (body or act or tires is not setup.tires)
        else setup
    )
    want = (
        float(values["cornering_stiffness_front_axle"]),
        float(values["cornering_stiffness_rear_axle"]),
    )
    if out.axle_stiffness != want:
        tires = replace(out.tires, method="given", front_axle=want[0], rear_axle=want[1])
        out = replace(out, tires=tires)
    return out


def follow_row(result: Any) -> dict[str, Any]:
    """A follow run's figures as one table row (see :data:`FOLLOW_METRICS`): NaN for a
    figure that does not apply, None for ``passed`` on a course without lanes."""
    from .follow import failure, passes

    m = result.metrics
    row: dict[str, Any] = {}
    for k in FOLLOW_METRICS:
        if hasattr(m, k):
            x = getattr(m, k)
            row[k] = x if k in _BOOLS else (math.nan if x is None else float(x))
    cone = m.first_cone_hit
    row["first_cone_hit_x"] = math.nan if cone is None else float(cone["x"])
    row["first_cone_hit_y"] = math.nan if cone is None else float(cone["y"])
    row["first_cone_hit_time"] = math.nan if cone is None else float(cone["time"])
    row["passes"] = passes(result)
    row["failure"] = failure(result)
    return {k: row[k] for k in FOLLOW_METRICS}


def compute_follow_chunk(family: dict[str, Any], cols: dict[str, np.ndarray]) -> dict[str, Any]:
    """The follow rows of one chunk (here or on a Dask worker): one run per scenario.

    ``family`` holds the base set-up, the course, the tracker and the loop's options;
    ``cols`` the chunk's gains, loop parameters and tracker parameters.
    """
    from .control import CascadedP
    from .follow import follow
    from .sweep import PARAM_FIELDS

    spec: FollowSpec = family["follow"]
    n = len(cols["kp"])
    rows = []
    for i in range(n):
        values = {f: float(cols[f][i]) for f in PARAM_FIELDS}
        setup = setup_for(family["setup"], values)
        ctrl = CascadedP(
            kp=float(cols["kp"][i]),
            inner_gain=float(cols["inner_gain"][i]),
            yaw_rate_gain=float(cols["yaw_rate_gain"][i]),
        )
        r = follow(
            setup,
            spec.course,
            speed=values["speed"],
            controller=ctrl,
            tracker=spec.tracker,
            tracker_options={p: float(cols[p][i]) for p in spec.params},
            plant=family["plant_name"],
            actuator=family["actuator"],
            tracker_rate=spec.tracker_rate,
            step=family["step"],
            sample_rate=family["sample_rate"],
            vehicle_width=spec.width,
            laps=spec.laps,
            duration=spec.duration,
        )
        rows.append(follow_row(r))
    out: dict[str, Any] = {}
    for k in FOLLOW_METRICS:
        vals = [row[k] for row in rows]
        if k == "passed" or k == "failure":
            out[k] = np.array(vals, dtype=object)
        elif k in _BOOLS:
            out[k] = np.array(vals, dtype=bool)
        else:
            out[k] = np.array(vals, dtype=float)
    return out

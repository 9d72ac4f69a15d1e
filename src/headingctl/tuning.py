"""Tuning a path tracker: the gains that minimise the max cross-track error within the grip.

:func:`tune_tracker` searches the parameters a tracker declares tunable (``tune = (lo,
hi)`` in its record, :func:`headingctl.trackers.param`; :meth:`tunable` lists them) for the
values that minimise the max cross-track error of a :func:`headingctl.follow.follow` run
on a course at a speed, subject to the grip limit (:func:`grip_check`). The tracker's other
parameters are held at their values (the defaults, or the options given).

The grip limit
--------------
A run is within the grip when

- its peak lateral acceleration is at most μ g (μ the run's friction coefficient: the
  ``friction`` given, else the set-up's ``[tires] friction``), and
- each axle's peak friction use |F_y| / (μ F_z) is at most 1 on a linear plant (there
  the linear model's forces, which no tire limits) and below
  :data:`headingctl.follow.GRIP_LIMIT_USE` (0.98) on the nonlinear plant, whose tires
  saturate at 1: an axle at 0.98 is sliding, as :func:`headingctl.follow.failure` says.

The search
----------
Each tunable parameter is searched on its declared range, on a log scale where the range
is positive (a gain's effect is relative) and a linear one otherwise, normalised to
u ∈ [0, 1]. The objective is the max cross-track error of the run, and
:data:`PENALTY` plus the grip violation (:attr:`GripCheck.violation`) for a run beyond the
grip, so every run within the grip ranks before every run beyond it.

- One parameter: a grid of ``grid_points`` (9) values, then scipy's bounded scalar
  minimiser (Brent's method, ``minimize_scalar(method="bounded")``) between the grid
  neighbours of the best grid value, to ``xtol`` of the span.
- Two or more: a grid of ``grid_points`` (5) values per parameter, then Nelder-Mead with
  bounds (``scipy.optimize.minimize``) from the best grid point, its initial simplex half
  a grid spacing along each axis.

The defaults' run is one of the candidates, so the tuned error is never above the
defaults' when the defaults are within the grip. Every run is deterministic, and so is the
search: the same inputs give the same runs in the same order and the same result.
"""

from __future__ import annotations

import math
import time as _time
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.optimize import minimize, minimize_scalar

from .errors import HeadingctlError, ParameterError
from .follow import GRIP_LIMIT_USE, FollowResult, follow
from .trackers import make_tracker
from .units import GRAVITY

__all__ = [
    "PENALTY",
    "Evaluation",
    "GripCheck",
    "Tuning",
    "grip_check",
    "tune_tracker",
    "tuned_options",
]

#: Added to the objective of a run beyond the grip, m: more than any max cross-track error
#: a run can have (a run ends when the vehicle is 10 m off the path).
PENALTY = 1e3
#: Default resolution of the search, as a share of each parameter's (log) span.
XTOL = 2e-3
#: Default cap on the runs of the refinement (the grid's come on top).
MAX_RUNS = 60


@dataclass(frozen=True, slots=True, kw_only=True)
class GripCheck:
    """A run against the grip limit (see the module notes), SI units.

    Attributes
    ----------
    friction : float [-]
        μ of the run.
    max_lateral_acceleration : float [m/s²]
        μ g.
    peak_lateral_acceleration : float [m/s²]
    peak_friction_use : float [-]
        The larger of the two axles' peak |F_y| / (μ F_z).
    friction_use_axle : str
        Which axle that is (``"front"`` or ``"rear"``).
    friction_use_limit : float [-]
        1 on a linear plant (the linear model's forces), ``GRIP_LIMIT_USE`` on the
        nonlinear plant.
    friction_use_estimated : bool
        The friction use is the linear model's (a linear plant).
    """

    friction: float
    max_lateral_acceleration: float
    peak_lateral_acceleration: float
    peak_friction_use: float
    friction_use_axle: str
    friction_use_limit: float
    friction_use_estimated: bool

    @property
    def within(self) -> bool:
        """Whether the run stays within the grip (both conditions)."""
        return self.violation == 0.0

    @property
    def violation(self) -> float:
        """How far beyond the grip, as the larger relative excess (0 within it)."""
        a = self.peak_lateral_acceleration / self.max_lateral_acceleration - 1.0
        use = self.peak_friction_use / self.friction_use_limit - 1.0
        if not self.friction_use_estimated:
            # the nonlinear plant's limit is a strict one: at 0.98 an axle is sliding
            use = use if use < 0.0 else max(use, 1e-12)
        worst = max(a, use)
        return 0.0 if worst <= 0.0 else float(worst)

    def exceeded(self) -> str:
        """What the run exceeds, in a few words (empty within the grip)."""
        parts = []
        if self.peak_lateral_acceleration > self.max_lateral_acceleration:
            parts.append(
                f"peak lateral acceleration {self.peak_lateral_acceleration:.3g} m/s² > "
                f"μ g = {self.max_lateral_acceleration:.3g} m/s²"
            )
        over = (
            self.peak_friction_use > self.friction_use_limit
            if self.friction_use_estimated
            else self.peak_friction_use >= self.friction_use_limit
        )
        if over:
            what = "linear model's " if self.friction_use_estimated else ""
            sign = ">" if self.friction_use_estimated else "≥"
            parts.append(
                f"{self.friction_use_axle} axle's {what}friction use "
                f"{self.peak_friction_use:.3g} {sign} {self.friction_use_limit:g}"
            )
        return "; ".join(parts)

    def as_dict(self) -> dict[str, Any]:
        """The figures under their field names, with ``within`` and ``violation``."""
        return {
            "friction": self.friction,
            "max_lateral_acceleration": self.max_lateral_acceleration,
            "peak_lateral_acceleration": self.peak_lateral_acceleration,
            "peak_friction_use": self.peak_friction_use,
            "friction_use_axle": self.friction_use_axle,
            "friction_use_limit": self.friction_use_limit,
            "friction_use_estimated": self.friction_use_estimated,
            "within": self.within,
            "violation": self.violation,
        }


def grip_check(result: FollowResult) -> GripCheck:
    """The run ``result`` against the grip limit of its own μ (see the module notes)."""
    m = result.metrics
    mu = float(result.inputs["friction"])
    front, rear = m.peak_friction_use_front_axle, m.peak_friction_use_rear_axle
    return GripCheck(
        friction=mu,
        max_lateral_acceleration=mu * GRAVITY,
        peak_lateral_acceleration=m.peak_lateral_acceleration,
        peak_friction_use=max(front, rear),
        friction_use_axle="front" if front >= rear else "rear",
        friction_use_limit=1.0 if m.friction_use_estimated else GRIP_LIMIT_USE,
        friction_use_estimated=m.friction_use_estimated,
    )


@dataclass(frozen=True, slots=True, kw_only=True)
class Evaluation:
    """One run of the search.

    Attributes
    ----------
    values : dict of str to float
        The tunable parameters' values (SI).
    max_cross_track_error : float [m]
    grip : GripCheck
    stage : str
        ``"default"``, ``"grid"`` or ``"refine"``.
    """

    values: dict[str, float]
    max_cross_track_error: float
    grip: GripCheck
    stage: str

    @property
    def objective(self) -> float:
        """What the search minimises, m (see the module notes)."""
        if self.grip.within:
            return self.max_cross_track_error
        return PENALTY + self.grip.violation

    def as_dict(self) -> dict[str, Any]:
        return {
            **self.values,
            "max_cross_track_error": self.max_cross_track_error,
            "peak_lateral_acceleration": self.grip.peak_lateral_acceleration,
            "peak_friction_use": self.grip.peak_friction_use,
            "within_grip": self.grip.within,
            "stage": self.stage,
        }


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Tuning:
    """The outcome of :func:`tune_tracker` (SI units).

    Attributes
    ----------
    tracker : str
    tuned : dict of str to float
        The tuned parameters' values.
    default : dict of str to float
        Their values before tuning (the tracker record's).
    held : dict of str to float
        The tracker's other parameters, held at these values.
    ranges : dict of str to (float, float)
        The range each tuned parameter was searched over (its declaration).
    units : dict of str to str
        The unit of each of the tracker's parameters.
    result, default_result : FollowResult
        The tuned run and the defaults' run.
    grip, grip_default : GripCheck
    binding_constraint : str or None
        What stopped the error from going lower: ``"grip"`` (a run with a smaller error
        was beyond the grip), ``"range"`` (a tuned value at an end of its range), or None
        (an interior minimum within the grip).
    binding : str
        That in words (every constraint that binds), empty for None.
    method : str
        The search, in words.
    evaluations : tuple of Evaluation
        Every run, in order.
    wall_time : float [s]
    """

    tracker: str
    tuned: dict[str, float]
    default: dict[str, float]
    held: dict[str, float]
    ranges: dict[str, tuple[float, float]]
    units: dict[str, str]
    result: FollowResult
    default_result: FollowResult
    grip: GripCheck
    grip_default: GripCheck
    binding_constraint: str | None
    binding: str
    method: str
    evaluations: tuple[Evaluation, ...]
    wall_time: float

    def __repr__(self) -> str:
        vals = ", ".join(f"{k} {v:.4g} {self.units[k]}" for k, v in self.tuned.items())
        return (
            f"Tuning({self.tracker}: {vals}; max |e| "
            f"{self.default_result.metrics.max_cross_track_error:.3g} → "
            f"{self.result.metrics.max_cross_track_error:.3g} m, "
            f"{len(self.evaluations)} runs)"
        )

    def as_dict(self) -> dict[str, Any]:
        """The ``--tune --json`` keys beyond the tuned run's metrics (README)."""
        return {
            "tuned": dict(self.tuned),
            "default": dict(self.default),
            "held": dict(self.held),
            "tune_ranges": {k: list(v) for k, v in self.ranges.items()},
            "units": dict(self.units),
            "max_cross_track_error_default": (self.default_result.metrics.max_cross_track_error),
            "rms_cross_track_error_default": (self.default_result.metrics.rms_cross_track_error),
            "within_grip": self.grip.within,
            "within_grip_default": self.grip_default.within,
            "grip": self.grip.as_dict(),
            "grip_default": self.grip_default.as_dict(),
            "binding_constraint": self.binding_constraint,
            "binding": self.binding or None,
            "method": self.method,
            "runs": len(self.evaluations),
            "evaluations": [e.as_dict() for e in self.evaluations],
            "wall_time": self.wall_time,
            "default_metrics": self.default_result.metrics.as_dict(),
        }


class _Scale:
    """A parameter's search coordinate u ∈ [0, 1]: log over a positive range, else linear."""

    def __init__(self, lo: float, hi: float) -> None:
        self.lo, self.hi = lo, hi
        self.log = lo > 0.0
        self._a, self._b = (math.log(lo), math.log(hi)) if self.log else (lo, hi)

    def to_u(self, x: float) -> float:
        v = math.log(x) if self.log else x
        return (v - self._a) / (self._b - self._a)

    def value(self, u: float) -> float:
        u = min(max(float(u), 0.0), 1.0)
        if u in (0.0, 1.0):
            return self.lo if u == 0.0 else self.hi
        v = self._a + u * (self._b - self._a)
        x = math.exp(v) if self.log else v
        return min(max(x, self.lo), self.hi)  # the ends exactly, not by a rounding beyond


def tune_tracker(
    setup: Any,
    course: Any,
    *,
    speed: float,
    tracker: str | Any = "pure-pursuit",
    tracker_options: Mapping[str, float] | None = None,
    controller: Any = None,
    schedule: Any = None,
    grid_points: int | None = None,
    xtol: float = XTOL,
    max_runs: int = MAX_RUNS,
    **options: Any,
) -> Tuning:
    """The tracker's tunable parameters that minimise the max cross-track error within the grip.

    Parameters
    ----------
    setup, course, speed, controller, schedule
        As :func:`headingctl.follow.follow`.
    tracker : str or tracker record
        A registered tracker's name, or a tracker record (its values are the start).
    tracker_options : mapping, optional
        With a name: the tracker's parameters (SI) over its defaults; they are held. A
        tunable parameter may not be among them (it is the one searched).
    grid_points : int, optional
        Grid values per tunable parameter (default 9 for one, 5 for more), at least 3.
    xtol : float
        Resolution of the refinement, as a share of each parameter's (log) span.
    max_runs : int
        Most runs of the refinement.
    **options
        Passed to :func:`headingctl.follow.follow` (plant, actuator, friction, step, …).

    Returns
    -------
    Tuning

    Raises
    ------
    ParameterError, HeadingctlError
        A bad argument (named), a tunable parameter among ``tracker_options``, a tracker
        that declares nothing tunable.
    """
    wall0 = _time.perf_counter()
    if isinstance(tracker, str):
        base = make_tracker(tracker, tracker_options)
    else:
        if tracker_options:
            raise HeadingctlError("tracker_options apply to a tracker given by name")
        base = tracker
    name = type(base).name
    ranges = base.tunable()
    if not ranges:
        raise HeadingctlError(f"the {name} tracker declares no tunable parameter")
    for key in tracker_options or {}:
        if key in ranges:
            raise ParameterError(
                f"{name} option {key}",
                tracker_options[key],  # type: ignore[index]
                "not given: it is the parameter --tune searches (the others are held)",
            )
    if grid_points is None:
        grid_points = 9 if len(ranges) == 1 else 5
    if isinstance(grid_points, bool) or not isinstance(grid_points, int) or grid_points < 3:
        raise ParameterError("grid_points", grid_points, "a whole number >= 3")
    if not (isinstance(xtol, int | float) and 0.0 < xtol < 0.5):
        raise ParameterError("xtol", xtol, "a number in (0, 0.5)")
    if isinstance(max_runs, bool) or not isinstance(max_runs, int) or max_runs < 1:
        raise ParameterError("max_runs", max_runs, "a whole number >= 1")
    names = list(ranges)
    scales = [_Scale(*ranges[k]) for k in names]
    described = base.describe()["parameters"]
    units = {k: v["unit"] for k, v in described.items()}
    default = {k: float(getattr(base, k)) for k in names}
    held = {k: v["value"] for k, v in described.items() if k not in ranges}

    runs: dict[tuple[float, ...], tuple[Evaluation, FollowResult]] = {}
    order: list[Evaluation] = []

    def run(values: tuple[float, ...], stage: str) -> Evaluation:
        if values not in runs:
            trk = replace(base, **dict(zip(names, values, strict=True)))
            r = follow(
                setup,
                course,
                speed=speed,
                tracker=trk,
                controller=controller,
                schedule=schedule,
                **options,
            )
            ev = Evaluation(
                values=dict(zip(names, values, strict=True)),
                max_cross_track_error=r.metrics.max_cross_track_error,
                grip=grip_check(r),
                stage=stage,
            )
            runs[values] = (ev, r)
            order.append(ev)
        return runs[values][0]

    def at(u: Any) -> tuple[float, ...]:
        return tuple(s.value(x) for s, x in zip(scales, np.atleast_1d(u), strict=True))

    def objective(u: Any, stage: str = "refine") -> float:
        return run(at(u), stage).objective

    start = tuple(default[k] for k in names)
    run(start, "default")
    axis = np.linspace(0.0, 1.0, grid_points)
    grid = np.stack(np.meshgrid(*([axis] * len(names)), indexing="ij"), -1).reshape(-1, len(names))
    scores = [objective(u, "grid") for u in grid]
    k_best = int(np.argmin(scores))
    spacing = 1.0 / (grid_points - 1)
    if len(names) == 1:
        u0 = float(grid[k_best, 0])
        lo, hi = max(u0 - spacing, 0.0), min(u0 + spacing, 1.0)
        minimize_scalar(
            objective,
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": xtol, "maxiter": max_runs},
        )
        method = (
            f"a grid of {grid_points} values (log-spaced where the range is positive), then "
            f"bounded Brent (scipy minimize_scalar) between the best one's neighbours, to "
            f"{xtol:g} of the span"
        )
    else:
        u0 = grid[k_best]
        simplex = [u0]
        for i in range(len(names)):
            v = u0.copy()
            v[i] += spacing / 2 if u0[i] + spacing / 2 <= 1.0 else -spacing / 2
            simplex.append(v)
        minimize(
            objective,
            u0,
            method="Nelder-Mead",
            bounds=[(0.0, 1.0)] * len(names),
            options={
                "initial_simplex": np.array(simplex),
                "xatol": xtol,
                "fatol": 1e-4,
                "maxfev": max_runs,
            },
        )
        method = (
            f"a grid of {grid_points} values per parameter (log-spaced where the range is "
            f"positive), then Nelder-Mead with bounds (scipy minimize) from the best point, "
            f"to {xtol:g} of each span"
        )
    # the best run of all (the first of equals, in the order run)
    best = min(order, key=lambda e: e.objective)
    best_values = tuple(best.values[k] for k in names)
    result = runs[best_values][1]
    default_ev, default_result = runs[start]
    binding_constraint, binding = _binding(best, order, names, scales, units, xtol)
    return Tuning(
        tracker=name,
        tuned=dict(best.values),
        default=default,
        held=held,
        ranges=dict(ranges),
        units=units,
        result=result,
        default_result=default_result,
        grip=best.grip,
        grip_default=default_ev.grip,
        binding_constraint=binding_constraint,
        binding=binding,
        method=method,
        evaluations=tuple(order),
        wall_time=_time.perf_counter() - wall0,
    )


def _binding(
    best: Evaluation,
    order: list[Evaluation],
    names: list[str],
    scales: list[_Scale],
    units: dict[str, str],
    xtol: float,
) -> tuple[str | None, str]:
    """Which constraint stops the error from going lower, and that in words."""
    found: list[tuple[str, str]] = []

    def fmt(values: dict[str, float]) -> str:
        return ", ".join(f"{k} {values[k]:.4g} {units[k]}" for k in names)

    if best.grip.within:
        beyond = [
            e
            for e in order
            if not e.grip.within and e.max_cross_track_error < best.max_cross_track_error
        ]
        if beyond:
            e = min(beyond, key=lambda e: e.max_cross_track_error)
            found.append(
                (
                    "grip",
                    f"the grip: {fmt(e.values)} gave a max cross-track error of "
                    f"{e.max_cross_track_error:.3g} m but {e.grip.exceeded()}",
                )
            )
    else:
        found.append(
            ("grip", f"the grip: no run within it; the least beyond: {best.grip.exceeded()}")
        )
    ends = []
    for k, s in zip(names, scales, strict=True):
        u = s.to_u(best.values[k])
        if u <= xtol or u >= 1.0 - xtol:
            end = "lower" if u <= xtol else "upper"
            ends.append(f"{k} at the {end} end of its range ({s.lo:g}-{s.hi:g} {units[k]})")
    if ends:
        found.append(("range", "the range: " + ", ".join(ends)))
    if not found:
        return None, ""
    return found[0][0], "; ".join(text for _, text in found)


def tuned_options(tuning: Tuning) -> dict[str, float]:
    """The tracker options that reproduce the tuned run: the held and the tuned values."""
    return {**tuning.held, **tuning.tuned}

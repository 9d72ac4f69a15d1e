"""Gain schedules: designs over a speed range, interpolated, saved as TOML.

The outer gain of a heading loop falls roughly as 1/V (the loop gain of the
kinematic plant is K_p V / l), so K_p is interpolated linearly in log K_p; the
yaw-rate gain, which may be zero, linearly. Speeds outside the schedule's range
are refused rather than extrapolated.

File format (``schedule.toml``)::

    [schedule]
    structure = "p-yawrate"
    inner_gain_v_per_rad = 1.6345
    overshoot_percent = 2.0
    ...
    [[point]]
    speed_m_s = 2.0
    kp = 1.2
    yaw_rate_gain_s = 0.3
    ...
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..errors import CriticalSpeedWarning, ParameterError, ParameterFileError
from ..models.bicycle import critical_speed
from ..numfmt import gain, number, quantity, summary
from ..params import LoopParams, Setup
from ..ranges import Range
from ..sim.batch import simulate_batch
from ..sim.reference import Reference
from .robust import outcomes
from .search import Design, DesignSpec, design_at

__all__ = [
    "MIDPOINT_ROUNDS",
    "GainSchedule",
    "ScheduleWarning",
    "build_schedule",
    "largest_reversal",
    "load_schedule",
]


@dataclass(frozen=True, slots=True, kw_only=True)
class GainSchedule:
    """Gains against speed.

    Attributes
    ----------
    speeds : ndarray [m/s], increasing
    kp : ndarray [rad/rad]
    yaw_rate_gain : ndarray [rad/(rad/s)]
    inner_gain : float [V/rad of motor angle]
    structure : str
    meets_spec : ndarray of bool
    settling_time, time_optimal_bound : ndarray [s] (NaN where unknown)
    overshoot_percent : ndarray [%]
    critical_speed : float or None [m/s]
        Of the nominal vehicle the schedule was designed for.
    info : dict
        Provenance: vehicle, spec, version.
    """

    speeds: np.ndarray
    kp: np.ndarray
    yaw_rate_gain: np.ndarray
    inner_gain: float
    structure: str
    meets_spec: np.ndarray
    settling_time: np.ndarray
    time_optimal_bound: np.ndarray
    overshoot_percent: np.ndarray
    critical_speed: float | None
    info: dict[str, Any]

    def __repr__(self) -> str:
        v = self.speeds
        met = int(np.count_nonzero(self.meets_spec))
        return summary(
            "GainSchedule",
            f"{self.structure}, {v.size} speeds {number(v[0])}–{quantity(float(v[-1]), 'm/s')}",
            f"K_p {gain(self.kp.min())}–{gain(self.kp.max())}, K_r "
            f"{gain(self.yaw_rate_gain.min())}–{gain(self.yaw_rate_gain.max())} s, K_a "
            f"{gain(self.inner_gain)} V/rad",
            "every design meets the spec"
            if met == v.size
            else f"{met} of {v.size} designs meet the spec",
        )

    def __post_init__(self) -> None:
        v = np.asarray(self.speeds, float)
        if v.ndim != 1 or v.size < 1 or not np.all(np.isfinite(v)) or np.any(v <= 0):
            raise ParameterError("schedule speeds", v.tolist(), "positive finite speeds")
        if v.size > 1 and np.any(np.diff(v) <= 0):
            raise ParameterError(
                "schedule speeds", [float(x) for x in v], "strictly increasing speeds"
            )
        for name in ("kp", "yaw_rate_gain"):
            a = np.asarray(getattr(self, name), float)
            if a.shape != v.shape or not np.all(np.isfinite(a)):
                raise ParameterError(
                    f"schedule {name}", a.tolist(), f"{v.size} finite values, one per speed"
                )
        for name, a, ok in (
            ("kp", np.asarray(self.kp), "> 0"),
            ("yaw_rate_gain", np.asarray(self.yaw_rate_gain), ">= 0"),
        ):
            bad = np.flatnonzero(a <= 0 if ok == "> 0" else a < 0)
            if bad.size:
                i = int(bad[0])
                raise ParameterError(
                    f"schedule {name} at {v[i]:g} m/s", float(a[i]), f"a gain {ok}"
                )

    def gains_at(self, speed: float) -> tuple[float, float]:
        """(K_p, K_r) at ``speed``: log-linear in K_p, linear in K_r, within the range only."""
        v = self.speeds
        Range("m/s", ge=v[0] - 1e-9, le=v[-1] + 1e-9).check(
            "speed", speed, note="the schedule's range (no extrapolation)"
        )
        kp = float(np.exp(np.interp(speed, v, np.log(self.kp))))
        kr = float(np.interp(speed, v, self.yaw_rate_gain))
        return kp, kr

    def gains_for(
        self, speed: float, setup: Setup, *, inner_gain: float | None = None
    ) -> tuple[float, float, float]:
        """(K_p, K_r, K_a) at ``speed`` for a run of ``setup``, warning where it is unwise.

        The inner gain is the schedule's unless ``inner_gain`` replaces it (said in a
        warning). Warnings, one line each: the schedule was designed for another vehicle;
        the design next to ``speed`` missed its spec; ``speed`` is at or above the
        critical speed of the vehicle the schedule was designed for.
        """
        kp, kr = self.gains_at(speed)
        if inner_gain is None:
            inner_gain = self.inner_gain
        elif inner_gain != self.inner_gain:
            warnings.warn(
                f"--inner-gain {inner_gain:g} V/rad replaces the schedule's "
                f"Ka = {self.inner_gain:.4g} V/rad",
                stacklevel=2,
            )
        made_for = self.info.get("vehicle")
        if made_for is not None and made_for != setup.source:
            warnings.warn(
                f"the schedule was designed for {made_for}, not {setup.source}", stacklevel=2
            )
        unmet = self.unmet_near(speed)
        if unmet:
            warnings.warn(
                "the schedule's design at "
                + ", ".join(f"{v:g}" for v in unmet)
                + " m/s did not meet its spec",
                stacklevel=2,
            )
        vc = self.critical_speed
        if vc is not None and speed >= vc:
            warnings.warn(
                CriticalSpeedWarning(
                    f"{speed:g} m/s is at or above the critical speed {vc:.2f} m/s of the "
                    "vehicle the schedule was designed for"
                ),
                stacklevel=2,
            )
        return kp, kr, float(inner_gain)

    def unmet_near(self, speed: float) -> list[float]:
        """Design speeds next to ``speed`` whose designs did not meet their spec."""
        i = int(np.searchsorted(self.speeds, speed))
        near = {max(i - 1, 0), min(i, len(self.speeds) - 1)}
        return [float(self.speeds[j]) for j in sorted(near) if not self.meets_spec[j]]

    def to_toml(self) -> str:
        """The schedule file's text."""
        import tomli_w

        head = {
            "structure": self.structure,
            "inner_gain_v_per_rad": self.inner_gain,
            "interpolation": "kp log-linear in speed, yaw_rate_gain linear; no extrapolation",
            "critical_speed_m_s": self.critical_speed if self.critical_speed else "none",
            **self.info,
        }
        pts = []
        for i, v in enumerate(self.speeds):
            row = {
                "speed_m_s": float(v),
                "kp": float(self.kp[i]),
                "yaw_rate_gain_s": float(self.yaw_rate_gain[i]),
                "meets_spec": bool(self.meets_spec[i]),
            }
            for key, arr in (
                ("settling_time_s", self.settling_time),
                ("time_optimal_bound_s", self.time_optimal_bound),
                ("overshoot_percent", self.overshoot_percent),
            ):
                if math.isfinite(arr[i]):
                    row[key] = float(arr[i])
            pts.append(row)
        return (
            "# headingctl gain schedule: gains of the double-loop heading controller\n"
            "# against speed (SI units; yaw_rate_gain in rad per rad/s).\n"
            + tomli_w.dumps({"schedule": head, "point": pts})
        )

    def save(self, path: str | Path, *, overwrite: bool = False) -> Path:
        """Write the TOML file atomically (refuses to replace a file unless ``overwrite``)."""
        p = Path(path)
        if p.exists() and not overwrite:
            raise ParameterError(
                "out", str(p), "a path that does not exist yet (or pass --overwrite)"
            )
        from ..fileio import write_text

        return write_text(p, self.to_toml())  # whole or absent; an OS error is one line


def build_schedule(
    setup: Setup,
    speeds: Sequence[float],
    *,
    progress: Callable[[int, int], None] | None = None,
    **design_kw: Any,
) -> tuple[GainSchedule, tuple[Design, ...]]:
    """Design at each speed and collect the gains (warns at or above the critical speed).

    Designs follow one another in speed. The first is :func:`design_at`'s; each later
    one prefers continuity among near-equal designs (those within
    :data:`~headingctl.design.search.CONTINUITY_TOLERANCE`, 1 %, of the best settling
    time found at its speed): it keeps the previous speed's K_p, re-tuning the lead
    time, if that gives a near-equal design, and otherwise takes the K_p nearest the
    previous one that does. So K_p changes only where it must, and then by as little
    as it must: if the range of near-equal K_p moves monotonically with speed, log K_p
    does too, to within :data:`~headingctl.design.search.CONTINUITY_RESOLUTION`
    (see :func:`largest_reversal`).

    The interpolated gains are then simulated halfway between design speeds; where
    they miss the spec, a design is added there (preferring its lower neighbour's
    gains; up to :data:`MIDPOINT_ROUNDS` rounds), and a :class:`ScheduleWarning` names
    any midpoint still missing it. ``design_kw`` go to
    :func:`~headingctl.design.search.design_at`; ``progress(done, total)`` is called
    after each design, ``total`` counting the designs planned so far.
    """
    v = np.round(np.asarray(speeds, float), 9)  # 15.8, not 15.799999999999999, in the file
    if v.ndim != 1 or v.size < 2:
        raise ParameterError("speeds", v.tolist(), "at least two speeds")
    vc = critical_speed(setup.bicycle)
    if vc is not None and np.any(v >= vc):
        bad = v[v >= vc]
        warnings.warn(
            CriticalSpeedWarning(
                f"schedule speeds {', '.join(f'{x:g}' for x in bad)} m/s are at or above the "
                f"critical speed {vc:.2f} m/s of this oversteering vehicle: the open-loop yaw "
                "dynamics are unstable there, and the gains rely on the feedback alone"
            ),
            stacklevel=2,
        )
    designs: list[Design] = []
    for s in v:
        # continuation: among near-equal gains, the previous speed's K_p (or the nearest
        # K_p to it), so that the schedule interpolates between like designs
        prefer = (designs[-1].kp, designs[-1].yaw_rate_gain) if designs else None
        designs.append(design_at(setup, float(s), prefer=prefer, **design_kw))
        if progress is not None:
            progress(len(designs), v.size)
    spec = designs[0].spec
    info = {
        "vehicle": setup.source,
        "overshoot_percent": spec.overshoot_percent,
        "band": spec.band,
        "step_deg": math.degrees(spec.step),
        "plant": spec.plant,
        **({} if spec.friction is None else {"friction": spec.friction}),
        "robust": bool(designs[0].robust_design),
        "headingctl_version": __version__,
    }
    sched = _from_designs(designs, vc, info)
    # halfway between design speeds the interpolated gains are simulated too; where they
    # miss the spec a design is added there (a few rounds), so the file holds gains that
    # were verified between its points as well as at them
    added = 0
    check = _check_midpoints(setup, sched, spec)
    for _ in range(MIDPOINT_ROUNDS):
        bad = [i for i, ok in enumerate(check["meets_spec"]) if not ok]
        if not bad:
            break
        planned = len(designs) + len(bad)
        for i in bad:
            left = designs[i]
            designs.append(
                design_at(
                    setup, check["speed_m_s"][i], prefer=(left.kp, left.yaw_rate_gain), **design_kw
                )
            )
            added += 1
            if progress is not None:
                progress(len(designs), planned)
        designs.sort(key=lambda d: d.speed)
        sched = _from_designs(designs, vc, info)
        check = _check_midpoints(setup, sched, spec)
    if not all(check["meets_spec"]):
        miss = [
            f"{x:.4g} m/s ({o:.2f} %)" if math.isfinite(t) else f"{x:.4g} m/s (unsettled)"
            for x, o, t, ok in zip(
                check["speed_m_s"],
                check["overshoot_percent"],
                check["settling_time_s"],
                check["meets_spec"],
                strict=True,
            )
            if not ok
        ]
        warnings.warn(
            ScheduleWarning(
                "between design speeds the interpolated gains miss the spec at "
                + ", ".join(miss)
                + "; design more speeds there (--points)"
            ),
            stacklevel=2,
        )
    sched = replace(sched, info={**info, "added_design_speeds": added, "midpoint_check": check})
    return sched, tuple(designs)


#: Rounds of adding designs where the interpolated gains miss the spec: each halves the
#: spacing there (1 m/s becomes 1/16 m/s after four).
MIDPOINT_ROUNDS = 4


def largest_reversal(values: Sequence[float]) -> float:
    """How far a sequence goes back on itself: the largest zig-zag, 0 for a monotone one.

    The largest ``min(y_j − y_i, y_j − y_k)`` over ``i < j < k`` (a rise then a fall
    around a peak y_j), or the same around a trough. For ``log10`` of a schedule's K_p
    against speed it is the size, in decades, of the largest move of K_p against its
    trend.

    Parameters
    ----------
    values : sequence of float

    Returns
    -------
    float
        ≥ 0, in the unit of ``values``.
    """
    y = np.asarray(values, float)
    worst = 0.0
    for j in range(1, y.size - 1):
        before, after = y[:j], y[j + 1 :]
        peak = min(y[j] - before.min(), y[j] - after.min())
        trough = min(before.max() - y[j], after.max() - y[j])
        worst = max(worst, peak, trough)
    return float(worst)


def _from_designs(
    designs: Sequence[Design], vc: float | None, info: dict[str, Any]
) -> GainSchedule:
    nan = math.nan
    return GainSchedule(
        speeds=np.array([d.speed for d in designs]),
        kp=np.array([d.kp for d in designs]),
        yaw_rate_gain=np.array([d.yaw_rate_gain for d in designs]),
        inner_gain=designs[0].inner_gain,
        structure=designs[0].structure,
        meets_spec=np.array([d.meets_spec for d in designs]),
        settling_time=np.array(
            [d.settling_time if d.settling_time is not None else nan for d in designs]
        ),
        time_optimal_bound=np.array([d.time_optimal_bound for d in designs]),
        overshoot_percent=np.array(
            [d.overshoot_percent if d.overshoot_percent is not None else nan for d in designs]
        ),
        critical_speed=vc,
        info=info,
    )


class ScheduleWarning(UserWarning):
    """Interpolated gains miss the design spec between a schedule's design speeds."""


def _check_midpoints(setup: Setup, sched: GainSchedule, spec: DesignSpec) -> dict[str, list[Any]]:
    """Simulate the interpolated gains halfway between design speeds (nominal vehicle; with
    ``spec.friction``, on the nonlinear plant at that μ, within the grip)."""
    from .robust import grip_ok

    plant: Any = spec.plant
    if spec.friction is not None:
        from ..models.plants import PLANTS
        from .search import _with_friction

        setup = _with_friction(setup, spec.friction)
        plant = PLANTS["nonlinear"].for_setup(setup)
    v = sched.speeds
    mid = 0.5 * (v[1:] + v[:-1])
    g = np.array([sched.gains_at(float(x)) for x in mid])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CriticalSpeedWarning)  # said once already
        res = simulate_batch(
            LoopParams.from_setup(setup, mid),
            kp=g[:, 0],
            yaw_rate_gain=g[:, 1],
            inner_gain=sched.inner_gain,
            plant=plant,
            reference=Reference.step(spec.step),
            duration=spec.duration,
            step=spec.sim_step,
            band=spec.band,
        )
    ts, os_ = outcomes(res.metrics)
    ok = np.isfinite(ts) & (os_ <= spec.overshoot_percent + 1e-9) & grip_ok(res, spec)
    return {
        "speed_m_s": [round(float(x), 9) for x in mid],
        "overshoot_percent": [float(x) for x in os_],
        "settling_time_s": [float(x) for x in ts],
        "meets_spec": [bool(x) for x in ok],
    }


#: Keys of a schedule file: [schedule] and each [[point]]; anything else is refused.
HEAD_KEYS = (
    "structure",
    "inner_gain_v_per_rad",
    "interpolation",
    "critical_speed_m_s",
    "vehicle",
    "overshoot_percent",
    "band",
    "step_deg",
    "plant",
    "friction",
    "robust",
    "headingctl_version",
    "added_design_speeds",
    "midpoint_check",
)
POINT_KEYS = (
    "speed_m_s",
    "kp",
    "yaw_rate_gain_s",
    "meets_spec",
    "settling_time_s",
    "time_optimal_bound_s",
    "overshoot_percent",
)


def load_schedule(path: str | Path) -> GainSchedule:
    """Read a schedule file written by :meth:`GainSchedule.save`.

    Every key is checked: errors name the file, the key (``point[i]`` counts from 0, as
    TOML arrays do) and what is allowed.
    """
    from ..paramfile import read_toml
    from .search import STRUCTURES

    doc, _ = read_toml(path)
    p = str(path)
    for key in doc:
        if key not in ("schedule", "point"):
            raise ParameterFileError(
                p, key, "unknown table (a schedule file has [schedule] and [[point]])"
            )
    head = doc.get("schedule")
    pts = doc.get("point")
    if not isinstance(head, dict):
        raise ParameterFileError(p, "[schedule]", "missing table")
    if not isinstance(pts, list) or not pts:
        raise ParameterFileError(p, "[[point]]", "no points")

    def check_keys(tab: dict[str, Any], allowed: tuple[str, ...], where: str) -> None:
        for key in tab:
            if key not in allowed:
                raise ParameterFileError(
                    p, f"{where}.{key}", f"unknown key (allowed: {', '.join(allowed)})"
                )

    def num(
        tab: dict[str, Any],
        key: str,
        where: str,
        *,
        required: bool = True,
        lo: float | None = None,
        lo_open: bool = False,
    ) -> float:
        if key not in tab:
            if required:
                raise ParameterFileError(p, f"{where}.{key}", "missing")
            return math.nan
        x = tab[key]
        if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
            raise ParameterFileError(p, f"{where}.{key}", f"{x!r} is not a finite number")
        if lo is not None and (x <= lo if lo_open else x < lo):
            raise ParameterFileError(
                p, f"{where}.{key}", f"{x!r}: must be {'>' if lo_open else '>='} {lo:g}"
            )
        return float(x)

    check_keys(head, HEAD_KEYS, "schedule")
    ka = num(head, "inner_gain_v_per_rad", "schedule", lo=0.0, lo_open=True)
    structure = head.get("structure")
    if structure not in STRUCTURES:
        raise ParameterFileError(
            p, "schedule.structure", f"{structure!r}: must be one of {', '.join(STRUCTURES)}"
        )
    rows = []
    for i, row in enumerate(pts):
        w = f"point[{i}]"
        if not isinstance(row, dict):
            raise ParameterFileError(p, w, "must be a table")
        check_keys(row, POINT_KEYS, w)
        meets = row.get("meets_spec")
        if not isinstance(meets, bool):
            raise ParameterFileError(p, f"{w}.meets_spec", f"{meets!r}: must be true or false")
        rows.append(
            (
                num(row, "speed_m_s", w, lo=0.0, lo_open=True),
                num(row, "kp", w, lo=0.0, lo_open=True),
                num(row, "yaw_rate_gain_s", w, lo=0.0),
                meets,
                num(row, "settling_time_s", w, required=False),
                num(row, "time_optimal_bound_s", w, required=False),
                num(row, "overshoot_percent", w, required=False),
            )
        )
    a = np.array([r[:3] for r in rows])
    vc = head.get("critical_speed_m_s")
    try:
        return GainSchedule(
            speeds=a[:, 0],
            kp=a[:, 1],
            yaw_rate_gain=a[:, 2],
            inner_gain=ka,
            structure=str(structure),
            meets_spec=np.array([r[3] for r in rows]),
            settling_time=np.array([r[4] for r in rows]),
            time_optimal_bound=np.array([r[5] for r in rows]),
            overshoot_percent=np.array([r[6] for r in rows]),
            critical_speed=float(vc) if isinstance(vc, int | float) else None,
            info={k: v for k, v in head.items() if k not in ("structure", "inner_gain_v_per_rad")},
        )
    except ParameterError as e:
        raise ParameterFileError(p, "[[point]]", str(e)) from None

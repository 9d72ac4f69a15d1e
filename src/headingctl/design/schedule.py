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
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..errors import CriticalSpeedWarning, ParameterError, ParameterFileError
from ..models.bicycle import critical_speed
from ..params import Setup
from .search import Design, design_at

__all__ = ["GainSchedule", "build_schedule", "load_schedule"]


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

    def __post_init__(self) -> None:
        v = np.asarray(self.speeds, float)
        if v.ndim != 1 or v.size < 1 or not np.all(np.isfinite(v)) or np.any(v <= 0):
            raise ParameterError("schedule speeds", v.tolist(), "positive finite speeds")
        if v.size > 1 and np.any(np.diff(v) <= 0):
            raise ParameterError("schedule speeds", v.tolist(), "strictly increasing speeds")
        for name in ("kp", "yaw_rate_gain"):
            a = np.asarray(getattr(self, name), float)
            if a.shape != v.shape or not np.all(np.isfinite(a)):
                raise ParameterError(f"schedule {name}", a.tolist(),
                                     f"{v.size} finite values, one per speed")
        if np.any(np.asarray(self.kp) <= 0) or np.any(np.asarray(self.yaw_rate_gain) < 0):
            raise ParameterError("schedule gains", {"kp": list(self.kp)},
                                 "kp > 0 and yaw_rate_gain >= 0")

    def gains_at(self, speed: float) -> tuple[float, float]:
        """(K_p, K_r) at ``speed``: log-linear in K_p, linear in K_r, within the range only."""
        v = self.speeds
        if isinstance(speed, bool) or not isinstance(speed, int | float) or not (
                v[0] - 1e-9 <= speed <= v[-1] + 1e-9):
            raise ParameterError("speed", speed, f"within the schedule's range "
                                 f"[{v[0]:g}, {v[-1]:g}] m/s (no extrapolation)")
        kp = float(np.exp(np.interp(speed, v, np.log(self.kp))))
        kr = float(np.interp(speed, v, self.yaw_rate_gain))
        return kp, kr

    def to_toml(self) -> str:
        """The schedule file's text."""
        import tomli_w

        head = {"structure": self.structure, "inner_gain_v_per_rad": self.inner_gain,
                "interpolation": "kp log-linear in speed, yaw_rate_gain linear; "
                                 "no extrapolation",
                "critical_speed_m_s": self.critical_speed if self.critical_speed else "none",
                **self.info}
        pts = []
        for i, v in enumerate(self.speeds):
            row = {"speed_m_s": float(v), "kp": float(self.kp[i]),
                   "yaw_rate_gain_s": float(self.yaw_rate_gain[i]),
                   "meets_spec": bool(self.meets_spec[i])}
            for key, arr in (("settling_time_s", self.settling_time),
                             ("time_optimal_bound_s", self.time_optimal_bound),
                             ("overshoot_percent", self.overshoot_percent)):
                if math.isfinite(arr[i]):
                    row[key] = float(arr[i])
            pts.append(row)
        return ("# headingctl gain schedule: gains of the double-loop heading controller\n"
                "# against speed (SI units; yaw_rate_gain in rad per rad/s).\n"
                + tomli_w.dumps({"schedule": head, "point": pts}))

    def save(self, path: str | Path, *, overwrite: bool = False) -> Path:
        """Write the TOML file (refuses to replace a file unless ``overwrite``)."""
        p = Path(path)
        if p.exists() and not overwrite:
            raise ParameterError("out", str(p), "a path that does not exist yet (or pass "
                                 "--overwrite)")
        tmp = p.with_name(f".{p.name}.tmp")
        tmp.write_text(self.to_toml(), encoding="utf-8")
        tmp.replace(p)
        return p


def build_schedule(setup: Setup, speeds: Sequence[float], *,
                   progress: Callable[[], None] | None = None, **design_kw: Any
                   ) -> tuple[GainSchedule, tuple[Design, ...]]:
    """Design at each speed and collect the gains (warns at or above the critical speed).

    ``design_kw`` go to :func:`~headingctl.design.search.design_at`; ``progress`` is
    called after each speed.
    """
    v = np.asarray(speeds, float)
    if v.ndim != 1 or v.size < 2:
        raise ParameterError("speeds", v.tolist(), "at least two speeds")
    vc = critical_speed(setup.bicycle())
    if vc is not None and np.any(v >= vc):
        bad = v[v >= vc]
        warnings.warn(CriticalSpeedWarning(
            f"schedule speeds {', '.join(f'{x:g}' for x in bad)} m/s are at or above the "
            f"critical speed {vc:.2f} m/s of this oversteering vehicle: the open-loop yaw "
            "dynamics are unstable there, and the gains rely on the feedback alone"),
            stacklevel=2)
    designs = []
    for s in v:
        designs.append(design_at(setup, float(s), **design_kw))
        if progress is not None:
            progress()
    spec = designs[0].spec
    info = {"vehicle": setup.source, "overshoot_percent": spec.overshoot_percent,
            "band": spec.band, "step_deg": math.degrees(spec.step), "plant": spec.plant,
            "robust": bool(designs[0].robust_design), "headingctl_version": __version__}
    nan = float("nan")
    sched = GainSchedule(
        speeds=v, kp=np.array([d.kp for d in designs]),
        yaw_rate_gain=np.array([d.yaw_rate_gain for d in designs]),
        inner_gain=designs[0].inner_gain, structure=designs[0].structure,
        meets_spec=np.array([d.meets_spec for d in designs]),
        settling_time=np.array([d.settling_time if d.settling_time is not None else nan
                                for d in designs]),
        time_optimal_bound=np.array([d.time_optimal_bound for d in designs]),
        overshoot_percent=np.array([d.overshoot_percent if d.overshoot_percent is not None
                                    else nan for d in designs]),
        critical_speed=vc, info=info)
    return sched, tuple(designs)


def load_schedule(path: str | Path) -> GainSchedule:
    """Read a schedule file written by :meth:`GainSchedule.save` (errors name file and key)."""
    from ..paramfile import read_toml

    doc, _ = read_toml(path)
    p = str(path)
    head = doc.get("schedule")
    pts = doc.get("point")
    if not isinstance(head, dict):
        raise ParameterFileError(p, "[schedule]", "missing table")
    if not isinstance(pts, list) or not pts:
        raise ParameterFileError(p, "[[point]]", "no points")

    def num(tab: dict[str, Any], key: str, where: str, default: float | None = None) -> float:
        if key not in tab:
            if default is not None:
                return default
            raise ParameterFileError(p, f"{where}.{key}", "missing")
        x = tab[key]
        if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
            raise ParameterFileError(p, f"{where}.{key}", f"= {x!r}: must be a finite number")
        return float(x)

    ka = num(head, "inner_gain_v_per_rad", "schedule")
    if ka <= 0:
        raise ParameterFileError(p, "schedule.inner_gain_v_per_rad", f"= {ka}: must be > 0")
    structure = head.get("structure", "p-yawrate")
    rows = []
    for i, row in enumerate(pts):
        if not isinstance(row, dict):
            raise ParameterFileError(p, f"point[{i}]", "must be a table")
        w = f"point[{i}]"
        rows.append((num(row, "speed_m_s", w), num(row, "kp", w),
                     num(row, "yaw_rate_gain_s", w, 0.0), bool(row.get("meets_spec", True)),
                     num(row, "settling_time_s", w, nan), num(row, "time_optimal_bound_s", w,
                                                              nan),
                     num(row, "overshoot_percent", w, nan)))
    a = np.array([r[:3] for r in rows])
    vc = head.get("critical_speed_m_s")
    try:
        return GainSchedule(speeds=a[:, 0], kp=a[:, 1], yaw_rate_gain=a[:, 2], inner_gain=ka,
                            structure=str(structure),
                            meets_spec=np.array([r[3] for r in rows]),
                            settling_time=np.array([r[4] for r in rows]),
                            time_optimal_bound=np.array([r[5] for r in rows]),
                            overshoot_percent=np.array([r[6] for r in rows]),
                            critical_speed=float(vc) if isinstance(vc, int | float) else None,
                            info={k: v for k, v in head.items() if k not in (
                                "structure", "inner_gain_v_per_rad")})
    except ParameterError as e:
        raise ParameterFileError(p, "[[point]]", str(e)) from None


nan = float("nan")

"""Speed profiles: the longitudinal speed a run imposes on a plant with nonlinear derivatives.

A linear plant is linear at one speed; a plant with ``derivatives`` (the nonlinear
single-track) takes the speed as an input at every instant, with the longitudinal
acceleration for the load transfer. A profile is either a constant acceleration from the
scenario's speed, V(t) = max(V₀ + a t, 0) (braking ends at standstill), or a table of
speeds against time, linear between its rows and held after the last, whose first speed
is the scenario's.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import ranges
from ..errors import HeadingctlError, ParameterError
from ..fileio import FileAccessError, read_text
from ..ranges import Range

__all__ = ["ACCELERATION", "SpeedProfile", "SpeedProfileFileError"]

#: A longitudinal acceleration: no tire on a road brakes or drives harder than about 2 g
#: (the friction range's top, :data:`headingctl.ranges.FRICTION`).
ACCELERATION = Range("m/s^2", ge=-20.0, le=20.0, label="a longitudinal acceleration")
#: A speed of a profile: standstill to the simulation's top speed.
PROFILE_SPEED = Range("m/s", ge=0.0, le=ranges.SPEED.le, label="a speed of the profile")


class SpeedProfileFileError(HeadingctlError):
    """An unreadable or malformed speed CSV."""


def _frozen(a: object) -> np.ndarray:
    arr = np.array(a, dtype=float, ndmin=1)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, slots=True, kw_only=True)
class SpeedProfile:
    """Longitudinal speed V(t) [m/s] and acceleration a_x(t) [m/s²] of a run.

    Attributes
    ----------
    kind : {"acceleration", "table"}
    acceleration : float or None [m/s^2]
        The constant acceleration (``kind == "acceleration"``).
    times, speeds : ndarray [s], [m/s]
        The table (``kind == "table"``); empty otherwise.
    source : str
        Where a table came from.
    field : str
        How the user gave it, for errors (``"acceleration"``, ``"speed_csv"``).
    """

    kind: str
    acceleration: float | None = None
    times: np.ndarray = None  # type: ignore[assignment]
    speeds: np.ndarray = None  # type: ignore[assignment]
    source: str = ""
    field: str = "speed_profile"

    def __post_init__(self) -> None:
        object.__setattr__(self, "times", _frozen([] if self.times is None else self.times))
        object.__setattr__(self, "speeds", _frozen([] if self.speeds is None else self.speeds))
        if self.kind == "acceleration":
            ACCELERATION.check(self.field, self.acceleration)
        elif self.kind == "table":
            t, v = self.times, self.speeds
            if t.size < 2 or t.shape != v.shape:
                raise ParameterError(
                    self.field,
                    f"{t.size} times, {v.size} speeds",
                    "as many times as speeds, at least two",
                )
            if t[0] != 0.0 or np.any(np.diff(t) <= 0) or not np.all(np.isfinite(t)):
                raise ParameterError(
                    f"{self.field} times",
                    t[:5].tolist(),
                    "finite, strictly increasing, starting at 0 s",
                )
            PROFILE_SPEED.check_array(f"{self.field} speed", v)
        else:
            raise ParameterError(f"{self.field} kind", self.kind, '"acceleration" or "table"')

    @classmethod
    def constant_acceleration(
        cls, acceleration: float, *, field: str = "acceleration"
    ) -> SpeedProfile:
        """V(t) = max(V₀ + a t, 0), a in [−20, 20] m/s²."""
        return cls(kind="acceleration", acceleration=acceleration, field=field)

    @classmethod
    def table(
        cls, times: object, speeds: object, *, source: str = "", field: str = "speed_profile"
    ) -> SpeedProfile:
        """Speeds [m/s] at times [s] (from 0, increasing), linear between, held after."""
        return cls(kind="table", times=times, speeds=speeds, source=source, field=field)

    @classmethod
    def from_csv(cls, path: str | Path, *, field: str = "speed_csv") -> SpeedProfile:
        """Read a table with the header ``time_s,speed_m_per_s`` (SI, one row per knot).

        A UTF-8 byte-order mark is dropped; a path that is not a regular file is refused
        before it is opened (:func:`headingctl.fileio.read_text`).
        """
        p = Path(path)
        try:
            text = read_text(p, what="a CSV file", bom=True)
        except FileAccessError as e:
            raise SpeedProfileFileError(str(e)) from None
        rows = [r for r in csv.reader(text.splitlines()) if r and any(c.strip() for c in r)]
        if not rows:
            raise SpeedProfileFileError(
                f"{p}: empty; expected a header 'time_s,speed_m_per_s' and rows"
            )
        header = [c.strip() for c in rows[0]]
        if header != ["time_s", "speed_m_per_s"]:
            raise SpeedProfileFileError(
                f"{p}: line 1: header {','.join(header)!r}: must be 'time_s,speed_m_per_s'"
            )
        times: list[float] = []
        speeds: list[float] = []
        for lineno, row in enumerate(rows[1:], start=2):
            if len(row) != 2:
                raise SpeedProfileFileError(f"{p}: line {lineno}: {len(row)} fields, expected 2")
            try:
                t, v = float(row[0]), float(row[1])
            except ValueError:
                raise SpeedProfileFileError(
                    f"{p}: line {lineno}: {','.join(row)!r} is not two numbers"
                ) from None
            if not (math.isfinite(t) and math.isfinite(v)):
                raise SpeedProfileFileError(f"{p}: line {lineno}: values must be finite")
            if times and t <= times[-1]:
                raise SpeedProfileFileError(
                    f"{p}: line {lineno}: time {t:g} s does not increase (previous {times[-1]:g})"
                )
            if not PROFILE_SPEED.contains(v):
                raise SpeedProfileFileError(
                    f"{p}: line {lineno}: speed {v:g} m/s: must be in [0, {PROFILE_SPEED.le:g}] m/s"
                )
            times.append(t)
            speeds.append(v)
        if len(times) < 2:
            raise SpeedProfileFileError(f"{p}: needs at least two rows of data")
        if times[0] != 0.0:
            raise SpeedProfileFileError(
                f"{p}: line 2: the first time must be 0 s, got {times[0]:g}"
            )
        return cls.table(times, speeds, source=str(p), field=field)

    def describe(self) -> str:
        if self.kind == "acceleration":
            return f"constant acceleration {self.acceleration:g} m/s^2"
        return f"speed table of {self.times.size} rows" + (
            f" ({self.source})" if self.source else ""
        )

    def check_run(self, speed: float, duration: float) -> None:
        """Refuse a profile that does not fit the run: a table whose first speed is not the
        scenario's, a speed above the top of :data:`~headingctl.ranges.SPEED`."""
        if self.kind == "table":
            if not math.isclose(float(self.speeds[0]), speed, rel_tol=1e-9, abs_tol=1e-12):
                raise ParameterError(
                    f"{self.field} speed at 0 s",
                    float(self.speeds[0]),
                    f"the run's speed {speed:g} m/s (the table starts where the run does)",
                )
        else:
            top = speed + float(self.acceleration) * duration
            if top > ranges.SPEED.le:
                raise ParameterError(
                    self.field,
                    self.acceleration,
                    f"at most {(ranges.SPEED.le - speed) / duration:.4g} m/s^2 here: from "
                    f"{speed:g} m/s over {duration:g} s it reaches {top:.4g} m/s, above the "
                    f"top speed {ranges.SPEED.le:g} m/s",
                )

    def at(self, t: object, speed: float) -> tuple[np.ndarray, np.ndarray]:
        """(V [m/s], a_x [m/s²]) at the times ``t`` [s], the run starting at ``speed``.

        a_x is the slope of V on the right of t (0 at standstill and after the table).
        """
        t = np.asarray(t, dtype=float)
        if self.kind == "acceleration":
            a = float(self.acceleration)
            v = speed + a * t
            moving = v > 0.0
            return np.where(moving, v, 0.0), np.where(moving, a, 0.0)
        tt, vv = self.times, self.speeds
        v = np.interp(t, tt, vv)
        slopes = np.append(np.diff(vv) / np.diff(tt), 0.0)
        k = np.clip(np.searchsorted(tt, t, side="right") - 1, 0, tt.size - 1)
        return v, slopes[k]

"""Heading references: step, ramp, or a time series read from CSV."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import ranges
from ..errors import HeadingctlError, ParameterError
from ..fileio import FileAccessError, read_text
from ..units import DEG

__all__ = ["Reference", "ReferenceFileError"]


class ReferenceFileError(HeadingctlError):
    """An unreadable or malformed reference CSV."""


def _frozen(a: object) -> np.ndarray:
    arr = np.array(a, dtype=float, ndmin=1)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, slots=True, kw_only=True)
class Reference:
    """A heading reference θ_ref(t), piecewise linear through its knots and held after the last.

    Attributes
    ----------
    kind : {"step", "ramp", "series"}
    times : ndarray [s]
        Knot times, strictly increasing, starting at 0.
    values : ndarray [rad]
        Heading at the knots.
    source : str
        Where a series came from.

    Examples
    --------
    >>> r = Reference.step(math.radians(20))
    >>> round(math.degrees(r.final_value), 6)
    20.0
    """

    kind: str
    times: np.ndarray
    values: np.ndarray
    source: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "times", _frozen(self.times))
        object.__setattr__(self, "values", _frozen(self.values))
        t, v = self.times, self.values
        if t.shape != v.shape or t.size == 0:
            raise ParameterError(
                "reference",
                f"{t.size} times, {v.size} values",
                "as many times as values, at least one",
            )
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(v))):
            raise ParameterError("reference", "non-finite entries", "finite times and values")
        if t[0] != 0.0 or np.any(np.diff(t) <= 0):
            raise ParameterError(
                "reference.times", t[:5].tolist(), "strictly increasing, starting at 0 s"
            )
        if not np.any(v != 0.0):
            raise ParameterError("reference target", 0.0, "non-zero (a step of 0 rad is no step)")

    @classmethod
    def step(cls, target: float) -> Reference:
        """A step to ``target`` [rad] at t = 0."""
        ranges.TARGET.check("target", target)
        return cls(kind="step", times=[0.0], values=[float(target)])

    @classmethod
    def ramp(cls, target: float, rise_time: float) -> Reference:
        """A ramp from 0 to ``target`` [rad] over ``rise_time`` [s], then held."""
        ranges.DURATION.check("ramp rise time", rise_time)
        ranges.TARGET.check("target", target)
        return cls(kind="ramp", times=[0.0, float(rise_time)], values=[0.0, float(target)])

    @classmethod
    def from_csv(cls, path: str | Path) -> Reference:
        """Read a series with columns ``time_s`` and ``heading_deg`` (degrees at the file edge).

        A header row is required; times must start at 0 and increase strictly. A
        UTF-8 byte-order mark (as spreadsheet programs write) is dropped; a path that
        is not a regular file (a FIFO, a device) is refused before it is opened.
        """
        p = Path(path)
        try:
            text = read_text(p, what="a CSV file", bom=True)
        except FileAccessError as e:
            raise ReferenceFileError(str(e)) from None
        rows = list(csv.reader(text.splitlines()))
        rows = [r for r in rows if r and any(c.strip() for c in r)]
        if not rows:
            raise ReferenceFileError(f"{p}: empty; expected a header 'time_s,heading_deg' and rows")
        header = [c.strip() for c in rows[0]]
        if header != ["time_s", "heading_deg"]:
            raise ReferenceFileError(
                f"{p}: line 1: header {','.join(header)!r}: must be 'time_s,heading_deg'"
            )
        times, values = [], []
        for lineno, row in enumerate(rows[1:], start=2):
            if len(row) != 2:
                raise ReferenceFileError(f"{p}: line {lineno}: {len(row)} fields, expected 2")
            try:
                t, v = float(row[0]), float(row[1])
            except ValueError:
                raise ReferenceFileError(
                    f"{p}: line {lineno}: {','.join(row)!r} is not two numbers"
                ) from None
            if not (math.isfinite(t) and math.isfinite(v)):
                raise ReferenceFileError(f"{p}: line {lineno}: values must be finite")
            if times and t <= times[-1]:
                raise ReferenceFileError(
                    f"{p}: line {lineno}: time {t:g} s does not increase (previous {times[-1]:g})"
                )
            times.append(t)
            values.append(v * DEG)
        if len(times) < 2:
            raise ReferenceFileError(f"{p}: needs at least two rows of data")
        if times[0] != 0.0:
            raise ReferenceFileError(f"{p}: line 2: the first time must be 0 s, got {times[0]:g}")
        if not any(values):
            raise ReferenceFileError(f"{p}: every heading is 0: nothing to track")
        return cls(kind="series", times=times, values=values, source=str(p))

    @property
    def final_value(self) -> float:
        """θ_ref after the last knot, rad."""
        return float(self.values[-1])

    @property
    def initial_value(self) -> float:
        """θ_ref(0+), rad."""
        return float(self.values[0])

    def sample(self, t: np.ndarray) -> np.ndarray:
        """θ_ref at the times ``t`` [s] (linear between knots, held after the last)."""
        return np.interp(t, self.times, self.values)

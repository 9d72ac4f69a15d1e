"""Logged drives: the CSV reader, the column mapping, and what is done with each defect.

A log is a CSV file with a header row of named columns, in SI units with the unit in the
name, as ``headingctl simulate --csv`` writes them:

=================================  ==========  ==============================================
column                             signal      unit
=================================  ==========  ==============================================
``time_s``                         time        s (required)
``speed_m_per_s``                  speed       m/s (required, or a constant ``speed``)
``steering_angle_rad``             steering    rad, front-wheel angle (or ``motor_angle_rad``)
``motor_angle_rad``                motor angle rad, at the motor shaft (δ = θ_m / N)
``yaw_rate_rad_per_s``             yaw rate    rad/s (gyro)
``lateral_acceleration_m_per_s2``  a_y         m/s² (optional)
``heading_rad``                    heading     rad (optional, read but not fitted)
``motor_voltage_V``                voltage     V (for the actuator fit)
``motor_current_A``                current     A (optional, read but not fitted)
=================================  ==========  ==============================================

Other columns are ignored. A log whose columns are named otherwise is read with a
mapping, ``signal=column`` or ``signal=column:unit`` (``--columns
yaw_rate=gyro_z:deg/s,steering_angle=delta``); the units each signal accepts are in
:data:`SIGNALS` (``deg``, ``deg/s``, ``km/h``, ``g``, ``ms`` …) and are converted to SI
here, once.

What each defect becomes (every message names the file, the column as written and the
line of the file):

- a missing column, a cell that is no number, a row with a wrong number of fields, a
  time that does not increase, a column with no number at all, or a log with fewer than
  :data:`MIN_SAMPLES` usable rows: refused (:class:`LogError`);
- an empty cell, ``nan`` or an infinite value: the sample is not used (a warning gives
  the count and the first line); a sample without a time is dropped;
- a gap (a step longer than :data:`GAP_FACTOR` times the median step): the log is split
  into segments there; each segment starts from its own (estimated) initial state;
- irregular sampling (steps differing from the median by more than
  :data:`JITTER` of it): each segment is resampled onto a uniform grid at the median step
  by linear interpolation (a warning says so; the interpolated noise is slightly
  correlated, so the intervals of a fit on it are slightly optimistic);
- a clipped sensor (the gyro or the accelerometer at its full scale): at least
  :data:`CLIP_RUN` samples at exactly the column's largest (or smallest) value (a single
  run entered smoothly is a steady value, not a clip): those samples are not used, with a
  warning.
  The inputs are not checked: a steering angle held at its largest value (a step steer)
  or a drive at its voltage limit is at its extreme on purpose;
- a gyro bias: not handled here; every fit estimates it as a parameter of its own for
  each log (see :mod:`headingctl.fit.estimate`), so no still segment is needed.

The result is an immutable :class:`LogRecord` holding the SHA-256 of the file's bytes.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from ..errors import HeadingctlError
from ..fileio import FileAccessError, read_text
from ..units import DEG, GRAVITY

__all__ = [
    "CLIP_RUN",
    "GAP_FACTOR",
    "JITTER",
    "MIN_SAMPLES",
    "SIGNALS",
    "LogError",
    "LogRecord",
    "LogSegment",
    "SignalSpec",
    "log_from_arrays",
    "parse_columns",
    "read_log",
]

#: A step longer than this many median steps is a gap: the log is split there.
GAP_FACTOR = 1.5
#: Steps differing from the median step by more than this share of it: resampled.
JITTER = 0.01
#: Samples at exactly the column's extreme value that count as a clipped sensor.
CLIP_RUN = 3
#: Fewest usable rows a log must have.
MIN_SAMPLES = 10


class LogError(HeadingctlError):
    """A log that cannot be read or used: one line naming the file, the column and the line."""


@dataclass(frozen=True, slots=True)
class SignalSpec:
    """One signal a log may hold.

    Attributes
    ----------
    name : str
        The signal's name in a ``--columns`` mapping (``"yaw_rate"``).
    column : str
        Its column name in a log written by ``simulate --csv`` (``"yaw_rate_rad_per_s"``).
    unit : str
        The SI unit the values are held in.
    units : mapping of str to float
        The units a mapping may name, and the SI value of one of each.
    description : str
    """

    name: str
    column: str
    unit: str
    units: Mapping[str, float]
    description: str


def _units(**extra: float) -> Mapping[str, float]:
    return MappingProxyType(extra)


#: The signals a log may hold, by name.
SIGNALS: Mapping[str, SignalSpec] = MappingProxyType(
    {
        s.name: s
        for s in (
            SignalSpec("time", "time_s", "s", _units(s=1.0, ms=1e-3, us=1e-6), "time"),
            SignalSpec(
                "speed",
                "speed_m_per_s",
                "m/s",
                _units(**{"m/s": 1.0, "km/h": 1 / 3.6}),
                "longitudinal speed",
            ),
            SignalSpec(
                "steering_angle",
                "steering_angle_rad",
                "rad",
                _units(rad=1.0, deg=DEG),
                "front-wheel steering angle",
            ),
            SignalSpec(
                "motor_angle",
                "motor_angle_rad",
                "rad",
                _units(rad=1.0, deg=DEG, rev=2 * math.pi),
                "steering motor angle",
            ),
            SignalSpec(
                "yaw_rate",
                "yaw_rate_rad_per_s",
                "rad/s",
                _units(**{"rad/s": 1.0, "deg/s": DEG}),
                "yaw rate (gyro)",
            ),
            SignalSpec(
                "lateral_acceleration",
                "lateral_acceleration_m_per_s2",
                "m/s^2",
                _units(**{"m/s^2": 1.0, "g": GRAVITY}),
                "lateral acceleration",
            ),
            SignalSpec("heading", "heading_rad", "rad", _units(rad=1.0, deg=DEG), "heading"),
            SignalSpec(
                "motor_voltage",
                "motor_voltage_V",
                "V",
                _units(V=1.0, mV=1e-3),
                "steering motor voltage",
            ),
            SignalSpec(
                "motor_current",
                "motor_current_A",
                "A",
                _units(A=1.0, mA=1e-3),
                "steering motor current",
            ),
        )
    }
)

#: Signals checked for clipping: the inertial sensors. The inputs are not: a steering angle
#: held at its largest value (a step steer) or a drive at its voltage limit sits at the
#: extreme on purpose, and the speed only schedules the model.
_CLIP_CHECKED = ("yaw_rate", "lateral_acceleration")


def parse_columns(
    text: str | None, *, option: str = "--columns"
) -> dict[str, tuple[str, float, str]]:
    """A column mapping ``signal=column[:unit],...`` as {signal: (column, SI factor, unit)}.

    Raises
    ------
    LogError
        An unknown signal or unit, a signal mapped twice, two signals on one column, or a
        malformed entry.
    """
    out: dict[str, tuple[str, float, str]] = {}
    if text is None or not text.strip():
        return out
    used: dict[str, str] = {}
    for entry in text.split(","):
        entry = entry.strip()
        if not entry:
            continue
        name, eq, rest = entry.partition("=")
        name, rest = name.strip(), rest.strip()
        if not eq or not name or not rest:
            raise LogError(
                f"{option} {entry!r}: give signal=column or signal=column:unit, "
                "e.g. yaw_rate=gyro_z:deg/s"
            )
        spec = SIGNALS.get(name)
        if spec is None:
            raise LogError(
                f"{option} {entry!r}: unknown signal {name!r} (signals: {', '.join(SIGNALS)})"
            )
        column, colon, unit = rest.rpartition(":") if ":" in rest else (rest, "", spec.unit)
        column, unit = column.strip(), unit.strip()
        if not column:
            raise LogError(f"{option} {entry!r}: no column name before ':'")
        if colon and unit not in spec.units:
            raise LogError(
                f"{option} {entry!r}: unit {unit!r} of {name}: must be one of "
                f"{', '.join(spec.units)}"
            )
        if name in out:
            raise LogError(f"{option}: signal {name!r} is mapped twice")
        if column in used:
            raise LogError(
                f"{option}: column {column!r} is mapped to both {used[column]!r} and {name!r}"
            )
        used[column] = name
        out[name] = (column, spec.units[unit], unit)
    return out


@dataclass(frozen=True, slots=True)
class LogSegment:
    """A stretch of a log on a uniform time grid, without gaps.

    Attributes
    ----------
    time : ndarray [s]
    step : float [s]
    signals : mapping of str to ndarray
        Each signal the log holds, SI, NaN where a sample is not to be used.
    lines : ndarray of int
        The file's line of each sample (the nearest, where resampled).
    """

    time: np.ndarray
    step: float
    signals: Mapping[str, np.ndarray]
    lines: np.ndarray

    def __len__(self) -> int:
        return int(self.time.size)


@dataclass(frozen=True, slots=True)
class LogRecord:
    """One logged drive, read and checked (immutable).

    Attributes
    ----------
    path : str
        As given.
    sha256 : str
        Of the file's bytes.
    rows : int
        Data rows in the file.
    columns : mapping of str to str
        Signal → column name as written in the file.
    units : mapping of str to str
        Signal → the unit the column was given in (converted to SI on reading).
    step : float [s]
        Median sampling step.
    resampled : bool
        Whether the sampling was irregular and the segments were resampled.
    segments : tuple of LogSegment
    warnings : tuple of str
        One line per defect handled (NaN samples, gaps, resampling, clipping).
    constant_speed : float or None [m/s]
        The speed given for a log without a speed column.
    """

    path: str
    sha256: str
    rows: int
    columns: Mapping[str, str]
    units: Mapping[str, str]
    step: float
    resampled: bool
    segments: tuple[LogSegment, ...]
    warnings: tuple[str, ...] = field(default=())
    constant_speed: float | None = None

    def has(self, signal: str) -> bool:
        """Whether the log holds ``signal`` with at least one usable sample."""
        return any(
            signal in s.signals and np.isfinite(s.signals[signal]).any() for s in self.segments
        )

    def column(self, signal: str) -> str:
        """The column name of ``signal`` as written in the file (for messages)."""
        return self.columns.get(signal, SIGNALS[signal].column)

    @property
    def samples(self) -> int:
        """Samples over all segments."""
        return sum(len(s) for s in self.segments)

    @property
    def duration(self) -> float:
        """Time covered by the segments, s."""
        return float(sum(s.time[-1] - s.time[0] for s in self.segments))

    def __repr__(self) -> str:
        return (
            f"LogRecord({self.path}: {self.samples} samples in {len(self.segments)} "
            f"segment(s) at {self.step * 1e3:.4g} ms, signals {', '.join(self.columns)}, "
            f"sha256 {self.sha256[:12]}…)"
        )


def _frozen(a: np.ndarray) -> np.ndarray:
    b = np.array(a, dtype=float)
    b.setflags(write=False)
    return b


def _cell(text: str) -> float | None:
    """A cell as a float: NaN for an empty cell, ``None`` for text that is no number."""
    s = text.strip()
    if not s:
        return math.nan
    try:
        x = float(s)
    except ValueError:
        return None
    return x


def read_log(
    path: str | Path,
    *,
    columns: Mapping[str, tuple[str, float, str]] | None = None,
    speed: float | None = None,
    require: tuple[str, ...] = ("time",),
) -> LogRecord:
    """Read a logged drive.

    Parameters
    ----------
    path : path
        A CSV file (UTF-8, a byte-order mark accepted) with a header row.
    columns : mapping, optional
        :func:`parse_columns` of a ``--columns`` option: signal → (column, SI factor, unit).
        Signals not named keep their default column names (:data:`SIGNALS`).
    speed : float [m/s], optional
        A constant speed, for a log without a speed column (``simulate --csv`` writes
        none). Refused for a log that has one.
    require : tuple of str
        Signals that must be present.

    Returns
    -------
    LogRecord

    Raises
    ------
    LogError
        See the module notes; the message names the file, the column and the line.
    """
    p = Path(path)
    name = str(path)
    columns = dict(columns or {})
    try:
        # read without dropping a byte-order mark, so that the hash is the file's bytes
        text = read_text(p, what="a CSV log file")
    except FileAccessError as e:
        raise LogError(str(e)) from None
    sha = hashlib.sha256(text.encode("utf-8")).hexdigest()
    text = text.removeprefix("\ufeff")
    rows = [r for r in csv.reader(text.splitlines())]
    first = next((i for i, r in enumerate(rows) if any(c.strip() for c in r)), None)
    if first is None:
        raise LogError(
            f"{name}: empty; expected a header row ({SIGNALS['time'].column}, ...) and data rows"
        )
    header = [c.strip() for c in rows[first]]
    header_line = first + 1
    seen: dict[str, int] = {}
    for k, h in enumerate(header):
        if h in seen and h:
            raise LogError(
                f"{name}: line {header_line}: column {h!r} appears twice "
                f"(fields {seen[h] + 1} and {k + 1})"
            )
        seen[h] = k
    # which column holds each signal
    found: dict[str, tuple[int, float, str, str]] = {}  # signal -> (index, factor, unit, column)
    for sig, spec in SIGNALS.items():
        if sig in columns:
            col, factor, unit = columns[sig]
            if col not in seen:
                raise LogError(
                    f"{name}: line {header_line}: no column {col!r} (mapped to {sig} "
                    f"by --columns); the header has {', '.join(header)}"
                )
            found[sig] = (seen[col], factor, unit, col)
        elif spec.column in seen:
            found[sig] = (seen[spec.column], 1.0, spec.unit, spec.column)
    if speed is not None and "speed" in found:
        raise LogError(
            f"{name}: has a speed column {found['speed'][3]!r}; --speed is for logs "
            "without one (drop --speed)"
        )
    for sig in require:
        if sig == "speed" and speed is not None:
            continue
        if sig not in found:
            spec = SIGNALS[sig]
            alt = " (or a speed with --speed)" if sig == "speed" else ""
            raise LogError(
                f"{name}: line {header_line}: missing column {spec.column!r} "
                f"({spec.description}, {spec.unit}){alt}; the header has "
                f"{', '.join(header)}; map another column with --columns "
                f"{sig}=NAME"
            )
    if "time" not in found:
        raise LogError(
            f"{name}: line {header_line}: missing column 'time_s' (time, s); the "
            f"header has {', '.join(header)}; map another column with --columns "
            "time=NAME"
        )
    order = list(found)
    idx = [found[s][0] for s in order]
    data = np.full((len(rows) - first - 1, len(order)), np.nan)
    lines = np.zeros(len(rows) - first - 1, dtype=int)
    n = 0
    nonfinite: dict[str, list[int]] = {s: [] for s in order}
    for lineno, row in enumerate(rows[first + 1 :], start=first + 2):
        if not any(c.strip() for c in row):
            continue  # a blank line
        if len(row) != len(header):
            raise LogError(
                f"{name}: line {lineno}: {len(row)} fields, the header has {len(header)}"
            )
        for j, (sig, k) in enumerate(zip(order, idx, strict=True)):
            x = _cell(row[k])
            if x is None:
                raise LogError(
                    f"{name}: line {lineno}: column {found[sig][3]!r}: "
                    f"{row[k].strip()!r} is not a number"
                )
            if not math.isfinite(x):
                nonfinite[sig].append(lineno)
                x = math.nan
            data[n, j] = x * found[sig][1]
        lines[n] = lineno
        n += 1
    data, lines = data[:n], lines[:n]
    warnings: list[str] = []
    for sig, bad in nonfinite.items():
        if bad and sig != "time" and len(bad) < n:
            warnings.append(
                f"{name}: column {found[sig][3]!r}: {len(bad)} empty, NaN or "
                f"infinite value(s) (first at line {bad[0]}): those samples are not "
                "used"
            )
    return _assemble(
        name,
        sha,
        {s: data[:, j] for j, s in enumerate(order)},
        lines,
        {s: (found[s][3], found[s][2]) for s in order},
        speed,
        warnings,
    )


def log_from_arrays(
    signals: Mapping[str, Any], *, name: str = "<arrays>", speed: float | None = None
) -> LogRecord:
    """A log from arrays in memory (signal name → values, SI; ``time`` required).

    The same checks and treatment as :func:`read_log` (NaN samples, gaps, irregular
    sampling, clipping); "lines" in messages count from 2, as in a file with a header.
    The hash is that of the arrays' bytes (float64, in the order of :data:`SIGNALS`).
    """
    arrays = {}
    for sig, values in signals.items():
        if sig not in SIGNALS:
            raise LogError(f"{name}: unknown signal {sig!r} (signals: {', '.join(SIGNALS)})")
        arrays[sig] = np.array(values, dtype=float).ravel()
    if "time" not in arrays:
        raise LogError(f"{name}: no time signal")
    n = arrays["time"].size
    for sig, a in arrays.items():
        if a.size != n:
            raise LogError(f"{name}: signal {sig!r} has {a.size} values, time has {n}")
    digest = hashlib.sha256()
    for sig in SIGNALS:
        if sig in arrays:
            digest.update(sig.encode())
            digest.update(arrays[sig].tobytes())
    warnings = []
    for sig, a in arrays.items():
        bad = np.flatnonzero(~np.isfinite(a))
        if sig != "time" and 0 < bad.size < n:
            warnings.append(
                f"{name}: signal {sig!r}: {bad.size} NaN or infinite value(s) "
                f"(first at line {bad[0] + 2}): those samples are not used"
            )
        arrays[sig] = np.where(np.isfinite(a), a, np.nan)
    return _assemble(
        name,
        digest.hexdigest(),
        arrays,
        np.arange(n) + 2,
        {s: (s, SIGNALS[s].unit) for s in arrays},
        speed,
        warnings,
    )


def _assemble(
    name: str,
    sha: str,
    arrays: dict[str, np.ndarray],
    lines: np.ndarray,
    found: Mapping[str, tuple[str, str]],
    speed: float | None,
    warnings: list[str],
) -> LogRecord:
    """The checks and the treatment of defects common to files and arrays (module notes)."""
    order = list(arrays)
    data = np.column_stack([arrays[s] for s in order])
    n = data.shape[0]
    if speed is not None and "speed" in arrays:
        raise LogError(
            f"{name}: has a speed column {found['speed'][0]!r}; --speed is for logs "
            "without one (drop --speed)"
        )
    for j, sig in enumerate(order):
        if n and not np.isfinite(data[:, j]).any():
            raise LogError(
                f"{name}: column {found[sig][0]!r}: no number in any of the {n} rows "
                "(all empty or NaN)"
            )
    jt = order.index("time")
    tcol = found["time"][0]
    keep = np.isfinite(data[:, jt])
    if not keep.all():
        bad = lines[~keep]
        warnings.append(
            f"{name}: column {tcol!r}: {bad.size} row(s) without a time "
            f"(first at line {bad[0]}) were dropped"
        )
        data, lines = data[keep], lines[keep]
    if data.shape[0] < MIN_SAMPLES:
        raise LogError(
            f"{name}: {data.shape[0]} data row(s) with a time; at least {MIN_SAMPLES} are needed"
        )
    t = data[:, jt]
    dt = np.diff(t)
    bad = np.flatnonzero(~(dt > 0))
    if bad.size:
        k = int(bad[0]) + 1
        raise LogError(
            f"{name}: line {lines[k]}: column {tcol!r}: time {t[k]:.9g} s "
            f"does not increase (previous {t[k - 1]:.9g} s at line {lines[k - 1]}); "
            "the rows must be in time order"
        )
    h = float(np.median(dt))
    # clipped sensors, on the rows as read
    for sig in _CLIP_CHECKED:
        if sig not in found:
            continue
        j = order.index(sig)
        msg = _clip(data[:, j], lines, f"{name}: column {found[sig][0]!r}")
        if msg is not None:
            mask, text_ = msg
            data[mask, j] = np.nan
            warnings.append(text_)
    # gaps: segments
    gaps = np.flatnonzero(dt > GAP_FACTOR * h)
    if gaps.size:
        warnings.append(
            f"{name}: column {tcol!r}: {gaps.size} gap(s) longer than "
            f"{GAP_FACTOR:g} sampling steps ({h * 1e3:.4g} ms; the first at line "
            f"{lines[gaps[0] + 1]}, {dt[gaps[0]]:.4g} s): the log is split into "
            f"{gaps.size + 1} segments there"
        )
    bounds = [0, *(gaps + 1).tolist(), t.size]
    within = np.ones(dt.size, dtype=bool)
    within[gaps] = False
    jitter = np.abs(dt[within] - h) > JITTER * h
    resample = bool(jitter.any())
    if resample:
        k = int(np.flatnonzero(within)[np.flatnonzero(jitter)[0]]) + 1
        warnings.append(
            f"{name}: column {tcol!r}: irregular sampling (steps "
            f"{dt[within].min() * 1e3:.4g} to {dt[within].max() * 1e3:.4g} ms, the "
            f"first off by more than {JITTER:.0%} at line {lines[k]}): resampled at "
            f"the median step {h * 1e3:.4g} ms by linear interpolation"
        )
    segments = []
    for a, b in itertools.pairwise(bounds):
        if b - a < 2:
            continue
        ts, ls = t[a:b], lines[a:b]
        block = data[a:b]
        if resample:
            grid = ts[0] + h * np.arange(math.floor((ts[-1] - ts[0]) / h + 1e-9) + 1)
            i = np.clip(np.searchsorted(ts, grid, side="right") - 1, 0, ts.size - 2)
            frac = ((grid - ts[i]) / (ts[i + 1] - ts[i]))[:, None]
            # NaN-aware: a NaN neighbour makes the value NaN (not used), except on an exact hit
            lo, hi = block[i], block[i + 1]
            vals = np.where(frac == 0.0, lo, lo + (hi - lo) * frac)
            vals = np.where((frac == 1.0), hi, vals)
            nearest = np.where(frac[:, 0] < 0.5, ls[i], ls[i + 1])
            ts, block, ls = grid, vals, nearest
        sigs = {s: _frozen(block[:, j]) for j, s in enumerate(order) if s != "time"}
        if speed is not None:
            sigs["speed"] = _frozen(np.full(ts.size, float(speed)))
        lines_seg = np.array(ls, dtype=int)
        lines_seg.setflags(write=False)
        segments.append(
            LogSegment(time=_frozen(ts), step=h, signals=MappingProxyType(sigs), lines=lines_seg)
        )
    cols = {s: found[s][0] for s in order}
    units = {s: found[s][1] for s in order}
    if speed is not None:
        cols["speed"] = f"--speed {speed:g}"
        units["speed"] = "m/s"
    return LogRecord(
        path=name,
        sha256=sha,
        rows=n,
        columns=MappingProxyType(cols),
        units=MappingProxyType(units),
        step=h,
        resampled=resample,
        segments=tuple(segments),
        warnings=tuple(warnings),
        constant_speed=None if speed is None else float(speed),
    )


def _clip(x: np.ndarray, lines: np.ndarray, where: str) -> tuple[np.ndarray, str] | None:
    """Samples of a clipped sensor (at exactly the column's extreme value), and a warning.

    A continuous, noisy signal reaches its largest value once; a sensor at its full scale
    returns that value again and again. So the samples at exactly the column's maximum (or
    minimum) count as clipped when there are at least :data:`CLIP_RUN` of them, the value
    is not 0 and not the column's only one — unless they form a single run entered with a
    step below the column's median absolute step (a signal settling smoothly onto a steady
    value that happens to be its extreme, as a noise-free simulation does).
    """
    ok = np.isfinite(x)
    if ok.sum() < CLIP_RUN + 1:
        return None
    hi, lo = float(np.max(x[ok])), float(np.min(x[ok]))
    if hi == lo:
        return None
    steps = np.abs(np.diff(x))
    typical = float(np.median(steps[np.isfinite(steps)])) if np.isfinite(steps).any() else 0.0
    mask = np.zeros(x.size, dtype=bool)
    found: list[tuple[int, int, float]] = []  # (first sample, count, value)
    for v in (hi, lo):
        at = x == v
        count = int(at.sum())
        if v == 0.0 or count < CLIP_RUN:
            continue
        edges = np.flatnonzero(np.diff(np.concatenate([[0], at.astype(np.int8), [0]])))
        if edges.size == 2:  # one run: clipped unless entered smoothly
            a = int(edges[0])
            entering = abs(x[a] - x[a - 1]) if a > 0 and np.isfinite(x[a - 1]) else math.inf
            if entering < typical or entering == 0.0:
                continue
        mask |= at
        found.append((int(edges[0]), count, v))
    if not found:
        return None
    first = min(found)
    values = " and ".join(f"{v:.6g}" for _, _, v in sorted(found, key=lambda f: f[2]))
    return mask, (
        f"{where}: {int(mask.sum())} sample(s) at exactly {values} (its extreme; the "
        f"first at line {lines[first[0]]}) look clipped (a sensor at its full scale): "
        "not used"
    )


def describe_signals() -> list[tuple[str, str, str, str]]:
    """(signal, default column, SI unit, accepted units) for help texts and the README."""
    return [(s.name, s.column, s.unit, ", ".join(s.units)) for s in SIGNALS.values()]


def _as_dict(log: LogRecord) -> dict[str, Any]:
    return {
        "name": log.path,
        "sha256": log.sha256,
        "rows": log.rows,
        "samples": log.samples,
        "segments": len(log.segments),
        "step": log.step,
        "resampled": log.resampled,
        "columns": dict(log.columns),
        "units": dict(log.units),
        "warnings": list(log.warnings),
    }

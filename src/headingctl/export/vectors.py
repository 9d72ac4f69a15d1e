"""Test vectors of an exported controller: inputs, and what the Python reference outputs.

:func:`measurement_sequence` draws seeded random measurement sequences that exercise
every regime of the cascade: most samples near the inner loop's linear range (the
motor angle within a few volts' worth of the commanded one), the rest anywhere, where
the limits act. :func:`edge_cases` adds NaN and ±inf in each input and, for a
schedule, speeds at and beyond its ends and at its knots. :func:`vector_rows` gives
each row the reference's output and its tolerance for the exported precision
(:func:`headingctl.export.bound.reference_bound`).
"""

from __future__ import annotations

import csv
import io
import math

import numpy as np

from ..control.streaming import (
    INPUTS,
    Command,
    ControllerStatus,
    Measurements,
    StreamingController,
)
from .bound import reference_bound

__all__ = [
    "COLUMNS",
    "edge_cases",
    "measurement_sequence",
    "read_vectors",
    "vector_rows",
    "vectors_csv",
]

#: The columns of the vector file, inputs first.
COLUMNS = (
    "heading_rad",
    "yaw_rate_rad_per_s",
    "motor_angle_rad",
    "speed_m_per_s",
    "reference_rad",
    "motor_voltage_v",
    "steering_command_rad",
    "status",
    "motor_voltage_tolerance_v",
    "steering_command_tolerance_rad",
)


def _speed_range(ctrl: StreamingController) -> tuple[float, float]:
    t = ctrl.law.table
    return (t.speeds[0], t.speeds[-1]) if t is not None else (0.5, 40.0)


def measurement_sequence(
    ctrl: StreamingController, size: int, *, seed: int = 0
) -> list[Measurements]:
    """``size`` random measurements (seeded) for ``ctrl``, a random walk in heading and speed.

    The heading wanders over several turns, the reference stays within ±1 rad of it
    (within ±0.1 rad for most samples, where K_p e stays inside the steering limit),
    the yaw rate is within ±1 rad/s, the speed walks over the schedule's range (0.5-40
    m/s for fixed gains). The motor angle is N δ_c plus up to 1.5 times the error that
    saturates the voltage in 60 % of the samples, anywhere within N δ_max in the others.
    """
    rng = np.random.default_rng(seed)
    lo, hi = _speed_range(ctrl)
    volt = next(c for c in ctrl.law.channels if c.name == "motor_voltage")
    steer = next(c for c in ctrl.law.channels if c.name == "steering_command")
    ka = max(abs(t.constant) for t in volt.terms if t.source == "motor_angle")
    n = ctrl.law.position_scale
    heading = np.cumsum(rng.normal(0.0, 0.3, size))
    speed = lo + (hi - lo) * (
        0.5 + 0.5 * np.sin(np.cumsum(rng.normal(0.0, 0.4, size)) + rng.uniform(0, 2 * np.pi))
    )
    near = rng.random(size) < 0.7
    error = np.where(near, rng.normal(0.0, 0.1, size), rng.uniform(-1.0, 1.0, size))
    yaw = rng.uniform(-1.0, 1.0, size)
    linear = rng.random(size) < 0.6
    out = []
    for k in range(size):
        base = Measurements(
            heading=heading[k],
            yaw_rate=yaw[k],
            motor_angle=0.0,
            speed=float(np.clip(speed[k], lo, hi)),
            reference=heading[k] + error[k],
        )
        dc = ctrl.update(base).steering_command  # the first channel reads no motor angle
        if linear[k]:
            theta_m = n * dc + rng.uniform(-1.5, 1.5) * volt.limit / ka
        else:
            theta_m = rng.uniform(-1.0, 1.0) * n * steer.limit
        out.append(
            Measurements(
                heading=base.heading,
                yaw_rate=base.yaw_rate,
                motor_angle=float(theta_m),
                speed=base.speed,
                reference=base.reference,
            )
        )
    return out


def edge_cases(ctrl: StreamingController) -> list[Measurements]:
    """At rest; NaN, +inf and −inf in each input; a schedule's ends, knots and beyond."""
    lo, hi = _speed_range(ctrl)
    rest = {"heading": 0.0, "yaw_rate": 0.0, "motor_angle": 0.0, "speed": lo, "reference": 0.0}
    out = [Measurements(**rest)]
    for name in INPUTS:
        for bad in (math.nan, math.inf, -math.inf):
            out.append(Measurements(**{**rest, name: bad}))
    t = ctrl.law.table
    if t is not None:
        step = {**rest, "reference": 0.1}
        for v in (lo - 0.5, lo - 1e-3, hi + 1e-3, hi + 0.5, 0.0, -lo):
            out.append(Measurements(**{**step, "speed": v}))
        for v in (*t.speeds[:: max(1, len(t.speeds) // 8)], hi):
            out.append(Measurements(**{**step, "speed": v}))
    return out


def vector_rows(
    ctrl: StreamingController, precision: str, *, size: int = 200, seed: int = 0
) -> list[tuple[Measurements, Command, dict[str, float]]]:
    """(measurements, the reference's command, tolerances) for the vector file."""
    rows = []
    for m in measurement_sequence(ctrl, size, seed=seed) + edge_cases(ctrl):
        cmd = ctrl.update(m)
        tol = (
            reference_bound(ctrl.law, m, precision)
            if cmd.ok
            else {"motor_voltage": 0.0, "steering_command": 0.0}
        )
        rows.append((m, cmd, tol))
    return rows


def vectors_csv(
    rows: list[tuple[Measurements, Command, dict[str, float]]], provenance: list[str]
) -> str:
    """The vector file's text: ``#`` lines of provenance, the header, one row per update.

    Numbers are written in Python's shortest round-trip form (``nan``, ``inf``,
    ``-inf`` as C's ``strtod`` reads them).
    """
    buf = io.StringIO()
    for line in provenance:
        buf.write(f"# {line}\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for m, c, tol in rows:
        w.writerow(
            [
                *(repr(getattr(m, n)) for n in INPUTS),
                repr(c.motor_voltage),
                repr(c.steering_command),
                int(c.status),
                repr(tol["motor_voltage"]),
                repr(tol["steering_command"]),
            ]
        )
    return buf.getvalue()


def read_vectors(text: str) -> list[tuple[Measurements, Command, dict[str, float]]]:
    """The rows of a vector file (the inverse of :func:`vectors_csv`)."""
    lines = [ln for ln in text.splitlines() if not ln.startswith("#")]
    reader = csv.reader(lines)
    head = next(reader)
    if tuple(head) != COLUMNS:
        raise ValueError(f"vector file header {head!r}: expected {COLUMNS!r}")
    rows = []
    for r in reader:
        x = [float(v) for v in r]
        m = Measurements(*x[:5])
        c = Command(motor_voltage=x[5], steering_command=x[6], status=ControllerStatus(int(x[7])))
        rows.append((m, c, {"motor_voltage": x[8], "steering_command": x[9]}))
    return rows

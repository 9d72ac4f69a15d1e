"""The heading controller as it runs on a vehicle: one update per sample, a record in, a record out.

:class:`StreamingController` (exported as ``headingctl.Controller``) is the digital
controller :func:`~headingctl.sim.simulate` simulates with ``Scenario(sample_rate=f)``,
taken out of the simulation: call :meth:`~StreamingController.update` every 1/f s with
what the sensors read and apply the motor voltage it returns until the next call
(zero-order hold). It is meant for ROS nodes, hardware-in-the-loop rigs and notebooks;
``headingctl export`` writes the same controller as C99 (:mod:`headingctl.export`).

One form, two renderings. The controller is built from the cascaded controller's
:class:`~headingctl.control.law.ControlLaw` into a :class:`StreamingLaw`: its
channels in cascade order, each a sum of terms ``coefficient × source`` (a measured
input or an earlier channel) limited to ±λ, and, for a gain schedule, the table the
scheduled gains are interpolated from. :meth:`StreamingLaw.evaluate` runs that form in
Python, operation by operation in the order the generated C runs it, so the two agree
to the last bit in double precision (the tests hold them to 1e-12).

An update, in the order both renderings take it:

1. **inputs** (:meth:`StreamingLaw.evaluate`'s first step): every input must be
   finite, else status ``NONFINITE_INPUT``;
2. **gains at the speed** (schedules only): a speed outside the schedule is refused,
   status ``SPEED_OUT_OF_RANGE``, as :meth:`GainSchedule.gains_at` refuses it; inside,
   ln K_p and K_r are interpolated as ``np.interp`` does (:func:`interpolate`);
3. **channels in cascade order**: δ_c = sat(K_p (θ_ref − θ) − K_r r, ±δ_max), then
   V = sat(K_a (N δ_c − θ_m), ±V_max), with the limits of the vehicle the
   controller was built for;
4. **output**: a result that is not finite (only finite inputs near the float range
   can make one) gives status ``NONFINITE_RESULT``.

Whenever the status is not ``OK`` the output is the safe one: 0 V and a steering
command of 0 rad. The heading is not wrapped (neither is it in the simulation): give
θ and θ_ref on one continuous branch.

Where a deployment differs from the ideal sampled controller, the difference enters
in one place each: measurement effects (encoder quantisation, sensor noise) act on
the :class:`Measurements` before :meth:`~StreamingController.update` (the sensor model
of :func:`headingctl.export.inloop.run_in_loop`), and a computation delay of N samples
acts on the :class:`Command` after it (that function's output stage; on the vehicle,
the C code's ``emit`` step could hold a ring buffer of N commands in the state struct).

Examples
--------
>>> import headingctl as hc
>>> setup = hc.paper_setup()
>>> ctrl = hc.Controller.from_gains(setup, kp=0.8, sample_rate=500.0)
>>> cmd = ctrl.update(hc.Measurements(heading=0.0, yaw_rate=0.0, motor_angle=0.0,
...                                   speed=4.0, reference=0.01))
>>> round(cmd.steering_command, 6), cmd.motor_voltage, cmd.status.name
(0.008, 20.0, 'OK')
"""

from __future__ import annotations

import bisect
import hashlib
import json
import math
import numbers
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from enum import IntEnum
from pathlib import Path
from typing import Any

import numpy as np

from .. import ranges
from ..errors import CriticalSpeedWarning, ParameterError
from ..models.actuators import ACTUATORS
from ..params import LoopParams, Setup
from .controllers.cascaded import CascadedP
from .inner import inner_gain_critical, warn_inner_loop
from .law import ControlContext

__all__ = [
    "INPUTS",
    "Command",
    "ControllerStatus",
    "GainTable",
    "Measurements",
    "ScheduledGain",
    "StreamingController",
    "StreamingLaw",
    "Term",
    "interpolate",
]

#: The inputs of every exported controller, in the order of the record and the C struct.
INPUTS = ("heading", "yaw_rate", "motor_angle", "speed", "reference")
#: Their units.
INPUT_UNITS = {
    "heading": "rad",
    "yaw_rate": "rad/s",
    "motor_angle": "rad",
    "speed": "m/s",
    "reference": "rad",
}
#: The channels an exported controller drives, in cascade order, with their units.
CHANNELS = {"steering_command": "rad", "motor_voltage": "V"}
#: The gains of the cascaded controller: name -> (symbol, unit).
GAINS = {"kp": ("K_p", "rad/rad"), "yaw_rate_gain": ("K_r", "s"), "inner_gain": ("K_a", "V/rad")}
#: How each gain of a schedule is interpolated in speed (as GainSchedule.gains_at).
SCHEDULE_RULES = {"kp": "log-linear", "yaw_rate_gain": "linear"}
#: A schedule's speed range is widened by this much at each end [m/s], as
#: :meth:`~headingctl.design.schedule.GainSchedule.gains_at` widens it.
SPEED_MARGIN = 1e-9


class ControllerStatus(IntEnum):
    """What an update did: the C code returns the same numbers (``<PREFIX>_OK`` …)."""

    OK = 0
    """The output was computed."""
    SPEED_OUT_OF_RANGE = 1
    """The speed lies outside the gain schedule (schedules only): 0 V."""
    NONFINITE_INPUT = 2
    """An input is NaN or infinite: 0 V."""
    NONFINITE_RESULT = 3
    """Finite inputs so large that the arithmetic overflowed: 0 V."""


@dataclass(frozen=True, slots=True)
class Measurements:
    """What the controller reads at a sample instant, SI units.

    Attributes
    ----------
    heading : float [rad]
        θ, counter-clockwise (a left turn) positive, not wrapped.
    yaw_rate : float [rad/s]
        r = dθ/dt, left positive.
    motor_angle : float [rad]
        θ_m at the steering motor's shaft, N times the front-wheel angle (left positive).
    speed : float [m/s]
        Longitudinal speed (read by a gain schedule; checked for finiteness always).
    reference : float [rad]
        θ_ref, on the same branch as ``heading``.
    """

    heading: float
    yaw_rate: float
    motor_angle: float
    speed: float
    reference: float

    def __post_init__(self) -> None:
        for f in fields(self):
            x = getattr(self, f.name)
            if isinstance(x, bool | np.bool_) or not isinstance(x, numbers.Real):
                raise ParameterError(
                    f"Measurements.{f.name}", x, f"a number [{INPUT_UNITS[f.name]}]"
                )
            object.__setattr__(self, f.name, float(x))

    @classmethod
    def of(cls, m: Measurements | Mapping[str, Any]) -> Measurements:
        """``m`` itself, or the record of a mapping with exactly the fields' keys."""
        if isinstance(m, Measurements):
            return m
        if isinstance(m, Mapping):
            keys = set(m)
            if keys != set(INPUTS):
                missing, extra = set(INPUTS) - keys, keys - set(INPUTS)
                raise ParameterError(
                    "measurements",
                    sorted(keys),
                    "the keys "
                    + ", ".join(INPUTS)
                    + (f" (missing {', '.join(sorted(missing))})" if missing else "")
                    + (f" (unknown {', '.join(sorted(extra))})" if extra else ""),
                )
            return cls(**{k: m[k] for k in INPUTS})
        raise ParameterError("measurements", type(m).__name__, "a Measurements or a mapping")


@dataclass(frozen=True, slots=True)
class Command:
    """What the controller asks for until the next sample.

    Attributes
    ----------
    motor_voltage : float [V]
        Within ±V_max; 0 whenever ``status`` is not OK.
    steering_command : float [rad]
        δ_c, the front-wheel angle asked of the inner loop, within ±δ_max; 0 whenever
        ``status`` is not OK.
    status : ControllerStatus
    """

    motor_voltage: float
    steering_command: float
    status: ControllerStatus

    @property
    def ok(self) -> bool:
        """Whether the output was computed (``status`` is OK)."""
        return self.status is ControllerStatus.OK


def _safe(status: ControllerStatus) -> Command:
    """The output whenever an update is refused: 0 V (the drive stops pushing) and 0 rad."""
    return Command(motor_voltage=0.0, steering_command=0.0, status=status)


@dataclass(frozen=True, slots=True)
class Term:
    """One term of a channel: ``coefficient × source``.

    The coefficient is ``constant + Σ factor × gain`` over the scheduled gains
    (``scheduled``); with fixed gains it is the constant alone, the law's own number.

    Attributes
    ----------
    source : str
        An input (:data:`INPUTS`) or an earlier channel.
    constant : float
    scheduled : tuple of (str, float)
        (gain name, factor) pairs.
    symbol : str
        The coefficient in the gains' symbols, e.g. ``"3554.46 K_a"`` (documentation).
    """

    source: str
    constant: float
    scheduled: tuple[tuple[str, float], ...]
    symbol: str


@dataclass(frozen=True, slots=True)
class Channel:
    """A channel in cascade order: p = Σ terms, q = sat(p, ±limit).

    Attributes
    ----------
    name : str
    unit : str
    limit : float
        λ > 0, in ``unit`` (``inf``: not limited).
    terms : tuple of Term
    """

    name: str
    unit: str
    limit: float
    terms: tuple[Term, ...]


@dataclass(frozen=True, slots=True)
class ScheduledGain:
    """A gain interpolated in speed.

    Attributes
    ----------
    name : str
        ``"kp"`` or ``"yaw_rate_gain"``.
    rule : {"log-linear", "linear"}
        ``values`` hold ln K at the knots for ``"log-linear"``, K for ``"linear"``.
    values : tuple of float
    slopes : tuple of float
        Per segment, (values[j+1] − values[j]) / (speeds[j+1] − speeds[j]): what
        ``np.interp`` computes for one point.
    """

    name: str
    rule: str
    values: tuple[float, ...]
    slopes: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class GainTable:
    """A gain schedule's table: the accepted speeds and the scheduled gains.

    Attributes
    ----------
    speeds : tuple of float [m/s]
        The knots, strictly increasing.
    low, high : float [m/s]
        Accepted speeds: the knots' range widened by :data:`SPEED_MARGIN`.
    gains : tuple of ScheduledGain
        Those that vary over the knots (a gain equal at every knot is a constant).
    """

    speeds: tuple[float, ...]
    low: float
    high: float
    gains: tuple[ScheduledGain, ...]


def interpolate(table: GainTable, v: float) -> dict[str, float]:
    """The scheduled gains at speed ``v`` (within ``[table.low, table.high]``).

    ``np.interp``'s rule, step for step: the end values beyond the outer knots, the
    knot's value at a knot, else slope × (v − x_j) + y_j on the segment x_j < v < x_{j+1};
    then exp for a log-linear gain. So the gains equal
    :meth:`~headingctl.design.schedule.GainSchedule.gains_at`'s.
    """
    x = table.speeds
    n = len(x)
    if v >= x[-1]:
        j, dv = n - 1, None
    elif v < x[0]:
        j, dv = 0, None
    else:
        j = bisect.bisect_right(x, v) - 1  # x[j] <= v < x[j+1]
        dv = None if x[j] == v else v - x[j]
    out = {}
    for g in table.gains:
        y = g.values[j] if dv is None else g.slopes[j] * dv + g.values[j]
        out[g.name] = math.exp(y) if g.rule == "log-linear" else y
    return out


@dataclass(frozen=True, slots=True)
class StreamingLaw:
    """The controller's law in the form both renderings (Python, C) evaluate.

    Attributes
    ----------
    channels : tuple of Channel
        In cascade order: ``steering_command`` then ``motor_voltage``.
    table : GainTable or None
        The schedule (``None``: fixed gains).
    gains : dict of str to float
        The gains that are constant in this law (all of them with fixed gains).
    position_scale : float
        N, motor angle per radian of front-wheel angle.
    """

    channels: tuple[Channel, ...]
    table: GainTable | None
    gains: dict[str, float]
    position_scale: float

    @property
    def reads(self) -> tuple[str, ...]:
        """The inputs the law reads, in :data:`INPUTS` order (all are checked)."""
        used = {t.source for c in self.channels for t in c.terms}
        if self.table is not None:
            used.add("speed")
        return tuple(name for name in INPUTS if name in used)

    def evaluate(self, m: Measurements) -> Command:
        """One update: the steps of the module docstring, in the generated C's order."""
        values = {name: getattr(m, name) for name in INPUTS}
        # 1. inputs
        if not all(math.isfinite(x) for x in values.values()):
            return _safe(ControllerStatus.NONFINITE_INPUT)
        # 2. the gains at the speed
        gains: dict[str, float] = {}
        if self.table is not None:
            v = m.speed
            if not (self.table.low <= v <= self.table.high):
                return _safe(ControllerStatus.SPEED_OUT_OF_RANGE)
            gains = interpolate(self.table, v)
        # 3. the channels in cascade order
        for ch in self.channels:
            p = 0.0
            for k, t in enumerate(ch.terms):
                c = t.constant
                for name, factor in t.scheduled:
                    c = c + factor * gains[name]
                term = c * values[t.source]
                p = term if k == 0 else p + term
            # as the engine's mode_code: above the limit, below it, or through
            values[ch.name] = ch.limit if p > ch.limit else (-ch.limit if p < -ch.limit else p)
        # 4. output
        q = [values[ch.name] for ch in self.channels]
        if not all(math.isfinite(x) for x in q):
            return _safe(ControllerStatus.NONFINITE_RESULT)
        return Command(
            motor_voltage=values["motor_voltage"],
            steering_command=values["steering_command"],
            status=ControllerStatus.OK,
        )


def _context(setup: Setup, size: int) -> ControlContext:
    """What the cascaded controller may know on the vehicle: the paper's loop with the motor.

    The limits and the gear ratio come from the set-up through the motor block, as the
    loop assembly (:func:`headingctl.control.loop.assemble`) takes them; the law does
    not depend on the speed, so the parameters are taken at 1 m/s.
    """
    p = LoopParams.from_setup(setup, np.full(size, 1.0))
    ac = ACTUATORS["motor"]
    return ControlContext(
        size=size,
        measurable=tuple(n for n in INPUTS if n != "speed"),
        steering_limit=np.asarray(p.steering_limit, float),
        actuator_input=ac.input,
        input_limit=ac.input_limit(p),
        position=ac.position,
        position_scale=ac.position_scale(p),
    )


def _entries(law: Any) -> dict[tuple[str, str], np.ndarray]:
    """The law's coefficients by (channel, source), each over the S scenarios."""
    out = {}
    for k, ch in enumerate(law.channels):
        for j, name in enumerate(law.measured):
            out[ch, name] = law.D[:, k, j]
        for j in range(k):
            out[ch, law.channels[j]] = law.F[:, k, j]
    return out


def _symbol(factors: dict[str, float], constant: float) -> str:
    parts = [f"{constant:.6g}"] if constant != 0.0 else []
    for name, f in factors.items():
        sym = GAINS[name][0]
        parts.append(sym if f == 1.0 else f"-{sym}" if f == -1.0 else f"{f:.6g} {sym}")
    return " + ".join(parts).replace("+ -", "- ") or "0"


def build_law(
    setup: Setup,
    *,
    kp: Any,
    yaw_rate_gain: Any,
    inner_gain: float,
    speeds: np.ndarray | None = None,
) -> StreamingLaw:
    """The :class:`StreamingLaw` of :class:`CascadedP` with these gains, from its ControlLaw.

    Parameters
    ----------
    setup : Setup
    kp, yaw_rate_gain : float, or arrays over ``speeds``
    inner_gain : float [V/rad]
    speeds : ndarray [m/s], optional
        A schedule's knots (then ``kp`` and ``yaw_rate_gain`` are its columns).

    The law's coefficients are affine in the gains (each is a gain times a number of the
    vehicle, such as −1 or the gear ratio): they are read off the law at probe values
    of the gains and checked at the schedule's knots. A coefficient's constant part
    is the law's own number at the constant gains, so with fixed gains every number in
    the exported code is the law's, bit for bit.
    """
    ka = float(ranges.INNER_GAIN.check("inner_gain", inner_gain))
    n = 1 if speeds is None else len(speeds)
    cols = {
        "kp": np.broadcast_to(ranges.KP.check_array("kp", kp), (n,)),
        "yaw_rate_gain": np.broadcast_to(
            ranges.YAW_RATE_GAIN.check_array("yaw_rate_gain", yaw_rate_gain), (n,)
        ),
        "inner_gain": np.full(n, ka),
    }
    scheduled = [g for g in ("kp", "yaw_rate_gain") if np.any(cols[g] != cols[g][0])]
    names = list(GAINS)
    # the law at probe values of the gains, then at the knots (where its affine form in
    # the scheduled gains is checked): row 0 has the scheduled gains at 1 and the others
    # at their values, row 1 + i gain i at twice its row-0 value
    P = 1 + len(names)
    probe = {
        g: np.concatenate([np.full(P, 1.0 if g in scheduled else cols[g][0]), cols[g]])
        for g in names
    }
    # the same with every gain at 1 (then 2): the coefficients in the gains' symbols
    unit = {g: np.ones(P + n) for g in names}
    for i, g in enumerate(names):
        probe[g][1 + i] *= 2.0
        unit[g][1 + i] = 2.0
    ctx = _context(setup, P + n)
    law = CascadedP(
        kp=probe["kp"], yaw_rate_gain=probe["yaw_rate_gain"], inner_gain=probe["inner_gain"]
    ).law(ctx)
    sym = _entries(
        CascadedP(
            kp=unit["kp"], yaw_rate_gain=unit["yaw_rate_gain"], inner_gain=unit["inner_gain"]
        ).law(ctx)
    )
    if law.states:
        raise ParameterError(
            "controller",
            "a law with states " + ", ".join(law.states),
            "a law without states (a digital controller with states is not simulated yet)",
        )
    if tuple(law.channels) != tuple(CHANNELS):
        raise ParameterError("controller", law.channels, "the channels " + ", ".join(CHANNELS))
    unknown = [m for m in law.measured if m not in ctx.measurable]
    if unknown:
        raise ParameterError("controller", unknown, "signals among " + ", ".join(INPUTS))
    if np.any(law.limits != law.limits[:1]):
        raise ParameterError("controller", "limits that depend on the gains", "fixed limits")
    entries = _entries(law)
    channels = []
    for k, ch in enumerate(law.channels):
        terms = []
        for (c, source), e in entries.items():
            if c != ch or not np.any(e[P:]):
                continue  # no such term at the gains given (K_r = 0: no yaw-rate feedback)
            slopes = {g: float(e[1 + names.index(g)] - e[0]) for g in scheduled}
            constant = float(e[0] - sum(slopes.values()))
            pred = constant + sum(slopes[g] * cols[g] for g in scheduled)
            if not np.allclose(pred, e[P:], rtol=1e-14, atol=0.0):
                raise ParameterError(
                    "controller",
                    f"the coefficient of {source} in {ch}",
                    "a coefficient linear in the scheduled gains",
                )
            s = sym[c, source]
            factors = {g: float(s[1 + i] - s[0]) for i, g in enumerate(names) if s[1 + i] != s[0]}
            terms.append(
                Term(
                    source=source,
                    constant=constant,
                    scheduled=tuple((g, f) for g, f in slopes.items() if f),
                    symbol=_symbol(factors, float(s[0] - sum(factors.values()))),
                )
            )
        channels.append(
            Channel(name=ch, unit=CHANNELS[ch], limit=float(law.limits[0, k]), terms=tuple(terms))
        )
    table = None
    if speeds is not None:
        x = tuple(float(s) for s in speeds)
        gains = []
        for g in scheduled:
            y = np.log(cols[g]) if SCHEDULE_RULES[g] == "log-linear" else cols[g]
            y = tuple(float(a) for a in y)
            slopes_ = tuple((y[j + 1] - y[j]) / (x[j + 1] - x[j]) for j in range(len(x) - 1))
            gains.append(ScheduledGain(name=g, rule=SCHEDULE_RULES[g], values=y, slopes=slopes_))
        table = GainTable(
            speeds=x, low=x[0] - SPEED_MARGIN, high=x[-1] + SPEED_MARGIN, gains=tuple(gains)
        )
    constants = {g: float(cols[g][0]) for g in names if g not in scheduled}
    return StreamingLaw(
        channels=tuple(channels),
        table=table,
        gains=constants,
        position_scale=float(ctx.position_scale[0]),
    )


def _digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


def setup_digest(setup: Setup) -> str:
    """sha256 of the set-up's parameters (every field, as Python writes the numbers)."""
    return hashlib.sha256(
        repr((setup.vehicle, setup.tires, setup.actuator, setup.corner_masses)).encode()
    ).hexdigest()


@dataclass(frozen=True, slots=True, eq=False)
class StreamingController:
    """The digital heading controller, one sample at a time (``headingctl.Controller``).

    Make one with :meth:`from_gains` or :meth:`from_schedule`; call :meth:`update`
    every 1/``sample_rate`` s and apply the returned voltage at once until the next
    call. The semantics are those of ``simulate(Scenario(..., sample_rate=f))``: the
    cascaded controller (steering limit, then voltage limit, the vehicle's), its
    schedule interpolated as ``simulate --schedule`` does; the status codes, the safe
    output (0 V) and the steps of an update are in the module docstring.

    Attributes
    ----------
    law : StreamingLaw
    sample_rate : float [Hz]
        The rate it must be called at (the simulation it matches samples at it).
    setup : Setup
    info : dict
        Provenance: the gains or the schedule (and its digest), the vehicle.

    Examples
    --------
    A ROS node or a rig calls it in its sample loop (``read_sensors`` and
    ``set_motor_voltage`` stand for the rig's own functions)::

        ctrl = hc.Controller.from_schedule("schedule.toml", setup, sample_rate=100.0)
        while running:                               # every 10 ms
            cmd = ctrl.update(read_sensors())        # hc.Measurements, SI units
            set_motor_voltage(cmd.motor_voltage)     # 0 V whenever not cmd.ok
    """

    law: StreamingLaw
    sample_rate: float
    setup: Setup = field(repr=False)
    info: dict[str, Any] = field(default_factory=dict, repr=False)

    def __repr__(self) -> str:
        kind = (
            f"schedule {self.law.table.speeds[0]:g}-{self.law.table.speeds[-1]:g} m/s"
            if self.law.table is not None
            else "fixed gains"
        )
        return f"StreamingController({kind}, {self.sample_rate:g} Hz, {self.setup.source})"

    @classmethod
    def from_gains(
        cls,
        setup: Setup,
        *,
        kp: float,
        yaw_rate_gain: float = 0.0,
        inner_gain: float | None = None,
        sample_rate: float,
    ) -> StreamingController:
        """The cascaded controller with fixed gains.

        Parameters
        ----------
        setup : Setup
            The vehicle: its steering and voltage limits and gear ratio.
        kp : float [rad/rad]
        yaw_rate_gain : float [rad/(rad/s)]
        inner_gain : float [V/rad], optional
            Default: critical damping of the inner loop, as ``simulate``'s.
        sample_rate : float [Hz]
            Warned about, as ``simulate --sample-rate``, when too slow for the inner loop.
        """
        rate = ranges.SAMPLE_RATE.check("sample_rate", sample_rate)
        ka = inner_gain_critical(setup.actuator) if inner_gain is None else inner_gain
        law = build_law(setup, kp=kp, yaw_rate_gain=yaw_rate_gain, inner_gain=ka)
        warn_inner_loop(setup.actuator, law.gains["inner_gain"], sample_rate=rate)
        info = {
            "gains": {
                "kp": float(kp),
                "yaw_rate_gain": float(yaw_rate_gain),
                "inner_gain": float(ka),
            },
            "inner_gain_rule": "critical damping (full motor model)"
            if inner_gain is None
            else "given",
            "vehicle": setup.source,
            "vehicle_sha256": setup_digest(setup),
        }
        return cls(law=law, sample_rate=rate, setup=setup, info=info)

    @classmethod
    def from_schedule(
        cls, schedule: Any, setup: Setup, *, sample_rate: float, inner_gain: float | None = None
    ) -> StreamingController:
        """The cascaded controller with gains scheduled on the speed.

        Parameters
        ----------
        schedule : GainSchedule or path
            A schedule file (``headingctl schedule``) is read with
            :func:`~headingctl.design.load_schedule`.
        setup : Setup
        sample_rate : float [Hz]
        inner_gain : float [V/rad], optional
            Replaces the schedule's K_a (warned about, as ``simulate --schedule``).

        Warns (one line each, as ``simulate --schedule`` at a speed): the schedule was
        designed for another vehicle, some of its designs missed their spec, its range
        reaches the critical speed of the vehicle it was designed for.
        """
        from ..design.schedule import GainSchedule, load_schedule

        info: dict[str, Any] = {}
        if isinstance(schedule, str | Path):
            from ..fileio import read_text

            info["schedule_file"] = str(schedule)
            info["schedule_file_sha256"] = hashlib.sha256(
                read_text(schedule, what="a schedule file").encode()
            ).hexdigest()
            schedule = load_schedule(schedule)
        if not isinstance(schedule, GainSchedule):
            raise ParameterError("schedule", type(schedule).__name__, "a GainSchedule or a path")
        rate = ranges.SAMPLE_RATE.check("sample_rate", sample_rate)
        ka = schedule.inner_gain if inner_gain is None else inner_gain
        if inner_gain is not None and inner_gain != schedule.inner_gain:
            warnings.warn(
                f"--inner-gain {inner_gain:g} V/rad replaces the schedule's "
                f"Ka = {schedule.inner_gain:.4g} V/rad",
                stacklevel=2,
            )
        made_for = schedule.info.get("vehicle")
        if made_for is not None and made_for != setup.source:
            warnings.warn(
                f"the schedule was designed for {made_for}, not {setup.source}", stacklevel=2
            )
        unmet = [
            float(v) for v, ok in zip(schedule.speeds, schedule.meets_spec, strict=True) if not ok
        ]
        if unmet:
            warnings.warn(
                "the schedule's design at "
                + ", ".join(f"{v:g}" for v in unmet)
                + " m/s did not meet its spec",
                stacklevel=2,
            )
        vc = schedule.critical_speed
        if vc is not None and schedule.speeds[-1] >= vc:
            warnings.warn(
                CriticalSpeedWarning(
                    f"the schedule reaches {schedule.speeds[-1]:g} m/s, at or above the critical "
                    f"speed {vc:.2f} m/s of the vehicle it was designed for"
                ),
                stacklevel=2,
            )
        law = build_law(
            setup,
            kp=schedule.kp,
            yaw_rate_gain=schedule.yaw_rate_gain,
            inner_gain=ka,
            speeds=schedule.speeds,
        )
        warn_inner_loop(setup.actuator, float(ka), sample_rate=rate)
        table = {
            "speeds": [float(v) for v in schedule.speeds],
            "kp": [float(v) for v in schedule.kp],
            "yaw_rate_gain": [float(v) for v in schedule.yaw_rate_gain],
            "inner_gain": float(ka),
        }
        info.update(
            {
                "schedule": {
                    "structure": schedule.structure,
                    "knots": len(table["speeds"]),
                    "speed_range": [table["speeds"][0], table["speeds"][-1]],
                    "inner_gain": float(ka),
                },
                "schedule_sha256": _digest(table),
                "inner_gain_rule": "schedule" if inner_gain is None else "given",
                "vehicle": setup.source,
                "vehicle_sha256": setup_digest(setup),
            }
        )
        return cls(law=law, sample_rate=rate, setup=setup, info=info)

    def update(self, measurements: Measurements | Mapping[str, Any]) -> Command:
        """One sample: the measurements now → the command to hold until the next sample.

        Parameters
        ----------
        measurements : Measurements, or a mapping with its keys (SI units)

        Returns
        -------
        Command
            Motor voltage [V], steering command [rad] and the status; whenever the
            status is not OK, 0 V and 0 rad.
        """
        return self.law.evaluate(Measurements.of(measurements))

    def gains_at(self, speed: float) -> dict[str, float]:
        """K_p, K_r and K_a at ``speed`` (the scheduled ones interpolated), for inspection."""
        g = dict(self.law.gains)
        if self.law.table is not None:
            t = self.law.table
            ranges.SPEED.with_bounds(ge=t.low, le=t.high).check(
                "speed", speed, note="the schedule's range (no extrapolation)"
            )
            g.update(interpolate(t, float(speed)))
        return {k: g[k] for k in GAINS}

    def describe(self) -> dict[str, Any]:
        """The controller's inputs and provenance (JSON-able)."""
        return {"sample_rate": self.sample_rate, **self.info}

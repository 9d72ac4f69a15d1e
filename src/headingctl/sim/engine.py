"""Single-scenario simulation of the closed heading loop.

:func:`simulate` takes a :class:`Scenario` (set-up, speed, plant and actuator
kinds, controller, reference, horizon, time semantics) and returns one
:class:`SimulationResult`. The stepping is exact for the piecewise-linear
loop (see :mod:`headingctl.sim.kernels`): no explicit small-step integrator
is involved, which is what the stiff motor (τ_e ≈ 0.26 ms) calls for. A plant
with nonlinear ``derivatives`` (the nonlinear single-track) is integrated by
:mod:`headingctl.sim.nonlinear` on the same loop: the engines decide by that
capability, not by the plant's name.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.linalg import expm

from .. import ranges
from ..control.law import Controller
from ..control.loop import LoopModel, assemble
from ..errors import HeadingctlError, ParameterError
from ..fileio import FileAccessError, open_text_output
from ..models.plants import PLANTS
from ..numfmt import number, quantity, summary
from ..params import LoopParams, Setup
from ..units import DEG
from .profile import SpeedProfile
from .reference import Reference

__all__ = [
    "MAX_STEPS",
    "MEMORY_CAP",
    "MemoryLimitError",
    "Scenario",
    "SimulationResult",
    "check_grid",
    "check_memory",
    "memory_estimate",
    "simulate",
    "zoh",
]

#: Largest number of output steps one run may take.
MAX_STEPS = 10_000_000
#: Largest memory the runs of one call may take together [bytes] (4 GiB); less where the
#: machine has less available (see :func:`check_memory`).
MEMORY_CAP = 4 * 2**30
#: Rows of the CSV written at a time by :meth:`SimulationResult.to_csv`.
CSV_BLOCK_ROWS = 65_536


def output_grid(duration: float, step: float, sample_rate: float | None) -> tuple[float, int, int]:
    """The output grid: (step h [s], number of steps, steps per controller sample).

    With a digital controller h is shortened, if needed, to divide the sample
    period; the horizon is rounded up to whole steps.
    """
    h, nsub = step, 1
    if sample_rate is not None:
        ts = 1.0 / sample_rate
        nsub = max(1, math.ceil(ts / step - 1e-9))
        h = ts / nsub
    ratio = duration / h
    n = round(ratio) if abs(ratio - round(ratio)) < 1e-9 * max(ratio, 1.0) else math.ceil(ratio)
    return h, int(n), nsub


def _nonlinear_plants() -> list[str]:
    """Names of the registered plants with nonlinear derivatives."""
    return [p.name for p in PLANTS if getattr(p, "derivatives", None) is not None]


def _default_reference() -> Reference:
    return Reference.step(20.0 * DEG)


def check_grid(duration: Any, step: Any, sample_rate: Any) -> tuple[float, int, int]:
    """Check a run's horizon and time steps against their ranges; return :func:`output_grid`.

    Parameters
    ----------
    duration : float [s]
        In :data:`~headingctl.ranges.DURATION`.
    step : float [s]
        In :data:`~headingctl.ranges.STEP`, and at most ``duration / 10`` (ten steps).
    sample_rate : float [Hz] or None
        In :data:`~headingctl.ranges.SAMPLE_RATE`, and at most ``1 / step``: the output
        grid resolves no faster controller (a sample period of at least one step).

    Raises
    ------
    RangeError
        Naming ``duration``, ``step`` or ``sample_rate``; ``ParameterError`` for more
        than :data:`MAX_STEPS` steps.
    """
    duration = ranges.DURATION.check("duration", duration)
    step = ranges.STEP.with_bounds(le=min(ranges.STEP.le, duration / 10)).check(
        "step", step, note="at most duration / 10: ten steps in the run"
    )
    if sample_rate is not None:
        rate = ranges.SAMPLE_RATE
        sample_rate = rate.with_bounds(le=min(rate.le, 1.0 / step)).check(
            "sample_rate",
            sample_rate,
            note="at most 1 / step: the output grid resolves no faster controller",
        )
    grid = output_grid(duration, step, sample_rate)
    if grid[1] > MAX_STEPS:
        raise ParameterError(
            "duration / step",
            grid[1],
            f"at most {MAX_STEPS:.0e} steps (raise the step or shorten the run)",
        )
    return grid


def _check_reference(ref: Any, duration: float) -> None:
    """A step or ramp of at most half a turn ending within the run; a series within 10 turns."""
    if not isinstance(ref, Reference):
        raise ParameterError("reference", ref, "a Reference")
    if ref.kind in ("step", "ramp"):
        ranges.TARGET.check("target", ref.final_value)
        if ref.kind == "ramp":
            ranges.DURATION.with_bounds(gt=0.0, le=duration).check(
                "ramp_time", float(ref.times[-1]), note="the ramp ends within the run"
            )
    else:
        ranges.HEADING.check_array("reference heading", ref.values)


@dataclass(frozen=True, slots=True, kw_only=True)
class Scenario:
    """Everything that defines one closed-loop run.

    Attributes
    ----------
    setup : Setup
    speed : float [m/s]
        In :data:`~headingctl.ranges.SPEED` (0.1-100 m/s) for both plants: at rest
        the heading cannot follow any command.
    controller : Controller
        e.g. :class:`~headingctl.control.CascadedP`.
    plant : str
        A registered plant (:data:`~headingctl.models.plants.PLANTS`): ``"dynamic"``,
        ``"kinematic"`` or ``"nonlinear"`` (saturating tires; configured for the set-up's
        tire model through its ``for_setup``).
    actuator : {"motor", "ideal"}
    reference : Reference
        Default: a 20° heading step. A step or ramp of at most half a turn (a ramp
        ending within the run); a series within ten turns.
    duration : float [s]
    step : float [s]
        Output resolution (and the engine's step), at most ``duration / 10``. With a
        digital controller it is shortened, if needed, to divide the sample period.
    sample_rate : float [Hz], optional
        ``None``: continuous controller (the paper's Simulink model);
        otherwise a digital controller with zero-order hold at this rate, from 1 Hz
        to ``1 / step``.
    speed_profile : SpeedProfile, optional
        The speed changing over the run (:class:`~headingctl.sim.profile.SpeedProfile`:
        a constant acceleration from ``speed``, or a table starting at it), with the
        longitudinal load transfer it causes. Only a plant with nonlinear derivatives
        (``plant="nonlinear"``) takes a speed that changes; a linear plant is linear at
        one speed and refuses it.

    Raises
    ------
    RangeError
        For a number outside its range (:func:`check_grid`, :mod:`headingctl.ranges`),
        naming the field.
    """

    setup: Setup
    speed: float
    controller: Controller
    plant: str = "dynamic"
    actuator: str = "motor"
    reference: Reference = field(default_factory=_default_reference)
    duration: float = 5.0
    step: float = 1e-3
    sample_rate: float | None = None
    speed_profile: SpeedProfile | None = None

    def __post_init__(self) -> None:
        # every number against its range (headingctl.ranges); speed > 0 for both plants
        if not isinstance(self.setup, Setup):
            raise ParameterError("setup", self.setup, "a Setup")
        ranges.SPEED.check("speed", self.speed)
        check_grid(self.duration, self.step, self.sample_rate)
        _check_reference(self.reference, float(self.duration))
        if self.speed_profile is not None:
            prof = self.speed_profile
            if not isinstance(prof, SpeedProfile):
                raise ParameterError("speed_profile", prof, "a SpeedProfile or None")
            plant = PLANTS.resolve(self.plant)
            if getattr(plant, "derivatives", None) is None:
                value = (
                    prof.acceleration
                    if prof.kind == "acceleration"
                    else prof.source or prof.describe()
                )
                raise ParameterError(
                    prof.field,
                    value,
                    f"omitted with the {plant.name} plant, which is linear at one speed (a "
                    "speed that changes needs a plant with nonlinear derivatives: "
                    f"{', '.join(_nonlinear_plants()) or 'none registered'})",
                )
            prof.check_run(float(self.speed), float(self.duration))

    def grid(self) -> tuple[float, int, int]:
        """(h, number of steps, steps per controller sample) of the output grid."""
        return output_grid(self.duration, self.step, self.sample_rate)


@dataclass(frozen=True, slots=True, kw_only=True)
class SimulationResult:
    """Signals of one run on the output grid, SI units.

    Attributes
    ----------
    time : ndarray [s]
    reference, heading : ndarray [rad]
    yaw_rate : ndarray [rad/s]
    lateral_velocity : ndarray [m/s]
    steering_command : ndarray [rad]
        The outer loop's (limited) output δ_c.
    steering_angle : ndarray [rad]
        Front-wheel angle δ.
    steering_rate : ndarray [rad/s]
        dδ/dt where δ is continuous; see ``steering_jumps``.
    lateral_acceleration : ndarray [m/s^2]
        a_y = v̇_y + V r.
    motor_voltage, motor_current, motor_angle : ndarray or None [V, A, rad]
        ``None`` with the ideal actuator.
    steering_limited : ndarray of bool
        The steering command was at ±δ_max.
    voltage_limited : ndarray of bool or None
        The voltage was at ±V_max (motor only).
    steering_jumps : bool
        The steering angle jumps (ideal actuator: at a step, or at every
        sample of a digital controller), so its peak rate is unbounded.
    semantics : {"continuous", "digital"}
    step : float [s]
    sample_period : float or None [s]
    switches : int
        Mode switches (limits engaging or releasing) resolved by the engine.
    scenario : Scenario
    x_position, y_position : ndarray [m]
        Position in the world frame: the vehicle starts at (0, 0) heading along X (Y to
        its left). Ẋ = V cos ψ − v_y sin ψ, Ẏ = V sin ψ + v_y cos ψ, for every plant
        (v_y = 0 for the kinematic plant: the point that does not slip).
    slip_angle_front_axle, slip_angle_rear_axle : ndarray or None [rad]
    lateral_force_front_axle, lateral_force_rear_axle : ndarray or None [N]
    normal_load_front_axle, normal_load_rear_axle : ndarray or None [N]
    friction_use_front_axle, friction_use_rear_axle : ndarray or None [-]
        |F_y| / (μ F_z) per axle: 1 is the grip limit.
    longitudinal_speed : ndarray or None [m/s]
        These come from a plant with nonlinear derivatives; ``None`` for a linear plant
        (:func:`headingctl.analysis.grip.grip_use` estimates the forces a linear run
        needs).
    """

    time: np.ndarray
    reference: np.ndarray
    heading: np.ndarray
    yaw_rate: np.ndarray
    lateral_velocity: np.ndarray
    steering_command: np.ndarray
    steering_angle: np.ndarray
    steering_rate: np.ndarray
    lateral_acceleration: np.ndarray
    motor_voltage: np.ndarray | None
    motor_current: np.ndarray | None
    motor_angle: np.ndarray | None
    steering_limited: np.ndarray
    voltage_limited: np.ndarray | None
    steering_jumps: bool
    semantics: str
    step: float
    sample_period: float | None
    switches: int
    scenario: Scenario
    x_position: np.ndarray | None = None
    y_position: np.ndarray | None = None
    slip_angle_front_axle: np.ndarray | None = None
    slip_angle_rear_axle: np.ndarray | None = None
    lateral_force_front_axle: np.ndarray | None = None
    lateral_force_rear_axle: np.ndarray | None = None
    normal_load_front_axle: np.ndarray | None = None
    normal_load_rear_axle: np.ndarray | None = None
    friction_use_front_axle: np.ndarray | None = None
    friction_use_rear_axle: np.ndarray | None = None
    longitudinal_speed: np.ndarray | None = None

    def __repr__(self) -> str:
        s = self.scenario
        sem = (
            f"digital at {number(1.0 / self.sample_period)} Hz"
            if self.sample_period
            else "continuous"
        )
        return summary(
            "SimulationResult",
            f"{s.plant} plant, {s.actuator} actuator, {quantity(s.speed, 'm/s')}, {sem}",
            f"{self.time.size} samples over {quantity(float(self.time[-1]), 's')} at "
            f"{quantity(self.step * 1e3, 'ms')}",
            f"heading {quantity(float(self.heading[0]) / DEG, '°')} → "
            f"{quantity(float(self.heading[-1]) / DEG, '°')} (reference "
            f"{quantity(float(self.reference[-1]) / DEG, '°')})",
            f"{self.switches} limit switches",
        )

    def __post_init__(self) -> None:
        for name in (
            "time",
            "reference",
            "heading",
            "yaw_rate",
            "lateral_velocity",
            "steering_command",
            "steering_angle",
            "steering_rate",
            "lateral_acceleration",
            "motor_voltage",
            "motor_current",
            "motor_angle",
            "steering_limited",
            "voltage_limited",
            "x_position",
            "y_position",
            *NONLINEAR_OUTPUTS,
        ):
            a = getattr(self, name)
            if a is not None:
                a.setflags(write=False)

    #: Signal names and units written by :meth:`to_csv`.
    CSV_COLUMNS: tuple[tuple[str, str], ...] = (
        ("time", "s"),
        ("reference", "rad"),
        ("heading", "rad"),
        ("yaw_rate", "rad/s"),
        ("lateral_velocity", "m/s"),
        ("steering_command", "rad"),
        ("steering_angle", "rad"),
        ("steering_rate", "rad/s"),
        ("lateral_acceleration", "m/s^2"),
        ("motor_voltage", "V"),
        ("motor_current", "A"),
        ("motor_angle", "rad"),
        ("steering_limited", "bool"),
        ("voltage_limited", "bool"),
        ("x_position", "m"),
        ("y_position", "m"),
        ("longitudinal_speed", "m/s"),
        ("slip_angle_front_axle", "rad"),
        ("slip_angle_rear_axle", "rad"),
        ("lateral_force_front_axle", "N"),
        ("lateral_force_rear_axle", "N"),
        ("normal_load_front_axle", "N"),
        ("normal_load_rear_axle", "N"),
        ("friction_use_front_axle", ""),
        ("friction_use_rear_axle", ""),
    )

    def to_csv(self, path: str | Path, *, overwrite: bool = False) -> Path:
        """Write every signal as CSV (SI units; the unit is in each column name).

        The rows are written in blocks of :data:`CSV_BLOCK_ROWS` to a temporary file
        that replaces ``path`` when complete, so a long run costs a block of memory,
        not a copy of every signal as text, and a failed write leaves no file behind.
        Refuses to replace an existing file unless ``overwrite``.

        Raises
        ------
        FileAccessError
            ``path`` exists (without ``overwrite``) or cannot be written.
        """
        p = Path(path)
        if (p.exists() or p.is_symlink()) and not overwrite:
            raise FileAccessError(
                p, "exists; not overwritten (choose another name or allow overwriting)"
            )
        cols = [
            (
                f"{name}_{unit.replace('/', '_per_').replace('^2', '2')}" if unit else name,
                getattr(self, name),
            )
            for name, unit in self.CSV_COLUMNS
            if getattr(self, name) is not None
        ]
        with open_text_output(p, newline="") as fh:
            w = csv.writer(fh)
            w.writerow([c[0] for c in cols])
            for i in range(0, self.time.size, CSV_BLOCK_ROWS):
                block = np.column_stack(
                    [np.asarray(c[1][i : i + CSV_BLOCK_ROWS], dtype=float) for c in cols]
                )
                w.writerows(block.tolist())  # repr of each float: exact round trip
        return p


#: The optional signals of a plant with nonlinear derivatives (None for a linear plant).
NONLINEAR_OUTPUTS = (
    "slip_angle_front_axle",
    "slip_angle_rear_axle",
    "lateral_force_front_axle",
    "lateral_force_rear_axle",
    "normal_load_front_axle",
    "normal_load_rear_axle",
    "friction_use_front_axle",
    "friction_use_rear_axle",
    "longitudinal_speed",
)


class MemoryLimitError(HeadingctlError):
    """Runs that would need more memory than :data:`MEMORY_CAP` (or than is available)."""


def _peak_bytes_per_sample(
    states: int, channels: int, optional: int, derivative: bool, nonlinear: bool = False
) -> int:
    """Peak bytes per output sample of :func:`simulate` with this loop size.

    What :func:`simulate` holds at once while it builds the result, each a float64 or
    int64 per sample unless said: the states ``Z`` and the channel outputs ``Q``, the
    mode codes, the time and reference grids; where the steering rate is the derivative
    of a channel (an actuator the wheel follows at once, continuous controller), the
    state derivative ż and the channels' derivatives; the result's signals (9 floats,
    and ``optional`` more: the motor's voltage, current and angle where the loop has
    them) and its limit flags (1 byte each, one more with a voltage channel); and 3
    temporaries of one sample-length array each (a signal is formed from its row as
    Z c + Q d). Every run adds its position X, Y (2 floats; the rule that integrates it
    works in blocks of a bounded size). A plant with nonlinear derivatives adds the
    position as the engine records it (2 more), the residual N (one per state), the
    plant's 10 output signals and the 20 temporaries of the model's evaluation on the
    whole grid.
    """
    floats = 9 + optional + 2 + (2 + states + 10 + 20 if nonlinear else 0)
    flags = 2 if optional else 1
    working = states + channels + 3
    slopes = states + channels if derivative else 0
    return 8 * (working + slopes + floats + 3) + flags


def memory_estimate(scenario: Scenario) -> int:
    """Peak memory of :func:`simulate` on ``scenario`` [bytes], before any is allocated.

    From the number of output samples and the loop's signals (see
    :func:`_peak_bytes_per_sample`): an upper bound of what the arrays take at the
    peak, measured at most 15 % above it (the interpreter and the libraries, about
    0.2 GB, are not counted).

    Examples
    --------
    >>> from headingctl.paper import paper_setup
    >>> from headingctl.control import CascadedP, inner_gain_critical
    >>> s = paper_setup()
    >>> c = CascadedP(kp=0.8, inner_gain=inner_gain_critical(s.actuator))
    >>> memory_estimate(Scenario(setup=s, speed=4.0, controller=c, duration=1e4)) / 1e9
    2.50000025
    """
    return _estimate(scenario, assemble_scenario(scenario))


def _estimate(s: Scenario, loop: LoopModel) -> int:
    samples = s.grid()[1] + 1
    optional = sum(name in loop.signals for name in ("motor_current", "motor_angle")) + (
        loop.layout.channel("motor_voltage") is not None
    )
    derivative = "steering_rate" not in loop.signals and s.sample_rate is None
    nonlinear = getattr(PLANTS.resolve(s.plant), "derivatives", None) is not None
    return samples * _peak_bytes_per_sample(
        loop.A.shape[1], loop.W.shape[1], optional, derivative, nonlinear
    )


def _available_memory() -> int | None:
    """Memory the system can give without swapping [bytes] (Linux ``MemAvailable``)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def memory_limit() -> tuple[int, str]:
    """The memory the runs of one call may take [bytes], and a phrase that says why.

    :data:`MEMORY_CAP`, or the memory available now where that is less.
    """
    avail = _available_memory()
    if avail is not None and avail < MEMORY_CAP:
        return avail, f"the {_gb(avail)} available now"
    return MEMORY_CAP, f"headingctl's cap of {_gb(MEMORY_CAP)}"


def check_memory(scenarios: Sequence[Scenario], *, estimates: Sequence[int] | None = None) -> int:
    """Refuse, before any is started, runs whose results would not fit in memory together.

    Parameters
    ----------
    scenarios : sequence of Scenario
        Runs whose results are kept at once (e.g. the four of ``simulate --compare``).
    estimates : sequence of int, optional
        Their :func:`memory_estimate` [bytes], if known.

    Returns
    -------
    int
        The estimate for all of them [bytes].

    Raises
    ------
    MemoryLimitError
        The estimate is above :func:`memory_limit`; the message says how much the runs
        would need and which step or duration would fit.
    """
    est = list(estimates) if estimates is not None else [memory_estimate(s) for s in scenarios]
    need = sum(est)
    limit, what = memory_limit()
    if need <= limit:
        return need
    s = scenarios[int(np.argmax(est))]
    h, nsteps, _ = s.grid()
    f = need / limit
    runs = f"{len(est)} runs" if len(est) > 1 else "the run"
    raise MemoryLimitError(
        f"{runs} of {nsteps + 1:,} samples ({s.duration:g} s at {h:g} s steps) would need "
        f"about {_gb(need)} of memory, above {what}: raise the step "
        f"(--step) to at least {_up(h * f):g} s or shorten the run (--duration) to at most "
        f"{_down(s.duration / f):g} s"
    )


def _gb(n: float) -> str:
    return f"{n / 1e9:.3g} GB"


def _up(x: float) -> float:
    """``x`` rounded up to 2 significant figures."""
    e = 10.0 ** (math.floor(math.log10(x)) - 1)
    return math.ceil(x / e - 1e-9) * e


def _down(x: float) -> float:
    """``x`` rounded down to 2 significant figures."""
    e = 10.0 ** (math.floor(math.log10(x)) - 1)
    return math.floor(x / e + 1e-9) * e


def zoh(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation: Φ = e^{A h}, Γ = ∫₀ʰ e^{A s} ds B.

    Both come from one matrix exponential of the augmented matrix
    [[A, B], [0, 0]] h, whose top blocks are [Φ, Γ] (Van Loan).
    """
    n, m = B.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n], big[:n, n:] = A, B
    E = expm(big * h)
    return E[:n, :n], E[:n, n:]


def _digit(codes: np.ndarray, k: int) -> np.ndarray:
    return (codes // 3**k) % 3


def scenario_plant(scenario: Scenario) -> Any:
    """The scenario's plant block, configured for its set-up (``for_setup``, where it has one)."""
    plant = PLANTS.resolve(scenario.plant)
    for_setup = getattr(plant, "for_setup", None)
    return plant if for_setup is None else for_setup(scenario.setup)


def assemble_scenario(scenario: Scenario) -> LoopModel:
    """The loop of one scenario (S = 1); for a plant with nonlinear derivatives, the loop of
    its linearisation, to which this engine adds the residual (:mod:`.nonlinear`)."""
    s = scenario
    plant = scenario_plant(s)
    return assemble(
        LoopParams.from_setup(s.setup, s.speed),
        controller=s.controller,
        plant=plant,
        actuator=s.actuator,
        residual=getattr(plant, "derivatives", None) is not None,
    )


def simulate(scenario: Scenario) -> SimulationResult:
    """Simulate one closed-loop scenario.

    The run is one :func:`~headingctl.sim.stepping.advance` over the whole horizon.

    Examples
    --------
    >>> from headingctl.paper import paper_setup
    >>> from headingctl.control import CascadedP, inner_gain_critical
    >>> s = paper_setup()
    >>> c = CascadedP(kp=0.8, inner_gain=inner_gain_critical(s.actuator))
    >>> r = simulate(Scenario(setup=s, speed=4.0, controller=c))
    >>> float(r.time[-1]), round(float(r.steering_rate.max() / s.actuator.max_steering_rate), 9)
    (5.0, 1.0)
    """
    from .stepping import advance, start

    s = scenario
    loop = assemble_scenario(s)
    check_memory([s], estimates=[_estimate(s, loop)])  # before the arrays are allocated
    h, nsteps, nsub = s.grid()
    state = start(s, loop=loop)
    _end, piece = advance(state, reference=s.reference, duration=nsteps * h)
    return _result(s, piece, h, nsub)


def _result(s: Scenario, piece: Any, h: float, nsub: int) -> SimulationResult:
    loop = piece.loop
    lay = loop.layout
    Z, Q, codes = piece.Z, piece.Q, piece.codes
    K = loop.W.shape[1]
    digital = s.sample_rate is not None
    sig = piece.signal
    delta = sig("steering_angle")
    if "steering_rate" in loop.signals:
        delta_rate = sig("steering_rate")
        jumps = False
    elif digital:
        delta_rate = np.zeros_like(delta)  # held between samples, jumps at them
        jumps = True
    else:
        # the steering angle follows the drive channel: q̇_k = (W_k ż + Σ_j C_kj q̇_j)
        # while channel k is linear, 0 while limited
        A, Bq, W, Cq = loop.A[0], loop.Bq[0], loop.W[0], loop.Cq[0]
        Zdot = Z @ A.T + Q @ Bq.T  # ż = A z + B_q q
        if piece.residual is not None:
            Zdot += piece.residual  # ... + N(z), a plant with nonlinear derivatives
        qdot = np.zeros_like(Q)
        for k in range(K):
            lin = _digit(codes, k) == 1
            qdot[:, k] = (Zdot @ W[k] + qdot[:, :k] @ Cq[k, :k]) * lin
        d = loop.signals["steering_angle"].d[0]
        delta_rate = qdot @ d
        jumps = bool(delta[0] != 0.0)

    def optional(name: str) -> np.ndarray | None:
        return sig(name) if name in loop.signals else None

    volt = lay.channel("motor_voltage")
    steer = lay.channel("steering_command")
    assert steer is not None, "a heading controller's first channel is the steering command"
    extra = piece.plant_outputs or {}
    return SimulationResult(
        time=piece.time,
        reference=sig("reference"),
        heading=sig("heading"),
        yaw_rate=sig("yaw_rate"),
        lateral_velocity=sig("lateral_velocity"),
        steering_command=Q[:, steer].copy(),
        steering_angle=delta,
        steering_rate=np.asarray(delta_rate, dtype=float),
        lateral_acceleration=extra.get("lateral_acceleration", None)
        if extra
        else sig("lateral_acceleration"),
        motor_voltage=None if volt is None else Q[:, volt].copy(),
        motor_current=optional("motor_current"),
        motor_angle=optional("motor_angle"),
        steering_limited=_digit(codes, steer) != 1,
        voltage_limited=None if volt is None else _digit(codes, volt) != 1,
        steering_jumps=jumps,
        semantics="digital" if digital else "continuous",
        step=h,
        sample_period=h * nsub if digital else None,
        switches=int(piece.switches),
        scenario=s,
        x_position=piece.x_position,
        y_position=piece.y_position,
        **{name: extra.get(name) for name in NONLINEAR_OUTPUTS},
    )

"""What each endpoint of the web API computes: request fields → library calls → JSON.

Synchronous functions of a set-up and a checked body (:func:`validation.parse_body`), so
that the HTTP layer (:mod:`headingctl.web.app`) only schedules them. Each builds the same
records as the command line (:mod:`headingctl.cli`) and answers what its ``--json``
prints: ``POST /simulate`` what ``simulate --json`` prints, ``POST /design`` what
``design --json`` prints (tested key for key), plus what the page needs to draw.

No model logic lives here either: the numbers come from :func:`headingctl.simulate`,
:func:`headingctl.step_metrics`, :func:`headingctl.design_at`,
:func:`headingctl.setup_time_optimal_bound` and the inner-loop analysis.
"""

from __future__ import annotations

import csv
import dataclasses
import functools
import io
import math
import threading
import tomllib
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from .. import __version__, ranges
from ..analysis.grip import run_record
from ..analysis.metrics import step_metrics
from ..control import CascadedP, inner_gain_critical, warn_inner_loop
from ..control.inner import inner_gain_for, inner_gain_stability_limit, inner_loop_report
from ..errors import HeadingctlError
from ..identify import identify
from ..jsonio import jsonable
from ..models.actuators import ACTUATORS
from ..models.plants import PLANTS
from ..paramfile import parse_setup
from ..params import Setup, Tires, field_range
from ..ranges import Range
from ..sim import Reference, Scenario, SimulationResult, simulate
from ..sim.engine import check_memory
from ..units import DEG, GRAVITY
from .validation import (
    ApiError,
    Excludes,
    Field,
    Needs,
    OneOf,
    check_rules,
    item,
    library_errors,
)

__all__ = [
    "BOUND_FIELDS",
    "DESIGN_FIELDS",
    "GAINS_FIELDS",
    "INNER_FIELDS",
    "SIMULATE_FIELDS",
    "VEHICLE_FIELDS",
    "Caps",
    "bound_doc",
    "capture_warnings",
    "csv_text",
    "decimate",
    "design_job",
    "gains_toml",
    "inner_doc_for",
    "simulate_doc",
    "simulate_runs",
    "upload_setup",
    "vehicle_doc",
]


@dataclass(frozen=True, slots=True)
class Caps:
    """The bounds on the work of one request, and on the requests at once.

    Attributes
    ----------
    duration : float [s]
        Longest run (the command line allows 10^5 s).
    steps : int
        Most output steps of one run, duration / step (the command line allows 10^7).
    runs : int
        Most runs of one ``/simulate`` request (``compare`` runs every plant with every
        actuator: 4 with the built-in blocks).
    speeds : int
        Most design speeds of one ``/design`` request.
    samples : int
        Most Monte Carlo samples of a design's robustness check (the command line: 10^6).
    body : int [bytes]
        Largest JSON body (``/vehicle``: ``vehicle_body``).
    vehicle_body : int [bytes]
    vehicle_text : int [characters]
        Longest parameter file uploaded.
    vehicles : int
        Uploaded vehicles kept in memory (the oldest is dropped beyond).
    plot_rows : int
        Rows of the decimated signals of a run (see :func:`decimate`).
    simulate_running, simulate_waiting : int
        Simulations (and bounds, inner-loop figures, gain files, CSV files, uploads)
        computed at once, and waiting for a turn; a request beyond both gets 429.
    design_running, design_waiting : int
        The same for designs (each runs in the design worker process).
    design_seconds : float [s]
        A design running longer is stopped (503).
    """

    duration: float = 60.0
    steps: int = 100_000
    runs: int = 4
    speeds: int = 4
    samples: int = 1000
    body: int = 64 * 1024
    vehicle_body: int = 256 * 1024
    vehicle_text: int = 128 * 1024
    vehicles: int = 16
    plot_rows: int = 1000
    simulate_running: int = 2
    simulate_waiting: int = 16
    design_running: int = 1
    design_waiting: int = 1
    design_seconds: float = 600.0


CAPS = Caps()

# --- warnings, from several threads at once ---------------------------------------------


class _WarningSink:
    """Collects the warnings each thread raises while it computes a request.

    :func:`warnings.catch_warnings` is process-wide: two threads using it at once restore
    each other's state. Here the first request to start enters one ``catch_warnings``
    (every warning shown, ``"always"``) and the last to end leaves it; meanwhile each
    warning goes to the list of the thread that raised it (threads computing no request
    get the usual display).
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._depth = 0
        self._cm: Any = None
        self._shown: Any = None
        self._local = threading.local()

    def _show(
        self,
        message: Any,
        category: Any,
        filename: str,
        lineno: int,
        file: Any = None,
        line: Any = None,
    ) -> None:
        sink = getattr(self._local, "sink", None)
        if sink is None:
            self._shown(message, category, filename, lineno, file, line)
        elif str(message) not in sink:
            sink.append(str(message))

    @contextmanager
    def __call__(self) -> Iterator[list[str]]:
        with self._lock:
            if self._depth == 0:
                self._cm = warnings.catch_warnings()
                self._cm.__enter__()
                warnings.simplefilter("always")
                self._shown = warnings.showwarning
                warnings.showwarning = self._show
            self._depth += 1
        caught: list[str] = []
        before = getattr(self._local, "sink", None)
        self._local.sink = caught
        try:
            yield caught
        finally:
            self._local.sink = before
            with self._lock:
                self._depth -= 1
                if self._depth == 0:
                    self._cm.__exit__(None, None, None)
                    self._cm = None


#: ``with capture_warnings() as caught:`` — each distinct warning's text, once.
capture_warnings = _WarningSink()

# --- the fields of each endpoint --------------------------------------------------------


def _friction() -> tuple[bool, Range | None]:
    """Whether the tire records take μ (``Tires.friction``), and its range."""
    names = {f.name for f in dataclasses.fields(Tires)}
    if "friction" not in names:
        return False, None
    try:
        return True, field_range(Tires, "friction")
    except KeyError:
        return True, None


FRICTION_SUPPORTED, _FRICTION_RANGE = _friction()
#: Why μ cannot be set yet, where the tire records have no friction coefficient.
FRICTION_NOTE = (
    "μ is not a parameter of this version's plants yet (the tire-friction "
    "models add it); leave it out or null"
)

_VEHICLE = Field(
    "vehicle",
    "text",
    "The id of a vehicle uploaded by POST /vehicle (default: "
    "the vehicle the server was started with); never a path",
    max_length=64,
)


def _plants() -> tuple[str, ...]:
    return PLANTS.names()


def _actuators() -> tuple[str, ...]:
    return ACTUATORS.names()


def _speed() -> Field:
    return Field("speed", "number", "Longitudinal speed, m/s", ranges.SPEED, required=True)


def _target() -> Field:
    return Field("target_deg", "number", "Heading step, deg", ranges.TARGET, default=20.0)


def _plant() -> Field:
    return Field(
        "plant",
        "choice",
        "Vehicle model (the registered plants)",
        choices=_plants,
        default=PLANTS.names()[0],
    )


def _inner_gain() -> Field:
    return Field(
        "inner_gain",
        "number",
        "Inner gain Ka, V per rad of motor angle (default: critical damping of the inner loop)",
        ranges.INNER_GAIN,
    )


def _duration(doc: str, default: float = 5.0, rng: Range | None = None, note: str = "") -> Field:
    return Field("duration", "number", doc, rng, default=default, note=note)


def simulate_fields(caps: Caps = CAPS) -> tuple[Field, ...]:
    """The fields of ``POST /simulate`` (the ``simulate`` command's options)."""
    return (
        _speed(),
        Field("kp", "number", "Outer (heading) gain Kp, rad/rad", ranges.KP, required=True),
        Field(
            "yaw_rate_gain",
            "number",
            "Yaw-rate feedback Kr, rad per rad/s (default 0: the paper's P)",
            ranges.YAW_RATE_GAIN,
            default=0.0,
        ),
        _inner_gain(),
        _plant(),
        Field(
            "actuator",
            "choice",
            "Steering actuator: motor (DC motor with inductance) or "
            "ideal (the wheel follows the command at once)",
            choices=_actuators,
            default=ACTUATORS.names()[0],
        ),
        _target(),
        Field(
            "reference",
            "choice",
            "step, or ramp to the target over ramp_time",
            choices=lambda: ("step", "ramp"),
            default="step",
        ),
        Field(
            "ramp_time",
            "number",
            'Ramp duration, s (with reference = "ramp")',
            ranges.DURATION,
            default=1.0,
        ),
        _duration(
            "Simulated time, s",
            rng=ranges.DURATION.with_bounds(le=caps.duration),
            note=f"at most {caps.duration:g} s: the web API's cap per run",
        ),
        Field("step", "number", "Output resolution, s", ranges.STEP, default=1e-3),
        Field(
            "sample_rate",
            "number",
            "Digital controller rate, Hz, zero-order hold (default: continuous controller)",
            ranges.SAMPLE_RATE,
        ),
        Field(
            "settling",
            "choice",
            "Settling convention: band around the target, or around "
            "the final value (MATLAB stepinfo)",
            choices=lambda: ("target", "matlab"),
            default="target",
        ),
        Field("compare", "flag", "Run every plant with every actuator", default=False),
        Field("friction", "number", "Peak tire-road friction coefficient μ, -", _FRICTION_RANGE),
        _VEHICLE,
    )


SIMULATE_FIELDS = simulate_fields()

#: The command line's rules of ``simulate`` (those of its options the API has).
SIMULATE_RULES = (
    Excludes("compare", ("plant", "actuator"), "compare runs every plant with every actuator"),
    Needs(
        "inner_gain",
        'an actuator with an inner loop (actuator = "motor")',
        "the ideal actuator has no inner loop",
        lambda g: (
            bool(g.get("compare"))
            or ACTUATORS[g.get("actuator", ACTUATORS.names()[0])].position is not None
        ),
    ),
    Needs(
        "ramp_time",
        'reference = "ramp"',
        "a step has no ramp",
        lambda g: g.get("reference") == "ramp",
    ),
    Needs(
        "friction",
        "a version whose tire records take μ",
        FRICTION_NOTE,
        lambda g: FRICTION_SUPPORTED,
    ),
)

#: Library field names → the fields of /simulate.
_SIMULATE_MAP: dict[str, str | tuple[str, ...]] = {
    "speed": "speed",
    "duration": "duration",
    "step": "step",
    "sample_rate": "sample_rate",
    "target": "target_deg",
    "ramp_time": "ramp_time",
    "ramp rise time": "ramp_time",
    "kp": "kp",
    "inner_gain": "inner_gain",
    "yaw_rate_gain": "yaw_rate_gain",
    "duration / step": ("duration", "step"),
    "Tires.friction": "friction",
    "friction": "friction",
    "plant": "plant",
    "actuator": "actuator",
}


def _structures() -> tuple[str, ...]:
    from ..design import STRUCTURES

    return tuple(STRUCTURES)


def design_fields(caps: Caps = CAPS) -> tuple[Field, ...]:
    """The fields of ``POST /design`` (the ``design`` command's options)."""
    return (
        Field(
            "speeds",
            "numbers",
            "Speeds to design for, m/s",
            ranges.SPEED,
            required=True,
            max_items=caps.speeds,
        ),
        Field(
            "overshoot", "number", "Largest overshoot allowed, % (2 % settling band)", default=2.0
        ),
        Field(
            "structure",
            "choice",
            "p: the paper's P on heading; p-yawrate: P plus yaw-rate feedback",
            choices=_structures,
            default="p-yawrate",
        ),
        Field(
            "robust",
            "flag",
            "Design for the worst case of the stiffness (±30 %), mass "
            "and inertia (±10 %) cases instead of the nominal vehicle",
            default=False,
        ),
        Field(
            "inner_gain",
            "number",
            "Inner gain Ka, V per rad of motor angle (default: critical damping)",
            ranges.INNER_GAIN,
        ),
        Field(
            "inner_damping",
            "number",
            "Choose Ka for this damping of the inner loop (full motor model), -",
        ),
        Field("inner_bandwidth", "number", "Choose Ka for this inner-loop bandwidth, rad/s"),
        Field(
            "samples",
            "integer",
            "Monte Carlo samples of the robustness check (besides "
            "the nominal case and the 16 corners)",
            Range("-", ge=0, le=caps.samples, integer=True),
            note="the web API's cap per design",
            default=200,
        ),
        Field("seed", "integer", "Seed of the Monte Carlo samples", default=0),
        _duration(
            "Length of each verification run (20° step, 1 ms resolution), s; a design "
            "must settle within it"
        ),
        Field(
            "plant",
            "choice",
            "Linear vehicle model the design is searched on (always with the motor)",
            choices=_plants,
            default=PLANTS.names()[0],
        ),
        Field(
            "friction",
            "number",
            "Peak tire-road friction coefficient μ the designs must stay within, -: each "
            "design is verified on the nonlinear plant, as design --friction MU (default: "
            "none, the linear plant only, as design --friction none)",
            _FRICTION_RANGE,
        ),
        _VEHICLE,
    )


DESIGN_FIELDS = design_fields()
_INNER_RULE = OneOf(
    ("inner_gain", "inner_damping", "inner_bandwidth"), "each of them sets the inner gain"
)
_DESIGN_MAP: dict[str, str | tuple[str, ...]] = {
    "DesignSpec.overshoot_percent": "overshoot",
    "Cases.samples": "samples",
    "Cases.seed": "seed",
    "damping": "inner_damping",
    "bandwidth": "inner_bandwidth",
    "inner_gain": "inner_gain",
    "DesignSpec.duration": "duration",
    "DesignSpec.friction": "friction",
    "speed": "speeds",
    "inner gain": ("inner_gain", "inner_damping", "inner_bandwidth"),
    "plant": "plant",
    "structure": "structure",
}

INNER_FIELDS = (
    _inner_gain(),
    Field(
        "inner_damping",
        "number",
        "Choose Ka for this damping of the inner loop (full motor model), -",
    ),
    Field("inner_bandwidth", "number", "Choose Ka for this inner-loop bandwidth, rad/s"),
    _VEHICLE,
)

BOUND_FIELDS = (
    _speed(),
    _plant(),
    _target(),
    _duration(
        "The run the heading must settle in and stay settled to its end, s (the bound "
        "takes at most 10 s of it)",
        rng=ranges.DURATION,
    ),
    _VEHICLE,
)


def gains_fields() -> tuple[Field, ...]:
    """The fields of ``POST /gains.toml``."""
    return (
        _speed(),
        Field("kp", "number", "Outer (heading) gain Kp, rad/rad", ranges.KP, required=True),
        Field(
            "yaw_rate_gain",
            "number",
            "Yaw-rate feedback Kr, rad per rad/s",
            ranges.YAW_RATE_GAIN,
            default=0.0,
        ),
        _inner_gain(),
        Field(
            "plant",
            "choice",
            "Vehicle model the gains are verified on (with the motor)",
            choices=_plants,
            default=PLANTS.names()[0],
        ),
        Field(
            "overshoot", "number", "Overshoot spec the gains are checked against, %", default=2.0
        ),
        _VEHICLE,
    )


GAINS_FIELDS = gains_fields()


def vehicle_fields(caps: Caps = CAPS) -> tuple[Field, ...]:
    """The fields of ``POST /vehicle`` (a parameter file's text)."""
    return (
        Field(
            "text",
            "text",
            "The parameter file (TOML), as text",
            required=True,
            max_length=caps.vehicle_text,
        ),
        Field(
            "name",
            "text",
            "The file's name, for messages and the runs' inputs (never opened)",
            default="uploaded.toml",
            max_length=200,
        ),
    )


VEHICLE_FIELDS = vehicle_fields()


def with_defaults(fields: tuple[Field, ...], given: dict[str, Any]) -> dict[str, Any]:
    """``given`` and every other field's default, as the library takes it (SI)."""
    out = dict(given)
    for f in fields:
        if f.name not in out and f.default is not None:
            value, bad = f.check(f.default)
            assert not bad, f"the default of {f.name} is out of its range"
            out[f.name] = value
    return out


# --- vehicles -----------------------------------------------------------------------------


def upload_setup(given: dict[str, Any]) -> Setup:
    """The set-up of an uploaded parameter file, checked by :func:`parse_setup`.

    Nothing is written anywhere and no path is opened: the text is parsed in memory. A
    problem is one :class:`ApiError` on ``text`` whose message names the file (as the
    client named it) and the key, as ``headingctl identify --vehicle FILE`` would.
    """
    name = given.get("name", "uploaded.toml")
    if not name.strip() or any(not c.isprintable() for c in name):
        raise ApiError([item("name", name, "a file name of printable characters")])
    text = given["text"]
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ApiError(
            [
                item(
                    "text",
                    f"<{len(text)} characters>",
                    "a TOML parameter file",
                    msg=f"{name}: malformed TOML: {e}",
                )
            ]
        ) from None
    try:
        return parse_setup(doc, source=name)
    except HeadingctlError as e:
        raise ApiError(
            [
                item(
                    "text",
                    getattr(e, "where", "") or f"<{len(text)} characters>",
                    "a valid parameter file (headingctl identify --template)",
                    msg=str(e).splitlines()[0],
                )
            ]
        ) from None


def friction_doc(setup: Setup) -> dict[str, Any]:
    """What the page says about μ: whether the plants take it, its value and a note."""
    value = getattr(setup.tires, "friction", None)
    if FRICTION_SUPPORTED:
        note = "μ of the tires; the μ g lines mark the largest lateral acceleration they give"
    else:
        note = (
            FRICTION_NOTE.split(";")[0] + ". The μ g lines mark μ = 0.9 (dry asphalt) for "
            "reference: the linear plants do not limit the lateral acceleration."
        )
    return {
        "supported": FRICTION_SUPPORTED,
        "value": value,
        "reference": 0.9 if value is None else value,
        "range": None if _FRICTION_RANGE is None else _FRICTION_RANGE.interval(),
        "note": note,
    }


def vehicle_doc(setup: Setup, vehicle_id: str | None) -> dict[str, Any]:
    """``GET /vehicle``: the vehicle, its identified figures and what the page offers."""
    a = setup.actuator
    return jsonable(
        {
            "id": vehicle_id,
            "source": setup.source,
            "uploaded": vehicle_id is not None,
            "summary": repr(setup),
            "identification": identify(setup).as_dict(),
            "inner_gain_critical": inner_gain_critical(a),
            "inner_gain_stability_limit": inner_gain_stability_limit(a),
            "friction": friction_doc(setup),
            "gravity": GRAVITY,
            "plants": [
                {"name": p.name, "description": getattr(p, "description", "")} for p in PLANTS
            ],
            "actuators": [
                {
                    "name": x.name,
                    "description": getattr(x, "description", ""),
                    "inner_loop": x.position is not None,
                }
                for x in ACTUATORS
            ],
            "setup": setup,
        }
    )


# --- simulate ---------------------------------------------------------------------------


def _with_friction(setup: Setup, given: dict[str, Any]) -> Setup:
    if "friction" not in given:
        return setup
    tires = dataclasses.replace(setup.tires, friction=given["friction"])  # type: ignore[call-arg]
    return dataclasses.replace(setup, tires=tires)


def simulate_runs(
    setup: Setup, given: dict[str, Any], caps: Caps = CAPS
) -> tuple[list[SimulationResult], list[Any], dict[str, Any]]:
    """The runs of a ``/simulate`` body: results, metrics and the ``inputs`` of ``--json``.

    The same records as ``headingctl simulate`` (its options with underscores), with the
    caps of :class:`Caps` on the length of each run.
    """
    check_rules(given, SIMULATE_RULES)
    g = with_defaults(SIMULATE_FIELDS, given)
    from ..paper import PAPER_RUNS

    combos = list(PAPER_RUNS) if g["compare"] else [(g["plant"], g["actuator"])]
    with library_errors(_SIMULATE_MAP):
        setup = _with_friction(setup, given)
        target = g["target_deg"]  # SI already (rad): its range is in degrees
        if g["reference"] == "ramp":
            ref = Reference.ramp(target, g["ramp_time"])
        else:
            ref = Reference.step(target)
        inner = given.get("inner_gain")
        ka = inner_gain_critical(setup.actuator) if inner is None else inner
        ctrl = CascadedP(kp=g["kp"], inner_gain=ka, yaw_rate_gain=g["yaw_rate_gain"])
        scenarios = [
            Scenario(
                setup=setup,
                speed=g["speed"],
                controller=ctrl,
                plant=p,
                actuator=a,
                reference=ref,
                duration=g["duration"],
                step=g["step"],
                sample_rate=given.get("sample_rate"),
            )
            for p, a in combos
        ]
    if len(scenarios) > caps.runs:
        raise ApiError(
            [
                item(
                    "compare",
                    True,
                    f"at most {caps.runs} runs per request",
                    msg=f"compare: {len(scenarios)} runs, above the web API's cap "
                    f"of {caps.runs} per request",
                )
            ]
        )
    steps = scenarios[0].grid()[1]
    if steps > caps.steps:
        msg = (
            f"duration / step = {steps}: must be at most {caps.steps} steps per run (the "
            "web API's cap): raise step or shorten duration"
        )
        raise ApiError(
            [
                item(f, given.get(f, g[f]), f"at most {caps.steps} steps per run", msg=msg)
                for f in ("duration", "step")
            ]
        )
    with library_errors(_SIMULATE_MAP):
        if any(ACTUATORS[a].position is not None for _, a in combos):
            warn_inner_loop(
                setup.actuator, ka, step=g["step"], sample_rate=given.get("sample_rate")
            )
        check_memory(scenarios)
        results = [simulate(sc) for sc in scenarios]
        metrics = [step_metrics(r, convention=g["settling"]) for r in results]
    inputs = {
        "vehicle": setup.source,
        "speed": g["speed"],
        "controller": ctrl.describe(),
        "inner_gain_rule": "critical damping (full motor model)" if inner is None else "given",
        "gains": "given",
        "reference": {"kind": ref.kind, "final_value": ref.final_value, "source": ref.source},
        "duration": g["duration"],
        "step": results[0].step,
        "sample_rate": given.get("sample_rate"),
        "deployment": None,  # the page simulates no deployment effects
        "settling_convention": g["settling"],
        "friction": setup.tires.friction,
        "tire_model": setup.tires.model.name,
        "speed_profile": None,
        "version": __version__,
    }
    return results, metrics, inputs


#: The signals of a run sent for the plots, with their units (SI).
PLOT_SIGNALS: tuple[tuple[str, str], ...] = (
    ("reference", "rad"),
    ("heading", "rad"),
    ("yaw_rate", "rad/s"),
    ("steering_command", "rad"),
    ("steering_angle", "rad"),
    ("steering_rate", "rad/s"),
    ("motor_voltage", "V"),
    ("motor_current", "A"),
    ("lateral_acceleration", "m/s^2"),
)

DECIMATION = (
    "at most {rows} rows: a run of more samples is cut into {half} equal "
    "buckets of consecutive samples, and each bucket gives two rows, at its first "
    "and its last sample time, holding each signal's minimum and maximum over the "
    "bucket in the order they occur (so every peak is kept in value, shifted in time "
    "by less than one bucket); values rounded to 6 significant digits of the "
    "signal's largest magnitude"
)


def _round(a: np.ndarray) -> np.ndarray:
    """``a`` to 6 significant digits of its largest finite magnitude (shorter JSON)."""
    finite = np.isfinite(a)
    if not finite.any():
        return a
    big = float(np.abs(a[finite]).max())
    if not 1e-200 < big < 1e200:
        return a
    return np.round(a, 5 - math.floor(math.log10(big)))


def decimate(time: np.ndarray, signals: dict[str, np.ndarray | None], rows: int) -> dict[str, Any]:
    """Signals for a plot: at most ``rows`` rows, every peak kept (see :data:`DECIMATION`).

    Parameters
    ----------
    time : ndarray [s], shape (n,)
    signals : dict of str to ndarray (n,) or None
        ``None`` (a signal the run does not have) stays ``None``.
    rows : int
        At least 2.

    Returns
    -------
    dict
        ``time`` and each signal as lists, ``samples`` (n) and ``rows``.
    """
    n = int(time.size)
    half = max(rows // 2, 1)
    if n <= rows:
        t, pick = time, (lambda a: a)
    else:
        m = -(-n // half)  # samples per bucket
        buckets = -(-n // m)
        pad = buckets * m - n
        starts = np.arange(buckets) * m
        ends = np.minimum(starts + m - 1, n - 1)
        t = np.column_stack([time[starts], time[ends]]).ravel()
        rows_ix = np.arange(buckets)

        def pick(a: np.ndarray) -> np.ndarray:
            b = np.concatenate([a, np.full(pad, a[-1])]).reshape(buckets, m)
            lo_i = _argext(b, np.argmin)
            hi_i = _argext(b, np.argmax)
            lo, hi = b[rows_ix, lo_i], b[rows_ix, hi_i]
            first = np.where(lo_i <= hi_i, lo, hi)
            second = np.where(lo_i <= hi_i, hi, lo)
            return np.column_stack([first, second]).ravel()

    out: dict[str, Any] = {"time": _plain(t), "samples": n, "rows": int(t.size)}
    for name, a in signals.items():
        out[name] = None if a is None else _plain(_round(pick(np.asarray(a, float))))
    return out


def _plain(a: np.ndarray) -> list[Any]:
    """A float array as a JSON list, ``None`` for a non-finite entry (fast: no walk per entry)."""
    finite = np.isfinite(a)
    if finite.all():
        return a.tolist()
    b = a.astype(object)
    b[~finite] = None
    return b.tolist()


def _argext(b: np.ndarray, how: Any) -> np.ndarray:
    """``how`` (argmin/argmax) along rows, a non-finite entry counting as an extreme."""
    bad = ~np.isfinite(b)
    ix = how(np.where(bad, 0.0, b), 1)
    if bad.any():  # a diverged run: show where it broke
        first_bad = np.argmax(bad, 1)
        ix = np.where(bad.any(1), first_bad, ix)
    return ix


def _signals(r: SimulationResult, rows: int) -> dict[str, Any]:
    doc = decimate(r.time, {name: getattr(r, name) for name, _ in PLOT_SIGNALS}, rows)
    doc["units"] = {"time": "s", **dict(PLOT_SIGNALS)}
    doc["decimation"] = DECIMATION.format(rows=rows, half=rows // 2)
    return doc


def simulate_doc(setup: Setup, given: dict[str, Any], caps: Caps = CAPS) -> dict[str, Any]:
    """``POST /simulate``: what ``simulate --json`` prints, with each run's ``signals``.

    One run: the metrics at the top level with ``plant``, ``actuator`` and ``inputs``;
    ``compare``: ``{"inputs": ..., "runs": [...]}``, as the command line.
    """
    results, metrics, inputs = simulate_runs(setup, given, caps)
    runs = [
        {
            **jsonable(run_record(r, m)),
            "signals": _signals(r, caps.plot_rows),
        }  # plain already: not walked again
        for r, m in zip(results, metrics, strict=True)
    ]
    inputs = jsonable(inputs)
    return (
        {"inputs": inputs, "runs": runs} if given.get("compare") else {**runs[0], "inputs": inputs}
    )


def csv_text(result: SimulationResult, block: int = 65_536) -> Iterator[str]:
    """The run as ``simulate --csv`` writes it (the same columns, rows and digits), in pieces.

    :meth:`SimulationResult.to_csv` writes a file; here nothing is written to disk, the
    text is produced a block of rows at a time.
    """
    cols = [
        (f"{name}_{unit.replace('/', '_per_').replace('^2', '2')}", getattr(result, name))
        for name, unit in result.CSV_COLUMNS
        if getattr(result, name) is not None
    ]
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow([c[0] for c in cols])
    for i in range(0, result.time.size, block):
        rows = np.column_stack([np.asarray(c[1][i : i + block], dtype=float) for c in cols])
        w.writerows(rows.tolist())  # repr of each float, as to_csv
        yield buf.getvalue()
        buf.seek(0)
        buf.truncate()
    rest = buf.getvalue()
    if rest:
        yield rest


# --- the time-optimal bound -----------------------------------------------------------------

#: Longest horizon of the bound [s]: it takes at most 2000 samples of 5 ms.
BOUND_HORIZON = 10.0
_BOUND_MAP: dict[str, str | tuple[str, ...]] = {
    "speed": "speed",
    "step": "target_deg",
    "plant": "plant",
    "horizon": "duration",
}


#: The angle limit of the bound "without" it [rad]: just below 90°, the largest it takes.
_NO_ANGLE_LIMIT = math.pi / 2 - 1e-3


@functools.lru_cache(maxsize=64)
def _bounds(setup: Setup, speed: float, step: float, plant: str, horizon: float) -> tuple[Any, Any]:
    """The bound, and the bound with the angle limit lifted (cached: no gain changes them)."""
    from ..design import setup_time_optimal_bound, time_optimal_bound

    b = setup_time_optimal_bound(setup, speed, step=step, plant=plant, horizon=horizon)
    free = time_optimal_bound(
        setup.bicycle,
        speed,
        step=step,
        steering_rate_limit=setup.actuator.max_steering_rate,
        steering_limit=_NO_ANGLE_LIMIT,
        plant=plant,
        horizon=horizon,
    )
    return b, free


def bound_doc(setup: Setup, given: dict[str, Any], caps: Caps = CAPS) -> dict[str, Any]:
    """``POST /bound``: the time-optimal bound, the limits that bind, its trajectory.

    The bound of :func:`~headingctl.design.setup_time_optimal_bound` with the actuator's
    steering-rate and angle limits, a 2 % band and the run's length as the horizon (at
    most :data:`BOUND_HORIZON`). A limit *binds* where lifting it would shorten the bound:
    the rate limit always does (the wheel cannot jump to an angle), the angle limit where
    the bound without it (the wheel free up to 90°) is shorter by at least one sample.
    """
    g = with_defaults(BOUND_FIELDS, given)
    horizon = min(float(g["duration"]), BOUND_HORIZON)
    with library_errors(_BOUND_MAP):
        b, free = _bounds(setup, float(g["speed"]), float(g["target_deg"]), g["plant"], horizon)
    doc: dict[str, Any] = {
        "time": b.time if b.feasible else None,
        "feasible": b.feasible,
        "dt": b.dt,
        "horizon": b.horizon,
        "band": b.band,
        "step": b.step,
        "speed": b.speed,
        "plant": b.plant,
        "steering_rate_limit": b.steering_rate_limit,
        "steering_limit": b.steering_limit,
        "without_angle_limit": free.time if free.feasible else None,
    }
    rho, dmax = b.steering_rate_limit / DEG, b.steering_limit / DEG
    if not b.feasible:
        doc["binding"] = {
            "limits": [],
            "text": (
                f"a {abs(b.step) / DEG:g}° step cannot settle within {b.horizon:g} s at "
                f"{b.speed:g} m/s, whatever the controller"
                + (
                    f" (without the ±{dmax:.4g}° angle limit it could, in {free.time:.4g} s)"
                    if free.feasible
                    else ""
                )
            ),
        }
        doc["trajectory"] = None
        return jsonable(doc)
    at_angle = bool(free.time <= b.time - b.dt * 0.5)
    peak = float(np.max(np.abs(b.steering_angle)))
    limits = ["steering rate"] + (["steering angle"] if at_angle else [])
    if at_angle:
        text = (
            f"the steering-rate limit ({rho:.4g}°/s) and the steering-angle limit "
            f"(±{dmax:.4g}°) both bind: without the angle limit the bound would be "
            f"{free.time:.4g} s"
        )
    else:
        text = (
            f"the steering-rate limit ({rho:.4g}°/s) binds; the angle limit (±{dmax:.4g}°) "
            f"does not (the angle peaks at {peak / DEG:.3g}°)"
        )
    rate = np.abs(b.steering_rate) >= b.steering_rate_limit * (1 - 1e-6)
    doc["binding"] = {
        "limits": limits,
        "text": text,
        "rate_share": float(rate.mean()) if rate.size else 0.0,
        "peak_steering_angle": peak,
    }
    doc = jsonable(doc)
    doc["trajectory"] = decimate(
        b.t, {"heading": b.heading, "steering_angle": b.steering_angle}, caps.plot_rows
    )
    return doc


# --- the inner loop ---------------------------------------------------------------------------

_INNER_MAP: dict[str, str | tuple[str, ...]] = {
    "damping": "inner_damping",
    "bandwidth": "inner_bandwidth",
    "inner_gain": "inner_gain",
}


def inner_doc_for(setup: Setup, given: dict[str, Any]) -> dict[str, Any]:
    """``POST /inner-loop``: K_a from a value or a target, and the inner loop's figures.

    A given ``inner_gain`` is reported as it is (``simulate`` takes any gain in its range,
    warning above the stability limit); a damping or a bandwidth is turned into the gain
    that gives it, as ``design --inner-damping`` / ``--inner-bandwidth``.
    """
    from ..report.design_page import inner_doc

    check_rules(given, (_INNER_RULE,))
    a = setup.actuator
    with library_errors(_INNER_MAP):
        if "inner_damping" in given:
            ka = inner_gain_for(a, damping=given["inner_damping"])
            rule = f"inner-loop damping {given['inner_damping']:g} (full motor model)"
        elif "inner_bandwidth" in given:
            ka = inner_gain_for(a, bandwidth=given["inner_bandwidth"])
            rule = f"inner-loop bandwidth {given['inner_bandwidth']:g} rad/s (full motor model)"
        elif "inner_gain" in given:
            ka, rule = given["inner_gain"], "given"
        else:
            ka, rule = (
                inner_gain_critical(a),
                "critical damping of the inner loop (full motor model)",
            )
        report = inner_loop_report(a, ka)
    return jsonable(
        {
            **inner_doc(report),
            "inner_gain_rule": rule,
            "stable": report.stable,
            "inner_gain_critical": inner_gain_critical(a),
        }
    )


# --- design --------------------------------------------------------------------------------


def _inner_rule(given: dict[str, Any]) -> str:
    if "inner_gain" in given:
        return "given"
    if "inner_damping" in given:
        return f"inner-loop damping {given['inner_damping']:g} (full motor model)"
    if "inner_bandwidth" in given:
        return f"inner-loop bandwidth {given['inner_bandwidth']:g} rad/s (full motor model)"
    return "critical damping of the inner loop (full motor model)"


def design_job(setup: Setup, given: dict[str, Any]) -> dict[str, Any]:
    """Check a ``/design`` body (every record the design builds, at once) and return the job.

    The job (plain, picklable values) is what the design worker runs
    (:func:`run_design_job`); everything that can be checked without designing is checked
    here, in the server, so that a bad value is answered at once.
    """
    from ..design import Cases, DesignSpec, resolve_inner_gain

    check_rules(given, (_INNER_RULE,))
    g = with_defaults(DESIGN_FIELDS, given)
    with library_errors(_DESIGN_MAP):
        spec = DesignSpec(
            overshoot_percent=g["overshoot"],
            duration=g["duration"],
            plant=g["plant"],
            # given: verified within that grip on the nonlinear plant (design --friction MU);
            # else the linear plant only (design --friction none), the plant the tuner runs
            friction=given.get("friction"),
        )
        cases = Cases(samples=g["samples"], seed=g["seed"])
        ka = resolve_inner_gain(
            setup,
            inner_gain=given.get("inner_gain"),
            inner_damping=given.get("inner_damping"),
            inner_bandwidth=given.get("inner_bandwidth"),
        )
    return {
        "setup": setup,
        "speeds": list(dict.fromkeys(g["speeds"])),
        "structure": g["structure"],
        "robust": g["robust"],
        "spec": {
            "overshoot_percent": spec.overshoot_percent,
            "duration": spec.duration,
            "plant": spec.plant,
            "friction": spec.friction,
        },
        "cases": {"samples": cases.samples, "seed": cases.seed},
        "inner_gain": ka,
        "inner_gain_rule": _inner_rule(given),
    }


def run_design_job(job: dict[str, Any]) -> dict[str, Any]:
    """Design at each speed of ``job`` (in the worker): what ``design --json`` prints."""
    from ..design import Cases, DesignSpec, design_at
    from ..report.design_page import inner_doc

    setup = job["setup"]
    spec = DesignSpec(**job["spec"])
    cases = Cases(**job["cases"])
    ka = job["inner_gain"]
    with library_errors(_DESIGN_MAP):
        designs = [
            design_at(
                setup,
                v,
                structure=job["structure"],
                spec=spec,
                inner_gain=ka,
                robust=job["robust"],
                robust_cases=cases,
            )
            for v in job["speeds"]
        ]
    from ..design.spec import design_inputs

    inputs = design_inputs(
        setup, spec, cases, ka, job["structure"], job["robust"], job["inner_gain_rule"]
    )
    inner = inner_loop_report(setup.actuator, ka)
    return jsonable(
        {
            "designs": [d.as_dict() for d in designs],
            "inner_loop": inner_doc(inner),
            "inputs": inputs,
        }
    )


# --- the gains as a schedule entry ------------------------------------------------------------

_GAINS_MAP: dict[str, str | tuple[str, ...]] = {
    "speed": "speed",
    "kp": "kp",
    "yaw_rate_gain": "yaw_rate_gain",
    "inner_gain": "inner_gain",
    "DesignSpec.overshoot_percent": "overshoot",
    "plant": "plant",
}


def gains_toml(setup: Setup, given: dict[str, Any]) -> tuple[str, float]:
    """``POST /gains.toml``: the gains as a one-point gain schedule, and the speed.

    The gains are verified as ``design`` verifies a design (a 20° step, 5 s at 1 ms, with
    the motor, on the plant given): the entry holds the settling time, the overshoot,
    whether they meet the overshoot spec and the time-optimal bound. The text is what
    :meth:`~headingctl.design.GainSchedule.to_toml` writes, so ``simulate --schedule``
    reads it (at that speed).
    """
    from ..design import DesignSpec, GainSchedule, setup_time_optimal_bound
    from ..models.bicycle import critical_speed

    g = with_defaults(GAINS_FIELDS, given)
    with library_errors(_GAINS_MAP):
        spec = DesignSpec(overshoot_percent=g["overshoot"], plant=g["plant"])
        ka = given.get("inner_gain", inner_gain_critical(setup.actuator))
        ctrl = CascadedP(kp=g["kp"], inner_gain=ka, yaw_rate_gain=g["yaw_rate_gain"])
        run = simulate(
            Scenario(
                setup=setup,
                speed=g["speed"],
                controller=ctrl,
                plant=spec.plant,
                reference=Reference.step(spec.step),
                duration=spec.duration,
                step=spec.sim_step,
            )
        )
        m = step_metrics(run, band=spec.band)
        bound = setup_time_optimal_bound(
            setup,
            g["speed"],
            step=spec.step,
            plant=spec.plant,
            band=spec.band,
            horizon=spec.duration,
        )
    meets = bool(
        m.stable
        and m.settled
        and m.overshoot_percent is not None
        and m.overshoot_percent <= spec.overshoot_percent + 1e-9
    )
    nan = math.nan
    vc = critical_speed(setup.bicycle)
    sched = GainSchedule(
        speeds=np.array([g["speed"]]),
        kp=np.array([g["kp"]]),
        yaw_rate_gain=np.array([g["yaw_rate_gain"]]),
        inner_gain=float(ka),
        structure="p-yawrate" if g["yaw_rate_gain"] else "p",
        meets_spec=np.array([meets]),
        settling_time=np.array(
            [m.settling_time if m.settled and m.settling_time is not None else nan]
        ),
        time_optimal_bound=np.array([bound.time if bound.feasible else nan]),
        overshoot_percent=np.array([nan if m.overshoot_percent is None else m.overshoot_percent]),
        critical_speed=vc if vc is not None and math.isfinite(vc) else None,
        info={
            "vehicle": setup.source,
            "overshoot_percent": spec.overshoot_percent,
            "band": spec.band,
            "step_deg": spec.step / DEG,
            "plant": spec.plant,
            "robust": False,
            "headingctl_version": __version__,
        },
    )
    return sched.to_toml(), float(g["speed"])

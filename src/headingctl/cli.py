"""Command-line edge: parses arguments, calls the library, prints the result.

No model logic lives here. Input errors, options that contradict each other and
files that cannot be read or written print one line on stderr and exit with
status 2; Ctrl-C prints "interrupted" and exits with 130; any other exception is
reported on one line as a bug in headingctl, exit 1 (``--debug`` shows the
traceback).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import math
import shlex
import sys
import traceback
import warnings
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from enum import StrEnum
from pathlib import Path
from typing import Annotated, Any

import numpy as np
import typer
from typer.core import TyperGroup

try:  # typer >= 0.20 carries its own copy of click
    from typer._click import exceptions as cx
    from typer._click.core import ParameterSource
    from typer._click.globals import get_current_context
except ImportError:  # pragma: no cover - older typer on the system click
    from click import exceptions as cx  # type: ignore[no-redef]
    from click import get_current_context  # type: ignore[no-redef]
    from click.core import ParameterSource  # type: ignore[no-redef]

from . import __version__, ranges
from .analysis.metrics import StepMetrics, step_metrics
from .control import CascadedP, inner_gain_critical, warn_inner_loop
from .errors import GripWarning, HeadingctlError, ParameterError
from .identify import identify as identify_setup
from .jsonio import jsonable
from .models import (
    dynamic_state_space,
    heading_tf,
    kinematic_heading_tf,
    motor_tf_full,
    motor_tf_reduced,
    yaw_rate_tf,
)
from .models.actuators import ACTUATORS
from .models.plants import PLANTS
from .numfmt import gain
from .paper import PAPER_RUNS, paper_setup
from .paramfile import load_setup, template
from .params import Setup
from .sim import Reference, Scenario, simulate
from .sim.engine import check_memory
from .trackers import TRACKERS
from .units import DEG, GRAVITY

#: ``ctx.meta`` keys: the command line as given, and whether --debug was given.
_ARGV, _DEBUG = "headingctl.argv", "headingctl.debug"


def _report_to() -> str:
    """Where bugs are reported: the package's issue-tracker URL, if its metadata has one."""
    try:
        from importlib.metadata import metadata

        for entry in metadata("headingctl").get_all("Project-URL") or []:
            label, _, url = entry.partition(",")
            if label.strip().lower() in {"issues", "bug tracker", "bugs", "tracker"}:
                return url.strip()
    except Exception:  # the guard itself must not fail
        pass
    return "the headingctl issue tracker"


def _last_guard(exc: BaseException, argv: list[str] | None, debug: bool) -> int:
    """One line on stderr for an exception no command handled; the exit status.

    Ctrl-C: "interrupted", 130. An input error or an OS error (a file that cannot be
    read or written): ``error: ...``, 2. Anything else is a bug in headingctl: one line
    saying so, with what to report and where, 1. ``--debug`` prints the traceback first.
    """
    if debug:
        traceback.print_exception(exc, file=sys.stderr)
    if isinstance(exc, KeyboardInterrupt):
        typer.echo("interrupted", err=True)
        return 130
    if isinstance(exc, HeadingctlError):
        typer.echo(
            f"error: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}", err=True
        )
        return 2
    if isinstance(exc, OSError):
        reason = exc.strerror or type(exc).__name__
        typer.echo(
            f"error: {exc.filename}: {reason}" if exc.filename is not None else f"error: {reason}",
            err=True,
        )
        return 2
    what = f"{type(exc).__name__}: {str(exc).splitlines()[0]}" if str(exc) else type(exc).__name__
    line = " ".join(shlex.quote(a) for a in ["headingctl", *(argv or [])])
    typer.echo(
        f"error: internal error, a bug in headingctl {__version__} ({what}); please "
        f"report it to {_report_to()} with the command line ({line}), the version and "
        "this message" + ("" if debug else "; --debug before the command shows the traceback"),
        err=True,
    )
    return 1


class _Commands(TyperGroup):
    """The command group: whatever a command leaves unhandled ends in :func:`_last_guard`.

    Here, not only in :func:`main`, because typer turns Ctrl-C into a silent exit 130
    before ``main`` could say anything.
    """

    def make_context(
        self, info_name: str | None, args: list[str], parent: Any = None, **extra: Any
    ) -> Any:
        argv = list(args)  # parsing consumes the list
        ctx = super().make_context(info_name, args, parent=parent, **extra)
        ctx.meta[_ARGV] = argv
        return ctx

    def invoke(self, ctx: Any) -> Any:
        try:
            return super().invoke(ctx)
        except (typer.Exit, typer.Abort, cx.ClickException):
            raise  # click's own flow: exits, usage errors
        except (Exception, KeyboardInterrupt) as e:
            raise typer.Exit(
                _last_guard(e, ctx.meta.get(_ARGV), ctx.meta.get(_DEBUG, False))
            ) from None


app = typer.Typer(
    cls=_Commands,
    help="headingctl: from workshop measurements to a verified heading-angle controller.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

VehicleOpt = Annotated[
    Path | None,
    # readable=False: the library reports an unreadable file itself, on one line
    typer.Option(
        "--vehicle",
        help="Parameter file (TOML); the paper's vehicle if omitted.",
        show_default=False,
        readable=False,
    ),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print machine-readable JSON (SI units).")]
# the gains and μ, as every command that runs a given controller takes them
KpOpt = Annotated[
    float | None,
    typer.Option(
        "--kp", help="Outer (heading) gain Kp, rad/rad (or give --schedule).", show_default=False
    ),
]
YawRateGainOpt = Annotated[
    float | None,
    typer.Option(
        "--yaw-rate-gain",
        help="Yaw-rate feedback Kr, rad per rad/s (default 0: the paper's P).",
        show_default=False,
    ),
]
FrictionOpt = Annotated[
    float | None,
    typer.Option(
        "--friction",
        help="Peak friction coefficient of tire and road, mu (default: the vehicle file's, "
        "else 0.9, dry asphalt).",
        show_default=False,
    ),
]


def _fail(message: str) -> None:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(2)


@contextmanager
def _user_errors(options: dict[str, str] | None = None) -> Iterator[None]:
    """Turn input errors into one line and exit 2; show each distinct warning once.

    ``options`` maps library field names to the command's options, so that an error
    names what the user typed (``--overshoot``, not ``DesignSpec.overshoot_percent``).
    """
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            yield
        except ParameterError as e:
            name = (options or {}).get(e.field)
            _fail(f"{name} = {e.value!r}: must be {e.allowed}" if name else str(e))
        except HeadingctlError as e:
            _fail(str(e))
        finally:
            seen: set[str] = set()
            for w in caught:
                text = str(w.message)
                if text not in seen:
                    seen.add(text)
                    typer.echo(f"warning: {text}", err=True)


def _given(ctx: Any, name: str) -> bool:
    """Whether the user gave option ``name`` (not its default)."""
    src = ctx.get_parameter_source(name)
    return src is not None and src not in (ParameterSource.DEFAULT, ParameterSource.DEFAULT_MAP)


def _flag(ctx: Any, name: str) -> str:
    """The option of parameter ``name`` as the user types it (``--reference-csv``)."""
    for p in ctx.command.params:
        if p.name == name:
            return max(p.opts, key=len)
    return name  # pragma: no cover - a rule naming no parameter is a bug in a table below


@dataclass(frozen=True, slots=True)
class _Excludes:
    """``option`` contradicts each of ``others``: the user may give it or them, not both."""

    option: str
    others: tuple[str, ...]
    why: str

    def violation(self, ctx: Any) -> str | None:
        if _given(ctx, self.option):
            for o in self.others:
                if _given(ctx, o):
                    return (
                        f"{_flag(ctx, self.option)} and {_flag(ctx, o)} cannot be used "
                        f"together: {self.why}"
                    )
        return None


@dataclass(frozen=True, slots=True)
class _OneOf:
    """At most one of ``options`` may be given."""

    options: tuple[str, ...]
    why: str

    def violation(self, ctx: Any) -> str | None:
        given = [_flag(ctx, o) for o in self.options if _given(ctx, o)]
        if len(given) > 1:
            return (
                f"give at most one of {', '.join(_flag(ctx, o) for o in self.options)} "
                f"(given: {' and '.join(given)}): {self.why}"
            )
        return None


@dataclass(frozen=True, slots=True)
class _Needs:
    """``option`` means something only with one of ``others`` (which must have ``value``,
    given or by default, when that is set)."""

    option: str
    others: tuple[str, ...]
    why: str
    value: str | None = None

    def violation(self, ctx: Any) -> str | None:
        if not _given(ctx, self.option):
            return None
        if self.value is None:
            if any(_given(ctx, o) for o in self.others):
                return None
            need = " or ".join(_flag(ctx, o) for o in self.others)
        else:
            (other,) = self.others
            if str(ctx.params.get(other)) == self.value:
                return None
            need = f"{_flag(ctx, other)} {self.value}"
        return f"{_flag(ctx, self.option)} applies only with {need}: {self.why}"


def _option_rules(*rules: _Excludes | _OneOf | _Needs) -> Callable[[Any], Any]:
    """Refuse, before the command runs, options that contradict each other or mean nothing.

    Each command declares its rules here, so that no option the user gave is silently
    ignored; whether an option was given (not defaulted) comes from click's
    ``Context.get_parameter_source``.
    """

    def decorate(command: Callable[..., Any]) -> Callable[..., Any]:
        @functools.wraps(command)
        def checked(*args: Any, **kwargs: Any) -> Any:
            ctx = get_current_context()
            for rule in rules:
                message = rule.violation(ctx)
                if message is not None:
                    _fail(message)
            return command(*args, **kwargs)

        return checked

    return decorate


_INNER_GAIN_RULE = _OneOf(
    ("inner_gain", "inner_damping", "inner_bandwidth"), "each of them sets the inner gain"
)


def _load(vehicle: Path | None) -> Setup:
    return paper_setup() if vehicle is None else load_setup(vehicle)


def _print_json(obj: Any) -> None:
    typer.echo(json.dumps(jsonable(obj), indent=2))


def _table(title: str, rows: list[tuple[str, str, str]]) -> str:
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len(r[1]) for r in rows)
    lines = [title, "-" * len(title)]
    lines += [f"  {a:<{w0}}  {b:>{w1}}  {c}".rstrip() for a, b, c in rows]
    return "\n".join(lines)


def _g(x: float | None, fmt: str = ".4g") -> str:
    """``format(x, fmt)``, or "n/a" padded to the same width."""
    if x is None:
        width = fmt.split(".")[0]
        return format("n/a", f">{width}") if width.isdigit() else "n/a"
    return format(x, fmt)


def _poly(p: np.ndarray) -> str:
    n = len(p) - 1
    terms = []
    for k, c in enumerate(p):
        power = n - k
        s = "" if power == 0 else ("s" if power == 1 else f"s^{power}")
        if c == 0:
            continue
        coef = f"{c:.6g}"
        terms.append(coef if not s else (s if coef == "1" else f"{coef} {s}"))
    return " + ".join(terms).replace("+ -", "- ") or "0"


def _tf(tf: Any) -> str:
    return f"({_poly(tf.num)}) / ({_poly(tf.den)})"


def _roots(r: np.ndarray) -> str:
    if r.size == 0:
        return "none"
    out = []
    for z in r:
        out.append(f"{z.real:.6g}" if abs(z.imag) < 1e-12 else f"{z.real:.6g}{z.imag:+.6g}j")
    return ", ".join(out)


def _first_run_in_background(command: Callable[..., Any]) -> Callable[..., Any]:
    """The interactive design commands do not wait for the fast batch kernel's compilation.

    A fast kernel not in numba's cache yet is compiled by a low-priority process of its own
    while the command runs its batches on the general kernel (the same results to rounding;
    see :func:`headingctl.sim.backends.fast.set_compile_policy`); on a terminal a note says
    so. ``sweep`` and ``reproduce`` compile it at once instead: a sweep's in-process and
    worker batches, and a report's figures, then come from one kernel bit for bit.
    """

    @functools.wraps(command)
    def run(*args: Any, **kwargs: Any) -> Any:
        from .sim.backends.fast import compile_policy

        def announce(line: str) -> None:  # on a terminal only, as the progress bars
            if sys.stderr.isatty():
                typer.echo(f"note: {line}", err=True)

        with compile_policy("background", announce):
            return command(*args, **kwargs)

    return run


@app.callback(invoke_without_command=True)
def _main(
    ctx: typer.Context,
    version: Annotated[bool, typer.Option("--version", help="Print the version and exit.")] = False,
    debug: Annotated[
        bool,
        typer.Option(
            "--debug", help="On an unexpected error, show the traceback (for a bug report)."
        ),
    ] = False,
) -> None:
    ctx.meta[_DEBUG] = debug
    if version:
        typer.echo(f"headingctl {__version__}")
        raise typer.Exit()


@app.command()
@_option_rules(
    _Excludes(
        "template_out", ("vehicle", "json_out"), "--template prints a template and reads no vehicle"
    )
)
def identify(
    vehicle: VehicleOpt = None,
    json_out: JsonOpt = False,
    template_out: Annotated[
        bool, typer.Option("--template", help="Print a commented parameter-file template.")
    ] = False,
) -> None:
    """Identification and derived figures: mass, CG, yaw inertia, tire stiffness, actuator."""
    if template_out:
        typer.echo(template(), nl=False)
        return
    with _user_errors():
        setup = _load(vehicle)
        ident = identify_setup(setup)
    if json_out:
        _print_json(ident.as_dict())
        return
    i = ident
    how = (
        "identified from corner masses (eqs. 21-24)"
        if i.identified_from_corner_masses
        else "as given"
    )
    typer.echo(f"vehicle: {setup.source}\n")
    rows = [
        ("mass", f"{i.mass:.1f}", "kg"),
        ("front axle mass", f"{i.front_axle_mass:.1f}", "kg"),
        ("rear axle mass", f"{i.rear_axle_mass:.1f}", "kg"),
        ("lf (CG to front axle)", f"{i.lf:.4f}", "m"),
        ("lr (CG to rear axle)", f"{i.lr:.4f}", "m"),
        ("wheelbase", f"{i.wheelbase:.4f}", "m"),
        ("yaw inertia Iz", f"{i.yaw_inertia:.1f}", "kg m^2"),
    ]
    rows += [
        (label, f"{x:.4f}", "m")
        for label, x in (("CG height", i.cg_height), ("vehicle width", i.width))
        if x is not None
    ]
    typer.echo(_table(f"Body ({how})", rows) + "\n")
    rows = [
        ("method used", i.stiffness_method, ""),
        ("cornering stiffness, front axle", f"{i.cornering_stiffness_front_axle:.0f}", "N/rad"),
        ("cornering stiffness, rear axle", f"{i.cornering_stiffness_rear_axle:.0f}", "N/rad"),
        ("Hewson contact patch length", _g(i.hewson_contact_patch_length), "m"),
        ("Hewson stiffness, per tire", _g(i.hewson_stiffness_per_tire, ".0f"), "N/rad"),
        (
            f"Hewson stiffness, per axle ({i.tires_per_axle} tires)",
            _g(i.hewson_stiffness_per_axle, ".0f"),
            "N/rad  (the paper's 132600 is per axle)",
        ),
        (
            "vertical-load stiffness, front axle",
            _g(i.vertical_load_stiffness_front_axle, ".0f"),
            "N/rad",
        ),
        (
            "vertical-load stiffness, rear axle",
            _g(i.vertical_load_stiffness_rear_axle, ".0f"),
            "N/rad",
        ),
    ]
    typer.echo(_table("Tires", rows) + "\n")
    tire = setup.tires.model
    shape = ", ".join(f"{k} {getattr(tire, k):g}" for k in type(tire).parameters())
    if not math.isfinite(tire.peak_force(i.friction, 1.0)):  # a model without a peak
        shape = "no grip limit in the model: mu Fz below is where it stops being valid"
    rows = [
        ("tire model", i.tire_model, f"({shape})" if shape else ""),
        ("friction coefficient mu", f"{i.friction:.3g}", ""),
        (
            "grip-limited lateral acceleration mu g",
            f"{i.max_lateral_acceleration:.3f}",
            f"m/s^2  ({i.friction:.3g} g)",
        ),
        (
            "peak lateral force mu Fz, front axle",
            f"{i.peak_lateral_force_front_axle:.0f}",
            "N  (static axle load)",
        ),
        (
            "peak lateral force mu Fz, rear axle",
            f"{i.peak_lateral_force_rear_axle:.0f}",
            "N  (static axle load)",
        ),
    ]
    typer.echo(_table("Grip", rows) + "\n")

    def grad(k: float | None) -> str:
        return "n/a" if k is None else f"{k:.4g} rad/(m/s^2) = {k * GRAVITY / DEG:.3f} deg/g"

    rows = [
        ("understeer gradient (used)", grad(i.understeer_gradient), f"({i.steer_character})"),
        ("understeer gradient, Hewson", grad(i.understeer_gradient_hewson), ""),
        ("understeer gradient, vertical load", grad(i.understeer_gradient_vertical_load), ""),
        ("critical speed", _g(i.critical_speed), "m/s" if i.critical_speed else "(no oversteer)"),
        (
            "characteristic speed",
            _g(i.characteristic_speed),
            "m/s" if i.characteristic_speed else "(no understeer)",
        ),
    ]
    typer.echo(_table("Handling", rows) + "\n")
    rows = [
        ("total gear ratio", f"{i.gear_ratio:.2f}", "motor rad per wheel rad"),
        ("electrical time constant L/R", f"{i.electrical_time_constant * 1e3:.4f}", "ms"),
        ("mechanical time constant", f"{i.mechanical_time_constant * 1e3:.4f}", "ms"),
        ("motor speed per volt", f"{i.motor_gain:.4g}", "rad/s/V"),
        (
            f"no-load speed at {i.voltage_limit:g} V",
            f"{i.no_load_speed * 60 / (2 * math.pi):.0f}",
            "rpm",
        ),
        ("max front-wheel steering rate", f"{i.max_steering_rate / DEG:.3f}", "deg/s"),
        ("steering limit", f"{i.steering_limit / DEG:.1f}", "deg"),
    ]
    typer.echo(_table("Steering actuator", rows))


@app.command()
def model(
    speed: Annotated[float, typer.Option("--speed", help="Longitudinal speed, m/s.")],
    vehicle: VehicleOpt = None,
    json_out: JsonOpt = False,
) -> None:
    """State space and transfer functions of the plant and actuator at one speed."""
    with _user_errors({"speed": "--speed"}):
        setup = _load(vehicle)
        p = setup.bicycle
        ss = dynamic_state_space(p, speed)
        g_r = yaw_rate_tf(p, speed)
        g_th = heading_tf(p, speed)
        g_kin = kinematic_heading_tf(p.wheelbase, speed)
        a = setup.actuator
        full, reduced = motor_tf_full(a), motor_tf_reduced(a)
    if json_out:
        _print_json(
            {
                "speed": speed,
                "state_space": ss.as_dict(),
                "yaw_rate_tf": g_r.as_dict(),
                "heading_tf": g_th.as_dict(),
                "kinematic_heading_tf": g_kin.as_dict(),
                "poles": ss.poles,
                "zeros": g_r.zeros,
                "actuator": {
                    "full_tf": full.as_dict(),
                    "reduced_tf": reduced.as_dict(),
                    "electrical_time_constant": a.electrical_time_constant,
                    "mechanical_time_constant": a.mechanical_time_constant,
                    "max_steering_rate": a.max_steering_rate,
                },
            }
        )
        return
    A, B = ss.A, ss.B
    typer.echo(f"vehicle: {setup.source}; speed {speed:g} m/s\n")
    typer.echo(
        "Dynamic bicycle model, states (v_y [m/s], r [rad/s]), input delta [rad]"
        " (eq. 14, corrected)"
    )
    for k in range(2):
        typer.echo(f"  [{A[k, 0]:12.6g} {A[k, 1]:12.6g}]   [{B[k, 0]:12.6g}]")
    typer.echo(f"\n  yaw rate / delta  G_r(s)     = {_tf(g_r)}   (eq. 15)")
    typer.echo(f"  heading / delta   G_theta(s) = {_tf(g_th)}   (eq. 16)")
    typer.echo(f"  poles (eigenvalues of A): {_roots(ss.poles)}; heading adds a pole at 0")
    typer.echo(f"  zero: {_roots(g_r.zeros)}")
    typer.echo(f"  kinematic heading / delta = {_tf(g_kin)}   (eq. 26, V/l)\n")
    typer.echo("Steering actuator, motor angle / voltage [rad/V]")
    typer.echo(f"  full (with L)     = {_tf(full)}   (eq. 19, corrected)")
    typer.echo(f"  reduced (L -> 0)  = {_tf(reduced)}   (eq. 20)")
    typer.echo(f"  front wheel: divide by the gear ratio {a.gear_ratio:.2f}")
    typer.echo(
        f"  electrical time constant {a.electrical_time_constant * 1e3:.4f} ms, "
        f"mechanical {a.mechanical_time_constant * 1e3:.4f} ms, "
        f"max steering rate {a.max_steering_rate / DEG:.3f} deg/s"
    )


#: The command line's --plant and --actuator: the registered blocks' names.
PlantChoice = StrEnum("PlantChoice", [(n, n) for n in PLANTS.names()])  # type: ignore[misc]
ActuatorChoice = StrEnum(
    "ActuatorChoice",  # type: ignore[misc]
    [(n, n) for n in ACTUATORS.names()],
)
_DYNAMIC, _MOTOR = PlantChoice("dynamic"), ActuatorChoice("motor")  # the defaults


class ReferenceChoice(StrEnum):
    step = "step"
    ramp = "ramp"


class SettlingChoice(StrEnum):
    target = "target"
    matlab = "matlab"


def _metric_rows(m: StepMetrics, max_rate: float | None) -> list[tuple[str, str, str]]:
    def f(x: float | None, scale: float = 1.0, fmt: str = ".4g") -> str:
        return "n/a" if x is None else format(x / scale, fmt)

    rate_note = "deg/s" + (f" (actuator limit {max_rate / DEG:.4g})" if max_rate else "")
    return [
        ("rise time (10-90 %)", f(m.rise_time), "s"),
        (f"settling time ({m.band * 100:g} % band, {m.convention})", f(m.settling_time), "s"),
        ("overshoot", f(m.overshoot_percent, fmt=".3g"), "%"),
        ("steady-state error", f(m.steady_state_error, DEG), "deg"),
        ("peak steering angle", f(m.peak_steering_angle, DEG), "deg"),
        (
            "peak steering rate",
            "jump" if m.peak_steering_rate is None and m.stable else f(m.peak_steering_rate, DEG),
            rate_note,
        ),
        ("peak |voltage|", f(m.peak_voltage), "V"),
        ("time at the voltage limit", f(m.voltage_saturated_fraction, 0.01, ".3g"), "% of the run"),
        (
            "time at the steering limit",
            f(m.steering_saturated_fraction, 0.01, ".3g"),
            "% of the run",
        ),
        ("peak current", f(m.peak_current), "A"),
        ("peak lateral acceleration", f(m.peak_lateral_acceleration), "m/s^2"),
        ("IAE", f(m.iae, DEG), "deg s"),
        (
            "stable / settled",
            f"{'yes' if m.stable else 'NO'} / {'yes' if m.settled else 'NO'}",
            m.reason,
        ),
    ]


def _check_output(
    path: Path | None, overwrite: bool, suffixes: tuple[str, ...] = (), option: str = ""
) -> None:
    """Refuse, before any work, an output file that cannot or may not be written."""
    from .fileio import check_output_file

    if path is not None:
        with _user_errors():
            check_output_file(path, overwrite=overwrite, option=option, suffixes=suffixes)


#: The digital controller as deployed (headingctl.control.deployment): its options.
_DIGITAL_ONLY = " (needs --sample-rate; in sweep, \\[loop] sample_rate)."
DelaySamplesOpt = Annotated[
    int | None,
    typer.Option(
        "--delay-samples",
        help="Computation delay of the digital controller, whole samples: "
        "the command of a sample acts N samples later" + _DIGITAL_ONLY,
        show_default=False,
    ),
]
QuantizeMotorAngleOpt = Annotated[
    float | None,
    typer.Option(
        "--quantize-motor-angle",
        help="Motor encoder step at the motor shaft, rad (2π/4096 = "
        "0.001534 for 12 bits)" + _DIGITAL_ONLY,
        show_default=False,
    ),
]
QuantizeHeadingOpt = Annotated[
    float | None,
    typer.Option(
        "--quantize-heading",
        help="Heading sensor step, rad" + _DIGITAL_ONLY,
        show_default=False,
    ),
]
NoiseHeadingOpt = Annotated[
    float | None,
    typer.Option(
        "--noise-heading",
        help="Heading sensor noise, rad rms, white Gaussian" + _DIGITAL_ONLY,
        show_default=False,
    ),
]
NoiseYawRateOpt = Annotated[
    float | None,
    typer.Option(
        "--noise-yaw-rate",
        help="Gyro noise, rad/s rms, white Gaussian" + _DIGITAL_ONLY,
        show_default=False,
    ),
]
NoiseSeedOpt = Annotated[
    int | None,
    typer.Option("--seed", help="Seed of the sensor noise (default 0).", show_default=False),
]
#: The deployment's effects, as parameter names (each is also a Deployment field).
_DEPLOYMENT = (
    "delay_samples",
    "quantize_motor_angle",
    "quantize_heading",
    "noise_heading",
    "noise_yaw_rate",
)
_DEPLOYMENT_FLAGS = {name: "--" + name.replace("_", "-") for name in _DEPLOYMENT}
#: A deployment's fields → their options (the seed of the noise among them).
_DEPLOYMENT_OPTIONS = {**_DEPLOYMENT_FLAGS, "seed": "--seed"}


def _given_values(**options: Any) -> dict[str, Any]:
    """The options the user gave (not None), by parameter name."""
    return {k: v for k, v in options.items() if v is not None}


def _deployment(given: dict[str, Any]) -> Any:
    """The Deployment of the deployment options given, or None if none is."""
    if not given:
        return None
    from .control.deployment import Deployment

    return Deployment(**given)


def _refuse_undeployable(
    given: dict[str, Any], sample_rate: float | None, actuator: str, config: Path
) -> None:
    """Refuse deployment options a sweep's loop cannot take, naming them (as simulate's
    rules do): they need a digital controller driving the motor."""
    flags = " and ".join(_DEPLOYMENT_OPTIONS[k] for k in given)
    verb = "applies" if len(given) == 1 else "apply"
    if sample_rate is None:
        _fail(
            f"{flags} {verb} only with a digital controller: give [loop] sample_rate in "
            f"{config} (a computation delay and quantised or noisy samples belong to a "
            "digital controller)"
        )
    if actuator != "motor":
        _fail(
            f'{flags} {verb} only with [loop] actuator = "motor" in {config}: the deployed '
            "controller drives the motor's voltage and reads its angle"
        )


#: Library field names → the simulate command's options, for error messages.
_SIMULATE_OPTIONS = {
    "speed": "--speed",
    "duration": "--duration",
    "step": "--step",
    "sample_rate": "--sample-rate",
    "target": "--target-deg",
    "ramp_time": "--ramp-time",
    "ramp rise time": "--ramp-time",
    "kp": "--kp",
    "inner_gain": "--inner-gain",
    "yaw_rate_gain": "--yaw-rate-gain",
    **_DEPLOYMENT_FLAGS,
    "seed": "--seed",
    "Tires.friction": "--friction",
    "acceleration": "--acceleration",
    "speed_csv": "--speed-csv",
    "speed_csv speed at 0 s": "--speed-csv (its speed at 0 s)",
}


def _csv_paths(path: Path, combos: list[tuple[str, str]]) -> list[Path]:
    """One CSV per run: the name as given for one run, NAME-<plant>-<actuator>.csv for several."""
    if len(combos) == 1:
        return [path]
    return [path.with_name(f"{path.stem}-{p}-{a}{path.suffix}") for p, a in combos]


@app.command("simulate")
@_option_rules(
    _Excludes(
        "reference_csv",
        ("reference", "target_deg", "ramp_time"),
        "the CSV file gives the whole reference",
    ),
    _Needs("ramp_time", ("reference",), "a step has no ramp", value="ramp"),
    _Excludes("schedule", ("kp", "yaw_rate_gain"), "the schedule gives the gains"),
    _Excludes("compare", ("plant", "actuator"), "--compare runs every plant with every actuator"),
    _Needs("inner_gain", ("actuator",), "the ideal actuator has no inner loop", value="motor"),
    _Needs("overwrite", ("csv_out", "plot"), "it lets them replace a file"),
    *(
        _Needs(
            o,
            ("sample_rate",),
            "a computation delay and quantised or noisy samples belong to a digital controller",
        )
        for o in (*_DEPLOYMENT, "seed")
    ),
    _Needs("seed", ("noise_heading", "noise_yaw_rate"), "the seed draws the sensor noise"),
    _Excludes(
        "compare",
        _DEPLOYMENT,
        "the deployed controller drives the motor, and --compare runs the ideal actuator too",
    ),
    *(
        _Needs(
            o,
            ("actuator",),
            "the deployed controller drives the motor's voltage and reads its angle",
            value="motor",
        )
        for o in _DEPLOYMENT
    ),
    _Excludes("acceleration", ("speed_csv",), "each gives the speed over the whole run"),
)
def simulate_cmd(
    speed: Annotated[float, typer.Option("--speed", help="Longitudinal speed, m/s.")],
    kp: KpOpt = None,
    schedule: Annotated[
        Path | None,
        typer.Option(
            "--schedule",
            help="Take Kp, Kr and Ka at --speed from a gain schedule (TOML, from "
            "headingctl schedule).",
            readable=False,
            show_default=False,
        ),
    ] = None,
    plant: Annotated[PlantChoice, typer.Option(help="Vehicle model.")] = _DYNAMIC,
    actuator: Annotated[
        ActuatorChoice,
        typer.Option(
            help="motor: DC motor with inductance; ideal: the wheel follows the command at once."
        ),
    ] = _MOTOR,
    inner_gain: Annotated[
        float | None,
        typer.Option(
            "--inner-gain",
            help="Inner gain Ka, V per rad of motor angle "
            "(default: critical damping of the inner loop).",
            show_default=False,
        ),
    ] = None,
    yaw_rate_gain: YawRateGainOpt = None,
    target_deg: Annotated[float, typer.Option("--target-deg", help="Heading step, deg.")] = 20.0,
    reference: Annotated[
        ReferenceChoice, typer.Option(help="step, or ramp to the target over --ramp-time.")
    ] = ReferenceChoice.step,
    ramp_time: Annotated[float, typer.Option("--ramp-time", help="Ramp duration, s.")] = 1.0,
    reference_csv: Annotated[
        Path | None,
        typer.Option(
            "--reference-csv",
            help="Reference series, CSV with columns time_s,heading_deg.",
            readable=False,
            show_default=False,
        ),
    ] = None,
    duration: Annotated[float, typer.Option(help="Simulated time, s.")] = 5.0,
    step: Annotated[float, typer.Option(help="Output resolution, s.")] = 1e-3,
    sample_rate: Annotated[
        float | None,
        typer.Option(
            "--sample-rate",
            help="Digital controller rate, Hz (zero-order hold) (default: continuous controller).",
            show_default=False,
        ),
    ] = None,
    settling: Annotated[
        SettlingChoice,
        typer.Option(
            help="Settling convention: band around the target, or around the final value "
            "(MATLAB stepinfo)."
        ),
    ] = SettlingChoice.target,
    compare: Annotated[
        bool,
        typer.Option("--compare", help="Run dynamic/kinematic x motor/ideal and overlay them."),
    ] = False,
    vehicle: VehicleOpt = None,
    json_out: JsonOpt = False,
    csv_out: Annotated[
        Path | None,
        typer.Option("--csv", help="Write the signals (SI) to this CSV file.", show_default=False),
    ] = None,
    plot: Annotated[
        Path | None,
        typer.Option(
            "--plot", help="Write a figure (PNG, SVG or PDF by suffix).", show_default=False
        ),
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Allow --csv/--plot to replace existing files.")
    ] = False,
    delay_samples: DelaySamplesOpt = None,
    quantize_motor_angle: QuantizeMotorAngleOpt = None,
    quantize_heading: QuantizeHeadingOpt = None,
    noise_heading: NoiseHeadingOpt = None,
    noise_yaw_rate: NoiseYawRateOpt = None,
    seed: NoiseSeedOpt = None,
    friction: FrictionOpt = None,
    acceleration: Annotated[
        float | None,
        typer.Option(
            "--acceleration",
            help="Constant longitudinal acceleration from --speed, m/s^2 (--plant nonlinear).",
            show_default=False,
        ),
    ] = None,
    speed_csv: Annotated[
        Path | None,
        typer.Option(
            "--speed-csv",
            help="Speed over the run, CSV with columns time_s,speed_m_per_s "
            "starting at --speed (--plant nonlinear).",
            readable=False,
            show_default=False,
        ),
    ] = None,
) -> None:
    """Simulate the double-loop heading controller and report step metrics."""
    given = {
        "delay_samples": delay_samples,
        "quantize_motor_angle": quantize_motor_angle,
        "quantize_heading": quantize_heading,
        "noise_heading": noise_heading,
        "noise_yaw_rate": noise_yaw_rate,
        "seed": seed,
    }
    from .analysis.grip import run_record, warn_grip
    from .sim.profile import SpeedProfile

    combos = list(PAPER_RUNS) if compare else [(plant.value, actuator.value)]
    csv_paths = _csv_paths(csv_out, combos) if csv_out is not None else []
    for p in csv_paths:
        _check_output(p, overwrite, option="--csv")
    _check_output(plot, overwrite, (".png", ".svg", ".pdf"), option="--plot")
    with _user_errors(_SIMULATE_OPTIONS):
        setup = _load(vehicle)
        if friction is not None:
            setup = replace(setup, tires=replace(setup.tires, friction=friction))
        profile = (
            SpeedProfile.constant_acceleration(acceleration)
            if acceleration is not None
            else SpeedProfile.from_csv(speed_csv)
            if speed_csv is not None
            else None
        )
        if reference_csv is not None:
            ref = Reference.from_csv(reference_csv)
        elif reference is ReferenceChoice.ramp:
            ref = Reference.ramp(target_deg * DEG, ramp_time)
        else:
            ref = Reference.step(target_deg * DEG)
        gain_source = "given"
        if schedule is not None:
            from .design import load_schedule

            sched = load_schedule(schedule)
            kp, yaw_rate_gain, inner_gain = sched.gains_for(speed, setup, inner_gain=inner_gain)
            gain_source = f"schedule {schedule}"
        elif kp is None:
            raise HeadingctlError("give the outer gain: --kp VALUE, or --schedule FILE")
        yaw_rate_gain = 0.0 if yaw_rate_gain is None else yaw_rate_gain
        ka = inner_gain_critical(setup.actuator) if inner_gain is None else inner_gain
        ctrl = CascadedP(kp=kp, inner_gain=ka, yaw_rate_gain=yaw_rate_gain)
        deployment = _deployment(_given_values(**given))
        scenarios = [
            Scenario(
                setup=setup,
                speed=speed,
                controller=ctrl,
                plant=p,
                actuator=a,
                reference=ref,
                duration=duration,
                step=step,
                sample_rate=sample_rate,
                speed_profile=profile,
            )
            for p, a in combos
        ]
        # warnings about the inputs only once the inputs are known to be valid
        if any(ACTUATORS[a].position is not None for _, a in combos):  # an inner loop
            warn_inner_loop(setup.actuator, ka, step=step, sample_rate=sample_rate)
        check_memory(scenarios)  # the results are kept together: refuse before the first
        if deployment is None:
            results = [simulate(sc) for sc in scenarios]
        else:
            from .sim.deployed import simulate_deployed

            results = [simulate_deployed(sc, deployment) for sc in scenarios]
        metrics = [step_metrics(r, convention=settling.value) for r in results]
        grips = [warn_grip(r) for r in results]  # a linear run beyond the grip warns
        for r, p in zip(results, csv_paths, strict=False):
            r.to_csv(p, overwrite=True)
        if plot is not None:
            from .plots import plot_responses, save_figure

            title = (
                f"{target_deg:g}° heading step, {speed:g} m/s, Kp = {gain(kp)}"
                + (f", Kr = {gain(yaw_rate_gain)} s" if yaw_rate_gain else "")
                + (", continuous" if sample_rate is None else f", digital, {sample_rate:g} Hz")
                + (
                    ""
                    if deployment is None or deployment.ideal
                    else "\n" + "; ".join(deployment.effects())
                )
            )
            save_figure(plot_responses(results, title=title), plot, overwrite=True)
    inputs = {
        "vehicle": setup.source,
        "speed": speed,
        "controller": ctrl.describe(),
        "inner_gain_rule": "critical damping (full motor model)"
        if inner_gain is None
        else ("schedule" if schedule is not None else "given"),
        "gains": gain_source,
        "reference": {"kind": ref.kind, "final_value": ref.final_value, "source": ref.source},
        "duration": duration,
        "step": results[0].step,
        "sample_rate": sample_rate,
        "deployment": None if deployment is None else deployment.describe(),
        "settling_convention": settling.value,
        "friction": setup.tires.friction,
        "tire_model": setup.tires.model.name,
        "speed_profile": None if profile is None else profile.describe(),
        "version": __version__,
    }
    if json_out:
        runs = [run_record(r, m, g) for r, m, g in zip(results, metrics, grips, strict=True)]
        _print_json({"inputs": inputs, "runs": runs} if compare else {**runs[0], "inputs": inputs})
        return
    ctl = (
        f"Kp = {kp:.4g}"
        + (f", Kr = {yaw_rate_gain:.4g} s" if yaw_rate_gain else "")
        + f", Ka = {ka:.4g} V/rad"
        + (" (default: critical damping of the inner loop)" if inner_gain is None else "")
        + (f"; from {gain_source}" if schedule is not None else "")
    )
    sem = (
        "continuous controller"
        if sample_rate is None
        else f"digital controller at {sample_rate:g} Hz (zero-order hold)"
    )
    if deployment is not None:
        sem += "; deployed: " + ("; ".join(deployment.effects()) or "ideal (no effect on)")
    typer.echo(
        f"vehicle: {setup.source}; {speed:g} m/s; {sem}\ncontroller: {ctl}\n"
        f"reference: {ref.kind} to {ref.final_value / DEG:g} deg; {duration:g} s at "
        f"{results[0].step * 1e3:.4g} ms\n"
    )
    for r, m, g in zip(results, metrics, grips, strict=True):
        # the motor's steering-rate limit, where the steering angle is the motor's
        lim = setup.actuator.max_steering_rate if r.motor_voltage is not None else None
        rows = _metric_rows(m, lim)
        rows.insert(
            -2,
            (
                "peak friction use |F_y|/(mu F_z)",
                f"{g.peak_friction_use_front_axle:.3g} / {g.peak_friction_use_rear_axle:.3g}",
                f"front / rear axle, mu {g.friction:g}"
                + (" (linear model's forces)" if g.estimated else ""),
            ),
        )
        typer.echo(_table(f"{r.scenario.plant} plant, {r.scenario.actuator} actuator", rows) + "\n")
    for path in [*csv_paths, plot]:
        if path is not None:
            typer.echo(f"wrote {path}")


@app.command()
def reproduce(
    out: Annotated[Path, typer.Option("--out", help="Folder for the report and data.")] = Path(
        "reproduction"
    ),
    vehicle: VehicleOpt = None,
    overwrite: Annotated[
        bool,
        typer.Option(
            "--overwrite", help="Replace files of the same names not written by headingctl."
        ),
    ] = False,
) -> None:
    """Reproduce the paper end to end: report.html, figures, results.json and traces."""
    from tqdm import tqdm

    from .report.html import check_reproduction_out, write_reproduction
    from .report.reproduce import reproduce as run_reproduction

    stages = ["identification", "models", "simulations", "gain scan", "claims", "figures", "report"]
    with _user_errors():
        setup = _load(vehicle)
        check_reproduction_out(out, overwrite=overwrite)  # before the stages, not after
        # on a terminal only (disable=None), as every command's progress bar
        with tqdm(
            total=len(stages),
            file=sys.stderr,
            desc="reproduce",
            unit="stage",
            bar_format="{desc}: {n}/{total} {bar} {postfix}",
            disable=None,
        ) as bar:

            def step(name: str) -> None:
                if bar.n < bar.total and name in stages and stages.index(name) > 0:
                    bar.update(1)
                bar.set_postfix_str(name)

            rep = run_reproduction(setup, progress=step)
            written = write_reproduction(rep, out, overwrite=overwrite, progress=step)
            bar.update(bar.total - bar.n)
    counts = {
        v: sum(c.verdict == v for c in rep.claims)
        for v in ("agrees", "differs", "cannot check", "not applicable")
    }
    typer.echo(
        f"{len(rep.claims)} claims: {counts['agrees']} agree, {counts['differs']} differ, "
        f"{counts['cannot check']} cannot be checked"
        + (
            f", {counts['not applicable']} not applicable to {setup.source} (not the "
            "paper's vehicle)"
            if counts["not applicable"]
            else ""
        )
    )
    typer.echo(f"wrote {len(written)} files to {out}/; open {out / 'report.html'}")


@app.command()
@_option_rules(
    _Needs("seed", ("noise_heading", "noise_yaw_rate"), "the seed draws the sensor noise"),
)
def sweep(
    config: Annotated[
        Path,
        typer.Option(
            "--config", help="Sweep config (TOML); see examples/sweep.toml.", readable=False
        ),
    ],
    out: Annotated[Path, typer.Option("--out", help="Result table (.parquet).")],
    workers: Annotated[
        int | None,
        typer.Option(
            "--workers",
            help="Run on a local Dask cluster with N worker processes.",
            show_default=False,
        ),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(
            "--scheduler",
            help="Run on an existing Dask cluster (tcp://HOST:PORT).",
            show_default=False,
        ),
    ] = None,
    resume: Annotated[
        bool,
        typer.Option(
            "--resume",
            help="Complete an interrupted run of the same inputs: compute only the missing chunks.",
        ),
    ] = False,
    overwrite: Annotated[
        bool,
        typer.Option(
            "--overwrite",
            help="Replace an existing result table (and --plot file), and discard "
            "the chunks of an unfinished run.",
        ),
    ] = False,
    force: Annotated[
        bool,
        typer.Option("--force", help="Run a sweep above the size cap (10^6 scenarios or 2 GiB)."),
    ] = False,
    plot: Annotated[
        Path | None,
        typer.Option(
            "--plot",
            help="Also draw settling-time and overshoot maps (PNG, SVG or PDF).",
            show_default=False,
        ),
    ] = None,
    axes: Annotated[
        str | None,
        typer.Option(
            "--axes",
            help="Two grid axes for the maps, e.g. speed,kp (default: the first two grid axes).",
            show_default=False,
        ),
    ] = None,
    delay_samples: DelaySamplesOpt = None,
    quantize_motor_angle: QuantizeMotorAngleOpt = None,
    quantize_heading: QuantizeHeadingOpt = None,
    noise_heading: NoiseHeadingOpt = None,
    noise_yaw_rate: NoiseYawRateOpt = None,
    seed: NoiseSeedOpt = None,
) -> None:
    """Sweep the loop over a grid and/or Monte Carlo draws; one row of metrics per scenario."""
    import shlex

    from tqdm import tqdm

    from .fileio import check_output_file
    from .sweep import SweepInterrupted, check_output, deploy, load_config, plan, run_sweep

    if workers is not None and workers < 1:
        _fail(f"--workers = {workers}: must be a whole number >= 1")
    if workers is not None and scheduler is not None:
        _fail("give either --workers or --scheduler, not both")
    if axes is not None and plot is None:
        _fail("--axes chooses the axes of --plot; give --plot too")
    if plot is not None and plot.resolve() == out.resolve():
        _fail(f"--plot {plot}: is the --out table; give another name")

    def again(with_resume: bool) -> str:
        cmd = ["headingctl", "sweep", "--config", str(config), "--out", str(out)]
        cmd += ["--workers", str(workers)] if workers is not None else []
        cmd += ["--scheduler", scheduler] if scheduler is not None else []
        cmd += ["--plot", str(plot)] if plot is not None else []
        cmd += ["--axes", axes] if axes is not None else []
        cmd += ["--force"] if force else []
        cmd += ["--overwrite"] if overwrite else []
        cmd += ["--resume"] if with_resume else []
        for name, value in deployed.items():
            cmd += [_DEPLOYMENT_OPTIONS[name], str(value)]
        return shlex.join(cmd)

    deployed = _given_values(
        delay_samples=delay_samples,
        quantize_motor_angle=quantize_motor_angle,
        quantize_heading=quantize_heading,
        noise_heading=noise_heading,
        noise_yaw_rate=noise_yaw_rate,
        seed=seed,
    )
    with _user_errors(_DEPLOYMENT_OPTIONS):
        deployment = _deployment(deployed)
    with _user_errors():
        try:
            check_output(out, overwrite=overwrite)
            if plot is not None:
                check_output_file(
                    plot, overwrite=overwrite, option="--plot", suffixes=(".png", ".svg", ".pdf")
                )
            cfg = load_config(config, force=force)
            if deployment is not None:
                _refuse_undeployable(deployed, cfg.sample_rate, cfg.actuator, config)
                cfg = deploy(cfg, deployment)
            if plot is not None and cfg.follow is not None:
                _fail(
                    f"--plot draws a step sweep's settling-time and overshoot maps; {config} is "
                    "a follow sweep ([follow]), which has neither: read its table instead"
                )
            names = _plot_axes(cfg, axes) if plot is not None else None
            scenarios = plan(cfg)
            bars: list[Any] = []  # the bar starts with the work, after every check

            def progress(done: int, total: int) -> None:
                if not bars:
                    bars.append(
                        tqdm(
                            total=total,
                            file=sys.stderr,
                            desc="sweep",
                            unit="scenario",
                            disable=None,
                        )
                    )  # on a terminal only
                bars[0].n = done
                bars[0].refresh()

            try:
                path = run_sweep(
                    scenarios,
                    out,
                    workers=workers,
                    scheduler=scheduler,
                    resume=resume,
                    overwrite=overwrite,
                    progress=progress,
                )
            finally:
                for bar in bars:
                    bar.close()
        except SweepInterrupted as e:
            if e.chunks_kept:
                typer.echo(
                    f"interrupted: {e.chunks_kept} of {e.chunks_total} chunks "
                    f"({e.scenarios_kept} of {e.scenarios_total} scenarios) are kept in "
                    f"{e.parts}; to complete the run: {again(True)}",
                    err=True,
                )
            else:
                typer.echo(
                    "interrupted: no chunk was finished, nothing was kept; to run "
                    f"again: {again(False)}",
                    err=True,
                )
            raise typer.Exit(130) from None
        except KeyboardInterrupt:
            typer.echo("interrupted before the sweep started; nothing was written", err=True)
            raise typer.Exit(130) from None
        if plot is not None:
            from .plots import write_sweep_maps

            assert names is not None
            write_sweep_maps(path, *names, plot)
    typer.echo(
        f"wrote {path}"
        + (f" and {plot}" if plot is not None else "")
        + (f"; deployed: {'; '.join(deployment.effects()) or 'ideal'}" if deployment else "")
    )


class PrecisionChoice(StrEnum):
    double = "double"
    float = "float"


#: Library field names → the export command's options, for error messages.
_EXPORT_OPTIONS = {
    "kp": "--kp",
    "yaw_rate_gain": "--yaw-rate-gain",
    "inner_gain": "--inner-gain",
    "sample_rate": "--sample-rate",
    "prefix": "--prefix",
}


@app.command("export")
@_option_rules(_Excludes("schedule", ("kp", "yaw_rate_gain"), "the schedule gives the gains"))
def export_cmd(
    out: Annotated[
        Path,
        typer.Option(
            "--out", help="Folder for the C header and source, README.md and the test vectors."
        ),
    ],
    sample_rate: Annotated[
        float, typer.Option("--sample-rate", help="The rate the controller is called at, Hz.")
    ],
    kp: KpOpt = None,
    yaw_rate_gain: YawRateGainOpt = None,
    schedule: Annotated[
        Path | None,
        typer.Option(
            "--schedule",
            help="Gain schedule (TOML, from headingctl schedule): the code "
            "interpolates it as simulate --schedule does.",
            readable=False,
            show_default=False,
        ),
    ] = None,
    inner_gain: Annotated[
        float | None,
        typer.Option(
            "--inner-gain",
            help="Inner gain Ka, V per rad of motor angle (default: critical "
            "damping, or the schedule's).",
            show_default=False,
        ),
    ] = None,
    vehicle: VehicleOpt = None,
    precision: Annotated[
        PrecisionChoice, typer.Option("--precision", help="The C code's arithmetic.")
    ] = PrecisionChoice.double,
    prefix: Annotated[
        str, typer.Option("--prefix", help="Prefix of the C names and the files.")
    ] = "headingctl",
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace files of the same names in --out.")
    ] = False,
) -> None:
    """Write the controller as C99 (header, source), with its wiring README and test vectors."""
    from .control.streaming import StreamingController
    from .export import export_controller
    from .export.files import check_export_out, footprint_lines

    argv = get_current_context().meta.get(_ARGV) or []
    with _user_errors(_EXPORT_OPTIONS):
        check_export_out(out, prefix=prefix, overwrite=overwrite)  # before any work
        setup = _load(vehicle)
        if schedule is not None:
            ctrl = StreamingController.from_schedule(
                schedule, setup, sample_rate=sample_rate, inner_gain=inner_gain
            )
            gains = f"gain schedule {schedule}"
        elif kp is None:
            raise HeadingctlError("give the outer gain: --kp VALUE, or --schedule FILE")
        else:
            ctrl = StreamingController.from_gains(
                setup,
                kp=kp,
                yaw_rate_gain=0.0 if yaw_rate_gain is None else yaw_rate_gain,
                inner_gain=inner_gain,
                sample_rate=sample_rate,
            )
            g = ctrl.gains_at(1.0)
            gains = (
                f"Kp = {gain(g['kp'])}"
                + (f", Kr = {gain(g['yaw_rate_gain'])} s" if g["yaw_rate_gain"] else "")
                + f", Ka = {gain(g['inner_gain'])} V/rad"
            )
        result = export_controller(
            ctrl,
            out,
            precision=precision.value,
            prefix=prefix,
            overwrite=overwrite,
            command=shlex.join(["headingctl", *argv]) if argv else None,
        )
    typer.echo(f"vehicle: {setup.source}; {gains}; {sample_rate:g} Hz; {precision.value}")
    typer.echo("\n".join(footprint_lines(result, precision.value)))
    tol = result.max_tolerance
    typer.echo(
        f"- test vectors: {result.vectors} rows, tolerance up to "
        f"{tol['motor_voltage']:.2g} V and {tol['steering_command']:.2g} rad"
    )
    typer.echo(
        f"wrote {len(result.files)} files to {out}/: " + ", ".join(p.name for p in result.files)
    )


class StructureChoice(StrEnum):
    p = "p"
    p_yawrate = "p-yawrate"


OvershootOpt = Annotated[
    float, typer.Option("--overshoot", help="Largest overshoot allowed, % (2 % settling band).")
]
StructureOpt = Annotated[
    StructureChoice,
    typer.Option(
        "--structure", help="p: the paper's P on heading; p-yawrate: P plus yaw-rate feedback."
    ),
]
RobustOpt = Annotated[
    bool,
    typer.Option(
        "--robust",
        help="Design for the worst case of the stiffness (±30 %), mass and inertia "
        "(±10 %) cases instead of the nominal vehicle.",
    ),
]
InnerGainOpt = Annotated[
    float | None,
    typer.Option(
        "--inner-gain", help="Inner gain Ka, V per rad of motor angle.", show_default=False
    ),
]
InnerDampingOpt = Annotated[
    float | None,
    typer.Option(
        "--inner-damping",
        help="Choose Ka for this damping of the inner loop (full motor "
        "model) (default: 1, critical damping).",
        show_default=False,
    ),
]
InnerBandwidthOpt = Annotated[
    float | None,
    typer.Option(
        "--inner-bandwidth",
        help="Choose Ka for this inner-loop bandwidth, rad/s.",
        show_default=False,
    ),
]
SamplesOpt = Annotated[
    int,
    typer.Option(
        "--samples",
        help="Monte Carlo samples of the robustness check (besides the nominal "
        "case and the 16 corners).",
    ),
]
SeedOpt = Annotated[int, typer.Option("--seed", help="Seed of the Monte Carlo samples.")]
DesignFrictionOpt = Annotated[
    str | None,
    typer.Option(
        "--friction",
        metavar="MU|none",
        help="Peak friction coefficient of tire and road the designs must stay within, mu "
        "(default: the vehicle file's \\[tires] friction, else 0.9): every design is verified "
        "on the nonlinear plant; 'none': the linear plant only, as before.",
        show_default=False,
    ),
]
FrictionRangeOpt = Annotated[
    str | None,
    typer.Option(
        "--friction-range",
        metavar="LO:HI",
        help="With --robust: mu from LO to HI in the robustness box (e.g. 0.6:1.0).",
        show_default=False,
    ),
]
_FRICTION_RULES = (
    _Needs(
        "friction_range",
        ("robust",),
        "the friction range is part of the uncertainty --robust designs for",
    ),
)


def _design_friction(text: str | None, setup: Setup) -> float | None:
    """--friction: μ (default the set-up's), or None for 'none'."""
    if text is None:
        return float(setup.tires.friction)
    if text.strip().lower() == "none":
        return None
    try:
        mu = float(text)
    except ValueError:
        raise HeadingctlError(
            f"--friction = {text!r}: must be a friction coefficient "
            f"{ranges.FRICTION.interval()} or none"
        ) from None
    ranges.FRICTION.check("--friction", mu)
    return mu


def _friction_range(text: str | None, mu: float | None) -> tuple[float, float] | None:
    """--friction-range LO:HI, LO <= HI, both in the friction coefficient's range."""
    if text is None:
        return None
    if mu is None:
        raise HeadingctlError(
            f"--friction-range {text!r} and --friction none cannot be used together: a "
            "friction range needs the nonlinear plant, which --friction none leaves out"
        )
    allowed = f"LO:HI with {ranges.FRICTION.interval()} for each and LO <= HI, e.g. 0.6:1.0"
    try:
        lo, hi = (float(x) for x in text.split(":"))
    except ValueError:
        raise HeadingctlError(f"--friction-range = {text!r}: must be {allowed}") from None
    if not all(ranges.FRICTION.contains(x) for x in (lo, hi)) or lo > hi:
        raise HeadingctlError(f"--friction-range = {text!r}: must be {allowed}")
    return lo, hi


def _inner_rule(inner_gain: float | None, damping: float | None, bandwidth: float | None) -> str:
    if inner_gain is not None:
        return "given"
    if damping is not None:
        return f"inner-loop damping {damping:g} (full motor model)"
    if bandwidth is not None:
        return f"inner-loop bandwidth {bandwidth:g} rad/s (full motor model)"
    return "critical damping of the inner loop (full motor model)"


#: Library field names → the design and schedule commands' options, for error messages.
_DESIGN_OPTIONS = {
    "DesignSpec.overshoot_percent": "--overshoot",
    "Cases.samples": "--samples",
    "Cases.seed": "--seed",
    "damping": "--inner-damping",
    "bandwidth": "--inner-bandwidth",
    "inner_gain": "--inner-gain",
    "DesignSpec.duration": "--duration",
    "speed": "--speeds",
    "plant": "--plant",
    "inner gain": "--inner-gain / --inner-damping / --inner-bandwidth",
    "DesignSpec.friction": "--friction",
    "sample_rate": "--sample-rate",
    **_DEPLOYMENT_FLAGS,
}

#: Why design takes the deployment's options only with --robust.
_DESIGN_DEPLOYED = (
    "the deployed controller is checked over the robustness cases of --robust (the "
    "search runs the continuous controller)"
)


def _design_deployed(sample_rate: float | None, seed: int, **effects: Any) -> Any:
    """The robust verification's digital controller as deployed (None: continuous); the
    noise is seeded by --seed, as the Monte Carlo cases are."""
    if sample_rate is None:
        return None
    from .design.robust import DeployedCheck

    given = _given_values(**effects)
    return DeployedCheck(sample_rate=sample_rate, deployment=_deployment({**given, "seed": seed}))


DurationOpt = Annotated[
    float,
    typer.Option(
        "--duration",
        help="Length of each verification run (20° step, 1 ms resolution), s; a "
        "design must settle within it.",
    ),
]


@app.command("design")
@_option_rules(
    _INNER_GAIN_RULE,
    _Needs("overwrite", ("out",), "it lets --out replace a page's files"),
    *_FRICTION_RULES,
    *(_Needs(o, ("robust",), _DESIGN_DEPLOYED) for o in (*_DEPLOYMENT, "sample_rate")),
    *(
        _Needs(
            o,
            ("sample_rate",),
            "a computation delay and quantised or noisy samples belong to a digital controller",
        )
        for o in _DEPLOYMENT
    ),
    _Needs("uncertainty", ("robust",), "it is the uncertainty box of --robust"),
)
@_first_run_in_background
def design_cmd(
    speeds: Annotated[
        list[float],
        typer.Option("--speeds", help="Speeds to design for, m/s (e.g. --speeds 4 10 20)."),
    ],
    overshoot: OvershootOpt = 2.0,
    structure: StructureOpt = StructureChoice.p_yawrate,
    robust: RobustOpt = False,
    inner_gain: InnerGainOpt = None,
    inner_damping: InnerDampingOpt = None,
    inner_bandwidth: InnerBandwidthOpt = None,
    samples: SamplesOpt = 200,
    seed: SeedOpt = 0,
    duration: DurationOpt = 5.0,
    plant: Annotated[
        PlantChoice,
        typer.Option(
            help="Linear vehicle model the design is searched on (always with the motor; "
            "verified on the nonlinear plant unless --friction none)."
        ),
    ] = _DYNAMIC,
    friction: DesignFrictionOpt = None,
    friction_range: FrictionRangeOpt = None,
    vehicle: VehicleOpt = None,
    uncertainty: Annotated[
        Path | None,
        typer.Option(
            "--uncertainty",
            help="With --robust: take the axle stiffnesses' uncertainty from a fit "
            "(fit.json of headingctl fit --out, or its --json) instead of ±30 %.",
            readable=False,
            show_default=False,
        ),
    ] = None,
    json_out: JsonOpt = False,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out", help="Folder for the plots and a short HTML page.", show_default=False
        ),
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace files of the same names in --out.")
    ] = False,
    sample_rate: Annotated[
        float | None,
        typer.Option(
            "--sample-rate",
            help="With --robust: verify the design over the robustness cases with the "
            "digital controller at this rate, Hz, as deployed with the options below "
            "(the search runs the continuous controller).",
            show_default=False,
        ),
    ] = None,
    delay_samples: DelaySamplesOpt = None,
    quantize_motor_angle: QuantizeMotorAngleOpt = None,
    quantize_heading: QuantizeHeadingOpt = None,
    noise_heading: NoiseHeadingOpt = None,
    noise_yaw_rate: NoiseYawRateOpt = None,
) -> None:
    """Design the controller to a spec at each speed; report it against the time-optimal bound."""
    from .control.inner import inner_loop_report
    from .design import Cases, DesignSpec, design_at, resolve_inner_gain
    from .design.search import combined_robustness_note

    with _user_errors(_DESIGN_OPTIONS):
        setup = _load(vehicle)
        mu = _design_friction(friction, setup)
        spec = DesignSpec(
            overshoot_percent=overshoot, duration=duration, plant=plant.value, friction=mu
        )
        fr = _friction_range(friction_range, mu)
        if uncertainty is not None:
            from .design.robust import cases_from_fit

            cases = cases_from_fit(uncertainty, setup, samples=samples, seed=seed)
            cases = dataclasses.replace(cases, friction_range=fr)
        else:
            cases = Cases(samples=samples, seed=seed, friction_range=fr)
        speeds = list(dict.fromkeys(speeds))  # each speed once, in the order given
        ka = resolve_inner_gain(
            setup,
            inner_gain=inner_gain,
            inner_damping=inner_damping,
            inner_bandwidth=inner_bandwidth,
        )
        deployed = _design_deployed(
            sample_rate,
            seed,
            delay_samples=delay_samples,
            quantize_motor_angle=quantize_motor_angle,
            quantize_heading=quantize_heading,
            noise_heading=noise_heading,
            noise_yaw_rate=noise_yaw_rate,
        )
        if out is not None:
            from .report.design_page import check_design_out

            check_design_out(out, overwrite=overwrite, speeds=speeds)
        inner = inner_loop_report(setup.actuator, ka)
        designs = []
        with _progress(len(speeds), "design", "speed", json_out=json_out) as bar:
            for v in speeds:
                bar.set_postfix_str(f"{v:g} m/s")
                designs.append(
                    design_at(
                        setup,
                        v,
                        structure=structure.value,
                        spec=spec,
                        inner_gain=ka,
                        robust=robust,
                        robust_cases=cases,
                        deployed=deployed,
                    )
                )
                bar.update(1)
        from .design.spec import design_inputs

        inputs = design_inputs(
            setup,
            spec,
            cases,
            ka,
            structure.value,
            robust,
            _inner_rule(inner_gain, inner_damping, inner_bandwidth),
            deployed,
        )
        if mu is None:  # the linear plant only: say where a design needs more grip
            from .analysis.grip import warn_grip

            for d in designs:
                warn_grip(
                    d.result,
                    hint="design with --friction MU to stay within the grip",
                    what=f"the {d.speed:g} m/s design: ",
                )
        written: list[Path] = []
        if out is not None:
            from .report.design_page import write_design_page

            written = write_design_page(designs, setup, inner, inputs, out)
    if json_out:
        from .report.design_page import inner_doc

        _print_json(
            {
                "designs": [d.as_dict() for d in designs],
                "inner_loop": inner_doc(inner),
                "inputs": inputs,
            }
        )
        return
    typer.echo(
        f"vehicle: {setup.source}; structure {structure.value}; overshoot <= "
        f"{overshoot:g} %, 2 % band, {spec.step / DEG:g} deg step, {spec.plant} plant "
        "with the motor" + ("; robust (worst case)" if robust else "")
    )
    typer.echo(_grip_line(spec, setup, cases))
    typer.echo(
        f"inner loop: Ka = {ka:.4g} V/rad ({inputs['inner_gain_rule']}); stable for "
        f"0 < Ka < {inner.stable_range[1]:.4g} V/rad; gain margin "
        f"{inner.gain_margin_db:.1f} dB, "
        f"phase margin {inner.phase_margin:.1f} deg, bandwidth "
        f"{inner.bandwidth:.1f} rad/s\n"
    )
    head = (
        f"{'V m/s':>6} {'Kp':>8} {'Kr s':>7} {'Ts s':>7} {'OS %':>6} {'peak deg':>8} "
        f"{'rate deg/s':>10} {'bound s':>8} {'ratio':>6} {'a_y g':>6} {'use f/r':>9} "
        f"{'binds':>14}"
    )
    if designs and designs[0].robust is not None:
        head += f" {'worst Ts':>8} {'worst OS':>8} {'meet':>5} {'stable':>6}"
    typer.echo(head)
    for d in designs:
        r = d.robust
        rd = r.as_dict() if r is not None else {}
        typer.echo(
            f"{d.speed:6.3g} {gain(d.kp):>8} {gain(d.yaw_rate_gain):>7}"
            f" {_g(d.settling_time, '7.3f')} {_g(d.overshoot_percent, '6.2f')}"
            f" {_g(_deg(d.peak_steering_angle), '8.2f')}"
            f" {_g(_deg(d.peak_steering_rate), '10.2f')} {d.time_optimal_bound:8.3f}"
            f" {_g(d.bound_ratio, '6.3f')} {_grip_cells(d)} {d.binding_limit:>14}"
            + (
                f" {_g(rd['worst_settling_time'], '8.3f')}"
                f" {_g(rd['worst_overshoot_percent'], '8.2f')}"
                f" {r.share_meeting_spec:5.0%} {r.share_stable:6.0%}"
                if r is not None
                else ""
            )
        )
    if designs and designs[0].robust is not None:
        typer.echo(
            f"\nworst / meet / stable: over {designs[0].robust.cases} cases (nominal, "
            f"16 corners of ±{cases.front_stiffness:.1%} front and "
            f"±{cases.rear_stiffness:.1%} rear axle stiffness"
            + (f" (from {cases.source})" if uncertainty is not None else "")
            + f" and ±{cases.mass:.0%} mass and ±{cases.yaw_inertia:.0%} yaw inertia, "
            f"{samples} samples of seed {seed}); worst 'n/a': some case is unstable or "
            "does not settle"
            + (
                f"; each case run with {deployed} (the search ran the continuous controller)"
                if deployed is not None
                else ""
            )
        )
    for d in designs:
        if d.note:
            typer.echo(f"note: {d.note}")
        if d.robust is not None and d.robust.above_critical_speed:
            typer.echo(
                f"note: at {d.speed:g} m/s, {d.robust.above_critical_speed} of the "
                f"{d.robust.cases} cases are at or above their critical speed"
            )
    rnote = combined_robustness_note(designs)
    if rnote:
        typer.echo(f"note: {rnote}")
    for pth in written[:1]:
        typer.echo(f"\nwrote {len(written)} files to {out}/; open {pth}")


def _grip_line(spec: Any, setup: Setup, cases: Any) -> str:
    """The design's grip: μ, what it is verified on and the grip criterion."""
    from .design.spec import GRIP_SATURATED_SHARE

    if spec.friction is None:
        return (
            "grip: not verified (--friction none): linear plant only; a_y g and use f/r are "
            f"the linear model's estimates at the vehicle's mu {setup.tires.friction:g}"
        )
    fr = cases.friction_range
    return (
        f"grip: mu {spec.friction:g} ({setup.tires.model.name} tires); searched on the "
        f"{spec.plant} plant, refined and verified on the nonlinear plant: peak a_y <= mu g "
        f"and no axle saturated for more than {GRIP_SATURATED_SHARE:.0%} of the run; the bound "
        "is the grip-aware one" + ("" if fr is None else f"; robustness box mu {fr[0]:g}-{fr[1]:g}")
    )


def _grip_cells(d: Any) -> str:
    """Peak lateral acceleration [g] and the axles' peak friction use, as the table shows them."""
    ay = None if d.peak_lateral_acceleration is None else d.peak_lateral_acceleration / GRAVITY
    f, r = d.peak_friction_use_front_axle, d.peak_friction_use_rear_axle
    use = "n/a" if f is None or r is None else f"{f:.2f}/{r:.2f}"
    return f"{_g(ay, '6.3f')} {use:>9}"


def _progress(total: int, desc: str, unit: str, *, json_out: bool = False) -> Any:
    """The progress bar of design and schedule, on stderr (reproduce's and sweep's follow the
    same rule).

    Shown only when stderr is a terminal (``disable=None``), so logs and pipes get no
    control characters, and never with ``--json``, whose reader wants the document
    alone. ``leave=False``: the bar is wiped when done and the results stand alone.
    """
    from tqdm import tqdm

    return tqdm(
        total=total,
        file=sys.stderr,
        desc=desc,
        unit=unit,
        leave=False,
        disable=True if json_out else None,
    )


def _deg(x: float | None) -> float | None:
    return None if x is None else x / DEG


def _speed_range(text: str) -> tuple[float, float]:
    try:
        a, b = (float(x) for x in text.split(":"))
    except ValueError:
        raise HeadingctlError(f"--speed-range {text!r}: give LOW:HIGH in m/s, e.g. 2:25") from None
    if not (math.isfinite(a) and math.isfinite(b) and 0 < a < b <= 100):
        raise HeadingctlError(f"--speed-range {text!r}: must satisfy 0 < LOW < HIGH <= 100 m/s")
    return a, b


@app.command("schedule")
@_option_rules(_INNER_GAIN_RULE, *_FRICTION_RULES)
@_first_run_in_background
def schedule_cmd(
    speed_range: Annotated[str, typer.Option("--speed-range", help="LOW:HIGH, m/s.")] = "2:25",
    points: Annotated[int, typer.Option("--points", help="Design speeds in the range.")] = 24,
    out: Annotated[Path, typer.Option("--out", help="Schedule file (TOML).")] = Path(
        "schedule.toml"
    ),
    overshoot: OvershootOpt = 2.0,
    structure: StructureOpt = StructureChoice.p_yawrate,
    robust: RobustOpt = False,
    inner_gain: InnerGainOpt = None,
    inner_damping: InnerDampingOpt = None,
    inner_bandwidth: InnerBandwidthOpt = None,
    friction: DesignFrictionOpt = None,
    friction_range: FrictionRangeOpt = None,
    vehicle: VehicleOpt = None,
    plot: Annotated[
        Path | None,
        typer.Option(
            "--plot",
            help="Also draw the gains, settling times and midpoint checks against speed "
            "(PNG, SVG or PDF).",
            show_default=False,
        ),
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace --out (and --plot).")
    ] = False,
) -> None:
    """Design at speeds over a range and save the gain schedule (TOML) for simulate --schedule."""
    from .design import Cases, DesignSpec, build_schedule, resolve_inner_gain

    with _user_errors(_DESIGN_OPTIONS):
        lo, hi = _speed_range(speed_range)
        if points < 2 or points > 1000:
            raise HeadingctlError(f"--points = {points}: must be a whole number in [2, 1000]")
        _check_output(out, overwrite, (".toml",), option="--out")
        _check_output(plot, overwrite, (".png", ".svg", ".pdf"), option="--plot")
        setup = _load(vehicle)
        ka = resolve_inner_gain(
            setup,
            inner_gain=inner_gain,
            inner_damping=inner_damping,
            inner_bandwidth=inner_bandwidth,
        )
        mu = _design_friction(friction, setup)
        spec = DesignSpec(overshoot_percent=overshoot, friction=mu)
        fr = _friction_range(friction_range, mu)
        speeds = np.linspace(lo, hi, points)
        with _progress(points, "schedule", "design") as bar:

            def progress(done: int, total: int) -> None:
                bar.total = max(total, done)
                bar.n = done
                bar.refresh()

            sched, designs = build_schedule(
                setup,
                speeds,
                structure=structure.value,
                spec=spec,
                inner_gain=ka,
                robust=robust,
                progress=progress,
                **({} if fr is None else {"robust_cases": Cases(friction_range=fr)}),
            )
        if mu is None:
            over = [
                d
                for d in designs
                if max(d.peak_friction_use_front_axle or 0, d.peak_friction_use_rear_axle or 0) > 1
            ]
            if over:
                worst = max(
                    max(d.peak_friction_use_front_axle, d.peak_friction_use_rear_axle) for d in over
                )
                warnings.warn(
                    "the designs at "
                    + ", ".join(f"{d.speed:.3g}" for d in over)
                    + f" m/s need more grip than the tires have on the linear plant (peak "
                    f"|F_y|/(mu F_z) up to {worst:.2f} at mu {setup.tires.friction:g}); design "
                    "with --friction MU to stay within the grip",
                    GripWarning,
                    stacklevel=2,
                )
        sched.save(out, overwrite=True)
        if plot is not None:
            from .plots import save_figure, schedule_figure

            save_figure(schedule_figure(sched), plot, overwrite=True)
    bad = [d.speed for d in designs if not d.meets_spec]
    added = int(sched.info.get("added_design_speeds", 0))
    typer.echo(
        f"{len(designs)} designs ({points} asked for"
        + (f", {added} added where the interpolated gains missed the spec" if added else "")
        + f"), {lo:g}-{hi:g} m/s, structure {structure.value}; "
        f"Kp {gain(sched.kp.min())}-{gain(sched.kp.max())}, Kr "
        f"{gain(sched.yaw_rate_gain.min())}-{gain(sched.yaw_rate_gain.max())} s"
    )
    typer.echo(_grip_line(spec, setup, Cases(friction_range=fr)) + "\n")
    asked = {round(float(v), 9) for v in speeds}
    typer.echo(
        f"{'V m/s':>7} {'Kp':>7} {'Kr s':>7} {'Ts s':>6} {'OS %':>5} {'bound s':>7} {'spec':>4}"
    )
    for i, v in enumerate(sched.speeds):
        ts, os_, tb = (
            float(a[i])
            for a in (sched.settling_time, sched.overshoot_percent, sched.time_optimal_bound)
        )
        typer.echo(
            f"{v:7.4g} {gain(sched.kp[i]):>7} {gain(sched.yaw_rate_gain[i]):>7}"
            f" {_g(ts if math.isfinite(ts) else None, '6.3f')}"
            f" {_g(os_ if math.isfinite(os_) else None, '5.2f')} {tb:7.3f}"
            f" {'met' if sched.meets_spec[i] else 'NOT':>4}"
            + ("" if round(float(v), 9) in asked else "  (added)")
        )
    if bad:
        typer.echo("note: the spec is not met at " + ", ".join(f"{v:.3g}" for v in bad) + " m/s")
    typer.echo(f"wrote {out}" + (f" and {plot}" if plot is not None else ""))


class FitChoice(StrEnum):
    stiffness = "stiffness"
    grip = "grip"
    actuator = "actuator"
    all = "all"


class HoldChoice(StrEnum):
    foh = "foh"
    zoh = "zoh"


@app.command("fit")
@_option_rules(_Needs("overwrite", ("out",), "it lets --out replace the fit's files"))
def fit_cmd(
    log: Annotated[
        list[Path],
        typer.Option(
            "--log",
            help="A logged drive (CSV with a header, SI units; see the README); give "
            "--log once per file.",
            readable=False,
        ),
    ],
    vehicle: VehicleOpt = None,
    fit: Annotated[
        FitChoice,
        typer.Option(
            "--fit",
            help="stiffness: C_f, C_r on the dynamic bicycle; grip: μ on the nonlinear "
            "single-track model; actuator: the motor from voltage to motor angle; all: every "
            "stage the logs can feed.",
        ),
    ] = FitChoice.all,
    columns: Annotated[
        str | None,
        typer.Option(
            "--columns",
            help="Map signals to the log's columns, signal=column[:unit],... "
            "(e.g. yaw_rate=gyro_z:deg/s,steering_angle=delta).",
            show_default=False,
        ),
    ] = None,
    speed: Annotated[
        float | None,
        typer.Option(
            "--speed",
            help="Constant speed, m/s, for logs without a speed column (as "
            "simulate --csv writes them).",
            show_default=False,
        ),
    ] = None,
    hold: Annotated[
        HoldChoice | None,
        typer.Option(
            "--hold",
            help="The logged input between samples: foh linear (a sampled continuous "
            "signal), zoh held (a digital command) [default: foh for the steering angle of "
            "the stiffness and grip fits, zoh for the motor voltage of the actuator fit].",
            show_default=False,
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            help="Folder for the fitted vehicle (vehicle.toml), fit.json and the plots.",
            show_default=False,
        ),
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Replace the fit's files in --out.")
    ] = False,
    json_out: JsonOpt = False,
) -> None:
    """Fit the plant and the actuator to logged drives, with 95 % confidence intervals."""
    from . import ranges
    from .fit.logs import parse_columns, read_log
    from .fit.report import output_folder, report_dict, report_text, run_fit, write_outputs
    from .fit.vehiclefile import vehicle_document

    with _user_errors():
        paths = [str(p) for p in log]
        twice = sorted({p for p in paths if paths.count(p) > 1})
        if twice:
            raise HeadingctlError(f"--log {twice[0]}: given twice; give each log once")
        if speed is not None:
            ranges.SPEED.check("--speed", speed)
        mapping = parse_columns(columns)
        setup = _load(vehicle)
        _, _, sha = vehicle_document(setup, vehicle)
        folder = (
            output_folder(out, paths, fit.value, overwrite=overwrite)
            if out is not None
            else contextlib.nullcontext()
        )
        with folder:
            logs = [read_log(p, columns=mapping, speed=speed) for p in log]
            report = run_fit(
                logs,
                setup,
                fit=fit.value,
                hold=None if hold is None else hold.value,
                vehicle=vehicle,
                vehicle_sha256=sha,
            )
            written = write_outputs(report, out) if out is not None else []
    if json_out:
        _print_json(report_dict(report))
        return
    typer.echo(report_text(report))
    if written:
        typer.echo(
            f"\nwrote {len(written)} files to {out}/: the fitted vehicle "
            f"{out / 'vehicle.toml'} (headingctl design --vehicle {out / 'vehicle.toml'}"
            f" --robust --uncertainty {out / 'fit.json'} designs for it)"
        )


@app.command("serve")
def serve_cmd(
    vehicle: VehicleOpt = None,
    port: Annotated[int, typer.Option("--port", help="TCP port (0: any free one).")] = 8765,
    host: Annotated[
        str,
        typer.Option(
            "--host",
            help="Address to listen on; another than this machine's loopback serves "
            "the tuner to the network (with a warning).",
        ),
    ] = "127.0.0.1",
) -> None:
    """Serve the live tuner: a page to move the gains and see the response (needs .\\[web])."""
    with _user_errors({"port": "--port"}):
        setup = _load(vehicle)
        try:
            from .web import bind, run
        except ImportError as e:  # pragma: no cover - the web extra is not installed
            raise HeadingctlError(
                f'headingctl serve needs the web extra: pip install "headingctl[web]" ({e})'
            ) from None
        sock = bind(host, port)
    run(setup, sock)


TrackerChoice = StrEnum("TrackerChoice", [(n, n) for n in TRACKERS.names()])  # type: ignore[misc]
_PURE_PURSUIT = TrackerChoice("pure-pursuit")  # the default

#: The tracker options of `follow`: the parameter each sets (parameter names of the trackers).
_TRACKER_OPTIONS = {
    "lookahead_base": "--lookahead-base",
    "lookahead_gain": "--lookahead-gain",
    "gain": "--gain",
    "softening": "--softening",
    "min_speed": "--min-speed",
}
#: Library field names → follow's options, for error messages.
_FOLLOW_OPTIONS = {
    **_SIMULATE_OPTIONS,
    "tracker_rate": "--tracker-rate",
    "laps": "--laps",
    "speed_tolerance": "--speed-tolerance",
    "vehicle_width": "--width",
    "smoothing": "--smoothing",
    **{
        f"{cls}.{f}": o
        for cls in ("PurePursuit", "Stanley", "HeadingXte")
        for f, o in _TRACKER_OPTIONS.items()
    },
}


def _parse_range(text: str, option: str) -> tuple[float, float]:
    lo, sep, hi = text.partition(":")
    try:
        if not sep:
            raise ValueError
        return float(lo), float(hi)
    except ValueError:
        raise HeadingctlError(f"{option} = {text!r}: must be LOW:HIGH in m/s, e.g. 2:25") from None


def _follow_row(m: Any) -> list[tuple[str, str, str]]:
    rate = m.peak_steering_rate
    rows = [
        ("max cross-track error", f"{m.max_cross_track_error:.3f}", "m"),
        ("RMS cross-track error", f"{m.rms_cross_track_error:.3f}", "m"),
        ("max heading error", f"{m.max_heading_error / DEG:.2f}", "deg"),
        ("peak lateral acceleration", f"{m.peak_lateral_acceleration:.2f}", "m/s^2"),
        ("peak steering angle", f"{m.peak_steering_angle / DEG:.2f}", "deg"),
        ("peak steering rate", "n/a" if rate is None else f"{rate / DEG:.1f}", "deg/s"),
        (
            "voltage at its limit",
            "n/a"
            if m.voltage_saturated_fraction is None
            else f"{100 * m.voltage_saturated_fraction:.1f}",
            "% of the run",
        ),
        (
            "peak friction use",
            f"{m.peak_friction_use_front_axle:.2f} / {m.peak_friction_use_rear_axle:.2f}",
            "front / rear" + (" (linear model's forces)" if m.friction_use_estimated else ""),
        ),
        (
            "completion time",
            "n/a" if m.completion_time is None else f"{m.completion_time:.2f}",
            "s",
        ),
    ]
    if m.passed is not None:
        rows.append(("passed", "yes" if m.passed else "no", ""))
    return rows


def _gains_text(r: Any) -> str:
    c = r.inputs["controller"]
    return (
        f"Kp {gain(c['kp'])}, Kr {gain(c.get('yaw_rate_gain', 0.0))} s, "
        f"Ka {gain(c['inner_gain'])} V/rad"
    )


def _tuning_text(t: Any, friction_source: str) -> str:
    """``follow --tune``'s summary: the search, the grip limit, defaults against tuned."""
    g = t.grip
    spans = ", ".join(f"{k} over {lo:g}-{hi:g} {t.units[k]}" for k, (lo, hi) in t.ranges.items())
    use = (
        "the linear model's forces, no tire limits them"
        if g.friction_use_estimated
        else f"at {g.friction_use_limit:g} an axle slides"
    )
    lines = [
        f"tuned the {t.tracker} tracker's {spans}: {len(t.evaluations)} runs in "
        f"{t.wall_time:.1f} s ({t.method})",
        f"grip limit: peak lateral acceleration <= μ g = {g.max_lateral_acceleration:.3g} m/s^2 "
        f"(μ {g.friction:g} from {friction_source}) and each axle's friction use "
        f"{'<=' if g.friction_use_estimated else '<'} {g.friction_use_limit:g} ({use})",
    ]
    if t.held:
        lines.append("held: " + ", ".join(f"{k} {v:g} {t.units[k]}" for k, v in t.held.items()))
    d, r = t.default_result.metrics, t.result.metrics

    def yes(x: Any) -> str:
        return "n/a" if x is None else ("yes" if x else "no")

    rows = [(f"{k} [{t.units[k]}]", f"{t.default[k]:.4g}", f"{t.tuned[k]:.4g}") for k in t.tuned]
    rows += [
        (
            "max cross-track error [m]",
            f"{d.max_cross_track_error:.3f}",
            f"{r.max_cross_track_error:.3f}",
        ),
        (
            "RMS cross-track error [m]",
            f"{d.rms_cross_track_error:.3f}",
            f"{r.rms_cross_track_error:.3f}",
        ),
        (
            "peak lateral acceleration [m/s^2]",
            f"{d.peak_lateral_acceleration:.2f}",
            f"{r.peak_lateral_acceleration:.2f}",
        ),
        (
            "peak friction use",
            f"{t.grip_default.peak_friction_use:.2f}",
            f"{g.peak_friction_use:.2f}",
        ),
        ("within the grip", yes(t.grip_default.within), yes(g.within)),
        ("passed", yes(d.passed), yes(r.passed)),
    ]
    w0 = max(len(a) for a, _, _ in rows)
    w1 = max(len(b) for _, b, _ in [*rows, ("", "default", "")])
    lines.append("")
    lines.append(f"  {'':<{w0}}  {'default':>{w1}}  tuned")
    lines += [f"  {a:<{w0}}  {b:>{w1}}  {c}" for a, b, c in rows]
    lines.append("")
    if t.binding_constraint is None:
        lines.append("binding constraint: none (an interior minimum within the grip)")
    else:
        lines.append(f"binding constraint: {t.binding_constraint} ({t.binding})")
    if not g.within:
        lines.append(
            "no run of the search stays within the grip: the tuned values are the ones "
            "that exceed it least"
        )
    return "\n".join(lines)


def _follow_json(r: Any) -> dict[str, Any]:
    course = r.course
    out = {**r.metrics.as_dict()}
    out["course"] = {
        **course.to_dict(),
        "standard": course.standard or None,
        "vehicle_width": course.vehicle_width,
        "path_length": course.path.length,
    }
    return out


@app.command("follow")
@_option_rules(
    _OneOf(("course", "path"), "each gives what to follow"),
    _Excludes("schedule", ("kp", "yaw_rate_gain"), "the schedule gives the gains"),
    _Excludes("find_max_speed", ("speed",), "--find-max-speed searches the speed"),
    _Excludes("tune", ("find_max_speed",), "--tune tunes the tracker at one speed (--speed)"),
    _Needs("speed_range", ("find_max_speed",), "it is the range searched"),
    _Needs("speed_tolerance", ("find_max_speed",), "it is the bisection's tolerance"),
    _Needs("smoothing", ("path",), "it smooths the waypoints of a path file"),
    _Needs("inner_gain", ("actuator",), "the ideal actuator has no inner loop", value="motor"),
    _Needs("overwrite", ("csv_out", "plot", "animate"), "it lets them replace a file"),
)
def follow_cmd(
    course: Annotated[
        str | None,
        typer.Option(
            "--course",
            help="iso3888-2, iso3888-1, circle:R, figure-eight:R, sine:A,L or offset:D (m).",
            show_default=False,
        ),
    ] = None,
    path: Annotated[
        Path | None,
        typer.Option(
            "--path",
            help="Waypoint CSV (x_m,y_m[,speed_m_per_s]), joined by a cubic spline.",
            readable=False,
            show_default=False,
        ),
    ] = None,
    speed: Annotated[
        float | None, typer.Option("--speed", help="Speed, m/s.", show_default=False)
    ] = None,
    tracker: Annotated[TrackerChoice, typer.Option(help="Path tracker.")] = _PURE_PURSUIT,
    lookahead_base: Annotated[
        float | None,
        typer.Option(
            "--lookahead-base", help="pure-pursuit: L0, m (default 2).", show_default=False
        ),
    ] = None,
    lookahead_gain: Annotated[
        float | None,
        typer.Option(
            "--lookahead-gain",
            help="pure-pursuit: k of L0 + k V, s (default 0.3).",
            show_default=False,
        ),
    ] = None,
    gain_opt: Annotated[
        float | None,
        typer.Option(
            "--gain",
            help="stanley, heading-xte: cross-track gain k, 1/s (default 1, 0.5).",
            show_default=False,
        ),
    ] = None,
    softening: Annotated[
        float | None,
        typer.Option(
            "--softening", help="stanley: softening speed k_s, m/s (default 1).", show_default=False
        ),
    ] = None,
    min_speed: Annotated[
        float | None,
        typer.Option(
            "--min-speed",
            help="heading-xte: floor of V in k e / V, m/s (default 1).",
            show_default=False,
        ),
    ] = None,
    tracker_rate: Annotated[float, typer.Option("--tracker-rate", help="Tracker rate, Hz.")] = 50.0,
    plant: Annotated[PlantChoice, typer.Option(help="Vehicle model.")] = _DYNAMIC,
    actuator: Annotated[
        ActuatorChoice,
        typer.Option(help="motor, or ideal (the wheel follows the command at once)."),
    ] = _MOTOR,
    kp: KpOpt = None,
    yaw_rate_gain: YawRateGainOpt = None,
    inner_gain: Annotated[
        float | None,
        typer.Option(
            "--inner-gain",
            help="Inner gain Ka, V/rad of motor angle (default: critical damping).",
            show_default=False,
        ),
    ] = None,
    schedule: Annotated[
        Path | None,
        typer.Option(
            "--schedule",
            help="Gains at each speed from a gain schedule (TOML).",
            readable=False,
            show_default=False,
        ),
    ] = None,
    friction: FrictionOpt = None,
    width: Annotated[
        float | None,
        typer.Option(
            "--width",
            help="Overall vehicle width W, m (default: \\[vehicle] width).",
            show_default=False,
        ),
    ] = None,
    smoothing: Annotated[
        float | None,
        typer.Option(
            "--smoothing",
            help="--path: RMS distance allowed from the waypoints, m (default 0).",
            show_default=False,
        ),
    ] = None,
    laps: Annotated[float, typer.Option("--laps", help="Laps of a closed course.")] = 1.0,
    duration: Annotated[
        float | None,
        typer.Option(
            "--duration",
            help="Longest run, s (default: 1.5 x the course's time + 5 s).",
            show_default=False,
        ),
    ] = None,
    step: Annotated[float, typer.Option(help="Output resolution, s.")] = 1e-3,
    sample_rate: Annotated[
        float | None,
        typer.Option(
            "--sample-rate",
            help="Digital heading controller rate, Hz (default: continuous).",
            show_default=False,
        ),
    ] = None,
    find_max_speed: Annotated[
        bool, typer.Option("--find-max-speed", help="Bisect for the highest speed that passes.")
    ] = False,
    speed_range: Annotated[
        str | None,
        typer.Option(
            "--speed-range",
            help="--find-max-speed: LOW:HIGH, m/s (default: the schedule's, else 2:40).",
            show_default=False,
        ),
    ] = None,
    speed_tolerance: Annotated[
        float, typer.Option("--speed-tolerance", help="--find-max-speed: tolerance, m/s.")
    ] = 0.1,
    tune: Annotated[
        bool,
        typer.Option(
            "--tune",
            help="Tune the tracker's gain for the least max cross-track error within the grip.",
        ),
    ] = False,
    vehicle: VehicleOpt = None,
    json_out: JsonOpt = False,
    csv_out: Annotated[
        Path | None,
        typer.Option("--csv", help="Write the signals (SI) to this CSV file.", show_default=False),
    ] = None,
    plot: Annotated[
        Path | None,
        typer.Option("--plot", help="Write the figure (PNG, SVG or PDF).", show_default=False),
    ] = None,
    animate: Annotated[
        Path | None,
        typer.Option(
            "--animate", help="Write an animation (GIF; needs pillow).", show_default=False
        ),
    ] = None,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Allow --csv/--plot/--animate to replace files.")
    ] = False,
) -> None:
    """Follow a course or a path with a path tracker around the heading loop."""
    from .follow import failure, follow
    from .follow import find_max_speed as search
    from .paths import Path as PathRecord

    ctx = get_current_context()
    given = {
        "lookahead_base": lookahead_base,
        "lookahead_gain": lookahead_gain,
        "gain": gain_opt,
        "softening": softening,
        "min_speed": min_speed,
    }
    options = {k: v for k, v in given.items() if v is not None}
    fields_of = {f.name for f in dataclasses.fields(TRACKERS[tracker.value])}
    for k in options:
        if k not in fields_of:
            users = [t.name for t in TRACKERS if k in {f.name for f in dataclasses.fields(t)}]
            _fail(
                f"{_TRACKER_OPTIONS[k]} applies only with --tracker {' or '.join(users)}: "
                f"the {tracker.value} tracker has no {k}"
            )
        if tune and k in TRACKERS[tracker.value].tunable():
            _fail(
                f"--tune and {_TRACKER_OPTIONS[k]} cannot be used together: --tune searches "
                f"the {tracker.value} tracker's {k} (its other options are held as given)"
            )
    if course is None and path is None:
        _fail("give what to follow: --course SPEC or --path FILE.csv")
    if speed is None and not find_max_speed:
        _fail("give the speed: --speed V (m/s), or --find-max-speed")
    if animate is not None and animate.suffix.lower() != ".gif":
        _fail(f"--animate {animate}: the animation is a GIF; give a name ending in .gif")
    _check_output(csv_out, overwrite, (".csv",), option="--csv")
    _check_output(plot, overwrite, (".png", ".svg", ".pdf"), option="--plot")
    _check_output(animate, overwrite, (".gif",), option="--animate")
    if animate is not None:
        try:
            import PIL  # noqa: F401
        except ImportError:
            _fail("--animate needs pillow (python3 -m pip install pillow); nothing was run")
    del ctx
    with _user_errors(_FOLLOW_OPTIONS):
        setup = _load(vehicle)
        friction_source = (
            "--friction"
            if friction is not None
            else f"[tires] friction of {setup.source}"
            if vehicle is not None
            else "the built-in paper vehicle (the default 0.9: the paper gives none)"
        )
        sched = None
        ctrl = None
        if schedule is not None:
            from .design import load_schedule

            sched = load_schedule(schedule)
            if inner_gain is not None:
                raise HeadingctlError("--inner-gain and --schedule: the schedule gives Ka")
        elif kp is None:
            raise HeadingctlError("give the outer gain: --kp VALUE, or --schedule FILE")
        else:
            ka = inner_gain_critical(setup.actuator) if inner_gain is None else inner_gain
            ctrl = CascadedP(kp=kp, inner_gain=ka, yaw_rate_gain=yaw_rate_gain or 0.0)
        target: Any = course
        if path is not None:
            target = PathRecord.from_csv(path, smoothing=smoothing or 0.0)
        run_options = dict(
            tracker=tracker.value,
            tracker_options=options,
            plant=plant.value,
            actuator=actuator.value,
            tracker_rate=tracker_rate,
            step=step,
            sample_rate=sample_rate,
            friction=friction,
            vehicle_width=width,
            laps=laps,
            duration=duration,
        )
        tuning = None
        if tune:
            from .tuning import tune_tracker

            tuning = tune_tracker(
                setup,
                target,
                speed=speed,
                schedule=sched,
                controller=ctrl,
                **run_options,
            )
            found = None
            result = tuning.result
            shown = [tuning.default_result, result]
        elif find_max_speed:
            lo, hi = (
                (None, None) if speed_range is None else _parse_range(speed_range, "--speed-range")
            )
            found = search(
                setup,
                target,
                low=lo,
                high=hi,
                tolerance=speed_tolerance,
                schedule=sched,
                controller=ctrl,
                **run_options,
            )
            shown = [r for r in (found.at_max_speed, found.above) if r is not None]
            result = shown[0]
        else:
            found = None
            result = follow(
                setup, target, speed=speed, schedule=sched, controller=ctrl, **run_options
            )
            shown = [result]
        if path is not None:
            from .paths import check_drivable

            check_drivable(
                result.course.path,
                wheelbase=setup.vehicle.wheelbase,
                steering_limit=setup.actuator.steering_limit,
                speed=result.inputs["speed"],
                friction=setup.tires.friction,
            )
        if csv_out is not None:
            from .fileio import write_text

            write_text(csv_out, result.csv_text())
        if plot is not None:
            from .plots import follow_figure, save_figure

            trk = result.inputs["tracker"]["name"]
            title = (
                f"{result.course.name}: {trk}, {plant.value} plant, {actuator.value} actuator, "
                f"μ {result.inputs['friction']:g}"
                + (
                    ""
                    if found is None
                    else "; no speed passes"
                    if found.max_speed is None
                    else f"; highest speed passed {found.max_speed:.3g} m/s"
                )
            )
            labels = None
            if tuning is not None:
                labels = [
                    f"{key}, "
                    + ", ".join(f"{k} {v:.3g} {tuning.units[k]}" for k, v in values.items())
                    + ","
                    for key, values in (("default", tuning.default), ("tuned", tuning.tuned))
                ]
                title += f"; tuned {', '.join(tuning.tuned)} at {speed:g} m/s"
            save_figure(follow_figure(shown, title=title, labels=labels), plot, overwrite=True)
        if animate is not None:
            from .plots import follow_animation

            follow_animation(result, animate)
    inputs = {
        **result.inputs,
        "gains": "given" if schedule is None else f"schedule {schedule}",
        "version": __version__,
    }
    if json_out:
        if tuning is not None:
            out = {
                **_follow_json(result),
                **tuning.as_dict(),
                "friction_source": friction_source,
                "inputs": inputs,
            }
        elif found is not None:
            out = {**found.as_dict(), "course": _follow_json(result)["course"]}
            out["at_max_speed"] = (
                None if found.at_max_speed is None else found.at_max_speed.metrics.as_dict()
            )
            out["inputs"] = {**inputs, "speed": None}
        else:
            out = {**_follow_json(result), "inputs": inputs}
        _print_json(out)
        return
    trk = result.inputs["tracker"]
    params = ", ".join(f"{k} {v['value']:g} {v['unit']}" for k, v in trk["parameters"].items())
    typer.echo(
        f"vehicle: {setup.source}; course {result.course.name} ({result.course.length:g} m); "
        f"{plant.value} plant, {actuator.value} actuator, μ {result.inputs['friction']:g}\n"
        f"tracker: {trk['name']} ({params}) at {tracker_rate:g} Hz; "
        f"gains: {'schedule ' + str(schedule) if schedule else _gains_text(result)}\n"
    )
    if tuning is not None:
        typer.echo(_tuning_text(tuning, friction_source) + "\n")
    if found is not None:
        if found.max_speed is None:
            typer.echo(f"no speed passes: at {found.low:g} m/s: {found.fails_above}")
        else:
            typer.echo(
                f"highest speed that passes: {found.max_speed:.3f} m/s "
                f"(bisection to {found.tolerance:g} m/s, {len(found.runs)} runs, "
                f"{found.wall_time:.1f} s)"
            )
            if found.fails_above:
                typer.echo(f"at {found.failing_speed:.3f} m/s it fails: {found.fails_above}")
        typer.echo("")
    for r in [result] if tuning is not None else shown:
        head = f"{r.inputs['speed']:.4g} m/s" + (", tuned" if tuning is not None else "")
        typer.echo(_table(head, _follow_row(r.metrics)) + "\n")
        why = failure(r)
        if why:
            typer.echo(f"failed: {why}\n")
    for p in (csv_out, plot, animate):
        if p is not None:
            typer.echo(f"wrote {p}")


def _plot_axes(cfg: Any, axes: str | None) -> tuple[str, str]:
    """The two grid axes of the maps: ``--axes X,Y`` or the config's first two."""
    from .errors import HeadingctlError

    grid = list(cfg.grid)
    names = tuple(a.strip() for a in axes.split(",")) if axes else tuple(grid[:2])
    if len(names) != 2:
        raise HeadingctlError(
            f"--axes {axes!r}: give two grid axes, e.g. speed,kp"
            if axes
            else f"--plot: the maps need two grid axes; {cfg.source} has "
            f"{len(grid)} ({', '.join(grid) or 'none'})"
        )
    if names[0] == names[1]:
        raise HeadingctlError(f"--axes {axes!r}: give two different grid axes")
    for a in names:
        if a not in grid:
            raise HeadingctlError(
                f"--axes {axes!r}: {a!r} is not a grid axis of {cfg.source} "
                f"(grid axes: {', '.join(grid) or 'none'})"
            )
    return names[0], names[1]


def _expand_multi(args: list[str], names: tuple[str, ...]) -> list[str]:
    """``--speeds 4 10 20`` → ``--speeds 4 --speeds 10 --speeds 20`` (click takes one value
    per option occurrence); values run until the next argument that starts with "--"."""
    out: list[str] = []
    i = 0
    while i < len(args):
        a = args[i]
        out.append(a)
        i += 1
        if a in names:
            first = True
            while i < len(args) and not args[i].startswith("--"):
                if not first:
                    out.append(a)
                out.append(args[i])
                first = False
                i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    """Console entry point: every error is one line on stderr, never a bare traceback.

    Usage and input errors, and files that cannot be read or written: exit 2. Ctrl-C:
    "interrupted", exit 130. Anything else is a bug in headingctl: one line saying what
    to report and where, exit 1 (``headingctl --debug ...`` shows the traceback).
    """
    given = list(argv if argv is not None else sys.argv[1:])
    run: Callable[..., Any] = app
    try:
        code = run(
            args=_expand_multi(given, ("--speeds",)),
            prog_name="headingctl",
            standalone_mode=False,
        )
    except cx.NoArgsIsHelpError as e:
        typer.echo(e.ctx.get_help() if e.ctx is not None else "", err=True)
        return 2
    except cx.UsageError as e:
        cmd = e.ctx.command_path if e.ctx is not None else "headingctl"
        typer.echo(f"error: {e.format_message()} (see '{cmd} --help')", err=True)
        return 2
    except typer.Abort:
        typer.echo("aborted", err=True)
        return 1
    except (Exception, KeyboardInterrupt) as e:  # the backstop: outside any command
        return _last_guard(e, given, "--debug" in given[:1])
    return code if isinstance(code, int) else 0

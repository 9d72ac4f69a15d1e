"""Sweeps: a TOML config → a deterministic list of scenarios → a Parquet table of metrics.

The config states the loop family, a grid (cartesian or zipped) and/or seeded
Monte Carlo distributions over any parameter (see ``examples/sweep.toml``). With a
``[follow]`` section each scenario is a path-following run instead of a step response
(:mod:`headingctl.follow_sweep`): the same plan, files and digest, other rows.

Everything is checked before any file is created: :func:`load_config` checks every
key, the vehicle file it names, the size of the sweep (scenarios and memory, against
:data:`MAX_SCENARIOS` and :data:`MAX_MEMORY`) and every grid value and the support of
every distribution against the range of the field it sets; :func:`plan` expands the
scenarios and checks every one of them, naming the config key, the scenario and the
derived value where one leaves its range.

:func:`run_sweep` then takes a lock on the output (a second run on the same ``--out``
is refused), cuts the scenarios into chunks and has each simulated by the batch engine
(in this process, on a local Dask cluster or on an existing one). Each chunk is written
to ``<out>.parts/`` atomically, so an interrupted sweep resumes by computing only the
chunks that are missing, and a chunk recomputed after a worker died replaces itself
instead of adding rows. The parts folder carries a manifest with the digest of every
input (the config's text, the vehicle file's contents and the package version); a
folder without it is not ours and is never touched, and chunks of other inputs are
never mixed in. The final table is written atomically, its rows in plan order.

A sweep may deploy its digital controller (:class:`~headingctl.control.deployment.Deployment`:
a computation delay, quantised and noisy measurements; ``sweep --delay-samples`` …): every
scenario then runs as :func:`~headingctl.sim.simulate_deployed` runs it (the batch
engine's deployed backend), row i's noise seeded by
:func:`~headingctl.control.deployment.scenario_seed` (seed, i) — the table's
``noise_seed`` column —, and the deployment is one of the inputs (the digest, the
manifest, the table's metadata).
"""

from __future__ import annotations

import asyncio
import contextlib
import fcntl
import hashlib
import json
import logging
import math
import os
import re
import signal
import socket
import threading
import tomllib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np

from . import __version__
from .control import CascadedP, inner_gain_critical
from .control.deployment import Deployment, scenario_seed
from .errors import HeadingctlError, ParameterError, ParameterFileError
from .fileio import FileAccessError, check_output_file, read_text, replacing, write_text
from .follow_sweep import (
    DEFAULT_CHUNK_SIZE,
    FOLLOW_METRICS,
    FollowSpec,
    check_tracker_values,
    compute_follow_chunk,
    parse_follow,
    setup_for,
)
from .models.actuators import ACTUATORS
from .models.plants import PLANTS
from .paper import paper_setup
from .paramfile import parse_setup
from .params import LoopParams, Setup
from .sim.batch import METRIC_NAMES, simulate_batch
from .sim.engine import MAX_STEPS, output_grid
from .sim.reference import Reference
from .units import DEG

__all__ = [
    "MAX_CHUNKS",
    "MAX_MEMORY",
    "MAX_SCENARIOS",
    "MIN_SAMPLES",
    "MIN_STEPS",
    "NORMAL_SPAN",
    "SweepConfig",
    "SweepInterrupted",
    "SweepPlan",
    "check_output",
    "deploy",
    "estimate_memory",
    "load_config",
    "lock_path",
    "parts_dir",
    "plan",
    "run_sweep",
]

PARAM_FIELDS = tuple(f.name for f in fields(LoopParams))
GAINS = ("kp", "inner_gain", "yaw_rate_gain")
#: Names a grid or distribution may use: gains, any LoopParams field, or <field>_scale.
SWEEPABLE = (*GAINS, *PARAM_FIELDS, *(f"{f}_scale" for f in PARAM_FIELDS), "steering_limit_deg")
_LOOP_KEYS = {
    "plant",
    "actuator",
    "sample_rate",
    "duration",
    "step",
    "target_deg",
    "vehicle",
    "kp",
    "inner_gain",
    "yaw_rate_gain",
    "chunk_size",
}
_DISTRIBUTIONS = {"uniform", "normal", "lognormal", "choice"}

#: Scenarios a sweep may have without ``--force``.
MAX_SCENARIOS = 1_000_000
#: Estimated peak memory a sweep may take without ``--force``, bytes (2 GiB).
MAX_MEMORY = 2 * 1024**3
#: Chunk files a sweep may write (a larger sweep needs a larger ``chunk_size``).
MAX_CHUNKS = 10_000
#: A run must have at least this many output steps: ``step <= duration / MIN_STEPS``.
MIN_STEPS = 100
#: A digital controller must act at least this often in a run:
#: ``1 / sample_rate <= duration / MIN_SAMPLES``.
MIN_SAMPLES = 10
#: A normal distribution must keep mean ± NORMAL_SPAN sd inside its field's range, so that
#: a draw leaves it with a probability below 3e-7 (and every draw is checked as well).
NORMAL_SPAN = 5.0
#: Seconds allowed to reach a Dask scheduler.
CONNECT_TIMEOUT = 5.0
#: Memory per scenario, bytes: the plan's columns and ids (peak RSS measured with
#: ``/usr/bin/time -v`` on 2·10^5 scenarios: 490 B, rounded up).
_BYTES_PER_SCENARIO = 600
#: Memory per scenario of the chunk being simulated, bytes: the batch engine's working set
#: (measured on chunks of 2·10^4 and 10^5 scenarios: 2-3 kB, rounded up).
_BYTES_PER_CHUNK_SCENARIO = 4000

#: Units of every input column (SI; gains as the controller takes them).
UNITS = {
    "speed": "m/s",
    "mass": "kg",
    "yaw_inertia": "kg m^2",
    "lf": "m",
    "lr": "m",
    "cornering_stiffness_front_axle": "N/rad",
    "cornering_stiffness_rear_axle": "N/rad",
    "resistance": "ohm",
    "inductance": "H",
    "torque_constant": "N m/A",
    "back_emf_constant": "V s/rad",
    "rotor_inertia": "kg m^2",
    "viscous_friction": "N m s/rad",
    "gear_ratio": "-",
    "voltage_limit": "V",
    "steering_limit": "rad",
    "friction": "-",
    "cg_height": "m",
    "kp": "rad/rad",
    "inner_gain": "V/rad",
    "yaw_rate_gain": "rad/(rad/s)",
    "steering_limit_deg": "deg",
    "rise_time": "s",
    "settling_time": "s",
    "overshoot_percent": "%",
    "steady_state_error": "rad",
    "peak_steering_angle": "rad",
    "peak_steering_rate": "rad/s",
    "peak_voltage": "V",
    "voltage_saturated_fraction": "-",
    "steering_saturated_fraction": "-",
    "peak_current": "A",
    "peak_lateral_acceleration": "m/s^2",
    "peak_friction_use_front_axle": "-",
    "peak_friction_use_rear_axle": "-",
    "grip_saturated_fraction": "-",
    "iae": "rad s",
    "noise_seed": "-",
}
UNITS.update({f"{f}_scale": "-" for f in PARAM_FIELDS})

_MANIFEST = "manifest.json"
_MARK = "headingctl sweep parts"
_LOCK_MARK = "headingctl sweep lock"


@dataclass(frozen=True, slots=True, kw_only=True)
class SweepConfig:
    """A parsed, validated sweep configuration.

    Attributes
    ----------
    source : str
        The config file, as given.
    plant, actuator : str
    sample_rate : float or None [Hz]
    duration, step : float [s]
    target : float [rad]
    setup : Setup
    fixed : dict
        Gains held fixed (SI).
    grid : dict of str to ndarray
        Grid axes as written (``mass_scale``: factors; ``steering_limit_deg``: degrees).
    grid_mode : {"cartesian", "zip"}
    samples : int
        Monte Carlo draws (0: none).
    seed : int
    distributions : dict of str to (kind, args)
    chunk_size : int
    text : str
        The config's text.
    vehicle_text : str or None
        The vehicle file's text (None: the built-in paper vehicle).
    shown : dict of str to str
        Each swept key's ``[section] key = value`` as written, for messages.
    deployment : Deployment or None
        The digital controller as deployed, for every scenario (None: the ideal
        sampled or the continuous controller); from the command line, not the file.
    follow : FollowSpec or None
        The ``[follow]`` section: each scenario is a path-following run
        (:mod:`headingctl.follow_sweep`); None: a step response on the batch engine.
    """

    source: str
    plant: str
    actuator: str
    sample_rate: float | None
    duration: float
    step: float
    target: float
    setup: Setup
    fixed: dict[str, float]
    grid: dict[str, np.ndarray]
    grid_mode: str
    samples: int
    seed: int
    distributions: dict[str, tuple[str, tuple[float, ...]]]
    chunk_size: int
    text: str
    vehicle_text: str | None
    shown: dict[str, str]
    deployment: Deployment | None = None
    follow: FollowSpec | None = None

    @property
    def inputs(self) -> dict[str, str]:
        """Digests of every input a table depends on: config text, vehicle file, version,
        the deployment where there is one (and a follow sweep's waypoint file)."""

        def h(s: str) -> str:
            return hashlib.blake2b(s.encode(), digest_size=8).hexdigest()

        out = {
            "config": h(self.text),
            "vehicle": "built-in paper vehicle"
            if self.vehicle_text is None
            else h(self.vehicle_text),
            "version": __version__,
        }
        if self.deployment is not None:
            out["deployment"] = json.dumps(self.deployment.describe(), sort_keys=True)
        if self.follow is not None and self.follow.path_text is not None:
            out["path"] = h(self.follow.path_text)
        return out

    @property
    def inputs_columns(self) -> tuple[str, ...]:
        """The input columns every scenario has: gains, loop parameters, tracker parameters."""
        return (*GAINS, *PARAM_FIELDS, *(self.follow.params if self.follow else ()))

    @property
    def metric_names(self) -> tuple[str, ...]:
        """The metric columns of the table."""
        return tuple(FOLLOW_METRICS) if self.follow is not None else METRIC_NAMES

    @property
    def digest(self) -> str:
        """Identity of every input (what a resumed run must match)."""
        return hashlib.blake2b(
            json.dumps(self.inputs, sort_keys=True).encode(), digest_size=8
        ).hexdigest()

    @property
    def scenarios(self) -> int:
        """Number of scenarios: grid points × Monte Carlo draws."""
        return _count(self.grid_mode, [v.size for v in self.grid.values()], self.samples)


def _fail(path: str, where: str, msg: str) -> ParameterFileError:
    return ParameterFileError(path, where, msg)


def _toml(v: Any) -> str:
    """A value as it would be written in TOML (for messages)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, float):
        return {math.inf: "inf", -math.inf: "-inf"}.get(v, "nan" if v != v else repr(v))
    if isinstance(v, int):
        s = str(v)
        return s if len(s) <= 20 else f"{s[:8]}…({len(s)} digits)"
    if isinstance(v, list):
        items = [_toml(x) for x in v[:6]] + (["…"] if len(v) > 6 else [])
        return "[" + ", ".join(items) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + "}"
    return repr(v)


def _number(v: Any) -> float | None:
    """``v`` as a finite float, or None (a bool, a string, NaN, ±inf, an int beyond float)."""
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    try:
        x = float(v)
    except OverflowError:
        return None
    return x if math.isfinite(x) else None


def _whole(v: Any, lo: int) -> int | None:
    return v if isinstance(v, int) and not isinstance(v, bool) and v >= lo else None


def _count(mode: str, sizes: list[int], samples: int) -> int:
    n_grid = (sizes[0] if sizes else 1) if mode == "zip" else math.prod(sizes)
    return n_grid * max(samples, 1)


def estimate_memory(scenarios: int, chunk_size: int) -> int:
    """Estimated peak memory of a sweep, bytes (see :data:`MAX_MEMORY`)."""
    return scenarios * _BYTES_PER_SCENARIO + min(chunk_size, scenarios) * _BYTES_PER_CHUNK_SCENARIO


def _available_memory() -> int | None:
    """MemAvailable of /proc/meminfo, bytes (None where there is none)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _target(key: str) -> tuple[str, str]:
    """The field a swept key sets and how: ("mass", "value" | "scale" | "deg")."""
    if key == "steering_limit_deg":
        return "steering_limit", "deg"
    if key.endswith("_scale") and key.removesuffix("_scale") in PARAM_FIELDS:
        return key.removesuffix("_scale"), "scale"
    return key, "value"


def _index(name: str) -> tuple[str, int]:
    """('mass', 3) from a ParameterError's field 'mass[3]' (or 'LoopParams.mass[3]')."""
    m = re.search(r"(\w+)(?:\[(\d+)\])?$", name)
    if m is None:
        return name, 0
    return m.group(1), int(m.group(2) or 0)


def _check_values(setup: Setup, field: str, values: np.ndarray) -> tuple[int, str] | None:
    """The first entry of ``values`` (SI) out of ``field``'s range, and what is allowed.

    The ranges are the ones the simulation itself checks (LoopParams and the
    controller), so a sweep accepts exactly what would run.
    """
    a = np.asarray(values, dtype=float)
    try:
        if field in GAINS:
            CascadedP(**{"kp": 1.0, "inner_gain": 1.0, "yaw_rate_gain": 0.0, field: a})
        else:
            kw = {field: a}
            speed = kw.pop("speed", 1.0)
            LoopParams.from_setup(setup, speed, **kw)
    except ParameterError as e:
        name, k = _index(e.field)
        if name != field:  # pragma: no cover - the base set-up was checked before
            raise
        return k, _allowed(field, e.allowed)
    return None


def _allowed(field: str, allowed: str) -> str:
    """A ParameterError's range, with the unit of a gain (the controller states none)."""
    allowed = allowed.strip()
    if field in GAINS and not allowed.endswith(UNITS[field]):
        allowed += f" {UNITS[field]}"
    return allowed


def _g(x: float) -> str:
    return f"{x:.6g}"


def _with_unit(field: str, x: float) -> str:
    u = UNITS.get(field, "")
    return f"{field} = {_g(x)}" + (f" {u}" if u and u != "-" else "")


class _Reader:
    """Reads one sweep config, raising errors located by file and key."""

    def __init__(self, src: str) -> None:
        self.src = src

    def fail(self, where: str, msg: str) -> ParameterFileError:
        return _fail(self.src, where, msg)

    def table(self, doc: dict[str, Any], name: str, parent: str = "") -> dict[str, Any]:
        v = doc.get(name, {})
        full = f"{parent}.{name}" if parent else name
        if not isinstance(v, dict):
            raise self.fail(
                f"[{full}]",
                f"must be a table ([{full}] section), got {full.rsplit('.', 1)[-1]} = {_toml(v)}",
            )
        return dict(v)

    def unknown(self, section: str, keys: Any, valid: set[str], hint: str = "") -> None:
        import difflib

        for key in keys:
            if key not in valid:
                close = difflib.get_close_matches(key, sorted(valid), n=1, cutoff=0.6)
                near = f"; did you mean '{close[0]}'?" if close else ""
                raise self.fail(
                    f"[{section}] {key}",
                    f"unknown key{near} (valid: {', '.join(sorted(valid))}{hint})",
                )

    def number(
        self,
        section: str,
        table: dict[str, Any],
        key: str,
        default: Any,
        ok: Callable[[float], bool],
        allowed: str,
    ) -> float:
        v = table.get(key, default)
        x = _number(v)
        if x is None or not ok(x):
            raise self.fail(f"[{section}] {key} = {_toml(v)}", f"must be {allowed}")
        return x

    def choice(
        self, section: str, table: dict[str, Any], key: str, default: str, options: tuple[str, ...]
    ) -> str:
        v = table.get(key, default)
        if v not in options:
            raise self.fail(
                f"[{section}] {key} = {_toml(v)}",
                "must be " + " or ".join(json.dumps(o) for o in options),
            )
        return str(v)


def _check_name(r: _Reader, section: str, key: str, extra: tuple[str, ...] = ()) -> None:
    if key not in SWEEPABLE and key not in extra:
        import difflib

        close = difflib.get_close_matches(key, (*SWEEPABLE, *extra), n=1, cutoff=0.6)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        tracker = f", the tracker's {', '.join(extra)}" if extra else ""
        raise r.fail(
            f"[{section}] {key}",
            f"unknown parameter{hint} (sweepable: gains "
            f"{', '.join(GAINS)}, any of {', '.join(PARAM_FIELDS)}, <field>_scale "
            f"or steering_limit_deg{tracker})",
        )


def _axis(r: _Reader, key: str, spec: Any) -> tuple[int, Callable[[], np.ndarray]]:
    """A grid axis, not yet built: (length, builder).

    A list of numbers, ``{start, stop, num}`` (linear) or ``{geomspace = [a, b], num}``.
    """
    where = f"[grid] {key} = {_toml(spec)}"
    forms = "a list of numbers, {start, stop, num} or {geomspace = [a, b], num}"
    if isinstance(spec, list):
        xs = [_number(v) for v in spec]
        if not spec or any(x is None for x in xs):
            raise r.fail(where, "must be a non-empty list of finite numbers")
        if len(set(xs)) != len(xs):
            raise r.fail(where, "values must be distinct (a repeated value repeats scenarios)")
        return len(xs), lambda: np.asarray(xs, dtype=float)
    if not isinstance(spec, dict):
        raise r.fail(where, f"must be {forms}")
    if set(spec) & _DISTRIBUTIONS:
        raise r.fail(
            where,
            f"is a distribution: put it in [monte_carlo.distributions] (a grid axis is {forms})",
        )
    num = spec.get("num")
    if _whole(num, 1) is None:
        raise r.fail(where, "needs num = a whole number >= 1")
    if "geomspace" in spec:
        bad = set(spec) - {"geomspace", "num"}
        if bad:
            raise r.fail(where, f"unknown key {sorted(bad)[0]!r} (give geomspace and num)")
        ab = spec["geomspace"]
        ends = [_number(v) for v in ab] if isinstance(ab, list) else []
        if len(ends) != 2 or any(x is None or x <= 0 for x in ends):
            raise r.fail(where, "geomspace must be two finite numbers > 0")
        a, b = ends
        if num > 1 and a == b:
            raise r.fail(where, "geomspace ends must differ when num > 1")
        return num, lambda: np.geomspace(a, b, num)
    if "start" in spec or "stop" in spec:
        bad = set(spec) - {"start", "stop", "num"}
        if bad:
            raise r.fail(where, f"unknown key {sorted(bad)[0]!r} (give start, stop and num)")
        a, b = _number(spec.get("start")), _number(spec.get("stop"))
        if a is None or b is None:
            raise r.fail(where, "start and stop must both be finite numbers")
        if num > 1 and a == b:
            raise r.fail(where, "start and stop must differ when num > 1")
        return num, lambda: np.linspace(a, b, num)
    raise r.fail(where, f"must be {forms}")


def _distribution(r: _Reader, key: str, spec: Any) -> tuple[str, tuple[float, ...]]:
    where = f"[monte_carlo.distributions] {key} = {_toml(spec)}"
    forms = (
        "must be one of {uniform = [lo, hi]}, {normal = [mean, sd]}, "
        "{lognormal = [mu, sigma]}, {choice = [values...]}"
    )
    if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in _DISTRIBUTIONS:
        raise r.fail(where, forms)
    kind, args = next(iter(spec.items()))
    xs = [_number(v) for v in args] if isinstance(args, list) else [None]
    if kind == "choice":
        if not xs or any(x is None for x in xs):
            raise r.fail(where, "choice needs a non-empty list of finite numbers")
        return kind, tuple(xs)  # type: ignore[arg-type]
    names = {"uniform": "[lo, hi]", "normal": "[mean, sd]", "lognormal": "[mu, sigma]"}[kind]
    if len(xs) != 2 or any(x is None for x in xs):
        raise r.fail(where, f"{kind} needs {names}: two finite numbers")
    a, b = xs
    assert a is not None and b is not None
    if kind == "uniform" and not (a < b and math.isfinite(b - a)):
        raise r.fail(where, "uniform needs lo < hi (for one value, give a one-value grid)")
    if kind in ("normal", "lognormal") and not b > 0:
        raise r.fail(where, f"{kind} needs {names.split(', ')[1][:-1]} > 0")
    if kind == "lognormal" and a + NORMAL_SPAN * b > 700.0:
        raise r.fail(
            where, f"lognormal: mu + {NORMAL_SPAN:g} sigma must be <= 700 (draws would overflow)"
        )
    return kind, (a, b)


def _support(kind: str, args: tuple[float, ...]) -> list[tuple[str, float]]:
    """Extreme values a distribution's draws reach, with how they are named."""
    s = f"{NORMAL_SPAN:g}"
    if kind == "uniform":
        return [("lo", args[0]), ("hi", args[1])]
    if kind == "normal":
        m, sd = args
        return [(f"mean - {s} sd", m - NORMAL_SPAN * sd), (f"mean + {s} sd", m + NORMAL_SPAN * sd)]
    if kind == "lognormal":
        mu, sig = args
        return [
            (f"exp(mu - {s} sigma)", math.exp(mu - NORMAL_SPAN * sig)),
            (f"exp(mu + {s} sigma)", math.exp(mu + NORMAL_SPAN * sig)),
        ]
    return [("value", x) for x in args]


def _parse_toml(src: str, text: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except (tomllib.TOMLDecodeError, ValueError) as e:  # ValueError: an int of > 4300 digits
        raise ParameterFileError(src, "", f"malformed TOML: {e}") from None


def _load_vehicle(r: _Reader, config: Path, vehicle: Any) -> tuple[Setup, str | None]:
    where = f"[loop] vehicle = {_toml(vehicle)}"
    if not isinstance(vehicle, str) or not vehicle:
        raise r.fail(where, 'must be "paper" or the path of a parameter file')
    if vehicle == "paper":
        setup, text = paper_setup(), None
    else:
        vp = Path(vehicle)
        vp = vp if vp.is_absolute() else config.parent / vp
        try:
            text = read_text(vp, what="a parameter file (TOML)")
        except FileAccessError as e:
            raise r.fail(
                where, f"{e} (a relative path is taken from the config's folder)"
            ) from None
        setup = parse_setup(_parse_toml(str(vp), text), source=str(vp))
    try:  # the vehicle's own figures must be ones the simulation takes
        LoopParams.from_setup(setup, 1.0)
    except ParameterError as e:
        raise r.fail(where, f"gives {e.field} = {e.value!r}, which must be {e.allowed}") from None
    return setup, text


def load_config(
    path: str | Path, *, force: bool = False, deployment: Deployment | None = None
) -> SweepConfig:
    """Read and validate a sweep config (errors name the file and key).

    Parameters
    ----------
    path : path
    force : bool
        Accept a sweep above :data:`MAX_SCENARIOS` or :data:`MAX_MEMORY` (never one
        whose estimated memory exceeds the memory available).
    deployment : Deployment, optional
        Deploy every scenario's digital controller so (the config must give
        ``[loop] sample_rate`` and the motor actuator).

    Raises
    ------
    ParameterFileError
        A bad key, value, vehicle file, size, or a grid value or distribution that leaves
        the range of the field it sets.
    FileAccessError
        The config is missing, not a regular file or unreadable.
    """
    p = Path(path)
    src = str(p)
    r = _Reader(src)
    text = read_text(p, what="a sweep config (TOML)")
    doc = _parse_toml(src, text)
    for key in doc:
        if key not in ("loop", "grid", "monte_carlo", "follow"):
            home = (
                "; it belongs in [loop]"
                if key in _LOOP_KEYS
                else "; it belongs in [grid] or [monte_carlo.distributions]"
                if key in SWEEPABLE
                else ""
            )
            raise r.fail(
                f"[{key}]" if isinstance(doc[key], dict) else key,
                f"unknown {'section' if isinstance(doc[key], dict) else 'key'}"
                f"{home} (valid sections: [loop], [grid], [monte_carlo], [follow])",
            )
    loop = r.table(doc, "loop")
    following = "follow" in doc
    follow_doc = r.table(doc, "follow") if following else {}
    if following:
        for key in ("duration", "target_deg"):
            if key in loop:
                raise r.fail(
                    f"[loop] {key}",
                    "does not apply to a follow sweep ([follow]): a run lasts until the "
                    "course is driven"
                    + (" (the longest run is [follow] duration)" if key == "duration" else ""),
                )
    for key in loop:
        if key in SWEEPABLE and key not in _LOOP_KEYS:
            raise r.fail(
                f"[loop] {key}",
                "unknown key; a vehicle's figure is set in its "
                "parameter file ([loop] vehicle), or swept in [grid] or "
                "[monte_carlo.distributions]",
            )
    r.unknown("loop", loop, _LOOP_KEYS)
    # the registered blocks (a plant or actuator registered at run time is sweepable too)
    plant = r.choice("loop", loop, "plant", "dynamic", PLANTS.names())
    actuator = r.choice("loop", loop, "actuator", "motor", ACTUATORS.names())
    duration = r.number("loop", loop, "duration", 5.0, lambda x: x > 0, "a finite number > 0 s")
    if following:  # the tracker's period must be whole steps: checked with [follow]
        step = r.number("loop", loop, "step", 1e-3, lambda x: x > 0, "a finite number > 0 s")
    else:
        step = r.number(
            "loop",
            loop,
            "step",
            1e-3,
            lambda x: 0 < x <= duration / MIN_STEPS,
            f"a finite number > 0 s and <= duration / {MIN_STEPS} = "
            f"{_g(duration / MIN_STEPS)} s (at least {MIN_STEPS} steps per run)",
        )
    target_deg = r.number(
        "loop",
        loop,
        "target_deg",
        20.0,
        lambda x: x != 0 and abs(x) <= 180,
        "a finite number in [-180, 180] deg other than 0",
    )
    sr = None
    if "sample_rate" in loop and following:
        sr = r.number(
            "loop",
            loop,
            "sample_rate",
            None,
            lambda x: x > 0,
            "a finite number > 0 Hz, or omitted for a continuous controller",
        )
    elif "sample_rate" in loop:
        sr = r.number(
            "loop",
            loop,
            "sample_rate",
            None,
            lambda x: x > 0 and 1.0 / x <= duration / MIN_SAMPLES,
            f"a finite number >= {MIN_SAMPLES} / duration = "
            f"{_g(MIN_SAMPLES / duration)} Hz (at least {MIN_SAMPLES} controller "
            "samples per run), or omitted for a continuous controller",
        )
    # the step count in floats first: output_grid rounds it to an int, which inf is not
    ratio = duration / step if sr is None else max(duration / step, duration * sr)
    nsteps = output_grid(duration, step, sr)[1] if ratio <= MAX_STEPS else ratio
    if nsteps > MAX_STEPS and not following:
        raise r.fail(
            f"[loop] duration = {_g(duration)}, step = {_g(step)}",
            f"give {nsteps:.3g} steps per run; at most {MAX_STEPS} are allowed",
        )
    chunk = loop.get("chunk_size", DEFAULT_CHUNK_SIZE if following else 1024)
    if _whole(chunk, 1) is None:
        raise r.fail(f"[loop] chunk_size = {_toml(chunk)}", "must be a whole number >= 1")
    setup, vehicle_text = _load_vehicle(r, p, loop.get("vehicle", "paper"))
    follow = None
    if following:
        follow = parse_follow(
            r, follow_doc, p, setup, step=step, sample_rate=sr, toml=_toml, number=_number
        )
    extra = follow.params if follow is not None else ()
    fixed: dict[str, float] = {}
    for g in GAINS:
        if g in loop:
            x = _number(loop[g])
            bad = None if x is None else _check_values(setup, g, np.array([x]))
            if x is None or bad is not None:
                allowed = bad[1] if bad is not None else f"a finite number ({UNITS[g]})"
                raise r.fail(f"[loop] {g} = {_toml(loop[g])}", f"must be {allowed}")
            fixed[g] = x
    # --- the grid and the distributions: shapes first, then the size, then the values
    grid_doc = r.table(doc, "grid")
    mode = grid_doc.pop("mode", "cartesian")
    if mode not in ("cartesian", "zip"):
        raise r.fail(f"[grid] mode = {_toml(mode)}", 'must be "cartesian" or "zip"')
    axes: dict[str, tuple[int, Callable[[], np.ndarray]]] = {}
    shown: dict[str, str] = {}
    for key, spec in grid_doc.items():
        _check_name(r, "grid", key, extra)
        axes[key] = _axis(r, key, spec)
        shown[key] = f"[grid] {key} = {_toml(spec)}"
    if mode == "zip" and len({n for n, _ in axes.values()}) > 1:
        raise r.fail(
            '[grid] mode = "zip"',
            "zipped axes must have the same length: "
            + ", ".join(f"{k} {n}" for k, (n, _) in axes.items()),
        )
    mc = r.table(doc, "monte_carlo")
    dists_doc = r.table(mc, "distributions", "monte_carlo")
    mc.pop("distributions", None)
    r.unknown("monte_carlo", mc, {"samples", "seed"}, ", [monte_carlo.distributions]")
    samples = mc.get("samples", 0)
    if _whole(samples, 0) is None:
        raise r.fail(f"[monte_carlo] samples = {_toml(samples)}", "must be a whole number >= 0")
    seed = mc.get("seed", 0)
    if _whole(seed, 0) is None:
        raise r.fail(f"[monte_carlo] seed = {_toml(seed)}", "must be a whole number >= 0")
    dists: dict[str, tuple[str, tuple[float, ...]]] = {}
    for key, spec in dists_doc.items():
        _check_name(r, "monte_carlo.distributions", key, extra)
        dists[key] = _distribution(r, key, spec)
        shown[key] = f"[monte_carlo.distributions] {key} = {_toml(spec)}"
    if samples and not dists:
        raise r.fail(
            f"[monte_carlo] samples = {samples}",
            "given but there is no [monte_carlo.distributions]",
        )
    if dists and not samples:
        raise r.fail("[monte_carlo] samples", "missing (distributions need a sample count >= 1)")
    # --- one setter per field and gain
    for key in axes:
        if key in dists:
            raise r.fail(
                shown[key],
                f"{key} is also a grid axis ([grid] {key} = "
                f"{_toml(grid_doc[key])}); give it in one place",
            )
    for key in (*axes, *dists):
        if key in fixed:
            raise r.fail(
                shown[key],
                f"{key} is also fixed in [loop] ({key} = {_g(fixed[key])}); give it in one place",
            )
        held = {} if follow is None else {**follow.fixed, "speed": follow.speed}
        if held.get(key) is not None:
            raise r.fail(
                shown[key],
                f"{key} is also fixed in [follow] ({key} = {_g(held[key])}); give it in one place",
            )
    setters: dict[str, str] = {}
    for key in (*axes, *dists):
        field, how = _target(key)
        if how != "scale":
            if field in setters:
                raise r.fail(shown[key], f"sets {field}, as {shown[setters[field]]} does; give one")
            setters[field] = key
    if "kp" not in fixed and "kp" not in axes and "kp" not in dists:
        raise r.fail("[loop] kp", "missing: give kp in [loop], [grid] or the distributions")
    if follow is not None and follow.speed is None and "speed" not in setters:
        raise r.fail(
            "[follow] speed", "missing: give speed in [follow], [grid] or the distributions"
        )
    # --- the size, before anything is built
    n = _count(mode, [k for k, _ in axes.values()], samples)
    mem = estimate_memory(n, chunk)
    lengths = [str(k) for k, _ in axes.values()]
    sizes = (" x ".join(lengths) if mode == "cartesian" else lengths[0]) if axes else "1"
    size_text = (
        f"{n} scenarios ({sizes} grid points x {max(samples, 1)} draws), "
        f"about {mem / 2**30:.2g} GiB"
    )
    where = " and ".join(
        [
            *(["[grid]"] if axes else []),
            *([f"[monte_carlo] samples = {samples}"] if samples else []),
        ]
    )
    if not force and (n > MAX_SCENARIOS or mem > MAX_MEMORY):
        raise r.fail(
            where,
            f"{size_text}: above the cap of {MAX_SCENARIOS} scenarios or "
            f"{MAX_MEMORY / 2**30:g} GiB; make it smaller or pass --force",
        )
    avail = _available_memory()
    if avail is not None and mem > avail:
        raise r.fail(
            where,
            f"{size_text}: more than the {avail / 2**30:.2g} GiB of memory "
            "available; make the sweep smaller (or cut it into several configs)",
        )
    n_chunks = -(-n // chunk)
    if n_chunks > MAX_CHUNKS:
        raise r.fail(
            f"[loop] chunk_size = {chunk}",
            f"cuts {n} scenarios into {n_chunks} chunk files (at most {MAX_CHUNKS}); "
            f"give chunk_size >= {-(-n // MAX_CHUNKS)}",
        )
    grid = {k: build() for k, (_, build) in axes.items()}
    cfg = SweepConfig(
        source=src,
        plant=plant,
        actuator=actuator,
        sample_rate=sr,
        duration=duration,
        step=step,
        target=target_deg * DEG,
        setup=setup,
        fixed=_default_gains(setup, fixed),
        grid=grid,
        grid_mode=mode,
        samples=samples,
        seed=seed,
        distributions=dists,
        chunk_size=chunk,
        text=text,
        vehicle_text=vehicle_text,
        shown=shown,
        follow=follow,
    )
    _check_supports(r, cfg)
    return cfg if deployment is None else deploy(cfg, deployment)


def deploy(cfg: SweepConfig, deployment: Deployment | None) -> SweepConfig:
    """``cfg`` with every scenario's digital controller deployed as ``deployment`` says.

    Raises
    ------
    ParameterFileError
        The config's loop cannot be deployed: no ``[loop] sample_rate`` (a continuous
        controller), an actuator other than the motor, or a follow sweep.
    """
    if deployment is not None:
        if not isinstance(deployment, Deployment):
            raise ParameterError("deployment", deployment, "a Deployment or None")
        r = _Reader(cfg.source)
        what = f"the deployment ({'; '.join(deployment.effects()) or 'every effect 0'})"
        if cfg.follow is not None:
            raise r.fail(
                "[follow]",
                f"a follow sweep runs its tracker around the ideal loop: {what} applies to "
                "step sweeps (leave out [follow], or the deployment options)",
            )
        if cfg.sample_rate is None:
            raise r.fail(
                "[loop] sample_rate",
                f"missing: {what} is of a digital controller: give its rate (Hz)",
            )
        if cfg.actuator != "motor":
            raise r.fail(
                f"[loop] actuator = {_toml(cfg.actuator)}",
                f'must be "motor" with {what}: the deployed controller drives the '
                "motor's voltage and reads its angle",
            )
    return replace(cfg, deployment=deployment)


def _default_gains(setup: Setup, fixed: dict[str, float]) -> dict[str, float]:
    out = dict(fixed)
    out.setdefault("inner_gain", inner_gain_critical(setup.actuator))
    out.setdefault("yaw_rate_gain", 0.0)
    return out


def _check_supports(r: _Reader, cfg: SweepConfig) -> None:
    """Every grid value and the support of every distribution, against its field's range."""
    speed = cfg.follow.speed if cfg.follow is not None else None
    base = LoopParams.from_setup(cfg.setup, 1.0 if speed is None else speed)
    swept = {*cfg.grid, *cfg.distributions}
    tracker = cfg.follow.params if cfg.follow is not None else ()
    for key in swept:
        field, how = _target(key)
        if how == "scale" and field in swept:
            continue  # scaled swept values: each scenario is checked in plan()
        if key in cfg.grid:
            named = [("value", float(x)) for x in cfg.grid[key]]
        else:
            named = _support(*cfg.distributions[key])
        x = np.array([v for _, v in named])
        to_field = {"value": 1.0, "deg": DEG}.get(how)
        si = x * (to_field if to_field is not None else float(getattr(base, field)[0]))
        if key in tracker:
            assert cfg.follow is not None
            bad = check_tracker_values(cfg.follow, key, si)
        else:
            bad = _check_values(cfg.setup, field, si)
        if bad is None:
            continue
        k, allowed = bad
        name, value = named[k]
        what = f"{name} {_g(value)}" if name == "value" else f"{name} = {_g(value)}"
        gives = ":" if how == "value" else f" gives {_with_unit(field, si[k])};"
        rule = ""
        if key in cfg.distributions and cfg.distributions[key][0] in ("normal", "lognormal"):
            kind = cfg.distributions[key][0]
            spread = "mean ± 5 sd" if kind == "normal" else "exp(mu ± 5 sigma)"
            rule = (
                f" (a {kind} distribution must keep {spread.replace('5', f'{NORMAL_SPAN:g}')}"
                " inside the range: use a smaller spread, or uniform within the range)"
            )
        raise r.fail(cfg.shown[key], f"{what}{gives} {field} must be {allowed}{rule}")


@dataclass(frozen=True, slots=True)
class SweepPlan:
    """Every scenario's inputs, in a fixed order, with stable ids.

    Attributes
    ----------
    config : SweepConfig
    columns : dict of str to ndarray
        Gains, every LoopParams field (SI) and ``mc_sample``, shape (S,).
    keys : dict of str to ndarray
        Each swept key as written (``mass_scale``, ``steering_limit_deg``, ...), shape (S,).
    ids : ndarray of str, shape (S,)
    """

    config: SweepConfig
    columns: dict[str, np.ndarray]
    keys: dict[str, np.ndarray]
    ids: np.ndarray

    def __len__(self) -> int:
        return int(self.ids.size)

    def chunks(self) -> Iterator[tuple[int, slice]]:
        """(chunk number, slice of scenarios), in plan order."""
        n = self.config.chunk_size
        for k, lo in enumerate(range(0, len(self), n)):
            yield k, slice(lo, min(len(self), lo + n))


def _draw(rng: np.random.Generator, kind: str, args: tuple[float, ...], n: int) -> np.ndarray:
    if kind == "uniform":
        return rng.uniform(args[0], args[1], n)
    if kind == "normal":
        return rng.normal(args[0], args[1], n)
    if kind == "lognormal":
        return rng.lognormal(args[0], args[1], n)
    return rng.choice(np.asarray(args, dtype=float), n)


def plan(cfg: SweepConfig) -> SweepPlan:
    """Expand grid × Monte Carlo draws into the scenario list, and check every scenario.

    The order: grid points in the order of the axes as written (the last axis
    fastest; zipped axes side by side), and at each grid point the draws
    0, 1, …, ``samples`` − 1, the same draws at every grid point.

    Raises
    ------
    ParameterFileError
        A scenario with a value out of range: names the config key that set it, the
        scenario (grid point and draw), the derived value and what is allowed.
    """
    axes = list(cfg.grid)
    if not axes:
        grid_cols: dict[str, np.ndarray] = {}
        n_grid = 1
    elif cfg.grid_mode == "zip":
        grid_cols = dict(cfg.grid)
        n_grid = next(iter(cfg.grid.values())).size
        rows = np.column_stack(list(grid_cols.values()))
        if np.unique(rows, axis=0).shape[0] != n_grid:
            raise _fail(
                cfg.source,
                '[grid] mode = "zip"',
                "zipped axes repeat a grid point (the same "
                "values in two columns); make every point distinct",
            )
    else:
        mesh = np.meshgrid(*(cfg.grid[a] for a in axes), indexing="ij")
        grid_cols = {a: m.ravel() for a, m in zip(axes, mesh, strict=True)}
        n_grid = mesh[0].size
    n_mc = max(cfg.samples, 1)
    rng = np.random.default_rng(cfg.seed)
    mc_cols = {
        k: _draw(rng, kind, args, cfg.samples) for k, (kind, args) in cfg.distributions.items()
    }
    # every grid point meets every Monte Carlo draw (the same draws at each grid point)
    keys: dict[str, np.ndarray] = {k: np.repeat(v, n_mc) for k, v in grid_cols.items()}
    keys.update({k: np.tile(v, n_grid) for k, v in mc_cols.items()})
    S = n_grid * n_mc
    fol = cfg.follow
    speed = fol.speed if fol is not None and fol.speed is not None else 1.0
    base = LoopParams.from_setup(cfg.setup, speed)
    out: dict[str, np.ndarray] = {}
    for g in GAINS:
        out[g] = keys[g].astype(float) if g in keys else np.full(S, cfg.fixed[g])
    if fol is not None:  # the tracker's parameters: swept, given in [follow], or its defaults
        from .trackers import TRACKERS

        defaults = TRACKERS[fol.tracker]
        for t in fol.params:
            held = fol.fixed.get(t, getattr(defaults, t))
            out[t] = keys[t].astype(float) if t in keys else np.full(S, float(held))
    for f in PARAM_FIELDS:
        v = np.full(S, float(getattr(base, f)[0]))
        if f in keys:
            v = keys[f].astype(float).copy()
        if f == "steering_limit" and "steering_limit_deg" in keys:
            v = keys["steering_limit_deg"] * DEG
        if f"{f}_scale" in keys:
            v = v * keys[f"{f}_scale"]
        out[f] = v
    _check_scenarios(cfg, out, grid_cols, mc_cols, n_mc)
    if fol is not None:
        _check_follow_scenarios(cfg, out, grid_cols, mc_cols, n_mc)
    out["mc_sample"] = np.tile(np.arange(n_mc), n_grid) if cfg.samples else np.zeros(S, int)
    keyed = np.ascontiguousarray(np.column_stack([out[k] for k in cfg.inputs_columns]))
    block = _plant_block(cfg)
    family = (
        f"{cfg.plant}|{cfg.actuator}|{cfg.sample_rate}|{cfg.duration}|{cfg.step}|{cfg.target!r}|"
        # a plant configured by the vehicle (the nonlinear plant's tire model) keys it too
        + (f"{block!r}|" if block is not PLANTS[cfg.plant] else "")
        # and so does a deployment (its noise is that of the row's number, as written)
        + (f"{cfg.inputs['deployment']}|" if cfg.deployment is not None else "")
    )
    if fol is not None:  # what is followed, how, and the waypoint file's contents
        family = (
            "follow|"
            + json.dumps({**fol.describe(), "inputs": cfg.inputs.get("path")}, sort_keys=True)
            + f"|{cfg.plant}|{cfg.actuator}|{cfg.sample_rate}|{cfg.step}|"
            + (f"{block!r}|" if block is not PLANTS[cfg.plant] else "")
        )
    ids = np.array(
        [
            hashlib.blake2b((family + row.tobytes().hex()).encode(), digest_size=8).hexdigest()
            for row in keyed
        ]
    )
    return SweepPlan(config=cfg, columns=out, keys=keys, ids=ids)


def _check_scenarios(
    cfg: SweepConfig,
    out: dict[str, np.ndarray],
    grid_cols: dict[str, np.ndarray],
    mc_cols: dict[str, np.ndarray],
    n_mc: int,
) -> None:
    """Every scenario's inputs against the ranges the simulation checks."""
    try:
        LoopParams(**{f: out[f] for f in PARAM_FIELDS})
        CascadedP(**{g: out[g] for g in GAINS})
    except ParameterError as e:
        field, s = _index(e.field)
        if field not in out:  # pragma: no cover - a shape error: not the user's
            raise
        where, at = _scenario_where(cfg, s, [field], grid_cols, mc_cols, n_mc)
        raise _fail(
            cfg.source,
            where,
            f"scenario {s} ({at}) gives "
            f"{_with_unit(field, float(out[field][s]))}; {field} must be "
            f"{_allowed(field, e.allowed)}",
        ) from None


def _scenario_where(
    cfg: SweepConfig,
    s: int,
    fields_set: list[str],
    grid_cols: dict[str, np.ndarray],
    mc_cols: dict[str, np.ndarray],
    n_mc: int,
) -> tuple[str, str]:
    """The config key that set one of ``fields_set`` in scenario ``s``, and the scenario."""
    setters = [k for k in (*mc_cols, *grid_cols) if _target(k)[0] in fields_set]
    where = cfg.shown[setters[0]] if setters else f"[loop] vehicle = {cfg.setup.source!r}"
    g, m = divmod(s, n_mc)
    point = ", ".join(f"{a} = {_g(v[g])}" for a, v in grid_cols.items())
    draw = ", ".join(f"{a} = {_g(v[m])}" for a, v in mc_cols.items())
    at = "; ".join(
        x
        for x in (f"grid point {point}" if point else "", f"draw {m}: {draw}" if draw else "")
        if x
    )
    return where, at


def _check_follow_scenarios(
    cfg: SweepConfig,
    out: dict[str, np.ndarray],
    grid_cols: dict[str, np.ndarray],
    mc_cols: dict[str, np.ndarray],
    n_mc: int,
) -> None:
    """Every follow scenario's tracker parameters and set-up (the records' own checks: a
    CG height the vehicle's width cannot carry, …), before anything runs."""
    assert cfg.follow is not None
    for t in cfg.follow.params:
        bad = check_tracker_values(cfg.follow, t, out[t])
        if bad is not None:
            s, allowed = bad
            where, at = _scenario_where(cfg, s, [t], grid_cols, mc_cols, n_mc)
            raise _fail(
                cfg.source,
                where,
                f"scenario {s} ({at}) gives {t} = {_g(float(out[t][s]))}; {t} must be {allowed}",
            )
    swept = sorted({_target(k)[0] for k in (*grid_cols, *mc_cols)} & set(PARAM_FIELDS) - {"speed"})
    if not swept:
        return  # one set-up for every scenario: the vehicle file's, checked already
    for s in range(len(out["kp"])):
        try:
            setup_for(cfg.setup, {f: float(out[f][s]) for f in PARAM_FIELDS})
        except ParameterError as e:
            where, at = _scenario_where(cfg, s, swept, grid_cols, mc_cols, n_mc)
            raise _fail(cfg.source, where, f"scenario {s} ({at}) gives {e}") from None


def _plant_block(cfg: SweepConfig) -> Any:
    """The plant block, configured for the vehicle where it takes a set-up (``for_setup``:
    the nonlinear plant's tire model, ``[tires] model``)."""
    plant = PLANTS[cfg.plant]
    for_setup = getattr(plant, "for_setup", None)
    return plant if for_setup is None else for_setup(cfg.setup)


def _family(cfg: SweepConfig) -> dict[str, Any]:
    if cfg.follow is not None:
        return {
            "follow": cfg.follow,
            "setup": cfg.setup,
            "plant_name": cfg.plant,
            "actuator": cfg.actuator,
            "sample_rate": cfg.sample_rate,
            "step": cfg.step,
        }
    return {
        "plant": _plant_block(cfg),  # a block: its tire model goes to the workers with it
        "actuator": cfg.actuator,
        "sample_rate": cfg.sample_rate,
        "duration": cfg.duration,
        "step": cfg.step,
        "target": cfg.target,
        "deployment": cfg.deployment,
    }


def compute_chunk(
    family: dict[str, Any], cols: dict[str, np.ndarray], threads: int | None = None
) -> dict[str, np.ndarray]:
    """Metrics of one chunk of scenarios (run here or on a Dask worker).

    Takes only numbers (and, for a follow sweep, the set-up and the course as records), so
    a remote worker needs none of the client's files. With a deployment, ``cols["scenario"]``
    are the rows' numbers (their noise's, see
    :func:`~headingctl.control.deployment.scenario_seed`).
    """
    if "follow" in family:
        return compute_follow_chunk(family, cols)
    if threads is not None:
        import numba

        numba.set_num_threads(threads)
    params = LoopParams(**{f: cols[f] for f in PARAM_FIELDS})
    res = simulate_batch(
        params,
        kp=cols["kp"],
        inner_gain=cols["inner_gain"],
        yaw_rate_gain=cols["yaw_rate_gain"],
        plant=family["plant"],
        actuator=family["actuator"],
        reference=Reference.step(family["target"]),
        duration=family["duration"],
        step=family["step"],
        sample_rate=family["sample_rate"],
        chunk_size=len(params),
        deployment=family.get("deployment"),
        scenario_index=None if family.get("deployment") is None else cols["scenario"],
    )
    return res.metrics


# --- files: the parts folder, its manifest, the lock ------------------------------------------


class SweepInterrupted(Exception):  # noqa: N818 - what happened, not an error of the input
    """A sweep stopped by Ctrl-C; what was kept is in :attr:`parts`.

    Attributes
    ----------
    out, parts : Path
    chunks_kept, chunks_total, scenarios_kept, scenarios_total : int
    """

    def __init__(
        self,
        out: Path,
        parts: Path,
        chunks_kept: int,
        chunks_total: int,
        scenarios_kept: int,
        scenarios_total: int,
    ) -> None:
        self.out, self.parts = out, parts
        self.chunks_kept, self.chunks_total = chunks_kept, chunks_total
        self.scenarios_kept, self.scenarios_total = scenarios_kept, scenarios_total
        super().__init__(f"interrupted: {chunks_kept} of {chunks_total} chunks kept")


def parts_dir(out: str | Path) -> Path:
    """The folder of a sweep's chunk files: ``<out>.parts``."""
    p = Path(out)
    return p.with_name(p.name + ".parts")


def lock_path(out: str | Path) -> Path:
    """The lock file a running sweep holds (flock) on ``out``: ``.<out name>.lock`` beside it."""
    p = Path(out)
    return p.with_name(f".{p.name}.lock")


def _chunk_name(k: int) -> str:
    return f"chunk-{k:05d}.parquet"


@contextlib.contextmanager
def _locked(out: Path) -> Iterator[None]:
    """Hold an exclusive flock on :func:`lock_path` (refuse if another run holds it).

    The file is removed on release while still locked; a run that opened it just before
    finds, after locking, that the path names another file (or none) and opens again.
    """
    path = lock_path(out)
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as e:
            raise FileAccessError(
                f"--out {out}: cannot create the lock file {path} ({e.strerror})"
            ) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip()
            os.close(fd)
            pid = holder.rsplit(" ", 1)[-1] if holder.startswith(_LOCK_MARK) else "?"
            raise HeadingctlError(
                f"--out {out}: another sweep is writing it (process {pid}, "
                f"lock {path}); wait for it to finish or choose another "
                "--out"
            ) from None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    content = os.pread(fd, 200, 0).decode(errors="replace")
    if content and not content.startswith(_LOCK_MARK):
        os.close(fd)
        raise FileAccessError(
            f"--out {out}: {path} exists and is not a headingctl lock file; "
            "it is left alone: move it away or choose another --out"
        )
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{_LOCK_MARK} {os.getpid()}\n".encode(), 0)
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.unlink(path)
        os.close(fd)


def _read_manifest(parts: Path) -> dict[str, Any] | None:
    """The manifest of a parts folder we wrote, or None (then the folder is not ours)."""
    try:
        m = json.loads(read_text(parts / _MANIFEST))
    except (HeadingctlError, ValueError):
        return None
    return m if isinstance(m, dict) and m.get("headingctl") == _MARK else None


def _manifest(pl: SweepPlan, out: Path) -> dict[str, Any]:
    cfg = pl.config
    return {
        "headingctl": _MARK,
        "digest": cfg.digest,
        "inputs": cfg.inputs,
        "config": cfg.source,
        "vehicle": cfg.setup.source,
        "out": out.name,
        "scenarios": len(pl),
        "chunk_size": cfg.chunk_size,
        "deployment": None if cfg.deployment is None else cfg.deployment.describe(),
        "kind": "follow" if cfg.follow is not None else "step",
        **({"follow": cfg.follow.describe()} if cfg.follow is not None else {}),
    }


def _ours(parts: Path) -> list[Path]:
    """The files in a parts folder that a sweep writes: chunks and temporary chunks."""
    return [*parts.glob("chunk-*.parquet"), *parts.glob(".chunk-*.tmp")]


def _clear(parts: Path, *, keep_chunks: bool) -> None:
    """Remove temporary chunk files (a killed run's) and, unless ``keep_chunks``, the chunks."""
    for f in _ours(parts):
        if not keep_chunks or f.name.startswith("."):
            f.unlink()


def _remove_parts(parts: Path) -> None:
    """Remove a parts folder of ours: our files, the manifest, then the folder if empty."""
    with contextlib.suppress(OSError):
        _clear(parts, keep_chunks=False)
        (parts / _MANIFEST).unlink(missing_ok=True)
        parts.rmdir()  # fails, and leaves the folder, if the user put something in it


def _what_differs(old: dict[str, Any], new: dict[str, str]) -> str:
    was = old.get("inputs") or {}
    names = {
        "config": "the config's text",
        "vehicle": "the vehicle file",
        "version": "the headingctl version",
        "deployment": "the deployment (--delay-samples …)",
        "path": "the waypoint file",
    }
    diff = [names[k] for k in names if was.get(k) != new.get(k)]
    return " and ".join(diff) if diff else "the inputs"


def _open_parts(pl: SweepPlan, out: Path, *, resume: bool, overwrite: bool) -> set[int]:
    """Make ``<out>.parts`` ready for this run; return the chunks already done."""
    cfg = pl.config
    parts = parts_dir(out)
    expected = {k: sl.stop - sl.start for k, sl in pl.chunks()}
    for stale in out.parent.glob(f".{parts.name}.*.new"):  # a run killed while creating it
        if {f.name for f in stale.iterdir()} <= {_MANIFEST}:
            _remove_parts(stale)
    if not (parts.exists() or parts.is_symlink()):
        tmp = out.with_name(f".{parts.name}.{os.getpid()}.new")
        try:
            tmp.mkdir()
            write_text(tmp / _MANIFEST, json.dumps(_manifest(pl, out), indent=1))
            os.rename(tmp, parts)  # the folder appears with its manifest, or not at all
        except OSError as e:
            _remove_parts(tmp)
            raise FileAccessError(f"{parts}: cannot be created ({e.strerror})") from None
        return set()
    old = _read_manifest(parts) if parts.is_dir() and not parts.is_symlink() else None
    if old is None:
        raise FileAccessError(
            f"{parts}: exists and is not the parts folder of a headingctl "
            "sweep (no manifest); it is left alone: move it away or choose "
            "another --out"
        )
    _clear(parts, keep_chunks=True)
    chunks = sorted(parts.glob("chunk-*.parquet"))
    if old.get("digest") != cfg.digest:
        if chunks and not overwrite:
            raise HeadingctlError(
                f"{parts}: holds {len(chunks)} chunks of a run with other inputs "
                f"({_what_differs(old, cfg.inputs)} changed since); they are not mixed in: "
                "pass --overwrite to discard them and start again"
            )
        _clear(parts, keep_chunks=False)
    elif chunks and not resume:
        if not overwrite:
            raise HeadingctlError(
                f"{parts}: holds {len(chunks)} of {len(expected)} chunks of an unfinished run "
                "of this config; pass --resume to complete it or --overwrite to start again"
            )
        _clear(parts, keep_chunks=False)
    write_text(parts / _MANIFEST, json.dumps(_manifest(pl, out), indent=1))
    return _done_chunks(parts, expected, cfg.digest)


def _done_chunks(parts: Path, expected: dict[int, int], digest: str) -> set[int]:
    """Chunks on disk that are whole and of these inputs; any other chunk file is removed."""
    import pyarrow.parquet as pq

    done = set()
    for f in parts.glob("chunk-*.parquet"):
        m = re.fullmatch(r"chunk-(\d+)\.parquet", f.name)
        k = int(m.group(1)) if m else -1
        try:
            meta = pq.read_metadata(f)
            ok = (
                k in expected
                and meta.num_rows == expected[k]
                and (meta.metadata or {}).get(b"headingctl.config") == digest.encode()
            )
        except (OSError, ValueError):
            ok = False
        if ok:
            done.add(k)
        else:
            f.unlink()
    return done


def _metadata(pl: SweepPlan, columns: list[str]) -> dict[bytes, bytes]:
    cfg = pl.config
    meta = {
        "config": cfg.digest,
        "version": __version__,
        "grid_axes": json.dumps(list(cfg.grid)),
        "grid_mode": cfg.grid_mode,
        "distributions": json.dumps(
            {k: [kind, list(a)] for k, (kind, a) in cfg.distributions.items()}
        ),
        "samples": str(cfg.samples),
        "duration": repr(cfg.duration),
        "sample_rate": json.dumps(cfg.sample_rate),
        # the digital controller as deployed (SI), for every row; null: not deployed
        "deployment": json.dumps(None if cfg.deployment is None else cfg.deployment.describe()),
        "order": "plan",
        "units": json.dumps({c: _units(cfg)[c] for c in columns if c in _units(cfg)}),
        "kind": "follow" if cfg.follow is not None else "step",
    }
    if cfg.follow is not None:
        meta["follow"] = json.dumps(cfg.follow.describe())
    return {f"headingctl.{k}".encode(): v.encode() for k, v in meta.items()}


def _units(cfg: SweepConfig) -> dict[str, str]:
    """The unit of every column (a follow sweep's metrics and tracker parameters too)."""
    if cfg.follow is None:
        return UNITS
    return {**UNITS, **FOLLOW_METRICS, **cfg.follow.units}


def _table(pl: SweepPlan, k: int, sl: slice, metrics: dict[str, np.ndarray]) -> Any:
    """One chunk's rows: ids, the user's swept keys, every input (SI), the metrics."""
    import pyarrow as pa

    n = sl.stop - sl.start
    cols: dict[str, Any] = {
        "scenario": np.arange(sl.start, sl.stop, dtype=np.int64),
        "scenario_id": pl.ids[sl].astype(str),
        "chunk": np.full(n, k, dtype=np.int64),
        "mc_sample": pl.columns["mc_sample"][sl].astype(np.int64),
    }
    cols.update({key: v[sl] for key, v in pl.keys.items() if key not in pl.columns})
    cols.update({name: pl.columns[name][sl] for name in pl.config.inputs_columns})
    d = pl.config.deployment
    if d is not None and d.noisy:
        # the seed of the row's noise: simulate --seed with it re-runs the row alone
        cols["noise_seed"] = np.array(
            [scenario_seed(d.seed, i) for i in range(sl.start, sl.stop)], dtype=np.int64
        )
    cols.update({name: metrics[name] for name in pl.config.metric_names})
    arrays = {}
    for name, v in cols.items():
        a = np.asarray(v)
        if a.dtype == object and all(x is None or isinstance(x, bool) for x in a):
            arrays[name] = pa.array(list(a), type=pa.bool_())  # null: does not apply
        else:
            arrays[name] = pa.array(a.astype(str) if a.dtype == object else a)
    return pa.table(arrays).replace_schema_metadata(_metadata(pl, list(arrays)))


def _connect(scheduler: str) -> Any:
    """A Dask client of ``scheduler``, or one line saying why not (in seconds, not minutes)."""
    dd = _distributed()
    u = urlsplit(scheduler if "://" in scheduler else f"tcp://{scheduler}")
    if u.scheme == "tcp":  # a plain socket says "refused" at once; Dask would retry
        try:
            host, port = u.hostname, u.port
        except ValueError:
            host, port = None, None
        if not host or port is None:
            raise HeadingctlError(f"--scheduler {scheduler}: give the address as tcp://HOST:PORT")
        try:
            socket.create_connection((host, port), timeout=CONNECT_TIMEOUT).close()
        except OSError as e:
            why = e.strerror or type(e).__name__
            raise HeadingctlError(
                f"--scheduler {scheduler}: cannot connect ({why}); is a "
                "Dask scheduler running there?"
            ) from None

    # Dask's own timeout does not bound every handshake (a server that accepts the
    # connection but does not speak Dask's protocol can keep a Client waiting for ever):
    # a handshake under an enforced deadline first, then the Client
    async def handshake() -> None:
        comm = await asyncio.wait_for(
            dd.comm.connect(scheduler, timeout=CONNECT_TIMEOUT), CONNECT_TIMEOUT + 1.0
        )
        await comm.close()

    try:
        asyncio.run(handshake())
        return dd.Client(scheduler, timeout=CONNECT_TIMEOUT)
    except Exception as e:  # any failure to connect is one line to the user
        why = f"{type(e).__name__}: {e}" if str(e) else type(e).__name__
        raise HeadingctlError(
            f"--scheduler {scheduler}: cannot connect ({why}); is a Dask scheduler running there?"
        ) from None


def check_output(out: str | Path, *, overwrite: bool) -> Path:
    """Refuse, before any work, an ``--out`` that cannot or may not be written.

    It must be a ``.parquet`` file in a folder that takes files, not exist unless
    ``overwrite``, and its parts folder's name must not be taken by a file.
    """
    p = check_output_file(out, overwrite=overwrite, option="--out", suffixes=(".parquet",))
    parts = parts_dir(p)
    if (parts.exists() or parts.is_symlink()) and not parts.is_dir():
        raise FileAccessError(f"{parts}: exists and is not a folder; move it away")
    return p


def run_sweep(
    cfg: SweepConfig | SweepPlan,
    out: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    overwrite: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Run a sweep and write ``out`` (Parquet): one row per scenario, in plan order.

    Parameters
    ----------
    cfg : SweepConfig or SweepPlan
    out : path
        The result table (``.parquet``). Chunk files go to ``<out>.parts/`` while running.
    workers : int, optional
        Run on a local Dask cluster with this many worker processes.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:port``).
    resume : bool
        Keep the chunk files a run with the same inputs left; compute the rest.
    overwrite : bool
        Replace an existing ``out``, and discard chunks of an unfinished run.
    progress : callable, optional
        Called with (scenarios done, scenarios total).

    Raises
    ------
    HeadingctlError
        Before anything is written: ``out`` exists (without ``overwrite``), is not
        ``.parquet`` or cannot be written; another run holds the lock; the parts folder
        is not ours or holds chunks of other inputs; the scheduler cannot be reached.
    SweepInterrupted
        On Ctrl-C, after the chunks written so far were kept.
    """
    import pyarrow.parquet as pq

    pl = cfg if isinstance(cfg, SweepPlan) else plan(cfg)
    cfg = pl.config
    out = Path(out)

    check_output(out, overwrite=overwrite)
    if workers is not None:
        _distributed()  # installed? (before anything is written)
    with contextlib.ExitStack() as stack:
        client = None
        if scheduler is not None:
            client = _connect(scheduler)
            stack.callback(client.close)
        stack.enter_context(_locked(out))
        # again, under the lock: another run may have finished meanwhile
        check_output(out, overwrite=overwrite)
        done_chunks = _open_parts(pl, out, resume=resume, overwrite=overwrite)
        parts = parts_dir(out)
        slices = dict(pl.chunks())
        todo = [k for k in slices if k not in done_chunks]
        total = len(pl)
        done = sum(slices[k].stop - slices[k].start for k in done_chunks)

        def inputs(k: int) -> dict[str, np.ndarray]:
            sl = slices[k]
            cols = {name: v[sl] for name, v in pl.columns.items()}
            return {**cols, "scenario": np.arange(sl.start, sl.stop, dtype=np.int64)}

        def finish(k: int, metrics: dict[str, np.ndarray]) -> None:
            nonlocal done
            with replacing(parts / _chunk_name(k)) as tmp:
                pq.write_table(_table(pl, k, slices[k], metrics), tmp)
            done += slices[k].stop - slices[k].start
            if progress is not None:
                progress(done, total)

        try:
            if progress is not None:
                progress(done, total)
            fam = _family(cfg)
            if workers is None and client is None:
                for k in todo:
                    finish(k, compute_chunk(fam, inputs(k)))
            else:
                _run_dask(
                    fam,
                    [(k, inputs(k)) for k in todo],
                    finish,
                    workers=workers,
                    client=client,
                    tag=cfg.digest,
                )
            _assemble(pl, parts, out)
        except KeyboardInterrupt:
            kept = sorted(parts.glob("chunk-*.parquet"))
            if not kept:
                _remove_parts(parts)
            n = sum(
                slices[k].stop - slices[k].start
                for k in slices
                if (parts / _chunk_name(k)).exists()
            )
            raise SweepInterrupted(out, parts, len(kept), len(slices), n, total) from None
        except BaseException:
            if not any(parts.glob("chunk-*.parquet")):
                _remove_parts(parts)  # nothing to resume: leave nothing that blocks a rerun
            raise
        _remove_parts(parts)
    return out


def _assemble(pl: SweepPlan, parts: Path, out: Path) -> None:
    """Write the chunks, in plan order, into ``out`` (atomically), one chunk at a time."""
    import pyarrow.parquet as pq

    with replacing(out) as tmp:
        writer = None
        try:
            for k, _sl in pl.chunks():
                t = pq.read_table(parts / _chunk_name(k))
                if writer is None:
                    writer = pq.ParquetWriter(tmp, t.schema)
                writer.write_table(t.cast(writer.schema))
        finally:
            if writer is not None:
                writer.close()


def _distributed() -> Any:
    """The ``distributed`` package, or one line saying how to install it."""
    try:
        import distributed
    except ImportError:  # pragma: no cover - depends on the environment
        raise HeadingctlError(
            '--workers/--scheduler need Dask: pip install "headingctl[distributed]"'
        ) from None
    return distributed


@contextlib.contextmanager
def _quiet_on_interrupt() -> Iterator[None]:
    """On Ctrl-C, silence Dask's logs while the cluster shuts down: the run says what it kept."""
    try:
        yield
    except KeyboardInterrupt:
        for name in ("distributed", "tornado", "asyncio"):
            logging.getLogger(name).setLevel(logging.CRITICAL)
        raise


def _local_cluster(workers: int | None) -> Any:
    """A local cluster whose worker processes ignore SIGINT.

    Ctrl-C in a terminal signals the whole process group; the workers would die with
    tracebacks of their own while the client is still collecting. Started with SIGINT
    ignored, they inherit that (Python keeps an inherited SIG_IGN), and the client
    alone handles the interrupt and closes them.
    """
    dd = _distributed()
    main = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        return dd.LocalCluster(
            n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None
        )
    finally:
        if main:
            signal.signal(signal.SIGINT, old)


def _run_dask(
    family: dict[str, Any],
    todo: list[tuple[int, dict[str, np.ndarray]]],
    finish: Callable[[int, dict[str, np.ndarray]], None],
    *,
    workers: int | None,
    client: Any,
    tag: str,
) -> None:
    dd = _distributed()
    with contextlib.ExitStack() as stack:
        if client is None:
            cluster = stack.enter_context(contextlib.closing(_local_cluster(workers)))
            client = stack.enter_context(contextlib.closing(dd.Client(cluster)))
        stack.enter_context(_quiet_on_interrupt())  # innermost: before the cluster closes
        futures = {
            client.submit(
                compute_chunk, family, cols, 1, pure=False, key=f"headingctl-chunk-{tag}-{k}"
            ): k
            for k, cols in todo
        }
        for fut, result in dd.as_completed(futures, with_results=True):
            finish(futures[fut], result)

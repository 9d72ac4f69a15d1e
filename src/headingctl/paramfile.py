"""Parameter files in TOML: reading, validation and the commented template.

Values in a file are SI, except angles, which are in degrees where the key
ends in ``_deg``; they are converted once, here. Every problem raises
:class:`~headingctl.errors.ParameterFileError` naming the file, the key, the
value and what is allowed (or the line and column of a TOML syntax error).

Every key has a physical range (:mod:`headingctl.ranges`, printed beside it by
:func:`template`), and so has every figure the records derive from several keys
(a tire's stiffness, the motor's time constants …). When such a figure leaves its
range, the error names the key to change — the one whose value in the paper's
vehicle would bring the figure nearest its range (:func:`headingctl.ranges.blame`)
— and the figure that went wrong.
"""

from __future__ import annotations

import copy
import difflib
import textwrap
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from . import ranges
from .errors import HeadingctlError, ParameterFileError
from .models.tires import ROAD_SURFACES, TIRE_MODELS, MagicFormula
from .params import (
    ACTUATOR_DERIVED,
    AGREEMENT_RTOL,
    AXLE_DERIVED,
    GEAR_RATIO_DERIVED,
    HEIGHT_DERIVED,
    HEWSON_DERIVED,
    STIFFNESS_METHODS,
    VEHICLE_DERIVED,
    WIDTH_DERIVED,
    Actuator,
    CornerMasses,
    HewsonTire,
    Setup,
    Tires,
    Vehicle,
    field_range,
    setup_values,
    unchecked,
)
from .ranges import Range, RangeError, blame, departure, show

__all__ = ["TEMPLATE", "load_setup", "parse_setup", "read_toml", "template"]


# file key -> its range (in the file's unit)
_VEHICLE_KEYS: dict[str, Range] = {
    "lf": field_range(Vehicle, "lf"),
    "lr": field_range(Vehicle, "lr"),
    "mass": field_range(Vehicle, "mass"),
    "yaw_inertia": field_range(Vehicle, "yaw_inertia"),
    "wheelbase": ranges.WHEELBASE,
    "cg_height": field_range(Vehicle, "cg_height"),
    "width": field_range(Vehicle, "width"),
}
_CORNER_KEYS = {
    k: field_range(CornerMasses, k)
    for k in ("front_left", "front_right", "rear_left", "rear_right")
}
_TIRE_KEYS = {
    "front_axle": field_range(Tires, "front_axle"),
    "rear_axle": field_range(Tires, "rear_axle"),
    "friction": field_range(Tires, "friction"),
}
#: The tire model of a file that names none: the records' default (``Fiala()``).
_DEFAULT_TIRE_MODEL: str = Tires.__dataclass_fields__["model"].default_factory().name
_MF_KEYS = {k: field_range(MagicFormula, k) for k in ("shape", "curvature")}
_HEWSON_KEYS = {
    k: field_range(HewsonTire, k)
    for k in (
        "aspect_ratio",
        "belt_thickness",
        "belt_compression_modulus",
        "wheel_radius",
        "belt_width",
        "sidewall_deflection",
    )
}
_VL_KEYS = {"cornering_coefficient_per_deg": field_range(Tires, "cornering_coefficient")}
# file key -> (Actuator field, range)
_ACTUATOR_KEYS: dict[str, tuple[str, Range]] = {
    k: (k, field_range(Actuator, k))
    for k in (
        "resistance",
        "inductance",
        "torque_constant",
        "back_emf_constant",
        "rotor_inertia",
        "viscous_friction",
        "voltage_limit",
    )
}
_ACTUATOR_KEYS["steering_limit_deg"] = ("steering_limit", field_range(Actuator, "steering_limit"))

_SECTIONS: dict[str, set[str]] = {
    "vehicle": set(_VEHICLE_KEYS) | {"corner_masses"},
    "vehicle.corner_masses": set(_CORNER_KEYS),
    "tires": set(_TIRE_KEYS)
    | {"stiffness", "tires_per_axle", "hewson", "vertical_load", "model", "magic_formula"},
    "tires.hewson": set(_HEWSON_KEYS),
    "tires.magic_formula": set(_MF_KEYS),
    "tires.vertical_load": set(_VL_KEYS),
    "actuator": {*_ACTUATOR_KEYS, "gear_ratios"},
}
_TOP = {"vehicle", "tires", "actuator"}


class _Reader:
    """Walks one parsed file, raising errors located by file and key."""

    def __init__(self, path: str) -> None:
        self.path = path

    def fail(self, where: str, message: str) -> ParameterFileError:
        return ParameterFileError(self.path, where, message)

    def check_keys(self, section: str, table: dict[str, Any], valid: set[str]) -> None:
        for key in table:
            if key not in valid:
                close = difflib.get_close_matches(key, sorted(valid), n=1, cutoff=0.6)
                hint = f"; did you mean '{close[0]}'?" if close else ""
                if section:
                    raise self.fail(
                        f"[{section}] {key}",
                        f"unknown key{hint} (valid: {', '.join(sorted(valid))})",
                    )
                raise self.fail(
                    f"[{key}]",
                    f"unknown section{hint} (valid: {', '.join(f'[{v}]' for v in sorted(valid))})",
                )

    def table(
        self, doc: dict[str, Any], section: str, *, required: bool, why: str = ""
    ) -> dict[str, Any] | None:
        node: Any = doc
        for part in section.split("."):
            node = node.get(part) if isinstance(node, dict) else None
            if node is None:
                break
        if node is None:
            if required:
                raise self.fail(f"[{section}]", f"missing section{why}")
            return None
        if not isinstance(node, dict):
            raise self.fail(f"[{section}]", f"must be a table, got {show(node)}")
        self.check_keys(section, node, _SECTIONS[section])
        return node

    def number(
        self,
        section: str,
        table: dict[str, Any],
        key: str,
        rng: Range,
        *,
        required: bool = True,
        why: str = "",
    ) -> Any:
        """The value of ``key`` in SI (``None`` if absent and not required)."""
        if key not in table:
            if required:
                raise self.fail(f"[{section}] {key}", f"missing key ({rng.unit}){why}")
            return None
        raw = table[key]
        try:
            return rng.check_given(key, raw)
        except RangeError as e:
            raise self.fail(f"[{section}] {key} = {show(raw)}", f"must be {e.allowed}") from None


def _agree(a: float, b: float) -> bool:
    return abs(a - b) <= AGREEMENT_RTOL * max(abs(a), abs(b))


def parse_setup(doc: dict[str, Any], *, source: str = "<parameters>") -> Setup:
    """Build a validated :class:`~headingctl.params.Setup` from a parsed TOML document.

    Parameters
    ----------
    doc : dict
        The document as returned by :func:`tomllib.loads`.
    source : str
        Name used in error messages and recorded in the set-up.

    Raises
    ------
    ParameterFileError
        Naming the file, the key, its value and what is allowed; for a figure
        derived from several keys that leaves its range, the key to change and the
        figure (``[tires.hewson] belt_compression_modulus = 1e+10: gives a cornering
        stiffness per tire (eq. 28) of 2.48e+07 N/rad, outside [1, 1e+07] N/rad``).
    """
    try:
        return _build(doc, source)
    except RangeError as e:  # a figure derived from several keys left its range
        raise _blame(doc, source, e) from None


def _build(doc: dict[str, Any], source: str, *, agree: bool = True) -> Setup:
    """The set-up of ``doc``; ``agree=False`` skips the checks that two measurements agree."""
    r = _Reader(source)
    r.check_keys("", doc, _TOP)
    # every key against its own range first, then the records and their derived figures:
    # a figure that leaves its range is then the work of keys each valid on its own
    make_vehicle = _parse_vehicle(r, doc, agree=agree)
    make_tires = _parse_tires(r, doc)
    make_actuator = _parse_actuator(r, doc)
    vehicle, corners = make_vehicle()
    return Setup(
        vehicle=vehicle,
        tires=make_tires(),
        actuator=make_actuator(),
        corner_masses=corners,
        source=source,
    )


# --- which key to blame for a derived figure -----------------------------------------


def _reference_keys() -> dict[tuple[str, str], Any]:
    """Every key of the paper's vehicle (examples/paper-vehicle*.toml), in the file's units.

    With a small car's CG height and width, which the paper does not give
    (:func:`~headingctl.params.reference_values`).
    """
    from .paper import CORNER_MASSES, WHEELBASE
    from .params import reference_values

    ref = reference_values()
    out: dict[tuple[str, str], Any] = {
        ("vehicle", k): ref[k] for k in ("lf", "lr", "mass", "yaw_inertia", "cg_height", "width")
    }
    out["vehicle", "wheelbase"] = WHEELBASE
    out.update({("vehicle.corner_masses", k): getattr(CORNER_MASSES, k) for k in _CORNER_KEYS})
    out.update(
        {
            ("tires", "front_axle"): ref["cornering_stiffness_front_axle"],
            ("tires", "rear_axle"): ref["cornering_stiffness_rear_axle"],
            ("tires", "tires_per_axle"): ref["tires_per_axle"],
            ("tires", "friction"): ref["friction"],
        }
    )
    out.update({("tires.hewson", k): ref[k] for k in _HEWSON_KEYS})
    rng = _VL_KEYS["cornering_coefficient_per_deg"]
    out["tires.vertical_load", "cornering_coefficient_per_deg"] = (
        ref["cornering_coefficient"] / rng.scale
    )
    for key, (name, rng) in _ACTUATOR_KEYS.items():
        out["actuator", key] = ref[name] / rng.scale
    out["actuator", "gear_ratios"] = list(ref["gear_ratios"])
    return out


def _numbers(doc: dict[str, Any], prefix: str = "") -> Iterator[tuple[str, str, Any]]:
    """(section, key, value) of every number (or list) in the document, in file order."""
    for k, v in doc.items():
        if isinstance(v, dict):
            yield from _numbers(v, f"{prefix}.{k}" if prefix else k)
        elif isinstance(v, int | float | list) and not isinstance(v, bool):
            yield prefix, k, v


def _blame(doc: dict[str, Any], source: str, err: RangeError) -> ParameterFileError:
    """The one-line error for ``err``, naming the key whose reference value fixes it best."""
    reference = _reference_keys()

    name = err.quantity.rpartition(".")[2]  # Vehicle.lf -> lf

    def outcome(section: str, key: str, raw: Any) -> tuple[float, float] | None:
        ref = reference.get((section, key))
        if ref is None or ref == raw:
            return None
        trial = copy.deepcopy(doc)
        node = trial
        for part in section.split("."):
            node = node[part]
        node[key] = ref
        try:
            # the figure itself, whatever else the trial set-up may fail; and one key reset
            # may leave two measurements at odds (the corner masses and the mass): not what
            # is asked here
            with unchecked():
                values = setup_values(_build(trial, source, agree=False))
            x = float(err.derived.of(values) if err.derived is not None else values[name])
        except (HeadingctlError, ArithmeticError, KeyError, TypeError, ValueError):
            return None
        if x == err.number:
            return None  # the key does not move the figure
        return (err.range.distance(x), -departure(raw, ref))

    numbers = {(s, k): raw for s, k, raw in _numbers(doc)}
    found = blame(numbers, lambda sk: outcome(*sk, numbers[sk]))
    if found is None:
        # no key has a reference that moves the figure (a key the paper's vehicle does not
        # have, such as cg_height): the key the records blamed, under its own name
        own = [sk for sk in numbers if sk[1] == err.name.rpartition(".")[2]]
        found = own[0] if len(own) == 1 else None
    if found is None:
        return ParameterFileError(source, "", str(err))
    section, key = found
    raw = numbers[found]
    return ParameterFileError(source, f"[{section}] {key} = {show(raw)}", err.consequence)


# --- the sections --------------------------------------------------------------------


def _parse_vehicle(
    r: _Reader, doc: dict[str, Any], *, agree: bool = True
) -> Callable[[], tuple[Vehicle, CornerMasses | None]]:
    sec = "vehicle"
    t = r.table(doc, sec, required=True)
    assert t is not None
    ct = r.table(doc, "vehicle.corner_masses", required=False)
    has_l = "lf" in t or "lr" in t
    if has_l and ct is not None:
        raise r.fail(
            "[vehicle]",
            "give either lf and lr (with mass and yaw_inertia) or "
            "[vehicle.corner_masses] (with wheelbase), not both",
        )
    if not has_l and ct is None:
        raise r.fail(
            "[vehicle]",
            "give either lf and lr (with mass and yaw_inertia) or "
            "[vehicle.corner_masses] (with wheelbase); neither is there",
        )
    keys = _VEHICLE_KEYS
    wheelbase = r.number(sec, t, "wheelbase", keys["wheelbase"], required=ct is not None)
    mass = r.number(sec, t, "mass", keys["mass"], required=ct is None)
    iz = r.number(sec, t, "yaw_inertia", keys["yaw_inertia"], required=ct is None)
    body = {k: r.number(sec, t, k, keys[k], required=False) for k in ("cg_height", "width")}
    if ct is None:
        lf = r.number(sec, t, "lf", keys["lf"])
        lr = r.number(sec, t, "lr", keys["lr"])
        if agree and wheelbase is not None and not _agree(lf + lr, wheelbase):
            raise r.fail(
                f"[vehicle] wheelbase = {wheelbase:g}",
                f"disagrees with lf + lr = {lf + lr:g} m by more than "
                f"{AGREEMENT_RTOL:.1%}; fix one of them or drop wheelbase",
            )
        return lambda: (Vehicle(mass=mass, yaw_inertia=iz, lf=lf, lr=lr, **body), None)
    csec = "vehicle.corner_masses"
    vals = {k: r.number(csec, ct, k, rng) for k, rng in _CORNER_KEYS.items()}
    total = sum(vals.values())  # CornerMasses.total
    if agree and mass is not None and not _agree(total, mass):
        raise r.fail(
            f"[vehicle] mass = {mass:g}",
            f"disagrees with the corner masses, which sum to {total:g} kg "
            f"(allowed difference {AGREEMENT_RTOL:.1%}); fix one or drop mass",
        )

    def make() -> tuple[Vehicle, CornerMasses | None]:
        corners = CornerMasses(**vals)
        vehicle = Vehicle.from_corner_masses(corners, wheelbase=wheelbase, yaw_inertia=iz, **body)
        return vehicle, corners

    return make


def _parse_tires(r: _Reader, doc: dict[str, Any]) -> Callable[[], Tires]:
    sec = "tires"
    t = r.table(doc, sec, required=True)
    assert t is not None
    method = t.get("stiffness", None)
    if method not in STIFFNESS_METHODS:
        shown = "missing" if method is None else show(method)
        raise r.fail(
            f"[tires] stiffness = {shown}",
            "must be one of " + ", ".join(f'"{m}"' for m in STIFFNESS_METHODS),
        )
    n = (
        2
        if "tires_per_axle" not in t
        else r.number(sec, t, "tires_per_axle", field_range(Tires, "tires_per_axle"))
    )
    given = method == "given"
    for key in ("front_axle", "rear_axle"):
        if key in t and not given:
            raise r.fail(
                f"[tires] {key}",
                f'is used only with stiffness = "given" (here "{method}"); '
                "drop it or change stiffness",
            )
    why = ', needed with stiffness = "{}"'
    front = r.number(
        sec, t, "front_axle", _TIRE_KEYS["front_axle"], required=given, why=why.format(method)
    )
    rear = r.number(
        sec, t, "rear_axle", _TIRE_KEYS["rear_axle"], required=given, why=why.format(method)
    )
    ht = r.table(doc, "tires.hewson", required=method == "hewson", why=why.format(method))
    hewson = None
    if ht is not None:
        hewson = {k: r.number("tires.hewson", ht, k, rng) for k, rng in _HEWSON_KEYS.items()}
    vt = r.table(
        doc, "tires.vertical_load", required=method == "vertical-load", why=why.format(method)
    )
    coeff = None
    if vt is not None:
        coeff = r.number(
            "tires.vertical_load",
            vt,
            "cornering_coefficient_per_deg",
            _VL_KEYS["cornering_coefficient_per_deg"],
        )
    make_model = _parse_tire_model(r, doc, t)
    grip = {}
    if "friction" in t:  # else the records' default (0.9, dry asphalt)
        grip["friction"] = r.number(sec, t, "friction", _TIRE_KEYS["friction"])
    return lambda: Tires(
        method=method,
        tires_per_axle=n,
        front_axle=front,
        rear_axle=rear,
        hewson=None if hewson is None else HewsonTire(**hewson),
        cornering_coefficient=coeff,
        model=make_model(),
        **grip,
    )


def _parse_tire_model(r: _Reader, doc: dict[str, Any], t: dict[str, Any]) -> Callable[[], Any]:
    """``[tires] model`` and its shape table ``[tires.magic_formula]``, if any."""
    name = t.get("model", _DEFAULT_TIRE_MODEL)
    if not isinstance(name, str) or name not in TIRE_MODELS:
        raise r.fail(
            f"[tires] model = {show(name)}",
            "must be one of " + ", ".join(f'"{m}"' for m in TIRE_MODELS),
        )
    sec = "tires.magic_formula"
    mt = r.table(doc, sec, required=False)
    shape: dict[str, float] = {}
    if mt is not None:
        if name != MagicFormula.name:
            where = f"[{sec}] {next(iter(mt))}" if mt else f"[{sec}]"
            here = f'"{name}"' if "model" in t else f'the default "{name}"'
            raise r.fail(
                where,
                f'is used only with [tires] model = "{MagicFormula.name}" '
                f"(here {here}); drop it or change the model",
            )
        # each absent key takes the record's default
        shape = {k: r.number(sec, mt, k, rng) for k, rng in _MF_KEYS.items() if k in mt}
    cls = TIRE_MODELS[name]
    return lambda: cls(**shape)


def _parse_actuator(r: _Reader, doc: dict[str, Any]) -> Callable[[], Actuator]:
    sec = "actuator"
    t = r.table(doc, sec, required=True)
    assert t is not None
    vals = {name: r.number(sec, t, k, rng) for k, (name, rng) in _ACTUATOR_KEYS.items()}
    gears = t.get("gear_ratios")
    stage, count = ranges.GEAR_STAGE, ranges.GEAR_STAGES
    if gears is None:
        raise r.fail(
            "[actuator] gear_ratios",
            "missing key (list of reduction stages, e.g. [156.0, 1.47, 15.5])",
        )
    if not isinstance(gears, list) or not count.contains(len(gears)):
        raise r.fail(
            f"[actuator] gear_ratios = {show(gears)}",
            f"must be a list of {count.interval()} numbers, each {stage.describe()}",
        )
    stages = [
        r.number(sec, {f"gear_ratios[{k}]": g}, f"gear_ratios[{k}]", stage)
        for k, g in enumerate(gears)
    ]
    return lambda: Actuator(gear_ratios=tuple(stages), **vals)


def read_toml(path: str | Path) -> tuple[dict[str, Any], str]:
    """Parse a TOML file; errors name the file (and the line and column for bad syntax).

    Returns
    -------
    (document, text)
    """
    from .fileio import FileAccessError, read_text

    p = Path(path)
    try:  # a FIFO or a device is refused before it is opened: a read would wait for ever
        text = read_text(p, what="a TOML file")
    except FileAccessError as e:
        raise ParameterFileError(str(p), e.where, e.reason) from None
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as e:
        raise ParameterFileError(str(p), "", f"malformed TOML: {e}") from None


def load_setup(path: str | Path) -> Setup:
    """Read and validate a parameter file.

    Raises
    ------
    ParameterFileError
        For a missing or unreadable file, malformed TOML (with line and
        column) or any invalid value (with key, value and allowed range).
    """
    doc, _text = read_toml(path)
    return parse_setup(doc, source=str(Path(path)))


_TEMPLATE_TEXT = """\
# headingctl parameter file: the vehicle of Behera et al. (2019), Tables 1-3.
# SI units throughout; angles in degrees only where the key ends in _deg.
# Beside each key: its unit and physical range (a ground vehicle from a wheelchair-sized
# robot to a heavy truck); a value outside it is refused, naming the key.

[vehicle]
lf = 1.31                 # {lf}; CG to front axle
lr = 0.62                 # {lr}; CG to rear axle
mass = 924.0              # {mass}; give either lf, lr, mass and yaw_inertia,
yaw_inertia = 748.0       # {yaw_inertia}; or corner masses (identified, eqs. 21-24)
# wheelbase = 1.93        # {wheelbase}; required with corner masses; with lf/lr it is
#                           checked against lf + lr
# cg_height = 0.55        # {cg_height}, optional; CG height above the ground, for the
#                           longitudinal load transfer when the speed changes (without it:
#                           none, the static axle loads). Not in the paper (0.55: a car's);
#                           at most the wheelbase
# width = 1.3             # {width}, optional; overall vehicle width (the body, without
#                           mirrors: ISO 3888's W, from which the lane-change courses lay
#                           out their lanes). Not in the paper (1.3: a small car's); with
#                           cg_height, width / (2 cg_height) must be at least 0.15
# [vehicle.corner_masses] # {corner} each, four corner scales; mass, if given, is checked
# front_left = 158.0      # against their sum; yaw_inertia, if given, replaces the
# front_right = 137.0     # two-point-mass estimate of eq. 24
# rear_left = 360.0
# rear_right = 269.0

[tires]
stiffness = "hewson"      # "hewson" | "vertical-load" | "given"
tires_per_axle = 2        # a whole number in {tires_per_axle}
# front_axle = 132600.0   # {front_axle} per axle, with stiffness = "given"
# rear_axle = 132600.0    # {rear_axle} per axle, with stiffness = "given"
model = "fiala"           # {models}: lateral force against slip
#                           angle, with the stiffness above as its slope at zero slip (the
#                           linear plants use only the slope). Default "fiala"
friction = 0.9            # {friction}; peak friction coefficient mu of tire and road: no
#                           axle carries more lateral force than mu x its load. Not in the
#                           paper; default 0.9 (dry asphalt). By road surface:
{surfaces}

# [tires.magic_formula]   # only with model = "magic-formula" (Pacejka & Bakker 1992):
# shape = 1.3             # {shape}; C, default 1.3 (above 1 the curve has a peak)
# curvature = 0.0         # {curvature}; E, default 0 (< 0 sharpens the peak, towards 1
#                           it flattens)

[tires.hewson]            # paper eqs. 28-29, Table 3 (stiffness of one tire)
aspect_ratio = 0.5                 # {aspect_ratio}; section height / section width
belt_thickness = 0.015             # {belt_thickness}
belt_compression_modulus = 27.0e6  # {belt_compression_modulus}
wheel_radius = 0.254               # {wheel_radius}; rim radius
belt_width = 0.205                 # {belt_width}
sidewall_deflection = 0.15         # {sidewall_deflection}; fraction of section height

[tires.vertical_load]     # paper Table 4, "from vertical load" (per axle: coefficient x axle load)
cornering_coefficient_per_deg = 0.3  # {cornering_coefficient_per_deg}; lateral force per unit
#                                      vertical load, per degree of slip

[actuator]                # paper Table 1 and section III.A
resistance = 0.317           # {resistance}
inductance = 0.0823e-3       # {inductance} (Table 1: 0.0823 mH)
torque_constant = 0.0302     # {torque_constant} (Table 1: 30.2 mN m/A)
back_emf_constant = 0.0301   # {back_emf_constant}
rotor_inertia = 138e-7       # {rotor_inertia} (Table 1: 138 g cm^2)
viscous_friction = 2.33e-5   # {viscous_friction}; not in Table 1: from eq. 20's
                             # constant term, R b + Kt Kb = 9.164e-4, so
                             # b = (9.164e-4 - Kt Kb) / R
gear_ratios = [156.0, 1.47, 15.5]  # {gear_stages} stages, each {gear_stage}: motor
                                   # gearhead, spur gear, rack and pinion
voltage_limit = 20.0         # {voltage_limit}; saturation of the drive
steering_limit_deg = 35.0    # {steering_limit_deg}; front-wheel angle limit

# Figures derived from several keys are checked too; one outside its range is refused,
# naming the key whose change would put it right:
{derived}
"""


def _surfaces() -> str:
    """The table of μ by road surface (:data:`~headingctl.models.tires.ROAD_SURFACES`)."""

    def mu(x: float) -> str:  # 0.8, 1.0, 0.55: as the sources print them
        text = f"{x:.2f}".rstrip("0")
        return text + "0" if text.endswith(".") else text

    rows = [
        (
            s.description,
            mu(s.low) if s.low == s.high else f"{mu(s.low)}-{mu(s.high)}",
            mu(s.nominal),
            s.source,
        )
        for s in ROAD_SURFACES.values()
    ]
    w0 = max(len(r[0]) for r in rows)
    w1 = max(len("mu range"), *(len(r[1]) for r in rows))
    head = f"{'surface':<{w0}}  {'mu range':<{w1}}  nominal  source"
    lines = [f"#   {head}"]
    for desc, span, nominal, source in rows:
        first = f"#   {desc:<{w0}}  {span:<{w1}}  {nominal:<7}  "
        wrapped = textwrap.wrap(source, width=92 - len(first))
        lines.append(first + wrapped[0])
        lines += [f"#{' ' * (len(first) - 1)}{more}" for more in wrapped[1:]]
    lines.append("#   (mu range: the sliding value or lowest cited to the highest peak; Wong:")
    lines.append("#   J. Y. Wong, Theory of Ground Vehicles, 4th ed., 2008; Noon: R. K. Noon,")
    lines.append("#   Engineering Analysis of Vehicular Accidents, 1994)")
    return "\n".join(lines)


def _template() -> str:
    keys: dict[str, str] = {
        k: rng.interval()
        for table in (_VEHICLE_KEYS, _CORNER_KEYS, _TIRE_KEYS, _HEWSON_KEYS, _VL_KEYS, _MF_KEYS)
        for k, rng in table.items()
    }
    keys["models"] = " | ".join(f'"{m}"' for m in TIRE_MODELS)
    keys["surfaces"] = _surfaces()
    keys.update({k: rng.interval() for k, (_, rng) in _ACTUATOR_KEYS.items()})
    keys["corner"] = _CORNER_KEYS["front_left"].interval()
    keys["tires_per_axle"] = field_range(Tires, "tires_per_axle").interval()
    keys["gear_stages"] = ranges.GEAR_STAGES.interval()
    keys["gear_stage"] = ranges.GEAR_STAGE.interval()
    figures = (
        *VEHICLE_DERIVED,
        *HEIGHT_DERIVED,
        *WIDTH_DERIVED,
        *HEWSON_DERIVED,
        *AXLE_DERIVED,
        GEAR_RATIO_DERIVED,
        *ACTUATOR_DERIVED,
    )
    width = max(len(d.label) for d in figures)
    keys["derived"] = "\n".join(f"#   {d.label:<{width}}  {d.range.interval()}" for d in figures)
    return _TEMPLATE_TEXT.format_map(keys)


#: The commented parameter-file template: the paper's vehicle, each key's unit and range.
TEMPLATE = _template()


def template() -> str:
    """The commented parameter-file template (the paper's vehicle)."""
    return TEMPLATE

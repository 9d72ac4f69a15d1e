"""Parameter records: vehicle, tires and steering actuator.

All records are frozen, slotted, keyword-only dataclasses holding SI values
(angles in radians). Each field's physical range (a
:class:`~headingctl.ranges.Range` of :mod:`headingctl.ranges`) lives in its
metadata and is checked in ``__post_init__``, and so are the ranges of the
figures derived from the fields (a tire's stiffness, the motor's time
constants, the total gear ratio …, declared once below as
:class:`~headingctl.ranges.Derived`); a bad value raises
:class:`~headingctl.ranges.RangeError` (a
:class:`~headingctl.errors.ParameterError`) naming the field, the value and
the allowed range — for a derived figure, the field to blame and the figure.
Derived quantities are properties, never stored twice.

The layering is ``params`` → ``identify`` (derived figures) → ``models``.
"""

from __future__ import annotations

import contextvars
import functools
import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from . import ranges
from .errors import ParameterError
from .numfmt import number, quantity, summary
from .ranges import Derived, Range
from .units import DEG, GRAVITY

if TYPE_CHECKING:  # models.tires builds its records with this module's spec(): no cycle
    from .models.tires import TireModel

__all__ = [
    "Actuator",
    "BicycleParams",
    "CornerMasses",
    "HewsonTire",
    "LoopParams",
    "Setup",
    "Tires",
    "Vehicle",
    "field_range",
    "reference_values",
    "setup_values",
    "spec",
    "unchecked",
]

StiffnessMethod = Literal["hewson", "vertical-load", "given"]
STIFFNESS_METHODS: tuple[str, ...] = ("hewson", "vertical-load", "given")


def spec(range: Range, *, optional: bool = False, default: Any = None) -> Any:
    """Declare a numeric field with its :class:`~headingctl.ranges.Range`.

    ``optional``: ``None`` is allowed (and is the default); ``default``: the default
    value of a required field.
    """
    meta = {"range": range}
    if optional:
        return field(default=None, metadata=meta)
    if default is not None:
        return field(default=default, metadata=meta)
    return field(metadata=meta)


def field_range(cls: type, name: str) -> Range:
    """The range declared for field ``name`` of record ``cls``."""
    for f in fields(cls):
        if f.name == name:
            return f.metadata["range"]
    raise KeyError(name)


def _validate(obj: Any) -> dict[str, Any]:
    """Check every :func:`spec` field of a record against its range; return the values."""
    cls = type(obj).__name__
    values = {}
    for f in fields(obj):
        value = getattr(obj, f.name)
        values[f.name] = value
        if (
            "range" not in f.metadata
            or (value is None and f.default is None)
            or not _checking.get()
        ):
            continue
        f.metadata["range"].check(f"{cls}.{f.name}", value)
    return values


# --- derived figures -----------------------------------------------------------------
# One formula each, used by the records' properties and by the checks (on floats, and on
# the arrays of LoopParams: plain arithmetic, so that both give the same numbers).


def contact_patch_length(
    wheel_radius: float, belt_width: float, aspect_ratio: float, sidewall_deflection: float
) -> float:
    """Contact-patch length L, m (paper eq. (29)); see :attr:`HewsonTire.contact_patch_length`."""
    h = belt_width * aspect_ratio
    r = wheel_radius + h
    depth = sidewall_deflection * h
    return 2.0 * r * math.sin(math.acos(1.0 - depth / r))


def hewson_stiffness(
    aspect_ratio: float,
    belt_thickness: float,
    belt_compression_modulus: float,
    wheel_radius: float,
    belt_width: float,
    sidewall_deflection: float,
) -> float:
    """Hewson's cornering stiffness of one tire, N/rad (paper eq. (28))."""
    L = contact_patch_length(wheel_radius, belt_width, aspect_ratio, sidewall_deflection)
    r = wheel_radius + belt_width * aspect_ratio
    num = 8.0 * belt_compression_modulus * belt_thickness * belt_width**3
    return num / (L * (2.0 * math.pi * r - L))


def understeer_gradient_of(mass: Any, lf: Any, lr: Any, cf: Any, cr: Any) -> Any:
    """K = (m/l)(lr/C_f − lf/C_r), rad/(m/s²) (:func:`~headingctl.models.understeer_gradient`)."""
    return mass / (lf + lr) * (lr / cf - lf / cr)


def _motor_damping(
    resistance: Any, viscous_friction: Any, torque_constant: Any, back_emf_constant: Any
) -> Any:
    return resistance * viscous_friction + torque_constant * back_emf_constant


def motor_gain_of(
    resistance: Any, viscous_friction: Any, torque_constant: Any, back_emf_constant: Any
) -> Any:
    """K_t / (R b + K_t K_b), rad/s/V."""
    return torque_constant / _motor_damping(
        resistance, viscous_friction, torque_constant, back_emf_constant
    )


def mechanical_time_constant_of(
    resistance: Any,
    rotor_inertia: Any,
    viscous_friction: Any,
    torque_constant: Any,
    back_emf_constant: Any,
) -> Any:
    """R J / (R b + K_t K_b), s."""
    return (resistance * rotor_inertia) / _motor_damping(
        resistance, viscous_friction, torque_constant, back_emf_constant
    )


_MOTOR = ("resistance", "viscous_friction", "torque_constant", "back_emf_constant")

#: Figures of the body alone.
VEHICLE_DERIVED: tuple[Derived, ...] = (
    Derived(
        "wheelbase", "a wheelbase lf + lr", ranges.WHEELBASE, ("lf", "lr"), lambda lf, lr: lf + lr
    ),
    Derived(
        "dynamic_index",
        ranges.DYNAMIC_INDEX.label,
        ranges.DYNAMIC_INDEX,
        ("yaw_inertia", "mass", "lf", "lr"),
        lambda iz, m, lf, lr: iz / (m * lf * lr),
    ),
    Derived(
        "front_axle_share",
        ranges.FRONT_AXLE_SHARE.label,
        ranges.FRONT_AXLE_SHARE,
        ("lf", "lr"),
        lambda lf, lr: lr / (lf + lr),
    ),
)
#: Figures of the CG height against the body (where the vehicle has one; LoopParams' 0,
#: no CG height, lies in the range too).
HEIGHT_DERIVED: tuple[Derived, ...] = (
    Derived(
        "cg_height_to_wheelbase",
        ranges.CG_HEIGHT_TO_WHEELBASE.label,
        ranges.CG_HEIGHT_TO_WHEELBASE,
        ("cg_height", "lf", "lr"),
        lambda h, lf, lr: h / (lf + lr),
    ),
)
#: Figures of the vehicle width against the CG height (where the vehicle has both).
WIDTH_DERIVED: tuple[Derived, ...] = (
    Derived(
        "static_stability_factor",
        ranges.STATIC_STABILITY_FACTOR.label,
        ranges.STATIC_STABILITY_FACTOR,
        ("width", "cg_height"),
        lambda t, h: t / (2.0 * h),
    ),
)
#: Figures of one Hewson tire.
HEWSON_DERIVED: tuple[Derived, ...] = (
    Derived(
        "contact_patch_length",
        ranges.CONTACT_PATCH_LENGTH.label,
        ranges.CONTACT_PATCH_LENGTH,
        ("wheel_radius", "belt_width", "aspect_ratio", "sidewall_deflection"),
        contact_patch_length,
    ),
    Derived(
        "cornering_stiffness_per_tire",
        ranges.CORNERING_STIFFNESS_TIRE.label,
        ranges.CORNERING_STIFFNESS_TIRE,
        (
            "aspect_ratio",
            "belt_thickness",
            "belt_compression_modulus",
            "wheel_radius",
            "belt_width",
            "sidewall_deflection",
        ),
        hewson_stiffness,
    ),
)
#: Figures of the axle stiffnesses the models use against the body.
AXLE_DERIVED: tuple[Derived, ...] = (
    Derived(
        "stiffness_per_load_front",
        "a front-axle cornering stiffness per unit axle load",
        ranges.STIFFNESS_PER_LOAD,
        ("cornering_stiffness_front_axle", "mass", "lf", "lr"),
        lambda cf, m, lf, lr: cf / (m * lr / (lf + lr) * GRAVITY),
    ),
    Derived(
        "stiffness_per_load_rear",
        "a rear-axle cornering stiffness per unit axle load",
        ranges.STIFFNESS_PER_LOAD,
        ("cornering_stiffness_rear_axle", "mass", "lf", "lr"),
        lambda cr, m, lf, lr: cr / (m * lf / (lf + lr) * GRAVITY),
    ),
    Derived(
        "understeer_gradient",
        ranges.UNDERSTEER_GRADIENT.label,
        ranges.UNDERSTEER_GRADIENT,
        ("mass", "lf", "lr", "cornering_stiffness_front_axle", "cornering_stiffness_rear_axle"),
        understeer_gradient_of,
    ),
)
#: Figures of the steering motor and its gear train (the total ratio ``gear_ratio``).
ACTUATOR_DERIVED: tuple[Derived, ...] = (
    Derived(
        "electrical_time_constant",
        ranges.ELECTRICAL_TIME_CONSTANT.label,
        ranges.ELECTRICAL_TIME_CONSTANT,
        ("inductance", "resistance"),
        lambda L, R: L / R,
    ),
    Derived(
        "mechanical_time_constant",
        ranges.MECHANICAL_TIME_CONSTANT.label,
        ranges.MECHANICAL_TIME_CONSTANT,
        ("resistance", "rotor_inertia", "viscous_friction", "torque_constant", "back_emf_constant"),
        mechanical_time_constant_of,
    ),
    Derived(
        "torque_to_back_emf",
        ranges.TORQUE_TO_BACK_EMF.label,
        ranges.TORQUE_TO_BACK_EMF,
        ("torque_constant", "back_emf_constant"),
        lambda kt, kb: kt / kb,
    ),
    Derived("motor_gain", ranges.MOTOR_GAIN.label, ranges.MOTOR_GAIN, _MOTOR, motor_gain_of),
    Derived(
        "no_load_speed",
        ranges.NO_LOAD_SPEED.label,
        ranges.NO_LOAD_SPEED,
        (*_MOTOR, "voltage_limit"),
        lambda R, b, kt, kb, v: motor_gain_of(R, b, kt, kb) * v,
    ),
    Derived(
        "max_steering_rate",
        ranges.MAX_STEERING_RATE.label,
        ranges.MAX_STEERING_RATE,
        (*_MOTOR, "voltage_limit", "gear_ratio"),
        lambda R, b, kt, kb, v, n: motor_gain_of(R, b, kt, kb) * v / n,
    ),
)
#: The total gear ratio of the stages (the Actuator's figure; a field of LoopParams).
GEAR_RATIO_DERIVED = Derived(
    "gear_ratio",
    ranges.GEAR_RATIO.label,
    ranges.GEAR_RATIO,
    ("gear_ratios",),
    lambda stages: math.prod(stages),
)


_building_reference = False
_checking: contextvars.ContextVar[bool] = contextvars.ContextVar("checking", default=True)


@contextmanager
def unchecked() -> Iterator[None]:
    """Build records without checking them: only to evaluate a figure of a trial set-up.

    The parameter-file reader weighs which key to blame for a figure out of range by
    building the set-up with one key reset; that set-up may fail another check, and
    what is asked is the value of the figure all the same (:func:`setup_values`).
    """
    token = _checking.set(False)
    try:
        yield
    finally:
        _checking.reset(token)


def setup_values(s: Setup) -> dict[str, Any]:
    """Every input and resolved figure of a set-up under its record-field name, SI.

    The names the :class:`~headingctl.ranges.Derived` figures take as inputs.
    """
    out: dict[str, Any] = {}
    for rec in (s.vehicle, s.tires.hewson, s.actuator):
        if rec is not None:
            out.update({f.name: getattr(rec, f.name) for f in fields(rec)})
    cf, cr = s.axle_stiffness
    out.update(
        gear_ratio=s.actuator.gear_ratio,
        cornering_stiffness_front_axle=cf,
        cornering_stiffness_rear_axle=cr,
        cornering_coefficient=s.tires.cornering_coefficient,
        tires_per_axle=s.tires.tires_per_axle,
        friction=s.tires.friction,
    )
    return out


@functools.cache
def reference_values() -> dict[str, Any]:
    """:func:`setup_values` of the paper's vehicle.

    The known good vehicle against which :func:`~headingctl.ranges.blame` weighs the
    inputs of a derived figure that left its range; with a small car's CG height and
    width, which the paper does not give (:data:`~headingctl.paper.REFERENCE_CG_HEIGHT`).
    """
    global _building_reference
    from .paper import REFERENCE_CG_HEIGHT, REFERENCE_TRACK_WIDTH, paper_setup

    _building_reference = True
    try:
        out = setup_values(paper_setup())
    finally:
        _building_reference = False
    # the paper gives neither: a small car's, to weigh a figure of either against
    out.update(cg_height=REFERENCE_CG_HEIGHT, width=REFERENCE_TRACK_WIDTH)
    return out


def _references() -> list[dict[str, Any]]:
    return [] if _building_reference else [reference_values()]


def _check_derived(
    checks: tuple[Derived, ...],
    values: dict[str, Any],
    prefix: str,
    shown: dict[str, tuple[str, Any]] | None = None,
) -> None:
    if not _checking.get():
        return
    for d in checks:
        if not d.range.contains(float(d.of(values))):
            d.check(values, references=_references(), prefix=prefix, shown=shown)


#: Relative tolerance for two measurements of the same quantity to agree
#: (lf + lr against a measured wheelbase; corner masses against a weighed mass).
#: 0.5 % covers the rounding of figures printed to three significant digits.
AGREEMENT_RTOL = 5e-3


@dataclass(frozen=True, slots=True, kw_only=True)
class CornerMasses:
    """Masses read on four corner scales (paper eqs. (21)-(22)).

    Attributes
    ----------
    front_left, front_right, rear_left, rear_right : float [kg]
    """

    front_left: float = spec(ranges.CORNER_MASS)
    front_right: float = spec(ranges.CORNER_MASS)
    rear_left: float = spec(ranges.CORNER_MASS)
    rear_right: float = spec(ranges.CORNER_MASS)

    def __post_init__(self) -> None:
        _validate(self)

    @property
    def total(self) -> float:
        """Vehicle mass, kg (paper eq. (21))."""
        return self.front_left + self.front_right + self.rear_left + self.rear_right

    @property
    def front_axle(self) -> float:
        """Static front-axle mass m_f, kg (paper eq. (22))."""
        return self.front_left + self.front_right

    @property
    def rear_axle(self) -> float:
        """Static rear-axle mass m_r, kg (paper eq. (22))."""
        return self.rear_left + self.rear_right


@dataclass(frozen=True, slots=True, kw_only=True)
class Vehicle:
    """Rigid-body figures of the vehicle for the bicycle model.

    Attributes
    ----------
    mass : float [kg]
    yaw_inertia : float [kg m^2]
        Yaw moment of inertia about the CG, I_z.
    lf, lr : float [m]
        Distances from the CG to the front and rear axles.
    cg_height : float or None [m]
        Height of the CG above the ground, for the longitudinal load transfer
        m a_x h / l when the speed changes; ``None``: none (the static axle loads
        at every speed). At most the wheelbase.
    width : float or None [m]
        Overall vehicle width: the body, without mirrors — ISO 3888's W, from which
        the lane-change courses lay out their lanes (:mod:`headingctl.courses`) and
        the width of the footprint checked against their cones; ``None``: not given.
        With a CG height, the static stability factor width / (2 cg_height) must
        be at least 0.15 (see :mod:`headingctl.ranges`); it is defined with the track
        width, which the overall width bounds from above, so this check is a loose one
        (it catches a height or a width off by an order of magnitude).

    Examples
    --------
    >>> v = Vehicle(mass=924.0, yaw_inertia=748.0, lf=1.31, lr=0.62)
    >>> round(v.wheelbase, 2)
    1.93
    """

    mass: float = spec(ranges.MASS)
    yaw_inertia: float = spec(ranges.YAW_INERTIA)
    lf: float = spec(ranges.CG_TO_AXLE)
    lr: float = spec(ranges.CG_TO_AXLE)
    cg_height: float | None = spec(ranges.CG_HEIGHT, optional=True)
    width: float | None = spec(ranges.VEHICLE_WIDTH, optional=True)

    def __post_init__(self) -> None:
        values = _validate(self)
        _check_derived(VEHICLE_DERIVED, values, "Vehicle.")
        if self.cg_height is not None:
            _check_derived(HEIGHT_DERIVED, values, "Vehicle.")
            if self.width is not None:
                _check_derived(WIDTH_DERIVED, values, "Vehicle.")

    @property
    def wheelbase(self) -> float:
        """Wheelbase l = lf + lr, m."""
        return self.lf + self.lr

    @property
    def front_axle_mass(self) -> float:
        """Static mass carried by the front axle, m·lr/l, kg."""
        return self.mass * self.lr / self.wheelbase

    @property
    def rear_axle_mass(self) -> float:
        """Static mass carried by the rear axle, m·lf/l, kg."""
        return self.mass * self.lf / self.wheelbase

    @classmethod
    def from_corner_masses(
        cls,
        corners: CornerMasses,
        *,
        wheelbase: float,
        yaw_inertia: float | None = None,
        cg_height: float | None = None,
        width: float | None = None,
    ) -> Vehicle:
        """Identify mass, CG position and yaw inertia from four corner scales.

        Parameters
        ----------
        corners : CornerMasses
        wheelbase : float [m]
        yaw_inertia : float [kg m^2], optional
            A measured yaw inertia; when omitted it is estimated as two point
            masses at the axles (paper eq. (24)).
        cg_height, width : float [m], optional
            As in :class:`Vehicle` (the scales give neither).

        Notes
        -----
        Paper eqs. (21)-(24): m = Σ corners; m_f, m_r the axle sums;
        lf = l (1 − m_f/m) = l m_r/m; lr = l (1 − m_r/m) = l m_f/m;
        I_z = m_f lf² + m_r lr².
        """
        ranges.WHEELBASE.check("wheelbase", wheelbase)
        m = corners.total
        mf, mr = corners.front_axle, corners.rear_axle
        lf = wheelbase * (1.0 - mf / m)  # paper eq. (23)
        lr = wheelbase * (1.0 - mr / m)  # paper eq. (23)
        iz = mf * lf**2 + mr * lr**2 if yaw_inertia is None else yaw_inertia  # paper eq. (24)
        return cls(mass=m, yaw_inertia=iz, lf=lf, lr=lr, cg_height=cg_height, width=width)


@dataclass(frozen=True, slots=True, kw_only=True)
class HewsonTire:
    """Basic tire data for Hewson's cornering-stiffness estimate (paper Table 3).

    Attributes
    ----------
    aspect_ratio : float [-]
        Section height over section width, a.
    belt_thickness : float [m]
        b.
    belt_compression_modulus : float [N/m^2]
        E.
    wheel_radius : float [m]
        r_w (rim radius).
    belt_width : float [m]
        w.
    sidewall_deflection : float [-]
        s, vertical sidewall deflection under load as a fraction of the
        section height.
    """

    aspect_ratio: float = spec(ranges.ASPECT_RATIO)
    belt_thickness: float = spec(ranges.BELT_THICKNESS)
    belt_compression_modulus: float = spec(ranges.BELT_COMPRESSION_MODULUS)
    wheel_radius: float = spec(ranges.WHEEL_RADIUS)
    belt_width: float = spec(ranges.BELT_WIDTH)
    sidewall_deflection: float = spec(ranges.SIDEWALL_DEFLECTION)

    def __post_init__(self) -> None:
        _check_derived(HEWSON_DERIVED, _validate(self), "HewsonTire.")

    @property
    def section_height(self) -> float:
        """Tire section height w·a, m."""
        return self.belt_width * self.aspect_ratio

    @property
    def contact_patch_length(self) -> float:
        """Contact-patch length L, m (paper eq. (29)).

        L = 2 (r_w + w a) sin(arccos(1 − s w a / (r_w + w a))). The loaded tire
        is a circle of radius r_w + w a cut by a chord at depth s w a.
        """
        return contact_patch_length(
            self.wheel_radius, self.belt_width, self.aspect_ratio, self.sidewall_deflection
        )

    @property
    def cornering_stiffness_per_tire(self) -> float:
        """Hewson's cornering stiffness of one tire, N/rad (paper eq. (28)).

        C_a = 8 E b w³ / (L [2π (r_w + w a) − L]).
        """
        return hewson_stiffness(
            self.aspect_ratio,
            self.belt_thickness,
            self.belt_compression_modulus,
            self.wheel_radius,
            self.belt_width,
            self.sidewall_deflection,
        )


def _default_tire_model() -> TireModel:
    """``Fiala()``, the default tire model (imported here: models.tires imports this module)."""
    from .models.tires import Fiala

    return Fiala()


@dataclass(frozen=True, slots=True, kw_only=True)
class Tires:
    """How the axle cornering stiffnesses are obtained.

    Attributes
    ----------
    method : {"hewson", "vertical-load", "given"}
        Which estimate feeds the models.
    tires_per_axle : int
        Tires on each axle (the bicycle model lumps them).
    front_axle, rear_axle : float [N/rad], optional
        Cornering stiffness per axle, required with ``method="given"``.
    hewson : HewsonTire, optional
        Required with ``method="hewson"``.
    cornering_coefficient : float [1/rad], optional
        Lateral force per unit vertical load per radian of slip; required
        with ``method="vertical-load"``.
    model : TireModel
        The lateral force against slip angle (a record of
        :mod:`headingctl.models.tires`: ``Linear()``, ``Fiala()`` or
        ``MagicFormula(shape=..., curvature=...)``); default ``Fiala()``. Its slope
        at zero slip is the cornering stiffness above; the linear plants use only
        that slope, the nonlinear plant the whole curve.
    friction : float [-]
        Peak friction coefficient μ of tire and road: no axle carries more lateral
        force than μ F_z. Default 0.9, dry asphalt (the nominal value of
        :data:`headingctl.models.tires.ROAD_SURFACES`, which lists the others).
    """

    method: StiffnessMethod = "hewson"
    tires_per_axle: int = spec(ranges.TIRES_PER_AXLE, default=2)
    front_axle: float | None = spec(ranges.CORNERING_STIFFNESS_AXLE, optional=True)
    rear_axle: float | None = spec(ranges.CORNERING_STIFFNESS_AXLE, optional=True)
    hewson: HewsonTire | None = None
    cornering_coefficient: float | None = spec(ranges.CORNERING_COEFFICIENT, optional=True)
    model: TireModel = field(default_factory=_default_tire_model)
    # ROAD_SURFACES["dry-asphalt"].nominal (a test holds the two equal)
    friction: float = spec(ranges.FRICTION, default=0.9)

    def __post_init__(self) -> None:
        if not _checking.get():
            return
        if self.method not in STIFFNESS_METHODS:
            raise ParameterError("Tires.method", self.method, f"one of {STIFFNESS_METHODS}")
        _validate(self)
        from .models.tires import TIRE_MODELS, TireModel

        if not isinstance(self.model, TireModel):
            raise ParameterError(
                "Tires.model",
                self.model,
                "a tire-model record of headingctl.models.tires, one of "
                + ", ".join(f"{c.__name__}()" for c in TIRE_MODELS.values()),
            )
        if self.hewson is not None and not isinstance(self.hewson, HewsonTire):
            raise ParameterError("Tires.hewson", self.hewson, "a HewsonTire or None")
        if self.method == "given" and (self.front_axle is None or self.rear_axle is None):
            raise ParameterError(
                "Tires.front_axle/rear_axle",
                (self.front_axle, self.rear_axle),
                'both given (N/rad) with method "given"',
            )
        if self.method == "hewson" and self.hewson is None:
            raise ParameterError("Tires.hewson", None, 'a HewsonTire with method "hewson"')
        if self.method == "vertical-load" and self.cornering_coefficient is None:
            raise ParameterError(
                "Tires.cornering_coefficient", None, 'a number with method "vertical-load"'
            )

    def hewson_axle_stiffness(self) -> float | None:
        """Hewson's cornering stiffness of one axle (all its tires), N/rad."""
        if self.hewson is None:
            return None
        return self.tires_per_axle * self.hewson.cornering_stiffness_per_tire

    def vertical_load_axle_stiffness(
        self, vehicle: Vehicle, *, gravity: float = GRAVITY
    ) -> tuple[float, float] | None:
        """Front and rear axle stiffness from the static axle loads, N/rad.

        C_axle = μ_α · m_axle · g, with μ_α the cornering coefficient per
        radian (paper Table 4, "from vertical load").
        """
        if self.cornering_coefficient is None:
            return None
        k = self.cornering_coefficient * gravity
        return k * vehicle.front_axle_mass, k * vehicle.rear_axle_mass

    def axle_stiffness(self, vehicle: Vehicle) -> tuple[float, float]:
        """Front and rear axle cornering stiffness by the chosen method, N/rad."""
        if self.method == "given":
            assert self.front_axle is not None and self.rear_axle is not None
            return self.front_axle, self.rear_axle
        if self.method == "hewson":
            c = self.hewson_axle_stiffness()
            assert c is not None
            return c, c
        vl = self.vertical_load_axle_stiffness(vehicle)
        assert vl is not None
        return vl


@dataclass(frozen=True, slots=True, kw_only=True)
class Actuator:
    """DC steering motor with its gear train (paper Table 1, eqs. (17)-(20)).

    Attributes
    ----------
    resistance : float [ohm]
        Terminal resistance R.
    inductance : float [H]
        Terminal inductance L.
    torque_constant : float [N m/A]
        K_t.
    back_emf_constant : float [V s/rad]
        K_b.
    rotor_inertia : float [kg m^2]
        J (rotor plus reflected load).
    viscous_friction : float [N m s/rad]
        b, referred to the motor shaft.
    gear_ratios : tuple of float
        Reduction stages from motor to front wheel (motor angle = product ×
        wheel angle).
    voltage_limit : float [V]
        Supply saturation ±V_max.
    steering_limit : float [rad]
        Front-wheel angle limit ±δ_max.
    """

    resistance: float = spec(ranges.RESISTANCE)
    inductance: float = spec(ranges.INDUCTANCE)
    torque_constant: float = spec(ranges.TORQUE_CONSTANT)
    back_emf_constant: float = spec(ranges.BACK_EMF_CONSTANT)
    rotor_inertia: float = spec(ranges.ROTOR_INERTIA)
    viscous_friction: float = spec(ranges.VISCOUS_FRICTION)
    gear_ratios: tuple[float, ...] = (156.0, 1.47, 15.5)
    voltage_limit: float = spec(ranges.VOLTAGE_LIMIT)
    steering_limit: float = spec(ranges.STEERING_LIMIT)

    def __post_init__(self) -> None:
        if not _checking.get():
            return
        values = _validate(self)
        stages = self.gear_ratios
        if not isinstance(stages, tuple):
            raise ParameterError(
                "Actuator.gear_ratios",
                stages,
                f"a tuple of {ranges.GEAR_STAGES.interval()} stages, each "
                f"{ranges.GEAR_STAGE.describe()}",
            )
        ranges.GEAR_STAGES.check("Actuator.gear_ratios (number of stages)", len(stages))
        for k, g in enumerate(stages):
            ranges.GEAR_STAGE.check(f"Actuator.gear_ratios[{k}]", g)
        _check_derived((GEAR_RATIO_DERIVED,), values, "Actuator.")
        values["gear_ratio"] = self.gear_ratio
        _check_derived(
            ACTUATOR_DERIVED, values, "Actuator.", {"gear_ratio": ("gear_ratios", stages)}
        )

    @property
    def gear_ratio(self) -> float:
        """Total reduction N from motor shaft to front wheel (156·1.47·15.5 = 3554.46)."""
        return math.prod(self.gear_ratios)

    @property
    def electrical_time_constant(self) -> float:
        """τ_e = L/R, s."""
        return self.inductance / self.resistance

    @property
    def motor_gain(self) -> float:
        """Steady motor speed per volt, K_t / (R b + K_t K_b), rad/s/V (eq. (20) DC gain)."""
        return motor_gain_of(
            self.resistance, self.viscous_friction, self.torque_constant, self.back_emf_constant
        )

    @property
    def mechanical_time_constant(self) -> float:
        """τ_m = R J / (R b + K_t K_b), s (the pole of eq. (20))."""
        return mechanical_time_constant_of(
            self.resistance,
            self.rotor_inertia,
            self.viscous_friction,
            self.torque_constant,
            self.back_emf_constant,
        )

    @property
    def is_overdamped(self) -> bool:
        """Whether the speed response to voltage has two real poles (see max_steering_rate)."""
        R, L, kt, kb, J, b = (
            self.resistance,
            self.inductance,
            self.torque_constant,
            self.back_emf_constant,
            self.rotor_inertia,
            self.viscous_friction,
        )
        return (L * b + R * J) ** 2 >= 4 * L * J * (R * b + kt * kb)

    @property
    def no_load_speed(self) -> float:
        """Steady motor speed at the voltage limit, rad/s."""
        return self.motor_gain * self.voltage_limit

    @property
    def max_steering_rate(self) -> float:
        """Largest front-wheel steering rate, rad/s: no-load speed / N.

        Notes
        -----
        When the speed response of eq. (19) has two real poles (an overdamped
        motor: (L b + R J)² ≥ 4 L J (R b + K_t K_b), true of the paper's motor
        and of most small DC motors) its impulse response is non-negative, so
        ``|ω| ≤ motor_gain · V_max`` for any voltage history bounded by
        ``V_max`` starting from rest: the bound is a true maximum. For an
        underdamped motor it is the steady value only; see
        :attr:`is_overdamped`.
        """
        return self.no_load_speed / self.gear_ratio


@dataclass(frozen=True, slots=True, kw_only=True)
class BicycleParams:
    """The resolved figures the bicycle-model kernels consume (SI).

    Attributes
    ----------
    mass : float [kg]
    yaw_inertia : float [kg m^2]
    lf, lr : float [m]
    cornering_stiffness_front_axle, cornering_stiffness_rear_axle : float [N/rad]
        Per axle (all tires of the axle together), as the bicycle model lumps them.
    """

    mass: float = spec(ranges.MASS)
    yaw_inertia: float = spec(ranges.YAW_INERTIA)
    lf: float = spec(ranges.CG_TO_AXLE)
    lr: float = spec(ranges.CG_TO_AXLE)
    cornering_stiffness_front_axle: float = spec(ranges.CORNERING_STIFFNESS_AXLE)
    cornering_stiffness_rear_axle: float = spec(ranges.CORNERING_STIFFNESS_AXLE)

    def __post_init__(self) -> None:
        _check_derived(VEHICLE_DERIVED, _validate(self), "BicycleParams.")

    @property
    def wheelbase(self) -> float:
        """l = lf + lr, m."""
        return self.lf + self.lr


@dataclass(frozen=True, slots=True, kw_only=True)
class Setup:
    """A complete vehicle set-up: body, tires and steering actuator.

    Attributes
    ----------
    vehicle : Vehicle
    tires : Tires
    actuator : Actuator
    corner_masses : CornerMasses, optional
        The scale readings the vehicle was identified from, if any.
    source : str
        Where the set-up came from (a file path or ``"built-in paper vehicle"``).
    """

    vehicle: Vehicle
    tires: Tires
    actuator: Actuator
    corner_masses: CornerMasses | None = None
    source: str = "built-in paper vehicle"

    def __repr__(self) -> str:
        v, a = self.vehicle, self.actuator
        cf, cr = self.axle_stiffness
        return summary(
            "Setup",
            self.source,
            f"{quantity(v.mass, 'kg')}, lf {quantity(v.lf, 'm')}, lr {quantity(v.lr, 'm')}, "
            f"I_z {quantity(v.yaw_inertia, 'kg m^2')}",
            f"{self.tires.method} tires: C_f {quantity(cf, 'N/rad')}, C_r {quantity(cr, 'N/rad')} "
            f"per axle, {self.tires.model.name}, μ {number(self.tires.friction)}",
            f"motor through N = {number(a.gear_ratio)}, ±{quantity(a.voltage_limit, 'V')}, "
            f"±{quantity(a.steering_limit / DEG, '°')}",
        )

    def __post_init__(self) -> None:
        if not _checking.get():
            return
        # the axle stiffnesses the models use, against the body that carries them
        p = self.bicycle
        values = {f.name: getattr(p, f.name) for f in fields(p)}
        shown = {k: (f"Vehicle.{k}", values[k]) for k in ("mass", "lf", "lr")}
        shown["cornering_stiffness_front_axle"] = (
            "Setup.axle_stiffness[0]",
            p.cornering_stiffness_front_axle,
        )
        shown["cornering_stiffness_rear_axle"] = (
            "Setup.axle_stiffness[1]",
            p.cornering_stiffness_rear_axle,
        )
        _check_derived(AXLE_DERIVED, values, "", shown)

    @property
    def axle_stiffness(self) -> tuple[float, float]:
        """Front and rear axle cornering stiffness fed to the models, N/rad."""
        return self.tires.axle_stiffness(self.vehicle)

    @property
    def bicycle(self) -> BicycleParams:
        """The resolved bicycle-model parameters (axle stiffness by the chosen method)."""
        cf, cr = self.axle_stiffness
        v = self.vehicle
        return BicycleParams(
            mass=v.mass,
            yaw_inertia=v.yaw_inertia,
            lf=v.lf,
            lr=v.lr,
            cornering_stiffness_front_axle=cf,
            cornering_stiffness_rear_axle=cr,
        )


# --- S scenarios at once --------------------------------------------------------------

#: The default of each record field that LoopParams takes from no bicycle or actuator.
_FIELD_DEFAULTS: dict[str, Any] = {
    "friction": next(f.default for f in fields(Tires) if f.name == "friction"),
}

# field -> its range: the records' (one declaration, in headingctl.ranges)
_LOOP_RANGES: dict[str, Range] = {
    "speed": ranges.SPEED,
    **{
        k: field_range(BicycleParams, k)
        for k in (
            "mass",
            "yaw_inertia",
            "lf",
            "lr",
            "cornering_stiffness_front_axle",
            "cornering_stiffness_rear_axle",
        )
    },
    **{
        k: field_range(Actuator, k)
        for k in (
            "resistance",
            "inductance",
            "torque_constant",
            "back_emf_constant",
            "rotor_inertia",
            "viscous_friction",
        )
    },
    "gear_ratio": ranges.GEAR_RATIO,
    "voltage_limit": field_range(Actuator, "voltage_limit"),
    "steering_limit": field_range(Actuator, "steering_limit"),
    "friction": field_range(Tires, "friction"),
    "cg_height": ranges.CG_HEIGHT_OR_NONE,
}
#: The figures derived from several fields, checked for every scenario.
_LOOP_DERIVED = (*VEHICLE_DERIVED, *HEIGHT_DERIVED, *AXLE_DERIVED, *ACTUATOR_DERIVED)


@dataclass(frozen=True, slots=True, kw_only=True)
class LoopParams:
    """Physical parameters of S scenarios, each field an array of shape (S,), SI units.

    Every entry is checked against its field's physical range (that of the scalar
    records, :mod:`headingctl.ranges`), and so is every figure derived from several
    fields (the records' :data:`~headingctl.params.VEHICLE_DERIVED`,
    :data:`~headingctl.params.AXLE_DERIVED` and
    :data:`~headingctl.params.ACTUATOR_DERIVED`). A bad entry raises
    :class:`~headingctl.ranges.RangeError` whose ``name`` is the field (for a derived
    figure, the field to blame: the one whose median over the scenarios, or else
    whose value in the paper's vehicle, would bring the figure nearest its range)
    and whose ``index`` is the scenario.

    Attributes
    ----------
    speed : [m/s]
    mass : [kg]
    yaw_inertia : [kg m^2]
    lf, lr : [m]
    cornering_stiffness_front_axle, cornering_stiffness_rear_axle : [N/rad per axle]
    resistance [ohm], inductance [H], torque_constant [N m/A], back_emf_constant [V s/rad],
    rotor_inertia [kg m^2], viscous_friction [N m s/rad], gear_ratio [-],
    voltage_limit [V], steering_limit [rad]
        The steering actuator (the last two apply to the ideal actuator too).
    friction : [-]
        Peak friction coefficient μ of tire and road (:attr:`Tires.friction`).
    cg_height : [m]
        CG height for the longitudinal load transfer (:attr:`Vehicle.cg_height`); 0
        where the vehicle has none.

    The tire model (its kind and shape) is one per batch: it belongs to the plant
    (the nonlinear plant's ``tire``), not to the scenarios.
    """

    speed: np.ndarray
    mass: np.ndarray
    yaw_inertia: np.ndarray
    lf: np.ndarray
    lr: np.ndarray
    cornering_stiffness_front_axle: np.ndarray
    cornering_stiffness_rear_axle: np.ndarray
    resistance: np.ndarray
    inductance: np.ndarray
    torque_constant: np.ndarray
    back_emf_constant: np.ndarray
    rotor_inertia: np.ndarray
    viscous_friction: np.ndarray
    gear_ratio: np.ndarray
    voltage_limit: np.ndarray
    steering_limit: np.ndarray
    friction: np.ndarray
    cg_height: np.ndarray

    def __post_init__(self) -> None:
        arrays = {
            f.name: _LOOP_RANGES[f.name].check_array(f.name, getattr(self, f.name))
            for f in fields(self)
        }
        try:
            shaped = np.broadcast_arrays(*arrays.values())
        except ValueError:
            raise ParameterError(
                "LoopParams",
                {k: v.shape for k, v in arrays.items()},
                "arrays of one length (or scalars)",
            ) from None
        for name, a in zip(arrays, shaped, strict=True):
            a = np.array(np.atleast_1d(a), dtype=float)
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        if self.speed.ndim != 1:
            raise ParameterError("LoopParams", self.speed.shape, "one-dimensional arrays")
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        for d in _LOOP_DERIVED:
            d.check_array(values, [reference_values()])

    def __len__(self) -> int:
        return int(self.speed.shape[0])

    @classmethod
    def build(
        cls, bicycle: BicycleParams, actuator: Actuator, speed: Any, **overrides: Any
    ) -> LoopParams:
        """Parameters from one vehicle and actuator, with any field overridden by an array.

        ``friction`` and ``cg_height``, which are neither the bicycle's nor the
        actuator's, default to those of a default record: the friction of
        ``Tires()`` (0.9, dry asphalt) and no CG height (0), as a vehicle without one.
        :meth:`from_setup` takes them from the set-up.
        """
        base = {
            "speed": speed,
            "mass": bicycle.mass,
            "yaw_inertia": bicycle.yaw_inertia,
            "lf": bicycle.lf,
            "lr": bicycle.lr,
            "cornering_stiffness_front_axle": bicycle.cornering_stiffness_front_axle,
            "cornering_stiffness_rear_axle": bicycle.cornering_stiffness_rear_axle,
            "resistance": actuator.resistance,
            "inductance": actuator.inductance,
            "torque_constant": actuator.torque_constant,
            "back_emf_constant": actuator.back_emf_constant,
            "rotor_inertia": actuator.rotor_inertia,
            "viscous_friction": actuator.viscous_friction,
            "gear_ratio": actuator.gear_ratio,
            "voltage_limit": actuator.voltage_limit,
            "steering_limit": actuator.steering_limit,
            "friction": _FIELD_DEFAULTS["friction"],
            "cg_height": 0.0,
        }
        unknown = set(overrides) - set(base)
        if unknown:
            raise ParameterError("LoopParams", sorted(unknown), f"fields among {sorted(base)}")
        return cls(**{**base, **overrides})

    @classmethod
    def from_setup(cls, setup: Setup, speed: Any, **overrides: Any) -> LoopParams:
        """Parameters of ``setup`` at ``speed`` (scalar or array), with optional overrides.

        ``friction`` is the tires' μ and ``cg_height`` the vehicle's (0 without one).
        """
        h = setup.vehicle.cg_height
        grip = {"friction": setup.tires.friction, "cg_height": 0.0 if h is None else h}
        return cls.build(setup.bicycle, setup.actuator, speed, **{**grip, **overrides})

    def setup_at(self, index: int, *, tire_model: Any = None, source: str = "") -> Setup:
        """Scenario ``index`` as a :class:`Setup`: the records whose :meth:`from_setup` at
        its speed gives back exactly its parameters.

        The axle stiffnesses are ``given``; the gear ratio N is one stage, or two
        (N / 2^k, 2^k) where one stage would exceed :data:`~headingctl.ranges.GEAR_STAGE`
        (a product by a power of two is exact); a CG height of 0 is none.

        Parameters
        ----------
        index : int
        tire_model : TireModel, optional
            The tires' force against slip (default ``Tires``' default, Fiala); the linear
            plants use only its slope, the stiffness.
        source : str
            Where the set-up comes from, for messages.
        """
        i = int(index)
        v = {f.name: float(getattr(self, f.name)[i]) for f in fields(self)}
        g = v["gear_ratio"]
        top = ranges.GEAR_STAGE.high
        assert top is not None
        k = max(0, math.ceil(math.log2(g / top)))
        stages = (g,) if k == 0 else (g / 2.0**k, 2.0**k)
        tires = {} if tire_model is None else {"model": tire_model}
        return Setup(
            vehicle=Vehicle(
                mass=v["mass"],
                yaw_inertia=v["yaw_inertia"],
                lf=v["lf"],
                lr=v["lr"],
                cg_height=v["cg_height"] or None,
            ),
            tires=Tires(
                method="given",
                front_axle=v["cornering_stiffness_front_axle"],
                rear_axle=v["cornering_stiffness_rear_axle"],
                friction=v["friction"],
                **tires,
            ),
            actuator=Actuator(
                resistance=v["resistance"],
                inductance=v["inductance"],
                torque_constant=v["torque_constant"],
                back_emf_constant=v["back_emf_constant"],
                rotor_inertia=v["rotor_inertia"],
                viscous_friction=v["viscous_friction"],
                gear_ratios=stages,
                voltage_limit=v["voltage_limit"],
                steering_limit=v["steering_limit"],
            ),
            source=source or f"batch scenario {i}",
        )

    @property
    def wheelbase(self) -> np.ndarray:
        """l = lf + lr, m."""
        return self.lf + self.lr

    def at_or_above_critical_speed(self) -> np.ndarray:
        """Bool (S,): speed ≥ the scenario's critical speed (oversteer, C_f lf > C_r lr).

        V_crit² = C_f C_r l² / (m (C_f lf − C_r lr)); an understeering or neutral
        scenario has none.
        """
        cf, cr = self.cornering_stiffness_front_axle, self.cornering_stiffness_rear_axle
        num = cf * self.lf - cr * self.lr
        with np.errstate(divide="ignore", invalid="ignore"):
            vc2 = np.where(num > 0, cf * cr * self.wheelbase**2 / (self.mass * num), np.inf)
        return self.speed**2 >= vc2

    def fields_with_one_value(self) -> list[str]:
        """Names of the fields whose entries are all equal (every field when S = 0)."""
        return [f.name for f in fields(self) if not np.any((a := getattr(self, f.name)) != a[:1])]

    def take(self, index: Any) -> LoopParams:
        """The scenarios at ``index`` (an int, slice or index array)."""
        # entries of validated arrays: valid, so not checked again (the batch engine takes
        # a slice for every kernel call)
        out = object.__new__(LoopParams)
        speed = np.atleast_1d(self.speed[index])  # an index out of range raises here
        if speed.ndim != 1:
            raise ParameterError("index", index, "an int, a slice or a 1-d index array")
        n = speed.shape[0]
        same = set() if not isinstance(index, np.ndarray) else set(self.fields_with_one_value())
        for f in fields(self):
            src = getattr(self, f.name)
            if f.name == "speed":
                a = speed
            elif isinstance(index, np.ndarray) and 0 < n <= src.shape[0] and f.name in same:
                # one value for all (most fields of a sweep): any n entries are the first
                # n, and a view of them costs no gather (the batch engine takes the whole
                # batch in another order before it runs it)
                a = src[:n]
            else:
                a = np.atleast_1d(src[index])
            if a.flags.writeable:  # a new array (a slice is a view, read-only already)
                a.setflags(write=False)
            object.__setattr__(out, f.name, a)
        return out

"""Parameter records: vehicle, tires and steering actuator.

All records are frozen, slotted, keyword-only dataclasses holding SI values
(angles in radians). Each field's valid range lives in its metadata and is
checked in ``__post_init__``; a bad value raises
:class:`~headingctl.errors.ParameterError` naming the field, the value and
the allowed range. Derived quantities are properties, never stored twice.

The layering is ``params`` → ``identify`` (derived figures) → ``models``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import Any, Literal

from .errors import ParameterError
from .units import DEG, GRAVITY

__all__ = [
    "Actuator",
    "BicycleParams",
    "CornerMasses",
    "HewsonTire",
    "Setup",
    "Tires",
    "Vehicle",
    "spec",
]

StiffnessMethod = Literal["hewson", "vertical-load", "given"]
STIFFNESS_METHODS: tuple[str, ...] = ("hewson", "vertical-load", "given")


def spec(
    unit: str,
    *,
    gt: float | None = None,
    ge: float | None = None,
    lt: float | None = None,
    le: float | None = None,
    scale: float = 1.0,
    optional: bool = False,
) -> Any:
    """Declare a numeric field with its unit and valid range.

    Parameters
    ----------
    unit : str
        Unit in which the range is stated (and printed in errors).
    gt, ge, lt, le : float, optional
        Open/closed lower and upper bounds, in ``unit``.
    scale : float
        SI value of one ``unit`` (e.g. :data:`~headingctl.units.DEG` for an
        angle stored in radians but bounded in degrees).
    optional : bool
        ``None`` is allowed (and is the default).
    """
    meta = {"unit": unit, "gt": gt, "ge": ge, "lt": lt, "le": le, "scale": scale}
    if optional:
        return field(default=None, metadata=meta)
    return field(metadata=meta)


def describe_range(meta: dict[str, Any]) -> str:
    """Human text for the range declared by :func:`spec`, e.g. ``"> 0 kg"``."""
    unit = meta["unit"]
    lo = (">", meta["gt"]) if meta["gt"] is not None else (">=", meta["ge"])
    hi = ("<", meta["lt"]) if meta["lt"] is not None else ("<=", meta["le"])
    u = f" {unit}" if unit and unit != "-" else ""
    if lo[1] is not None and hi[1] is not None:
        left = "(" if lo[0] == ">" else "["
        right = ")" if hi[0] == "<" else "]"
        return f"a finite number in {left}{lo[1]:g}, {hi[1]:g}{right}{u}"
    if lo[1] is not None:
        return f"a finite number {lo[0]} {lo[1]:g}{u}"
    if hi[1] is not None:
        return f"a finite number {hi[0]} {hi[1]:g}{u}"
    return f"a finite number{u}"


def check_number(name: str, value: Any, meta: dict[str, Any], *, display: Any = None) -> None:
    """Raise :class:`ParameterError` unless ``value`` (SI) lies in the range of ``meta``.

    ``display`` is the value as the user wrote it (defaults to ``value`` in
    the range's unit).
    """
    scale = meta["scale"]
    allowed = describe_range(meta)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ParameterError(name, value if display is None else display, allowed)
    shown = value / scale if display is None else display
    if isinstance(shown, float):
        shown = float(f"{shown:.12g}")
    x = value / scale
    ok = math.isfinite(x)
    if ok and meta["gt"] is not None:
        ok = x > meta["gt"]
    if ok and meta["ge"] is not None:
        ok = x >= meta["ge"]
    if ok and meta["lt"] is not None:
        ok = x < meta["lt"]
    if ok and meta["le"] is not None:
        ok = x <= meta["le"]
    if not ok:
        raise ParameterError(name, shown, allowed)


def _validate(obj: Any) -> None:
    """Check every :func:`spec` field of a record against its declared range."""
    cls = type(obj).__name__
    for f in fields(obj):
        if "unit" not in f.metadata:
            continue
        value = getattr(obj, f.name)
        if value is None and f.default is None:
            continue
        check_number(f"{cls}.{f.name}", value, dict(f.metadata))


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

    front_left: float = spec("kg", gt=0)
    front_right: float = spec("kg", gt=0)
    rear_left: float = spec("kg", gt=0)
    rear_right: float = spec("kg", gt=0)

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

    Examples
    --------
    >>> v = Vehicle(mass=924.0, yaw_inertia=748.0, lf=1.31, lr=0.62)
    >>> round(v.wheelbase, 2)
    1.93
    """

    mass: float = spec("kg", gt=0)
    yaw_inertia: float = spec("kg m^2", gt=0)
    lf: float = spec("m", gt=0)
    lr: float = spec("m", gt=0)

    def __post_init__(self) -> None:
        _validate(self)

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
    ) -> Vehicle:
        """Identify mass, CG position and yaw inertia from four corner scales.

        Parameters
        ----------
        corners : CornerMasses
        wheelbase : float [m]
        yaw_inertia : float [kg m^2], optional
            A measured yaw inertia; when omitted it is estimated as two point
            masses at the axles (paper eq. (24)).

        Notes
        -----
        Paper eqs. (21)-(24): m = Σ corners; m_f, m_r the axle sums;
        lf = l (1 − m_f/m) = l m_r/m; lr = l (1 − m_r/m) = l m_f/m;
        I_z = m_f lf² + m_r lr².
        """
        check_number("Vehicle.wheelbase", wheelbase, {**_M_SPEC})
        m = corners.total
        mf, mr = corners.front_axle, corners.rear_axle
        lf = wheelbase * (1.0 - mf / m)  # paper eq. (23)
        lr = wheelbase * (1.0 - mr / m)  # paper eq. (23)
        iz = mf * lf**2 + mr * lr**2 if yaw_inertia is None else yaw_inertia  # paper eq. (24)
        return cls(mass=m, yaw_inertia=iz, lf=lf, lr=lr)


_M_SPEC = {"unit": "m", "gt": 0, "ge": None, "lt": None, "le": None, "scale": 1.0}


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

    aspect_ratio: float = spec("-", gt=0, le=1.5)
    belt_thickness: float = spec("m", gt=0, lt=0.1)
    belt_compression_modulus: float = spec("N/m^2", gt=0)
    wheel_radius: float = spec("m", gt=0, lt=2.0)
    belt_width: float = spec("m", gt=0, lt=1.0)
    sidewall_deflection: float = spec("-", gt=0, lt=1.0)

    def __post_init__(self) -> None:
        _validate(self)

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
        r = self.wheel_radius + self.section_height
        depth = self.sidewall_deflection * self.section_height
        return 2.0 * r * math.sin(math.acos(1.0 - depth / r))

    @property
    def cornering_stiffness_per_tire(self) -> float:
        """Hewson's cornering stiffness of one tire, N/rad (paper eq. (28)).

        C_a = 8 E b w³ / (L [2π (r_w + w a) − L]).
        """
        L = self.contact_patch_length
        r = self.wheel_radius + self.section_height
        num = 8.0 * self.belt_compression_modulus * self.belt_thickness * self.belt_width**3
        return num / (L * (2.0 * math.pi * r - L))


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
    """

    method: StiffnessMethod = "hewson"
    tires_per_axle: int = 2
    front_axle: float | None = spec("N/rad", gt=0, optional=True)
    rear_axle: float | None = spec("N/rad", gt=0, optional=True)
    hewson: HewsonTire | None = None
    cornering_coefficient: float | None = spec("1/deg", gt=0, le=5.0, scale=1 / DEG, optional=True)

    def __post_init__(self) -> None:
        if self.method not in STIFFNESS_METHODS:
            raise ParameterError("Tires.method", self.method, f"one of {STIFFNESS_METHODS}")
        n = self.tires_per_axle
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 8:
            raise ParameterError("Tires.tires_per_axle", n, "a whole number from 1 to 8")
        _validate(self)
        if self.method == "given" and (self.front_axle is None or self.rear_axle is None):
            raise ParameterError(
                "Tires.front_axle/rear_axle", (self.front_axle, self.rear_axle),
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

    def vertical_load_axle_stiffness(self, vehicle: Vehicle, *, gravity: float = GRAVITY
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

    resistance: float = spec("ohm", gt=0)
    inductance: float = spec("H", gt=0)
    torque_constant: float = spec("N m/A", gt=0)
    back_emf_constant: float = spec("V s/rad", gt=0)
    rotor_inertia: float = spec("kg m^2", gt=0)
    viscous_friction: float = spec("N m s/rad", ge=0)
    gear_ratios: tuple[float, ...] = (156.0, 1.47, 15.5)
    voltage_limit: float = spec("V", gt=0, le=1000)
    steering_limit: float = spec("deg", gt=0, lt=90, scale=DEG)

    def __post_init__(self) -> None:
        _validate(self)
        if not isinstance(self.gear_ratios, tuple) or not self.gear_ratios:
            raise ParameterError("Actuator.gear_ratios", self.gear_ratios,
                                 "a non-empty tuple of numbers > 0")
        for k, g in enumerate(self.gear_ratios):
            check_number(f"Actuator.gear_ratios[{k}]", g, {**RATIO_SPEC})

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
        return self.torque_constant / (
            self.resistance * self.viscous_friction + self.torque_constant * self.back_emf_constant
        )

    @property
    def mechanical_time_constant(self) -> float:
        """τ_m = R J / (R b + K_t K_b), s (the pole of eq. (20))."""
        return (self.resistance * self.rotor_inertia) / (
            self.resistance * self.viscous_friction + self.torque_constant * self.back_emf_constant
        )

    @property
    def is_overdamped(self) -> bool:
        """Whether the speed response to voltage has two real poles (see max_steering_rate)."""
        R, L, kt, kb, J, b = (self.resistance, self.inductance, self.torque_constant,
                              self.back_emf_constant, self.rotor_inertia, self.viscous_friction)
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


RATIO_SPEC = {"unit": "-", "gt": 0, "ge": None, "lt": None, "le": 1e6, "scale": 1.0}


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

    mass: float = spec("kg", gt=0)
    yaw_inertia: float = spec("kg m^2", gt=0)
    lf: float = spec("m", gt=0)
    lr: float = spec("m", gt=0)
    cornering_stiffness_front_axle: float = spec("N/rad", gt=0)
    cornering_stiffness_rear_axle: float = spec("N/rad", gt=0)

    def __post_init__(self) -> None:
        _validate(self)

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

    @property
    def axle_stiffness(self) -> tuple[float, float]:
        """Front and rear axle cornering stiffness fed to the models, N/rad."""
        return self.tires.axle_stiffness(self.vehicle)

    def bicycle(self) -> BicycleParams:
        """The resolved bicycle-model parameters."""
        cf, cr = self.axle_stiffness
        v = self.vehicle
        return BicycleParams(
            mass=v.mass, yaw_inertia=v.yaw_inertia, lf=v.lf, lr=v.lr,
            cornering_stiffness_front_axle=cf, cornering_stiffness_rear_axle=cr,
        )

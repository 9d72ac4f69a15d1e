"""Derived figures of a set-up: identification, tire stiffness, understeer, grip, actuator.

:func:`identify` gathers, from a :class:`~headingctl.params.Setup`, every
figure the paper derives from its tables (eqs. (21)-(24), (28)-(29),
Table 4, the gear train and eq. (20)), and the grip limit of the tires on the
road (μ g and μ F_z per axle, which the paper does not consider), into one
immutable record.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from .models.bicycle import (
    characteristic_speed,
    critical_speed,
    is_neutral_steer,
    understeer_gradient,
)
from .numfmt import number, quantity, summary
from .params import BicycleParams, Setup
from .units import DEG, GRAVITY

__all__ = ["Identification", "identify"]


@dataclass(frozen=True, slots=True, kw_only=True)
class Identification:
    """Figures derived from a set-up, SI units.

    Attributes
    ----------
    mass, front_axle_mass, rear_axle_mass : float [kg]
    lf, lr, wheelbase : float [m]
    yaw_inertia : float [kg m^2]
    identified_from_corner_masses : bool
        Whether mass, lf, lr and I_z came from corner scales (eqs. (21)-(24)).
    stiffness_method : str
    cornering_stiffness_front_axle, cornering_stiffness_rear_axle : float [N/rad]
        Per axle, as fed to the models.
    hewson_stiffness_per_tire, hewson_stiffness_per_axle : float or None [N/rad]
    hewson_contact_patch_length : float or None [m]
    vertical_load_stiffness_front_axle, vertical_load_stiffness_rear_axle : float or None [N/rad]
    understeer_gradient : float [rad/(m/s^2)]
        Of the stiffness fed to the models; < 0 oversteer.
    understeer_gradient_hewson, understeer_gradient_vertical_load : float or None
    steer_character : str
        ``"oversteer"``, ``"neutral steer"`` or ``"understeer"``.
    critical_speed : float or None [m/s]
    characteristic_speed : float or None [m/s]
    gear_ratio : float [-]
    electrical_time_constant, mechanical_time_constant : float [s]
    motor_gain : float [rad/s/V]
    no_load_speed : float [rad/s]
        At the voltage limit.
    max_steering_rate : float [rad/s]
        Front wheel, at the voltage limit.
    steering_limit : float [rad]
    voltage_limit : float [V]
    tire_model : str
        The tire model's name (``"linear"``, ``"fiala"``, ``"magic-formula"``).
    friction : float [-]
        Peak friction coefficient μ of tire and road.
    max_lateral_acceleration : float [m/s^2]
        The grip limit μ g: no steady turn on a level road exceeds it, whatever the
        load transfer (the axle loads sum to m g).
    peak_lateral_force_front_axle, peak_lateral_force_rear_axle : float [N]
        μ F_z of each axle at its static load (F_z = m_axle g): the most lateral force
        the tires give (the linear tire model has no limit; these are then the forces
        beyond which the linear model is no longer valid).
    cg_height : float or None [m]
    width : float or None [m]
        Overall vehicle width (ISO 3888's W).
    """

    mass: float
    front_axle_mass: float
    rear_axle_mass: float
    lf: float
    lr: float
    wheelbase: float
    yaw_inertia: float
    identified_from_corner_masses: bool
    stiffness_method: str
    tires_per_axle: int
    cornering_stiffness_front_axle: float
    cornering_stiffness_rear_axle: float
    hewson_stiffness_per_tire: float | None
    hewson_stiffness_per_axle: float | None
    hewson_contact_patch_length: float | None
    vertical_load_stiffness_front_axle: float | None
    vertical_load_stiffness_rear_axle: float | None
    understeer_gradient: float
    understeer_gradient_hewson: float | None
    understeer_gradient_vertical_load: float | None
    steer_character: str
    critical_speed: float | None
    characteristic_speed: float | None
    gear_ratio: float
    electrical_time_constant: float
    mechanical_time_constant: float
    motor_gain: float
    no_load_speed: float
    max_steering_rate: float
    steering_limit: float
    voltage_limit: float
    tire_model: str
    friction: float
    max_lateral_acceleration: float
    peak_lateral_force_front_axle: float
    peak_lateral_force_rear_axle: float
    cg_height: float | None
    width: float | None

    def __repr__(self) -> str:
        vc = (
            f", critical speed {quantity(self.critical_speed, 'm/s')}"
            if self.critical_speed is not None
            else ""
        )
        return summary(
            "Identification",
            f"{quantity(self.mass, 'kg')}, lf {quantity(self.lf, 'm')}, lr "
            f"{quantity(self.lr, 'm')}, I_z {quantity(self.yaw_inertia, 'kg m^2')}",
            f"C_f {quantity(self.cornering_stiffness_front_axle, 'N/rad')}, C_r "
            f"{quantity(self.cornering_stiffness_rear_axle, 'N/rad')} per axle "
            f"({self.stiffness_method})",
            f"{self.steer_character}{vc}",
            f"{self.tire_model} tires, μ {number(self.friction)}: grip limit "
            f"{quantity(self.max_lateral_acceleration, 'm/s^2')}",
            f"max steering rate {quantity(self.max_steering_rate / DEG, '°/s')}",
        )

    def as_dict(self) -> dict[str, object]:
        """All fields under their names (the ``identify --json`` keys)."""
        return asdict(self)


def _character(p: BicycleParams) -> str:
    if is_neutral_steer(p):
        return "neutral steer"
    return "understeer" if understeer_gradient(p) > 0 else "oversteer"


def _gradient(p: BicycleParams, cf: float, cr: float) -> float:
    return understeer_gradient(
        BicycleParams(
            mass=p.mass,
            yaw_inertia=p.yaw_inertia,
            lf=p.lf,
            lr=p.lr,
            cornering_stiffness_front_axle=cf,
            cornering_stiffness_rear_axle=cr,
        )
    )


def identify(setup: Setup) -> Identification:
    """Every derived figure of ``setup``.

    Examples
    --------
    >>> from headingctl.paper import paper_setup
    >>> round(identify(paper_setup()).gear_ratio, 2)
    3554.46
    """
    v, t, a = setup.vehicle, setup.tires, setup.actuator
    p = setup.bicycle
    cf, cr = p.cornering_stiffness_front_axle, p.cornering_stiffness_rear_axle
    k = understeer_gradient(p)
    hew_axle = t.hewson_axle_stiffness()
    vl = t.vertical_load_axle_stiffness(v)
    return Identification(
        mass=v.mass,
        front_axle_mass=v.front_axle_mass,
        rear_axle_mass=v.rear_axle_mass,
        lf=v.lf,
        lr=v.lr,
        wheelbase=v.wheelbase,
        yaw_inertia=v.yaw_inertia,
        identified_from_corner_masses=setup.corner_masses is not None,
        stiffness_method=t.method,
        tires_per_axle=t.tires_per_axle,
        cornering_stiffness_front_axle=cf,
        cornering_stiffness_rear_axle=cr,
        hewson_stiffness_per_tire=(
            None if t.hewson is None else t.hewson.cornering_stiffness_per_tire
        ),
        hewson_stiffness_per_axle=hew_axle,
        hewson_contact_patch_length=None if t.hewson is None else t.hewson.contact_patch_length,
        vertical_load_stiffness_front_axle=None if vl is None else vl[0],
        vertical_load_stiffness_rear_axle=None if vl is None else vl[1],
        understeer_gradient=k,
        understeer_gradient_hewson=None if hew_axle is None else _gradient(p, hew_axle, hew_axle),
        understeer_gradient_vertical_load=None if vl is None else _gradient(p, *vl),
        steer_character=_character(p),
        critical_speed=critical_speed(p),
        characteristic_speed=characteristic_speed(p),
        gear_ratio=a.gear_ratio,
        electrical_time_constant=a.electrical_time_constant,
        mechanical_time_constant=a.mechanical_time_constant,
        motor_gain=a.motor_gain,
        no_load_speed=a.no_load_speed,
        max_steering_rate=a.max_steering_rate,
        steering_limit=a.steering_limit,
        voltage_limit=a.voltage_limit,
        tire_model=t.model.name,
        friction=t.friction,
        max_lateral_acceleration=t.friction * GRAVITY,
        # μ F_z at the static axle loads m_axle g
        peak_lateral_force_front_axle=t.friction * v.front_axle_mass * GRAVITY,
        peak_lateral_force_rear_axle=t.friction * v.rear_axle_mass * GRAVITY,
        cg_height=v.cg_height,
        width=v.width,
    )

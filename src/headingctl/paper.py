"""The vehicle of Behera et al. (2019), built in as the default set-up.

Values are those printed in the paper's Tables 1-3, converted to SI here,
once. Table 1 gives L in mH, K_t in mN m/A and J in g cm²; the viscous
friction b is not printed and is inferred from eq. (20) (see
:data:`VISCOUS_FRICTION`).

References
----------
B. Behera, M. I. Ansari, F. B. Sayyad, S. F. Sayyad, "Double Loop Decoupled
Proportional Controller for Dynamic and Kinematic Model for a Ground
Vehicle", Int. J. on Emerging Technologies 10(2): 129-135, 2019.
"""

from __future__ import annotations

from .params import Actuator, CornerMasses, HewsonTire, Setup, Tires, Vehicle
from .units import DEG, G_CM2, MH, MNM

__all__ = [
    "CORNER_MASSES",
    "PAPER_RUNS",
    "PAPER_SPEEDS",
    "REFERENCE_CG_HEIGHT",
    "REFERENCE_TRACK_WIDTH",
    "VISCOUS_FRICTION",
    "paper_actuator",
    "paper_corner_mass_setup",
    "paper_hewson_tire",
    "paper_setup",
    "paper_vehicle",
]

#: Corner-scale readings, kg (Table 2).
CORNER_MASSES = CornerMasses(front_left=158.0, front_right=137.0, rear_left=360.0, rear_right=269.0)
#: Wheelbase, m (Table 2).
WHEELBASE = 1.93

#: Viscous friction at the motor shaft, N m s/rad. Not in Table 1: eq. (20)
#: prints G = 302 / (s (0.044 s + 9.164)), which is K_t / (s (R J s + R b + K_t K_b))
#: scaled by 10^4. Its constant term gives R b + K_t K_b = 9.164e-4, so
#: b = (9.164e-4 − 0.0302·0.0301) / 0.317 = 2.33e-5 N m s/rad.
VISCOUS_FRICTION = 2.33e-5

#: CG height and overall vehicle width, m: *not in the paper*, which gives neither (nor a friction
#: coefficient: its tires are linear, and the set-up takes the records' default μ 0.9, dry
#: asphalt). :func:`paper_setup` leaves both out (no load transfer); these, a small car's,
#: are only the reference against which an error in a parameter file weighs which key to
#: blame for a figure of the CG height or the width (:func:`headingctl.ranges.blame`).
REFERENCE_CG_HEIGHT = 0.55
REFERENCE_TRACK_WIDTH = 1.3

#: Speeds and outer gains of the paper's section VII (m/s, rad/rad).
PAPER_SPEEDS: tuple[tuple[float, float], ...] = ((4.0, 0.8), (10.0, 0.1), (20.0, 0.08))
#: The paper's runs at each speed (section VII, Figs. 6-11): the dynamic and the kinematic
#: plant, without ("ideal") and with ("motor") the steering actuator, as (plant, actuator)
#: names of the registries, in the order the report and ``simulate --compare`` show them.
PAPER_RUNS: tuple[tuple[str, str], ...] = tuple(
    (p, a) for a in ("ideal", "motor") for p in ("dynamic", "kinematic")
)


def paper_vehicle() -> Vehicle:
    """Mass, yaw inertia and CG position as printed in Table 2."""
    return Vehicle(mass=924.0, yaw_inertia=748.0, lf=1.31, lr=0.62)


def paper_hewson_tire() -> HewsonTire:
    """Tire data of Table 3."""
    return HewsonTire(
        aspect_ratio=0.5,
        belt_thickness=0.015,
        belt_compression_modulus=27.0e6,
        wheel_radius=0.254,
        belt_width=0.205,
        sidewall_deflection=0.15,
    )


def paper_actuator() -> Actuator:
    """Steering motor of Table 1 with the 156 × 1.47 × 15.5 gear train, ±20 V, ±35°."""
    return Actuator(
        resistance=0.317,
        inductance=0.0823 * MH,
        torque_constant=30.2 * MNM,
        back_emf_constant=0.0301,
        rotor_inertia=138.0 * G_CM2,
        viscous_friction=VISCOUS_FRICTION,
        gear_ratios=(156.0, 1.47, 15.5),
        voltage_limit=20.0,
        steering_limit=35.0 * DEG,
    )


def _paper_tires() -> Tires:
    return Tires(
        method="hewson",
        tires_per_axle=2,
        hewson=paper_hewson_tire(),
        # not printed: 0.3 per degree reproduces Table 4's "from vertical load" column
        cornering_coefficient=0.3 / DEG,
    )


def paper_setup() -> Setup:
    """The paper's vehicle as printed (Table 2 figures, Hewson tires, Table 1 motor)."""
    return Setup(vehicle=paper_vehicle(), tires=_paper_tires(), actuator=paper_actuator())


def paper_corner_mass_setup() -> Setup:
    """The paper's vehicle identified from its corner masses (eqs. (21)-(24))."""
    return Setup(
        vehicle=Vehicle.from_corner_masses(CORNER_MASSES, wheelbase=WHEELBASE),
        tires=_paper_tires(),
        actuator=paper_actuator(),
        corner_masses=CORNER_MASSES,
        source="built-in paper vehicle (from corner masses)",
    )

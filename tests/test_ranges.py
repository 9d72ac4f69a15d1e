"""Every number has a physical range; derived figures are checked; errors blame the input.

The extreme numbers of issue 16 each get a test here (run through the CLI in-process, as
a user would meet them), and so does each kind of message: a key out of its own range,
a derived figure out of its range (naming the key to change and the figure), an array
entry (naming the field and the index), a simulation option.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import replace

import numpy as np
import pytest

from headingctl import ranges
from headingctl.control import CascadedP
from headingctl.errors import ParameterError
from headingctl.paper import paper_setup
from headingctl.paramfile import TEMPLATE, load_setup, parse_setup
from headingctl.params import (
    ACTUATOR_DERIVED,
    AXLE_DERIVED,
    HEWSON_DERIVED,
    VEHICLE_DERIVED,
    Actuator,
    HewsonTire,
    LoopParams,
    Vehicle,
)
from headingctl.ranges import Range, RangeError
from headingctl.sim import Scenario
from headingctl.sim.batch import simulate_batch

PAPER = paper_setup()
BIG = "1" + "0" * 400  # an integer of 401 digits


# --------------------------------------------------------------- the range record


def test_range_checks_and_describes_its_bounds():
    r = Range("kg", ge=10, le=1e5)
    assert r.check("mass", 924) == 924.0
    assert r.describe() == "a finite number in [10, 100000] kg"
    for bad in (9.99, 1e5 * (1 + 1e-12), math.nan, math.inf, -math.inf, 0):
        with pytest.raises(RangeError, match=r"mass = .*: must be a finite number in \[10"):
            r.check("mass", bad)
    for wrong in ("924", True, None, [924.0], {"a": 1}):
        with pytest.raises(RangeError) as info:
            r.check("mass", wrong)
        assert info.value.value is wrong
    assert Range("m", gt=0).describe() == "a finite number > 0 m"
    assert Range("-", gt=0, lt=1).describe() == "a finite number in (0, 1)"
    assert ranges.TIRES_PER_AXLE.describe() == "a whole number in [1, 8]"


def test_a_huge_integer_is_out_of_range_not_an_overflow():
    with pytest.raises(RangeError) as info:
        ranges.MASS.check("mass", int(BIG))
    assert info.value.number == math.inf
    assert "1.000e+400 (an integer of 401 digits)" in str(info.value)
    with pytest.raises(RangeError):
        ranges.MASS.check_given("mass", -int(BIG))
    with pytest.raises(RangeError, match=r"mass\[1\]"):
        ranges.MASS.check_array("mass", [924.0, int(BIG)])


def test_a_range_in_other_units_shows_the_unit_it_is_stated_in():
    with pytest.raises(RangeError) as info:
        ranges.STEERING_LIMIT.check("steering_limit", math.radians(90.0))
    assert info.value.value == 90.0 and "[1, 85] deg" in info.value.allowed
    assert ranges.STEERING_LIMIT.check_given("steering_limit_deg", 35) == pytest.approx(
        math.radians(35)
    )


def test_check_array_names_the_index_of_the_first_bad_entry():
    with pytest.raises(RangeError) as info:
        ranges.MASS.check_array("mass", np.array([924.0, 900.0, 5.0, -1.0]))
    e = info.value
    assert (e.name, e.index, e.field, e.value) == ("mass", 2, "mass[2]", 5.0)
    with pytest.raises(RangeError) as info:
        ranges.MASS.check_array("mass", np.array(True))
    assert info.value.index is None
    with pytest.raises(RangeError) as info:
        ranges.MASS.check_array("mass", ["924", 900.0])
    assert info.value.index == 0


def test_distance_grows_away_from_the_range():
    r = Range("N/rad", ge=1.0, le=1e7)
    assert r.distance(5.0) == 0.0
    assert 0 < r.distance(2e7) < r.distance(2e9) < r.distance(math.inf) == math.inf
    assert 0 < r.distance(0.5) < r.distance(1e-300) < r.distance(0.0) < r.distance(-1.0)
    assert r.distance(math.nan) == math.inf


# ------------------------------------------------------- the ranges of the records


def test_the_paper_vehicle_lies_inside_every_range_and_derived_range():
    s = PAPER
    values = {
        **{k: getattr(s.vehicle, k) for k in ("mass", "yaw_inertia", "lf", "lr")},
        **{
            f: getattr(s.tires.hewson, f)
            for f in (
                "aspect_ratio",
                "belt_thickness",
                "belt_compression_modulus",
                "wheel_radius",
                "belt_width",
                "sidewall_deflection",
            )
        },
        **{
            f: getattr(s.actuator, f)
            for f in (
                "resistance",
                "inductance",
                "torque_constant",
                "back_emf_constant",
                "rotor_inertia",
                "viscous_friction",
                "voltage_limit",
            )
        },
        "gear_ratio": s.actuator.gear_ratio,
        "cornering_stiffness_front_axle": s.axle_stiffness[0],
        "cornering_stiffness_rear_axle": s.axle_stiffness[1],
    }
    for d in (*VEHICLE_DERIVED, *HEWSON_DERIVED, *AXLE_DERIVED, *ACTUATOR_DERIVED):
        x = float(d.of(values))
        lo, hi = d.range.low, d.range.high
        # well inside: a factor of 1.5 from either bound (or the bound is 0)
        assert d.range.contains(x), d.name
        if lo:
            assert x >= 1.5 * lo, d.name
        if hi:
            assert abs(x) <= hi / 1.5, d.name


def test_every_derived_figure_of_the_records_is_the_property_it_checks():
    a, t = PAPER.actuator, PAPER.tires.hewson
    by_name = {d.name: d for d in (*HEWSON_DERIVED, *ACTUATOR_DERIVED)}
    vals = {
        f: getattr(a, f)
        for f in (
            "resistance",
            "inductance",
            "torque_constant",
            "back_emf_constant",
            "rotor_inertia",
            "viscous_friction",
            "voltage_limit",
        )
    }
    vals["gear_ratio"] = a.gear_ratio
    for name in (
        "electrical_time_constant",
        "mechanical_time_constant",
        "motor_gain",
        "no_load_speed",
        "max_steering_rate",
    ):
        assert by_name[name].of(vals) == getattr(a, name), name
    tv = {
        f: getattr(t, f)
        for f in (
            "aspect_ratio",
            "belt_thickness",
            "belt_compression_modulus",
            "wheel_radius",
            "belt_width",
            "sidewall_deflection",
        )
    }
    assert by_name["contact_patch_length"].of(tv) == t.contact_patch_length
    assert by_name["cornering_stiffness_per_tire"].of(tv) == t.cornering_stiffness_per_tire


def test_a_record_blames_the_field_that_puts_a_derived_figure_out_of_range():
    with pytest.raises(RangeError) as info:
        replace(PAPER.actuator, resistance=100.0)
    e = info.value
    assert e.field == "Actuator.resistance" and e.value == 100.0
    assert e.quantity == "electrical_time_constant"
    assert str(e) == (
        "Actuator.resistance = 100.0: gives an electrical time constant L/R of "
        "8.23e-07 s, outside [1e-06, 0.1] s"
    )
    with pytest.raises(
        RangeError,
        match=r"^Actuator\.gear_ratios = \[100.0, 100.0, 100.0\]: "
        r"gives a total gear ratio of 1e\+06, outside \[1, 100000\]$",
    ):
        replace(PAPER.actuator, gear_ratios=(100.0, 100.0, 100.0))
    with pytest.raises(RangeError, match=r"^Vehicle\.yaw_inertia = 74800"):
        replace(PAPER.vehicle, yaw_inertia=74800.0)
    with pytest.raises(
        RangeError,
        match=r"^HewsonTire\.belt_compression_modulus = 1e\+10: "
        r"gives a cornering stiffness per tire",
    ):
        replace(PAPER.tires.hewson, belt_compression_modulus=1e10)


# ------------------------------------------------------------- array records


def test_array_errors_carry_the_field_and_the_scenario():
    speed = np.full(5, 10.0)
    with pytest.raises(RangeError) as info:
        LoopParams.from_setup(PAPER, speed, mass=np.array([924.0, 900, 950, -280.1, 924]))
    e = info.value
    assert (e.name, e.index, e.value) == ("mass", 3, -280.1)
    assert str(e) == "mass[3] = -280.1: must be a finite number in [10, 100000] kg"
    # a derived figure: the field that varies across the scenarios is blamed
    resistance = np.array([0.317, 0.3, 0.35, 0.317, 200.0])
    with pytest.raises(RangeError) as info:
        LoopParams.from_setup(PAPER, speed, resistance=resistance)
    e = info.value
    assert (e.name, e.index, e.quantity) == ("resistance", 4, "electrical_time_constant")
    assert str(e).startswith(
        "resistance[4] = 200.0: gives an electrical time constant L/R of "
        "4.11e-07 s, outside [1e-06, 0.1] s"
    )
    # one scenario: the field furthest from the paper's vehicle
    with pytest.raises(RangeError) as info:
        LoopParams.from_setup(PAPER, 10.0, inductance=0.05)
    assert (info.value.name, info.value.index) == ("inductance", 0)


def test_loop_params_refuse_what_the_records_refuse():
    # one range for each field: LoopParams takes the records'
    for field, bad in (
        ("gear_ratio", 0.5),
        ("steering_limit", 1.6),
        ("viscous_friction", -1e-9),
        ("cornering_stiffness_rear_axle", 1e9),
    ):
        with pytest.raises(RangeError) as info:
            LoopParams.from_setup(PAPER, 10.0, **{field: bad})
        assert info.value.name == field
    with pytest.raises(RangeError) as info:
        LoopParams.from_setup(PAPER, np.array([10.0, 0.0]))
    assert (info.value.name, info.value.index) == ("speed", 1)


# ------------------------------------------------------------------ simulations


def test_scenario_checks_every_number_against_its_range():
    ctrl = CascadedP(kp=0.8, inner_gain=1.6)
    ok = {"setup": PAPER, "speed": 4.0, "controller": ctrl}
    for field, bad in (
        ("speed", 0.0),
        ("speed", 101.0),
        ("duration", 2e5),
        ("step", 0.6),
        ("step", 1e-7),
        ("sample_rate", 0.5),
        ("sample_rate", 1001.0),
    ):
        with pytest.raises(RangeError) as info:
            Scenario(**{**ok, field: bad})
        assert info.value.field == field


def test_simulate_batch_has_the_ranges_of_a_single_run():
    # issue 16: a sweep with step = 10 s over a 5 s run gave a settling time of 9.8 s
    params = LoopParams.from_setup(PAPER, np.array([4.0, 10.0]))
    for kw, field in (
        ({"step": 10.0}, "step"),
        ({"sample_rate": 1e-300}, "sample_rate"),
        ({"duration": 0.0}, "duration"),
    ):
        with pytest.raises(RangeError) as info:
            simulate_batch(params, kp=0.8, inner_gain=1.6, **kw)
        assert info.value.field == field


# ---------------------------------------------------------------- the template


def test_the_template_documents_every_key_with_its_range_and_is_the_paper_vehicle(tmp_path):
    from headingctl.paramfile import (
        _ACTUATOR_KEYS,
        _CORNER_KEYS,
        _HEWSON_KEYS,
        _TIRE_KEYS,
        _VEHICLE_KEYS,
        _VL_KEYS,
    )

    keys = {
        **_VEHICLE_KEYS,
        **_CORNER_KEYS,
        **_TIRE_KEYS,
        **_HEWSON_KEYS,
        **_VL_KEYS,
        **{k: r for k, (_, r) in _ACTUATOR_KEYS.items()},
    }
    lines = TEMPLATE.splitlines()
    for key, rng in keys.items():
        line = next(x for x in lines if re.match(rf"^(# )?{key} = ", x))
        if key in _CORNER_KEYS:  # their range is stated once, on the section's line
            line = next(x for x in lines if x.startswith("# [vehicle.corner_masses]"))
        assert rng.interval() in line, (key, line)
    for d in (*VEHICLE_DERIVED, *HEWSON_DERIVED, *AXLE_DERIVED, *ACTUATOR_DERIVED):
        assert any(d.label in x and d.range.interval() in x for x in lines), d.name
    setup = parse_setup(tomllib.loads(TEMPLATE), source=PAPER.source)
    assert setup == PAPER
    path = tmp_path / "t.toml"
    path.write_text(TEMPLATE, encoding="utf-8")
    assert load_setup(path).actuator == PAPER.actuator


def test_physical_vehicles_from_a_small_robot_to_a_heavy_truck_are_accepted():
    robot = Vehicle(mass=15.0, yaw_inertia=0.6, lf=0.2, lr=0.2)
    truck = Vehicle(mass=40000.0, yaw_inertia=2.5e5, lf=2.5, lr=3.5)
    assert robot.wheelbase == 0.4 and truck.wheelbase == 6.0
    HewsonTire(
        aspect_ratio=0.8,
        belt_thickness=0.003,
        belt_compression_modulus=1e7,
        wheel_radius=0.1,
        belt_width=0.05,
        sidewall_deflection=0.15,
    )
    HewsonTire(
        aspect_ratio=0.8,
        belt_thickness=0.025,
        belt_compression_modulus=5e8,
        wheel_radius=0.286,
        belt_width=0.3,
        sidewall_deflection=0.1,
    )
    Actuator(
        resistance=2.5,
        inductance=0.4e-3,
        torque_constant=0.02,
        back_emf_constant=0.02,
        rotor_inertia=2e-6,
        viscous_friction=1e-6,
        gear_ratios=(50.0, 10.0),
        voltage_limit=24.0,
        steering_limit=math.radians(60),
    )
    with pytest.raises(ParameterError):
        Vehicle(mass=40000.0, yaw_inertia=2.5e5 * 1e4, lf=2.5, lr=3.5)  # g cm^2 for kg m^2


def test_the_inner_gain_range_holds_the_gains_the_inner_loop_rules_search():
    # a valid motor whose inner loop is stable up to 7e7 V/rad: the damping and bandwidth
    # rules search gains up to there, and CascadedP must take what they return
    from headingctl.control.inner import inner_gain_for, inner_gain_stability_limit

    a = Actuator(
        resistance=17.04,
        inductance=2.383e-05,
        torque_constant=0.0015989,
        back_emf_constant=0.0026765,
        rotor_inertia=5.8999e-06,
        viscous_friction=0.0091839,
        gear_ratios=(30.96,),
        voltage_limit=102.7,
        steering_limit=math.radians(35),
    )
    assert inner_gain_stability_limit(a) > 5e7
    for k in (inner_gain_for(a, damping=0.05), inner_gain_for(a, bandwidth=5e4)):
        assert k > 1e6
        CascadedP(kp=0.8, inner_gain=k)

"""Identification, tire stiffness and actuator figures against the paper's tables.

Reference values are the paper's (Behera et al. 2019), quoted with their
table or equation; tolerances follow the number of digits printed.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from headingctl import identify
from headingctl.models import motor_tf_reduced
from headingctl.models.tires import MagicFormula
from headingctl.paper import CORNER_MASSES, paper_corner_mass_setup, paper_hewson_tire
from headingctl.params import HewsonTire, Vehicle
from headingctl.units import DEG, GRAVITY


def test_table2_reproduced_from_corner_masses():
    # Table 2: m = 924 kg, l = 1.93 m, lf = 1.31 m, lr = 0.62 m, Iz = 748 kg m^2 (3 digits printed)
    i = identify(paper_corner_mass_setup())
    assert i.identified_from_corner_masses
    assert i.mass == 924.0
    assert (i.front_axle_mass, i.rear_axle_mass) == (295.0, 629.0)  # eq. (22)
    assert round(i.lf, 2) == 1.31
    assert round(i.lr, 2) == 0.62
    assert round(i.yaw_inertia) == 748
    assert i.lf + i.lr == pytest.approx(1.93, rel=1e-15)


def test_corner_mass_identification_is_a_moment_balance():
    # The CG found by eq. (23) balances the axle masses: m_f lf = m_r lr.
    v = Vehicle.from_corner_masses(CORNER_MASSES, wheelbase=1.93)
    assert CORNER_MASSES.front_axle * v.lf == pytest.approx(
        CORNER_MASSES.rear_axle * v.lr, rel=1e-14
    )
    assert v.front_axle_mass == pytest.approx(CORNER_MASSES.front_axle, rel=1e-14)


def test_measured_yaw_inertia_overrides_two_mass_estimate():
    v = Vehicle.from_corner_masses(CORNER_MASSES, wheelbase=1.93, yaw_inertia=900.0)
    assert v.yaw_inertia == 900.0


def test_hewson_stiffness_of_table3_is_per_axle_in_the_paper(paper):
    # Section VI / Table 4: "132600 N/rad". Eq. (28) gives that for two tires, not one.
    per_tire = paper.tires.hewson.cornering_stiffness_per_tire
    assert float(f"{2 * per_tire:.4g}") == 132600.0
    assert float(f"{per_tire:.4g}") == 66290.0
    assert paper.axle_stiffness == (2 * per_tire, 2 * per_tire)


def test_hewson_contact_patch_is_a_chord_of_the_loaded_tire():
    # Eq. (29): L is the chord of a circle of radius R = r_w + w a cut at depth s w a,
    # so (L/2)^2 + (R - depth)^2 = R^2.
    t = paper_hewson_tire()
    R = t.wheel_radius + t.section_height
    depth = t.sidewall_deflection * t.section_height
    assert (t.contact_patch_length / 2) ** 2 + (R - depth) ** 2 == pytest.approx(R**2, rel=1e-14)


@given(k=st.floats(0.2, 3.0))  # belt thickness up to 4.5 cm, within its physical range
def test_hewson_stiffness_is_proportional_to_modulus_times_belt_thickness(k):
    # Eq. (28): C ∝ E b with the geometry (and so L) fixed; scaling both by k scales C by k².
    t = paper_hewson_tire()
    scaled = HewsonTire(
        aspect_ratio=t.aspect_ratio,
        belt_thickness=t.belt_thickness * k,
        belt_compression_modulus=t.belt_compression_modulus * k,
        wheel_radius=t.wheel_radius,
        belt_width=t.belt_width,
        sidewall_deflection=t.sidewall_deflection,
    )
    assert scaled.cornering_stiffness_per_tire == pytest.approx(
        k * k * t.cornering_stiffness_per_tire, rel=1e-12
    )


def test_table4_vertical_load_stiffness_and_neutral_steer(paper):
    # Table 4: C_fN = 50000, C_rN = 106100 N/rad, K_us = 0 (NS). From the corner-mass axle
    # loads (295 and 629 kg): the rear value agrees to its 4 printed digits plus the 0.03 %
    # between g = 9.81 (the paper's, apparently) and 9.80665; the front one is printed to 2.
    i = identify(paper_corner_mass_setup())
    assert i.vertical_load_stiffness_rear_axle == pytest.approx(106100.0, rel=5e-4 + 3.5e-4)
    assert i.vertical_load_stiffness_front_axle == pytest.approx(50000.0, rel=1e-2)
    for setup in (paper, paper_corner_mass_setup()):
        assert identify(setup).understeer_gradient_vertical_load == 0.0  # neutral steer


def test_table4_hewson_oversteers_with_critical_speed(paper):
    # Table 4: Hewson K_us < 0 (OS). Cf = Cr and lf > lr.
    i = identify(paper)
    assert i.understeer_gradient < 0 and i.steer_character == "oversteer"
    cf = i.cornering_stiffness_front_axle
    # V_crit^2 = Cf Cr l^2 / (m (Cf lf - Cr lr)) with Cf = Cr
    expected = math.sqrt(cf * 1.93**2 / (924.0 * (1.31 - 0.62)))
    assert i.critical_speed == pytest.approx(expected, rel=1e-12)
    assert i.characteristic_speed is None


def test_gear_ratio_section_iii_a(paper):
    # Section III.A: 156 * 1.47 * 15.5 = 3554.46
    assert identify(paper).gear_ratio == pytest.approx(3554.46, rel=1e-12)


def test_eq20_reproduced_from_table1(paper):
    # Eq. (20): 302 / (s (0.044 s + 9.164)) = K_t / (s (R J s + R b + K_t K_b)) * 1e4.
    tf = motor_tf_reduced(paper.actuator)
    lead = paper.actuator.resistance * paper.actuator.rotor_inertia
    num, den = tf.num * lead * 1e4, tf.den * lead * 1e4
    assert num[0] == pytest.approx(302.0, rel=1e-12)
    assert round(den[0], 3) == 0.044
    assert round(den[1], 3) == 9.164
    assert den[2] == 0.0


def test_table1_speed_constant_and_gradient_are_consistent(paper):
    # Table 1: speed constant 317 rpm/V ≈ 1/K_b; speed/torque gradient 3.33 rpm/mNm = R/(K_t K_b).
    a = paper.actuator
    assert 60 / (2 * math.pi * a.back_emf_constant) == pytest.approx(317.0, rel=2e-3)
    gradient = a.resistance / (a.torque_constant * a.back_emf_constant)  # rad/s per N m
    assert gradient * 60 / (2 * math.pi) / 1000 == pytest.approx(3.33, rel=2e-3)


def test_actuator_time_constants_and_steering_rate(paper):
    a = paper.actuator
    assert a.electrical_time_constant == pytest.approx(0.0823e-3 / 0.317, rel=1e-12)
    assert a.mechanical_time_constant == pytest.approx(0.317 * 138e-7 / 9.164e-4, rel=1e-3)
    # no-load motor speed at 20 V over the gear ratio
    expected = 20.0 * 0.0302 / (0.317 * 2.33e-5 + 0.0302 * 0.0301) / 3554.46
    assert a.max_steering_rate == pytest.approx(expected, rel=1e-12)
    assert a.max_steering_rate / DEG == pytest.approx(10.62, abs=0.01)


def test_identify_json_keys_are_the_documented_ones(paper):
    keys = set(identify(paper).as_dict())
    required = {
        "mass",
        "front_axle_mass",
        "rear_axle_mass",
        "lf",
        "lr",
        "wheelbase",
        "yaw_inertia",
        "cornering_stiffness_front_axle",
        "cornering_stiffness_rear_axle",
        "hewson_stiffness_per_tire",
        "vertical_load_stiffness_front_axle",
        "vertical_load_stiffness_rear_axle",
        "understeer_gradient",
        "critical_speed",
        "characteristic_speed",
        "gear_ratio",
        "max_steering_rate",
    }
    assert required <= keys


def _with(setup, *, friction=None, model=None, **vehicle):
    tires = setup.tires if friction is None else dataclasses.replace(setup.tires, friction=friction)
    if model is not None:
        tires = dataclasses.replace(tires, model=model)
    return dataclasses.replace(
        setup, tires=tires, vehicle=dataclasses.replace(setup.vehicle, **vehicle)
    )


@pytest.mark.parametrize("mu", [0.05, 0.3, 0.8, 0.9, 1.7, 2.0])
def test_the_grip_limit_is_mu_g_exactly(paper, mu):
    i = identify(_with(paper, friction=mu))
    assert i.friction == mu
    assert i.max_lateral_acceleration == mu * GRAVITY  # the one product, no rounding


def test_the_peak_lateral_force_per_axle_is_mu_times_the_static_axle_load(paper):
    # F_zf = m g lr / l, F_zr = m g lf / l; with the corner masses, the axle sums of Table 2
    i = identify(_with(paper, friction=0.8))
    assert i.peak_lateral_force_front_axle == pytest.approx(
        0.8 * 924.0 * GRAVITY * 0.62 / 1.93, rel=1e-15
    )
    assert i.peak_lateral_force_rear_axle == pytest.approx(
        0.8 * 924.0 * GRAVITY * 1.31 / 1.93, rel=1e-15
    )
    c = identify(paper_corner_mass_setup())
    assert c.peak_lateral_force_front_axle == pytest.approx(0.9 * 295.0 * GRAVITY, rel=1e-14)
    assert c.peak_lateral_force_rear_axle == pytest.approx(0.9 * 629.0 * GRAVITY, rel=1e-14)
    # together, the vehicle's weight times mu: the grip limit of the whole vehicle
    total = c.peak_lateral_force_front_axle + c.peak_lateral_force_rear_axle
    assert total == pytest.approx(924.0 * c.max_lateral_acceleration, rel=1e-14)


def test_identify_reports_the_tire_model_cg_height_and_width(paper):
    i = identify(paper)
    assert (i.tire_model, i.cg_height, i.width) == ("fiala", None, None)
    j = identify(_with(paper, model=MagicFormula(), cg_height=0.55, width=1.3))
    assert (j.tire_model, j.cg_height, j.width) == ("magic-formula", 0.55, 1.3)
    assert "magic-formula tires, μ 0.9: grip limit 8.826 m/s^2" in repr(j)


def test_every_identify_json_key_is_documented_in_the_readme(paper):
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    section = readme[readme.index("`identify --json`:") : readme.index("`model --json`:")]
    documented = set(re.findall(r"[a-z_]+", " ".join(re.findall(r"`([^`]+)`", section))))
    assert set(identify(paper).as_dict()) <= documented, set(identify(paper).as_dict()) - documented


def test_identify_prints_the_grip_figures(tmp_path):
    from typer.testing import CliRunner

    from headingctl.cli import app

    text = (Path(__file__).resolve().parents[1] / "examples" / "paper-vehicle.toml").read_text()
    text = text.replace("friction = 0.9 ", "friction = 0.8 ").replace("# cg_height", "cg_height")
    path = tmp_path / "v.toml"
    path.write_text(text, encoding="utf-8")
    out = CliRunner().invoke(app, ["identify", "--vehicle", str(path)]).stdout
    assert "  CG height              0.5500  m" in out
    grip = out[out.index("Grip\n") : out.index("Handling")]
    for line in (
        "tire model                              fiala",
        "friction coefficient mu                   0.8",
        f"grip-limited lateral acceleration mu g  {0.8 * GRAVITY:.3f}  m/s^2  (0.8 g)",
        f"peak lateral force mu Fz, front axle     {0.8 * 924 * GRAVITY * 0.62 / 1.93:.0f}"
        "  N  (static axle load)",
    ):
        assert line in grip, (line, grip)


def test_import_headingctl_loads_no_heavy_or_optional_package():
    import subprocess
    import sys

    # a set-up, built in or read from a file, builds its tire model: without scipy either
    example = Path(__file__).resolve().parents[1] / "examples" / "paper-vehicle.toml"
    code = (
        "import sys, headingctl; headingctl.paper_setup(); "
        f"headingctl.load_setup({str(example)!r}); "
        "heavy = [m for m in ('numba', 'matplotlib', 'control', 'scipy', "
        "'pyarrow', 'dask', 'tqdm') if m in sys.modules]; print(heavy)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.strip()
    assert out == "[]"

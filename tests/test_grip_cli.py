"""`simulate` with the nonlinear plant, --friction, speed profiles, the grip warning of the
linear plants (analysis.grip), and design refusing the nonlinear plant for now."""

from __future__ import annotations

import csv
import json
import warnings

import numpy as np
import pytest
from typer.testing import CliRunner

from headingctl.analysis.grip import grip_use, warn_grip
from headingctl.cli import app
from headingctl.control import CascadedP, inner_gain_critical
from headingctl.errors import GripWarning
from headingctl.paper import paper_setup
from headingctl.sim import Scenario, simulate
from headingctl.units import GRAVITY

runner = CliRunner()
PAPER = paper_setup()
KA = inner_gain_critical(PAPER.actuator)
TODAY_20 = ("--speed", "20", "--kp", "0.705", "--yaw-rate-gain", "0.170")  # issue 18's design


def run(*args: str):
    return runner.invoke(app, list(args))


def _error_line(res) -> str:
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    return lines[0]


# -- the grip use of a run ------------------------------------------------------------------


def test_the_linear_models_forces_are_the_body_balance():
    # F_yf + F_yr = m a_y and l_f F_yf − l_r F_yr = I_z ṙ (paper eqs. (7)): the forces the
    # estimate uses are the ones that move the linear dynamic bicycle
    r = simulate(
        Scenario(
            setup=PAPER,
            speed=20.0,
            duration=1.0,
            controller=CascadedP(kp=0.705, inner_gain=KA, yaw_rate_gain=0.17),
        )
    )
    b = PAPER.bicycle
    V = 20.0
    fyf = b.cornering_stiffness_front_axle * (
        r.steering_angle - (r.lateral_velocity + b.lf * r.yaw_rate) / V
    )
    fyr = b.cornering_stiffness_rear_axle * (-(r.lateral_velocity - b.lr * r.yaw_rate) / V)
    np.testing.assert_allclose(fyf + fyr, b.mass * r.lateral_acceleration, rtol=1e-9, atol=1e-6)
    g = grip_use(r)
    l = b.lf + b.lr
    fzf = b.mass * GRAVITY * b.lr / l
    assert g.estimated and g.grip_limit_front_axle == pytest.approx(0.9 * fzf)
    assert g.peak_friction_use_front_axle == pytest.approx(
        np.max(np.abs(fyf)) / (0.9 * fzf), rel=1e-12
    )
    # today's 20 m/s design needs 1.42 g, more than either axle gives (issue 18)
    assert g.peak_lateral_acceleration == pytest.approx(13.9, abs=0.05)
    assert g.exceeded == ("front", "rear")


def test_the_nonlinear_plants_grip_use_is_its_own_and_within_one():
    r = simulate(
        Scenario(
            setup=PAPER,
            speed=20.0,
            duration=1.0,
            plant="nonlinear",
            controller=CascadedP(kp=0.705, inner_gain=KA, yaw_rate_gain=0.17),
        )
    )
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no GripWarning: its tires saturate
        g = warn_grip(r)
    assert not g.estimated and g.exceeded == ()
    assert g.peak_friction_use_front_axle == pytest.approx(1.0, abs=1e-9)
    assert g.peak_lateral_acceleration <= 0.9 * GRAVITY * (1 + 1e-9)


def test_a_kinematic_run_uses_both_axles_alike():
    r = simulate(
        Scenario(
            setup=PAPER,
            speed=20.0,
            duration=1.0,
            plant="kinematic",
            controller=CascadedP(kp=0.705, inner_gain=KA),
        )
    )
    g = grip_use(r)
    want = g.peak_lateral_acceleration / (0.9 * GRAVITY)
    assert g.peak_friction_use_front_axle == pytest.approx(want, rel=1e-12)
    assert g.peak_friction_use_rear_axle == pytest.approx(want, rel=1e-12)


def test_a_gentle_linear_run_does_not_warn():
    r = simulate(Scenario(setup=PAPER, speed=4.0, controller=CascadedP(kp=0.8, inner_gain=KA)))
    with warnings.catch_warnings():
        warnings.simplefilter("error", GripWarning)
        assert warn_grip(r).exceeded == ()


# -- simulate -------------------------------------------------------------------------------


def test_simulate_warns_once_where_a_linear_run_exceeds_the_grip():
    res = run("simulate", *TODAY_20)
    assert res.exit_code == 0, res.output
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, res.stderr
    line = lines[0]
    assert line.startswith("warning: the linear dynamic plant needs 13.9 m/s² of lateral")
    assert "front axle's peak lateral force 4.55 kN exceeds μ F_z = 2.62 kN" in line
    assert "(μ 0.90)" in line and "--plant nonlinear" in line
    # with more grip than it needs (μ 2, linear tires' slope unchanged), no warning
    res = run("simulate", "--speed", "4", "--kp", "0.8", "--friction", "2")
    assert res.exit_code == 0 and res.stderr.strip() == ""


def test_simulate_on_the_nonlinear_plant_with_json_and_csv(tmp_path):
    out = tmp_path / "run.csv"
    res = run(
        "simulate",
        "--speed",
        "20",
        "--kp",
        "0.4",
        "--yaw-rate-gain",
        "0.2",
        "--plant",
        "nonlinear",
        "--friction",
        "0.8",
        "--json",
        "--csv",
        str(out),
    )
    assert res.exit_code == 0, res.output
    assert "warning" not in res.stderr
    doc = json.loads(res.stdout)
    assert doc["inputs"]["friction"] == 0.8 and doc["inputs"]["tire_model"] == "fiala"
    assert 0.9 < doc["peak_friction_use_front_axle"] <= 1.0
    assert 0.9 < doc["peak_friction_use_rear_axle"] <= 1.0
    assert not doc["friction_use_estimated"] and doc["stable"] and doc["settled"]
    assert 0.8 * 0.8 * GRAVITY < doc["peak_lateral_acceleration"] <= 0.8 * GRAVITY
    with out.open() as fh:
        rows = list(csv.reader(fh))
    head = rows[0]
    for col in (
        "x_position_m",
        "y_position_m",
        "friction_use_front_axle",
        "lateral_force_rear_axle_N",
        "normal_load_front_axle_N",
        "longitudinal_speed_m_per_s",
        "slip_angle_front_axle_rad",
    ):
        assert col in head
    assert float(rows[1][head.index("x_position_m")]) == 0.0


def test_the_linear_json_has_the_estimated_friction_use(tmp_path):
    res = run("simulate", *TODAY_20, "--json")
    doc = json.loads(res.stdout)
    assert doc["friction_use_estimated"] and doc["peak_friction_use_front_axle"] > 1.7
    out = tmp_path / "lin.csv"
    assert (
        run(
            "simulate", "--speed", "4", "--kp", "0.8", "--csv", str(out), "--duration", "1"
        ).exit_code
        == 0
    )
    head = out.read_text().splitlines()[0].split(",")
    assert "x_position_m" in head and "friction_use_front_axle" not in head


def test_speed_profiles_from_the_command_line(tmp_path):
    table = tmp_path / "speed.csv"
    table.write_text("time_s,speed_m_per_s\n0,10\n1,14\n")
    res = run(
        "simulate",
        "--speed",
        "10",
        "--kp",
        "0.8",
        "--plant",
        "nonlinear",
        "--speed-csv",
        str(table),
        "--duration",
        "1.5",
        "--json",
    )
    assert res.exit_code == 0, res.output
    assert "speed table" in json.loads(res.stdout)["inputs"]["speed_profile"]
    res = run(
        "simulate",
        "--speed",
        "10",
        "--kp",
        "0.8",
        "--plant",
        "nonlinear",
        "--acceleration",
        "-2",
        "--duration",
        "1",
        "--json",
    )
    assert res.exit_code == 0, res.output


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("--acceleration", "1"), ("--acceleration = 1.0", "dynamic plant", "nonlinear")),
        (
            ("--plant", "nonlinear", "--acceleration", "1", "--speed-csv", "x.csv"),
            ("--acceleration and --speed-csv cannot be used together",),
        ),
        (("--friction", "3"), ("--friction = 3.0", "[0.05, 2]")),
        (("--plant", "nonlinear", "--acceleration", "30"), ("--acceleration = 30.0", "[-20, 20]")),
        (
            ("--plant", "nonlinear", "--acceleration", "10", "--duration", "10"),
            ("--acceleration = 10.0", "top speed"),
        ),
    ],
)
def test_simulate_refuses_bad_speed_and_grip_options_in_one_line(args, words):
    line = _error_line(run("simulate", "--speed", "20", "--kp", "0.7", *args))
    for w in words:
        assert w in line


def test_a_speed_table_is_checked_against_the_run(tmp_path):
    table = tmp_path / "speed.csv"
    table.write_text("time_s,speed_m_per_s\n0,12\n1,14\n")
    line = _error_line(
        run(
            "simulate",
            "--speed",
            "10",
            "--kp",
            "0.8",
            "--plant",
            "nonlinear",
            "--speed-csv",
            str(table),
        )
    )
    assert "--speed-csv (its speed at 0 s) = 12.0" in line and "10 m/s" in line
    table.write_text("time_s,speed\n0,10\n")
    line = _error_line(
        run(
            "simulate",
            "--speed",
            "10",
            "--kp",
            "0.8",
            "--plant",
            "nonlinear",
            "--speed-csv",
            str(table),
        )
    )
    assert "header" in line and "time_s,speed_m_per_s" in line


# -- design: not yet (sweep and the batch engine run it: tests/test_nonlinear_batch.py) ------


def test_design_refuses_the_nonlinear_plant_in_one_line():
    line = _error_line(run("design", "--speeds", "4", "--plant", "nonlinear"))
    assert line.startswith("error: --plant = 'nonlinear'") and "not yet supported" in line

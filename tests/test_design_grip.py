"""Design within the road's grip: --friction, the grip-aware bound in design, the binding
limit, --friction-range, and --friction none as the linear design."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from typer.testing import CliRunner

from headingctl.analysis.metrics import step_metrics
from headingctl.cli import app
from headingctl.control import CascadedP, inner_gain_critical
from headingctl.design import Cases, DesignSpec, design_at
from headingctl.design.grip_bound import LIMITS, GripBound, grip_bound
from headingctl.design.spec import GRIP_SATURATED_SHARE
from headingctl.errors import ParameterError
from headingctl.paper import paper_setup
from headingctl.sim import Scenario, simulate
from headingctl.units import DEG, GRAVITY

pytest.importorskip("casadi", reason="the grip-aware bound needs CasADi (the optimal extra)")

runner = CliRunner()
PAPER = paper_setup()
MU = 0.8
PAPER_MU = replace(PAPER, tires=replace(PAPER.tires, friction=MU))
KA = inner_gain_critical(PAPER.actuator)


def run(*args: str):
    return runner.invoke(app, list(args))


def _error_line(res) -> str:
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    return lines[0]


# -- the bound is never beaten on the nonlinear plant -----------------------------------------

#: Gains at each speed: the linear designs (which the grip spoils), the grip designs of
#: `design --friction 0.8` and gentler and sharper ones around them.
GAINS = {
    4.0: [(0.9984, 0.00195), (1.32, 0.1575), (2.0, 0.3), (0.5, 0.0)],
    10.0: [(1.211, 0.2193), (0.6994, 0.06988), (1.5, 0.1), (0.4, 0.1)],
    20.0: [(0.7049, 0.1698), (0.5552, 0.2763), (0.6, 0.306), (0.3, 0.126)],
}


@pytest.mark.parametrize("speed", sorted(GAINS))
def test_no_controller_on_the_nonlinear_plant_settles_before_the_grip_bound(speed):
    b = grip_bound(PAPER_MU, speed, 20 * DEG, friction=MU)
    assert b.feasible
    settled = 0
    for kp, kr in GAINS[speed]:
        r = simulate(
            Scenario(
                setup=PAPER_MU,
                speed=speed,
                controller=CascadedP(kp=kp, inner_gain=KA, yaw_rate_gain=kr),
                plant="nonlinear",
            )
        )
        m = step_metrics(r, band=0.02)
        if m.settled:
            settled += 1
            # the settling metric interpolates the band crossing between output samples:
            # one sample (1 ms) is its resolution
            assert m.settling_time >= b.time - 1e-3, (kp, kr, m.settling_time, b.time)
    assert settled >= 2  # the property is tested on runs that settle


# -- a design within the grip -----------------------------------------------------------------


def test_a_design_at_mu_0_8_stays_within_the_grip_and_the_linear_one_does_not():
    spec = DesignSpec(friction=MU)
    d = design_at(PAPER, 20.0, structure="p", spec=spec)
    assert d.meets_spec, d.note
    assert d.verified_plant == "nonlinear" and d.result.scenario.plant == "nonlinear"
    assert d.result.scenario.setup.tires.friction == MU
    assert d.peak_lateral_acceleration <= MU * GRAVITY * (1 + 1e-9)
    assert d.grip_saturated_fraction <= GRIP_SATURATED_SHARE
    assert not d.friction_use_estimated
    assert max(d.peak_friction_use_front_axle, d.peak_friction_use_rear_axle) <= 1 + 1e-9
    # the bound is the grip-aware one, and says which limit binds
    assert isinstance(d.bound, GripBound)
    assert d.time_optimal_bound == grip_bound(PAPER_MU, 20.0, 20 * DEG, friction=MU).time
    assert d.binding_limit == d.bound.binding and d.binding_limit in LIMITS
    assert d.settling_time >= d.time_optimal_bound - 1e-3
    # the linear design of the same structure spins on that road
    lin = design_at(PAPER, 20.0, structure="p")
    r = simulate(
        Scenario(
            setup=PAPER_MU,
            speed=20.0,
            controller=CascadedP(kp=lin.kp, inner_gain=KA, yaw_rate_gain=lin.yaw_rate_gain),
            plant="nonlinear",
        )
    )
    m = step_metrics(r, band=0.02)
    spun = not m.stable or not m.settled or m.overshoot_percent > spec.overshoot_percent
    assert spun or np.mean(r.friction_use_front_axle >= 0.99) > GRIP_SATURATED_SHARE


def test_friction_none_is_the_linear_design_exactly():
    # the gains of `design --speeds 20` before the friction option (issue 18: Kp 0.705,
    # Kr 0.170), and the library's linear design, to the last digit
    res = run("design", "--speeds", "20", "--friction", "none", "--samples", "0", "--json")
    assert res.exit_code == 0, res.output
    (d,) = json.loads(res.stdout)["designs"]
    lin = design_at(PAPER, 20.0, spec=DesignSpec())
    assert (d["kp"], d["yaw_rate_gain"]) == (lin.kp, lin.yaw_rate_gain)
    assert (round(d["kp"], 3), round(d["yaw_rate_gain"], 3)) == (0.705, 0.170)
    assert d["friction"] is None and d["verified_plant"] == "dynamic"
    assert d["time_optimal_bound"] == pytest.approx(0.705, abs=5e-4)  # the LP bound
    assert d["binding_limit"] == "steering rate"
    assert d["friction_use_estimated"] is True and d["peak_friction_use_front_axle"] > 1
    # ... with the linear plant's grip warning, one line
    warn = [ln for ln in res.stderr.splitlines() if "grip" in ln or "μ F_z" in ln]
    assert len(warn) == 1
    assert warn[0].startswith("warning: the 20 m/s design: the linear dynamic plant needs")
    assert warn[0].endswith("design with --friction MU to stay within the grip")


# -- the friction range of the robustness box ------------------------------------------------


def test_a_friction_range_adds_mu_to_the_corners_and_samples_only():
    plain = Cases(samples=5, design_samples=3)
    with_mu = Cases(samples=5, design_samples=3, friction_range=(0.6, 1.0))
    p0 = plain.params(PAPER_MU, 10.0)
    p1 = with_mu.params(PAPER_MU, 10.0)
    assert len(p0) == 1 + 16 + 5 and len(p1) == 1 + 32 + 5
    assert np.all(p0.friction == MU)
    assert p1.friction[0] == MU  # the nominal case keeps the design's μ
    np.testing.assert_array_equal(p1.friction[1:33], np.tile([0.6, 1.0], 16))
    assert np.all((p1.friction[33:] >= 0.6) & (p1.friction[33:] <= 1.0))
    # each corner once at either end; the other fields' draws are those without the range
    np.testing.assert_array_equal(p1.mass[1:33:2], p0.mass[1:17])
    np.testing.assert_array_equal(p1.mass[2:33:2], p0.mass[1:17])
    np.testing.assert_array_equal(p1.mass[33:], p0.mass[17:])


@pytest.mark.parametrize(
    "bad", [(0.9, 0.6), (0.01, 0.9), (0.6, 3.0), (0.6,), "0.6:1.0", (float("nan"), 1.0)]
)
def test_a_bad_friction_range_names_the_field(bad):
    with pytest.raises(ParameterError, match=r"Cases\.friction_range"):
        Cases(friction_range=bad)


def test_design_spec_checks_friction():
    with pytest.raises(ParameterError, match=r"DesignSpec\.friction"):
        DesignSpec(friction=0.0)


# -- the command line --------------------------------------------------------------------------


@pytest.mark.parametrize("command", [["design", "--speeds", "4"], ["schedule", "--points", "2"]])
@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--friction", "3"], "--friction = 3.0: must be"),
        (["--friction", "0"], "--friction = 0.0: must be"),
        (["--friction", "nan"], "--friction = nan: must be"),
        (["--friction", "dry"], "--friction = 'dry': must be a friction coefficient"),
        (["--friction-range", "0.6:1.0"], "--friction-range applies only with --robust"),
        (["--robust", "--friction-range", "1.0:0.6"], "LO <= HI"),
        (["--robust", "--friction-range", "0.6"], "--friction-range = '0.6': must be LO:HI"),
        (["--robust", "--friction-range", "0.01:0.6"], "[0.05, 2]"),
        (["--robust", "--friction-range", "a:b"], "must be LO:HI"),
        (
            ["--robust", "--friction", "none", "--friction-range", "0.6:1.0"],
            "and --friction none cannot be used together",
        ),
    ],
)
def test_bad_friction_options_are_one_line_and_exit_2(command, args, words, tmp_path):
    extra = ["--out", str(tmp_path / "s.toml")] if command[0] == "schedule" else []
    line = _error_line(run(*command, *extra, *args))
    assert words in line, line
    assert not (tmp_path / "s.toml").exists()

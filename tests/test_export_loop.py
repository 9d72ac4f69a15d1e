"""The compiled controller in the simulated loop equals ``simulate --sample-rate``.

Each sample the loop is measured at the sample instant, the compiled C code (loaded with
ctypes) computes the voltage, and the engine holds it for one sample
(:func:`headingctl.export.inloop.run_in_loop`); the oracle is the single-scenario engine's
digital controller with the same gains (``simulate(Scenario(..., sample_rate=f))``, and once
the ``simulate`` command itself). Skips, saying so, only where no C compiler is found.
"""

from __future__ import annotations

import csv
import warnings
from pathlib import Path

import numpy as np
import pytest

import headingctl as hc
from headingctl.cli import main
from headingctl.control import CascadedP
from headingctl.control.streaming import StreamingController
from headingctl.design import load_schedule
from headingctl.export import export_controller
from headingctl.export.compiled import find_compiler, load
from headingctl.export.inloop import run_in_loop
from headingctl.sim import Reference, Scenario, simulate

ROOT = Path(__file__).resolve().parents[1]
SCHEDULE = ROOT / "examples" / "paper-vehicle-schedule.toml"
PAPER = hc.paper_setup()
RATE = 100.0
#: Agreement asked of the closed loop [rad]: the engine and the controller round their sums
#: in other orders (1e-16 relative), which the loop carries over 500 samples.
ATOL = 1e-9

pytestmark = pytest.mark.skipif(
    find_compiler("cc") is None,
    reason="no C compiler (cc) found: the generated C cannot be compiled and loaded here",
)


def _quiet(make):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the 100 Hz sampling warning
        return make()


@pytest.fixture(scope="module")
def compiled(tmp_path_factory):
    made = {}

    def get(kind: str):
        if kind not in made:
            d = tmp_path_factory.mktemp(kind)
            ctrl = _quiet(
                lambda: (
                    StreamingController.from_schedule(SCHEDULE, PAPER, sample_rate=RATE)
                    if kind == "schedule"
                    else StreamingController.from_gains(
                        PAPER, kp=1.4, yaw_rate_gain=0.25, sample_rate=RATE
                    )
                )
            )
            export_controller(ctrl, d, precision="double", prefix=f"loop_{kind}")
            lib = load(d / f"loop_{kind}.c", prefix=f"loop_{kind}", precision="double", workdir=d)
            made[kind] = (ctrl, lib)
        return made[kind]

    return get


def _scenario(ctrl, speed: float, **kw) -> Scenario:
    g = _quiet(lambda: ctrl.gains_at(speed))
    return Scenario(setup=PAPER, speed=speed, sample_rate=RATE, controller=CascadedP(**g), **kw)


def _check(lib, sc: Scenario) -> None:
    lib.init()
    run = run_in_loop(lib.update, sc)
    ref = simulate(sc)
    np.testing.assert_array_equal(run.time, ref.time)
    assert np.max(np.abs(run.heading - ref.heading)) <= ATOL
    assert np.max(np.abs(run.motor_angle - ref.motor_angle)) <= ATOL * PAPER.actuator.gear_ratio
    assert np.all(run.statuses == 0) and lib.updates == len(run.commands)
    assert ref.voltage_limited.any()  # the voltage limit acts (at 100 Hz it may chatter)


@pytest.mark.parametrize("speed", [4.0, 10.0, 20.0])
def test_the_compiled_fixed_gain_controller_in_the_loop_equals_simulate(compiled, speed):
    _ctrl, lib = compiled("fixed")
    _check(lib, _scenario(_ctrl, speed, reference=Reference.step(np.radians(60.0))))


def _speeds_across_the_schedule() -> list[float]:
    v = load_schedule(SCHEDULE).speeds
    mids = 0.5 * (v[1:] + v[:-1])
    return [float(v[0]), float(mids[1]), 3.3, float(v[10]), 7.77, 15.5, 20.5, 22.25, float(v[-1])]


@pytest.mark.parametrize("speed", _speeds_across_the_schedule())
def test_the_compiled_schedule_in_the_loop_equals_simulate_across_its_range(compiled, speed):
    ctrl, lib = compiled("schedule")
    _check(lib, _scenario(ctrl, speed, reference=Reference.step(np.radians(60.0))))


@pytest.mark.parametrize("kind", ["fixed", "schedule"])
def test_the_steering_limit_acts_before_the_inner_loop_as_simulated(compiled, kind):
    # slow and a large turn: the wheel reaches the steering limit and the inner loop holds it
    # there with the voltage inside its own limit, the one regime where the order of the
    # limits shows in the trajectory
    ctrl, lib = compiled(kind)
    sc = _scenario(ctrl, 2.0, reference=Reference.step(np.radians(170.0)), duration=8.0)
    ref = simulate(sc)
    assert np.mean(ref.steering_limited & ~ref.voltage_limited) > 0.1
    _check(lib, sc)


def test_the_compiled_schedule_in_the_loop_equals_the_simulate_command(compiled, tmp_path, capsys):
    ctrl, lib = compiled("schedule")
    out = tmp_path / "run.csv"
    assert (
        main(
            [
                "simulate",
                "--speed",
                "12.5",
                "--schedule",
                str(SCHEDULE),
                "--sample-rate",
                "100",
                "--target-deg",
                "60",
                "--csv",
                str(out),
            ]
        )
        == 0
    )
    capsys.readouterr()
    with out.open() as fh:
        rows = list(csv.DictReader(fh))
    heading = np.array([float(r["heading_rad"]) for r in rows])
    lib.init()
    run = run_in_loop(lib.update, _scenario(ctrl, 12.5, reference=Reference.step(np.radians(60.0))))
    assert heading.shape == run.heading.shape
    assert np.max(np.abs(run.heading - heading)) <= ATOL

"""The README's "add a plant" steps, followed literally, give a plant every engine runs.

The test executes the code blocks of the README's developer guide (the plant's class and its
registration) and nothing else: no module of the package is edited. The plant then runs
through ``simulate`` (held to the closed-loop transfer function it implies), ``simulate_batch``
(held to a loop of single runs) and the ``sweep`` command.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from scipy import signal
from typer.testing import CliRunner

from headingctl.analysis import step_metrics
from headingctl.cli import app
from headingctl.control import CascadedP, inner_gain_critical
from headingctl.models.plants import PLANTS
from headingctl.paper import paper_setup
from headingctl.params import LoopParams
from headingctl.sim import Reference, Scenario, simulate
from headingctl.sim.batch import simulate_batch

ROOT = Path(__file__).resolve().parents[1]
PAPER = paper_setup()
KA = inner_gain_critical(PAPER.actuator)


def _guide_code() -> str:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme.split("## Developer guide: adding a plant", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert len(blocks) == 2, "the guide gives the plant's class, then its registration"
    return "\n".join(blocks)


@pytest.fixture
def first_order():
    """The README's plant, registered as its steps say, and unregistered afterwards."""
    namespace: dict = {}
    exec(compile(_guide_code(), "README.md", "exec"), namespace)
    try:
        yield PLANTS["first-order"]
    finally:
        PLANTS.remove("first-order")


def test_the_guides_plant_is_registered(first_order):
    assert "first-order" in PLANTS.names() and first_order.states == ("yaw_rate", "heading")


def test_simulate_runs_it_and_follows_its_transfer_function(first_order):
    # with the ideal actuator and a gain small enough that the steering never saturates,
    # δ = K_p (θ_ref − θ) and τ ṙ = (V/l) δ − r give θ/θ_ref = g / (τ s² + s + g), g = K_p V/l
    speed, kp = 4.0, 0.5
    r = simulate(
        Scenario(
            setup=PAPER,
            speed=speed,
            plant="first-order",
            actuator="ideal",
            controller=CascadedP(kp=kp, inner_gain=KA),
            reference=Reference.step(np.radians(20.0)),
            duration=4.0,
        )
    )
    assert not r.steering_limited.any()
    g = kp * speed / PAPER.bicycle.wheelbase
    _, y = signal.step(([g], [first_order.lag, 1.0, g]), T=r.time)
    # the engine steps the linear loop exactly; scipy's step is exact to its expm (~1e-12)
    np.testing.assert_allclose(r.heading, np.radians(20.0) * y, rtol=0, atol=1e-9)


@pytest.mark.parametrize("actuator", ["motor", "ideal"])
def test_simulate_batch_runs_it_as_a_loop_of_single_runs(first_order, actuator):
    speeds = np.array([3.0, 8.0, 15.0])
    kps = np.array([0.4, 0.8, 1.5])
    b = simulate_batch(
        LoopParams.from_setup(PAPER, speeds),
        kp=kps,
        inner_gain=KA,
        plant="first-order",
        actuator=actuator,
        duration=3.0,
        # the general kernel: the fast backend's other state counts are held by the
        # kinematic and dynamic plants' tests, and compiling it for this plant too would
        # add some 40 s to a fresh run of the suite
        use_fast_path=False,
    )
    for i in range(len(speeds)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = simulate(
                Scenario(
                    setup=PAPER,
                    speed=float(speeds[i]),
                    plant="first-order",
                    actuator=actuator,
                    duration=3.0,
                    controller=CascadedP(kp=float(kps[i]), inner_gain=KA),
                )
            )
        m = step_metrics(r)
        assert bool(b.metrics["stable"][i]) == m.stable
        for key in ("settling_time", "overshoot_percent", "peak_steering_angle", "iae"):
            single = getattr(m, key)
            if single is None:
                assert np.isnan(b.metrics[key][i]), key
            else:
                assert b.metrics[key][i] == pytest.approx(single, rel=1e-6, abs=1e-9), key


def test_sweep_runs_it_from_a_config(first_order, tmp_path):
    cfg = tmp_path / "s.toml"
    cfg.write_text(
        # the ideal actuator: the general kernel runs it (see the test above)
        '[loop]\nplant = "first-order"\nactuator = "ideal"\nduration = 2.0\n'
        "[grid]\nspeed = [4.0, 10.0]\nkp = [0.3, 0.6]\n"
    )
    res = CliRunner().invoke(
        app, ["sweep", "--config", str(cfg), "--out", str(tmp_path / "s.parquet")]
    )
    assert res.exit_code == 0, res.output
    t = pq.read_table(tmp_path / "s.parquet").to_pydict()
    assert len(t["scenario_id"]) == 4 and all(t["stable"])

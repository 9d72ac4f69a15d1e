"""The nonlinear plant in the batch engine: its backend, the tires' metrics, and sweeps."""

from __future__ import annotations

import dataclasses
import json
import math
import warnings

import numpy as np
import pyarrow.parquet as pq
import pytest

from headingctl.analysis import step_metrics
from headingctl.control import CascadedP, inner_gain_critical
from headingctl.models.plants import PLANTS
from headingctl.models.tires import MagicFormula
from headingctl.paper import paper_setup
from headingctl.params import LoopParams
from headingctl.sim import Reference, Scenario, backends, simulate
from headingctl.sim.accumulators import GRIP_SATURATED
from headingctl.sim.backends import fast
from headingctl.sim.batch import METRIC_NAMES, simulate_batch
from headingctl.sweep import load_config, run_sweep
from headingctl.units import DEG

from .tolerances import OVERSHOOT_ATOL, RTOL

PAPER = paper_setup()
KA = inner_gain_critical(PAPER.actuator)
GRIP = ("peak_friction_use_front_axle", "peak_friction_use_rear_axle", "grip_saturated_fraction")


def _with(setup, mu, tire=None):
    tires = dataclasses.replace(setup.tires, friction=mu)
    if tire is not None:
        tires = dataclasses.replace(tires, model=tire)
    return dataclasses.replace(setup, tires=tires)


def _single(setup, speed, kp, kr, **kw):
    c = CascadedP(kp=kp, inner_gain=KA, yaw_rate_gain=kr)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return simulate(Scenario(setup=setup, speed=speed, controller=c, plant="nonlinear", **kw))


def _assert_metrics_equal(batch, i, single, what):
    m = step_metrics(single).as_dict()
    for k in METRIC_NAMES:
        if k == "switches":
            assert batch[k][i] == single.switches, (what, k)
            continue
        want, got = m[k], batch[k][i]
        if want is None:
            assert np.isnan(got), (what, k, got)
        elif isinstance(want, str | bool):
            assert got == want, (what, k, got, want)
        else:
            # the same integrator on the same arrays; the signals are formed in another
            # order (numpy on the record, the kernel per sample): rounding, see tolerances
            atol = OVERSHOOT_ATOL if k == "overshoot_percent" else 1e-12
            assert got == pytest.approx(want, rel=RTOL, abs=atol), (what, k, got, want)


@pytest.mark.parametrize(
    ("actuator", "rate"), [("motor", None), ("ideal", None), ("motor", 100.0), ("ideal", 50.0)]
)
def test_each_scenario_of_a_nonlinear_batch_is_its_single_run(actuator, rate):
    # random scenarios (speed, gains, μ 0.5-1.2 per scenario), each against simulate() of
    # it on the nonlinear plant: batch == a loop of singles, every metric
    rng = np.random.default_rng(18 + int(rate or 0) + (actuator == "ideal"))
    n = 3
    speeds = rng.uniform(3.0, 20.0, n)
    kp = np.exp(rng.uniform(np.log(0.2), np.log(1.5), n))
    kr = rng.uniform(0.0, 0.3, n)
    mu = rng.uniform(0.5, 1.2, n)
    setups = [_with(PAPER, float(m)) for m in mu]
    params = dataclasses.replace(LoopParams.from_setup(PAPER, speeds), friction=mu)
    ref = Reference.ramp(20.0 * DEG, 0.3) if actuator == "ideal" and rate is None else None
    kw = dict(actuator=actuator, sample_rate=rate, duration=2.5)
    got = simulate_batch(
        params, kp=kp, inner_gain=KA, yaw_rate_gain=kr, plant="nonlinear", reference=ref, **kw
    ).metrics
    # the tires' figures are filled (NaN for an unstable run, as every figure)
    assert np.all(got.peak_friction_use_front_axle[got.stable] > 0)
    for i in range(n):
        extra = {} if ref is None else {"reference": ref}
        single = _single(setups[i], float(speeds[i]), float(kp[i]), float(kr[i]), **kw, **extra)
        _assert_metrics_equal(got, i, single, (actuator, rate, i))


def test_traces_and_the_tire_model_of_the_plant_block():
    # a magic-formula plant given as a block; traces are the single run's samples
    tire = MagicFormula(shape=1.5)
    setup = _with(PAPER, 0.7, tire)
    plant = PLANTS["nonlinear"].for_setup(setup)
    params = LoopParams.from_setup(setup, [8.0, 16.0])
    res = simulate_batch(params, kp=0.9, inner_gain=KA, plant=plant, duration=2.0, trace_every=50)
    for i, v in enumerate((8.0, 16.0)):
        single = _single(setup, v, 0.9, 0.0, duration=2.0)
        np.testing.assert_allclose(res.traces[i, :, 0], single.heading[::50], rtol=RTOL, atol=1e-12)
        np.testing.assert_allclose(
            res.traces[i, :, 1], single.steering_angle[::50], rtol=RTOL, atol=1e-12
        )
        np.testing.assert_allclose(
            res.traces[i, :, 2], single.motor_voltage[::50], rtol=RTOL, atol=1e-9
        )
        _assert_metrics_equal(res.metrics, i, single, v)


def test_the_tires_figures_read_the_grip_limit():
    # 20 m/s with the 20 m/s design (1.42 g on linear tires) asks for more grip
    # than μ 0.6 gives: both axles reach
    # the limit (Fiala saturates at exactly μ F_z) and stay there a while; at 4 m/s neither
    # comes near it
    setup = _with(PAPER, 0.6)
    params = LoopParams.from_setup(setup, [4.0, 20.0])
    m = simulate_batch(
        params, kp=0.705, yaw_rate_gain=0.17, inner_gain=KA, plant="nonlinear", duration=3.0
    ).metrics
    assert m.peak_friction_use_front_axle[0] < 0.5 and m.grip_saturated_fraction[0] == 0.0
    assert m.peak_friction_use_front_axle[1] == pytest.approx(1.0, abs=1e-12)
    assert 0.1 < m.grip_saturated_fraction[1] < 1.0
    single = _single(setup, 20.0, 0.705, 0.17, duration=3.0)
    share = np.mean(
        np.maximum(single.friction_use_front_axle, single.friction_use_rear_axle) >= GRIP_SATURATED
    )
    assert m.grip_saturated_fraction[1] == pytest.approx(share, abs=1e-12)


@pytest.mark.parametrize("use_fast_path", [True, False])
def test_the_linear_plants_have_no_tire_figures_and_keep_the_fast_path(use_fast_path):
    params = LoopParams.from_setup(PAPER, [5.0, 12.0])
    m = simulate_batch(
        params, kp=0.5, inner_gain=KA, duration=1.0, use_fast_path=use_fast_path
    ).metrics
    for k in GRIP:
        assert np.all(np.isnan(m[k])), k
    r = step_metrics(
        simulate(Scenario(setup=PAPER, speed=5.0, controller=CascadedP(kp=0.5, inner_gain=KA)))
    )
    assert all(getattr(r, k) is None for k in GRIP)
    # the tires' accumulators do not make the fast path decline a linear family
    fam = backends.Family.of(
        "dynamic", "motor", digital=False, constant_reference=True, traces=False
    )
    assert fast.FastBackend().supports(fam) is None


def test_backends_choose_by_the_plants_capability():
    nl, general = backends.BACKENDS["nonlinear"], backends.BACKENDS["general"]
    for plant in ("dynamic", "kinematic", "nonlinear"):
        fam = backends.Family.of(
            plant, "motor", digital=False, constant_reference=True, traces=False
        )
        linear = fam.piecewise_linear
        assert (general.supports(fam) is None) == linear
        assert (nl.supports(fam) is None) == (not linear)
        assert (fast.FastBackend().supports(fam) is None) == linear


def test_without_the_fast_path_the_nonlinear_batch_is_the_same():
    params = LoopParams.from_setup(PAPER, [6.0, 14.0])
    a = simulate_batch(params, kp=0.7, inner_gain=KA, plant="nonlinear", duration=1.5)
    b = simulate_batch(
        params, kp=0.7, inner_gain=KA, plant="nonlinear", duration=1.5, use_fast_path=False
    )
    for k in METRIC_NAMES:
        x, y = np.asarray(a.metrics[k]), np.asarray(b.metrics[k])
        np.testing.assert_array_equal(x, y, err_msg=k)  # the same backend: the same bits


SWEEP = """
[loop]
plant = "nonlinear"
actuator = "motor"
duration = 1.5
chunk_size = 4

[grid]
speed = [5.0, 15.0]
kp = [0.3, 0.7]
friction = [0.5, 1.0]
"""


def test_a_tiny_nonlinear_sweep_runs_and_has_the_tire_columns(tmp_path):
    cfg = tmp_path / "s.toml"
    cfg.write_text(SWEEP)
    out = tmp_path / "s.parquet"
    run_sweep(load_config(cfg), out)
    t = pq.read_table(out).to_pydict()
    assert len(t["speed"]) == 8
    assert sum(t["stable"]) >= 6
    units = json.loads(pq.read_schema(out).metadata[b"headingctl.units"])
    assert all(units[k] == "-" for k in GRIP)  # the tires' columns have their unit
    for k in GRIP:  # filled for every stable run (NaN for a spin, as every figure)
        assert all(math.isfinite(x) == ok for x, ok in zip(t[k], t["stable"], strict=True)), k
    # each row is the single run of its scenario
    i = next(
        j for j in range(8) if (t["speed"][j], t["kp"][j], t["friction"][j]) == (15.0, 0.7, 0.5)
    )
    single = _single(_with(PAPER, 0.5), 15.0, 0.7, float(t["yaw_rate_gain"][i]), duration=1.5)
    m = step_metrics(single)
    assert t["settling_time"][i] == pytest.approx(
        m.settling_time or math.nan, rel=RTOL, nan_ok=True
    )
    assert t["peak_friction_use_rear_axle"][i] == pytest.approx(
        m.peak_friction_use_rear_axle, rel=RTOL
    )
    assert t["peak_lateral_acceleration"][i] == pytest.approx(m.peak_lateral_acceleration, rel=RTOL)

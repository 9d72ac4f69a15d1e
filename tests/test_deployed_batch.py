"""The deployed controller in the batch engine, ``sweep`` and ``design --robust``.

Oracles: a loop of single :func:`simulate_deployed` runs (the batch is that loop), the
seed rule as documented (numpy's ``SeedSequence`` recomputed here), today's batch (an
ideal deployment is it, bit for bit), ``simulate`` on the command line (a sweep row
re-run alone) and the single engine's run (the deployed run keeps its positions and
the tires' outputs).
"""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pyarrow.parquet as pq
import pytest

import headingctl as hc
from headingctl.analysis import step_metrics
from headingctl.cli import main
from headingctl.control import CascadedP, inner_gain_critical
from headingctl.control.deployment import Deployment, scenario_seed
from headingctl.design import Cases, DesignSpec
from headingctl.design.robust import DeployedCheck, evaluate
from headingctl.errors import ParameterError
from headingctl.params import LoopParams
from headingctl.sim import Scenario, backends, simulate
from headingctl.sim.batch import METRIC_NAMES, simulate_batch
from headingctl.sim.deployed import sample_by_sample, simulate_deployed
from headingctl.sweep import load_config

from .test_io_contract import one_error_line
from .tolerances import RTOL

PAPER = hc.paper_setup()
KA = inner_gain_critical(PAPER.actuator)
RATE = 100.0
DURATION = 1.5
ENCODER_12_BIT = 2.0 * math.pi / 4096  # rad at the motor shaft
#: every effect on
DEPLOYED = Deployment(
    delay_samples=1,
    quantize_motor_angle=ENCODER_12_BIT,
    quantize_heading=1e-3,
    noise_heading=2e-3,
    noise_yaw_rate=0.01,
    seed=11,
)
#: The batch finalises the settling time on the grid k h, step_metrics on the run's times
#: t_k = k h (each rounded once): they differ by the rounding of t_{k+1} − t_k and of the
#: sums, a few ulps of the horizon.
SETTLING_ATOL = 8 * np.finfo(float).eps * DURATION


def _params() -> LoopParams:
    # three scenarios that differ in speed, mass and stiffness
    return LoopParams.from_setup(
        PAPER,
        np.array([6.0, 10.0, 14.0]),
        mass=PAPER.bicycle.mass * np.array([1.0, 1.08, 0.93]),
        cornering_stiffness_rear_axle=PAPER.bicycle.cornering_stiffness_rear_axle
        * np.array([1.0, 0.8, 1.2]),
    )


KP = np.array([1.0, 1.2, 0.8])
KR = np.array([0.2, 0.25, 0.15])


def _batch(params=None, **kw):
    params = _params() if params is None else params
    n = len(params)
    return simulate_batch(
        params,
        kp=KP[:n] if "kp" not in kw else kw.pop("kp"),
        yaw_rate_gain=KR[:n] if "yaw_rate_gain" not in kw else kw.pop("yaw_rate_gain"),
        inner_gain=KA,
        duration=DURATION,
        **{"sample_rate": RATE, **kw},
    )


def _single(params: LoopParams, i: int, deployment: Deployment, plant: str = "dynamic"):
    """Scenario i of the batch run alone, as simulate_deployed runs it."""
    sc = Scenario(
        setup=params.setup_at(i),
        speed=float(params.speed[i]),
        controller=CascadedP(kp=float(KP[i]), yaw_rate_gain=float(KR[i]), inner_gain=KA),
        plant=plant,
        sample_rate=RATE,
        duration=DURATION,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # 100 Hz is below 20 x the inner loop's bandwidth
        return step_metrics(simulate_deployed(sc, deployment))


def _assert_batch_is_the_singles(res, singles):
    for i, one in enumerate(singles):
        m = one.as_dict()
        for k in METRIC_NAMES[:-1]:  # switches: the deployed path counts none
            got, want = res.metrics[k][i], m[k]
            if want is None:
                assert np.isnan(got), (i, k)
            elif k == "settling_time":
                assert abs(got - want) <= SETTLING_ATOL, (i, got, want)
            else:
                assert got == want, (i, k, got, want)  # the same accumulators


# ---------------------------------------------------------------- batch == loop of singles


@pytest.mark.parametrize("plant", ["dynamic", "nonlinear"])
def test_a_deployed_batch_is_a_loop_of_single_deployed_runs(plant):
    params = _params() if plant == "dynamic" else _params().take(slice(0, 2))
    res = _batch(params, plant=plant, deployment=DEPLOYED)
    singles = [
        _single(params, i, DEPLOYED.for_scenario(i), plant=plant) for i in range(len(params))
    ]
    _assert_batch_is_the_singles(res, singles)
    # the effects act: not the ideal sampled controller's numbers
    ideal = _batch(params, plant=plant)
    assert not np.array_equal(res.metrics["iae"], ideal.metrics["iae"])
    if plant == "nonlinear":  # the tires' figures are the deployed run's, not NaN
        assert np.all(np.isfinite(res.metrics["peak_friction_use_front_axle"]))


def test_every_effect_alone_is_the_single_run_and_the_reference_kernels_agree():
    params = _params().take(slice(0, 2))
    for d in (
        Deployment(delay_samples=2),
        Deployment(quantize_motor_angle=ENCODER_12_BIT * 64),
        Deployment(quantize_heading=5e-3),
        Deployment(noise_yaw_rate=0.05, seed=3),
    ):
        res = _batch(params, deployment=d, use_fast_path=False)
        _assert_batch_is_the_singles(res, [_single(params, i, d.for_scenario(i)) for i in range(2)])


def test_the_deployed_backend_takes_the_deployed_families_and_no_other():
    fam = backends.Family.of(
        "dynamic", "motor", digital=True, constant_reference=True, traces=False
    )
    dep = backends.Family.of(
        "dynamic", "motor", digital=True, constant_reference=True, traces=False, deployed=True
    )
    assert backends.BACKENDS.names()[0] == "deployed"
    assert backends.BACKENDS["deployed"].supports(dep) is None
    assert "ideal controller" in backends.BACKENDS["deployed"].supports(fam)
    assert "deployed controller" in backends.BACKENDS["general"].supports(dep)
    assert backends.BACKENDS["general"].supports(fam) is None


def test_a_deployed_batch_keeps_traces_of_the_deployed_runs():
    params = _params().take(slice(0, 1))
    res = _batch(params, deployment=Deployment(delay_samples=1), trace_every=10)
    sc = Scenario(
        setup=params.setup_at(0), speed=6.0, sample_rate=RATE, duration=DURATION,
        controller=CascadedP(kp=1.0, yaw_rate_gain=0.2, inner_gain=KA),
    )  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = simulate_deployed(sc, Deployment(delay_samples=1))
    np.testing.assert_array_equal(res.traces[0, :, 0], r.heading[::10])
    np.testing.assert_array_equal(res.traces[0, :, 2], r.motor_voltage[::10])
    np.testing.assert_array_equal(res.trace_time, r.time[::10])


# ---------------------------------------------------------------------- the seed rule


def test_scenario_i_draws_its_noise_from_seed_and_i_by_the_documented_rule():
    # the rule, recomputed from numpy: the first 62 bits of SeedSequence(s, spawn_key=(i,))
    for s, i in ((0, 0), (11, 1), (11, 2), (2**40, 123456)):
        child = np.random.SeedSequence(s).spawn(i + 1)[i]  # numpy's i-th child
        want = int(child.generate_state(1, np.uint64)[0]) >> 2
        assert scenario_seed(s, i) == want < 2**62
        assert DEPLOYED.for_scenario(i).seed == scenario_seed(11, i)
    assert len({scenario_seed(11, i) for i in range(1000)}) == 1000
    assert Deployment(delay_samples=1, seed=4).for_scenario(9).seed == 4  # no noise: as is
    # a batch's scenario_index numbers its scenarios in the rule: scenarios 1 and 2 of a
    # batch run alone, numbered 1 and 2, are those of the whole batch (a sweep's chunks)
    whole = _batch(deployment=DEPLOYED)
    part = _batch(
        _params().take(slice(1, 3)),
        kp=KP[1:],
        yaw_rate_gain=KR[1:],
        deployment=DEPLOYED,
        scenario_index=np.array([1, 2]),
    )
    for k in ("iae", "overshoot_percent", "peak_voltage"):
        np.testing.assert_array_equal(part.metrics[k], whole.metrics[k][1:], err_msg=k)
    # numbered 0 and 1 instead, they draw other noise
    other = _batch(_params().take(slice(1, 3)), kp=KP[1:], yaw_rate_gain=KR[1:],
                   deployment=DEPLOYED)  # fmt: skip
    assert not np.array_equal(other.metrics["iae"], whole.metrics["iae"][1:])


# ------------------------------------------------------------------ the ideal deployment


def test_an_ideal_deployment_is_todays_batch_bit_for_bit():
    today = _batch()
    for d in (Deployment(), Deployment(delay_samples=0, quantize_heading=0.0, seed=9)):
        res = _batch(deployment=d)
        for k in METRIC_NAMES:
            np.testing.assert_array_equal(res.metrics[k], today.metrics[k], err_msg=k)


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"sample_rate": None}, "sample_rate"),
        ({"actuator": "ideal"}, "actuator"),
        ({"controller": "cascaded-pi", "gains": {"ki": 0.1}}, "controller"),
        ({"scenario_index": np.array([0, 1])}, "scenario_index"),
    ],
)
def test_the_batch_refuses_a_deployment_it_cannot_simulate(kw, field):
    with pytest.raises(ParameterError) as e:
        _batch(deployment=Deployment(delay_samples=1), **kw)
    assert e.value.field == field


# -------------------------------------------------- the deployed run, the single engine's


@pytest.mark.parametrize("plant", ["dynamic", "nonlinear"])
def test_the_deployed_run_keeps_the_engines_positions_and_tire_outputs(plant):
    # through the sample-by-sample path with no effect on, the positions and (nonlinear)
    # the tires' signals are the engine's; the trajectories agree to rounding (1e-9 rad
    # in heading, test_deployment), so do these to RTOL of their size
    sc = Scenario(
        setup=PAPER, speed=10.0, sample_rate=250.0, plant=plant, duration=1.0,
        controller=CascadedP(kp=1.2, yaw_rate_gain=0.3, inner_gain=KA),
    )  # fmt: skip
    ref, run = simulate(sc), sample_by_sample(sc, Deployment())
    names = ["x_position", "y_position", "lateral_acceleration"]
    if plant == "nonlinear":
        names += ["friction_use_front_axle", "friction_use_rear_axle", "lateral_force_rear_axle"]
    for name in names:
        a, b = getattr(ref, name), getattr(run, name)
        assert b is not None, name
        np.testing.assert_allclose(b, a, rtol=0, atol=RTOL * np.max(np.abs(a)), err_msg=name)


# ------------------------------------------------------------------------------- sweep

SWEEP = """
[loop]
sample_rate = 100.0
duration = 1.5
yaw_rate_gain = 0.2
chunk_size = 3

[grid]
speed = [6.0, 10.0]
kp = [0.8, 1.2]
"""
SWEEP_OPTIONS = ["--delay-samples", "1", "--quantize-motor-angle", str(ENCODER_12_BIT),
                 "--noise-heading", "0.002", "--seed", "3"]  # fmt: skip


def test_sweep_deploys_every_row_and_records_the_deployment(tmp_path, capsys):
    cfg = tmp_path / "sweep.toml"
    cfg.write_text(SWEEP)
    out = tmp_path / "t.parquet"
    assert main(["sweep", "--config", str(cfg), "--out", str(out), *SWEEP_OPTIONS]) == 0
    assert "deployed: 1 sample of delay" in capsys.readouterr().out
    table = pq.read_table(out)
    rows = table.to_pydict()
    assert rows["scenario"] == [0, 1, 2, 3]  # two chunks of 3 and 1
    assert rows["noise_seed"] == [scenario_seed(3, i) for i in range(4)]
    meta = table.schema.metadata
    assert json.loads(meta[b"headingctl.deployment"]) == {
        "delay_samples": 1, "quantize_motor_angle": ENCODER_12_BIT, "quantize_heading": 0.0,
        "noise_heading": 0.002, "noise_yaw_rate": 0.0, "seed": 3,
    }  # fmt: skip
    assert json.loads(meta[b"headingctl.sample_rate"]) == 100.0
    # the deployment is an input: another one is another digest (resume does not mix them)
    plain = load_config(cfg)
    deployed = load_config(cfg, deployment=Deployment(delay_samples=1))
    assert plain.digest != deployed.digest and "deployment" not in plain.inputs
    # a row re-run alone with simulate and its noise seed gives its numbers
    k = 2
    assert (rows["speed"][k], rows["kp"][k]) == (10.0, 0.8)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        code = main(["simulate", "--speed", "10", "--kp", "0.8", "--yaw-rate-gain", "0.2",
                     "--sample-rate", "100", "--duration", "1.5", *SWEEP_OPTIONS[:-2],
                     "--seed", str(rows["noise_seed"][k]), "--json"])  # fmt: skip
    assert code == 0
    alone = json.loads(capsys.readouterr().out)
    for name in ("overshoot_percent", "iae", "peak_voltage", "rise_time"):
        assert rows[name][k] == alone[name], name
    assert alone["settled"] == rows["settled"][k]
    if alone["settled"]:
        assert abs(rows["settling_time"][k] - alone["settling_time"]) <= SETTLING_ATOL
    else:
        assert math.isnan(rows["settling_time"][k]) and alone["settling_time"] is None
        assert rows["reason"][k] == alone["reason"]
    # without the options the ideal sampled controller's rows (and no noise_seed column)
    assert main(["sweep", "--config", str(cfg), "--out", str(tmp_path / "i.parquet")]) == 0
    ideal = pq.read_table(tmp_path / "i.parquet").to_pydict()
    assert "noise_seed" not in ideal and ideal["iae"] != rows["iae"]


@pytest.mark.parametrize(
    ("config", "extra", "message"),
    [
        (SWEEP.replace("sample_rate = 100.0", ""), ["--delay-samples", "1"],
         "error: --delay-samples applies only with a digital controller: give [loop] "
         "sample_rate in"),
        (SWEEP.replace("sample_rate = 100.0", ""), ["--noise-heading", "0.01", "--seed", "2"],
         "error: --noise-heading and --seed apply only with a digital controller"),
        (SWEEP.replace("[loop]", '[loop]\nactuator = "ideal"'), ["--quantize-heading", "0.01"],
         'error: --quantize-heading applies only with [loop] actuator = "motor"'),
        (SWEEP, ["--seed", "2"],
         "error: --seed applies only with --noise-heading or --noise-yaw-rate"),
        (SWEEP, ["--delay-samples", "-1"],
         "error: --delay-samples = -1: must be a whole number in [0, 10000] samples"),
    ],
)  # fmt: skip
def test_sweep_refuses_deployment_options_it_cannot_take(
    config, extra, message, tmp_path, capsys, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "sweep.toml").write_text(config)
    assert main(["sweep", "--config", "sweep.toml", "--out", "t.parquet", *extra]) == 2
    assert one_error_line(capsys).startswith(message)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sweep.toml"]


def test_the_sweep_library_refuses_a_deployment_without_a_sample_rate(tmp_path):
    cfg = tmp_path / "sweep.toml"
    cfg.write_text(SWEEP.replace("sample_rate = 100.0", ""))
    with pytest.raises(hc.errors.ParameterFileError, match=r"\[loop\] sample_rate: missing"):
        load_config(cfg, deployment=Deployment(delay_samples=1))


# ------------------------------------------------------------------------------ design


def test_design_robust_verifies_the_cases_with_the_deployed_controller(capsys):
    argv = [
        "design",
        "--speeds",
        "10",
        "--robust",
        "--samples",
        "0",
        "--duration",
        "3",
        "--sample-rate",
        "100",
        "--delay-samples",
        "1",
        "--structure",
        "p",
        "--friction",
        "none",
    ]  # fmt: skip  (the linear plant: the check alone)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main([*argv, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["inputs"]["robust_verification"] == {
        "sample_rate": 100.0, "deployment": Deployment(delay_samples=1).describe(),
    }  # fmt: skip
    d = doc["designs"][0]
    # the robustness figures are those of the deployed controller over the 17 cases
    spec = DesignSpec(duration=3.0)
    gains = dict(kp=d["kp"], yaw_rate_gain=d["yaw_rate_gain"], inner_gain=d["inner_gain"])
    check = DeployedCheck(sample_rate=100.0, deployment=Deployment(delay_samples=1))
    cases = Cases(samples=0)
    want = evaluate(PAPER, 10.0, **gains, spec=spec, cases=cases, deployed=check).as_dict()
    assert d["robust"] == want and want["cases"] == 17
    continuous = evaluate(PAPER, 10.0, **gains, spec=spec, cases=cases).as_dict()
    assert continuous["overshoot_percentiles"] != want["overshoot_percentiles"]
    # one sample of delay costs the spec: said, not hidden
    assert d["meets_spec"] == (want["share_meeting_spec"] == 1.0)
    if not d["meets_spec"]:
        assert (
            "with the digital controller at 100 Hz, deployed with 1 sample of delay" in (d["note"])
        )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert main(argv) == 0
    text = capsys.readouterr().out
    assert "each case run with the digital controller at 100 Hz, deployed with 1 sample of " \
        "delay (the search ran the continuous controller)" in text  # fmt: skip


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--delay-samples", "1"], "error: --delay-samples applies only with --robust"),
        (["--sample-rate", "100"], "error: --sample-rate applies only with --robust"),
        (["--robust", "--noise-heading", "0.01"],
         "error: --noise-heading applies only with --sample-rate"),
        (["--robust", "--sample-rate", "100", "--quantize-heading", "1"],
         "error: --quantize-heading = 1.0: must be a finite number in [0, 0.174533] rad"),
    ],
)  # fmt: skip
def test_design_refuses_the_deployment_where_it_means_nothing(extra, message, capsys):
    assert main(["design", "--speeds", "10", "--samples", "0", *extra]) == 2
    assert one_error_line(capsys).startswith(message)


def test_a_scenario_of_a_batch_as_a_setup_gives_back_its_parameters():
    # what the deployed backend (and the singles above) build each scenario from
    params = LoopParams.from_setup(
        PAPER, np.array([6.0, 9.0]), gear_ratio=np.array([3554.46, 800.0]),
        cg_height=np.array([0.0, 0.55]), friction=np.array([0.9, 0.6]),
    )  # fmt: skip
    for i in range(2):
        s = params.setup_at(i)
        back = LoopParams.from_setup(s, float(params.speed[i]))
        for name in LoopParams.__dataclass_fields__:
            assert getattr(back, name)[0] == getattr(params, name)[i], (i, name)
    assert params.setup_at(0).vehicle.cg_height is None
    assert params.setup_at(1).vehicle.cg_height == 0.55

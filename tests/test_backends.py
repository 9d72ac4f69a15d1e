"""Batch engine backends and the one description of the step metrics' accumulators."""

from __future__ import annotations

import subprocess
import sys
import warnings
from dataclasses import fields, replace

import numpy as np
import pytest

from headingctl.analysis import StepMetrics, step_metrics
from headingctl.control import CascadedP, inner_gain_critical
from headingctl.errors import ParameterError
from headingctl.paper import paper_setup
from headingctl.params import LoopParams, Tires
from headingctl.sim import Reference, Scenario, backends, simulate
from headingctl.sim import accumulators as accs
from headingctl.sim.backends import fast
from headingctl.sim.batch import METRIC_NAMES, BatchMetrics, simulate_batch
from headingctl.units import DEG

from .tolerances import RTOL

PAPER = paper_setup()
KA = inner_gain_critical(PAPER.actuator)


def _params(n, seed=0):
    rng = np.random.default_rng(seed)
    return (
        LoopParams.from_setup(PAPER, rng.uniform(3.0, 22.0, n)),
        np.exp(rng.uniform(np.log(0.05), np.log(2.0), n)),
    )


def test_sim_does_not_import_analysis():
    # the layers point one way: the engines and their accumulators below the analysis
    code = (
        "import sys, headingctl.sim.batch, headingctl.sim.engine; "
        "print('headingctl.analysis' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.strip()
    assert out == "False"


def test_batch_metrics_are_a_record_with_step_metrics_field_names():
    params, kp = _params(5)
    m = simulate_batch(params, kp=kp, inner_gain=KA, duration=1.0).metrics
    names = {f.name for f in fields(BatchMetrics)}
    assert names == {f.name for f in fields(StepMetrics)} | {"switches"}
    assert list(m) == list(METRIC_NAMES)  # as a mapping: the per-scenario columns, in order
    assert m["settling_time"] is m.settling_time and m.settling_time.shape == (5,)
    assert m.convention == "target" and m.band == 0.02
    assert all(not getattr(m, k).flags.writeable for k in METRIC_NAMES)
    with pytest.raises(KeyError):
        m["band"]  # a run-wide figure is an attribute, not a column


def _single_run_signals(speed, kp, plant, actuator, sample_rate, duration=3.0):
    setup = replace(PAPER, tires=Tires(method="given", front_axle=1.0e5, rear_axle=1.1e5))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return simulate(
            Scenario(
                setup=setup,
                speed=speed,
                plant=plant,
                actuator=actuator,
                sample_rate=sample_rate,
                duration=duration,
                controller=CascadedP(kp=kp, inner_gain=KA),
            )
        )


@pytest.mark.parametrize(
    ("plant", "actuator", "sample_rate"),
    [("dynamic", "motor", None), ("kinematic", "ideal", None), ("dynamic", "motor", 50.0)],
)
def test_compiled_accumulators_are_the_descriptions_numpy_evaluation(
    monkeypatch, plant, actuator, sample_rate
):
    # One definition: the general kernel's compiled update and the numpy evaluation that
    # step_metrics uses, both built from accumulators.ACCUMULATORS, give the same row for
    # the same run (the batch and single engines' trajectories agree to rounding; the
    # accumulators are the values themselves, or counts: no cancellation)
    from .test_batch import _accumulators

    params = LoopParams.from_setup(
        PAPER,
        np.array([8.0]),
        cornering_stiffness_front_axle=1.0e5,
        cornering_stiffness_rear_axle=1.1e5,
    )
    rows, _ = _accumulators(
        monkeypatch,
        params,
        kp=0.6,
        inner_gain=KA,
        plant=plant,
        actuator=actuator,
        sample_rate=sample_rate,
        duration=3.0,
        use_fast_path=False,
    )
    r = _single_run_signals(8.0, 0.6, plant, actuator, sample_rate)
    scale = float(np.max(np.abs(r.reference)))
    x = r.heading / scale
    sig = {
        "fraction": x,
        "error": r.reference - r.heading,
        "heading": r.heading,
        "steering_angle": r.steering_angle,
        "steering_rate": r.steering_rate,
        "lateral_acceleration": r.lateral_acceleration,
        "steering_limited": r.steering_limited,
        "outside_band": np.abs(x - 1.0) > 0.02,
    }
    if actuator == "motor":
        sig.update(
            motor_voltage=r.motor_voltage,
            motor_current=r.motor_current,
            voltage_limited=r.voltage_limited,
        )
    want = accs.evaluate(sig, time=r.time, xf=1.0, is_step=True, switches=r.switches)
    for name, k in accs.INDEX.items():
        a = accs.ACCUMULATORS[k]
        if any(s in accs.MOTOR_SIGNALS for s in a.signals) and actuator != "motor":
            continue  # not read: the finalisation reports NaN
        if name == "tail_n" and actuator != "motor":
            continue
        assert rows[0, k] == pytest.approx(want[name], rel=RTOL, abs=1e-12), name


def test_the_fast_path_lowers_every_accumulator_and_declines_what_it_cannot():
    motor_step = backends.Family.of(
        "dynamic", "motor", digital=False, constant_reference=True, traces=False
    )
    assert fast.FastBackend().supports(motor_step) is None
    for family, why in (
        (replace(motor_step, digital=True), "digital"),
        (
            backends.Family.of(
                "dynamic", "ideal", digital=False, constant_reference=True, traces=False
            ),
            "ideal",
        ),
        (replace(motor_step, constant_reference=False), "reference"),
        (replace(motor_step, traces=True), "traces"),
    ):
        assert why in fast.FastBackend().supports(family)
    # an accumulator it has no lowering for (the steering angle's integral): declined
    extra = accs.Accumulator("steering_integral", "trapezoid", "steering_angle")
    _, missing = fast._lowering((*accs.ACCUMULATORS, extra))
    assert missing and "steering_integral" in missing[0]


def test_a_fast_path_that_cannot_compile_falls_back_with_one_warning(monkeypatch):
    # generation or compilation failing (here: the kernel raises numba's typing error, as
    # a kernel numba cannot compile would) runs the batch on the general kernel, with one
    # warning line, and the same results to rounding; the next batch of the family says
    # nothing more
    import numba

    params, kp = _params(9, seed=3)
    want = simulate_batch(params, kp=kp, inner_gain=KA, duration=1.5, use_fast_path=False)

    def broken(family):
        @numba.njit
        def kernel(*args):
            return undefined_name  # noqa: F821  # fails to compile

        return kernel

    monkeypatch.setattr(fast, "_kernel", broken)
    monkeypatch.setattr(fast, "_FAILED", {})
    monkeypatch.setattr(backends, "_WARNED", set())
    with pytest.warns(backends.BackendUnavailableWarning) as caught:
        got = simulate_batch(params, kp=kp, inner_gain=KA, duration=1.5)
    assert len(caught) == 1 and "\n" not in str(caught[0].message)
    assert "fast path could not be compiled" in str(caught[0].message)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        again = simulate_batch(params, kp=kp, inner_gain=KA, duration=1.5)
    for k in METRIC_NAMES:
        a, b = np.asarray(got.metrics[k]), np.asarray(want.metrics[k])
        np.testing.assert_array_equal(a, b, err_msg=k)  # the general kernel ran: the same bits
        np.testing.assert_array_equal(np.asarray(again.metrics[k]), b, err_msg=k)


def test_a_backend_is_chosen_by_capability_in_order_of_preference():
    # the registry's first backend that supports the family runs it; the general kernel
    # runs every piecewise-linear family, traces included (the nonlinear backend the others)
    assert backends.BACKENDS.names() == ("deployed", "fast", "nonlinear", "general")
    general = backends.BACKENDS["general"]
    for digital in (False, True):
        for actuator in ("motor", "ideal"):
            fam = backends.Family.of(
                "kinematic",
                actuator,
                digital=digital,
                constant_reference=False,
                traces=True,
            )
            assert general.supports(fam) is None


@pytest.mark.parametrize("kind", ["ramp", "back to zero"])
def test_step_metrics_and_the_batch_finalise_alike(kind):
    # a ramp, and a reference that returns to where it started (no step: no rise time or
    # overshoot), on the general kernel (the fast path's are held to it in test_batch)
    params = LoopParams.from_setup(PAPER, np.array([6.0]))
    ref = (
        Reference.ramp(10 * DEG, 1.0)
        if kind == "ramp"
        else Reference(kind="series", times=[0.0, 2.0, 2.001], values=[10 * DEG, 10 * DEG, 0.0])
    )
    b = simulate_batch(params, kp=0.5, inner_gain=KA, reference=ref, duration=10.0)
    r = simulate(
        Scenario(
            setup=PAPER,
            speed=6.0,
            reference=ref,
            duration=10.0,
            controller=CascadedP(kp=0.5, inner_gain=KA),
        )
    )
    m = step_metrics(r).as_dict()
    for k in METRIC_NAMES[:-1]:
        single, batch = m[k], b.metrics[k][0]
        if single is None:
            assert np.isnan(batch), k
        elif isinstance(single, str):
            assert batch == single
        else:
            assert batch == pytest.approx(single, rel=RTOL, abs=1e-12), k


def test_the_batch_runs_any_registered_controller_as_the_single_runs_do():
    # the PI outer loop (a controller with a state) through the batch engine equals a loop
    # of single runs (batch == loop of singles). On the general kernel: the fast backend
    # supports the family (asserted), and its equality to the general kernel for another
    # state count is held by the toy plant of tests/test_extending.py; compiling it for
    # this family too would add some 40 s to a fresh run of the suite
    from headingctl.analysis import step_metrics
    from headingctl.control import CascadedPI, inner_gain_critical
    from headingctl.paper import paper_setup
    from headingctl.sim import Scenario, simulate
    from headingctl.sim.batch import simulate_batch

    setup = paper_setup()
    ka = inner_gain_critical(setup.actuator)
    speeds, kp, ki = np.array([4.0, 10.0]), np.array([0.8, 0.5]), np.array([0.5, 0.3])
    params = LoopParams.from_setup(setup, speeds)
    fam = backends.Family.of(
        "dynamic", "motor", digital=False, constant_reference=True, traces=False
    )
    assert fast.FastBackend().supports(fam) is None
    for fast_path in (False,):
        res = simulate_batch(
            params,
            kp=kp,
            inner_gain=ka,
            yaw_rate_gain=0.1,
            controller="cascaded-pi",
            gains={"ki": ki},
            duration=6.0,
            use_fast_path=fast_path,
        )
        for s in range(2):
            one = step_metrics(
                simulate(
                    Scenario(
                        setup=setup,
                        speed=float(speeds[s]),
                        duration=6.0,
                        controller=CascadedPI(
                            kp=float(kp[s]), ki=float(ki[s]), inner_gain=ka, yaw_rate_gain=0.1
                        ),
                    )
                ),
                convention="target",
            )
            assert one.settled and res.metrics["settled"][s]
            assert res.metrics["reason"][s] == one.reason
            for name in ("settling_time", "overshoot_percent", "peak_voltage", "iae"):
                assert res.metrics[name][s] == pytest.approx(
                    getattr(one, name), rel=1e-9, abs=1e-12
                ), (name, fast_path)
    with pytest.raises(ParameterError, match="ki"):
        simulate_batch(params, kp=kp, inner_gain=ka, gains={"ki": -1.0}, controller="cascaded-pi")
    with pytest.raises(ParameterError, match="sample_rate"):
        simulate_batch(
            params,
            kp=kp,
            inner_gain=ka,
            controller="cascaded-pi",
            gains={"ki": ki},
            sample_rate=100.0,
        )


def test_a_kernel_not_compiled_yet_is_left_to_the_background_and_the_run_stays_general(
    monkeypatch, tmp_path
):
    # the command line's policy: a fast kernel that is not in numba's cache is compiled by
    # another process; this process runs every batch of the family on the general kernel
    # (no warning, the general kernel's bits), and starts that compilation once
    params, kp = _params(9, seed=4)
    want = simulate_batch(params, kp=kp, inner_gain=KA, duration=1.5, use_fast_path=False)

    class NotCompiled:
        signatures: tuple = ()

    started = []
    monkeypatch.setattr(fast, "_kernel", lambda family: NotCompiled())
    monkeypatch.setattr(fast, "compiled_marker", lambda family, args: tmp_path / "k.ready")
    monkeypatch.setattr(
        fast,
        "_background",
        lambda family, args, marker: started.append(family) or "being compiled elsewhere",
    )
    monkeypatch.setattr(fast, "_PENDING", {})
    lines = []
    with warnings.catch_warnings(), fast.compile_policy("background", lines.append):
        warnings.simplefilter("error")
        runs = [simulate_batch(params, kp=kp, inner_gain=KA, duration=1.5) for _ in range(2)]
    assert len(started) == 1 and fast._POLICY == "inline"
    for got in runs:
        for k in METRIC_NAMES:
            np.testing.assert_array_equal(
                np.asarray(got.metrics[k]), np.asarray(want.metrics[k]), err_msg=k
            )
    # once the kernel is marked compiled, the library's inline policy compiles it here
    (tmp_path / "k.ready").touch()
    compiled = []
    monkeypatch.setattr(fast, "_compile", lambda kernel, args: compiled.append(1))
    with pytest.raises(TypeError):  # the stub cannot run: what matters is that it compiled
        simulate_batch(params, kp=kp, inner_gain=KA, duration=1.5)
    assert compiled == [1]

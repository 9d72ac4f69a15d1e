"""Batch engine: each scenario equals the single-scenario engine (a tested invariant)."""

from __future__ import annotations

import os
import platform
import re
import warnings
from dataclasses import replace

import numpy as np
import pytest

from headingctl.analysis import step_metrics
from headingctl.control import CascadedP, inner_gain_critical
from headingctl.paper import paper_setup
from headingctl.params import LoopParams, Tires
from headingctl.sim import Reference, Scenario, backends, simulate
from headingctl.sim import batch as batch_module
from headingctl.sim.accumulators import INDEX as ACC
from headingctl.sim.backends import fast
from headingctl.sim.batch import METRIC_NAMES, simulate_batch
from headingctl.units import DEG

from .tolerances import OVERSHOOT_ATOL, RTOL

PAPER = paper_setup()
KA = inner_gain_critical(PAPER.actuator)


def _cases(n, seed):
    rng = np.random.default_rng(seed)
    c0 = PAPER.bicycle.cornering_stiffness_front_axle
    return (
        rng.uniform(2.0, 25.0, n),
        np.exp(rng.uniform(np.log(0.03), np.log(2.0), n)),
        c0 * rng.uniform(0.7, 1.3, n),
        c0 * rng.uniform(0.7, 1.3, n),
        rng.uniform(0.0, 0.1, n),
    )


@pytest.mark.parametrize("plant", ["dynamic", "kinematic"])
@pytest.mark.parametrize("actuator", ["motor", "ideal"])
@pytest.mark.parametrize("sample_rate", [None, 100.0])
def test_batch_equals_a_loop_of_single_runs(plant, actuator, sample_rate):
    speed, kp, cf, cr, kr = _cases(12, seed=1)
    if plant == "kinematic" and actuator == "ideal":
        kr = np.zeros_like(kr)  # yaw rate is not a state there
    params = LoopParams.from_setup(
        PAPER, speed, cornering_stiffness_front_axle=cf, cornering_stiffness_rear_axle=cr
    )
    b = simulate_batch(
        params,
        kp=kp,
        inner_gain=KA,
        yaw_rate_gain=kr,
        plant=plant,
        actuator=actuator,
        sample_rate=sample_rate,
        duration=3.0,
        trace_every=1,
        chunk_size=5,
    )  # several chunks, one partial
    for i in range(len(speed)):
        setup = replace(
            PAPER, tires=Tires(method="given", front_axle=float(cf[i]), rear_axle=float(cr[i]))
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = simulate(
                Scenario(
                    setup=setup,
                    speed=float(speed[i]),
                    plant=plant,
                    actuator=actuator,
                    sample_rate=sample_rate,
                    duration=3.0,
                    controller=CascadedP(
                        kp=float(kp[i]), inner_gain=KA, yaw_rate_gain=float(kr[i])
                    ),
                )
            )
        np.testing.assert_allclose(b.traces[i, :, 0], r.heading, rtol=0, atol=1e-9)
        m = step_metrics(r).as_dict()
        for k in METRIC_NAMES:
            if k in ("reason", "switches"):
                continue
            single, batch = m[k], b.metrics[k][i]
            if isinstance(single, bool):
                assert bool(batch) == single, (i, k)
            elif single is None:
                assert np.isnan(batch), (i, k, batch)
            else:
                atol = OVERSHOOT_ATOL if k == "overshoot_percent" else 1e-12
                assert batch == pytest.approx(single, rel=RTOL, abs=atol), (i, k)
        assert b.metrics["reason"][i] == m["reason"]


def _accumulators(monkeypatch, params, **kw):
    """The accumulator rows the engine hands to its finalisation (in the scenarios' order),
    and the result."""
    rows = np.full((len(params), len(ACC)), np.nan)
    real = backends.run

    def spy(job, chosen=None):
        for where, acc, tr in real(job, chosen):
            rows[where] = acc
            yield where, acc, tr

    with monkeypatch.context() as m:
        m.setattr(backends, "run", spy)
        res = simulate_batch(params, **kw)
    assert not np.isnan(rows).all(axis=1).any()  # every scenario once
    return rows, res


def _assert_same_runs(monkeypatch, params, **kw):
    """Fast path and general kernel: the same accumulators and metrics, to rounding."""
    fa, fast = _accumulators(monkeypatch, params, **kw)
    sa, slow = _accumulators(monkeypatch, params, use_fast_path=False, **kw)
    # every accumulator, so a metric window (mid_max, crossings, tail counts) that is
    # off shows even where the metrics only read it through a threshold; over the stable
    # runs only: in a diverging run with saturations, rounding differences grow with it
    np.testing.assert_array_equal(fast.metrics["stable"], slow.metrics["stable"])
    ok = slow.metrics["stable"]
    for name, k in ACC.items():  # the accumulators are the values themselves: no cancellation
        np.testing.assert_allclose(fa[ok, k], sa[ok, k], rtol=RTOL, atol=1e-12, err_msg=name)
    for k in METRIC_NAMES:
        a, b = fast.metrics[k], slow.metrics[k]
        if a.dtype.kind == "f":
            atol = OVERSHOOT_ATOL if k == "overshoot_percent" else 1e-12
            np.testing.assert_allclose(a, b, rtol=RTOL, atol=atol, err_msg=k)
        else:
            np.testing.assert_array_equal(a, b, err_msg=k)
    return fast


@pytest.mark.parametrize("nsteps", [10, 11, 13])  # a run has at least ten steps
@pytest.mark.parametrize("n", [1, 9])
def test_fast_path_covers_every_step_for_short_runs(monkeypatch, nsteps, n):
    # The fast path splits its step loop where the metric windows change (k1 = npts // 3,
    # k2 = 2 npts // 3); for short runs those pieces are empty or one step long, and the
    # last group of lanes is partly filled. A 0.5 deg step with Kp 0.5 takes every lane off
    # its voltage limit within the first steps, so lanes are redone at k = 0, at k2 and at
    # the last step too.
    speed, _, cf, cr, kr = _cases(n, seed=5)
    params = LoopParams.from_setup(
        PAPER, speed, cornering_stiffness_front_axle=cf, cornering_stiffness_rear_axle=cr
    )
    fast = _assert_same_runs(
        monkeypatch,
        params,
        kp=0.5,
        inner_gain=KA,
        yaw_rate_gain=kr,
        reference=Reference.step(0.5 * DEG),
        duration=nsteps * 1e-3,
    )
    if nsteps >= 13:
        assert np.all(fast.metrics["switches"] > 0)


def test_batch_is_deterministic_and_chunking_does_not_matter():
    speed, kp, cf, _cr, _ = _cases(30, seed=2)
    params = LoopParams.from_setup(PAPER, speed, cornering_stiffness_front_axle=cf)
    a = simulate_batch(params, kp=kp, inner_gain=KA, duration=2.0, chunk_size=7)
    b = simulate_batch(params, kp=kp, inner_gain=KA, duration=2.0, chunk_size=30)
    for k in METRIC_NAMES:
        np.testing.assert_array_equal(a.metrics[k], b.metrics[k])


def test_fast_path_is_the_same_on_one_thread_and_on_two():
    # the fast path cuts a chunk into kernel calls run on numba's number of threads; the
    # result must not depend on it
    import numba

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one thread only on this machine: nothing to compare")
    speed, kp, cf, _cr, _ = _cases(600, seed=5)
    params = LoopParams.from_setup(PAPER, speed, cornering_stiffness_front_axle=cf)
    before = numba.get_num_threads()
    runs = []
    try:
        for threads in (1, 2):
            numba.set_num_threads(threads)
            runs.append(simulate_batch(params, kp=kp, inner_gain=KA, duration=1.0, chunk_size=600))
    finally:
        numba.set_num_threads(before)
    for k in METRIC_NAMES:
        np.testing.assert_array_equal(runs[0].metrics[k], runs[1].metrics[k])


def test_fast_path_mode_matrices_are_the_loops():
    # The generated kernel builds each lane's mode matrices itself (A + Bq Q per mode, as
    # LoopModel.mode_matrices does); compiled with contraction its sums may round
    # differently. Each entry is a sum of K + 1 terms plus the coupling inside Q, every
    # term at most T = |A| + |Bq| (|W| + |Cq| |W| + lim) in size, so the two agree
    # within 2 (K + 2) u T. A wrong mode, index or sign fails this.
    from headingctl.control.loop import assemble

    speed, kp, cf, cr, kr = _cases(5, seed=11)
    params = LoopParams.from_setup(
        PAPER, speed, cornering_stiffness_front_axle=cf, cornering_stiffness_rear_axle=cr
    )
    loop = assemble(
        params, controller=CascadedP(kp=kp, inner_gain=np.full(5, KA), yaw_rate_gain=kr), warn=False
    )
    import numba

    red = loop.fold_reference(0.3)
    ref = red.mode_matrices()
    S, nm, n, _ = ref.shape
    K = red.W.shape[1]

    @numba.njit
    def modes(A, Bq, W, Cq, lim, Q, out):  # compiled as the fast kernel compiles it
        for code in range(out.shape[0]):
            fast._mode(A, Bq, W, Cq, lim, Q, out, code, 7, 2)

    assert (n, K) == (7, 2)
    u = np.finfo(float).eps / 2
    for s in range(S):
        out, Q = np.empty((nm, n, n)), np.empty((K, n))
        modes(
            red.A[s],
            red.Bq[s],
            red.W[s],
            np.ascontiguousarray(red.Cq[s]),
            np.ascontiguousarray(red.limits[s]),
            Q,
            out,
        )
        qbig = np.abs(red.W[s]) + np.abs(red.Cq[s]) @ np.abs(red.W[s])
        qbig[:, -1] += red.limits[s]
        T = np.abs(red.A[s]) + np.abs(red.Bq[s]) @ qbig
        assert np.all(np.abs(out - ref[s]) <= 2 * (K + 2) * u * T)


@pytest.mark.parametrize("S", [0, 1, 255, 256, 1000, 4097, 100_000])
@pytest.mark.parametrize("size,workers", [(256, 1), (256, 2), (2048, 2), (2048, 8)])
def test_tapered_calls_take_every_scenario_once_in_order(S, size, workers):
    # the fast path's kernel calls: consecutive, every scenario once, none longer than
    # size, none shorter than 256 but the last, and the last 2 workers calls' worth of
    # scenarios in calls of a quarter of size (where that is 256 or more)
    calls = backends.tapered(S, size, workers)
    taken = [i for c in calls for i in range(c.start, c.stop)]
    assert taken == list(range(S))
    lengths = [c.stop - c.start for c in calls]
    assert all(0 < n <= size for n in lengths)
    assert all(n >= min(256, size) for n in lengths[:-1])
    if 2 * workers * size <= S and size // 4 >= 256:
        assert lengths[-(2 * workers * 4) : -1] == [size // 4] * (2 * workers * 4 - 1)


@pytest.mark.parametrize("case", ["gain sweep", "full table"])
def test_fast_path_shared_ladders_change_nothing(case):
    # A gain sweep visits the modes with the motor at a voltage limit with the same mode
    # matrix in scenario after scenario; the kernel builds such a ladder once into its
    # table and lets every lane with that matrix read it (backends.fast._lad). It is what the
    # lane would have built, bit for bit: the accumulators must be identical with the table
    # and without it, and the table must have been used (a key or hash that never matches
    # fails this, and so does a lane pointed at the wrong entry). "full table": vehicles in
    # pairs of gains, through a table of two entries: the saturated modes of a group's
    # vehicles do not fit, so an entry is refused while lanes read it (replacing it then
    # fails this) and replaced once none does.
    if case == "gain sweep":
        speed = np.repeat([4.0, 10.0, 20.0], 12)
        kp = np.tile(np.geomspace(0.1, 2.0, 12), 3)
        params = LoopParams.from_setup(PAPER, speed)
        npts = 801
    else:
        rng = np.random.default_rng(4)
        speed = np.repeat(rng.uniform(3.0, 20.0, 40), 2)
        kp = np.tile([0.3, 1.2], 40)
        params = LoopParams.from_setup(PAPER, speed)
        npts = 1501
    job, _ = batch_module.plan(
        params, kp=kp, inner_gain=KA, reference=Reference.step(0.3), duration=(npts - 1) * 1e-3
    )
    loop = job.loops(slice(0, len(params)))
    runs = []
    for share in (False, True):
        acc = np.zeros((kp.size, len(ACC)))
        family, args = fast.call_args(
            job, loop, acc, share=share, table=2 if case == "full table" else fast.TABLE
        )
        runs.append((fast._ready(family, args)(*args), acc))
    (built_alone, shared_alone), acc_alone = runs[0]
    (built, shared), acc_shared = runs[1]
    np.testing.assert_array_equal(acc_shared, acc_alone)
    assert shared_alone == 0 and shared > 0
    assert built + shared == built_alone


def test_batch_refuses_bad_parameters_naming_the_scenario():
    from headingctl.errors import ParameterError

    with pytest.raises(ParameterError, match=r"speed\[2\]"):
        LoopParams.from_setup(PAPER, np.array([4.0, 5.0, -1.0]))
    with pytest.raises(ParameterError, match="kp"):
        simulate_batch(
            LoopParams.from_setup(PAPER, np.array([4.0, 5.0])),
            kp=np.array([0.5, 0.0]),
            inner_gain=KA,
        )


def _hard_cases():
    """37 scenarios (a multiple of neither lane count) whose first three diverge above the
    critical speed, are unstable, and make an actuator limit cycle: params, kp, kr."""
    speed, kp, cf, cr, kr = _cases(37, seed=3)
    speed[:3] = [35.0, 20.0, 4.0]
    kp[:3] = [0.01, 2.0, 20.0]
    kr[:3] = 0.0
    cf[:3] = cr[:3] = PAPER.bicycle.cornering_stiffness_front_axle  # the oversteering vehicle
    params = LoopParams.from_setup(
        PAPER, speed, cornering_stiffness_front_axle=cf, cornering_stiffness_rear_axle=cr
    )
    return params, kp, kr


def test_generated_fast_path_equals_the_general_kernel(monkeypatch):
    # Step reference, motor, continuous: the generated kernel runs; it must agree with the
    # general one (and so with single runs) to rounding (tests/tolerances.py), unstable and
    # unsettled runs included.
    params, kp, kr = _hard_cases()
    fast = _assert_same_runs(
        monkeypatch, params, kp=kp, inner_gain=KA, yaw_rate_gain=kr, duration=6.0, chunk_size=16
    )
    assert not fast.metrics["stable"][:2].any()


@pytest.mark.skipif(
    platform.machine().lower() not in ("x86_64", "amd64"), reason="reads x86-64 assembly"
)
def test_aligned_frame_realigns_the_stack_only_as_a_trick_in_use():
    # backends.llvm.aligned_frame: a compiled function that calls it rounds its stack
    # pointer down to 64 bytes in its prologue when the trick is in use, and emits nothing
    # otherwise (the function without the call never does)
    import numba

    from headingctl.sim.backends import llvm

    @numba.njit
    def with_it(x):
        llvm.aligned_frame()
        return x + 1.0

    @numba.njit
    def without(x):
        return x + 1.0

    def realigns(f):
        f(1.0)
        asm = next(iter(f.inspect_asm().values()))
        return re.search(r"and\w*\s+\$-64,\s*%rsp", asm) is not None

    assert realigns(with_it) == ("aligned_frame" in llvm.TRICKS)
    assert not realigns(without)


@pytest.mark.skipif(
    not os.environ.get("HEADINGCTL_SLOW_TESTS"),
    reason="compiles the fast kernel for groups of eight (about 30 s); "
    "HEADINGCTL_SLOW_TESTS=1 runs it (benchmarks/README.md)",
)
def test_groups_of_four_and_of_eight_lanes_give_the_same_runs(monkeypatch):
    # The kernel's group is a vector register's worth of lanes (eight with AVX-512, four
    # elsewhere); each lane's arithmetic is the same in either, so the accumulators must be
    # the same bit for bit on whichever machine this runs. 37 scenarios fill neither size
    # of group; the first three diverge, are unstable, and chatter at the voltage limit.
    params, kp, kr = _hard_cases()
    runs = []
    for lanes in (4, 8):
        monkeypatch.setattr(fast, "GROUP", lanes)
        runs.append(
            _accumulators(
                monkeypatch,
                params,
                kp=kp,
                inner_gain=KA,
                yaw_rate_gain=kr,
                duration=6.0,
                chunk_size=16,
            )
        )
    (a4, r4), (a8, r8) = runs
    np.testing.assert_array_equal(a4, a8)
    assert r4.metrics["switches"].sum() > 37  # lanes were redone at their switches
    for k in METRIC_NAMES:
        np.testing.assert_array_equal(r4.metrics[k], r8.metrics[k], err_msg=k)


def test_running_the_scenarios_plant_by_plant_changes_no_result(monkeypatch):
    # The batch engine runs the scenarios of one plant one after another (their shared
    # ladders stay cached) and puts the metrics back in the caller's order. A gain sweep
    # whose fastest axis is the speed: the order is not the given one, and every metric
    # must be the same, scenario by scenario, as when they run in the given order.
    speed = np.tile([4.0, 10.0, 20.0, 35.0], 10)
    kp = np.repeat(np.geomspace(0.1, 2.0, 10), 4)
    params = LoopParams.from_setup(PAPER, speed)
    order = fast._by_plant(params)
    assert order is not None
    assert np.count_nonzero(np.diff(speed[order])) == 3  # each plant's ten in a row
    # no two scenarios of the same plant: nothing to group, the given order is kept
    distinct = LoopParams.from_setup(PAPER, speed + 0.01 * np.arange(40))
    assert fast._by_plant(distinct) is None
    grouped = simulate_batch(params, kp=kp, inner_gain=KA, duration=3.0)
    monkeypatch.setattr(fast, "_by_plant", lambda p: None)
    given = simulate_batch(params, kp=kp, inner_gain=KA, duration=3.0)
    for k in METRIC_NAMES:
        np.testing.assert_array_equal(grouped.metrics[k], given.metrics[k], err_msg=k)


def test_reasons_are_the_single_runs_word_for_word():
    # one run of each kind the texts tell apart: diverging (above the critical speed),
    # unstable (growing), an actuator limit cycle, not settled within a short horizon, and
    # settled; the batch builds its texts a kind at a time, the single run one by one
    c0 = PAPER.bicycle.cornering_stiffness_front_axle
    cases = [
        (35.0, 0.01, KA, 6.0),
        (20.0, 2.0, KA, 6.0),
        (4.0, 0.8, 200.0, 5.0),
        (10.0, 0.05, KA, 1.0),
        (10.0, 0.5, KA, 6.0),
    ]
    texts = []
    for speed, kp, ka, duration in cases:
        params = LoopParams.from_setup(
            PAPER,
            np.array([speed, speed]),
            cornering_stiffness_front_axle=c0,
            cornering_stiffness_rear_axle=c0,
        )
        b = simulate_batch(params, kp=kp, inner_gain=ka, duration=duration)
        setup = replace(PAPER, tires=Tires(method="given", front_axle=c0, rear_axle=c0))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = simulate(
                Scenario(
                    setup=setup,
                    speed=speed,
                    duration=duration,
                    controller=CascadedP(kp=kp, inner_gain=ka),
                )
            )
        single = step_metrics(r).as_dict()["reason"]
        assert list(b.metrics["reason"]) == [single, single], (speed, kp)
        texts.append(single)
    kinds = (
        "diverged: the heading error",
        "unstable: the heading error grows",
        "actuator limit cycle",
        "not settled within the 1 s horizon",
        "",
    )
    for text, kind in zip(texts, kinds, strict=True):
        assert text.startswith(kind) and (kind or not text), (kind, text)


def test_take_keeps_the_scenarios_read_only_and_refuses_a_2d_index():
    params = LoopParams.from_setup(PAPER, np.array([4.0, 10.0, 20.0]))
    for index, want in ((slice(1, 3), [10.0, 20.0]), (np.array([2, 0]), [20.0, 4.0]), (1, [10.0])):
        sub = params.take(index)
        np.testing.assert_array_equal(sub.speed, want)
        assert all(not getattr(sub, f).flags.writeable for f in ("speed", "mass"))
    from headingctl.errors import ParameterError

    with pytest.raises(ParameterError, match="index"):
        params.take(np.array([[0, 1]]))


def test_take_gives_every_field_as_fancy_indexing_would():
    # a field with one value for all is taken as a view of its first entries (no gather);
    # whatever the index (a permutation, a mask, repeats, more entries than scenarios),
    # every field must equal numpy's indexing of it, and an index out of range still fails
    from dataclasses import fields

    params = LoopParams.from_setup(
        PAPER, np.array([4.0, 10.0, 20.0, 25.0]), mass=np.array([900.0, 910.0, 920.0, 930.0])
    )
    for index in (
        np.array([3, 1, 0, 2]),
        np.array([True, False, True, True]),
        np.array([2, 2, 2, 2, 2, 2]),
        np.array([], dtype=int),
        np.array([-1, 0]),
    ):
        sub = params.take(index)
        for f in fields(params):
            got, want = getattr(sub, f.name), getattr(params, f.name)[index]
            np.testing.assert_array_equal(got, want, err_msg=f"{f.name} {index}")
            assert got.shape == want.shape and not got.flags.writeable
        if 0 < len(sub) <= len(params):  # one value: a view, not gathered; varied: gathered
            assert np.shares_memory(sub.resistance, params.resistance)
            assert not np.shares_memory(sub.mass, params.mass)
    with pytest.raises(IndexError):
        params.take(np.array([0, 4]))

"""Fitting the plant and the actuator to logged drives (``headingctl.fit``).

The synthetic logs come from two independent sources: the project's simulator
(:func:`headingctl.simulate`, its CSV as ``simulate --csv`` writes it) and integrations
written here from the equations (scipy's ``solve_ivp``; the bicycle from the force
balances, the motor from eqs. 17-18), with seeded noise. The noise levels are stated at
each test: gyro σ_r [rad/s], accelerometer σ_a [m/s²], encoder σ_θ [rad].
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

import headingctl as hc
from headingctl.fit import FitError, LogError, fit_stage, log_from_arrays, predict, read_log
from headingctl.fit.logs import parse_columns
from headingctl.fit.report import FitWarning, report_dict
from headingctl.fit.report import run_fit as _run_fit
from headingctl.fit.validate import cross_validate, understeer_from_log
from headingctl.fit.vehiclefile import fitted_vehicle_text
from headingctl.models.single_track import SingleTrackParams, derivatives, outputs
from headingctl.paper import paper_setup
from headingctl.units import DEG

SETUP = paper_setup()
V = SETUP.vehicle
CF0, CR0 = SETUP.axle_stiffness  # 132 583 N/rad each (Hewson, the paper's Table 4)


# ------------------------------------------------------------------------ synthetic logs


def bicycle(cf: float, cr: float, t: np.ndarray, delta: np.ndarray, speed) -> tuple:
    """Yaw rate and a_y of the linear bicycle, integrated here from the force balances.

    m (v̇_y + V r) = F_yf + F_yr, I_z ṙ = l_f F_yf − l_r F_yr, F_yf = C_f (δ − (v_y + l_f r)/V),
    F_yr = −C_r (v_y − l_r r)/V; δ linear between the samples; ``speed`` a number or a
    function of time. From rest.
    """
    m, iz, lf, lr = V.mass, V.yaw_inertia, V.lf, V.lr
    vel = speed if callable(speed) else (lambda _t: speed)

    def forces(tt: float, x: np.ndarray) -> tuple[float, float]:
        d = np.interp(tt, t, delta)
        u = vel(tt)
        return cf * (d - (x[0] + lf * x[1]) / u), -cr * (x[0] - lr * x[1]) / u

    def rhs(tt: float, x: np.ndarray) -> list[float]:
        fyf, fyr = forces(tt, x)
        return [(fyf + fyr) / m - vel(tt) * x[1], (lf * fyf - lr * fyr) / iz]

    sol = solve_ivp(
        rhs,
        (t[0], t[-1]),
        [0.0, 0.0],
        t_eval=t,
        method="DOP853",
        rtol=1e-10,
        atol=1e-12,
        max_step=float(t[1] - t[0]),
    )
    ay = np.array([sum(forces(tt, x)) / m for tt, x in zip(t, sol.y.T, strict=True)])
    return sol.y[1], ay


def steering(t: np.ndarray, seed: int, amplitude: float = 0.04) -> np.ndarray:
    """A random steering: knots every 0.25 s, linear between them (front-wheel angle, rad)."""
    knots = np.arange(0.0, t[-1] + 0.25, 0.25)
    values = np.random.default_rng(seed).uniform(-amplitude, amplitude, knots.size)
    values[0] = 0.0
    return np.interp(t, knots, values)


def noisy(
    signals: dict, seed: int, *, sr: float = 0.005, sa: float = 0.05, bias: float = 0.0
) -> dict:
    g = np.random.default_rng(seed)
    out = dict(signals)
    n = signals["time"].size
    out["yaw_rate"] = signals["yaw_rate"] + bias + g.normal(0.0, sr, n)
    if "lateral_acceleration" in signals:
        out["lateral_acceleration"] = signals["lateral_acceleration"] + g.normal(0.0, sa, n)
    return out


def write_csv(path: Path, columns: dict, *, bom: bool = False) -> Path:
    with path.open("w", newline="", encoding="utf-8-sig" if bom else "utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(list(columns))
        for row in zip(*columns.values(), strict=True):
            w.writerow([repr(float(x)) for x in row])
    return path


def csv_columns(signals: dict) -> dict:
    from headingctl.fit.logs import SIGNALS

    return {SIGNALS[k].column: v for k, v in signals.items()}


#: One short log for the many-seed tests: 2.5 s at 50 Hz, 10 m/s, stiffness 25 % off.
T3 = np.arange(0.0, 2.5, 0.02)
TRUTH = (0.75 * CF0, 1.25 * CR0)
_CACHE: dict = {}


def truth_log() -> dict:
    if "short" not in _CACHE:
        d = steering(T3, 1, 0.05)
        r, ay = bicycle(*TRUTH, T3, d, 10.0)
        _CACHE["short"] = {
            "time": T3,
            "speed": np.full(T3.size, 10.0),
            "steering_angle": d,
            "yaw_rate": r,
            "lateral_acceleration": ay,
        }
    return _CACHE["short"]


def run_fit(*args, **kwargs):
    """:func:`headingctl.fit.report.run_fit` with its caveats (FitWarning) not raised."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FitWarning)
        return _run_fit(*args, **kwargs)


def stiffness(res):
    return [
        res.estimate("cornering_stiffness_front_axle"),
        res.estimate("cornering_stiffness_rear_axle"),
    ]


# ------------------------------------------------------------------------ the stiffness


def test_stiffness_from_an_independent_integration_within_2_percent():
    """σ_r = 0.005 rad/s, σ_a = 0.05 m/s², gyro bias 0.01 rad/s, 6 s at 50 Hz, 10 m/s: both
    axle stiffnesses (25 % off the paper's) within 2 %, inside their intervals, the bias
    found."""
    t = np.arange(0.0, 6.0, 0.02)
    d = steering(t, 7)
    r, ay = bicycle(*TRUTH, t, d, 10.0)
    log = log_from_arrays(
        noisy(
            {
                "time": t,
                "speed": np.full(t.size, 10.0),
                "steering_angle": d,
                "yaw_rate": r,
                "lateral_acceleration": ay,
            },
            3,
            bias=0.01,
        )
    )
    res = fit_stage("stiffness", [log], SETUP)
    for e, truth in zip(stiffness(res), TRUTH, strict=True):
        assert e.identifiable and abs(e.value / truth - 1) < 0.02, e
        assert e.ci_low < truth < e.ci_high, e
        assert e.ci_high / e.ci_low < 1.1  # a few per cent wide: the 2 % is not luck
    bias = res.fits[log.path].biases["gyro_bias"]
    assert bias.ci_low < 0.01 < bias.ci_high
    fit = res.fits[log.path]
    assert fit.nrmse["yaw_rate"] < 0.1 and fit.vaf["yaw_rate"] > 99


def test_stiffness_from_the_project_simulator_within_2_percent(tmp_path):
    """The simulator's CSV (no speed column: --speed), noise added in the CSV: σ_r = 0.002
    rad/s, σ_a = 0.02 m/s², gyro bias 0.02 rad/s; a heading series at 12 m/s with the motor
    and P + yaw-rate control, 8 s at 100 Hz."""
    ka = hc.inner_gain_critical(SETUP.actuator)
    ref = hc.Reference(
        kind="series",
        times=[0.0, 1.5, 3.0, 4.5, 6.0],
        values=np.radians([8.0, -6.0, 10.0, -4.0, 6.0]),
    )
    run = hc.simulate(
        hc.Scenario(
            setup=SETUP,
            speed=12.0,
            reference=ref,
            duration=8.0,
            step=0.01,
            controller=hc.CascadedP(kp=0.3, inner_gain=ka, yaw_rate_gain=0.1),
        )
    )
    clean = run.to_csv(tmp_path / "run.csv")
    with clean.open(newline="") as fh:
        rows = list(csv.reader(fh))
    head, data = rows[0], np.array(rows[1:], dtype=float)
    g = np.random.default_rng(5)
    data[:, head.index("yaw_rate_rad_per_s")] += 0.02 + g.normal(0, 0.002, len(data))
    data[:, head.index("lateral_acceleration_m_per_s2")] += g.normal(0, 0.02, len(data))
    path = write_csv(tmp_path / "noisy.csv", dict(zip(head, data.T, strict=True)))
    log = read_log(path, speed=12.0)
    res = fit_stage("stiffness", [log], SETUP)
    for e in stiffness(res):
        assert e.identifiable and abs(e.value / CF0 - 1) < 0.02, e
        assert e.ci_low < CF0 < e.ci_high


def test_the_95_percent_intervals_cover_the_truth_and_are_as_wide_as_the_scatter():
    """40 noise realisations (σ_r = 0.005 rad/s, σ_a = 0.05 m/s², gyro bias 0.01 rad/s) on
    one 2.5 s log at 50 Hz (the 200-seed count, 90-98 %, is benchmarks/bench_fit_coverage.py:
    94.0 % front, 93.5 % rear). Here: each interval covers the true stiffness in at least 34
    of the 40 (a 95 % count falls below that with probability 0.6 %), and the estimates'
    scatter over the seeds matches the standard error the fit reports within 35 % (three
    standard deviations of a 40-sample standard deviation, 11 %), so intervals twice too
    wide, which would cover every time, fail too; and no bias beyond half the scatter (3.2
    standard errors of a 40-sample mean)."""
    base = truth_log()
    seeds = 40
    hits = np.zeros(2, dtype=int)
    errors, stds = [], []
    for seed in range(seeds):
        log = log_from_arrays(noisy(base, 1000 + seed, bias=0.01))
        res = fit_stage("stiffness", [log], SETUP)
        for k, (e, truth) in enumerate(zip(stiffness(res), TRUTH, strict=True)):
            hits[k] += e.ci_low <= truth <= e.ci_high
        errors.append([e.value / tr - 1 for e, tr in zip(stiffness(res), TRUTH, strict=True)])
        stds.append([e.std / tr for e, tr in zip(stiffness(res), TRUTH, strict=True)])
    err, sd = np.array(errors), np.array(stds)
    assert np.all(hits >= 34), hits
    ratio = err.std(axis=0, ddof=1) / np.sqrt(np.mean(sd**2, axis=0))
    assert np.all((ratio > 0.65) & (ratio < 1.35)), ratio
    assert np.all(np.abs(err.mean(axis=0)) < err.std(axis=0, ddof=1) / 2), err.mean(axis=0)


def test_straight_driving_does_not_identify_the_stiffness():
    """Straight ahead (δ = 0, noise only on the gyro and accelerometer): not identifiable,
    reported without a value."""
    t = np.arange(0.0, 4.0, 0.02)
    log = log_from_arrays(
        noisy(
            {
                "time": t,
                "speed": np.full(t.size, 10.0),
                "steering_angle": np.zeros(t.size),
                "yaw_rate": np.zeros(t.size),
                "lateral_acceleration": np.zeros(t.size),
            },
            1,
            bias=0.003,
        )
    )
    res = fit_stage("stiffness", [log], SETUP)
    for e in stiffness(res):
        assert not e.identifiable and e.value is None and e.ci_low is None
        assert e.reason
    k = res.estimate("understeer_gradient")
    assert not k.identifiable and k.value is None
    doc = report_dict(run_fit([log], SETUP, fit="stiffness"))
    entry = doc["estimates"]["cornering_stiffness_front_axle"]
    assert entry["identifiable"] is False and entry["value"] is None


def test_held_steering_is_fitted_exactly_with_a_zero_order_hold():
    """Steering held between samples (a digital command), noise-free: --hold zoh is exact
    (1e-6), where a linear hold of the same samples is not."""
    t = T3
    knots = np.random.default_rng(2).uniform(-0.04, 0.04, t.size)
    m, iz, lf, lr, u = V.mass, V.yaw_inertia, V.lf, V.lr, 10.0
    cf, cr = TRUTH
    x, rs, ays = np.zeros(2), [], []
    for k in range(t.size):  # each interval integrated with its held δ

        def f(_t, x, d=knots[k]):
            fyf, fyr = cf * (d - (x[0] + lf * x[1]) / u), -cr * (x[0] - lr * x[1]) / u
            return [(fyf + fyr) / m - u * x[1], (lf * fyf - lr * fyr) / iz]

        fyf, fyr = cf * (knots[k] - (x[0] + lf * x[1]) / u), -cr * (x[0] - lr * x[1]) / u
        rs.append(x[1])
        ays.append((fyf + fyr) / m)
        if k + 1 < t.size:
            x = solve_ivp(f, (t[k], t[k + 1]), x, rtol=1e-12, atol=1e-14).y[:, -1]
    log = log_from_arrays(
        {
            "time": t,
            "speed": np.full(t.size, u),
            "steering_angle": knots,
            "yaw_rate": np.array(rs),
            "lateral_acceleration": np.array(ays),
        }
    )
    zoh = fit_stage("stiffness", [log], SETUP, hold="zoh")
    for e, truth in zip(stiffness(zoh), TRUTH, strict=True):
        assert abs(e.value / truth - 1) < 1e-6
    foh = fit_stage("stiffness", [log], SETUP, hold="foh")
    assert max(abs(e.value / tr - 1) for e, tr in zip(stiffness(foh), TRUTH, strict=True)) > 1e-3


def test_a_varying_speed_is_followed_block_by_block():
    """Speed ramping 8 → 14 m/s over 6 s (blocks of 1 %): stiffnesses within 2 %; σ_r = 0.002
    rad/s, σ_a = 0.02 m/s²."""
    t = np.arange(0.0, 6.0, 0.02)
    d = steering(t, 11)
    speed = lambda tt: 8.0 + tt  # noqa: E731
    r, ay = bicycle(*TRUTH, t, d, speed)
    log = log_from_arrays(
        noisy(
            {
                "time": t,
                "speed": speed(t),
                "steering_angle": d,
                "yaw_rate": r,
                "lateral_acceleration": ay,
            },
            4,
            sr=0.002,
            sa=0.02,
        )
    )
    res = fit_stage("stiffness", [log], SETUP)
    for e, truth in zip(stiffness(res), TRUTH, strict=True):
        assert abs(e.value / truth - 1) < 0.02, e


def test_motor_angle_over_the_gear_ratio_is_the_steering_input():
    base = truth_log()
    sig = {k: v for k, v in base.items() if k != "steering_angle"}
    sig["motor_angle"] = base["steering_angle"] * SETUP.actuator.gear_ratio
    a = fit_stage("stiffness", [log_from_arrays(base)], SETUP)
    b = fit_stage("stiffness", [log_from_arrays(sig)], SETUP)
    for x, y in zip(stiffness(a), stiffness(b), strict=True):
        assert x.value == pytest.approx(y.value, rel=1e-9)


def test_cross_validation_predicts_one_log_from_the_other():
    t = np.arange(0.0, 4.0, 0.02)
    logs = []
    for k, u in enumerate((8.0, 12.0)):
        d = steering(t, 20 + k)
        r, ay = bicycle(*TRUTH, t, d, u)
        logs.append(
            log_from_arrays(
                noisy(
                    {
                        "time": t,
                        "speed": np.full(t.size, u),
                        "steering_angle": d,
                        "yaw_rate": r,
                        "lateral_acceleration": ay,
                    },
                    30 + k,
                ),
                name=f"log{k}.csv",
            )
        )
    res = fit_stage("stiffness", logs, SETUP)
    cv, traces = cross_validate(res, logs, SETUP)
    assert set(cv) == {"log0.csv", "log1.csv"}
    assert cv["log0.csv"]["fitted_on"] == ["log1.csv"]
    for name, entry in cv.items():
        fit = res.fits[name]
        # the other log's model predicts about as well as the log's own fit
        assert entry["nrmse"]["yaw_rate"] < 1.2 * fit.nrmse["yaw_rate"] + 0.01
        assert entry["vaf"]["yaw_rate"] > 98
    assert {t.log for t in traces} == {"log0.csv", "log1.csv"}
    one, _ = cross_validate(res, logs[:1], SETUP)
    assert one == {}


# ------------------------------------------------------------------------ the understeer gradient


def test_the_understeer_gradient_from_a_ramp_steer_matches_the_stiffnesses():
    """A slow ramp steer at 15 m/s (ISO 4138 constant speed): K from δ − l r / V against a_y
    agrees with (m/l)(l_r/C_f − l_f/C_r) of the true stiffnesses; the slope at that speed is
    K + l/V²."""
    t = np.arange(0.0, 20.0, 0.02)
    d = 0.03 * t / 20.0
    r, ay = bicycle(*TRUTH, t, d, 15.0)
    log = log_from_arrays(
        noisy(
            {
                "time": t,
                "speed": np.full(t.size, 15.0),
                "steering_angle": d,
                "yaw_rate": r,
                "lateral_acceleration": ay,
            },
            8,
            sr=0.002,
            sa=0.02,
        )
    )
    est = understeer_from_log(log, SETUP)
    k_true = V.mass / V.wheelbase * (V.lr / TRUTH[0] - V.lf / TRUTH[1])
    g = est.gradient
    assert g.ci_low < k_true < g.ci_high, (g, k_true)
    assert est.slope == pytest.approx(g.value + V.wheelbase / 15.0**2)
    assert est.samples > 500
    straight = log_from_arrays(
        noisy(
            {
                "time": t,
                "speed": np.full(t.size, 15.0),
                "steering_angle": np.zeros(t.size),
                "yaw_rate": np.zeros(t.size),
                "lateral_acceleration": np.zeros(t.size),
            },
            9,
        )
    )
    assert isinstance(understeer_from_log(straight, SETUP), str)


# ------------------------------------------------------------------------ grip and actuator


def test_grip_from_a_run_at_the_limit():
    """A growing sine steer at 12 m/s on μ = 0.8 (Fiala) to 95 % friction use, integrated by
    solve_ivp of the single-track model: μ within 3 % and inside its interval, the stiffnesses
    within 3 %; σ_r = 0.005 rad/s, σ_a = 0.05 m/s²; 3 s at 50 Hz."""
    p = SingleTrackParams.from_bicycle(SETUP.bicycle, friction=0.8)
    t = np.arange(0.0, 3.0, 0.02)

    def delta(tt):
        return 0.09 * np.sin(2 * np.pi * 0.6 * tt) * np.minimum(tt / 1.5, 1.0)

    def rhs(tt, x):
        return derivatives([x[0], x[1], 0, 0, 0, 12.0], [delta(tt), 0.0], p)[:2]

    sol = solve_ivp(
        rhs,
        (0, t[-1]),
        [0.0, 0.0],
        t_eval=t,
        rtol=1e-10,
        atol=1e-12,
        method="DOP853",
        max_step=0.005,
    )
    X = np.column_stack([sol.y[0], sol.y[1], 0 * t, 0 * t, 0 * t, np.full(t.size, 12.0)])
    o = outputs(X, np.column_stack([delta(t), 0 * t]), p)
    assert o.friction_use_front_axle.max() > 0.9
    log = log_from_arrays(
        noisy(
            {
                "time": t,
                "speed": np.full(t.size, 12.0),
                "steering_angle": delta(t),
                "yaw_rate": sol.y[1],
                "lateral_acceleration": o.lateral_acceleration,
            },
            2,
        )
    )
    res = fit_stage("grip", [log], SETUP)
    mu = res.estimate("friction")
    assert mu.identifiable and abs(mu.value / 0.8 - 1) < 0.03 and mu.ci_low < 0.8 < mu.ci_high
    for e in stiffness(res):
        assert abs(e.value / CF0 - 1) < 0.03, e
    # the linear stage on the same log warns that it is at the limit
    lin = fit_stage("stiffness", [log], SETUP)
    assert any("Fiala" in n for n in lin.notes)


def motor_log(step: float, *, band: float, delay: float, seed: int, n: int = 400) -> dict:
    """Voltage held over each step (a digital drive), a dead band and a delay, integrated here
    from eqs. (17)-(18) with the paper's motor; σ_θ = 0.05 rad on the motor angle."""
    a = SETUP.actuator
    R, L, kt, kb, J, b = (
        a.resistance,
        a.inductance,
        a.torque_constant,
        a.back_emf_constant,
        a.rotor_inertia,
        a.viscous_friction,
    )
    g = np.random.default_rng(seed)
    t = np.arange(n) * step
    volts = np.repeat(g.uniform(-12, 12, n // 10 + 1), 10)[:n]
    eff = np.sign(volts) * np.maximum(np.abs(volts) - band, 0.0)

    def v_at(tt):  # the effective voltage, held, delayed
        k = math.floor((tt - delay) / step + 1e-9)
        return eff[min(max(k, 0), n - 1)] if k >= 0 else eff[0]

    def rhs(tt, x):
        i, w, _ = x
        return [(v_at(tt) - R * i - kb * w) / L, (kt * i - b * w) / J, w]

    x, angles = np.zeros(3), []
    edges = sorted(set(np.concatenate([t, t + delay])))
    edges = [e for e in edges if e <= t[-1]]
    out = {0.0: 0.0}
    for a_, b_ in itertools.pairwise(edges):
        x = (
            solve_ivp(rhs, (a_, b_), x, method="DOP853", rtol=1e-10, atol=1e-10).y[:, -1]
            if b_ > a_
            else x
        )
        out[b_] = x[2]
    angles = np.array([out[min(out, key=lambda e, tt=tt: abs(e - tt))] for tt in t])
    return {"time": t, "motor_voltage": volts, "motor_angle": angles + g.normal(0, 0.05, n)}


def test_the_actuator_from_voltage_to_motor_angle():
    """Dead band 0.4 V and delay 2.5 ms (1.25 steps) on the paper's motor at 500 Hz: motor gain
    and time constant within 1 % and inside their intervals, dead band and delay inside theirs;
    the viscous friction and rotor inertia follow."""
    a = SETUP.actuator
    log = log_from_arrays(motor_log(0.002, band=0.4, delay=0.0025, seed=3))
    res = fit_stage("actuator", [log], SETUP, hold="zoh")
    for name, truth in (
        ("motor_gain", a.motor_gain),
        ("mechanical_time_constant", a.mechanical_time_constant),
        ("dead_band", 0.4),
        ("delay", 0.0025),
    ):
        e = res.estimate(name)
        assert e.identifiable and e.ci_low <= truth <= e.ci_high, (e, truth)
    assert abs(res.estimate("motor_gain").value / a.motor_gain - 1) < 0.01
    assert (
        abs(res.estimate("mechanical_time_constant").value / a.mechanical_time_constant - 1) < 0.01
    )
    j = res.estimate("rotor_inertia")
    assert j.identifiable and j.ci_low < a.rotor_inertia < j.ci_high
    b = res.estimate("viscous_friction")
    assert b.interval == "delta method"


def test_each_stage_takes_its_input_as_its_kind_is_by_default():
    """Without --hold the motor voltage (a drive's command) is held over each sample and the
    steering angle (a measured signal) is linear between samples; --hold sets both."""
    motor = log_from_arrays(motor_log(0.002, band=0.0, delay=0.0, seed=4, n=200))
    rep = run_fit([motor], SETUP, fit="actuator", validate=False)
    assert rep.stages["actuator"].hold == "zoh"
    assert report_dict(rep)["inputs"]["hold"] == {"actuator": "zoh"}
    e = rep.estimates["motor_gain"]
    assert e.ci_low < SETUP.actuator.motor_gain < e.ci_high
    drive = log_from_arrays(truth_log())
    assert run_fit([drive], SETUP, fit="stiffness").stages["stiffness"].hold == "foh"
    assert run_fit([drive], SETUP, fit="stiffness", hold="zoh").stages["stiffness"].hold == "zoh"


# ------------------------------------------------------------------------ logs


def test_a_log_written_as_simulate_writes_it_reads_back(tmp_path):
    """Every column ``simulate --csv`` writes is accepted, a BOM too, and the hash is the
    file's bytes'."""
    ka = hc.inner_gain_critical(SETUP.actuator)
    run = hc.simulate(
        hc.Scenario(
            setup=SETUP,
            speed=4.0,
            duration=0.5,
            step=0.01,
            controller=hc.CascadedP(kp=0.8, inner_gain=ka),
        )
    )
    path = run.to_csv(tmp_path / "run.csv")
    text = path.read_text(encoding="utf-8")
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + text.encode())
    for p in (path, bom):
        log = read_log(p, speed=4.0)
        assert log.sha256 == hashlib.sha256(p.read_bytes()).hexdigest()
        assert {
            "steering_angle",
            "motor_angle",
            "yaw_rate",
            "lateral_acceleration",
            "heading",
            "motor_voltage",
            "motor_current",
            "speed",
        } <= set(log.columns)
        seg = log.segments[0]
        assert np.array_equal(seg.signals["yaw_rate"], run.yaw_rate)
        assert not log.warnings
    with pytest.raises(AttributeError):
        log.sha256 = "x"  # immutable


def test_a_column_mapping_with_units(tmp_path):
    t = np.arange(0.0, 1.0, 0.01)
    path = write_csv(
        tmp_path / "m.csv",
        {
            "t_ms": t * 1000,
            "v_kmh": np.full(t.size, 36.0),
            "delta_deg": np.full(t.size, 2.0),
            "gyro_z": np.full(t.size, 5.0),
        },
    )
    m = parse_columns(
        "time=t_ms:ms, speed=v_kmh:km/h, steering_angle=delta_deg:deg,yaw_rate=gyro_z:deg/s"
    )
    log = read_log(path, columns=m)
    seg = log.segments[0]
    assert seg.time[-1] == pytest.approx(0.99)
    assert seg.signals["speed"][0] == pytest.approx(10.0)
    assert seg.signals["steering_angle"][0] == pytest.approx(2 * DEG)
    assert seg.signals["yaw_rate"][0] == pytest.approx(5 * DEG)
    assert log.columns["yaw_rate"] == "gyro_z" and log.units["yaw_rate"] == "deg/s"
    for bad, what in (
        ("yaw=gyro_z", "unknown signal"),
        ("yaw_rate=gyro_z:rpm", "unit"),
        ("yaw_rate", "signal=column"),
        ("yaw_rate=a,yaw_rate=b", "twice"),
        ("yaw_rate=a,speed=a", "both"),
    ):
        with pytest.raises(LogError, match=what):
            parse_columns(bad)


def test_defects_are_handled_with_one_warning_each():
    """NaN samples are not used, a gap splits the log, irregular steps are resampled, a
    clipped gyro is excluded; the fit still recovers the stiffness."""
    base = truth_log()
    t = base["time"].copy()
    sig = noisy(base, 5)
    sig["lateral_acceleration"][10:13] = np.nan  # NaN samples (an output)
    sig["steering_angle"] = sig["steering_angle"].copy()
    sig["steering_angle"][70] = np.nan  # an input: splits the stretch there
    peak = np.abs(sig["yaw_rate"]).max()
    k = int(np.argmax(np.abs(sig["yaw_rate"])))
    clip = np.sign(sig["yaw_rate"][k]) * 0.9 * peak
    over = np.sign(sig["yaw_rate"]) * sig["yaw_rate"] > 0.9 * peak
    sig["yaw_rate"] = np.where(
        over & (np.sign(sig["yaw_rate"]) == np.sign(clip)), clip, sig["yaw_rate"]
    )
    log = log_from_arrays(sig)
    text = " | ".join(log.warnings)
    assert "lateral_acceleration" in text and "not used" in text
    assert "clipped" in text and "yaw_rate" in text
    res = fit_stage("stiffness", [log], SETUP)
    for e, truth in zip(stiffness(res), TRUTH, strict=True):
        assert abs(e.value - truth) < 3 * e.std, (e, truth)  # as a clean log's, at 99.7 %
    # a gap of 5 samples: two segments
    keep = np.ones(t.size, bool)
    keep[60:65] = False
    gap = log_from_arrays({k_: v[keep] for k_, v in sig.items()})
    assert len(gap.segments) == 2 and "gap" in " ".join(gap.warnings)
    # jittered times: resampled onto the median step
    jit = dict(sig)
    jit["time"] = t + np.random.default_rng(1).uniform(-0.002, 0.002, t.size)
    rs = log_from_arrays(jit)
    assert rs.resampled and "irregular" in " ".join(rs.warnings)
    assert np.allclose(np.diff(rs.segments[0].time), rs.step)


def test_a_log_without_the_stage_columns_is_refused():
    t = np.arange(0.0, 1.0, 0.01)
    log = log_from_arrays(
        {
            "time": t,
            "speed": np.full(t.size, 5.0),
            "steering_angle": np.zeros(t.size),
            "yaw_rate": np.zeros(t.size),
        }
    )
    with pytest.raises(FitError, match="motor_voltage_V"):
        fit_stage("actuator", [log], SETUP)
    slow = log_from_arrays(
        {
            "time": t,
            "speed": np.full(t.size, 0.5),
            "steering_angle": np.zeros(t.size),
            "yaw_rate": np.zeros(t.size),
        }
    )
    with pytest.raises(FitError, match="no usable data"):
        fit_stage("stiffness", [slow], SETUP)


# ------------------------------------------------------------------------ into the design


def test_the_fitted_vehicle_file_loads_and_carries_its_provenance(tmp_path):
    base = truth_log()
    log = log_from_arrays(noisy(base, 2, bias=0.01), name="drive.csv")
    rep = run_fit([log], SETUP, fit="stiffness")
    text, replaced = fitted_vehicle_text(SETUP, None, rep.estimates, [log], fit="stiffness")
    assert log.sha256 in text and "[tires] front_axle" in replaced
    path = tmp_path / "vehicle.toml"
    path.write_text(text, encoding="utf-8")
    fitted = hc.load_setup(path)
    cf, cr = fitted.axle_stiffness
    assert cf == rep.estimates["cornering_stiffness_front_axle"].value
    assert cr == rep.estimates["cornering_stiffness_rear_axle"].value
    assert fitted.vehicle == SETUP.vehicle and fitted.actuator == SETUP.actuator
    # a fitted μ is written as [tires] friction and read back as the tires' friction
    from headingctl.fit.estimate import Estimate

    mu = Estimate(
        field="friction",
        value=0.7,
        ci_low=0.68,
        ci_high=0.72,
        unit="-",
        identifiable=True,
        stage="grip",
    )
    text2, replaced2 = fitted_vehicle_text(
        SETUP, None, {**rep.estimates, "friction": mu}, [log], fit="all"
    )
    assert "[tires] friction" in replaced2
    path.write_text(text2, encoding="utf-8")
    assert hc.load_setup(path).tires.friction == 0.7


def test_cases_from_a_fit(tmp_path):
    import json

    from headingctl.design.robust import cases_from_fit
    from headingctl.errors import HeadingctlError

    log = log_from_arrays(noisy(truth_log(), 4), name="drive.csv")
    rep = run_fit([log], SETUP, fit="stiffness")
    doc = report_dict(rep)
    p = tmp_path / "fit.json"
    p.write_text(json.dumps(doc), encoding="utf-8")
    text, _ = fitted_vehicle_text(SETUP, None, rep.estimates, [log], fit="stiffness")
    (tmp_path / "vehicle.toml").write_text(text, encoding="utf-8")
    fitted = hc.load_setup(tmp_path / "vehicle.toml")
    cases = cases_from_fit(p, fitted, samples=3, seed=1)
    e = rep.estimates["cornering_stiffness_front_axle"]
    assert cases.front_stiffness == pytest.approx(
        max(e.value - e.ci_low, e.ci_high - e.value) / e.value
    )
    assert cases.mass == 0.10 and cases.source == str(p) and cases.samples == 3
    f = cases.factors()
    cf = fitted.axle_stiffness[0]
    assert (f[:, 0] * cf).min() == pytest.approx(e.ci_low, rel=1e-9) or (
        f[:, 0] * cf
    ).max() == pytest.approx(e.ci_high, rel=1e-9)
    with pytest.raises(HeadingctlError, match="give the fitted vehicle"):
        cases_from_fit(p, SETUP)
    doc["estimates"]["cornering_stiffness_rear_axle"].update(identifiable=False, value=None)
    p.write_text(json.dumps(doc), encoding="utf-8")
    with pytest.raises(HeadingctlError, match="not identifiable"):
        cases_from_fit(p, fitted)
    p.write_text("{", encoding="utf-8")
    with pytest.raises(HeadingctlError, match="malformed JSON"):
        cases_from_fit(p, fitted)
    p.write_text(json.dumps({"estimates": {}}), encoding="utf-8")
    with pytest.raises(HeadingctlError, match="missing"):
        cases_from_fit(p, fitted)


def test_predict_holds_the_vehicle_and_fits_only_the_logs_nuisance():
    base = truth_log()
    a = log_from_arrays(noisy(base, 1, bias=0.01), name="a")
    b = log_from_arrays(noisy(base, 2, bias=-0.02), name="b")
    res = fit_stage("stiffness", [a], SETUP)
    fits, _ = predict(res, [b], SETUP)
    gb = fits["b"].biases["gyro_bias"]
    assert abs(gb.value + 0.02) < 0.003  # the other log's own bias, found on it

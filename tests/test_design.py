"""Design to a spec, against the time-optimal bound; robustness; gain schedules; CLI."""

from __future__ import annotations

import io
import json
import math
import re
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from headingctl.analysis.metrics import step_metrics
from headingctl.cli import main
from headingctl.control import CascadedP
from headingctl.design import (
    Cases,
    DesignSpec,
    GainSchedule,
    ScheduleWarning,
    build_schedule,
    design_at,
    load_schedule,
    setup_time_optimal_bound,
)
from headingctl.design.schedule import largest_reversal
from headingctl.design.search import (
    CONTINUITY_RESOLUTION,
    CONTINUITY_TOLERANCE,
    ROBUST_NOTE_SHARE,
    combined_robustness_note,
)
from headingctl.errors import ParameterError
from headingctl.numfmt import gain
from headingctl.paper import paper_setup
from headingctl.paramfile import load_setup
from headingctl.params import LoopParams
from headingctl.sim import Reference, Scenario, simulate
from headingctl.sim.batch import simulate_batch
from headingctl.units import DEG

from .tolerances import OVERSHOOT_ATOL

PAPER = paper_setup()
SPEEDS = (4.0, 10.0, 20.0)
# The bound is the exact optimum over steering rates held for dt = 5 ms; the continuous
# optimum can be lower by up to 2 dt (see tests/test_bound.py), so a controller may come
# that close below it, but no closer.
BOUND_TOL = 2 * 5e-3


@pytest.fixture(scope="module")
def designs():
    return {(s, v): design_at(PAPER, v, structure=s) for s in ("p", "p-yawrate") for v in SPEEDS}


@pytest.fixture(scope="module")
def bounds():
    return {v: setup_time_optimal_bound(PAPER, v) for v in SPEEDS}


def _rerun(speed, kp, yaw_rate_gain, inner_gain):
    """Gains on the single-scenario engine, independently of the search."""
    ctrl = CascadedP(kp=kp, inner_gain=inner_gain, yaw_rate_gain=yaw_rate_gain)
    r = simulate(
        Scenario(
            setup=PAPER,
            speed=speed,
            controller=ctrl,
            reference=Reference.step(20 * DEG),
            duration=5.0,
            step=1e-3,
        )
    )
    return step_metrics(r)


@pytest.mark.parametrize("structure", ["p", "p-yawrate"])
@pytest.mark.parametrize("speed", SPEEDS)
def test_designs_meet_their_spec_in_simulation(designs, structure, speed):
    d = designs[(structure, speed)]
    m = _rerun(d.speed, d.kp, d.yaw_rate_gain, d.inner_gain)
    assert d.meets_spec and m.stable and m.settled
    assert m.overshoot_percent <= 2.0 + OVERSHOOT_ATOL  # rerun on another engine
    assert m.settling_time == pytest.approx(d.settling_time, abs=1e-9)
    # nothing beats the bound (beyond its own resolution)
    assert d.settling_time >= d.time_optimal_bound - BOUND_TOL


@pytest.mark.parametrize("speed", SPEEDS)
def test_p_yawrate_design_is_within_15_percent_of_the_time_optimal_bound(designs, speed):
    d = designs[("p-yawrate", speed)]
    assert d.overshoot_percent <= 2.0
    assert d.bound_ratio <= 1.15


def test_yaw_rate_feedback_is_never_slower_than_p(designs):
    # P is the special case K_r = 0 of P + yaw rate, whose search box contains it
    # (lead time 0), so its best settling time cannot be worse beyond the grid resolution
    for v in SPEEDS:
        assert designs[("p-yawrate", v)].settling_time <= designs[("p", v)].settling_time + 0.02


@settings(max_examples=25)
@given(
    speed=st.sampled_from(SPEEDS),
    log_kp=st.floats(-2.0, 2.0),
    lead=st.floats(0.0, 1.5),
    log_ka=st.floats(-0.5, 1.9),
)
def test_no_simulated_controller_beats_the_bound(bounds, speed, log_kp, lead, log_ka):
    kp = 10.0**log_kp
    res = simulate_batch(
        LoopParams.from_setup(PAPER, np.array([speed])),
        kp=kp,
        yaw_rate_gain=kp * lead,
        inner_gain=10.0**log_ka,
    )
    m = res.metrics
    if m["settled"][0] and m["stable"][0]:
        assert m["settling_time"][0] >= bounds[speed].time - BOUND_TOL


def test_random_gain_batch_never_beats_the_bound(bounds):
    rng = np.random.default_rng(7)
    n = 3000
    v = rng.choice(SPEEDS, n)
    kp = 10.0 ** rng.uniform(-2, 2, n)
    res = simulate_batch(
        LoopParams.from_setup(PAPER, v),
        kp=kp,
        yaw_rate_gain=kp * rng.uniform(0, 1.5, n),
        inner_gain=10.0 ** rng.uniform(-0.5, 1.9, n),
    )
    m = res.metrics
    ok = m["settled"] & m["stable"]
    assert ok.sum() > 100  # the test says something
    b = np.array([bounds[x].time for x in v])
    assert np.all(m["settling_time"][ok] >= b[ok] - BOUND_TOL)


@pytest.fixture(scope="module")
def robust_designs():
    return {
        v: design_at(PAPER, v, structure="p-yawrate", robust=True, robust_cases=Cases(samples=100))
        for v in SPEEDS
    }


@pytest.mark.parametrize("speed", SPEEDS)
def test_robust_design_keeps_every_case_stable_and_within_5_percent(robust_designs, speed):
    d = robust_designs[speed]
    r = d.robust
    assert r.cases == 1 + 16 + 100
    assert r.share_stable == 1.0
    assert r.worst_overshoot_percent <= 5.0
    assert math.isfinite(r.worst_settling_time)
    # an independent check of one corner: front stiffness +30 %, rear −30 %, mass and inertia +10 %
    b = PAPER.bicycle
    p = LoopParams.from_setup(
        PAPER,
        np.array([speed]),
        cornering_stiffness_front_axle=b.cornering_stiffness_front_axle * 1.3,
        cornering_stiffness_rear_axle=b.cornering_stiffness_rear_axle * 0.7,
        mass=b.mass * 1.1,
        yaw_inertia=b.yaw_inertia * 1.1,
    )
    one = simulate_batch(p, kp=d.kp, yaw_rate_gain=d.yaw_rate_gain, inner_gain=d.inner_gain)
    assert one.metrics["stable"][0]
    assert one.metrics["overshoot_percent"][0] <= r.worst_overshoot_percent + 1e-9


def test_robust_summary_is_deterministic_and_seeded():
    kw = dict(kp=0.9, yaw_rate_gain=0.2, inner_gain=1.6345, spec=DesignSpec())
    from headingctl.design import evaluate

    a = evaluate(PAPER, 10.0, cases=Cases(samples=20, seed=3), **kw)
    b = evaluate(PAPER, 10.0, cases=Cases(samples=20, seed=3), **kw)
    c = evaluate(PAPER, 10.0, cases=Cases(samples=20, seed=4), **kw)
    assert a == b
    assert a.cases == c.cases == 37
    assert (
        Cases(samples=20, seed=3).factors().tolist() != Cases(samples=20, seed=4).factors().tolist()
    )


def test_cases_cover_the_corners_and_stay_in_the_box():
    f = Cases(samples=500).factors()
    r = Cases().half_widths
    assert np.all(np.abs(f - 1.0) <= r + 1e-15)
    assert np.allclose(f[0], 1.0)
    corners = {tuple(np.sign(x - 1.0)) for x in f[1:17]}
    assert len(corners) == 16


def test_robust_design_says_plainly_when_no_gain_meets_the_spec():
    # ±90 % stiffness at 20 m/s: some corners are far above their critical speed (rear
    # stiffness ×0.1), where no P gain holds the heading
    d = design_at(
        PAPER,
        20.0,
        structure="p",
        robust=True,
        spec=DesignSpec(overshoot_percent=0.5),
        robust_cases=Cases(samples=8, front_stiffness=0.9, rear_stiffness=0.9),
    )
    assert not d.meets_spec
    assert d.robust.share_meeting_spec < 1.0
    assert "no p gains meet the 0.5 % overshoot spec" in d.note


@pytest.fixture(scope="module")
def coarse_schedule():
    """Three design speeds: too coarse, so designs are added between them."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ScheduleWarning)
        sched, ds = build_schedule(PAPER, [4.0, 10.0, 20.0], structure="p-yawrate")
    return sched, ds, [w for w in caught if issubclass(w.category, ScheduleWarning)]


def test_schedule_checks_its_midpoints_and_adds_designs_where_they_fail(coarse_schedule):
    sched, ds, caught = coarse_schedule
    check = sched.info["midpoint_check"]
    assert sched.info["added_design_speeds"] == len(ds) - 3 > 0
    assert list(sched.speeds) == sorted(d.speed for d in ds)
    # the check is what an independent run of the interpolated gains gives
    for v, os_, ok in zip(
        check["speed_m_s"], check["overshoot_percent"], check["meets_spec"], strict=True
    ):
        kp, kr = sched.gains_at(v)
        m = _rerun(v, kp, kr, sched.inner_gain)
        assert m.overshoot_percent == pytest.approx(os_, abs=OVERSHOOT_ATOL)
        assert ok == (m.settled and m.overshoot_percent <= 2.0 + OVERSHOOT_ATOL)
    # a warning names exactly the midpoints that still miss the spec
    missing = [v for v, ok in zip(check["speed_m_s"], check["meets_spec"], strict=True) if not ok]
    assert bool(caught) == bool(missing)
    for v in missing:
        assert f"{v:.4g} m/s" in str(caught[0].message)


def test_schedule_round_trips_and_interpolates(tmp_path, coarse_schedule):
    sched, ds, _ = coarse_schedule
    path = sched.save(tmp_path / "s.toml")
    back = load_schedule(path)
    np.testing.assert_array_equal(back.speeds, sched.speeds)
    np.testing.assert_array_equal(back.kp, sched.kp)
    np.testing.assert_array_equal(back.yaw_rate_gain, sched.yaw_rate_gain)
    assert back.inner_gain == sched.inner_gain
    for d in ds:  # at the nodes the schedule gives the designs' gains
        kp, kr = back.gains_at(d.speed)
        assert kp == pytest.approx(d.kp, rel=1e-12) and kr == pytest.approx(
            d.yaw_rate_gain, abs=1e-12
        )
    v = back.speeds  # log-linear between nodes
    x = 0.5 * (v[0] + v[1])
    kp_mid, _ = back.gains_at(float(x))
    assert kp_mid == pytest.approx(math.sqrt(back.kp[0] * back.kp[1]), rel=1e-12)
    with pytest.raises(ParameterError, match="range"):
        back.gains_at(25.0)
    with pytest.raises(ParameterError, match="does not exist"):
        sched.save(path)


def test_schedule_warns_at_or_above_the_critical_speed():
    from headingctl.errors import CriticalSpeedWarning

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ScheduleWarning)
        with pytest.warns(CriticalSpeedWarning, match="critical speed"):
            build_schedule(
                PAPER, [20.0, 28.0], structure="p-yawrate", spec=DesignSpec(duration=3.0)
            )


def test_schedule_validates_its_points():
    with pytest.raises(ParameterError, match="increasing"):
        GainSchedule(
            speeds=np.array([4.0, 2.0]),
            kp=np.array([1.0, 1.0]),
            yaw_rate_gain=np.zeros(2),
            inner_gain=1.0,
            structure="p",
            meets_spec=np.ones(2, bool),
            settling_time=np.zeros(2),
            time_optimal_bound=np.zeros(2),
            overshoot_percent=np.zeros(2),
            critical_speed=None,
            info={},
        )


def test_bad_design_input_names_the_field():
    with pytest.raises(ParameterError, match="structure"):
        design_at(PAPER, 10.0, structure="pid")
    with pytest.raises(ParameterError, match="overshoot_percent"):
        DesignSpec(overshoot_percent=-1.0)
    with pytest.raises(ParameterError, match="speed"):
        design_at(PAPER, -3.0)


# --- CLI -------------------------------------------------------------------------------

JSON_KEYS = {
    "speed",
    "kp",
    "yaw_rate_gain",
    "inner_gain",
    "settling_time",
    "overshoot_percent",
    "peak_steering_angle",
    "peak_steering_rate",
    "time_optimal_bound",
    "bound_ratio",
    "robust",
    "robustness_note",
}


def test_cli_design_json_has_the_documented_keys(capsys):
    assert main(["design", "--friction", "none", "--speeds", "4", "10", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert [d["speed"] for d in doc["designs"]] == [4.0, 10.0]
    for d in doc["designs"]:
        assert set(d) >= JSON_KEYS
        assert {"worst_settling_time", "worst_overshoot_percent", "share_meeting_spec"} <= set(
            d["robust"]
        )
        assert d["overshoot_percent"] <= 2.0
    assert doc["inputs"]["version"]


def test_cli_design_out_writes_the_page_and_refuses_to_overwrite(tmp_path, capsys):
    out = tmp_path / "d"
    assert (
        main(
            [
                "design",
                "--friction",
                "none",
                "--speeds",
                "10",
                "--structure",
                "p",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    names = {p.name for p in out.iterdir()}
    assert {
        "design.html",
        "designs.json",
        "responses.png",
        "poles_vs_speed.png",
        "root_locus_10mps.png",
        "bode_10mps.png",
    } <= names
    html = (out / "design.html").read_text()
    assert "time-optimal bound" in html and "data:image/png;base64" in html
    capsys.readouterr()
    assert main(["design", "--speeds", "10", "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err


def test_cli_schedule_then_simulate_with_it(tmp_path, capsys):
    out = tmp_path / "s.toml"
    assert (
        main(
            [
                "schedule",
                "--friction",
                "none",
                "--speed-range",
                "4:12",
                "--points",
                "3",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    sched = load_schedule(out)
    capsys.readouterr()
    assert main(["simulate", "--speed", "8", "--schedule", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    kp, kr = sched.gains_at(8.0)
    assert doc["inputs"]["controller"]["kp"] == pytest.approx(kp)
    assert doc["inputs"]["controller"]["yaw_rate_gain"] == pytest.approx(kr)
    assert main(["simulate", "--speed", "30", "--schedule", str(out)]) == 2
    assert "range" in capsys.readouterr().err
    assert main(["simulate", "--speed", "8", "--schedule", str(out), "--kp", "1"]) == 2
    assert main(["schedule", "--speed-range", "4:12", "--points", "3", "--out", str(out)]) == 2


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["schedule", "--speed-range", "25:2"], "LOW < HIGH"),
        (["schedule", "--speed-range", "abc"], "LOW:HIGH"),
        (["schedule", "--points", "1"], "--points"),
        (["design", "--speeds", "10", "--overshoot", "-2"], "--overshoot = -2.0"),
        (["design", "--speeds", "0.1"], "--speeds = 0.1"),
        (["design", "--speeds", "10", "--samples", "-1"], "--samples"),
        (["design", "--speeds", "10", "--inner-gain", "500"], "stable range"),
        (
            ["design", "--speeds", "10", "--inner-damping", "0.7", "--inner-gain", "2"],
            "at most one",
        ),
        (["simulate", "--speed", "10"], "--kp"),
    ],
)
def test_cli_bad_input_is_one_line(argv, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "Traceback" not in err and len(err.splitlines()) == 1


def test_example_schedule_is_a_valid_verified_schedule():
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "examples" / "paper-vehicle-schedule.toml"
    sched = load_schedule(path)
    assert sched.speeds[0] == 2.0 and sched.speeds[-1] == 25.0
    assert sched.meets_spec.all()
    assert all(sched.info["midpoint_check"]["meets_spec"])
    kp, kr = sched.gains_at(12.0)
    assert kp > 0 and kr >= 0


def test_cli_design_on_the_kinematic_plant(tmp_path, capsys):
    # kinematic plant + motor: the bound is the kinematic one, and the design meets its spec
    assert (
        main(
            [
                "design",
                "--friction",
                "none",
                "--speeds",
                "10",
                "--plant",
                "kinematic",
                "--json",
                "--out",
                str(tmp_path / "k"),
            ]
        )
        == 0
    )
    d = json.loads(capsys.readouterr().out)["designs"][0]
    b = setup_time_optimal_bound(PAPER, 10.0, plant="kinematic")
    assert d["time_optimal_bound"] == pytest.approx(b.time)
    assert d["overshoot_percent"] <= 2.0 and d["meets_spec"]
    assert d["settling_time"] >= b.time - BOUND_TOL


# --- continuity of schedules, robustness notes, progress --------------------------------

UTILITY = Path(__file__).resolve().parent / "data" / "utility-vehicle.toml"


@pytest.fixture(scope="module")
def utility_schedule():
    """The schedule that once zig-zagged: 7 designs over 2-17 m/s on a small vehicle."""
    setup = load_setup(UTILITY)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ScheduleWarning)
        sched, ds = build_schedule(setup, np.linspace(2.0, 17.0, 7), structure="p-yawrate")
    return setup, sched, ds


def test_largest_reversal_measures_zig_zags():
    assert largest_reversal([3.0, 2.0, 2.0, 1.0]) == 0.0  # monotone
    assert largest_reversal([0.0, 1.0, 0.5, 2.0]) == pytest.approx(0.5)  # a fall of 0.5
    assert largest_reversal([0.0, 3.0, 1.0]) == pytest.approx(2.0)  # rise 3, fall 2
    assert largest_reversal([2.0, 0.0, 0.5, -1.0]) == pytest.approx(0.5)  # a trough
    assert largest_reversal([1.0]) == 0.0


def test_utility_vehicle_schedule_is_smooth_and_every_design_near_best(utility_schedule):
    setup, sched, ds = utility_schedule
    # The rule (search.CONTINUITY_*): K_p changes only when the previous K_p has no design
    # within 1 % of the best settling time, and then to the nearest K_p that has one, found
    # by bisection to CONTINUITY_RESOLUTION decades. While the range of near-equal K_p moves
    # monotonically with speed, log K_p can therefore go back on itself by at most that.
    assert largest_reversal(np.log10(sched.kp)) <= CONTINUITY_RESOLUTION
    assert all(d.meets_spec for d in ds)
    assert all(sched.info["midpoint_check"]["meets_spec"])
    for d in ds:
        # near-equal: within the tolerance of the best that the search finds on its own
        free = design_at(setup, d.speed, structure="p-yawrate")
        limit = free.settling_time + max(2e-3, CONTINUITY_TOLERANCE * free.settling_time)
        assert d.settling_time <= limit + 1e-9, d.speed
        assert d.overshoot_percent <= 2.0
        # and it is verified independently, on the single-scenario engine
        ctrl = CascadedP(kp=d.kp, inner_gain=d.inner_gain, yaw_rate_gain=d.yaw_rate_gain)
        m = step_metrics(
            simulate(
                Scenario(
                    setup=setup, speed=d.speed, controller=ctrl, reference=Reference.step(20 * DEG)
                )
            )
        )
        assert m.settled and m.overshoot_percent <= 2.0 + OVERSHOOT_ATOL


def test_previous_gains_that_are_still_near_best_are_kept():
    d = design_at(PAPER, 10.0, structure="p-yawrate")
    again = design_at(PAPER, 10.0, structure="p-yawrate", prefer=(d.kp, d.yaw_rate_gain))
    assert (again.kp, again.yaw_rate_gain) == (d.kp, d.yaw_rate_gain)


def test_schedule_figure_shows_the_gains_against_speed(coarse_schedule):
    from headingctl.plots import schedule_figure

    sched, _, _ = coarse_schedule
    fig = schedule_figure(sched)
    ax_k, ax_r, ax_t = fig.axes
    assert ax_k.get_yscale() == "log" and "K_p" in ax_k.get_ylabel()
    assert "K_r" in ax_r.get_ylabel() and "settling" in ax_t.get_ylabel()
    assert ax_t.get_xlabel() == "speed [m/s]"
    # the design points are drawn at the schedule's speeds and gains
    pts = next(ln for ln in ax_k.get_lines() if ln.get_label() == "design speeds")
    np.testing.assert_allclose(pts.get_xdata(), sched.speeds[sched.meets_spec])
    np.testing.assert_allclose(pts.get_ydata(), sched.kp[sched.meets_spec])


def test_cli_schedule_prints_the_gains_and_writes_the_figure(tmp_path, capsys):
    out, png = tmp_path / "s.toml", tmp_path / "s.png"
    assert (
        main(
            [
                "schedule",
                "--friction",
                "none",
                "--speed-range",
                "8:12",
                "--points",
                "2",
                "--structure",
                "p",
                "--out",
                str(out),
                "--plot",
                str(png),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    sched = load_schedule(out)
    assert png.stat().st_size > 10_000
    for v, kp in zip(sched.speeds, sched.kp, strict=True):
        assert re.search(rf"^\s*{v:g}\s+{re.escape(gain(kp))}\s", text, re.MULTILINE), text


def test_nominal_design_that_few_cases_meet_says_so():
    # the paper's vehicle: its nominal P + yaw-rate design at 10 m/s sits on the 2 %
    # overshoot limit, so about half of the ±30 % stiffness cases overshoot it
    d = design_at(PAPER, 10.0, robust_cases=Cases(samples=40))
    assert d.robust.share_meeting_spec < ROBUST_NOTE_SHARE
    assert f"{100 * d.robust.share_meeting_spec:.0f} %" in d.robustness_note
    assert "--robust" in d.robustness_note and "90 %" in d.robustness_note
    assert d.as_dict()["robustness_note"] == d.robustness_note
    # a design without robustness figures has no note; one note covers several designs
    assert design_at(PAPER, 10.0).robustness_note == ""
    assert combined_robustness_note([d, design_at(PAPER, 4.0)]) == d.robustness_note


def test_cli_design_notes_low_robustness_once_in_text_json_and_page(tmp_path, capsys):
    out = tmp_path / "d"
    assert (
        main(
            [
                "design",
                "--friction",
                "none",
                "--speeds",
                "4",
                "10",
                "--samples",
                "8",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    notes = [ln for ln in text.splitlines() if "--robust chooses" in ln]
    assert len(notes) == 1 and "at 4 and 10 m/s" in notes[0]
    page = (out / "design.html").read_text()
    assert "--robust chooses the gains for the worst case" in page
    doc = json.loads((out / "designs.json").read_text())
    assert all("--robust" in d["robustness_note"] for d in doc["designs"])


class _TTY(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.mark.parametrize(
    "argv, bar",
    [
        (
            [
                "design",
                "--friction",
                "none",
                "--speeds",
                "10",
                "--structure",
                "p",
                "--samples",
                "0",
            ],
            "design",
        ),
        (
            [
                "schedule",
                "--friction",
                "none",
                "--speed-range",
                "8:10",
                "--points",
                "2",
                "--structure",
                "p",
            ],
            "schedule",
        ),
    ],
)
def test_progress_bar_on_a_terminal_only_and_never_with_json(
    argv, bar, tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    runs = [("tty", _TTY(), argv)]
    runs.append(("pipe", io.StringIO(), [*argv, "--overwrite"] if bar == "schedule" else argv))
    if bar == "design":
        runs.append(("tty --json", _TTY(), [*argv, "--json"]))
    seen = {}
    for name, err, args in runs:
        monkeypatch.setattr(sys, "stderr", err)
        assert main(args) == 0
        seen[name] = err.getvalue()
    capsys.readouterr()
    assert f"{bar}:" in seen["tty"] and "\r" in seen["tty"]  # tqdm redraws in place
    assert f"{bar}:" not in seen["pipe"]
    if bar == "design":
        assert f"{bar}:" not in seen["tty --json"]


def test_gains_print_to_four_significant_figures_in_figures():
    from headingctl.plots import bode_figure, root_locus_figure

    fig = bode_figure(PAPER, 10.0, kp=1.2113456, yaw_rate_gain=0.670008)
    title = fig.axes[0].get_title()
    assert "K_p = 1.211," in title and "K_r = 0.67 s" in title and "0.670008" not in title
    fig = root_locus_figure(
        PAPER, 10.0, kp_range=(0.1, 10.0), yaw_rate_gain=0.670008, mark_kp=1.2113456, points=20
    )
    assert "K_r = 0.67 s" in fig.get_suptitle() and "0.670008" not in fig.get_suptitle()


@pytest.mark.parametrize(
    "speed, kp, kr", [(4.0, 0.9984, 0.00195), (10.0, 1.211, 0.2193), (20.0, 0.7049, 0.1698)]
)
def test_bode_margin_labels_sit_clear_of_the_curves(speed, kp, kr):
    from matplotlib.text import Text

    from headingctl.plots import bode_figure

    fig = bode_figure(PAPER, speed, kp=kp, yaw_rate_gain=kr)
    fig.canvas.draw()  # places the annotations' text where it is drawn
    renderer = fig.canvas.get_renderer()
    labelled = 0
    for ax in fig.axes:
        for t in ax.texts:
            if not t.get_text().startswith(("GM =", "PM =")):
                continue
            labelled += 1
            box = Text.get_window_extent(t, renderer)  # the text alone, not its arrow
            for line in ax.get_lines():  # the response, the 0 dB / -180° lines, the margins
                x, y = line.get_xdata(), line.get_ydata()
                if len(x) < 2:
                    continue
                xs = (
                    np.geomspace(min(x), max(x), 2000)
                    if min(x) > 0
                    else np.linspace(min(x), max(x), 2000)
                )
                pts = ax.transData.transform(
                    np.column_stack(
                        [
                            xs,
                            np.interp(np.log(xs), np.log(x), y)
                            if min(x) > 0
                            else np.interp(xs, x, y),
                        ]
                    )
                )
                inside = (
                    (pts[:, 0] > box.x0)
                    & (pts[:, 0] < box.x1)
                    & (pts[:, 1] > box.y0)
                    & (pts[:, 1] < box.y1)
                )
                assert not inside.any(), (t.get_text(), line.get_label())
    assert labelled == 2


def test_design_page_tables_scroll_instead_of_being_cut_off(tmp_path):
    out = tmp_path / "d"
    assert (
        main(
            [
                "design",
                "--friction",
                "none",
                "--speeds",
                "10",
                "--structure",
                "p",
                "--samples",
                "4",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    page = (out / "design.html").read_text()
    assert "name='viewport'" in page
    assert re.search(r"\.wide\{overflow-x:auto", page)
    designs_table = page.split("<h2>Designs</h2>", 1)[1]
    assert designs_table.startswith("<div class='wide'><table")

"""Tuning a tracker: the declared gains, the search, the grip limit (headingctl.tuning).

Short courses (a sine of two 20 m wavelengths at 5 m/s) and small grids keep each search to
a dozen or two runs of a few tenths of a second.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import ClassVar

import pytest

from headingctl.control import CascadedP, inner_gain_critical
from headingctl.errors import HeadingctlError, ParameterError
from headingctl.follow import GRIP_LIMIT_USE, follow
from headingctl.paper import paper_setup
from headingctl.paths import wrap_angle
from headingctl.trackers import TRACKERS, Described, TrackerCommand, param
from headingctl.tuning import grip_check, tune_tracker, tuned_options
from headingctl.units import GRAVITY

SETUP = paper_setup()
CTRL = CascadedP(kp=1.2, inner_gain=inner_gain_critical(SETUP.actuator), yaw_rate_gain=0.2)
COURSE = "sine:1,20"
FAST = {"grid_points": 5, "xtol": 0.01}


def test_every_tracker_declares_what_is_tuned_within_its_valid_range():
    for trk in TRACKERS:
        tunable = trk.tunable()
        assert tunable, f"{trk.name} declares no tunable parameter"
        for f in fields(trk):
            if f.name not in tunable:
                continue
            lo, hi = tunable[f.name]
            valid = f.metadata["range"]
            assert lo < hi and valid.contains(lo) and valid.contains(hi), (trk.name, f.name)
            assert lo <= f.default <= hi, (trk.name, f.name)
        described = trk.describe()["parameters"]
        assert {k for k, v in described.items() if v["tune"] is not None} == set(tunable)


@pytest.mark.parametrize(
    ("tune", "default"), [((0.0, 5.0), 1.0), ((2.0, 1.0), 1.5), ((0.5, 60.0), 1.0), ((2, 4), 1)]
)
def test_a_tune_range_outside_the_valid_range_or_without_the_default_is_refused(tune, default):
    with pytest.raises(ValueError, match="tune = "):
        param(default, "1/s", "k", gt=0, le=50, tune=tune)


def test_tuning_lowers_the_max_error_and_stays_within_the_grip_that_binds():
    """μ 0.35 (μ g = 3.43 m/s²) on a sine whose path alone needs 2.5 m/s²: the gain with the
    least error needs more grip than the road gives, so the grip binds."""
    t = tune_tracker(
        SETUP, COURSE, speed=5.0, tracker="stanley", controller=CTRL, friction=0.35, **FAST
    )
    lo, hi = TRACKERS["stanley"].tunable()["gain"]
    assert set(t.tuned) == {"gain"} and lo <= t.tuned["gain"] <= hi
    assert t.held == {"softening": 1.0}
    m = t.result.metrics
    # within the grip, read from the run's own figures
    assert m.peak_lateral_acceleration <= 0.35 * GRAVITY
    assert max(m.peak_friction_use_front_axle, m.peak_friction_use_rear_axle) <= 1.0
    assert t.grip.within and t.result.inputs["friction"] == 0.35
    # the grip is what binds: a run of the search with a smaller error was beyond it
    assert t.binding_constraint == "grip", t.binding
    beyond = [e for e in t.evaluations if not e.grip.within]
    assert min(e.max_cross_track_error for e in beyond) < m.max_cross_track_error
    # the best of the runs within the grip, and no worse than the defaults'
    within = [e.max_cross_track_error for e in t.evaluations if e.grip.within]
    assert m.max_cross_track_error == min(within)
    assert m.max_cross_track_error <= t.default_result.metrics.max_cross_track_error
    # the tuned run is the run of the tuned options
    again = follow(
        SETUP,
        COURSE,
        speed=5.0,
        tracker="stanley",
        tracker_options=tuned_options(t),
        controller=CTRL,
        friction=0.35,
    )
    assert again.metrics == m


def test_the_refinement_improves_on_the_grid_and_the_search_is_deterministic():
    kw = dict(speed=5.0, tracker="pure-pursuit", controller=CTRL, **FAST)
    t = tune_tracker(SETUP, COURSE, **kw)
    grid = [e for e in t.evaluations if e.stage == "grid"]
    refine = [e for e in t.evaluations if e.stage == "refine"]
    assert len(grid) == 5 and refine
    assert t.result.metrics.max_cross_track_error < min(e.max_cross_track_error for e in grid)
    assert t.result.metrics.max_cross_track_error <= t.default_result.metrics.max_cross_track_error
    # deterministic: the same runs in the same order (a small search, twice)
    small = {**kw, "grid_points": 3, "max_runs": 3}
    a, b = tune_tracker(SETUP, COURSE, **small), tune_tracker(SETUP, COURSE, **small)
    assert [e.values for e in a.evaluations] == [e.values for e in b.evaluations]
    assert [e.max_cross_track_error for e in a.evaluations] == [
        e.max_cross_track_error for e in b.evaluations
    ]


def test_on_the_nonlinear_plant_no_axle_reaches_the_grip_limit():
    t = tune_tracker(
        SETUP,
        COURSE,
        speed=5.0,
        tracker="heading-xte",
        controller=CTRL,
        plant="nonlinear",
        friction=0.35,
        **FAST,
    )
    m = t.result.metrics
    assert not m.friction_use_estimated
    assert t.grip.within and t.grip.friction_use_limit == GRIP_LIMIT_USE
    assert t.binding_constraint == "grip", t.binding  # a larger gain slid the front axle
    assert max(m.peak_friction_use_front_axle, m.peak_friction_use_rear_axle) < GRIP_LIMIT_USE
    assert m.peak_lateral_acceleration <= 0.35 * GRAVITY
    assert m.max_cross_track_error <= t.default_result.metrics.max_cross_track_error or (
        not t.grip_default.within
    )


@dataclass(frozen=True, slots=True, kw_only=True)
class _TwoGains(Described):
    """ψ_ref = ψ + w (ψ_path − ψ) − atan(k e / V): two gains that act apart at one speed."""

    name: ClassVar[str] = "two-gains"
    gain: float = param(0.5, "1/s", "k", gt=0, le=50, tune=(0.05, 5.0))
    weight: float = param(1.0, "-", "w", gt=0, le=5, tune=(0.5, 2.0))

    def command(self, path, x, y, psi, speed, *, geometry, near=None):
        p = path.closest(x, y, near=near)
        ref = psi + self.weight * wrap_angle(p.heading - psi)
        ref -= math.atan(self.gain * p.e / max(speed, 1.0))
        return TrackerCommand(ref, None, p.s, p.e, p.heading)


@pytest.fixture
def two_gains():
    """The tracker above, registered as the README says, and unregistered afterwards."""
    TRACKERS.add(_TwoGains())
    try:
        yield TRACKERS["two-gains"]
    finally:
        TRACKERS.remove("two-gains")


def test_two_declared_gains_are_tuned_by_grid_and_nelder_mead_from_the_declaration(two_gains):
    t = tune_tracker(
        SETUP,
        COURSE,
        speed=5.0,
        tracker="two-gains",
        controller=CTRL,
        grid_points=3,
        xtol=0.02,
        max_runs=12,
    )
    assert set(t.tuned) == {"gain", "weight"}
    assert 0.05 <= t.tuned["gain"] <= 5.0 and 0.5 <= t.tuned["weight"] <= 2.0
    assert "Nelder-Mead" in t.method
    assert sum(e.stage == "grid" for e in t.evaluations) == 9
    assert 0 < sum(e.stage == "refine" for e in t.evaluations) <= 12
    assert t.result.metrics.max_cross_track_error <= min(
        e.max_cross_track_error for e in t.evaluations if e.grip.within
    )


def test_what_is_tuned_may_not_be_given_and_a_tracker_must_declare_something(two_gains):
    with pytest.raises(ParameterError, match="stanley option gain"):
        tune_tracker(
            SETUP, COURSE, speed=5.0, tracker="stanley", tracker_options={"gain": 2.0},
            controller=CTRL,
        )  # fmt: skip

    @dataclass(frozen=True, slots=True, kw_only=True)
    class Fixed(_TwoGains):
        name: ClassVar[str] = "fixed"
        gain: float = param(0.5, "1/s", "k", gt=0, le=50)
        weight: float = param(1.0, "-", "w", gt=0, le=5)

    with pytest.raises(HeadingctlError, match="declares no tunable parameter"):
        tune_tracker(SETUP, COURSE, speed=5.0, tracker=Fixed(), controller=CTRL)
    for bad in ({"grid_points": 2}, {"xtol": 0.0}, {"max_runs": 0}):
        with pytest.raises(ParameterError):
            tune_tracker(SETUP, COURSE, speed=5.0, controller=CTRL, **bad)


def test_grip_check_reads_the_run_against_its_own_friction():
    r = follow(SETUP, COURSE, speed=5.0, controller=CTRL, friction=0.35)
    g = grip_check(r)
    assert g.max_lateral_acceleration == pytest.approx(0.35 * GRAVITY, rel=1e-15)
    assert g.friction_use_limit == 1.0 and g.friction_use_estimated
    m = r.metrics
    assert g.peak_friction_use == max(m.peak_friction_use_front_axle, m.peak_friction_use_rear_axle)
    assert g.within == (
        m.peak_lateral_acceleration <= 0.35 * GRAVITY and g.peak_friction_use <= 1.0
    )

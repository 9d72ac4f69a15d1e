"""The linearised heading loop: open loop, margins, closed-loop poles, and their figures.

Oracles: closed forms (kinematic plant with the ideal actuator), python-control built
independently from the transfer functions (L = (K_p + K_r s) T_act G_δ^θ), and the
all-linear mode of the simulator's own assembly.
"""

from __future__ import annotations

import math
import subprocess
import sys

import control
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from headingctl.analysis import (
    Margins,
    closed_loop_poles,
    frequency_response,
    margins,
    outer_loop_margins,
    outer_loop_open,
    poles_vs_speed,
)
from headingctl.control import CascadedP, assemble, inner_gain_critical, inner_gain_for
from headingctl.errors import ParameterError
from headingctl.models.actuator import motor_tf_full
from headingctl.models.bicycle import critical_speed, heading_tf, kinematic_heading_tf
from headingctl.models.lti import StateSpace
from headingctl.paper import PAPER_SPEEDS, paper_setup
from headingctl.params import BicycleParams, LoopParams

from .conftest import bicycle_params

PAPER = paper_setup()
KA = inner_gain_critical(PAPER.actuator)
PHYSICAL = (
    "lateral_velocity",
    "yaw_rate",
    "heading",
    "motor_current",
    "motor_speed",
    "motor_angle",
)
KINDS = [("dynamic", "motor"), ("dynamic", "ideal"), ("kinematic", "motor"), ("kinematic", "ideal")]


def loop_tf(setup, speed, kp, kr, ka, plant, actuator):
    """L(s) = (K_p + K_r s) · T_act(s) · G_δ^θ(s), built with python-control from the TFs."""
    p, a = setup.bicycle, setup.actuator
    g = (
        heading_tf(p, speed) if plant == "dynamic" else kinematic_heading_tf(p.wheelbase, speed)
    ).to_control()
    t = control.feedback(ka * motor_tf_full(a).to_control(), 1) if actuator == "motor" else 1
    return control.tf([kr, kp], [1]) * t * g


def assert_same_poles(got, ref, rtol):
    """Every pole of ``got`` within rtol·max|ref| of one of ``ref``, and vice versa."""
    got, ref = np.asarray(got), np.asarray(ref)
    assert got.shape == ref.shape
    d = np.abs(got[:, None] - ref[None, :])
    scale = np.abs(ref).max()
    assert d.min(axis=1).max() <= rtol * scale and d.min(axis=0).max() <= rtol * scale


# --- closed forms ----------------------------------------------------------------------------


@given(kp=st.floats(0.01, 5.0), speed=st.floats(0.5, 60.0), l=st.floats(1.5, 4.0))
def test_kinematic_ideal_loop_is_an_integrator(kp, speed, l):
    # L(s) = K_p V/(l s): phase margin 90° at ω_c = K_p V/l, no phase crossover
    setup = (
        BicycleParams(
            mass=924.0,
            yaw_inertia=748.0,
            lf=0.4 * l,
            lr=0.6 * l,
            cornering_stiffness_front_axle=1e5,
            cornering_stiffness_rear_axle=1e5,
        ),
        PAPER.actuator,
    )
    m = outer_loop_margins(setup, speed, kp=kp, plant="kinematic", actuator="ideal")
    wc = kp * speed / l
    assert m.phase_margin == pytest.approx(90.0, abs=1e-9)
    assert m.gain_crossover == pytest.approx(wc, rel=1e-10)
    assert m.gain_margin == math.inf and math.isnan(m.phase_crossover)
    assert m.delay_margin == pytest.approx(math.pi / 2 / wc, rel=1e-10)
    assert m.closed_loop_stable and m.open_loop_unstable_poles == 0
    poles = closed_loop_poles(setup, speed, kp=kp, plant="kinematic", actuator="ideal")
    assert poles == pytest.approx([-wc], rel=1e-12)


@given(kp=st.floats(0.01, 5.0), kr=st.floats(0.0, 0.5), speed=st.floats(0.5, 40.0))
def test_kinematic_ideal_loop_with_yaw_rate_feedback(kp, kr, speed):
    # L(s) = (K_p + K_r s) V/(l s) = a/s + d with a = K_p V/l, d = K_r V/l (a feed-through)
    l = PAPER.vehicle.wheelbase
    a, d = kp * speed / l, kr * speed / l
    m = outer_loop_margins(
        PAPER, speed, kp=kp, yaw_rate_gain=kr, plant="kinematic", actuator="ideal"
    )
    if d < 1 - 1e-6:  # |L|² = a²/ω² + d² crosses 1 once
        wc = a / math.sqrt(1 - d * d)
        assert m.gain_crossover == pytest.approx(wc, rel=1e-9)
        assert m.phase_margin == pytest.approx(90 + math.degrees(math.atan2(d * wc, a)), abs=1e-7)
    elif d > 1 + 1e-6:
        assert m.phase_margin == math.inf and math.isnan(m.gain_crossover)
    poles = closed_loop_poles(
        PAPER, speed, kp=kp, yaw_rate_gain=kr, plant="kinematic", actuator="ideal"
    )
    assert poles == pytest.approx([-a / (1 + d)], rel=1e-12)


def test_ideal_actuator_loop_is_the_plant_heading_response():
    p = PAPER.bicycle
    for speed in (3.0, 12.0):
        loop = outer_loop_open(PAPER, speed, kp=0.3, actuator="ideal")
        w = np.logspace(-2, 3, 30)
        assert frequency_response(loop, w) == pytest.approx(
            0.3 * heading_tf(p, speed)(1j * w), rel=1e-10
        )


# --- python-control as the oracle ------------------------------------------------------------


CASES = [(speed, kp, kr) for speed, kp in PAPER_SPEEDS for kr in (0.0, 0.05)] + [
    (2.0, 2.0, 0.0),
    (15.0, 0.4, 0.1),
    (25.0, 0.05, 0.0),
    (35.0, 0.3, 0.02),
]


@pytest.mark.parametrize("plant, actuator", KINDS)
@pytest.mark.parametrize("speed, kp, kr", CASES)
def test_loop_agrees_with_python_control(speed, kp, kr, plant, actuator):
    ka = inner_gain_for(PAPER.actuator, damping=0.7) if kr else KA
    kw = {"kp": kp, "yaw_rate_gain": kr, "inner_gain": ka, "plant": plant, "actuator": actuator}
    loop = outer_loop_open(PAPER, speed, **kw)
    ref = loop_tf(PAPER, speed, kp, kr, ka, plant, actuator)
    w = np.logspace(-2, 4, 61)
    assert frequency_response(loop, w) == pytest.approx(ref(1j * w), rel=1e-9)
    gm, pm, wpc, wgc = control.margin(ref)
    m = margins(loop)
    assert m.gain_margin == pytest.approx(gm, rel=1e-6)
    assert m.phase_margin == pytest.approx(pm, rel=1e-6)
    assert m.gain_crossover == pytest.approx(wgc, rel=1e-6)
    if math.isfinite(gm):
        assert m.phase_crossover == pytest.approx(wpc, rel=1e-6)
    else:
        assert math.isnan(m.phase_crossover)
    # closed loop: python-control's feedback of its own state-space realisation of the TF
    ref_poles = control.poles(control.feedback(control.ss(ref), 1))
    assert_same_poles(closed_loop_poles(PAPER, speed, **kw), ref_poles, 1e-6)


def test_paper_design_margins():
    """Regression of the numbers quoted in the report (critical inner gain, motor, dynamic)."""
    expected = {  # speed: (GM dB, ω_180, PM deg, ω_c, delay margin s)
        4.0: (35.0772, 62.2531, 87.2788, 1.69234, 0.900115),
        10.0: (42.6585, 43.2330, 88.2568, 0.594741, 2.58999),
        20.0: (37.0806, 30.6153, 71.6487, 1.60355, 0.779834),
    }
    for speed, kp in PAPER_SPEEDS:
        m = outer_loop_margins(PAPER, speed, kp=kp, inner_gain=KA)
        got = (
            m.gain_margin_db,
            m.phase_crossover,
            m.phase_margin,
            m.gain_crossover,
            m.delay_margin,
        )
        assert got == pytest.approx(expected[speed], rel=1e-5)
        assert m.closed_loop_stable and m.open_loop_unstable_poles == 0


def test_above_the_critical_speed_the_open_loop_is_unstable():
    vc = critical_speed(PAPER.bicycle)
    assert vc is not None
    # the loop is conditionally stable: enough heading gain stabilises the yaw mode ...
    m = outer_loop_margins(PAPER, 1.2 * vc, kp=0.5)
    assert isinstance(m, Margins)
    assert m.open_loop_unstable_poles == 1
    assert m.closed_loop_stable and m.gain_margin < 1  # ... and less gain loses it again
    low = outer_loop_margins(PAPER, 1.2 * vc, kp=0.5 * m.gain_margin * 0.99)
    assert not low.closed_loop_stable and low.delay_margin == 0.0
    assert closed_loop_poles(PAPER, 1.2 * vc, kp=0.1).real.max() > 0


# --- invariants ------------------------------------------------------------------------------


def _assembled_linear_block(params, ctrl, plant, actuator):
    model = assemble(params, controller=ctrl, plant=plant, actuator=actuator, warn=False)
    K = len(model.channel_names)
    code = sum(3**k for k in range(K))  # every channel linear: (3^K − 1)/2
    M = model.mode_matrices()[0, code]
    idx = [model.layout.index(s) for s in model.layout.states if s in PHYSICAL]
    return M[np.ix_(idx, idx)]


@given(
    p=bicycle_params(),
    speed=st.floats(1.0, 40.0),
    kp=st.floats(0.01, 3.0),
    kr=st.floats(0.0, 0.3),
    zeta=st.floats(0.3, 1.0),
    kinds=st.sampled_from(KINDS[:3]),
)
def test_poles_are_the_simulators_all_linear_mode(p, speed, kp, kr, zeta, kinds):
    plant, actuator = kinds
    setup = (p, PAPER.actuator)
    ka = inner_gain_for(PAPER.actuator, damping=zeta)
    loop = outer_loop_open(
        setup, speed, kp=kp, yaw_rate_gain=kr, inner_gain=ka, plant=plant, actuator=actuator
    )
    params = LoopParams.build(p, PAPER.actuator, speed)
    M = _assembled_linear_block(
        params, CascadedP(kp=kp, inner_gain=ka, yaw_rate_gain=kr), plant, actuator
    )
    Acl = loop.A - loop.B @ loop.C
    assert np.allclose(Acl, M, rtol=1e-12, atol=1e-12 * np.abs(M).max())
    poles = closed_loop_poles(
        setup, speed, kp=kp, yaw_rate_gain=kr, inner_gain=ka, plant=plant, actuator=actuator
    )
    assert_same_poles(poles, np.linalg.eigvals(M), 1e-9)


@given(speed=st.floats(2.0, 26.0), kp=st.floats(0.02, 2.0), kinds=st.sampled_from(KINDS[:3]))
def test_gain_margin_puts_a_pole_on_the_imaginary_axis(speed, kp, kinds):
    plant, actuator = kinds
    kw = {"inner_gain": KA, "plant": plant, "actuator": actuator}
    m = outer_loop_margins(PAPER, speed, kp=kp, **kw)
    if not math.isfinite(m.gain_margin):
        assert actuator == "ideal"  # relative degree 2: the phase never reaches −180°
        return
    poles = closed_loop_poles(PAPER, speed, kp=kp * m.gain_margin, **kw)
    k = np.argmin(np.abs(poles.real))
    assert abs(poles[k].real) <= 1e-7 * m.phase_crossover
    assert abs(poles[k].imag) == pytest.approx(m.phase_crossover, rel=1e-7)
    assert m.gain_margin < 1 or m.closed_loop_stable


@given(
    speed=st.floats(2.0, 26.0),
    kp=st.floats(0.02, 2.0),
    kr=st.floats(0.0, 0.2),
    kinds=st.sampled_from(KINDS[:3]),
)
def test_crossings_and_delay_margin_are_consistent(speed, kp, kr, kinds):
    plant, actuator = kinds
    loop = outer_loop_open(
        PAPER, speed, kp=kp, yaw_rate_gain=kr, inner_gain=KA, plant=plant, actuator=actuator
    )
    m = margins(loop)
    if m.gain_crossovers:
        Lc = frequency_response(loop, np.array(m.gain_crossovers))
        assert np.abs(Lc) == pytest.approx(1.0, rel=1e-9)
    if m.phase_crossovers:
        Lp = frequency_response(loop, np.array(m.phase_crossovers))
        assert np.all(Lp.real < 0) and np.all(np.abs(Lp.imag) <= 1e-9 * np.abs(Lp))
    if m.closed_loop_stable and math.isfinite(m.delay_margin):
        # the delay margin turns the worst crossover's L(jω_c) into −1
        delays = [
            math.radians(pm % 360) / w
            for pm, w in zip(m.phase_margins, m.gain_crossovers, strict=True)
        ]
        w = m.gain_crossovers[int(np.argmin(delays))]
        z = frequency_response(loop, w) * np.exp(-1j * w * m.delay_margin)
        assert z == pytest.approx(-1.0, abs=1e-9)
    # the grid density does not change the answer: crossings are refined with brentq
    coarse = margins(loop, points_per_decade=20)
    assert coarse.phase_margin == pytest.approx(m.phase_margin, rel=1e-9)
    assert coarse.gain_margin == pytest.approx(m.gain_margin, rel=1e-9)


def test_root_locus_starts_at_the_open_loop_poles():
    poles = closed_loop_poles(PAPER, 10.0, kp=[0.0, 0.1, 1.0], inner_gain=KA)
    assert poles.shape == (3, 6)
    loop = outer_loop_open(PAPER, 10.0, kp=1.0, inner_gain=KA)
    assert_same_poles(poles[0], np.linalg.eigvals(loop.A), 1e-12)
    assert closed_loop_poles(PAPER, 10.0, kp=0.1, inner_gain=KA).shape == (6,)
    assert closed_loop_poles(PAPER, 10.0, kp=np.full((2, 2), 0.1)).shape == (2, 2, 6)
    assert closed_loop_poles(PAPER, 10.0, kp=[0.1], actuator="ideal").shape == (1, 3)
    assert closed_loop_poles(PAPER, 10.0, kp=[0.1], plant="kinematic").shape == (1, 4)


def test_poles_vs_speed_is_closed_loop_poles_per_speed():
    speeds = np.array([4.0, 10.0, 20.0])
    kps = np.array([0.8, 0.1, 0.08])
    got = poles_vs_speed(PAPER, speeds, kp=kps, inner_gain=KA)
    assert got.shape == (3, 6)
    for row, v, k in zip(got, speeds, kps, strict=True):
        assert_same_poles(row, closed_loop_poles(PAPER, v, kp=k, inner_gain=KA), 1e-12)
    fixed = poles_vs_speed(PAPER, speeds, kp=0.1, yaw_rate_gain=0.02)
    assert_same_poles(fixed[2], closed_loop_poles(PAPER, 20.0, kp=0.1, yaw_rate_gain=0.02), 1e-12)
    with pytest.raises(ParameterError, match="one value per speed"):
        poles_vs_speed(PAPER, speeds, kp=[0.1, 0.2])


def test_default_inner_gain_is_the_critical_one():
    a = outer_loop_open(PAPER, 10.0, kp=0.1)
    b = outer_loop_open(PAPER, 10.0, kp=0.1, inner_gain=KA)
    assert np.array_equal(a.A, b.A) and np.array_equal(a.B, b.B)
    assert a.states == PHYSICAL and a.inputs == ("steering_command",)


# --- frequency response and bad input --------------------------------------------------------


def test_frequency_response_shapes_and_mimo():
    loop = outer_loop_open(PAPER, 10.0, kp=0.1)
    assert np.shape(frequency_response(loop, 1.0)) == ()
    assert frequency_response(loop, np.ones((2, 3))).shape == (2, 3)
    rng = np.random.default_rng(0)
    A = rng.normal(size=(4, 4)) - 3 * np.eye(4)
    B, C, D = rng.normal(size=(4, 2)), rng.normal(size=(3, 4)), rng.normal(size=(3, 2))
    ss = StateSpace(
        A=A, B=B, C=C, D=D, states=tuple("abcd"), inputs=("u", "v"), outputs=("x", "y", "z")
    )
    w = np.array([0.1, 1.0, 10.0])
    G = frequency_response(ss, w)
    assert G.shape == (3, 3, 2)
    ref = np.array([C @ np.linalg.inv(1j * x * np.eye(4) - A) @ B + D for x in w])
    assert pytest.approx(ref, rel=1e-12) == G
    with pytest.raises(ParameterError, match="SISO"):
        margins(ss)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"speed": 0.0}, "speed"),
        ({"speed": -1.0, "plant": "kinematic"}, "speed"),
        ({"speed": float("nan")}, "speed"),
        ({"kp": -0.1}, "kp"),
        ({"yaw_rate_gain": -0.1}, "yaw_rate_gain"),
        ({"inner_gain": 0.0}, "inner_gain"),
        ({"plant": "kinetic"}, "plant"),
        ({"actuator": "servo"}, "actuator"),
        ({"kp": [0.1, 0.2]}, "speed/kp/yaw_rate_gain"),
    ],
)
def test_bad_input_names_the_field(kwargs, field):
    kw = {"speed": 10.0, "kp": 0.1, **kwargs}
    speed = kw.pop("speed")
    with pytest.raises(ParameterError) as e:
        outer_loop_open(PAPER, speed, **kw)
    assert e.value.field == field


def test_other_bad_input():
    with pytest.raises(ParameterError, match="Setup"):
        outer_loop_open("paper", 10.0, kp=0.1)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="imaginary axis"):
        frequency_response(outer_loop_open(PAPER, 10.0, kp=0.1), 0.0)
    with pytest.raises(ParameterError, match="points_per_decade"):
        margins(outer_loop_open(PAPER, 10.0, kp=0.1), points_per_decade=3)


def test_linear_analysis_imports_neither_matplotlib_nor_control():
    code = (
        "import sys, headingctl.analysis.linear; "
        "print([m for m in ('matplotlib', 'control') if m in sys.modules])"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.strip()
    assert out == "[]"


# --- figures ---------------------------------------------------------------------------------


@pytest.fixture
def plt():
    from headingctl.plots import pyplot

    p = pyplot()
    yield p
    p.close("all")


def _labels(ax):
    return ax.get_xlabel(), ax.get_ylabel()


def test_root_locus_figure(plt):
    from headingctl.plots import root_locus_figure

    fig = root_locus_figure(
        PAPER, 10.0, kp_range=(0.01, 30.0), yaw_rate_gain=0.0, inner_gain=KA, mark_kp=0.1, points=60
    )
    fig.canvas.draw()
    axes = fig.get_axes()
    assert len(axes) == 2
    for ax in axes:
        assert _labels(ax) == ("real part [1/s]", "imaginary part [rad/s]")
        assert any(np.allclose(line.get_xdata(), 0.0) for line in ax.get_lines())  # jω axis
    legend = [t.get_text() for t in axes[1].get_legend().get_texts()]
    assert "design K_p = 0.1" in legend and "open loop (K_p = 0)" in legend
    assert "V = 10 m/s" in fig._suptitle.get_text()
    # a locus given as gains, the kinematic plant, and no design mark
    root_locus_figure(
        PAPER, 5.0, kp_range=[0.0, 0.1, 0.5, 1.0], yaw_rate_gain=0.02, plant="kinematic"
    ).canvas.draw()


def test_poles_vs_speed_figure(plt):
    from headingctl.plots import poles_vs_speed_figure

    speeds = np.linspace(2.0, 30.0, 15)
    fig = poles_vs_speed_figure(PAPER, speeds, kp=0.1, inner_gain=KA)
    fig.canvas.draw()
    axes = fig.get_axes()
    assert len(axes) == 3  # two pole maps and the colour bar
    assert axes[2].get_ylabel() == "speed [m/s]"
    for ax in axes[:2]:
        assert _labels(ax) == ("real part [1/s]", "imaginary part [rad/s]")
    assert "critical speed 27.8 m/s" in fig._suptitle.get_text()
    sched = poles_vs_speed_figure(PAPER, [4.0, 10.0, 20.0], kp=[0.8, 0.1, 0.08])
    assert "scheduled gains" in sched._suptitle.get_text()


def test_bode_figure(plt):
    from headingctl.plots import bode_figure

    fig = bode_figure(PAPER, 20.0, kp=0.08, inner_gain=KA)
    fig.canvas.draw()
    ax_m, ax_p = fig.get_axes()
    assert ax_m.get_ylabel() == "magnitude [dB]" and ax_p.get_ylabel() == "phase [deg]"
    assert ax_p.get_xlabel() == "frequency [rad/s]" and ax_m.get_xscale() == "log"
    texts = " ".join(t.get_text() for t in ax_m.texts + ax_p.texts)
    assert "GM = 37.1 dB" in texts and "PM = 71.6°" in texts
    ideal = bode_figure(PAPER, 20.0, kp=0.08, plant="kinematic", actuator="ideal")
    assert "GM ∞" in ideal.get_axes()[0].get_title()


@pytest.mark.parametrize("kr", [2.2250738585072014e-308, 5e-324, 1e-200])
def test_a_vanishing_yaw_rate_gain_is_the_loop_without_it(kr):
    # the zero at -K_p/K_r moves out beyond any frequency of interest (and beyond the
    # floats): the margins are those of K_r = 0, not an overflow
    m = outer_loop_margins(
        PAPER, 1.0, kp=3.0, yaw_rate_gain=kr, plant="kinematic", actuator="ideal"
    )
    m0 = outer_loop_margins(PAPER, 1.0, kp=3.0, plant="kinematic", actuator="ideal")
    assert m.gain_crossover == pytest.approx(m0.gain_crossover, rel=1e-12)
    assert m.phase_margin == pytest.approx(m0.phase_margin, abs=1e-9)

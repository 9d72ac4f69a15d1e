"""Tire models against their closed forms, peaks and slide angles, and over physical ranges."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from headingctl.errors import ParameterError
from headingctl.models import tires
from headingctl.models.tires import (
    ROAD_SURFACES,
    TIRE_MODELS,
    Fiala,
    Linear,
    MagicFormula,
    tire_model,
)

EPS = np.finfo(float).eps

# Physical ranges: one tire of a small car to an axle of a truck; ice to racing slicks.
stiffness = st.floats(1e4, 1e6)
friction = st.floats(0.05, 2.0)
load = st.floats(100.0, 5e4)
slip = st.floats(-math.pi, math.pi)
magic = st.builds(MagicFormula, shape=st.floats(1.05, 1.95), curvature=st.floats(-3.0, 0.95))
models = st.one_of(st.just(Linear()), st.just(Fiala()), magic)
saturating = st.one_of(st.just(Fiala()), magic)

CASES = [(1e5, 0.9, 4000.0), (2.65e5, 0.8, 2967.0), (3e4, 0.1, 6000.0)]


def test_registry_maps_each_name_to_its_class_and_builds_defaults():
    assert tuple(TIRE_MODELS) == ("linear", "fiala", "magic-formula")
    for name, cls in TIRE_MODELS.items():
        assert cls.name == name
        assert isinstance(tire_model(name), cls)
    assert tire_model("magic-formula", shape=1.5).kernel_arguments() == (1.5, 0.0)


@pytest.mark.parametrize(("c", "mu", "fz"), CASES)
def test_fiala_matches_the_brush_polynomial_and_saturates_beyond_the_slide_angle(c, mu, fz):
    """Hindiyeh & Gerdes' Fiala form, written out: cubic in tan α below α_sl, μ F_z beyond."""
    slide = math.atan(3 * mu * fz / c)
    assert Fiala().peak_slip_angle(c, mu, fz) == pytest.approx(slide, rel=1e-15)
    a = np.linspace(-0.999 * slide, 0.999 * slide, 201)
    t = np.tan(a)
    closed = c * t - c**2 / (3 * mu * fz) * np.abs(t) * t + c**3 / (27 * mu**2 * fz**2) * t**3
    np.testing.assert_allclose(Fiala().force(a, c, mu, fz), closed, rtol=1e-12, atol=1e-9 * mu * fz)
    beyond = np.array([slide, 1.0001 * slide, 0.5, 1.5, 2.0, 3.0])
    beyond = beyond[beyond >= slide]
    np.testing.assert_allclose(Fiala().force(beyond, c, mu, fz), mu * fz, rtol=1e-14)
    np.testing.assert_allclose(Fiala().force(-beyond, c, mu, fz), -mu * fz, rtol=1e-14)


@pytest.mark.parametrize(("c", "mu", "fz"), CASES)
def test_fiala_is_continuous_and_flat_at_the_slide_angle(c, mu, fz):
    """Below α_sl the deficit is μ F_z (1 − s)³ (s = C tan α / 3 μ F_z): it vanishes as the cube
    of the distance, so value and slope meet the sliding branch's (μ F_z, 0)."""
    slide = math.atan(3 * mu * fz / c)
    peak = mu * fz
    for gap in (1e-2, 1e-3, 1e-4):
        a = slide * (1 - gap)
        s = c * math.tan(a) / (3 * mu * fz)
        deficit = peak - float(Fiala().force(a, c, mu, fz))
        assert deficit == pytest.approx(peak * (1 - s) ** 3, rel=1e-6, abs=8 * EPS * peak)
        # the one-sided slope from below tends to 0 (like gap²), matching the flat branch
        h = slide * gap
        slope_below = (peak - float(Fiala().force(slide - h, c, mu, fz))) / h
        assert (
            slope_below
            <= 1.01 * 3 * peak * (c * (1 + math.tan(slide) ** 2) / (3 * peak)) ** 3 * h**2
            + 16 * EPS * peak / h
        )


def test_magic_formula_matches_its_closed_form_and_peaks_at_d():
    for model in (
        MagicFormula(),
        MagicFormula(shape=1.6, curvature=-1.0),
        MagicFormula(shape=1.2, curvature=0.9),
    ):
        for c, mu, fz in CASES:
            C, E, D = model.shape, model.curvature, mu * fz
            B = c / (C * D)
            a = np.linspace(-1.5, 1.5, 301)
            closed = D * np.sin(C * np.arctan(B * a - E * (B * a - np.arctan(B * a))))
            np.testing.assert_allclose(
                model.force(a, c, mu, fz), closed, rtol=1e-13, atol=1e-12 * D
            )
            am = model.peak_slip_angle(c, mu, fz)
            assert float(model.force(am, c, mu, fz)) == pytest.approx(D, rel=1e-14)
            # a maximum: the force is lower on either side
            assert float(model.force(am * 0.99, c, mu, fz)) < D
            assert float(model.force(am * 1.01, c, mu, fz)) < D
            assert model.peak_force(mu, fz) == D


@pytest.mark.parametrize(("c", "mu", "fz"), CASES)
@pytest.mark.parametrize(
    "model", [Linear(), Fiala(), MagicFormula(), MagicFormula(shape=1.8, curvature=-2.0)], ids=repr
)
def test_slope_at_zero_slip_is_the_cornering_stiffness(model, c, mu, fz):
    """Central difference F(h)/h (F is odd) against C_α, to the difference's own error.

    Truncation: the linear tire has none; Fiala's F = C t − C² t|t|/(3 μ F_z) + ... has a
    second derivative that jumps at 0, so its error is first order, C² h/(3 μ F_z) (plus
    C h²/3 from tan); the Magic Formula is smooth and odd, F = C_α α − D B³ ((1+E)/3 + C²/6) α³
    + O(α⁵), so its error is C_α B² h² ((1+E)/3 + C²/6). Rounding: a few ulps of F(h)/h.
    """
    h = 1e-4 * min(1.0, 3 * mu * fz / c)  # well inside the near-linear range
    slope = float(model.force(h, c, mu, fz) - model.force(-h, c, mu, fz)) / (2 * h)
    if isinstance(model, Linear):
        truncation = 0.0
    elif isinstance(model, Fiala):
        truncation = c**2 * h / (3 * mu * fz) + c * h**2 / 3 * 1.01
    else:
        B = c / (model.shape * mu * fz)
        truncation = c * (B * h) ** 2 * abs((1 + model.curvature) / 3 + model.shape**2 / 6)
    assert abs(slope - c) <= 1.01 * truncation + 8 * EPS * c
    # and the bound is not vacuous: the error is at least a tenth of it where it is not zero
    if truncation:
        assert abs(slope - c) >= 0.1 * truncation


@given(model=models, alpha=slip, c=stiffness, mu=friction, fz=load)
def test_force_is_odd(model, alpha, c, mu, fz):
    assert model.force(-alpha, c, mu, fz) == -model.force(alpha, c, mu, fz)


@given(
    model=saturating,
    c=stiffness,
    mu=friction,
    fz=load,
    u=st.floats(0.0, 1.0),
    v=st.floats(0.0, 1.0),
    alpha=slip,
)
def test_force_rises_to_the_peak_and_never_exceeds_it(model, c, mu, fz, u, v, alpha):
    peak = model.peak_force(mu, fz)
    assert peak == mu * fz
    assert abs(model.force(alpha, c, mu, fz)) <= peak * (1 + 4 * EPS)
    a_peak = model.peak_slip_angle(c, mu, fz)
    lo, hi = sorted((u * a_peak, v * a_peak))
    f_lo, f_hi = model.force(lo, c, mu, fz), model.force(hi, c, mu, fz)
    assert f_lo >= 0.0
    assert f_lo <= f_hi + 4 * EPS * peak


@given(model=models, alpha=slip, c=stiffness, mu=friction, fz=load, k=st.floats(0.1, 10.0))
def test_force_of_k_tires_is_k_times_one_tire(model, alpha, c, mu, fz, k):
    """F(α; k C, μ, k F_z) = k F(α; C, μ, F_z): an axle's curve is its tires' summed."""
    one = float(model.force(alpha, c, mu, fz))
    np.testing.assert_allclose(
        float(model.force(alpha, k * c, mu, k * fz)), k * one, rtol=1e-12, atol=1e-9 * mu * fz * k
    )


def test_zero_load_gives_zero_force_not_nan():
    for model in (Fiala(), MagicFormula()):
        f = model.force(np.array([-1.0, -0.1, 0.0, 0.1, 1.0]), 1e5, 0.9, 0.0)
        assert np.all(f == 0.0)


def test_linear_tire_is_unbounded():
    assert Linear().force(0.5, 1e5, 0.9, 4000.0) == 5e4
    assert Linear().peak_force(0.9, 4000.0) == np.inf
    assert Linear().peak_slip_angle(1e5, 0.9, 4000.0) == np.inf


def test_arrays_broadcast():
    a = np.linspace(-0.3, 0.3, 7)[:, None]
    fz = np.array([1000.0, 4000.0])
    f = Fiala().force(a, 1e5, 0.9, fz)
    assert f.shape == (7, 2)
    assert f[-1, 0] == Fiala().force(0.3, 1e5, 0.9, 1000.0)
    assert MagicFormula().peak_slip_angle(1e5, 0.9, fz).shape == (2,)


@pytest.mark.parametrize(
    ("build", "field", "shown", "allowed"),
    [
        (lambda: MagicFormula(shape=2.0), "MagicFormula.shape", "2.0", "(1, 2)"),
        (lambda: MagicFormula(shape=0.9), "MagicFormula.shape", "0.9", "(1, 2)"),
        (lambda: MagicFormula(curvature=1.0), "MagicFormula.curvature", "1.0", "< 1"),
        (lambda: MagicFormula(curvature=float("nan")), "MagicFormula.curvature", "nan", "< 1"),
        (lambda: MagicFormula(shape="1.3"), "MagicFormula.shape", '"1.3"', "(1, 2)"),
        (lambda: Fiala().force(0.1, 0.0, 0.9, 4000.0), "fiala.c_alpha", "0.0", "> 0 N/rad"),
        (lambda: Fiala().force(0.1, 1e5, -0.9, 4000.0), "fiala.mu", "-0.9", "> 0"),
        (
            lambda: MagicFormula().force(0.1, 1e5, 0.9, [10.0, -1.0]),
            "magic-formula.fz[1]",
            "-1.0",
            ">= 0 N",
        ),
        (
            lambda: Linear().force([[0.1, np.inf]], 1e5, 0.9, 1.0),
            "linear.alpha[1]",  # the flat index of the first bad entry
            "inf",
            "finite number rad",
        ),
        (lambda: Fiala().peak_slip_angle(1e5, 0.9, -1.0), "fiala.fz", "-1.0", ">= 0 N"),
        (lambda: tire_model("brush"), "tires.model", "'brush'", "'fiala'"),
        (
            lambda: tire_model("fiala", shape=1.3),
            "tires.model 'fiala' parameter 'shape'",
            "1.3",
            "no parameters",
        ),
        (
            lambda: tire_model("magic-formula", curvatur=0.1),
            "parameter 'curvatur'",
            "0.1",
            "'curvature'",
        ),
    ],
)
def test_bad_parameters_name_field_value_and_range(build, field, shown, allowed):
    with pytest.raises(ParameterError) as err:
        build()
    message = str(err.value)
    assert field in message
    assert f"= {shown}:" in message
    assert allowed in message


def test_parameters_describe_their_ranges():
    assert MagicFormula.parameters() == {
        "shape": "a finite number in (1, 2)",
        "curvature": "a finite number < 1",
    }
    assert Fiala.parameters() == {} and Linear.parameters() == {}


def test_magic_formula_peak_argument_solves_its_equation():
    for m in (
        MagicFormula(),
        MagicFormula(shape=1.9, curvature=-3.0),
        MagicFormula(shape=1.1, curvature=0.99),
    ):
        x = m.peak_argument
        lhs = x - m.curvature * (x - math.atan(x))
        assert lhs == pytest.approx(math.tan(math.pi / (2 * m.shape)), rel=1e-14)
    assert MagicFormula(curvature=0.0).peak_argument == pytest.approx(
        math.tan(math.pi / 2.6), rel=1e-14
    )


def test_road_surfaces_are_documented_and_ordered():
    for name, s in ROAD_SURFACES.items():
        assert 0 < s.low <= s.nominal <= s.high <= 1.2, name
        assert s.source and s.description
    mu = {k: v.nominal for k, v in ROAD_SURFACES.items()}
    assert mu["dry-asphalt"] == 0.9
    assert mu["dry-asphalt"] > mu["wet-asphalt"] > mu["snow"] > mu["ice"]
    assert mu["wet-grass"] < mu["gravel"]


def test_kernels_are_the_records_functions():
    assert Fiala.kernel is tires.fiala_force
    assert MagicFormula.kernel is tires.magic_formula_force
    assert Linear.kernel is tires.linear_force

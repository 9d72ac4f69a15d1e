"""Shared fixtures and hypothesis strategies over physical ranges."""

from __future__ import annotations

import os

import pytest
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from headingctl.paper import paper_setup
from headingctl.params import BicycleParams
from headingctl.units import GRAVITY

settings.register_profile(
    "ci",
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)
settings.register_profile(
    "dev",
    max_examples=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
)
settings.load_profile("ci" if os.environ.get("CI") else "dev")


@pytest.fixture
def paper():
    """The built-in paper set-up."""
    return paper_setup()


@st.composite
def bicycle_params(draw, *, oversteer: bool | None = None) -> BicycleParams:
    """Passenger-car to small-truck figures: 300-3000 kg, 1.5-4 m wheelbase, axle stiffness
    3-30 per radian of the axle load (0.05-0.5 per degree: headingctl.ranges)."""
    m = draw(st.floats(300.0, 3000.0))
    l = draw(st.floats(1.5, 4.0))
    frac = draw(st.floats(0.3, 0.7))  # lf / l
    lf, lr = frac * l, (1 - frac) * l
    radius_of_gyration = draw(st.floats(0.35, 0.55)) * l
    iz = m * radius_of_gyration**2
    load_f, load_r = m * lr / l * GRAVITY, m * lf / l * GRAVITY
    mu_f, mu_r = draw(st.floats(3.0, 30.0)), draw(st.floats(3.0, 30.0))
    # C_f lf − C_r lr = (μ_f − μ_r) m g lf lr / l: oversteer when μ_f > μ_r
    if oversteer is True and mu_f <= mu_r:
        mu_f = mu_r * 1.2
    if oversteer is False and mu_f >= mu_r:
        mu_r = mu_f * 1.2
    cf, cr = mu_f * load_f, mu_r * load_r
    return BicycleParams(
        mass=m,
        yaw_inertia=iz,
        lf=lf,
        lr=lr,
        cornering_stiffness_front_axle=cf,
        cornering_stiffness_rear_axle=cr,
    )

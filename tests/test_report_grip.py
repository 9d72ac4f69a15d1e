"""The reproduction report's section on grip: the paper's three cases on the nonlinear plant."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from headingctl.analysis.metrics import step_metrics
from headingctl.control import CascadedP, inner_gain_critical
from headingctl.design.spec import GRIP_SATURATED_SHARE, SATURATED_AT
from headingctl.paper import PAPER_SPEEDS, paper_setup
from headingctl.report.html import render_html, results_document
from headingctl.report.reproduce import HORIZON, reproduce
from headingctl.sim import Scenario, simulate
from headingctl.units import GRAVITY


@pytest.fixture(scope="module")
def rep():
    s = paper_setup()
    return reproduce(replace(s, tires=replace(s.tires, friction=0.3)))


def test_the_papers_cases_are_run_on_the_nonlinear_plant_at_the_files_mu(rep):
    assert [(g.speed, g.kp) for g in rep.grip] == list(PAPER_SPEEDS)
    ka = inner_gain_critical(rep.setup.actuator)
    for g in rep.grip:
        assert g.friction == 0.3 and g.tire == "fiala"
        assert g.grip_limit == pytest.approx(0.3 * GRAVITY)
        # the row is the single run of that case, recomputed here independently
        r = simulate(
            Scenario(
                setup=rep.setup,
                speed=g.speed,
                plant="nonlinear",
                controller=CascadedP(kp=g.kp, inner_gain=ka),
                duration=HORIZON[g.speed],
            )
        )
        m = step_metrics(r)
        assert g.stable == m.stable
        if m.stable:
            assert g.peak_lateral_acceleration == pytest.approx(
                np.max(np.abs(r.lateral_acceleration)), rel=1e-12
            )
            assert g.peak_lateral_acceleration <= g.grip_limit * (1 + 1e-9)
            assert g.peak_friction_use_front_axle == pytest.approx(
                np.max(r.friction_use_front_axle), rel=1e-12
            )
            sat = np.mean(
                (r.friction_use_front_axle >= SATURATED_AT)
                | (r.friction_use_rear_axle >= SATURATED_AT)
            )
            assert g.saturated_fraction == pytest.approx(sat)
            assert g.within_grip == (sat <= GRIP_SATURATED_SHARE)
        else:
            assert not g.within_grip


def test_the_grip_section_is_in_the_report_and_results(rep):
    doc = results_document(rep)
    assert [row["speed"] for row in doc["grip"]] == [4.0, 10.0, 20.0]
    assert {"peak_lateral_acceleration", "within_grip", "grip_limit"} <= set(doc["grip"][0])
    page = render_html(rep, {f"fig{k}.png": b"" for k in range(6, 12)})
    assert "7a. The paper's cases on a road with grip (nonlinear plant)" in page
    assert "μ = 0.3" in page
    # on so slippery a road the linear model's run needs more grip than the road has
    # somewhere, and the page says which cases stay within it
    assert any(
        max(g.linear_peak_friction_use_front_axle, g.linear_peak_friction_use_rear_axle) > 1
        for g in rep.grip
    )
    assert page.count("<td>yes</td>") + page.count("<td>no") >= 3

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


# -- the design page's grip figure and tables -------------------------------------------


def _designs(mu, uses, binds, estimated):
    """Stand-ins with the fields grip_figure reads (a design's speed, μ and friction use)."""
    from types import SimpleNamespace

    return [
        SimpleNamespace(
            speed=v,
            friction=mu,
            peak_friction_use_front_axle=f,
            peak_friction_use_rear_axle=r,
            friction_use_estimated=estimated,
            binding_limit=b,
        )
        for v, (f, r), b in zip((4.0, 10.0, 20.0), uses, binds, strict=True)
    ]


@pytest.mark.parametrize(
    "designs",
    [  # as design --friction 0.8 and --friction none give them on the paper's vehicle
        _designs(
            0.8,
            [(0.29, 0.19), (0.86, 0.70), (0.97, 1.00)],
            ["steering rate", "steering rate", "grip"],
            False,
        ),
        _designs(None, [(0.25, 0.17), (0.84, 0.65), (1.74, 1.67)], ["steering rate"] * 3, True),
    ],
)
def test_the_grip_figures_labels_cover_no_bar_line_or_frame(designs):
    from headingctl.report.design_page import grip_figure

    fig = grip_figure(designs, paper_setup())
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    curves, bars = fig.axes
    frame = curves.get_window_extent(r)
    for t in curves.texts:  # μ F_z of each axle, inside the frame
        box = t.get_window_extent(r)
        assert frame.x0 <= box.x0 and box.x1 <= frame.x1 and box.y1 <= frame.y1, t.get_text()
    legend = bars.get_legend().get_window_extent(r)
    covered = [p for p in bars.patches if p.get_window_extent(r).overlaps(legend)]
    assert not covered
    limit = bars.transData.transform((0.0, 1.0))[1]  # the dashed line of the grip limit
    assert not legend.y0 <= limit <= legend.y1
    for t in bars.texts:  # "… binds" above each speed, clear of the legend and the bars
        box = t.get_window_extent(r)
        assert not box.overlaps(legend), t.get_text()
        assert not any(p.get_window_extent(r).overlaps(box) for p in bars.patches)


def test_the_design_pages_tables_are_a_dozen_columns_at_most(tmp_path):
    import re

    from headingctl.cli import main

    out = tmp_path / "d"
    args = ["design", "--friction", "none", "--speeds", "10", "--samples", "4", "--out", str(out)]
    assert main(args) == 0
    page = (out / "design.html").read_text()
    tables = page.split("<h2>Designs</h2>", 1)[1].split("<h2>", 1)[0]
    heads = re.findall(r"<thead>(.*?)</thead>", tables)
    assert len(heads) == 2
    assert all(h.count("<th") <= 12 for h in heads)
    assert "axle saturated [% of run]" in heads[1] and "binding limit" in heads[0]

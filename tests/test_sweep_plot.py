"""The sweep maps tell the truth: no colour where a cell did not settle, units, no hidden axes."""

from __future__ import annotations

import numpy as np
import pyarrow.parquet as pq
import pytest

from headingctl.plots import pyplot, sweep_maps, write_sweep_maps
from headingctl.sweep import load_config, run_sweep

# three grid axes and Monte Carlo draws: high gains at high speed are unstable, low gains do
# not settle within the 3 s run, and at 24 m/s with low gains half of a cell's scenarios
# settle and half do not (the cells the maps used to colour with the settled half's value)
CONFIG = """
[loop]
duration = 3.0
chunk_size = 64

[grid]
speed = [4.0, 12.0, 24.0]
kp = { geomspace = [0.1, 2.0], num = 4 }
cornering_stiffness_front_axle_scale = [0.7, 1.3]

[monte_carlo]
samples = 2
seed = 5
[monte_carlo.distributions]
mass_scale = { uniform = [0.9, 1.1] }
"""


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    folder = tmp_path_factory.mktemp("maps")
    (folder / "s.toml").write_text(CONFIG)
    return run_sweep(load_config(folder / "s.toml"), folder / "s.parquet")


def _cells(path):
    """Per (kp, speed) cell, computed here from the rows: worst values and the marks."""
    c = {k: np.asarray(v) for k, v in pq.read_table(path).to_pydict().items()}
    speeds, kps = np.unique(c["speed"]), np.unique(c["kp"])
    shape = (kps.size, speeds.size)
    unstable, unsettled, mixed = (np.zeros(shape, bool) for _ in range(3))
    worst = {k: np.full(shape, np.nan) for k in ("settling_time", "overshoot_percent")}
    for i, kp in enumerate(kps):
        for j, v in enumerate(speeds):
            rows = (c["kp"] == kp) & (c["speed"] == v)
            assert rows.sum() == 2 * 2  # two stiffness scales x two draws
            unstable[i, j] = not c["stable"][rows].all()
            unsettled[i, j] = not unstable[i, j] and not c["settled"][rows].all()
            mixed[i, j] = c["settled"][rows].any() and not c["settled"][rows].all()
            for k in worst:
                worst[k][i, j] = np.max(c[k][rows])
    return unstable, unsettled, mixed, worst


def test_a_marked_cell_shows_no_value_and_the_others_show_the_worst(table):
    unstable, unsettled, mixed, worst = _cells(table)
    assert unstable.any() and unsettled.any() and (~unstable & ~unsettled).any()
    assert mixed.any()  # a cell where some scenarios settle: it must not show their value
    fig = sweep_maps(table, "speed", "kp")
    try:
        for ax, key in zip(fig.axes[:2], ("settling_time", "overshoot_percent"), strict=True):
            mesh = ax.collections[0]
            shown = np.ma.masked_invalid(mesh.get_array()).reshape(unstable.shape)
            marked = unstable | unsettled
            assert np.all(np.ma.getmaskarray(shown)[marked]), key  # no colour where marked
            np.testing.assert_array_equal(shown[~marked], worst[key][~marked])
            hatched = {c.get_hatch(): len(c.get_paths()) for c in ax.collections[1:]}
            assert hatched == {"xx": unstable.sum(), "//": unsettled.sum()}
    finally:
        pyplot().close(fig)


def test_axes_have_units_the_legend_is_outside_and_the_collapsed_axes_are_named(table):
    fig = sweep_maps(table, "speed", "kp")
    try:
        fig.canvas.draw()
        ax = fig.axes[0]
        assert ax.get_xlabel() == "speed [m/s]" and ax.get_ylabel() == "kp [rad/rad]"
        assert [a.get_ylabel() for a in fig.axes[2:]] == [
            "worst settling time [s]",
            "worst overshoot [%]",
        ]
        (legend,) = fig.legends
        box = legend.get_window_extent()
        for a in fig.axes[:2]:
            assert not box.overlaps(a.get_window_extent())
        title = fig._suptitle.get_text()
        assert "the worst of its 4 scenarios" in title
        assert "cornering_stiffness_front_axle_scale (2 values)" in title
        assert "2 Monte Carlo draws (mass_scale)" in title
    finally:
        pyplot().close(fig)


def test_a_scale_axis_says_what_it_scales(table):
    fig = sweep_maps(table, "cornering_stiffness_front_axle_scale", "kp")
    try:
        assert fig.axes[0].get_xlabel() == (
            "cornering_stiffness_front_axle_scale [-]\n(factor on "
            "the vehicle's cornering_stiffness_front_axle)"
        )
        assert "speed (3 values)" in fig._suptitle.get_text()
    finally:
        pyplot().close(fig)


def test_the_maps_are_written_atomically_as_png(table, tmp_path):
    out = write_sweep_maps(table, "speed", "kp", tmp_path / "maps.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in tmp_path.iterdir()] == ["maps.png"]

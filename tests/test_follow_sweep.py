"""Follow scenarios in sweep configs: each row is the single follow run of its scenario.

The rows are checked against ``follow`` run one by one with the set-up built as a user
builds it (the vehicle record with its mass replaced, μ given to ``follow``); bad
``[follow]`` sections are one line naming the key; the waypoint file is an input of the
digest; the README's example config runs as written.
"""

from __future__ import annotations

import math
import re
import shlex
from dataclasses import replace
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from headingctl import sweep as sweep_mod
from headingctl.cli import app
from headingctl.control import CascadedP, inner_gain_critical
from headingctl.follow import follow
from headingctl.follow_sweep import FOLLOW_METRICS
from headingctl.paper import paper_setup
from headingctl.paramfile import template
from headingctl.paths import Path as PathRecord
from headingctl.sweep import load_config, plan, run_sweep

ROOT = Path(__file__).resolve().parents[1]

ZIPPED = """
[loop]
plant = "{plant}"
kp = 1.2
yaw_rate_gain = 0.2
chunk_size = 2

[follow]
course = "iso3888-2"
width = 1.5
tracker = "stanley"
softening = 0.5

[grid]
mode = "zip"
speed = [6.0, 8.0, 7.0]
gain = [0.5, 1.0, 0.3]
mass_scale = [1.0, 1.2, 0.9]
friction = [0.9, 0.5, 0.7]
"""


def _cli(*args: str):
    return CliRunner().invoke(app, list(args))


def _one_error_line(res) -> str:
    lines = res.stderr.strip().splitlines()
    assert res.exit_code == 2, res.output
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    return lines[0]


def _equal(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b


@pytest.mark.parametrize("plant", ["dynamic", "nonlinear"])
def test_each_row_equals_the_single_follow_run_of_its_scenario(tmp_path, plant):
    (tmp_path / "f.toml").write_text(ZIPPED.format(plant=plant))
    out = run_sweep(load_config(tmp_path / "f.toml"), tmp_path / "f.parquet")
    t = pq.read_table(out).to_pydict()
    assert t["scenario"] == [0, 1, 2] and t["gain"] == [0.5, 1.0, 0.3]
    assert t["softening"] == [0.5] * 3 and t["mass_scale"] == [1.0, 1.2, 0.9]
    s = paper_setup()
    ka = inner_gain_critical(s.actuator)
    for i in range(3):
        setup = replace(s, vehicle=replace(s.vehicle, mass=s.vehicle.mass * t["mass_scale"][i]))
        r = follow(
            setup,
            "iso3888-2",
            speed=t["speed"][i],
            controller=CascadedP(kp=1.2, inner_gain=ka, yaw_rate_gain=0.2),
            tracker="stanley",
            tracker_options={"gain": t["gain"][i], "softening": 0.5},
            plant=plant,
            friction=t["friction"][i],
            vehicle_width=1.5,
        )
        m = r.metrics.as_dict()
        for k, v in m.items():
            if k in FOLLOW_METRICS:
                want = math.nan if v is None and k != "passed" else v
                assert _equal(t[k][i], want), (i, k, t[k][i], want)
        cone = m["first_cone_hit"]
        assert _equal(t["first_cone_hit_x"][i], math.nan if cone is None else cone["x"])
        assert t["mass"][i] == setup.vehicle.mass and t["friction"][i] == r.inputs["friction"]
    assert any(t["first_cone_hit_x"][i] == t["first_cone_hit_x"][i] for i in range(3))
    meta = pq.read_table(out).schema.metadata
    assert meta[b"headingctl.kind"] == b"follow"
    assert b'"tracker": "stanley"' in meta[b"headingctl.follow"]


def test_dask_workers_give_the_rows_of_the_loop_in_process(tmp_path):
    (tmp_path / "f.toml").write_text(
        ZIPPED.format(plant="kinematic")
        .replace('course = "iso3888-2"', 'course = "circle:15"\nlaps = 0.3')
        .replace("speed = [6.0, 8.0, 7.0]", "speed = [4.0, 5.0, 6.0]")
    )
    cfg = load_config(tmp_path / "f.toml")
    here = pq.read_table(run_sweep(cfg, tmp_path / "a.parquet"))
    there = pq.read_table(run_sweep(cfg, tmp_path / "b.parquet", workers=1))
    assert here.schema.equals(there.schema, check_metadata=True) and here.num_rows == 3
    a, b = here.to_pydict(), there.to_pydict()
    for k in a:
        assert all(_equal(x, y) for x, y in zip(a[k], b[k], strict=True)), k


def _readme_config() -> str:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme.split("## Sweeps and the batch engine", 1)[1].split("\n## ", 1)[0]
    blocks = [b for b in re.findall(r"```toml\n(.*?)```", section, re.S) if "[follow]" in b]
    assert len(blocks) == 1, "the README's Sweeps section has no follow config"
    return blocks[0]


def test_the_readme_follow_sweep_config_runs_as_written(tmp_path, monkeypatch):
    text = _readme_config()
    (tmp_path / "follow-sweep.toml").write_text(text)
    monkeypatch.chdir(tmp_path)
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    command = next(
        line
        for line in readme.splitlines()
        if line.startswith("headingctl sweep --config follow-sweep.toml")
    )
    res = _cli(*shlex.split(command)[1:])
    assert res.exit_code == 0, res.output
    table = pq.read_table(tmp_path / "follow-sweep.parquet")
    cfg = load_config(tmp_path / "follow-sweep.toml")
    assert table.num_rows == cfg.scenarios
    names = set(table.column_names)
    assert set(FOLLOW_METRICS) <= names and set(cfg.follow.params) <= names
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "follow-sweep.parquet",
        "follow-sweep.toml",
    ]


BASE = """
[loop]
kp = 1.2
yaw_rate_gain = 0.2

[follow]
course = "circle:20"
speed = 5.0

[grid]
lookahead_base = [2.0, 3.0]
"""


@pytest.mark.parametrize(
    ("edit", "fragment"),
    [
        (('course = "circle:20"\n', ""), "[follow] course: give what to follow"),
        (('course = "circle:20"', 'course = "circle:20"\npath = "w.csv"'), "one of them"),
        (('"circle:20"', '"iso3888-2"'), "laid out from the vehicle's overall width"),
        (('"circle:20"', '"circle:-2"'), '[follow] course = "circle:-2": '),
        (("speed = 5.0", 'speed = 5.0\ntracker = "spline"'), '[follow] tracker = "spline": must'),
        (("speed = 5.0", "speed = 5.0\ngain = 2"), "[follow] gain: applies only with tracker"),
        (("[grid]", "[grid]\ngain = [1.0]"), "[grid] gain: unknown parameter"),
        (("[grid]", "[grid]\ncolour = [1.0]"), "the tracker's lookahead_base, lookahead_gain"),
        (("lookahead_base = [2.0, 3.0]", "lookahead_base = [0.0, 3.0]"), "value 0: lookahead"),
        (("kp = 1.2", "kp = 1.2\nduration = 5"), "[loop] duration: does not apply"),
        (("kp = 1.2", "kp = 1.2\ntarget_deg = 5"), "[loop] target_deg: does not apply"),
        (("speed = 5.0", "speed = 5.0\ntracker_rate = 30"), "tracker_rate = 30: must be a rate"),
        (("speed = 5.0\n", ""), "[follow] speed: missing"),
        (("speed = 5.0", "speed = 5.0\nlookahead_base = 2"), "also fixed in [follow]"),
        (("speed = 5.0", "speed = 5.0\nlaps = 0"), "[follow] laps = 0: must be"),
        (("speed = 5.0", "speed = 5.0\nsmoothing = 1"), "smoothing: applies only with path"),
        (('"circle:20"', '"circle:20"\npath = 5'), "one of them"),
        (
            ("[grid]", "[monte_carlo]\nsamples = 2\n[monte_carlo.distributions]\n"
                       "lookahead_gain = {uniform = [-1, 1]}\n[grid]"),
            "lo = -1: lookahead_gain must be",
        ),
        (("[grid]", "[grid]\nspeed = [4.0]"), "speed is also fixed in [follow]"),
        (("[follow]", "[follow]\nwaypoints = 1"), "[follow] waypoints: unknown key"),
    ],
)  # fmt: skip
def test_a_bad_follow_config_is_one_line_naming_the_key_and_creates_nothing(
    tmp_path, edit, fragment
):
    assert edit[0] in BASE
    (tmp_path / "c.toml").write_text(BASE.replace(*edit, 1))
    res = _cli("sweep", "--config", str(tmp_path / "c.toml"), "--out", str(tmp_path / "o.parquet"))
    line = _one_error_line(res)
    assert f"{tmp_path / 'c.toml'}: " in line and fragment in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"]


def test_a_scenario_the_vehicle_record_refuses_is_named_before_anything_runs(tmp_path):
    """A CG height the vehicle's width cannot carry: width / (2 cg_height) >= 0.15."""
    (tmp_path / "v.toml").write_text(template().replace("# width = ", "width = 0.25 #"))
    (tmp_path / "c.toml").write_text(
        BASE.replace("kp = 1.2", 'kp = 1.2\nvehicle = "v.toml"').replace(
            "lookahead_base = [2.0, 3.0]", "cg_height = [0.5, 1.0]"
        )
    )
    res = _cli("sweep", "--config", str(tmp_path / "c.toml"), "--out", str(tmp_path / "o.parquet"))
    line = _one_error_line(res)
    assert "[grid] cg_height = [0.5, 1.0]: scenario 1 (grid point cg_height = 1)" in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml", "v.toml"]


def test_a_follow_sweep_refuses_the_step_maps(tmp_path):
    (tmp_path / "c.toml").write_text(BASE)
    res = _cli(
        "sweep", "--config", str(tmp_path / "c.toml"), "--out", str(tmp_path / "o.parquet"),
        "--plot", str(tmp_path / "m.png"),
    )  # fmt: skip
    assert "is a follow sweep ([follow])" in _one_error_line(res)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"]


def test_a_follow_sweep_refuses_the_deployment_options(tmp_path):
    """The deployed controller (delay, quantisation, noise) is a step sweep's: refused with
    [follow] named, also where the loop is digital (without a sample rate the options are
    refused for that first)."""
    (tmp_path / "c.toml").write_text(BASE.replace("kp = 1.2", "kp = 1.2\nsample_rate = 100.0"))
    res = _cli(
        "sweep", "--config", str(tmp_path / "c.toml"), "--out", str(tmp_path / "o.parquet"),
        "--delay-samples", "1",
    )  # fmt: skip
    assert "[follow]: a follow sweep runs its tracker around the ideal loop" in (
        _one_error_line(res)
    )
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"]


def test_a_changed_waypoint_file_is_not_mixed_into_a_resumed_run(tmp_path, monkeypatch):
    w = tmp_path / "w.csv"
    w.write_text("x_m,y_m\n0,0\n10,0\n20,1\n30,0\n40,0\n")
    (tmp_path / "c.toml").write_text(
        BASE.replace('course = "circle:20"', 'path = "w.csv"').replace(
            "[loop]", "[loop]\nchunk_size = 1"
        )
    )
    real = sweep_mod.compute_chunk
    calls = []

    def interrupted(family, cols, threads=None):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(family, cols, threads)

    monkeypatch.setattr(sweep_mod, "compute_chunk", interrupted)
    out = tmp_path / "o.parquet"
    res = _cli("sweep", "--config", str(tmp_path / "c.toml"), "--out", str(out))
    assert res.exit_code == 130 and "1 of 2 chunks" in res.stderr
    monkeypatch.setattr(sweep_mod, "compute_chunk", real)
    w.write_text("x_m,y_m\n0,0\n10,0\n20,2\n30,0\n40,0\n")
    res = _cli("sweep", "--config", str(tmp_path / "c.toml"), "--out", str(out), "--resume")
    line = _one_error_line(res)
    assert "the waypoint file changed" in line and "--overwrite" in line
    res = _cli(
        "sweep", "--config", str(tmp_path / "c.toml"), "--out", str(out), "--resume", "--overwrite"
    )
    assert res.exit_code == 0, res.output
    # every row is of the new file: the first as the single run on it
    t = pq.read_table(out).to_pydict()
    s = paper_setup()
    r = follow(
        s,
        PathRecord.from_csv(w),
        speed=5.0,
        controller=CascadedP(kp=1.2, inner_gain=inner_gain_critical(s.actuator), yaw_rate_gain=0.2),
        tracker_options={"lookahead_base": 2.0},
    )
    assert t["max_cross_track_error"][0] == r.metrics.max_cross_track_error < 1.0


def test_a_speed_scale_scales_the_speed_of_follow(tmp_path):
    (tmp_path / "c.toml").write_text(BASE.replace("[grid]", "[grid]\nspeed_scale = [0.05, 2.0]"))
    pl = plan(load_config(tmp_path / "c.toml"))
    assert list(pl.columns["speed"]) == [0.25, 0.25, 10.0, 10.0]
    assert list(pl.columns["lookahead_base"]) == [2.0, 3.0, 2.0, 3.0]
    assert list(pl.columns["lookahead_gain"]) == [0.3] * 4

"""headingctl follow on the command line: outputs, JSON keys, and bad input (one line, exit 2)."""

from __future__ import annotations

import json

import pytest

from headingctl.cli import main


def run(capsys, *args):
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_json_keys_and_outputs(capsys, tmp_path):
    csv, png = tmp_path / "run.csv", tmp_path / "run.png"
    code, out, err = run(
        capsys, "follow", "--course", "iso3888-2", "--width", "1.5", "--speed", "4",
        "--kp", "1.2", "--yaw-rate-gain", "0.2", "--json", "--csv", str(csv), "--plot", str(png),
    )  # fmt: skip
    assert code == 0, err
    d = json.loads(out)
    for key in ("passed", "max_cross_track_error", "rms_cross_track_error",
                "peak_lateral_acceleration", "first_cone_hit", "course"):  # fmt: skip
        assert key in d
    assert isinstance(d["passed"], bool)
    c = d["course"]
    assert c["name"] == "iso3888-2" and c["length"] == 61.0
    assert [s["end"] - s["start"] for s in c["sections"]] == [12.0, 13.5, 11.0, 12.5, 12.0]
    assert set(c["sections"][0]) == {"start", "end", "lane_center", "width"}
    assert csv.read_text().startswith("time_s,x_m,y_m,heading_rad")
    assert png.stat().st_size > 10_000
    # the outputs are not replaced without --overwrite
    code, out, err = run(capsys, "follow", "--course", "circle:20", "--speed", "4", "--kp", "1",
                         "--csv", str(csv))  # fmt: skip
    assert code == 2 and err.count("\n") == 1 and "exists" in err


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--course", "circle:20", "--path", "p.csv", "--speed", "4", "--kp", "1"],
         "give at most one of --course, --path"),
        (["--course", "circle:20", "--kp", "1"], "give the speed"),
        (["--course", "circle:20", "--speed", "4"], "give the outer gain"),
        (["--course", "iso3888-2", "--speed", "4", "--kp", "1"], "laid out from the vehicle's"),
        (["--course", "circle:-3", "--speed", "4", "--kp", "1"], "circle radius R = -3"),
        (["--course", "spiral:3", "--speed", "4", "--kp", "1"], "course = 'spiral:3'"),
        (["--course", "circle:20", "--speed", "4", "--kp", "1", "--softening", "2"],
         "--softening applies only with --tracker stanley"),
        (["--course", "circle:20", "--speed", "4", "--kp", "1", "--tracker-rate", "30"],
         "--tracker-rate = 30"),
        (["--course", "circle:20", "--speed", "4", "--find-max-speed", "--kp", "1"],
         "cannot be used together"),
        (["--course", "circle:20", "--speed", "4", "--kp", "1", "--speed-range", "2:9"],
         "--speed-range applies only with --find-max-speed"),
        (["--course", "circle:20", "--speed", "4", "--kp", "1", "--animate", "a.mp4"],
         "GIF"),
        (["--course", "circle:20", "--speed", "4", "--kp", "1", "--tracker", "stanley",
          "--gain", "-1"], "--gain = -1.0: must be"),
        (["--course", "circle:20", "--kp", "1", "--tune", "--find-max-speed"],
         "--tune and --find-max-speed cannot be used together"),
        (["--course", "circle:20", "--speed", "4", "--kp", "1", "--tracker", "stanley",
          "--gain", "2", "--tune"], "--tune and --gain cannot be used together"),
        (["--course", "circle:20", "--speed", "4", "--kp", "1", "--tune",
          "--lookahead-base", "3"], "--tune and --lookahead-base cannot be used together"),
        (["--course", "circle:20", "--kp", "1", "--tune"], "give the speed"),
    ],
)  # fmt: skip
def test_bad_input_is_one_line_and_exit_2(capsys, tmp_path, monkeypatch, args, says):
    monkeypatch.chdir(tmp_path)
    code, _out, err = run(capsys, "follow", *args)
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("error: ") and says in err, err
    assert list(tmp_path.iterdir()) == []


def test_a_waypoint_file_with_a_repeated_point_is_refused_by_line(capsys, tmp_path):
    p = tmp_path / "w.csv"
    p.write_text("x_m,y_m\n0,0\n10,0\n10,0\n20,1\n")
    code, _out, err = run(capsys, "follow", "--path", str(p), "--speed", "4", "--kp", "1")
    assert code == 2 and err.count("\n") == 1
    assert "lines 3 and 4" in err and "repeats" in err


def test_find_max_speed_json(capsys):
    code, out, err = run(
        capsys, "follow", "--course", "iso3888-2", "--width", "1.5", "--find-max-speed",
        "--speed-range", "3:6", "--speed-tolerance", "1", "--kp", "1.2",
        "--yaw-rate-gain", "0.2", "--json",
    )  # fmt: skip
    assert code == 0, err
    d = json.loads(out)
    assert set(d) >= {"max_speed", "fails_above", "runs", "course", "at_max_speed"}
    if d["max_speed"] is not None and d["fails_above"] is not None:
        assert d["failing_speed"] - d["max_speed"] <= 1.0


def test_tune_json_keys_the_held_option_and_the_grip_limit(capsys):
    code, out, err = run(
        capsys, "follow", "--course", "sine:1,20", "--speed", "5", "--kp", "1.2",
        "--yaw-rate-gain", "0.2", "--lookahead-gain", "0.4", "--friction", "0.6", "--tune",
        "--step", "0.002",
        "--json",
    )  # fmt: skip
    assert code == 0, err
    d = json.loads(out)
    assert set(d) >= {
        "tuned", "default", "held", "tune_ranges", "max_cross_track_error",
        "max_cross_track_error_default", "rms_cross_track_error_default", "default_metrics",
        "within_grip", "within_grip_default", "grip", "binding_constraint", "binding",
        "friction_source", "runs", "evaluations", "course", "inputs",
    }  # fmt: skip
    assert list(d["tuned"]) == ["lookahead_base"] and d["held"] == {"lookahead_gain": 0.4}
    lo, hi = d["tune_ranges"]["lookahead_base"]
    assert lo <= d["tuned"]["lookahead_base"] <= hi
    assert d["default"] == {"lookahead_base": 2.0}
    assert d["inputs"]["tracker"]["parameters"]["lookahead_gain"]["value"] == 0.4
    assert d["grip"]["friction"] == 0.6 and d["friction_source"] == "--friction"
    assert d["grip"]["max_lateral_acceleration"] == pytest.approx(0.6 * 9.80665, rel=1e-12)
    assert d["within_grip"] and d["peak_lateral_acceleration"] <= 0.6 * 9.80665
    if d["within_grip_default"]:
        assert d["max_cross_track_error"] <= d["max_cross_track_error_default"]
    assert d["max_cross_track_error"] == min(
        e["max_cross_track_error"] for e in d["evaluations"] if e["within_grip"]
    )
    assert d["runs"] == len(d["evaluations"]) and d["binding_constraint"] in (None, "grip", "range")


def test_the_friction_given_is_the_one_reported(capsys):
    code, out, err = run(
        capsys, "follow", "--course", "circle:15", "--laps", "0.2", "--speed", "4", "--kp", "1",
        "--friction", "0.4",
    )  # fmt: skip
    assert code == 0, err
    assert "μ 0.4" in out.splitlines()[0] and "μ 0.9" not in out

"""`headingctl simulate`: JSON keys, files, and one-line errors with exit 2."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from headingctl.cli import app

runner = CliRunner()

METRIC_KEYS = {
    "rise_time",
    "settling_time",
    "overshoot_percent",
    "steady_state_error",
    "peak_steering_angle",
    "peak_steering_rate",
    "peak_voltage",
    "voltage_saturated_fraction",
    "peak_current",
    "peak_lateral_acceleration",
    "iae",
    "stable",
    "settled",
}


def run(*args: str):
    return runner.invoke(app, list(args))


def test_json_has_the_documented_metric_keys_in_si():
    res = run("simulate", "--speed", "4", "--kp", "0.8", "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert set(out) >= METRIC_KEYS
    assert out["stable"] and out["settled"]
    assert out["peak_voltage"] == pytest.approx(20.0)
    assert out["inputs"]["controller"]["kp"] == 0.8
    assert 0.1 < out["peak_steering_angle"] < 0.2  # radians, not degrees


def test_compare_writes_one_figure_and_four_runs(tmp_path):
    fig = tmp_path / "cmp.png"
    res = run(
        "simulate",
        "--speed",
        "10",
        "--kp",
        "0.1",
        "--compare",
        "--json",
        "--plot",
        str(fig),
        "--duration",
        "2",
    )
    assert res.exit_code == 0, res.output
    runs = json.loads(res.stdout)["runs"]
    assert {(r["plant"], r["actuator"]) for r in runs} == {
        (p, a) for p in ("dynamic", "kinematic") for a in ("motor", "ideal")
    }
    assert fig.stat().st_size > 10_000
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_csv_export_and_no_silent_overwrite(tmp_path):
    out = tmp_path / "run.csv"
    res = run("simulate", "--speed", "4", "--kp", "0.8", "--csv", str(out), "--duration", "1")
    assert res.exit_code == 0, res.output
    lines = out.read_text().splitlines()
    assert lines[0].startswith("time_s,reference_rad,heading_rad")
    assert len(lines) == 1 + 1001
    before = out.read_text()
    res = run("simulate", "--speed", "4", "--kp", "0.5", "--csv", str(out), "--duration", "1")
    assert res.exit_code == 2 and "exists" in res.stderr
    assert out.read_text() == before
    res = run(
        "simulate",
        "--speed",
        "4",
        "--kp",
        "0.5",
        "--csv",
        str(out),
        "--duration",
        "1",
        "--overwrite",
    )
    assert res.exit_code == 0 and out.read_text() != before


def test_reference_csv_is_followed(tmp_path):
    ref = tmp_path / "ref.csv"
    ref.write_text("time_s,heading_deg\n0,0\n1,10\n3,10\n")
    res = run("simulate", "--speed", "4", "--kp", "0.8", "--reference-csv", str(ref), "--json")
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out["inputs"]["reference"]["kind"] == "series"


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--duration", "0"], "duration"),
        (["--duration", "-2"], "duration"),
        (["--sample-rate", "0"], "--sample-rate"),
        (["--sample-rate", "-10"], "--sample-rate"),
        (["--kp", "0"], "kp"),
        (["--kp", "-0.5"], "kp"),
        (["--inner-gain", "0"], "--inner-gain"),
        (["--target-deg", "0"], "target"),
        (["--speed", "0"], "speed"),
        (["--speed", "-3"], "speed"),
        (["--duration", "20000", "--step", "1e-3"], "steps"),
    ],
)
def test_bad_input_is_one_line_exit_2(args, fragment):
    base = {"--speed": "4", "--kp": "0.8"}
    argv = ["simulate"]
    for k, v in base.items():
        if k not in args:
            argv += [k, v]
    res = run(*argv, *args)
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and fragment in lines[0], res.stderr
    assert "Traceback" not in res.output


@pytest.mark.parametrize(
    ("content", "fragment"),
    [
        ("time_s,heading_deg\n0,0\n0,5\n", "does not increase"),
        ("t,h\n0,0\n1,5\n", "header"),
        ("time_s,heading_deg\n0,abc\n1,5\n", "line 2"),
        ("time_s,heading_deg\n0,0\n", "at least two rows"),
        ("time_s,heading_deg\n1,0\n2,5\n", "first time must be 0"),
        ("time_s,heading_deg\n0,0\n1,0\n", "nothing to track"),
    ],
)
def test_bad_reference_csv_is_one_line_exit_2(tmp_path, content, fragment):
    ref = tmp_path / "ref.csv"
    ref.write_text(content)
    res = run("simulate", "--speed", "4", "--kp", "0.8", "--reference-csv", str(ref))
    assert res.exit_code == 2
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and fragment in lines[0], res.stderr
    assert str(ref) in lines[0]


def test_missing_reference_csv_is_one_line(tmp_path):
    res = run(
        "simulate", "--speed", "4", "--kp", "0.8", "--reference-csv", str(tmp_path / "nope.csv")
    )
    assert res.exit_code == 2 and "no such file" in res.stderr


def test_usage_errors_are_one_line_through_the_entry_point():
    import subprocess
    import sys

    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from headingctl.cli import main; "
            "sys.exit(main(['simulate', '--speed', '4', '--kpp', '0.8']))",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "No such option: --kpp" in lines[0]


def test_compare_csv_refuses_to_overwrite_any_run_file(tmp_path):
    base = tmp_path / "f.csv"
    (tmp_path / "f-dynamic-motor.csv").write_text("mine")
    res = run(
        "simulate",
        "--speed",
        "4",
        "--kp",
        "0.8",
        "--compare",
        "--csv",
        str(base),
        "--duration",
        "1",
    )
    assert res.exit_code == 2 and "f-dynamic-motor.csv: exists" in res.stderr
    assert (tmp_path / "f-dynamic-motor.csv").read_text() == "mine"
    assert not (tmp_path / "f-dynamic-ideal.csv").exists()


@pytest.mark.parametrize(
    ("name", "fragment"), [("nope/x.png", "does not exist"), ("x.txt", "unsupported file type")]
)
def test_bad_plot_paths_are_refused_before_any_work(tmp_path, name, fragment):
    res = run("simulate", "--speed", "4", "--kp", "0.8", "--plot", str(tmp_path / name))
    assert res.exit_code == 2 and fragment in res.stderr


def test_unstable_inner_gain_is_warned_and_flagged():
    res = run("simulate", "--speed", "4", "--kp", "0.8", "--inner-gain", "200", "--json")
    assert res.exit_code == 0
    assert "stability limit" in res.stderr
    out = json.loads(res.stdout)
    assert not out["settled"] and "actuator limit cycle" in out["reason"]

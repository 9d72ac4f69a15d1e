"""``headingctl fit`` at the command line: its outputs, and one clear line for each bad log.

Every bad log is a good one with one thing wrong; each must exit 2 with exactly one
``error:`` line naming the file (and the column and line where there is one), and leave
no output behind.
"""

from __future__ import annotations

import importlib
import json
import os
import warnings
from pathlib import Path

import numpy as np
import pytest

import headingctl as hc
from headingctl.cli import main
from headingctl.fit.report import FitWarning

from . import test_io_contract
from .test_fit import TRUTH, csv_columns, noisy, truth_log, write_csv

#: A tmpfs under tmp_path, read-only or small (skips where mounting is refused).
mount = test_io_contract.mount
leftovers = test_io_contract.leftovers


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("warning: ")]
    assert len(lines) == 1, err
    assert lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture
def good(tmp_path) -> Path:
    """A log of 2.5 s at 50 Hz, 10 m/s, stiffness 25 % off, noise and a gyro bias."""
    return write_csv(tmp_path / "drive.csv", csv_columns(noisy(truth_log(), 3, bias=0.01)))


def text_of(path: Path) -> str:
    return path.read_text(encoding="utf-8")


def edited(path: Path, new: str, name: str = "bad.csv") -> Path:
    p = path.with_name(name)
    p.write_text(new, encoding="utf-8")
    return p


def run(*args: str) -> int:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FitWarning)
        return main(list(args))


def test_fit_json_has_the_fields_intervals_fit_quality_and_inputs(good, capsys):
    assert run("fit", "--log", str(good), "--fit", "stiffness", "--json") == 0
    doc = json.loads(capsys.readouterr().out)
    for field, truth in zip(
        ("cornering_stiffness_front_axle", "cornering_stiffness_rear_axle"), TRUTH, strict=True
    ):
        e = doc["estimates"][field]
        assert {"value", "ci_low", "ci_high", "unit", "identifiable"} <= set(e)
        assert e["identifiable"] and e["unit"] == "N/rad"
        assert e["ci_low"] < truth < e["ci_high"]
    fit = doc["fit"][str(good)]["stiffness"]
    assert set(fit["nrmse"]) == {"yaw_rate", "lateral_acceleration"}
    assert fit["vaf"]["yaw_rate"] > 99
    assert fit["gyro_bias"]["ci_low"] < 0.01 < fit["gyro_bias"]["ci_high"]
    import hashlib

    log = doc["inputs"]["logs"][0]
    assert log["name"] == str(good)
    assert log["sha256"] == hashlib.sha256(good.read_bytes()).hexdigest()
    assert doc["inputs"]["vehicle"]["source"] == "built-in paper vehicle"
    assert doc["inputs"]["version"] == hc.__version__


def test_fit_out_writes_a_vehicle_that_loads_and_plots(good, tmp_path, capsys):
    out = tmp_path / "fitted"
    assert run("fit", "--log", str(good), "--fit", "stiffness", "--out", str(out)) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == [
        "fit.json",
        "stiffness-drive.png",
        "understeer-drive.png",
        "vehicle.toml",
    ] or names == ["fit.json", "stiffness-drive.png", "vehicle.toml"]
    assert (out / "stiffness-drive.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    fitted = hc.load_setup(out / "vehicle.toml")
    doc = json.loads(text_of(out / "fit.json"))
    assert fitted.axle_stiffness[0] == doc["estimates"]["cornering_stiffness_front_axle"]["value"]
    assert hashlib_of(good) in text_of(out / "vehicle.toml")
    capsys.readouterr()
    # again: the files are there, so refused without --overwrite, replaced with it
    before = text_of(out / "vehicle.toml")
    assert run("fit", "--log", str(good), "--fit", "stiffness", "--out", str(out)) == 2
    assert "--overwrite" in one_error_line(capsys)
    assert text_of(out / "vehicle.toml") == before
    assert (
        run("fit", "--log", str(good), "--fit", "stiffness", "--out", str(out), "--overwrite") == 0
    )


def hashlib_of(p: Path) -> str:
    import hashlib

    return hashlib.sha256(p.read_bytes()).hexdigest()


def _bad_cases(good: Path) -> list[tuple[str, Path, list[str], str]]:
    text = text_of(good)
    head, *rows = text.splitlines()
    cols = head.split(",")
    ti = cols.index("time_s")
    yi = cols.index("yaw_rate_rad_per_s")

    def with_rows(new_rows: list[str], name: str) -> Path:
        return edited(good, "\n".join([head, *new_rows]) + "\n", name)

    def cell(row: str, k: int, value: str) -> str:
        c = row.split(",")
        c[k] = value
        return ",".join(c)

    swapped = list(rows)
    swapped[20], swapped[21] = swapped[21], swapped[20]
    nan_col = [cell(r, yi, "nan") for r in rows]
    word = list(rows)
    word[5] = cell(rows[5], yi, "oops")
    short = list(rows)
    short[7] = ",".join(rows[7].split(",")[:-1])
    missing = [",".join(c for k, c in enumerate(r.split(",")) if k != yi) for r in [head, *rows]]
    dup = head.replace("yaw_rate_rad_per_s", "time_s")
    return [
        (
            "missing column",
            edited(good, "\n".join(missing) + "\n", "missing.csv"),
            [],
            "needs 'yaw_rate_rad_per_s'",
        ),
        (
            "missing column, stage",
            edited(good, "\n".join(missing) + "\n", "missing2.csv"),
            ["--fit", "stiffness"],
            "needs column 'yaw_rate_rad_per_s'",
        ),
        ("time not increasing", with_rows(swapped, "order.csv"), [], "does not increase"),
        ("all NaN", with_rows(nan_col, "nan.csv"), [], "no number"),
        ("not a number", with_rows(word, "word.csv"), [], "'oops' is not a number"),
        ("field count", with_rows(short, "short.csv"), [], "fields, the header has"),
        (
            "duplicate column",
            edited(good, "\n".join([dup, *rows]) + "\n", "dup.csv"),
            [],
            "appears twice",
        ),
        ("empty", edited(good, "", "empty.csv"), [], "empty"),
        ("speed twice", good, ["--speed", "10"], "--speed is for logs without one"),
        ("unknown signal", good, ["--columns", "gyro=yaw_rate_rad_per_s"], "unknown signal"),
        ("unknown unit", good, ["--columns", "yaw_rate=yaw_rate_rad_per_s:rpm"], "unit"),
        ("mapped column absent", good, ["--columns", "yaw_rate=gyro_z"], "no column 'gyro_z'"),
        ("stage columns", good, ["--fit", "actuator"], "motor_voltage_V"),
        ("too few rows", with_rows(rows[:5], "few.csv"), [], "at least"),
        (
            "time in a column",
            with_rows([cell(r, ti, "x") for r in rows], "t.csv"),
            [],
            "is not a number",
        ),
    ]


def test_bad_logs_give_one_error_line_and_status_2(good, capsys, tmp_path):
    for what, path, extra, message in _bad_cases(good):
        out = tmp_path / f"out-{what.replace(' ', '-')}"
        code = run("fit", "--log", str(path), *extra, "--out", str(out))
        line = one_error_line(capsys)
        assert code == 2, (what, line)
        assert message in line, (what, line)
        if "--speed" not in extra and "--columns" not in extra:
            assert str(path) in line, (what, line)
        assert not out.exists() or not any(out.iterdir()), what


def test_a_fifo_a_folder_and_a_non_utf8_file_are_refused(good, tmp_path, capsys):
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    assert run("fit", "--log", str(fifo)) == 2
    assert "named pipe" in one_error_line(capsys)
    assert run("fit", "--log", str(tmp_path)) == 2
    assert "directory" in one_error_line(capsys)
    latin = tmp_path / "latin.csv"
    latin.write_bytes(good.read_bytes().replace(b"time_s", b"t\xe9_s", 1))
    assert run("fit", "--log", str(latin)) == 2
    assert "UTF-8" in one_error_line(capsys)
    assert run("fit", "--log", str(tmp_path / "absent.csv")) == 2
    assert "no such file" in one_error_line(capsys)


def test_conflicting_options_are_refused(good, capsys):
    assert run("fit", "--log", str(good), "--overwrite") == 2
    assert "--overwrite applies only with --out" in one_error_line(capsys)
    assert run("fit", "--log", str(good), "--log", str(good)) == 2
    assert "given twice" in one_error_line(capsys)
    assert run("fit", "--log", str(good), "--speed", "-3") == 2
    assert "--speed" in one_error_line(capsys)
    assert run("design", "--speeds", "10", "--uncertainty", "fit.json") == 2
    assert "--uncertainty applies only with --robust" in one_error_line(capsys)


def test_a_log_without_speed_takes_speed_and_warns_of_defects(tmp_path, capsys):
    sig = noisy(truth_log(), 6)
    del sig["speed"]
    sig["lateral_acceleration"][40] = np.nan
    path = write_csv(tmp_path / "nospeed.csv", csv_columns(sig))
    assert run("fit", "--log", str(path), "--fit", "stiffness") == 2
    assert "--speed" in one_error_line(capsys)
    assert main(["fit", "--log", str(path), "--fit", "stiffness", "--speed", "10"]) == 0
    out = capsys.readouterr()
    assert "cornering_stiffness_front_axle" in out.out
    warned = [ln for ln in out.err.splitlines() if ln.startswith("warning: ")]
    assert any("'lateral_acceleration_m_per_s2'" in w and "line 42" in w for w in warned), out.err


def test_design_takes_the_fitted_box(good, tmp_path, capsys):
    out = tmp_path / "fitted"
    assert run("fit", "--log", str(good), "--fit", "stiffness", "--out", str(out)) == 0
    capsys.readouterr()
    fit = json.loads(text_of(out / "fit.json"))
    e = fit["estimates"]["cornering_stiffness_front_axle"]
    # the box is about the fitted vehicle: the paper's is refused
    assert run("design", "--speeds", "10", "--robust", "--uncertainty", str(out / "fit.json")) == 2
    assert "give the fitted vehicle" in one_error_line(capsys)
    assert (
        run(
            "design",
            "--speeds",
            "10",
            "--robust",
            "--samples",
            "2",
            "--friction",  # the box is the subject: the linear plant's design
            "none",
            "--uncertainty",
            str(out / "fit.json"),
            "--vehicle",
            str(out / "vehicle.toml"),
            "--json",
        )
        == 0
    )
    doc = json.loads(capsys.readouterr().out)
    u = doc["inputs"]["uncertainty"]
    assert u["source"] == str(out / "fit.json")
    assert u["front_stiffness"] == pytest.approx(
        max(e["value"] - e["ci_low"], e["ci_high"] - e["value"]) / e["value"]
    )
    assert u["mass"] == 0.10
    assert doc["designs"][0]["robust"]["cases"] == 1 + 16 + 2


# ------------------------------------------------------------------------ the --out contract


class _NoFit:
    """Stands in for the fit: records that it was called, and does no work."""

    calls = 0

    def __call__(self, *args, **kwargs):
        type(self).calls += 1
        raise RuntimeError("the fit ran")


@pytest.fixture
def no_fit(monkeypatch):
    rec = _NoFit()
    _NoFit.calls = 0
    monkeypatch.setattr(importlib.import_module("headingctl.fit.report"), "run_fit", rec)
    return rec


@pytest.mark.parametrize("name", ["fitted", ""])
def test_a_read_only_out_is_refused_before_the_fit(good, name, mount, no_fit, capsys):
    ro = mount("ro", "ro")
    assert main(["fit", "--log", str(good), "--out", str(ro / name)]) == 2
    line = one_error_line(capsys)
    assert str(ro) in line and "Read-only file system" in line, line
    assert _NoFit.calls == 0
    assert list(ro.iterdir()) == []


def test_a_full_disk_is_one_line_and_leaves_nothing_that_blocks_the_next_run(good, mount, capsys):
    """vehicle.toml and fit.json fit in 12 kB, a plot does not: the failed write is one line,
    exit 2, and the files already written are removed (they would refuse the next run)."""
    full = mount("full", "size=12k")
    assert run("fit", "--log", str(good), "--fit", "stiffness", "--out", str(full)) == 2
    assert "No space left on device" in one_error_line(capsys)
    assert list(full.iterdir()) == []


def test_a_bad_log_leaves_no_out_folder_behind(good, tmp_path, capsys):
    bad = edited(good, "time_s,yaw_rate_rad_per_s\n0,1\n", "short.csv")
    out = tmp_path / "new"
    assert run("fit", "--log", str(bad), "--out", str(out)) == 2
    one_error_line(capsys)
    assert not out.exists()
    mine = tmp_path / "mine"
    mine.mkdir()
    assert run("fit", "--log", str(bad), "--out", str(mine)) == 2
    one_error_line(capsys)
    assert mine.is_dir()  # the user's folder stays


@pytest.mark.parametrize(
    ("make", "extra"),
    [
        (["fitted/vehicle.toml/"], ["--overwrite"]),  # a folder where a file goes
        (["fitted/stiffness-drive.png/"], ["--overwrite"]),
        (["fitted"], []),  # a file where the folder goes
        (["fitted/actuator-drive.png"], []),  # another stage's file, without --overwrite
    ],
)
def test_an_out_in_the_way_is_refused_before_the_fit(good, make, extra, tmp_path, no_fit, capsys):
    for m in make:
        p = tmp_path / m.rstrip("/")
        p.parent.mkdir(parents=True, exist_ok=True)
        p.mkdir() if m.endswith("/") else p.write_text("mine")
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    assert (
        main(
            [
                "fit",
                "--log",
                str(good),
                "--fit",
                "stiffness",
                "--out",
                str(tmp_path / "fitted"),
                *extra,
            ]
        )
        == 2
    )
    one_error_line(capsys)
    assert _NoFit.calls == 0
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before
    assert leftovers(tmp_path) == []


def test_overwrite_removes_another_fits_plots(good, tmp_path, capsys):
    """A plot of a stage this fit does not run, left by an earlier fit, does not stay beside
    the new fit.json once --overwrite has let the fit replace its files."""
    out = tmp_path / "fitted"
    out.mkdir()
    (out / "actuator-drive.png").write_bytes(b"an earlier fit's plot")
    (out / "notes.txt").write_text("mine")
    assert (
        run("fit", "--log", str(good), "--fit", "stiffness", "--out", str(out), "--overwrite") == 0
    )
    names = {p.name for p in out.iterdir()}
    assert "actuator-drive.png" not in names
    assert {"notes.txt", "vehicle.toml", "fit.json", "stiffness-drive.png"} <= names
    assert leftovers(tmp_path) == []


def test_the_example_drives_give_the_true_stiffnesses(capsys):
    """The README's example: examples/fit-drive-*.csv, made by examples/make_fit_logs.py with
    the stiffnesses front +25 %, rear −25 % of the paper's, noise and a gyro bias of 0.01
    rad/s: both intervals hold the truth, each log's bias interval holds 0.01 rad/s."""
    root = Path(__file__).resolve().parents[1] / "examples"
    logs = [str(root / f"fit-drive-{v}mps.csv") for v in (10, 15)]
    argv = ["fit", "--fit", "stiffness", "--json"]
    for p in logs:
        argv += ["--log", p]
    assert run(*argv) == 0
    doc = json.loads(capsys.readouterr().out)
    cf, cr = hc.paper_setup().axle_stiffness
    for field, truth in (
        ("cornering_stiffness_front_axle", 1.25 * cf),
        ("cornering_stiffness_rear_axle", 0.75 * cr),
    ):
        e = doc["estimates"][field]
        assert e["ci_low"] < truth < e["ci_high"], (field, e, truth)
        assert abs(e["value"] / truth - 1) < 0.02
    for p in logs:
        b = doc["fit"][p]["stiffness"]["gyro_bias"]
        assert b["ci_low"] < 0.01 < b["ci_high"]
        assert doc["validation"][p]["stiffness"]["vaf"]["yaw_rate"] > 99

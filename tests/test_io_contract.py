"""The error contract at the edges: files, options, memory and the last guard.

Every output location is checked before the work (on a read-only mount too), outputs are
written whole or not at all, inputs that are not regular files are refused at once,
contradicting options are refused, an unexpected exception is one line that says it is a
bug, Ctrl-C is one line, and a run that would not fit in memory is refused before it
allocates.
"""

from __future__ import annotations

import csv
import importlib
import io
import json
import os
import shutil
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

import headingctl
import headingctl.cli as cli
import headingctl.design
from headingctl.cli import main
from headingctl.control import CascadedP, inner_gain_critical
from headingctl.fileio import FileAccessError, read_text
from headingctl.paper import paper_setup
from headingctl.sim import Reference, Scenario, engine, simulate, stepping
from headingctl.sim.engine import MemoryLimitError, memory_estimate

ROOT = Path(__file__).resolve().parents[1]
#: The console script, run by this interpreter on this checkout's sources.
HEADINGCTL = [sys.executable, "-c", "import sys; from headingctl.cli import main; sys.exit(main())"]


# ------------------------------------------------------------------------------ helpers


def one_error_line(capsys) -> str:
    """stderr of the last call: exactly one line, ``error: ...``, no traceback."""
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


def leftovers(folder: Path) -> list[str]:
    """Temporary or probe files anywhere under ``folder``."""
    return sorted(
        str(p.relative_to(folder))
        for p in folder.rglob("*")
        if p.name.endswith(".tmp") or p.name.startswith(".headingctl-probe")
    )


class Recorder:
    """Stands in for a library function: records each call and does no work."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self, *args, **kwargs):
        self.calls += 1
        raise RuntimeError("the work started")


@pytest.fixture
def work(monkeypatch):
    """Replace the work of every command that writes files by a recorder."""
    rec = Recorder()
    monkeypatch.setattr(cli, "simulate", rec)
    monkeypatch.setattr(headingctl.design, "design_at", rec)
    monkeypatch.setattr(headingctl.design, "build_schedule", rec)
    # the module, not the function of the same name that headingctl.report exports
    monkeypatch.setattr(importlib.import_module("headingctl.report.reproduce"), "reproduce", rec)
    return rec


@pytest.fixture
def mount(tmp_path):
    """``mount(name, options)``: a tmpfs under tmp_path (read-only: ``"ro"``), unmounted after.

    Skips where mounting is refused (not root, or no mount rights in a container).
    """
    made: list[Path] = []

    def _mount(name: str, options: str) -> Path:
        d = tmp_path / name
        d.mkdir()
        if shutil.which("mount") is None:
            pytest.skip("no mount command: cannot make a read-only or a full folder")
        r = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(d)],
            capture_output=True,
            text=True,
            check=False,
        )
        if r.returncode != 0:
            pytest.skip(
                f"mounting a tmpfs is refused here ({r.stderr.strip()}): a read-only "
                "or full folder cannot be made without it (root makes chmod useless)"
            )
        made.append(d)
        return d

    yield _mount
    for d in reversed(made):
        subprocess.run(["umount", str(d)], check=False)


# ------------------------------------------------------- 1. unwritable outputs, before the work

SIM = ["simulate", "--speed", "4", "--kp", "0.8", "--duration", "1"]


@pytest.mark.parametrize(
    ("argv", "name"),
    [
        ([*SIM, "--csv"], "a.csv"),
        ([*SIM, "--plot"], "a.png"),
        ([*SIM, "--compare", "--csv"], "a.csv"),
        (["design", "--speeds", "4", "--out"], "page"),
        (["reproduce", "--out"], "report"),
        (["reproduce", "--out"], ""),  # the read-only folder itself
        (["design", "--speeds", "4", "--out"], ""),
        (["schedule", "--speed-range", "4:12", "--points", "3", "--out"], "s.toml"),
    ],
)
def test_an_unwritable_output_is_refused_before_the_work(argv, name, mount, work, capsys):
    ro = mount("ro", "ro")
    t0 = time.perf_counter()
    assert main([*argv, str(ro / name)]) == 2
    elapsed = time.perf_counter() - t0
    line = one_error_line(capsys)
    assert f"{ro}" in line and "Read-only file system" in line, line
    assert work.calls == 0  # no simulation, design or stage ran
    assert elapsed < 5.0  # a full run takes 10-40 s
    assert list(ro.iterdir()) == []


@pytest.mark.parametrize(
    ("argv", "make"),
    [
        # a folder where the file goes, with --overwrite
        ([*SIM, "--overwrite", "--csv", "{t}/x.csv"], ["x.csv/"]),
        ([*SIM, "--overwrite", "--plot", "{t}/x.png"], ["x.png/"]),
        (["schedule", "--overwrite", "--out", "{t}/s.toml"], ["s.toml/"]),
        (["design", "--speeds", "4", "--overwrite", "--out", "{t}/d"], ["d/design.html/"]),
        (["design", "--speeds", "4", "10", "--overwrite", "--out", "{t}/d"], ["d/bode_10mps.png/"]),
        (["reproduce", "--overwrite", "--out", "{t}/r"], ["r/report.html/"]),
        (["reproduce", "--overwrite", "--out", "{t}/r"], ["r/traces/4mps-dynamic-motor.csv/"]),
        # a file where a folder goes
        (["reproduce", "--out", "{t}/r"], ["r/", "r/traces"]),
        (["reproduce", "--out", "{t}/r"], ["r"]),
        (["design", "--speeds", "4", "--out", "{t}/d"], ["d"]),
        # a folder that does not exist
        ([*SIM, "--csv", "{t}/no/x.csv"], []),
        (["reproduce", "--out", "{t}/no/r"], []),
    ],
)
def test_an_output_location_in_the_way_is_refused_before_the_work(
    argv, make, tmp_path, work, capsys
):
    for m in make:
        p = tmp_path / m.rstrip("/")
        p.parent.mkdir(parents=True, exist_ok=True)
        p.mkdir() if m.endswith("/") else p.write_text("mine")
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    assert main([a.format(t=tmp_path) for a in argv]) == 2
    one_error_line(capsys)
    assert work.calls == 0
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before
    assert leftovers(tmp_path) == []


def test_a_full_disk_is_one_line_and_leaves_no_temporary_file(mount, capsys):
    full = mount("full", "size=64k")  # the 5 s run's CSV is about 1.2 MB
    assert main([*SIM[:-1], "5", "--csv", str(full / "a.csv")]) == 2
    assert "No space left on device" in one_error_line(capsys)
    assert list(full.iterdir()) == []


def test_a_failed_write_keeps_the_old_file_and_removes_its_temporary(tmp_path, monkeypatch):
    from headingctl.fileio import replacing

    target = tmp_path / "a.txt"
    target.write_text("old")
    with (
        pytest.raises(FileAccessError, match=r"a\.txt: cannot be written"),
        replacing(target) as tmp,
    ):
        tmp.write_text("half")
        raise OSError(28, "No space left on device")
    assert target.read_text() == "old" and leftovers(tmp_path) == []


def test_oserror_that_escapes_a_command_is_one_line(monkeypatch, capsys):
    def denied(*args, **kwargs):
        raise PermissionError(13, "Permission denied", "/some/file")

    monkeypatch.setattr(cli, "simulate", denied)
    assert main(SIM) == 2
    assert one_error_line(capsys) == "error: /some/file: Permission denied"


# ------------------------------------------------------------------ 2. non-regular inputs


#: Runs main() on each command line of a JSON object and prints, after each, the exit
#: codes and stderr so far: a run that blocks still leaves the earlier ones' results.
_RUN_EACH = """
import contextlib, io, json, sys
from headingctl.cli import main
done = {}
for key, argv in json.loads(sys.argv[1]).items():
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(argv)
    done[key] = [code, err.getvalue()]
    print(json.dumps(done), flush=True)
"""


def test_a_fifo_as_any_input_is_refused_at_once(tmp_path):
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    cases = {
        "--vehicle": ["identify", "--vehicle", str(fifo)],
        "--config": ["sweep", "--config", str(fifo), "--out", str(tmp_path / "t.parquet")],
        "--reference-csv": [*SIM, "--reference-csv", str(fifo)],
        "--schedule": ["simulate", "--speed", "4", "--schedule", str(fifo)],
    }
    # in a subprocess with a timeout: a regression blocks on the pipe, not the suite
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    p = subprocess.Popen(
        [sys.executable, "-c", _RUN_EACH, json.dumps(cases)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        out, err = p.communicate(timeout=60)
    except subprocess.TimeoutExpired:
        p.kill()
        out, err = p.communicate()
    lines = out.strip().splitlines()
    results = json.loads(lines[-1]) if lines else {}
    blocked = next((k for k in cases if k not in results), None)
    assert blocked is None, f"{blocked}: blocked on the FIFO or failed ({err.strip()[-300:]})"
    for k, (code, text) in results.items():
        what = {"--reference-csv": "a CSV file", "--config": "a sweep config (TOML)"}.get(
            k, "a TOML file"
        )
        assert code == 2 and text == f"error: {fifo}: is a named pipe (FIFO), not {what}\n", (
            k,
            text,
        )


def test_read_text_refuses_a_folder_and_a_device(tmp_path):
    with pytest.raises(FileAccessError, match="is a directory, not a TOML file"):
        read_text(tmp_path, what="a TOML file")
    with pytest.raises(FileAccessError, match="is a device, not a TOML file"):
        read_text("/dev/null", what="a TOML file")


def test_a_csv_with_a_byte_order_mark_is_read(tmp_path):
    text = "time_s,heading_deg\r\n0,0\r\n1,10\r\n3,10\r\n"
    plain, bom = tmp_path / "plain.csv", tmp_path / "bom.csv"
    plain.write_text(text, encoding="utf-8")
    bom.write_text(text, encoding="utf-8-sig")  # as spreadsheet programs save CSV
    assert bom.read_bytes().startswith(b"\xef\xbb\xbf")
    a, b = Reference.from_csv(plain), Reference.from_csv(bom)
    np.testing.assert_array_equal(a.times, b.times)
    np.testing.assert_array_equal(a.values, b.values)


# ------------------------------------------------------------------ 3. conflicting options


@pytest.mark.parametrize(
    ("argv", "named"),
    [
        (
            [*SIM, "--reference-csv", "r.csv", "--reference", "ramp"],
            ("--reference-csv", "--reference"),
        ),
        (
            [*SIM, "--reference-csv", "r.csv", "--reference", "step"],
            ("--reference-csv", "--reference"),
        ),
        (
            [*SIM, "--reference-csv", "r.csv", "--target-deg", "10"],
            ("--reference-csv", "--target-deg"),
        ),
        (
            [*SIM, "--reference-csv", "r.csv", "--ramp-time", "2"],
            ("--reference-csv", "--ramp-time"),
        ),
        ([*SIM, "--ramp-time", "2"], ("--ramp-time", "--reference ramp")),
        ([*SIM, "--reference", "step", "--ramp-time", "2"], ("--ramp-time", "--reference ramp")),
        (["simulate", "--speed", "4", "--schedule", "s.toml", "--kp", "1"], ("--schedule", "--kp")),
        (
            ["simulate", "--speed", "4", "--schedule", "s.toml", "--yaw-rate-gain", "0.1"],
            ("--schedule", "--yaw-rate-gain"),
        ),
        ([*SIM, "--compare", "--plant", "kinematic"], ("--compare", "--plant")),
        ([*SIM, "--compare", "--actuator", "motor"], ("--compare", "--actuator")),
        ([*SIM, "--actuator", "ideal", "--inner-gain", "3"], ("--inner-gain", "--actuator motor")),
        ([*SIM, "--overwrite"], ("--overwrite", "--csv", "--plot")),
        (["identify", "--template", "--vehicle", "v.toml"], ("--template", "--vehicle")),
        (["identify", "--template", "--json"], ("--template", "--json")),
        (["design", "--speeds", "4", "--overwrite"], ("--overwrite", "--out")),
        (
            ["design", "--speeds", "4", "--inner-gain", "1", "--inner-bandwidth", "50"],
            ("--inner-gain", "--inner-bandwidth", "at most one"),
        ),
        (
            ["schedule", "--inner-damping", "0.7", "--inner-bandwidth", "50"],
            ("--inner-damping", "--inner-bandwidth", "at most one"),
        ),
    ],
)
def test_conflicting_options_are_refused_before_anything_is_read(
    argv, named, tmp_path, monkeypatch, work, capsys
):
    monkeypatch.chdir(tmp_path)  # the files named do not exist: nothing may read them
    assert main(argv) == 2
    line = one_error_line(capsys)
    for n in named:
        assert n in line, line
    assert work.calls == 0


def test_consistent_options_are_accepted(tmp_path, capsys):
    assert (
        main([*SIM, "--reference", "ramp", "--ramp-time", "0.5", "--target-deg", "10", "--json"])
        == 0
    )
    assert json.loads(capsys.readouterr().out)["inputs"]["reference"]["kind"] == "ramp"
    ref = tmp_path / "r.csv"
    ref.write_text("time_s,heading_deg\n0,0\n1,10\n")
    assert main([*SIM, "--reference-csv", str(ref), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["inputs"]["reference"]["kind"] == "series"
    assert main([*SIM, "--actuator", "motor", "--inner-gain", "3", "--json"]) == 0


# ------------------------------------------------------------------------ 4. the last guard


def test_an_unexpected_exception_is_one_line_naming_a_bug(monkeypatch, capsys):
    def broken(*args, **kwargs):
        raise RuntimeError("boom\nsecond line")

    monkeypatch.setattr(cli, "simulate", broken)
    assert main(SIM) == 1
    line = one_error_line(capsys)
    assert "bug in headingctl" in line and headingctl.__version__ in line
    assert "RuntimeError: boom" in line and "second line" not in line
    assert "headingctl simulate --speed 4 --kp 0.8 --duration 1" in line  # what to report
    assert "report it to" in line and "--debug" in line


def test_debug_shows_the_traceback(monkeypatch, capsys):
    def broken(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(cli, "simulate", broken)
    assert main(["--debug", *SIM]) == 1
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "in broken" in err
    assert "RuntimeError: boom" in err


def test_the_guard_holds_when_the_app_is_called_without_main(monkeypatch):
    from typer.testing import CliRunner

    monkeypatch.setattr(cli, "simulate", lambda *a, **k: 1 / 0)
    res = CliRunner().invoke(cli.app, SIM)
    assert res.exit_code == 1
    assert res.stderr.startswith("error: internal error, a bug in headingctl")
    assert len(res.stderr.strip().splitlines()) == 1


def test_ctrl_c_is_one_line_and_exit_130(monkeypatch, capsys):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "simulate", interrupted)
    assert main(SIM) == 130
    assert capsys.readouterr().err == "interrupted\n"
    monkeypatch.setattr(headingctl.design, "design_at", interrupted)
    assert main(["design", "--speeds", "4"]) == 130
    assert capsys.readouterr().err.strip().splitlines()[-1] == "interrupted"


def test_a_real_sigint_is_one_line_and_exit_130(tmp_path):
    """SIGINT to a running ``headingctl reproduce``: the console script says so and stops."""
    import signal

    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    p = subprocess.Popen(
        [*HEADINGCTL, "reproduce", "--out", str(tmp_path / "r")],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        # a job started in the background inherits SIGINT ignored, and Python then installs
        # no handler: give the child the default, as a terminal's foreground job has
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (tmp_path / "r").exists():
            time.sleep(0.05)  # the folder is made once the checks passed: the work started
        time.sleep(0.3)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        p.kill()
    assert p.returncode == 130, err
    assert err.rstrip().endswith("interrupted") and "Traceback" not in err


# ------------------------------------------------------------------------------ 5. memory


def _scenario(**kw) -> Scenario:
    s = paper_setup()
    c = CascadedP(kp=0.8, inner_gain=inner_gain_critical(s.actuator))
    return Scenario(setup=s, speed=4.0, controller=c, **kw)


@pytest.mark.parametrize(
    ("plant", "actuator", "rate"),
    [
        ("dynamic", "motor", None),
        ("dynamic", "ideal", None),
        ("kinematic", "motor", None),
        ("kinematic", "ideal", None),
        ("dynamic", "motor", 100.0),
        ("dynamic", "ideal", 100.0),
    ],
)
def test_the_memory_estimate_bounds_what_a_run_allocates(plant, actuator, rate):
    sc = _scenario(plant=plant, actuator=actuator, duration=100.0, sample_rate=rate)
    simulate(_scenario(plant=plant, actuator=actuator, duration=0.1, sample_rate=rate))  # warm
    tracemalloc.start()
    try:
        r = simulate(sc)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    est = memory_estimate(sc)
    assert r.time.size == 100_001
    # the estimate counts every array and up to 8 sample-length temporaries; the engine
    # holds fewer temporaries at its peak (measured 6-14 % below the estimate)
    assert peak <= est <= 1.2 * peak, (peak, est)


def test_a_run_too_large_for_memory_is_refused_before_it_allocates(monkeypatch):
    monkeypatch.setattr(engine, "MEMORY_CAP", 100e6)
    sc = _scenario(duration=1000.0)  # 1e6 samples: about 250 MB
    tracemalloc.start()
    try:
        with pytest.raises(MemoryLimitError) as info:
            simulate(sc)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 5e6
    msg = str(info.value)
    need = memory_estimate(sc)
    assert 2.4 < need / 100e6 < 2.6  # about 250 bytes per sample (with the position)
    assert "1,000,001 samples" in msg and f"{need / 1e9:.3g} GB" in msg and "0.1 GB" in msg
    # what to change, and values that fit: 1 ms x 2.5 -> 2.6 ms; 1000 s / 2.5 -> 390 s
    # (2 significant figures, rounded away from the cap)
    assert "--step) to at least 0.0026 s" in msg and "--duration) to at most 390 s" in msg
    for fit in (_scenario(duration=1000.0, step=0.0026), _scenario(duration=390.0)):
        assert memory_estimate(fit) <= 100e6


def test_simulate_refuses_runs_that_together_exceed_the_cap_at_once(monkeypatch, capsys):
    rec = Recorder()
    monkeypatch.setattr(stepping.kernels, "run_continuous", rec)
    t0 = time.perf_counter()
    # four runs of 1e7 samples kept together: about 11.6 GB, above the 4 GiB cap
    assert main(["simulate", "--speed", "4", "--kp", "0.8", "--compare", "--duration", "1e4"]) == 2
    assert time.perf_counter() - t0 < 5.0 and rec.calls == 0
    line = one_error_line(capsys)
    assert "4 runs of 10,000,001 samples" in line and "GB of memory" in line
    assert "--step" in line and "--duration" in line


def _old_csv(r) -> bytes:
    """The CSV as the engine wrote it before it streamed: every row at once."""
    cols = [
        (f"{name}_{unit.replace('/', '_per_').replace('^2', '2')}", getattr(r, name))
        for name, unit in r.CSV_COLUMNS
        if getattr(r, name) is not None
    ]
    buf = io.StringIO(newline="")
    w = csv.writer(buf)
    w.writerow([c[0] for c in cols])
    w.writerows(np.column_stack([np.asarray(c[1], dtype=float) for c in cols]).tolist())
    return buf.getvalue().encode("utf-8")


@pytest.mark.parametrize("actuator", ["motor", "ideal"])
def test_the_streamed_csv_equals_the_old_csv_byte_for_byte(actuator, tmp_path, monkeypatch):
    monkeypatch.setattr(engine, "CSV_BLOCK_ROWS", 1000)  # 5001 rows: 5 whole blocks and 1 row
    r = simulate(_scenario(actuator=actuator, duration=5.0, sample_rate=50.0))
    path = r.to_csv(tmp_path / "a.csv")
    assert path.read_bytes() == _old_csv(r)
    assert leftovers(tmp_path) == []


def test_the_csv_is_written_in_blocks_not_all_at_once(tmp_path, monkeypatch):
    monkeypatch.setattr(engine, "CSV_BLOCK_ROWS", 500)
    r = simulate(_scenario(duration=8.0))  # 8001 rows of 14 columns: about 2 MB of text
    tracemalloc.start()
    try:
        r.to_csv(tmp_path / "a.csv")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # one block of 500 rows as floats and as a list: about 0.25 MB (all rows at once: 4 MB)
    assert peak < 1e6, peak
    assert (tmp_path / "a.csv").stat().st_size > 1.6e6

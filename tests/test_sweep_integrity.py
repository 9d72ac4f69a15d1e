"""Sweep integrity: what is on disk is whole, of one set of inputs, and never someone else's.

Resume across configs and vehicle files, stale temporaries, the lock, a user's own
``<out>.parts`` folder, errors that leave nothing behind, the size cap, the columns
and order of the table, the output suffix, an unreachable scheduler and Ctrl-C.
"""

from __future__ import annotations

import fcntl
import os
import shlex
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

import headingctl
from headingctl import sweep as sweep_mod
from headingctl.cli import app
from headingctl.paramfile import template
from headingctl.sweep import load_config, plan, run_sweep

CONFIG = """
[loop]
vehicle = "vehicle.toml"
duration = 2.0
chunk_size = 4

[grid]
speed = [4.0, 10.0, 20.0]
kp = [0.1, 0.4]
mass_scale = [0.9, 1.1]

[monte_carlo]
samples = 2
seed = 3
[monte_carlo.distributions]
cornering_stiffness_front_axle_scale = { uniform = [0.8, 1.2] }
"""
N = 3 * 2 * 2 * 2  # scenarios of CONFIG: six chunks of four
#: CONFIG with the ideal actuator, for fresh processes: its kernel is compiled once and
#: cached, where the motor's fast path generates its source anew in each process (~5 s)
FAST = CONFIG.replace("duration = 2.0", 'duration = 2.0\nactuator = "ideal"')
#: The command line in a fresh process, on this checkout
MAIN = [sys.executable, "-c", "from headingctl.cli import main; raise SystemExit(main())"]
ENV = {**os.environ, "PYTHONPATH": str(Path(headingctl.__file__).parents[1])}


class StopError(Exception):
    """Stands for a run that died half way (a kill, a power cut)."""


def _stop_after(n: int):
    def progress(done: int, total: int) -> None:
        if done >= n:
            raise StopError

    return progress


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    (tmp_path / "vehicle.toml").write_text(template())
    (tmp_path / "s.toml").write_text(CONFIG)
    return tmp_path


def _same_table(a: Path, b: Path) -> None:
    """Equal columns (NaN where NaN) and equal metadata."""
    ta, tb = pq.read_table(a), pq.read_table(b)
    assert ta.schema.equals(tb.schema, check_metadata=True)
    for name in ta.column_names:
        np.testing.assert_array_equal(np.asarray(ta[name]), np.asarray(tb[name]), err_msg=name)


def _listing(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (hidden ones too), with its contents."""
    return {
        str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else b"<dir>")
        for p in sorted(folder.rglob("*"))
    }


def _cli(*args: str):
    return CliRunner().invoke(app, list(args))


def _one_error_line(res) -> str:
    lines = res.stderr.strip().splitlines()
    assert res.exit_code == 2, res.output
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    return lines[0]


def _interrupted_run(folder: Path, config: str = "s.toml") -> Path:
    """A run stopped after two of six chunks: out absent, two chunk files in out.parts."""
    out = folder / "s.parquet"
    with pytest.raises(StopError):
        run_sweep(load_config(folder / config), out, progress=_stop_after(8))
    assert len(list((folder / "s.parquet.parts").glob("chunk-*.parquet"))) == 2
    return out


# --- resume: the digest covers every input ----------------------------------------------------


def test_resume_with_another_config_does_not_replace_a_finished_table(folder):
    out = folder / "s.parquet"
    run_sweep(load_config(folder / "s.toml"), out)
    before = out.read_bytes()
    (folder / "other.toml").write_text(CONFIG.replace("kp = [0.1, 0.4]", "kp = [0.2, 0.3]"))
    res = _cli("sweep", "--config", str(folder / "other.toml"), "--out", str(out), "--resume")
    assert "exists; not overwritten" in _one_error_line(res)
    assert out.read_bytes() == before


def test_resume_with_another_config_keeps_the_chunks_apart(folder):
    out = _interrupted_run(folder)
    kept = _listing(folder / "s.parquet.parts")
    (folder / "other.toml").write_text(CONFIG.replace("kp = [0.1, 0.4]", "kp = [0.2, 0.3]"))
    res = _cli("sweep", "--config", str(folder / "other.toml"), "--out", str(out), "--resume")
    line = _one_error_line(res)
    assert "2 chunks of a run with other inputs" in line and "config's text" in line
    assert _listing(folder / "s.parquet.parts") == kept and not out.exists()


def test_resume_after_the_vehicle_file_changed_is_refused_not_mixed(folder):
    out = _interrupted_run(folder)
    vehicle = folder / "vehicle.toml"
    vehicle.write_text(vehicle.read_text().replace("mass = 924.0", "mass = 1100.0"))
    res = _cli("sweep", "--config", str(folder / "s.toml"), "--out", str(out), "--resume")
    line = _one_error_line(res)
    assert "the vehicle file changed" in line and "--overwrite" in line
    assert not out.exists()
    # --overwrite starts again: every row is of the new vehicle
    res = _cli(
        "sweep", "--config", str(folder / "s.toml"), "--out", str(out), "--resume", "--overwrite"
    )
    assert res.exit_code == 0, res.output
    t = pq.read_table(out).to_pydict()
    np.testing.assert_allclose(np.asarray(t["mass"]) / np.asarray(t["mass_scale"]), 1100.0)
    assert not (folder / "s.parquet.parts").exists()


def test_digest_covers_config_text_vehicle_contents_and_version(folder, monkeypatch):
    a = load_config(folder / "s.toml")
    vehicle = folder / "vehicle.toml"
    vehicle.write_text(vehicle.read_text() + "\n# re-weighed\n")
    b = load_config(folder / "s.toml")
    assert a.inputs["config"] == b.inputs["config"] and a.digest != b.digest
    digest = b.digest
    monkeypatch.setattr(sweep_mod, "__version__", "99.0")
    assert b.digest != digest


# --- what a killed run leaves ------------------------------------------------------------------


def test_a_stale_temporary_chunk_does_not_block_resume(folder):
    out = _interrupted_run(folder)
    parts = folder / "s.parquet.parts"
    # what a run killed while writing chunk 2 leaves (the temporary name of an atomic write)
    (parts / ".chunk-00002.parquet.99999.tmp").write_bytes(b"PAR1 half a file")
    (parts / ".chunk-00003.parquet.99999.a1b2c3.tmp").write_bytes(b"")
    res = _cli("sweep", "--config", str(folder / "s.toml"), "--out", str(out), "--resume")
    assert res.exit_code == 0, res.output
    assert pq.read_table(out).num_rows == N
    assert not parts.exists()


def test_a_damaged_chunk_is_recomputed_on_resume(folder):
    out = _interrupted_run(folder)
    chunk = folder / "s.parquet.parts" / "chunk-00001.parquet"
    chunk.write_bytes(b"not parquet")
    run_sweep(load_config(folder / "s.toml"), out, resume=True)
    full = run_sweep(load_config(folder / "s.toml"), folder / "full.parquet")
    _same_table(out, full)


# --- two runs, and folders that are not ours ---------------------------------------------------


def test_a_second_run_on_the_same_out_is_refused_while_the_first_holds_the_lock(folder):
    out = folder / "s.parquet"
    lock = folder / ".s.parquet.lock"  # where the README says the lock is
    with open(lock, "w") as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)  # a first run is writing
        res = _cli("sweep", "--config", str(folder / "s.toml"), "--out", str(out))
        line = _one_error_line(res)
    assert "another sweep is writing it" in line
    assert not out.exists() and not (folder / "s.parquet.parts").exists()


def test_a_lock_file_left_by_a_killed_run_does_not_block_the_next(folder):
    lock = folder / ".s.parquet.lock"
    lock.write_text("headingctl sweep lock 999999\n")  # kill -9 leaves the file, not the lock
    res = _cli("sweep", "--config", str(folder / "s.toml"), "--out", str(folder / "s.parquet"))
    assert res.exit_code == 0, res.output
    assert not lock.exists()


def test_a_users_file_where_the_lock_goes_is_left_alone(folder):
    lock = folder / ".s.parquet.lock"
    lock.write_text("my own notes")
    res = _cli("sweep", "--config", str(folder / "s.toml"), "--out", str(folder / "s.parquet"))
    assert "is not a headingctl lock file" in _one_error_line(res)
    assert lock.read_text() == "my own notes"
    assert not (folder / "s.parquet.parts").exists()


def test_two_concurrent_runs_one_refused_the_other_whole(folder):
    (folder / "fast.toml").write_text(FAST)
    cmd = [
        *MAIN,
        "sweep",
        "--config",
        str(folder / "fast.toml"),
        "--out",
        str(folder / "s.parquet"),
    ]
    procs = [
        subprocess.Popen(cmd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        for _ in range(2)
    ]
    results = [(p.wait(timeout=120), p.stderr.read()) for p in procs]
    for p in procs:
        p.stdout.close()
        p.stderr.close()
    codes = sorted(rc for rc, _ in results)
    # the second either found the lock held, or started after the first had finished
    assert codes in ([0, 2],), results
    err = next(e for rc, e in results if rc == 2)
    assert "another sweep is writing it" in err or "exists; not overwritten" in err, err
    assert "Traceback" not in err
    assert pq.read_table(folder / "s.parquet").num_rows == N
    assert not (folder / "s.parquet.parts").exists()
    assert not (folder / ".s.parquet.lock").exists()


def test_a_users_own_parts_folder_is_left_alone(folder):
    mine = folder / "s.parquet.parts"
    mine.mkdir()
    (mine / "notes.txt").write_text("my own notes")
    (mine / "chunk-00000.parquet").write_text("my own file with an unlucky name")
    before = _listing(folder)
    res = _cli("sweep", "--config", str(folder / "s.toml"), "--out", str(folder / "s.parquet"))
    line = _one_error_line(res)
    assert "is not the parts folder of a headingctl sweep" in line
    assert _listing(folder) == before


def test_a_file_where_the_parts_folder_goes_is_refused(folder):
    (folder / "s.parquet.parts").write_text("mine")
    before = _listing(folder)
    res = _cli("sweep", "--config", str(folder / "s.toml"), "--out", str(folder / "s.parquet"))
    assert "is not a folder" in _one_error_line(res)
    assert _listing(folder) == before


@pytest.fixture
def read_only(tmp_path):
    """A read-only folder (a tmpfs mounted ro: as root, chmod does not stop a write)."""
    ro = tmp_path / "ro"
    ro.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "ro", "tmpfs", str(ro)], capture_output=True, text=True
    )
    if done.returncode != 0:
        pytest.skip(f"cannot mount a read-only tmpfs here: {done.stderr.strip()}")
    yield ro
    subprocess.run(["umount", str(ro)], check=True)


def test_an_out_in_a_read_only_folder_is_one_line_before_any_work(folder, read_only, monkeypatch):
    def no_work(*args, **kw):
        raise AssertionError("the work started")

    monkeypatch.setattr(sweep_mod, "compute_chunk", no_work)
    res = _cli("sweep", "--config", str(folder / "s.toml"), "--out", str(read_only / "s.parquet"))
    line = _one_error_line(res)
    assert str(read_only) in line and "cannot be written" in line
    assert list(read_only.iterdir()) == []


def test_a_fifo_as_config_or_vehicle_is_refused_not_waited_on(folder):
    os.mkfifo(folder / "pipe.toml")
    res = _cli("sweep", "--config", str(folder / "pipe.toml"), "--out", str(folder / "s.parquet"))
    assert "is a named pipe (FIFO)" in _one_error_line(res)
    (folder / "v.toml").write_text(
        CONFIG.replace('vehicle = "vehicle.toml"', 'vehicle = "pipe.toml"')
    )
    res = _cli("sweep", "--config", str(folder / "v.toml"), "--out", str(folder / "s.parquet"))
    line = _one_error_line(res)
    assert '[loop] vehicle = "pipe.toml"' in line and "is a named pipe (FIFO)" in line


# --- errors before the work leave nothing behind -----------------------------------------------


@pytest.mark.parametrize(
    "edit",
    [
        # found only when every scenario is checked: 85° x 1.06 is above the 90° limit
        ("mass_scale = [0.9, 1.1]", "steering_limit_deg = [30.0, 85.0]"),
        ("seed = 3", "seed = -3"),
        ("duration = 2.0", "duration = 2.0\nstep = 0.5"),
    ],
)
def test_a_config_error_leaves_nothing_behind_and_the_fixed_config_runs(folder, edit):
    text = CONFIG.replace(*edit)
    if "steering_limit_deg" in edit[1]:
        text = text.replace(
            "cornering_stiffness_front_axle_scale = { uniform = [0.8, 1.2] }",
            "steering_limit_scale = { uniform = [1.06, 1.1] }",
        )
    (folder / "bad.toml").write_text(text)
    before = _listing(folder)
    res = _cli("sweep", "--config", str(folder / "bad.toml"), "--out", str(folder / "s.parquet"))
    _one_error_line(res)
    assert _listing(folder) == before
    res = _cli("sweep", "--config", str(folder / "s.toml"), "--out", str(folder / "s.parquet"))
    assert res.exit_code == 0, res.output


def test_a_scenario_out_of_range_is_named_by_config_key_draw_and_value(folder):
    text = CONFIG.replace("mass_scale = [0.9, 1.1]", "steering_limit_deg = [30.0, 85.0]")
    text = text.replace(
        "cornering_stiffness_front_axle_scale = { uniform = [0.8, 1.2] }",
        "steering_limit_scale = { uniform = [1.06, 1.1] }",
    )
    (folder / "bad.toml").write_text(text)
    res = _cli("sweep", "--config", str(folder / "bad.toml"), "--out", str(folder / "s.parquet"))
    line = _one_error_line(res)
    assert "[monte_carlo.distributions] steering_limit_scale = {uniform = [1.06, 1.1]}" in line
    assert "steering_limit_deg = 85" in line and "draw " in line
    assert "gives steering_limit = 1.5" in line and "in [1, 85] deg" in line


def test_the_size_cap_refuses_before_allocating_and_force_lifts_it(folder):
    big = CONFIG.replace(
        "[grid]\n",
        "[grid]\nlf = { start = 1.0, stop = 1.5, num = 1000 }\n"
        "lr = { start = 0.5, stop = 1.0, num = 1000 }\n"
        "yaw_inertia = { start = 600, stop = 900, num = 1000 }\n",
    )
    (folder / "big.toml").write_text(big)
    before = _listing(folder)
    t0 = time.perf_counter()
    res = _cli("sweep", "--config", str(folder / "big.toml"), "--out", str(folder / "s.parquet"))
    line = _one_error_line(res)
    assert time.perf_counter() - t0 < 5.0
    assert "24000000000 scenarios" in line and "above the cap of 1000000 scenarios" in line
    assert "--force" in line
    # with --force, a sweep that cannot fit in the machine's memory is still refused
    res = _cli(
        "sweep", "--config", str(folder / "big.toml"), "--out", str(folder / "s.parquet"), "--force"
    )
    assert "of memory available" in _one_error_line(res)
    assert _listing(folder) == before


def test_force_runs_a_sweep_above_the_cap(folder, monkeypatch):
    monkeypatch.setattr(sweep_mod, "MAX_SCENARIOS", 10)
    with pytest.raises(headingctl.errors.ParameterFileError, match="above the cap of 10 "):
        load_config(folder / "s.toml")
    assert len(plan(load_config(folder / "s.toml", force=True))) == N


# --- the table -----------------------------------------------------------------------------------


def test_the_table_has_the_users_grid_axes_and_draws_as_columns_in_plan_order(folder):
    out = run_sweep(load_config(folder / "s.toml"), folder / "s.parquet")
    t = pq.read_table(out)
    c = {k: np.asarray(v) for k, v in t.to_pydict().items()}
    assert {"mass_scale", "cornering_stiffness_front_axle_scale", "speed", "kp"} <= set(c)
    np.testing.assert_array_equal(c["scenario"], np.arange(N))
    # the last grid axis fastest, each grid point's draws together
    np.testing.assert_array_equal(c["speed"], np.repeat([4.0, 10.0, 20.0], 8))
    np.testing.assert_array_equal(c["kp"], np.tile(np.repeat([0.1, 0.4], 4), 3))
    np.testing.assert_array_equal(c["mass_scale"], np.tile(np.repeat([0.9, 1.1], 2), 6))
    np.testing.assert_array_equal(c["mc_sample"], np.tile([0, 1], 12))
    m0 = 924.0  # the template's mass
    np.testing.assert_allclose(c["mass"], m0 * c["mass_scale"])
    draws = c["cornering_stiffness_front_axle_scale"]
    np.testing.assert_array_equal(draws[0::2], draws[0])  # the same draws at every grid point
    assert np.all((draws >= 0.8) & (draws < 1.2))
    assert t.schema.metadata[b"headingctl.order"] == b"plan"


def test_the_table_is_the_same_whatever_the_chunking_of_a_resumed_run(folder):
    out = _interrupted_run(folder)
    run_sweep(load_config(folder / "s.toml"), out, resume=True)
    full = run_sweep(load_config(folder / "s.toml"), folder / "full.parquet")
    _same_table(out, full)


@pytest.mark.parametrize("name", ["a.csv", "a", "a.parquet.bak"])
def test_an_out_that_is_not_parquet_is_refused(folder, name):
    before = _listing(folder)
    res = _cli("sweep", "--config", str(folder / "s.toml"), "--out", str(folder / name))
    assert "unsupported file type" in _one_error_line(res)
    assert _listing(folder) == before


def test_an_unreachable_scheduler_fails_fast_on_one_line_and_leaves_nothing(folder):
    before = _listing(folder)
    t0 = time.perf_counter()
    res = _cli(
        "sweep",
        "--config",
        str(folder / "s.toml"),
        "--out",
        str(folder / "s.parquet"),
        "--scheduler",
        "tcp://127.0.0.1:1",
    )
    elapsed = time.perf_counter() - t0
    line = _one_error_line(res)
    assert "--scheduler tcp://127.0.0.1:1: cannot connect" in line
    assert elapsed < sweep_mod.CONNECT_TIMEOUT + 2.0
    assert _listing(folder) == before


def test_a_server_that_is_not_a_dask_scheduler_fails_within_the_timeout(folder, monkeypatch):
    # a listener that accepts and never answers: Dask's own timeout did not end the wait
    monkeypatch.setattr(sweep_mod, "CONNECT_TIMEOUT", 0.5)
    with socket.create_server(("127.0.0.1", 0)) as server:
        port = server.getsockname()[1]
        before = _listing(folder)
        t0 = time.perf_counter()
        res = _cli(
            "sweep",
            "--config",
            str(folder / "s.toml"),
            "--out",
            str(folder / "s.parquet"),
            "--scheduler",
            f"tcp://127.0.0.1:{port}",
        )
        elapsed = time.perf_counter() - t0
    assert f"--scheduler tcp://127.0.0.1:{port}: cannot connect" in _one_error_line(res)
    assert elapsed < 5.0
    assert _listing(folder) == before


# --- Ctrl-C -------------------------------------------------------------------------------------


def test_ctrl_c_says_what_was_kept_and_how_to_resume(folder, monkeypatch):
    real = sweep_mod.compute_chunk
    calls = []

    def interrupted(family, cols, threads=None):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(family, cols, threads)

    monkeypatch.setattr(sweep_mod, "compute_chunk", interrupted)
    out = folder / "s.parquet"
    res = _cli("sweep", "--config", str(folder / "s.toml"), "--out", str(out))
    assert res.exit_code == 130
    last = res.stderr.strip().splitlines()[-1]
    assert last.startswith("interrupted: 2 of 6 chunks (8 of 24 scenarios) are kept in ")
    command = last.split("to complete the run: ", 1)[1]
    assert shlex.split(command) == [
        "headingctl",
        "sweep",
        "--config",
        str(folder / "s.toml"),
        "--out",
        str(out),
        "--resume",
    ]
    assert not (folder / ".s.parquet.lock").exists()
    monkeypatch.setattr(sweep_mod, "compute_chunk", real)
    res = _cli(*shlex.split(command)[1:])
    assert res.exit_code == 0, res.output
    assert pq.read_table(out).num_rows == N


def test_ctrl_c_before_the_first_chunk_leaves_nothing(folder, monkeypatch):
    def interrupted(family, cols, threads=None):
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep_mod, "compute_chunk", interrupted)
    before = _listing(folder)
    res = _cli("sweep", "--config", str(folder / "s.toml"), "--out", str(folder / "s.parquet"))
    assert res.exit_code == 130
    assert (
        res.stderr.strip()
        .splitlines()[-1]
        .startswith(
            "interrupted: no chunk was finished, nothing was kept; to run again: headingctl sweep "
        )
    )
    assert _listing(folder) == before


def test_ctrl_c_on_a_real_process_exits_130_and_the_printed_command_completes(folder):
    (folder / "slow.toml").write_text(FAST.replace("chunk_size = 4", "chunk_size = 1"))
    out = folder / "s.parquet"
    p = subprocess.Popen(
        [*MAIN, "sweep", "--config", str(folder / "slow.toml"), "--out", str(out)],
        env=ENV,
        stderr=subprocess.PIPE,
        text=True,
        # a job started in the background inherits SIGINT ignored, and Python then installs
        # no handler: give the child the default, as a terminal's foreground job has
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    parts = folder / "s.parquet.parts"
    deadline = time.monotonic() + 120
    while not list(parts.glob("chunk-*.parquet")) and time.monotonic() < deadline:
        time.sleep(0.02)
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("interrupted: ") and "Traceback" not in err
    command = shlex.split(last.split("to complete the run: ", 1)[1])
    done = subprocess.run(
        [*MAIN, *command[1:]], env=ENV, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    assert pq.read_table(out).num_rows == N and not parts.exists()

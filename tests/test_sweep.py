"""Sweeps: determinism, backends agree, a killed worker loses and duplicates nothing, resume."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from headingctl import sweep as sweep_mod
from headingctl.cli import app
from headingctl.errors import ParameterFileError
from headingctl.sweep import load_config, plan, run_sweep

CONFIG = """
[loop]
plant = "dynamic"
actuator = "motor"
duration = 2.0
chunk_size = 6

[grid]
speed = [4.0, 10.0, 20.0]
kp = { geomspace = [0.05, 1.0], num = 4 }

[monte_carlo]
samples = 3
seed = 7
[monte_carlo.distributions]
cornering_stiffness_front_axle_scale = { uniform = [0.7, 1.3] }
"""


@pytest.fixture
def config(tmp_path):
    p = tmp_path / "sweep.toml"
    p.write_text(CONFIG)
    return load_config(p)


def _sorted(path):
    t = pq.read_table(path).to_pydict()
    order = np.argsort(t["scenario_id"])
    return {k: np.asarray(v)[order] for k, v in t.items() if k != "chunk"}


def _equal(a, b):
    assert a.keys() == b.keys()
    for k in a:
        if a[k].dtype.kind == "f":
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
        else:
            assert (a[k] == b[k]).all(), k


def test_plan_is_the_grid_times_the_draws_with_unique_ids(config):
    pl = plan(config)
    assert len(pl) == 3 * 4 * 3
    assert len(set(pl.ids)) == len(pl)
    c0 = config.setup.bicycle.cornering_stiffness_front_axle
    scales = pl.columns["cornering_stiffness_front_axle"] / c0
    assert np.all((scales >= 0.7) & (scales <= 1.3))
    # the same three draws at every grid point
    np.testing.assert_array_equal(scales[:3], scales[3:6])


def test_same_config_and_seed_give_the_identical_table(config, tmp_path):
    a = run_sweep(config, tmp_path / "a.parquet")
    b = run_sweep(config, tmp_path / "b.parquet")
    _equal(_sorted(a), _sorted(b))
    assert pq.read_table(a).num_rows == 36


def test_one_and_two_dask_workers_give_the_same_table_as_in_process(config, tmp_path):
    local = _sorted(run_sweep(config, tmp_path / "local.parquet"))
    one = _sorted(run_sweep(config, tmp_path / "w1.parquet", workers=1))
    two = _sorted(run_sweep(config, tmp_path / "w2.parquet", workers=2))
    _equal(local, one)
    _equal(local, two)


def test_a_worker_killed_mid_sweep_loses_no_row_and_duplicates_none(config, tmp_path):
    from dask.distributed import Client, LocalCluster

    local = _sorted(run_sweep(config, tmp_path / "local.parquet"))
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        with Client(cluster) as client:
            pids = list(client.run(os.getpid).values())
        killed = []

        def progress(done, total):
            if 0 < done < total and not killed:
                os.kill(pids[0], signal.SIGKILL)  # a worker dies with chunks in flight
                killed.append(time.monotonic())

        out = run_sweep(
            config,
            tmp_path / "killed.parquet",
            scheduler=cluster.scheduler_address,
            progress=progress,
        )
    assert killed
    got = _sorted(out)
    assert len(got["scenario_id"]) == len(set(got["scenario_id"])) == 36
    _equal(local, got)


def test_resume_computes_only_the_missing_chunks(config, tmp_path, monkeypatch):
    out = tmp_path / "r.parquet"

    class StopError(Exception):
        pass

    def interrupt(done, total):
        if done >= 12:
            raise StopError

    with pytest.raises(StopError):
        run_sweep(config, out, progress=interrupt)
    parts = sorted((tmp_path / "r.parquet.parts").glob("chunk-*.parquet"))
    assert len(parts) == 2 and not out.exists()
    calls = []
    real = sweep_mod.compute_chunk

    def counting(family, cols, threads=None):
        calls.append(len(cols["kp"]))
        return real(family, cols, threads)

    monkeypatch.setattr(sweep_mod, "compute_chunk", counting)
    run_sweep(config, out, resume=True)
    assert calls == [6, 6, 6, 6]  # the four chunks that were missing, nothing else
    _equal(_sorted(out), _sorted(run_sweep(config, tmp_path / "full.parquet")))


def test_existing_results_are_not_overwritten_without_asking(config, tmp_path):
    out = tmp_path / "x.parquet"
    out.write_text("my data")
    with pytest.raises(Exception, match="exists"):
        run_sweep(config, out)
    assert out.read_text() == "my data"


@pytest.mark.parametrize(
    ("edit", "fragment"),
    [
        (("speed = [", "sped = ["), "[grid] sped: unknown parameter; did you mean 'speed'?"),
        (("duration = 2.0", "duration = -1"), "[loop] duration = -1"),
        (("num = 4 }", "num = 0 }"), "[grid] kp = {geomspace = [0.05, 1.0], num = 0}: needs num"),
        (("uniform = [0.7, 1.3]", "gamma = [1, 2]"), "[monte_carlo.distributions]"),
        (('mode = "x"\n', ""), None),
    ],
)
def test_bad_configs_name_the_key(tmp_path, edit, fragment):
    text = CONFIG.replace(*edit)
    if fragment is None:
        text = CONFIG.replace("[grid]\n", '[grid]\nmode = "zip"\n')
        fragment = "zipped axes must have the same length"
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ParameterFileError) as info:
        load_config(p)
    assert fragment in str(info.value) and str(p) in str(info.value)


def test_cli_sweep_writes_table_and_maps(tmp_path):
    cfg = tmp_path / "s.toml"
    cfg.write_text(CONFIG)
    out, fig = tmp_path / "s.parquet", tmp_path / "maps.png"
    res = CliRunner().invoke(
        app, ["sweep", "--config", str(cfg), "--out", str(out), "--plot", str(fig)]
    )
    assert res.exit_code == 0, res.output
    assert pq.read_table(out).num_rows == 36
    assert fig.read_bytes()[:4] == b"\x89PNG"
    res = CliRunner().invoke(app, ["sweep", "--config", str(cfg), "--out", str(out)])
    assert res.exit_code == 2 and "exists" in res.stderr

"""Sweep configs: every bad config is one line naming the key; every good one is in range.

The named cases are the ones that crashed with a traceback or ran with a wrong
figure; the fuzz test mutates ``examples/sweep.toml`` a few hundred ways (seeded)
and holds every outcome to the contract.
"""

from __future__ import annotations

import math
import random
import tomllib
from pathlib import Path

import numpy as np
import pytest
import tomli_w
import typer.main
import typer.testing
from typer.testing import CliRunner

from headingctl import sweep as sweep_mod
from headingctl.cli import app
from headingctl.control import CascadedP
from headingctl.errors import ParameterFileError
from headingctl.paramfile import template
from headingctl.params import LoopParams
from headingctl.sweep import GAINS, PARAM_FIELDS, load_config, plan

EXAMPLE = Path(__file__).parents[1] / "examples" / "sweep.toml"

SMALL = """
[loop]
duration = 2.0
chunk_size = 4

[grid]
speed = [4.0, 10.0]
kp = [0.1, 0.5]

[monte_carlo]
samples = 2
seed = 1
[monte_carlo.distributions]
mass_scale = { normal = [1.0, 0.03] }
"""


def _sweep(folder: Path, text: str, *extra: str):
    cfg = folder / "c.toml"
    cfg.write_text(text)
    return CliRunner().invoke(
        app, ["sweep", "--config", str(cfg), "--out", str(folder / "o.parquet"), *extra]
    )


def _one_error_line(res) -> str:
    assert res.exception is None or isinstance(res.exception, SystemExit), res.exception
    lines = res.stderr.strip().splitlines()
    assert res.exit_code == 2, res.output
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    return lines[0]


@pytest.mark.parametrize(
    ("edit", "fragment"),
    [
        (
            ("normal = [1.0, 0.03]", "uniform = [nan, 1.1]"),
            "mass_scale = {uniform = [nan, 1.1]}: uniform needs [lo, hi]: two finite numbers",
        ),
        (
            ("normal = [1.0, 0.03]", "normal = [1, -0.1]"),
            "mass_scale = {normal = [1, -0.1]}: normal needs sd > 0",
        ),
        (("normal = [1.0, 0.03]", "choice = []"), "mass_scale = {choice = []}: choice needs"),
        (("normal = [1.0, 0.03]", "lognormal = [0, 800]"), "mu + 5 sigma must be <= 700"),
        (("seed = 1", "seed = -1"), "[monte_carlo] seed = -1: must be a whole number >= 0"),
        (
            ("kp = [0.1, 0.5]", 'kp = { geomspace = ["a", 1], num = 3 }'),
            "geomspace must be two finite numbers > 0",
        ),
        (("kp = [0.1, 0.5]", "kp = { geomspace = [0.1, 1], num = 3.5 }"), "needs num = a whole"),
        (("kp = [0.1, 0.5]", "kp = [0.1, 0.1]"), "values must be distinct"),
        (
            ("kp = [0.1, 0.5]", "kp = [0.1, -0.5]"),
            "[grid] kp = [0.1, -0.5]: value -0.5: kp must be a finite number in (0, 10000] rad/rad",
        ),
        (
            ("kp = [0.1, 0.5]", "kp = { start = 0.1, stop = inf, num = 3 }"),
            "start and stop must both be finite numbers",
        ),
        (("kp = [0.1, 0.5]\n", ""), "[loop] kp: missing"),
        (("duration = 2.0", 'duration = 2.0\nkp = "fast"'), '[loop] kp = "fast": must be a finite'),
        (
            ("duration = 2.0", "duration = 2.0\ninner_gain = 0"),
            "[loop] inner_gain = 0: must be a finite number in (0, 1e+12] V/rad",
        ),
        (("[loop]", "loop = 5\n[xloop]"), "[xloop]: unknown section"),
        (("[loop]\n", "loop = 5\n"), "duration: unknown key; it belongs in [loop]"),
        (("[grid]", "grid = [1, 2]\n[xgrid]"), "[xgrid]: unknown section"),
        (
            ("duration = 2.0", "duration = 2.0\nstep = 0.05"),
            "[loop] step = 0.05: must be a finite number > 0 s and <= duration / 100 = 0.02 s",
        ),
        (
            ("duration = 2.0", "duration = 2.0\nsample_rate = 2"),
            "[loop] sample_rate = 2: must be a finite number >= 10 / duration = 5 Hz",
        ),
        (("duration = 2.0", "duration = 2.0\nsample_rate = nan"), "[loop] sample_rate = nan"),
        (("duration = 2.0", "duration = 1e300"), "steps per run; at most 10000000"),
        (("duration = 2.0", "duration = 2.0\ntarget_deg = 400"), "[loop] target_deg = 400"),
        (("duration = 2.0", "duration = 2.0\nplant = 5"), '[loop] plant = 5: must be "dynamic"'),
        (("chunk_size = 4", "chunk_size = 1e3"), "[loop] chunk_size = 1000.0: must be a whole"),
        (
            ("duration = 2.0", 'duration = 2.0\nvehicle = "nowhere.toml"'),
            '[loop] vehicle = "nowhere.toml": ',
        ),
        (("duration = 2.0", "duration = 2.0\nvehicle = 5"), '[loop] vehicle = 5: must be "paper"'),
        (("samples = 2", "samples = -2"), "[monte_carlo] samples = -2"),
        (("samples = 2", "samples = 2\ncolour = 1"), "[monte_carlo] colour: unknown key"),
        (("mass_scale =", "mas_scale ="), "did you mean 'mass_scale'?"),
        (
            ("speed = [4.0, 10.0]", "speed = [4.0, 10.0]\nmass_scale = [0.9, 1.1]"),
            "mass_scale is also a grid axis",
        ),
        (
            (
                "speed = [4.0, 10.0]",
                "speed = [4.0, 10.0]\nsteering_limit = [0.3]\nsteering_limit_deg = [20]",
            ),
            "sets steering_limit, as [grid] steering_limit = [0.3]",
        ),
        (
            ("speed = [4.0, 10.0]", 'mode = "zip"\nspeed = [4.0, 10.0, 20.0]'),
            '[grid] mode = "zip": zipped axes must have the same length: speed 3, kp 2',
        ),
        (("speed = [4.0, 10.0]", "speed = [4.0, 4.0]\n"), "values must be distinct"),
        (
            ("speed = [4.0, 10.0]", "speed = [-4.0, 10.0]"),
            "value -4: speed must be a finite number in [0.1, 100] m/s",
        ),
        (
            ("speed = [4.0, 10.0]", "speed = [4.0, 10.0]\nsteering_limit_deg = [20, 95]"),
            "value 95 gives steering_limit = 1.65806 rad; steering_limit must be a finite "
            "number in [1, 85] deg",
        ),
        (
            ("speed = [4.0, 10.0]", f"speed = [4.0, 10.0, {'9' * 400}]"),
            "must be a non-empty list of finite numbers",
        ),
    ],
)
def test_bad_sweep_configs_are_one_line_naming_the_key_and_create_nothing(tmp_path, edit, fragment):
    assert edit[0] in SMALL
    res = _sweep(tmp_path, SMALL.replace(*edit, 1))
    line = _one_error_line(res)
    assert f"{tmp_path / 'c.toml'}: " in line and fragment in line, line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"]


def test_a_distribution_whose_support_leaves_the_range_is_refused_with_the_rule(tmp_path):
    res = _sweep(tmp_path, SMALL.replace("normal = [1.0, 0.03]", "normal = [1, 0.5]"))
    line = _one_error_line(res)
    assert (
        "[monte_carlo.distributions] mass_scale = {normal = [1, 0.5]}: mean - 5 sd = -1.5 "
        "gives mass = -1386 kg; mass must be a finite number in [10, 100000] kg" in line
    )
    assert "must keep mean ± 5 sd inside the range" in line
    # a lognormal stays positive and, with a spread the derived ranges allow, runs
    cfg = tmp_path / "ok.toml"
    cfg.write_text(SMALL.replace("normal = [1.0, 0.03]", "lognormal = [0, 0.15]"))
    assert np.all(plan(load_config(cfg)).columns["mass"] > 0)


def test_a_bad_vehicle_file_is_named_with_its_key(tmp_path):
    (tmp_path / "v.toml").write_text(template().replace("mass = 924.0", "mass = -924.0"))
    res = _sweep(tmp_path, SMALL.replace("duration = 2.0", 'duration = 2.0\nvehicle = "v.toml"'))
    line = _one_error_line(res)
    assert f"{tmp_path / 'v.toml'}: [vehicle] mass = -924.0" in line


def test_step_rule_rejects_the_step_longer_than_the_settling_resolution(tmp_path):
    # [loop] step = 10 with a 5 s run used to report settling_time = 9.8 s
    res = _sweep(tmp_path, SMALL.replace("duration = 2.0", "duration = 5.0\nstep = 10"))
    assert (
        "step = 10: must be a finite number > 0 s and <= duration / 100 = 0.05 s"
        in _one_error_line(res)
    )
    cfg = tmp_path / "ok.toml"
    cfg.write_text(SMALL.replace("duration = 2.0", "duration = 5.0\nstep = 0.05"))
    assert load_config(cfg).step == 0.05


def test_the_example_config_is_valid(tmp_path):
    cfg = load_config(EXAMPLE)
    assert len(plan(cfg)) == cfg.scenarios == 12 * 12 * 3 * 4


# --- fuzz -----------------------------------------------------------------------------------


BAD = [
    "fast",
    True,
    [],
    {},
    [1, "a"],
    math.nan,
    math.inf,
    -math.inf,
    -1,
    0,
    -0.5,
    1e308,
    10**30,
    10**400,
    [math.nan],
    {"num": 3},
    0.5,
    3,
]
NEW_KEYS = [
    "sped",
    "colour",
    "mass",
    "speed_scale",
    "steering_limit_deg",
    "kp",
    "duration",
    "lf_scale",
    "gear_ratio",
    "mode",
    "samples",
]
SPECS = [
    [-1.0, 2.0],
    [0.5, 1.5],
    [10.0, 95.0],
    {"start": 0.8, "stop": 1.2, "num": 3},
    {"geomspace": [0.5, 2.0], "num": 2},
    {"normal": [1.0, 0.05]},
    {"normal": [1.0, 2.0]},
    {"uniform": [0.9, 1.1]},
    {"uniform": [1.1, 0.9]},
    {"lognormal": [0.0, 0.1]},
    {"choice": [0.9, 1.0]},
    {"gamma": [1, 2]},
    {"num": 10**9, "start": 1, "stop": 2},
]


def _leaves(doc, path=()):
    for k, v in doc.items():
        yield (*path, k)
        if isinstance(v, dict):
            yield from _leaves(v, (*path, k))


def _get(doc, path):
    for k in path[:-1]:
        doc = doc[k]
    return doc


def _mutate(rng: random.Random, doc: dict) -> list[str]:
    """Mutate ``doc`` in place; return the names (keys, sections) that were touched."""
    paths = list(_leaves(doc))
    op = rng.choice(
        ["value", "value", "value", "delete", "add", "section", "move", "spec", "valid"]
    )
    if op == "section":
        name = rng.choice(["loop", "grid", "monte_carlo"])
        doc[name] = rng.choice(BAD)
        return [name]
    if op == "add":
        section = rng.choice(
            [("loop",), ("grid",), ("monte_carlo",), ("monte_carlo", "distributions"), ()]
        )
        key = rng.choice(NEW_KEYS)
        target = doc
        for s in section:
            target = target.setdefault(s, {}) if isinstance(target, dict) else {}
        if not isinstance(target, dict):
            return []
        target[key] = rng.choice(BAD + SPECS)
        return [key, *section]
    path = rng.choice(paths)
    parent = _get(doc, path)
    if not isinstance(parent, dict) or path[-1] not in parent:
        return []
    if op == "delete":
        del parent[path[-1]]
        return list(path)
    if op == "move":
        v = parent.pop(path[-1])
        dest = rng.choice(["loop", "grid", "monte_carlo"])
        if isinstance(doc.get(dest), dict):
            doc[dest][path[-1]] = v
        return [path[-1], dest]
    if op == "spec":
        parent[path[-1]] = rng.choice(SPECS)
        return list(path)
    if op == "valid":  # a plausible value: most such configs run
        v = parent[path[-1]]
        if isinstance(v, float):
            parent[path[-1]] = v * rng.choice([0.5, 0.9, 1.1, 2.0])
        elif isinstance(v, int) and not isinstance(v, bool):
            parent[path[-1]] = max(1, v + rng.choice([-1, 1, 5]))
        return list(path)
    parent[path[-1]] = rng.choice(BAD)
    return list(path)


def test_fuzzed_sweep_configs_run_in_range_or_fail_on_one_line_naming_the_key(
    tmp_path, monkeypatch
):
    """A few hundred seeded mutations of examples/sweep.toml, validation only.

    Each either passes validation with every scenario's inputs finite and accepted by the
    simulation (the run itself is replaced by a check), or exits 2 with exactly one
    ``error:`` line naming the config file and a key or section that was mutated, and
    creates no file.
    """
    planned = []

    def check_instead_of_running(pl, out, **kw):
        cols = pl.columns
        for name in (*GAINS, *PARAM_FIELDS):
            assert np.all(np.isfinite(cols[name])), name
        LoopParams(**{f: cols[f] for f in PARAM_FIELDS})
        CascadedP(**{g: cols[g] for g in GAINS})
        assert len(pl) == pl.config.scenarios
        planned.append(len(pl))
        return Path(out)

    monkeypatch.setattr(sweep_mod, "run_sweep", check_instead_of_running)
    # build the click command once, not once per case (typer's inspection of every
    # command's signature costs more than validating a config)
    command = typer.main.get_command(app)
    monkeypatch.setattr(typer.testing, "_get_command", lambda _app: command)
    base = tomllib.loads(EXAMPLE.read_text())
    rng = random.Random(20261216)
    outcomes = {0: 0, 2: 0}
    for case in range(400):
        doc = tomllib.loads(tomli_w.dumps(base))
        touched: list[str] = []
        for _ in range(rng.choice([1, 1, 2, 3])):
            touched += _mutate(rng, doc)
        folder = tmp_path / f"case{case}"
        folder.mkdir()
        try:
            text = tomli_w.dumps(doc)
        except (TypeError, ValueError):  # not expressible in TOML
            continue
        res = _sweep(folder, text)
        assert res.exit_code in (0, 2), (case, text, res.output, res.exception)
        outcomes[res.exit_code] += 1
        if res.exit_code == 2:
            line = _one_error_line(res)
            assert line.startswith(f"error: {folder / 'c.toml'}: "), (case, line)
            assert any(name in line for name in touched), (case, touched, line)
        assert sorted(p.name for p in folder.iterdir()) == ["c.toml"], case
    # both outcomes are exercised, and the good ones were checked scenario by scenario
    assert outcomes[0] >= 30 and outcomes[2] >= 150, outcomes
    assert len(planned) == outcomes[0]


def test_a_grid_value_out_of_range_is_caught_before_the_plan(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text(SMALL.replace("kp = [0.1, 0.5]", "kp = [0.1, 0.5]\nmass = [0, 900]"))
    with pytest.raises(
        ParameterFileError,
        match=r"\[grid\] mass = \[0, 900\]: value 0: mass "
        r"must be a finite number in \[10, 100000\] kg",
    ):
        load_config(cfg)

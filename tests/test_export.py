"""The exported C code: compiled with the system compiler, loaded with ctypes and held to the
Python streaming controller step by step; compiled cleanly by gcc, clang and for a Cortex-M4F;
its files record their inputs; the command checks its outputs and never leaves a half export.

Oracles: the streaming controller (itself held to the digital engine in test_streaming.py),
equality in double precision (1e-12 relative; the code runs the same operations in the same
order), and in float the forward error bound of headingctl.export.bound, derived from the unit
roundoff 2^-24 and the gains. Tests that need a C compiler skip, saying so, only where none is
found.
"""

from __future__ import annotations

import dataclasses
import math
import re
import shutil
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest

import headingctl as hc
from headingctl.cli import main
from headingctl.control.streaming import (
    INPUTS,
    ControllerStatus,
    Measurements,
    StreamingController,
)
from headingctl.export import export_controller
from headingctl.export import files as export_files
from headingctl.export.bound import reference_bound
from headingctl.export.cgen import generate
from headingctl.export.compiled import STRICT_FLAGS, TARGETS, find_compiler, load, object_size
from headingctl.export.vectors import read_vectors

from .test_io_contract import mount  # noqa: F401 - the read-only tmpfs fixture
from .test_streaming import _random_measurements, _vehicle

ROOT = Path(__file__).resolve().parents[1]
SCHEDULE = ROOT / "examples" / "paper-vehicle-schedule.toml"
PAPER = hc.paper_setup()
RATE = 100.0  # the paper's case: below 20 x the inner loop's bandwidth, so it is warned about
CC = find_compiler("cc")
needs_cc = pytest.mark.skipif(
    CC is None,
    reason="no C compiler (cc) found: the generated C cannot be compiled and loaded here",
)


def _controller(kind: str, setup=PAPER) -> StreamingController:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the 100 Hz sampling warning
        if kind == "schedule":
            return StreamingController.from_schedule(SCHEDULE, setup, sample_rate=RATE)
        return StreamingController.from_gains(setup, kp=1.1, yaw_rate_gain=0.3, sample_rate=RATE)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """``exported(kind, precision)``: (controller, folder, prefix) of an export, made once."""
    made = {}

    def get(kind: str, precision: str):
        if (kind, precision) not in made:
            d = tmp_path_factory.mktemp(f"{kind}-{precision}")
            prefix = f"hc_{kind}_{precision}"
            ctrl = _controller(kind)
            export_controller(ctrl, d, precision=precision, prefix=prefix)
            made[kind, precision] = (ctrl, d, prefix)
        return made[kind, precision]

    return get


@pytest.fixture(scope="module")
def compiled(exported, tmp_path_factory):
    """``compiled(kind, precision)``: (controller, the loaded C code), built once."""
    made = {}

    def get(kind: str, precision: str):
        if (kind, precision) not in made:
            ctrl, d, prefix = exported(kind, precision)
            lib = load(
                d / f"{prefix}.c",
                prefix=prefix,
                precision=precision,
                workdir=tmp_path_factory.mktemp("lib"),
            )
            made[kind, precision] = (ctrl, lib)
        return made[kind, precision]

    return get


def _sequence(ctrl: StreamingController, seed: int, size: int = 1500) -> list[Measurements]:
    t = ctrl.law.table
    speeds = (t.speeds[0], t.speeds[-1]) if t is not None else (0.5, 40.0)
    return _random_measurements(np.random.default_rng(seed), size, ctrl, speeds)


# ------------------------------------------------------------ the compiled code, step by step


@needs_cc
@pytest.mark.parametrize("kind", ["fixed", "schedule"])
def test_the_double_code_equals_the_streaming_controller_step_by_step(compiled, kind):
    ctrl, lib = compiled(kind, "double")
    limited = [0, 0]
    for m in _sequence(ctrl, seed=11):
        want, got = ctrl.update(m), lib.update(m)
        assert got.status is want.status is ControllerStatus.OK
        for name in ("motor_voltage", "steering_command"):
            a, b = getattr(got, name), getattr(want, name)
            assert abs(a - b) <= 1e-12 * abs(b), (m, name, a, b)
        limited[0] += abs(want.steering_command) == ctrl.law.channels[0].limit
        limited[1] += abs(want.motor_voltage) == ctrl.law.channels[1].limit
    assert 0 < limited[0] < 1500 and 0 < limited[1] < 1500, limited  # every regime met


@needs_cc
@pytest.mark.parametrize("kind", ["fixed", "schedule"])
def test_the_float_code_is_within_the_derived_bound_step_by_step(compiled, kind):
    ctrl, lib = compiled(kind, "float")
    worst = 0.0
    for m in _sequence(ctrl, seed=12):
        want, got = ctrl.update(m), lib.update(m)
        assert got.status is want.status is ControllerStatus.OK
        bound = reference_bound(ctrl.law, m, "float")
        for name in ("motor_voltage", "steering_command"):
            err = abs(getattr(got, name) - getattr(want, name))
            assert err <= bound[name], (m, name, err, bound[name])
            worst = max(worst, err / bound[name])
    # a bound that never comes within a factor 50 of the errors would hide a wrong number
    assert worst > 0.02, worst


@needs_cc
def test_the_float_bound_catches_a_coefficient_off_by_ten_parts_per_million(exported, tmp_path):
    # the comparison above can fail: the same code with K_a N one part in 1e5 off
    ctrl, _, _ = exported("fixed", "float")
    volt = ctrl.law.channels[1]
    terms = tuple(
        dataclasses.replace(t, constant=t.constant * (1 + 1e-5))
        if t.source == "steering_command"
        else t
        for t in volt.terms
    )
    law = dataclasses.replace(
        ctrl.law, channels=(ctrl.law.channels[0], dataclasses.replace(volt, terms=terms))
    )
    code = generate(
        law, prefix="wrong", precision="float", sample_rate=RATE, provenance=[], version="test"
    )
    (tmp_path / "wrong.h").write_text(code.header)
    (tmp_path / "wrong.c").write_text(code.source)
    lib = load(tmp_path / "wrong.c", prefix="wrong", precision="float", workdir=tmp_path)
    outside = 0
    for m in _sequence(ctrl, seed=13, size=300):
        want, got = ctrl.update(m), lib.update(m)
        if (
            abs(got.motor_voltage - want.motor_voltage)
            > reference_bound(ctrl.law, m, "float")["motor_voltage"]
        ):
            outside += 1
    assert outside > 10, outside


@needs_cc
@pytest.mark.parametrize("precision", ["double", "float"])
def test_the_compiled_code_gives_the_documented_status_codes(compiled, precision):
    ctrl, lib = compiled("schedule", precision)
    good = Measurements(heading=0.2, yaw_rate=0.1, motor_angle=30.0, speed=12.0, reference=0.3)
    lib.init()
    assert lib.update(good).ok
    cases = [
        (dataclasses.replace(good, speed=v), ControllerStatus.SPEED_OUT_OF_RANGE)
        for v in (1.9, 25.1, 0.0, -5.0, 1e30)
    ]
    cases += [
        (dataclasses.replace(good, **{n: bad}), ControllerStatus.NONFINITE_INPUT)
        for n in INPUTS
        for bad in (math.nan, math.inf, -math.inf)
    ]
    for m, status in cases:
        for c in (lib.update(m), ctrl.update(m)):
            assert c.status is status and int(c.status) == status.value, (m, c)
            assert (c.motor_voltage, c.steering_command) == (0.0, 0.0)
    assert lib.updates == 1 + len(cases) and lib.refused == len(cases)
    # an overflow inside the arithmetic (double: inf − inf; in float the inputs themselves
    # are beyond its range, and give status 2)
    big = dataclasses.replace(good, heading=1e308, reference=1e308)
    want = (
        ControllerStatus.NONFINITE_RESULT
        if precision == "double"
        else ControllerStatus.NONFINITE_INPUT
    )
    assert lib.update(big).status is want
    assert lib.update(good).ok  # and it carries on


@needs_cc
@pytest.mark.parametrize("kind", ["fixed", "schedule"])
@pytest.mark.parametrize("precision", ["double", "float"])
def test_the_compiled_code_reproduces_its_vector_file(compiled, exported, kind, precision):
    _ctrl, lib = compiled(kind, precision)
    _, d, prefix = exported(kind, precision)
    rows = read_vectors((d / f"{prefix}_vectors.csv").read_text(encoding="utf-8"))
    statuses = {int(c.status) for _, c, _ in rows}
    assert statuses == ({0, 1, 2} if kind == "schedule" else {0, 2})
    for m, want, tol in rows:
        got = lib.update(m)
        assert got.status is want.status, m
        for name in ("motor_voltage", "steering_command"):
            assert abs(getattr(got, name) - getattr(want, name)) <= tol[name], (m, name)
            if precision == "double":  # to the last bit
                assert getattr(got, name) == getattr(want, name)


# ------------------------------------------------------------ compilers and what the code is


def _compilers() -> list:
    out = []
    for name in ("gcc", "clang"):
        out.append(
            pytest.param(
                name,
                marks=pytest.mark.skipif(
                    shutil.which(name) is None,
                    reason=f"{name} is not installed (.ci/run installs it)",
                ),
            )
        )
    return out


@pytest.mark.parametrize("compiler", _compilers())
@pytest.mark.parametrize("kind", ["fixed", "schedule"])
@pytest.mark.parametrize("precision", ["double", "float"])
def test_the_code_compiles_cleanly_at_strict_warnings(
    exported, compiler, kind, precision, tmp_path
):
    _, d, prefix = exported(kind, precision)
    for opt in ("-O0", "-O2"):
        r = subprocess.run(
            [
                compiler,
                *STRICT_FLAGS,
                opt,
                "-c",
                str(d / f"{prefix}.c"),
                "-o",
                str(tmp_path / "x.o"),
            ],
            capture_output=True,
            text=True,
            check=False,
        )
        assert r.returncode == 0 and not r.stderr, r.stderr


@pytest.mark.skipif(
    shutil.which("arm-none-eabi-gcc") is None,
    reason="gcc-arm-none-eabi is not installed: no Cortex-M4F build",
)
@pytest.mark.parametrize("kind", ["fixed", "schedule"])
def test_the_float_code_compiles_for_a_cortex_m4f(exported, kind):
    _, d, prefix = exported(kind, "float")
    size = object_size(d / f"{prefix}.c", TARGETS[1])
    assert size is not None and "-mfpu=fpv4-sp-d16" in size.command
    # no writable data: the tables are constants
    assert size.text > 0 and size.data == 0 and size.bss == 0
    if kind == "schedule":  # the tables are in it: 32 knots, 2 gains, floats
        assert size.text > 32 * 4 * 5


@pytest.mark.parametrize("kind", ["fixed", "schedule"])
def test_the_code_includes_only_math_and_stdint_and_has_no_heap_io_or_mutable_globals(
    exported, kind
):
    _, d, prefix = exported(kind, "float")
    src = (d / f"{prefix}.c").read_text() + (d / f"{prefix}.h").read_text()
    includes = set(re.findall(r"#include\s+(\S+)", src))
    assert includes == {"<math.h>", "<stdint.h>", f'"{prefix}.h"'}
    for word in ("malloc", "calloc", "alloca", "free(", "printf", "FILE", "fopen", "errno"):
        assert word not in src, word
    code = re.sub(r"/\*.*?\*/", "", src, flags=re.S)
    assert " double" not in code  # float means float throughout
    # every file-scope object is a static const table
    for line in code.splitlines():
        if re.match(r"(static\s+)?[a-z_]+\s+\w+(\[.*\])?\s*(=|;)", line) and "(" not in line:
            assert line.startswith("static const"), line


def test_the_double_code_uses_exp_and_double(exported):
    _, d, prefix = exported("schedule", "double")
    src = (d / f"{prefix}.c").read_text()
    assert "kp = exp(ln_kp);" in src and "expf" not in src
    assert "typedef double hc_schedule_double_real;" in (d / f"{prefix}.h").read_text()


@pytest.mark.parametrize("kind", ["fixed", "schedule"])
@pytest.mark.parametrize("precision", ["double", "float"])
def test_every_exported_file_records_the_version_and_the_inputs(exported, kind, precision):
    ctrl, d, prefix = exported(kind, precision)
    names = export_files.file_names(prefix)
    assert sorted(p.name for p in d.iterdir()) == sorted(names)
    for name in names:
        text = (d / name).read_text(encoding="utf-8")
        assert (
            f"headingctl: {hc.__version__}" in text or f"| headingctl | {hc.__version__} |" in text
        ), name
        assert "built-in paper vehicle (parameters sha256 " in text, name
        assert "100.0 Hz" in text and f"precision: {precision}" in text.replace(
            "| precision | ", "precision: "
        ), name
        if kind == "schedule":
            assert (
                ctrl.info["schedule_sha256"] in text and ctrl.info["schedule_file_sha256"] in text
            ), name
        else:
            assert "K_p = 1.1 rad/rad, K_r = 0.3 s, K_a = " in text, name


def test_the_readme_documents_the_wiring_the_status_codes_and_the_footprint(exported):
    _, d, _prefix = exported("schedule", "float")
    readme = (d / "README.md").read_text(encoding="utf-8")
    for needle in (
        "every\n**0.01 s (100 Hz)**",
        "| `heading` | θ | rad |",
        "motor_voltage",
        "±20 V",
        "±0.6108652 rad (35°)",
        "`HC_SCHEDULE_FLOAT_SPEED_OUT_OF_RANGE` | 1",
        "`HC_SCHEDULE_FLOAT_NONFINITE_INPUT` | 2",
        "0 V, 0 rad",
        "operations per update (worst case): 7 multiplications, 6 additions",
        "632 bytes of tables",
        "not wrapped",
        "K_p linearly in ln K_p",
    ):
        assert needle in readme, needle


def test_the_exported_limits_are_the_vehicle_files_as_simulated(tmp_path):
    setup = hc.load_setup(_vehicle(tmp_path))
    ctrl = StreamingController.from_gains(setup, kp=0.9, sample_rate=500.0)
    export_controller(ctrl, tmp_path / "out", precision="double")
    src = (tmp_path / "out" / "headingctl.c").read_text()
    assert f"#define STEERING_COMMAND_LIMIT {math.radians(28.0)!r} " in src
    assert "#define MOTOR_VOLTAGE_LIMIT 12.0 " in src
    # the gear ratio is in the inner loop's coefficient, K_a N, as the law has it
    ka = ctrl.gains_at(1.0)["inner_gain"]
    assert f"{ka * 2000.0!r} * steering_command" in src


# ------------------------------------------------------------ the command


def _export(tmp_path, *extra: str) -> list[str]:
    return ["export", "--out", str(tmp_path / "fw"), "--sample-rate", "100", *extra]


def test_the_command_writes_the_four_files_and_prints_the_footprint(tmp_path, capsys):
    assert (
        main(
            _export(
                tmp_path, "--schedule", str(SCHEDULE), "--precision", "float", "--prefix", "steer"
            )
        )
        == 0
    )
    captured = capsys.readouterr()
    out = captured.out
    # 100 Hz is warned about, one line, as simulate --sample-rate 100 warns
    assert captured.err.startswith("warning: digital controller at 100 Hz is too slow")
    assert captured.err.count("\n") == 1
    assert "operations per update (worst case): 7 multiplications" in out
    assert "constant data: 632 bytes of tables" in out
    assert ("object code, host (cc -O2): text" in out) == (find_compiler("cc") is not None)
    assert ("object code, host (clang -O2): text" in out) == (find_compiler("clang") is not None)
    assert "wrote 4 files to" in out
    names = sorted(p.name for p in (tmp_path / "fw").iterdir())
    assert names == ["README.md", "steer.c", "steer.h", "steer_vectors.csv"]
    readme = (tmp_path / "fw" / "README.md").read_text()
    assert "--precision float --prefix steer" in readme  # the command line, as given


def _one_error(capsys) -> str:
    err = [ln for ln in capsys.readouterr().err.splitlines() if not ln.startswith("warning:")]
    assert len(err) == 1, err
    return err[0]


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (("--kp", "1", "--schedule", str(SCHEDULE)), "--schedule and --kp cannot be used together"),
        (
            ("--yaw-rate-gain", "0.2", "--schedule", str(SCHEDULE)),
            "--schedule and --yaw-rate-gain cannot be used together",
        ),
        ((), "give the outer gain: --kp VALUE, or --schedule FILE"),
        (("--kp", "-1"), "--kp = -1.0: must be"),
        (("--kp", "1", "--prefix", "2fast"), "--prefix = '2fast': must be a C identifier"),
        (("--kp", "1", "--prefix", "float"), "--prefix = 'float': must be a C identifier"),
        (("--kp", "1", "--precision", "half"), "Invalid value for '--precision'"),
    ],
)
def test_bad_options_are_one_line_and_write_nothing(tmp_path, capsys, extra, message):
    assert main(_export(tmp_path, *extra)) == 2
    assert message in _one_error(capsys)
    assert not (tmp_path / "fw").exists() or not list((tmp_path / "fw").iterdir())


def test_sample_rate_is_required_and_checked(tmp_path, capsys):
    assert main(["export", "--out", str(tmp_path / "fw"), "--kp", "1"]) == 2
    assert "--sample-rate" in _one_error(capsys)
    assert main(["export", "--out", str(tmp_path / "fw"), "--kp", "1", "--sample-rate", "0.2"]) == 2
    assert "--sample-rate = 0.2: must be a finite number in [1, 1e+06] Hz" in _one_error(capsys)


def test_existing_files_are_replaced_only_with_overwrite(tmp_path, capsys):
    argv = _export(tmp_path, "--kp", "1", "--sample-rate", "300")
    assert main(argv) == 0
    header = tmp_path / "fw" / "headingctl.h"
    header.write_text("mine")
    assert main(argv) == 2
    assert "headingctl.h exists; not overwritten" in _one_error(capsys)
    assert header.read_text() == "mine"
    assert main([*argv, "--overwrite"]) == 0
    assert header.read_text().startswith("/* headingctl.h")


def test_an_unwritable_folder_is_refused_before_the_work(mount, capsys):  # noqa: F811
    ro = mount("ro", "ro")
    assert main(["export", "--out", str(ro / "fw"), "--kp", "1", "--sample-rate", "300"]) == 2
    assert "cannot be" in _one_error(capsys)


def test_a_failed_write_removes_what_the_run_created(tmp_path, monkeypatch, capsys):
    calls = []
    real = export_files.write_text

    def failing(path, text):
        calls.append(path)
        if len(calls) == 3:
            raise hc.HeadingctlError(f"{path}: cannot be written (No space left on device)")
        return real(path, text)

    monkeypatch.setattr(export_files, "write_text", failing)
    argv = _export(tmp_path, "--kp", "1", "--sample-rate", "300")
    assert main(argv) == 2
    assert "No space left on device" in _one_error(capsys)
    assert list((tmp_path / "fw").iterdir()) == []  # nothing that blocks the next run
    monkeypatch.setattr(export_files, "write_text", real)
    assert main(argv) == 0

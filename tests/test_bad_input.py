"""Bad input is refused with one clear line, by the library and by the CLI.

Every bad parameter file here is the paper's example file
(``examples/paper-vehicle.toml``) with exactly one thing changed. For each,
the library must raise :class:`~headingctl.errors.ParameterFileError` naming
the file, the key, the value and what is allowed, and
``headingctl identify --vehicle FILE`` must exit 2 with exactly one
``error: `` line on stderr and no traceback.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import os
import re
import stat
from pathlib import Path

import pytest
from typer.testing import CliRunner

from headingctl.cli import app
from headingctl.errors import CriticalSpeedWarning, ParameterError, ParameterFileError
from headingctl.models import critical_speed, dynamic_state_space
from headingctl.models.tires import Fiala, Linear, MagicFormula
from headingctl.paper import CORNER_MASSES, paper_setup
from headingctl.paramfile import load_setup
from headingctl.params import Setup
from headingctl.units import DEG

BIG = "1" + "0" * 400  # an integer of 401 digits

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
PAPER_TEXT = (EXAMPLES / "paper-vehicle.toml").read_text(encoding="utf-8")
CORNER_TEXT = (EXAMPLES / "paper-vehicle-corner-masses.toml").read_text(encoding="utf-8")

# Recent Click keeps stderr apart by default; older Click needs mix_stderr=False.
_RUNNER_KWARGS = (
    {"mix_stderr": False}
    if "mix_stderr" in inspect.signature(CliRunner.__init__).parameters
    else {}
)


# --------------------------------------------------------------------------- helpers


def edited(old: str, new: str, *, base: str = PAPER_TEXT) -> str:
    """``base`` with the one occurrence of ``old`` replaced by ``new``."""
    assert base.count(old) == 1, f"{old!r} occurs {base.count(old)} times in the base file"
    return base.replace(old, new)


def with_value(key: str, value: str, *, base: str = PAPER_TEXT) -> str:
    """``base`` with the (uncommented) line ``key = ...`` set to ``key = value``."""
    pattern = re.compile(rf'^{re.escape(key)} = (\[[^\]]*\]|"[^"]*"|\S+)', re.MULTILINE)
    assert len(pattern.findall(base)) == 1, f"no unique line for {key!r}"
    return pattern.sub(lambda _: f"{key} = {value}", base)


def without_lines(*keys: str, base: str = PAPER_TEXT) -> str:
    """``base`` without the (uncommented) lines that set ``keys``."""
    out = base
    for key in keys:
        out, n = re.subn(rf"^{re.escape(key)} = [^\n]*\n", "", out, flags=re.MULTILINE)
        assert n == 1, f"no unique line for {key!r}"
    return out


def without_section(name: str, *, base: str = PAPER_TEXT) -> str:
    """``base`` without the table ``[name]`` (its header and its lines)."""
    pattern = re.compile(rf"^\[{re.escape(name)}\][^\n]*\n(?:(?!\[)[^\n]*\n)*", re.MULTILINE)
    out, n = pattern.subn("", base)
    assert n == 1, f"no section [{name}]"
    return out


def uncommented(*keys: str, base: str = PAPER_TEXT) -> str:
    """``base`` with the commented-out lines ``# key ...`` made active."""
    out = base
    for key in keys:
        out, n = re.subn(rf"^# ({re.escape(key)})(?=[ =])", r"\1", out, flags=re.MULTILINE)
        assert n == 1, f"no unique commented line for {key!r}"
    return out


def write(tmp_path: Path, text: str, name: str = "vehicle.toml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def invoke(args: list[str]):
    return CliRunner(**_RUNNER_KWARGS).invoke(app, args)


def assert_cli_error(args: list[str], *fragments: str) -> str:
    """The CLI exits 2 with exactly one ``error: `` line on stderr; returns that line."""
    result = invoke(args)
    everything = result.output + result.stdout + result.stderr
    assert "Traceback" not in everything
    assert result.exit_code == 2, everything
    assert isinstance(result.exception, SystemExit), repr(result.exception)
    lines = result.stderr.splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith("error: "), lines
    assert result.stdout == ""
    for fragment in fragments:
        assert fragment in lines[0]
    return lines[0]


def assert_cli_ok(args: list[str]) -> list[str]:
    """The CLI exits 0 without errors or a traceback; returns the stderr lines."""
    result = invoke(args)
    everything = result.output + result.stdout + result.stderr
    assert "Traceback" not in everything
    assert result.exit_code == 0, everything
    assert result.exception is None
    lines = result.stderr.splitlines()
    assert not [line for line in lines if line.startswith("error: ")]
    return lines


def assert_rejected(path: Path, *fragments: str) -> str:
    """Library and CLI both refuse ``path``; the message names the file and ``fragments``."""
    with pytest.raises(ParameterFileError) as info:
        load_setup(path)
    message = str(info.value)
    assert info.value.path == str(path)
    assert message.startswith(f"{path}: "), message
    assert "\n" not in message
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"
    line = assert_cli_error(["identify", "--vehicle", str(path)])
    assert line == f"error: {message}"
    return message


def assert_accepted(path: Path) -> Setup:
    """Library loads ``path`` and ``headingctl identify`` runs on it cleanly."""
    setup = load_setup(path)
    assert setup.source == str(path)
    assert assert_cli_ok(["identify", "--vehicle", str(path)]) == []
    return setup


# ------------------------------------------------------------- the example files load


def test_paper_example_file_equals_builtin_paper_setup() -> None:
    loaded = load_setup(EXAMPLES / "paper-vehicle.toml")
    builtin = paper_setup()
    assert loaded.source == str(EXAMPLES / "paper-vehicle.toml")
    assert dataclasses.replace(loaded, source=builtin.source) == builtin


def test_corner_mass_example_file_loads_with_corner_masses() -> None:
    loaded = load_setup(EXAMPLES / "paper-vehicle-corner-masses.toml")
    assert loaded.corner_masses == CORNER_MASSES
    assert loaded.vehicle.mass == pytest.approx(924.0)
    assert loaded.vehicle.wheelbase == pytest.approx(1.93)


@pytest.mark.parametrize("method", ["vertical-load", "given"])
def test_other_stiffness_methods_are_valid_baselines(tmp_path: Path, method: str) -> None:
    text = with_value("stiffness", f'"{method}"')
    if method == "given":
        text = uncommented("front_axle", "rear_axle", base=text)
    setup = assert_accepted(write(tmp_path, text))
    assert setup.tires.method == method


# ------------------------------------------- 1. non-positive, NaN and infinite values


@pytest.mark.parametrize(
    ("key", "value", "shown", "allowed"),
    [
        ("mass", "-1", "[vehicle] mass = -1", "a finite number in [10, 100000] kg"),
        ("lf", "0", "[vehicle] lf = 0", "a finite number in [0.01, 10] m"),
        ("lr", "-0.62", "[vehicle] lr = -0.62", "a finite number in [0.01, 10] m"),
        (
            "yaw_inertia",
            "-inf",
            "[vehicle] yaw_inertia = -inf",
            "a finite number in [0.05, 2e+06] kg m^2",
        ),
        (
            "belt_thickness",
            "0.0",
            "[tires.hewson] belt_thickness = 0.0",
            "a finite number in [0.0005, 0.05] m",
        ),
        (
            "belt_compression_modulus",
            "nan",
            "[tires.hewson] belt_compression_modulus = nan",
            "a finite number in [100000, 2e+11] N/m^2",
        ),
        (
            "wheel_radius",
            "inf",
            "[tires.hewson] wheel_radius = inf",
            "a finite number in [0.02, 1] m",
        ),
        (
            "cornering_coefficient_per_deg",
            "-0.3",
            "[tires.vertical_load] cornering_coefficient_per_deg = -0.3",
            "a finite number in [0.01, 1] 1/deg",
        ),
        (
            "resistance",
            "nan",
            "[actuator] resistance = nan",
            "a finite number in [0.001, 1000] ohm",
        ),
        ("inductance", "inf", "[actuator] inductance = inf", "a finite number in [1e-06, 1] H"),
        (
            "torque_constant",
            "0",
            "[actuator] torque_constant = 0",
            "a finite number in [0.001, 10] N m/A",
        ),
        (
            "viscous_friction",
            "-1e-6",
            "[actuator] viscous_friction = -1e-06",
            "a finite number in [0, 1] N m s/rad",
        ),
        ("voltage_limit", "0", "[actuator] voltage_limit = 0", "a finite number in [1, 1000] V"),
    ],
)
def test_non_positive_nan_or_infinite_value_is_refused(
    tmp_path: Path, key: str, value: str, shown: str, allowed: str
) -> None:
    path = write(tmp_path, with_value(key, value))
    assert_rejected(path, shown, f"must be {allowed}")


def test_non_positive_corner_mass_is_refused(tmp_path: Path) -> None:
    path = write(tmp_path, with_value("front_left", "0", base=CORNER_TEXT))
    assert_rejected(
        path, "[vehicle.corner_masses] front_left = 0", "must be a finite number in [0.5, 50000] kg"
    )


def test_zero_viscous_friction_is_allowed(tmp_path: Path) -> None:
    setup = assert_accepted(write(tmp_path, with_value("viscous_friction", "0")))
    assert setup.actuator.viscous_friction == 0.0


# ----------------------------------------------- 2. strings or booleans for numbers


@pytest.mark.parametrize(
    ("key", "value", "shown", "allowed"),
    [
        ("mass", '"heavy"', '[vehicle] mass = "heavy"', "must be a finite number in [10, "),
        (
            "yaw_inertia",
            '"748"',
            '[vehicle] yaw_inertia = "748"',
            "must be a finite number in [0.05, 2e+06] kg m^2",
        ),
        (
            "resistance",
            "true",
            "[actuator] resistance = true",
            "must be a finite number in [0.001, 1000] ohm",
        ),
        (
            "sidewall_deflection",
            "false",
            "[tires.hewson] sidewall_deflection = false",
            "must be a finite number in [0.01, 0.5]",
        ),
        (
            "tires_per_axle",
            "2.0",
            "[tires] tires_per_axle = 2.0",
            "must be a whole number in [1, 8]",
        ),
        (
            "gear_ratios",
            '[156, "x"]',
            '[actuator] gear_ratios[1] = "x"',
            "must be a finite number in [0.1, 1000]",
        ),
        (
            "gear_ratios",
            "[]",
            "[actuator] gear_ratios = []",
            "must be a list of [1, 10] numbers, each a finite number in [0.1, 1000]",
        ),
    ],
)
def test_string_or_boolean_where_a_number_belongs_is_refused(
    tmp_path: Path, key: str, value: str, shown: str, allowed: str
) -> None:
    path = write(tmp_path, with_value(key, value))
    assert_rejected(path, shown, allowed)


def test_gear_ratio_above_limit_is_refused_naming_the_file(tmp_path: Path) -> None:
    path = write(tmp_path, with_value("gear_ratios", "[156.0, 1.47, 1e7]"))
    assert_rejected(path, "[actuator] gear_ratios[2] = 1e+07", "[0.1, 1000]")


# ------------------------------------------------------ 3. unknown keys and sections


@pytest.mark.parametrize(
    ("text", "where", "hint"),
    [
        (edited("mass = 924.0", "mas = 924"), "[vehicle] mas: unknown key", "did you mean 'mass'?"),
        (
            edited("[vehicle]\n", "[vehicel]\n"),
            "[vehicel]: unknown section",
            "did you mean 'vehicle'?",
        ),
        (
            edited("belt_width = 0.205", "belt_widht = 0.205"),
            "[tires.hewson] belt_widht: unknown key",
            "did you mean 'belt_width'?",
        ),
        (
            edited("resistance = 0.317", "resistence = 0.317"),
            "[actuator] resistence: unknown key",
            "did you mean 'resistance'?",
        ),
        (
            edited("tires_per_axle = 2", "tyres_per_axle = 2"),
            "[tires] tyres_per_axle: unknown key",
            "did you mean 'tires_per_axle'?",
        ),
    ],
    ids=[
        "vehicle-mas",
        "section-vehicel",
        "hewson-belt_widht",
        "actuator-resistence",
        "tires-tyres_per_axle",
    ],
)
def test_unknown_key_is_refused_with_closest_valid_key(
    tmp_path: Path, text: str, where: str, hint: str
) -> None:
    message = assert_rejected(write(tmp_path, text), where, hint)
    assert "(valid: " in message


def test_unknown_key_without_close_match_lists_valid_keys(tmp_path: Path) -> None:
    path = write(tmp_path, edited("[vehicle]\n", '[vehicle]\ndriver = "Ann"\n'))
    message = assert_rejected(
        path,
        "[vehicle] driver: unknown key",
        "(valid: cg_height, corner_masses, lf, lr, mass, wheelbase, width, yaw_inertia)",
    )
    assert "did you mean" not in message


# --------------------------------------------------------- 4. wheelbase against lf + lr


@pytest.mark.parametrize("wheelbase", ["2.5", "1.94", "1.5"])
def test_wheelbase_disagreeing_with_lf_plus_lr_is_refused(tmp_path: Path, wheelbase: str) -> None:
    path = write(tmp_path, edited("# wheelbase = 1.93", f"wheelbase = {wheelbase}"))
    assert_rejected(
        path,
        f"[vehicle] wheelbase = {float(wheelbase):g}",
        "disagrees with lf + lr = 1.93 m by more than 0.5%",
    )


@pytest.mark.parametrize("wheelbase", ["1.93", "1.925", "1.935"])
def test_wheelbase_within_half_a_percent_of_lf_plus_lr_is_accepted(
    tmp_path: Path, wheelbase: str
) -> None:
    path = write(tmp_path, edited("# wheelbase = 1.93", f"wheelbase = {wheelbase}"))
    setup = assert_accepted(path)
    assert setup.vehicle.wheelbase == pytest.approx(1.93)


# ------------------------------------------------------ 5. corner masses against mass


def test_mass_disagreeing_with_corner_masses_is_refused(tmp_path: Path) -> None:
    path = write(tmp_path, with_value("mass", "1000.0", base=CORNER_TEXT))
    assert_rejected(
        path,
        "[vehicle] mass = 1000",
        "disagrees with the corner masses, which sum to 924 kg (allowed difference 0.5%)",
    )


def test_mass_within_half_a_percent_of_corner_masses_is_accepted(tmp_path: Path) -> None:
    setup = assert_accepted(write(tmp_path, with_value("mass", "926.0", base=CORNER_TEXT)))
    assert setup.vehicle.mass == pytest.approx(924.0)


# ------------------------------------------------------- 6. both or neither alternative


def test_lf_lr_together_with_corner_masses_is_refused(tmp_path: Path) -> None:
    text = uncommented(
        "[vehicle.corner_masses]", "front_left", "front_right", "rear_left", "rear_right"
    )
    assert_rejected(
        write(tmp_path, text),
        "[vehicle]: give either lf and lr",
        "or [vehicle.corner_masses] (with wheelbase), not both",
    )


def test_neither_lf_lr_nor_corner_masses_is_refused(tmp_path: Path) -> None:
    assert_rejected(
        write(tmp_path, without_lines("lf", "lr")),
        "[vehicle]: give either lf and lr",
        "or [vehicle.corner_masses] (with wheelbase); neither is there",
    )


def test_given_stiffness_without_axle_stiffnesses_is_refused(tmp_path: Path) -> None:
    assert_rejected(
        write(tmp_path, with_value("stiffness", '"given"')),
        '[tires] front_axle: missing key (N/rad), needed with stiffness = "given"',
    )


def test_given_stiffness_with_front_axle_only_is_refused(tmp_path: Path) -> None:
    text = uncommented("front_axle", base=with_value("stiffness", '"given"'))
    assert_rejected(
        write(tmp_path, text),
        '[tires] rear_axle: missing key (N/rad), needed with stiffness = "given"',
    )


def test_front_axle_with_hewson_stiffness_is_refused(tmp_path: Path) -> None:
    assert_rejected(
        write(tmp_path, uncommented("front_axle")),
        '[tires] front_axle: is used only with stiffness = "given" (here "hewson")',
    )


def test_hewson_stiffness_without_hewson_section_is_refused(tmp_path: Path) -> None:
    assert_rejected(
        write(tmp_path, without_section("tires.hewson")),
        '[tires.hewson]: missing section, needed with stiffness = "hewson"',
    )


def test_vertical_load_stiffness_without_its_section_is_refused(tmp_path: Path) -> None:
    base = with_value("stiffness", '"vertical-load"')
    assert_rejected(
        write(tmp_path, without_section("tires.vertical_load", base=base)),
        '[tires.vertical_load]: missing section, needed with stiffness = "vertical-load"',
    )


@pytest.mark.parametrize(
    ("text", "shown"),
    [
        (with_value("stiffness", '"magic"'), '[tires] stiffness = "magic"'),
        (with_value("stiffness", '"Hewson"'), '[tires] stiffness = "Hewson"'),
        (with_value("stiffness", "1"), "[tires] stiffness = 1"),
        (without_lines("stiffness"), "[tires] stiffness = missing"),
    ],
    ids=["magic", "capitalised", "number", "missing"],
)
def test_unknown_stiffness_method_is_refused(tmp_path: Path, text: str, shown: str) -> None:
    assert_rejected(
        write(tmp_path, text), shown, 'must be one of "hewson", "vertical-load", "given"'
    )


# ----------------------------------------------- 7. Hewson inputs outside its domain


@pytest.mark.parametrize(
    ("key", "value", "allowed"),
    [
        ("sidewall_deflection", "1.2", "a finite number in [0.01, 0.5]"),
        ("sidewall_deflection", "1.0", "a finite number in [0.01, 0.5]"),
        ("sidewall_deflection", "0", "a finite number in [0.01, 0.5]"),
        ("aspect_ratio", "0", "a finite number in [0.2, 1.2]"),
        ("aspect_ratio", "2.0", "a finite number in [0.2, 1.2]"),
        ("belt_width", "-0.205", "a finite number in [0.01, 1] m"),
    ],
)
def test_hewson_input_outside_formula_domain_is_refused(
    tmp_path: Path, key: str, value: str, allowed: str
) -> None:
    path = write(tmp_path, with_value(key, value))
    assert_rejected(path, f"[tires.hewson] {key} = {value}", f"must be {allowed}")


# ---------------------------------------------------- 8. steering limit in [1°, 85°]


@pytest.mark.parametrize("limit", ["0", "0.5", "85.5", "90.0", "120", "-5"])
def test_steering_limit_outside_one_to_85_degrees_is_refused(tmp_path: Path, limit: str) -> None:
    path = write(tmp_path, with_value("steering_limit_deg", limit))
    assert_rejected(
        path, f"[actuator] steering_limit_deg = {limit}", "must be a finite number in [1, 85] deg"
    )


@pytest.mark.parametrize("limit", [85.0, 1.0])
def test_steering_limit_just_inside_range_is_accepted(tmp_path: Path, limit: float) -> None:
    setup = assert_accepted(write(tmp_path, with_value("steering_limit_deg", str(limit))))
    assert setup.actuator.steering_limit == pytest.approx(limit * DEG)


# ---------------------------------------------------- 9. speed outside [0.1, 100] m/s


@pytest.mark.parametrize("speed", ["0", "-3", "nan", "inf", "1e300", "0.05", "101"])
def test_model_command_refuses_non_positive_or_non_finite_speed(speed: str) -> None:
    line = assert_cli_error(["model", "--speed", speed], "--speed = ")
    assert "must be a finite number in [0.1, 100] m/s" in line


@pytest.mark.parametrize("speed", [0.0, -3.0, math.nan, math.inf, 1e300, 0.05, 101.0])
def test_dynamic_model_refuses_non_positive_or_non_finite_speed(speed: float) -> None:
    with pytest.raises(
        ParameterError, match=r"speed = .*must be a finite number in \[0.1, 100\]"
    ) as info:
        dynamic_state_space(paper_setup().bicycle, speed)
    assert info.value.field == "speed"


# ---------------------------------------------------- 10. files that cannot be read


def test_missing_file_is_refused(tmp_path: Path) -> None:
    assert_rejected(tmp_path / "no-such-vehicle.toml", "no such file")


def test_directory_given_as_file_is_refused(tmp_path: Path) -> None:
    assert_rejected(tmp_path, "is a directory, not a TOML file")


@pytest.fixture
def unreadable_file(tmp_path: Path):
    """A copy of the paper's file with mode 000; skipped where that stays readable."""
    path = write(tmp_path, PAPER_TEXT)
    path.chmod(0)
    try:
        if os.access(path, os.R_OK):
            pytest.skip("file stays readable after chmod 000 (running as root?)")
        yield path
    finally:
        path.chmod(stat.S_IRUSR | stat.S_IWUSR)


def test_unreadable_file_is_refused_by_the_library(unreadable_file: Path) -> None:
    with pytest.raises(ParameterFileError) as info:
        load_setup(unreadable_file)
    message = str(info.value)
    assert message.startswith(f"{unreadable_file}: cannot be read (")
    assert "Permission denied" in message


def test_unreadable_file_is_refused_by_the_cli_with_one_line(unreadable_file: Path) -> None:
    assert_cli_error(
        ["identify", "--vehicle", str(unreadable_file)],
        f"error: {unreadable_file}: cannot be read (",
    )


def test_file_that_is_not_utf8_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "latin1.toml"
    text = edited("# front-wheel angle limit", "# front-wheel angle limit, 35°")
    path.write_bytes(text.encode("latin-1"))
    line = text[: text.index("35°")].count("\n") + 1
    assert_rejected(path, f"line {line}", "is not UTF-8 text")


# ------------------------------------------------------------- 11. malformed TOML


@pytest.mark.parametrize(
    "broken_line",
    ["lf = ", "lf 1.31", "lf = 1.31 m", "lf = = 1.31"],
)
def test_malformed_toml_on_fifth_line_reports_line_and_column(
    tmp_path: Path, broken_line: str
) -> None:
    assert PAPER_TEXT.splitlines()[4].startswith("lf = 1.31 ")
    path = write(tmp_path, edited("lf = 1.31                 # m, CG to front axle", broken_line))
    message = assert_rejected(path, "malformed TOML: ", "(at line 5, column ")
    assert re.search(r"\(at line 5, column \d+\)$", message)


def test_malformed_toml_reports_the_line_of_an_unterminated_string(tmp_path: Path) -> None:
    text = edited('stiffness = "hewson" ', 'stiffness = "hewson ')
    line = 1 + text.splitlines().index(
        next(x for x in text.splitlines() if x.startswith('stiffness = "hewson '))
    )
    assert_rejected(write(tmp_path, text), "malformed TOML: ", f"(at line {line}, column ")


def test_duplicate_key_is_refused_with_its_line(tmp_path: Path) -> None:
    text = edited("mass = 924.0 ", "mass = 924.0\nmass = 900.0 ")
    assert_rejected(write(tmp_path, text), "malformed TOML: ", "(at line 8, column ")


# ---------------------------------------------------- 12. at or above critical speed


def test_paper_vehicle_critical_speed_is_about_27_83() -> None:
    vc = critical_speed(paper_setup().bicycle)
    assert vc == pytest.approx(27.83, abs=0.01)


@pytest.mark.parametrize("speed", [30.0, "critical"])
def test_speed_at_or_above_critical_speed_warns(speed: float | str) -> None:
    p = paper_setup().bicycle
    v = critical_speed(p) if speed == "critical" else speed
    assert isinstance(v, float)
    with pytest.warns(CriticalSpeedWarning, match=r"at or above the critical speed 27\.83 m/s"):
        dynamic_state_space(p, v)


def test_speed_below_critical_speed_does_not_warn() -> None:
    # pytest turns every warning into an error (filterwarnings = error).
    dynamic_state_space(paper_setup().bicycle, 27.0)


def test_model_command_above_critical_speed_prints_one_warning_and_succeeds() -> None:
    lines = assert_cli_ok(["model", "--speed", "30"])
    warnings_ = [line for line in lines if line.startswith("warning: ")]
    assert len(warnings_) == 1, lines
    assert "critical speed" in warnings_[0]
    assert "27.83 m/s" in warnings_[0]


def test_model_command_below_critical_speed_prints_no_warning() -> None:
    assert assert_cli_ok(["model", "--speed", "20"]) == []


# ------------------------------------------- 13. issue 16's extreme numbers, through the CLI


@pytest.mark.parametrize(
    ("key", "value", "shown", "allowed"),
    [
        (
            "mass",
            BIG,
            "[vehicle] mass = 1.000e+400 (an integer of 401 digits)",
            "must be a finite number in [10, 100000] kg",
        ),
        (
            "sidewall_deflection",
            "1e-17",
            "[tires.hewson] sidewall_deflection = 1e-17",
            "must be a finite number in [0.01, 0.5]",
        ),
        (
            "aspect_ratio",
            "1e-308",
            "[tires.hewson] aspect_ratio = 1e-308",
            "must be a finite number in [0.2, 1.2]",
        ),
        (
            "gear_ratios",
            "[1e-170, 1e-170]",
            "[actuator] gear_ratios[0] = 1e-170",
            "must be a finite number in [0.1, 1000]",
        ),
        (
            "gear_ratios",
            "[" + ", ".join(["1e6"] * 52) + "]",
            "[actuator] gear_ratios = [1e+06, 1e+06, 1e+06, 1e+06, 1e+06, 1e+06, ... (52 entries)]",
            "must be a list of [1, 10] numbers",
        ),
        (
            "belt_compression_modulus",
            "1e-308",
            "[tires.hewson] belt_compression_modulus = 1e-308",
            "must be a finite number in [100000, 2e+11] N/m^2",
        ),
        (
            "belt_compression_modulus",
            "1e308",
            "[tires.hewson] belt_compression_modulus = 1e+308",
            "must be a finite number in [100000, 2e+11] N/m^2",
        ),
        (
            "resistance",
            "1e308",
            "[actuator] resistance = 1e+308",
            "must be a finite number in [0.001, 1000] ohm",
        ),
    ],
)
def test_extreme_numbers_of_issue_16_are_refused_naming_the_key(
    tmp_path, key, value, shown, allowed
):
    path = write(tmp_path, with_value(key, value))
    message = assert_rejected(path, f"{path}: {shown}: {allowed}")
    assert "inner_gain" not in message and "BicycleParams" not in message


def test_a_huge_wheelbase_with_corner_masses_is_refused_naming_the_key(tmp_path):
    path = write(tmp_path, with_value("wheelbase", "1e160", base=CORNER_TEXT))
    assert_rejected(path, "[vehicle] wheelbase = 1e+160: must be a finite number in [0.2, 15] m")


def test_a_sample_rate_of_1e_minus_300_is_refused_naming_the_option():
    assert_cli_error(
        ["simulate", "--speed", "4", "--kp", "0.8", "--sample-rate", "1e-300"],
        "error: --sample-rate = 1e-300: must be a finite number in [1, 1000] Hz",
    )


@pytest.mark.parametrize("plant", ["kinematic", "dynamic"])
def test_zero_speed_is_refused_for_both_plants(plant):
    assert_cli_error(
        ["simulate", "--speed", "0", "--kp", "0.8", "--plant", plant],
        "error: --speed = 0.0: must be a finite number in [0.1, 100] m/s",
    )


@pytest.mark.parametrize(
    ("args", "line"),
    [
        (
            ["--sample-rate", "2000"],
            "--sample-rate = 2000.0: must be a finite number in [1, 1000] Hz (at most 1 / step",
        ),
        (
            ["--step", "1"],
            "--step = 1.0: must be a finite number in [1e-06, 0.5] s (at most duration / 10",
        ),
        (
            ["--duration", "1e-300"],
            "--duration = 1e-300: must be a finite number in [0.001, 100000]",
        ),
        (
            ["--target-deg", "400"],
            "--target-deg = 400.0: must be a finite number with |x| in (0, 180] deg",
        ),
        (
            ["--reference", "ramp", "--ramp-time", "10"],
            "--ramp-time = 10.0: must be a finite "
            "number in (0, 5] s (the ramp ends within the run)",
        ),
        (["--speed", "1e300"], "--speed = 1e+300: must be a finite number in [0.1, 100] m/s"),
        (["--kp", "1e308"], "--kp = 1e+308: must be a finite number in (0, 10000] rad/rad"),
        (
            ["--inner-gain", "1e13"],
            "--inner-gain = 10000000000000.0: must be a finite number in (0, 1e+12] V/rad",
        ),
    ],
)
def test_simulation_options_out_of_range_name_the_option(args, line):
    base = {"--speed": "4", "--kp": "0.8"}
    for k in args[::2]:
        base.pop(k, None)
    argv = ["simulate", *[x for kv in base.items() for x in kv], *args]
    result = invoke(argv)
    errors = [x for x in result.stderr.splitlines() if x.startswith("error: ")]
    assert result.exit_code == 2 and len(errors) == 1, result.stderr
    assert errors[0].startswith(f"error: {line}"), errors[0]


def test_a_digital_controller_at_the_step_rate_runs():
    assert_cli_ok(
        ["simulate", "--speed", "4", "--kp", "0.8", "--sample-rate", "1000", "--duration", "1"]
    )


def test_identify_json_of_the_examples_has_no_null_where_a_number_belongs():
    import json

    # (the paper gives no CG height and no track width)
    nulls = {"characteristic_speed", "cg_height", "width"}
    for path, may_be_null in (
        ("paper-vehicle.toml", nulls),
        ("paper-vehicle-corner-masses.toml", nulls),
    ):
        res = invoke(["identify", "--vehicle", str(Path("examples") / path), "--json"])
        out = json.loads(res.stdout)
        assert {k for k, v in out.items() if v is None} == may_be_null


# ----------------------------------------------- errors blame the key the user wrote


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        # each key alone within its range; the figure derived from it and the others is not
        (
            "belt_compression_modulus",
            "1e10",
            "[tires.hewson] belt_compression_modulus = 1e+10: "
            "gives a cornering stiffness per tire (eq. 28) of 2.46e+07 N/rad, "
            "outside [1, 1e+07] N/rad",
        ),
        (
            "resistance",
            "100",
            "[actuator] resistance = 100: gives an electrical time constant L/R "
            "of 8.23e-07 s, outside [1e-06, 0.1] s",
        ),
        (
            "inductance",
            "0.05",
            "[actuator] inductance = 0.05: gives an electrical time constant "
            "L/R of 0.158 s, outside [1e-06, 0.1] s",
        ),
        (
            "back_emf_constant",
            "0.1",
            "[actuator] back_emf_constant = 0.1: gives a ratio K_t / K_b "
            "of 0.302, outside [0.5, 2]",
        ),
        (
            "gear_ratios",
            "[100.0, 100.0, 100.0]",
            "[actuator] gear_ratios = [100.0, 100.0, 100.0]: "
            "gives a total gear ratio of 1e+06, outside [1, 100000]",
        ),
        (
            "voltage_limit",
            "1.0",
            "[actuator] voltage_limit = 1.0: gives a largest front-wheel "
            "steering rate of 0.00927 rad/s, outside [0.01, 20] rad/s",
        ),
        (
            "mass",
            "40000",
            "[vehicle] mass = 40000: gives a dynamic index I_z / (m lf lr) of 0.023, "
            "outside [0.2, 5]",
        ),
        (
            "tires_per_axle",
            "8",
            "[tires] tires_per_axle = 8: gives a front-axle cornering "
            "stiffness per unit axle load of 3.18 1/deg, outside [0.01, 2] 1/deg",
        ),
    ],
)
def test_a_derived_figure_out_of_range_names_the_key_and_the_figure(tmp_path, key, value, message):
    path = write(tmp_path, with_value(key, value))
    assert_rejected(path, f"{path}: {message}")


def test_a_key_that_does_not_move_the_figure_is_not_blamed(tmp_path):
    # a 10 kg robot with its CG 0.02 m from the rear axle: the front axle carries 4 %.
    # Setting yaw_inertia back to the paper's would break the dynamic index, but it does
    # not move the load share: lr is the key to change
    text = with_value("stiffness", '"given"', base=uncommented("front_axle", "rear_axle"))
    for key, value in (
        ("mass", "10.0"),
        ("lf", "0.5"),
        ("lr", "0.02"),
        ("yaw_inertia", "0.05"),
        ("front_axle", "200.0"),
        ("rear_axle", "3000.0"),
    ):
        text = with_value(key, value, base=text)
    assert_rejected(
        write(tmp_path, text),
        "[vehicle] lr = 0.02: gives a front-axle load share "
        "lr / (lf + lr) of 0.0385, outside [0.05, 0.95]",
    )


def test_two_changed_keys_blame_the_one_that_departs_most(tmp_path):
    # both E and b scale Hewson's stiffness; E is 37 times the paper's, b 1.3 times
    text = with_value("belt_compression_modulus", "1e9", base=with_value("belt_thickness", "0.02"))
    assert_rejected(
        write(tmp_path, text),
        "[tires.hewson] belt_compression_modulus = 1e+09: "
        "gives a front-axle cornering stiffness per unit axle load",
    )


@pytest.mark.parametrize(
    ("edits", "message"),
    [
        (
            {"wheelbase": "15.0"},
            "[vehicle] wheelbase = 15.0: gives a CG-to-axle distance "
            "(Vehicle.lf) of 10.2 m, outside [0.01, 10] m",
        ),
        (
            {"rear_left": "0.5", "rear_right": "0.5", "mass": "296.0"},
            "[vehicle.corner_masses] rear_left = 0.5: gives a CG-to-axle distance (Vehicle.lf) of "
            "0.00652 m, outside [0.01, 10] m",
        ),
    ],
)
def test_a_figure_identified_from_corner_masses_names_the_key(tmp_path, edits, message):
    text = CORNER_TEXT
    for key, value in edits.items():
        text = with_value(key, value, base=text)
    assert_rejected(write(tmp_path, text), message)


def test_the_record_is_not_blamed_for_what_the_file_says(tmp_path):
    # issue 16: 'BicycleParams.cornering_stiffness_front_axle' for a modulus of 1e308, and
    # 'inner_gain = -inf' for a resistance of 1e308: names the user never wrote
    for key in ("belt_compression_modulus", "resistance", "belt_width", "wheel_radius"):
        for value in ("1e308", "1e-308", "1e30", "1e-30"):
            path = write(tmp_path, with_value(key, value))
            message = assert_rejected(path, f"] {key} = ")
            assert not re.search(r"\b(BicycleParams|Vehicle|Actuator|HewsonTire)\.", message)


def test_a_motor_without_breakaway_point_asks_for_the_inner_gain(tmp_path):
    # τ_e = 16 ms against τ_m = 4.8 ms: the default rule (critical damping) has no gain
    path = write(tmp_path, with_value("inductance", "5e-3"))
    assert_accepted(path)
    line = assert_cli_error(
        ["simulate", "--speed", "4", "--kp", "0.8", "--vehicle", str(path)],
        "error: --inner-gain = 'the default (critical damping)': must be given for this motor",
    )
    assert "L = 0.005 H" in line
    assert_cli_ok(
        [
            "simulate",
            "--speed",
            "4",
            "--kp",
            "0.8",
            "--vehicle",
            str(path),
            "--inner-gain",
            "1",
            "--duration",
            "1",
        ]
    )


# ------------------------------ 14. issue 18's grip keys: friction, tire model, CG, width


def test_a_file_without_the_grip_keys_loads_with_the_defaults(tmp_path):
    # a parameter file written before issue 18 (the example without model and friction)
    text = without_lines("model", "friction")
    setup = assert_accepted(write(tmp_path, text))
    assert setup.tires.model == Fiala() and setup.tires.friction == 0.9
    assert setup.vehicle.cg_height is None and setup.vehicle.width is None
    assert dataclasses.replace(setup, source=paper_setup().source) == paper_setup()


@pytest.mark.parametrize("base", [PAPER_TEXT, CORNER_TEXT], ids=["lf-lr", "corner-masses"])
def test_the_grip_keys_are_read(tmp_path, base):
    text = uncommented(
        "cg_height",
        "width",
        "[tires.magic_formula]",
        "shape",
        "curvature",
        base=with_value("model", '"magic-formula"', base=base),
    )
    text = with_value("friction", "0.6", base=with_value("shape", "1.55", base=text))
    text = with_value("curvature", "-0.4", base=text)
    setup = assert_accepted(write(tmp_path, text))
    assert (setup.vehicle.cg_height, setup.vehicle.width) == (0.55, 1.3)
    assert setup.tires.friction == 0.6
    assert setup.tires.model == MagicFormula(shape=1.55, curvature=-0.4)


@pytest.mark.parametrize(
    ("model", "expected"),
    [
        ('"linear"', Linear()),
        ('"fiala"', Fiala()),
        ('"magic-formula"', MagicFormula()),
    ],
)
def test_each_tire_model_is_read_with_the_shape_table_optional(tmp_path, model, expected):
    setup = assert_accepted(write(tmp_path, with_value("model", model)))
    assert setup.tires.model == expected
    if model == '"magic-formula"':  # a table with one key: the other at its default
        text = edited(
            "# [tires.magic_formula]",
            "[tires.magic_formula]\ncurvature = 0.5\n#",
            base=with_value("model", model),
        )
        assert assert_accepted(write(tmp_path, text)).tires.model == MagicFormula(curvature=0.5)


@pytest.mark.parametrize(
    ("model", "table", "message"),
    [
        (
            '"fiala"',
            "shape = 1.5",
            "[tires.magic_formula] shape: is used only with [tires] model = "
            '"magic-formula" (here "fiala"); drop it or change the model',
        ),
        (
            '"linear"',
            "curvature = 0.1",
            "[tires.magic_formula] curvature: is used only with [tires] "
            'model = "magic-formula" (here "linear")',
        ),
        (
            None,
            "shape = 1.5",
            "[tires.magic_formula] shape: is used only with [tires] model = "
            '"magic-formula" (here the default "fiala")',
        ),
        (
            '"fiala"',
            "",
            '[tires.magic_formula]: is used only with [tires] model = "magic-formula" '
            '(here "fiala")',
        ),
    ],
)
def test_the_magic_formula_table_is_refused_with_another_model(tmp_path, model, table, message):
    text = PAPER_TEXT if model is not None else without_lines("model")
    if model is not None:
        text = with_value("model", model, base=text)
    text = edited("# [tires.magic_formula]", f"[tires.magic_formula]\n{table}\n#", base=text)
    assert_rejected(write(tmp_path, text), message)


@pytest.mark.parametrize(
    ("key", "value", "shown", "allowed"),
    [
        ("friction", "0", "[tires] friction = 0", "must be a finite number in [0.05, 2]"),
        ("friction", "2.5", "[tires] friction = 2.5", "must be a finite number in [0.05, 2]"),
        ("friction", "nan", "[tires] friction = nan", "must be a finite number in [0.05, 2]"),
        ("friction", '"dry"', '[tires] friction = "dry"', "must be a finite number in [0.05, 2]"),
        ("friction", "true", "[tires] friction = true", "must be a finite number in [0.05, 2]"),
        (
            "model",
            '"Fiala"',
            '[tires] model = "Fiala"',
            'must be one of "linear", "fiala", "magic-formula"',
        ),
        (
            "model",
            '"pacejka"',
            '[tires] model = "pacejka"',
            'must be one of "linear", "fiala", "magic-formula"',
        ),
        ("model", "1", "[tires] model = 1", 'must be one of "linear", "fiala", "magic-formula"'),
    ],
)
def test_a_bad_friction_or_tire_model_is_refused_naming_the_key(
    tmp_path, key, value, shown, allowed
):
    assert_rejected(write(tmp_path, with_value(key, value)), f"{shown}: {allowed}")


@pytest.mark.parametrize(
    ("key", "value", "allowed"),
    [
        ("cg_height", "0", "must be a finite number in [0.01, 5] m"),
        ("cg_height", "-0.5", "must be a finite number in [0.01, 5] m"),
        ("cg_height", "6.0", "must be a finite number in [0.01, 5] m"),
        ("cg_height", '"low"', "must be a finite number in [0.01, 5] m"),
        ("width", "0.01", "must be a finite number in [0.05, 5] m"),
        ("width", "inf", "must be a finite number in [0.05, 5] m"),
        ("shape", "1.0", "must be a finite number in (1, 2)"),
        ("shape", "2.0", "must be a finite number in (1, 2)"),
        ("curvature", "1.0", "must be a finite number < 1"),
    ],
)
def test_a_bad_cg_height_width_or_shape_is_refused_naming_the_key(tmp_path, key, value, allowed):
    text = uncommented(
        "cg_height",
        "width",
        "[tires.magic_formula]",
        "shape",
        "curvature",
        base=with_value("model", '"magic-formula"'),
    )
    path = write(tmp_path, with_value(key, value, base=text))
    section = "tires.magic_formula" if key in ("shape", "curvature") else "vehicle"
    assert_rejected(path, f"[{section}] {key} = {value}: {allowed}")


@pytest.mark.parametrize(
    ("base", "edits", "message"),
    [
        (
            PAPER_TEXT,
            {"cg_height": "2.5"},
            "[vehicle] cg_height = 2.5: gives a CG height over "
            "wheelbase cg_height / (lf + lr) of 1.3, outside [0, 1]",
        ),
        (
            CORNER_TEXT,
            {"cg_height": "2.5"},
            "[vehicle] cg_height = 2.5: gives a CG height over "
            "wheelbase cg_height / (lf + lr) of 1.3, outside [0, 1]",
        ),
        # a CG a car's height over a wheelbase of 0.4 m: the wheelbase is the key to change
        (
            CORNER_TEXT,
            {"wheelbase": "0.4"},
            "[vehicle] wheelbase = 0.4: gives a CG height over "
            "wheelbase cg_height / (lf + lr) of 1.38, outside [0, 1]",
        ),
        (
            PAPER_TEXT,
            {"width": "0.15"},
            "[vehicle] width = 0.15: gives a static stability factor "
            "width / (2 cg_height) of 0.136, outside [0.15, inf)",
        ),
        (
            PAPER_TEXT,
            {"cg_height": "1.9", "width": "0.5"},
            "[vehicle] cg_height = 1.9: gives a "
            "static stability factor width / (2 cg_height) of 0.132, outside [0.15, inf)",
        ),
    ],
)
def test_a_cg_height_at_odds_with_the_body_names_the_key(tmp_path, base, edits, message):
    text = uncommented("cg_height", "width", base=base)
    for key, value in edits.items():
        text = with_value(key, value, base=text)
    assert_rejected(write(tmp_path, text), message)

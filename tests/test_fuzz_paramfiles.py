"""A seeded fuzz test over parameter files: every mutation either works or is one clear line.

The two example files (``examples/paper-vehicle.toml`` and the corner-mass one, the
first with the other two stiffness methods, and both with the grip keys of issue 18 —
``[vehicle] cg_height, width``, ``[tires] model = "magic-formula"`` with its
``[tires.magic_formula]`` table, another ``friction``) are mutated — values set to extremes
(0, negative, tiny, huge, 400-digit integers, nan and ±inf, strings, booleans, arrays,
tables), to values near and beyond each key's range, to random values across many
decades, one to three keys at once; keys removed, renamed or added; sections removed,
renamed or replaced by a number; the grip keys set near and beyond their ranges, the
tire model to another (or to no) name, the shape table added to a model that has none.
For every case ``headingctl identify --vehicle FILE
--json`` (run in-process) must either

* exit 0 with only finite numbers, and ``null`` only where the README documents it
  (Hewson and vertical-load figures without their section; the critical speed of a
  vehicle that does not oversteer, the characteristic speed of one that does not
  understeer; the CG height and the width where the file gives none), or
* exit 2 with exactly one ``error: `` line on stderr that names a key (or section) the
  mutation touched.

The generator is seeded: the same cases run every time.
"""

from __future__ import annotations

import copy
import json
import math
import random
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import typer
import typer.testing
from typer.testing import CliRunner

from headingctl.cli import app

from .test_bad_input import _RUNNER_KWARGS, CORNER_TEXT, PAPER_TEXT

SEED = 20240516
CASES = 1000


#: identify --json keys that may be null, and when (README, "JSON output").
def _allowed_nulls(doc: dict[str, Any], out: dict[str, Any]) -> set[str]:
    tires = doc.get("tires", {})
    allowed = set()
    if "hewson" not in tires:
        allowed |= {
            "hewson_stiffness_per_tire",
            "hewson_stiffness_per_axle",
            "hewson_contact_patch_length",
            "understeer_gradient_hewson",
        }
    if "vertical_load" not in tires:
        allowed |= {
            "vertical_load_stiffness_front_axle",
            "vertical_load_stiffness_rear_axle",
            "understeer_gradient_vertical_load",
        }
    vehicle = doc.get("vehicle", {})
    allowed |= {k for k in ("cg_height", "width") if k not in vehicle}
    if out.get("steer_character") != "oversteer":
        allowed.add("critical_speed")
    if out.get("steer_character") != "understeer":
        allowed.add("characteristic_speed")
    return allowed


class Inline(dict):
    """A table written inline (``key = {a = 1}``): a value, not a section."""


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)  # nan, inf, -inf, 1e+300: all TOML
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, Inline):
        return "{" + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(doc: dict[str, Any]) -> str:
    """The document as TOML: plain dicts are sections, everything else a value."""
    lines: list[str] = []

    def section(name: str, table: dict[str, Any]) -> None:
        if name:
            lines.append(f"[{name}]")
        for k, v in table.items():
            if not isinstance(v, dict) or isinstance(v, Inline):
                lines.append(f"{k} = {_value(v)}")
        for k, v in table.items():
            if isinstance(v, dict) and not isinstance(v, Inline):
                section(f"{name}.{k}" if name else k, v)

    section("", doc)
    return "\n".join(lines) + "\n"


# --------------------------------------------------------------------------- mutations

#: The corner masses (a disagreement with [vehicle] mass names them together).
CORNERS = ("front_left", "front_right", "rear_left", "rear_right")
#: Keys that are no plain number.
OTHER_KEYS = ("gear_ratios", "tires_per_axle", "stiffness", "model")
#: Tire-model names, right and wrong.
MODELS: list[Any] = [
    "linear",
    "fiala",
    "magic-formula",
    "Fiala",
    "magic_formula",
    "pacejka",
    "",
    1,
    True,
]
#: The grip keys of issue 18 and their ranges (as the file states them).
GRIP_KEYS: dict[tuple[str, str], tuple[float, float]] = {
    ("vehicle", "cg_height"): (0.01, 5.0),
    ("vehicle", "width"): (0.05, 5.0),
    ("tires", "friction"): (0.05, 2.0),
    ("tires.magic_formula", "shape"): (1.0, 2.0),
    ("tires.magic_formula", "curvature"): (-10.0, 1.0),
}

EXTREMES: list[Any] = [
    0,
    -1,
    0.0,
    -0.0,
    -2.5,
    1e-300,
    5e-324,
    1e-17,
    1e-9,
    1e300,
    1e308,
    1.7976931348623157e308,
    10**400,
    -(10**400),
    10**19,
    math.nan,
    math.inf,
    -math.inf,
    "x",
    "",
    "1.0",
    True,
    False,
    [],
    [1.0],
    [1, 2],
    Inline(a=1),
    Inline(),
]
GEAR_LISTS: list[Any] = [
    [1e-170, 1e-170],
    [1e6] * 52,
    [10.0] * 8,
    [1.0] * 11,
    [0.5],
    [1.0],
    [1e5],
    [3554.46],
    [156.0, 1.47, 1e7],
    [156, "x"],
    [156.0, math.nan],
    [156.0, -1.47, 15.5],
    [[1.0]],
    [10**400],
    [2.0, 2.0, 2.0],
]


def _keys(doc: dict[str, Any], prefix: str = "", *, numbers: bool = False) -> list[tuple[str, str]]:
    """(section, key) of the document's keys (only its plain numbers, with ``numbers``)."""
    out = []
    for k, v in doc.items():
        if isinstance(v, dict):
            out += _keys(v, f"{prefix}.{k}" if prefix else k, numbers=numbers)
        elif not numbers or (
            isinstance(v, int | float) and not isinstance(v, bool) and k not in OTHER_KEYS
        ):
            out.append((prefix, k))
    return out


def _table(doc: dict[str, Any], section: str) -> dict[str, Any]:
    node = doc
    for part in section.split("."):
        node = node[part]
    return node


def _sections(doc: dict[str, Any], prefix: str = "") -> list[str]:
    out = []
    for k, v in doc.items():
        if isinstance(v, dict):
            name = f"{prefix}.{k}" if prefix else k
            out += [name, *_sections(v, name)]
    return out


@dataclass
class Case:
    doc: dict[str, Any]
    base: str
    what: list[str] = field(default_factory=list)
    names: list[str] = field(default_factory=list)  # fragments one of which the error names


def _mutate_value(case: Case, r: random.Random) -> None:
    section, key = r.choice(_keys(case.doc))
    table = _table(case.doc, section)
    old = table[key]
    kind = r.random()
    if key == "gear_ratios":
        new: Any = r.choice(GEAR_LISTS + EXTREMES)
    elif key == "stiffness":
        new = r.choice(["hewson", "vertical-load", "given", "Hewson", "magic", 1, True])
    elif key == "model":
        new = r.choice(MODELS)
    elif kind < 0.45 or not isinstance(old, int | float) or isinstance(old, bool) or old == 0:
        new = r.choice(EXTREMES)
    elif kind < 0.7:  # decades away, either way
        new = old * 10.0 ** r.choice([-300, -100, -30, -12, -6, -3, -2, 2, 3, 6, 12, 30, 100])
    else:
        new = old * 10.0 ** r.uniform(-12, 12) * r.choice([1, 1, 1, -1])
        if r.random() < 0.2:
            new = int(new) if abs(new) < 1e300 else 10**400
    table[key] = new
    case.what.append(f"[{section}] {key} = {new!r}"[:80])
    case.names += [f"[{section}] {key}"]
    if key in CORNERS:
        case.names.append("corner masses")
    if key == "stiffness":
        case.names.append("stiffness = ")
    if key == "model":  # a shape table left without its model
        case.names.append("[tires.magic_formula]")


def _grip(case: Case, r: random.Random) -> None:
    """A grip key of issue 18 set (added where absent) near or beyond its range, or the shape
    table added to a file whose model has none."""
    if r.random() < 0.1:
        tires = case.doc["tires"]
        tires["magic_formula"] = {"shape": r.choice([1.2, 1.9, 2.5])}
        case.what.append("add [tires.magic_formula] shape")
        case.names += ["[tires.magic_formula]", "[tires] model"]
        return
    (section, key), (lo, hi) = r.choice(list(GRIP_KEYS.items()))
    kind = r.random()
    if kind < 0.25:
        new: Any = r.choice(EXTREMES)
    elif kind < 0.6:  # at and just beyond a bound
        bound = r.choice([lo, hi])
        new = bound * r.choice([1.0, 1 - 1e-9, 1 + 1e-9, 0.999, 1.001, 0.5, 2.0])
    else:  # anywhere in and around the range
        new = math.exp(r.uniform(math.log(abs(lo) or 0.01) - 1, math.log(hi) + 1))
    parent, _, last = section.rpartition(".")
    holder = _table(case.doc, parent) if parent else case.doc
    holder.setdefault(last, {})[key] = new
    case.what.append(f"[{section}] {key} = {new!r}"[:80])
    case.names += [f"[{section}] {key}"]
    if section == "tires.magic_formula":  # a model without the table
        case.names += ["[tires.magic_formula]"]
    if key in ("cg_height", "width"):  # a figure of both, against the wheelbase
        case.names += ["[vehicle] cg_height", "[vehicle] width"]


def _remove_key(case: Case, r: random.Random) -> None:
    section, key = r.choice(_keys(case.doc))
    del _table(case.doc, section)[key]
    case.what.append(f"remove [{section}] {key}")
    case.names += [f"[{section}] {key}", f"[{section}]: give either", "stiffness = missing"]


def _rename_key(case: Case, r: random.Random) -> None:
    section, key = r.choice(_keys(case.doc))
    table = _table(case.doc, section)
    new = r.choice([key + "s", key[:-1], key.upper(), "x" + key, key.replace("_", "")])
    if new in table or new in ("mass", "lf", "lr", "hewson", "wheelbase") or new == key:
        new = "zz_" + key
    table[new] = table.pop(key)
    case.what.append(f"rename [{section}] {key} -> {new}")
    case.names += [f"[{section}] {new}", f"[{section}] {key}", f"[{section}]: give either"]


def _add_key(case: Case, r: random.Random) -> None:
    section = r.choice(_sections(case.doc))
    new = r.choice(["driver", "colour", "mass_kg", "Mass", "lf_m", "gear_ratio"])
    _table(case.doc, section)[new] = r.choice([1.0, "x", 0])
    case.what.append(f"add [{section}] {new}")
    case.names += [f"[{section}] {new}"]


def _section_change(case: Case, r: random.Random) -> None:
    section = r.choice(_sections(case.doc))
    parent, _, last = section.rpartition(".")
    holder = _table(case.doc, parent) if parent else case.doc
    how = r.choice(["remove", "rename", "scalar"])
    if how == "remove":
        del holder[last]
        case.names += [f"[{section}]", f"[{section}."]
    elif how == "rename":
        new = last + "s"
        holder[new] = holder.pop(last)
        case.names += [
            f"[{section}]",
            f"[{parent + '.' if parent else ''}{new}]",
            f"[{parent}] {new}" if parent else f"[{new}]",
        ]
    else:
        holder[last] = 5
        case.names += [f"[{section}]", f"[{parent}] {last}" if parent else f"[{last}]"]
    case.what.append(f"{how} section [{section}]")
    # a required section gone: the error may name what it was needed for
    case.names += ["stiffness", "give either"]


def _spread(case: Case, r: random.Random) -> None:
    """Two or three keys each within a factor of 30 of their value: each may be plausible
    on its own while the figures derived from them are not."""
    keys = _keys(case.doc, numbers=True)
    for section, key in r.sample(keys, min(len(keys), r.choice([2, 3]))):
        table = _table(case.doc, section)
        v = (table[key] or 1e-5) * math.exp(r.uniform(-math.log(30), math.log(30)))
        table[key] = v
        case.what.append(f"[{section}] {key} = {v:.4g}")
        case.names += [f"[{section}] {key}"]
        if key in CORNERS:
            case.names.append("corner masses")


def _perturb(case: Case, r: random.Random) -> None:
    """One to three keys by a factor of 0.7-1.4 (as a float or an integer): mostly valid."""
    keys = _keys(case.doc, numbers=True)
    for section, key in r.sample(keys, min(len(keys), r.choice([1, 2, 3]))):
        table = _table(case.doc, section)
        v = table[key] * r.uniform(0.7, 1.4)
        table[key] = round(v) if r.random() < 0.2 and v > 50 else v
        case.what.append(f"[{section}] {key} = {table[key]:.4g}")
        case.names += [f"[{section}] {key}"]
        if key in CORNERS:
            case.names.append("corner masses")


def _bases() -> list[tuple[str, dict[str, Any]]]:
    paper = tomllib.loads(PAPER_TEXT)
    vl = copy.deepcopy(paper)
    vl["tires"]["stiffness"] = "vertical-load"
    given = copy.deepcopy(paper)
    given["tires"].update(stiffness="given", front_axle=132600.0, rear_axle=132600.0)
    del given["tires"]["hewson"]
    corners = tomllib.loads(CORNER_TEXT)
    grip = []
    for base in (paper, corners):
        doc = copy.deepcopy(base)
        doc["vehicle"].update(cg_height=0.55, width=1.3)
        doc["tires"].update(
            model="magic-formula", friction=0.6, magic_formula={"shape": 1.4, "curvature": -0.5}
        )
        grip.append(doc)
    return [
        ("paper", paper),
        ("corner-masses", corners),
        ("vertical-load", vl),
        ("given", given),
        ("paper-grip", grip[0]),
        ("corner-masses-grip", grip[1]),
    ]


def cases(n: int = CASES, seed: int = SEED) -> list[Case]:
    """``n`` mutated documents, the same for the same seed."""
    r = random.Random(seed)
    bases = _bases()
    ops = [
        (_mutate_value, 10),
        (_remove_key, 2),
        (_rename_key, 2),
        (_add_key, 1),
        (_section_change, 1),
        (_spread, 4),
        (_perturb, 6),
        (_grip, 3),
    ]
    population = [op for op, w in ops for _ in range(w)]
    out = []
    for _ in range(n):
        name, base = r.choice(bases)
        case = Case(doc=copy.deepcopy(base), base=name)
        for _ in range(r.choice([1, 1, 1, 2, 3])):
            try:
                r.choice(population)(case, r)
            except (IndexError, KeyError, TypeError, OverflowError):
                # the structure the op needs is gone (a section was replaced), or a value
                # it scales is a 400-digit integer
                continue
        out.append(case)
    return out


# ------------------------------------------------------------------------------ the test


def _finite_numbers(x: Any, where: str = "") -> list[str]:
    """Paths of every non-finite number in a parsed JSON value."""
    if isinstance(x, dict):
        return [p for k, v in x.items() for p in _finite_numbers(v, f"{where}.{k}")]
    if isinstance(x, list):
        return [p for i, v in enumerate(x) for p in _finite_numbers(v, f"{where}[{i}]")]
    if isinstance(x, float) and not math.isfinite(x):
        return [where]
    return []


def _reject_constant(name: str) -> float:
    raise ValueError(f"JSON constant {name}")


def test_mutated_parameter_files_work_or_fail_with_one_line_naming_the_key(
    tmp_path: Path, monkeypatch
):
    # typer's runner rebuilds the click command from the app on every call (about 0.1 s):
    # build it once
    command = typer.main.get_command(app)
    monkeypatch.setattr(typer.testing, "_get_command", lambda _app: command)
    runner = CliRunner(**_RUNNER_KWARGS)
    path = tmp_path / "vehicle.toml"
    problems: list[str] = []
    outcomes = {0: 0, 2: 0}
    for i, case in enumerate(cases()):
        text = to_toml(case.doc)
        path.write_text(text, encoding="utf-8")
        res = runner.invoke(app, ["identify", "--vehicle", str(path), "--json"])
        label = f"case {i} ({case.base}: {'; '.join(case.what)})"
        everything = res.stdout + res.stderr
        if (
            "Traceback" in everything
            or res.exit_code not in (0, 2)
            or (res.exit_code != 0 and not isinstance(res.exception, SystemExit))
        ):
            problems.append(f"{label}: exit {res.exit_code}, {res.exception!r}")
            continue
        outcomes[res.exit_code] += 1
        if res.exit_code == 0:
            try:
                out = json.loads(res.stdout, parse_constant=_reject_constant)
            except ValueError as e:
                problems.append(f"{label}: output is not finite JSON ({e})")
                continue
            doc = tomllib.loads(text)
            nulls = {k for k, v in out.items() if v is None} - _allowed_nulls(doc, out)
            if nulls or _finite_numbers(out) or res.stderr:
                problems.append(f"{label}: nulls {sorted(nulls)}, stderr {res.stderr!r}")
            continue
        lines = res.stderr.splitlines()
        if len(lines) != 1 or not lines[0].startswith("error: ") or res.stdout:
            problems.append(f"{label}: stderr {lines!r}")
        elif not any(name in lines[0] for name in case.names):
            problems.append(f"{label}: {lines[0]!r} names none of {case.names}")
    print(outcomes)
    assert not problems, f"{len(problems)} of {CASES} cases:\n" + "\n".join(problems[:20])
    # the mutations reach both outcomes, in earnest
    assert outcomes[0] >= CASES // 5 and outcomes[2] >= CASES // 2, outcomes


def test_the_fuzz_cases_are_seeded():
    a, b = cases(50), cases(50)
    assert [to_toml(c.doc) for c in a] == [to_toml(c.doc) for c in b]
    assert len({to_toml(c.doc) for c in a}) > 45

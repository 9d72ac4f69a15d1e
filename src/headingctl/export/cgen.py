"""C99 from a :class:`~headingctl.control.streaming.StreamingLaw`: one small function per construct.

Each function renders one construct of the law — a number, a table, a coefficient, a
channel, the gain lookup — and counts the operations it costs per update; the
skeletons are the templates of :mod:`headingctl.export.templates`. The C code runs the
operations of :meth:`StreamingLaw.evaluate` in the same order (a negative coefficient
is written as a subtraction, which IEEE arithmetic makes the same number), so in
double precision it computes the Python controller's numbers to the last bit.
"""

from __future__ import annotations

import keyword
import math
import re
from dataclasses import dataclass, fields

import numpy as np

from ..control.streaming import GAINS, Channel, GainTable, StreamingLaw, Term
from ..errors import ParameterError
from . import templates

__all__ = ["C_TYPES", "GeneratedCode", "Operations", "check_prefix", "generate", "literal"]

#: The C type of each precision.
C_TYPES = {"double": "double", "float": "float"}
#: Bytes of one number of each precision.
SIZES = {"double": 8, "float": 4}
#: C names of the gains.
C_GAINS = {"kp": "kp", "yaw_rate_gain": "kr", "inner_gain": "ka"}
#: C keywords (C99), which a prefix may not be.
C_KEYWORDS = frozenset(
    (
        "auto",
        "break",
        "case",
        "char",
        "const",
        "continue",
        "default",
        "do",
        "double",
        "else",
        "enum",
        "extern",
        "float",
        "for",
        "goto",
        "if",
        "inline",
        "int",
        "long",
        "register",
        "restrict",
        "return",
        "short",
        "signed",
        "sizeof",
        "static",
        "struct",
        "switch",
        "typedef",
        "union",
        "unsigned",
        "void",
        "volatile",
        "while",
        "_Bool",
        "_Complex",
        "_Imaginary",
    )
)
#: Longest prefix: ``<prefix>_update`` stays within C99's 31 significant characters of
#: an external name.
MAX_PREFIX = 24


def check_prefix(prefix: str) -> str:
    """``prefix`` if it makes valid, portable C names (a letter first, then letters, digits, _)."""
    if (
        not isinstance(prefix, str)
        or not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", prefix)
        or len(prefix) > MAX_PREFIX
        or prefix in C_KEYWORDS
        or keyword.iskeyword(prefix)
    ):
        raise ParameterError(
            "prefix",
            prefix,
            f"a C identifier of at most {MAX_PREFIX} "
            "characters: a letter, then letters, digits or _ (not a keyword)",
        )
    return prefix


@dataclass(frozen=True, slots=True)
class Operations:
    """Arithmetic of one update, worst case (the longest path through the code).

    Attributes
    ----------
    multiplications, additions : int
        Floating-point; a subtraction counts as an addition.
    comparisons : int
        Floating-point comparisons (limits, speed range, table search).
    exponentials : int
        Calls of exp (expf in float).
    finiteness_checks : int
        ``isfinite`` of the inputs and the outputs.
    search_steps : int
        Bisection steps of the schedule's segment search (integer arithmetic; one
        comparison each, counted in ``comparisons``).
    """

    multiplications: int = 0
    additions: int = 0
    comparisons: int = 0
    exponentials: int = 0
    finiteness_checks: int = 0
    search_steps: int = 0

    def __add__(self, other: Operations) -> Operations:
        return Operations(*(getattr(self, f.name) + getattr(other, f.name) for f in fields(self)))

    @property
    def flops(self) -> int:
        """Multiplications and additions."""
        return self.multiplications + self.additions

    def summary(self) -> str:
        """One line, e.g. ``7 multiplications, 6 additions, 11 comparisons, 1 exp …``."""
        parts = [
            f"{self.multiplications} multiplications",
            f"{self.additions} additions",
            f"{self.comparisons} comparisons",
        ]
        if self.exponentials:
            parts.append(f"{self.exponentials} exp")
        parts.append(f"{self.finiteness_checks} finiteness checks")
        if self.search_steps:
            parts.append(f"{self.search_steps} bisection steps")
        return ", ".join(parts)


@dataclass(frozen=True, slots=True)
class GeneratedCode:
    """The generated header and source, and what they cost.

    Attributes
    ----------
    header, source : str
    operations : Operations
    constant_bytes : int
        Read-only data: the schedule's tables (the literals in the code not counted).
    state_bytes : int
        ``sizeof(<prefix>_state)``.
    """

    header: str
    source: str
    operations: Operations
    constant_bytes: int
    state_bytes: int


def literal(x: float, precision: str) -> str:
    """``x`` as a C literal of ``precision`` that reads back as the same number.

    Double: Python's shortest round-trip form; float: numpy's shortest form of the
    number rounded to float, with the ``f`` suffix.
    """
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"no C literal for {x!r}")
    text = repr(x) if precision == "double" else str(np.float32(x))
    if not any(ch in text for ch in ".eE"):
        text += ".0"
    return text + ("f" if precision == "float" else "")


def _source(name: str, law: StreamingLaw) -> str:
    channels = [c.name for c in law.channels]
    return name if name in channels else f"in->{name}"


def coefficient(t: Term, precision: str) -> tuple[str, bool, Operations]:
    """A term's coefficient as C: (text of its magnitude, negative?, operations).

    A fixed coefficient is the law's number; a scheduled one K or −K (or, in general,
    c_0 + Σ f K in parentheses, evaluated left to right as the Python reference does).
    """
    if not t.scheduled:
        return literal(abs(t.constant), precision), t.constant < 0, Operations()
    if t.constant == 0.0 and len(t.scheduled) == 1 and abs(t.scheduled[0][1]) == 1.0:
        name, f = t.scheduled[0]
        return C_GAINS[name], f < 0, Operations()
    parts, ops = [], Operations()
    if t.constant != 0.0:
        parts.append(literal(t.constant, precision))
    for name, f in t.scheduled:
        parts.append(f"{literal(f, precision)} * {C_GAINS[name]}")
        ops += Operations(multiplications=1)
    ops += Operations(additions=len(parts) - 1)
    return "(" + " + ".join(parts) + ")", False, ops


def channel_terms(ch: Channel, law: StreamingLaw, precision: str) -> tuple[list[str], Operations]:
    """The terms of Σ coefficient × source, left to right: the first as ``c * x`` (or
    ``-c * x``), the others as ``+ c * x`` or ``- c * x`` (a negative coefficient as a
    subtraction)."""
    parts, ops = [], Operations()
    for k, t in enumerate(ch.terms):
        coef, negative, o = coefficient(t, precision)
        product = f"{coef} * {_source(t.source, law)}"
        if k == 0:
            parts.append(f"-{product}" if negative else product)
        else:
            parts.append(f"- {product}" if negative else f"+ {product}")
        ops += o + Operations(multiplications=1, additions=1 if k else 0)
    return parts, ops


def formula(ch: Channel) -> str:
    """The channel in the gains' symbols, e.g. ``sat(K_p reference - K_p heading, ±λ)``."""
    text = ""
    for k, t in enumerate(ch.terms):
        sym = t.symbol
        neg = sym.startswith("-")
        item = f"{sym.lstrip('-')} {t.source}" if sym not in ("1", "-1") else t.source
        text += (f"-{item}" if neg else item) if k == 0 else (f" - {item}" if neg else f" + {item}")
    if math.isfinite(ch.limit):
        return f"sat({text}, +-{ch.limit:.7g} {ch.unit})"
    return text


def channel_statement(
    number: int, ch: Channel, law: StreamingLaw, precision: str
) -> tuple[str, Operations]:
    """``name = clamp(Σ terms, NAME_LIMIT);`` with a comment giving the formula.

    On one line where it fits in 100 columns, else one term a line.
    """
    parts, ops = channel_terms(ch, law, precision)
    limited = math.isfinite(ch.limit)
    if limited:
        ops += Operations(comparisons=2)

    def value(sep: str) -> str:
        total = sep.join(parts)
        return f"clamp({total},{sep}{ch.name.upper()}_LIMIT)" if limited else total

    one_line = value(" ")
    return templates.CHANNEL.substitute(
        number=number,
        name=ch.name,
        unit=ch.unit,
        formula=formula(ch),
        value=one_line if len(ch.name) + len(one_line) <= 88 else value("\n        "),
    ), ops


def limit_defines(law: StreamingLaw, precision: str) -> str:
    lines = []
    for ch in law.channels:
        if math.isfinite(ch.limit):
            note = f" ({math.degrees(ch.limit):.6g} deg)" if ch.unit == "rad" else ""
            lines.append(
                f"#define {ch.name.upper()}_LIMIT {literal(ch.limit, precision)} "
                f"/* {ch.unit}{note} */"
            )
    return "\n".join(lines)


def _array(
    name: str, values: tuple[float, ...], precision: str, prefix: str, size: str, comment: str
) -> str:
    items = [literal(v, precision) for v in values]
    rows, row = [], "   "
    for it in items:
        if len(row) + len(it) + 2 > 92:
            rows.append(row.rstrip())
            row = "   "
        row += f" {it},"
    rows.append(row.rstrip().rstrip(","))
    body = "\n".join(rows)
    return f"/* {comment} */\nstatic const {prefix}_real {name}[{size}] = {{\n{body}\n}};\n"


def _gain_var(g: str, rule: str) -> str:
    return f"ln_{C_GAINS[g]}" if rule == "log-linear" else C_GAINS[g]


def tables(table: GainTable | None, precision: str, prefix: str) -> str:
    """The schedule's speed range, knots, values and slopes as static const arrays."""
    if table is None:
        return ""
    out = [
        "",
        "/* The gain schedule. Speeds accepted [m/s]: the knots' range, widened by "
        "1e-9 m/s\n * as GainSchedule.gains_at widens it. */",
        f"#define SPEED_LOW {literal(table.low, precision)}",
        f"#define SPEED_HIGH {literal(table.high, precision)}",
    ]
    if table.gains:
        n = len(table.speeds)
        out += [
            f"#define KNOTS {n}",
            "",
            _array("SPEEDS", table.speeds, precision, prefix, "KNOTS", "knots [m/s]"),
        ]
        for sg in table.gains:
            sym, unit = GAINS[sg.name]
            base = _gain_var(sg.name, sg.rule).upper()
            what = f"ln {sym} ({sym} in {unit})" if sg.rule == "log-linear" else f"{sym} [{unit}]"
            out.append(_array(base, sg.values, precision, prefix, "KNOTS", f"{what} at the knots"))
            out.append(
                _array(
                    f"{base}_SLOPE",
                    sg.slopes,
                    precision,
                    prefix,
                    "KNOTS - 1",
                    "its slope on each segment [per m/s]",
                )
            )
    return "\n".join(out) + "\n"


def gain_lookup(table: GainTable | None, precision: str, prefix: str) -> tuple[str, Operations]:
    """Step 2 of an update: the speed checked and the scheduled gains interpolated."""
    P = prefix.upper()
    if table is None:
        return templates.FIXED_GAINS.substitute(), Operations()
    rng = {"low": f"{table.speeds[0]:g}", "high": f"{table.speeds[-1]:g}"}
    if not table.gains:
        return (templates.SPEED_ONLY.substitute(PREFIX=P, **rng), Operations(comparisons=2))

    def assign(index: str, indent: int = 12) -> str:
        return "\n".join(
            " " * indent
            + f"{_gain_var(g.name, g.rule)} = {_gain_var(g.name, g.rule).upper()}[{index}];"
            for g in table.gains
        )

    seg = "\n".join(
        f"{' ' * 16}{_gain_var(g.name, g.rule)} = "
        f"{_gain_var(g.name, g.rule).upper()}_SLOPE[lo] * dv + "
        f"{_gain_var(g.name, g.rule).upper()}[lo];"
        for g in table.gains
    )
    exp = "exp" if precision == "double" else "expf"
    finish = "\n".join(
        f"    {C_GAINS[g.name]} = {exp}(ln_{C_GAINS[g.name]});"
        for g in table.gains
        if g.rule == "log-linear"
    )
    how = {"log-linear": "log-linearly", "linear": "linearly"}
    rules = "; ".join(f"{GAINS[g.name][0]} {how[g.rule]}" for g in table.gains)
    rules += " in speed; K_a fixed"
    text = templates.SCHEDULE_GAINS.substitute(
        PREFIX=P,
        prefix=prefix,
        rules=rules,
        at_last=assign("KNOTS - 1"),
        at_first=assign("0"),
        at_knot=assign("lo", indent=16),
        on_segment=seg,
        finish=finish,
        **rng,
    )
    steps = math.ceil(math.log2(len(table.speeds) - 1)) if len(table.speeds) > 2 else 0
    k = len(table.gains)
    ops = Operations(
        comparisons=2 + 2 + steps + 1,
        additions=1 + k,
        multiplications=k,
        exponentials=sum(g.rule == "log-linear" for g in table.gains),
        search_steps=steps,
    )
    return text.rstrip("\n") + "\n", ops


def declarations(law: StreamingLaw, prefix: str) -> str:
    names = []
    if law.table is not None:
        for g in law.table.gains:
            names.append(_gain_var(g.name, g.rule))
            if g.rule == "log-linear":
                names.append(C_GAINS[g.name])
    names += [c.name for c in law.channels]
    return "\n".join(f"    {prefix}_real {n};" for n in names)


def comment_block(lines: list[str]) -> str:
    """Lines as the inside of a C block comment (`` * …``)."""
    return "\n".join((" * " + ln).rstrip() for ln in lines)


def law_lines(law: StreamingLaw) -> list[str]:
    """The law in symbols and numbers, one channel a line, then the gains."""
    out = [f"  {k + 1}. {ch.name} [{ch.unit}] = {formula(ch)}" for k, ch in enumerate(law.channels)]
    fixed = ", ".join(
        f"{GAINS[g][0]} = {v:.10g} {GAINS[g][1]}"
        for g, v in law.gains.items()
        if g != "yaw_rate_gain" or v != 0.0 or law.table is None
    )
    out.append(
        f"  with {fixed}"
        + (
            ""
            if law.table is None or not law.table.gains
            else "; " + ", ".join(GAINS[g.name][0] for g in law.table.gains) + " from the schedule"
        )
    )
    return out


def generate(
    law: StreamingLaw,
    *,
    prefix: str,
    precision: str,
    sample_rate: float,
    provenance: list[str],
    version: str,
    readme_name: str = "README.md",
) -> GeneratedCode:
    """The header and source of the controller ``law``.

    Parameters
    ----------
    law : StreamingLaw
    prefix : str
        Of every C name (:func:`check_prefix`); the files are ``<prefix>.h`` / ``.c``.
    precision : {"double", "float"}
    sample_rate : float [Hz]
    provenance : list of str
        Lines recording the inputs (version, gains or schedule digest, vehicle, rate …).
    version : str
        The package version.
    """
    check_prefix(prefix)
    if precision not in C_TYPES:
        raise ParameterError("precision", precision, "double or float")
    P = prefix.upper()
    header_name, source_name = f"{prefix}.h", f"{prefix}.c"
    reads = set(law.reads)
    unread = [
        n for n in ("heading", "yaw_rate", "motor_angle", "speed", "reference") if n not in reads
    ]
    unread_note = (
        "this controller reads "
        + ", ".join(sorted(reads, key=law.reads.index))
        + (f" and not {', '.join(unread)} (pass 0)." if unread else ".")
    )
    prov = comment_block(provenance)
    steer = next(c for c in law.channels if c.name == "steering_command")
    volt = next(c for c in law.channels if c.name == "motor_voltage")
    header = templates.HEADER.substitute(
        header_name=header_name,
        version=version,
        provenance=prov,
        prefix=prefix,
        PREFIX=P,
        period=f"{1.0 / sample_rate:g}",
        rate=f"{sample_rate:g}",
        readme=readme_name,
        law=comment_block(law_lines(law)),
        guard=f"{P}_H",
        precision=precision,
        ctype=C_TYPES[precision],
        rate_literal=literal(sample_rate, precision),
        unread_note=unread_note,
        position_scale=f"{law.position_scale:.6g}",
        voltage_limit=f"{volt.limit:g} V",
        steering_limit=f"{steer.limit:.7g} rad",
    )
    gains_text, ops = gain_lookup(law.table, precision, prefix)
    statements = []
    for k, ch in enumerate(law.channels):
        text, o = channel_statement(k + 1, ch, law, precision)
        statements.append(text)
        ops += o
    ops += Operations(finiteness_checks=5 + len(law.channels))
    source = templates.SOURCE.substitute(
        source_name=source_name,
        header_name=header_name,
        version=version,
        provenance=prov,
        prefix=prefix,
        PREFIX=P,
        limits=limit_defines(law, precision),
        tables=tables(law.table, precision, prefix),
        zero=literal(0.0, precision),
        declarations=declarations(law, prefix),
        gains=gains_text.rstrip("\n"),
        channels="".join(statements).rstrip("\n"),
        finite_outputs=" && ".join(f"isfinite({c.name})" for c in law.channels),
    )
    n_const = 0
    if law.table is not None and law.table.gains:
        n = len(law.table.speeds)
        n_const = n + len(law.table.gains) * (2 * n - 1)
    return GeneratedCode(
        header=header,
        source=source,
        operations=ops,
        constant_bytes=n_const * SIZES[precision],
        state_bytes=8,
    )

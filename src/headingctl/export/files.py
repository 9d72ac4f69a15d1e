"""``headingctl export``: the controller's C files, README and test vectors, written safely.

:func:`export_controller` renders every file in memory first (the header and source
from :mod:`~headingctl.export.cgen`, the vectors from
:mod:`~headingctl.export.vectors`, the README with the footprint), after the output
folder and its files were checked; then writes each atomically. A run that fails
while writing removes the files it created, so nothing it leaves blocks the next run.
"""

from __future__ import annotations

import math
import shlex
import tempfile
from dataclasses import dataclass
from pathlib import Path

from .. import __version__
from ..control.streaming import GAINS, INPUT_UNITS, StreamingController
from ..errors import ParameterError
from ..fileio import FileAccessError, check_output_dir, remove, write_text
from . import cgen, templates
from .compiled import TARGETS, ObjectSize, object_size
from .vectors import vector_rows, vectors_csv

__all__ = ["PRECISIONS", "ExportResult", "check_export_out", "export_controller", "file_names"]

#: The precisions the code can compute in.
PRECISIONS = ("double", "float")
#: Random measurement samples in the vector file (the edge cases come on top).
VECTOR_SAMPLES = 200


@dataclass(frozen=True, slots=True)
class ExportResult:
    """What ``export`` wrote and what the code costs.

    Attributes
    ----------
    files : tuple of Path
    operations : Operations
        Per update, worst case.
    constant_bytes, state_bytes : int
    source_lines : int
        Of the header and source together.
    object_sizes : tuple of ObjectSize
        For the targets whose compiler is installed (:data:`~.compiled.TARGETS`).
    vectors : int
        Rows of the vector file.
    max_tolerance : dict of str to float
        The largest tolerance of each output in the vector file.
    """

    files: tuple[Path, ...]
    operations: cgen.Operations
    constant_bytes: int
    state_bytes: int
    source_lines: int
    object_sizes: tuple[ObjectSize, ...]
    vectors: int
    max_tolerance: dict[str, float]


def file_names(prefix: str) -> tuple[str, str, str, str]:
    """The header, source, README and vector file names for ``prefix``."""
    return f"{prefix}.h", f"{prefix}.c", "README.md", f"{prefix}_vectors.csv"


def _provenance(ctrl: StreamingController, precision: str) -> list[tuple[str, str]]:
    info = ctrl.info
    law = ctrl.law
    rows = [("headingctl", __version__)]
    if "gains" in info:
        g = info["gains"]
        rows.append(
            (
                "controller",
                "cascaded P, fixed gains: "
                + ", ".join(f"{GAINS[k][0]} = {v!r} {GAINS[k][1]}" for k, v in g.items())
                + f" ({GAINS['inner_gain'][0]}: {info['inner_gain_rule']})",
            )
        )
    else:
        s = info["schedule"]
        lo, hi = s["speed_range"]
        rows.append(
            (
                "controller",
                f"cascaded P, gain schedule ({s['structure']}): "
                f"{s['knots']} knots {lo:g}-{hi:g} m/s, K_a = {s['inner_gain']!r} V/rad "
                f"({info['inner_gain_rule']})",
            )
        )
        if "schedule_file" in info:
            rows.append(
                (
                    "schedule file",
                    f"{info['schedule_file']} (sha256 {info['schedule_file_sha256']})",
                )
            )
        rows.append(("schedule table sha256", info["schedule_sha256"]))
    rows.append(("vehicle", f"{info['vehicle']} (parameters sha256 {info['vehicle_sha256']})"))
    steer = next(c for c in law.channels if c.name == "steering_command")
    volt = next(c for c in law.channels if c.name == "motor_voltage")
    rows.append(
        (
            "limits",
            f"steering +-{steer.limit!r} rad ({math.degrees(steer.limit):.6g} "
            f"deg), then voltage +-{volt.limit!r} V; gear ratio N = "
            f"{law.position_scale!r}",
        )
    )
    rows.append(("sample rate", f"{ctrl.sample_rate!r} Hz"))
    rows.append(("precision", precision))
    return rows


def _command(ctrl: StreamingController, out: Path, precision: str, prefix: str) -> str:
    info = ctrl.info
    cmd = ["headingctl", "export", "--out", str(out)]
    if "gains" in info:
        g = info["gains"]
        cmd += ["--kp", repr(g["kp"])]
        if g["yaw_rate_gain"]:
            cmd += ["--yaw-rate-gain", repr(g["yaw_rate_gain"])]
        if info["inner_gain_rule"] == "given":
            cmd += ["--inner-gain", repr(g["inner_gain"])]
    else:
        cmd += ["--schedule", info.get("schedule_file", "SCHEDULE.toml")]
        if info["inner_gain_rule"] == "given":
            cmd += ["--inner-gain", repr(info["schedule"]["inner_gain"])]
    cmd += ["--sample-rate", f"{ctrl.sample_rate:g}"]
    if info["vehicle"] != "built-in paper vehicle":
        cmd += ["--vehicle", info["vehicle"]]
    cmd += ["--precision", precision, "--prefix", prefix]
    return shlex.join(cmd)


def _law_md(ctrl: StreamingController) -> str:
    law = ctrl.law
    lines = [
        f"{k + 1}. `{ch.name}` [{ch.unit}] = {cgen.formula(ch).replace('+-', '±')}"
        for k, ch in enumerate(law.channels)
    ]
    const = ", ".join(
        f"{GAINS[g][0]} = {v:.10g} {GAINS[g][1]}"
        for g, v in law.gains.items()
        if g != "yaw_rate_gain" or v != 0.0 or law.table is None
    )
    lines.append("")
    lines.append(
        f"with {const}; N = {law.position_scale:.6g} motor radians per radian of front-wheel angle."
        if law.table is None or not law.table.gains
        else f"with {const} and "
        + ", ".join(GAINS[g.name][0] for g in law.table.gains)
        + f" from the schedule below; N = {law.position_scale:.6g} motor radians "
        "per radian of front-wheel angle."
    )
    return "\n".join(lines) + "\n"


def _schedule_md(ctrl: StreamingController) -> str:
    t = ctrl.law.table
    if t is None:
        return ""
    g = ctrl.gains_at
    lines = [
        "",
        "## Gain schedule",
        "",
        f"{len(t.speeds)} knots from {t.speeds[0]:g} to {t.speeds[-1]:g} m/s, "
        "interpolated as `simulate --schedule` does: K_p linearly in ln K_p, K_r "
        "linearly, K_a fixed; a speed outside the knots (by more than 1e-9 m/s) is "
        "refused, status 1, never extrapolated.",
        "",
        "| speed [m/s] | K_p [rad/rad] | K_r [s] |",
        "|---|---|---|",
    ]
    for v in t.speeds:
        k = g(v)
        lines.append(f"| {v:g} | {k['kp']:.6g} | {k['yaw_rate_gain']:.6g} |")
    return "\n".join(lines) + "\n"


_SIGNS = {
    "heading": ("θ", "left (counter-clockwise) positive; not wrapped"),
    "yaw_rate": ("r", "left positive"),
    "motor_angle": ("θ_m", "N × front-wheel angle; left positive"),
    "speed": ("V", "forward"),
    "reference": ("θ_ref", "as the heading, on its branch"),
}


def _footprint(
    code: cgen.GeneratedCode, sizes: tuple[ObjectSize, ...], lines: int, precision: str
) -> list[str]:
    """The footprint as text lines (for the README and the command's output)."""
    out = [
        f"- operations per update (worst case): {code.operations.summary()}",
        f"- constant data: {code.constant_bytes} bytes of tables"
        + (" (none: the gains are in the code)" if not code.constant_bytes else "")
        + f"; state: {code.state_bytes} bytes; stack: a few {precision}s",
        f"- source: {lines} lines (header and source)",
    ]
    if sizes:
        for s in sizes:
            out.append(
                f"- object code, {s.target}: text {s.text} B, data {s.data} B, "
                f"bss {s.bss} B (`{s.command}`)"
            )
    else:
        out.append("- object code: not measured (no C compiler found)")
    return out


def check_export_out(out: str | Path, *, prefix: str, overwrite: bool) -> Path:
    """Refuse, before any work, an output folder ``export`` cannot or may not write.

    The prefix must make valid C names; the folder is created if missing (its parent
    must exist) and must take files; an existing file of the export's names is refused
    unless ``overwrite``.
    """
    cgen.check_prefix(prefix)
    out = Path(out)
    names = file_names(prefix)
    check_output_dir(out, option="--out", files=names)
    if not overwrite:
        for n in names:
            if (out / n).exists() or (out / n).is_symlink():
                raise FileAccessError(
                    f"--out {out}",
                    f"{out / n} exists; not overwritten "
                    "(choose another folder or --prefix, or pass --overwrite)",
                )
    return out


def export_controller(
    ctrl: StreamingController,
    out: str | Path,
    *,
    precision: str = "double",
    prefix: str = "headingctl",
    overwrite: bool = False,
    command: str | None = None,
) -> ExportResult:
    """Write ``ctrl`` as C99 into the folder ``out``: header, source, README, vectors.

    Parameters
    ----------
    ctrl : StreamingController
    out : path
        The folder (created if missing; its parent must exist).
    precision : {"double", "float"}
    prefix : str
        Of the C names and the files (``<prefix>.h``, ``<prefix>.c``,
        ``<prefix>_vectors.csv``; and ``README.md``).
    overwrite : bool
        Replace files of those names; otherwise an existing one is refused, before
        anything is written.
    command : str, optional
        The command line, for the README (default: the equivalent ``headingctl export``).

    Raises
    ------
    ParameterError
        A bad prefix or precision.
    FileAccessError
        The folder cannot be written, or a file exists (without ``overwrite``).
    """
    if precision not in PRECISIONS:
        raise ParameterError("precision", precision, " or ".join(PRECISIONS))
    out = check_export_out(out, prefix=prefix, overwrite=overwrite)
    names = file_names(prefix)
    prov_rows = _provenance(ctrl, precision)
    prov_lines = [f"{k}: {v}" for k, v in prov_rows]
    code = cgen.generate(
        ctrl.law,
        prefix=prefix,
        precision=precision,
        sample_rate=ctrl.sample_rate,
        provenance=prov_lines,
        version=__version__,
    )
    rows = vector_rows(ctrl, precision, size=VECTOR_SAMPLES)
    vectors = vectors_csv(rows, prov_lines)
    tol = {k: max(r[2][k] for r in rows) for k in ("motor_voltage", "steering_command")}
    with tempfile.TemporaryDirectory(prefix="headingctl-export-") as tmp:
        (Path(tmp) / names[0]).write_text(code.header, encoding="utf-8")
        (Path(tmp) / names[1]).write_text(code.source, encoding="utf-8")
        sizes = tuple(
            s for s in (object_size(Path(tmp) / names[1], t) for t in TARGETS) if s is not None
        )
    lines = code.header.count("\n") + code.source.count("\n")
    readme = _readme(
        ctrl,
        code,
        sizes,
        lines,
        precision,
        prefix,
        prov_rows,
        len(rows),
        tol,
        command or _command(ctrl, out, precision, prefix),
    )
    texts = dict(zip(names, (code.header, code.source, readme, vectors), strict=True))
    created, written = [], []
    try:
        for n, text in texts.items():
            p = out / n
            new = not p.exists()
            write_text(p, text)
            written.append(p)
            if new:
                created.append(p)
    except BaseException:
        for p in created:  # a failed run leaves nothing that blocks the next
            remove(p)
        raise
    return ExportResult(
        files=tuple(written),
        operations=code.operations,
        constant_bytes=code.constant_bytes,
        state_bytes=code.state_bytes,
        source_lines=lines,
        object_sizes=sizes,
        vectors=len(rows),
        max_tolerance=tol,
    )


def footprint_lines(result: ExportResult, precision: str) -> list[str]:
    """What ``export`` prints about the code's size and cost."""
    code = cgen.GeneratedCode(
        header="",
        source="",
        operations=result.operations,
        constant_bytes=result.constant_bytes,
        state_bytes=result.state_bytes,
    )
    return _footprint(code, result.object_sizes, result.source_lines, precision)


def _readme(
    ctrl: StreamingController,
    code: cgen.GeneratedCode,
    sizes: tuple[ObjectSize, ...],
    lines: int,
    precision: str,
    prefix: str,
    prov: list[tuple[str, str]],
    nvec: int,
    tol: dict[str, float],
    command: str,
) -> str:
    law = ctrl.law
    h, c, _, v = file_names(prefix)
    reads = set(law.reads)
    steer = next(ch for ch in law.channels if ch.name == "steering_command")
    volt = next(ch for ch in law.channels if ch.name == "motor_voltage")
    inputs = "\n".join(
        f"| `{n}` | {_SIGNS[n][0]} | {INPUT_UNITS[n]} | {_SIGNS[n][1]} | "
        f"{'yes' if n in reads else 'no (pass 0; still checked)'} |"
        for n in ("heading", "yaw_rate", "motor_angle", "speed", "reference")
    )
    if precision == "double":
        pnote = "It reproduces the Python reference to the last bit (tested to 1e-12)."
    else:
        pnote = (
            f"The reference computes in double; in float the outputs differ from it by "
            f"at most the tolerance columns of the vectors (here up to "
            f"{tol['motor_voltage']:.2g} V and {tol['steering_command']:.2g} rad). On a "
            "Cortex-M4F, float is what the FPU computes; double would run in software."
        )
    arm = TARGETS[1]
    compile_example = (
        f"cc -std=c99 -Wall -Wextra -Werror -pedantic -O2 -c {c}\n"
        f"{arm.compiler} -std=c99 -Wall -Wextra -Werror -pedantic "
        f"{' '.join(arm.flags)} -c {c}"
    )
    speed_rule = (
        f"the speed is outside [{law.table.speeds[0]:g}, {law.table.speeds[-1]:g}] "
        "m/s (the schedule's knots; 1e-9 m/s of margin)"
        if law.table is not None
        else "never (fixed gains: the speed is not read)"
    )
    extra = (
        ", then the schedule's ends, knots and speeds beyond them" if law.table is not None else ""
    )
    return templates.README.substitute(
        title=f"{prefix}: the heading controller in C",
        version=__version__,
        command=command,
        provenance_rows="\n".join(f"| {k} | {val} |" for k, val in prov),
        header_name=h,
        source_name=c,
        vectors_name=v,
        prefix=prefix,
        PREFIX=prefix.upper(),
        period=f"{1.0 / ctrl.sample_rate:g}",
        rate=f"{ctrl.sample_rate:g}",
        input_rows=inputs,
        voltage_limit=f"{volt.limit:g} V",
        steering_limit=f"{steer.limit:.7g} rad ({math.degrees(steer.limit):.4g}°)",
        vehicle=ctrl.info["vehicle"],
        law_md=_law_md(ctrl),
        schedule_md=_schedule_md(ctrl),
        speed_rule=speed_rule,
        precision=precision,
        precision_note=pnote,
        compile_example=compile_example,
        vector_count=nvec,
        vector_extra=extra,
        footprint_md="\n".join(_footprint(code, sizes, lines, precision)),
    )

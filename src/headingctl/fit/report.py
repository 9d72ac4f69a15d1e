"""A whole fit: the stages asked for, their validation, and what ``headingctl fit`` writes.

:func:`run_fit` runs the stages on the logs (``--fit all``: each stage the logs have the
columns for, in the order stiffness, actuator, grip; grip only where a log reaches
:data:`~headingctl.fit.estimate.LIMIT_SHARE` of μ g), cross-validates each with two logs
or more, and estimates the understeer gradient from each log's steady samples.
:func:`report_dict` is the ``--json`` document, :func:`report_text` the table, and
:func:`write_outputs` the ``--out`` folder: ``vehicle.toml`` (the fitted vehicle),
``fit.json``, and the plots.
"""

from __future__ import annotations

import contextlib
import math
import re
import warnings
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..errors import HeadingctlError
from ..params import Setup
from ..units import DEG, GRAVITY
from .estimate import (
    LIMIT_SHARE,
    STAGES,
    Estimate,
    FitError,
    StageResult,
    Trace,
    fit_stage,
    friction_of,
)
from .logs import LogRecord
from .validate import UndersteerEstimate, cross_validate, understeer_from_log

__all__ = [
    "FIT_CHOICES",
    "FitReport",
    "FitWarning",
    "check_out",
    "output_folder",
    "output_names",
    "report_dict",
    "report_text",
    "run_fit",
    "write_outputs",
]

#: The ``--fit`` choices.
FIT_CHOICES = ("stiffness", "grip", "actuator", "all")

#: How each stage takes its logged input between samples unless ``--hold`` says: the
#: steering angle is a measured, continuous signal (linear between samples: foh); the
#: motor voltage is a digital drive's command, held over each sample (zoh). Either
#: model of the other kind of input lags or leads it by up to half a step, which biases
#: what a log determines weakly (the actuator's time constant).
DEFAULT_HOLD = {"stiffness": "foh", "grip": "foh", "actuator": "zoh"}

#: The columns each stage needs: groups of alternatives.
_NEEDS = {
    "stiffness": (("steering_angle", "motor_angle"), ("speed",), ("yaw_rate",)),
    "grip": (
        ("steering_angle", "motor_angle"),
        ("speed",),
        ("yaw_rate",),
        ("lateral_acceleration",),
    ),
    "actuator": (("motor_voltage",), ("motor_angle",)),
}


class FitWarning(UserWarning):
    """A defect of a log that was handled, or a caveat of a fit (one line)."""


@dataclass(frozen=True, slots=True, kw_only=True)
class FitReport:
    """Everything one ``headingctl fit`` found.

    Attributes
    ----------
    logs : tuple of LogRecord
    setup : Setup
        The input vehicle.
    vehicle : str or None
        Its file (None: the built-in paper vehicle).
    vehicle_sha256 : str or None
    fit : str
        The ``--fit`` asked for.
    hold : str or None
        The ``--hold`` asked for (None: each stage's :data:`DEFAULT_HOLD`; each
        :class:`StageResult` records the one it used).
    stages : mapping of str to StageResult
    skipped : mapping of str to str
        Stages not run under ``all``, and why.
    validation : mapping
        Stage → log → cross-validation entry (:func:`~headingctl.fit.validate.cross_validate`).
    validation_traces : mapping of str to tuple of Trace
    understeer : mapping of str to UndersteerEstimate or str
        By log: the steady-state estimate, or why there is none.
    estimates : mapping of str to Estimate
        The final estimate of each field (the grip stage's stiffnesses, where it ran,
        supersede the linear stage's: the nonlinear model holds at the limit too).
    warnings : tuple of str
    """

    logs: tuple[LogRecord, ...]
    setup: Setup
    vehicle: str | None
    vehicle_sha256: str | None
    fit: str
    hold: str | None
    stages: Mapping[str, StageResult]
    skipped: Mapping[str, str]
    validation: Mapping[str, Mapping[str, Mapping[str, Any]]]
    validation_traces: Mapping[str, tuple[Trace, ...]]
    understeer: Mapping[str, UndersteerEstimate | str]
    estimates: Mapping[str, Estimate]
    warnings: tuple[str, ...] = field(default=())


def _missing(log: LogRecord, stage: str) -> list[str]:
    """The columns (or alternatives) ``log`` lacks for ``stage``, as the file would name them."""
    from .logs import SIGNALS

    return [
        " or ".join(repr(log.columns.get(s, SIGNALS[s].column)) for s in group)
        for group in _NEEDS[stage]
        if not any(log.has(s) for s in group)
    ]


def _has(log: LogRecord, stage: str) -> bool:
    return not _missing(log, stage)


def _peak_ay(log: LogRecord) -> float:
    vals = [
        np.abs(np.asarray(s.signals["lateral_acceleration"]))
        for s in log.segments
        if "lateral_acceleration" in s.signals
    ]
    vals = [v[np.isfinite(v)] for v in vals]
    vals = [v for v in vals if v.size]
    return float(np.percentile(np.concatenate(vals), 99)) if vals else 0.0


def run_fit(
    logs: Sequence[LogRecord],
    setup: Setup,
    *,
    fit: str = "all",
    hold: str | None = None,
    vehicle: str | Path | None = None,
    vehicle_sha256: str | None = None,
    validate: bool = True,
) -> FitReport:
    """Fit the stages asked for to the logs, validate, estimate the steady understeer gradient.

    Warnings (each log's handled defects, each stage's caveats) are issued as
    :class:`FitWarning` as well as kept in the report.

    Raises
    ------
    FitError
        A stage asked for by name that a log lacks the columns for; ``all`` with no stage
        the logs can feed.
    """
    if fit not in FIT_CHOICES:
        raise FitError(f"--fit {fit!r}: must be one of {', '.join(FIT_CHOICES)}")
    notes: list[str] = [w for log in logs for w in log.warnings]
    stages: dict[str, StageResult] = {}
    skipped: dict[str, str] = {}
    wanted = list(STAGES) if fit == "all" else [fit]
    mu = friction_of(setup)
    for stage in wanted:
        use = [log for log in logs if _has(log, stage)]
        if fit != "all":
            use = list(logs)  # fit_stage names the log and the missing column
        elif not use:
            skipped[stage] = (
                f"no log has the columns it needs ({logs[0].path} lacks "
                f"{', '.join(_missing(logs[0], stage))})"
            )
            continue
        if fit == "all" and stage == "grip":
            peaks = {log.path: _peak_ay(log) for log in use}
            if max(peaks.values()) < LIMIT_SHARE * mu * GRAVITY:
                skipped[stage] = (
                    f"no log reaches {LIMIT_SHARE:.0%} of μ g (μ = {mu:g}; the "
                    f"largest |a_y| is {max(peaks.values()):.3g} m/s²): μ is not "
                    "fitted"
                )
                continue
        start: dict[str, float] = {}
        if stage == "grip" and "stiffness" in stages:
            start = {
                k: v
                for k, v in stages["stiffness"].values.items()
                if k.startswith("cornering_stiffness")
            }
        stages[stage] = fit_stage(stage, use, setup, start=start, hold=hold or DEFAULT_HOLD[stage])
        notes += list(stages[stage].notes)
    if not stages:
        log = logs[0]
        need = "; ".join(
            f"the {k} fit needs {', '.join(_missing(log, k))}"
            for k in ("stiffness", "actuator")
            if _missing(log, k)
        )
        alt = " (or give a constant speed with --speed)" if "speed" in need else ""
        raise FitError(
            f"{log.path}: no stage can be fitted: {need} (missing column; map "
            f"another column with --columns{alt})"
        )
    validation: dict[str, dict[str, Any]] = {}
    vtraces: dict[str, tuple[Trace, ...]] = {}
    if validate:
        for name, res in stages.items():
            use = [log for log in logs if log.path in res.logs]
            start = {k: v for k, v in res.values.items() if k.startswith("cornering")}
            v, tr = cross_validate(res, use, setup, start=start)
            if v:
                validation[name] = v
                vtraces[name] = tuple(tr)
    estimates: dict[str, Estimate] = {}
    for name in ("stiffness", "actuator", "grip"):
        if name in stages:
            for e in stages[name].estimates:
                estimates[e.field] = e
    understeer: dict[str, UndersteerEstimate | str] = {}
    vehicle_stage = stages.get("grip") or stages.get("stiffness")
    for log in logs:
        biases = None
        stiff = None
        if vehicle_stage is not None and log.path in vehicle_stage.fits:
            biases = vehicle_stage.fits[log.path].biases
            stiff = (
                vehicle_stage.values["cornering_stiffness_front_axle"],
                vehicle_stage.values["cornering_stiffness_rear_axle"],
            )
        understeer[log.path] = understeer_from_log(log, setup, biases=biases, stiffness=stiff)
    for n in notes:
        warnings.warn(n, FitWarning, stacklevel=2)
    return FitReport(
        logs=tuple(logs),
        setup=setup,
        vehicle=None if vehicle is None else str(vehicle),
        vehicle_sha256=vehicle_sha256,
        fit=fit,
        hold=hold,
        stages=stages,
        skipped=skipped,
        validation=validation,
        validation_traces=vtraces,
        understeer=understeer,
        estimates=estimates,
        warnings=tuple(notes),
    )


# --- the JSON document ------------------------------------------------------------------


def _num(x: Any) -> Any:
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(x) else None
    return x


def _clean(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: _clean(v) for k, v in d.items()}
    if isinstance(d, list | tuple):
        return [_clean(v) for v in d]
    return _num(d)


def report_dict(r: FitReport) -> dict[str, Any]:
    """The ``--json`` document (SI units; see the README's "Fitting the model" section)."""
    fits: dict[str, dict[str, Any]] = {}
    for name, res in r.stages.items():
        for log, f in res.fits.items():
            fits.setdefault(log, {})[name] = f.as_dict()
    validation: dict[str, dict[str, Any]] = {}
    for name, by_log in r.validation.items():
        for log, v in by_log.items():
            validation.setdefault(log, {})[name] = dict(v)
    understeer: dict[str, Any] = {}
    for log, u in r.understeer.items():
        understeer[log] = u.as_dict() if isinstance(u, UndersteerEstimate) else {"reason": u}
    fitted = r.estimates.get("understeer_gradient")
    return _clean(
        {
            "estimates": {k: e.as_dict() for k, e in r.estimates.items()},
            "fit": fits,
            "validation": validation,
            "understeer": {
                "from_fitted_stiffness": None if fitted is None else fitted.as_dict(),
                "steady_state": understeer,
            },
            "stages": {
                name: {
                    "logs": list(res.logs),
                    "dof": res.dof,
                    "s2": res.s2,
                    "hold": res.hold,
                    "notes": list(res.notes),
                    "estimates": {e.field: e.as_dict() for e in res.estimates},
                }
                for name, res in r.stages.items()
            },
            "skipped": dict(r.skipped),
            "warnings": list(r.warnings),
            "inputs": {
                "logs": [
                    {
                        "name": log.path,
                        "sha256": log.sha256,
                        "rows": log.rows,
                        "samples": log.samples,
                        "segments": len(log.segments),
                        "step": log.step,
                        "resampled": log.resampled,
                        "columns": dict(log.columns),
                        "units": dict(log.units),
                    }
                    for log in r.logs
                ],
                "vehicle": {
                    "source": r.vehicle if r.vehicle is not None else r.setup.source,
                    "sha256": r.vehicle_sha256,
                },
                "fit": r.fit,
                "hold": r.hold or {name: res.hold for name, res in r.stages.items()},
                "confidence": 0.95,
                "version": __version__,
            },
        }
    )


# --- the table ---------------------------------------------------------------------------


def _value(e: Estimate) -> tuple[str, str]:
    if not e.identifiable or e.value is None:
        return "not identifiable", e.reason
    if e.field == "understeer_gradient":
        f = GRAVITY / DEG
        return (
            f"{e.value * f:.4g} deg/g",
            f"[{e.ci_low * f:.4g}, {e.ci_high * f:.4g}] deg/g ({e.interval})",
        )
    return (f"{e.value:.5g} {e.unit}", f"[{e.ci_low:.5g}, {e.ci_high:.5g}] {e.unit} ({e.interval})")


def report_text(r: FitReport) -> str:
    """The fit as a few tables: estimates, fit and cross-validation per log, understeer."""
    held = ", ".join(
        f"{name} {'linear (foh)' if res.hold == 'foh' else 'held (zoh)'}"
        for name, res in r.stages.items()
    )
    lines = [f"vehicle: {r.vehicle or r.setup.source}; fit {r.fit}; input between samples: {held}"]
    for log in r.logs:
        lines.append(
            f"log: {log.path}: {log.samples} samples in {len(log.segments)} "
            f"segment(s) at {log.step * 1e3:.4g} ms, sha256 {log.sha256[:16]}…"
        )
    lines.append("")
    rows = [(e.field, *_value(e)) for e in r.estimates.values()]
    w0 = max(len(a) for a, _, _ in rows)
    w1 = max(len(b) for _, b, _ in rows)
    lines.append("Estimates (95 % intervals)")
    lines.append("--------------------------")
    lines += [f"  {a:<{w0}}  {b:>{w1}}  {c}" for a, b, c in rows]
    for name, why in r.skipped.items():
        lines.append(f"  ({name}: not fitted: {why})")
    lines.append("")
    lines.append("Fit quality per log (NRMSE: 0 perfect, 1 no better than the mean; VAF %)")
    lines.append("-----------------------------------------------------------------------")
    for name, res in r.stages.items():
        for log, f in res.fits.items():
            q = ", ".join(f"{o} NRMSE {f.nrmse[o]:.3g} VAF {f.vaf[o]:.1f}" for o in f.nrmse)
            b = "; ".join(
                f"{k} {e.value:.3g} {e.unit} [{e.ci_low:.3g}, {e.ci_high:.3g}]"
                for k, e in f.biases.items()
            )
            lines.append(f"  {name:<9}  {log}: {q}" + (f"; {b}" if b else ""))
            v = r.validation.get(name, {}).get(log)
            if v and "nrmse" in v:
                qv = ", ".join(
                    f"{o} NRMSE {v['nrmse'][o]:.3g} VAF {v['vaf'][o]:.1f}" for o in v["nrmse"]
                )
                lines.append(
                    f"  {'':<9}  {'':<{len(log)}}  predicted by the fit to "
                    f"{', '.join(v['fitted_on'])}: {qv}"
                )
            elif v and "error" in v:
                lines.append(f"  {'':<9}  cross-validation: {v['error']}")
    if not r.validation and len(r.logs) < 2:
        lines.append("  (cross-validation needs two logs or more: give another --log)")
    lines.append("")
    lines.append("Understeer gradient from steady driving (ISO 4138-style: δ − l r/V = K a_y)")
    lines.append("--------------------------------------------------------------------------")
    f = GRAVITY / DEG
    fitted = r.estimates.get("understeer_gradient")
    if fitted is not None and fitted.value is not None:
        lines.append(
            f"  from the fitted stiffnesses: K = {fitted.value * f:.4g} deg/g "
            f"[{fitted.ci_low * f:.4g}, {fitted.ci_high * f:.4g}]"
        )
    for log, u in r.understeer.items():
        if isinstance(u, UndersteerEstimate):
            g = u.gradient
            extra = (
                f"; slope dδ/da_y = K + l/V² = {u.slope * f:.4g} deg/g at "
                f"{u.speed_range[0]:.3g} m/s"
                if u.slope is not None
                else ""
            )
            lines.append(
                f"  {log}: K = {g.value * f:.4g} deg/g [{g.ci_low * f:.4g}, "
                f"{g.ci_high * f:.4g}] from {u.samples} steady samples{extra}"
            )
        else:
            lines.append(f"  {log}: none ({u})")
    return "\n".join(lines)


# --- the --out folder ---------------------------------------------------------------------


def _stems(logs: Sequence[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    used: set[str] = set()
    for path in logs:
        stem = re.sub(r"[^A-Za-z0-9._-]+", "_", Path(path).stem) or "log"
        name, k = stem, 2
        while name in used:
            name, k = f"{stem}-{k}", k + 1
        used.add(name)
        out[path] = name
    return out


def output_names(logs: Sequence[str], stages: Sequence[str]) -> list[str]:
    """The files ``--out`` may hold after a fit of ``stages`` on ``logs`` (for the checks
    before the work): the vehicle, the JSON, one plot per stage and log, one understeer plot
    per log."""
    stems = _stems(logs)
    names = ["vehicle.toml", "fit.json"]
    for stage in stages:
        names += [f"{stage}-{stems[p]}.png" for p in logs]
    names += [f"understeer-{stems[p]}.png" for p in logs]
    return names


def write_outputs(r: FitReport, out: str | Path) -> list[Path]:
    """Write the fitted vehicle, the JSON and the plots into the folder ``out``.

    Each file is written whole or not at all (:mod:`headingctl.fileio`). If a write fails
    (a full disk), the files this call has written are removed again, so that a failed run
    leaves nothing that blocks the next; files of the fit's names (:func:`output_names`)
    that this fit does not write (another stage's plots from an earlier fit, replaced with
    ``--overwrite``) are removed, so the folder never holds plots of another fit beside
    this fit's ``fit.json``. The plots need matplotlib; without it they are skipped with a
    :class:`FitWarning`.
    """
    from ..fileio import remove

    out = Path(out)
    written: list[Path] = []
    try:
        _write_all(r, out, written)
    except BaseException:
        for p in written:
            with contextlib.suppress(HeadingctlError):
                remove(p)
        raise
    keep = {p.name for p in written}
    for name in output_names([log.path for log in r.logs], STAGES):
        if name not in keep and (out / name).is_file():
            remove(out / name)
    return written


def _write_all(r: FitReport, out: Path, written: list[Path]) -> None:
    import json

    from ..fileio import write_text
    from ..jsonio import jsonable
    from .validate import plot_stage, plot_understeer
    from .vehiclefile import fitted_vehicle_text

    doc = report_dict(r)
    text, _ = fitted_vehicle_text(
        r.setup,
        r.vehicle,
        r.estimates,
        r.logs,
        fit=r.fit,
        fits=doc["fit"],
        out_name=str(out / "vehicle.toml"),
    )
    written.append(write_text(out / "vehicle.toml", text))
    written.append(write_text(out / "fit.json", json.dumps(jsonable(doc), indent=2) + "\n"))
    try:
        from ..plots import pyplot

        pyplot()
    except HeadingctlError as e:
        warnings.warn(f"{e}; the plots were not drawn", FitWarning, stacklevel=3)
        return
    stems = _stems([log.path for log in r.logs])
    for name, res in r.stages.items():
        for log in res.logs:
            written.append(
                plot_stage(
                    res,
                    log,
                    out / f"{name}-{stems[log]}.png",
                    validation=r.validation_traces.get(name, ()),
                )
            )
    fitted = r.estimates.get("understeer_gradient")
    for log, u in r.understeer.items():
        if isinstance(u, UndersteerEstimate):
            written.append(plot_understeer(u, out / f"understeer-{stems[log]}.png", fitted=fitted))


def check_out(out: str | Path, logs: Sequence[str], fit: str, *, overwrite: bool) -> Path:
    """Refuse, before any work, an ``--out`` folder that cannot take the fit's files, or that
    holds one of them already (without ``overwrite``).

    Every name a fit of these logs may write counts, whatever ``fit`` is, so that a
    fit's files never stand beside another fit's (:func:`write_outputs`).
    """
    from ..fileio import FileAccessError, check_output_dir

    if fit not in FIT_CHOICES:
        raise FitError(f"--fit {fit!r}: must be one of {', '.join(FIT_CHOICES)}")
    names = output_names(logs, STAGES)
    p = Path(out)
    if not overwrite and p.is_dir():
        there = [n for n in names if (p / n).exists() or (p / n).is_symlink()]
        if there:
            raise FileAccessError(
                f"--out {p}",
                f"holds {', '.join(there[:3])}"
                + (f" and {len(there) - 3} more" if len(there) > 3 else "")
                + " already; not overwritten (choose another folder or pass "
                "--overwrite)",
            )
    return check_output_dir(p, option="--out", files=names)


@contextlib.contextmanager
def output_folder(
    out: str | Path, logs: Sequence[str], fit: str, *, overwrite: bool
) -> Iterator[Path]:
    """:func:`check_out` before the work; a folder this made is removed again if the work
    fails before anything is written in it (a bad log found after the check)."""
    p = Path(out)
    made = not p.exists()
    folder = check_out(p, logs, fit, overwrite=overwrite)
    try:
        yield folder
    except BaseException:
        if made:
            with contextlib.suppress(OSError):
                folder.rmdir()  # only if empty: never anything that was written
        raise

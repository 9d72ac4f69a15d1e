"""The fitted vehicle as a parameter file: the input vehicle with the fitted fields replaced.

The input vehicle's parameter file (or, for the built-in paper vehicle, the commented
template, which holds the same figures) is read as TOML and the identifiable estimates
replace its keys:

============================================  =============================================
estimate                                      key
============================================  =============================================
``cornering_stiffness_front_axle``, ``_rear``  ``[tires] stiffness = "given"``,
                                              ``front_axle``, ``rear_axle`` (an axle whose
                                              stiffness is not identifiable keeps the input's
                                              value)
``friction``                                  ``[tires] friction``
``magic_formula_shape``                       ``[tires.magic_formula] shape``
``viscous_friction``                          ``[actuator] viscous_friction``
``rotor_inertia``                             ``[actuator] rotor_inertia``
============================================  =============================================

Everything else (the body, the other tire and motor figures, the gear train) is the input's.
The file starts with the provenance as comments: the version, the command's stage, the
logs with their SHA-256, the input vehicle with its own, every estimate with its interval
and whether it was written. It is checked with the parameter-file reader before it is
written, so it loads with :func:`headingctl.load_setup` and feeds ``design``.
"""

from __future__ import annotations

import copy
import hashlib
import math
import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import tomli_w

from .. import __version__, paramfile
from ..errors import HeadingctlError
from ..params import Setup
from .estimate import Estimate, friction_of
from .logs import LogRecord

__all__ = [
    "fitted_vehicle_text",
    "vehicle_document",
]


def vehicle_document(
    setup: Setup, vehicle: str | Path | None
) -> tuple[dict[str, Any], str, str | None]:
    """The input vehicle as a TOML document, its source and its file's SHA-256.

    For the built-in paper vehicle (``vehicle`` None): the template's document (the same
    figures, :data:`headingctl.paramfile.TEMPLATE`) and no hash.
    """
    if vehicle is None:
        return tomllib.loads(paramfile.TEMPLATE), setup.source, None
    doc, text = paramfile.read_toml(vehicle)
    return doc, str(vehicle), hashlib.sha256(text.encode("utf-8")).hexdigest()


def _fmt(e: Estimate) -> str:
    if not e.identifiable or e.value is None:
        return f"{e.field}: not identifiable ({e.reason})"
    return (
        f"{e.field} = {e.value:.6g} {e.unit}, {e.interval} 95 % interval "
        f"[{e.ci_low:.6g}, {e.ci_high:.6g}]"
    )


def fitted_vehicle_text(
    setup: Setup,
    vehicle: str | Path | None,
    estimates: Mapping[str, Estimate],
    logs: Sequence[LogRecord],
    *,
    fit: str,
    fits: Mapping[str, Mapping[str, Any]] | None = None,
    out_name: str = "vehicle.toml",
) -> tuple[str, list[str]]:
    """The fitted vehicle's parameter file, and the keys it replaced.

    Parameters
    ----------
    setup : Setup
        The input vehicle.
    vehicle : path or None
        Its file (None: the built-in paper vehicle).
    estimates : mapping of str to Estimate
        The fit's estimates by field.
    logs : sequence of LogRecord
    fit : str
        The ``--fit`` that was asked for.
    fits : mapping, optional
        Log → stage → ``{"nrmse": {...}}``, for the provenance.

    Raises
    ------
    HeadingctlError
        The fitted figures make an invalid vehicle (a derived figure out of range): the
        parameter-file reader's message.
    """
    doc, source, sha = vehicle_document(setup, vehicle)
    doc = copy.deepcopy(doc)
    replaced: list[str] = []
    notes: list[str] = []

    def ok(name: str) -> Estimate | None:
        e = estimates.get(name)
        return e if e is not None and e.identifiable and e.value is not None else None

    tires = doc.setdefault("tires", {})
    ef, er = ok("cornering_stiffness_front_axle"), ok("cornering_stiffness_rear_axle")
    if ef is not None or er is not None:
        cf, cr = setup.axle_stiffness
        tires["stiffness"] = "given"
        tires["front_axle"] = float(ef.value) if ef is not None else float(cf)
        tires["rear_axle"] = float(er.value) if er is not None else float(cr)
        replaced.append('[tires] stiffness = "given"')
        for key, e in (("front_axle", ef), ("rear_axle", er)):
            if e is not None:
                replaced.append(f"[tires] {key}")
            else:
                notes.append(
                    f"[tires] {key} = {tires[key]:.6g} N/rad is the input's (its "
                    "estimate is not identifiable)"
                )
    mu = ok("friction")
    if mu is not None:
        tires["friction"] = float(mu.value)
        replaced.append("[tires] friction")
    shape = ok("magic_formula_shape")
    if shape is not None:
        tires.setdefault("magic_formula", {})["shape"] = float(shape.value)
        replaced.append("[tires.magic_formula] shape")
    act = doc.setdefault("actuator", {})
    for name in ("viscous_friction", "rotor_inertia"):
        e = ok(name)
        if e is not None:
            if e.value <= 0:
                notes.append(
                    f"[actuator] {name}: the estimate {e.value:.4g} is not positive; "
                    "kept the input's"
                )
                continue
            act[name] = float(e.value)
            replaced.append(f"[actuator] {name}")
    body = tomli_w.dumps(doc)
    try:  # the file must load: the reader's own checks, before anything is written
        paramfile.parse_setup(tomllib.loads(body), source=out_name)
    except HeadingctlError as e:
        raise HeadingctlError(f"the fitted vehicle would not be valid: {e}") from None
    head = [
        f"# Fitted vehicle: written by headingctl {__version__} (headingctl fit --fit {fit}).",
        f"# Input vehicle: {source}" + (f" (sha256 {sha})" if sha else ""),
        "# Logs:",
    ]
    head += [f"#   {log.path}  sha256 {log.sha256}" for log in logs]
    head.append("# Estimates (95 % intervals):")
    for e in estimates.values():
        head.append(f"#   {_fmt(e)}")
    if fits:
        head.append("# Fit quality (NRMSE per output):")
        for log, stages in fits.items():
            for stage, f in stages.items():
                q = ", ".join(
                    f"{k} {v:.3g}"
                    for k, v in f.get("nrmse", {}).items()
                    if isinstance(v, float) and math.isfinite(v)
                )
                head.append(f"#   {log} ({stage}): {q}")
    head.append(
        "# Replaced: "
        + (", ".join(replaced) if replaced else "nothing (no estimate was identifiable)")
    )
    head += [f"# Note: {n}" for n in notes]
    if "[tires] friction" not in replaced:
        head.append(f"# The tires' friction used by the fit: μ = {friction_of(setup):g}")
    return "\n".join(head) + "\n\n" + body, replaced

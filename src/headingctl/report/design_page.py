"""``headingctl design --out DIR``: the designs' plots, a JSON record and a short HTML page.

The page (``design.html``, self-contained) holds the inputs, the inner loop's figures,
the design table against the time-optimal bound, the robustness figures when computed,
and the analysis plots: step responses against the time-optimal trajectories, root
locus against the outer gain, closed-loop poles against speed, and the Bode plot with
the margins of the linearised loop at each design speed.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..design.search import combined_robustness_note
from ..design.spec import GRIP_SATURATED_SHARE, SATURATED_AT
from ..errors import HeadingctlError
from ..jsonio import jsonable
from ..numfmt import gain
from ..units import DEG, GRAVITY
from .html import _e, _Raw, _table

__all__ = ["DESIGN_FILES", "check_design_out", "inner_doc", "write_design_page"]

#: Files of fixed names the page writes (one root-locus and one Bode figure per speed too).
DESIGN_FILES = ("design.html", "designs.json", "responses.png", "poles_vs_speed.png")

# .wide scrolls a table sideways inside its own box when the window is narrower than the
# table (the design table has 13 columns with the robustness figures), instead of the
# page being cut off at the right edge; on a narrow window (800 px) the tables set smaller
# so that the designs table fits whole
_CSS = """body{font-family:system-ui,sans-serif;max-width:76rem;margin:2rem auto;padding:0 1rem;
color:#222}table{border-collapse:collapse;margin:.5rem 0 1rem}td,th{border:1px solid #ccc;
padding:.2rem .45rem;text-align:right}th{background:#f3f3f3;font-size:.92em}img{max-width:100%}
figure{max-width:60rem}p{max-width:60rem}
.wide{overflow-x:auto;max-width:100%}.wide table{margin:0 0 .2rem}td{white-space:nowrap}
.note{color:#a40}
@media (max-width:900px){table{font-size:.82em}td,th{padding:.15rem .3rem}}"""


def check_design_out(out: Path, *, overwrite: bool, speeds: Sequence[float] = ()) -> None:
    """Refuse, before any work, an ``--out`` folder the page cannot or may not be written to.

    The folder must be writable (it is created if missing; its parent must exist), no
    folder or pipe may stand where a file of the page goes (for the design ``speeds``,
    m/s), and a page's files are replaced only with ``overwrite``.

    Raises
    ------
    HeadingctlError
        A :class:`~headingctl.fileio.FileAccessError` for a location that cannot be
        written.
    """
    from ..fileio import check_output_dir

    # the names write_design_page gives the figures of each speed
    per_speed = [f"{kind}_{v:g}mps.png" for v in speeds for kind in ("root_locus", "bode")]
    check_output_dir(out, option="--out", files=[*DESIGN_FILES, *per_speed])
    if overwrite:
        return
    clash = sorted(
        {
            *(n for n in DESIGN_FILES if (out / n).exists()),
            *(p.name for p in out.glob("root_locus_*mps.png")),
            *(p.name for p in out.glob("bode_*mps.png")),
        }
    )
    if clash:
        raise HeadingctlError(
            f"--out {out}: would replace {', '.join(clash[:4])}"
            f"{' ...' if len(clash) > 4 else ''} (choose another folder or "
            "pass --overwrite)"
        )


def inner_doc(inner: Any) -> dict[str, Any]:
    """The inner loop's figures under the ``design --json`` keys (SI; margins in dB, deg)."""
    return {
        "inner_gain": inner.inner_gain,
        "stable_range": list(inner.stable_range),
        "gain_margin_db": inner.gain_margin_db,
        "phase_margin_deg": inner.phase_margin,
        "gain_crossover": inner.gain_crossover,
        "phase_crossover": inner.phase_crossover,
        "bandwidth": inner.bandwidth,
        "damping": inner.damping,
    }


def write_design_page(
    designs: Sequence[Any], setup: Any, inner: Any, inputs: dict[str, Any], out: Path
) -> list[Path]:
    """Write the figures, ``designs.json`` and ``design.html``; return the paths, page first."""
    from ..fileio import make_dir, remove, write_bytes, write_text
    from ..plots import (
        bode_figure,
        design_response_figure,
        figure_png,
        poles_vs_speed_figure,
        root_locus_figure,
    )

    figs: list[tuple[str, str, bytes]] = []
    figs.append(
        (
            "responses.png",
            "Step responses of the designs (solid) and the time-optimal trajectories (dashed)",
            figure_png(design_response_figure(designs)),
        )
    )
    figs.append(
        (
            "grip.png",
            "Left: each axle's lateral force against slip angle (the set-up's tire model; "
            "dotted: the linear tire), with the grip μ F_z marked. Right: each design's "
            "peak friction use |F_y| / (μ F_z) per axle, with the limit that binds its "
            "time-optimal bound",
            figure_png(grip_figure(designs, setup)),
        )
    )
    speeds = np.array([d.speed for d in designs])
    order = np.argsort(speeds)
    ka = designs[0].inner_gain
    plant = designs[0].spec.plant
    if len(designs) > 1:  # between the design speeds only: no extrapolated gains
        v_grid = np.linspace(speeds.min(), speeds.max(), 60)
        kp_s = np.exp(np.interp(v_grid, speeds[order], np.log([designs[i].kp for i in order])))
        kr_s = np.interp(v_grid, speeds[order], [designs[i].yaw_rate_gain for i in order])
        cap = (
            "Closed-loop poles of the linearised loop against speed, with the designs' "
            "gains interpolated between design speeds (K_p log-linearly, K_r linearly)"
        )
    else:
        d = designs[0]
        v_grid = np.linspace(0.5 * d.speed, 1.5 * d.speed, 60)
        kp_s, kr_s = np.full(60, d.kp), np.full(60, d.yaw_rate_gain)
        cap = (
            f"Closed-loop poles of the linearised loop against speed, with the gains of "
            f"the {d.speed:g} m/s design held fixed"
        )
    figs.append(
        (
            "poles_vs_speed.png",
            cap,
            figure_png(
                poles_vs_speed_figure(
                    setup, v_grid, kp=kp_s, yaw_rate_gain=kr_s, inner_gain=ka, plant=plant
                )
            ),
        )
    )
    for d in designs:
        figs.append(
            (
                f"root_locus_{d.speed:g}mps.png",
                f"Root locus against Kp at {d.speed:g} m/s (Kr = {gain(d.yaw_rate_gain)} s; "
                "the design's Kp marked)",
                figure_png(
                    root_locus_figure(
                        setup,
                        d.speed,
                        kp_range=(d.kp / 100, d.kp * 100),
                        yaw_rate_gain=d.yaw_rate_gain,
                        inner_gain=ka,
                        mark_kp=d.kp,
                        plant=plant,
                    )
                ),
            )
        )
        figs.append(
            (
                f"bode_{d.speed:g}mps.png",
                f"Bode plot of the linearised outer loop at {d.speed:g} m/s, with its margins",
                figure_png(
                    bode_figure(
                        setup,
                        d.speed,
                        kp=d.kp,
                        yaw_rate_gain=d.yaw_rate_gain,
                        inner_gain=ka,
                        plant=plant,
                    )
                ),
            )
        )
    doc = {
        "designs": [d.as_dict() for d in designs],
        "inner_loop": inner_doc(inner),
        "inputs": inputs,
    }
    text = _page(designs, inner, inputs, figs)
    # everything is rendered: only now are files touched, each written whole or not at all
    make_dir(out)
    # --overwrite was given (or the folder held none of these): figures of speeds not
    # designed this time would sit beside the new page as if they belonged to it
    names = {name for name, _, _ in figs}
    for old in (*out.glob("root_locus_*mps.png"), *out.glob("bode_*mps.png")):
        if old.name not in names:
            remove(old)
    written = [write_bytes(out / name, png) for name, _, png in figs]
    written.append(write_text(out / "designs.json", json.dumps(jsonable(doc), indent=2)))
    return [write_text(out / "design.html", text), *written]


def grip_figure(designs: Sequence[Any], setup: Any) -> Any:
    """The tire curves per axle and the designs' friction use.

    Parameters
    ----------
    designs : sequence of :class:`~headingctl.design.Design`
    setup : Setup
        The vehicle and tire model; μ is the designs' (``Design.friction``), else the
        set-up's.

    Returns
    -------
    matplotlib.figure.Figure
        Left: F_y [kN] against slip angle α [deg] for the front and rear axle, the
        tire model's curve (solid) and the linear tire's C_α α (dotted), μ F_z dashed,
        static normal loads. Right: peak |F_y| / (μ F_z) of each design per axle (bars;
        hatched where estimated by the linear model), the limit 1 and the binding limit
        of each speed above its bars.
    """
    from ..plots import pyplot

    plt = pyplot()
    b = setup.bicycle
    mu = next((d.friction for d in designs if d.friction is not None), setup.tires.friction)
    tire = setup.tires.model
    l = b.lf + b.lr
    axles = (
        ("front", b.cornering_stiffness_front_axle, b.mass * GRAVITY * b.lr / l, "C0"),
        ("rear", b.cornering_stiffness_rear_axle, b.mass * GRAVITY * b.lf / l, "C1"),
    )
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.2))
    peak = max(
        float(np.nan_to_num(tire.peak_slip_angle(c, mu, fz), nan=0.0, posinf=0.0))
        for _, c, fz, _ in axles
    )
    amax = max(1.6 * peak, 4.0 * DEG) if peak > 0 else 10.0 * DEG
    alpha = np.linspace(0.0, amax, 400)
    for name, c, fz, col in axles:
        f = np.asarray(tire.force(alpha, c, mu, fz), float)
        ax1.plot(alpha / DEG, f / 1e3, color=col, label=f"{name} axle ({tire.name})")
        lin = c * alpha
        keep = lin <= 1.3 * mu * fz
        ax1.plot(
            alpha[keep] / DEG,
            lin[keep] / 1e3,
            color=col,
            ls=":",
            lw=1,
            label=f"{name} axle, linear tire C_α α",
        )
        ax1.axhline(mu * fz / 1e3, color=col, ls="--", lw=0.9)
        ax1.annotate(
            f"μ F_z = {mu * fz / 1e3:.2f} kN",
            (amax / DEG, mu * fz / 1e3),
            xytext=(-4, 2),  # inside the frame, just above its line
            textcoords="offset points",
            ha="right",
            va="bottom",
            fontsize=8,
            color=col,
        )
    ax1.set_xlabel("slip angle α [deg]")
    ax1.set_ylabel("lateral force F_y [kN]")
    ax1.set_title(f"tire curves per axle, μ {mu:g}, static normal loads", fontsize=9)
    ax1.legend(fontsize=8, loc="lower right")
    ax1.set_xlim(0, amax / DEG)
    ax1.set_ylim(0, None)
    x = np.arange(len(designs))
    w = 0.38
    # headroom above the limit 1 and the tallest bar for the legend (one row) and the
    # binding limits, so neither covers a bar or the limit's line
    top = 1.45
    for k, (name, _, _, col) in enumerate(axles):
        use = [getattr(d, f"peak_friction_use_{name}_axle") for d in designs]
        vals = np.array([np.nan if u is None else u for u in use], float)
        top = max(top, float(np.nanmax(vals, initial=0.0)) * 1.3)
        hatch = ["//" if d.friction_use_estimated else "" for d in designs]
        for i, v in enumerate(vals):
            ax2.bar(
                x[i] + (k - 0.5) * w,
                v,
                w,
                color=col,
                hatch=hatch[i],
                label=f"{name} axle" if i == 0 else None,
            )
    ax2.axhline(1.0, color="k", lw=0.9, ls="--", label="grip limit μ F_z")
    for i, d in enumerate(designs):
        ax2.annotate(
            f"{d.binding_limit} binds", (x[i], top * 0.96), ha="center", va="top", fontsize=8
        )
    ax2.set_ylim(0, top)
    ax2.set_xticks(x, [f"{d.speed:g} m/s" for d in designs])
    ax2.set_xlabel("design speed")
    ax2.set_ylabel("peak friction use |F_y| / (μ F_z) [-]")
    verified = designs[0].friction is not None if designs else False
    ax2.set_title(
        "friction use of each design on the nonlinear plant"
        if verified
        else "friction use of each design (hatched: the linear model's estimate)",
        fontsize=9,
    )
    ax2.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, 0.905), ncol=3)
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


_INPUT_LABELS = {
    "vehicle": ("vehicle", ""),
    "structure": ("structure", ""),
    "robust": ("designed for the worst case", ""),
    "overshoot_percent": ("overshoot allowed", "%"),
    "band": ("settling band", "of the step"),
    "step_deg": ("heading step", "deg"),
    "duration": ("run length", "s"),
    "plant": ("plant searched on", ""),
    "friction": ("friction coefficient μ", ""),
    "tire_model": ("tire model", ""),
    "verified_plant": ("plant verified on", ""),
    "grip_saturated_share": ("largest share of the run with an axle saturated", "(fraction)"),
    "saturated_at": ("an axle counts as saturated at", "of μ F_z"),
    "inner_gain": ("inner gain Ka", "V/rad"),
    "inner_gain_rule": ("inner gain rule", ""),
    "version": ("headingctl version", ""),
}


def _input_rows(inputs: dict[str, Any]) -> list[list[str]]:
    rows = []
    for k, v in inputs.items():
        if k == "uncertainty":
            continue
        label, unit = _INPUT_LABELS.get(k, (k, ""))
        if v is None:
            text = "none"
        elif isinstance(v, bool):
            text = "yes" if v else "no"
        elif k == "band":
            text = f"{100 * v:g} %"
            unit = "of the step"
        elif isinstance(v, float):
            text = f"{v:.4g}"
        else:
            text = str(v)
        rows.append([label, f"{text} {unit}".strip()])
    return rows


def _n(x: Any, fmt: str) -> Any:
    return "—" if x is None or (isinstance(x, float) and not np.isfinite(x)) else format(x, fmt)


def _page(
    designs: Sequence[Any], inner: Any, inputs: dict[str, Any], figs: list[tuple[str, str, bytes]]
) -> str:
    robust = designs[0].robust is not None
    # two tables of a dozen columns or fewer, each fitting a laptop's window: the design
    # against its bound, then its grip and (with the robustness figures) its cases
    head = [
        "speed [m/s]",
        "Kp [rad/rad]",
        "Kr [s]",
        "settling [s]",
        "overshoot [%]",
        "peak steering [deg]",
        "peak rate [deg/s]",
        "time-optimal bound [s]",
        "ratio",
        "binding limit",
        "meets spec",
    ]
    grip_head = [
        "speed [m/s]",
        "peak |a_y| [g]",
        "peak friction use |F_y|/(μ F_z) front / rear",
        "axle saturated [% of run]",
    ]
    if robust:
        grip_head += ["worst settling [s]", "worst overshoot [%]", "share meeting spec"]
    rows = []
    grip_rows = []
    for d in designs:
        rows.append(
            [
                _n(d.speed, "g"),
                gain(d.kp),
                gain(d.yaw_rate_gain),
                _n(d.settling_time, ".3f"),
                _n(d.overshoot_percent, ".2f"),
                _n(None if d.peak_steering_angle is None else d.peak_steering_angle / DEG, ".2f"),
                _n(None if d.peak_steering_rate is None else d.peak_steering_rate / DEG, ".2f"),
                _n(d.time_optimal_bound, ".3f"),
                _n(d.bound_ratio, ".3f"),
                d.binding_limit or "—",
                "yes" if d.meets_spec else "no",
            ]
        )
        sat = d.grip_saturated_fraction
        row = [
            _n(d.speed, "g"),
            _n(
                None
                if d.peak_lateral_acceleration is None
                else d.peak_lateral_acceleration / GRAVITY,
                ".3f",
            ),
            "—"
            if d.peak_friction_use_front_axle is None or d.peak_friction_use_rear_axle is None
            else f"{d.peak_friction_use_front_axle:.2f} / {d.peak_friction_use_rear_axle:.2f}"
            + (" (linear estimate)" if d.friction_use_estimated else ""),
            _n(None if sat is None else 100 * sat, ".2f"),  # against the 5 % of the criterion
        ]
        if robust:
            r = d.robust
            row += [
                _n(r.worst_settling_time, ".3f"),
                _n(r.worst_overshoot_percent, ".2f"),
                f"{100 * r.share_meeting_spec:.0f} %",
            ]
        grip_rows.append(row)
    notes = "".join(f'<p class="note">{_e(d.note)}</p>' for d in designs if d.note)
    rnote = combined_robustness_note(designs)
    if rnote:
        notes += f'<p class="note">Note: {_e(rnote)}.</p>'
    for d in designs:
        if d.robust is not None and d.robust.above_critical_speed:
            notes += (
                f'<p class="note">At {d.speed:g} m/s, {d.robust.above_critical_speed} of '
                f"the {d.robust.cases} robustness cases are at or above their own critical "
                "speed (open-loop unstable yaw).</p>"
            )
    ins = _table(["input", "value"], _input_rows(inputs))
    pics = "".join(
        f"<figure><img alt='{_e(cap)}' src='data:image/png;base64,"
        f"{base64.b64encode(png).decode()}'><figcaption>{_e(cap)}</figcaption></figure>"
        for _, cap, png in figs
    )
    inner_rows = [
        ["Ka [V/rad]", f"{inner.inner_gain:.4g}"],
        ["stable range [V/rad]", f"0 – {inner.stable_range[1]:.4g}"],
        ["gain margin [dB]", f"{inner.gain_margin_db:.2f}"],
        ["phase margin [deg]", f"{inner.phase_margin:.2f}"],
        ["bandwidth [rad/s]", f"{inner.bandwidth:.1f}"],
        ["dominant damping", f"{inner.damping:.3f}"],
    ]
    table = (
        f"<div class='wide'>{_table(head, rows)}</div>"
        f"<h3>{'Grip and robustness cases' if robust else 'Grip'}</h3>"
        f"<div class='wide'>{_table(grip_head, grip_rows)}</div>"
    )
    legend = (
        "<p>Settling: 2 % band around the target, on the nominal vehicle; “—”: not "
        "settled (or, in the worst-case columns, some case unstable or unsettled; in the "
        "saturated column, a plant whose tires have no limit)."
    )
    mu = designs[0].friction
    if mu is None:
        legend += (
            " Grip: not verified (<code>--friction none</code>): the designs run on the "
            "linear plant, whose tires have no limit; peak |a_y| and the friction use are "
            "that plant's, the friction use the linear model's estimate at the vehicle's μ "
            "(above 1: more grip than the road gives)."
        )
    else:
        legend += (
            f" Grip: μ {mu:g}. Each design is verified on the nonlinear single-track plant "
            f"(saturating tires): it meets the spec only if its peak lateral acceleration "
            f"stays within μ g and no axle is at {SATURATED_AT:g} μ F_z or above for more "
            f"than {100 * GRIP_SATURATED_SHARE:g} % of the run; the bound is the grip-aware "
            "time-optimal bound, and the binding limit the one whose relaxation would "
            "shorten it most."
        )
    if robust:
        u = inputs.get("uncertainty", {})
        legend += (
            f" Robustness cases: the nominal vehicle, the 16 corners of ±"
            f"{100 * u.get('front_stiffness', 0):g} % front and ±"
            f"{100 * u.get('rear_stiffness', 0):g} % rear axle cornering stiffness, ±"
            f"{100 * u.get('mass', 0):g} % mass and ±{100 * u.get('yaw_inertia', 0):g} % "
            f"yaw inertia, and {u.get('samples', 0)} uniform samples of that box "
            f"(seed {u.get('seed', 0)})."
        )
    legend += (
        "</p><p>The root locus and Bode plots are of the loop linearised about the "
        "unsaturated state; a 20° step drives the motor voltage to its limit for most "
        "of the turn, which the step responses (and the design search) include.</p>"
    )
    return (
        f"<!doctype html><html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>headingctl design</title><style>{_CSS}</style></head><body>"
        "<h1>Heading controller design</h1>"
        f"<p>Each design is the shortest-settling set of gains of its structure whose "
        f"overshoot meets the spec, verified on the saturated loop with the motor. The "
        f"time-optimal bound is the shortest settling time any controller could reach "
        + (
            "with this plant and the actuator's steering-rate and angle limits (exact for "
            "steering rates held over 5 ms samples; a continuous controller could come up "
            "to about 10 ms below it).</p>"
            if designs[0].friction is None
            else "on the nonlinear single-track plant within the road's grip and the "
            "actuator's steering-rate and angle limits (direct collocation; the grip-aware "
            "bound).</p>"
        )
        + f"<h2>Designs</h2>{_Raw(table)}{legend}{notes}"
        f"<h2>Inner loop</h2>{_table(['figure', 'value'], inner_rows)}"
        f"<h2>Inputs</h2><div class='wide'>{ins}</div><h2>Figures</h2>{pics}</body></html>"
    )

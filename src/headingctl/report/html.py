"""Write a :class:`~headingctl.report.reproduce.Reproduction` to a folder.

Files: ``report.html`` (self-contained: figures embedded as data URIs, no
scripts, no network), ``fig6.png`` … ``fig11.png``, ``results.json`` and
``traces/*.csv``. A manifest (``.headingctl-reproduction``) lists what was
written, so a later run replaces its own files and nothing else.
"""

from __future__ import annotations

import base64
import html
import json
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import HeadingctlError
from ..jsonio import jsonable
from ..models.actuators import run_label
from ..models.lti import TransferFunction
from ..numfmt import gain, number
from ..paper import PAPER_RUNS, PAPER_SPEEDS
from ..units import DEG, G_CM2, GRAVITY, MH, MNM, RPM
from .claims import PARTS
from .reproduce import PAPER, PaperRun, Reproduction, summary

__all__ = ["MANIFEST", "check_reproduction_out", "results_document", "write_reproduction"]

MANIFEST = ".headingctl-reproduction"

#: The paper's figure numbers: (heading figure, steering figure) per speed.
FIGURES = {4.0: (6, 7), 10.0: (8, 9), 20.0: (10, 11)}


def _tf(tf: TransferFunction) -> dict[str, Any]:
    return {"num": tf.num, "den": tf.den, "poles": tf.poles, "zeros": tf.zeros}


def _trace_name(r: PaperRun) -> str:
    return _trace_file(r.speed, r.plant, r.actuator)


def _trace_file(speed: float, plant: str, actuator: str) -> str:
    return f"traces/{speed:g}mps-{plant}-{actuator}.csv"


def results_document(rep: Reproduction) -> dict[str, Any]:
    """Every number of the report under stable keys (SI units)."""
    return jsonable(
        {
            "generator": "headingctl reproduce",
            "versions": rep.versions,
            "vehicle": vehicle_document(rep),
            "inputs": {
                "source": rep.setup.source,
                "setup": rep.setup,
                "paper_speeds_and_gains": [{"speed": v, "kp": k} for v, k in PAPER_SPEEDS],
                "inner_gain": rep.inner_gain,
                "inner_gain_rule": "critical damping of the inner loop, full motor model",
            },
            "identification": rep.identification.as_dict(),
            "corner_identification": None
            if rep.corner_identification is None
            else rep.corner_identification.as_dict(),
            "models": [
                {
                    "speed": m.speed,
                    "A": m.A,
                    "B": m.B,
                    "yaw_rate_tf": _tf(m.yaw_rate_tf),
                    "heading_tf": _tf(m.heading_tf),
                    "kinematic_heading_tf": _tf(m.kinematic_tf),
                    "poles": m.poles,
                    "zeros": m.zeros,
                }
                for m in rep.models
            ],
            "eq25_with_paper_stiffness_at_4mps": _tf(rep.eq25_reference.heading_tf),
            "actuator": {
                "full_tf": _tf(rep.actuator_full),
                "reduced_tf": _tf(rep.actuator_reduced),
                "inner_gain": rep.inner_gain,
                "inner_gain_stability_limit": rep.inner_gain_limit,
            },
            "closed_loop_poles_4mps_kp08_without_actuator": rep.closed_loop_poles_4,
            "simulations": [
                {
                    "speed": r.speed,
                    "kp": r.kp,
                    "plant": r.plant,
                    "actuator": r.actuator,
                    "metrics": r.metrics.as_dict(),
                    "settling_time_5pct": r.metrics_5pct.settling_time,
                    "trace": _trace_name(r),
                }
                for r in rep.runs
            ],
            "gain_scan": list(rep.gain_scan),
            "grip": list(rep.grip),
            "claims": [
                {
                    "id": c.id,
                    "section": c.section,
                    "claim": c.claim,
                    "paper_value": c.paper_value,
                    "computed_value": c.computed_value,
                    "verdict": c.verdict,
                    "note": c.note,
                    "unit": c.unit,
                    "location": c.location,
                    "tolerance": c.tolerance,
                    "depends_on": list(c.depends_on),
                }
                for c in rep.claims
            ],
            "claims_summary": summary(rep),
            "deployment": list(rep.deployment),
        }
    )


def vehicle_document(rep: Reproduction) -> dict[str, Any]:
    """Which vehicle the report is about: ``results.json``'s ``vehicle`` entry.

    ``paper_vehicle`` is true when no part of the input differs from the paper's
    (:func:`~headingctl.report.reproduce.differs_from_paper`); ``differs_from_paper``
    lists the parts that do, and ``not_applicable`` counts the claims that depend on them.
    """
    return {
        "source": rep.setup.source,
        "paper_vehicle": not rep.differs_from_paper,
        "differs_from_paper": list(rep.differs_from_paper),
        "not_applicable": sum(c.verdict == "not applicable" for c in rep.claims),
    }


def _about(rep: Reproduction) -> str:
    """One paragraph: which vehicle the report is about, and what that means for the claims."""
    src = f"<b>{_e(rep.setup.source)}</b>"
    if not rep.differs_from_paper:
        return (
            f"<p class='about'>This report is about {src}: the paper's vehicle (Tables "
            "1–3), so every claim is checked against the paper's printed value.</p>"
        )
    parts = " and ".join(PARTS[p] for p in rep.differs_from_paper)
    n = sum(c.verdict == "not applicable" for c in rep.claims)
    return (
        f"<p class='about other'>This report is about {src}, <b>not the paper's vehicle</b>: "
        f"{_e(parts)} {'differs' if len(rep.differs_from_paper) == 1 else 'differ'} from "
        f"the paper's. The {n} claims that depend on "
        f"{'it' if len(rep.differs_from_paper) == 1 else 'them'} are marked "
        "<i>not applicable</i> — their computed values are this vehicle's, and the "
        "paper's printed values do not describe it; the others are checked as for the "
        "paper's vehicle.</p>"
    )


# ------------------------------------------------------------------ HTML pieces


def _e(x: object) -> str:
    return html.escape(str(x))


def _fmt(x: Any, digits: int = 4) -> str:
    if x is None:
        return "—"
    if isinstance(x, str):
        return _e(x)
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float | int | np.floating):
        if not math.isfinite(x):
            return "—"
        return f"{x:.{digits}g}"
    return _e(x)


def _table(head: Sequence[str], rows: Sequence[Sequence[Any]], cls: str = "") -> str:
    h = "".join(f"<th>{_e(c)}</th>" for c in head)
    body = "".join(
        "<tr>" + "".join(f"<td>{c if isinstance(c, _Raw) else _fmt(c)}</td>" for c in row) + "</tr>"
        for row in rows
    )
    return f'<table class="{cls}"><thead><tr>{h}</tr></thead><tbody>{body}</tbody></table>'


class _Raw(str):
    """Already-escaped HTML."""


def _poly(p: np.ndarray) -> str:
    n = len(p) - 1
    terms = []
    for k, c in enumerate(p):
        power = n - k
        if c == 0:
            continue
        s = "" if power == 0 else ("s" if power == 1 else f"s<sup>{power}</sup>")
        coef = f"{c:.6g}"
        terms.append(coef if not s else (s if coef == "1" else f"{coef}&nbsp;{s}"))
    return " + ".join(terms).replace("+ -", "− ") or "0"


def _tf_html(tf: TransferFunction) -> _Raw:
    return _Raw(
        f'<span class="tf"><span class="num">{_poly(tf.num)}</span>'
        f'<span class="den">{_poly(tf.den)}</span></span>'
    )


def _roots(r: np.ndarray) -> str:
    return (
        ", ".join(
            f"{z.real:.5g}" if abs(z.imag) < 1e-9 else f"{z.real:.5g} ± {abs(z.imag):.5g}j"
            for z in r
            if z.imag >= -1e-9
        )
        or "none"
    )


CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;max-width:1100px;
margin:2em auto;padding:0 1em;color:#1b1b1b;line-height:1.45}
h1{font-size:1.6em;margin-bottom:.2em}h2{border-bottom:2px solid #ddd;padding-bottom:.2em;
margin-top:2em}h3{margin-top:1.4em}
table{border-collapse:collapse;margin:.6em 0 1.2em;font-size:.9em}
th,td{border:1px solid #ccc;padding:.25em .55em;text-align:left;vertical-align:top}
th{background:#f2f2f2}td{font-variant-numeric:tabular-nums}
.agrees{background:#e6f4e6}.differs{background:#fde8e6}.cannot{background:#f2f2f2}
.na{background:#f2f2f2;color:#555}.about{padding:.5em .8em;border-left:4px solid #6a6}
.about.other{border-left-color:#c60;background:#fff6e8}
.tf{display:inline-flex;flex-direction:column;text-align:center;vertical-align:middle}
.tf .num{border-bottom:1px solid #333;padding:0 .3em}.tf .den{padding:0 .3em}
.summary span{display:inline-block;padding:.2em .7em;margin-right:.5em;border-radius:3px}
figure{margin:1em 0}figure img{max-width:100%;border:1px solid #ddd}
figcaption{font-size:.9em;color:#444}.small{font-size:.85em;color:#555}
code{background:#f5f5f5;padding:0 .2em}
"""


def _params_section(rep: Reproduction) -> str:
    s, a, t = rep.setup, rep.setup.actuator, rep.setup.tires
    v = s.vehicle
    t1 = [
        ("Terminal resistance R", f"{a.resistance:g} Ω", f"{a.resistance:g} Ω"),
        ("Terminal inductance L", f"{a.inductance / MH:g} mH", f"{a.inductance:g} H"),
        (
            "Torque constant K_t",
            f"{a.torque_constant / MNM:g} mN m/A",
            f"{a.torque_constant:g} N m/A",
        ),
        (
            "Back-emf constant K_b",
            f"{a.back_emf_constant:g} V/rad/s",
            f"{a.back_emf_constant:g} V s/rad",
        ),
        (
            "Speed constant 1/K_b",
            f"{1 / a.back_emf_constant / RPM:.1f} rpm/V",
            f"{1 / a.back_emf_constant:.4g} rad/s/V",
        ),
        ("Rotor inertia J", f"{a.rotor_inertia / G_CM2:g} g cm²", f"{a.rotor_inertia:g} kg m²"),
        ("Viscous friction b (inferred from eq. 20)", "—", f"{a.viscous_friction:g} N m s/rad"),
        ("Gear train", " × ".join(f"{g:g}" for g in a.gear_ratios), f"{a.gear_ratio:.2f}"),
        ("Voltage limit", f"±{a.voltage_limit:g} V", f"±{a.voltage_limit:g} V"),
        ("Steering limit", f"±{a.steering_limit / DEG:g}°", f"±{a.steering_limit:.4f} rad"),
    ]
    t2 = [
        ("Mass m", f"{v.mass:g} kg"),
        ("lf", f"{v.lf:g} m"),
        ("lr", f"{v.lr:g} m"),
        ("Wheelbase l", f"{v.wheelbase:g} m"),
        ("Yaw inertia I_z", f"{v.yaw_inertia:g} kg m²"),
    ]
    cm = rep.setup.corner_masses
    out = [
        f"<h2>1. Parameters as used</h2><p>Source: <b>{_e(s.source)}</b>. SI units inside the "
        "program; the paper's units where it prints them.</p>",
        "<h3>Table 1 — steering actuator</h3>",
        _table(["parameter", "paper's units", "SI"], t1),
        "<h3>Table 2 — vehicle</h3>",
        _table(["parameter", "value"], t2),
    ]
    if cm is not None:
        out.append(
            _table(
                ["corner", "mass [kg]"],
                [
                    (k.replace("_", " "), getattr(cm, k))
                    for k in ("front_left", "front_right", "rear_left", "rear_right")
                ],
            )
        )
    if t.hewson is not None:
        h = t.hewson
        out += [
            "<h3>Table 3 — tire (Hewson)</h3>",
            _table(
                ["parameter", "value"],
                [
                    ("aspect ratio a", h.aspect_ratio),
                    ("belt thickness b", f"{h.belt_thickness:g} m"),
                    ("belt compression modulus E", f"{h.belt_compression_modulus:g} N/m²"),
                    ("wheel radius r_w", f"{h.wheel_radius:g} m"),
                    ("belt width w", f"{h.belt_width:g} m"),
                    ("sidewall deflection s", h.sidewall_deflection),
                    ("tires per axle", t.tires_per_axle),
                ],
            ),
        ]
    return "".join(out)


def _ident_section(rep: Reproduction) -> str:
    ci = rep.corner_identification
    if ci is None:
        return (
            "<h2>2. Identification</h2><p>The input gives lf, lr, mass and yaw inertia "
            "directly; there are no corner masses to identify from.</p>"
        )
    rows = [
        ("m = Σ corners (21)", ci.mass, PAPER["mass"][0], "kg"),
        ("m_f, m_r (22)", f"{ci.front_axle_mass:g}, {ci.rear_axle_mass:g}", "—", "kg"),
        ("lf = l (1 − m_f/m) (23)", ci.lf, PAPER["lf"][0], "m"),
        ("lr = l (1 − m_r/m) (23)", ci.lr, PAPER["lr"][0], "m"),
        ("I_z = m_f lf² + m_r lr² (24)", ci.yaw_inertia, PAPER["yaw_inertia"][0], "kg m²"),
    ]
    return (
        f"<h2>2. Identification from corner masses (section III.B)</h2><p>Corner masses of "
        f"{_e(rep.corner_source)}.</p>"
        + _table(["quantity (eq.)", "computed", "paper (Table 2)", "unit"], rows)
    )


def _tire_section(rep: Reproduction) -> str:
    i = rep.identification

    def kus(k: float | None) -> str:
        return "—" if k is None else f"{k:.4g} rad/(m/s²) = {k * GRAVITY / DEG:.3f}°/g"

    rows = [
        ("Hewson, per tire (28)-(29)", i.hewson_stiffness_per_tire, "—"),
        (
            f"Hewson, per axle ({i.tires_per_axle} tires)",
            i.hewson_stiffness_per_axle,
            PAPER["hewson"][0],
        ),
        ("vertical load, front axle", i.vertical_load_stiffness_front_axle, PAPER["vl_front"][0]),
        ("vertical load, rear axle", i.vertical_load_stiffness_rear_axle, PAPER["vl_rear"][0]),
    ]
    return (
        "<h2>3. Tire cornering stiffness (section VI, Table 4)</h2>"
        + _table(["estimate", "computed [N/rad]", "paper [N/rad]"], rows)
        + _table(
            ["method", "understeer gradient", "paper"],
            [
                ("vertical load", kus(i.understeer_gradient_vertical_load), "K_us = 0 (NS)"),
                ("Hewson", kus(i.understeer_gradient_hewson), "K_us < 0 (OS)"),
            ],
        )
        + f"<p>Models use <b>{_e(i.stiffness_method)}</b>: C_f = "
        f"{i.cornering_stiffness_front_axle:.0f}, C_r = {i.cornering_stiffness_rear_axle:.0f}"
        f" N/rad per axle; {_e(i.steer_character)}"
        + (f", critical speed {i.critical_speed:.2f} m/s" if i.critical_speed else "")
        + ".</p>"
    )


def _model_section(rep: Reproduction) -> str:
    rows = []
    for m in rep.models:
        A = m.A
        rows.append(
            (
                f"{m.speed:g}",
                _Raw(
                    f"[[{A[0, 0]:.5g}, {A[0, 1]:.5g}], [{A[1, 0]:.5g}, {A[1, 1]:.5g}]]; "
                    f"B = [{m.B[0, 0]:.5g}, {m.B[1, 0]:.5g}]"
                ),
                _tf_html(m.yaw_rate_tf),
                _tf_html(m.heading_tf),
                _roots(m.poles),
                _roots(m.zeros),
            )
        )
    e = rep.eq25_reference.heading_tf
    return (
        "<h2>4. Models and transfer functions (eqs. 14–20, 25)</h2>"
        "<p>Dynamic bicycle model, states (v_y, r), input δ. Eq. (14) is misprinted in the "
        "paper (no time derivative on the left; the second row's denominators and A[1,1]); "
        "the matrices below follow eqs. (12)–(13): A[1,1] = −(C_f lf² + C_r lr²)/(I_z v_x)."
        "</p>"
        + _table(["V [m/s]", "A, B (14)", "G_δ^r (15)", "G_δ^θ (16)", "poles", "zero"], rows)
        + "<p>Eq. (25) rebuilt from Table 2 with the printed C = 132600 N/rad at 4 m/s: "
        + _tf_html(e)
        + "; the printed coefficients (232.227 s + 9819.75) / "
        "(s (s² + 131.87 s + 3667.68)) are those at 5 m/s (see the claims).</p>"
        + "<h3>Steering actuator (eqs. 17–20)</h3>"
        + _table(
            ["model", "θ_m / V [rad/V]", "poles"],
            [
                (
                    "full, with L (19, corrected)",
                    _tf_html(rep.actuator_full),
                    _roots(rep.actuator_full.poles),
                ),
                (
                    "reduced, L → 0 (20)",
                    _tf_html(rep.actuator_reduced),
                    _roots(rep.actuator_reduced.poles),
                ),
            ],
        )
        + "<p>Eq. (19)'s denominator is printed (Ls+R)(Js+b)K_t + K_b; eq. (20) follows "
        "from (Ls+R)(Js+b) + K_t K_b, which is used here. Electrical time constant "
        f"{rep.setup.actuator.electrical_time_constant * 1e3:.4f} ms, mechanical "
        f"{rep.setup.actuator.mechanical_time_constant * 1e3:.4f} ms; largest steering rate "
        f"{rep.setup.actuator.max_steering_rate / DEG:.3f}°/s at "
        f"{rep.setup.actuator.voltage_limit:g} V.</p>"
    )


def _design_section(rep: Reproduction) -> str:
    g = next(m for m in rep.models if m.speed == 4.0).heading_tf

    def fixed(x: float | None, fmt: str) -> str | None:
        return None if x is None else format(x, fmt)

    # the same figures, to the same digits, as headingctl design prints
    scan = [
        (
            f"{r.speed:g}",
            gain(r.paper_kp),
            "none" if r.best_kp is None else gain(r.best_kp),
            fixed(r.settling_time, ".3f"),
            None
            if r.overshoot_percent is None
            else number(r.overshoot_percent, scale=100.0)
            if abs(r.overshoot_percent) < 0.005
            else f"{r.overshoot_percent:.2f}",
            fixed(r.time_optimal_bound, ".3f"),
        )
        for r in rep.gain_scan
    ]
    return (
        "<h2>5. Characteristic equation and gain design (section IV)</h2>"
        f"<p>At 4 m/s, 1 + K_p G_δ^θ(s) = 0 gives s³ + {g.den[1]:.5g} s² + "
        f"({g.den[2]:.6g} + {g.num[0]:.6g} K_p) s + {g.num[1]:.6g} K_p = 0. At the paper's "
        f"K_p = 0.8 its roots are {_roots(rep.closed_loop_poles_4)}: all real, so the loop "
        "without actuator is overdamped. The inner loop uses K_a = "
        f"{rep.inner_gain:.4g} V/rad (critical damping on the full motor model; unstable "
        f"above {rep.inner_gain_limit:.4g} V/rad).</p>"
        "<p>Gain design (dynamic model with the actuator): the shortest-settling K_p "
        "whose overshoot is at most 2 %, found by the design search — the gains "
        "<code>headingctl design --structure p</code> prints (20° step, 5 s at 1 ms, 2 % "
        "band) — beside the time-optimal bound of any controller with this actuator.</p>"
        + _table(
            [
                "V [m/s]",
                "paper's K_p",
                "designed K_p",
                "settling [s]",
                "overshoot [%]",
                "time-optimal bound [s]",
            ],
            scan,
        )
    )


def _kinematic_section(rep: Reproduction) -> str:
    l = rep.setup.vehicle.wheelbase
    rows = [
        (f"{m.speed:g}", _tf_html(m.kinematic_tf), f"{m.speed / l:.4g}")
        for m in rep.models
        if m.speed in FIGURES
    ]
    return (
        "<h2>6. Kinematic model (section V, eq. 26)</h2><p>r = (V/l) δ, so θ/δ = V/(l s).</p>"
        + _table(["V [m/s]", "θ/δ", "V/l [1/s]"], rows)
    )


def _label(r: PaperRun) -> str:
    return run_label(r.plant, r.actuator)


def _heading_rows(runs: Sequence[PaperRun]) -> list[tuple[Any, ...]]:
    # overshoot and steady-state error are read against the step: what is below
    # numfmt.ZERO_RTOL of it is the engine's rounding (1e-8 rad), printed as 0
    def vs_step(x: float | None, r: PaperRun, unit: float) -> str | None:
        return (
            None
            if x is None
            else number(x / unit, scale=r.result.scenario.reference.final_value / unit)
        )

    return [
        (
            _label(r),
            r.metrics.rise_time,
            r.metrics.settling_time,
            r.metrics_5pct.settling_time,
            None
            if r.metrics.overshoot_percent is None
            else number(r.metrics.overshoot_percent, scale=100.0),
            vs_step(r.metrics.steady_state_error, r, DEG),
            None if r.metrics.iae is None else r.metrics.iae / DEG,
            "yes" if r.metrics.settled else f"no: {r.metrics.reason}",
        )
        for r in runs
    ]


def _steering_rows(runs: Sequence[PaperRun]) -> list[tuple[Any, ...]]:
    rows = []
    for r in runs:
        m = r.metrics
        rows.append(
            (
                _label(r),
                None if m.peak_steering_angle is None else m.peak_steering_angle / DEG,
                "jump" if m.peak_steering_rate is None else m.peak_steering_rate / DEG,
                m.peak_voltage,
                None
                if m.voltage_saturated_fraction is None
                else 100 * m.voltage_saturated_fraction,
                m.peak_current,
                m.peak_lateral_acceleration,
            )
        )
    return rows


HEADING_HEAD = [
    "run",
    "rise [s]",
    "settling 2 % [s]",
    "settling 5 % [s]",
    "overshoot [%]",
    "steady-state error [°]",
    "IAE [° s]",
    "settled",
]
STEERING_HEAD = [
    "run",
    "peak δ [°]",
    "peak δ̇ [°/s]",
    "peak |V| [V]",
    "V at limit [%]",
    "peak current [A]",
    "peak a_y [m/s²]",
]


def _sim_section(rep: Reproduction, pngs: dict[str, bytes]) -> str:
    out = [
        "<h2>7. Simulations (section VII): 20° heading step</h2>"
        "<p>Continuous controller, as the paper's Simulink model; the motor model includes "
        "the inductance; ±20 V and ±35° limits.</p>"
    ]
    for speed, kp in PAPER_SPEEDS:
        runs = [r for r in rep.runs if r.speed == speed]
        fh, fs = FIGURES[speed]
        for num, what, head, rows in (
            (fh, "heading angle", HEADING_HEAD, _heading_rows(runs)),
            (fs, "steering angle and motor voltage", STEERING_HEAD, _steering_rows(runs)),
        ):
            b64 = base64.b64encode(pngs[f"fig{num}.png"]).decode()
            out.append(
                f'<figure><img alt="Fig. {num}" src="data:image/png;base64,{b64}">'
                f"<figcaption>Fig. {num} equivalent: {what}, {speed:g} m/s, "
                f"K_p = {kp:g}, dynamic vs kinematic, with vs without actuator."
                "</figcaption></figure>"
            )
            out.append(_table(head, rows))
    return "".join(out)


def _grip_section(rep: Reproduction) -> str:
    """The paper's three cases on the nonlinear plant: do they stay within the road's grip?"""
    from ..design.spec import GRIP_SATURATED_SHARE, SATURATED_AT

    if not rep.grip:
        return ""
    g0 = rep.grip[0]

    def use(f: float | None, r: float | None) -> str | None:
        return None if f is None or r is None else f"{f:.2f} / {r:.2f}"

    rows = [
        (
            f"{r.speed:g}",
            f"{r.kp:g}",
            _fmt(r.peak_lateral_acceleration, 3),
            f"{r.grip_limit:.3g}",
            use(r.peak_friction_use_front_axle, r.peak_friction_use_rear_axle),
            None if r.saturated_fraction is None else f"{100 * r.saturated_fraction:.1f}",
            "yes" if r.within_grip else ("no (spins)" if not r.stable else "no"),
            _fmt(r.settling_time, 3),
            f"{r.linear_peak_lateral_acceleration:.3g}",
            use(r.linear_peak_friction_use_front_axle, r.linear_peak_friction_use_rear_axle),
        )
        for r in rep.grip
    ]
    head = (
        "speed [m/s]",
        "K_p",
        "peak |a_y| [m/s²]",
        "μ g [m/s²]",
        "peak |F_y|/(μ F_z) front / rear",
        "axle saturated [% of run]",
        "within grip",
        "settling [s]",
        "linear model: peak |a_y| [m/s²]",
        "linear model: |F_y|/(μ F_z) front / rear",
    )
    return (
        "<h2>7a. The paper's cases on a road with grip (nonlinear plant)</h2>"
        f"<p>The three cases of section VII (the paper's K_p, the motor, a 20° step) on the "
        f"nonlinear single-track plant: full slip kinematics and {_e(g0.tire)} tires "
        f"saturating at μ F_z, μ = {g0.friction:g} (the vehicle's <code>[tires] "
        "friction</code>). A case stays <b>within grip</b> when its peak lateral "
        f"acceleration is at most μ g and no axle is at {SATURATED_AT:g} μ F_z or above "
        f"for more than {100 * GRIP_SATURATED_SHARE:g} % of the run (the criterion "
        "<code>headingctl design --friction</code> holds designs to). The last two "
        "columns are the linear dynamic plant's run of the same case, whose tires have "
        "no limit: above 1 it needs more grip than the road gives.</p>" + _table(head, rows)
    )


def _claims_section(rep: Reproduction) -> str:
    s = summary(rep)
    rows = []
    for c in rep.claims:
        cls = {"cannot check": "cannot", "not applicable": "na"}.get(c.verdict, c.verdict)
        pv = c.paper_value if isinstance(c.paper_value, str) else _fmt(c.paper_value, 6)
        cv = c.computed_value if isinstance(c.computed_value, str) else _fmt(c.computed_value, 6)
        rows.append(
            _Raw(
                f'<tr class="{cls}"><td>{_e(c.id)}</td><td>{_e(c.section)}</td>'
                f"<td>{_e(c.claim)}<br><span class='small'>{_e(c.location)}</span></td>"
                f"<td>{_e(pv)}</td><td>{_e(cv)}</td><td>{_e(c.unit)}</td>"
                f"<td><b>{_e(c.verdict)}</b><br><span class='small'>{_e(c.tolerance)}</span></td>"
                f"<td>{_e(c.note)}</td></tr>"
            )
        )
    head = "".join(
        f"<th>{h}</th>"
        for h in ("id", "section", "claim", "paper", "computed", "unit", "verdict", "note")
    )
    return (
        "<h2 id='claims'>8. Claims</h2><p class='summary'>"
        f"<span class='agrees'>{s['agrees']} agree</span>"
        f"<span class='differs'>{s['differs']} differ</span>"
        f"<span class='cannot'>{s['cannot check']} cannot be checked</span>"
        + (
            f"<span class='na'>{s['not applicable']} not applicable to this vehicle</span>"
            if s["not applicable"]
            else ""
        )
        + "</p>"
        "<p>Each paper value is quoted with its location; each computed value comes from "
        "the program. Figure readings agree within 5 % (or 0.1°).</p>"
        f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"
    )


def _deployment_section(rep: Reproduction) -> str:
    """The paper's cases with the digital controller as deployed (report/deployed.py)."""
    from .deployed import ENCODER_12_BIT, RATE

    TARGET = math.radians(20.0)  # the step the heading differences are read against

    if not rep.deployment:
        return ""
    n = rep.setup.actuator.gear_ratio

    def pp(x: float | None, fmt: str) -> str | None:
        return None if x is None else format(x, fmt)

    def change(x: float | None, scale: float) -> str | None:
        # below 1e-6 of what it is read against, a change prints as 0 (numfmt.number)
        if x is None:
            return None
        text = number(x, 2, scale=scale)
        return text if text == "0" or text.startswith("-") else "+" + text

    rows = [
        (
            f"{e.speed:g}",
            gain(e.kp),
            e.effect,
            pp(e.overshoot_percent, ".3f"),
            "" if e.effect == "ideal digital" else change(e.overshoot_change, 100.0),
            pp(e.settling_time, ".3f") if e.settled else "not settled",
            ""
            if e.effect == "ideal digital" or e.settling_change is None
            else change(e.settling_change * 1e3, (e.settling_time or 0.0) * 1e3),
            ""
            if e.effect == "ideal digital"
            else number(e.max_heading_difference * 1e6, 4, scale=1e6 * TARGET),
            pp(e.voltage_saturated_fraction, ".0%"),
        )
        for e in rep.deployment
    ]
    sizes = []
    for label in dict.fromkeys(e.effect for e in rep.deployment if e.effect != "ideal digital"):
        es = [e for e in rep.deployment if e.effect == label]
        if not all(e.settled for e in es):
            sizes.append(f"<li>{_e(label)}: some case no longer settles</li>")
            continue
        dos = max(abs(e.overshoot_change or 0.0) for e in es)
        dts = max(abs(e.settling_change or 0.0) for e in es)
        dth = max(e.max_heading_difference for e in es)
        if dos == dts == dth == 0.0:
            sizes.append(f"<li>{_e(label)}: no change at all</li>")
            continue
        sizes.append(
            f"<li>{_e(label)}: overshoot changes by at most "
            f"{number(dos, 2, scale=100.0)} points, settling by at most "
            f"{number(dts * 1e3, 2)} ms, the heading by at most "
            f"{number(dth * 1e6, 4)} µrad ({number(math.degrees(dth), 2)}°)</li>"
        )
    return (
        f"<h2 id='deployment'>9. The controller as deployed (beyond the paper)</h2>"
        "<p>The paper's controller is continuous. On a vehicle it runs at a sample rate, "
        "a computation delay, a quantised motor encoder and sensor noise come with it. "
        f"Here the paper's three cases (dynamic plant, motor, 20° step) run with the "
        f"digital controller at {RATE:g} Hz (zero-order hold), ideal and with each effect "
        "alone, as <code>headingctl simulate --sample-rate 100 --delay-samples 1</code> "
        "(<code>--quantize-motor-angle</code>, <code>--noise-yaw-rate</code>, "
        "<code>--noise-heading</code>, <code>--seed 0</code>) runs them; the changes are "
        "against the ideal digital controller. One sample of delay is "
        f"{1e3 / RATE:g} ms; a 12-bit encoder resolves {ENCODER_12_BIT:.3g} rad at the "
        f"motor, {ENCODER_12_BIT / n:.2g} rad at the wheel, which K_a turns into "
        f"{rep.inner_gain * ENCODER_12_BIT / 2 * 1e3:.2g} mV at most; the paper's P reads "
        "no yaw rate, so gyro noise cannot act on it. At 100 Hz the inner loop is "
        "sampled below 20 × its bandwidth (<code>simulate</code> warns), so the ideal "
        "digital controller already differs from the continuous one of section 7.</p>"
        + "<p>Each effect's size over the three cases:</p><ul>"
        + "".join(sizes)
        + "</ul>"
        + _table(
            [
                "V [m/s]",
                "K_p",
                "effect",
                "overshoot [%]",
                "Δ [points]",
                "settling [s]",
                "Δ [ms]",
                "max |Δθ| [µrad]",
                "at ±20 V",
            ],
            rows,
        )
    )


def _findings(rep: Reproduction) -> str:
    """The claims that differ, one line each, at the top of the report."""
    items = []
    for c in rep.claims:
        if c.verdict != "differs":
            continue
        pv = c.paper_value if isinstance(c.paper_value, str) else _fmt(c.paper_value, 6)
        cv = c.computed_value if isinstance(c.computed_value, str) else _fmt(c.computed_value, 5)
        unit = "" if c.unit == "-" else f" {c.unit}"
        items.append(
            f"<li><b>{_e(c.claim)}</b> ({_e(c.location)}): paper {_e(pv)}, computed "
            f"{_e(cv)}{_e(unit)}. {_e(c.note)}</li>"
        )
    if not items:
        return "<h2>Where the paper and the program differ</h2><p>Nowhere.</p>"
    return (
        "<h2>Where the paper and the program differ</h2><ul class='small'>"
        + "".join(items)
        + "</ul>"
    )


def render_html(rep: Reproduction, pngs: dict[str, bytes]) -> str:
    """The whole report as one self-contained HTML page."""
    s = summary(rep)
    versions = ", ".join(f"{k} {v}" for k, v in rep.versions.items())
    body = [
        "<h1>Reproduction: double-loop heading controller (Behera et al., 2019)</h1>",
        f"<p class='small'>headingctl {_e(rep.versions['headingctl'])}; vehicle: "
        f"{_e(rep.setup.source)}. {len(rep.claims)} numeric claims: {s['agrees']} agree, "
        f"{s['differs']} differ, {s['cannot check']} cannot be checked"
        + (f", {s['not applicable']} not applicable to this vehicle" if s["not applicable"] else "")
        + " — "
        "<a href='#claims'>claims table</a>.</p>",
        _about(rep),
        _findings(rep),
        _params_section(rep),
        _ident_section(rep),
        _tire_section(rep),
        _model_section(rep),
        _design_section(rep),
        _kinematic_section(rep),
        _sim_section(rep, pngs),
        _grip_section(rep),
        _claims_section(rep),
        _deployment_section(rep),
        f"<h2>Inputs and versions</h2><p class='small'>{_e(versions)}. All numbers are in "
        "<code>results.json</code>; the simulated signals in <code>traces/</code>.</p>",
    ]
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        "<title>headingctl reproduction</title>"
        f"<style>{CSS}</style></head><body>{''.join(body)}</body></html>"
    )


def render_figures(rep: Reproduction) -> dict[str, bytes]:
    """PNG bytes of the Fig. 6-11 equivalents."""
    from ..plots import figure_png, plot_responses

    order = [
        ("ideal", "dynamic"),
        ("ideal", "kinematic"),
        ("motor", "dynamic"),
        ("motor", "kinematic"),
    ]
    out = {}
    for speed, kp in PAPER_SPEEDS:
        runs = [rep.run(speed, p, a).result for a, p in order]
        fh, fs = FIGURES[speed]
        title = f"20° step, {speed:g} m/s, Kp = {kp:g}"
        out[f"fig{fh}.png"] = figure_png(
            plot_responses(runs, title=f"Fig. {fh}: {title}", panels=("heading",))
        )
        out[f"fig{fs}.png"] = figure_png(
            plot_responses(runs, title=f"Fig. {fs}: {title}", panels=("steering", "voltage"))
        )
    return out


def _output_names(runs: Sequence[tuple[float, str, str]] | None = None) -> list[str]:
    """The files :func:`write_reproduction` writes, relative to its folder.

    ``runs``: (speed, plant, actuator) of the traces; default: the paper's runs at
    :data:`~headingctl.paper.PAPER_SPEEDS`, as :func:`~headingctl.report.reproduce`
    simulates them.
    """
    if runs is None:
        runs = [(v, p, a) for v, _ in PAPER_SPEEDS for p, a in PAPER_RUNS]
    return (
        ["report.html", "results.json"]
        + [f"fig{n}.png" for n in range(6, 12)]
        + [_trace_file(*r) for r in runs]
    )


def check_reproduction_out(
    out: str | Path, *, overwrite: bool = False, names: Sequence[str] | None = None
) -> Path:
    """Refuse, before any work, a folder the report cannot or may not be written to.

    The folder (created if missing; its parent must exist) and its ``traces`` folder
    must be writable and hold no folder or pipe where a file goes; files of the same
    names not written by headingctl (no manifest) are replaced only with ``overwrite``.
    ``names``: the files to be written, relative to ``out`` (default: those of the
    paper's runs).

    Raises
    ------
    HeadingctlError
        A :class:`~headingctl.fileio.FileAccessError` for a location that cannot be
        written.
    """
    from ..fileio import check_output_dir

    out = Path(out)
    names = _output_names() if names is None else list(names)
    check_output_dir(out, option="--out", files=names)
    if overwrite or (out / MANIFEST).exists():
        return out
    clash = [n for n in names if (out / n).exists()]
    if clash:
        raise HeadingctlError(
            f"{out}: already holds {', '.join(clash[:3])}"
            f"{' …' if len(clash) > 3 else ''} not written by headingctl "
            "reproduce; choose another --out or pass --overwrite"
        )
    return out


def write_reproduction(
    rep: Reproduction,
    out: str | Path,
    *,
    overwrite: bool = False,
    progress: Callable[[str], None] | None = None,
) -> list[Path]:
    """Write report.html, figures, results.json and traces into ``out``.

    A folder that already holds files of the same names not written by
    headingctl is left alone unless ``overwrite``. The folder is checked (see
    :func:`check_reproduction_out`) before the figures are drawn, and each file is
    written whole or not at all.
    """
    from ..fileio import make_dir, write_bytes, write_text

    say = progress or (lambda _m: None)
    names = _output_names([(r.speed, r.plant, r.actuator) for r in rep.runs])
    out = check_reproduction_out(out, overwrite=overwrite, names=names)
    say("figures")
    pngs = render_figures(rep)
    say("report")
    page = render_html(rep, pngs)
    doc = results_document(rep)
    make_dir(out / "traces")
    written = [write_bytes(out / name, data) for name, data in pngs.items()]
    for r in rep.runs:
        written.append(r.result.to_csv(out / _trace_name(r), overwrite=True))
    written.append(
        write_text(out / "results.json", json.dumps(doc, indent=1, allow_nan=False) + "\n")
    )
    written.append(write_text(out / "report.html", page))
    write_text(out / MANIFEST, "\n".join(str(p.relative_to(out)) for p in written) + "\n")
    return written

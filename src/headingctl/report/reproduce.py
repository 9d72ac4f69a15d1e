"""Re-derive every number and experiment of the paper from a set-up.

:func:`reproduce` computes; :mod:`headingctl.report.html` writes. The paper's
own values appear only in :data:`PAPER`, each with its location in the paper.
"""

from __future__ import annotations

import functools
import itertools
import math
import platform
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from .. import __version__
from ..analysis.metrics import StepMetrics, step_metrics
from ..control import CascadedP, inner_gain_critical, inner_gain_stability_limit
from ..design import DesignSpec, design_at
from ..identify import Identification, identify
from ..models import (
    dynamic_state_space,
    heading_tf,
    kinematic_heading_tf,
    motor_tf_full,
    motor_tf_reduced,
    yaw_rate_tf,
)
from ..models.lti import TransferFunction
from ..numfmt import gain
from ..paper import CORNER_MASSES, PAPER_RUNS, PAPER_SPEEDS, WHEELBASE, paper_setup
from ..params import Setup, Tires, Vehicle
from ..sim import Scenario, SimulationResult, simulate
from ..units import DEG, GRAVITY, MNM, RPM
from .claims import PARTS, VERDICTS, Claim, judge, tolerance_text

__all__ = ["DEPENDS", "PAPER", "PaperRun", "Reproduction", "differs_from_paper", "reproduce"]

#: Values printed in the paper, with where they are printed. Nothing else in the
#: report is typed in by hand.
PAPER: dict[str, tuple[float, str]] = {
    "gear_ratio": (3554.46, "section III.A, text"),
    "eq20_num": (302.0, "eq. (20)"),
    "eq20_s": (0.044, "eq. (20)"),
    "eq20_const": (9.164, "eq. (20)"),
    "speed_constant_rpm_per_v": (317.0, "Table 1"),
    "speed_torque_gradient_rpm_per_mnm": (3.33, "Table 1"),
    "torque_constant_mnm_per_a": (30.2, "Table 1"),
    "back_emf_constant": (0.0301, "Table 1"),
    "nominal_speed_rpm": (6930.0, "Table 1"),
    "nominal_torque_mnm": (170.0, 'Table 1 (printed "170 MNm")'),
    "nominal_voltage": (24.0, "Table 1"),
    "mass": (924.0, "Table 2"),
    "lf": (1.31, "Table 2"),
    "lr": (0.62, "Table 2"),
    "wheelbase": (1.93, "Table 2"),
    "yaw_inertia": (748.0, "Table 2"),
    "hewson": (132600.0, "section VI text and Table 4"),
    "vl_front": (50000.0, "Table 4"),
    "vl_rear": (106100.0, "Table 4"),
    "eq25_ar1": (232.227, "eq. (25)"),
    "eq25_ar2": (9819.75, "eq. (25)"),
    "eq25_2zw": (131.87, "eq. (25)"),
    "eq25_wn2": (3667.68, "eq. (25)"),
    "char_s": (3899.907, "section IV.A, characteristic equation"),
    "zeta_for_2pct": (0.6, "section IV.A"),
    "overshoot_req": (2.0, "section IV.A and section I"),
    "settling_req": (2.0, "section IV.A, abstract, section VIII"),
    "ss_band_conclusion": (5.0, 'section VIII ("steady state error ... less than 5%")'),
    "os_kp008": (2.0, 'section I ("Kp 0.08 with 2% of overshoot")'),
    "peak_steer_25": (25.0, 'section VII ("highest input steering angle ... 25 degree")'),
    "fig7_dyn_ideal": (15.9, "section VII, Fig. 7"),
    "fig7_kin_ideal": (16.0, "section VII, Fig. 7"),
    "fig7_dyn_motor": (8.5, "section VII, Fig. 7"),
    "fig7_kin_motor": (9.0, "section VII, Fig. 7"),
    "fig9_dyn": (1.8, "section VII, Fig. 9 (dynamic, with and without actuator)"),
    "fig9_kin_motor": (1.98, "section VII, Fig. 9"),
    "fig9_kin_ideal": (2.0, "section VII, Fig. 9"),
    "fig11_dyn": (0.5, "section VII, Fig. 11"),
    "fig11_kin": (2.0, "section VII, Fig. 11"),
    "steer_20deg_time": (3.0, 'section IV ("takes time around 3 second") and section VIII'),
    "steering_limit_deg": (35.0, "section VII"),
    "steering_limit_conclusion_deg": (30.0, 'section VIII ("steering limit of 30 degree")'),
    "target_deg": (20.0, "section VII"),
    "voltage_limit": (20.0, 'section VII ("-20 to +20")'),
}

#: How far a value read off one of the paper's figures may be from ours and still agree:
#: the figures are small line plots, readable to about 5 % of full scale.
FIGURE_RTOL = 0.05

#: Simulated horizon per paper speed, s: long enough for the slowest (kinematic) run to settle.
HORIZON = {4.0: 6.0, 10.0: 12.0, 20.0: 8.0}


@dataclass(frozen=True, slots=True, kw_only=True)
class PaperRun:
    """One of the paper's section VII simulations (speed, gain, plant, actuator)."""

    speed: float
    kp: float
    plant: str
    actuator: str
    result: SimulationResult
    metrics: StepMetrics
    metrics_5pct: StepMetrics


@dataclass(frozen=True, slots=True, kw_only=True)
class ModelAt:
    """The plant models at one speed."""

    speed: float
    A: np.ndarray
    B: np.ndarray
    yaw_rate_tf: TransferFunction
    heading_tf: TransferFunction
    kinematic_tf: TransferFunction
    poles: np.ndarray
    zeros: np.ndarray


#: The last printed digit of each Table 2 figure: an input vehicle is the paper's when each
#: of its figures rounds to the printed one (within half of that digit), as the figures
#: identified from the paper's own corner masses do (lr = 0.6162 m prints as 0.62).
TABLE2_DIGIT = {"mass": 1.0, "lf": 0.01, "lr": 0.01, "yaw_inertia": 1.0}


def differs_from_paper(setup: Setup) -> tuple[str, ...]:
    """The parts of ``setup`` (keys of :data:`~headingctl.report.claims.PARTS`) that are
    not the paper's.

    The vehicle body is the paper's when mass, lf, lr and yaw inertia each round to the
    printed Table 2 figure (:data:`TABLE2_DIGIT`); the tires and the actuator when every
    field equals the paper's (Tables 1 and 3 and section III.A, as
    :func:`~headingctl.paper.paper_setup` holds them). The tires' friction and force model
    do not count: the paper gives neither, and its linear models read neither.
    """
    ref = paper_setup()
    out = []
    v = setup.vehicle
    if any(abs(getattr(v, k) - PAPER[k][0]) > d / 2 for k, d in TABLE2_DIGIT.items()):
        out.append("vehicle")
    # the stiffness inputs only (the paper's models are linear: no μ, no tire curve)
    if replace(setup.tires, model=ref.tires.model, friction=ref.tires.friction) != ref.tires:
        out.append("tires")
    if setup.actuator != ref.actuator:
        out.append("actuator")
    return tuple(out)


@dataclass(frozen=True, slots=True, kw_only=True)
class GainScanRow:
    """The paper's structure (P) designed at one speed, as ``headingctl design --structure p``.

    The shortest-settling K_p whose overshoot meets 2 % on the saturated loop with the
    motor (:func:`~headingctl.design.design_at`, default :class:`DesignSpec`: 20° step,
    5 s at 1 ms, 2 % band, dynamic plant).
    """

    speed: float
    best_kp: float | None
    settling_time: float | None
    overshoot_percent: float | None
    paper_kp: float
    time_optimal_bound: float | None = None
    meets_spec: bool = False
    method: str = "design search (headingctl design --structure p)"


@dataclass(frozen=True, slots=True, kw_only=True)
class GripRow:
    """One of the paper's cases (its speed and K_p, the motor) on the nonlinear plant at the
    set-up's μ and tire model, against the linear model's estimate of the same case.

    Attributes
    ----------
    speed : float [m/s]
    kp : float
    friction : float [-]
        μ of the set-up.
    tire : str
        The tire model's name.
    grip_limit : float [m/s^2]
        μ g.
    peak_lateral_acceleration : float or None [m/s^2]
        Of the nonlinear run (``None`` if it diverged).
    peak_friction_use_front_axle, peak_friction_use_rear_axle : float or None [-]
        Largest |F_y| / (μ F_z) of each axle in the nonlinear run.
    saturated_fraction : float or None [-]
        Share of the run with an axle at :data:`~headingctl.design.spec.SATURATED_AT` of
        its grip or above.
    stable : bool
    within_grip : bool
        Stable, peak |a_y| ≤ μ g and no axle saturated for more than
        :data:`~headingctl.design.spec.GRIP_SATURATED_SHARE` of the run: the criterion a
        design with a friction coefficient must meet.
    settling_time : float or None [s]
        Of the nonlinear run.
    linear_peak_lateral_acceleration : float [m/s^2]
        The linear dynamic plant's run (with the motor) of the same case.
    linear_peak_friction_use_front_axle, linear_peak_friction_use_rear_axle : float [-]
        The linear model's estimate of the friction use of that run.
    """

    speed: float
    kp: float
    friction: float
    tire: str
    grip_limit: float
    peak_lateral_acceleration: float | None
    peak_friction_use_front_axle: float | None
    peak_friction_use_rear_axle: float | None
    saturated_fraction: float | None
    stable: bool
    within_grip: bool
    settling_time: float | None
    linear_peak_lateral_acceleration: float
    linear_peak_friction_use_front_axle: float
    linear_peak_friction_use_rear_axle: float


def grip_rows(setup: Setup, runs: Sequence[PaperRun], ka: float) -> tuple[GripRow, ...]:
    """The paper's three cases on the nonlinear plant (three single runs; see :class:`GripRow`)."""
    from ..analysis.grip import grip_use
    from ..design.spec import within_grip

    mu = float(setup.tires.friction)
    out = []
    for speed, kp in PAPER_SPEEDS:
        res = simulate(
            Scenario(
                setup=setup,
                speed=speed,
                plant="nonlinear",
                controller=CascadedP(kp=kp, inner_gain=ka),
                duration=HORIZON[speed],
            )
        )
        m = step_metrics(res)
        g = grip_use(res)
        lin = grip_use(
            next(
                r for r in runs if (r.speed, r.plant, r.actuator) == (speed, "dynamic", "motor")
            ).result
        )
        sat = m.grip_saturated_fraction if m.stable else None

        def fin(x: float, stable: bool = bool(m.stable)) -> float | None:
            return float(x) if stable and np.isfinite(x) else None

        ay = fin(g.peak_lateral_acceleration)
        within = bool(m.stable and within_grip(ay, sat, mu))
        out.append(
            GripRow(
                speed=speed,
                kp=kp,
                friction=mu,
                tire=setup.tires.model.name,
                grip_limit=mu * GRAVITY,
                peak_lateral_acceleration=ay,
                peak_friction_use_front_axle=fin(g.peak_friction_use_front_axle),
                peak_friction_use_rear_axle=fin(g.peak_friction_use_rear_axle),
                saturated_fraction=sat,
                stable=bool(m.stable),
                within_grip=within,
                settling_time=m.settling_time if m.settled else None,
                linear_peak_lateral_acceleration=lin.peak_lateral_acceleration,
                linear_peak_friction_use_front_axle=lin.peak_friction_use_front_axle,
                linear_peak_friction_use_rear_axle=lin.peak_friction_use_rear_axle,
            )
        )
    return tuple(out)


@dataclass(frozen=True, slots=True, kw_only=True)
class Reproduction:
    """Everything the report shows, computed from one set-up."""

    setup: Setup
    identification: Identification
    corner_identification: Identification | None
    corner_source: str
    models: tuple[ModelAt, ...]
    eq25_reference: ModelAt
    actuator_full: TransferFunction
    actuator_reduced: TransferFunction
    inner_gain: float
    inner_gain_limit: float
    runs: tuple[PaperRun, ...]
    gain_scan: tuple[GainScanRow, ...]
    closed_loop_poles_4: np.ndarray
    claims: tuple[Claim, ...]
    versions: dict[str, str]
    differs_from_paper: tuple[str, ...] = ()
    grip: tuple[GripRow, ...] = ()
    #: The paper's cases with the digital controller as deployed (report/deployed.py).
    deployment: tuple[Any, ...] = ()

    def run(self, speed: float, plant: str, actuator: str) -> PaperRun:
        for r in self.runs:
            if (r.speed, r.plant, r.actuator) == (speed, plant, actuator):
                return r
        raise KeyError((speed, plant, actuator))


def _versions() -> dict[str, str]:
    import numba
    import scipy
    import typer

    out = {
        "headingctl": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "numba": numba.__version__,
        "typer": typer.__version__,
    }
    try:
        import matplotlib

        out["matplotlib"] = matplotlib.__version__
    except ImportError:  # pragma: no cover
        pass
    return out


def _model_at(setup: Setup, speed: float) -> ModelAt:
    p = setup.bicycle
    ss = dynamic_state_space(p, speed)
    return ModelAt(
        speed=speed,
        A=ss.A,
        B=ss.B,
        yaw_rate_tf=yaw_rate_tf(p, speed),
        heading_tf=heading_tf(p, speed),
        kinematic_tf=kinematic_heading_tf(p.wheelbase, speed),
        poles=ss.poles,
        zeros=yaw_rate_tf(p, speed).zeros,
    )


def _corner_setup(setup: Setup, other: Sequence[str]) -> tuple[Setup | None, str]:
    if setup.corner_masses is not None:
        return setup, setup.source
    if "vehicle" not in other:  # the paper's vehicle: identified from the paper's corners
        v = Vehicle.from_corner_masses(CORNER_MASSES, wheelbase=WHEELBASE)
        return replace(setup, vehicle=v, corner_masses=CORNER_MASSES), "the paper's Table 2"
    return None, ""


def reproduce(setup: Setup, *, progress: Callable[[str], None] | None = None) -> Reproduction:
    """Compute every figure, model, simulation and claim of the paper for ``setup``.

    Parameters
    ----------
    setup : Setup
        Usually :func:`~headingctl.paper.paper_setup`.
    progress : callable, optional
        Called with a short description before each stage.
    """
    say = progress or (lambda _msg: None)
    say("identification")
    other = differs_from_paper(setup)
    ident = identify(setup)
    cs, corner_source = _corner_setup(setup, other)
    corner_ident = identify(cs) if cs is not None else None
    say("models")
    speeds = tuple(v for v, _ in PAPER_SPEEDS)
    models = tuple(_model_at(setup, v) for v in (*speeds, 5.0))
    # eq. (25) was printed with the rounded stiffness 132600 N/rad; rebuild it with that input
    c_paper = PAPER["hewson"][0]
    eq25_setup = replace(
        setup, tires=Tires(method="given", tires_per_axle=2, front_axle=c_paper, rear_axle=c_paper)
    )
    eq25 = _model_at(eq25_setup, 4.0)
    a = setup.actuator
    ka = inner_gain_critical(a)
    say("simulations")
    runs = []
    for speed, kp in PAPER_SPEEDS:
        for plant, actuator in PAPER_RUNS:
            sc = Scenario(
                setup=setup,
                speed=speed,
                plant=plant,
                actuator=actuator,
                controller=CascadedP(kp=kp, inner_gain=ka),
                duration=HORIZON[speed],
            )
            res = simulate(sc)
            runs.append(
                PaperRun(
                    speed=speed,
                    kp=kp,
                    plant=plant,
                    actuator=actuator,
                    result=res,
                    metrics=step_metrics(res),
                    metrics_5pct=step_metrics(res, band=0.05),
                )
            )
    say("grip")
    grip = grip_rows(setup, runs, ka)
    say("gain scan")
    scan = tuple(gain_scan_row(setup, speed, kp, ka) for speed, kp in PAPER_SPEEDS)
    say("deployment")
    from .deployed import deployment_effects

    deployed = deployment_effects(setup, PAPER_SPEEDS, inner_gain=ka, horizon=HORIZON)
    g4 = heading_tf(setup.bicycle, 4.0)
    kp4 = PAPER_SPEEDS[0][1]
    char4 = np.polyadd(g4.den, kp4 * g4.num)
    poles4 = np.roots(char4)
    rep = Reproduction(
        setup=setup,
        identification=ident,
        corner_identification=corner_ident,
        corner_source=corner_source,
        models=models,
        eq25_reference=eq25,
        actuator_full=motor_tf_full(a),
        actuator_reduced=motor_tf_reduced(a),
        inner_gain=ka,
        inner_gain_limit=inner_gain_stability_limit(a),
        runs=tuple(runs),
        gain_scan=scan,
        closed_loop_poles_4=poles4[np.argsort(-poles4.real)],
        claims=(),
        versions=_versions(),
        differs_from_paper=other,
        grip=grip,
        deployment=deployed,
    )
    say("claims")
    return replace(rep, claims=tuple(_claims(rep)))


def gain_scan_row(setup: Setup, speed: float, paper_kp: float, ka: float) -> GainScanRow:
    """The paper's P designed at ``speed``: :func:`~headingctl.design.design_at` with the
    ``p`` structure and the spec of ``headingctl design`` (2 % overshoot), so the report
    and ``design --structure p`` give one answer."""
    spec = DesignSpec(overshoot_percent=PAPER["overshoot_req"][0])
    d = design_at(setup, speed, structure="p", spec=spec, inner_gain=ka)
    if not d.meets_spec:
        return GainScanRow(
            speed=speed,
            best_kp=None,
            settling_time=None,
            overshoot_percent=None,
            paper_kp=paper_kp,
            time_optimal_bound=d.time_optimal_bound,
        )
    return GainScanRow(
        speed=speed,
        best_kp=d.kp,
        settling_time=d.settling_time,
        overshoot_percent=d.overshoot_percent,
        paper_kp=paper_kp,
        time_optimal_bound=d.time_optimal_bound,
        meets_spec=True,
    )


#: What each claim's computed value depends on (keys of
#: :data:`~headingctl.report.claims.PARTS`); a claim not listed depends on all three (the
#: simulations and everything drawn from them). ``table2-`` covers the identification
#: claims. A claim depending on a part of the input that is not the paper's
#: (:func:`differs_from_paper`) is ``not applicable``.
DEPENDS: dict[str, tuple[str, ...]] = {
    **{
        k: ("actuator",)
        for k in (
            "gear-ratio",
            "eq20-numerator",
            "eq20-s-coefficient",
            "eq20-constant",
            "speed-constant",
            "speed-torque-gradient",
            "kt-equals-kb",
            "nominal-speed",
            "time-to-steer-20",
            "steering-limit",
        )
    },
    "table2-": ("vehicle",),
    "hewson": ("tires",),
    "table4-vl_front": ("vehicle", "tires"),
    "table4-vl_rear": ("vehicle", "tires"),
    # stiffness proportional to axle load is neutral for every vehicle: nothing to depend on
    "table4-kus-vertical-load": (),
    "table4-kus-hewson": ("vehicle", "tires"),
    # eq. (25) and the characteristic equation are rebuilt with the paper's printed stiffness
    **{k: ("vehicle",) for k in ("eq25-ar1", "eq25-ar2", "eq25-2zw", "eq25-wn2", "char-eq-s")},
    "zeta-for-2pct": (),  # a formula
    "damping-4": ("vehicle", "tires"),  # the loop without the actuator
}


def _depends(cid: str) -> tuple[str, ...]:
    if cid in DEPENDS:
        return DEPENDS[cid]
    if cid.startswith("table2-"):
        return DEPENDS["table2-"]
    return tuple(PARTS)


def _not_applicable(cid: str, other: Sequence[str]) -> list[str]:
    """The parts of the input, not the paper's, that claim ``cid`` depends on."""
    return [p for p in _depends(cid) if p in other]


def _num_into(
    claims: list[Claim],
    id: str,
    section: str,
    claim: str,
    key: str,
    computed: float,
    unit: str,
    *,
    rtol: float = 0.0,
    atol: float = 0.0,
    note: str = "",
    differs_note: str = "",
    other: Sequence[str] = (),
) -> None:
    paper, where = PAPER[key]
    verdict = judge(paper, computed, rtol=rtol, atol=atol)
    # where the prediction is about another vehicle, "where the printed value would hold"
    # is about that vehicle too, and says nothing: left out
    shown = verdict == "differs" and differs_note and not _not_applicable(id, other)
    full_note = note + ((" " + differs_note) if shown else "")
    claims.append(
        Claim(
            id=id,
            section=section,
            location=where,
            claim=claim,
            paper_value=paper,
            computed_value=float(computed),
            unit=unit,
            verdict=verdict,
            note=full_note.strip(),
            tolerance=tolerance_text(rtol=rtol, atol=atol, unit=unit),
        )
    )


def _speed_for(coefficient: float, at4: float, power: int) -> float:
    """The speed at which a coefficient ∝ 1/V^power takes the paper's value."""
    return 4.0 * (at4 / coefficient) ** (1.0 / power)


def _claims(rep: Reproduction) -> list[Claim]:
    """Every claim, judged; those about parts of the input that are not the paper's are
    ``not applicable`` (:data:`DEPENDS`)."""
    other = rep.differs_from_paper
    c = [_applicability(cl, other) for cl in _judged(rep)]
    assert all(cl.verdict in VERDICTS for cl in c)
    return c


def _applicability(cl: Claim, other: Sequence[str]) -> Claim:
    deps = _depends(cl.id)
    hit = _not_applicable(cl.id, other)
    if not hit:
        return replace(cl, depends_on=deps)
    what = " and ".join(PARTS[p] for p in hit)
    return replace(
        cl,
        depends_on=deps,
        verdict="not applicable",
        tolerance="-",
        note=f"Not applicable: it depends on {what}, and the input's "
        f"{'is' if len(hit) == 1 else 'are'} not the paper's, so the "
        "paper's value does not describe it; the computed value is the "
        f"input's. {cl.note}".strip(),
    )


def _judged(rep: Reproduction) -> list[Claim]:
    c: list[Claim] = []
    _num = functools.partial(_num_into, other=rep.differs_from_paper)
    i, a = rep.identification, rep.setup.actuator
    # ---- section III.A, Table 1: actuator
    _num(
        c,
        "gear-ratio",
        "III.A",
        "Gear train 156 × 1.47 × 15.5",
        "gear_ratio",
        i.gear_ratio,
        "-",
        rtol=1e-6,
    )
    red = rep.actuator_reduced
    lead = a.resistance * a.rotor_inertia * 1e4  # eq. (20) is printed scaled by 1e4
    _num(
        c,
        "eq20-numerator",
        "III.A",
        "Eq. (20) numerator K_t (×10⁴)",
        "eq20_num",
        red.num[0] * lead,
        "-",
        rtol=5e-4,
        note="K_t·10⁴ from Table 1.",
    )
    _num(
        c,
        "eq20-s-coefficient",
        "III.A",
        "Eq. (20) denominator R·J (×10⁴)",
        "eq20_s",
        red.den[0] * lead,
        "-",
        atol=5e-4,
        note="R·J·10⁴ from Table 1, printed to 3 decimals.",
    )
    c.append(
        Claim(
            id="eq20-constant",
            section="III.A",
            location=PAPER["eq20_const"][1],
            claim="Eq. (20) denominator R·b + K_t·K_b (×10⁴)",
            paper_value=PAPER["eq20_const"][0],
            computed_value=float(red.den[1] * lead),
            unit="-",
            verdict="cannot check",
            note="Table 1 has no viscous friction b; b = 2.33e-5 N m s/rad is inferred from this "
            "very coefficient, so matching it proves nothing. K_t·K_b alone gives "
            f"{a.torque_constant * a.back_emf_constant * 1e4:.4f}.",
            tolerance="-",
        )
    )
    _num(
        c,
        "speed-constant",
        "III.A",
        "Speed constant 317 rpm/V is 1/K_b",
        "speed_constant_rpm_per_v",
        1.0 / a.back_emf_constant / RPM,
        "rpm/V",
        rtol=2e-3,
    )
    _num(
        c,
        "speed-torque-gradient",
        "III.A",
        "Speed/torque gradient R/(K_t K_b)",
        "speed_torque_gradient_rpm_per_mnm",
        a.resistance / (a.torque_constant * a.back_emf_constant) / RPM * MNM,
        "rpm/mNm",
        rtol=2e-3,
    )
    _num(
        c,
        "kt-equals-kb",
        "III.A",
        "K_t (mN m/A) equals K_b (V s/rad) in SI",
        "torque_constant_mnm_per_a",
        a.back_emf_constant / MNM,
        "mN m/A",
        rtol=5e-3,
        note="An ideal DC motor has K_t = K_b in SI units; Table 1's two agree to 0.3 %.",
    )
    v_nom = PAPER["nominal_voltage"][0]
    t_nom = PAPER["nominal_torque_mnm"][0] * MNM
    n_line = (
        v_nom * a.motor_gain - t_nom * a.resistance / (a.torque_constant * a.back_emf_constant)
    ) / RPM
    _num(
        c,
        "nominal-speed",
        "III.A",
        "Nominal speed at 24 V and the nominal torque",
        "nominal_speed_rpm",
        n_line,
        "rpm",
        rtol=0.02,
        note="On the speed-torque line of Table 1: the no-load speed at 24 V less the "
        "speed/torque gradient × the nominal torque. Table 1 prints the torque as "
        '"170 MNm"; it is 170 mN m.',
    )
    t20 = 20.0 * DEG / a.max_steering_rate + a.mechanical_time_constant
    _num(
        c,
        "time-to-steer-20",
        "IV",
        "Time for the front wheel to steer 20°",
        "steer_20deg_time",
        t20,
        "s",
        rtol=0.1,
        note=f"At the ±{a.voltage_limit:g} V limit the wheel turns at most "
        f"{a.max_steering_rate / DEG:.2f}°/s (no-load speed / gear ratio), so 20° takes "
        "20°/rate + τ_m.",
        differs_note=f"3 s would need {20 / 3:.2f}°/s, i.e. about "
        f"{20 / 3 * DEG / a.max_steering_rate * a.voltage_limit:.1f} V.",
    )
    # ---- section III.B, Table 2: identification
    ci = rep.corner_identification
    for key, label, unit, rtol in (
        ("mass", "Vehicle mass, eq. (21)", "kg", 5e-4),
        ("lf", "CG to front axle, eq. (23)", "m", 5e-3),
        ("lr", "CG to rear axle, eq. (23)", "m", 1e-2),
        ("wheelbase", "Wheelbase lf + lr", "m", 5e-3),
        ("yaw_inertia", "Yaw inertia, eq. (24)", "kg m²", 5e-3),
    ):
        if ci is None:
            c.append(
                Claim(
                    id=f"table2-{key}",
                    section="III.B",
                    location=PAPER[key][1],
                    claim=label,
                    paper_value=PAPER[key][0],
                    computed_value=None,
                    unit=unit,
                    verdict="cannot check",
                    note="The input has no corner masses to identify from.",
                    tolerance="-",
                )
            )
            continue
        _num(
            c,
            f"table2-{key}",
            "III.B",
            f"{label}, from the corner masses",
            key,
            getattr(ci, key),
            unit,
            rtol=rtol,
            note=f"Identified from the corner masses of {rep.corner_source}; the paper "
            "prints 2-3 significant digits.",
        )
    # ---- section VI, Tables 3-4: tires
    hew = i.hewson_stiffness_per_axle
    if hew is not None:
        _num(
            c,
            "hewson",
            "VI",
            "Hewson cornering stiffness from Table 3",
            "hewson",
            hew,
            "N/rad",
            rtol=5e-4,
            note=f"Eqs. (28)-(29) give {i.hewson_stiffness_per_tire:.0f} N/rad for one tire; "
            f"the paper's value is the axle ({i.tires_per_axle} tires), although the text "
            "calls it the tire cornering stiffness.",
        )
    if i.vertical_load_stiffness_front_axle is not None:
        for key, which, val in (
            ("vl_front", "front", i.vertical_load_stiffness_front_axle),
            ("vl_rear", "rear", i.vertical_load_stiffness_rear_axle),
        ):
            assert val is not None
            _num(
                c,
                f"table4-{key}",
                "VI",
                f"Vertical-load cornering stiffness, {which} axle",
                key,
                val,
                "N/rad",
                rtol=5e-3,
                note=f"Cornering coefficient × static axle load × g (g = {GRAVITY} m/s²); the "
                "paper rounds and its axle loads come from the rounded lf, lr.",
            )
        kvl = i.understeer_gradient_vertical_load
        c.append(
            Claim(
                id="table4-kus-vertical-load",
                section="VI",
                location="Table 4",
                claim="Vertical-load stiffness gives neutral steer (K_us = 0)",
                paper_value="K_us = 0 (NS)",
                computed_value=kvl,
                unit="rad/(m/s²)",
                verdict="agrees" if kvl is not None and abs(kvl) < 1e-12 else "differs",
                note="Stiffness proportional to axle load makes lr/C_f = lf/C_r exactly.",
                tolerance="|K| < 1e-12",
            )
        )
    kh = i.understeer_gradient_hewson
    if kh is not None:
        c.append(
            Claim(
                id="table4-kus-hewson",
                section="VI",
                location="Table 4",
                claim="Hewson stiffness (equal front and rear) oversteers (K_us < 0)",
                paper_value="K_us < 0 (OS)",
                computed_value=kh,
                unit="rad/(m/s²)",
                verdict="agrees" if kh < 0 else "differs",
                note=f"K = {kh * GRAVITY / DEG:.2f}°/g"
                + (
                    ""
                    if i.critical_speed is None
                    else f"; critical speed {i.critical_speed:.1f} m/s, where eq. (15)'s "
                    "ω_n² crosses zero"
                )
                + ".",
                tolerance="sign",
            )
        )
    # ---- eq. (25): which speed
    e = rep.eq25_reference
    _num(
        c,
        "eq25-ar1",
        "III.B",
        "Eq. (25) numerator s-coefficient C_f lf / I_z",
        "eq25_ar1",
        e.heading_tf.num[0],
        "1/s²",
        rtol=5e-6,
        note="Speed-independent; from Table 2 and C = 132600 N/rad.",
    )
    for key, label, value, power in (
        ("eq25_ar2", "Eq. (25) numerator constant a_r2", e.heading_tf.num[1], 1),
        ("eq25_2zw", "Eq. (25) denominator s² coefficient 2ζω_n", e.heading_tf.den[1], 1),
    ):
        at = _speed_for(PAPER[key][0], value, power)
        _num(
            c,
            key.replace("_", "-"),
            "III.B",
            f"{label} at the paper's 4 m/s",
            key,
            value,
            "-",
            rtol=5e-4,
            note="Computed at 4 m/s, the speed of section VII.",
            differs_note=f"The printed value holds at V = {at:.3f} m/s: eq. (25) was "
            "evaluated at 5 m/s.",
        )
    wn2_4 = float(e.heading_tf.den[2])
    wn2_5 = float(next(m for m in rep.models if m.speed == 5.0).heading_tf.den[2])
    _num(
        c,
        "eq25-wn2",
        "III.B",
        "Eq. (25) denominator s coefficient ω_n² at 4 m/s",
        "eq25_wn2",
        wn2_4,
        "1/s²",
        rtol=5e-4,
        note="Computed at 4 m/s.",
        differs_note=f"At 5 m/s it is {wn2_5:.1f} with the Hewson stiffness of Table 3 "
        "(the paper rounds it to 3667.68).",
    )
    # ---- section IV: characteristic equation and the damping requirement
    g5 = _model_at(
        replace(
            rep.setup,
            tires=replace(
                rep.setup.tires,
                method="given",
                front_axle=PAPER["hewson"][0],
                rear_axle=PAPER["hewson"][0],
            ),
        ),
        5.0,
    ).heading_tf
    s_coef_kp08 = float(g5.den[2] + PAPER_SPEEDS[0][1] * g5.num[0])
    s_coef_kp1 = float(g5.den[2] + 1.0 * g5.num[0])
    _num(
        c,
        "char-eq-s",
        "IV.A",
        "Characteristic equation: s coefficient ω_n² + a_r1·K_p",
        "char_s",
        s_coef_kp08,
        "1/s²",
        rtol=1e-4,
        note="1 + K_p G(s) = 0 with eq. (25) gives s³ + 131.87 s² + (3667.68 + 232.227 K_p) s "
        "+ 9819.75 K_p; computed here at the paper's K_p = 0.8.",
        differs_note=f"The printed 3899.907 is that coefficient at K_p = 1 ({s_coef_kp1:.3f}): "
        "the paper sets K_p = 1 in the s term but keeps it free in the constant.",
    )
    os_req = PAPER["overshoot_req"][0]
    zeta_for = -math.log(os_req / 100) / math.sqrt(math.pi**2 + math.log(os_req / 100) ** 2)
    _num(
        c,
        "zeta-for-2pct",
        "IV.A",
        "Damping ratio for 2 % overshoot",
        "zeta_for_2pct",
        zeta_for,
        "-",
        atol=0.005,
        note="Second-order relation OS = exp(−πζ/√(1−ζ²)).",
        differs_note=f"ζ = 0.6 gives "
        f"{100 * math.exp(-math.pi * 0.6 / math.sqrt(1 - 0.36)):.1f} % overshoot.",
    )
    r4 = rep.run(4.0, "dynamic", "motor")
    r4i = rep.run(4.0, "dynamic", "ideal")
    _num(
        c,
        "settling-4",
        "IV.A / VII",
        "K_p = 0.8 settles the 20° step in 2 s at 4 m/s (dynamic model, with actuator, 2 % band)",
        "settling_req",
        r4.metrics.settling_time or float("inf"),
        "s",
        rtol=0.05,
        note=f"Without the actuator it settles in {r4i.metrics.settling_time:.2f} s.",
        differs_note=_scan_note(rep.gain_scan[0], PAPER["settling_req"][0] * 1.05),
    )
    _num(
        c,
        "settling-4-5pct",
        "VIII",
        "4 m/s: 20° reached in 2 s with error below 5 %",
        "settling_req",
        r4.metrics_5pct.settling_time or float("inf"),
        "s",
        rtol=0.05,
        note="Settling time into a 5 % band, dynamic model with actuator.",
    )
    r20 = rep.run(20.0, "dynamic", "motor")
    for cid, sec, text, key, run in (
        (
            "overshoot-4",
            "VII",
            "K_p = 0.8 at 4 m/s: no overshoot (at most 2 %)",
            "overshoot_req",
            r4,
        ),
        ("overshoot-20", "I", "K_p = 0.08 at 20 m/s: at most 2 % overshoot", "os_kp008", r20),
    ):
        os_ = run.metrics.overshoot_percent
        c.append(
            Claim(
                id=cid,
                section=sec,
                location=PAPER[key][1],
                claim=text,
                paper_value=PAPER[key][0],
                computed_value=os_,
                unit="%",
                verdict="agrees" if os_ is not None and os_ <= PAPER[key][0] else "differs",
                note="Dynamic model with actuator, continuous controller.",
                tolerance="computed ≤ paper",
            )
        )
    # ---- section VII: peak steering angles
    peak = {
        (r.speed, r.plant, r.actuator): r.metrics.peak_steering_angle / DEG
        for r in rep.runs
        if r.metrics.peak_steering_angle is not None
    }
    _num(
        c,
        "peak-steer-25",
        "VII",
        "Highest steering angle for the 20° step (with actuator, 4 m/s)",
        "peak_steer_25",
        peak[(4.0, "dynamic", "motor")],
        "deg",
        rtol=FIGURE_RTOL,
        differs_note=f"25° is not reached by any run of section VII; without the actuator the "
        f"peak is K_p × 20° = {peak[(4.0, 'dynamic', 'ideal')]:.1f}°.",
    )
    fig = [
        ("fig7-dyn-ideal", 4.0, "dynamic", "ideal", "fig7_dyn_ideal"),
        ("fig7-kin-ideal", 4.0, "kinematic", "ideal", "fig7_kin_ideal"),
        ("fig7-dyn-motor", 4.0, "dynamic", "motor", "fig7_dyn_motor"),
        ("fig7-kin-motor", 4.0, "kinematic", "motor", "fig7_kin_motor"),
        ("fig9-dyn-ideal", 10.0, "dynamic", "ideal", "fig9_dyn"),
        ("fig9-dyn-motor", 10.0, "dynamic", "motor", "fig9_dyn"),
        ("fig9-kin-motor", 10.0, "kinematic", "motor", "fig9_kin_motor"),
        ("fig9-kin-ideal", 10.0, "kinematic", "ideal", "fig9_kin_ideal"),
        ("fig11-dyn-motor", 20.0, "dynamic", "motor", "fig11_dyn"),
        ("fig11-kin-motor", 20.0, "kinematic", "motor", "fig11_kin"),
    ]
    kp_of = dict(PAPER_SPEEDS)
    for cid, v, plant, act, key in fig:
        _num(
            c,
            cid,
            "VII",
            f"Peak steering angle, {v:g} m/s, K_p = {kp_of[v]:g}, {plant}, "
            f"{'with' if act == 'motor' else 'without'} actuator",
            key,
            peak[(v, plant, act)],
            "deg",
            rtol=FIGURE_RTOL,
            atol=0.1,
            note="Read off the paper's figure (tolerance 5 % or 0.1°)."
            + (
                " Without the actuator the steering jumps to K_p × 20° at t = 0."
                if act == "ideal"
                else ""
            ),
            differs_note=(
                "With the actuator the peak is set by the 10.6°/s rate limit and the "
                "inner gain; the paper's inner gain is not given."
            )
            if act == "motor"
            else "",
        )
    # ---- section VII/VIII: qualitative statements that can be checked numerically
    scan = rep.gain_scan
    best = [s.best_kp for s in scan]
    falls = all(b is not None for b in best) and all(x > y for x, y in itertools.pairwise(best))  # type: ignore[operator]
    c.append(
        Claim(
            id="kp-falls-with-speed",
            section="VII",
            location='sections I, VII ("as velocity increase the Kp value will be decreases")',
            claim="The right outer gain falls as speed rises (0.8, 0.1, 0.08 at 4, 10, 20 m/s)",
            paper_value="0.8, 0.1, 0.08",
            computed_value=", ".join("none" if b is None else gain(b) for b in best),
            unit="rad/rad",
            verdict="agrees" if falls else "differs",
            note="The shortest-settling K_p with overshoot ≤ 2 % at each speed (dynamic model with "
            "the actuator; 20° step, 5 s, 2 % band), found by the design search: the gains "
            "headingctl design --structure p --speeds 4 10 20 prints.",
            tolerance="strictly decreasing",
        )
    )
    slower = [
        (rep.run(v, "kinematic", "motor").metrics.settling_time or float("inf"))
        > (rep.run(v, "dynamic", "motor").metrics.settling_time or float("inf"))
        for v, _ in PAPER_SPEEDS
    ]
    c.append(
        Claim(
            id="kinematic-slower",
            section="VIII",
            location="section VIII",
            claim="The kinematic model settles more slowly than the dynamic model",
            paper_value="kinematic settling time > dynamic",
            computed_value=", ".join(
                f"{v:g} m/s: {rep.run(v, 'kinematic', 'motor').metrics.settling_time:.2f} vs "
                f"{rep.run(v, 'dynamic', 'motor').metrics.settling_time:.2f} s"
                for v, _ in PAPER_SPEEDS
            ),
            unit="s",
            verdict="agrees" if all(slower) else "differs",
            note="With the actuator, 2 % band, at each of the paper's speeds and gains.",
            tolerance="at every speed",
        )
    )
    err2 = [
        (act, float(np.interp(2.0, r.result.time, r.result.reference - r.result.heading)) / DEG)
        for act in ("ideal", "motor")
        for r in [rep.run(4.0, "dynamic", act)]
    ]
    c.append(
        Claim(
            id="error-1.8-0.8",
            section="VII",
            location='section VII ("the error ... is 1.8 and '
            '0.8 without actuator dynamics and with actuator dynamics")',
            claim="Heading error without / with actuator: 1.8 and 0.8",
            paper_value="1.8, 0.8",
            computed_value=", ".join(f"{e:.2f}" for _, e in err2),
            unit="deg",
            verdict="cannot check",
            note="The paper does not say which error (at what time, in what unit). Shown: the "
            "heading error at t = 2 s without / with the actuator, in degrees; the actuator "
            "makes the response slower, not more accurate.",
            tolerance="-",
        )
    )
    zeta_cl = _damping(rep.closed_loop_poles_4)
    c.append(
        Claim(
            id="damping-4",
            section="VII",
            location='section VII ("the damping ratio ζ is less than 0.6")',
            claim="Closed-loop damping ratio below 0.6 at 4 m/s, K_p = 0.8",
            paper_value="< 0.6",
            computed_value=zeta_cl,
            unit="-",
            verdict="agrees" if zeta_cl < 0.6 else "differs",
            note="Dominant closed-loop poles of the linear loop without actuator "
            "(1 + K_p G_δ^θ = 0): "
            + ", ".join(f"{p.real:.3g}{p.imag:+.3g}j" for p in rep.closed_loop_poles_4)
            + ". All real: the loop is overdamped (ζ = 1).",
            tolerance="< 0.6",
        )
    )
    c.append(
        Claim(
            id="steering-limit",
            section="VII / VIII",
            location="sections VII and VIII",
            claim="Steering limit: 35° (section VII) and 30° (section VIII)",
            paper_value="35, 30",
            computed_value=a.steering_limit / DEG,
            unit="deg",
            verdict="differs",
            note="The paper gives two limits; the program uses the parameter file's "
            f"({a.steering_limit / DEG:g}°). No run of section VII comes near either.",
            tolerance="-",
        )
    )
    return c


def _scan_note(row: GainScanRow, limit: float) -> str:
    """Where the 2 s claim would hold: the design search's P gain at that speed.

    ``limit`` [s] is the longest settling time that still agrees with the claim.
    """
    if row.best_kp is None:
        return (
            "The design search (headingctl design --structure p) finds no K_p that settles "
            f"at {row.speed:g} m/s with at most 2 % overshoot."
        )
    found = (
        f"The design search (headingctl design --structure p) finds K_p = "
        f"{gain(row.best_kp)}, settling in {row.settling_time:.3f} s with "
        f"{row.overshoot_percent:.2f} % overshoot"
    )
    if row.settling_time is not None and row.settling_time <= limit:
        return f"{found}: 2 s is reached with this motor, by a higher gain than the paper's."
    return f"{found}: with this motor no proportional gain reaches 2 s."


def _damping(poles: np.ndarray) -> float:
    """Damping ratio of the slowest pole (1 for a real pole)."""
    p = poles[np.argmax(poles.real)]
    return float(-p.real / abs(p)) if abs(p) > 0 else 1.0


def summary(rep: Reproduction) -> dict[str, Any]:
    """Counts of verdicts."""
    out: dict[str, Any] = dict.fromkeys(VERDICTS, 0)
    for cl in rep.claims:
        out[cl.verdict] += 1
    return out

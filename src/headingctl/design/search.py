"""Outer-loop design to a step-response spec, verified on the saturated loop with the motor.

For each speed, the gains of a controller *structure* are searched on the batch
engine (:func:`~headingctl.sim.batch.simulate_batch`): every candidate is simulated
on the full nonlinear loop — dynamic or kinematic plant, DC motor with inductance,
±V_max and ±δ_max saturations — and the one with the shortest settling time whose
overshoot meets the spec wins. The search is a coarse grid over the structure's
parameters, then grids of shrinking span around the best point; it needs no
gradient, which matters because the settling time jumps as the response enters or
leaves the band. The winner is re-run on the single-scenario engine
(:func:`~headingctl.sim.simulate`) for its figures and traces, and its settling time
is set against the time-optimal bound of :mod:`headingctl.design.bound`.

Many designs are near-equal: with yaw-rate feedback the saturated loop settles
within 0.3 % of its best for K_p over a decade or more, each with its own lead time
(a ridge 2-5 ms of lead time wide). A schedule therefore asks for continuity
(``prefer``): among the designs within :data:`CONTINUITY_TOLERANCE` of the best
settling time, the one that keeps the previous speed's K_p, or else the nearest K_p.

With a friction coefficient (:attr:`DesignSpec.friction`, the CLI's ``--friction``) the
linear plant's design is only the start: the linear tires have no limit, and at 20 m/s
the linear design spins on a road of μ 0.8. The search then continues on the nonlinear
single-track plant with the set-up's tire model at μ (:func:`_grip_search`: per K_p
around the linear design's, the shortest lead time that meets the spec within the grip,
bisected), the design is verified there, and the bound it is measured against is the
grip-aware one (:func:`~headingctl.design.grip_bound.grip_bound`). Searching on the
nonlinear plant from the start would cost the linear search's ~1600 runs at about 33 ms of
CPU each (the batch engine's nonlinear backend) against about 0.25 ms on the linear plant;
this costs about 130 nonlinear runs per speed. Within the grip means peak
|a_y| ≤ μ g and no axle saturated for more than
:data:`~headingctl.design.spec.GRIP_SATURATED_SHARE` of the run.

Structures are pluggable: a :class:`Structure` maps search coordinates to the
gains of :class:`~headingctl.control.CascadedP`; its first axis is the one held for
continuity.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import ranges
from ..analysis.grip import grip_use
from ..analysis.metrics import StepMetrics, step_metrics
from ..control import CONTROLLERS
from ..control.inner import inner_gain_critical, inner_gain_for, inner_gain_stability_limit
from ..errors import ParameterError
from ..numfmt import gain, number, quantity, summary
from ..params import LoopParams, Setup
from ..sim.batch import BatchResult, simulate_batch
from ..sim.engine import Scenario, SimulationResult, simulate
from ..sim.reference import Reference
from .bound import MAX_SAMPLES, TimeOptimalBound, setup_time_optimal_bound
from .robust import default_cases, evaluate, grip_ok, outcomes
from .spec import (
    GRIP_SATURATED_SHARE,
    DesignSpec,
    RobustSummary,
    finite_or_none,
    within_grip,
)

__all__ = [
    "CONTINUITY_RESOLUTION",
    "CONTINUITY_TOLERANCE",
    "ROBUST_NOTE_SHARE",
    "STRUCTURES",
    "Design",
    "DesignSpec",
    "RobustSummary",
    "Structure",
    "combined_robustness_note",
    "design",
    "design_at",
    "resolve_inner_gain",
    "robustness_note",
]


@dataclass(frozen=True, slots=True)
class Structure:
    """A controller structure as a search space.

    Attributes
    ----------
    name : str
        ``"p"`` or ``"p-yawrate"`` (the CLI's ``--structure``).
    axes : tuple of (name, lo, hi, log)
        Search coordinates: for each, the range searched and whether it is
        searched on a log scale.
    to_gains : callable
        ``to_gains(X)`` with X of shape (M, len(axes)) → dict with ``kp`` and
        ``yaw_rate_gain`` arrays of shape (M,).
    points : tuple of int
        Grid points per axis on the first pass.
    from_gains : callable
        ``from_gains(kp, yaw_rate_gain)`` → search coordinates (the inverse of
        ``to_gains``).
    controller : str
        The controller kind whose gains it searches, by its name in
        :data:`~headingctl.control.controllers.CONTROLLERS`; the gains of ``to_gains``
        and the inner gain are its fields.
    """

    name: str
    axes: tuple[tuple[str, float, float, bool], ...]
    to_gains: Callable[[np.ndarray], dict[str, np.ndarray]] = field(repr=False)
    points: tuple[int, ...]
    from_gains: Callable[[float, float], np.ndarray] = field(repr=False)
    controller: str = "cascaded-p"


def _p_gains(X: np.ndarray) -> dict[str, np.ndarray]:
    return {"kp": X[:, 0], "yaw_rate_gain": np.zeros(len(X))}


def _pr_gains(X: np.ndarray) -> dict[str, np.ndarray]:
    # searched as K_p and the lead time τ = K_r / K_p: the command is K_p (e − τ r), so
    # τ sets where the steering starts to unwind, nearly independently of K_p
    return {"kp": X[:, 0], "yaw_rate_gain": X[:, 0] * X[:, 1]}


#: The structures :func:`design` knows, by name.
STRUCTURES: dict[str, Structure] = {
    "p": Structure(
        "p", (("kp", 1e-3, 50.0, True),), _p_gains, (97,), lambda kp, kr: np.array([kp])
    ),
    "p-yawrate": Structure(
        "p-yawrate",
        (("kp", 1e-2, 200.0, True), ("lead_time", 0.0, 2.0, False)),
        _pr_gains,
        (29, 25),
        lambda kp, kr: np.array([kp, kr / kp]),
    ),
}


@dataclass(frozen=True, slots=True, kw_only=True)
class Design:
    """A controller designed for one speed, and how it performs.

    Attributes
    ----------
    speed : float [m/s]
    structure : str
    kp : float [rad/rad]
    yaw_rate_gain : float [rad/(rad/s)]
    inner_gain : float [V/rad of motor angle]
    settling_time : float or None [s]
        2 % band around the target (``None`` if it does not settle).
    overshoot_percent : float or None [%]
    peak_steering_angle : float [rad]
    peak_steering_rate : float or None [rad/s]
    time_optimal_bound : float [s]
        Shortest settling time any controller could reach (:mod:`.bound`; with a
        friction coefficient the grip-aware bound of :mod:`.grip_bound`).
    bound_ratio : float or None
        settling_time / time_optimal_bound.
    meets_spec : bool
        The verified run is stable, settles, and meets the overshoot spec (for a
        robust design: every case does).
    note : str
        Why not, when ``meets_spec`` is false; empty otherwise.
    robustness_note : str
        For a nominal design with robustness figures: a warning when fewer than
        :data:`ROBUST_NOTE_SHARE` of the cases meet the spec (and a suggestion to design
        for the worst case); empty otherwise.
    robust : RobustSummary or None
    robust_design : bool
        The gains were chosen for the worst case rather than the nominal one.
    candidates : int
        Closed-loop runs simulated by the search.
    friction : float or None [-]
        μ the design was verified within (:attr:`DesignSpec.friction`); ``None``: on the
        linear plant only.
    binding_limit : str
        The limit that holds the time-optimal bound back: ``"steering rate"``,
        ``"steering angle"`` or ``"grip"`` (the grip-aware bound's
        :attr:`~.grip_bound.GripBound.binding`; the linear bound's is rate or angle).
    verified_plant : str
        The plant of the verified run: ``"nonlinear"`` with a friction coefficient,
        else the spec's linear plant.
    peak_lateral_acceleration : float or None [m/s^2]
        Of the verified run.
    peak_friction_use_front_axle, peak_friction_use_rear_axle : float or None [-]
        Largest |F_y| / (μ F_z) of each axle in the verified run (the linear model's
        estimate at the set-up's μ where ``friction_use_estimated``).
    friction_use_estimated : bool
    grip_saturated_fraction : float or None [-]
        Share of the verified run with an axle at :data:`~.spec.SATURATED_AT` of its
        grip or above (``None`` on a linear plant).
    metrics : StepMetrics
        All step metrics of the verified nominal run.
    result : SimulationResult
        The verified nominal run (for plots).
    bound : TimeOptimalBound or GripBound
    spec : DesignSpec
    """

    speed: float
    structure: str
    kp: float
    yaw_rate_gain: float
    inner_gain: float
    settling_time: float | None
    overshoot_percent: float | None
    peak_steering_angle: float | None
    peak_steering_rate: float | None
    time_optimal_bound: float
    bound_ratio: float | None
    meets_spec: bool
    note: str
    robust: RobustSummary | None
    robustness_note: str = ""
    robust_design: bool
    candidates: int
    friction: float | None = None
    binding_limit: str = ""
    verified_plant: str = "dynamic"
    peak_lateral_acceleration: float | None = None
    peak_friction_use_front_axle: float | None = None
    peak_friction_use_rear_axle: float | None = None
    friction_use_estimated: bool = True
    grip_saturated_fraction: float | None = None
    metrics: StepMetrics = field(repr=False, compare=False)
    result: SimulationResult = field(repr=False, compare=False)
    bound: Any = field(repr=False, compare=False)
    spec: DesignSpec = field(repr=False, compare=False)

    def __repr__(self) -> str:
        ratio = f" = {number(self.bound_ratio)} × the bound" if self.bound_ratio else ""
        return summary(
            "Design",
            f"{quantity(self.speed, 'm/s')}, {self.structure}: K_p {gain(self.kp)}, "
            f"K_r {gain(self.yaw_rate_gain)} s, K_a {gain(self.inner_gain)} V/rad",
            f"settling {quantity(self.settling_time, 's')}{ratio} "
            f"({quantity(self.time_optimal_bound, 's')}), overshoot "
            f"{quantity(self.overshoot_percent, '%', 3)}",
            f"{self.binding_limit} binds"
            + ("" if self.friction is None else f", within μ {self.friction:g}"),
            "meets the spec" if self.meets_spec else f"misses the spec: {self.note}",
        )

    def as_dict(self) -> dict[str, Any]:
        """The ``headingctl design --json`` entry (SI units; ``None`` where not computed)."""
        rb = None if self.robust is None else self.robust.as_dict()
        return {
            "speed": self.speed,
            "structure": self.structure,
            "kp": self.kp,
            "yaw_rate_gain": self.yaw_rate_gain,
            "inner_gain": self.inner_gain,
            "settling_time": self.settling_time,
            "overshoot_percent": self.overshoot_percent,
            "peak_steering_angle": self.peak_steering_angle,
            "peak_steering_rate": self.peak_steering_rate,
            "time_optimal_bound": finite_or_none(self.time_optimal_bound),
            "bound_ratio": self.bound_ratio,
            "meets_spec": self.meets_spec,
            "note": self.note,
            "robustness_note": self.robustness_note,
            "robust_design": self.robust_design,
            "robust": rb,
            "friction": self.friction,
            "binding_limit": self.binding_limit,
            "verified_plant": self.verified_plant,
            "peak_lateral_acceleration": self.peak_lateral_acceleration,
            "peak_friction_use_front_axle": self.peak_friction_use_front_axle,
            "peak_friction_use_rear_axle": self.peak_friction_use_rear_axle,
            "friction_use_estimated": self.friction_use_estimated,
            "grip_saturated_fraction": self.grip_saturated_fraction,
        }


def resolve_inner_gain(
    setup: Setup,
    *,
    inner_gain: float | None = None,
    inner_damping: float | None = None,
    inner_bandwidth: float | None = None,
) -> float:
    """The inner gain K_a [V/rad] from a value or a target (at most one of the three).

    Default: critical damping of the inner loop on the full motor model
    (:func:`~headingctl.control.inner.inner_gain_critical`).
    """
    given = [x is not None for x in (inner_gain, inner_damping, inner_bandwidth)]
    if sum(given) > 1:
        raise ParameterError(
            "inner gain", "given twice", "at most one of inner_gain, inner_damping, inner_bandwidth"
        )
    a = setup.actuator
    if inner_damping is not None:
        return inner_gain_for(a, damping=inner_damping)
    if inner_bandwidth is not None:
        return inner_gain_for(a, bandwidth=inner_bandwidth)
    if inner_gain is not None:
        # the inner loop's stable range, (0, K_a,max)
        kmax = inner_gain_stability_limit(a)
        return ranges.INNER_GAIN.with_bounds(lt=kmax).check(
            "inner_gain", inner_gain, note="the inner loop's stable range"
        )
    return inner_gain_critical(a)


def _box(struct: Structure) -> np.ndarray:
    """(d, 2): each axis's range in search space (log10 on log axes)."""
    return np.array(
        [(math.log10(lo), math.log10(hi)) if log else (lo, hi) for _, lo, hi, log in struct.axes]
    )


def _to_space(struct: Structure, x: np.ndarray) -> np.ndarray:
    """Coordinates → search space (log10 on log axes)."""
    return np.array([math.log10(v) if ax[3] else v for v, ax in zip(x, struct.axes, strict=True)])


def _grid(
    struct: Structure, center: np.ndarray | None, span: np.ndarray | None, points: Sequence[int]
) -> np.ndarray:
    """Search coordinates (M, d): the full box, or a box of ±span around center."""
    box = _box(struct)
    if center is not None and span is not None:
        c = _to_space(struct, center)
        box = np.stack([np.maximum(box[:, 0], c - span), np.minimum(box[:, 1], c + span)], axis=1)
    axes = []
    for (a, b), n, (_, _, _, log) in zip(box, points, struct.axes, strict=True):
        g = np.linspace(a, b, n)
        axes.append(10.0**g if log else g)
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


def _score(res: BatchResult, spec: DesignSpec, cases: int) -> tuple[np.ndarray, np.ndarray]:
    """Per candidate (rows of ``cases`` runs): (settling to minimise, fallback rank).

    A candidate counts only if every one of its runs is stable, settles within the
    horizon and meets the overshoot spec; its score is then its worst settling time.
    """
    ts, os_ = (x.reshape(-1, cases) for x in outcomes(res.metrics))
    # with a friction coefficient, a run that leaves the grip fails as one that overshoots
    within = grip_ok(res, spec).reshape(-1, cases).all(axis=1)
    ok = (os_.max(axis=1) <= spec.overshoot_percent) & within
    # the ranking when nothing meets the spec: fewest failed (unstable or unsettled) runs,
    # then the worst overshoot of the stable ones
    failed = (~np.isfinite(ts)).sum(axis=1)
    os_stable = np.where(np.isfinite(os_), os_, 0.0).max(axis=1)
    fallback = failed * 1e6 + np.minimum(os_stable, 1e5)
    return np.where(ok, ts.max(axis=1), np.inf), fallback


#: A nominal design whose robustness figures show fewer of the cases meeting the spec than
#: this share gets a :attr:`Design.robustness_note`: the 90th percentiles the summary
#: reports would then miss the spec.
ROBUST_NOTE_SHARE = 0.9

#: How near a design must come to the best settling time T* found at its speed to count as
#: near-equal when a schedule prefers continuity (:func:`_search` with ``prefer``): within
#: 1 % of T* (and never less than two output steps, the resolution of the settling time).
CONTINUITY_TOLERANCE = 0.01

#: Resolution of the continuity stage on the held axis (K_p): the bisection for the
#: nearest K_p that has a near-equal design stops at this width, in search-space units
#: (decades of K_p, 0.46 %).
CONTINUITY_RESOLUTION = 0.002

#: Grid levels of the re-tuning of the other axes (the lead time) at a held K_p: a full
#: grid, then grids of two cells of the last either way (the lead time to 0.3 ms).
RETUNE_LEVELS = 5


#: The search with a friction coefficient (:func:`_grip_search`), on the nonlinear plant
#: after the linear search: K_p over NONLINEAR_KP_RANGE times the linear design's
#: (NONLINEAR_KP_POINTS values, log-spaced), and for each K_p the shortest lead time that
#: meets the spec within the grip, bisected over [0, the linear design's + NONLINEAR_LEAD_EXTRA]
#: to NONLINEAR_LEAD_RESOLUTION; then once more on NONLINEAR_KP_POINTS values between the
#: best K_p's neighbours. For a fixed K_p, overshoot and saturation fall as the lead grows
#: and the settling time is shortest where the spec is just met (measured on the paper's
#: vehicle at μ 0.8, 20 m/s: lead 0.43, 0.44, 0.45, 0.46 s at K_p 0.4 give overshoot 4.3,
#: 2.1, 0.6, 0 % and settle in 1.80, 1.45, 1.11, 1.23 s), so bisection follows the ridge
#: of best designs, 1-2 ms wide in lead, which a grid as coarse as the linear search's
#: misses. The saturating tires move the best design to lower K_p and longer lead (at 20
#: m/s from K_p 0.70, τ 0.24 s to about 0.5 and 0.48 s), inside that box.
NONLINEAR_KP_POINTS = 7
#: Horizon margin [s] of the linear bound that screens out speeds where no controller can
#: settle the step within the run before the grip-aware bound is asked: the grip-aware
#: bound lies at most the LP's two 5 ms samples below it (1.644 against 1.650 s at 4 m/s).
SCREEN_MARGIN = 0.05
NONLINEAR_KP_RANGE = (1.0 / 6.0, 2.0)
NONLINEAR_LEAD_EXTRA = 0.6
NONLINEAR_LEAD_RESOLUTION = 1e-3


def _grip_search(
    struct: Structure, spec: DesignSpec, ka: float, params: LoopParams, x: np.ndarray, plant: Any
) -> tuple[np.ndarray, bool, int, float]:
    """The search on the nonlinear ``plant`` around the linear design ``x`` (see
    :data:`NONLINEAR_KP_POINTS`); its score counts the grip criterion (:func:`grip_ok`).

    Returns as :func:`_search`: (coordinates, whether any candidate met the spec, runs,
    the best score).
    """
    C = len(params)
    ref = Reference.step(spec.step)
    runs = 0
    seen_x: list[np.ndarray] = []
    seen_s: list[np.ndarray] = []
    seen_f: list[np.ndarray] = []

    def run(X: np.ndarray) -> np.ndarray:
        """Scores of the candidates X (M, d) over every case (the nominal first, as
        :func:`_search` does: only its survivors run the other cases)."""
        nonlocal runs
        g = struct.to_gains(X)

        def batch(P: LoopParams, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            c = len(P)
            res = simulate_batch(
                P.take(np.tile(np.arange(c), len(idx))),
                kp=np.repeat(g["kp"][idx], c),
                inner_gain=ka,
                yaw_rate_gain=np.repeat(g["yaw_rate_gain"][idx], c),
                controller=struct.controller,
                plant=plant,
                reference=ref,
                duration=spec.duration,
                step=spec.sim_step,
                band=spec.band,
            )
            return _score(res, spec, c)

        everyone = np.arange(len(X))
        score, fallback = batch(params.take(slice(0, 1)), everyone)
        runs += len(X)
        if C > 1:
            keep = np.flatnonzero(np.isfinite(score))
            if keep.size:
                score[keep], fallback[keep] = batch(params, keep)
                runs += C * keep.size
        seen_x.append(X)
        seen_s.append(score)
        seen_f.append(fallback)
        return score

    lo_kp, hi_kp = struct.axes[0][1], struct.axes[0][2]
    kp_lo = max(lo_kp, float(x[0]) * NONLINEAR_KP_RANGE[0])
    kp_hi = min(hi_kp, float(x[0]) * NONLINEAR_KP_RANGE[1])
    kps = np.geomspace(kp_lo, kp_hi, NONLINEAR_KP_POINTS)
    if len(struct.axes) == 1:
        # K_p alone: a log grid, then grids between the best one's neighbours
        for _ in range(4):
            sc = run(kps[:, None])
            j = int(np.argmin(np.where(np.isfinite(sc), sc, np.inf)))
            a, b = kps[max(j - 1, 0)], kps[min(j + 1, len(kps) - 1)]
            kps = np.geomspace(a, b, NONLINEAR_KP_POINTS)
    else:
        lead_hi = min(struct.axes[1][2], float(x[1]) + NONLINEAR_LEAD_EXTRA)
        lead_lo = struct.axes[1][1]
        for round_ in range(2):
            lo = np.full(len(kps), lead_lo)
            hi = np.full(len(kps), lead_hi)
            ok = np.isfinite(run(np.column_stack([kps, hi])))
            kps, lo, hi = kps[ok], lo[ok], hi[ok]
            while kps.size and float(np.max(hi - lo)) > NONLINEAR_LEAD_RESOLUTION:
                mid = 0.5 * (lo + hi)
                met = np.isfinite(run(np.column_stack([kps, mid])))
                hi = np.where(met, mid, hi)
                lo = np.where(met, lo, mid)
            if round_ == 1:
                break
            X = np.concatenate(seen_x)
            S = np.concatenate(seen_s)
            if not np.isfinite(S).any():
                break
            k0 = float(X[int(np.argmin(S)), 0])
            grid = np.geomspace(kp_lo, kp_hi, NONLINEAR_KP_POINTS)
            j = int(np.argmin(np.abs(np.log(grid / k0))))
            a, b = grid[max(j - 1, 0)], grid[min(j + 1, len(grid) - 1)]
            kps = np.geomspace(a, b, NONLINEAR_KP_POINTS + 2)[1:-1]
    X = np.concatenate(seen_x)
    S = np.concatenate(seen_s)
    F = np.concatenate(seen_f)
    if np.isfinite(S).any():
        top = float(S.min())
        tie = top + 2.0 * spec.sim_step  # within two output steps: a tie, as in _search
        pool = np.flatnonzero(np.less_equal(S, tie))
        gp = struct.to_gains(X[pool])
        k = int(pool[np.lexsort((gp["yaw_rate_gain"], gp["kp"]))[0]])
        return X[k], True, runs, top
    return X[int(np.argmin(F))], False, runs, math.inf


def _distances(struct: Structure, X: np.ndarray, prefer: np.ndarray) -> np.ndarray:
    """Distance of each row of X from ``prefer`` in search space, each axis scaled to [0, 1].

    On ``p-yawrate`` the axes are log10 K_p (over 4.3 decades) and the lead time
    τ = K_r / K_p (over 0-2 s).
    """
    box = _box(struct)
    width = box[:, 1] - box[:, 0]
    d = (np.array([_to_space(struct, x) for x in X]) - _to_space(struct, prefer)) / width
    return np.linalg.norm(d, axis=1)


def _search(
    struct: Structure,
    spec: DesignSpec,
    ka: float,
    params: LoopParams,
    levels: int = 4,
    prefer: np.ndarray | None = None,
    *,
    plant: Any = None,
    refine: int = 17,
    cells: float = 2.0,
) -> tuple[np.ndarray, bool, int, float]:
    """Best search coordinates over the cases in ``params`` (C runs per candidate).

    A coarse grid over the structure's box, then ``levels - 1`` grids of shrinking
    span (``cells`` cells of the last grid either way of the best point so far, at most
    ``refine`` points per axis). Among candidates whose settling times tie (within two
    output steps), the one with the smallest gains wins. The runs are on ``plant``
    (default ``spec.plant``).

    With ``prefer`` (search coordinates: a schedule passes the previous speed's
    gains) a continuity stage follows (:func:`_continue`): among the *near-equal*
    candidates — those that meet the spec and settle within
    :data:`CONTINUITY_TOLERANCE` of the best settling time T* found — the one that
    keeps ``prefer``'s K_p if one does, else the one whose K_p is nearest
    ``prefer``'s.

    Returns (coordinates, whether any candidate met the spec, runs simulated, the best
    settling time T* found [s], ``inf`` if none met the spec). When none does, the
    candidate with the fewest failed runs (unstable or unsettled), then the smallest
    worst overshoot, is returned, so that the caller can report how far the structure
    falls short.
    """
    C = len(params)
    ref = Reference.step(spec.step)
    best_x, best_s, best_fb = None, np.inf, np.inf
    center = span = None
    runs = 0
    points = struct.points
    seen_x: list[np.ndarray] = []
    seen_s: list[np.ndarray] = []

    def run(X: np.ndarray, P: LoopParams) -> tuple[np.ndarray, np.ndarray]:
        """Every candidate of X on every case of P: their scores."""
        nonlocal runs
        c = len(P)
        g = struct.to_gains(X)
        res = simulate_batch(
            P.take(np.tile(np.arange(c), len(X))),
            kp=np.repeat(g["kp"], c),
            inner_gain=ka,
            yaw_rate_gain=np.repeat(g["yaw_rate_gain"], c),
            controller=struct.controller,
            plant=spec.plant if plant is None else plant,
            reference=ref,
            duration=spec.duration,
            step=spec.sim_step,
            band=spec.band,
        )
        runs += c * len(X)
        return _score(res, spec, c)

    def evaluate(
        X: np.ndarray, *, all_if_none: bool = True
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(candidates kept, their scores over every case, fallback ranks)."""
        score, fallback = run(X, params.take(slice(0, 1)))
        if C > 1:
            # case 0 is the nominal vehicle: a candidate that fails it fails the worst case,
            # so only the survivors run every case (all of them if none survives, to find
            # the least bad)
            keep = np.flatnonzero(np.isfinite(score))
            if keep.size == 0 and all_if_none:
                keep = np.arange(len(X))
            X = X[keep]
            score, fallback = run(X, params) if keep.size else (score[keep], fallback[keep])
        seen_x.append(X)
        seen_s.append(score)
        return X, score, fallback

    for _ in range(levels):
        X, score, fallback = evaluate(_grid(struct, center, span, points))
        if np.isfinite(score).any():
            # settling times within two output steps are a tie (the grid resolves 1 ms);
            # among ties the gentlest gains win — smallest K_p, then K_r — so that designs
            # at neighbouring speeds come from the same part of the (often flat) optimum
            top = min(float(score.min()), best_s)
            tie = top + 2.0 * spec.sim_step
            pool = [X[k] for k in np.flatnonzero(score <= tie)]
            if best_x is not None and best_s <= tie:
                pool.append(best_x)
            gp = struct.to_gains(np.array(pool))
            k = int(np.lexsort((gp["yaw_rate_gain"], gp["kp"]))[0])
            best_x, best_s = pool[k], top
        elif not math.isfinite(best_s):
            j = int(np.argmin(fallback))
            if fallback[j] < best_fb:
                best_x, best_fb = X[j], float(fallback[j])
        if best_x is None:
            break  # nothing stable anywhere in the box
        # the next grid: a box around the best so far, `cells` cells of the last grid each way
        extent = (_box(struct) @ np.array([-1.0, 1.0])) if span is None else 2.0 * span
        span = cells * extent / np.maximum(np.array(points) - 1, 1)
        center = best_x
        points = tuple(min(p, refine) for p in struct.points)
    if best_x is None:
        return np.full(len(struct.axes), np.nan), False, runs, math.inf
    if prefer is not None and math.isfinite(best_s):
        best_x = _continue(
            struct,
            evaluate,
            np.concatenate(seen_x),
            np.concatenate(seen_s),
            best_s + max(2.0 * spec.sim_step, CONTINUITY_TOLERANCE * best_s),
            np.asarray(prefer, float),
            2.0 * spec.sim_step,
        )
    return best_x, math.isfinite(best_s), runs, best_s


def _continue(
    struct: Structure,
    evaluate: Callable[..., Any],
    seen_x: np.ndarray,
    seen_s: np.ndarray,
    limit: float,
    prefer: np.ndarray,
    tie: float,
) -> np.ndarray:
    """The near-equal candidate (score ≤ ``limit``) that continues ``prefer`` (see :func:`_search`).

    1. ``prefer`` itself, if it is near-equal.
    2. Else the first axis (K_p) is held and the others (the lead time) re-tuned by
       :func:`_retune`; the near-equal candidate nearest ``prefer`` on those axes.
    3. Else the K_p nearest ``prefer``'s that has a near-equal design, by bisection
       in search space (to :data:`CONTINUITY_RESOLUTION`) between ``prefer``'s K_p and
       that of the nearest near-equal candidate simulated so far (the best one at
       least); its re-tuned design.
    """
    _, s_p, _ = evaluate(prefer[None, :], all_if_none=False)
    if s_p.size and s_p[0] <= limit:
        return prefer  # the previous gains are still near-best here: keep them
    p_space = _to_space(struct, prefer)

    log0 = struct.axes[0][3]

    def at(x0: float) -> np.ndarray | None:
        """The near-equal design with x0 on axis 0 nearest prefer, if any."""
        X, sc = _retune(struct, evaluate, x0, prefer, tie)
        ok = sc <= limit
        if not ok.any():
            return None
        return X[ok][int(np.argmin(_distances(struct, X[ok], prefer)))]

    x = at(float(prefer[0]))
    if x is not None:
        return x
    ok = seen_s <= limit
    cand = seen_x[ok]
    c0 = np.array([_to_space(struct, c)[0] for c in cand])
    j = int(np.argmin(np.abs(c0 - p_space[0])))
    far, near = float(c0[j]), float(p_space[0])  # admissible, not admissible
    x = cand[j]
    while abs(far - near) > CONTINUITY_RESOLUTION:
        mid = 0.5 * (far + near)
        y = at(10.0**mid if log0 else mid)
        if y is None:
            near = mid
        else:
            far, x = mid, y
    return x


def _retune(
    struct: Structure, evaluate: Callable[..., Any], x0: float, prefer: np.ndarray, tie: float
) -> tuple[np.ndarray, np.ndarray]:
    """Candidates with axis 0 (K_p) held at ``x0`` and their scores.

    The other axes are searched as :func:`_search` does (a full grid, then grids of two
    cells of the last either way around the best, ties within ``tie`` going to the one
    nearest ``prefer``), for :data:`RETUNE_LEVELS` levels. The near-best set of a
    two-gain structure is a thin ridge (2-5 ms of lead time wide on the vehicles
    tried), which only the refined grids resolve.
    """
    d = len(struct.axes)
    box = _box(struct)
    if d == 1:
        X, sc, _ = evaluate(np.array([[x0]]), all_if_none=False)
        return X, sc
    points = (1, *(min(p, 17) for p in struct.points[1:]))
    center = np.concatenate(
        [
            [x0],
            [
                np.mean(10.0**b if ax[3] else b)
                for b, ax in zip(box[1:], struct.axes[1:], strict=True)
            ],
        ]
    )
    span = np.concatenate([[0.0], box[1:] @ np.array([-1.0, 1.0])])
    xs, ss = [], []
    for level in range(RETUNE_LEVELS):
        pts = (1, *struct.points[1:]) if level == 0 else points
        X, sc, _ = evaluate(_grid(struct, center, span, pts), all_if_none=False)
        X = X.copy()
        X[:, 0] = x0  # exactly the held value, not 10**log10 of it
        xs.append(X)
        ss.append(sc)
        if not np.isfinite(sc).any():
            break
        top = np.flatnonzero(sc <= sc.min() + tie)
        center = X[top[int(np.argmin(_distances(struct, X[top], prefer)))]]
        span = np.concatenate(
            [[0.0], 2.0 * (2.0 * span[1:]) / np.maximum(np.array(pts[1:]) - 1, 1)]
        )
    return np.concatenate(xs), np.concatenate(ss)


def design_at(
    setup: Setup,
    speed: float,
    *,
    structure: str = "p-yawrate",
    spec: DesignSpec | None = None,
    inner_gain: float | None = None,
    robust: bool = False,
    robust_cases: Any = None,
    bound: TimeOptimalBound | None = None,
    prefer: tuple[float, float] | None = None,
    deployed: Any = None,
) -> Design:
    """Design the outer loop for one speed (see the module docstring).

    Parameters
    ----------
    setup : Setup
    speed : float [m/s]
    structure : str
        A key of :data:`STRUCTURES`.
    spec : DesignSpec, optional
    inner_gain : float [V/rad], optional
        Default: critical damping of the inner loop.
    robust : bool
        Choose the gains for the worst of ``robust_cases`` instead of the nominal
        vehicle.
    robust_cases : robust.Cases, optional
        The uncertainty to evaluate (and, with ``robust``, design for); default
        :func:`~headingctl.design.robust.default_cases`. ``None`` with
        ``robust=False``: no robustness figures.
    bound : TimeOptimalBound, optional
        Reuse a bound computed already for this speed and spec.
    prefer : (kp, yaw_rate_gain), optional
        Prefer continuity with these gains (a schedule passes the previous speed's):
        among near-equal designs — within :data:`CONTINUITY_TOLERANCE` of the best
        settling time found — the one with this K_p (the lead time re-tuned), else the
        one with the K_p nearest it (to :data:`CONTINUITY_RESOLUTION`). By default,
        among designs within two output steps of the best, the smallest gains.
    deployed : robust.DeployedCheck, optional
        With ``robust``: verify the design over ``robust_cases`` with the digital
        controller as deployed (its rate, delay, quantised and noisy measurements); the
        search itself runs the continuous controller.

    Returns
    -------
    Design
    """
    spec = spec or DesignSpec()
    if structure not in STRUCTURES:
        raise ParameterError("structure", structure, f"one of {', '.join(STRUCTURES)}")
    ranges.SPEED.check("speed", speed)
    struct = STRUCTURES[structure]
    ka = resolve_inner_gain(setup, inner_gain=inner_gain)
    if robust and robust_cases is None:
        robust_cases = default_cases()
    if deployed is not None and not robust:
        raise ParameterError(
            "deployed", str(deployed), "None unless robust: it verifies a robust design"
        )
    mu = spec.friction
    nl_plant = None
    if mu is not None:
        from ..models.plants import PLANTS
        from .grip_bound import grip_bound

        setup = _with_friction(setup, mu)
        nl_plant = PLANTS["nonlinear"].for_setup(setup)
        if bound is None:
            # a step the linear tires cannot settle within the run (with a margin of
            # SCREEN_MARGIN for the two bounds' discretisations) the saturating ones cannot
            # either: the LP says so in 0.1 s, where IPOPT may take a minute to prove it
            horizon = spec.duration + SCREEN_MARGIN
            screen = setup_time_optimal_bound(
                setup,
                speed,
                step=spec.step,
                band=spec.band,
                horizon=horizon,
                dt=max(5e-3, horizon / MAX_SAMPLES),
            )
            bound = (
                grip_bound(
                    setup, speed, spec.step, friction=mu, band=spec.band, horizon=spec.duration
                )
                if screen.feasible
                else screen
            )
    elif bound is None:
        bound = setup_time_optimal_bound(
            setup, speed, step=spec.step, plant=spec.plant, band=spec.band, horizon=spec.duration
        )
    if not bound.feasible:
        raise ParameterError(
            "speed",
            speed,
            f"a speed at which a {math.degrees(spec.step):g}° "
            f"step can settle within the {spec.duration:g} s run at all (at "
            f"{speed:g} m/s not even a time-optimal controller can: the "
            "vehicle turns too slowly; lengthen the run)",
        )
    params = (
        robust_cases.params(setup, speed, design=True)
        if robust
        else LoopParams.from_setup(setup, np.array([float(speed)]))
    )
    px = None if prefer is None else struct.from_gains(float(prefer[0]), float(prefer[1]))
    # the search on the linear plant (the whole design without a friction coefficient)
    linear_spec = dataclasses.replace(spec, friction=None)
    x, found, runs, _ = _search(struct, linear_spec, ka, params, prefer=px)
    if np.any(np.isnan(x)):
        raise ParameterError(
            "structure",
            structure,
            f"a structure with a stable gain at {speed:g} m/s (none found in its search box)",
        )
    if nl_plant is not None:
        # ... refined on the nonlinear plant around the linear design, within the grip
        xn, found, nl_runs, _ = _grip_search(struct, spec, ka, params, x, nl_plant)
        runs += nl_runs
        if not np.any(np.isnan(xn)):
            x = xn
        else:
            found = False
    g = {k: float(v[0]) for k, v in struct.to_gains(x[None, :]).items()}
    note = ""
    ctrl = CONTROLLERS.resolve(struct.controller)(
        kp=g["kp"], inner_gain=ka, yaw_rate_gain=g["yaw_rate_gain"]
    )
    verified_plant = spec.plant if nl_plant is None else nl_plant.name
    result = simulate(
        Scenario(
            setup=setup,
            speed=float(speed),
            controller=ctrl,
            plant=verified_plant,
            reference=Reference.step(spec.step),
            duration=spec.duration,
            step=spec.sim_step,
        )
    )
    m = step_metrics(result, band=spec.band)
    # on the linear plant (no friction coefficient) the tires have no limit: grip_use is
    # then its estimate of the grip the run needs (the command line warns where that is
    # more than the tires have), and no axle saturates
    grip = grip_use(result)
    saturated = m.grip_saturated_fraction
    summary = None
    if robust_cases is not None:
        summary = evaluate(
            setup,
            speed,
            kp=g["kp"],
            yaw_rate_gain=g["yaw_rate_gain"],
            inner_gain=ka,
            spec=spec,
            cases=robust_cases,
            plant=nl_plant,
            deployed=deployed,
        )
    nominal_ok = bool(
        m.stable
        and m.settled
        and m.overshoot_percent is not None
        and m.overshoot_percent <= spec.overshoot_percent + 1e-9
    )
    within = mu is None or (m.stable and within_grip(m.peak_lateral_acceleration, saturated, mu))
    grip_words = (
        ""
        if mu is None
        else f" within the grip (μ {mu:g}: peak lateral acceleration ≤ μ g, no axle "
        f"saturated for more than {GRIP_SATURATED_SHARE:.0%} of the run)"
    )
    if robust:
        ok = found and summary is not None and summary.share_meeting_spec == 1.0
        if not ok:
            note = (
                f"no {structure} gains meet the {spec.overshoot_percent:g} % overshoot spec"
                f"{grip_words} over all {summary.cases if summary else 0} cases at "
                f"{speed:g} m/s (met in "
                f"{summary.share_meeting_spec if summary else 0:.0%}); these gains fail "
                "the fewest cases, with the smallest worst-case overshoot among the rest"
            )
            if deployed is not None and found:
                note = (
                    f"the {structure} gains found for the worst case on the continuous "
                    f"controller meet the {spec.overshoot_percent:g} % overshoot spec in "
                    f"{summary.share_meeting_spec if summary else 0:.0%} of the "
                    f"{summary.cases if summary else 0} cases at {speed:g} m/s with {deployed}"
                )
    else:
        ok = found and nominal_ok and within
        if not ok:
            note = (
                f"no {structure} gains meet the {spec.overshoot_percent:g} % overshoot spec"
                f"{grip_words} at {speed:g} m/s; these gains have the smallest overshoot "
                "found"
            )
    rnote = ""
    if not robust and summary is not None and summary.share_meeting_spec < ROBUST_NOTE_SHARE:
        rnote = robustness_note([(float(speed), summary.share_meeting_spec)], summary.cases)
    ts = m.settling_time if m.settled else None
    ratio = ts / bound.time if ts is not None and bound.time > 0 else None

    def finite(x: float) -> float | None:
        return float(x) if math.isfinite(x) else None

    return Design(
        speed=float(speed),
        structure=structure,
        kp=g["kp"],
        yaw_rate_gain=g["yaw_rate_gain"],
        inner_gain=ka,
        settling_time=ts,
        overshoot_percent=m.overshoot_percent,
        peak_steering_angle=m.peak_steering_angle,
        peak_steering_rate=m.peak_steering_rate,
        time_optimal_bound=bound.time,
        bound_ratio=ratio,
        meets_spec=bool(ok),
        note=note,
        robustness_note=rnote,
        robust=summary,
        robust_design=robust,
        candidates=runs,
        friction=mu,
        binding_limit=_binding(bound),
        verified_plant=verified_plant,
        peak_lateral_acceleration=finite(grip.peak_lateral_acceleration),
        peak_friction_use_front_axle=finite(grip.peak_friction_use_front_axle),
        peak_friction_use_rear_axle=finite(grip.peak_friction_use_rear_axle),
        friction_use_estimated=grip.estimated,
        grip_saturated_fraction=saturated,
        metrics=m,
        result=result,
        bound=bound,
        spec=spec,
    )


def _with_friction(setup: Setup, mu: float) -> Setup:
    """``setup`` with the road's μ replaced."""
    return dataclasses.replace(setup, tires=dataclasses.replace(setup.tires, friction=mu))


def _binding(bound: Any) -> str:
    """The limit that holds the time-optimal bound back: steering rate, steering angle or
    grip.

    The grip-aware bound says so itself (:attr:`GripBound.binding`, the largest
    elasticity). The linear bound has two limits only: the angle binds where its
    trajectory reaches :data:`~.grip_bound.AT_LIMIT` of δ_max, else the rate does.
    """
    from .grip_bound import AT_LIMIT, GripBound

    if isinstance(bound, GripBound):
        return bound.binding
    peak = float(np.max(np.abs(bound.steering_angle))) if bound.feasible else 0.0
    return "steering angle" if peak >= AT_LIMIT * bound.steering_limit else "steering rate"


def robustness_note(shares: Sequence[tuple[float, float]], cases: int) -> str:
    """The note for nominal designs that meet the spec in few robustness cases.

    Parameters
    ----------
    shares : sequence of (speed [m/s], share of cases meeting the spec [-])
        Those below :data:`ROBUST_NOTE_SHARE`.
    cases : int
        Cases per speed.

    Returns
    -------
    str
        One sentence for all of them, e.g. "at 4 and 10 m/s the nominal design meets
        the spec in only 46 % and 45 % of the 217 robustness cases ...".
    """

    def words(items: Sequence[str]) -> str:
        return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]

    v = words([f"{x:g}" for x, _ in shares])
    pct = words([f"{100 * y:.0f} %" for _, y in shares])
    return (
        f"at {v} m/s the nominal design meets the spec in only {pct} of the {cases} "
        f"robustness cases (below {100 * ROBUST_NOTE_SHARE:.0f} %: the 90th-percentile "
        "case misses it); --robust chooses the gains for the worst case"
    )


def combined_robustness_note(designs: Sequence[Design]) -> str:
    """One :func:`robustness_note` for every design of ``designs`` that has one, or ""."""
    low = [d for d in designs if d.robustness_note and d.robust is not None]
    if not low:
        return ""
    return robustness_note(
        [(d.speed, d.robust.share_meeting_spec) for d in low], low[0].robust.cases
    )


def design(setup: Setup, speeds: Sequence[float], **kw: Any) -> tuple[Design, ...]:
    """:func:`design_at` for each speed, in order."""
    if len(speeds) == 0:
        raise ParameterError("speeds", list(speeds), "at least one speed")
    return tuple(design_at(setup, float(v), **kw) for v in speeds)

"""Robustness to uncertain vehicle parameters: corner cases and a seeded Monte Carlo.

The paper puts Hewson's stiffness estimate within about 30 %; mass and yaw inertia
are known better. A :class:`Cases` set scales the front and rear axle cornering
stiffnesses, the mass and the yaw inertia independently, by factors drawn from
[1 − r, 1 + r]: the nominal vehicle, all 2^4 corners of that box, and seeded
uniform samples inside it.
Corners matter because the worst case of a saturated loop is usually at one; the
samples give percentiles and the share of cases that meet the spec.

With a friction range [μ_lo, μ_hi] (``friction_range``, the CLI's ``--friction-range``)
the road's grip is a fifth uncertain field: the corners take both ends (2^5 of them),
the samples a uniform μ in the range, and the nominal case keeps the design's μ. It
matters only on the nonlinear plant, where the tires saturate at μ F_z.

The cases are run on the continuous controller, or — with a :class:`DeployedCheck`
(``design --robust --sample-rate HZ --delay-samples N`` …) — on the digital controller as
deployed: at its sample rate, with a computation delay, quantised and noisy measurements
(:class:`~headingctl.control.deployment.Deployment`; case i's noise seeded by
:func:`~headingctl.control.deployment.scenario_seed` (seed, i)), each case as
:func:`~headingctl.sim.simulate_deployed` runs it.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import ranges
from ..control.deployment import Deployment
from ..errors import HeadingctlError, ParameterError
from ..models.plants import PLANTS
from ..params import AGREEMENT_RTOL, LoopParams, Setup
from ..ranges import Range, RangeError
from ..sim.batch import simulate_batch
from ..sim.reference import Reference
from .spec import DesignSpec, RobustSummary, within_grip

__all__ = [
    "FIELDS",
    "Cases",
    "DeployedCheck",
    "cases_from_fit",
    "default_cases",
    "evaluate",
    "grip_ok",
    "outcomes",
]

#: A relative uncertainty r (factors 1 ± r), and a count of samples or a seed.
_HALF_WIDTH = Range("-", ge=0.0, lt=1.0, label="a relative uncertainty")
_COUNT = Range("-", ge=0, le=10**6, integer=True)

#: The uncertain fields, in the order of :attr:`Cases.factors` columns.
FIELDS = ("cornering_stiffness_front_axle", "cornering_stiffness_rear_axle", "mass", "yaw_inertia")


@dataclass(frozen=True, slots=True, kw_only=True)
class Cases:
    """Relative uncertainty of each field and the sampling that covers it.

    Attributes
    ----------
    front_stiffness, rear_stiffness, mass, yaw_inertia : float [-]
        Half-widths r of the uniform factors 1 ± r (0.30, 0.30, 0.10, 0.10).
    samples : int
        Seeded samples evaluated besides the 16 corners (default 200).
    design_samples : int
        Samples (besides the corners) each candidate of a robust design runs (32).
    seed : int
    friction_range : (float, float) or None [-]
        (μ_lo, μ_hi), μ_lo ≤ μ_hi, both in :data:`headingctl.ranges.FRICTION`: the road's
        grip as an uncertain field (see the module notes); ``None``: μ is the design's
        in every case.
    source : str
        Where the half-widths come from (``"default"``, or a fit's JSON file:
        :func:`cases_from_fit`).
    """

    front_stiffness: float = 0.30
    rear_stiffness: float = 0.30
    mass: float = 0.10
    yaw_inertia: float = 0.10
    samples: int = 200
    design_samples: int = 32
    seed: int = 0
    friction_range: tuple[float, float] | None = None
    source: str = "default"

    def __post_init__(self) -> None:
        for name in ("front_stiffness", "rear_stiffness", "mass", "yaw_inertia"):
            _HALF_WIDTH.check(f"Cases.{name}", getattr(self, name))
        for name in ("samples", "design_samples", "seed"):
            _COUNT.check(f"Cases.{name}", getattr(self, name))
        fr = self.friction_range
        if fr is not None:
            if not isinstance(fr, tuple) or len(fr) != 2:
                raise ParameterError("Cases.friction_range", fr, "a pair (lo, hi) or None")
            lo = ranges.FRICTION.check("Cases.friction_range[0]", fr[0])
            ranges.FRICTION.with_bounds(ge=lo).check(
                "Cases.friction_range[1]", fr[1], note="lo <= hi"
            )

    @property
    def half_widths(self) -> np.ndarray:
        """r per field of :data:`FIELDS`."""
        return np.array([self.front_stiffness, self.rear_stiffness, self.mass, self.yaw_inertia])

    def factors(self, *, design: bool = False) -> np.ndarray:
        """Multipliers (C, 4): the nominal vehicle, the 16 corners, then the seeded samples."""
        r = self.half_widths
        corners = np.array(list(itertools.product((-1.0, 1.0), repeat=4))) * r + 1.0
        n = self.design_samples if design else self.samples
        u = np.random.default_rng(self.seed).uniform(-1.0, 1.0, size=(n, 4))
        return np.vstack([np.ones((1, 4)), corners, 1.0 + u * r])

    def frictions(self, nominal: float, *, design: bool = False) -> np.ndarray | None:
        """μ per case (C,) with a friction range, in :meth:`params`' order; else ``None``.

        The nominal case has ``nominal``; each corner of the other fields meets both ends
        of the range; the samples draw μ uniformly in it (a stream of its own, so the
        other fields' draws are those without a friction range).
        """
        if self.friction_range is None:
            return None
        lo, hi = self.friction_range
        n = self.design_samples if design else self.samples
        u = np.random.default_rng([self.seed, 1]).uniform(0.0, 1.0, size=n)
        return np.concatenate(
            [[nominal], np.repeat([[lo, hi]], 16, axis=0).ravel(), lo + u * (hi - lo)]
        )

    def params(self, setup: Setup, speed: float, *, design: bool = False) -> LoopParams:
        """The cases at one speed as :class:`~headingctl.params.LoopParams`."""
        f = self.factors(design=design)
        mu = self.frictions(setup.tires.friction, design=design)
        if mu is not None:  # each corner twice, once at either end of the friction range
            f = np.vstack([f[:1], np.repeat(f[1:17], 2, axis=0), f[17:]])
        b = setup.bicycle
        extra = {} if mu is None else {"friction": mu}
        return LoopParams.from_setup(
            setup,
            np.full(len(f), float(speed)),
            **{k: getattr(b, k) * f[:, i] for i, k in enumerate(FIELDS)},
            **extra,
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class DeployedCheck:
    """Run the robustness cases on the digital controller as deployed.

    Attributes
    ----------
    sample_rate : float [Hz]
        The controller's rate (zero-order hold), in :data:`~headingctl.ranges.SAMPLE_RATE`.
    deployment : Deployment
        Its computation delay, quantised and noisy measurements (default: none, the
        ideal sampled controller); case i's noise is seeded by
        :func:`~headingctl.control.deployment.scenario_seed` (``deployment.seed``, i).
    """

    sample_rate: float
    deployment: Deployment = dataclasses.field(default_factory=Deployment)

    def __post_init__(self) -> None:
        ranges.SAMPLE_RATE.check("sample_rate", self.sample_rate)
        if not isinstance(self.deployment, Deployment):
            raise HeadingctlError(f"deployment = {self.deployment!r}: must be a Deployment")

    def describe(self) -> dict[str, Any]:
        """The ``inputs`` record (SI units)."""
        return {"sample_rate": self.sample_rate, "deployment": self.deployment.describe()}

    def __str__(self) -> str:
        effects = ", ".join(self.deployment.effects())
        how = f"deployed with {effects}" if effects else "ideal (no delay, quantisation or noise)"
        return f"the digital controller at {self.sample_rate:g} Hz, {how}"


def default_cases() -> Cases:
    """±30 % on each axle's cornering stiffness, ±10 % on mass and yaw inertia, seed 0."""
    return Cases()


#: A fit's field → the Cases half-width it sets.
_FITTED = {
    "cornering_stiffness_front_axle": "front_stiffness",
    "cornering_stiffness_rear_axle": "rear_stiffness",
}


def cases_from_fit(
    path: str | Path, setup: Setup, *, samples: int = 200, seed: int = 0, design_samples: int = 32
) -> Cases:
    """The uncertainty box of a fit (``headingctl fit --json``, or ``fit.json`` of ``--out``).

    Each fitted axle stiffness's 95 % interval [lo, hi] about its estimate C becomes the
    relative half-width r = max(C − lo, hi − C) / C of :class:`Cases` (the box then holds
    the whole interval); the mass and the yaw inertia, which a fit does not estimate, keep
    the default ±10 %.

    Parameters
    ----------
    path : path
        The fit's JSON document.
    setup : Setup
        The vehicle the design is for: its stiffnesses must be the fit's estimates (within
        0.5 %), so that the box is about the fitted vehicle (give the fit's ``vehicle.toml``).

    Raises
    ------
    HeadingctlError
        An unreadable or malformed file, a fit without a stiffness interval (not fitted, or
        not identifiable), a half-width of 100 % or more, or a vehicle other than the fit's.
    """
    from ..fileio import FileAccessError, read_text

    p = Path(path)
    lead = f"--uncertainty {p}"
    try:
        text = read_text(p, what="a fit's JSON file")
    except FileAccessError as e:
        raise HeadingctlError(f"{lead}: {e.reason or e}") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise HeadingctlError(f"{lead}: line {e.lineno}: malformed JSON ({e.msg})") from None
    est = doc.get("estimates") if isinstance(doc, dict) else None
    if not isinstance(est, dict):
        raise HeadingctlError(
            f"{lead}: no 'estimates' object: not the output of headingctl fit --json"
        )
    nominal = dict(zip(_FITTED, setup.axle_stiffness, strict=True))
    widths: dict[str, float] = {}
    for field, name in _FITTED.items():
        e: Any = est.get(field)
        if not isinstance(e, dict):
            raise HeadingctlError(
                f"{lead}: estimates.{field} is missing: the fit has no interval "
                "for it (fit the stiffness stage: --fit stiffness or all)"
            )
        value, lo, hi = e.get("value"), e.get("ci_low"), e.get("ci_high")
        numbers = all(
            isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
            for x in (value, lo, hi)
        )
        if not e.get("identifiable") or not numbers:
            why = f" ({e['reason']})" if e.get("reason") else ""
            raise HeadingctlError(
                f"{lead}: estimates.{field} has no interval: not identifiable"
                f"{why}; a robust design needs the fitted intervals (drop "
                "--uncertainty for the default ±30 %)"
            )
        if not (value > 0 and lo <= value <= hi):
            raise HeadingctlError(
                f"{lead}: estimates.{field} = {value!r} with interval "
                f"[{lo!r}, {hi!r}]: must be positive and inside its interval"
            )
        if abs(nominal[field] - value) > AGREEMENT_RTOL * value:
            raise HeadingctlError(
                f"{lead}: the fit's {field} is {value:.6g} N/rad, but the vehicle "
                f"({setup.source}) has {nominal[field]:.6g} N/rad: the box is about the fitted "
                "vehicle; give the fitted vehicle file (vehicle.toml of fit --out) as --vehicle"
            )
        widths[name] = max(value - lo, hi - value) / value
    try:
        return Cases(
            **widths, samples=samples, seed=seed, design_samples=design_samples, source=str(p)
        )
    except RangeError as e:
        raise HeadingctlError(
            f"{lead}: a fitted interval gives {e.field} = {e.value!r}: must be "
            f"{e.allowed} (an interval as wide as the estimate itself cannot "
            "be a box of factors 1 ± r)"
        ) from None


def outcomes(metrics: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(settling time, overshoot) per run of a batch, ``inf`` where a run fails.

    Settling is ``inf`` unless the run is stable and settles within the horizon;
    overshoot is ``inf`` for an unstable run and 0 where none is defined (no rise).
    """
    stable = metrics["stable"].astype(bool)
    ts = np.where(stable & metrics["settled"].astype(bool), metrics["settling_time"], np.inf)
    os_ = np.where(stable, np.nan_to_num(metrics["overshoot_percent"], nan=0.0), np.inf)
    return ts, os_


def grip_ok(res: Any, spec: DesignSpec) -> np.ndarray:
    """Bool (S,): each run of a batch stays within the road's grip (all true without
    ``spec.friction``).

    Within the grip: peak |a_y| ≤ μ g (to :data:`~.spec.GRIP_TOLERANCE`, μ each
    scenario's) and no axle saturated for more than :data:`~.spec.GRIP_SATURATED_SHARE`
    of the run. A batch on a linear plant has no grip figures (NaN): it fails.
    """
    m = res.metrics
    if spec.friction is None:
        return np.ones(len(res.params), dtype=bool)
    return within_grip(
        m["peak_lateral_acceleration"], m["grip_saturated_fraction"], res.params.friction
    )


def evaluate(
    setup: Setup,
    speed: float,
    *,
    kp: float,
    yaw_rate_gain: float,
    inner_gain: float,
    spec: DesignSpec,
    cases: Cases,
    plant: Any = None,
    deployed: DeployedCheck | None = None,
) -> RobustSummary:
    """Run one set of gains over all cases at one speed and summarise.

    ``deployed``: run the cases on the digital controller as deployed (default: the
    continuous controller).

    Returns
    -------
    RobustSummary
        Worst case, percentiles (50, 90, 99) of settling time and overshoot, and the
        share of cases that are stable, settle within the horizon and meet the
        overshoot spec (with ``spec.friction``: and stay within the grip, see
        :func:`grip_ok`).

    ``plant``: the plant to run (default ``spec.plant``; a design with a friction
    coefficient passes the nonlinear plant configured for its set-up).
    """

    params = cases.params(setup, speed)
    C = len(params)
    res = simulate_batch(
        params,
        kp=np.full(C, kp),
        inner_gain=inner_gain,
        yaw_rate_gain=np.full(C, yaw_rate_gain),
        plant=spec.plant if plant is None else plant,
        reference=Reference.step(spec.step),
        duration=spec.duration,
        step=spec.sim_step,
        band=spec.band,
        sample_rate=None if deployed is None else deployed.sample_rate,
        deployment=None if deployed is None else deployed.deployment,
    )
    stable = res.metrics["stable"].astype(bool)
    ts, os_ = outcomes(res.metrics)
    meets = np.isfinite(ts) & (os_ <= spec.overshoot_percent + 1e-9) & grip_ok(res, spec)

    def pct(x: np.ndarray) -> dict[str, float]:
        # "higher": an order statistic of the cases, so an inf (unsettled) case shows
        return {f"p{q}": float(np.percentile(x, q, method="higher")) for q in (50, 90, 99)}

    return RobustSummary(
        cases=C,
        worst_settling_time=float(ts.max()),
        worst_overshoot_percent=float(os_.max()),
        settling_percentiles=pct(ts),
        overshoot_percentiles=pct(os_),
        share_meeting_spec=float(meets.mean()),
        share_stable=float(stable.mean()),
        above_critical_speed=int(
            np.count_nonzero(
                params.speed >= PLANTS.resolve(plant or spec.plant).critical_speed(params)
            )
        ),
        seed=cases.seed,
    )

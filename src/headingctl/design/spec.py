"""What a design must achieve (:class:`DesignSpec`) and how a design fares over uncertain
parameters (:class:`RobustSummary`): the records the design search and the robustness
evaluation share."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .. import ranges
from ..control.loop import require_piecewise_linear
from ..models.plants import PLANTS
from ..ranges import Range
from ..sim.accumulators import GRIP_SATURATED
from ..units import DEG, GRAVITY

__all__ = [
    "GRIP_SATURATED_SHARE",
    "GRIP_TOLERANCE",
    "SATURATED_AT",
    "DesignSpec",
    "RobustSummary",
    "design_inputs",
    "finite_or_none",
    "within_grip",
]

#: Largest share of a verification run during which an axle may be saturated (its
#: |F_y| at :data:`SATURATED_AT` of μ F_z or above) for a design to meet the spec with a
#: friction coefficient: a controller may use the grip to its limit briefly, as the
#: time-optimal manoeuvre does, but not ride the limit, where a little less grip than
#: assumed spins the vehicle.
GRIP_SATURATED_SHARE = 0.05
#: An axle counts as saturated at this share of its grip μ F_z: the batch engine's and
#: :func:`~headingctl.analysis.step_metrics`' ``grip_saturated_fraction`` counts the output
#: samples where an axle is at it.
SATURATED_AT = GRIP_SATURATED
#: Relative tolerance of the check peak |a_y| ≤ μ g: rounding only. With saturating tires
#: at constant speed |a_y| = |F_yf cos δ + F_yr| / m ≤ μ (F_zf + F_zr) / m = μ g holds
#: exactly, so the check bites only for a tire model without a peak (``linear``).
GRIP_TOLERANCE = 1e-9


def within_grip(peak_lateral_acceleration: Any, grip_saturated_fraction: Any, friction: Any) -> Any:
    """The grip criterion of a design with a friction coefficient, per run.

    Parameters
    ----------
    peak_lateral_acceleration : float or ndarray [m/s^2]
        Peak |a_y| of each run (NaN or ``None``: no figure, the run fails).
    grip_saturated_fraction : float or ndarray [-]
        Share of each run with an axle at :data:`SATURATED_AT` of its grip or above.
    friction : float or ndarray [-]
        μ of each run.

    Returns
    -------
    bool or ndarray of bool
        Peak |a_y| ≤ μ g (to :data:`GRIP_TOLERANCE`) and the saturated share at most
        :data:`GRIP_SATURATED_SHARE`; false where a figure is missing (an unstable run,
        or a linear plant, whose tires have no grip figures).
    """
    import numpy as np

    def arr(x: Any) -> np.ndarray:
        return np.asarray(np.nan if x is None else x, float)

    ay, sat = arr(peak_lateral_acceleration), arr(grip_saturated_fraction)
    mu_g = np.asarray(friction, float) * GRAVITY
    with np.errstate(invalid="ignore"):
        ok = (ay <= mu_g * (1.0 + GRIP_TOLERANCE)) & (sat <= GRIP_SATURATED_SHARE)
    return bool(ok) if ok.ndim == 0 else ok


@dataclass(frozen=True, slots=True, kw_only=True)
class DesignSpec:
    """What a design must achieve, and how it is checked.

    Attributes
    ----------
    overshoot_percent : float [%]
        Largest overshoot allowed (default 2 %).
    band : float [-]
        Settling band as a fraction of the step (2 %).
    step : float [rad]
        Heading step the design is verified on (20°).
    duration : float [s]
        Simulated time of each candidate run. A run must settle within it.
    sim_step : float [s]
        Output resolution of the runs (1 ms), and so of the settling time.
    plant : {"dynamic", "kinematic"}
        The linear plant the search runs on (and, without ``friction``, the plant the
        design is verified on).
    friction : float or None [-]
        μ, the road's grip the design must stay within: every candidate kept is
        verified on the nonlinear single-track plant with the set-up's tire model at this
        μ, and meets the spec only if its peak lateral acceleration stays within μ g
        (:data:`GRIP_TOLERANCE`) and no axle is saturated for more than
        :data:`GRIP_SATURATED_SHARE` of the run; its bound is the grip-aware one
        (:func:`~headingctl.design.grip_bound.grip_bound`). ``None``: the linear plant
        only, no grip verification (the design as before the nonlinear plant).

    Each number is checked against its range (``_SPEC_RANGES``); ``sim_step`` is at
    most ``duration / 100``.
    """

    overshoot_percent: float = 2.0
    band: float = 0.02
    step: float = 20.0 * DEG
    duration: float = 5.0
    sim_step: float = 1e-3
    plant: str = "dynamic"
    friction: float | None = None

    def __post_init__(self) -> None:
        for name, rng in _SPEC_RANGES.items():
            rng.check(f"DesignSpec.{name}", getattr(self, name))
        if self.friction is not None:
            ranges.FRICTION.check("DesignSpec.friction", self.friction)
        PLANTS[self.plant]  # a registered plant (the error names the choices)
        # the batch engine the search runs on steps piecewise-linear plants only (for now)
        require_piecewise_linear(self.plant, "design")
        _SPEC_RANGES["sim_step"].with_bounds(le=self.duration / 100).check(
            "DesignSpec.sim_step", self.sim_step
        )  # at least 100 steps in a run


#: The ranges of DesignSpec's numbers (duration: the time-optimal bound takes at most
#: 2000 samples of 5 ms).
_SPEC_RANGES: dict[str, Range] = {
    "overshoot_percent": Range("%", gt=0.0, le=100.0),
    "band": Range("-", gt=0.0, le=0.5),
    "step": ranges.TARGET.with_bounds(lt=180.0),
    "duration": Range("s", gt=0.0, le=10.0),
    "sim_step": ranges.STEP.with_bounds(le=0.1),
}


@dataclass(frozen=True, slots=True, kw_only=True)
class RobustSummary:
    """How one set of gains fares over uncertain parameters (see :mod:`.robust`).

    Attributes
    ----------
    cases : int
        Number of parameter cases run (corners and seeded samples).
    worst_settling_time : float [s]
        ``inf`` if any case does not settle within the horizon.
    worst_overshoot_percent : float [%]
        ``inf`` if any case is unstable.
    settling_percentiles, overshoot_percentiles : dict of str to float
        50th, 90th and 99th percentiles ("p50" ...), unsettled runs counted as ``inf``.
    share_meeting_spec : float [-]
        Fraction of cases that are stable, settle, and meet the overshoot spec.
    share_stable : float [-]
    above_critical_speed : int
        Cases whose speed is at or above their own critical speed (oversteer).
    seed : int
    """

    cases: int
    worst_settling_time: float
    worst_overshoot_percent: float
    settling_percentiles: dict[str, float]
    overshoot_percentiles: dict[str, float]
    share_meeting_spec: float
    share_stable: float
    above_critical_speed: int
    seed: int

    def as_dict(self) -> dict[str, Any]:
        """The ``robust`` entry of ``design --json`` (``None`` for an infinite figure)."""
        return {
            "worst_settling_time": finite_or_none(self.worst_settling_time),
            "worst_overshoot_percent": finite_or_none(self.worst_overshoot_percent),
            "share_meeting_spec": self.share_meeting_spec,
            "cases": self.cases,
            "share_stable": self.share_stable,
            "settling_percentiles": {
                k: finite_or_none(v) for k, v in self.settling_percentiles.items()
            },
            "overshoot_percentiles": {
                k: finite_or_none(v) for k, v in self.overshoot_percentiles.items()
            },
            "above_critical_speed": self.above_critical_speed,
            "seed": self.seed,
        }


def finite_or_none(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def design_inputs(
    setup: Any,
    spec: Any,
    cases: Any,
    ka: float,
    structure: str,
    robust: bool,
    rule: str,
    deployed: Any = None,
) -> dict[str, Any]:
    """The ``inputs`` record of ``design --json`` (and of ``POST /design``): the vehicle, the
    spec (with the friction coefficient the designs stay within, ``None`` for the linear
    plant only, and the grip criterion), the inner gain and its rule, the uncertainty box,
    what the robustness cases ran on (``deployed``: a
    :class:`~headingctl.design.robust.DeployedCheck`, None for the continuous controller) and
    the package version."""
    from .. import __version__
    from ..units import DEG

    return {
        "vehicle": setup.source,
        "structure": structure,
        "robust": robust,
        "overshoot_percent": spec.overshoot_percent,
        "band": spec.band,
        "step_deg": spec.step / DEG,
        "duration": spec.duration,
        "plant": spec.plant,
        "friction": spec.friction,
        "tire_model": setup.tires.model.name,
        "verified_plant": spec.plant if spec.friction is None else "nonlinear",
        "grip_saturated_share": GRIP_SATURATED_SHARE,
        "saturated_at": SATURATED_AT,
        "inner_gain": ka,
        "inner_gain_rule": rule,
        "uncertainty": {
            "front_stiffness": cases.front_stiffness,
            "rear_stiffness": cases.rear_stiffness,
            "mass": cases.mass,
            "yaw_inertia": cases.yaw_inertia,
            "samples": cases.samples,
            "seed": cases.seed,
            "source": cases.source,
            "friction_range": None if cases.friction_range is None else list(cases.friction_range),
        },
        "robust_verification": None if deployed is None else deployed.describe(),
        "version": __version__,
    }

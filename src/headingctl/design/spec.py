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
from ..units import DEG

__all__ = ["DesignSpec", "RobustSummary", "design_inputs", "finite_or_none"]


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

    Each number is checked against its range (``_SPEC_RANGES``); ``sim_step`` is at
    most ``duration / 100``.
    """

    overshoot_percent: float = 2.0
    band: float = 0.02
    step: float = 20.0 * DEG
    duration: float = 5.0
    sim_step: float = 1e-3
    plant: str = "dynamic"

    def __post_init__(self) -> None:
        for name, rng in _SPEC_RANGES.items():
            rng.check(f"DesignSpec.{name}", getattr(self, name))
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
    spec, the inner gain and its rule, the uncertainty box, what the robustness cases ran on
    (``deployed``: a :class:`~headingctl.design.robust.DeployedCheck`, None for the
    continuous controller) and the package version."""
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
        },
        "robust_verification": None if deployed is None else deployed.describe(),
        "version": __version__,
    }

"""How much of the road's grip a run uses, per axle: |F_y| / (μ F_z).

A plant with saturating tires (the nonlinear single-track) gives its axle forces and
loads as signals; its friction use never exceeds 1. A linear plant's tires have no
limit, so a run on it may need forces no road gives: :func:`grip_use` estimates them
from the linear model and :func:`warn_grip` says so (one
:class:`~headingctl.errors.GripWarning`) when they exceed μ F_z on an axle.

The linear model's forces: for a plant with tire slip (a ``lateral_velocity`` state:
the dynamic bicycle), F_yf = C_f α_f and F_yr = C_r α_r with the linear slip angles
α_f = δ − (v_y + l_f r) / V and α_r = −(v_y − l_r r) / V (paper eqs. (8)-(11)); for a
plant without (the kinematic bicycle), the tires carry the lateral acceleration in
proportion to the static axle loads, F_yf = m a_y l_r / l, F_yr = m a_y l_f / l (so
both axles use |a_y| / (μ g)). The normal loads are the static ones, m g l_r / l and
m g l_f / l: a linear plant runs at one speed.
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..errors import GripWarning
from ..models.plants import PLANTS
from ..units import GRAVITY

__all__ = ["AXLES", "GripUse", "grip_use", "run_record", "warn_grip"]

#: The axles, as they appear in field names.
AXLES = ("front", "rear")


@dataclass(frozen=True, slots=True, kw_only=True)
class GripUse:
    """Peak friction use of one run, per axle.

    Attributes
    ----------
    friction : float [-]
        μ of the run's set-up.
    peak_friction_use_front_axle, peak_friction_use_rear_axle : float [-]
        Largest |F_y| / (μ F_z) over the run; above 1 the run needs more grip than the
        road gives (possible only on a linear plant).
    peak_lateral_force_front_axle, peak_lateral_force_rear_axle : float [N]
        |F_y| where the friction use peaks.
    grip_limit_front_axle, grip_limit_rear_axle : float [N]
        μ F_z there.
    peak_lateral_acceleration : float [m/s^2]
    estimated : bool
        The forces are the linear model's estimate (a linear plant), not the plant's.
    """

    friction: float
    peak_friction_use_front_axle: float
    peak_friction_use_rear_axle: float
    peak_lateral_force_front_axle: float
    peak_lateral_force_rear_axle: float
    grip_limit_front_axle: float
    grip_limit_rear_axle: float
    peak_lateral_acceleration: float
    estimated: bool

    @property
    def exceeded(self) -> tuple[str, ...]:
        """The axles whose peak friction use is above 1."""
        return tuple(a for a in AXLES if getattr(self, f"peak_friction_use_{a}_axle") > 1.0)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def _peak(use: np.ndarray, force: np.ndarray, limit: np.ndarray) -> tuple[float, float, float]:
    """(peak use, |F_y| and μ F_z there) over the finite samples (a diverged run has others)."""
    ok = np.isfinite(use) & np.isfinite(force)
    if not ok.any():
        return float("nan"), float("nan"), float("nan")
    k = int(np.flatnonzero(ok)[np.argmax(use[ok])])
    return float(use[k]), float(abs(force[k])), float(np.broadcast_to(limit, use.shape)[k])


def grip_use(result: Any, setup: Any = None) -> GripUse:
    """Peak friction use per axle of a :class:`~headingctl.sim.SimulationResult`.

    Parameters
    ----------
    result : SimulationResult
    setup : Setup, optional
        The vehicle and μ (default: the run's own, ``result.scenario.setup``).

    Examples
    --------
    >>> from headingctl.paper import paper_setup
    >>> from headingctl.control import CascadedP, inner_gain_critical
    >>> from headingctl.sim import Scenario, simulate
    >>> s = paper_setup()
    >>> c = CascadedP(kp=0.705, inner_gain=inner_gain_critical(s.actuator), yaw_rate_gain=0.17)
    >>> g = grip_use(simulate(Scenario(setup=s, speed=20.0, controller=c)))
    >>> g.exceeded, round(g.peak_friction_use_front_axle, 2)   # today's 20 m/s design
    (('front', 'rear'), 1.74)
    """
    s = result.scenario
    setup = s.setup if setup is None else setup
    mu = float(setup.tires.friction)
    ay = np.asarray(result.lateral_acceleration, dtype=float)
    fin = ay[np.isfinite(ay)]
    peak_ay = float(np.max(np.abs(fin))) if fin.size else float("nan")
    if result.friction_use_front_axle is not None:
        front = _peak(
            result.friction_use_front_axle,
            result.lateral_force_front_axle,
            mu * result.normal_load_front_axle,
        )
        rear = _peak(
            result.friction_use_rear_axle,
            result.lateral_force_rear_axle,
            mu * result.normal_load_rear_axle,
        )
        estimated = False
    else:
        b = setup.bicycle
        lf, lr = b.lf, b.lr
        l = lf + lr
        fzf, fzr = b.mass * GRAVITY * lr / l, b.mass * GRAVITY * lf / l
        if "lateral_velocity" in PLANTS.resolve(s.plant).states:
            V = float(s.speed)
            vy, r, d = result.lateral_velocity, result.yaw_rate, result.steering_angle
            fyf = b.cornering_stiffness_front_axle * (d - (vy + lf * r) / V)  # C_f α_f
            fyr = b.cornering_stiffness_rear_axle * (-(vy - lr * r) / V)  # C_r α_r
        else:
            fyf, fyr = b.mass * ay * lr / l, b.mass * ay * lf / l
        front = _peak(np.abs(fyf) / (mu * fzf), fyf, np.array(mu * fzf))
        rear = _peak(np.abs(fyr) / (mu * fzr), fyr, np.array(mu * fzr))
        estimated = True
    return GripUse(
        friction=mu,
        peak_friction_use_front_axle=front[0],
        peak_friction_use_rear_axle=rear[0],
        peak_lateral_force_front_axle=front[1],
        peak_lateral_force_rear_axle=rear[1],
        grip_limit_front_axle=front[2],
        grip_limit_rear_axle=rear[2],
        peak_lateral_acceleration=peak_ay,
        estimated=estimated,
    )


def _kn(x: float) -> str:
    return f"{x / 1e3:.3g} kN"


def warn_grip(
    result: Any,
    setup: Any = None,
    *,
    stacklevel: int = 2,
    hint: str = "try --plant nonlinear",
    what: str = "",
) -> GripUse:
    """:func:`grip_use`, with one :class:`GripWarning` if a linear plant's run exceeds the grip.

    The warning names the axles over the limit, their peak force and μ F_z, e.g. "the
    linear dynamic plant needs 13.9 m/s² of lateral acceleration; the front axle's peak
    lateral force 6.67 kN exceeds μ F_z = 2.8 kN (μ 0.9); …". ``hint`` ends it (what to do
    instead) and ``what`` names the run (e.g. "the 20 m/s design: ").
    """
    g = grip_use(result, setup)
    over = g.exceeded
    if g.estimated and over:
        parts = []
        for k, a in enumerate(over):
            force = _kn(getattr(g, f"peak_lateral_force_{a}_axle"))
            limit = _kn(getattr(g, f"grip_limit_{a}_axle"))
            parts.append(
                f"the {a} axle's peak lateral force {force} exceeds μ F_z = {limit}"
                if k == 0
                else f"the {a} axle's {force} exceeds {limit}"
            )
        warnings.warn(
            f"{what}the linear {result.scenario.plant} plant needs "
            f"{g.peak_lateral_acceleration:.3g} m/s² of lateral acceleration; "
            + " and ".join(parts)
            + f" (μ {g.friction:.2f}); the run is not physically "
            f"possible on this road — {hint}",
            GripWarning,
            stacklevel=stacklevel + 1,
        )
    return g


def run_record(result: Any, metrics: Any, use: GripUse | None = None) -> dict[str, Any]:
    """One run as ``simulate --json`` prints it (and ``POST /simulate`` answers): the plant,
    the actuator, the step metrics and the peak friction use per axle (the linear model's
    estimate where ``friction_use_estimated``).

    ``use`` is the run's :func:`grip_use` if the caller has it (e.g. from :func:`warn_grip`).
    """
    g = grip_use(result) if use is None else use
    return {
        "plant": result.scenario.plant,
        "actuator": result.scenario.actuator,
        **metrics.as_dict(),
        "peak_friction_use_front_axle": g.peak_friction_use_front_axle,
        "peak_friction_use_rear_axle": g.peak_friction_use_rear_axle,
        "friction_use_estimated": g.estimated,
    }

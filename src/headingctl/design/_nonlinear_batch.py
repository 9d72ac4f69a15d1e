"""TEMPORARY: the batch engine for design, with plants that have nonlinear derivatives.

*Delete at merge* with the batch engine's nonlinear backend, and import
:func:`headingctl.sim.batch.simulate_batch` again where this module's is imported
(:mod:`.search`, :mod:`.robust`).

Until the batch engine steps a plant with ``derivatives`` (the nonlinear single-track),
:func:`simulate_batch` runs such a batch as a loop of single-scenario runs
(:func:`headingctl.sim.simulate`, the nonlinear engine), one per scenario, and returns a
record with the batch's metric names — :data:`~headingctl.sim.batch.METRIC_NAMES` and the
grip metrics the batch engine is gaining (``peak_friction_use_front_axle``,
``peak_friction_use_rear_axle``, ``grip_saturated_fraction``) — so the design code is
written against the batch engine's interface. It is slow (about 0.1-0.2 s per 5 s
scenario) but exact: each scenario is the single run itself. A piecewise-linear plant goes
to the batch engine unchanged (the grip metrics NaN, as the batch engine will give them).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..analysis.metrics import step_metrics
from ..control import CONTROLLERS
from ..errors import CriticalSpeedWarning
from ..models.plants import PLANTS
from ..params import Actuator, LoopParams, Setup, Tires, Vehicle
from ..sim.batch import METRIC_NAMES
from ..sim.batch import simulate_batch as _batch
from ..sim.engine import Scenario, simulate
from ..sim.reference import Reference

__all__ = ["GRIP_METRICS", "simulate_batch"]

#: The grip metrics of a batch on a plant with saturating tires (NaN on the linear plants).
GRIP_METRICS = (
    "peak_friction_use_front_axle",
    "peak_friction_use_rear_axle",
    "grip_saturated_fraction",
)

#: An axle is saturated at this share of its grip μ F_z (as the batch engine counts it).
_SATURATED = 0.99


@dataclass(frozen=True, slots=True, kw_only=True)
class _Result:
    """BatchResult-like: ``metrics`` maps each metric name to an array (S,)."""

    metrics: dict[str, np.ndarray]
    params: LoopParams

    def __len__(self) -> int:
        return len(self.params)


def _stages(n: float) -> tuple[float, ...]:
    """Equal gear stages of product ``n``, each within a stage's range (at most 1000)."""
    k = max(1, math.ceil(math.log(n) / math.log(1000.0) - 1e-12)) if n > 1.0 else 1
    return (n ** (1.0 / k),) * k


def _row_setup(p: LoopParams, i: int, tire: Any) -> Setup:
    """A set-up whose :meth:`LoopParams.from_setup` is scenario ``i`` of ``p``."""
    g = {f: float(getattr(p, f)[i]) for f in LoopParams.__dataclass_fields__}
    setup = Setup(
        vehicle=Vehicle(
            mass=g["mass"],
            yaw_inertia=g["yaw_inertia"],
            lf=g["lf"],
            lr=g["lr"],
            cg_height=g["cg_height"] or None,
        ),
        tires=Tires(
            method="given",
            front_axle=g["cornering_stiffness_front_axle"],
            rear_axle=g["cornering_stiffness_rear_axle"],
            model=tire,
            friction=g["friction"],
        ),
        actuator=Actuator(
            resistance=g["resistance"],
            inductance=g["inductance"],
            torque_constant=g["torque_constant"],
            back_emf_constant=g["back_emf_constant"],
            rotor_inertia=g["rotor_inertia"],
            viscous_friction=g["viscous_friction"],
            gear_ratios=_stages(g["gear_ratio"]),
            voltage_limit=g["voltage_limit"],
            steering_limit=g["steering_limit"],
        ),
        source="design batch scenario",
    )
    back = LoopParams.from_setup(setup, g["speed"])
    for f, v in g.items():  # the set-up gives the scenario back (to rounding)
        assert np.isclose(getattr(back, f)[0], v, rtol=1e-12, atol=0.0), f
    return setup


def simulate_batch(
    params: LoopParams,
    *,
    kp: Any,
    inner_gain: Any,
    yaw_rate_gain: Any = 0.0,
    controller: str = "cascaded-p",
    plant: Any = "dynamic",
    reference: Reference | None = None,
    duration: float = 5.0,
    step: float = 1e-3,
    band: float = 0.02,
    **kw: Any,
) -> Any:
    """:func:`headingctl.sim.batch.simulate_batch`, also for a plant with ``derivatives``."""
    pl = PLANTS.resolve(plant)
    if getattr(pl, "derivatives", None) is None:
        res = _batch(
            params,
            kp=kp,
            inner_gain=inner_gain,
            yaw_rate_gain=yaw_rate_gain,
            controller=controller,
            plant=plant,
            reference=reference,
            duration=duration,
            step=step,
            band=band,
            **kw,
        )
        nan = np.full(len(params), np.nan)
        return _Result(
            metrics={**dict(res.metrics), **dict.fromkeys(GRIP_METRICS, nan)}, params=params
        )
    S = len(params)
    kind = CONTROLLERS.resolve(controller)
    g = {
        k: np.broadcast_to(np.asarray(v, float), (S,))
        for k, v in {"kp": kp, "inner_gain": inner_gain, "yaw_rate_gain": yaw_rate_gain}.items()
    }
    ref = reference if reference is not None else Reference.step(np.deg2rad(20.0))
    cols: dict[str, list[Any]] = {k: [] for k in (*METRIC_NAMES, *GRIP_METRICS)}
    for i in range(S):
        with warnings.catch_warnings():
            # as the batch engine: a case above its critical speed is flagged by its metrics
            warnings.simplefilter("ignore", CriticalSpeedWarning)
            r = simulate(
                Scenario(
                    setup=_row_setup(params, i, pl.tire),
                    speed=float(params.speed[i]),
                    controller=kind(**{k: float(v[i]) for k, v in g.items()}),
                    plant=pl.name,
                    reference=ref,
                    duration=duration,
                    step=step,
                    **kw,
                )
            )
        m = step_metrics(r, band=band)
        for k in METRIC_NAMES:
            v = r.switches if k == "switches" else getattr(m, k)
            cols[k].append(np.nan if v is None else v)
        uf, ur = r.friction_use_front_axle, r.friction_use_rear_axle
        with np.errstate(invalid="ignore"):
            cols["peak_friction_use_front_axle"].append(
                float(np.nanmax(uf)) if m.stable else np.nan
            )
            cols["peak_friction_use_rear_axle"].append(float(np.nanmax(ur)) if m.stable else np.nan)
            cols["grip_saturated_fraction"].append(
                float(np.mean((uf >= _SATURATED) | (ur >= _SATURATED))) if m.stable else np.nan
            )
    metrics = {}
    for k, v in cols.items():
        dtype = object if k == "reason" else bool if k in ("stable", "settled") else float
        metrics[k] = np.array(v, dtype=dtype)
    return _Result(metrics=metrics, params=params)

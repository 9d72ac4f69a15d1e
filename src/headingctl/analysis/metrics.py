"""Step-response metrics computed from a simulation result (never by re-simulating).

Conventions
-----------
``convention="target"`` (default)
    Everything is measured against the commanded step: y₀ = the initial
    heading, y_f = the reference's final value, Δ = y_f − y₀. Rise time is
    the time from 10 % to 90 % of Δ; settling time is the last instant the
    heading is outside y_f ± 2 % |Δ| (so a steady-state error larger than
    the band means *not settled*); overshoot is (max y − y_f)/|Δ| in
    percent, in the direction of the step.
``convention="matlab"``
    As MATLAB's ``stepinfo`` on data: the same definitions, but around the
    last sample's value instead of the reference (y_f = y(t_end)), so a
    steady offset does not stop the response from "settling".

Crossing instants are interpolated linearly between samples (as MATLAB
does); python-control's ``step_info`` takes the sample at or after the
crossing, so the two agree to one step.

Every figure is defined once, in :mod:`headingctl.sim.accumulators`: this module
computes a run's accumulators from its signals (:func:`~headingctl.sim.accumulators.evaluate`)
and finalises them as the batch engine does (:func:`~headingctl.sim.accumulators.finalise`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Literal

import numpy as np

from ..errors import ParameterError
from ..numfmt import quantity, summary
from ..sim.accumulators import (
    FIGURE_NAMES,
    GRIP_SATURATED,
    NOT_SETTLED_TEXT,
    evaluate,
    finalise,
    step_figures,
)
from ..sim.engine import SimulationResult
from ..units import DEG

__all__ = [
    "StepCharacteristics",
    "StepMetrics",
    "run_accumulators",
    "step_characteristics",
    "step_metrics",
]

Convention = Literal["target", "matlab"]

# the accumulators of the fraction x alone (rise, settling, overshoot)
_STEP_ACCUMULATORS = ("rise_lo", "rise_hi", "peak_x", "last_out", "x_out", "x_next")


@dataclass(frozen=True, slots=True, kw_only=True)
class StepCharacteristics:
    """Rise, settling and overshoot of one step-like signal.

    Attributes
    ----------
    rise_time, settling_time : float or None [s]
        ``None`` when the level is never reached / the signal never settles.
    overshoot_percent : float or None [%]
        ``None`` when the reference ends where it started.
    peak, peak_time : float
        Largest excursion in the step's direction and when it occurs.
    final_value : float
        y_f used for the band.
    settled : bool
    reason : str
        Why not settled (empty when settled).
    """

    rise_time: float | None
    settling_time: float | None
    overshoot_percent: float | None
    peak: float
    peak_time: float
    final_value: float
    settled: bool
    reason: str


def _number(x: float) -> float | None:
    """A figure as a float, or None where it does not apply (NaN)."""
    return None if math.isnan(x) else float(x)


def _normalised(
    y: np.ndarray, *, final_value: float, initial_value: float, scale: float | None
) -> tuple[np.ndarray, float, bool]:
    """(x, x_f, is_step): y as a fraction of the step's size, in its direction."""
    step = final_value - initial_value
    size = abs(step) if scale is None else scale
    if not (math.isfinite(step) and math.isfinite(size)) or size <= 0:
        raise ParameterError("step size", size, "finite and non-zero")
    is_step = abs(step) > 1e-9 * size
    sign = 1.0 if step >= 0 else -1.0
    x = sign * (np.asarray(y, dtype=float) - initial_value) / size  # a step: 0 → |step|/size
    return x, sign * step / size, is_step


def step_characteristics(
    t: np.ndarray,
    y: np.ndarray,
    *,
    final_value: float,
    initial_value: float = 0.0,
    band: float = 0.02,
    rise_limits: tuple[float, float] = (0.1, 0.9),
    scale: float | None = None,
) -> StepCharacteristics:
    """Rise time, settling time and overshoot of ``y(t)`` for a step to ``final_value``.

    Parameters
    ----------
    t, y : ndarray
        Samples, t increasing.
    final_value, initial_value : float
        y_f and y₀; the band is y_f ± band·|y_f − y₀|.
    band : float
        Settling band as a fraction of the step (0.02: 2 %).
    rise_limits : (float, float)
        Fractions of the step between which the rise time is measured.
    scale : float, optional
        Size against which the band and overshoot are measured; default
        |y_f − y₀|. A reference that ends where it started (y_f = y₀) needs
        one (its largest excursion, say); its rise time and overshoot are None.

    Examples
    --------
    >>> t = np.linspace(0, 10, 10001)
    >>> c = step_characteristics(t, 1 - np.exp(-t), final_value=1.0)
    >>> round(c.rise_time, 3), round(c.settling_time, 3)   # ln 9, ln 50
    (2.197, 3.912)
    """
    if not 0 < band < 1:
        raise ParameterError("band", band, "a fraction in (0, 1)")
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    x, xf, is_step = _normalised(
        y, final_value=final_value, initial_value=initial_value, scale=scale
    )
    acc = evaluate(
        {"fraction": x, "outside_band": np.abs(x - xf) > band},
        time=t,
        xf=xf,
        is_step=is_step,
        names=_STEP_ACCUMULATORS,
        levels={"low": rise_limits[0], "high": rise_limits[1]},
    )
    rise, settling, overshoot = step_figures(
        {k: np.array([v]) for k, v in acc.items()}, h=0.0, xf=xf, band=band, is_step=is_step, time=t
    )
    k_peak = int(np.argmax(x)) if is_step else int(np.argmax(np.abs(x - xf)))
    settled = acc["last_out"] != x.size - 1
    reason = (
        "" if settled else NOT_SETTLED_TEXT.format(t[-1] - t[0], abs(x[-1] - xf) * 100, band * 100)
    )
    return StepCharacteristics(
        rise_time=_number(rise[0]),
        settling_time=_number(settling[0]) if settled else None,
        overshoot_percent=_number(overshoot[0]),
        peak=float(y[k_peak]),
        peak_time=float(t[k_peak]),
        final_value=float(final_value),
        settled=bool(settled),
        reason=reason,
    )


@dataclass(frozen=True, slots=True, kw_only=True)
class StepMetrics:
    """What a controls engineer reads off a heading step response (SI units).

    Attributes
    ----------
    rise_time, settling_time : float or None [s]
    overshoot_percent : float or None [%]
    steady_state_error : float or None [rad]
        θ_ref − θ at the end of the run (``None`` unless settled).
    peak_steering_angle : float [rad]
    peak_steering_rate : float or None [rad/s]
        ``None`` when the steering angle jumps (ideal actuator).
    peak_voltage : float or None [V]
    voltage_saturated_fraction : float or None [-]
        Share of the run with the voltage at its limit.
    steering_saturated_fraction : float [-]
        Share of the run with the steering command at its limit.
    peak_current : float or None [A]
    peak_lateral_acceleration : float [m/s^2]
    peak_friction_use_front_axle, peak_friction_use_rear_axle : float or None [-]
        The largest |F_y| / (μ F_z) of the axle over the run (1 is the grip limit);
        ``None`` for a linear plant (its tires have no limit).
    grip_saturated_fraction : float or None [-]
        Share of the run with an axle at 0.99 of its grip or more
        (:data:`~headingctl.sim.accumulators.GRIP_SATURATED`); ``None`` for a linear plant.
    iae : float or None [rad s]
        ∫ |θ_ref − θ| dt (trapezoidal on the output grid).
    stable, settled : bool
    reason : str
        Why a run is unstable or unsettled; empty otherwise.
    convention : str
        ``"target"`` or ``"matlab"`` (see the module docstring).
    band : float
        Settling band as a fraction of the step.
    """

    rise_time: float | None
    settling_time: float | None
    overshoot_percent: float | None
    steady_state_error: float | None
    peak_steering_angle: float | None
    peak_steering_rate: float | None
    peak_voltage: float | None
    voltage_saturated_fraction: float | None
    steering_saturated_fraction: float | None
    peak_current: float | None
    peak_lateral_acceleration: float | None
    peak_friction_use_front_axle: float | None
    peak_friction_use_rear_axle: float | None
    grip_saturated_fraction: float | None
    iae: float | None
    stable: bool
    settled: bool
    reason: str
    convention: str
    band: float

    def __repr__(self) -> str:
        def deg(x: float | None) -> float | None:
            return None if x is None else x / DEG

        state = (
            "stable, settled"
            if self.settled
            else f"{'stable' if self.stable else 'unstable'}, not settled: {self.reason}"
        )
        return summary(
            "StepMetrics",
            f"rise {quantity(self.rise_time, 's')}, settling {quantity(self.settling_time, 's')}"
            f", overshoot {quantity(self.overshoot_percent, '%', 3)}",
            f"peak steering {quantity(deg(self.peak_steering_angle), '°')}, peak voltage "
            f"{quantity(self.peak_voltage, 'V')}, peak a_y "
            f"{quantity(self.peak_lateral_acceleration, 'm/s^2')}",
            state,
        )

    def as_dict(self) -> dict[str, object]:
        """All fields under their names (the ``simulate --json`` keys)."""
        return asdict(self)


def _signals(result: SimulationResult) -> dict[str, np.ndarray]:
    """The signals of a run that the accumulators read (but the fraction and the band's)."""
    y, ref = result.heading, result.reference
    signals = {
        "error": ref - y,
        "heading": y,
        "steering_angle": result.steering_angle,
        "steering_rate": result.steering_rate,
        "lateral_acceleration": result.lateral_acceleration,
        "steering_limited": result.steering_limited,
    }
    if result.motor_voltage is not None:
        signals.update(
            motor_voltage=result.motor_voltage,
            motor_current=result.motor_current,
            voltage_limited=result.voltage_limited,
        )
    if result.friction_use_front_axle is not None:
        uf, ur = result.friction_use_front_axle, result.friction_use_rear_axle
        signals.update(
            friction_use_front_axle=uf,
            friction_use_rear_axle=ur,
            grip_saturated=np.maximum(uf, ur) >= GRIP_SATURATED,
        )
    return signals


def _accumulators(
    result: SimulationResult, *, band: float, final_value: float, size: float | None
) -> tuple[dict[str, float], float, float, bool]:
    """(the accumulators, x_f, |x − x_f| at the last sample, is_step) of a run, around
    ``final_value`` with the step's ``size`` (None: |final_value − y₀|)."""
    y = result.heading
    x, xf, is_step = _normalised(y, final_value=final_value, initial_value=float(y[0]), scale=size)
    # a diverging run's signals overflow; its figures are not reported
    with np.errstate(invalid="ignore", over="ignore"):
        acc = evaluate(
            {**_signals(result), "fraction": x, "outside_band": np.abs(x - xf) > band},
            time=result.time,
            xf=xf,
            is_step=is_step,
            switches=result.switches,
        )
    return acc, xf, abs(float(x[-1]) - xf), is_step


def run_accumulators(result: SimulationResult, *, band: float = 0.02) -> dict[str, float]:
    """The accumulators of one run (:data:`~headingctl.sim.accumulators.ACCUMULATORS`), in
    the ``target`` convention: what :func:`step_metrics` finalises, and what a batch
    backend that runs each scenario as a recorded run folds into its rows."""
    ref = result.reference
    scale = float(np.max(np.abs(ref - float(result.heading[0]))))
    return _accumulators(result, band=band, final_value=float(ref[-1]), size=scale)[0]


def step_metrics(
    result: SimulationResult, *, band: float = 0.02, convention: Convention = "target"
) -> StepMetrics:
    """Step metrics of a heading response.

    Parameters
    ----------
    result : SimulationResult
    band : float
        Settling band as a fraction of the step (default 2 %).
    convention : {"target", "matlab"}
        See the module docstring.

    Returns
    -------
    StepMetrics
        For an unstable run every figure is ``None`` and ``stable`` is False.
    """
    if convention not in ("target", "matlab"):
        raise ParameterError("convention", convention, 'one of "target", "matlab"')
    if not 0 < band < 1:
        raise ParameterError("band", band, "a fraction in (0, 1)")
    t, y, ref = result.time, result.heading, result.reference
    y0 = float(y[0])
    scale = float(np.max(np.abs(ref - y0)))  # > 0: a reference is never all zero
    motor = result.motor_voltage is not None
    grip = result.friction_use_front_axle is not None
    acc, xf, final, is_step = _accumulators(
        result, band=band, final_value=float(ref[-1]), size=scale
    )

    def figures() -> dict[str, np.ndarray]:
        n = t.size
        return finalise(
            {k: np.array([v]) for k, v in acc.items()},
            npts=n,
            h=result.step,
            scale=scale,
            band=band,
            xf=xf,
            is_step=is_step,
            ref_flat=bool(np.ptp(ref[n // 3 :]) == 0),
            motor=motor,
            jumps=result.steering_jumps,
            grip=grip,
            time=t,
            final_fraction=np.array([final]),
        )

    m = figures()
    if convention == "matlab" and m["stable"][0]:
        # the step's figures around the last sample (the rest is the same in both)
        acc, xf, final, is_step = _accumulators(
            result, band=band, final_value=float(y[-1]), size=None
        )
        m = figures()
    return StepMetrics(
        **{k: _number(m[k][0]) for k in FIGURE_NAMES},
        stable=bool(m["stable"][0]),
        settled=bool(m["settled"][0]),
        reason=str(m["reason"][0]),
        convention=convention,
        band=band,
    )

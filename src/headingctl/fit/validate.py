"""Validation of a fit: cross-validation, the understeer gradient from steady driving, plots.

Cross-validation
----------------
With two logs or more, each log is predicted by the model fitted on the others (leave one
log out): the vehicle's parameters are those of that fit, and only the log's own nuisance
(its initial states and sensor biases, which belong to the log and not to the vehicle) is
estimated on it. Its NRMSE and VAF stand beside the fit's.

The understeer gradient from steady driving (ISO 4138-style)
-------------------------------------------------------------
For the linear bicycle, the front-wheel angle needed at any instant is, from the two force
balances m a_y = F_yf + F_yr, I_z ṙ = l_f F_yf − l_r F_yr and the axle forces
F_yf = C_f (δ − (v_y + l_f r)/V), F_yr = −C_r (v_y − l_r r)/V (eliminate v_y):

    δ = l r / V + K a_y + (I_z / l)(1/C_f + 1/C_r) ṙ,    K = (m / l)(l_r / C_f − l_f / C_r).

In steady state (ṙ = 0) this is the steady-state steering relation δ − l r / V = K a_y:
on a circle of radius R = V / r, δ = l / R + K a_y (ISO 4138's constant radius); at constant
speed V, with r = a_y / V, δ = (K + l / V²) a_y, so the slope of the steering angle against
the lateral acceleration is K + l / V² (ISO 4138's constant speed, and a slow ramp steer).
The samples of a log where the yaw-acceleration term, with the vehicle's stiffnesses
(ṙ from a Savitzky–Golay fit over 0.5 s), is below :data:`STEADY_SHARE` of the log's
largest |δ − l r / V| are taken as steady; the straight line through
(a_y, δ − l r / V) gives K (with an intercept: a steering offset) by least squares, with
its 95 % interval (white residuals assumed: steady samples are correlated, so the interval
is a little optimistic). It is an estimate separate from the output-error fit, to compare
with the gradient of the fitted stiffnesses.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.signal import savgol_filter
from scipy.stats import t as student_t

from ..params import Setup
from ..units import DEG
from .estimate import (
    CONFIDENCE,
    MIN_SPEED,
    Estimate,
    FitError,
    LogFit,
    StageResult,
    Trace,
    _steering,
    fit_stage,
    predict,
)
from .logs import LogRecord

__all__ = [
    "STEADY_SHARE",
    "UndersteerEstimate",
    "cross_validate",
    "plot_stage",
    "plot_understeer",
    "understeer_from_log",
]

#: A sample is steady where the yaw-acceleration term is below this share of the log's
#: largest |δ − l r / V| (its 99th percentile).
STEADY_SHARE = 0.05
#: Fewest steady samples, and the least spread of their a_y [m/s²], for a gradient.
MIN_STEADY = 20
MIN_SPREAD = 0.5


def cross_validate(
    result: StageResult,
    logs: Sequence[LogRecord],
    setup: Setup,
    start: Mapping[str, float] | None = None,
) -> tuple[dict[str, dict[str, Any]], list[Trace]]:
    """Leave one log out: each log predicted by the fit to the others.

    Returns
    -------
    (by log: {"fitted_on": [...], "nrmse": {...}, "vaf": {...}}, the prediction traces)
    Empty with fewer than two logs.
    """
    out: dict[str, dict[str, Any]] = {}
    traces: list[Trace] = []
    if len(logs) < 2:
        return out, traces
    for i, log in enumerate(logs):
        others = [g for j, g in enumerate(logs) if j != i]
        try:
            res = fit_stage(
                result.stage, others, setup, start=start, hold=result.hold, profile=False
            )
            fits, tr = predict(res, [log], setup)
        except FitError as e:
            out[log.path] = {"fitted_on": [g.path for g in others], "error": str(e)}
            continue
        if log.path in fits:
            f: LogFit = fits[log.path]
            out[log.path] = {
                "fitted_on": [g.path for g in others],
                "nrmse": dict(f.nrmse),
                "vaf": dict(f.vaf),
            }
            traces += tr
    return out, traces


@dataclass(frozen=True, slots=True, kw_only=True)
class UndersteerEstimate:
    """The understeer gradient from a log's steady samples (see the module notes).

    Attributes
    ----------
    log : str
    gradient : Estimate
        K [rad/(m/s²)], 95 % interval.
    offset : float [rad]
        The intercept: a steering offset.
    samples : int
        Steady samples used.
    speed_range : tuple of float [m/s]
    slope : float or None [rad/(m/s²)]
        dδ/da_y = K + l / V² at the log's speed, where it is constant within 2 %.
    through_origin : bool
        The a_y of the steady samples hardly varies (one circle at one speed): the line
        is forced through the origin (no steering offset assumed).
    a_y, steer : ndarray
        The steady samples: a_y [m/s²] and δ − l r / V [rad].
    """

    log: str
    gradient: Estimate
    offset: float
    samples: int
    speed_range: tuple[float, float]
    slope: float | None
    through_origin: bool
    a_y: np.ndarray
    steer: np.ndarray

    def as_dict(self) -> dict[str, Any]:
        return {
            "understeer_gradient": self.gradient.as_dict(),
            "steering_offset": self.offset,
            "samples": self.samples,
            "speed_range": list(self.speed_range),
            "slope_at_speed": self.slope,
            "through_origin": self.through_origin,
        }


def understeer_from_log(
    log: LogRecord,
    setup: Setup,
    *,
    biases: Mapping[str, Estimate] | None = None,
    stiffness: tuple[float, float] | None = None,
) -> UndersteerEstimate | str:
    """The understeer gradient from the steady samples of one log, or why there is none.

    Parameters
    ----------
    log : LogRecord
        With steering (or motor angle), speed, yaw rate and lateral acceleration.
    setup : Setup
        Wheelbase, yaw inertia, and the stiffnesses that size the yaw-acceleration term
        (unless ``stiffness`` is given).
    biases : mapping, optional
        The log's ``gyro_bias`` and ``accelerometer_bias`` from a fit, removed first.
    stiffness : (C_f, C_r), optional [N/rad]
    """
    need = ("yaw_rate", "lateral_acceleration", "speed")
    if not all(log.has(s) for s in need) or not (
        log.has("steering_angle") or log.has("motor_angle")
    ):
        return "the log lacks yaw rate, lateral acceleration, speed or steering"
    v = setup.vehicle
    cf, cr = stiffness if stiffness is not None else setup.axle_stiffness
    c_rdot = v.yaw_inertia / v.wheelbase * (1.0 / cf + 1.0 / cr)
    b_r = biases["gyro_bias"].value if biases and "gyro_bias" in biases else 0.0
    b_a = biases["accelerometer_bias"].value if biases and "accelerometer_bias" in biases else 0.0
    pieces = []
    for seg in log.segments:
        d = _steering(seg, setup)
        r = np.asarray(seg.signals["yaw_rate"]) - (b_r or 0.0)
        ay = np.asarray(seg.signals["lateral_acceleration"]) - (b_a or 0.0)
        V = np.asarray(seg.signals["speed"])
        ok = np.isfinite(d) & np.isfinite(r) & np.isfinite(ay) & np.isfinite(V) & (V >= MIN_SPEED)
        for a, b in _runs(ok):
            n = b - a
            win = min(n if n % 2 else n - 1, max(5, 2 * int(0.25 / seg.step) + 1))
            if win < 5:
                continue
            rdot = savgol_filter(r[a:b], win, 2, deriv=1, delta=seg.step)
            steer = d[a:b] - v.wheelbase * r[a:b] / V[a:b]
            pieces.append((ay[a:b], steer, V[a:b], c_rdot * np.abs(rdot)))
    if not pieces:
        return "the log has no stretch of steering, yaw rate and a_y long enough"
    # the yaw-acceleration term against the size of what is regressed, δ − l r / V
    scale = float(np.percentile(np.abs(np.concatenate([p[1] for p in pieces])), 99))
    xs, ys, vs = [], [], []
    for ay_, steer, V_, term in pieces:
        steady = term <= STEADY_SHARE * scale
        xs.append(ay_[steady])
        ys.append(steer[steady])
        vs.append(V_[steady])
    x = np.concatenate(xs) if xs else np.zeros(0)
    y = np.concatenate(ys) if ys else np.zeros(0)
    V = np.concatenate(vs) if vs else np.zeros(0)
    if x.size < MIN_STEADY:
        return (
            f"only {x.size} steady sample(s) (yaw-acceleration term below "
            f"{STEADY_SHARE:.0%} of the largest δ − l r / V); at least {MIN_STEADY} are "
            "needed: drive a steady circle or a slow ramp steer"
        )
    spread = float(np.ptp(x))
    through = spread < max(MIN_SPREAD, 0.2 * float(np.mean(np.abs(x))))
    if through and float(np.mean(np.abs(x))) < MIN_SPREAD:
        return (
            f"the steady samples' lateral acceleration is below {MIN_SPREAD:g} m/s²: too "
            "little to read a gradient from"
        )
    X = x[:, None] if through else np.column_stack([x, np.ones_like(x)])
    coef, *_ = np.linalg.lstsq(X, y, rcond=None)
    res = y - X @ coef
    dof = x.size - X.shape[1]
    s2 = float(res @ res) / dof
    cov = s2 * np.linalg.inv(X.T @ X)
    tq = float(student_t.ppf(0.5 + CONFIDENCE / 2, dof))
    k, sd = float(coef[0]), math.sqrt(cov[0, 0])
    grad = Estimate(
        field="understeer_gradient",
        value=k,
        ci_low=k - tq * sd,
        ci_high=k + tq * sd,
        unit="rad/(m/s^2)",
        identifiable=True,
        stage="steady state",
        interval="linear regression",
        std=sd,
    )
    vr = (float(V.min()), float(V.max()))
    slope = None
    if vr[1] <= 1.02 * vr[0]:
        slope = k + v.wheelbase / float(np.mean(V)) ** 2
    return UndersteerEstimate(
        log=log.path,
        gradient=grad,
        offset=0.0 if through else float(coef[1]),
        samples=int(x.size),
        speed_range=vr,
        slope=slope,
        through_origin=bool(through),
        a_y=x,
        steer=y,
    )


def _runs(ok: np.ndarray) -> list[tuple[int, int]]:
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(np.int8), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


# --- plots ----------------------------------------------------------------------------------

#: How each output is drawn: label, unit on the axis, factor from SI.
_AXES = {
    "yaw_rate": ("yaw rate", "deg/s", 1 / DEG),
    "lateral_acceleration": ("lateral acceleration", "m/s²", 1.0),
    "motor_angle": ("motor angle", "rad", 1.0),
}


def plot_stage(
    result: StageResult, log: str, path: Any, *, validation: Sequence[Trace] = ()
) -> Any:
    """Measured against predicted outputs of one log, and the residuals (one PNG).

    One column per output: above, the measured signal (grey), the fit (blue) and, where
    cross-validated, the prediction by the fit to the other logs (orange, dashed); below,
    the residuals of each. Time in s, every axis with its unit.
    """
    from ..plots import pyplot, save_figure

    plt = pyplot()
    traces = [t for t in result.traces if t.log == log]
    vals = [t for t in validation if t.log == log]
    outputs = [o for o in result.outputs if any(np.isfinite(t.measured[o]).any() for t in traces)]
    fig, axes = plt.subplots(
        2,
        len(outputs),
        figsize=(6.4 * len(outputs), 5.6),
        squeeze=False,
        sharex=True,
        gridspec_kw={"height_ratios": [2, 1]},
    )
    for c, o in enumerate(outputs):
        label, unit, f = _AXES[o]
        top, bottom = axes[0, c], axes[1, c]
        for k, t in enumerate(traces):
            y, yh = t.measured[o] * f, t.predicted[o] * f
            top.plot(t.time, y, ".", color="0.55", ms=2.5, label="measured" if k == 0 else None)
            top.plot(t.time, yh, "-", color="tab:blue", lw=1.3, label="fit" if k == 0 else None)
            bottom.plot(
                t.time, y - yh, "-", color="tab:blue", lw=0.8, label="fit" if k == 0 else None
            )
        for k, t in enumerate(vals):
            y, yh = t.measured[o] * f, t.predicted[o] * f
            top.plot(
                t.time,
                yh,
                "--",
                color="tab:orange",
                lw=1.2,
                label="predicted by the fit to the other logs" if k == 0 else None,
            )
            bottom.plot(t.time, y - yh, "--", color="tab:orange", lw=0.8)
        fit = result.fits.get(log)
        q = f" (NRMSE {fit.nrmse[o]:.3f}, VAF {fit.vaf[o]:.1f} %)" if fit and o in fit.nrmse else ""
        top.set_title(f"{label}{q}", fontsize=10)
        top.set_ylabel(f"{label} [{unit}]")
        bottom.set_ylabel(f"residual [{unit}]")
        bottom.set_xlabel("time [s]")
        bottom.axhline(0.0, color="0.3", lw=0.6)
        top.grid(alpha=0.3)
        bottom.grid(alpha=0.3)
        top.legend(fontsize=8, loc="best")
    fig.suptitle(f"{result.stage} fit: {log}", fontsize=11)
    fig.tight_layout()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return save_figure(fig, path, overwrite=True)


def plot_understeer(est: UndersteerEstimate, path: Any, *, fitted: Estimate | None = None) -> Any:
    """δ − l r / V against a_y of the steady samples, the regression line, and the gradient of
    the fitted stiffnesses (one PNG)."""
    from ..plots import pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    ax.plot(est.a_y, est.steer / DEG, ".", color="0.5", ms=3, label="steady samples")
    xs = np.linspace(min(0.0, float(est.a_y.min())), max(0.0, float(est.a_y.max())), 50)
    g = est.gradient
    ax.plot(
        xs,
        (g.value * xs + est.offset) / DEG,
        "-",
        color="tab:blue",
        label=f"steady-state fit: K = {g.value * 9.80665 / DEG:.3f} deg/g "
        f"[{g.ci_low * 9.80665 / DEG:.3f}, {g.ci_high * 9.80665 / DEG:.3f}]",
    )
    if fitted is not None and fitted.value is not None:
        ax.plot(
            xs,
            (fitted.value * xs + est.offset) / DEG,
            "--",
            color="tab:orange",
            label=f"fitted stiffnesses: K = {fitted.value * 9.80665 / DEG:.3f} deg/g "
            f"[{fitted.ci_low * 9.80665 / DEG:.3f}, "
            f"{fitted.ci_high * 9.80665 / DEG:.3f}]",
        )
    ax.set_xlabel("lateral acceleration a_y [m/s²]")
    ax.set_ylabel("δ − l r / V [deg]")
    ax.set_title(f"understeer gradient (steady state): {est.log}", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path, overwrite=True)

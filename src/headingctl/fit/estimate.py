"""Output-error estimation of the grey-box parameters from logged drives.

Each *stage* is a model driven by a logged input whose simulated outputs are compared
with the logged ones; :func:`scipy.optimize.least_squares` finds the parameters that
minimise the weighted squared output error:

========== ================================== ===================== ========================
stage      model                              input → outputs       parameters
========== ================================== ===================== ========================
stiffness  dynamic bicycle (the ``dynamic``   δ → r, a_y            C_f, C_r per axle
           plant's linear model), exact ZOH
grip       nonlinear single-track             δ → r, a_y            μ, C_f, C_r (and the
           (:mod:`headingctl.models.                                Magic Formula's shape)
           single_track`, the vehicle's tire
           model), RK4 on the log's grid
actuator   DC motor (eqs. 17-18) with a dead  V → θ_m               motor gain, mechanical
           band and a pure delay, exact ZOH                         time constant, dead
                                                                    band, delay
========== ================================== ===================== ========================

The steering input is the logged front-wheel angle, or the motor angle over the gear
ratio N. The speed comes from the log: the linear model is piecewise constant in it — a
new block starts where the speed leaves ±:data:`SPEED_TOLERANCE` of the block's first
value, each block is discretised exactly at its mean speed, and the state carries over
from block to block (the nonlinear model takes the speed of each sample).

Nuisance parameters, estimated with the model's and counted in the degrees of freedom:
each segment's initial state (the linear stages: linearly, by variable projection; the
grip stage: as parameters), and for each log a gyro bias (an offset of the logged yaw
rate) and an accelerometer bias (an offset of the logged a_y). A gyro bias is therefore
estimated, not removed from a still segment, and is reported with its interval.

Weights: each log's outputs are weighted by the inverse of their noise level, found in two
passes (first the signals' spread, then the residuals' RMS of the first fit: the maximum
likelihood weights for white noise of unknown level per output and log).

Confidence intervals (95 %) from the Jacobian J at the optimum (of all parameters,
nuisance included): covariance s² (JᵀJ)⁻¹, s² the residual variance per degree of
freedom, with Student's t quantile. The assumptions: the model structure is right, the
noise is white, zero-mean and of constant level per output and log, independent of the
input (an output-error model, so no feedback of the noise into the input: a closed-loop
log's steering depends on the past noise through the controller, which this neglects),
and the model is close to linear in the parameters over the interval. That last one is
checked for each parameter: the squared error is evaluated at both ends of the linearised
interval (along the direction in which the other parameters follow) and compared with the
increase it should have, t² s²; where it is more than 20 % off, the interval is the
profile-likelihood one (the parameter fixed at trial values, the others refitted, the
ends where the squared error has risen by t² s²).

What the data cannot determine: a parameter whose interval spans a decade (its upper end
more than ten times its lower end, or a lower end at or below zero) or that lies in a
near null direction of the Jacobian is *not identifiable* and is reported without a value.
For a parameter that may be zero (a dead band, a delay) the interval is judged against a
scale instead (:attr:`Param.scale`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import t as student_t

from ..errors import HeadingctlError
from ..models.actuator import motor_ab
from ..models.blocks import PlantInputs
from ..models.plants import PLANTS
from ..models.tires import Linear, MagicFormula, TireModel
from ..params import Setup, understeer_gradient_of
from ..units import GRAVITY
from .logs import LogRecord, LogSegment
from .simulate import foh_batch, lsim, rk4_single_track, shifted, zoh, zoh_batch

__all__ = [
    "CONFIDENCE",
    "MIN_SPEED",
    "SPEED_TOLERANCE",
    "STAGES",
    "Estimate",
    "FitError",
    "LogFit",
    "StageResult",
    "fit_stage",
    "friction_of",
    "predict",
    "tire_model_of",
]

#: The stages, in the order ``--fit all`` runs them.
STAGES = ("stiffness", "actuator", "grip")
#: Confidence level of the intervals.
CONFIDENCE = 0.95
#: Samples slower than this are not used by the vehicle stages (the slip angles' time
#: constant m V / (C_f + C_r) vanishes at rest; reversing is another model), m/s.
MIN_SPEED = 1.0
#: Relative speed change that starts a new block of the piecewise-constant linear model.
SPEED_TOLERANCE = 0.01
#: Fewest samples of a segment a stage uses.
MIN_RUN = 10
#: A parameter whose interval's ends are further apart than this ratio is not identifiable.
DECADE = 10.0
#: Singular values of the column-normalised Jacobian below this share of the largest mark a
#: near null direction.
NEAR_SINGULAR = 1e-8
#: The linearised interval is accepted where the squared error at its ends rises within
#: this share of the increase it predicts (t² s²).
LINEARITY_TOLERANCE = 0.2
#: Share of μ g from which a log "reaches the limit" (``--fit all`` runs the grip stage on
#: such logs; the stiffness stage warns that its linear model does not hold there).
LIMIT_SHARE = 0.5
#: Share of μ g above which the stiffness stage warns that the linear tire model departs
#: from a Fiala tire by more than about 5 % (F / (C α) = 1 − s + s²/3, s ≈ the use / 3).
LINEAR_SHARE = 0.15


class FitError(HeadingctlError):
    """A fit that cannot be made from the logs and the vehicle given (one line)."""


def friction_of(setup: Setup) -> float:
    """μ of the set-up's tires (``Tires.friction``)."""
    return float(setup.tires.friction)


def tire_model_of(setup: Setup) -> TireModel:
    """The set-up's tire-model record (``Tires.model``)."""
    return setup.tires.model


def cg_height_of(setup: Setup) -> float:
    """CG height of the vehicle, m (``Vehicle.cg_height``; 0, no load transfer, without it)."""
    h = getattr(setup.vehicle, "cg_height", None)
    return 0.0 if h is None else float(h)


# --- records -------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True, kw_only=True)
class Param:
    """A parameter a stage fits.

    Attributes
    ----------
    name : str
        The parameter-file field it estimates (``cornering_stiffness_front_axle``), or a
        name of its own (``dead_band``; a nuisance's ``vy0[2]``).
    unit : str
    start : float
        Starting value, SI.
    kind : {"scale", "offset"}
        ``scale``: positive, fitted as a factor of ``start``; ``offset``: may be zero,
        fitted in units of ``scale``.
    lower, upper : float
        Bounds, SI.
    scale : float
        For an offset: its unit of fitting, and the half-width of the interval above
        which it is not identifiable.
    reported : bool
        ``False`` for nuisance parameters.
    """

    name: str
    unit: str
    start: float
    kind: str = "scale"
    lower: float = 0.0
    upper: float = math.inf
    scale: float = 1.0
    reported: bool = True

    def to_z(self, x: float) -> float:
        return x / self.start if self.kind == "scale" else x / self.scale

    def from_z(self, z: Any) -> Any:
        return z * self.start if self.kind == "scale" else z * self.scale


@dataclass(frozen=True, slots=True, kw_only=True)
class Estimate:
    """One estimate with its 95 % interval (SI).

    Attributes
    ----------
    field : str
    value, ci_low, ci_high : float or None
        ``None`` where not identifiable.
    unit : str
    identifiable : bool
    stage : str
    interval : str
        ``"linearised"``, ``"profile"`` or ``"delta method"``.
    std : float or None
        Standard error (linearised).
    reason : str
        Why it is not identifiable (empty if it is).
    """

    field: str
    value: float | None
    ci_low: float | None
    ci_high: float | None
    unit: str
    identifiable: bool
    stage: str
    interval: str = "linearised"
    std: float | None = None
    reason: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {
            "value": self.value,
            "ci_low": self.ci_low,
            "ci_high": self.ci_high,
            "unit": self.unit,
            "identifiable": self.identifiable,
            "stage": self.stage,
            "interval": self.interval,
            "std": self.std,
            "reason": self.reason or None,
        }

    @property
    def half_width(self) -> float | None:
        """Largest distance from the value to an end of the interval (SI)."""
        if self.value is None or self.ci_low is None or self.ci_high is None:
            return None
        return max(self.value - self.ci_low, self.ci_high - self.value)


@dataclass(frozen=True, slots=True, kw_only=True)
class LogFit:
    """How well a stage's model reproduces one log.

    Attributes
    ----------
    nrmse : mapping of str to float
        Per output: ‖y − ŷ‖ / ‖y − ȳ‖ (0 perfect; 1 no better than the mean).
    vaf : mapping of str to float
        Per output: variance accounted for, 100 (1 − var(y − ŷ) / var(y)) %.
    samples : int
        Residuals (all outputs).
    biases : mapping of str to Estimate
        The log's sensor offsets (``gyro_bias`` [rad/s], ``accelerometer_bias`` [m/s²]).
    """

    nrmse: Mapping[str, float]
    vaf: Mapping[str, float]
    samples: int
    biases: Mapping[str, Estimate] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "nrmse": dict(self.nrmse),
            "vaf": dict(self.vaf),
            "samples": self.samples,
            **{k: v.as_dict() for k, v in self.biases.items()},
        }


@dataclass(frozen=True, slots=True, kw_only=True)
class Trace:
    """Measured and predicted outputs of one segment (for plots)."""

    log: str
    time: np.ndarray
    measured: Mapping[str, np.ndarray]
    predicted: Mapping[str, np.ndarray]


@dataclass(frozen=True, slots=True, kw_only=True)
class StageResult:
    """The outcome of one stage's fit.

    Attributes
    ----------
    stage : str
    estimates : tuple of Estimate
        The reported parameters and the figures derived from them.
    fits : mapping of str to LogFit
        By log.
    traces : tuple of Trace
    values : mapping of str to float
        Every parameter's estimate, SI, nuisance included (even where not identifiable:
        the point the fit ended at).
    covariance : ndarray
        Of the reported parameters, SI.
    names : tuple of str
        Their order in ``covariance``.
    dof : int
    s2 : float
        Residual variance per degree of freedom (weighted; about 1 by construction).
    outputs : tuple of str
    notes : tuple of str
    """

    stage: str
    estimates: tuple[Estimate, ...]
    fits: Mapping[str, LogFit]
    traces: tuple[Trace, ...]
    values: Mapping[str, float]
    covariance: np.ndarray
    names: tuple[str, ...]
    dof: int
    s2: float
    outputs: tuple[str, ...]
    notes: tuple[str, ...] = ()
    logs: tuple[str, ...] = ()
    hold: str = "foh"

    def estimate(self, name: str) -> Estimate | None:
        return next((e for e in self.estimates if e.field == name), None)


# --- the data a stage sees -----------------------------------------------------------------


@dataclass(slots=True)
class _Seg:
    log: int
    index: int
    time: np.ndarray
    step: float
    u: np.ndarray
    y: np.ndarray  # (N, q), NaN where not used
    speed: np.ndarray | None
    blocks: list[tuple[int, int, float]]  # (start, stop, speed)
    lines: np.ndarray


def _runs(ok: np.ndarray) -> list[tuple[int, int]]:
    edges = np.flatnonzero(np.diff(np.concatenate([[0], ok.astype(np.int8), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _blocks(v: np.ndarray) -> list[tuple[int, int, float]]:
    out = []
    a = 0
    for k in range(1, v.size + 1):
        if k == v.size or abs(v[k] - v[a]) > SPEED_TOLERANCE * v[a]:
            out.append((a, k, float(np.mean(v[a:k]))))
            a = k
    return out


def _steering(seg: LogSegment, setup: Setup) -> np.ndarray | None:
    s = seg.signals
    if "steering_angle" in s:
        return np.asarray(s["steering_angle"])
    if "motor_angle" in s:
        return np.asarray(s["motor_angle"]) / setup.actuator.gear_ratio
    return None


def _segments(
    logs: Sequence[LogRecord], setup: Setup, stage: str, outputs: tuple[str, ...]
) -> tuple[list[_Seg], list[str]]:
    """The stretches each log gives a stage: inputs finite (and fast enough), long enough."""
    segs: list[_Seg] = []
    notes: list[str] = []
    for li, log in enumerate(logs):
        slow = 0
        for seg in log.segments:
            if stage == "actuator":
                u = np.asarray(seg.signals["motor_voltage"])
                ok = np.isfinite(u)
                v = None
            else:
                u = _steering(seg, setup)
                v = np.asarray(seg.signals["speed"])
                fin = np.isfinite(u) & np.isfinite(v)
                ok = fin & (v >= MIN_SPEED)
                slow += int(np.count_nonzero(fin & ~ok))
            y = np.column_stack(
                [
                    np.asarray(seg.signals[o]) if o in seg.signals else np.full(len(seg), np.nan)
                    for o in outputs
                ]
            )
            for a, b in _runs(ok):
                if b - a < MIN_RUN:
                    continue
                vv = None if v is None else v[a:b]
                segs.append(
                    _Seg(
                        log=li,
                        index=len(segs),
                        time=seg.time[a:b],
                        step=seg.step,
                        u=u[a:b],
                        y=y[a:b],
                        speed=vv,
                        blocks=[(0, b - a, 0.0)] if vv is None else _blocks(vv),
                        lines=seg.lines[a:b],
                    )
                )
        if slow:
            notes.append(
                f"{log.path}: {slow} sample(s) slower than {MIN_SPEED:g} m/s are not "
                f"used by the {stage} fit (the model needs the vehicle rolling)"
            )
    return segs, notes


# --- the stages ----------------------------------------------------------------------------


class _Stage:
    """A model: its parameters, outputs, nuisance and simulation."""

    name: str
    outputs: tuple[str, ...]
    output_units: tuple[str, ...]
    biases: tuple[str | None, ...]  # per output: the bias's name, or None
    n_free: int  # initial-state basis per segment (linear in the outputs)
    params: list[Param]

    def simulate(self, z: np.ndarray, seg: _Seg) -> tuple[np.ndarray, np.ndarray | None]:
        """Outputs (K, N, q) for the parameter sets z (K, p), and the free-response basis
        (K, N, q, n_free) (``None`` without one)."""
        raise NotImplementedError

    def derived(
        self, values: dict[str, float], cov: np.ndarray, names: list[str]
    ) -> list[tuple[str, float, np.ndarray, str]]:
        """Figures derived from the parameters: (name, value, gradient in SI, unit)."""
        return []


def _bicycle_inputs(setup: Setup, speeds: np.ndarray, cf: float, cr: float) -> PlantInputs:
    v = setup.vehicle
    S = speeds.size
    return PlantInputs(
        speed=speeds,
        mass=np.full(S, v.mass),
        yaw_inertia=np.full(S, v.yaw_inertia),
        lf=np.full(S, v.lf),
        lr=np.full(S, v.lr),
        cornering_stiffness_front_axle=np.full(S, cf),
        cornering_stiffness_rear_axle=np.full(S, cr),
    )


def _stiffness_params(setup: Setup, start: tuple[float, float] | None) -> list[Param]:
    """The two axle stiffnesses [N/rad] as fitted parameters, from ``start`` (default: the
    set-up's), each bounded within a factor of 100 of its start."""
    cf, cr = start if start is not None else setup.axle_stiffness
    return [
        Param(name=name, unit="N/rad", start=c, lower=c / 100, upper=c * 100)
        for name, c in (
            ("cornering_stiffness_front_axle", cf),
            ("cornering_stiffness_rear_axle", cr),
        )
    ]


class _Stiffness(_Stage):
    name = "stiffness"
    outputs = ("yaw_rate", "lateral_acceleration")
    output_units = ("rad/s", "m/s^2")
    biases = ("gyro_bias", "accelerometer_bias")

    def __init__(
        self, setup: Setup, start: tuple[float, float] | None = None, hold: str = "foh"
    ) -> None:
        self.setup = setup
        self.hold = hold
        self.plant = PLANTS["dynamic"]
        keep = [i for i, s in enumerate(self.plant.states) if s != "heading"]
        self.keep = np.array(keep)
        self.n_free = len(keep)
        self.params = _stiffness_params(setup, start)

    def simulate(self, z: np.ndarray, seg: _Seg) -> tuple[np.ndarray, np.ndarray]:
        K = z.shape[0]
        N, q, n = seg.u.size, len(self.outputs), self.n_free
        Y = np.empty((K, N, q))
        G = np.empty((K, N, q, n))
        nb = len(seg.blocks)
        speeds = np.tile([b[2] for b in seg.blocks], K)
        cf = np.repeat(self.params[0].from_z(z[:, 0]), nb)
        cr = np.repeat(self.params[1].from_z(z[:, 1]), nb)
        # every parameter set's blocks in one call of the plant and one batch of exponentials
        lin = self.plant.linear(_bicycle_inputs(self.setup, speeds, cf, cr))
        keep = self.keep
        A = lin.A[:, keep][:, :, keep]
        B = lin.B[:, keep]
        if self.hold == "foh":
            # in ξ = x − Γ₁ δ the recursion has the zero-order-hold form; x = ξ + Γ₁ δ
            Phi, Gam, G1 = foh_batch(A, B, seg.step)
        else:
            Phi, Gam = zoh_batch(A, B, seg.step)
            G1 = np.zeros_like(Gam)
        outs = [(lin.outputs[name].C[:, keep], lin.outputs[name].D) for name in self.outputs]
        u = seg.u
        for k in range(K):
            X0 = np.zeros((n, 1 + n))
            X0[:, 1:] = np.eye(n)
            for j, (a, b, _v) in enumerate(seg.blocks):
                i = k * nb + j
                if j:  # the state carries over: ξ' = x − Γ₁' δ = ξ + (Γ₁ − Γ₁') δ
                    X0[:, 0] += (G1[i - 1] - G1[i]) * u[a]
                X, X0 = lsim(Phi[i], [(Gam[i], u[a:b])], X0)
                for o, (C, D) in enumerate(outs):
                    Y[k, a:b, o] = X[:, :, 0] @ C[i] + (C[i] @ G1[i] + D[i]) * u[a:b]
                    G[k, a:b, o, :] = np.einsum("i,kij->kj", C[i], X[:, :, 1:])
        return Y, G

    def derived(
        self, values: dict[str, float], cov: np.ndarray, names: list[str]
    ) -> list[tuple[str, float, np.ndarray, str]]:
        v = self.setup.vehicle
        cf = values["cornering_stiffness_front_axle"]
        cr = values["cornering_stiffness_rear_axle"]
        k = float(understeer_gradient_of(v.mass, v.lf, v.lr, cf, cr))
        ml = v.mass / v.wheelbase
        grad = np.zeros(len(names))
        grad[names.index("cornering_stiffness_front_axle")] = -ml * v.lr / cf**2
        grad[names.index("cornering_stiffness_rear_axle")] = ml * v.lf / cr**2
        return [("understeer_gradient", k, grad, "rad/(m/s^2)")]


class _Grip(_Stage):
    """The nonlinear single-track body: μ with the axle stiffnesses (and the shape)."""

    name = "grip"
    outputs = ("yaw_rate", "lateral_acceleration")
    output_units = ("rad/s", "m/s^2")
    biases = ("gyro_bias", "accelerometer_bias")
    n_free = 0

    def __init__(
        self,
        setup: Setup,
        segs: list[_Seg],
        start: tuple[float, float] | None,
        peak_ay: float,
        hold: str = "foh",
    ) -> None:
        self.setup = setup
        self.hold = hold
        self.tire = tire_model_of(setup)
        if isinstance(self.tire, Linear):
            raise FitError(
                '--fit grip: the vehicle\'s tire model is "linear", which has no '
                'friction limit to fit; give a vehicle with [tires] model = "fiala" '
                'or "magic-formula"'
            )
        cf, cr = start if start is not None else setup.axle_stiffness
        mu0 = max(friction_of(setup), 1.05 * peak_ay / GRAVITY)
        self.params = [
            Param(
                name="friction",
                unit="-",
                start=mu0,
                lower=max(0.02, peak_ay / GRAVITY * 0.9),
                upper=3.0,
            ),
            *_stiffness_params(setup, start),
        ]
        if isinstance(self.tire, MagicFormula):
            self.params.append(
                Param(
                    name="magic_formula_shape",
                    unit="-",
                    start=self.tire.shape,
                    lower=1.0 + 1e-6,
                    upper=2.0 - 1e-6,
                )
            )
        self.n_body = len(self.params)
        # each segment's initial state (v_y, r): nuisance parameters
        stiff = _Stiffness(setup, (cf, cr))
        for s in segs:
            x0 = _steady_state(stiff, s)
            self.params.append(
                Param(
                    name=f"vy0[{s.index}]",
                    unit="m/s",
                    start=x0[0],
                    kind="offset",
                    lower=-20.0,
                    upper=20.0,
                    scale=0.1,
                    reported=False,
                )
            )
            self.params.append(
                Param(
                    name=f"r0[{s.index}]",
                    unit="rad/s",
                    start=x0[1],
                    kind="offset",
                    lower=-5.0,
                    upper=5.0,
                    scale=0.01,
                    reported=False,
                )
            )
        self.seg_slot = {s.index: k for k, s in enumerate(segs)}
        v = setup.vehicle
        # RK4 substeps: |λ| h ≤ 0.3 for the fastest mode of the linear model at the lowest
        # speed (the tires' stiffness at most, so saturation only slows the modes)
        self.substeps = {}
        for s in segs:
            # RK4 substeps: |λ| h ≤ 0.6, |λ| bounded by the linear model's |trace| at the
            # segment's lowest speed (saturating tires only slow the modes)
            vmin = float(np.min(s.speed))
            rate = (cf + cr) / (v.mass * vmin) + (cf * v.lf**2 + cr * v.lr**2) / (
                v.yaw_inertia * vmin
            )
            self.substeps[s.index] = max(1, math.ceil(rate * s.step / 0.6))

    def _body(self, z: np.ndarray) -> dict[str, Any]:
        v = self.setup.vehicle
        cols = {p.name: p.from_z(z[:, i]) for i, p in enumerate(self.params[: self.n_body])}
        targs: tuple[Any, ...] = ()
        if isinstance(self.tire, MagicFormula):
            targs = (cols["magic_formula_shape"], np.full(z.shape[0], self.tire.curvature))
        else:
            targs = tuple(np.full(z.shape[0], a) for a in self.tire.kernel_arguments())
        return {
            "mass": v.mass,
            "yaw_inertia": v.yaw_inertia,
            "lf": v.lf,
            "lr": v.lr,
            "cf": cols["cornering_stiffness_front_axle"],
            "cr": cols["cornering_stiffness_rear_axle"],
            "mu": cols["friction"],
            "cg_height": cg_height_of(self.setup),
            "gravity": GRAVITY,
            "load_exponent": 0.0,
            "v0": 1.0,
            "tire_args": targs,
        }

    def simulate(self, z: np.ndarray, seg: _Seg) -> tuple[np.ndarray, None]:
        body = self._body(z)
        slot = self.n_body + 2 * self.seg_slot[seg.index]
        x0 = np.column_stack(
            [self.params[slot].from_z(z[:, slot]), self.params[slot + 1].from_z(z[:, slot + 1])]
        )
        accel = np.gradient(seg.speed, seg.step) if cg_height_of(self.setup) > 0 else None
        r, ay = rk4_single_track(
            seg.u,
            seg.speed,
            seg.step,
            self.substeps[seg.index],
            body,
            self.tire,
            x0,
            accel,
            self.hold,
        )
        return np.stack([r, ay], axis=-1), None

    def derived(
        self, values: dict[str, float], cov: np.ndarray, names: list[str]
    ) -> list[tuple[str, float, np.ndarray, str]]:
        return _Stiffness.derived(self, values, cov, names)  # type: ignore[arg-type]


def _steady_state(stiff: _Stiffness, seg: _Seg) -> np.ndarray:
    """The linear model's steady state (v_y, r) at the segment's first input and speed."""
    cf, cr = (p.start for p in stiff.params)
    lin = stiff.plant.linear(_bicycle_inputs(stiff.setup, np.array([seg.speed[0]]), cf, cr))
    A = lin.A[0][np.ix_(stiff.keep, stiff.keep)]
    B = lin.B[0][stiff.keep]
    try:
        return -np.linalg.solve(A, B * seg.u[0])
    except np.linalg.LinAlgError:
        return np.zeros(2)


class _Actuator(_Stage):
    """The DC motor from voltage to motor angle, with a dead band and a pure delay.

    Fitted: the motor gain K_m = K_t / (R b + K_t K_b) [rad/s/V] and the mechanical time
    constant τ_m = R J / (R b + K_t K_b) [s] (the two figures the angle response fixes
    well), the dead band [V] and the delay [s]; R, L, K_t and K_b stay at the vehicle's
    values (L/R is far below a log's sampling step). The viscous friction b = (K_t / K_m −
    K_t K_b) / R and the rotor inertia J = τ_m K_t / (K_m R) follow, by the delta method.
    """

    name = "actuator"
    outputs = ("motor_angle",)
    output_units = ("rad",)
    biases = (None,)  # the angle's offset is its initial state
    n_free = 3

    def __init__(self, setup: Setup, step: float, hold: str = "foh") -> None:
        self.setup = setup
        self.hold = hold
        a = setup.actuator
        self.params = [
            Param(
                name="motor_gain",
                unit="rad/s/V",
                start=a.motor_gain,
                lower=a.motor_gain / 100,
                upper=a.motor_gain * 100,
            ),
            Param(
                name="mechanical_time_constant",
                unit="s",
                start=a.mechanical_time_constant,
                lower=a.mechanical_time_constant / 100,
                upper=a.mechanical_time_constant * 100,
            ),
            Param(
                name="dead_band",
                unit="V",
                start=0.0,
                kind="offset",
                lower=0.0,
                upper=a.voltage_limit / 2,
                scale=0.02 * a.voltage_limit,
            ),
            Param(
                name="delay",
                unit="s",
                start=0.0,
                kind="offset",
                lower=0.0,
                upper=0.5,
                scale=2 * step,
            ),
        ]

    def _ab(self, km: float, tm: float) -> tuple[np.ndarray, np.ndarray]:
        a = self.setup.actuator
        R, L, kt, kb = a.resistance, a.inductance, a.torque_constant, a.back_emf_constant
        b = (kt / km - kt * kb) / R
        J = tm * kt / (km * R)
        A, B = motor_ab(R, L, kt, kb, J, b)
        return A, B

    def simulate(self, z: np.ndarray, seg: _Seg) -> tuple[np.ndarray, np.ndarray]:
        K, N = z.shape[0], seg.u.size
        Y = np.empty((K, N, 1))
        G = np.empty((K, N, 1, 3))
        X0 = np.zeros((3, 4))
        X0[:, 1:] = np.eye(3)
        for k in range(K):
            km, tm, band, delay = (p.from_z(zi) for p, zi in zip(self.params, z[k], strict=True))
            A, B = self._ab(km, tm)
            delay = max(0.0, float(delay))
            u = np.sign(seg.u) * np.maximum(np.abs(seg.u) - max(0.0, float(band)), 0.0)
            if self.hold == "zoh":  # exact, the fractional delay included (:func:`zoh`)
                Phi, ins = zoh(A, B, seg.step, delay)
                X, _ = lsim(Phi, [(Gm, shifted(u, s)) for Gm, s in ins], X0)
                Y[k, :, 0] = X[:, 2, 0]
            else:  # the delayed input interpolated at t − τ (exact for whole samples)
                ud = np.interp(seg.time - delay, seg.time, u)
                Phi, Gx, G1 = foh_batch(A[None], B[None], seg.step)
                X, _ = lsim(Phi[0], [(Gx[0], ud)], X0)
                Y[k, :, 0] = X[:, 2, 0] + G1[0, 2] * ud
            G[k, :, 0, :] = X[:, 2, 1:]
        return Y, G

    def derived(
        self, values: dict[str, float], cov: np.ndarray, names: list[str]
    ) -> list[tuple[str, float, np.ndarray, str]]:
        a = self.setup.actuator
        R, kt, kb = a.resistance, a.torque_constant, a.back_emf_constant
        km, tm = values["motor_gain"], values["mechanical_time_constant"]
        ik, it = names.index("motor_gain"), names.index("mechanical_time_constant")
        gb = np.zeros(len(names))
        gb[ik] = -kt / (R * km**2)
        gj = np.zeros(len(names))
        gj[ik] = -tm * kt / (km**2 * R)
        gj[it] = kt / (km * R)
        return [
            ("viscous_friction", (kt / km - kt * kb) / R, gb, "N m s/rad"),
            ("rotor_inertia", tm * kt / (km * R), gj, "kg m^2"),
        ]


# --- the output-error problem --------------------------------------------------------------


def _lstsq(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Least-squares β (K, c) of A β ≈ b for a batch, A (K, M, c), b (K, M).

    The columns are scaled to unit norm and the normal equations solved, batched: well
    within double precision for the few, moderately conditioned nuisance columns. A
    singular system (columns that coincide) falls back to the SVD, one at a time.
    """
    norms = np.linalg.norm(A, axis=1)
    norms = np.where(norms > 0, norms, 1.0)
    An = A / norms[:, None, :]
    gram = np.einsum("kmc,kmd->kcd", An, An)
    rhs = np.einsum("kmc,km->kc", An, b)
    try:
        beta = np.linalg.solve(gram, rhs[..., None])[..., 0]
        if not np.all(np.isfinite(beta)) or np.linalg.cond(gram).max() > 1e12:
            raise np.linalg.LinAlgError
    except np.linalg.LinAlgError:
        beta = np.stack([np.linalg.lstsq(An[k], b[k], rcond=None)[0] for k in range(A.shape[0])])
    return beta / norms


class _Problem:
    """Weighted output error of a stage over its segments, the linear nuisance projected out."""

    def __init__(self, stage: _Stage, segs: list[_Seg], n_logs: int) -> None:
        self.stage, self.segs = stage, segs
        q = len(stage.outputs)
        self.masks = [[np.isfinite(s.y[:, o]) for o in range(q)] for s in segs]
        self.by_log = [[s for s in segs if s.log == li] for li in range(n_logs)]
        self.weights = np.ones((n_logs, q))
        for li, ss in enumerate(self.by_log):
            for o in range(q):
                y = np.concatenate([s.y[self.masks[s.index][o], o] for s in ss]) if ss else []
                sd = float(np.std(y)) if len(y) > 1 else 0.0
                self.weights[li, o] = 1.0 / sd if sd > 0 else 1.0
        # the linear nuisance: initial-state basis per segment, a bias per output and log
        self.bias_cols: list[list[int | None]] = []
        self.n_lin = 0
        self.lin_names: list[tuple[int, str]] = []
        for li, ss in enumerate(self.by_log):
            cols: list[int | None] = []
            base = stage.n_free * len(ss)
            nb = 0
            for o in range(q):
                has = stage.biases[o] is not None and any(self.masks[s.index][o].any() for s in ss)
                cols.append(base + nb if has else None)
                if has:
                    self.lin_names.append((li, str(stage.biases[o])))
                nb += int(has)
            self.bias_cols.append(cols)
            self.n_lin += base + nb
        self.rows = sum(int(m.sum()) for ms in self.masks for m in ms)

    def systems(self, z: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per log and parameter set: the weighted target b (K, M_l) and nuisance matrix A
        (K, M_l, c_l) of the output error b − A β."""
        K = z.shape[0]
        st = self.stage
        q = len(st.outputs)
        sims = {s.index: st.simulate(z, s) for s in self.segs}
        out = []
        for li, ss in enumerate(self.by_log):
            nseg = len(ss)
            ncol = st.n_free * nseg + sum(c is not None for c in self.bias_cols[li])
            bs, As = [], []
            for j, s in enumerate(ss):
                Y, G = sims[s.index]
                for o in range(q):
                    m = self.masks[s.index][o]
                    if not m.any():
                        continue
                    w = self.weights[li, o]
                    bs.append(w * (s.y[m, o][None, :] - Y[:, m, o]))
                    A = np.zeros((K, int(m.sum()), ncol))
                    if st.n_free:
                        A[:, :, j * st.n_free : (j + 1) * st.n_free] = w * G[:, m, o, :]
                    c = self.bias_cols[li][o]
                    if c is not None:
                        A[:, :, c] = w
                    As.append(A)
            if bs:
                out.append((np.concatenate(bs, axis=1), np.concatenate(As, axis=1)))
            else:
                out.append((np.zeros((K, 0)), np.zeros((K, 0, ncol))))
        return out

    def residuals(self, z: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
        """Projected residuals (K, M) and each log's nuisance β (K, c_l)."""
        res, betas = [], []
        for b, A in self.systems(z):
            K = b.shape[0]
            if A.shape[2] == 0:
                res.append(b)
                betas.append(np.zeros((K, 0)))
                continue
            beta = _lstsq(A, b)
            res.append(b - np.einsum("kmc,kc->km", A, beta))
            betas.append(beta)
        return np.concatenate(res, axis=1), betas

    def fun(self, z: np.ndarray) -> np.ndarray:
        r = self.residuals(z[None, :])[0][0]
        if not np.all(np.isfinite(r)):
            return np.full(r.shape, 1e6)  # a trial that diverged: far from any optimum
        return r

    def jac(self, z: np.ndarray, rel: float = 1e-7) -> np.ndarray:
        """Forward differences of :meth:`fun`, all perturbations simulated as one batch."""
        p = z.size
        h = rel * np.maximum(np.abs(z), 1.0)
        hi = self.bounds[1]
        h = np.where(z + h > hi, -h, h)  # stay within the bounds
        Z = np.vstack([z[None, :], z[None, :] + np.diag(h)])
        R = self.residuals(Z)[0]
        if not np.all(np.isfinite(R)):
            R = np.where(np.isfinite(R), R, 1e6)
        return ((R[1:] - R[0]) / h[:, None]).T.reshape(-1, p)

    def full_jacobian(
        self, z: np.ndarray, betas: list[np.ndarray], rel: float = 1e-6
    ) -> np.ndarray:
        """Jacobian of the output error in (z, β) at the optimum (central differences in z)."""
        p = z.size
        h = rel * np.maximum(np.abs(z), 1.0)
        Z = np.vstack([z[None, :] + np.diag(h), z[None, :] - np.diag(h)])
        lo, hi = self.bounds
        Z = np.clip(Z, lo, hi)
        span = np.diag(Z[:p] - Z[p:])
        systems0 = self.systems(z[None, :])
        systems = self.systems(Z)
        Jz, Jb = [], []
        ncols = [A.shape[2] for _, A in systems0]
        offsets = np.concatenate([[0], np.cumsum(ncols)])
        for li, ((b, A), (b0, A0)) in enumerate(zip(systems, systems0, strict=True)):
            beta = betas[li][0]
            r = b - np.einsum("kmc,c->km", A, beta)
            Jz.append(((r[:p] - r[p:]) / span[:, None]).T)
            block = np.zeros((b0.shape[1], int(offsets[-1])))
            block[:, offsets[li] : offsets[li + 1]] = -A0[0]
            Jb.append(block)
        return np.hstack([np.vstack(Jz), np.vstack(Jb)])

    @property
    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        ps = self.stage.params
        return (np.array([p.to_z(p.lower) for p in ps]), np.array([p.to_z(p.upper) for p in ps]))


def _solve(
    prob: _Problem,
    z0: np.ndarray,
    *,
    fixed: dict[int, float] | None = None,
    max_nfev: int | None = None,
    tol: float = 1e-8,
) -> tuple[np.ndarray, float]:
    """Least squares from z0 (with some coordinates held); the optimum and its squared error."""
    fixed = fixed or {}
    free = np.array([i for i in range(z0.size) if i not in fixed], dtype=int)
    lo, hi = prob.bounds

    def full(zf: np.ndarray) -> np.ndarray:
        z = z0.copy()
        for i, v in fixed.items():
            z[i] = v
        z[free] = zf
        return z

    start = np.clip(z0[free], lo[free] + 1e-12, hi[free] - 1e-12)
    if free.size == 0:
        r = prob.fun(full(start))
        return full(start), float(r @ r)
    res = least_squares(
        lambda zf: prob.fun(full(zf)),
        start,
        jac=lambda zf: prob.jac(full(zf))[:, free],
        bounds=(lo[free], hi[free]),
        method="trf",
        x_scale=1.0,
        xtol=tol * 10,
        ftol=tol,
        gtol=tol,
        max_nfev=max_nfev,
    )
    return full(res.x), float(2.0 * res.cost)


def _quantile(dof: int) -> float:
    return float(student_t.ppf(0.5 + CONFIDENCE / 2, max(dof, 1)))


def fit_stage(
    stage_name: str,
    logs: Sequence[LogRecord],
    setup: Setup,
    *,
    start: Mapping[str, float] | None = None,
    hold: str = "foh",
    profile: bool = True,
) -> StageResult:
    """Fit one stage to the logs.

    Parameters
    ----------
    stage_name : {"stiffness", "grip", "actuator"}
    logs : sequence of LogRecord
    setup : Setup
        The vehicle: the fixed figures, the starting values and the tire model.
    start : mapping, optional
        Starting values of some parameters, SI (the grip stage starts from the stiffness
        stage's estimates).
    hold : {"foh", "zoh"}
        How the logged input (steering angle, motor voltage) varies between samples:
        ``"foh"`` linearly (a continuous signal sampled: the discretisation is exact for a
        piecewise-linear input), ``"zoh"`` held (a digital command held over each sample
        step: exact for that). A held model of a continuous input lags it by half a step,
        which biases the estimates where the log determines them weakly.
    profile : bool
        Check each linearised interval and replace it by the profile-likelihood one where
        the model is not linear enough over it (see the module notes).

    Returns
    -------
    StageResult

    Raises
    ------
    FitError
        A log without a column the stage needs, or no usable data.
    """
    start = dict(start or {})
    if hold not in ("foh", "zoh"):
        raise FitError(f"hold = {hold!r}: must be 'foh' or 'zoh'")
    needs = {
        "stiffness": (("steering_angle", "motor_angle"), ("speed",), ("yaw_rate",)),
        "grip": (("steering_angle", "motor_angle"), ("speed",), ("yaw_rate",)),
        "actuator": (("motor_voltage",), ("motor_angle",)),
    }[stage_name]
    for log in logs:
        for group in needs:
            if not any(log.has(s) for s in group):
                from .logs import SIGNALS

                cols = " or ".join(repr(SIGNALS[s].column) for s in group)
                alt = " or give a constant speed with --speed" if group == ("speed",) else ""
                raise FitError(
                    f"{log.path}: the {stage_name} fit needs column {cols}, which "
                    f"the log does not have (or has no number in); map it with "
                    f"--columns{alt}"
                )
    notes: list[str] = []
    if stage_name == "actuator":
        stage: _Stage = _Actuator(setup, min(log.step for log in logs), hold)
        segs, n = _segments(logs, setup, "actuator", stage.outputs)
    else:
        segs, n = _segments(logs, setup, stage_name, _Stiffness.outputs)
        cf = start.get("cornering_stiffness_front_axle")
        cr = start.get("cornering_stiffness_rear_axle")
        first = (cf, cr) if cf is not None and cr is not None else None
        if stage_name == "stiffness":
            stage = _Stiffness(setup, first, hold)
        else:
            peak = max(
                (float(np.nanmax(np.abs(s.y[:, 1]))) for s in segs if np.isfinite(s.y[:, 1]).any()),
                default=0.0,
            )
            stage = _Grip(setup, segs, first, peak, hold)
    notes += n
    if not segs:
        raise FitError(
            f"the {stage_name} fit has no usable data: no log has {MIN_RUN} "
            "consecutive samples with its input"
            + (f" at {MIN_SPEED:g} m/s or faster" if stage_name != "actuator" else "")
        )
    prob = _Problem(stage, segs, len(logs))
    ps = stage.params
    z0 = np.array([p.to_z(start.get(p.name, p.start)) for p in ps])
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        # first pass: preliminary weights, so a loose optimum will do
        z, _ = _solve(prob, z0, tol=1e-6)
        # second pass: weights from each log's and output's residual level
        res, _ = prob.residuals(z[None, :])
        r = res[0]
        k = 0
        for li, ss in enumerate(prob.by_log):
            for o in range(len(stage.outputs)):
                m = sum(int(prob.masks[s.index][o].sum()) for s in ss)
                if m:
                    rms = float(np.sqrt(np.mean(r[k : k + m] ** 2))) / prob.weights[li, o]
                    if rms > 0 and math.isfinite(rms):
                        prob.weights[li, o] = 1.0 / rms
                k += m
        z, ssr = _solve(prob, z)
        res, betas = prob.residuals(z[None, :])
        J = prob.full_jacobian(z, betas)
    p = z.size
    dof = prob.rows - p - prob.n_lin
    if dof < 1:
        raise FitError(
            f"the {stage_name} fit has {prob.rows} residuals for {p + prob.n_lin} "
            "parameters: give a longer log"
        )
    s2 = ssr / dof
    tq = _quantile(dof)
    # covariance of (z, β): s² (JᵀJ)⁻¹, with the near null directions of z found on the
    # Jacobian projected onto the complement of the nuisance's
    Jz, Jb = J[:, :p], J[:, p:]
    if Jb.shape[1]:
        Q, _ = np.linalg.qr(Jb)
        Jp = Jz - Q @ (Q.T @ Jz)
    else:
        Jp = Jz
    norms = np.linalg.norm(Jp, axis=0)
    null = norms <= 1e-12 * max(float(norms.max()), 1e-300)
    Jn = Jp / np.where(null, 1.0, norms)
    _, sv, Vt = np.linalg.svd(Jn, full_matrices=False)
    weak = sv <= NEAR_SINGULAR * sv[0] if sv.size and sv[0] > 0 else np.ones(sv.size, bool)
    for j in np.flatnonzero(weak):
        null |= np.abs(Vt[j]) > 0.3
    with np.errstate(all="ignore"):
        cov = s2 * np.linalg.pinv(J.T @ J)
    cov_z = cov[:p, :p]
    std_z = np.sqrt(np.maximum(np.diag(cov_z), 0.0))
    std_z[null] = np.inf
    values = {pp.name: float(pp.from_z(z[i])) for i, pp in enumerate(ps)}
    # the reported parameters
    rep = [i for i, pp in enumerate(ps) if pp.reported]
    names = [ps[i].name for i in rep]
    scale = np.array([ps[i].from_z(1.0) - ps[i].from_z(0.0) for i in rep])
    cov_si = cov_z[np.ix_(rep, rep)] * np.outer(scale, scale)
    estimates = []
    for i in rep:
        pp = ps[i]
        if np.isfinite(std_z[i]) and std_z[i] > 0:
            lo_z, hi_z, method = _interval_ends(prob, z, cov_z, i, tq, s2, ssr, profile)
        else:
            lo_z, hi_z, method = -math.inf, math.inf, "linearised"
        estimates.append(
            _estimate(pp, z[i], lo_z, hi_z, std_z[i], method, stage_name, bool(null[i]))
        )
    base = list(estimates)
    for name, value, grad, unit in stage.derived(values, cov_si, names):
        var = float(grad @ cov_si @ grad)
        bad = any(not e.identifiable for e in base if grad[names.index(e.field)] != 0)
        sd = math.sqrt(max(var, 0.0)) if not bad else math.inf
        estimates.append(
            _derived(name, value, sd, tq, unit, stage_name, positive=name != "understeer_gradient")
        )
    fits, traces = _fits(prob, z, betas, cov, tq, logs)
    if stage_name == "stiffness":
        notes += _linear_range_notes(prob, logs, setup)
    return StageResult(
        stage=stage_name,
        estimates=tuple(estimates),
        fits=MappingProxyType(fits),
        traces=tuple(traces),
        values=MappingProxyType(values),
        covariance=cov_si,
        names=tuple(names),
        dof=int(dof),
        s2=float(s2),
        outputs=stage.outputs,
        notes=tuple(notes),
        logs=tuple(log.path for log in logs),
        hold=hold,
    )


def _linear_range_notes(prob: _Problem, logs: Sequence[LogRecord], setup: Setup) -> list[str]:
    mu = friction_of(setup)
    out = []
    for li, ss in enumerate(prob.by_log):
        ay = [np.abs(s.y[prob.masks[s.index][1], 1]) for s in ss if prob.masks[s.index][1].any()]
        if not ay:
            continue
        peak = float(np.percentile(np.concatenate(ay), 99))
        use = peak / (mu * GRAVITY)
        if use > LINEAR_SHARE:
            out.append(
                f"{logs[li].path}: |a_y| reaches {peak:.3g} m/s² ({use:.0%} of μ g with "
                f"μ = {mu:g}), where a Fiala tire's force is {_fiala_softening(use):.0%} "
                "below the linear one: a stiffness fitted on the linear model is low by "
                "up to that much; the grip fit (--fit grip) uses the nonlinear model"
            )
    return out


def _fiala_softening(use: float) -> float:
    """1 − F / (C α) of a Fiala tire at friction use F / (μ F_z) = ``use`` (small angles)."""
    if use >= 1.0:
        return 1.0
    # F / (μ F_z) = 3 s − 3 s² + s³ with s = C α / (3 μ F_z); F / (C α) = 1 − s + s² / 3
    s = 1.0 - (1.0 - use) ** (1.0 / 3.0)
    return s - s * s / 3.0


def _interval_ends(
    prob: _Problem,
    z: np.ndarray,
    cov_z: np.ndarray,
    i: int,
    tq: float,
    s2: float,
    ssr: float,
    profile: bool,
) -> tuple[float, float, str]:
    """The ends of parameter i's interval (z coordinates) and how they were found.

    Each end is first the linearised one, z_i ± t σ_i. It is checked by evaluating the
    squared error there, the other parameters moved as the linearisation says they follow
    (along cov[:, i]): it should have risen by t² s². Where it rose within
    :data:`LINEARITY_TOLERANCE` of that, the end stands; where the end lies beyond the
    parameter's bound (a dead band or a delay near 0), the bound is the end; otherwise the
    end is the profile-likelihood one (:func:`_profile`).
    """
    sd = math.sqrt(cov_z[i, i])
    d = cov_z[:, i] / sd  # the others follow the parameter as the linearisation says
    lo, hi = prob.bounds
    want = tq * tq * s2
    ends, how = [], set()
    for sign in (-1.0, 1.0):
        x = z[i] + sign * tq * sd
        bound = lo[i] if sign < 0 else hi[i]
        if (sign < 0 and x <= bound) or (sign > 0 and x >= bound):
            ends.append(float(bound))
            how.add("bound")
            continue
        if not profile:
            ends.append(float(x))
            how.add("linearised")
            continue
        zt = np.clip(z + sign * tq * d, lo, hi)
        r = prob.fun(zt)
        rise = float(r @ r) - ssr
        if abs(rise - want) <= LINEARITY_TOLERANCE * want:
            ends.append(float(x))
            how.add("linearised")
        else:
            ends.append(_profile(prob, z, i, want, ssr, sd, sign))
            how.add("profile")
    method = "profile" if "profile" in how else "linearised"
    return ends[0], ends[1], method


def _profile(
    prob: _Problem, z: np.ndarray, i: int, target: float, ssr: float, sd: float, sign: float
) -> float:
    """The profile-likelihood end of parameter i on one side: where the squared error, the
    other parameters refitted, has risen by ``target``; the bound where it does not."""
    lo, hi = prob.bounds
    bound = lo[i] if sign < 0 else hi[i]
    cache: dict[float, float] = {}

    def rise(x: float) -> float:
        if x not in cache:
            _, s = _solve(prob, z, fixed={i: x}, max_nfev=30)
            cache[x] = s - ssr - target
        return cache[x]

    step = _quantile(1000) * sd
    inner, outer = z[i], None
    for _ in range(10):
        x = z[i] + sign * step
        if (sign < 0 and x <= bound) or (sign > 0 and x >= bound):
            x = bound
        if rise(x) >= 0:
            outer = x
            break
        inner = x
        if x == bound:
            return float(bound) if math.isfinite(bound) else sign * math.inf
        step *= 2.0
    if outer is None:
        return sign * math.inf
    a, b = inner, outer  # rise(a) < 0 <= rise(b): bisect
    for _ in range(7):
        m = 0.5 * (a + b)
        if rise(m) >= 0:
            b = m
        else:
            a = m
    return 0.5 * (a + b)


def _estimate(
    p: Param,
    z: float,
    lo_z: float,
    hi_z: float,
    std_z: float,
    method: str,
    stage: str,
    singular: bool,
) -> Estimate:
    value = float(p.from_z(z))
    lo = float(p.from_z(lo_z)) if math.isfinite(lo_z) else -math.inf
    hi = float(p.from_z(hi_z)) if math.isfinite(hi_z) else math.inf
    std = float(abs(p.from_z(std_z) - p.from_z(0.0))) if math.isfinite(std_z) else None
    if p.kind == "offset":
        lo = max(lo, p.lower)
        hi = min(hi, p.upper)
    reason = ""
    at_bound = p.kind == "scale" and not (p.lower * 1.01 < value < p.upper / 1.01)
    if singular:
        reason = "the logs do not excite it (its direction of the Jacobian is near null)"
    elif at_bound:
        reason = (
            f"the fit ran to the end of its search, {value:.3g} {p.unit} (a factor "
            f"{p.upper / p.start:.3g} from the vehicle's value): the logs do not hold it"
        )
    elif p.kind == "scale" and not (lo > 0 and math.isfinite(hi) and hi / lo <= DECADE):
        reason = f"its {CONFIDENCE:.0%} interval spans more than a decade" + (
            f" ({lo:.3g} to {hi:.3g} {p.unit})" if math.isfinite(hi) and lo > 0 else ""
        )
    elif p.kind == "offset" and not (max(value - lo, hi - value) <= p.scale):
        reason = f"its {CONFIDENCE:.0%} interval is wider than ±{p.scale:.3g} {p.unit}"
    if reason:
        return Estimate(
            field=p.name,
            value=None,
            ci_low=None,
            ci_high=None,
            unit=p.unit,
            identifiable=False,
            stage=stage,
            interval=method,
            std=std,
            reason=reason,
        )
    return Estimate(
        field=p.name,
        value=value,
        ci_low=lo,
        ci_high=hi,
        unit=p.unit,
        identifiable=True,
        stage=stage,
        interval=method,
        std=std,
    )


def _derived(
    name: str, value: float, sd: float, tq: float, unit: str, stage: str, *, positive: bool
) -> Estimate:
    lo, hi = value - tq * sd, value + tq * sd
    reason = ""
    if not math.isfinite(sd):
        reason = "it depends on a parameter that is not identifiable"
    elif positive and not (lo > 0 and hi / lo <= DECADE):
        reason = f"its {CONFIDENCE:.0%} interval spans more than a decade"
        if value <= 0:
            reason += f" (the estimate {value:.3g} {unit} is not positive)"
    if reason:
        return Estimate(
            field=name,
            value=None,
            ci_low=None,
            ci_high=None,
            unit=unit,
            identifiable=False,
            stage=stage,
            interval="delta method",
            std=sd if math.isfinite(sd) else None,
            reason=reason,
        )
    return Estimate(
        field=name,
        value=value,
        ci_low=lo,
        ci_high=hi,
        unit=unit,
        identifiable=True,
        stage=stage,
        interval="delta method",
        std=sd,
    )


def _quality(y: np.ndarray, yhat: np.ndarray) -> tuple[float, float]:
    e = y - yhat
    dev = y - y.mean()
    den = float(dev @ dev)
    nrmse = math.sqrt(float(e @ e) / den) if den > 0 else math.inf
    vy = float(np.var(y))
    vaf = 100.0 * (1.0 - float(np.var(e)) / vy) if vy > 0 else -math.inf
    return nrmse, vaf


def _fits(
    prob: _Problem,
    z: np.ndarray,
    betas: list[np.ndarray],
    cov: np.ndarray,
    tq: float,
    logs: Sequence[LogRecord],
) -> tuple[dict[str, LogFit], list[Trace]]:
    """Fit quality, biases and traces per log, at the optimum (nuisance included)."""
    st = prob.stage
    q = len(st.outputs)
    p = z.size
    sims = {s.index: st.simulate(z[None, :], s) for s in prob.segs}
    fits: dict[str, LogFit] = {}
    traces: list[Trace] = []
    offset = p
    for li, ss in enumerate(prob.by_log):
        beta = betas[li][0]
        meas: dict[int, list[np.ndarray]] = {o: [] for o in range(q)}
        pred: dict[int, list[np.ndarray]] = {o: [] for o in range(q)}
        for j, s in enumerate(ss):
            Y, G = sims[s.index]
            yhat = Y[0].copy()
            if st.n_free:
                yhat += np.einsum("noc,c->no", G[0], beta[j * st.n_free : (j + 1) * st.n_free])
            for o in range(q):
                c = prob.bias_cols[li][o]
                if c is not None:
                    yhat[:, o] += beta[c]
                m = prob.masks[s.index][o]
                meas[o].append(s.y[m, o])
                pred[o].append(yhat[m, o])
            traces.append(
                Trace(
                    log=logs[li].path,
                    time=s.time,
                    measured={st.outputs[o]: s.y[:, o] for o in range(q)},
                    predicted={st.outputs[o]: yhat[:, o] for o in range(q)},
                )
            )
        nr, va = {}, {}
        n = 0
        for o in range(q):
            if meas[o] and sum(a.size for a in meas[o]):
                y, yh = np.concatenate(meas[o]), np.concatenate(pred[o])
                nr[st.outputs[o]], va[st.outputs[o]] = _quality(y, yh)
                n += y.size
        biases = {}
        for o in range(q):
            c = prob.bias_cols[li][o]
            if c is not None:
                sd = math.sqrt(max(cov[offset + c, offset + c], 0.0))
                v = float(beta[c])
                biases[str(st.biases[o])] = Estimate(
                    field=str(st.biases[o]),
                    value=v,
                    ci_low=v - tq * sd,
                    ci_high=v + tq * sd,
                    unit=st.output_units[o],
                    identifiable=True,
                    stage=st.name,
                    std=sd,
                )
        offset += betas[li].shape[1]
        fits[logs[li].path] = LogFit(
            nrmse=MappingProxyType(nr),
            vaf=MappingProxyType(va),
            samples=n,
            biases=MappingProxyType(biases),
        )
    return fits, traces


def predict(
    result: StageResult, logs: Sequence[LogRecord], setup: Setup
) -> tuple[dict[str, LogFit], list[Trace]]:
    """Predict other logs with a stage's fitted parameters (cross-validation).

    The model's parameters are held at ``result``'s values; only each log's nuisance (the
    initial states and the sensor biases, which belong to the log and not to the vehicle)
    is estimated on the log itself. Returns the fit quality and the traces per log.
    """
    name = result.stage
    values = dict(result.values)
    if name == "actuator":
        stage: _Stage = _Actuator(setup, min(log.step for log in logs), result.hold)
        segs, _ = _segments(logs, setup, name, stage.outputs)
    else:
        segs, _ = _segments(logs, setup, name, _Stiffness.outputs)
        cf, cr = (values["cornering_stiffness_front_axle"], values["cornering_stiffness_rear_axle"])
        if name == "stiffness":
            stage = _Stiffness(setup, (cf, cr), result.hold)
        else:
            peak = max(
                (float(np.nanmax(np.abs(s.y[:, 1]))) for s in segs if np.isfinite(s.y[:, 1]).any()),
                default=0.0,
            )
            stage = _Grip(
                setup, segs, (cf, cr), min(peak, values["friction"] * GRAVITY), result.hold
            )
    if not segs:
        return {}, []
    prob = _Problem(stage, segs, len(logs))
    ps = stage.params
    z = np.array([p.to_z(values.get(p.name, p.start)) for p in ps])
    fixed = {i: float(z[i]) for i, p in enumerate(ps) if p.reported}
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        if len(fixed) < len(ps):  # the grip stage's initial states
            z, _ = _solve(prob, z, fixed=fixed)
        _, betas = prob.residuals(z[None, :])
    cov = np.zeros((z.size + prob.n_lin,) * 2)
    return _fits(prob, z, betas, cov, 0.0, logs)

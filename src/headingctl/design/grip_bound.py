"""The time-optimal bound with grip: the fastest heading step of the nonlinear single-track plant.

:mod:`.bound` answers "how fast could any controller settle a heading step?" on the
*linear* plants, whose tire force grows without limit. This module answers it on the
nonlinear single-track plant of :mod:`headingctl.models.single_track` (full slip
kinematics, a tire model of :mod:`headingctl.models.tires` that saturates at μ F_z),
under the same steering-rate limit ρ and angle limit δ_max, so that the bound knows
the road's grip: no controller, however clever, turns the vehicle faster than the
tires allow.

The problem
-----------
At constant speed V the plant's states are x = (v_y, r, ψ, δ) (lateral velocity,
yaw rate, heading, front-wheel angle) and its input the steering rate u = δ̇
(the actuator limits bind on δ̇ and δ, as in :mod:`.bound`); the position does not
act on them and is left out. From rest (x = 0), find the smallest T such that

* |u| ≤ ρ and |δ| ≤ δ_max throughout;
* the heading is in the settling band, |ψ − Δθ| ≤ band · |Δθ|, from T on;
* the plant comes to rest in the band by the end of the horizon: v_y = r = δ = 0
  (the equilibrium of straight driving, so it then stays there for ever).

This is the linear bound's ``terminal="rest"``: for the paper's vehicle at 4, 10 and
20 m/s it equals ``terminal="free"`` (the default, which :mod:`.search` uses) to the
sample, so the two bounds compare directly.

Method
------
Direct collocation (CasADi's Opti with IPOPT): two phases with free durations,
[0, T] (the approach, ``intervals`` = :data:`INTERVALS` intervals) and [T, T + T₂]
(the settling to rest with the heading in the band, as many intervals); the steering
rate is constant on each interval and the states are polynomials of degree
:data:`DEGREE` matching the dynamics at the Radau points (the band is imposed at every
grid and collocation point, the angle limit at the grid points, where a
piecewise-linear δ takes its extremes). The objective is T alone. The settling
intervals are no longer than the approach's (T₂ / m ≤ T / n for m settling and n
approach intervals), so that the band is checked as finely after T as before, and
the manoeuvre ends within the horizon (T + T₂ ≤ ``horizon``); after it the plant is
at rest. Where that cap on T₂ holds the bound back — its multiplier says doubling it
would save more than :data:`CAP_MULTIPLIER` of T — the settling phase is doubled in
length and in intervals and the programme solved again, as long as that pays, up to
:data:`SETTLING_GROWTH` × n intervals: a 1° step at 20 m/s approaches in 0.21 s but
needs longer to settle its tires, and the bound with m = n was 17 % too long.

The plant's right-hand side is
:func:`headingctl.models.single_track.single_track_rhs` itself, evaluated on CasADi
symbols (the tire kernels are written in numpy ufuncs, which CasADi overloads), so the
bound is the plant's and no second copy of the model exists. The programme is built
once per tire model, plant form and interval counts, with every number a parameter
(the speed, the vehicle, μ, the limits, the band, the horizon), and re-solved for each
call; identical calls are answered from a cache (:func:`grip_bound`). On this 2-core
machine, shared, building one takes 0.6-1.2 s and a solve 0.15-0.3 s (IPOPT, 20-40
iterations of about 7 ms) for the paper's vehicle and a 20° step.

IPOPT starts from T₀, the kinematic optimum (the triangle or trapezoid in δ of
:mod:`.bound`) on the wheelbase l + K V² (K the understeer gradient), or the time
the grip-limited yaw rate μ g / V needs if that is longer, with the heading rising
smoothly over the approach and everything else zero. Starting from the linear bound's
extremal trajectory instead ("warm start") gives the same bounds in as many
iterations (22-58 against 24-36 at 4, 10, 20 m/s and μ 0.8, 0.9) and costs the LP
bound's 0.1-0.25 s on top, so it is not done. A start closer in shape, with the
steering rate at its limits, takes interior-point iterations to leave the bounds:
3-8 times as many.

Accuracy
--------
With ``INTERVALS = 60`` the bound moves by at most 0.16 ms when the intervals are
doubled (paper's vehicle, 20°, 4-20 m/s, Fiala at μ 0.8 and 0.9, linear tires), and a
re-simulation of its steering-rate history by :func:`scipy.integrate.solve_ivp`
(Radau, rtol 1e-10) stays in the band from T on to within 3.4e-5 of the step (the
extremal trajectory rides the band's edge, so the band is met to the
discretisation's error, as the linear bound meets it between its samples), and comes
to rest. A piecewise-constant rate restricts the steering histories, so the bound is
at most that much above the continuous optimum, and not measurably below it.

Agreement with the linear bound
-------------------------------
With linear tires and ``small_angle=True`` the plant *is* the linear dynamic bicycle
(above the regularization speed of 1 m/s), so the two bounds solve the same problem
and agree to their discretisations: for the paper's vehicle and a 20° step,
1.6480 / 1.0113 / 0.7012 s against the LP's 1.650 / 1.015 / 0.705 s (5 ms samples;
1.648 / 1.012 / 0.702 s at 1 ms) at 4 / 10 / 20 m/s. With the full kinematics and
Fiala tires at μ 2 it is 1.6435 / 1.0079 / 0.7343 s: within 1 % of the LP bound where
the tires stay near linear (at 4 and 10 m/s, where no axle uses more than 40 % of its
grip), but 4 % longer at 20 m/s, where the axles use 64 % of even μ = 2: the Fiala
force is F = C_α tan α (1 − s + s²/3) with s = C_α |tan α| / (3 μ F_z), so it falls
below linear long before it saturates (10 % at a tenth of the slide angle, 23 % at a
quarter). atan and cos δ differ from their small-angle forms by O(angle²).

Which limit binds
-----------------
The record names the limit that holds the bound back most, in ``binding``: the one
with the largest elasticity −d ln T / d ln(limit) — by how many per cent the bound
would shorten per per cent more steering rate ρ, steering angle δ_max or friction μ.
They come from the solution's multipliers (the envelope theorem: dT/dp = ∂L/∂p of the
programme's Lagrangian, which forward differences of re-solved bounds confirm to
0.2 %), so they cost one function evaluation. On the kinematic plant with the rate
limit alone T ∝ ρ^(−1/2) (elasticity 1/2); for the paper's vehicle at 20 m/s and μ 0.9
they are 0.28 (rate) and 0.37 (grip), at 10 m/s 0.47 and −0.006. The record also
gives the share of the approach [0, T] during which each limit is reached (to
:data:`AT_LIMIT` of it): |u| ≥ 0.99 ρ, |δ| ≥ 0.99 δ_max, and an axle's |F_y| ≥
0.99 μ F_z. That share alone would miss the grip where it binds: the Fiala curve
flattens well before μ F_z, so at 20 m/s and μ 0.9 the bound is 21 % longer than the
linear one while no axle reaches 0.99 μ F_z (the rear peaks at 0.989). A linear tire
has no grip limit: μ does not enter the plant, its elasticity is 0, and its friction
use may exceed 1 (the trajectory then needs more grip than μ).

For design
----------
The design search (:mod:`.search`) is not wired to this bound yet. With a friction
coefficient μ it should call ``grip_bound(setup, speed, spec.step, friction=mu,
band=spec.band, horizon=spec.duration)`` once per speed (the set-up's tire model and
its actuator's limits), report ``bound.time`` as the time-optimal bound,
``settling_time / bound.time`` as the ratio and ``bound.binding`` as the limit that
binds at that speed (``grip_elasticity`` etc. say by how much), and draw
``bound.heading`` against ``bound.t`` as the time-optimal trajectory; without one
(``--friction none``) it keeps :func:`.bound.setup_time_optimal_bound`. The call is
cached, so the search, its report and its figures may each ask for it. A candidate
simulated on the nonlinear plant does not settle before ``bound.time`` (less the
settling metric's interpolation, one sample); ``bound.feasible`` is false, with
IPOPT's ``status``, where no controller can settle the step within the run.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import threading
from contextlib import contextmanager
from typing import Any

import numpy as np

from .. import ranges
from ..errors import HeadingctlError, ParameterError
from ..models.bicycle import understeer_gradient, warn_if_critical
from ..models.single_track import SingleTrackParams, outputs, single_track_rhs
from ..models.tires import Linear, TireModel
from ..numfmt import quantity, summary
from ..params import Setup
from ..ranges import Range
from ..units import DEG
from .bound import MAX_HORIZON, MAX_STEERING_RATE, _kinematic_estimate

__all__ = [
    "AT_LIMIT",
    "DEGREE",
    "INTERVALS",
    "LIMITS",
    "GripBound",
    "grip_bound",
]

#: The limits a bound can be held by, as :attr:`GripBound.binding` names them.
LIMITS: tuple[str, ...] = ("steering rate", "steering angle", "grip")
#: Collocation intervals of each phase (approach and settling) by default.
INTERVALS = 60
#: Degree of the collocation polynomials (Radau points: order 2·DEGREE − 1 at the grid).
DEGREE = 3
#: A limit counts as reached at this fraction of it (rate, angle, or μ F_z of an axle).
AT_LIMIT = 0.99
#: IPOPT's iteration limit (the solves here take 15-40, up to 250 near the critical speed).
MAX_ITERATIONS = 1000
#: MUMPS's relative pivot tolerance (IPOPT's default 1e-6 and up as needed). At the default,
#: proving a step infeasible within a short horizon took 20-40 s (its factors fill in as
#: it pivots in IPOPT's restoration phase); at 1e-8 it takes 1.5-3 s, and the bounds that
#: are solved do not change (by 1e-7 s at most).
MUMPS_PIVOT_TOLERANCE = 1e-8
#: The settling phase is lengthened when doubling its longest length would save more than
#: this share of the bound, to first order (the multiplier of its cap).
CAP_MULTIPLIER = 1e-3
#: Largest settling phase, in approaches' lengths (and intervals).
SETTLING_GROWTH = 8

#: The arguments' ranges (speed: :data:`headingctl.ranges.SPEED`, friction:
#: :data:`headingctl.ranges.FRICTION`).
_TARGET = Range("rad", gt=0.0, le=math.pi, magnitude=True)
_RATE = Range("rad/s", gt=0.0, le=MAX_STEERING_RATE)
_ANGLE = Range("rad", gt=0.0, lt=math.pi / 2)
_BAND = Range("-", gt=0.0, lt=1.0)
_HORIZON = Range("s", gt=0.0, le=MAX_HORIZON)
_INTERVALS = Range("-", ge=10, le=400, integer=True)


@dataclasses.dataclass(frozen=True, slots=True, kw_only=True)
class GripBound:
    """The minimum-time heading step of the nonlinear plant and its trajectory.

    Attributes
    ----------
    time : float [s]
        T, the bound: the first time from which the heading can stay in the band
        (and come to rest in it); ``inf`` unless ``feasible``.
    feasible : bool
        Whether IPOPT solved the programme (``status`` says how it ended otherwise:
        ``"Infeasible_Problem_Detected"`` when the step cannot be settled within the
        horizon).
    status : str
        IPOPT's return status.
    iterations : int
        IPOPT's iterations (of every solve, where the settling phase was lengthened).
    rest_time : float [s]
        T + T₂, when the plant is at rest in the band on the returned trajectory (any
        time from the least needed up to 2 T will do; it is not minimised).
    binding : str
        The limit that holds the bound back most, one of :data:`LIMITS`: the largest
        of the three elasticities (see the module notes); ``""`` unless ``feasible``.
    rate_elasticity, angle_elasticity, grip_elasticity : float [-]
        −d ln T / d ln(limit) for ρ, δ_max and μ: the share by which the bound
        shortens per share more of the limit (0 unless ``feasible``).
    rate_share, angle_share, grip_share : float [-]
        Share of [0, T] during which the steering rate, the steering angle, or the
        grip of an axle is at :data:`AT_LIMIT` of its limit.
    peak_lateral_acceleration : float or None [m/s^2]
        Largest |a_y| over the trajectory (≤ μ g with a saturating tire); ``None``
        unless ``feasible``.
    peak_friction_use_front_axle, peak_friction_use_rear_axle : float or None [-]
        Largest |F_y| / (μ F_z) of each axle (above 1 only with a linear tire).
    t : ndarray [s], shape (n,)
        Times of the trajectory: the grid and collocation points of both phases,
        n = 2 · intervals · DEGREE + 1.
    heading, steering_angle, steering_rate : ndarray [rad, rad, rad/s], shape (n,)
        ψ, δ and δ̇ (δ̇ is the constant rate of the interval that ends at or contains
        each time; at t = 0 the first interval's).
    yaw_rate, lateral_velocity : ndarray [rad/s, m/s], shape (n,)
    lateral_acceleration : ndarray [m/s^2], shape (n,)
        a_y = (F_yf cos δ + F_yr) / m.
    friction_use_front_axle, friction_use_rear_axle : ndarray [-], shape (n,)
        |F_y| / (μ F_z) of each axle.
    speed : float [m/s]
    step : float [rad]
        Heading step Δθ (positive: to the left).
    band : float [-]
    horizon : float [s]
    steering_rate_limit, steering_limit : float [rad/s, rad]
    friction : float [-]
        μ.
    tire : str
        The tire model's name.
    small_angle : bool
        Whether the plant's small-angle form was used (comparisons only).
    intervals, settling_intervals : int
        Collocation intervals of the approach and of the settling phase.
    """

    time: float
    feasible: bool
    status: str
    iterations: int
    rest_time: float
    binding: str
    rate_elasticity: float
    angle_elasticity: float
    grip_elasticity: float
    rate_share: float
    angle_share: float
    grip_share: float
    peak_lateral_acceleration: float | None
    peak_friction_use_front_axle: float | None
    peak_friction_use_rear_axle: float | None
    t: np.ndarray = dataclasses.field(repr=False, compare=False)
    heading: np.ndarray = dataclasses.field(repr=False, compare=False)
    steering_angle: np.ndarray = dataclasses.field(repr=False, compare=False)
    steering_rate: np.ndarray = dataclasses.field(repr=False, compare=False)
    yaw_rate: np.ndarray = dataclasses.field(repr=False, compare=False)
    lateral_velocity: np.ndarray = dataclasses.field(repr=False, compare=False)
    lateral_acceleration: np.ndarray = dataclasses.field(repr=False, compare=False)
    friction_use_front_axle: np.ndarray = dataclasses.field(repr=False, compare=False)
    friction_use_rear_axle: np.ndarray = dataclasses.field(repr=False, compare=False)
    speed: float
    step: float
    band: float
    horizon: float
    steering_rate_limit: float
    steering_limit: float
    friction: float
    tire: str
    small_angle: bool
    intervals: int
    settling_intervals: int

    def __repr__(self) -> str:
        what = (
            f"{quantity(self.time, 's')}, {self.binding} binds"
            if self.feasible
            else f"not solved ({self.status})"
        )
        return summary(
            "GripBound",
            what,
            f"a {quantity(abs(self.step) / DEG, '°')} step at {quantity(self.speed, 'm/s')}, "
            f"{self.tire} tires, μ {self.friction:.4g}, steering rate ≤ "
            f"{quantity(self.steering_rate_limit / DEG, '°/s')}, angle ≤ "
            f"{quantity(self.steering_limit / DEG, '°')}",
            f"peak a_y {quantity(self.peak_lateral_acceleration, 'm/s^2')}"
            if self.feasible
            else "",
        )


# ---------------------------------------------------------------------------
# CasADi


def _casadi() -> Any:
    try:
        import casadi
    except ImportError:
        raise HeadingctlError(
            'the grip-aware bound needs CasADi: pip install "headingctl[optimal]"'
        ) from None
    return casadi


@contextmanager
def _numpy_on_casadi(ca: Any) -> Any:
    """numpy ufuncs on CasADi symbols give CasADi expressions (restored afterwards).

    The tire kernels and :func:`single_track_rhs` are written in numpy ufuncs;
    CasADi's numpy mode 1 maps them to its own functions (without it CasADi warns).
    """
    old = ca.GlobalOptions.getNumpyMode()
    ca.GlobalOptions.setNumpyMode(1)
    try:
        yield
    finally:
        ca.GlobalOptions.setNumpyMode(old)


#: Plant parameters of the programme, in the order of single_track_rhs's after the speed
#: (SingleTrackParams.kernel_arguments), and the place of μ among them.
_PLANT_ARGS = 11
_FRICTION = 6


class _Programme:
    """The collocation programme for one tire model and plant form, every number a parameter.

    Variables are scaled: times by a guess T₀, the heading by Δθ, the angle by δ_max,
    the yaw rate by Δθ / T₀, the lateral velocity by l Δθ / T₀, the rate by ρ.
    """

    def __init__(
        self,
        tire: type[TireModel],
        tire_args: int,
        small_angle: bool,
        intervals: int,
        settling: int,
    ) -> None:
        ca = _casadi()
        self.lock = threading.Lock()
        n, m = self.n, self.m = intervals, settling
        d = DEGREE
        N = n + m
        tau = np.array([0.0, *ca.collocation_points(d, "radau")])
        # Lagrange basis on tau: C[j, r] = l_j'(tau_r), D[j] = l_j(1)
        C = np.zeros((d + 1, d + 1))
        D = np.zeros(d + 1)
        for j in range(d + 1):
            basis = np.poly1d([1.0])
            for r in range(d + 1):
                if r != j:
                    basis *= np.poly1d([1.0, -tau[r]]) / (tau[j] - tau[r])
            D[j] = basis(1.0)
            C[j] = np.polyder(basis)(tau)
        self.tau, self.weights = tau, _radau_weights(tau)

        # the plant: ẋ_scaled = f(x_scaled, u_scaled; P) in physical time
        x = ca.SX.sym("x", 4)
        u = ca.SX.sym("u")
        P = ca.SX.sym("P", 1 + _PLANT_ARGS + tire_args + 4)  # V, plant, tire, scales
        V = P[0]
        plant = [P[1 + i] for i in range(_PLANT_ARGS)]
        shape = tuple(P[1 + _PLANT_ARGS + i] for i in range(tire_args))
        s = P[1 + _PLANT_ARGS + tire_args :]  # scales of v_y, r, ψ, δ
        rate = ca.SX.sym("rate")
        with _numpy_on_casadi(ca):
            res = single_track_rhs(
                x[0] * s[0],
                x[1] * s[1],
                x[2] * s[2],
                V,
                x[3] * s[3],
                0.0,
                *plant,
                tire.kernel,
                shape,
                small_angle,
            )
        xdot = ca.vertcat(res[0], res[1], res[2], u * rate)
        f = ca.Function("f", [x, u, P, rate], [xdot / s])

        opti = self.opti = ca.Opti()
        self.P = opti.parameter(P.shape[0])
        self.rate = opti.parameter()
        self.t0 = opti.parameter()  # time scale T₀, s
        self.lo, self.hi = opti.parameter(), opti.parameter()  # band on ψ / Δθ
        self.horizon = opti.parameter()
        self.tau1, self.tau2 = opti.variable(), opti.variable()
        self.X = opti.variable(4, N + 1)  # grid states
        self.Xc = opti.variable(4, N * d)  # collocation states
        self.U = opti.variable(1, N)
        h = ca.horzcat(
            ca.repmat(self.tau1 * self.t0 / n, 1, n), ca.repmat(self.tau2 * self.t0 / m, 1, m)
        )
        F = f.map(N * d)
        Fx = F(self.Xc, ca.repmat(self.U, d, 1).reshape((1, N * d)), self.P, self.rate)
        for k in range(N):
            Z = ca.horzcat(self.X[:, k], self.Xc[:, k * d : (k + 1) * d])
            opti.subject_to(ca.vec(Z @ C[:, 1:] - Fx[:, k * d : (k + 1) * d] * h[k]) == 0)
            opti.subject_to(self.X[:, k + 1] == Z @ D)
        opti.subject_to(self.X[:, 0] == 0)  # from rest
        opti.subject_to(opti.bounded(-1.0, self.U, 1.0))  # |δ̇| ≤ ρ
        opti.subject_to(opti.bounded(-1.0, self.X[3, :], 1.0))  # |δ| ≤ δ_max
        opti.subject_to(opti.bounded(self.lo, self.X[2, n:].T, self.hi))  # in the band from T
        opti.subject_to(opti.bounded(self.lo, self.Xc[2, n * d :].T, self.hi))
        opti.subject_to(self.X[[0, 1, 3], N] == 0)  # at rest at the end
        opti.subject_to(self.tau1 >= 1e-3)
        opti.subject_to(self.tau2 >= 1e-3)
        # settling intervals no longer than the approach's: T₂ / m ≤ T / n
        self.cap = self.tau2 * n <= self.tau1 * m
        opti.subject_to(self.cap)
        opti.subject_to((self.tau1 + self.tau2) * self.t0 <= self.horizon)
        opti.minimize(self.tau1)
        # dτ₁/d(ρ, δ_max, μ) at the optimum (the order of LIMITS): ∂L/∂p of the Lagrangian
        # L = τ₁ + λᵀ g (the envelope theorem). ρ, δ_max and μ enter only the dynamics
        # (δ is scaled by δ_max and bounded by ±1)
        lagrangian = ca.dot(opti.lam_g, opti.g)
        dP = ca.jacobian(lagrangian, self.P)
        sensitivity = ca.horzcat(
            ca.jacobian(lagrangian, self.rate), dP[P.shape[0] - 1], dP[1 + _FRICTION]
        )
        self.sensitivity = ca.Function(
            "sensitivity", [opti.x, opti.p, opti.lam_g], [ca.densify(sensitivity)]
        ).expand()
        opti.solver(
            "ipopt",
            {"expand": True, "print_time": False},
            {
                "print_level": 0,
                "sb": "yes",
                "max_iter": MAX_ITERATIONS,
                "mumps_pivtol": MUMPS_PIVOT_TOLERANCE,
            },
        )

    def solve(self, values: dict[str, Any], guess: dict[str, Any]) -> dict[str, Any]:
        """Set the parameters and the start, solve; the scaled solution and IPOPT's stats."""
        opti = self.opti
        with self.lock:
            for name in ("P", "rate", "t0", "lo", "hi", "horizon"):
                opti.set_value(getattr(self, name), values[name])
            for name in ("tau1", "tau2", "X", "Xc", "U"):
                opti.set_initial(getattr(self, name), guess[name])
            try:
                sol = opti.solve()
            except RuntimeError:  # IPOPT failed (infeasible, iteration limit): its last point
                sol = opti.debug
            stats = opti.stats()
            out = {
                name: np.array(sol.value(getattr(self, name)), dtype=float).reshape(
                    np.shape(guess[name])
                )
                for name in ("tau1", "tau2", "X", "Xc", "U")
            }
            # the cap's multiplier λ is dτ/d(τ₁ m − τ₂ n); doubling the cap ratio m/n by
            # m/n moves the constraint by τ₁ m: to first order it saves λ m of τ₁
            cap = float(sol.value(opti.dual(self.cap))) * self.m
            sensitivity = np.array(
                self.sensitivity(sol.value(opti.x), sol.value(opti.p), sol.value(opti.lam_g)),
                dtype=float,
            ).ravel()
        out["cap"] = abs(cap)
        out["sensitivity"] = sensitivity  # per unit of ρ [rad/s], δ_max [rad], μ [-]
        out["status"] = str(stats["return_status"])
        out["success"] = bool(stats["success"])
        out["iterations"] = int(stats["iter_count"])
        return out


def _radau_weights(tau: np.ndarray) -> np.ndarray:
    """Quadrature weights of the collocation points tau[1:] on [0, 1] (exact to degree d−1)."""
    d = tau.size - 1
    V = np.vander(tau[1:], d, increasing=True).T  # V[p, j] = tau_j^p
    return np.linalg.solve(V, 1.0 / np.arange(1, d + 1))


@functools.lru_cache(maxsize=16)
def _programme(
    tire: type[TireModel], tire_args: int, small_angle: bool, intervals: int, settling: int
) -> _Programme:
    return _Programme(tire, tire_args, small_angle, intervals, settling)


# ---------------------------------------------------------------------------
# the bound


def _first_guess(
    p: SingleTrackParams, speed: float, step: float, rate: float, angle: float, band: float
) -> float:
    """T₀, s: the kinematic optimum on l + K V², or the grip-limited yaw rate's, if slower.

    The steady yaw rate is V δ / (l + K V²) (K the understeer gradient); the grip
    holds it to μ g / V (|a_y| = V |r| ≤ μ g in steady turning), so the heading
    needs at least |Δθ| V / (μ g).
    """
    l = p.wheelbase
    k = understeer_gradient(p.bicycle)
    effective = max(l + k * speed**2, 0.25 * l)  # an oversteering car's shrinks near V_crit
    kin = _kinematic_estimate(effective, speed, step, rate, angle, band)
    if isinstance(p.tire, Linear):
        return kin
    return max(kin, step * speed / (p.friction * p.gravity))


def _start(n: int, m: int, tau: np.ndarray) -> dict[str, Any]:
    """Scaled start: the heading rising smoothly over the approach, then held; all else 0.

    (Adding the triangle's rates and yaw rate, closer to the optimum in shape, doubles
    to sextuples IPOPT's iterations on the paper's vehicle: 15-35 from this start.)
    """
    d = tau.size - 1
    s = np.concatenate([np.arange(n + 1) / n, np.ones(m)])  # grid, share of the approach
    sc = np.concatenate([(np.arange(n)[:, None] + tau[None, 1:]).ravel() / n, np.ones(m * d)])
    X = np.zeros((4, n + m + 1))
    Xc = np.zeros((4, (n + m) * d))
    X[2] = s * s * (3.0 - 2.0 * s)  # heading / Δθ
    Xc[2] = sc * sc * (3.0 - 2.0 * sc)
    return {"tau1": 1.0, "tau2": 0.5 * m / n, "X": X, "Xc": Xc, "U": np.zeros((1, n + m))}


def _validate(
    setup_or_params: Any,
    speed: Any,
    target: Any,
    friction: Any,
    tire: Any,
    rate: Any,
    angle: Any,
    band: Any,
    horizon: Any,
    intervals: Any,
    small_angle: Any,
) -> tuple[SingleTrackParams, float, float]:
    """The plant's parameters and the limits, or a ParameterError naming the argument."""
    ranges.SPEED.check("speed", speed)
    _TARGET.check("target", target)
    ranges.FRICTION.check("friction", friction)
    if tire is not None and not isinstance(tire, TireModel):
        raise ParameterError(
            "tire",
            tire,
            "None or a tire-model record of "
            "headingctl.models.tires (Linear(), Fiala(), MagicFormula())",
        )
    _BAND.check("band", band)
    _HORIZON.check("horizon", horizon)
    _INTERVALS.check("intervals", intervals)
    if not isinstance(small_angle, bool):
        raise ParameterError("small_angle", small_angle, "True or False")
    if isinstance(setup_or_params, Setup):
        for name, value in (("steering_rate_limit", rate), ("steering_limit", angle)):
            if value is not None:
                raise ParameterError(
                    name,
                    value,
                    "None with a Setup (its actuator's limit is "
                    "used; pass a SingleTrackParams to give another)",
                )
        s = setup_or_params
        a = s.actuator
        p = SingleTrackParams.from_bicycle(
            s.bicycle,
            friction=float(friction),
            tire=s.tires.model if tire is None else tire,
            cg_height=s.vehicle.cg_height or 0.0,
        )
        return p, float(a.max_steering_rate), float(a.steering_limit)
    if isinstance(setup_or_params, SingleTrackParams):
        for name, value in (("steering_rate_limit", rate), ("steering_limit", angle)):
            if value is None:
                raise ParameterError(name, None, "a number with a SingleTrackParams")
        _RATE.check("steering_rate_limit", rate)
        _ANGLE.check("steering_limit", angle)
        p = setup_or_params
        changes: dict[str, Any] = {"friction": float(friction)}
        if tire is not None:
            changes["tire"] = tire
        return dataclasses.replace(p, **changes), float(rate), float(angle)
    raise ParameterError(
        "setup_or_params", type(setup_or_params).__name__, "a Setup or a SingleTrackParams"
    )


def grip_bound(
    setup_or_params: Setup | SingleTrackParams,
    speed: float,
    target: float = 20.0 * DEG,
    *,
    friction: float,
    tire: TireModel | None = None,
    steering_rate_limit: float | None = None,
    steering_limit: float | None = None,
    band: float = 0.02,
    horizon: float = 5.0,
    intervals: int = INTERVALS,
    small_angle: bool = False,
) -> GripBound:
    """Shortest time in which any controller could settle a heading step on the nonlinear plant.

    Parameters
    ----------
    setup_or_params : Setup or SingleTrackParams
        A set-up gives the body, the cornering stiffness, the tire model
        (``setup.tires.model``), the CG height and the actuator's limits
        (:attr:`Actuator.max_steering_rate`, :attr:`Actuator.steering_limit`, as
        :func:`.bound.setup_time_optimal_bound` takes them). A
        :class:`~headingctl.models.single_track.SingleTrackParams` gives the plant,
        and the limits must then be given.
    speed : float [m/s]
        Constant longitudinal speed V, in [0.1, 100].
    target : float [rad]
        Heading step Δθ, 0 < |Δθ| ≤ π (default 20°); a negative step (to the right)
        has the mirrored answer.
    friction : float [-]
        μ, in [0.05, 2] (it replaces the set-up's or the record's).
    tire : TireModel, optional
        The tire model (default: the set-up's or the record's).
    steering_rate_limit, steering_limit : float [rad/s, rad], optional
        ρ and δ_max, only with a SingleTrackParams.
    band : float [-]
        Settling band as a fraction of |Δθ|, in (0, 1).
    horizon : float [s]
        The plant must be at rest in the band by then, in (0, 600].
    intervals : int
        Collocation intervals per phase, in [10, 400] (default :data:`INTERVALS`).
    small_angle : bool
        The plant's small-angle form (for comparisons with the linear bound: with a
        linear tire it is the linear dynamic bicycle).

    Returns
    -------
    GripBound
        The bound, the trajectory that attains it, which limit binds, and IPOPT's status.
        Records are cached: an identical call returns the same record.

    Raises
    ------
    ParameterError
        For an argument out of its range, naming it, its value and the valid range.
    HeadingctlError
        If CasADi is not installed (``pip install "headingctl[optimal]"``).

    Notes
    -----
    The first call with a tire model, plant form and interval count builds the
    programme (0.6-1.2 s); later calls solve it again (0.15-0.3 s, IPOPT's 20-40
    iterations, for the paper's vehicle); identical calls come from a cache (0.2 ms).
    IPOPT prints nothing. The result is deterministic: every solve starts from the same
    point, whatever was solved before. See the module notes for the method, its
    accuracy and the agreement with :mod:`.bound`.
    """
    p, rate, angle = _validate(
        setup_or_params,
        speed,
        target,
        friction,
        tire,
        steering_rate_limit,
        steering_limit,
        band,
        horizon,
        intervals,
        small_angle,
    )
    warn_if_critical(p.bicycle, float(speed), stacklevel=2)
    return _solve(
        p,
        float(speed),
        float(target),
        rate,
        angle,
        float(band),
        float(horizon),
        int(intervals),
        small_angle,
    )


@functools.lru_cache(maxsize=256)
def _solve(
    p: SingleTrackParams,
    speed: float,
    target: float,
    rate: float,
    angle: float,
    band: float,
    horizon: float,
    intervals: int,
    small_angle: bool,
) -> GripBound:
    """:func:`grip_bound` on checked arguments (cached: the record is immutable)."""
    sign, step = (1.0 if target > 0 else -1.0), abs(target)
    n, d = intervals, DEGREE
    tire_args = p.tire.kernel_arguments()
    t0 = _first_guess(p, speed, step, rate, angle, band)
    scales = np.array([p.wheelbase * step / t0, step / t0, step, angle])
    values = {
        "P": np.array([speed, *p.kernel_arguments(), *tire_args, *scales]),
        "rate": rate,
        "t0": t0,
        "lo": 1.0 - band,
        "hi": 1.0 + band,
        "horizon": horizon,
    }
    # The settling phase has as many intervals as the approach and is at most as long. Where
    # that holds the bound back (the multiplier of that cap: a longer settling phase would
    # shorten the approach), it doubles in intervals and in length, as long as doubling pays.
    m, iterations, best = n, 0, None
    while True:
        prog = _programme(type(p.tire), len(tire_args), small_angle, n, m)
        sol = prog.solve(values, _start(n, m, prog.tau))
        iterations += sol["iterations"]
        if not sol["success"]:
            break
        paid = best is None or sol["tau1"] < best[1]["tau1"] * (1.0 - CAP_MULTIPLIER)
        if best is None or sol["tau1"] < best[1]["tau1"]:
            best = (m, sol, prog)
        if (
            not paid
            or sol["cap"] <= CAP_MULTIPLIER
            or m >= SETTLING_GROWTH * n
            or (sol["tau1"] + sol["tau2"]) * t0 >= horizon * (1.0 - 1e-6)
        ):
            break
        m *= 2
    if best is not None:
        m, sol, prog = best
    T1, T2 = sol["tau1"].item() * t0, sol["tau2"].item() * t0

    # every point in time order: t_0, then each interval's collocation points (the last is
    # the next grid point)
    h = np.concatenate([np.full(n, T1 / n), np.full(m, T2 / m)])
    starts = np.concatenate([[0.0], np.cumsum(h)[:-1]])
    t = np.concatenate([[0.0], (starts[:, None] + h[:, None] * prog.tau[None, 1:]).ravel()])
    Xs = np.concatenate([sol["X"][:, :1], sol["Xc"]], axis=1) * scales[:, None]
    u = sol["U"].ravel() * rate
    vy, r, psi, delta = Xs
    rates = np.concatenate([[u[0]], np.repeat(u, d)])
    states = np.stack([vy, r, psi, 0 * t, 0 * t, np.full_like(t, speed)], axis=-1)
    out = outputs(states, np.stack([delta, 0 * t], axis=-1), p, small_angle=small_angle)
    use_f = np.asarray(out.friction_use_front_axle)
    use_r = np.asarray(out.friction_use_rear_axle)
    ay = np.asarray(out.lateral_acceleration)

    feasible = sol["success"]
    # shares of the approach at each limit: the indicator integrated by the Radau rule
    w = (h[:n, None] * prog.weights[None, :]).ravel()  # approach's collocation points
    pts = slice(1, 1 + n * d)
    at_rate = np.repeat(np.abs(u[:n]) >= AT_LIMIT * rate, d)
    at_angle = np.abs(delta[pts]) >= AT_LIMIT * angle
    at_grip = np.maximum(use_f[pts], use_r[pts]) >= AT_LIMIT
    if isinstance(p.tire, Linear):
        at_grip = np.zeros_like(at_grip)  # no grip limit in the model
    shares = [float(w @ a / T1) if feasible else 0.0 for a in (at_rate, at_angle, at_grip)]
    # dT/dp = t₀ dτ₁/dp; elasticity −(p/T) dT/dp
    elasticity = [
        float(-t0 * g * v / T1) if feasible else 0.0
        for g, v in zip(sol["sensitivity"], (rate, angle, p.friction), strict=True)
    ]
    binding = LIMITS[int(np.argmax(elasticity))] if feasible else ""

    arrays = {
        "t": t,
        "heading": sign * psi,
        "steering_angle": sign * delta,
        "steering_rate": sign * rates,
        "yaw_rate": sign * r,
        "lateral_velocity": sign * vy,
        "lateral_acceleration": sign * ay,
        "friction_use_front_axle": use_f,
        "friction_use_rear_axle": use_r,
    }
    if not feasible:
        arrays = {k: np.empty(0) for k in arrays}
    for key, a in arrays.items():
        arrays[key] = a = np.array(a, dtype=float)
        a.flags.writeable = False
    return GripBound(
        time=T1 if feasible else math.inf,
        feasible=feasible,
        status=sol["status"],
        iterations=iterations,
        rest_time=T1 + T2 if feasible else math.inf,
        binding=binding,
        rate_elasticity=elasticity[0],
        angle_elasticity=elasticity[1],
        grip_elasticity=elasticity[2],
        rate_share=shares[0],
        angle_share=shares[1],
        grip_share=shares[2],
        peak_lateral_acceleration=float(np.abs(ay).max()) if feasible else None,
        peak_friction_use_front_axle=float(use_f.max()) if feasible else None,
        peak_friction_use_rear_axle=float(use_r.max()) if feasible else None,
        **arrays,
        speed=speed,
        step=target,
        band=band,
        horizon=horizon,
        steering_rate_limit=rate,
        steering_limit=angle,
        friction=p.friction,
        tire=p.tire.name,
        small_angle=small_angle,
        intervals=n,
        settling_intervals=m,
    )

"""The time-optimal settling bound: how fast could *any* controller settle a heading step?

Given the plant (dynamic or kinematic bicycle model), the steering actuator's
rate limit ρ and angle limit δ_max, the bound is the shortest time after which
the heading can stay inside Δθ ± band·|Δθ| until the end of a finite horizon,
starting at rest. No controller, however clever, settles faster in a
simulation of the same plant, limits and horizon (up to the sampling effects
listed in :func:`time_optimal_bound`), which makes the bound a yardstick for
the controllers of :mod:`headingctl.control`.

Method
------
The plant is driven by the steering *rate* u = δ̇ (the actuator limits bind on
δ̇ and δ, so δ becomes a state) and discretised by zero-order hold with step
dt: augmented state (v_y, r, θ, δ) for the dynamic plant, (θ, δ) for the
kinematic one (θ̇ = V/l · δ). From rest, every sampled state is a linear map
of the rate samples, x_k = Σ_{j<k} h_{k-1-j} u_j with the Markov parameters
h_m = Φ^m Γ (the discrete impulse response), so heading and steering angle
are lower-triangular Toeplitz maps of u ("condensed" form: no state
variables). Whether the heading can be inside the band from sample N on is a
linear feasibility programme in u (HiGHS through :func:`scipy.optimize.linprog`);
feasibility is monotone in N, so the smallest feasible N is found by a
galloping search and bisection, and T = N·dt.

Speed
-----
A condensed programme over the whole horizon (1000 rates for 5 s at 5 ms) has
dense band rows over most of the horizon and takes 1-2 s to solve; a dozen of
them would take far too long. Each candidate N is therefore decided on a
window [0, K] a little past N, by programmes that bracket the full-horizon
one:

* a *relaxation* — the band is imposed on samples N..K only and nothing is
  asked after K. If it is infeasible, so is the full problem;
* a *restriction* — in addition the plant must be at rest at K (δ = 0, and
  v_y = r = 0 for the dynamic plant) and the rate is zero afterwards: the
  heading then stays where it is, so a solution (re-simulated to the end of
  the horizon to be sure) is a full-horizon solution. For ``terminal="free"``
  a second restriction, x_K = x_{K-2} with the last two rates repeated, also
  admits holding the heading by steering back and forth at the Nyquist rate,
  which the sampled plant allows and ``band=0`` may need.

One of them settles the question unless the window is too short, in which
case it is doubled, up to the full horizon where the exact programme is
solved. The result is the exact discrete optimum, not an approximation. The
search starts from the continuous-time kinematic optimum (for the dynamic
plant with its steady yaw gain and lag), usually within a sample or two, and
a last programme picks, among the trajectories entering the band at N, one
of least steering travel as the extremal trajectory returned.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.linalg import expm, toeplitz
from scipy.optimize import linprog

from .. import ranges
from ..errors import ParameterError
from ..models.bicycle import critical_speed, warn_if_critical
from ..models.blocks import PlantInputs
from ..models.plants import PLANTS
from ..numfmt import quantity, summary
from ..params import AGREEMENT_RTOL, BicycleParams, Setup
from ..ranges import Range
from ..units import DEG

__all__ = [
    "MAX_SAMPLES",
    "TERMINALS",
    "TimeOptimalBound",
    "setup_time_optimal_bound",
    "time_optimal_bound",
]

#: Terminal conditions (see :func:`time_optimal_bound`).
TERMINALS: tuple[str, ...] = ("free", "rest")

#: Largest number of samples horizon/dt (10 s at 5 ms). The band rows of the programmes
#: are dense: a full-horizon one holds up to N_h² entries (32 MB at 2000), and its solve
#: time grows faster still.
MAX_SAMPLES = 2000
#: Largest steering-rate limit accepted, rad/s (far beyond any steering actuator).
MAX_STEERING_RATE = 100.0
#: Largest horizon accepted, s.
MAX_HORIZON = 600.0

#: Primal feasibility tolerance of the programmes, in the scaled units they are posed in
#: (heading over |Δθ|, angle over δ_max, rate over ρ): ``band=0`` is an equality to about
#: a nanoradian (HiGHS accepts no less than 1e-10).
LP_TOLERANCE = 1e-9
#: Largest growth of an unstable open-loop mode over the horizon the programmes are posed
#: with (above an oversteering vehicle's critical speed): beyond it the impulse response
#: spans too many orders of magnitude for a double-precision LP (HiGHS fails near 1e16).
MAX_GROWTH = 1e12
#: (linprog method, presolve, feasibility tolerance) tried in turn on a programme until one
#: gives a verdict. HiGHS can stop without one (status 4, "numerical difficulties"), seen
#: on programmes feasible only to within about the tolerance (band = 0 near the critical
#: speed), which 1e-8 then decides; or in presolve, which the programme without it avoids.
LP_METHODS = (
    ("highs", True, LP_TOLERANCE),
    ("highs", True, 10 * LP_TOLERANCE),
    ("highs", False, 10 * LP_TOLERANCE),
    ("highs-ipm", False, 10 * LP_TOLERANCE),
)
#: Slack, as a fraction of |Δθ|, with which a returned sample counts as in the band
#: (the loosest LP tolerance, twice — row and slack — plus rounding in re-simulating).
BAND_SLACK = 5e-8


@dataclass(frozen=True, slots=True, kw_only=True)
class TimeOptimalBound:
    """The time-optimal settling bound and one trajectory that attains it.

    Attributes
    ----------
    time : float [s]
        N·dt, the first sample time from which the heading can stay in the
        band until the end of the horizon; ``inf`` when the step cannot be
        reached (and held) within the horizon.
    feasible : bool
        Whether the step can be settled within the horizon at all.
    dt : float [s]
        Sample time of the discretisation (the resolution of ``time``).
    horizon : float [s]
        Horizon actually used, N_h·dt (the requested one rounded down to a
        whole number of samples).
    band : float [-]
        Settling band as a fraction of |step|.
    step : float [rad]
        Heading step Δθ; positive is a left (counter-clockwise) turn, as δ > 0
        steers left in :mod:`headingctl.models.bicycle`.
    steering_rate_limit : float [rad/s]
        ρ, the bound on |δ̇|.
    steering_limit : float [rad]
        δ_max, the bound on |δ|.
    t : ndarray [s], shape (N_h + 1,)
        Sample times of the extremal trajectory (empty if infeasible).
    heading : ndarray [rad], shape (N_h + 1,)
        θ_k of the extremal trajectory; it enters the band at ``time`` and
        stays in it (at the samples).
    steering_angle : ndarray [rad], shape (N_h + 1,)
        δ_k.
    steering_rate : ndarray [rad/s], shape (N_h,)
        u_k = δ̇ on [t_k, t_{k+1}), piecewise constant.
    plant : str
        ``"dynamic"`` or ``"kinematic"``.
    terminal : str
        ``"free"`` or ``"rest"``.
    speed : float [m/s]
        Longitudinal speed.
    """

    time: float
    feasible: bool
    dt: float
    horizon: float
    band: float
    step: float
    steering_rate_limit: float
    steering_limit: float
    t: np.ndarray = field(repr=False, compare=False)
    heading: np.ndarray = field(repr=False, compare=False)
    steering_angle: np.ndarray = field(repr=False, compare=False)
    steering_rate: np.ndarray = field(repr=False, compare=False)
    plant: str
    terminal: str
    speed: float

    def __repr__(self) -> str:
        what = (
            f"{quantity(self.time, 's')}"
            if self.feasible
            else f"no settling within {quantity(self.horizon, 's')}"
        )
        return summary(
            "TimeOptimalBound",
            what,
            f"a {quantity(abs(self.step) / DEG, '°')} step at {quantity(self.speed, 'm/s')}, "
            f"{self.plant} plant, steering rate ≤ {quantity(self.steering_rate_limit / DEG, '°/s')}"
            f", angle ≤ {quantity(self.steering_limit / DEG, '°')}",
        )

    @property
    def samples(self) -> int | None:
        """N, the bound in samples (``None`` if infeasible)."""
        return round(self.time / self.dt) if self.feasible else None


# ---------------------------------------------------------------------------
# validation


#: The arguments' ranges (speed and wheelbase: those of the vehicle, :mod:`headingctl.ranges`).
_STEP = Range("rad", gt=0.0, le=math.pi, magnitude=True)
_RATE = Range("rad/s", gt=0.0, le=MAX_STEERING_RATE)
_ANGLE = Range("rad", gt=0.0, lt=math.pi / 2)
_BAND = Range("-", ge=0.0, lt=1.0)
_HORIZON = Range("s", gt=0.0, le=MAX_HORIZON)


def _check_choice(name: str, value: Any, choices: tuple[str, ...]) -> None:
    if not isinstance(value, str) or value not in choices:
        raise ParameterError(name, value, f"one of {choices}")


def _validate(
    bicycle: Any,
    speed: Any,
    step: Any,
    rate: Any,
    angle: Any,
    plant: Any,
    wheelbase: Any,
    band: Any,
    horizon: Any,
    dt: Any,
    terminal: Any,
) -> float:
    """Check every argument of :func:`time_optimal_bound`; return the wheelbase to use, m."""
    PLANTS[plant]  # a registered plant (names the choices otherwise)
    if bicycle is None and not _reads_only_the_wheelbase(plant):
        raise ParameterError("bicycle", None, f'a BicycleParams for plant "{plant}"')
    _check_choice("terminal", terminal, TERMINALS)
    if bicycle is not None and not isinstance(bicycle, BicycleParams):
        raise ParameterError("bicycle", bicycle, "a BicycleParams or None")
    ranges.SPEED.check("speed", speed)
    _STEP.check("step", step)
    _RATE.check("steering_rate_limit", rate)
    _ANGLE.check("steering_limit", angle)
    _BAND.check("band", band)
    _HORIZON.check("horizon", horizon)
    # at most MAX_SAMPLES samples in the horizon (to rounding)
    Range("s", ge=horizon / MAX_SAMPLES * (1 - 1e-9), lt=horizon).check("dt", dt)
    if wheelbase is not None:
        ranges.WHEELBASE.check("wheelbase", wheelbase)
    if bicycle is not None:
        if (
            wheelbase is not None
            and abs(wheelbase - bicycle.wheelbase) > AGREEMENT_RTOL * bicycle.wheelbase
        ):
            raise ParameterError(
                "wheelbase",
                wheelbase,
                f"None or the bicycle's lf + lr = "
                f"{bicycle.wheelbase:g} m (within {AGREEMENT_RTOL:.1%})",
            )
        return float(bicycle.wheelbase if wheelbase is None else wheelbase)
    if wheelbase is None:
        raise ParameterError("wheelbase", None, "a finite number > 0 m without a bicycle")
    return float(wheelbase)


# ---------------------------------------------------------------------------
# the discretised plant and its programmes


def _kinematic_estimate(
    wheelbase: float, speed: float, step: float, rate: float, angle: float, band: float
) -> float:
    """Continuous-time optimum for the kinematic plant, s (used as the search's first guess).

    With a = V ρ / l the heading is a double integrator, |θ̈| ≤ a, with also
    |θ̇| ≤ V δ_max / l. To be in the band from t₁ on, the heading must be at
    least L = (1 − band)|Δθ| at t₁ and able to stop by H = (1 + band)|Δθ|;
    the fastest way is to go all out for a rest-to-rest move to H (a triangle
    in δ, or a trapezoid when δ_max binds) and t₁ is when it passes L on the
    way in. ``band = 0`` gives 2 sqrt(|Δθ| l / (V ρ)) (triangle) or
    |Δθ| l / (V δ_max) + δ_max / ρ (trapezoid).
    """
    a = speed * rate / wheelbase  # rad/s², largest heading acceleration
    lo, hi = (1.0 - band) * abs(step), (1.0 + band) * abs(step)
    if rate * math.sqrt(hi / a) <= angle:  # triangle: peak δ = ρ T/2 = ρ sqrt(H/a) within δ_max
        return 2.0 * math.sqrt(hi / a) - math.sqrt(2.0 * (hi - lo) / a)
    ramp = angle / rate  # s, to reach δ_max at the full rate
    total = hi * wheelbase / (speed * angle) + ramp
    braking = speed * angle * ramp / (2.0 * wheelbase)  # heading covered while braking, rad
    if hi - lo <= braking:
        return total - math.sqrt(2.0 * (hi - lo) / a)
    return total - ramp - (hi - lo - braking) * wheelbase / (speed * angle)


def _estimate(
    yaw: tuple[np.ndarray, np.ndarray, np.ndarray, float],
    wheelbase: float,
    speed: float,
    step: float,
    rate: float,
    angle: float,
    band: float,
) -> float:
    """First guess, s: the kinematic optimum with the plant's yaw gain and lag.

    For manoeuvres slow against the tires, r(s)/δ(s) ≈ G(0) e^{−τ s}: the steady
    yaw-rate gain G(0) = −C A⁻¹ B + D (V / l_eff with l_eff = l + K V², K the
    understeer gradient) and the lag τ = −G'(0)/G(0) = C A⁻² B / G(0), of the plant's
    yaw-rate response without its heading state (``yaw`` = (A, B, C, D)). So the
    kinematic optimum on the wheelbase l_eff, delayed by τ. Falls back to the
    kinematic one where that is meaningless (an unstable plant).
    """
    kin = _kinematic_estimate(wheelbase, speed, step, rate, angle, band)
    A, B, C, D = yaw
    if A.size == 0:  # the yaw rate follows δ at once: r = D δ
        g0, g1 = D, 0.0
    else:
        try:
            x1 = np.linalg.solve(A, B)
            g0, g1 = D - C @ x1, -(C @ np.linalg.solve(A, x1))
        except np.linalg.LinAlgError:  # pragma: no cover - singular A: exactly at V_crit
            return kin
        if not np.all(np.linalg.eigvals(A).real < 0):
            return kin
    if not (np.isfinite(g0) and g0 > 0):
        return kin
    lag = max(0.0, -g1 / g0)
    if lag > 0.5 * kin:  # the tire mode is not fast against the manoeuvre (near V_crit)
        return kin
    return _kinematic_estimate(speed / g0, speed, step, rate, angle, band) + lag


def _without_bicycle(speed: float, wheelbase: float) -> PlantInputs:
    """Inputs that know the speed and the wheelbase only (the rest NaN)."""
    nan = np.array([math.nan])
    return PlantInputs(
        speed=np.array([speed]),
        mass=nan,
        yaw_inertia=nan,
        lf=np.array([wheelbase / 2]),
        lr=np.array([wheelbase / 2]),
        cornering_stiffness_front_axle=nan,
        cornering_stiffness_rear_axle=nan,
    )


def _reads_only_the_wheelbase(plant: str) -> bool:
    """Whether the plant's model is finite from the speed and the wheelbase alone."""
    with np.errstate(invalid="ignore"):
        lin = PLANTS[plant].linear(_without_bicycle(1.0, 1.0))
    return bool(
        np.all(np.isfinite(lin.A))
        and np.all(np.isfinite(lin.B))
        and all(np.all(np.isfinite(o.C)) and np.all(np.isfinite(o.D)) for o in lin.outputs.values())
    )


def _plant_model(
    plant: str, bicycle: BicycleParams | None, speed: float, wheelbase: float
) -> tuple[
    np.ndarray, np.ndarray, dict[str, Any], tuple[np.ndarray, np.ndarray, np.ndarray, float]
]:
    """The plant driven by the steering rate: states (plant's, δ), input u = δ̇.

    Returns A, B, the indices of θ, δ and the states at rest at the end (all but θ), and
    the yaw-rate response without the heading state (A_y, B_y, C_y, D_y) for the
    estimate. Without a bicycle only a plant that reads nothing but the speed and the
    wheelbase can be built (the others' entries come out NaN and are refused).
    """
    pl = PLANTS[plant]
    if bicycle is None:
        inputs = _without_bicycle(speed, wheelbase)
    else:
        inputs = PlantInputs.from_bicycle(bicycle, speed)
    with np.errstate(invalid="ignore"):
        lin = pl.linear(inputs)
    n = len(pl.states)
    A = np.zeros((n + 1, n + 1))
    A[:n, :n], A[:n, n] = lin.A[0], lin.B[0]  # δ drives the plant; δ̇ = u
    B = np.zeros(n + 1)
    B[n] = 1.0
    yaw = lin.outputs["yaw_rate"]
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(yaw.C)) and np.isfinite(yaw.D[0])):
        raise ParameterError("bicycle", None, f'a BicycleParams for plant "{plant}"')
    theta = pl.states.index("heading")
    keep = [i for i in range(n) if i != theta]
    idx: dict[str, Any] = {"theta": theta, "delta": n, "rest": (*keep, n)}
    sub = (lin.A[0][np.ix_(keep, keep)], lin.B[0][keep], yaw.C[0][keep], float(yaw.D[0]))
    return A, B, idx, sub


class _Problem:
    """The discretised plant from rest and the feasibility programmes on it.

    Everything is posed for a positive step Δθ = |step| (the plant and the
    limits are symmetric) in scaled units: the rate as v = u/ρ ∈ [−1, 1],
    the heading over Δθ, the angle over δ_max.
    """

    def __init__(
        self,
        A: np.ndarray,
        B: np.ndarray,
        *,
        theta: int,
        delta: int,
        rest: tuple[int, ...],
        dt: float,
        samples: int,
        step: float,
        band: float,
        rate: float,
        angle: float,
        terminal: str,
    ) -> None:
        n = A.shape[0]
        big = np.zeros((n + 1, n + 1))
        big[:n, :n], big[:n, n] = A, B
        E = expm(big * dt)  # Van Loan: [[Φ, Γ], [0, 1]] = exp([[A, B], [0, 0]] dt)
        self.Phi, self.Gamma = E[:n, :n], E[:n, n]
        h = np.empty((samples, n))  # Markov parameters h_m = Φ^m Γ: x_k = Σ_{j<k} h_{k-1-j} u_j
        x = self.Gamma.copy()
        for m in range(samples):
            h[m] = x
            x = self.Phi @ x
        self.h = h * rate  # per unit of v = u/ρ
        self.theta, self.delta, self.rest = theta, delta, rest
        self.dt, self.samples, self.step, self.band = dt, samples, step, band
        self.rate, self.angle, self.terminal = rate, angle, terminal
        # |δ_k| ≤ ρ k dt, so the angle limit can bind only from this sample on
        self.first_angle_row = math.floor(angle / (rate * dt) * (1.0 + 1e-12)) + 1

    # -- maps -------------------------------------------------------------------------

    def _rows(self, state: int, first: int, last: int, width: int) -> np.ndarray:
        """Rows mapping v_0..v_{width-1} to x_k[state], k = first..last (a Toeplitz block)."""
        hs = self.h[:, state]
        col = hs[first - 1 : last]
        row = np.zeros(width)
        row[:first] = hs[first - 1 :: -1]
        return toeplitz(col, row)

    def simulate(self, v: np.ndarray) -> np.ndarray:
        """States x_0..x_{N_h} for rates ρ v (ZOH recursion, not the Toeplitz maps)."""
        X = np.zeros((v.size + 1, self.Phi.shape[0]))
        g = self.Gamma * self.rate
        for k, vk in enumerate(v):
            X[k + 1] = self.Phi @ X[k] + g * vk
        return X

    def entry(self, v: np.ndarray) -> int:
        """First sample from which the re-simulated heading stays in the band."""
        err = np.abs(self.simulate(v)[:, self.theta] / self.step - 1.0)
        outside = np.flatnonzero(err > self.band + BAND_SLACK)
        return int(outside[-1]) + 1 if outside.size else 0

    # -- programmes -------------------------------------------------------------------

    def solve(
        self, N: int, K: int, *, end: str = "none", polish: bool = False
    ) -> np.ndarray | None:
        """Rates v_0..v_{N_h-1} with the heading in the band on samples N..K.

        ``end`` asks in addition, at sample K: ``"none"`` nothing (the rates
        after K are then zero, and meaningless); ``"rest"`` the plant at rest
        (δ = 0, v_y = r = 0), the rates after K zero, so it stays there;
        ``"periodic"`` x_K = x_{K−2} (K ≥ N + 1), the last two rates repeated
        after K, so the states, and the heading in the band, repeat with
        period 2. Returns ``None`` if the programme is infeasible.

        The objective is zero — only feasibility is asked, and any witness
        will do — unless ``polish``: then, among the feasible rate histories,
        one of least steering travel Σ|δ_{k+1} − δ_k| (an L1 objective, with
        v = p − q, p, q ≥ 0). It picks a clean extremal trajectory out of the
        many the optimal N admits; it cannot change the verdict.
        """
        # Variables: v_0..v_{K-1}; a slack s_k per band row (G v − s = 0, lo ≤ s ≤ hi: the
        # ranged rows linprog lacks, at half the rows of writing both sides in A_ub); and
        # d_k = δ_k/δ_max for the samples where the angle limit can bind.
        n_s = K - N + 1
        k0 = self.first_angle_row
        n_d = max(0, K - k0 + 1)
        rows_v = [sp.csr_array(self._rows(self.theta, N, K, K) / self.step)]
        if n_d:
            # δ_k = dt Σ_{j<k} u_j is the lower-triangular cumulative sum of the rates; it is
            # written in its factored form d_k0 = c Σ_{j<k0} v_j, d_k = d_{k-1} + c v_{k-1}
            # (c = ρ dt/δ_max), which keeps the rows sparse instead of K²/2 entries.
            c = self.rate * self.dt / self.angle
            r = np.concatenate([np.zeros(k0, int), np.arange(1, n_d)])
            j = np.concatenate([np.arange(k0), np.arange(k0, K)])
            rows_v.append(sp.csr_array((np.full(r.size, -c), (r, j)), shape=(n_d, K)))
        if end != "none":
            R = self.h[K - 1 :: -1].T.copy()  # x_K per unit of v
            if end == "rest":
                R = R[list(self.rest)]
            else:  # x_K − x_{K-2}
                R[:, : K - 2] -= self.h[K - 3 :: -1].T
            R /= np.abs(R).max(axis=1, keepdims=True)
            rows_v.append(sp.csr_array(R))
        G = sp.vstack(rows_v, format="csr")
        m = G.shape[0]
        # the slack columns: −I against the band rows, D = I − (subdiagonal) against the angle
        # rows, nothing against the end rows
        D = sp.eye_array(n_d) - sp.eye_array(n_d, k=-1) if n_d > 1 else sp.eye_array(n_d)
        S = sp.block_diag([-sp.eye_array(n_s), D, sp.csr_array((m - n_s - n_d, 0))], format="csr")
        ranges = np.concatenate(
            [np.tile([1.0 - self.band, 1.0 + self.band], (n_s, 1)), np.tile([-1.0, 1.0], (n_d, 1))]
        ).reshape(-1, 2)
        if polish:
            A_eq = sp.hstack([G, -G, S], format="csc")
            bounds = np.concatenate([np.tile([0.0, 1.0], (2 * K, 1)), ranges])
            cost = np.concatenate([np.ones(2 * K), np.zeros(n_s + n_d)])
        else:
            A_eq = sp.hstack([G, S], format="csc")
            bounds = np.concatenate([np.tile([-1.0, 1.0], (K, 1)), ranges])
            cost = np.zeros(bounds.shape[0])
        x = self._lp(cost, A_eq, bounds)
        if x is None:
            return None
        v = np.zeros(self.samples)
        v[:K] = np.clip(x[:K] - x[K : 2 * K] if polish else x[:K], -1.0, 1.0)
        if end == "periodic":
            v[K:] = np.resize(v[K - 2 : K], self.samples - K)
        return v

    @staticmethod
    def _lp(cost: np.ndarray, A_eq: Any, bounds: np.ndarray) -> np.ndarray | None:
        """Solve the LP (HiGHS, see :data:`LP_METHODS`); ``None`` if it is infeasible."""
        for method, presolve, tol in LP_METHODS:
            res = linprog(
                cost,
                A_eq=A_eq,
                b_eq=np.zeros(A_eq.shape[0]),
                bounds=bounds,
                method=method,
                options={"primal_feasibility_tolerance": tol, "presolve": presolve},
            )
            if res.status == 2:
                return None
            if res.status == 0:
                return np.asarray(res.x)
        raise RuntimeError(  # pragma: no cover - not a user error
            f"time-optimal bound: the LP solver failed ({res.message})"
        )


class _Search:
    """Smallest feasible entry sample N by galloping search and bisection."""

    def __init__(self, prob: _Problem, window: int) -> None:
        self.prob, self.window = prob, window

    def check(self, N: int, *, likely: bool) -> tuple[np.ndarray, int, str] | None:
        """Whether the heading can be in band from sample N to the end.

        Returns a witness (rates, the K and the end condition of the programme
        that gave it) or ``None``. ``likely`` orders the window programmes so
        that the expected answer comes from the first one.
        """
        p, Nh = self.prob, self.prob.samples
        while True:
            if N + self.window >= Nh:  # the window is the horizon: the exact programme
                end = "rest" if p.terminal == "rest" else "none"
                v = p.solve(N, Nh, end=end)
                return None if v is None else (v, Nh, end)
            K = N + self.window
            if likely:
                found = self._restricted(N, K, "rest")
                if found is not None:
                    return found
            if p.solve(N, K) is None:  # the relaxation
                return None
            if not likely:
                found = self._restricted(N, K, "rest")
                if found is not None:
                    return found
            if p.terminal == "free":
                # Rest two samples before K is a special periodic end; the periodic end also
                # admits holding the heading by alternating the rate (at the Nyquist rate),
                # which the sampled plant allows, and with band = 0 may need to.
                found = self._restricted(N, K, "periodic")
                if found is not None:
                    return found
            # undecided: the window was too short for the plant to come to rest; the next
            # probes, at nearby N, will need at least as long a one
            self.window *= 2

    def _restricted(self, N: int, K: int, end: str) -> tuple[np.ndarray, int, str] | None:
        v = self.prob.solve(N, K, end=end)
        # the witness is extended past K by holding the end condition, which the LP meets
        # to its tolerance only: re-simulated, it must still be in the band
        if v is None or self.prob.entry(v) > N:
            return None
        return v, K, end

    def run(self, guess: int) -> tuple[int, tuple[np.ndarray, int, str]] | None:
        """(N, witness as from :meth:`check`) for the smallest feasible N; ``None`` if none."""
        p, Nh = self.prob, self.prob.samples
        # invariant: every N <= lo is infeasible, hi is feasible (hi = Nh + 1: none known yet).
        # Sample 0 is the start at rest, outside any band narrower than the step.
        lo, hi, best = 0, Nh + 1, None
        # a step that may be out of reach is settled at once by the last sample alone
        # (a single band row, so a cheap programme), before the search proper
        pending = [Nh, guess] if 2 * guess >= Nh else [guess]
        found_lo = found_hi = False  # by a probe of the search proper (not the last sample)
        last_ok, gap, probe = True, 1, guess
        while hi - lo > 1:
            probe = min(max(pending.pop(0) if pending else probe, lo + 1), hi - 1)
            w = self.check(probe, likely=last_ok)  # expect what the previous probe gave
            last_ok = w is not None
            if w is not None:
                entry = p.entry(w[0])
                if entry > probe:  # pragma: no cover - a witness that is not one
                    raise RuntimeError(
                        f"time-optimal bound: the LP's witness for entry sample {probe} leaves "
                        f"the band until sample {entry} when re-simulated (numerical trouble)"
                    )
                hi, best, found_hi = max(lo + 1, entry), w, found_hi or probe < Nh
            else:
                lo, found_lo = probe, True
            if found_lo and found_hi:
                probe = (lo + hi) // 2
            elif found_hi:  # gallop down
                probe, gap = hi - gap, gap * 2
            else:  # gallop up
                probe, gap = lo + gap, gap * 2
        return None if best is None else (hi, best)


def _settling_window(prob: _Problem, A: np.ndarray | None, guess: int, band: float) -> int:
    """First window, in samples: time to brake the steering inside the band plus tire settling."""
    s = math.sqrt(4.0 * band)
    share = min(2.0, 1.25 * s / max(2.0 * math.sqrt(1.0 + band) - s, 1e-9))
    settle = 0.0
    if A is not None:
        decay = -np.linalg.eigvals(A).real.max()
        settle = min(0.5, 1.0 / decay) if decay > 0 else 0.5
    return max(4, math.ceil(share * guess) + math.ceil(settle / prob.dt) + 2)


def time_optimal_bound(
    bicycle: BicycleParams | None,
    speed: float,
    *,
    step: float,
    steering_rate_limit: float,
    steering_limit: float,
    plant: str = "dynamic",
    wheelbase: float | None = None,
    band: float = 0.02,
    horizon: float = 5.0,
    dt: float = 5e-3,
    terminal: str = "free",
) -> TimeOptimalBound:
    """Shortest time in which any controller could settle a heading step.

    Parameters
    ----------
    bicycle : BicycleParams or None
        Required for ``plant="dynamic"``; for ``"kinematic"`` only its
        wheelbase is used (as the default for ``wheelbase``).
    speed : float [m/s]
        Longitudinal speed V, in (0, 1000].
    step : float [rad]
        Heading step Δθ, 0 < |Δθ| ≤ π. A negative step (to the right) has
        the mirrored answer: the plant and the limits are symmetric.
    steering_rate_limit : float [rad/s]
        ρ > 0: |δ̇| ≤ ρ (e.g. :attr:`Actuator.max_steering_rate`).
    steering_limit : float [rad]
        δ_max in (0, π/2): |δ| ≤ δ_max.
    plant : {"dynamic", "kinematic"}
        Dynamic bicycle model (states v_y, r; linear tires) or kinematic
        θ̇ = V/l · δ.
    wheelbase : float [m], optional
        l for the kinematic plant; defaults to the bicycle's lf + lr. When
        both are given they must agree.
    band : float [-]
        Settling band as a fraction of |Δθ|, in [0, 1). ``band=0`` asks for
        the heading to be exactly Δθ from the bound on.
    horizon : float [s]
        The heading must stay in the band until the end of the horizon,
        rounded down to a whole number N_h of samples.
    dt : float [s]
        Sample time, in (0, horizon), at most :data:`MAX_SAMPLES` samples.
    terminal : {"free", "rest"}
        ``"free"`` (default): nothing is asked of the final state. This is
        the relaxation, so the bound is a lower bound on the settling time
        of any controller in a simulation of the same horizon.
        ``"rest"``: in addition the plant is at rest at the end of the
        horizon (δ = 0, and v_y = r = 0 for the dynamic plant), as after a
        completed manoeuvre; never shorter than ``"free"``. With
        ``band=0`` on the kinematic plant, rest at the end is the same as
        arriving at rest and holding: θ_{k+1} = θ_k forces δ_{k+1} = −δ_k
        from the arrival on, so δ = 0 at the end means δ = 0 at arrival,
        which gives the classical rest-to-rest closed forms (triangle
        2 sqrt(|Δθ| l/(V ρ)), or the trapezoid |Δθ| l/(V δ_max) + δ_max/ρ when
        the angle limit binds).

    Returns
    -------
    TimeOptimalBound
        ``time = N·dt`` with N the smallest feasible entry sample, and one
        trajectory that attains it; ``time = inf`` and ``feasible=False``
        (empty arrays) when the step cannot be settled within the horizon.

    Raises
    ------
    ParameterError
        For any argument out of its range (naming the argument, the value
        and the valid range).

    Notes
    -----
    *Sampling.* The zero-order hold restricts the rate to piecewise-constant
    values on the dt grid, so the discrete bound can exceed the continuous
    one (any measurable rate history) by about dt at most; and the band is
    checked at the samples t_k = k dt only (between samples the heading of
    the extremal trajectory may leave it by O(ρ V dt²/l)). The start, at
    rest with θ = 0, is sample 0; the entry sample N ≥ 1.

    *Relation to simulations.* A simulation of the same plant and limits
    whose heading is in the band from t_s to the end of the same horizon
    settles no earlier than about ``time`` − 2 dt: the piecewise-constant
    restriction above (≲ dt) and the interpolation of
    :mod:`headingctl.analysis.metrics` between the last sample outside the
    band and the first inside it (≤ one sample).

    *Method.* See the module docstring: condensed feasibility LPs on
    windows, bracketed by a relaxation and a restriction, galloping search
    from the kinematic closed form and bisection on N. For the paper vehicle
    (5 s, dt = 5 ms, 2 % band) a call takes about 0.1-0.2 s, 4 to 6 LPs.
    Slower: a step that takes most of the horizon (the programmes then span
    it, about 0.2 s each), and ``band=0`` (or nearly 0) with a long horizon,
    where the sampled plant can hold the heading exactly by steering back and
    forth at the Nyquist rate, which only a full-horizon programme rules out
    — seconds, up to tens of seconds close to an oversteering vehicle's
    critical speed. Keep the horizon short for ``band=0``.

    Examples
    --------
    Kinematic, rate limit only, arriving at rest: 2 sqrt(Δθ l / (V ρ)) to
    within 2 dt.

    >>> b = time_optimal_bound(None, 10.0, step=0.2, steering_rate_limit=0.5,
    ...                        steering_limit=1.5, plant="kinematic", wheelbase=2.5,
    ...                        band=0.0, terminal="rest", horizon=1.0)
    >>> round(b.time, 3), round(2 * (0.2 * 2.5 / (10.0 * 0.5)) ** 0.5, 3)
    (0.635, 0.632)
    """
    l = _validate(
        bicycle,
        speed,
        step,
        steering_rate_limit,
        steering_limit,
        plant,
        wheelbase,
        band,
        horizon,
        dt,
        terminal,
    )
    speed, step, band, dt = float(speed), float(step), float(band), float(dt)
    rate, angle = float(steering_rate_limit), float(steering_limit)
    samples = math.floor(horizon / dt + 1e-9)
    sign, size = (1.0 if step > 0 else -1.0), abs(step)

    A, B, idx, yaw = _plant_model(plant, bicycle, speed, l)
    Ay = yaw[0]
    if Ay.size:
        growth = float(np.linalg.eigvals(Ay).real.max()) * samples * dt
        if growth > math.log(MAX_GROWTH):
            vc = critical_speed(bicycle) if bicycle is not None else None
            raise ParameterError(
                "speed",
                speed,
                f"a speed at which the open-loop yaw mode grows by at most {MAX_GROWTH:.0e} "
                f"over the {samples * dt:g} s horizon (it grows by e^{growth:.3g}: above the "
                f"critical speed {vc or math.nan:.3g} m/s the vehicle is unstable); shorten "
                "the horizon",
            )
    if bicycle is not None:
        warn_if_critical(bicycle, speed, stacklevel=3)
    prob = _Problem(
        A,
        B,
        **idx,
        dt=dt,
        samples=samples,
        step=size,
        band=band,
        rate=rate,
        angle=angle,
        terminal=terminal,
    )
    estimate = _estimate(yaw, l, speed, size, rate, angle, band)
    guess = math.ceil(estimate / dt)
    found = _Search(prob, _settling_window(prob, Ay if Ay.size else None, guess, band)).run(guess)

    common: dict[str, Any] = {
        "dt": dt,
        "horizon": samples * dt,
        "band": band,
        "step": step,
        "steering_rate_limit": rate,
        "steering_limit": angle,
        "plant": plant,
        "terminal": terminal,
        "speed": speed,
    }
    if found is None:
        empty = np.empty(0)
        empty.flags.writeable = False
        return TimeOptimalBound(
            time=math.inf,
            feasible=False,
            t=empty,
            heading=empty,
            steering_angle=empty,
            steering_rate=empty,
            **common,
        )
    N, (v, K, end) = found
    # the search's witness is any vertex of the programme (rates chattering between the
    # limits where nothing binds); re-solve once for the one of least steering travel
    clean = prob.solve(N, K, end=end, polish=True)
    if clean is not None and prob.entry(clean) <= N:
        v = clean
    X = prob.simulate(v)
    arrays = {
        "t": np.arange(samples + 1) * dt,
        "heading": sign * X[:, prob.theta],
        "steering_angle": sign * X[:, prob.delta],
        "steering_rate": sign * rate * v,
    }
    for a in arrays.values():
        a.flags.writeable = False
    return TimeOptimalBound(time=N * dt, feasible=True, **arrays, **common)


def setup_time_optimal_bound(
    setup: Setup,
    speed: float,
    *,
    step: float = 20.0 * DEG,
    plant: str = "dynamic",
    band: float = 0.02,
    horizon: float = 5.0,
    dt: float = 5e-3,
    terminal: str = "free",
) -> TimeOptimalBound:
    """:func:`time_optimal_bound` for a set-up: its bicycle and its actuator's limits.

    The rate limit is :attr:`Actuator.max_steering_rate` (the no-load
    steering rate at the voltage limit), the angle limit
    :attr:`Actuator.steering_limit` and the wheelbase the bicycle's lf + lr.

    Examples
    --------
    >>> from headingctl.paper import paper_setup
    >>> b = setup_time_optimal_bound(paper_setup(), 10.0)
    >>> b.feasible, round(b.time, 3)
    (True, 1.015)
    """
    if not isinstance(setup, Setup):
        raise ParameterError("setup", setup, "a Setup")
    a = setup.actuator
    return time_optimal_bound(
        setup.bicycle,
        speed,
        step=step,
        steering_rate_limit=a.max_steering_rate,
        steering_limit=a.steering_limit,
        plant=plant,
        band=band,
        horizon=horizon,
        dt=dt,
        terminal=terminal,
    )

"""Nonlinear single-track (bicycle) plant with saturating tires.

States ``x = (v_y, r, ψ, X, Y, v_x)``: lateral velocity of the CG in the body
frame [m/s], yaw rate [rad/s], heading [rad], position of the CG in the world
frame [m], longitudinal speed [m/s]. Inputs ``u = (δ, a_x)``: front-wheel
steering angle [rad] and longitudinal acceleration v̇_x [m/s²]. The first two
states are those of the linear dynamic bicycle (:func:`.bicycle.dynamic_ab`).
Signs as in the paper: δ > 0 steers left, r > 0 yaws left, v_y > 0 points
left, and F_y = C α for small slip.

Equations (``# ref`` comments in :func:`single_track_rhs`):

- normal loads, static axle loads plus longitudinal load transfer,
  F_zf = m (g l_r − a_x h) / l, F_zr = m (g l_f + a_x h) / l, with h the CG
  height (each clipped to [0, m g]: a lifted axle carries nothing and the
  other the whole weight, so F_zf + F_zr = m g always);
- cornering stiffness per axle at that load, C(F_z) = C₀ (F_z / F_z0)^k,
  C₀ the stiffness at the static load F_z0 and k the load exponent (0: the
  stiffness as given, today's model; 1: proportional to load, CommonRoad's);
- slip angles from the full kinematics of each wheel,
  α_f = δ − atan2(v_y + l_f r, v_x), α_r = −atan2(v_y − l_r r, v_x), computed
  as α = atan(−v_lat / v_long) from the wheel's own velocity components
  (which is the same angle wherever the wheel rolls forward faster than the
  regularization speed v₀, see below);
- axle forces F_y = tire(α, C(F_z), μ, F_z) with the tire model of
  :mod:`.tires`;
- body: m (v̇_y + v_x r) = F_yf cos δ + F_yr, I_z ṙ = l_f F_yf cos δ − l_r F_yr;
- world frame: ψ̇ = r, Ẋ = v_x cos ψ − v_y sin ψ, Ẏ = v_x sin ψ + v_y cos ψ;
- speed: v̇_x = a_x, imposed (the drive and brake forces, including the
  −F_yf sin δ that the front tire adds along the body axis, are whatever keeps
  the speed on its profile). For a given speed profile v_x(t), set the state
  v_x to v_x(t) and a_x to its derivative (for the load transfer); the
  returned v̇_x is then a_x. The load transfer uses a_x, not the CG's
  longitudinal acceleration v̇_x − v_y r: the difference is second order in
  the lateral motion, and CommonRoad makes the same choice.

Outputs (:func:`outputs`): lateral acceleration a_y = v̇_y + v_x r =
(F_yf cos δ + F_yr) / m, per-axle slip angles, F_y and F_z, and friction use
|F_y| / (μ F_z). Since a saturating tire gives |F_y| ≤ μ F_z and
F_zf + F_zr = m g, |a_y| ≤ μ g holds at every state and speed.

Low speed
---------
The slip angle of a wheel is atan(−v_lat / v_long); as the speed vanishes this
is 0/0, and the lateral dynamics' time constant m v_x / (C_f + C_r) goes to
zero. Instead of switching to a kinematic model below a speed (CommonRoad
switches at |v| < 0.1 m/s, which is discontinuous and needs the steering
*rate*, an input this plant does not have), the denominator is floored
smoothly: |v_long| is replaced by

    d(v) = |v| + min(|v| − v₀, 0)² / (2 v₀),

which equals |v| for |v| ≥ v₀ (the model is exact there: every test against
the references runs above it), is C¹ at |v| = v₀ and is v₀/2 at standstill.
So no speed is ever divided by zero, the derivatives are finite and
continuously differentiable in v_x through 0 (reversing too), the forces
stay within the tire's grip at any speed, and below v₀ the tires act as
lateral dampers of rate C / d(v) that hold each wheel on its rolling
direction: the zero-slip equilibrium of both axles is the kinematic
single-track model (v_y = l_r r, r = v_x tan δ / l with the CG as
reference), which is what the plant becomes as v_x → 0. At standstill a
still vehicle stays still whatever the steering angle. The default v₀ =
1 m/s keeps the fastest lateral time constant at standstill at
m v₀ / (2 (C_f + C_r)) (1.7 ms for the paper's vehicle).

``small_angle``
---------------
:func:`derivatives` and :func:`outputs` take ``small_angle=True`` to replace
atan(z) by z in the slip angles and cos δ by 1 in the force projection:
α_f = δ − (v_y + l_f r)/v_x, α_r = −(v_y − l_r r)/v_x. With linear tires,
a_x = 0 and v_x ≥ v₀ this is exactly the linear dynamic bicycle of
:mod:`.bicycle` (paper eqs. (12)-(14)), and it is exactly the dynamics of
CommonRoad's ``vehicle_dynamics_st``. It exists for those comparisons; the
plant is the default, ``small_angle=False``. The two differ by the terms
atan z − z = O(z³) and 1 − cos δ = O(δ²), i.e. relatively by O(angle²).

Parameters as in CommonRoad
---------------------------
CommonRoad's ``vehicle_dynamics_st(x, u, p)`` (package
``commonroad-vehicle-models``, module ``vehiclemodels``) has states
(s_x, s_y, δ, v, Ψ, Ψ̇, β), inputs (steering rate v_δ, acceleration a along
the path) and builds its single-track from the multi-body parameter sets
``parameters_vehicle1..3`` (Ford Escort, BMW 320i, VW Vanagon). Ours from
theirs:

======================================  =============================================
ours (:class:`SingleTrackParams`)       CommonRoad
======================================  =============================================
``mass``                                ``p.m``
``yaw_inertia``                         ``p.I_z``
``lf``, ``lr``                          ``p.a``, ``p.b``
``cg_height``                           ``p.h_s`` (the sprung mass's CG height, which
                                        its code uses for load transfer — not ``p.h_cg``)
``friction``                            μ = ``p.tire.p_dy1``
``cornering_stiffness_front_axle``      μ C_Sf m g l_r / l, with C_Sf =
                                        −``p.tire.p_ky1`` / ``p.tire.p_dy1`` [1/rad]
                                        per unit load: C_Sf is a *coefficient*,
                                        stiffness over normal load, scaled by μ
``cornering_stiffness_rear_axle``       μ C_Sr m g l_f / l (C_Sr = C_Sf)
``stiffness_load_exponent``             1 (their stiffness is proportional to the load)
``gravity``                             9.81 (fixed in their code)
``tire``                                ``Linear()`` (their single-track is linear)
======================================  =============================================

and the states: v_x = v cos β, v_y = v sin β, r = Ψ̇, ψ = Ψ, X = s_x,
Y = s_y; δ is their state x[2] and our input; a_x is their a. Their
position kinematics, v cos(β + Ψ) and v sin(β + Ψ), are ours exactly.
Their dynamics are linearised: with v_x = v and v_y = v β (small β), their
Ψ̈ is our ṙ and their β̇ is our v̇_y / v_x under ``small_angle=True``
(their lateral balance m v (β̇ + Ψ̇) = F_yf + F_yr drops the term β v̇ of
d(v β)/dt: their acceleration acts along the path, ours along the body),
and their v̇ is our v̇_x = a_x. The tests hold each of these to rounding at
random states of all three vehicles.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import ranges
from ..errors import ParameterError
from ..params import BicycleParams, _validate, spec
from ..units import GRAVITY
from .tires import TIRE_MODELS, Fiala, TireModel, _param

__all__ = [
    "INPUTS",
    "OUTPUTS",
    "STATES",
    "SingleTrackOutputs",
    "SingleTrackParams",
    "derivatives",
    "outputs",
    "single_track_rhs",
]

#: State names in the order of the last axis of ``x``.
STATES: tuple[str, ...] = (
    "lateral_velocity",
    "yaw_rate",
    "heading",
    "x_position",
    "y_position",
    "longitudinal_speed",
)
#: Input names in the order of the last axis of ``u``.
INPUTS: tuple[str, ...] = ("steering_angle", "longitudinal_acceleration")
#: Fields of :class:`SingleTrackOutputs`.
OUTPUTS: tuple[str, ...] = (
    "lateral_acceleration",
    "slip_angle_front",
    "slip_angle_rear",
    "lateral_force_front_axle",
    "lateral_force_rear_axle",
    "normal_load_front_axle",
    "normal_load_rear_axle",
    "friction_use_front_axle",
    "friction_use_rear_axle",
)


@dataclass(frozen=True, slots=True, kw_only=True)
class SingleTrackParams:
    """Figures of the nonlinear single-track plant (SI).

    Attributes
    ----------
    mass : float [kg]
    yaw_inertia : float [kg m^2]
    lf, lr : float [m]
        CG to front and rear axle.
    cornering_stiffness_front_axle, cornering_stiffness_rear_axle : float [N/rad]
        Per axle (all its tires), at the static axle load.
    friction : float [-], in (0, 3]
        Peak friction coefficient μ of the road (see
        :data:`.tires.ROAD_SURFACES`; default 0.9, dry asphalt).
    cg_height : float [m], in [0, 10)
        CG height h for the longitudinal load transfer m a_x h / l (default 0:
        none).
    tire : TireModel
        Lateral force model (default :class:`.tires.Fiala`).
    gravity : float [m/s^2], in (0, 100]
    stiffness_load_exponent : float [-], in [0, 1]
        k in C(F_z) = C₀ (F_z / F_z0)^k (default 0: the stiffness as given).
    regularization_speed : float [m/s], in (0, 10]
        v₀: below this wheel speed the slip angle's denominator is floored
        smoothly (see the module notes; default 1 m/s).
    """

    mass: float = spec(ranges.MASS)
    yaw_inertia: float = spec(ranges.YAW_INERTIA)
    lf: float = spec(ranges.CG_TO_AXLE)
    lr: float = spec(ranges.CG_TO_AXLE)
    cornering_stiffness_front_axle: float = spec(ranges.CORNERING_STIFFNESS_AXLE)
    cornering_stiffness_rear_axle: float = spec(ranges.CORNERING_STIFFNESS_AXLE)
    friction: float = _param(0.9, "-", gt=0, le=3)
    cg_height: float = _param(0.0, "m", ge=0, lt=10)
    tire: TireModel = field(default_factory=Fiala)
    gravity: float = _param(GRAVITY, "m/s^2", gt=0, le=100)
    stiffness_load_exponent: float = _param(0.0, "-", ge=0, le=1)
    regularization_speed: float = _param(1.0, "m/s", gt=0, le=10)

    def __post_init__(self) -> None:
        _validate(self)
        if not isinstance(self.tire, TireModel):
            raise ParameterError(
                "SingleTrackParams.tire",
                self.tire,
                f"a tire model record, one of {tuple(TIRE_MODELS)}",
            )

    @property
    def wheelbase(self) -> float:
        """l = lf + lr, m."""
        return self.lf + self.lr

    @property
    def static_normal_loads(self) -> tuple[float, float]:
        """Front and rear axle loads at rest, m g l_r / l and m g l_f / l, N."""
        m, g, l = self.mass, self.gravity, self.wheelbase
        return m * g * self.lr / l, m * g * self.lf / l  # as single_track_rhs computes them

    def kernel_arguments(self) -> tuple[float, ...]:
        """(m, I_z, l_f, l_r, C_f, C_r, μ, h, g, k, v₀): the parameters of single_track_rhs."""
        return (
            float(self.mass),
            float(self.yaw_inertia),
            float(self.lf),
            float(self.lr),
            float(self.cornering_stiffness_front_axle),
            float(self.cornering_stiffness_rear_axle),
            float(self.friction),
            float(self.cg_height),
            float(self.gravity),
            float(self.stiffness_load_exponent),
            float(self.regularization_speed),
        )

    @property
    def bicycle(self) -> BicycleParams:
        """The linear bicycle's parameters (same body and stiffness)."""
        return BicycleParams(
            mass=self.mass,
            yaw_inertia=self.yaw_inertia,
            lf=self.lf,
            lr=self.lr,
            cornering_stiffness_front_axle=self.cornering_stiffness_front_axle,
            cornering_stiffness_rear_axle=self.cornering_stiffness_rear_axle,
        )

    @classmethod
    def from_bicycle(cls, p: BicycleParams, **kwargs: Any) -> SingleTrackParams:
        """The plant with the body and stiffness of ``p``; ``kwargs`` set (or override) fields."""
        body = {
            "mass": p.mass,
            "yaw_inertia": p.yaw_inertia,
            "lf": p.lf,
            "lr": p.lr,
            "cornering_stiffness_front_axle": p.cornering_stiffness_front_axle,
            "cornering_stiffness_rear_axle": p.cornering_stiffness_rear_axle,
        }
        return cls(**{**body, **kwargs})


def single_track_rhs(
    vy,
    r,
    psi,
    vx,
    delta,
    ax,
    m,
    iz,
    lf,
    lr,
    cf,
    cr,
    mu,
    h,
    g,
    k,
    v0,
    tire_force,
    tire_args,
    small_angle,
):
    """Array kernel of :func:`derivatives` and :func:`outputs`.

    Arguments broadcast: the states v_y [m/s], r [rad/s], ψ [rad], v_x [m/s];
    the inputs δ [rad], a_x [m/s²]; the parameters of
    :meth:`SingleTrackParams.kernel_arguments`; ``tire_force`` a kernel of
    :mod:`.tires` with its extra arguments ``tire_args`` (a tuple);
    ``small_angle`` a bool (see the module notes).

    Returns
    -------
    tuple
        (v̇_y, ṙ, ψ̇, Ẋ, Ẏ, v̇_x, a_y, α_f, α_r, F_yf, F_yr, F_zf, F_zr).

    Notes
    -----
    Plain arithmetic and numpy ufuncs on floats or arrays, no Python objects
    and no calls but to ``tire_force``: ``numba.njit`` compiles it for
    scalars, given a jitted ``tire_force``.
    """
    l = lf + lr
    fzf0 = m * g * lr / l  # static axle loads
    fzr0 = m * g * lf / l
    transfer = m * ax * h / l  # ref: longitudinal load transfer m a_x h / l
    weight = m * g  # a lifted axle carries nothing and the other everything: loads in [0, m g]
    fzf = np.minimum(np.maximum(fzf0 - transfer, 0.0), weight)  # ref: F_zf = m (g l_r − a_x h) / l
    fzr = np.minimum(np.maximum(fzr0 + transfer, 0.0), weight)  # ref: F_zr = m (g l_f + a_x h) / l
    cf_load = cf * (fzf / fzf0) ** k  # ref: C(F_z) = C₀ (F_z / F_z0)^k
    cr_load = cr * (fzr / fzr0) ** k
    uf = vy + lf * r  # lateral velocity of the front axle, body frame
    ur = vy - lr * r  # ... and of the rear axle (= its wheel frame: unsteered)
    if small_angle:
        avx = np.abs(vx)
        dvx = avx + np.minimum(avx - v0, 0.0) ** 2 / (2.0 * v0)  # d(v_x), = |v_x| for |v_x| ≥ v₀
        alpha_f = delta - uf / dvx  # ref: paper eq. (8) linearised: α_f = δ − (v_y + l_f r)/v_x
        alpha_r = -ur / dvx  # ref: paper eq. (9) linearised
        proj = 1.0
    else:
        cd = np.cos(delta)
        sd = np.sin(delta)
        long_f = vx * cd + uf * sd  # front wheel's velocity along and across its own plane
        lat_f = uf * cd - vx * sd
        along = np.abs(long_f)
        d_f = along + np.minimum(along - v0, 0.0) ** 2 / (2.0 * v0)  # smooth floor d(v), see notes
        avx = np.abs(vx)
        d_r = avx + np.minimum(avx - v0, 0.0) ** 2 / (2.0 * v0)
        alpha_f = np.arctan(-lat_f / d_f)  # ref: α_f = δ − atan2(v_y + l_f r, v_x) (v_long ≥ v₀)
        alpha_r = np.arctan(-ur / d_r)  # ref: α_r = −atan2(v_y − l_r r, v_x) (v_x ≥ v₀)
        proj = cd
    fyf = tire_force(alpha_f, cf_load, mu, fzf, *tire_args)
    fyr = tire_force(alpha_r, cr_load, mu, fzr, *tire_args)
    fyf_body = fyf * proj  # the front force's component across the body: F_yf cos δ
    ay = (fyf_body + fyr) / m  # ref: m (v̇_y + v_x r) = F_yf cos δ + F_yr
    dvy = ay - vx * r
    dr = (lf * fyf_body - lr * fyr) / iz  # ref: I_z ṙ = l_f F_yf cos δ − l_r F_yr
    cpsi = np.cos(psi)
    spsi = np.sin(psi)
    dX = vx * cpsi - vy * spsi  # ref: Ẋ = v_x cos ψ − v_y sin ψ
    dY = vx * spsi + vy * cpsi  # ref: Ẏ = v_x sin ψ + v_y cos ψ
    return dvy, dr, r, dX, dY, ax, ay, alpha_f, alpha_r, fyf, fyr, fzf, fzr


def _evaluate(x: Any, u: Any, p: SingleTrackParams, small_angle: bool, count: int) -> np.ndarray:
    """The first ``count`` results of :func:`single_track_rhs`, stacked on a last axis."""
    if not isinstance(p, SingleTrackParams):
        raise ParameterError("p", type(p).__name__, "a SingleTrackParams record")
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    if x.ndim == 0 or x.shape[-1] != len(STATES):
        raise ParameterError(
            "x", x.shape, f"an array whose last axis holds the {len(STATES)} states {STATES}"
        )
    if u.ndim == 0 or u.shape[-1] != len(INPUTS):
        raise ParameterError(
            "u", u.shape, f"an array whose last axis holds the {len(INPUTS)} inputs {INPUTS}"
        )
    res = single_track_rhs(
        x[..., 0],
        x[..., 1],
        x[..., 2],
        x[..., 5],
        u[..., 0],
        u[..., 1],
        *p.kernel_arguments(),
        p.tire.kernel,
        p.tire.kernel_arguments(),
        bool(small_angle),
    )
    out = np.empty((*np.broadcast_shapes(x.shape[:-1], u.shape[:-1]), count))
    for i in range(count):
        out[..., i] = res[i]  # broadcasts results that do not depend on every argument
    return out


def derivatives(x: Any, u: Any, p: SingleTrackParams, *, small_angle: bool = False) -> np.ndarray:
    """State derivatives of the single-track plant.

    Parameters
    ----------
    x : array_like, shape (..., 6)
        States (v_y [m/s], r [rad/s], ψ [rad], X [m], Y [m], v_x [m/s]).
    u : array_like, shape (..., 2)
        Inputs (δ [rad], a_x [m/s²]); leading axes broadcast with ``x``'s
        (one row of states and inputs per scenario).
    p : SingleTrackParams
    small_angle : bool
        Linearised slip angles and cos δ = 1, for comparisons only (see the
        module notes).

    Returns
    -------
    ndarray, shape (..., 6)
        (v̇_y, ṙ, ψ̇, Ẋ, Ẏ, v̇_x).

    Examples
    --------
    >>> p = SingleTrackParams(mass=924.0, yaw_inertia=748.0, lf=1.31, lr=0.62,
    ...                       cornering_stiffness_front_axle=132600.0,
    ...                       cornering_stiffness_rear_axle=132600.0)
    >>> x, u = [0.0, 0.0, 0.0, 0.0, 0.0, 10.0], [0.02, 0.0]  # 0.02 rad from straight at 10 m/s
    >>> derivatives(x, u, p).round(3).tolist()
    [2.01, 3.253, 0.0, 10.0, 0.0, 0.0]

    The light front axle (2911 N) already uses 71 % of its grip (Fiala, μ = 0.9):

    >>> round(float(outputs(x, u, p).friction_use_front_axle), 3)
    0.709
    """
    return _evaluate(x, u, p, small_angle, 6)


@dataclass(frozen=True, slots=True, kw_only=True)
class SingleTrackOutputs:
    """Outputs of the plant at given states and inputs (read-only arrays, shape of the batch).

    Attributes
    ----------
    lateral_acceleration : ndarray [m/s^2]
        a_y = v̇_y + v_x r.
    slip_angle_front, slip_angle_rear : ndarray [rad]
    lateral_force_front_axle, lateral_force_rear_axle : ndarray [N]
        F_y of each axle, in its wheel's frame.
    normal_load_front_axle, normal_load_rear_axle : ndarray [N]
    friction_use_front_axle, friction_use_rear_axle : ndarray [-]
        |F_y| / (μ F_z): 1 is the grip limit (a linear tire can exceed it).
    """

    lateral_acceleration: np.ndarray
    slip_angle_front: np.ndarray
    slip_angle_rear: np.ndarray
    lateral_force_front_axle: np.ndarray
    lateral_force_rear_axle: np.ndarray
    normal_load_front_axle: np.ndarray
    normal_load_rear_axle: np.ndarray
    friction_use_front_axle: np.ndarray
    friction_use_rear_axle: np.ndarray


def outputs(
    x: Any, u: Any, p: SingleTrackParams, *, small_angle: bool = False
) -> SingleTrackOutputs:
    """Lateral acceleration, slip angles, axle forces and friction use (see :func:`derivatives`)."""
    res = _evaluate(x, u, p, small_angle, 13)
    ay, af, ar, fyf, fyr, fzf, fzr = np.moveaxis(res[..., 6:], -1, 0)
    # A lifted axle (F_z = 0) carries no force with a saturating tire: its use is 0, not 0/0.
    use_f = np.abs(fyf) / np.maximum(p.friction * fzf, np.finfo(float).tiny)
    use_r = np.abs(fyr) / np.maximum(p.friction * fzr, np.finfo(float).tiny)
    arrays = [np.array(a, dtype=float) for a in (ay, af, ar, fyf, fyr, fzf, fzr, use_f, use_r)]
    for a in arrays:
        a.flags.writeable = False
    return SingleTrackOutputs(**dict(zip(OUTPUTS, arrays, strict=True)))

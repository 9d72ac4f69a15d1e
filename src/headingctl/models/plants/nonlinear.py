"""The nonlinear single-track plant: full slip kinematics and saturating tires.

The body of :mod:`headingctl.models.single_track` (lateral and yaw dynamics with slip
angles from atan, axle forces from a tire model of :mod:`headingctl.models.tires`,
longitudinal load transfer from the CG height) as a plant of the loop
(:mod:`headingctl.models.blocks`). Its states are the dynamic bicycle's,
``lateral_velocity, yaw_rate, heading`` [m/s, rad/s, rad]; the speed is an input
(constant, or a profile the engine imposes), and the position X, Y is integrated by
the engine for every plant.

It is two things at once:

- a plant like the others, through :meth:`NonlinearSingleTrack.linear`: its
  linearisation about straight driving (δ = 0, v_y = r = 0, constant speed), which is
  the linear dynamic bicycle with the same stiffness at every speed from the
  regularization speed v₀ (1 m/s) on. So the loop assembly, the linear analysis, the
  critical speed and the time-optimal bound take it unchanged;
- a plant with :meth:`NonlinearSingleTrack.derivatives`, which the engines look for
  (``getattr(plant, "derivatives", None)``): the nonlinear engine
  (:mod:`headingctl.sim.nonlinear`) integrates z' = A z + B_q q(z) + N(z), with N the
  difference between these derivatives and the linearisation's.

Below v₀ the model floors the slip angles' denominator smoothly (d(V) = V + (V − v₀)² /
(2 v₀) for V < v₀, see :mod:`~headingctl.models.single_track`), and the linearisation is
that of the floored model (the dynamic bicycle with d(V) for V in the slip angles and
the steering gain V / d(V)), so that the residual N holds no fast lateral mode the
linear part does not.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ...errors import ParameterError
from ...units import GRAVITY
from ..bicycle import dynamic_ab
from ..blocks import PlantLinear, Signal
from ..single_track import OUTPUTS, SingleTrackOutputs, SingleTrackParams, single_track_rhs
from ..tires import TIRE_MODELS, Fiala, TireModel
from .dynamic import DynamicBicycle

__all__ = ["NonlinearSingleTrack"]

_V0 = next(
    f.default
    for f in SingleTrackParams.__dataclass_fields__.values()
    if f.name == "regularization_speed"
)


@dataclass(frozen=True, slots=True)
class NonlinearSingleTrack:
    """Single-track plant with saturating tires (Fiala by default), linearised for the analysis.

    Attributes
    ----------
    tire : TireModel
        The lateral force model of both axles (:data:`~headingctl.models.tires.TIRE_MODELS`);
        :meth:`for_setup` takes the set-up's (``[tires] model``).
    regularization_speed : float [m/s]
        v₀ of the low-speed floor (see the module notes).

    Examples
    --------
    >>> from headingctl.params import LoopParams
    >>> from headingctl.paper import paper_setup
    >>> p = LoopParams.from_setup(paper_setup(), [10.0])
    >>> plant = NonlinearSingleTrack()
    >>> d = plant.derivatives(np.zeros((1, 3)), np.array([0.02]), p)  # 0.02 rad at 10 m/s
    >>> d.round(3).tolist()   # v̇_y [m/s²], ṙ [rad/s²], θ̇ [rad/s]: the tires already bend
    [[2.01, 3.253, 0.0]]
    >>> (plant.linear(p).B[0, :2] * 0.02).round(3).tolist()   # the linear tires' figures
    [2.87, 4.644]
    """

    name: str = "nonlinear"
    description: str = "nonlinear single-track, saturating tires (Fiala by default)"
    states: tuple[str, ...] = ("lateral_velocity", "yaw_rate", "heading")
    tire: TireModel = field(default_factory=Fiala)
    regularization_speed: float = _V0

    def __post_init__(self) -> None:
        if not isinstance(self.tire, TireModel):
            raise ParameterError(
                "NonlinearSingleTrack.tire",
                self.tire,
                f"a tire model record, one of {tuple(TIRE_MODELS)}",
            )
        if not (0.0 < float(self.regularization_speed) <= 10.0):
            raise ParameterError(
                "NonlinearSingleTrack.regularization_speed",
                self.regularization_speed,
                "in (0, 10] m/s",
            )

    def for_setup(self, setup: Any) -> NonlinearSingleTrack:
        """The plant with the set-up's tire model (``setup.tires.model``)."""
        return replace(self, tire=setup.tires.model)

    def check(self, params: Any) -> None:
        DynamicBicycle().check(params)

    def critical_speed(self, params: Any) -> np.ndarray:
        """The linearisation's (the dynamic bicycle's) critical speed, m/s."""
        return DynamicBicycle().critical_speed(params)

    def warn_critical(self, params: Any) -> None:
        DynamicBicycle().warn_critical(params)

    def _floor(self, speed: Any) -> np.ndarray:
        """d(V): the slip angles' denominator, = |V| from v₀ on."""
        v0 = float(self.regularization_speed)
        a = np.abs(np.asarray(speed, dtype=float))
        return a + np.minimum(a - v0, 0.0) ** 2 / (2.0 * v0)

    def linear(self, params: Any) -> PlantLinear:
        """The linearisation about straight driving at each scenario's speed.

        From v₀ on it is :class:`DynamicBicycle`'s model exactly; below, the slip angles
        divide by d(V) instead of V and the front slip moves by V / d(V) per radian of
        steering (α_f ≈ (V δ − v_y − l_f r) / d(V)), the lateral balance keeping V r.
        """
        p = params
        S = len(p)
        V = np.asarray(p.speed, dtype=float)
        d = self._floor(V)
        Ap, Bp = dynamic_ab(
            p.mass,
            p.yaw_inertia,
            p.lf,
            p.lr,
            p.cornering_stiffness_front_axle,
            p.cornering_stiffness_rear_axle,
            d,
        )
        Ap = Ap.copy()
        Ap[:, 0, 1] += d - V  # −V r in the lateral balance, not −d r
        Bp = Bp * (V / d)[:, None]
        A = np.zeros((S, 3, 3))
        A[:, :2, :2] = Ap
        A[:, 2, 1] = 1.0  # θ̇ = r
        B = np.zeros((S, 3))
        B[:, :2] = Bp
        zero = np.zeros(S)
        e = np.eye(3)
        ay = A[:, 0].copy()
        ay[:, 1] += V  # a_y = v̇_y + V r
        return PlantLinear(
            A=A,
            B=B,
            outputs={
                "yaw_rate": Signal(np.broadcast_to(e[1], (S, 3)).copy(), zero.copy()),
                "lateral_velocity": Signal(np.broadcast_to(e[0], (S, 3)).copy(), zero.copy()),
                "lateral_acceleration": Signal(ay, B[:, 0].copy()),
            },
        )

    def kernel_arguments(self, params: Any, index: int | None = None) -> tuple[Any, ...]:
        """The parameters of :func:`~headingctl.models.single_track.single_track_rhs` after
        the states and inputs: arrays over the scenarios, or floats of scenario ``index``."""
        p = params

        def pick(a: Any) -> Any:
            return float(np.asarray(a)[index]) if index is not None else np.asarray(a, float)

        one = 1.0 if index is not None else np.ones(len(p))
        return (
            pick(p.mass),
            pick(p.yaw_inertia),
            pick(p.lf),
            pick(p.lr),
            pick(p.cornering_stiffness_front_axle),
            pick(p.cornering_stiffness_rear_axle),
            pick(p.friction),
            pick(p.cg_height),
            GRAVITY * one,
            0.0 * one,
            float(self.regularization_speed) * one,
            type(self.tire).kernel,
            self.tire.kernel_arguments(),
            False,
        )

    def single_track(self, params: Any, index: int = 0) -> SingleTrackParams:
        """Scenario ``index`` of ``params`` as :class:`SingleTrackParams` (this plant's tire)."""
        p = params
        return SingleTrackParams(
            mass=float(p.mass[index]),
            yaw_inertia=float(p.yaw_inertia[index]),
            lf=float(p.lf[index]),
            lr=float(p.lr[index]),
            cornering_stiffness_front_axle=float(p.cornering_stiffness_front_axle[index]),
            cornering_stiffness_rear_axle=float(p.cornering_stiffness_rear_axle[index]),
            friction=float(p.friction[index]),
            cg_height=float(p.cg_height[index]),
            tire=self.tire,
            regularization_speed=float(self.regularization_speed),
        )

    def _evaluate(
        self, x: Any, delta: Any, params: Any, speed: Any, acceleration: Any
    ) -> tuple[Any, ...]:
        x = np.asarray(x, dtype=float)
        if x.ndim == 0 or x.shape[-1] != len(self.states):
            raise ParameterError("x", x.shape, f"an array whose last axis holds {self.states}")
        vx = np.asarray(params.speed if speed is None else speed, dtype=float)
        ax = np.asarray(0.0 if acceleration is None else acceleration, dtype=float)
        return single_track_rhs(
            x[..., 0],
            x[..., 1],
            x[..., 2],
            vx,
            np.asarray(delta, dtype=float),
            ax,
            *self.kernel_arguments(params),
        )

    def derivatives(
        self, x: Any, delta: Any, params: Any, *, speed: Any = None, acceleration: Any = None
    ) -> np.ndarray:
        """(v̇_y, ṙ, θ̇) of S scenarios, shape (S, 3).

        Parameters
        ----------
        x : array_like, shape (S, 3)
            States (v_y [m/s], r [rad/s], θ [rad]).
        delta : array_like, shape (S,)
            Front-wheel angle [rad].
        params : LoopParams
            S scenarios (their speed, body, stiffness, μ and CG height).
        speed : array_like, shape (S,), optional
            Longitudinal speed [m/s] where it is not ``params.speed`` (a speed profile).
        acceleration : array_like, shape (S,), optional
            Longitudinal acceleration a_x [m/s²] (load transfer); default 0.
        """
        res = self._evaluate(x, delta, params, speed, acceleration)
        return np.stack(np.broadcast_arrays(res[0], res[1], res[2]), axis=-1)

    def outputs(
        self, x: Any, delta: Any, params: Any, *, speed: Any = None, acceleration: Any = None
    ) -> SingleTrackOutputs:
        """Lateral acceleration, slip angles, axle forces, loads and friction use (see
        :func:`headingctl.models.single_track.outputs`), arguments as :meth:`derivatives`."""
        res = self._evaluate(x, delta, params, speed, acceleration)
        ay, af, ar, fyf, fyr, fzf, fzr = np.broadcast_arrays(*res[6:])
        mu = np.asarray(params.friction, dtype=float)
        tiny = np.finfo(float).tiny
        use_f = np.abs(fyf) / np.maximum(mu * fzf, tiny)
        use_r = np.abs(fyr) / np.maximum(mu * fzr, tiny)
        arrays = [np.array(a, dtype=float) for a in (ay, af, ar, fyf, fyr, fzf, fzr, use_f, use_r)]
        for a in arrays:
            a.flags.writeable = False
        return SingleTrackOutputs(**dict(zip(OUTPUTS, arrays, strict=True)))

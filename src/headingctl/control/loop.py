"""Closed-loop assembly: plant + actuator + controller as a piecewise-affine system.

Every loop headingctl simulates has the form

    ż = A z + B_q q,        q_k = sat(W_k z + Σ_{j<k} C_kj q_j, ±λ_k)

with an augmented state z = (plant states, actuator states, ``one``,
``reference``, ``reference_rate``). The constant state ``one`` (ż = 0) carries
the affine terms; the reference moves as ṙ = ρ with ρ held per time step, so a
piecewise-linear reference is exact. The saturated channels q_k are the
controller's outputs in cascade order (outer loop first); each is linear in z
while no limit switches, so within a *mode* (which limits are active, and at
which sign) the loop is linear: ż = M_mode z. That is what lets the engine
step it exactly (see :mod:`headingctl.sim.engine`).

The plant code knows nothing of the controller: a controller is any object
with a ``channels(layout)`` method (see :mod:`headingctl.control.controllers`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np

from ..errors import ParameterError
from ..models.actuator import motor_state_space
from ..models.bicycle import dynamic_matrices, warn_if_critical
from ..params import Setup

__all__ = ["Channel", "Controller", "Layout", "LoopModel", "assemble"]

PlantKind = Literal["dynamic", "kinematic"]
ActuatorKind = Literal["motor", "ideal"]


@dataclass(frozen=True, slots=True)
class Layout:
    """Where each named quantity sits in the augmented state.

    Attributes
    ----------
    states : tuple of str
        Names of z's entries, in order.
    plant, actuator : str
        The plant (``"dynamic"`` / ``"kinematic"``) and actuator
        (``"motor"`` / ``"ideal"``) kinds.
    speed, wheelbase, gear_ratio : float
        V [m/s], l [m], N [-] (N = 1 for the ideal actuator).
    steering_limit, voltage_limit : float
        δ_max [rad], V_max [V].
    """

    states: tuple[str, ...]
    plant: str
    actuator: str
    speed: float
    wheelbase: float
    gear_ratio: float
    steering_limit: float
    voltage_limit: float

    def index(self, name: str) -> int:
        """Position of a state in z."""
        return self.states.index(name)

    def has(self, name: str) -> bool:
        return name in self.states

    def unit(self, name: str) -> np.ndarray:
        """Row vector selecting one state."""
        e = np.zeros(len(self.states))
        e[self.index(name)] = 1.0
        return e

    def yaw_rate_row(self) -> np.ndarray:
        """Row w with yaw rate = w·z, for plants where it is a state (dynamic model).

        For the kinematic model yaw rate is (V/l) δ, which depends on the
        steering angle; controllers that feed back yaw rate use
        :meth:`steering_to_yaw_rate` for that case.
        """
        if self.has("yaw_rate"):
            return self.unit("yaw_rate")
        if self.actuator == "motor":
            return self.unit("motor_angle") * (self.speed / self.wheelbase / self.gear_ratio)
        raise ParameterError("controller", "yaw-rate feedback",
                             "used with the dynamic model or with the motor actuator "
                             "(kinematic + ideal makes yaw rate an algebraic function of "
                             "the command)")


@dataclass(frozen=True, slots=True)
class Channel:
    """One saturated controller output q = sat(w·z + c·q_prev, ±limit).

    Attributes
    ----------
    name : str
        e.g. ``"steering_command"`` or ``"motor_voltage"``.
    weights : ndarray, shape (n,)
        w, on the augmented state.
    coupling : tuple of float
        c, one entry per earlier channel.
    limit : float
        λ > 0, in the channel's unit.
    """

    name: str
    weights: np.ndarray
    coupling: tuple[float, ...]
    limit: float


class Controller(Protocol):
    """A controller produces its saturated channels for a given loop layout.

    The last channel drives the actuator: the steering angle for the ideal
    actuator [rad], the motor voltage for the motor [V].
    """

    def channels(self, layout: Layout) -> list[Channel]: ...

    def describe(self) -> dict[str, float | str]: ...


@dataclass(frozen=True, slots=True)
class LoopModel:
    """A closed loop in piecewise-affine form, ready for the engine.

    Attributes
    ----------
    layout : Layout
    A : ndarray, shape (n, n)
        Open-loop augmented dynamics (the plant driven by the actuator states,
        the reference ramp ṙ = ρ).
    Bq : ndarray, shape (n, K)
        How the channel outputs drive the state.
    W : ndarray, shape (K, n)
    Cq : ndarray, shape (K, K)
        Strictly lower-triangular coupling between channels.
    limits : ndarray, shape (K,)
    channel_names : tuple of str
    """

    layout: Layout
    A: np.ndarray
    Bq: np.ndarray
    W: np.ndarray
    Cq: np.ndarray
    limits: np.ndarray
    channel_names: tuple[str, ...]

    def mode_matrix(self, signs: tuple[int, ...]) -> np.ndarray:
        """M with ż = M z in the mode where channel k is saturated at sign signs[k] (0: linear)."""
        n, K = self.A.shape[0], self.W.shape[0]
        one = self.layout.index("one")
        Q = np.zeros((K, n))
        for k in range(K):
            if signs[k]:
                Q[k, one] = signs[k] * self.limits[k]
            else:
                Q[k] = self.W[k] + self.Cq[k, :k] @ Q[:k]
        return self.A + self.Bq @ Q


def assemble(
    setup: Setup,
    *,
    speed: float,
    controller: Controller,
    plant: PlantKind = "dynamic",
    actuator: ActuatorKind = "motor",
) -> LoopModel:
    """Build the closed loop of plant, actuator and controller.

    Parameters
    ----------
    setup : Setup
    speed : float [m/s]
        Longitudinal speed; > 0 for the dynamic model, ≥ 0 for the kinematic.
    controller : Controller
    plant : {"dynamic", "kinematic"}
    actuator : {"motor", "ideal"}
        ``"ideal"``: the front wheel follows the (limited) command at once.

    Returns
    -------
    LoopModel
    """
    if plant not in ("dynamic", "kinematic"):
        raise ParameterError("plant", plant, 'one of "dynamic", "kinematic"')
    if actuator not in ("motor", "ideal"):
        raise ParameterError("actuator", actuator, 'one of "motor", "ideal"')
    if plant == "kinematic" and not (np.isfinite(speed) and speed >= 0):
        raise ParameterError("speed", speed, "a finite number >= 0 m/s")
    p, act = setup.bicycle(), setup.actuator

    states: list[str] = (["lateral_velocity", "yaw_rate", "heading"] if plant == "dynamic"
                         else ["heading"])
    if actuator == "motor":
        states += ["motor_current", "motor_speed", "motor_angle"]
    states += ["one", "reference", "reference_rate"]
    N = act.gear_ratio if actuator == "motor" else 1.0
    layout = Layout(states=tuple(states), plant=plant, actuator=actuator, speed=float(speed),
                    wheelbase=p.wheelbase, gear_ratio=N, steering_limit=act.steering_limit,
                    voltage_limit=act.voltage_limit)
    n = len(states)
    ix = layout.index
    A = np.zeros((n, n))
    # b_delta: how the front-wheel angle drives the plant states
    b_delta = np.zeros(n)
    if plant == "dynamic":
        Ap, Bp = dynamic_matrices(p, speed)
        warn_if_critical(p, speed, stacklevel=3)
        vy, r = ix("lateral_velocity"), ix("yaw_rate")
        A[np.ix_([vy, r], [vy, r])] = Ap
        b_delta[[vy, r]] = Bp[:, 0]
        A[ix("heading"), r] = 1.0  # θ̇ = r
    else:
        b_delta[ix("heading")] = speed / p.wheelbase  # paper eq. (26)
    A[ix("reference"), ix("reference_rate")] = 1.0  # ṙ = ρ

    chans = controller.channels(layout)
    if not chans:
        raise ValueError("a controller needs at least one channel")
    K = len(chans)
    Bq = np.zeros((n, K))
    if actuator == "motor":
        ms = motor_state_space(act)
        m_ix = [ix("motor_current"), ix("motor_speed"), ix("motor_angle")]
        A[np.ix_(m_ix, m_ix)] = ms.A
        Bq[m_ix, K - 1] = ms.B[:, 0]  # the last channel is the motor voltage
        A[:, ix("motor_angle")] += b_delta / N  # δ = θ_m / N drives the vehicle
    else:
        Bq[:, K - 1] = b_delta  # the last channel is the front-wheel angle itself
    W = np.array([c.weights for c in chans], dtype=float)
    Cq = np.zeros((K, K))
    for k, c in enumerate(chans):
        if len(c.coupling) != k:
            raise ValueError(f"channel {c.name} must couple to exactly {k} earlier channels")
        Cq[k, :k] = c.coupling
    limits = np.array([c.limit for c in chans], dtype=float)
    return LoopModel(layout=layout, A=A, Bq=Bq, W=W, Cq=Cq, limits=limits,
                     channel_names=tuple(c.name for c in chans))

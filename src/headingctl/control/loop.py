"""Closed-loop assembly: plant + actuator + controller as one piecewise-affine system.

Every loop headingctl simulates has the form

    ż = A z + B_q q,        q_k = sat(W_k z + Σ_{j<k} C_kj q_j, ±λ_k)

with an augmented state z = (plant states, actuator states, controller states,
``one``, ``reference``, ``reference_rate``). The constant state ``one`` (ż = 0)
carries the affine terms; the reference moves as ṙ = ρ with ρ held per time step, so
a piecewise-linear reference is exact. The saturated channels q_k are the
controller's outputs in cascade order (outer loop first), the last one driving the
actuator; each is linear in z while no limit switches, so within a *mode* (which
limits are active, and at which sign) the loop is linear: ż = M_mode z. That is what
lets the engine step it exactly (see :mod:`headingctl.sim.kernels`).

The blocks are found in their registries (:data:`~headingctl.models.plants.PLANTS`,
:data:`~headingctl.models.actuators.ACTUATORS`) and declare themselves
(:mod:`headingctl.models.blocks`, :mod:`headingctl.control.law`); this module is the
only place they are wired together. Besides the loop's matrices it gives every named
signal of the loop as a row over (z, q), so that the engines read the steering
angle, the yaw rate, the lateral acceleration … from one definition.

Assembly works on S scenarios of one *loop family* at once (same plant, actuator and
controller structure; any parameters): every array carries a leading scenario axis.
A single scenario is the case S = 1.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import ParameterError
from ..models.actuators import ACTUATORS
from ..models.blocks import PLANT_OUTPUTS, Plant, SteeringActuator
from ..models.plants import PLANTS
from .law import ControlContext, Controller

__all__ = [
    "Layout",
    "LoopModel",
    "OpenLoop",
    "Row",
    "assemble",
    "open_loop",
    "require_piecewise_linear",
]

#: The constant states at the end of z, in order.
CONSTANT_STATES = ("one", "reference", "reference_rate")


@dataclass(frozen=True, slots=True)
class Row:
    """A signal of the loop, linear in the state and the channel outputs: y = c·z + d·q.

    Attributes
    ----------
    c : ndarray, shape (S, n)
    d : ndarray, shape (S, K)
    """

    c: np.ndarray
    d: np.ndarray


@dataclass(frozen=True, slots=True)
class Layout:
    """Where each named quantity sits in the augmented state, and which blocks make it.

    Attributes
    ----------
    states : tuple of str
        Names of z's entries, in order.
    plant, actuator, controller : str
        The blocks' names.
    channels : tuple of str
        The controller's channels in cascade order; the last drives the actuator.
    """

    states: tuple[str, ...]
    plant: str
    actuator: str
    controller: str
    channels: tuple[str, ...]
    controller_states: tuple[str, ...] = ()

    def index(self, name: str) -> int:
        """Position of a state in z."""
        return self.states.index(name)

    def has(self, name: str) -> bool:
        return name in self.states

    def channel(self, name: str) -> int | None:
        """Position of a channel, or None if the controller has none of that name."""
        return self.channels.index(name) if name in self.channels else None


@dataclass(frozen=True, slots=True)
class LoopModel:
    """S closed loops of one family in piecewise-affine form, ready for the engines.

    Attributes
    ----------
    layout : Layout
    A : ndarray, shape (S, n, n)
        Open-loop augmented dynamics (plant driven by the actuator, actuator and
        controller states, the reference ramp ṙ = ρ).
    Bq : ndarray, shape (S, n, K)
        How the channel outputs drive the state.
    W : ndarray, shape (S, K, n)
    Cq : ndarray, shape (S, K, K)
        Strictly lower-triangular coupling between channels.
    limits : ndarray, shape (S, K)
    signals : dict of str to Row
        Every named signal of the loop (plant outputs, steering angle and rate,
        actuator outputs, the heading, the reference) as a row over (z, q).
    """

    layout: Layout
    A: np.ndarray
    Bq: np.ndarray
    W: np.ndarray
    Cq: np.ndarray
    limits: np.ndarray
    signals: dict[str, Row]

    @property
    def channel_names(self) -> tuple[str, ...]:
        return self.layout.channels

    @property
    def size(self) -> int:
        """Number of scenarios S."""
        return int(self.A.shape[0])

    def fold_reference(self, reference: float) -> LoopModel:
        """The same loops for a constant reference, without the reference states.

        With θ_ref constant, ``reference`` and ``reference_rate`` are constants; the
        reference folds into the ``one`` column, leaving z = (blocks' states, one).
        """
        lay = self.layout
        one, ref = lay.index("one"), lay.index("reference")
        idx = np.array([i for i, s in enumerate(lay.states) if s not in CONSTANT_STATES] + [one])
        # np.take, which writes its result in order (a fancy index after a slice returns a
        # transposed array, and making that contiguous costs ten times the gather)
        S, n, _ = self.A.shape
        m = idx.size
        A = np.take(self.A.reshape(S, n * n), (idx[:, None] * n + idx).ravel(), axis=1).reshape(
            S, m, m
        )
        A[:, :, -1] += reference * np.take(self.A[:, :, ref], idx, axis=1)
        W = np.take(self.W, idx, axis=2)
        W[:, :, -1] += reference * self.W[:, :, ref]

        def fold(r: Row) -> Row:
            c = np.take(r.c, idx, axis=1)
            c[:, -1] += reference * r.c[:, ref]
            return Row(c, r.d)

        layout = Layout(
            states=tuple(lay.states[i] for i in idx),
            plant=lay.plant,
            actuator=lay.actuator,
            controller=lay.controller,
            channels=lay.channels,
            controller_states=lay.controller_states,
        )
        return LoopModel(
            layout=layout,
            A=A,
            Bq=np.take(self.Bq, idx, axis=1),
            W=W,
            Cq=self.Cq,
            limits=self.limits,
            signals={k: fold(v) for k, v in self.signals.items()},
        )

    def mode_matrices(self) -> np.ndarray:
        """M (S, 3^K, n, n) with ż = M[:, code] z in each mode.

        The mode code is Σ_k s_k 3^k with s_k = 0 (at −λ_k), 1 (linear), 2 (at +λ_k).
        """
        S, n, _ = self.A.shape
        K = self.W.shape[1]
        one = self.layout.index("one")
        out = np.empty((S, 3**K, n, n))
        for code in range(3**K):
            Q = np.zeros((S, K, n))
            for k in range(K):
                sign = (code // 3**k) % 3 - 1
                if sign:
                    Q[:, k, one] = sign * self.limits[:, k]
                else:
                    # the coupling Σ_j Cq[k, j] q_j written out (einsum on these small
                    # operands costs more than the rest of this function)
                    Q[:, k] = self.W[:, k]
                    for j in range(k):
                        Q[:, k] += self.Cq[:, k, j, None] * Q[:, j]
            out[:, code] = self.A + self.Bq @ Q
        return out


@dataclass(frozen=True, slots=True)
class _Wiring:
    """What the blocks declare, placed in the loop's state (see :func:`_wire`)."""

    states: tuple[str, ...]
    A: np.ndarray  # (S, n, n): the blocks' own dynamics, ṙ = ρ
    Bq: np.ndarray  # (S, n, K)
    M: np.ndarray  # (S, n_m, n): the measured signals over z ...
    Mq: np.ndarray  # (S, n_m, K): ... and over q (non-zero: a signal that follows q at once)
    signals: dict[str, Row]
    law: Any  # ControlLaw
    plant: Plant
    actuator: SteeringActuator
    controller: Controller
    controller_states: slice


def _wire(
    params: Any, controller: Controller, plant: str | Plant, actuator: str | SteeringActuator
) -> _Wiring:
    """Place the blocks' states, dynamics and signals in z; ask the controller for its law."""
    pl = PLANTS.resolve(plant)
    ac = ACTUATORS.resolve(actuator)
    p = params
    S = len(p)
    pl.check(p)
    P = pl.linear(p)
    act = ac.linear(p)
    if "heading" not in pl.states:
        raise ParameterError(f"plant {pl.name}", pl.states, 'states that include "heading"')
    missing = [o for o in PLANT_OUTPUTS if o not in P.outputs]
    if missing:
        raise ParameterError(
            f"plant {pl.name}", sorted(P.outputs), f"outputs that include {', '.join(missing)}"
        )
    np_, na = len(pl.states), len(ac.states)
    ps, as_ = slice(0, np_), slice(np_, np_ + na)
    # every signal of the blocks over their states (x_p, x_a) and the actuator input u
    rows: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def over_blocks(c_block: np.ndarray, at: slice) -> np.ndarray:
        c = np.zeros((S, np_ + na))
        c[:, at] = c_block
        return c

    delta_c, delta_d = act.steering_angle.C, act.steering_angle.D
    for name, sig in P.outputs.items():
        # y = C x_p + D δ, with δ = c_a x_a + d_a u
        c = over_blocks(sig.C, ps)
        c[:, as_] += sig.D[:, None] * delta_c
        rows[name] = (c, sig.D * delta_d)
    for k, name in enumerate(pl.states):
        rows.setdefault(
            name, (over_blocks(np.broadcast_to(np.eye(np_)[k], (S, np_)), ps), np.zeros(S))
        )
    rows["steering_angle"] = (over_blocks(delta_c, as_), delta_d.copy())
    if act.steering_rate is not None:
        rows["steering_rate"] = (over_blocks(act.steering_rate.C, as_), act.steering_rate.D.copy())
    for name, sig in act.outputs.items():
        rows[name] = (over_blocks(sig.C, as_), sig.D.copy())

    ctx = ControlContext(
        size=S,
        measurable=("reference", *rows),
        steering_limit=np.asarray(p.steering_limit, float),
        actuator_input=ac.input,
        input_limit=ac.input_limit(p),
        position=ac.position,
        position_scale=ac.position_scale(p),
    )
    law = controller.law(ctx)
    if law.size != S:
        raise ParameterError("controller", law.size, f"a law for the {S} scenarios")
    nc = len(law.states)
    states = (*pl.states, *ac.states, *law.states, *CONSTANT_STATES)
    n = len(states)
    K = len(law.channels)
    cs = slice(np_ + na, np_ + na + nc)
    ref, rate = states.index("reference"), states.index("reference_rate")

    def zrow(name: str) -> Row:
        """A signal's row over (z, q); the actuator input u is the last channel."""
        c = np.zeros((S, n))
        d = np.zeros((S, K))
        if name == "reference":
            c[:, ref] = 1.0
        else:
            c[:, : np_ + na], d[:, K - 1] = rows[name]
        return Row(c, d)

    signals = {name: zrow(name) for name in ("reference", *rows)}
    for k, name in enumerate(law.states):
        c = np.zeros((S, n))
        c[:, np_ + na + k] = 1.0
        signals[name] = Row(c, np.zeros((S, K)))
    M = np.zeros((S, len(law.measured), n))
    Mq = np.zeros((S, len(law.measured), K))
    for j, name in enumerate(law.measured):
        if name not in ctx.measurable:
            raise ParameterError(
                f"controller {controller.name}",
                name,
                "a signal this loop can measure: " + ", ".join(ctx.measurable),
            )
        M[:, j], Mq[:, j] = signals[name].c, signals[name].d
    A = np.zeros((S, n, n))
    Bq = np.zeros((S, n, K))
    A[:, ps, ps] = P.A
    A[:, as_, as_] = act.A
    # the plant is driven by δ = c_a x_a + d_a u, u the last channel
    A[:, ps, as_] += P.B[:, :, None] * delta_c[:, None, :]
    Bq[:, ps, K - 1] += P.B * delta_d[:, None]
    Bq[:, as_, K - 1] += act.B
    # the controller's states: ẋ_c = A_c x_c + B_c m + E_c q
    A[:, cs, cs] = law.A
    Bq[:, cs, :] += law.E
    A[:, ref, rate] = 1.0  # ṙ = ρ
    return _Wiring(
        states=states,
        A=A,
        Bq=Bq,
        M=M,
        Mq=Mq,
        signals=signals,
        law=law,
        plant=pl,
        actuator=ac,
        controller=controller,
        controller_states=cs,
    )


def assemble(
    params: Any,
    *,
    controller: Controller,
    plant: str | Plant = "dynamic",
    actuator: str | SteeringActuator = "motor",
    warn: bool = True,
    residual: bool = False,
) -> LoopModel:
    """Build the closed loops of plant, actuator and controller for S scenarios.

    Parameters
    ----------
    params : LoopParams
        Use ``LoopParams.from_setup(setup, speed)`` for one scenario.
    controller : Controller
        e.g. :class:`~headingctl.control.controllers.CascadedP`.
    plant, actuator : str or block
        A name in :data:`~headingctl.models.plants.PLANTS` /
        :data:`~headingctl.models.actuators.ACTUATORS`, or such a block.
    warn : bool
        Warn (:class:`~headingctl.errors.CriticalSpeedWarning`) for scenarios at or
        above the critical speed.
    residual : bool
        The caller adds the plant's nonlinear residual (its ``derivatives`` less the
        linear model) to the loop, as :mod:`headingctl.sim.nonlinear` does. Without it a
        plant with ``derivatives`` is refused: an engine that stepped the loop as
        assembled would simulate the plant's linearisation instead of the plant.

    Returns
    -------
    LoopModel

    Examples
    --------
    >>> from headingctl.params import LoopParams
    >>> from headingctl.paper import paper_setup
    >>> from headingctl.control import CascadedP
    >>> loop = assemble(LoopParams.from_setup(paper_setup(), [4.0]),
    ...                 controller=CascadedP(kp=0.8, inner_gain=1.6))
    >>> loop.layout.states[:3], loop.layout.channels
    (('lateral_velocity', 'yaw_rate', 'heading'), ('steering_command', 'motor_voltage'))
    """
    if not residual:
        require_piecewise_linear(
            plant, "the batch engine (and every engine that steps the loop as assembled)"
        )
    w = _wire(params, controller, plant, actuator)
    law = w.law
    if np.any(w.Mq != 0.0):
        j = int(np.flatnonzero(np.any(w.Mq != 0.0, axis=(0, 2)))[0])
        name = law.measured[j]
        raise ParameterError(
            f"controller {controller.name}",
            f"feedback of {name}",
            f"a signal that does not follow the command at once (with the {w.plant.name} "
            f"plant and the {w.actuator.name} actuator, {name} is an algebraic function of "
            "the command)",
        )
    cs = w.controller_states
    A = w.A.copy()
    A[:, cs, :] += law.B @ w.M  # ẋ_c's measured part
    # the channels: p_k = C_k x_c + D_k m + Σ F_kj q_j
    W = law.D @ w.M
    W[:, :, cs] += law.C
    if warn:
        _warn_critical(params, w.plant)
    layout = Layout(
        states=w.states,
        plant=w.plant.name,
        actuator=w.actuator.name,
        controller=controller.name,
        channels=law.channels,
        controller_states=law.states,
    )
    return LoopModel(
        layout=layout,
        A=A,
        Bq=w.Bq,
        W=np.ascontiguousarray(W),
        Cq=np.ascontiguousarray(law.F),
        limits=np.ascontiguousarray(law.limits),
        signals=w.signals,
    )


def require_piecewise_linear(plant: str | Plant, what: str) -> None:
    """Refuse a plant with nonlinear ``derivatives`` where only piecewise-linear plants run.

    The one check for every place that would step the assembled loop as it is (an
    engine that adds no residual, ``design`` and ``schedule``): such a plant is a
    capability the caller lacks, not a name.
    """
    pl = PLANTS.resolve(plant)
    if getattr(pl, "derivatives", None) is not None:
        linear = [p.name for p in PLANTS if getattr(p, "derivatives", None) is None]
        raise ParameterError(
            "plant",
            pl.name,
            f"a piecewise-linear plant ({', '.join(linear)}) for {what}: the {pl.name} "
            "plant is not yet supported there (its nonlinear tires need the nonlinear "
            "engine, which simulate, the stepping API, the batch engine and sweep have "
            "so far)",
        )


@dataclass(frozen=True, slots=True)
class OpenLoop:
    """The loop broken at the steering command, every limit inactive (S scenarios).

    ẋ = A x + B u, y = C x + D u with u the steering command δ_c [rad] and y the signal
    the controller feeds back, so that δ_c = K_p θ_ref − y closes the loop (for the
    cascaded P controller y = K_p θ + K_r r). The states are the blocks' (the loop's
    without the constant ones).

    Attributes
    ----------
    A : ndarray, shape (S, n, n)
    B : ndarray, shape (S, n)
    C : ndarray, shape (S, n)
    D : ndarray, shape (S,)
    states : tuple of str
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple[str, ...]


def open_loop(
    params: Any,
    *,
    controller: Controller,
    plant: str | Plant = "dynamic",
    actuator: str | SteeringActuator = "motor",
) -> OpenLoop:
    """The loop of :func:`assemble` broken at the steering command (channel 0), all linear.

    The other channels follow in cascade order with q_0 = u; a measured signal may
    follow u at once here (the kinematic plant's yaw rate with the ideal actuator is
    (V/l) u), which gives the open loop a feed-through D.
    """
    w = _wire(params, controller, plant, actuator)
    law = w.law
    S, n, _ = w.A.shape
    K = len(law.channels)
    cs = w.controller_states
    keep = [i for i, s in enumerate(w.states) if s not in CONSTANT_STATES]
    # each channel as G_k z + h_k u, in cascade order from q_0 = u; the measured signals
    # as M z + Mq q, of which only u (channel 0) may be read by a channel computed here
    G = np.zeros((S, K, n))
    h = np.zeros((S, K))
    h[:, 0] = 1.0
    if np.any(w.Mq[:, :, 1:] != 0.0):
        raise ParameterError(
            f"controller {controller.name}",
            "an algebraic loop",
            "measured signals that follow no channel but the steering command",
        )
    for k in range(1, K):
        mz = np.einsum("sm,smn->sn", law.D[:, k], w.M)
        mu = np.einsum("sm,sm->s", law.D[:, k], w.Mq[:, :, 0])
        G[:, k] = mz + np.einsum("sj,sjn->sn", law.F[:, k, :k], G[:, :k])
        G[:, k, cs] += law.C[:, k]
        h[:, k] = mu + np.einsum("sj,sj->s", law.F[:, k, :k], h[:, :k])
    # ż = A z + B_c m (controller) + Bq q
    A = w.A.copy()
    A[:, cs, :] += law.B @ w.M
    Bz = np.einsum("snk,skm->snm", w.Bq, G)
    A = A + Bz
    B = np.einsum("snk,sk->sn", w.Bq, h)
    B[:, cs] += np.einsum("scm,sm->sc", law.B, w.Mq[:, :, 0])
    # y = −(p_0 without the reference): p_0 = C_0 x_c + D_0 (M z + Mq_0 u)
    c0 = np.einsum("sm,smn->sn", law.D[:, 0], w.M)
    c0[:, cs] += law.C[:, 0]
    ref = w.states.index("reference")
    c0[:, ref] = 0.0
    C = -c0
    D = -np.einsum("sm,sm->s", law.D[:, 0], w.Mq[:, :, 0])
    ix = np.array(keep)
    return OpenLoop(
        A=np.ascontiguousarray(A[:, ix][:, :, ix]),
        B=np.ascontiguousarray(B[:, ix]),
        C=np.ascontiguousarray(C[:, ix]),
        D=D,
        states=tuple(w.states[i] for i in keep),
    )


def _warn_critical(p: Any, plant: Plant) -> None:
    """One warning for the first scenario at or above its critical speed (plants that have one)."""
    warn = getattr(plant, "warn_critical", None)
    if warn is not None:
        warn(p)

"""The single-scenario engine, step by step: :func:`start` and :func:`advance`.

An outer loop — a path follower, a co-simulation, a hardware-in-the-loop bridge —
drives the heading loop in pieces: it starts a run, advances it by a sample at a time
with the reference it has just computed, and reads the signals back. A run advanced in
pieces of whole output steps equals the whole run (:func:`headingctl.sim.simulate`),
bit for bit: each piece takes the same steps with the same ladders (the mode
exponentials are kept between pieces and built once per run, as in a whole run).

Examples
--------
>>> from headingctl.paper import paper_setup
>>> from headingctl.control import CascadedP, inner_gain_critical
>>> from headingctl.sim.engine import Scenario
>>> s = paper_setup()
>>> sc = Scenario(setup=s, speed=4.0, controller=CascadedP(
...     kp=0.8, inner_gain=inner_gain_critical(s.actuator)), duration=1.0)
>>> st = start(sc)
>>> for _ in range(10):          # ten pieces of 0.1 s, the reference held at 20 deg
...     st, piece = advance(st, reference=0.349, duration=0.1)
>>> round(st.time, 9), round(float(piece.heading[-1]), 4)
(1.0, 0.1862)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numba as nb
import numpy as np

from .. import ranges
from ..control.loop import LoopModel, Row
from ..errors import ParameterError
from . import kernels
from .reference import Reference

__all__ = ["EngineState", "Piece", "advance", "start"]

#: Ladder depth: switching instants are resolved to step / 2^LADDER_DEPTH (1e-9 s at 1 ms).
LADDER_DEPTH = 20
#: Mode switches resolved inside one step before the rest of it is taken whole.
MAX_SWITCHES_PER_STEP = 16


@dataclass(slots=True)
class _Ladders:
    """The mode exponentials a run has built so far (shared by the states of one run)."""

    lad: np.ndarray
    ready: np.ndarray


@dataclass(frozen=True, slots=True)
class Piece:
    """The signals of one advance on its output grid (SI units), first point included.

    Attributes
    ----------
    time : ndarray [s]
        Absolute time since the run started.
    Z, Q : ndarray
        The augmented state (T, n) and the channel outputs (T, K).
    codes : ndarray of int
        The mode (active limits) at each point.
    switches : int
        Mode switches resolved in this piece.
    loop : LoopModel
    x_position, y_position : ndarray [m]
        Position of the vehicle in the world frame (it starts at (0, 0) heading along X).
    residual : ndarray or None
        A plant with nonlinear derivatives: N (T, n), what its derivatives add to the
        loop's linear part A z + B_q q at each point (``None`` for a linear plant).
    plant_outputs : dict of str to ndarray, or None
        A plant with nonlinear derivatives: its lateral acceleration, slip angles, axle
        forces and loads, friction use and speed at each point.
    """

    time: np.ndarray
    Z: np.ndarray
    Q: np.ndarray
    codes: np.ndarray
    switches: int
    loop: LoopModel = field(repr=False)
    x_position: np.ndarray | None = None
    y_position: np.ndarray | None = None
    residual: np.ndarray | None = field(default=None, repr=False)
    plant_outputs: dict[str, np.ndarray] | None = field(default=None, repr=False)

    def signal(self, name: str) -> np.ndarray:
        """A named signal of the loop (see :attr:`LoopModel.signals`) at each point."""
        r: Row = self.loop.signals[name]
        return self.Z @ r.c[0] + self.Q @ r.d[0]

    @property
    def heading(self) -> np.ndarray:
        """θ [rad]."""
        return self.signal("heading")


@dataclass(frozen=True, slots=True)
class EngineState:
    """Where a run stands between two advances.

    Attributes
    ----------
    time : float [s]
        Time since the run started (a whole number of output steps).
    steps : int
        Output steps taken.
    z : ndarray
        Augmented state (read-only copy).
    q : ndarray
        Channel outputs held by a digital controller (read-only copy).
    code : int
        Their mode.
    step : float [s]
        Output step h.
    sample_steps : int
        Output steps per controller sample (digital), 1 otherwise.
    digital : bool
    loop : LoopModel
    x_position, y_position : float [m]
        Where the vehicle is in the world frame (X along its heading at the start, Y to
        its left; it starts at (0, 0)), so that an outer loop (a path follower) reads it
        and the pieces of a run join.
    """

    time: float
    steps: int
    z: np.ndarray
    q: np.ndarray
    code: int
    step: float
    sample_steps: int
    digital: bool
    loop: LoopModel = field(repr=False)
    _modes: np.ndarray = field(repr=False)
    _zoh: tuple[np.ndarray, np.ndarray] | None = field(repr=False)
    _ladders: _Ladders | None = field(repr=False)
    x_position: float = 0.0
    y_position: float = 0.0
    _nonlinear: Any = field(default=None, repr=False)
    _level: int = field(default=0, repr=False)
    _speed: float = field(default=0.0, repr=False)


def refuse_digital_states(loop: LoopModel) -> None:
    """A digital controller with internal states is refused (not simulated as if continuous).

    The sampled-data engine holds the channels between samples and integrates the rest of
    the loop exactly; a controller state would be integrated continuously from measurements
    that move within the sample, which is not what a digital controller computes.
    """
    controller_states = loop.layout.controller_states
    if controller_states:
        raise ParameterError(
            "sample_rate",
            "a digital controller",
            f"a continuous controller for {loop.layout.controller} (its states "
            f"{', '.join(controller_states)} are not sampled yet)",
        )


def _frozen(a: np.ndarray) -> np.ndarray:
    b = np.array(a, dtype=float)
    b.setflags(write=False)
    return b


def start(scenario: Any, *, loop: LoopModel | None = None) -> EngineState:
    """A run of ``scenario`` at time 0 (the loop at rest, every state 0).

    Parameters
    ----------
    scenario : Scenario
        Its plant, actuator, controller, step and sample rate are used; its reference
        and duration are what :func:`headingctl.sim.simulate` would pass to
        :func:`advance`.
    loop : LoopModel, optional
        The assembled loop, if the caller has it already.
    """
    from .engine import assemble_scenario, scenario_plant, zoh

    lp = assemble_scenario(scenario) if loop is None else loop
    plant = scenario_plant(scenario)
    if getattr(plant, "derivatives", None) is not None:
        from . import nonlinear

        return nonlinear.start(scenario, plant, lp)
    h, _n, nsub = scenario.grid()
    n, K = lp.A.shape[1], lp.W.shape[1]
    z = np.zeros(n)
    z[lp.layout.index("one")] = 1.0
    digital = scenario.sample_rate is not None
    if digital:
        refuse_digital_states(lp)
        Phi, Gam = zoh(lp.A[0], lp.Bq[0], h)
        z_oh: tuple[np.ndarray, np.ndarray] | None = (
            np.ascontiguousarray(Phi),
            np.ascontiguousarray(Gam),
        )
        modes = np.zeros((1, 1, 1))
        ladders = None
    else:
        z_oh = None
        modes = np.ascontiguousarray(lp.mode_matrices()[0])
        ladders = _Ladders(
            lad=np.empty((3**K, LADDER_DEPTH + 1, n, n)), ready=np.zeros(3**K, dtype=np.bool_)
        )
    return EngineState(
        time=0.0,
        steps=0,
        z=_frozen(z),
        q=_frozen(np.zeros(K)),
        code=0,
        step=h,
        sample_steps=nsub,
        digital=digital,
        loop=lp,
        _modes=modes,
        _zoh=z_oh,
        _ladders=ladders,
        _speed=float(scenario.speed),
    )


def piece_grid(
    state: EngineState, reference: float | Reference, duration: float
) -> tuple[int, int, np.ndarray, np.ndarray]:
    """A piece's grid: (steps, the first step's count since the run began, times [s],
    the reference at them [rad]); ``duration`` must be whole output steps."""
    h = state.step
    ranges.DURATION.check("duration", duration)
    steps = round(duration / h)
    if steps < 1 or abs(steps * h - duration) > 1e-9 * h:
        raise ParameterError(
            "duration", duration, f"a positive whole number of output steps of {h:g} s"
        )
    k0 = state.steps
    t = (k0 + np.arange(steps + 1)) * h
    if isinstance(reference, Reference):
        return steps, k0, t, reference.sample(t)
    ranges.HEADING.check("reference", reference)
    return steps, k0, t, np.full(steps + 1, float(reference))


def advance(
    state: EngineState, *, reference: float | Reference, duration: float
) -> tuple[EngineState, Piece]:
    """Carry a run ``duration`` seconds on (a whole number of output steps).

    Parameters
    ----------
    state : EngineState
        From :func:`start` or an earlier :func:`advance`; it is not changed.
    reference : float [rad] or Reference
        A heading held from the state's time on (a step there), or a reference of the
        whole run, sampled at the absolute times of this piece's grid points.
    duration : float [s]
        A positive multiple of the output step (to within 1e-9 of a step).

    Returns
    -------
    (EngineState, Piece)
        The state at the end, and the signals from the state's time to the end (both
        ends included).
    """
    if state._nonlinear is not None:
        from . import nonlinear

        return nonlinear.advance(state, reference=reference, duration=duration)
    h = state.step
    steps, k0, t, r_grid = piece_grid(state, reference, duration)
    lp = state.loop
    lay = lp.layout
    n, K = lp.A.shape[1], lp.W.shape[1]
    W, Cq, lim = (np.ascontiguousarray(x[0]) for x in (lp.W, lp.Cq, lp.limits))
    z = np.array(state.z)
    Z = np.empty((steps + 1, n))
    Q = np.empty((steps + 1, K))
    codes = np.empty(steps + 1, dtype=np.int64)
    i_ref, i_rate = lay.index("reference"), lay.index("reference_rate")
    if state.digital:
        assert state._zoh is not None
        q = np.array(state.q)
        code = kernels.run_digital(
            *state._zoh,
            W,
            Cq,
            lim,
            z,
            q,
            state.code,
            k0,
            r_grid,
            h,
            state.sample_steps,
            i_ref,
            i_rate,
            Z,
            Q,
            codes,
        )
        switches = 0
    else:
        lad = state._ladders
        assert lad is not None
        switches = int(
            kernels.run_continuous(
                state._modes,
                W,
                Cq,
                lim,
                z,
                r_grid,
                h,
                LADDER_DEPTH,
                i_ref,
                i_rate,
                MAX_SWITCHES_PER_STEP,
                lad.lad,
                lad.ready,
                Z,
                Q,
                codes,
            )
        )
        q, code = Q[-1], int(codes[-1])
    X, Y = positions(
        Z, Q, lp, state.x_position, state.y_position, h, speed=state._speed, digital=state.digital
    )
    new = EngineState(
        time=(k0 + steps) * h,
        steps=k0 + steps,
        z=_frozen(z),
        q=_frozen(q),
        code=int(code),
        step=h,
        sample_steps=state.sample_steps,
        digital=state.digital,
        loop=lp,
        _modes=state._modes,
        _zoh=state._zoh,
        _ladders=state._ladders,
        x_position=float(X[-1]),
        y_position=float(Y[-1]),
        _speed=state._speed,
    )
    return new, Piece(
        time=t, Z=Z, Q=Q, codes=codes, switches=switches, loop=lp, x_position=X, y_position=Y
    )


def positions(
    Z: np.ndarray,
    Q: np.ndarray,
    loop: LoopModel,
    x0: float,
    y0: float,
    h: float,
    *,
    speed: float,
    digital: bool,
) -> tuple[np.ndarray, np.ndarray]:
    """X, Y [m] on the grid of a piecewise-linear run, from (x0, y0) at its first point.

    Ẋ = V cos ψ − v_y sin ψ and Ẏ = V sin ψ + v_y cos ψ (V constant; v_y the plant's
    lateral velocity, 0 for the kinematic plant, whose reference point does not slip),
    integrated step by step with the corrected trapezoidal rule (Hermite's),
    ∫ f = h (f₀ + f₁) / 2 + h² (f₀' − f₁') / 12, of fourth order, with the derivatives
    from the loop's signals: Ẍ = −a_y sin ψ − v_y r cos ψ, Ÿ = a_y cos ψ − v_y r sin ψ
    (a_y = v̇_y + V r). Each step uses the signals' values on its own side of a jump (a
    digital controller's held output at the end of its interval), so the rule is local
    and pieces of a run join exactly where they meet.
    """
    T = Z.shape[0]
    X = np.empty(T)
    Y = np.empty(T)
    sig = loop.signals
    names = ("heading", "lateral_velocity", "yaw_rate", "lateral_acceleration")
    C = np.ascontiguousarray([sig[name].c[0] for name in names], dtype=float)
    D = np.ascontiguousarray([sig[name].d[0] for name in names], dtype=float)
    _positions_into(
        np.ascontiguousarray(Z, dtype=float),
        np.ascontiguousarray(Q, dtype=float),
        C,
        D,
        bool(digital),
        float(speed),
        float(h),
        float(x0),
        float(y0),
        X,
        Y,
    )
    return X, Y


@nb.njit(cache=True, nogil=True)
def _positions_into(Z, Q, C, D, digital, speed, h, x0, y0, X, Y):  # pragma: no cover - compiled
    """:func:`positions`' rule, one step after another (compiled: a piece of a few points
    costs about a microsecond instead of the tens that numpy's calls on small arrays do).

    Each step reads only its own two points (and, with a digital controller, the output
    held over it), so a run advanced in pieces adds the same increments in the same order.
    """
    T, n = Z.shape
    K = Q.shape[1]
    X[0] = x0
    Y[0] = y0
    v = np.empty((2, 4))
    for k in range(T - 1):
        for side in range(2):
            p = k + side
            qk = k if (digital or side == 0) else k + 1
            for j in range(4):
                s = 0.0
                for i in range(n):
                    s += Z[p, i] * C[j, i]
                for i in range(K):
                    s += Q[qk, i] * D[j, i]
                v[side, j] = s
        inc_x = 0.0
        inc_y = 0.0
        for side in range(2):
            psi, vy, r, ay = v[side, 0], v[side, 1], v[side, 2], v[side, 3]
            sign = 1.0 if side == 0 else -1.0
            c = np.cos(psi)
            s = np.sin(psi)
            inc_x += 0.5 * h * (speed * c - vy * s) + sign * h * h / 12.0 * (-ay * s - vy * r * c)
            inc_y += 0.5 * h * (speed * s + vy * c) + sign * h * h / 12.0 * (ay * c - vy * r * s)
        X[k + 1] = X[k] + inc_x
        Y[k + 1] = Y[k] + inc_y

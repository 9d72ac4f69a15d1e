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
    """

    time: np.ndarray
    Z: np.ndarray
    Q: np.ndarray
    codes: np.ndarray
    switches: int
    loop: LoopModel = field(repr=False)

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
    from .engine import assemble_scenario, zoh

    lp = assemble_scenario(scenario) if loop is None else loop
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
    )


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
        r_grid = reference.sample(t)
    else:
        ranges.HEADING.check("reference", reference)
        r_grid = np.full(steps + 1, float(reference))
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
    )
    return new, Piece(time=t, Z=Z, Q=Q, codes=codes, switches=switches, loop=lp)

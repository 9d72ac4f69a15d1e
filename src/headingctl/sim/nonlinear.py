"""The single-scenario engine for plants with nonlinear derivatives (the nonlinear single-track).

The loop is assembled from the plant's linearisation exactly as for a linear plant (the
same A, B_q, W, C_q, limits, controller and actuator: :func:`headingctl.control.loop.assemble`),
and the plant's nonlinearity is added as a residual on its body rows,

    z' = A z + B_q q(z) + N(t, z),   N = f_nonlinear(x_p, δ, V(t), a_x(t)) − (A_p x_p + B_p δ),

with the position X, Y carried along (Ẋ = V cos ψ − v_y sin ψ, Ẏ = V sin ψ + v_y cos ψ,
as part of N: no linear part). Within a mode (which limits are active) the linear part
is ż = M_mode z, as in the piecewise-linear engine.

Integrator
----------
**Exponential Runge–Kutta of order four (Cox & Matthews' ETDRK4) over the exact mode
matrices**, with step doubling for error control and bisection of the switching instants:

- The linear part is integrated exactly: e^{M h} and the φ-functions φ₁..φ₃ of M h come
  from one matrix exponential of a 4 × 4 block matrix (Al-Mohy & Higham's augmented
  form), per mode and step level, cached for the run. The motor is stiff (its electrical
  time constant L/R = 0.26 ms for the paper's, the inner loop faster still): this is why
  an exponential integrator is used rather than an explicit one, which would need steps
  of a few µs for stability, or an implicit one, which would need a Newton iteration on
  the whole loop at every stage. Here the stiff part never limits the step; only the
  residual N, which carries the body's nonlinearity (tire saturation, the atan slip
  angles, a speed away from the linearisation's) and whose time scale is the body's,
  tens of ms, does.
- Error control: each piece of size h_j = h / 2^j (h the output step) is taken once and
  as two halves; the difference over 15 estimates the error of the halves (the method
  is of order four) and must be within ``RTOL`` · |z| + ``ATOL`` in every component,
  or the piece is halved (down to h / 2^20, 1e-9 s at 1 ms). The two halves are kept.
  The level that passed is carried to the next output step (coarsened again when the
  error is far below tolerance), and is part of the stepping state, so a run advanced
  in pieces of whole output steps is the whole run, bit for bit.
- A limit that engages or releases inside a piece (the mode at its middle or end is not
  the one it started in) is bisected as in :mod:`headingctl.sim.kernels`: to
  h / 2^20, then crossed in the old mode.
- A digital controller holds its outputs between samples: the forcing B_q q is then a
  constant, folded into N, and the linear part is A (no modes between samples).

Measured (tests/test_nonlinear.py): heading within 1e-6 rad of scipy's Radau at
rtol 1e-10, atol 1e-12 on the same closed loop (about 1e-9 rad in practice).

Low speed
---------
No speed is divided by here: the plant floors the slip angles' denominator
(:mod:`headingctl.models.single_track`), and its linearisation is that of the floored
model, so the residual stays free of the fast lateral mode at low speed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.linalg import expm

from .. import ranges
from ..control.loop import LoopModel
from ..errors import ParameterError
from ..params import LoopParams
from . import kernels
from .reference import Reference

__all__ = ["ATOL", "MAX_LEVEL", "RTOL", "NonlinearRun", "advance", "start"]

#: Relative and absolute local error tolerance per output step (see the module notes).
RTOL = 1e-10
ATOL = 1e-10
#: Finest piece: h / 2^MAX_LEVEL (1e-9 s at a 1 ms step), as the piecewise-linear engine.
MAX_LEVEL = 20
#: Mode switches bisected inside one output step before the rest is taken without.
MAX_SWITCHES_PER_STEP = 16
#: An error below this share of the tolerance lets the next output step try a piece twice
#: as long (order four: doubling the step multiplies the error by about 2^5 = 32).
COARSEN_BELOW = 1.0 / 64.0


@dataclass(slots=True)
class NonlinearRun:
    """What a nonlinear run keeps from start to end (the caches grow as it goes)."""

    plant: Any
    params: LoopParams
    loop: LoopModel
    args: tuple[Any, ...]
    speed: float
    profile: Any
    digital: bool
    n: int
    body: tuple[int, int, int]
    lin_a: np.ndarray  # (2, 3): the linearisation's v̇_y, ṙ rows over (v_y, r, θ)
    lin_b: np.ndarray  # (2,): ... and over δ
    delta_c: np.ndarray  # δ = c z + d q
    delta_d: np.ndarray
    L: np.ndarray  # (3^K, m, m) continuous: the extended mode matrices; (1, m, m) digital
    Qm: np.ndarray  # (3^K, K, n): q = Qm[code] z in each mode
    Bq: np.ndarray
    W: np.ndarray
    Cq: np.ndarray
    lim: np.ndarray
    mats: dict[tuple[int, int], tuple[np.ndarray, ...]] = field(default_factory=dict)


def _speed_fn(profile: Any, v0: float) -> Any:
    """(V, a_x) at a time, as floats (the profile's rule; constant without one)."""
    if profile is None:
        return lambda t: (v0, 0.0)
    if profile.kind == "acceleration":
        a = float(profile.acceleration)

        def accel(t: float) -> tuple[float, float]:
            v = v0 + a * t
            return (v, a) if v > 0.0 else (0.0, 0.0)

        return accel
    tt = profile.times.tolist()
    vv = profile.speeds.tolist()
    slopes = [(vv[i + 1] - vv[i]) / (tt[i + 1] - tt[i]) for i in range(len(tt) - 1)]
    import bisect

    def table(t: float) -> tuple[float, float]:
        i = bisect.bisect_right(tt, t) - 1
        if i >= len(slopes):
            return vv[-1], 0.0
        i = max(i, 0)
        return vv[i] + slopes[i] * (t - tt[i]), slopes[i]

    return table


def start(scenario: Any, plant: Any, loop: LoopModel) -> Any:
    """A run of ``scenario`` at time 0 on a plant with ``derivatives``.

    See :func:`headingctl.sim.stepping.start`, which calls it for such a plant.
    """
    from .stepping import EngineState, _frozen, refuse_digital_states

    s = scenario
    h, _n, nsub = s.grid()
    lp = loop
    lay = lp.layout
    n, K = lp.A.shape[1], lp.W.shape[1]
    m = n + 2
    digital = s.sample_rate is not None
    params = LoopParams.from_setup(s.setup, s.speed)
    P = plant.linear(params)
    body = (lay.index("lateral_velocity"), lay.index("yaw_rate"), lay.index("heading"))
    if digital:
        refuse_digital_states(lp)
        L = np.zeros((1, m, m))
        L[0, :n, :n] = lp.A[0]
    else:
        M = lp.mode_matrices()[0]
        L = np.zeros((M.shape[0], m, m))
        L[:, :n, :n] = M
    Qm = _mode_outputs(lp)
    sig = lp.signals["steering_angle"]
    run = NonlinearRun(
        plant=plant,
        params=params,
        loop=lp,
        args=plant.kernel_arguments(params, 0),
        speed=float(s.speed),
        profile=getattr(s, "speed_profile", None),
        digital=digital,
        n=n,
        body=body,
        lin_a=np.ascontiguousarray(P.A[0, :2]),
        lin_b=np.ascontiguousarray(P.B[0, :2]),
        delta_c=np.ascontiguousarray(sig.c[0]),
        delta_d=np.ascontiguousarray(sig.d[0]),
        L=L,
        Qm=Qm,
        Bq=np.ascontiguousarray(lp.Bq[0]),
        W=np.ascontiguousarray(lp.W[0]),
        Cq=np.ascontiguousarray(lp.Cq[0]),
        lim=np.ascontiguousarray(lp.limits[0]),
    )
    z = np.zeros(n)
    z[lay.index("one")] = 1.0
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
        _modes=np.zeros((1, 1, 1)),
        _zoh=None,
        _ladders=None,
        x_position=0.0,
        y_position=0.0,
        _nonlinear=run,
        _level=0,
    )


def _mode_outputs(lp: LoopModel) -> np.ndarray:
    """Q (3^K, K, n): the channel outputs over z in each mode.

    As :meth:`~headingctl.control.loop.LoopModel.mode_matrices` forms them.
    """
    n = lp.A.shape[1]
    K = lp.W.shape[1]
    one = lp.layout.index("one")
    W, Cq, lim = lp.W[0], lp.Cq[0], lp.limits[0]
    out = np.zeros((3**K, K, n))
    for code in range(3**K):
        for k in range(K):
            sign = (code // 3**k) % 3 - 1
            if sign:
                out[code, k, one] = sign * lim[k]
            else:
                out[code, k] = W[k] + Cq[k, :k] @ out[code, :k]
    return out


def _matrices(run: NonlinearRun, code: int, level: int, h: float) -> tuple[np.ndarray, ...]:
    """(e^{L h_j}, h_j φ₁, F₁, F₂, F₃) of mode ``code`` at h_j = h / 2^level, cached."""
    key = (code, level)
    got = run.mats.get(key)
    if got is not None:
        return got
    L = run.L[code]
    m = L.shape[0]
    hj = h / 2.0**level
    big = np.zeros((4 * m, 4 * m))
    big[:m, :m] = L * hj
    eye = np.eye(m)
    big[:m, m : 2 * m] = eye
    big[m : 2 * m, 2 * m : 3 * m] = eye
    big[2 * m : 3 * m, 3 * m :] = eye
    X = expm(big)  # top block row: e^{A}, φ₁(A), φ₂(A), φ₃(A) with A = L h_j
    E = X[:m, :m]
    p1, p2, p3 = X[:m, m : 2 * m], X[:m, 2 * m : 3 * m], X[:m, 3 * m :]
    got = tuple(
        np.ascontiguousarray(a)
        for a in (
            E,
            hj * p1,
            hj * (p1 - 3.0 * p2 + 4.0 * p3),
            hj * (2.0 * p2 - 4.0 * p3),
            hj * (4.0 * p3 - p2),
        )
    )
    run.mats[key] = got
    return got


class _Stepper:
    """One advance's integration of the extended state u = (z, X, Y)."""

    def __init__(self, run: NonlinearRun, h: float) -> None:
        self.run = run
        self.h = h
        self.speed_at = _speed_fn(run.profile, run.speed)
        from ..models.single_track import single_track_rhs

        self.rhs = single_track_rhs
        self.qbuf = np.empty(run.W.shape[0])

    def forcing(self, t: float, u: np.ndarray, code: int, q_held: np.ndarray | None) -> np.ndarray:
        """N(t, u) (+ B_q q with a digital controller's held q)."""
        run = self.run
        n = run.n
        z = u[:n]
        q = q_held if q_held is not None else run.Qm[code] @ z
        iv, ir, ipsi = run.body
        vy, r, psi = float(z[iv]), float(z[ir]), float(z[ipsi])
        delta = float(run.delta_c @ z + run.delta_d @ q)
        v, ax = self.speed_at(t)
        out = self.rhs(vy, r, psi, v, delta, ax, *run.args)
        g = np.zeros(n + 2)
        la, lb = run.lin_a, run.lin_b
        g[iv] = out[0] - (la[0, 0] * vy + la[0, 1] * r + la[0, 2] * psi + lb[0] * delta)
        g[ir] = out[1] - (la[1, 0] * vy + la[1, 1] * r + la[1, 2] * psi + lb[1] * delta)
        g[n] = out[3]
        g[n + 1] = out[4]
        if q_held is not None:
            g[:n] += run.Bq @ q_held
        return g

    def etd4(
        self,
        u: np.ndarray,
        t: float,
        code: int,
        level: int,
        q_held: np.ndarray | None,
        nu: np.ndarray | None = None,
    ) -> np.ndarray:
        """One ETDRK4 step of h / 2^level from (t, u) in mode ``code`` (Cox & Matthews 2002)."""
        run, h = self.run, self.h
        E, _, F1, F2, F3 = _matrices(run, code, level, h)
        E2, G = _matrices(run, code, level + 1, h)[:2]
        hj = h / 2.0**level
        f = self.forcing
        Nu = f(t, u, code, q_held) if nu is None else nu
        a = E2 @ u + G @ Nu
        Na = f(t + 0.5 * hj, a, code, q_held)
        b = E2 @ u + G @ Na
        Nb = f(t + 0.5 * hj, b, code, q_held)
        c = E2 @ a + G @ (2.0 * Nb - Nu)
        Nc = f(t + hj, c, code, q_held)
        return E @ u + F1 @ Nu + F2 @ (Na + Nb) + F3 @ Nc

    def mode(self, u: np.ndarray) -> int:
        run = self.run
        return int(
            kernels.mode_code(np.ascontiguousarray(u[: run.n]), run.W, run.Cq, run.lim, self.qbuf)
        )

    def step(
        self, u: np.ndarray, t0: float, code: int, level: int, q_held: np.ndarray | None
    ) -> tuple[np.ndarray, int, int, int]:
        """Carry u across one output step; return (u, mode, switches, next level)."""
        J = MAX_LEVEL
        rem = 1 << J
        t = t0
        events = 0
        jmin = level
        next_level = level
        coarsen = level > 0
        digital = q_held is not None
        while rem > 0:
            j = max(J - (rem.bit_length() - 1), jmin)
            hj = self.h / 2.0**j
            nu = self.forcing(t, u, code, q_held)
            full = self.etd4(u, t, code, j, q_held, nu)
            y1 = self.etd4(u, t, code, j + 1, q_held, nu)
            y2 = self.etd4(y1, t + 0.5 * hj, code, j + 1, q_held)
            switched = not digital and (self.mode(y1) != code or self.mode(y2) != code)
            if switched and events < MAX_SWITCHES_PER_STEP and j < J:
                jmin = j + 1  # bisect toward the switching instant
                continue
            scale = ATOL + RTOL * np.maximum(np.abs(u), np.abs(y2))
            err = float(np.max(np.abs(y2 - full) / scale)) / 15.0
            if err > 1.0 and j < J:
                jmin = j + 1
                next_level = max(next_level, j + 1)
                coarsen = False
                continue
            if err > COARSEN_BELOW:
                coarsen = False
            u = y2
            t += hj
            rem -= 1 << (J - j)
            if switched:
                events += 1
                code = self.mode(u)
                jmin = next_level  # past the switch: pieces as long as the error allows
        if coarsen and next_level == level:
            next_level = level - 1
        return u, code, events, next_level


def advance(state: Any, *, reference: float | Reference, duration: float) -> tuple[Any, Any]:
    """Carry a nonlinear run ``duration`` seconds on (see :func:`.stepping.advance`)."""
    from .stepping import EngineState, Piece, _frozen

    run: NonlinearRun = state._nonlinear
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
    lp = run.loop
    lay = lp.layout
    n, K = run.n, run.W.shape[0]
    i_ref, i_rate = lay.index("reference"), lay.index("reference_rate")
    u = np.empty(n + 2)
    u[:n] = state.z
    u[n], u[n + 1] = state.x_position, state.y_position
    Z = np.empty((steps + 1, n))
    Q = np.empty((steps + 1, K))
    XY = np.empty((steps + 1, 2))
    codes = np.empty(steps + 1, dtype=np.int64)
    stepper = _Stepper(run, h)
    q = np.array(state.q)
    code = int(state.code)
    level = int(state._level)
    switches = 0
    for k in range(steps + 1):
        u[i_ref] = r_grid[k]
        if k < steps:
            u[i_rate] = (r_grid[k + 1] - r_grid[k]) / h
        if run.digital:
            if (k0 + k) % state.sample_steps == 0:
                code = int(
                    kernels.mode_code(np.ascontiguousarray(u[:n]), run.W, run.Cq, run.lim, q)
                )
        else:
            code = int(kernels.mode_code(np.ascontiguousarray(u[:n]), run.W, run.Cq, run.lim, q))
        Z[k] = u[:n]
        Q[k] = q
        XY[k] = u[n:]
        codes[k] = code
        if k == steps:
            break
        u, c2, ev, level = stepper.step(
            u, float(t[k]), 0 if run.digital else code, level, q.copy() if run.digital else None
        )
        if not run.digital:
            code = c2
        switches += ev
    extra = _outputs(run, t, Z, Q)
    new = EngineState(
        time=(k0 + steps) * h,
        steps=k0 + steps,
        z=_frozen(u[:n]),
        q=_frozen(q),
        code=int(code),
        step=h,
        sample_steps=state.sample_steps,
        digital=state.digital,
        loop=lp,
        _modes=state._modes,
        _zoh=None,
        _ladders=None,
        x_position=float(u[n]),
        y_position=float(u[n + 1]),
        _nonlinear=run,
        _level=level,
    )
    piece = Piece(
        time=t,
        Z=Z,
        Q=Q,
        codes=codes,
        switches=switches,
        loop=lp,
        x_position=XY[:, 0].copy(),
        y_position=XY[:, 1].copy(),
        **extra,
    )
    return new, piece


def _outputs(run: NonlinearRun, t: np.ndarray, Z: np.ndarray, Q: np.ndarray) -> dict[str, Any]:
    """The plant's outputs on the grid, and the residual N (for derivatives of the loop)."""
    from ..models.single_track import single_track_rhs

    iv, ir, ipsi = run.body
    vy, r, psi = Z[:, iv], Z[:, ir], Z[:, ipsi]
    delta = Z @ run.delta_c + Q @ run.delta_d
    V, ax = (
        run.profile.at(t, run.speed)
        if run.profile is not None
        else (np.full(t.shape, run.speed), np.zeros(t.shape))
    )
    res = single_track_rhs(vy, r, psi, V, delta, ax, *run.args)
    N = np.zeros_like(Z)
    la, lb = run.lin_a, run.lin_b
    N[:, iv] = res[0] - (vy * la[0, 0] + r * la[0, 1] + psi * la[0, 2] + lb[0] * delta)
    N[:, ir] = res[1] - (vy * la[1, 0] + r * la[1, 1] + psi * la[1, 2] + lb[1] * delta)
    ay, af, ar, fyf, fyr, fzf, fzr = (np.broadcast_to(a, t.shape).astype(float) for a in res[6:13])
    mu = float(run.params.friction[0])
    tiny = np.finfo(float).tiny
    outputs = {
        "lateral_acceleration": ay,
        "slip_angle_front_axle": af,
        "slip_angle_rear_axle": ar,
        "lateral_force_front_axle": fyf,
        "lateral_force_rear_axle": fyr,
        "normal_load_front_axle": fzf,
        "normal_load_rear_axle": fzr,
        "friction_use_front_axle": np.abs(fyf) / np.maximum(mu * fzf, tiny),
        "friction_use_rear_axle": np.abs(fyr) / np.maximum(mu * fzr, tiny),
        "longitudinal_speed": np.asarray(V, dtype=float),
    }
    return {"residual": N, "plant_outputs": outputs}

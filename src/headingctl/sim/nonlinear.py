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
matrices**, with an embedded error estimate and bisection of the switching instants:

- The linear part is integrated exactly: e^{M h} and the φ-functions φ₁..φ₃ of M h applied
  to the residual's columns B come from the matrix exponential of one augmented matrix
  [[M, B, 0, 0], [0, 0, I, 0], [0, 0, 0, I], 0] (Al-Mohy & Higham), built once per mode on
  its first visit: one ladder (scaling and squaring, :func:`headingctl.sim.kernels.ladder_into`)
  gives it at every step level h / 2^j at once, the levels being exact squares of one
  another. B has four columns (v̇_y, ṙ, Ẋ, Ẏ; with a digital controller also B_q), so
  the augmented matrix is (m + 12) square. The motor is stiff (its electrical time constant
  L/R = 0.26 ms for the paper's, the inner loop faster still): this is why an exponential
  integrator is used rather than an explicit one, which would need steps of a few µs for
  stability, or an implicit one, which would need a Newton iteration on the whole loop at
  every stage. Here the stiff part never limits the step; only the residual N, which
  carries the body's nonlinearity (tire saturation, the atan slip angles, a speed away from
  the linearisation's) and whose time scale is the body's, tens of ms, does.
- Error control: each piece of size h_j = h / 2^j (h the output step) is taken once; its
  error is estimated by the difference from the embedded second-order solution
  (Cox & Matthews' ETD2 with the fourth-order stage at the end as predictor, from the same
  stages: no extra evaluation of N) and must be within ``RTOL`` · |z| + ``ATOL`` in every
  component, or the piece is halved (down to h / 2^20, 1e-9 s at 1 ms). The estimate is of
  order three, the step's own error of order five, so the step is far more accurate than the
  tolerance. The level that passed is carried to the next output step (coarsened again when
  the estimate is far below tolerance), and is part of the stepping state, so a run advanced
  in pieces of whole output steps is the whole run, bit for bit.
- A limit that engages or releases inside a piece (the mode at its midpoint stage or its end
  is not the one it started in) is bisected as in :mod:`headingctl.sim.kernels`: to
  h / 2^20, then crossed in the old mode.
- A digital controller holds its outputs between samples: the forcing B_q q is then a
  constant, one more column of the residual, and the linear part is A (no modes between
  samples).

The integrator is compiled by numba (cached on disk; the first run after an install
compiles it, about 20 s); a 5 s run of the paper's vehicle at 1 ms takes about 15 ms
(3 µs per output step: four evaluations of the tire model, about 0.25 µs each, and the
products of the step; a mode's matrices about 0.1 ms).

Measured (tests/test_nonlinear.py): heading within 1e-6 rad of scipy's Radau at
rtol 1e-10, atol 1e-12 on the same closed loop (1e-12 to 5e-8 rad in practice).

Low speed
---------
No speed is divided by here: the plant floors the slip angles' denominator
(:mod:`headingctl.models.single_track`), and its linearisation is that of the floored
model, so the residual stays free of the fast lateral mode at low speed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numba as nb
import numpy as np

from ..control.loop import LoopModel
from ..errors import ParameterError
from ..models.single_track import single_track_rhs
from ..models.tires import fiala_force, linear_force, magic_formula_force
from ..params import LoopParams
from . import kernels
from .reference import Reference

__all__ = ["ATOL", "MAX_LEVEL", "RTOL", "NonlinearRun", "advance", "start"]

#: Relative and absolute tolerance of the estimated local error per piece (see the module
#: notes): the heading stays within 1e-6 rad of a tight Radau solution with a margin of 20.
RTOL = 1e-8
ATOL = 1e-8
#: Finest piece: h / 2^MAX_LEVEL (1e-9 s at a 1 ms step), as the piecewise-linear engine.
MAX_LEVEL = 20
#: Mode switches bisected inside one output step before the rest is taken without.
MAX_SWITCHES_PER_STEP = 16
#: An estimate below this share of the tolerance lets the next output step try a piece twice
#: as long (the estimate is of order three: doubling the step multiplies it by about 8).
COARSEN_BELOW = 1.0 / 16.0


@dataclass(slots=True)
class NonlinearRun:
    """What a nonlinear run keeps from start to end (the caches grow as it goes)."""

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
    W: np.ndarray
    Cq: np.ndarray
    lim: np.ndarray
    constants: tuple[Any, ...]  # what the compiled forcing reads (see _forcing_into)
    #: the integrator's work space (:func:`workspace`): mode matrices, the residual's columns
    #: and each visited mode's matrices at every level (a run builds what it visits)
    ws: tuple[np.ndarray, ...] = field(repr=False)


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
    digital = s.sample_rate is not None
    params = LoopParams.from_setup(s.setup, s.speed)
    P = plant.linear(params)
    body = (lay.index("lateral_velocity"), lay.index("yaw_rate"), lay.index("heading"))
    if digital:
        refuse_digital_states(lp)
    L, B = _extended(lp, 0, digital)
    Qm = _mode_outputs(lp)
    sig = lp.signals["steering_angle"]
    args = plant.kernel_arguments(params, 0)
    prof = getattr(s, "speed_profile", None)
    if prof is None:
        pkind, acc, pt, pv = 0, 0.0, np.zeros(2), np.zeros(2)
    elif prof.kind == "acceleration":
        pkind, acc, pt, pv = 1, float(prof.acceleration), np.zeros(2), np.zeros(2)
    else:
        pkind, acc, pt, pv = 2, 0.0, np.array(prof.times), np.array(prof.speeds)
    slopes = np.diff(pv) / np.diff(pt) if pkind == 2 else np.zeros(1)
    lin_a = np.ascontiguousarray(P.A[0, :2])
    lin_b = np.ascontiguousarray(P.B[0, :2])
    delta_c = np.ascontiguousarray(sig.c[0])
    delta_d = np.ascontiguousarray(sig.d[0])
    Bq = np.ascontiguousarray(lp.Bq[0])
    constants = (
        n,
        Qm,
        Bq,
        np.array(body, dtype=np.int64),
        lin_a,
        lin_b,
        delta_c,
        delta_d,
        np.array(args[:11], dtype=float),
        _tire_code(plant.tire),
        float(s.speed),
        pkind,
        acc,
        pt,
        pv,
        slopes,
    )
    run = NonlinearRun(
        params=params,
        loop=lp,
        args=args,
        speed=float(s.speed),
        profile=prof,
        digital=digital,
        n=n,
        body=body,
        lin_a=lin_a,
        lin_b=lin_b,
        delta_c=delta_c,
        delta_d=delta_d,
        W=np.ascontiguousarray(lp.W[0]),
        Cq=np.ascontiguousarray(lp.Cq[0]),
        lim=np.ascontiguousarray(lp.limits[0]),
        constants=constants,
        ws=workspace(L, B, K, MAX_LEVEL + 1),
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


def _mode_outputs(lp: LoopModel, index: int = 0) -> np.ndarray:
    """Q (3^K, K, n): the channel outputs over z in each mode, of scenario ``index``.

    As :meth:`~headingctl.control.loop.LoopModel.mode_matrices` forms them.
    """
    n = lp.A.shape[1]
    K = lp.W.shape[1]
    one = lp.layout.index("one")
    W, Cq, lim = lp.W[index], lp.Cq[index], lp.limits[index]
    out = np.zeros((3**K, K, n))
    for code in range(3**K):
        for k in range(K):
            sign = (code // 3**k) % 3 - 1
            if sign:
                out[code, k, one] = sign * lim[k]
            else:
                out[code, k] = W[k] + Cq[k, :k] @ out[code, :k]
    return out


# -- the compiled integrator ----------------------------------------------------------------
# Each function below is compiled by numba (and cached on disk); the plant's model,
# models.single_track.single_track_rhs, and its tire kernel are compiled from the same
# Python functions that the rest of the package calls on arrays.

_linear = nb.njit(cache=True, nogil=True)(linear_force)
_fiala = nb.njit(cache=True, nogil=True)(fiala_force)
_magic = nb.njit(cache=True, nogil=True)(magic_formula_force)

#: The tire kernels the engine compiles, by the kernel function of a tire-model record
#: (:mod:`headingctl.models.tires`), as the kind code :func:`_tire` branches on. The
#: kernel is chosen by a code rather than passed as a compiled function because numba's
#: disk cache cannot key a function on a function argument: it would compile the engine
#: again in every process. A new tire model adds its kernel here and in :func:`_tire`.
_TIRE_KINDS = {linear_force: 0, fiala_force: 1, magic_formula_force: 2}


@nb.njit(cache=True, nogil=True)
def _tire(alpha, c_alpha, mu, fz, kind, shape, curvature):  # pragma: no cover - compiled
    """The lateral force of tire model ``kind`` (see :data:`_TIRE_KINDS`)."""
    if kind == 0:
        return _linear(alpha, c_alpha, mu, fz)
    if kind == 1:
        return _fiala(alpha, c_alpha, mu, fz)
    return _magic(alpha, c_alpha, mu, fz, shape, curvature)


@nb.njit(cache=True, nogil=True)
def _body(vy, r, psi, vx, delta, ax, par, targs):  # pragma: no cover - compiled
    """:func:`headingctl.models.single_track.single_track_rhs` (``small_angle=False``) for
    floats, with the tire chosen by code (:func:`_tire`); returns (v̇_y, ṙ, Ẋ, Ẏ, a_y,
    F_yf, F_yr, F_zf, F_zr): the derivatives, then the outputs the batch engine's metrics
    read.

    A transcription, line for line, because numba cannot cache a function that takes the
    tire kernel as an argument (what single_track_rhs does); ``tests/test_nonlinear.py``
    holds the two equal to rounding at random states for every tire model.
    """
    m, iz, lf, lr, cf, cr, mu, h, g, k, v0 = (
        par[0],
        par[1],
        par[2],
        par[3],
        par[4],
        par[5],
        par[6],
        par[7],
        par[8],
        par[9],
        par[10],
    )
    kind, shape, curvature = targs
    l = lf + lr
    fzf0 = m * g * lr / l
    fzr0 = m * g * lf / l
    transfer = m * ax * h / l
    weight = m * g
    fzf = min(max(fzf0 - transfer, 0.0), weight)
    fzr = min(max(fzr0 + transfer, 0.0), weight)
    cf_load = cf * (fzf / fzf0) ** k
    cr_load = cr * (fzr / fzr0) ** k
    uf = vy + lf * r
    ur = vy - lr * r
    cd = np.cos(delta)
    sd = np.sin(delta)
    long_f = vx * cd + uf * sd
    lat_f = uf * cd - vx * sd
    along = abs(long_f)
    d_f = along + min(along - v0, 0.0) ** 2 / (2.0 * v0)
    avx = abs(vx)
    d_r = avx + min(avx - v0, 0.0) ** 2 / (2.0 * v0)
    alpha_f = np.arctan(-lat_f / d_f)
    alpha_r = np.arctan(-ur / d_r)
    fyf = _tire(alpha_f, cf_load, mu, fzf, kind, shape, curvature)
    fyr = _tire(alpha_r, cr_load, mu, fzr, kind, shape, curvature)
    fyf_body = fyf * cd
    ay = (fyf_body + fyr) / m
    dvy = ay - vx * r
    dr = (lf * fyf_body - lr * fyr) / iz
    cpsi = np.cos(psi)
    spsi = np.sin(psi)
    return dvy, dr, vx * cpsi - vy * spsi, vx * spsi + vy * cpsi, ay, fyf, fyr, fzf, fzr


def _tire_code(tire: Any) -> tuple[float, float, float]:
    """(kind, shape, curvature) of a tire-model record for :func:`_tire`."""
    kind = _TIRE_KINDS.get(type(tire).kernel)
    if kind is None:
        raise ParameterError(
            "tire",
            tire.name,
            "a tire model whose kernel the nonlinear engine compiles "
            "(those of headingctl.models.tires; add a new kernel to "
            "headingctl.sim.nonlinear._TIRE_KINDS and _tire)",
        )
    shape = (*(float(x) for x in tire.kernel_arguments()), 0.0, 0.0)
    return float(kind), shape[0], shape[1]


@nb.njit(cache=True, nogil=True)
def _speed(t, v0, pkind, acc, ptimes, pspeeds, pslopes):  # pragma: no cover - compiled
    """(V, a_x) at time t: constant (pkind 0), constant acceleration (1), a table (2)."""
    if pkind == 0:
        return v0, 0.0
    if pkind == 1:
        v = v0 + acc * t
        if v > 0.0:
            return v, acc
        return 0.0, 0.0
    i = np.searchsorted(ptimes, t, side="right") - 1
    if i >= ptimes.shape[0] - 1:
        return pspeeds[-1], 0.0
    if i < 0:
        i = 0
    return pspeeds[i] + pslopes[i] * (t - ptimes[i]), pslopes[i]


@nb.njit(cache=True, nogil=True)
def _forcing_into(t, u, code, qh, digital, c, nu, q):  # pragma: no cover - compiled
    """nu = the residual's components on the columns of B at (t, u); q = the channels.

    nu = (N_vy, N_r, Ẋ, Ẏ) and, with a digital controller, its held outputs q (whose
    forcing B_q q is constant between samples): so that N(t, u) = B nu (see :func:`_extended`).
    Writes into nu and q (no allocation: this runs four times per step).
    """
    (
        n,
        Qm,
        Bq,
        body,
        lin_a,
        lin_b,
        dc,
        dd,
        par,
        targs,
        v0,
        pkind,
        acc,
        ptimes,
        pspeeds,
        pslopes,
    ) = c
    K = Bq.shape[1]
    if digital:
        for k in range(K):
            q[k] = qh[k]
    else:
        for k in range(K):
            s = 0.0
            for i in range(n):
                s += Qm[code, k, i] * u[i]
            q[k] = s
    delta = 0.0
    for i in range(n):
        delta += dc[i] * u[i]
    for k in range(K):
        delta += dd[k] * q[k]
    vy, r, psi = u[body[0]], u[body[1]], u[body[2]]
    v, ax = _speed(t, v0, pkind, acc, ptimes, pspeeds, pslopes)
    out = _body(vy, r, psi, v, delta, ax, par, targs)
    nu[0] = out[0] - (lin_a[0, 0] * vy + lin_a[0, 1] * r + lin_a[0, 2] * psi + lin_b[0] * delta)
    nu[1] = out[1] - (lin_a[1, 0] * vy + lin_a[1, 1] * r + lin_a[1, 2] * psi + lin_b[1] * delta)
    nu[2] = out[2]
    nu[3] = out[3]
    if digital:
        for k in range(K):
            nu[4 + k] = q[k]


@nb.njit(cache=True, nogil=True)
def _forcing(t, u, code, qh, digital, c):  # pragma: no cover - compiled
    """N(t, u) (+ B_q q with a digital controller's held q) on the extended state u."""
    n, Bq, body = c[0], c[2], c[3]
    K = Bq.shape[1]
    nu = np.zeros(4 + K)
    q = np.empty(K)
    _forcing_into(t, u, code, qh, digital, c, nu, q)
    g = np.zeros(n + 2)
    g[body[0]] = nu[0]
    g[body[1]] = nu[1]
    g[n] = nu[2]
    g[n + 1] = nu[3]
    if digital:
        for i in range(n):
            s = 0.0
            for k in range(K):
                s += Bq[i, k] * nu[4 + k]
            g[i] += s
    return g


@nb.njit(cache=True, nogil=True)
def _build_mode(Lc, B, h, E, F, lad, scr, X):  # pragma: no cover - compiled
    """E[j] = e^{L h_j} and F[j] = (P₁, F₁, F₂, F₃, D₀, D₂) of one mode, every level j.

    From one ladder (:func:`headingctl.sim.kernels.ladder_into`: balanced scaling and
    squaring; its level j is exp(X h 2^-j)) of the augmented matrix
    X = [[L, B, 0, 0], [0, 0, I, 0], [0, 0, 0, I], 0] (Al-Mohy & Higham), whose top block row
    at t is e^{L t}, t φ₁(L t) B, t² φ₂(L t) B, t³ φ₃(L t) B. The blocks are products of
    blocks of their own size (X is block triangular), so each is accurate to rounding of its
    own size at every level, and the levels are exact squares of one another. With
    P_k = h_j φ_k(L h_j) B: F₁ = P₁ − 3 P₂ + 4 P₃, F₂ = 2 P₂ − 4 P₃, F₃ = 4 P₃ − P₂ (Cox &
    Matthews' ETDRK4), D₀ = F₁ − P₁ + P₂ and D₂ = F₃ − P₂ (the difference from the embedded
    second-order solution, see :func:`_etd4`). B has p columns (the residual's), so X is
    (m + 3p) square rather than 4m.
    """
    m, p = B.shape
    s = m + 3 * p
    J1 = E.shape[0] - 1
    X[:, :] = 0.0
    for r in range(m):
        for cc in range(m):
            X[r, cc] = Lc[r, cc]
        for cc in range(p):
            X[r, m + cc] = B[r, cc]
    for k in range(2 * p):
        X[m + k, m + p + k] = 1.0
    kernels.ladder_into(X, h, J1, lad, scr, s)
    for j in range(J1 + 1):
        hj = h * 2.0 ** (-j)
        for r in range(m):
            for cc in range(m):
                E[j, r, cc] = lad[j, r, cc]
            for cc in range(p):
                p1 = lad[j, r, m + cc]
                p2 = lad[j, r, m + p + cc] / hj
                p3 = lad[j, r, m + 2 * p + cc] / (hj * hj)
                f1 = p1 - 3.0 * p2 + 4.0 * p3
                f3 = 4.0 * p3 - p2
                F[j, 0, r, cc] = p1
                F[j, 1, r, cc] = f1
                F[j, 2, r, cc] = 2.0 * p2 - 4.0 * p3
                F[j, 3, r, cc] = f3
                F[j, 4, r, cc] = f1 - p1 + p2
                F[j, 5, r, cc] = f3 - p2


@nb.njit(cache=True, nogil=True)
def _mv(A, x, out, add):  # pragma: no cover - compiled
    """out = A x (add False) or out += A x (add True), A (r, c) and x (c,)."""
    for i in range(A.shape[0]):
        s = 0.0
        for k in range(A.shape[1]):
            s += A[i, k] * x[k]
        out[i] = out[i] + s if add else s


@nb.njit(cache=True, nogil=True)
def _etd4(u, t, code, j, h, qh, digital, c, E, F, nu, w, nw, q, y):  # pragma: no cover
    """One ETDRK4 step of h 2^-j from (t, u) in mode ``code`` (Cox & Matthews 2002) into y.

    ``nu`` is the residual at (t, u). Returns the largest component of the difference from
    the embedded second-order solution y₂ = e^{Lh} u + P₁ N(u) + P₂ (N(c) − N(u)) (Cox &
    Matthews' ETD2 with the fourth-order stage c as its predictor), D₀ N(u) + F₂ (N(a) +
    N(b)) + D₂ N(c), over the tolerance (scaled below), and the mode at the stage b, the
    midpoint estimate, as (scaled error, b's mode) — the error of y itself is of order
    five, far below the estimate's three. ``w`` (6, m) and ``nw`` (4, p): work space.
    """
    Ej, E2 = E[code, j], E[code, j + 1]
    G = F[code, j + 1, 0]
    Fj = F[code, j]
    hj = h * 2.0 ** (-j)
    e2u, a, b, cs, e = w[0], w[1], w[2], w[3], w[4]
    na, nb_, nc, tmp = nw[0], nw[1], nw[2], nw[3]
    _mv(E2, u, e2u, False)
    for i in range(e2u.shape[0]):
        a[i] = e2u[i]
        b[i] = e2u[i]
    _mv(G, nu, a, True)
    _forcing_into(t + 0.5 * hj, a, code, qh, digital, c, na, q)
    _mv(G, na, b, True)
    _forcing_into(t + 0.5 * hj, b, code, qh, digital, c, nb_, q)
    for k in range(nu.shape[0]):
        tmp[k] = 2.0 * nb_[k] - nu[k]
    _mv(E2, a, cs, False)
    _mv(G, tmp, cs, True)
    _forcing_into(t + hj, cs, code, qh, digital, c, nc, q)
    for k in range(nu.shape[0]):
        tmp[k] = na[k] + nb_[k]
    _mv(Ej, u, y, False)
    _mv(Fj[1], nu, y, True)
    _mv(Fj[2], tmp, y, True)
    _mv(Fj[3], nc, y, True)
    _mv(Fj[4], nu, e, False)
    _mv(Fj[2], tmp, e, True)
    _mv(Fj[5], nc, e, True)


@nb.njit(cache=True, nogil=True)
def _mode(u, n, W, Cq, lim, qbuf):  # pragma: no cover - compiled
    return kernels.mode_code(u[:n], W, Cq, lim, qbuf, n, W.shape[0])


@nb.njit(cache=True, nogil=True)
def _step(
    u,
    t0,
    code,
    level,
    h,
    qh,
    digital,
    c,
    W,
    Cq,
    lim,
    ws,
    J,
    rtol,
    atol,
    max_switches,
    coarsen_below,
):  # pragma: no cover - compiled
    """Carry u across one output step in place; return (mode, switches, next level).

    ``ws``: the run's work space (see :func:`workspace`); a mode's matrices are built on
    its first visit.
    """
    L, B, E, F, ready, lad, scr, X, w, nw, q, y = ws
    n = c[0]
    qbuf = np.empty(W.shape[0])
    nu = nw[4]
    rem = np.int64(1) << J
    t = t0
    events = 0
    jmin = level
    next_level = level
    coarsen = level > 0
    while rem > 0:
        b = 0
        while (np.int64(1) << (b + 1)) <= rem:
            b += 1
        j = max(J - b, jmin)
        if not ready[code]:
            _build_mode(L[code], B, h, E[code], F[code], lad, scr, X)
            ready[code] = True
        hj = h * 2.0 ** (-j)
        _forcing_into(t, u, code, qh, digital, c, nu, q)
        _etd4(u, t, code, j, h, qh, digital, c, E, F, nu, w, nw, q, y)
        switched = False
        if not digital:
            switched = (
                _mode(w[2], n, W, Cq, lim, qbuf) != code or _mode(y, n, W, Cq, lim, qbuf) != code
            )
        if switched and events < max_switches and j < J:
            jmin = j + 1  # bisect toward the switching instant
            continue
        err = 0.0
        e = w[4]
        for i in range(u.shape[0]):
            sc = atol + rtol * max(abs(u[i]), abs(y[i]))
            ei = abs(e[i]) / sc
            if not ei <= err:  # a NaN counts as too large
                err = ei if ei == ei else np.inf
        if err > 1.0 and j < J:
            jmin = j + 1
            next_level = max(next_level, j + 1)
            coarsen = False
            continue
        if err > coarsen_below:
            coarsen = False
        for i in range(u.shape[0]):
            u[i] = y[i]
        t += hj
        rem -= np.int64(1) << (J - j)
        if switched:
            events += 1
            code = _mode(u, n, W, Cq, lim, qbuf)
            jmin = next_level  # past the switch: pieces as long as the error allows
    if coarsen and next_level == level:
        next_level = level - 1
    return code, events, next_level


@nb.njit(cache=True, nogil=True)
def _run(
    u,
    q,
    code,
    level,
    k0,
    r_grid,
    h,
    nsub,
    digital,
    i_ref,
    i_rate,
    c,
    W,
    Cq,
    lim,
    ws,
    J,
    rtol,
    atol,
    max_switches,
    coarsen_below,
    Z,
    Q,
    XY,
    codes,
):  # pragma: no cover - compiled
    """Advance u (in place) over len(r_grid) - 1 output steps (see :func:`advance`);
    returns (mode, level, switches)."""
    n = c[0]
    steps = r_grid.shape[0] - 1
    switches = 0
    for k in range(steps + 1):
        u[i_ref] = r_grid[k]
        if k < steps:
            u[i_rate] = (r_grid[k + 1] - r_grid[k]) / h
        if not digital or (k0 + k) % nsub == 0:
            code = _mode(u, n, W, Cq, lim, q)
        for i in range(n):
            Z[k, i] = u[i]
        for i in range(q.shape[0]):
            Q[k, i] = q[i]
        XY[k, 0] = u[n]
        XY[k, 1] = u[n + 1]
        codes[k] = code
        if k == steps:
            break
        t = (k0 + k) * h
        if digital:
            _c, ev, level = _step(
                u,
                t,
                0,
                level,
                h,
                q,
                True,
                c,
                W,
                Cq,
                lim,
                ws,
                J,
                rtol,
                atol,
                max_switches,
                coarsen_below,
            )
        else:
            code, ev, level = _step(
                u,
                t,
                code,
                level,
                h,
                q,
                False,
                c,
                W,
                Cq,
                lim,
                ws,
                J,
                rtol,
                atol,
                max_switches,
                coarsen_below,
            )
        switches += ev
    return code, level, switches


def _extended(loop: LoopModel, index: int, digital: bool) -> tuple[np.ndarray, np.ndarray]:
    """(L, B) of scenario ``index``: the mode matrices on the extended state u = (z, X, Y)
    (one, A, with a digital controller) and the residual's columns.

    B's columns are e_{v_y}, e_r, e_X, e_Y and, with a digital controller, B_q's (its held
    outputs force the loop as a constant between samples).
    """
    n, K = loop.A.shape[1], loop.W.shape[1]
    m = n + 2
    lay = loop.layout
    if digital:
        L = np.zeros((1, m, m))
        L[0, :n, :n] = loop.A[index]
    else:
        M = loop.mode_matrices()[index]
        L = np.zeros((M.shape[0], m, m))
        L[:, :n, :n] = M
    p = 4 + (K if digital else 0)
    B = np.zeros((m, p))
    B[lay.index("lateral_velocity"), 0] = 1.0
    B[lay.index("yaw_rate"), 1] = 1.0
    B[n, 2] = 1.0
    B[n + 1, 3] = 1.0
    if digital:
        B[:n, 4:] = loop.Bq[index]
    return L, B


def workspace(L: np.ndarray, B: np.ndarray, K: int, levels: int) -> tuple[np.ndarray, ...]:
    """The integrator's state between calls: (L, B, E, F, ready, ladder, scratch, X, work,
    residual work, q, y) for mode matrices L (modes, m, m), residual columns B (m, p), K
    channels and levels 0..``levels``. E and F fill as the run visits modes."""
    nm, m, _ = L.shape
    p = B.shape[1]
    s = m + 3 * p
    return (
        np.ascontiguousarray(L),
        np.ascontiguousarray(B),
        np.zeros((nm, levels + 1, m, m)),
        np.zeros((nm, levels + 1, 6, m, p)),
        np.zeros(nm, dtype=np.bool_),
        np.empty((levels + 1, s, s)),
        kernels.ladder_scratch(s),
        np.zeros((s, s)),
        np.zeros((6, m)),
        np.zeros((5, p)),
        np.zeros(K),
        np.zeros(m),
    )


def advance(state: Any, *, reference: float | Reference, duration: float) -> tuple[Any, Any]:
    """Carry a nonlinear run ``duration`` seconds on (see :func:`.stepping.advance`)."""
    from .stepping import EngineState, Piece, _frozen, piece_grid

    run: NonlinearRun = state._nonlinear
    h = state.step
    steps, k0, t, r_grid = piece_grid(state, reference, duration)
    lp = run.loop
    lay = lp.layout
    n, K = run.n, run.W.shape[0]
    u = np.empty(n + 2)
    u[:n] = state.z
    u[n], u[n + 1] = state.x_position, state.y_position
    Z = np.empty((steps + 1, n))
    Q = np.empty((steps + 1, K))
    XY = np.empty((steps + 1, 2))
    codes = np.empty(steps + 1, dtype=np.int64)
    q = np.array(state.q)
    code, level, switches = _run(
        u,
        q,
        int(state.code),
        int(state._level),
        k0,
        np.ascontiguousarray(r_grid),
        h,
        state.sample_steps,
        run.digital,
        lay.index("reference"),
        lay.index("reference_rate"),
        run.constants,
        run.W,
        run.Cq,
        run.lim,
        run.ws,
        MAX_LEVEL,
        RTOL,
        ATOL,
        MAX_SWITCHES_PER_STEP,
        COARSEN_BELOW,
        Z,
        Q,
        XY,
        codes,
    )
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
        _level=int(level),
    )
    piece = Piece(
        time=t,
        Z=Z,
        Q=Q,
        codes=codes,
        switches=int(switches),
        loop=lp,
        x_position=XY[:, 0].copy(),
        y_position=XY[:, 1].copy(),
        **extra,
    )
    return new, piece


def _outputs(run: NonlinearRun, t: np.ndarray, Z: np.ndarray, Q: np.ndarray) -> dict[str, Any]:
    """The plant's outputs on the grid, and the residual N (for derivatives of the loop)."""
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

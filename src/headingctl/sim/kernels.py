"""Compiled kernels of the simulation engine (numba).

Both kernels advance the augmented loop state z of
:class:`~headingctl.control.loop.LoopModel` on a uniform output grid of step h.

Continuous controller (:func:`run_continuous`)
    Within a mode (a fixed set of active limits) the loop is linear,
    ż = M z, and z(t + τ) = exp(M τ) z(t) exactly. The kernel keeps, for each
    mode it visits, the *ladder* exp(M h 2^-j), j = 0..J. A step is taken
    with exp(M h); if the mode at its end differs, the switching instant is
    bisected with the ladder (one matrix-vector product per level), the state
    is carried to within h 2^-J of the switch, and the rest of the step is
    taken in the new mode, again in binary pieces. With J = 20 and h = 1 ms
    the switching time is resolved to 1e-9 s. Since the saturation is
    continuous, the vector field is continuous across a switch and that
    residual costs an error of order |ΔM ż| (h 2^-J)² / 2: with (h 2^-J)² = 1e-18 s²,
    about 1e-11 A in the motor current (the fastest channel: 1/L ≈ 1.2e4 H⁻¹)
    and far less in the heading.

Digital controller (:func:`run_digital`)
    The controller output is computed from the state at each sample and held
    (zero-order hold); between samples the loop is linear with a constant
    input, so z⁺ = Φ z + Γ q with Φ = exp(A h), Γ = ∫₀ʰ exp(A s) ds B_q is
    exact for the sampled-data system.

The ladder is built by scaling and squaring with a Taylor series, on the
balanced matrix (:func:`_balance`): for levels where ‖M h 2^-j‖₁ ≤ 2^-5 an
8-term series (powers 0-7) of precomputed powers is exact to rounding
(remainder below (1/32)^8/8! = 2e-17); the coarser levels are squares of the
finer ones. Each squaring can double the rounding error, so the number of
squarings js is what sets the ladder's accuracy, about 2^js u. Balancing takes
the paper loop's ‖M h‖₁ at 1 ms from 5e4 to below 8 (js from 20 to 8), and the
top of the ladder from 2e-11 to 1e-14 relative; without it, two builds of the
same kernel that round differently (another CPU, other vector widths) disagree
in the ninth digit.
"""

from __future__ import annotations

import hashlib
import inspect
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numba as nb
import numpy as np
from numba.extending import overload

from .accumulators import (
    ACCUMULATORS,
    GRIP_SIGNALS,
    INDEX,
    MOTOR_SIGNALS,
    RISE_LEVELS,
    SIGNALS,
    initial_row,
)

__all__ = [
    "ACC",
    "NACC",
    "BatchArrays",
    "BatchConfig",
    "MetricRun",
    "ModeLadders",
    "batch_run",
    "ladder",
    "ladder_into",
    "ladder_scratch",
    "ladder_slot",
    "metric_run",
    "mode_code",
    "run_continuous",
    "run_digital",
    "specialised",
]


_TAYLOR_TERMS = 7
_TAYLOR_RADIUS = 1.0 / 32.0

# The switching path (mode codes, ladders, the bisection) allocates nothing, and is compiled
# without reference counting: a compiled function counts a reference to each array argument
# on entry and releases it on exit, two atomic operations per array per call, and these are
# called a few times for every switch of every scenario.
_NO_RC = dict(cache=True, nogil=True, _nrt=False)
# the ladder's matrix products fuse into FMAs (each rounds once instead of twice)
_NO_RC_FMA = dict(_NO_RC, fastmath={"contract"})


def specialised(
    unrolled: Callable[..., Any] | None = None, sizes: tuple[str, ...] = (), **options: Any
) -> Callable[[Any], Any]:
    """Compile a helper of the kernels once for each set of constants it is called with.

    The helper stays a Python function; compiled code that calls it gets a version
    compiled for the types of its arguments and, where an argument is a constant of the
    caller (the state size of the fast path's family, a workspace row), for its value:
    loops over it unroll and offsets fold, as if written out for it. The general engine
    passes sizes read from its arrays, and gets one version for all.

    ``unrolled``, ``sizes``: where the arguments named in ``sizes`` are all constants,
    ``unrolled(*their values)`` gives the implementation instead (one that keeps values in
    registers, which a loop over an array cannot); it must compute the same figures, to
    rounding. ``options``: numba's compiler options (not ``cache``: a helper is compiled
    into, and cached with, its callers; ``inline="always"`` inlines it into them).
    """
    options.pop("cache", None)
    inline = options.pop("inline", "never")

    def wrap(fn: Any) -> Any:
        params = list(inspect.signature(fn).parameters)
        at = [params.index(name) for name in sizes]

        def typer(*args: Any, **kwargs: Any) -> Any:
            if unrolled is not None and all(
                isinstance(args[i], nb.types.IntegerLiteral) for i in at
            ):
                return unrolled(*(args[i].literal_value for i in at))
            return fn

        overload(fn, jit_options=options, prefer_literal=True, strict=False, inline=inline)(typer)
        return fn

    return wrap


def _left(count: int) -> int:
    """The left part of a balanced sum of ``count`` terms: the largest power of two below
    it (so terms pair, then pairs pair, as written out level by level)."""
    half = 1
    while 2 * half < count:
        half *= 2
    return half


def _tuple_of(x, lo, hi):  # pragma: no cover - resolved by numba
    """(x[lo], …, x[hi − 1]) as a tuple (lo, hi constants): values held in registers."""
    raise NotImplementedError("compiled only")


@overload(_tuple_of, prefer_literal=True, jit_options=dict(_nrt=False))
def _ol_tuple_of(x, lo, hi):  # type: ignore[no-untyped-def]
    LO, HI = lo.literal_value, hi.literal_value
    if HI - LO == 1:
        return lambda x, lo, hi: (x[LO],)
    MID = LO + _left(HI - LO)
    return lambda x, lo, hi: _tuple_of(x, LO, MID) + _tuple_of(x, MID, HI)


def _dot_tree(row, xs, lo, hi):  # pragma: no cover - resolved by numba
    """Σ_{c in [lo, hi)} row[c] xs[c] as a balanced tree (lo, hi constants)."""
    raise NotImplementedError("compiled only")


@overload(_dot_tree, prefer_literal=True, jit_options=dict(_nrt=False))
def _ol_dot_tree(row, xs, lo, hi):  # type: ignore[no-untyped-def]
    LO, HI = lo.literal_value, hi.literal_value
    if HI - LO == 1:
        return lambda row, xs, lo, hi: row[LO] * xs[LO]
    MID = LO + _left(HI - LO)
    return lambda row, xs, lo, hi: _dot_tree(row, xs, LO, MID) + _dot_tree(row, xs, MID, HI)


def _mode_code_unrolled(n: int, K: int) -> Callable[..., int]:
    """:func:`mode_code` for constant sizes: z in registers, each channel's sum a balanced
    tree (the bisection of a switching instant evaluates it at every level: its chain of
    dependent operations is log2(n) long instead of n)."""
    N, KK = n, K

    def impl(z, W, Cq, lim, q, n, K):  # pragma: no cover - compiled
        zs = _tuple_of(z, 0, N)
        code = 0
        p3 = 1
        for k in range(KK):
            p = _dot_tree(W[k], zs, 0, N)
            for j in range(k):
                p += Cq[k, j] * q[j]
            if p > lim[k]:
                q[k] = lim[k]
                code += 2 * p3
            elif p < -lim[k]:
                q[k] = -lim[k]
            else:
                q[k] = p
                code += p3
            p3 *= 3
        return code

    return impl


@specialised(_mode_code_unrolled, ("n", "K"), **_NO_RC)
def mode_code(z, W, Cq, lim, q, n, K):  # pragma: no cover - compiled
    """Evaluate the K channels at z (n states) into q; return the mode code Σ s_k 3^k.

    s_k = 0: at the lower limit, 1: linear, 2: at the upper limit. For constant sizes
    each sum is a balanced tree (:func:`_mode_code_unrolled`).
    """
    code = 0
    p3 = 1
    for k in range(K):
        p = 0.0
        for i in range(n):
            p += W[k, i] * z[i]
        for j in range(k):
            p += Cq[k, j] * q[j]
        if p > lim[k]:
            q[k] = lim[k]
            code += 2 * p3
        elif p < -lim[k]:
            q[k] = -lim[k]
        else:
            q[k] = p
            code += p3
        p3 *= 3
    return code


@specialised(**_NO_RC)
def _balance(Y, d, n):  # pragma: no cover - compiled
    """Balance the n x n matrix Y in place: Y <- D^-1 Y D with D = diag(d), d powers of two.

    Parlett-Reinsch (as LAPACK's gebal without permutation): each row and
    column pair is scaled by 2^k until their off-diagonal 1-norms are within a
    factor 2. The loop's matrices mix volts, amperes and radians and have
    entries from 1e-2 to 5e7 per second; unbalanced, their 1-norm is ~1e4 times
    the balanced one, which costs ~13 more squarings in the ladder and
    amplifies rounding by 2^13 (exp(M h) only good to ~1e-11). Powers of two
    make the scaling exact. Written here because the ladder is built inside
    compiled code, where LAPACK's gebal is not reachable.
    """
    for i in range(n):
        d[i] = 1.0
    done = False
    while not done:
        done = True
        for i in range(n):
            c = 0.0
            r = 0.0
            for k in range(n):
                if k != i:
                    c += abs(Y[k, i])
                    r += abs(Y[i, k])
            if c == 0.0 or r == 0.0 or not np.isfinite(c + r):
                continue  # nothing to balance (or nothing finite: the run is flagged later)
            s = c + r
            f = 1.0
            while c < r / 2.0:
                f *= 2.0
                c *= 4.0
            while c > r * 2.0:
                f /= 2.0
                c /= 4.0
            if (c + r) / f < 0.95 * s:
                done = False
                d[i] *= f
                for k in range(n):
                    Y[i, k] /= f
                    Y[k, i] *= f


def _row_sums(A, B, o, n, lo, hi):  # pragma: no cover - resolved by numba
    """(Σ_m A[o + m] B[m n + c] for c in [lo, hi)) as a tuple (n, lo, hi constants)."""
    raise NotImplementedError("compiled only")


@overload(_row_sums, prefer_literal=True, jit_options=dict(_nrt=False, fastmath={"contract"}))
def _ol_row_sums(A, B, o, n, lo, hi):  # type: ignore[no-untyped-def]
    N, LO, HI = n.literal_value, lo.literal_value, hi.literal_value
    if HI - LO == 1:

        def one(A, B, o, n, lo, hi):  # pragma: no cover - compiled
            s = 0.0 + A[o] * B[LO]
            for m in range(1, N):
                s += A[o + m] * B[m * N + LO]
            return (s,)

        return one
    MID = LO + _left(HI - LO)
    return lambda A, B, o, n, lo, hi: (
        _row_sums(A, B, o, N, LO, MID) + _row_sums(A, B, o, N, MID, HI)
    )


def _matmul_unrolled(n: int) -> Callable[..., None]:
    """:func:`_matmul_into` for a constant n: a row's n sums held in registers, so that the
    additions of different entries overlap (each entry is still 0.0 + A[r,0] B[0,c] + …
    in the same order)."""
    N = n

    def impl(C, A, B, n):  # pragma: no cover - compiled
        for r in range(N):
            row = _row_sums(A, B, r * N, N, 0, N)
            for c in range(N):
                C[r * N + c] = row[c]

    return impl


@specialised(_matmul_unrolled, ("n",), **_NO_RC_FMA)
def _matmul_into(C, A, B, n):  # pragma: no cover - compiled
    """C = A B for flat n x n rows (C must not be A or B; see :func:`_matmul_unrolled`)."""
    # each entry summed in a register: C may alias A or B as far as LLVM knows, so an
    # update in place would go through memory on every product
    for r in range(n):
        for c in range(n):
            s = 0.0
            for m in range(n):
                s += A[r * n + m] * B[m * n + c]
            C[r * n + c] = s


@nb.njit(cache=True, nogil=True)
def ladder_scratch(n):  # pragma: no cover - compiled
    """Work space of :func:`ladder_into` for n states."""
    return np.empty(n + (_TAYLOR_TERMS + 3) * n * n)


@nb.njit(cache=True, nogil=True)
def ladder(M, h, J, out):  # pragma: no cover - compiled
    """Fill out[j] = exp(M h 2^-j) for j = 0..J (see :func:`ladder_into`)."""
    ladder_into(M, h, J, out, ladder_scratch(M.shape[0]), M.shape[0])


@specialised(**_NO_RC)
def ladder_into(M, h, J, out, scr, n):  # pragma: no cover - compiled
    """Fill out[j] = exp(M h 2^-j) for j = 0..J, M n x n (scaling and squaring, Taylor series).

    The series and the squarings are those of the balanced matrix D^-1 M h D (see
    :func:`_balance`), scaled back by D (.) D^-1, which is exact. ``scr``: work space
    (:func:`ladder_scratch`), so that a ladder allocates nothing.
    """
    nn = n * n
    Y = scr[:nn].reshape((n, n))
    for r in range(n):
        for c in range(n):
            Y[r, c] = M[r, c] * h
    d = scr[nn : nn + n]
    _balance(Y, d, n)
    norm = 0.0
    for c in range(n):
        s = 0.0
        for r in range(n):
            s += abs(Y[r, c])
        norm = max(norm, s)
    js = 0
    while norm * 2.0 ** (-js) > _TAYLOR_RADIUS and js < J:
        js += 1
    # powers P[k] = Y^k / k!, written out (no temporaries: this runs once per visited mode),
    # on flat rows
    T = _TAYLOR_TERMS
    P = scr[nn + n : nn + n + (T + 1) * nn].reshape((T + 1, nn))
    P[0, :] = 0.0  # P[1:] are written whole below
    Yf = Y.reshape(nn)
    of = out.reshape((J + 1, nn))
    for i in range(n):
        P[0, i * n + i] = 1.0
    for k in range(1, T + 1):
        _matmul_into(P[k], P[k - 1], Yf, n)
        rk = 1.0 / k  # a product per entry instead of a division (within one rounding)
        for e in range(nn):
            P[k, e] *= rk
    # back to the loop's coordinates, on the powers rather than on every level:
    # exp(M h 2^-j) = D exp(D^-1 M h D 2^-j) D^-1, and D (.) D^-1 scales entry (r, c) by
    # d_r / d_c, a power of two, so it is exact and commutes with every rounding of the
    # sums and squarings below; scaling the T powers gives the same bits as scaling the
    # J + 1 levels
    F = scr[nn + n + (T + 1) * nn :]
    for r in range(n):
        for c in range(n):
            F[r * n + c] = d[r] / d[c]
    for k in range(1, T + 1):
        for e in range(nn):
            P[k, e] *= F[e]
    for j in range(js, J + 1):
        c = 2.0 ** (-j)
        # the finer the level, the fewer terms matter: term k is at most (norm c)^k / k!,
        # so the series stops where that falls below 1e-17 (the rest sums to less)
        x = norm * c
        tk = 1.0
        kmax = 0
        for k in range(1, T + 1):
            tk *= x / k
            if tk < 1e-17:
                break
            kmax = k
        row = of[j]
        row[:] = 0.0
        ck = 1.0
        for k in range(kmax + 1):
            Pk = P[k]
            for e in range(nn):
                row[e] += ck * Pk[e]
            ck *= c
    for j in range(js - 1, -1, -1):
        _matmul_into(of[j], of[j + 1], of[j + 1], n)


def _matvec_rows(L, i, j, xs, lo, hi):  # pragma: no cover - resolved by numba
    """(L[i, j, r] · xs for r in [lo, hi)) as a tuple of balanced sums (lo, hi constants)."""
    raise NotImplementedError("compiled only")


@overload(_matvec_rows, prefer_literal=True, jit_options=dict(_nrt=False))
def _ol_matvec_rows(L, i, j, xs, lo, hi):  # type: ignore[no-untyped-def]
    LO, HI, N = lo.literal_value, hi.literal_value, xs.count
    if HI - LO == 1:
        return lambda L, i, j, xs, lo, hi: (_dot_tree(L[i, j, LO], xs, 0, N),)
    MID = LO + _left(HI - LO)
    return lambda L, i, j, xs, lo, hi: (
        _matvec_rows(L, i, j, xs, LO, MID) + _matvec_rows(L, i, j, xs, MID, HI)
    )


def _matvec_unrolled(n: int) -> Callable[..., None]:
    """:func:`_matvec_at` for a constant n: x read once into registers (as far as LLVM
    knows y may alias x, so a loop reloads x after every store to y) and each row a
    balanced tree (the bisection is a chain of these products, one per level). Both sums
    are within n u Σ|a_i x_i| of the exact one."""
    N = n

    def impl(L, i, j, x, y, n):  # pragma: no cover - compiled
        rows = _matvec_rows(L, i, j, _tuple_of(x, 0, N), 0, N)
        for r in range(N):
            y[r] = rows[r]

    return impl


@specialised(_matvec_unrolled, ("n",), **_NO_RC)
def _matvec_at(L, i, j, x, y, n):  # pragma: no cover - compiled
    """y = L[i, j] x for n states, read in place (a view of L would cost its reference
    counting; see :func:`_matvec_unrolled`)."""
    for r in range(n):
        s = 0.0
        for c in range(n):
            s += L[i, j, r, c] * x[c]
        y[r] = s


@nb.njit(cache=True, nogil=True)
def _set_reference(z, r_grid, k, h, i_ref, i_rate):  # pragma: no cover - compiled
    """Reference and its slope over the coming step (linear between grid points)."""
    z[i_ref] = r_grid[k]
    if k + 1 < r_grid.shape[0]:
        z[i_rate] = (r_grid[k + 1] - r_grid[k]) / h


@specialised(**_NO_RC)
def _copy(z, y, n):  # pragma: no cover - compiled
    """z[:n] = y[:n], without the slice (a view, and its reference counting)."""
    for i in range(n):
        z[i] = y[i]


class ModeLadders(NamedTuple):
    """The ladders of one scenario's modes, built when a mode is first visited.

    ``Mall`` (3^K, n, n): the mode matrices; ``lad`` (3^K, J + 1, n, n): their ladders;
    ``ready`` (3^K,): which are built; ``scr``: the work space of :func:`ladder_into`.
    """

    Mall: np.ndarray
    lad: np.ndarray
    ready: np.ndarray
    scr: np.ndarray


def ladder_slot(pool, code, h, J, n):  # pragma: no cover - resolved by numba
    """The entry of ``pool.lad`` that holds the ladder of mode ``code``, built if needed.

    Compiled for the type of ``pool``: :class:`ModeLadders` here; the fast path's pool of
    shared ladders has its own (:mod:`headingctl.sim.backends.fast`).
    """
    raise NotImplementedError("compiled only")


@overload(ladder_slot, prefer_literal=True, jit_options=dict(_nrt=False))
def _ladder_slot_own(pool, code, h, J, n):  # type: ignore[no-untyped-def]
    if not (isinstance(pool, nb.types.NamedTuple) and pool.instance_class is ModeLadders):
        return None

    def impl(pool, code, h, J, n):  # pragma: no cover - compiled
        if not pool.ready[code]:
            ladder_into(pool.Mall[code], h, J, pool.lad[code], pool.scr, n)
            pool.ready[code] = True
        return code

    return impl


@specialised(**_NO_RC)
def _advance(z, code, pool, W, Cq, lim, h, J, max_events, y, qt, n, K):  # pragma: no cover
    """Carry z (n states, in mode ``code``) across one step of h in place; return (mode,
    switches).

    The step is taken in binary pieces of the ladder: whole while the mode
    holds, bisected where it changes (see the module docstring). ``pool``: the ladders
    (see :func:`ladder_slot`).
    """
    rem = np.int64(1) << J
    events = 0
    b = J  # the highest bit of rem: rem only falls, so b only falls
    while rem > 0:
        slot = ladder_slot(pool, code, h, J, n)
        while (np.int64(1) << b) > rem:
            b -= 1
        j = J - b
        _matvec_at(pool.lad, slot, j, z, y, n)
        c2 = mode_code(y, W, Cq, lim, qt, n, K)
        if c2 == code or events >= max_events:
            _copy(z, y, n)
            rem -= np.int64(1) << b
            code = c2
            continue
        # the mode changes inside this piece: bisect for the switching instant
        for jj in range(j + 1, J + 1):
            _matvec_at(pool.lad, slot, jj, z, y, n)
            if mode_code(y, W, Cq, lim, qt, n, K) == code:
                _copy(z, y, n)
                rem -= np.int64(1) << (J - jj)
        _matvec_at(pool.lad, slot, J, z, y, n)  # the last unit, across the switch
        _copy(z, y, n)
        rem -= 1
        code = mode_code(z, W, Cq, lim, qt, n, K)
        events += 1
    return code, events


@nb.njit(cache=True, nogil=True)
def run_continuous(
    Mall, W, Cq, lim, z, r_grid, h, J, i_ref, i_rate, max_events, lad, ready, Z, Q, codes
):  # pragma: no cover - compiled
    """Advance the continuous-controller loop over len(r_grid) - 1 steps of h.

    Parameters
    ----------
    Mall : (3^K, n, n) mode matrices.
    W, Cq, lim : channel weights, couplings and limits.
    z : (n,) state at the first grid point; advanced in place to the last one.
    r_grid : (nsteps + 1,) reference at the grid points (linear in between).
    h : step [s]; J : ladder depth; i_ref, i_rate : indices of r and ρ in z.
    max_events : switches resolved per step before the rest is taken whole.
    lad, ready : (3^K, J + 1, n, n), (3^K,) the ladders of the modes visited so far and
        which are built; the caller keeps them, so that a run advanced in pieces builds
        each ladder once, as a whole run does.
    Z, Q, codes : outputs, (nsteps + 1, n), (nsteps + 1, K), (nsteps + 1,).

    Returns
    -------
    int : the number of mode switches resolved.
    """
    n = z.shape[0]
    K = W.shape[0]
    nsteps = r_grid.shape[0] - 1
    pool = ModeLadders(Mall=Mall, lad=lad, ready=ready, scr=ladder_scratch(n))
    y = np.empty(n)
    q = np.empty(K)
    qt = np.empty(K)
    total_events = 0
    for k in range(nsteps + 1):
        _set_reference(z, r_grid, k, h, i_ref, i_rate)
        code = mode_code(z, W, Cq, lim, q, n, K)
        # element by element: a slice assigned from an array compiles numba's formatting
        # of its shape-mismatch message, a few seconds of the first run
        for i in range(n):
            Z[k, i] = z[i]
        for i in range(K):
            Q[k, i] = q[i]
        codes[k] = code
        if k == nsteps:
            break
        code, events = _advance(z, code, pool, W, Cq, lim, h, J, max_events, y, qt, n, K)
        total_events += events
    return total_events


@nb.njit(cache=True, nogil=True)
def run_digital(
    Phi, Gam, W, Cq, lim, z, q, code, k0, r_grid, h, nsub, i_ref, i_rate, Z, Q, codes
):  # pragma: no cover - compiled
    """Advance the sampled-data loop: the controller samples every nsub steps, output held.

    Phi, Gam : (n, n), (n, K) exact one-step (h) transition and input matrices.
    z, q : (n,), (K,) the state and the held output at the first grid point, advanced in
    place; code : the held output's mode; k0 : the first grid point's step count since
    the run began (the controller samples where it is a multiple of nsub).
    The reference is sampled with the state; between samples it moves
    linearly (for the record), while the held output uses the sampled value.

    Returns
    -------
    int : the held output's mode at the last grid point.
    """
    n = z.shape[0]
    K = W.shape[0]
    nsteps = r_grid.shape[0] - 1
    y = np.empty(n)
    for k in range(nsteps + 1):
        _set_reference(z, r_grid, k, h, i_ref, i_rate)
        if (k0 + k) % nsub == 0:
            code = mode_code(z, W, Cq, lim, q, n, K)
        for i in range(n):
            Z[k, i] = z[i]
        for i in range(K):
            Q[k, i] = q[i]
        codes[k] = code
        if k == nsteps:
            break
        for r in range(n):
            s = 0.0
            for c in range(n):
                s += Phi[r, c] * z[c]
            for c in range(K):
                s += Gam[r, c] * q[c]
            y[r] = s
        _copy(z, y, n)
    return code


# ---------------------------------------------------------------------------------------------
# Batch kernel: S scenarios of one loop family, in parallel, metrics on the fly.
#
# Each scenario is stepped exactly as run_continuous (or run_digital) steps it — the same
# _advance and mode_code — while the accumulators of headingctl.sim.accumulators fold its
# samples as the run goes, so nothing of size (S × steps) is stored unless decimated traces
# are asked for; headingctl.sim.accumulators.finalise turns them into the metrics.
#
# The per-sample update is compiled from the description ACCUMULATORS: each kind's update
# is written once below, as a loop over a table of that kind's accumulators (their
# columns, signals, windows and conditions). The tables are global arrays, which numba
# compiles in as constants, so LLVM unrolls the loops and folds the tables away.

#: Column of each accumulator in a row (see :data:`headingctl.sim.accumulators.INDEX`).
ACC = INDEX
NACC = len(ACCUMULATORS)
#: A row before the first sample.
_INITIAL = initial_row()
_SIG = {name: k for k, name in enumerate(SIGNALS)}
_WINDOW = {"all": 0, "middle": 1, "tail": 2}
_SWITCHES = INDEX["switches"]


def _table(kind: str) -> np.ndarray:
    """The accumulators of one kind: rows of (column, signal, condition, window, absolute,
    step only, needs the motor, level, needs the tires); −1 for a signal or condition it
    does not have."""
    rows = []
    for i, a in enumerate(ACCUMULATORS):
        if a.kind != kind:
            continue
        sig = _SIG[a.signal] if isinstance(a.signal, str) else -1
        rows.append(
            (
                i,
                sig,
                _SIG[a.where] if a.where else -1,
                _WINDOW[a.window],
                int(a.absolute),
                int(a.step_only),
                int(any(s in MOTOR_SIGNALS for s in a.signals)),
                {"low": 0, "high": 1}.get(a.level or "", -1),
                int(any(s in GRIP_SIGNALS for s in a.signals)),
            )
        )
    return np.array(rows, dtype=np.int64).reshape(len(rows), 9)


_PEAK, _FIRST, _LAST, _AT_LAST, _AFTER_LAST, _SIGN_CHANGES, _COUNT, _TRAPEZOID, _FINAL = (
    _table(k)
    for k in (
        "peak",
        "first_at_least",
        "last_where",
        "value_at_last",
        "value_after_last",
        "sign_changes",
        "count",
        "trapezoid",
        "final",
    )
)
#: nonfinite: (column, signal) for each signal it watches
_NONFINITE = np.array(
    [(i, _SIG[s]) for i, a in enumerate(ACCUMULATORS) if a.kind == "nonfinite" for s in a.signal],
    dtype=np.int64,
).reshape(-1, 2)
# every kind has its table above (engine: counted by the kernel)
assert {a.kind for a in ACCUMULATORS} <= {
    "peak",
    "first_at_least",
    "last_where",
    "value_at_last",
    "value_after_last",
    "sign_changes",
    "count",
    "trapezoid",
    "final",
    "nonfinite",
    "engine",
}
#: the sign-changes accumulators keep two values between samples: the last sign seen, and
#: whether there was one
NCARRIED = max(1, 2 * _SIGN_CHANGES.shape[0])


class MetricRun(NamedTuple):
    """What the compiled accumulator updates need to know of a run (one for all scenarios)."""

    npts: int  #: samples
    k1: int  #: first sample of the middle third
    k2: int  #: first sample of the last third
    h: float  #: step [s]
    sign: float  #: the step's direction (+1 or -1)
    scale: float  #: the reference's size [rad]
    xscale: float  #: fraction per radian of heading: sign / scale [1/rad]
    xf: float  #: where the fraction ends
    band: float  #: settling band (fraction of the step)
    lo: float  #: rise levels (fractions of xf)
    hi: float
    is_step: bool  #: the reference steps
    motor: bool  #: the motor's signals exist
    grip: bool = False  #: the tires' signals exist (a plant with derivatives)


def metric_run(
    *,
    npts: int,
    h: float,
    sign: float,
    scale: float,
    xf: float,
    band: float,
    is_step: bool,
    motor: bool,
    grip: bool = False,
) -> MetricRun:
    """The :class:`MetricRun` of a run of ``npts`` samples."""
    return MetricRun(
        npts=npts,
        k1=npts // 3,
        k2=2 * npts // 3,
        h=h,
        sign=sign,
        scale=scale,
        xscale=sign / scale,
        xf=xf,
        band=band,
        lo=RISE_LEVELS["low"],
        hi=RISE_LEVELS["high"],
        is_step=is_step,
        motor=motor,
        grip=grip,
    )


@nb.njit(cache=True, nogil=True)
def _applies(T, j, run, k):  # pragma: no cover - compiled
    """Row j of table T applies to sample k of the run (its window, step, motor, tires)."""
    if T[j, 5] and not run.is_step:
        return False
    if T[j, 6] and not run.motor:
        return False
    if T[j, 8] and not run.grip:
        return False
    w = T[j, 3]
    if w == 1:
        return run.k1 <= k < run.k2
    if w == 2:
        return k >= run.k2
    return True


@nb.njit(cache=True, nogil=True)
def _sign(x):  # pragma: no cover - compiled
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)


@nb.njit(cache=True, nogil=True)
def update_metrics(a, carry, k, sig, prev, run):  # pragma: no cover - compiled
    """Fold sample k into the accumulator row ``a`` (see :mod:`headingctl.sim.accumulators`).

    ``sig``, ``prev``: the signals of samples k and k − 1 (conditions as 1.0 / 0.0), in the
    order of :data:`~headingctl.sim.accumulators.SIGNALS`; ``carry``: the values the
    sign-changes accumulators keep between samples.
    """
    T = _PEAK
    for j in range(T.shape[0]):
        if _applies(T, j, run, k):
            v = abs(sig[T[j, 1]]) if T[j, 4] else sig[T[j, 1]]
            if v > a[T[j, 0]]:
                a[T[j, 0]] = v
    T = _FIRST
    for j in range(T.shape[0]):
        if _applies(T, j, run, k):
            x = sig[T[j, 1]]
            lev = (run.lo if T[j, 7] == 0 else run.hi) * run.xf
            if a[T[j, 0]] < 0 and x >= lev:
                xp = prev[T[j, 1]]
                a[T[j, 0]] = 0.0 if k == 0 else (k - 1) * run.h + (lev - xp) / (x - xp) * run.h
    T = _LAST
    for j in range(T.shape[0]):
        if _applies(T, j, run, k) and sig[T[j, 2]] != 0.0:
            a[T[j, 0]] = k
    T = _AT_LAST
    for j in range(T.shape[0]):
        if _applies(T, j, run, k) and sig[T[j, 2]] != 0.0:
            a[T[j, 0]] = sig[T[j, 1]]
    T = _AFTER_LAST
    for j in range(T.shape[0]):
        if k > 0 and _applies(T, j, run, k - 1) and prev[T[j, 2]] != 0.0:
            a[T[j, 0]] = sig[T[j, 1]]
    T = _SIGN_CHANGES
    for j in range(T.shape[0]):
        if _applies(T, j, run, k) and (T[j, 2] < 0 or sig[T[j, 2]] != 0.0):
            sg = _sign(sig[T[j, 1]])
            if carry[2 * j + 1] > 0.0 and sg != carry[2 * j]:
                a[T[j, 0]] += 1.0
            carry[2 * j] = sg
            carry[2 * j + 1] = 1.0
    T = _COUNT
    for j in range(T.shape[0]):
        if _applies(T, j, run, k) and (T[j, 2] < 0 or sig[T[j, 2]] != 0.0):
            a[T[j, 0]] += 1.0
    T = _TRAPEZOID
    for j in range(T.shape[0]):
        if k > 0 and _applies(T, j, run, k):
            v, vp = sig[T[j, 1]], prev[T[j, 1]]
            if T[j, 4]:
                v, vp = abs(v), abs(vp)
            a[T[j, 0]] += 0.5 * (v + vp) * run.h
    T = _FINAL
    for j in range(T.shape[0]):
        if k == run.npts - 1 and _applies(T, j, run, k):
            a[T[j, 0]] = sig[T[j, 1]]
    for j in range(_NONFINITE.shape[0]):
        if not np.isfinite(sig[_NONFINITE[j, 1]]):
            a[_NONFINITE[j, 0]] = 1.0


@nb.njit(cache=True, nogil=True)
def _dot(c, z, d, q):  # pragma: no cover - compiled
    """c·z + d·q."""
    s = 0.0
    for i in range(z.shape[0]):
        s += c[i] * z[i]
    for i in range(q.shape[0]):
        s += d[i] * q[i]
    return s


def _source_digest(*names: str, extra: str = "") -> int:
    """A hash of these modules' files (under this one's folder) and ``extra``, for numba's
    cache key.

    numba's on-disk cache watches only the file a compiled function is defined in; a
    kernel built from other modules (the accumulators' description) carries their hash as
    a closure constant, which is part of the key, so a change there is compiled afresh.
    """
    h = hashlib.blake2b(extra.encode(), digest_size=7)
    for name in names:
        h.update((Path(__file__).parent / name).read_bytes())
    return int.from_bytes(h.digest(), "little")


# the general kernel writes its signals in this order
assert SIGNALS == (
    "fraction",
    "error",
    "heading",
    "steering_angle",
    "steering_rate",
    "lateral_acceleration",
    "motor_voltage",
    "motor_current",
    "outside_band",
    "steering_limited",
    "voltage_limited",
    "friction_use_front_axle",
    "friction_use_rear_axle",
    "grip_saturated",
)
_NO_SIGNALS = (0.0,) * len(SIGNALS)  # "the sample before the first"


# The kernels below are built by factories so that the sources' digest is a closure
# constant (see _source_digest); they call each other through module globals, as a
# dispatcher held in a closure cell would make the cache key differ in every process.


def _make_one(digest: int) -> Any:
    """The general batch kernel's run of one scenario."""

    @nb.njit(cache=True, nogil=True)
    def one(s, arr, cfg, run, traces, acc):  # pragma: no cover - compiled
        """Scenario s of the chunk (see :func:`batch_run`)."""
        _ = digest  # in the cache key (see _source_digest)
        z0, r_grid = arr.z0, arr.r_grid
        n = z0.shape[0]
        K = arr.W.shape[1]
        nm = arr.Mall.shape[1]
        nsteps = r_grid.shape[0] - 1
        npts = nsteps + 1
        digital = cfg.digital
        h = run.h
        z = z0.copy()
        y = np.empty(n)
        q = np.zeros(K)
        qt = np.empty(K)
        qd = np.zeros(K)
        pool = ModeLadders(
            Mall=arr.Mall[s],
            lad=np.empty((1, 1, 1, 1)) if digital else np.empty((nm, cfg.J + 1, n, n)),
            ready=np.zeros(nm, dtype=np.bool_),
            scr=ladder_scratch(n),
        )
        carry = np.zeros(NCARRIED)
        a = acc[s]
        for j in range(NACC):
            a[j] = _INITIAL[j]
        code = 0
        ntr = 0
        Ws, Cqs, lims = arr.W[s], arr.Cq[s], arr.lim[s]
        oc, od = arr.out_c[s], arr.out_d[s]
        vdiv = 3 ** (K - 1)
        prev = _NO_SIGNALS
        for k in range(npts):
            _set_reference(z, r_grid, k, h, cfg.i_ref, cfg.i_rate)
            if not digital or k % cfg.nsub == 0:
                code = mode_code(z, Ws, Cqs, lims, q, n, K)
            # ---- signals at t_k, in the order of accumulators.SIGNALS
            theta = z[cfg.i_head]
            delta = _dot(oc[0], z, od[0], q)
            ay = _dot(oc[2], z, od[2], q)
            if cfg.motor:
                rate = _dot(oc[1], z, od[1], q)
                volt = q[K - 1]
                cur = _dot(oc[3], z, od[3], q)
            else:
                volt = 0.0
                cur = 0.0
                rate = 0.0
                if not digital:
                    c = code
                    for kk in range(K):
                        lin = (c % 3) == 1
                        c //= 3
                        v = _dot(arr.WA[s, kk], z, arr.WB[s, kk], q)
                        for j in range(kk):
                            v += Cqs[kk, j] * qd[j]
                        qd[kk] = v if lin else 0.0
                    rate = qd[K - 1]
            x = theta * run.xscale
            sig = (
                x,
                z[cfg.i_ref] - theta,
                theta,
                delta,
                rate,
                ay,
                volt,
                cur,
                1.0 if abs(x - run.xf) > run.band else 0.0,
                1.0 if (code % 3) != 1 else 0.0,
                1.0 if ((code // vdiv) % 3) != 1 else 0.0,
                np.nan,  # the tires' signals: none here (run.grip is False)
                np.nan,
                0.0,
            )
            update_metrics(a, carry, k, sig, prev, run)
            prev = sig
            if cfg.trace_every > 0 and k % cfg.trace_every == 0 and ntr < traces.shape[1]:
                traces[s, ntr, 0] = theta
                traces[s, ntr, 1] = delta
                traces[s, ntr, 2] = volt if cfg.motor else np.nan
                ntr += 1
            if k == nsteps:
                break
            # ---- advance one step
            if digital:
                for r in range(n):
                    acc_r = 0.0
                    for c2 in range(n):
                        acc_r += arr.Phi[s, r, c2] * z[c2]
                    for c2 in range(K):
                        acc_r += arr.Gam[s, r, c2] * q[c2]
                    y[r] = acc_r
                _copy(z, y, n)
            else:
                code, ev = _advance(
                    z, code, pool, Ws, Cqs, lims, h, cfg.J, cfg.max_events, y, qt, n, K
                )
                a[_SWITCHES] += ev

    return one


def _make_run_all(digest: int) -> Any:
    """The general batch kernel: every scenario of a chunk, one after another.

    It runs without the GIL: the batch engine runs several calls at once on threads of
    its own (numba's ``parallel`` would compile the scenario's run twice, for a signed
    and an unsigned index, and add the parallel loop's own compilation).
    """

    @nb.njit(cache=True, nogil=True)
    def run_all(arr, cfg, run, traces, acc):  # pragma: no cover - compiled
        _ = digest  # in the cache key (see _source_digest)
        for s in range(arr.W.shape[0]):
            _one(s, arr, cfg, run, traces, acc)

    return run_all


_DIGEST = _source_digest("kernels.py", "accumulators.py")
_one = _make_one(_DIGEST)
_batch_run = _make_run_all(_DIGEST)


class BatchArrays(NamedTuple):
    """A chunk's loops, as the general batch kernel reads them (leading axis: scenarios)."""

    Mall: np.ndarray  #: (S, 3^K, n, n) mode matrices (continuous), else a placeholder
    Phi: np.ndarray  #: (S, n, n) one-step transition (digital), else a placeholder
    Gam: np.ndarray  #: (S, n, K) one-step input matrix (digital)
    W: np.ndarray  #: (S, K, n) channel weights
    Cq: np.ndarray  #: (S, K, K) channel couplings
    lim: np.ndarray  #: (S, K) channel limits
    WA: np.ndarray  #: (S, K, n) W A, for the channels' rates (ideal actuator)
    WB: np.ndarray  #: (S, K, K) W B_q
    out_c: np.ndarray  #: (S, 4, n) output rows (steering angle, rate, a_y, current) on z
    out_d: np.ndarray  #: (S, 4, K) and on the channels
    z0: np.ndarray  #: (n,) initial state
    r_grid: np.ndarray  #: (npts,) the reference at the grid points


class BatchConfig(NamedTuple):
    """The loop family's numbers for the general batch kernel."""

    J: int  #: ladder depth
    nsub: int  #: steps per controller sample (digital)
    digital: bool
    motor: bool
    i_ref: int  #: positions of reference, its rate and the heading in z
    i_rate: int
    i_head: int
    max_events: int  #: switches resolved per step
    trace_every: int  #: steps between trace samples (0: none)


def batch_run(
    arr: BatchArrays, cfg: BatchConfig, run: MetricRun, traces: np.ndarray, acc: np.ndarray
) -> None:
    """Run every scenario of a chunk; fill ``acc`` (S, NACC) and, if asked, ``traces``.

    ``traces`` (S, T, 3): heading, steering angle and voltage every ``cfg.trace_every``
    steps (T = 0 for none).
    """
    _batch_run(arr, cfg, run, traces, acc)

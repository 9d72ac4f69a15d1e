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
    residual costs an error of order |ΔM ż| (h 2^-J)², below 1e-14 here.

Digital controller (:func:`run_digital`)
    The controller output is computed from the state at each sample and held
    (zero-order hold); between samples the loop is linear with a constant
    input, so z⁺ = Φ z + Γ q with Φ = exp(A h), Γ = ∫₀ʰ exp(A s) ds B_q is
    exact for the sampled-data system.

The ladder is built by scaling and squaring with a Taylor series: for
levels where ‖M h 2^-j‖₁ ≤ 2^-5 an 8-term series (powers 0-7) of precomputed
powers is exact to rounding (remainder below (1/32)^8/8! = 2e-17); the coarser
levels are squares of the finer ones.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["ladder", "mode_code", "run_continuous", "run_digital"]

_TAYLOR_TERMS = 7
_TAYLOR_RADIUS = 1.0 / 32.0


@nb.njit(cache=True, nogil=True)
def mode_code(z, W, Cq, lim, q):  # pragma: no cover - compiled
    """Evaluate the channels at z into q; return the mode code Σ s_k 3^k.

    s_k = 0: at the lower limit, 1: linear, 2: at the upper limit.
    """
    K, n = W.shape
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


@nb.njit(cache=True, nogil=True)
def ladder(M, h, J, out):  # pragma: no cover - compiled
    """Fill out[j] = exp(M h 2^-j) for j = 0..J (scaling and squaring, Taylor series)."""
    n = M.shape[0]
    Y = M * h
    norm = 0.0
    for c in range(n):
        s = 0.0
        for r in range(n):
            s += abs(Y[r, c])
        norm = max(norm, s)
    js = 0
    while norm * 2.0 ** (-js) > _TAYLOR_RADIUS and js < J:
        js += 1
    # powers P[k] = Y^k / k!
    P = np.empty((_TAYLOR_TERMS + 1, n, n))
    P[0] = np.eye(n)
    for k in range(1, _TAYLOR_TERMS + 1):
        P[k] = (P[k - 1] @ Y) / k
    for j in range(js, J + 1):
        c = 2.0 ** (-j)
        acc = np.zeros((n, n))
        ck = 1.0
        for k in range(_TAYLOR_TERMS + 1):
            acc += ck * P[k]
            ck *= c
        out[j] = acc
    for j in range(js - 1, -1, -1):
        out[j] = out[j + 1] @ out[j + 1]


@nb.njit(cache=True, nogil=True)
def _matvec(A, x, y):  # pragma: no cover - compiled
    n = x.shape[0]
    for r in range(n):
        s = 0.0
        for c in range(n):
            s += A[r, c] * x[c]
        y[r] = s


@nb.njit(cache=True, nogil=True)
def _advance(z, code, Mall, lad, ready, W, Cq, lim, h, J, max_events, y, qt):  # pragma: no cover
    """Carry z (in mode ``code``) across one step of h in place; return (mode, switches).

    The step is taken in binary pieces of the ladder: whole while the mode
    holds, bisected where it changes (see the module docstring).
    """
    rem = np.int64(1) << J
    events = 0
    while rem > 0:
        if not ready[code]:
            ladder(Mall[code], h, J, lad[code])
            ready[code] = True
        b = 0
        while (np.int64(1) << (b + 1)) <= rem:
            b += 1
        j = J - b
        _matvec(lad[code, j], z, y)
        c2 = mode_code(y, W, Cq, lim, qt)
        if c2 == code or events >= max_events:
            z[:] = y
            rem -= np.int64(1) << b
            code = c2
            continue
        # the mode changes inside this piece: bisect for the switching instant
        for jj in range(j + 1, J + 1):
            _matvec(lad[code, jj], z, y)
            if mode_code(y, W, Cq, lim, qt) == code:
                z[:] = y
                rem -= np.int64(1) << (J - jj)
        _matvec(lad[code, J], z, y)  # the last unit, across the switch
        z[:] = y
        rem -= 1
        code = mode_code(z, W, Cq, lim, qt)
        events += 1
    return code, events


@nb.njit(cache=True, nogil=True)
def run_continuous(Mall, W, Cq, lim, z0, r_grid, h, J, i_ref, i_rate, max_events,
                   Z, Q, codes):  # pragma: no cover - compiled
    """Advance the continuous-controller loop over len(r_grid) - 1 steps of h.

    Parameters
    ----------
    Mall : (3^K, n, n) mode matrices.
    W, Cq, lim : channel weights, couplings and limits.
    z0 : (n,) initial state.
    r_grid : (nsteps + 1,) reference at the grid points (linear in between).
    h : step [s]; J : ladder depth; i_ref, i_rate : indices of r and ρ in z.
    max_events : switches resolved per step before the rest is taken whole.
    Z, Q, codes : outputs, (nsteps + 1, n), (nsteps + 1, K), (nsteps + 1,).

    Returns
    -------
    int : the number of mode switches resolved.
    """
    nm, n, _ = Mall.shape
    K = W.shape[0]
    nsteps = r_grid.shape[0] - 1
    lad = np.empty((nm, J + 1, n, n))
    ready = np.zeros(nm, dtype=np.bool_)
    z = z0.copy()
    y = np.empty(n)
    q = np.empty(K)
    qt = np.empty(K)
    total_events = 0
    for k in range(nsteps + 1):
        z[i_ref] = r_grid[k]
        if k < nsteps:
            z[i_rate] = (r_grid[k + 1] - r_grid[k]) / h
        code = mode_code(z, W, Cq, lim, q)
        Z[k] = z
        Q[k] = q
        codes[k] = code
        if k == nsteps:
            break
        code, events = _advance(z, code, Mall, lad, ready, W, Cq, lim, h, J, max_events, y, qt)
        total_events += events
    return total_events


@nb.njit(cache=True, nogil=True)
def run_digital(Phi, Gam, W, Cq, lim, z0, r_grid, h, nsub, i_ref, i_rate,
                Z, Q, codes):  # pragma: no cover - compiled
    """Advance the sampled-data loop: the controller samples every nsub steps, output held.

    Phi, Gam : (n, n), (n, K) exact one-step (h) transition and input matrices.
    The reference is sampled with the state; between samples it moves
    linearly (for the record), while the held output uses the sampled value.
    """
    n = z0.shape[0]
    K = W.shape[0]
    nsteps = r_grid.shape[0] - 1
    z = z0.copy()
    y = np.empty(n)
    q = np.zeros(K)
    code = 0
    for k in range(nsteps + 1):
        z[i_ref] = r_grid[k]
        if k < nsteps:
            z[i_rate] = (r_grid[k + 1] - r_grid[k]) / h
        if k % nsub == 0:
            code = mode_code(z, W, Cq, lim, q)
        Z[k] = z
        Q[k] = q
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
        z[:] = y
    return 0

"""The grey-box models a fit simulates, driven by a log's input.

- :func:`lsim` runs a discrete linear system x[k+1] = Φ x[k] + Σ_j Γ_j u_j[k] over one
  block of samples, from a given start state and for a basis of start states at once (the
  initial state of a segment is estimated, linearly, by the fit).
- :func:`zoh` is the exact zero-order-hold discretisation, with a fractional input delay.
- :func:`rk4_single_track` integrates the nonlinear single-track body
  (:func:`headingctl.models.single_track.single_track_rhs`) for a batch of parameter sets.

Numbers: SI throughout (rad, rad/s, m/s, m/s², V).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.signal import lfilter

from ..models.single_track import single_track_rhs

__all__ = [
    "expm_small",
    "faddeev",
    "foh_batch",
    "lsim",
    "powers",
    "rk4_single_track",
    "shifted",
    "zoh",
    "zoh_batch",
]


#: Padé [6/6] coefficients of e^x: c_k = (12 − k)! 6! / (12! k! (6 − k)!).
_PADE6 = tuple(
    math.factorial(12 - k)
    * math.factorial(6)
    / (math.factorial(12) * math.factorial(k) * math.factorial(6 - k))
    for k in range(7)
)


def expm_small(M: np.ndarray) -> np.ndarray:
    """Matrix exponential of small matrices (..., n, n): scaling and squaring with Padé [6/6].

    The matrices are scaled by 2^-s to a 1-norm of at most 1/2, where the [6/6] Padé
    approximant's relative error is below 1e-16, and squared back s times. Written with
    numpy's products and solves because :func:`scipy.linalg.expm`'s compiled kernel takes
    milliseconds per 3 × 3 matrix on a loaded machine (its BLAS calls), where a fit makes
    thousands of them.
    """
    M = np.asarray(M, dtype=float)
    n = M.shape[-1]
    norm = float(np.max(np.sum(np.abs(M), axis=-2))) if M.size else 0.0
    s = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    X = M / 2.0**s
    eye = np.broadcast_to(np.eye(n), M.shape)
    c = _PADE6
    X2 = X @ X
    X4 = X2 @ X2
    X6 = X4 @ X2
    U = X @ (c[1] * eye + c[3] * X2 + c[5] * X4)
    V = c[0] * eye + c[2] * X2 + c[4] * X4 + c[6] * X6
    E = np.linalg.solve(V - U, V + U)
    for _ in range(s):
        E = E @ E
    return E


def zoh(
    A: np.ndarray, B: np.ndarray, h: float, delay: float = 0.0
) -> tuple[np.ndarray, list[tuple[np.ndarray, int]]]:
    """Exact discretisation of ẋ = A x + B u(t − τ) with u held over each sample step.

    Parameters
    ----------
    A : ndarray (n, n)
    B : ndarray (n,)
    h : float [s]
        Sample step.
    delay : float [s], >= 0
        Pure input delay τ = (m + f) h, 0 <= f < 1.

    Returns
    -------
    Phi : ndarray (n, n)
        e^{A h}.
    inputs : list of (Gamma, shift)
        x[k+1] = Φ x[k] + Σ Γ u[k − shift]: Γ₀ = ∫₀^{(1−f)h} e^{As} ds B with shift m and
        Γ₁ = e^{A(1−f)h} ∫₀^{fh} e^{As} ds B with shift m + 1 (on [kh, kh + fh) the
        delayed input is still u[k − m − 1]).
    """
    n = A.shape[0]
    m = math.floor(delay / h + 1e-12)
    f = delay / h - m
    if f < 1e-12:
        f = 0.0

    def ab(s: float) -> tuple[np.ndarray, np.ndarray]:
        M = np.zeros((n + 1, n + 1))
        M[:n, :n] = A * s
        M[:n, n] = B * s
        E = expm_small(M)
        return E[:n, :n], E[:n, n]

    Phi, G = ab(h)
    if f == 0.0:
        return Phi, [(G, m)]
    E0, G0 = ab((1.0 - f) * h)
    _, Gf = ab(f * h)
    return Phi, [(G0, m), (E0 @ Gf, m + 1)]


def zoh_batch(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`zoh` without delay for a batch: A (S, n, n), B (S, n) → Φ (S, n, n), Γ (S, n)."""
    S, n = B.shape
    M = np.zeros((S, n + 1, n + 1))
    M[:, :n, :n] = A * h
    M[:, :n, n] = B * h
    E = expm_small(M)
    return E[:, :n, :n], E[:, :n, n]


def foh_batch(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact discretisation of ẋ = A x + B u with u linear between the samples (first-order
    hold), for a batch: A (S, n, n), B (S, n).

    On [t_k, t_k + h], u = u_k + (u_{k+1} − u_k) s / h, so
    x[k+1] = Φ x[k] + Γ₀ u_k + Γ₁ (u_{k+1} − u_k) with Γ₀ = ∫₀ʰ e^{Aσ} dσ B and
    Γ₁ = (1/h) ∫₀ʰ e^{A(h−s)} B s ds, both from one exponential of the block matrix
    [[A, B, 0], [0, 0, 1/h], [0, 0, 0]] h (Van Loan). In the state ξ[k] = x[k] − Γ₁ u_k this
    is ξ[k+1] = Φ ξ[k] + (Γ₀ − Γ₁ + Φ Γ₁) u_k, a recursion of the zero-order-hold form, with
    x[k] = ξ[k] + Γ₁ u_k.

    Returns
    -------
    Phi (S, n, n), Gamma_xi (S, n) = Γ₀ − Γ₁ + Φ Γ₁, Gamma_1 (S, n)
    """
    S, n = B.shape
    M = np.zeros((S, n + 2, n + 2))
    M[:, :n, :n] = A * h
    M[:, :n, n] = B * h
    M[:, n, n + 1] = 1.0
    E = expm_small(M)
    Phi, G0, G1 = E[:, :n, :n], E[:, :n, n], E[:, :n, n + 1]
    return Phi, G0 - G1 + np.einsum("sij,sj->si", Phi, G1), G1


def faddeev(Phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Characteristic polynomial and adjugate coefficients of Φ (Faddeev–LeVerrier).

    Returns
    -------
    den : ndarray (n + 1,)
        det(zI − Φ) = z^n + den[1] z^{n−1} + … + den[n].
    M : ndarray (n, n, n)
        adj(zI − Φ) = Σ_{k=1}^{n} M[k−1] z^{n−k}.
    """
    n = Phi.shape[0]
    den = np.zeros(n + 1)
    den[0] = 1.0
    M = np.zeros((n, n, n))
    prev = np.zeros((n, n))
    c = 1.0
    for k in range(1, n + 1):
        Mk = Phi @ prev + c * np.eye(n)
        M[k - 1] = Mk
        c = -np.trace(Phi @ Mk) / k
        den[k] = c
        prev = Mk
    return den, M


def powers(Phi: np.ndarray, N: int) -> np.ndarray:
    """Φ^k for k = 0 … N − 1, shape (N, n, n), by doubling (log₂ N batched products)."""
    n = Phi.shape[0]
    P = np.empty((N, n, n))
    P[0] = np.eye(n)
    m, cur = 1, Phi
    while m < N:
        k = min(m, N - m)
        P[m : m + k] = P[:k] @ cur
        cur = cur @ cur
        m *= 2
    return P


def shifted(u: np.ndarray, shift: int, before: float | None = None) -> np.ndarray:
    """u[k − shift] over the samples of ``u``; ``before`` (default u[0]) ahead of its start."""
    if shift == 0:
        return u
    b0 = u[0] if before is None else before
    out = np.empty_like(u)
    out[: min(shift, u.size)] = b0
    if shift < u.size:
        out[shift:] = u[:-shift]
    return out


def lsim(
    Phi: np.ndarray, inputs: list[tuple[np.ndarray, np.ndarray]], X0: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Run x[k+1] = Φ x[k] + Σ_j Γ_j u_j[k] over one block, for several start states.

    Parameters
    ----------
    Phi : ndarray (n, n)
    inputs : list of (Gamma (n,), u_j (N,))
        The input matrices (from :func:`zoh`) and their inputs over the block (already
        shifted by their delays, :func:`shifted`).
    X0 : ndarray (n, c)
        Start states: column 0 is the driven trajectory's, the others start a free
        response each (a basis for an unknown initial state).

    Returns
    -------
    X : ndarray (N, n, c)
        The states at k = 0 … N − 1: column 0 driven by the inputs from X0[:, 0], the
        others free.
    X_end : ndarray (n, c)
        The states at k = N (the next block's start).

    Notes
    -----
    The driven response from rest is filtered state by state (``scipy.signal.lfilter``
    with the transfer functions adj(zI − Φ) Γ / det(zI − Φ) of :func:`faddeev`), the
    free responses are Φ^k X0 (:func:`powers`): both run at C speed.
    """
    n = Phi.shape[0]
    N = inputs[0][1].size
    den, M = faddeev(Phi)
    forced = np.zeros((N, n))
    end = np.zeros(n)
    for G, us in inputs:
        nums = np.einsum("kij,j->ik", M, G)  # row i: adj(zI − Φ) Γ, powers z^{n−1} … z^0
        for i in range(n):
            forced[:, i] += lfilter(np.concatenate([[0.0], nums[i]]), den, us)
        end += G * us[-1]
    P = powers(Phi, N)
    X = P @ X0  # free responses Φ^k X0
    X[:, :, 0] += forced
    X_end = Phi @ X[-1]
    X_end[:, 0] += end
    return X, X_end


def rk4_single_track(
    delta: np.ndarray,
    speed: np.ndarray,
    step: float,
    substeps: int,
    params: dict[str, np.ndarray],
    tire: Any,
    x0: np.ndarray,
    accel: np.ndarray | None = None,
    hold: str = "foh",
) -> tuple[np.ndarray, np.ndarray]:
    """Yaw rate and lateral acceleration of the nonlinear single-track body, a batch at once.

    The steering angle is linear between the samples (``hold="foh"``) or held
    (``"zoh"``), as in the linear fit; the speed is held over each sample step; each step
    is integrated with ``substeps`` classical Runge–Kutta steps of
    :func:`~headingctl.models.single_track.single_track_rhs` (full slip kinematics).

    Parameters
    ----------
    delta, speed : ndarray (N,) [rad, m/s]
    step : float [s]
    substeps : int
    params : dict
        ``mass, yaw_inertia, lf, lr, cf, cr, mu, cg_height, gravity, load_exponent, v0``,
        each a float or an array (K,) (one entry per parameter set), and ``tire_args``: a
        tuple of arrays (the tire kernel's shape arguments).
    tire : TireModel
        Its ``kernel`` computes the axle forces.
    x0 : ndarray (K, 2)
        Start states (v_y [m/s], r [rad/s]).
    accel : ndarray (N,), optional [m/s²]
        Longitudinal acceleration (load transfer with a CG height); 0 if omitted.
    hold : {"foh", "zoh"}

    Returns
    -------
    r, ay : ndarray (K, N)
        Yaw rate [rad/s] and lateral acceleration [m/s²] at the sample times.
    """
    K = x0.shape[0]
    N = delta.size
    p = params
    args = (
        p["mass"],
        p["yaw_inertia"],
        p["lf"],
        p["lr"],
        p["cf"],
        p["cr"],
        p["mu"],
        p["cg_height"],
        p["gravity"],
        p["load_exponent"],
        p["v0"],
    )
    kernel, targs = tire.kernel, p["tire_args"]
    vy = x0[:, 0].astype(float).copy()
    r = x0[:, 1].astype(float).copy()
    out_r = np.empty((K, N))
    out_ay = np.empty((K, N))
    hs = step / substeps
    ax_all = np.zeros(N) if accel is None else accel

    def f(vy_: np.ndarray, r_: np.ndarray, d: float, v: float, ax: float) -> tuple[Any, Any, Any]:
        res = single_track_rhs(vy_, r_, 0.0, v, d, ax, *args, kernel, targs, False)
        return res[0], res[1], res[6]

    for k in range(N):
        d, v, ax = float(delta[k]), float(speed[k]), float(ax_all[k])
        k1v, k1r, ay = f(vy, r, d, v, ax)
        out_r[:, k] = r
        out_ay[:, k] = ay
        if k == N - 1:
            break
        slope = (float(delta[k + 1]) - d) / step if hold == "foh" else 0.0
        for j in range(substeps):
            t0 = j * hs
            if j:
                k1v, k1r, _ = f(vy, r, d + slope * t0, v, ax)
            dm, de = d + slope * (t0 + 0.5 * hs), d + slope * (t0 + hs)
            k2v, k2r, _ = f(vy + 0.5 * hs * k1v, r + 0.5 * hs * k1r, dm, v, ax)
            k3v, k3r, _ = f(vy + 0.5 * hs * k2v, r + 0.5 * hs * k2r, dm, v, ax)
            k4v, k4r, _ = f(vy + hs * k3v, r + hs * k3r, de, v, ax)
            vy = vy + hs / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
            r = r + hs / 6.0 * (k1r + 2 * k2r + 2 * k3r + k4r)
    return out_r, out_ay

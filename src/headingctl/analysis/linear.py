"""The linearised heading loop: open loop, frequency response, margins, closed-loop poles.

While neither limit is active the double-loop controller of
:class:`~headingctl.control.controllers.CascadedP` is linear. Broken at the
steering command δ_c, the loop gain is

    L(s) = (K_p + K_r s) · T_act(s) · G_δ^θ(s),                       (O1)

with G_δ^θ the heading response of the plant (paper eq. (16), or V/(l s)
for the kinematic model, eq. (26)) and T_act = δ/δ_c the closed inner loop,

    T_act(s) = K_t K_a / (L J s³ + (L b + R J) s² + (R b + K_t K_b) s + K_t K_a)

(:mod:`headingctl.control.inner`, (I1)), or 1 for the ideal actuator. The
closed loop is δ_c = K_p θ_ref − y with y = K_p θ + K_r r the signal the
controller feeds back, so its poles are those of A − B C/(1 + D) for the
realisation (A, B, C, D) of (O1), and they equal the all-linear mode of
:func:`~headingctl.control.loop.assemble` restricted to the physical states.

Everything is SI with angles in radians and frequencies in rad/s; phases are
reported in degrees. Nothing here imports python-control or matplotlib.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import eigvals
from scipy.optimize import brentq

from ..control.controllers import CascadedP
from ..control.inner import inner_gain_critical
from ..control.loop import open_loop
from ..errors import ParameterError
from ..models.lti import StateSpace
from ..params import Actuator, BicycleParams, LoopParams, Setup
from ..ranges import INNER_GAIN, KP, SPEED, YAW_RATE_GAIN

__all__ = [
    "Margins",
    "closed_loop_poles",
    "frequency_grid",
    "frequency_response",
    "margins",
    "outer_loop_margins",
    "outer_loop_open",
    "poles_vs_speed",
]

#: A plant or actuator name (see :data:`~headingctl.models.plants.PLANTS`, ``ACTUATORS``).
PlantKind = str
ActuatorKind = str

#: Grid density for locating crossings before they are refined with brentq.
POINTS_PER_DECADE = 200


# --- the loop broken at the steering command -------------------------------------------------


def _resolve(setup: Any) -> tuple[BicycleParams, Actuator]:
    """(BicycleParams, Actuator) from a Setup or from such a pair."""
    if isinstance(setup, Setup):
        return setup.bicycle, setup.actuator
    if (
        isinstance(setup, tuple)
        and len(setup) == 2
        and isinstance(setup[0], BicycleParams)
        and isinstance(setup[1], Actuator)
    ):
        return setup
    raise ParameterError(
        "setup", type(setup).__name__, "a Setup or a (BicycleParams, Actuator) pair"
    )


def _inner_gain(a: Actuator, inner_gain: float | None) -> float:
    """K_a [V/rad]: the given one, or the project's default (critical damping).

    An actuator without a position loop (the ideal one) does not use it.
    """
    if inner_gain is None:
        return inner_gain_critical(a)
    return float(INNER_GAIN.check_array("inner_gain", inner_gain))


def _open_loop_arrays(
    p: BicycleParams,
    a: Actuator,
    speed: np.ndarray,
    kp: np.ndarray,
    kr: np.ndarray,
    ka: float,
    plant: str,
    actuator: str,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]:
    """A (S, n, n), B (S, n), C (S, n), D (S,) of (O1) for S scenarios, and the states.

    Input: the steering command δ_c [rad]; output: y = K_p θ + K_r r [rad]. The loop is
    :func:`~headingctl.control.loop.open_loop` of the cascaded P controller, whose
    feedback y is linear in (K_p, K_r): it is built once with y = θ and once with
    y = θ + r, and y = K_p θ + K_r r is their combination (K_p = 0, the start of a root
    locus, is no gain a controller takes).
    """
    params = LoopParams.build(p, a, speed)
    S = len(params)
    one = np.ones(S)
    theta = open_loop(
        params, controller=CascadedP(kp=one, inner_gain=ka), plant=plant, actuator=actuator
    )
    both = open_loop(
        params,
        controller=CascadedP(kp=one, inner_gain=ka, yaw_rate_gain=one),
        plant=plant,
        actuator=actuator,
    )
    C = kp[:, None] * theta.C + kr[:, None] * (both.C - theta.C)
    D = kp * theta.D + kr * (both.D - theta.D)
    return theta.A, theta.B, C, D, theta.states


def _speeds(speed: Any, plant: str) -> np.ndarray:
    return SPEED.check_array("speed", speed)


def _gains(kp: Any, yaw_rate_gain: Any) -> tuple[np.ndarray, np.ndarray]:
    kp_a = KP.with_bounds(ge=0.0).check_array("kp", kp)  # 0: the root locus's start
    kr_a = YAW_RATE_GAIN.check_array("yaw_rate_gain", yaw_rate_gain)
    return kp_a, kr_a


def outer_loop_open(
    setup: Setup | tuple[BicycleParams, Actuator],
    speed: float,
    *,
    kp: float,
    yaw_rate_gain: float = 0.0,
    inner_gain: float | None = None,
    plant: PlantKind = "dynamic",
    actuator: ActuatorKind = "motor",
) -> StateSpace:
    """The heading loop broken at the steering command, L(s) of (O1), as a state space.

    Parameters
    ----------
    setup : Setup or (BicycleParams, Actuator)
    speed : float [m/s]
        > 0 for the dynamic model, ≥ 0 for the kinematic one.
    kp : float [rad/rad]
        Outer gain K_p ≥ 0.
    yaw_rate_gain : float [rad/(rad/s)]
        K_r ≥ 0.
    inner_gain : float [V/rad], optional
        K_a per radian of motor angle; default
        :func:`~headingctl.control.inner.inner_gain_critical`. Ignored with
        the ideal actuator.
    plant : {"dynamic", "kinematic"}
    actuator : {"motor", "ideal"}

    Returns
    -------
    StateSpace
        Input ``steering_command`` δ_c [rad], output ``heading_feedback``
        y = K_p θ + K_r r [rad]; states as in
        :func:`~headingctl.control.loop.assemble` without the constant ones.
        Unity negative feedback (δ_c = −y, plus K_p θ_ref) closes the loop.
        The kinematic model with the ideal actuator and K_r > 0 has a
        feed-through D = K_r V/l; otherwise D = 0.

    Notes
    -----
    Critical-speed warnings are not raised: above it the open loop merely
    has an unstable pole, which :func:`margins` counts.
    """
    p, a = _resolve(setup)
    v = _speeds(speed, plant)
    kp_a, kr_a = _gains(kp, yaw_rate_gain)
    if v.ndim or kp_a.ndim or kr_a.ndim:
        raise ParameterError("speed/kp/yaw_rate_gain", (speed, kp, yaw_rate_gain), "scalars")
    ka = _inner_gain(a, inner_gain)
    A, B, C, D, states = _open_loop_arrays(
        p, a, v[None], kp_a[None], kr_a[None], ka, plant, actuator
    )
    return StateSpace(
        A=A[0],
        B=B[0][:, None],
        C=C[0][None],
        D=D[:, None],
        states=states,
        inputs=("steering_command",),
        outputs=("heading_feedback",),
    )


# --- frequency response and margins ----------------------------------------------------------


def frequency_response(ss: StateSpace, omega: Any) -> np.ndarray:
    """G(jω) = C (jω I − A)⁻¹ B + D at real frequencies ω, vectorised.

    Parameters
    ----------
    ss : StateSpace
    omega : array_like [rad/s]

    Returns
    -------
    ndarray of complex
        Shape ``omega.shape`` for a SISO system, ``omega.shape + (p, m)``
        otherwise.

    Notes
    -----
    One batched LU solve per frequency (no inverse, no polynomial form, so
    the stiff motor poles cost no accuracy).

    Raises
    ------
    ParameterError
        A frequency is a pole on the imaginary axis (e.g. ω = 0 with the
        heading integrator).
    """
    w = np.asarray(omega, dtype=float)
    A, B, C, D = ss.A, ss.B, ss.C, ss.D
    n = A.shape[0]
    s = 1j * w.reshape(-1)
    if n:
        M = s[:, None, None] * np.eye(n) - A
        try:
            X = np.linalg.solve(M, np.broadcast_to(B.astype(complex), (s.size, *B.shape)))
        except np.linalg.LinAlgError:
            raise ParameterError(
                "omega",
                omega,
                "frequencies that are not poles of the "
                "system on the imaginary axis (e.g. not 0 with an "
                "integrator)",
            ) from None
        G = C @ X + D
    else:
        G = np.broadcast_to(D.astype(complex), (s.size, *D.shape)).copy()
    if G.shape[1:] == (1, 1):
        return G[:, 0, 0].reshape(w.shape)
    return G.reshape(*w.shape, *D.shape)


@dataclass(frozen=True, slots=True, kw_only=True)
class Margins:
    """Classical stability margins of a SISO loop gain L (unity negative feedback).

    Attributes
    ----------
    gain_margin : float [-]
        1/|L(jω_180)| at the phase crossover whose margin is nearest 1 in
        dB (python-control's choice); ``inf`` when the phase never crosses
        −180°.
    gain_margin_db : float [dB]
    phase_crossover : float [rad/s]
        ω_180 of that margin; ``nan`` without a crossing.
    phase_margin : float [deg]
        180° + ∠L(jω_c) in [−180, 180) at the gain crossover of least
        |margin|; ``inf`` when |L| never crosses 1.
    gain_crossover : float [rad/s]
        ω_c of that margin; ``nan`` without a crossing.
    delay_margin : float [s]
        Smallest pure delay that puts a closed-loop pole on the imaginary
        axis, min over gain crossovers of (PM mod 360°)/ω_c; 0 when the
        closed loop is already unstable, ``inf`` without a gain crossover.
    phase_crossovers, gain_margins : tuple of float
        Every crossing of the negative real axis and its margin.
    gain_crossovers, phase_margins : tuple of float
        Every crossing of the unit circle and its margin [deg].
    closed_loop_stable : bool
    open_loop_unstable_poles : int
        Poles of L in the open right half-plane. With any, the margins no
        longer bound stability by themselves (Nyquist needs encirclements).
    """

    gain_margin: float
    gain_margin_db: float
    phase_crossover: float
    phase_margin: float
    gain_crossover: float
    delay_margin: float
    phase_crossovers: tuple[float, ...]
    gain_margins: tuple[float, ...]
    gain_crossovers: tuple[float, ...]
    phase_margins: tuple[float, ...]
    closed_loop_stable: bool
    open_loop_unstable_poles: int


def _transmission_zeros(ss: StateSpace) -> np.ndarray:
    """Finite zeros of a SISO state space: the Rosenbrock pencil's finite eigenvalues."""
    n = ss.A.shape[0]
    M = np.block([[ss.A, ss.B], [ss.C, ss.D]])
    N = np.zeros_like(M)
    N[:n, :n] = np.eye(n)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # infinite ones
        z = eigvals(M, N)
    return z[np.isfinite(z)]


#: Largest frequency [rad/s] the margin grids consider: 1e12 rad/s, nine decades above the
#: fastest pole of any loop here (the motor's electrical one, about 4e3 rad/s).
MAX_FREQUENCY = 1e12


def frequency_grid(ss: StateSpace, points_per_decade: int = POINTS_PER_DECADE) -> np.ndarray:
    """A log grid [rad/s] wide enough to hold every crossing of the unit circle and real axis.

    The grid spans three decades beyond the smallest and largest pole or zero
    magnitudes: beyond them L is in its asymptotic regime (|L| ∝ ω^k, phase
    constant), so no phase crossing lies outside, and a gain crossing there
    is reached by widening the grid, following the asymptote's slope, while
    |L| is still moving towards 1.
    """
    mags = np.abs(np.concatenate([np.linalg.eigvals(ss.A), _transmission_zeros(ss)]))
    mags = mags[(mags > 1e-12 * max(1.0, float(mags.max(initial=0.0))))]
    # a pole or zero beyond MAX_FREQUENCY (a zero at -K_p/K_r of a K_r near 1e-308, say)
    # is far outside any loop's bandwidth, and a grid reaching it would overflow
    mags = mags[mags < MAX_FREQUENCY]
    lo = float(mags.min()) / 1e3 if mags.size else 1e-3
    hi = float(mags.max()) * 1e3 if mags.size else 1e3

    def mag(w: float) -> float:
        return float(np.abs(frequency_response(ss, w)))

    def decades_to_unity(m0: float, m1: float) -> int:
        # in the asymptotic regime |L| changes by the factor m1/m0 per decade: jump to |L| ≈ 1
        if not m0 > 0 or not math.isfinite(m1 / m0):
            return 1
        return max(1, math.ceil(abs(math.log10(m0)) / abs(math.log10(m1 / m0))) + 1)

    for _ in range(60):  # |L| below 1 and still growing as ω falls: the crossing is lower
        m0, m1 = mag(lo), mag(lo / 10)
        if not (m0 < 1 and m1 > 1.5 * m0):
            break
        lo /= 10.0 ** decades_to_unity(m0, m1)
    for _ in range(60):  # |L| above 1 and still falling as ω rises: the crossing is higher
        m0, m1 = mag(hi), mag(hi * 10)
        if not (m0 > 1 and m1 < m0 / 1.5):
            break
        hi *= 10.0 ** decades_to_unity(m0, m1)
    decades = math.log10(hi / lo)
    return np.logspace(math.log10(lo), math.log10(hi), int(points_per_decade * decades) + 1)


def _roots_on_grid(fun: Any, w: np.ndarray, f: np.ndarray) -> list[float]:
    """Roots of a continuous fun bracketed by sign changes of its samples f on w."""
    out = [float(x) for x in w[f == 0]]
    for k in np.flatnonzero(f[:-1] * f[1:] < 0):
        out.append(
            float(brentq(fun, w[k], w[k + 1], xtol=1e-14 * w[k], rtol=4 * np.finfo(float).eps))
        )
    return sorted(out)


def margins(ss: StateSpace, *, points_per_decade: int = POINTS_PER_DECADE) -> Margins:
    """Gain, phase and delay margins of a SISO loop gain (unity negative feedback).

    Parameters
    ----------
    ss : StateSpace
        The loop gain L, e.g. from :func:`outer_loop_open`.
    points_per_decade : int
        Density of the log grid on which crossings are located.

    Returns
    -------
    Margins

    Notes
    -----
    Crossings are bracketed on a log grid (see :func:`frequency_grid`) and refined
    with :func:`scipy.optimize.brentq`: gain crossovers as roots of
    ln|L(jω)|, phase crossovers as roots of Im L(jω) with Re L < 0 (no phase
    unwrapping is needed). Two crossings closer than one grid step
    (10^(1/points_per_decade)) would cancel and be missed.
    """
    if (
        isinstance(points_per_decade, bool)
        or not isinstance(points_per_decade, int)
        or points_per_decade < 10
    ):
        raise ParameterError("points_per_decade", points_per_decade, "a whole number >= 10")
    if ss.B.shape[1] != 1 or ss.C.shape[0] != 1:
        raise ParameterError(
            "ss", f"{ss.C.shape[0]}x{ss.B.shape[1]} system", "a SISO system (one input, one output)"
        )
    w = frequency_grid(ss, points_per_decade)
    L = frequency_response(ss, w)
    with np.errstate(divide="ignore"):
        logmag = np.log(np.abs(L))

    def f_mag(x: float) -> float:
        return float(np.log(np.abs(frequency_response(ss, x))))

    def f_im(x: float) -> float:
        return float(frequency_response(ss, x).imag)

    wc = np.array(_roots_on_grid(f_mag, w, logmag))
    w180 = np.array(_roots_on_grid(f_im, w, L.imag))
    if w180.size:
        w180 = w180[frequency_response(ss, w180).real < 0]
    with np.errstate(divide="ignore"):
        gms = 1.0 / np.abs(frequency_response(ss, w180)) if w180.size else np.zeros(0)
    pms = (
        np.remainder(np.angle(frequency_response(ss, wc), deg=True), 360.0) - 180.0
        if wc.size
        else np.zeros(0)
    )

    n = ss.A.shape[0]
    d = float(ss.D[0, 0])
    Acl = ss.A - ss.B @ ss.C / (1.0 + d) if n else np.zeros((0, 0))
    stable = bool(n == 0 or np.linalg.eigvals(Acl).real.max() < 0)
    ol = np.linalg.eigvals(ss.A) if n else np.zeros(0)
    scale = max(1.0, float(np.abs(ol).max(initial=0.0)))
    unstable = int(np.count_nonzero(ol.real > 1e-10 * scale))

    if gms.size:
        with np.errstate(divide="ignore"):
            i = int(np.argmin(np.abs(np.log(gms))))
        gm, wpc = float(gms[i]), float(w180[i])
    else:
        gm, wpc = math.inf, math.nan
    if pms.size:
        j = int(np.argmin(np.abs(pms)))
        pm, wgc = float(pms[j]), float(wc[j])
        delays = np.radians(np.remainder(pms, 360.0)) / wc
        dm = float(delays.min()) if stable else 0.0
    else:
        pm, wgc, dm = math.inf, math.nan, (math.inf if stable else 0.0)
    with np.errstate(divide="ignore"):
        gm_db = 20.0 * math.log10(gm) if gm > 0 else -math.inf
    return Margins(
        gain_margin=gm,
        gain_margin_db=gm_db,
        phase_crossover=wpc,
        phase_margin=pm,
        gain_crossover=wgc,
        delay_margin=dm,
        phase_crossovers=tuple(float(x) for x in w180),
        gain_margins=tuple(float(x) for x in gms),
        gain_crossovers=tuple(float(x) for x in wc),
        phase_margins=tuple(float(x) for x in pms),
        closed_loop_stable=stable,
        open_loop_unstable_poles=unstable,
    )


def outer_loop_margins(
    setup: Setup | tuple[BicycleParams, Actuator],
    speed: float,
    *,
    kp: float,
    yaw_rate_gain: float = 0.0,
    inner_gain: float | None = None,
    plant: PlantKind = "dynamic",
    actuator: ActuatorKind = "motor",
) -> Margins:
    """:func:`margins` of :func:`outer_loop_open` (same parameters)."""
    return margins(
        outer_loop_open(
            setup,
            speed,
            kp=kp,
            yaw_rate_gain=yaw_rate_gain,
            inner_gain=inner_gain,
            plant=plant,
            actuator=actuator,
        )
    )


# --- closed-loop poles -----------------------------------------------------------------------


def _closed_loop_eigs(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Sorted eigenvalues (S, n) of A − B C/(1 + D) (unity negative feedback)."""
    Acl = A - B[:, :, None] * C[:, None, :] / (1.0 + D)[:, None, None]
    lam = np.linalg.eigvals(Acl).astype(complex)
    order = np.lexsort((lam.imag, lam.real), axis=-1)
    return np.take_along_axis(lam, order, axis=-1)


def closed_loop_poles(
    setup: Setup | tuple[BicycleParams, Actuator],
    speed: float,
    *,
    kp: Any,
    yaw_rate_gain: float = 0.0,
    inner_gain: float | None = None,
    plant: PlantKind = "dynamic",
    actuator: ActuatorKind = "motor",
) -> np.ndarray:
    """Closed-loop poles of the linearised heading loop for one or many outer gains.

    Parameters
    ----------
    setup : Setup or (BicycleParams, Actuator)
    speed : float [m/s]
    kp : float or array_like [rad/rad]
        K_p ≥ 0 (0 gives the open-loop poles: root-locus data).
    yaw_rate_gain : float [rad/(rad/s)]
    inner_gain : float [V/rad], optional
        Default :func:`~headingctl.control.inner.inner_gain_critical`.
    plant : {"dynamic", "kinematic"}
    actuator : {"motor", "ideal"}

    Returns
    -------
    ndarray of complex [rad/s], shape ``kp.shape + (n,)``
        Each row sorted by real then imaginary part; n = 6 (dynamic, motor),
        4 (kinematic, motor), 3 (dynamic, ideal) or 1 (kinematic, ideal).
    """
    p, a = _resolve(setup)
    v = _speeds(speed, plant)
    kp_a, kr_a = _gains(kp, yaw_rate_gain)
    if v.ndim or kr_a.ndim:
        raise ParameterError("speed/yaw_rate_gain", (speed, yaw_rate_gain), "scalars")
    ka = _inner_gain(a, inner_gain)
    k = kp_a.reshape(-1)
    S = k.size
    A, B, C, D, _ = _open_loop_arrays(
        p, a, np.full(S, float(v)), k, np.full(S, float(kr_a)), ka, plant, actuator
    )
    return _closed_loop_eigs(A, B, C, D).reshape(*kp_a.shape, -1)


def poles_vs_speed(
    setup: Setup | tuple[BicycleParams, Actuator],
    speeds: Any,
    *,
    kp: Any,
    yaw_rate_gain: Any = 0.0,
    inner_gain: float | None = None,
    plant: PlantKind = "dynamic",
    actuator: ActuatorKind = "motor",
) -> np.ndarray:
    """Closed-loop poles against speed, with gains fixed or scheduled per speed.

    Parameters
    ----------
    setup : Setup or (BicycleParams, Actuator)
    speeds : array_like [m/s]
    kp, yaw_rate_gain : float or array_like
        Scalars, or one value per speed (a gain schedule).
    inner_gain : float [V/rad], optional
    plant, actuator : str

    Returns
    -------
    ndarray of complex [rad/s], shape ``speeds.shape + (n,)``
        Rows sorted as in :func:`closed_loop_poles`.
    """
    p, a = _resolve(setup)
    v = _speeds(speeds, plant)
    kp_a, kr_a = _gains(kp, yaw_rate_gain)
    try:  # a gain schedule must match the speeds; a scalar applies to all
        kpb, krb = np.broadcast_to(kp_a, v.shape), np.broadcast_to(kr_a, v.shape)
    except ValueError:
        raise ParameterError(
            "kp/yaw_rate_gain",
            (kp_a.shape, kr_a.shape),
            f"scalars or one value per speed (shape {v.shape})",
        ) from None
    ka = _inner_gain(a, inner_gain)
    A, B, C, D, _ = _open_loop_arrays(
        p, a, v.reshape(-1), kpb.reshape(-1), krb.reshape(-1), ka, plant, actuator
    )
    return _closed_loop_eigs(A, B, C, D).reshape(*v.shape, -1)

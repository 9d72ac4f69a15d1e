"""Inner (steering-motor position) loop: gain rules on the full motor model.

With V = K_a (θ_m,ref − θ_m) on the motor of eq. (19), the inner loop's
characteristic polynomial is

    L J s³ + (L b + R J) s² + (R b + K_t K_b) s + K_t K_a = 0,        (I1)

written c₃ s³ + c₂ s² + c₁ s + k below (k = K_t K_a). Broken at the motor
voltage the loop gain is

    L_in(s) = k / (s (c₃ s² + c₂ s + c₁)),                            (I2)

and the closed inner loop is T_act(s) = θ_m/θ_m,ref = δ/δ_c = k / (I1)(s).
Everything here is exact on these polynomials: margins, crossover
frequencies and the −3 dB bandwidth are roots of low-order polynomials in
ω², not read off a frequency grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from .. import ranges
from ..errors import ParameterError
from ..params import Actuator
from ..ranges import Range

__all__ = [
    "SAMPLING_MULTIPLE",
    "InnerLoopReport",
    "inner_bandwidth",
    "inner_characteristic_polynomial",
    "inner_damping",
    "inner_gain_critical",
    "inner_gain_for",
    "inner_gain_stability_limit",
    "inner_loop_report",
    "sampled_inner_damping",
    "warn_inner_loop",
]


def inner_characteristic_polynomial(a: Actuator, inner_gain: float) -> np.ndarray:
    """Coefficients (highest power first) of the inner loop's characteristic polynomial."""
    R, L, kt, kb, J, b = (
        a.resistance,
        a.inductance,
        a.torque_constant,
        a.back_emf_constant,
        a.rotor_inertia,
        a.viscous_friction,
    )
    return np.array([L * J, L * b + R * J, R * b + kt * kb, kt * inner_gain])


def inner_gain_critical(a: Actuator) -> float:
    """The default inner gain K_a, V per rad of motor-angle error: critical damping.

    The rule: the largest K_a for which the inner loop (full motor model,
    with inductance) has only real poles — the breakaway point of its root
    locus between the poles at 0 and −1/τ_m. It is the fastest position loop
    that does not overshoot the steering command while unsaturated.

    Notes
    -----
    On the locus K_a(s) = −s (L J s² + (L b + R J) s + R b + K_t K_b) / K_t,
    the breakaway point solves dK_a/ds = 0:
    3 L J s² + 2 (L b + R J) s + (R b + K_t K_b) = 0, taking the root nearer
    zero. For the paper's motor s = −109.3 rad/s and K_a = 1.635 V/rad
    (5810 V per rad of front-wheel angle: any steering error above 0.2°
    saturates the 20 V drive).
    """
    c3, c2, c1, _ = inner_characteristic_polynomial(a, 0.0)
    disc = (2 * c2) ** 2 - 4 * (3 * c3) * c1
    if disc <= 0:
        # the locus has no breakaway point: the motor's own poles are (nearly) complex
        raise ParameterError(
            "inner_gain",
            "the default (critical damping)",
            "given for this motor: the default inner gain needs a real breakaway point of the "
            "inner loop's root locus, (L b + R J)^2 > 3 L J (R b + K_t K_b), and with "
            f"L = {a.inductance:g} H and J = {a.rotor_inertia:g} kg m^2 there is none (check "
            "the units of inductance and rotor inertia, or give the inner gain)",
        )
    s = (-2 * c2 + math.sqrt(disc)) / (2 * 3 * c3)  # the root nearer zero
    return -s * (c3 * s**2 + c2 * s + c1) / a.torque_constant


def inner_gain_stability_limit(a: Actuator) -> float:
    """The K_a above which the inner loop is unstable (Routh–Hurwitz on the cubic), V/rad.

    K_a,max = (L b + R J)(R b + K_t K_b) / (L J K_t).
    """
    c3, c2, c1, _ = inner_characteristic_polynomial(a, 0.0)
    return c2 * c1 / (c3 * a.torque_constant)


#: A digital controller should sample at least this many times faster than the inner
#: loop's bandwidth, ω_s = 2π f_s ≥ 20 ω_b: the zero-order hold delays the voltage by half a
#: sample on average, a phase lag of ω T/2 = π ω/ω_s, which at ω_b is then at most 9° — of
#: the 76° phase margin of the critical-damping inner loop. Below it, the simulations show
#: the lag: at 10 × the peak motor current is 10-20 % above the continuous loop's, at 3-5 ×
#: 50-100 % above, and the sampled inner loop rings (see :func:`sampled_inner_damping`).
SAMPLING_MULTIPLE = 20.0


def sampled_inner_damping(
    a: Actuator, inner_gain: float, sample_rate: float
) -> tuple[float, float]:
    """Spectral radius and damping of the inner loop sampled with a zero-order hold.

    The motor (states i, ω_m, θ_m) is discretised exactly over T = 1/f_s
    (:func:`scipy.signal.cont2discrete`, ``"zoh"``) and closed by the sampled
    proportional law V_k = K_a (θ_ref − θ_m,k).

    Parameters
    ----------
    a : Actuator
    inner_gain : float [V/rad]
    sample_rate : float [Hz]

    Returns
    -------
    (float, float)
        max |z| of the closed-loop poles (≥ 1: unstable when sampled), and the damping
        ratio of that pole, −ln|z| / √(ln²|z| + arg² z) (the damping of the continuous
        pole s = ln(z)/T it stands for).
    """
    from scipy.signal import cont2discrete

    from ..models.actuator import motor_ab

    A, B = motor_ab(
        a.resistance,
        a.inductance,
        a.torque_constant,
        a.back_emf_constant,
        a.rotor_inertia,
        a.viscous_friction,
    )
    C = np.array([[0.0, 0.0, 1.0]])
    phi, gam, *_ = cont2discrete(
        (A, B[:, None], C, np.zeros((1, 1))), 1.0 / sample_rate, method="zoh"
    )
    z = np.linalg.eigvals(phi - inner_gain * gam @ C)
    z0 = z[int(np.argmax(np.abs(z)))]
    r = float(abs(z0))
    if r == 0.0:
        return 0.0, 1.0
    lr = math.log(r)
    return r, float(-lr / math.hypot(lr, float(np.angle(z0))))


def warn_inner_loop(
    a: Actuator, inner_gain: float, *, step: float | None = None, sample_rate: float | None = None
) -> None:
    """Warn when the inner loop is unstable, under-sampled by a digital controller, or when
    a time step under-samples the motor's peaks. One line each.

    Parameters
    ----------
    a : Actuator
    inner_gain : float [V/rad]
    step : float [s], optional
        Output resolution; peaks of current and voltage are read at the grid
        points, so a step above half the mechanical time constant misses them.
    sample_rate : float [Hz], optional
        A digital controller's rate: warned when 2π f_s is below
        :data:`SAMPLING_MULTIPLE` × the inner loop's −3 dB bandwidth.
    """
    import warnings

    limit = inner_gain_stability_limit(a)
    if inner_gain >= limit:
        warnings.warn(
            f"inner gain {inner_gain:g} V/rad is at or above the inner loop's "
            f"stability limit {limit:.4g} V/rad: the steering motor will oscillate",
            UserWarning,
            stacklevel=2,
        )
    elif sample_rate is not None and math.isfinite(sample_rate) and sample_rate > 0:
        wb = _bandwidth_any(a, inner_gain)
        ws = 2 * math.pi * sample_rate
        if ws < SAMPLING_MULTIPLE * wb:
            r, zeta = sampled_inner_damping(a, inner_gain, sample_rate)
            fate = (
                f"the sampled inner loop is unstable (|z| = {r:.3g})"
                if r >= 1.0
                else f"the sampled inner loop's damping is {zeta:.2f} "
                f"(continuous: {inner_damping(a, inner_gain):.2f})"
            )
            warnings.warn(
                f"digital controller at {sample_rate:g} Hz is too slow for the inner loop: "
                f"ω_s = {ws:.4g} rad/s is below {SAMPLING_MULTIPLE:g} × its bandwidth "
                f"{wb:.4g} rad/s (sample at {SAMPLING_MULTIPLE * wb / (2 * math.pi):.4g} Hz "
                f"or more); the hold's half-sample delay costs "
                f"{math.degrees(math.pi * wb / ws):.0f}° of phase there, and {fate}: expect "
                "the motor voltage to chatter and the current to peak above the continuous "
                "loop's",
                UserWarning,
                stacklevel=2,
            )
    if step is not None and step > a.mechanical_time_constant / 2:
        warnings.warn(
            f"step {step:g} s exceeds half the motor's mechanical time constant "
            f"({a.mechanical_time_constant:.3g} s): peaks of current, voltage and "
            "steering rate are read at the grid points and may be missed",
            UserWarning,
            stacklevel=2,
        )


# --- inner-loop design to a damping or bandwidth target, and its report ---------------------


#: A damping target of the inner loop's dominant pole(s) (1: critical damping).
DAMPING = Range("-", gt=0.0, le=1.0, label="a damping ratio")
#: A −3 dB bandwidth target of the inner loop; the upper bound is the motor's own.
BANDWIDTH = Range("rad/s", gt=0.0, label="an inner-loop bandwidth")


def _dominant_damping(poles: np.ndarray) -> float:
    """Damping ratio −Re λ/|λ| of the rightmost pole(s): 1 for a stable real pole.

    No threshold separates "real" from "complex": at the breakaway point the
    double root splits into a pair with Im λ of order √eps·|λ|, whose damping
    1/√(1 + (Im/Re)²) is still 1 to rounding, so the function is continuous.
    """
    lam = poles[np.argmax(poles.real)]
    return float(-lam.real / abs(lam))


def inner_damping(a: Actuator, inner_gain: float) -> float:
    """Damping ratio of the dominant pole(s) of the closed inner loop (I1), dimensionless.

    Parameters
    ----------
    a : Actuator
    inner_gain : float [V/rad]
        K_a, volts per radian of motor-angle error.

    Returns
    -------
    float
        −Re λ/|λ| of the rightmost root of (I1): 1 while all poles are real
        (K_a ≤ :func:`inner_gain_critical`), then the damping of the complex
        pair, 0 at :func:`inner_gain_stability_limit`, negative beyond.
    """
    k = ranges.INNER_GAIN.check("inner_gain", inner_gain)
    return _dominant_damping(np.roots(inner_characteristic_polynomial(a, k)))


def _bandwidth_poly(a: Actuator, inner_gain: float) -> np.ndarray:
    """P(x) with |T_act(jω)|² = 1/2 ⇔ P(ω²) = 0, highest power first.

    |D(jω)|² = (k − c₂x)² + x (c₁ − c₃x)² with x = ω², D the cubic (I1), so
    |D|² − 2k² = c₃² x³ + (c₂² − 2c₁c₃) x² + (c₁² − 2k c₂) x − k².
    """
    c3, c2, c1, k = inner_characteristic_polynomial(a, inner_gain)
    return np.array([c3**2, c2**2 - 2 * c1 * c3, c1**2 - 2 * k * c2, -(k**2)])


def _smallest_positive_real_root(p: np.ndarray) -> float:
    """Smallest positive real root of a polynomial with p(0) < 0 ≤ p(∞) (one exists)."""
    r = np.roots(p)
    scale = np.max(np.abs(r))
    x = np.sort(r[(np.abs(r.imag) <= 1e-9 * scale) & (r.real > 0)].real)
    x0 = float(x[0])
    dp = np.polyder(p)
    for _ in range(2):  # Newton polish: the root is simple, np.roots is only backward stable
        d = np.polyval(dp, x0)
        if d != 0:
            x0 -= float(np.polyval(p, x0) / d)
    return x0


def _bandwidth_any(a: Actuator, inner_gain: float) -> float:
    """−3 dB frequency of k/D(jω) (rad/s), whether or not the loop is stable."""
    return math.sqrt(_smallest_positive_real_root(_bandwidth_poly(a, inner_gain)))


def inner_bandwidth(a: Actuator, inner_gain: float) -> float:
    """Closed-loop −3 dB (half-power) bandwidth of θ_m/θ_m,ref (= δ/δ_c), rad/s.

    Parameters
    ----------
    a : Actuator
    inner_gain : float [V/rad]

    Returns
    -------
    float [rad/s]
        The lowest ω with |T_act(jω)| = 1/√2 (−3.0103 dB; T_act(0) = 1);
        ``nan`` when the inner loop is not stable (K_a ≥
        :func:`inner_gain_stability_limit`). python-control's ``bandwidth``
        drops by exactly 3 dB unless given ``dbdrop=-3.0103``.

    Notes
    -----
    |T_act(jω)|² = 1/2 is the cubic P(ω²) = 0 of :func:`_bandwidth_poly`; as
    P(0) = −k² < 0 the bandwidth is the square root of its smallest positive
    root, found exactly rather than on a grid.
    """
    k = ranges.INNER_GAIN.check("inner_gain", inner_gain)
    if k >= inner_gain_stability_limit(a):
        return math.nan
    return _bandwidth_any(a, k)


def inner_gain_for(
    a: Actuator, *, damping: float | None = None, bandwidth: float | None = None
) -> float:
    """Inner gain K_a (V per rad of motor angle) meeting a damping or a bandwidth target.

    Parameters
    ----------
    a : Actuator
    damping : float, optional
        ζ ∈ (0, 1] of the dominant complex pair of the full cubic (I1) (with
        inductance). ζ = 1 gives :func:`inner_gain_critical` exactly.
    bandwidth : float [rad/s], optional
        Closed-loop −3 dB bandwidth of θ_m/θ_m,ref (see :func:`inner_bandwidth`).

    Exactly one target must be given.

    Returns
    -------
    float [V/rad]
        K_a in (0, :func:`inner_gain_stability_limit`). Multiply by the gear
        ratio N for volts per radian of front-wheel angle.

    Raises
    ------
    ParameterError
        No target or both; a target out of range, naming the reachable range:
        ζ ∉ (0, 1], a motor with no real breakaway point (no gain gives a
        dominant pair of a chosen damping), or a bandwidth at or beyond the
        one the stable range allows.

    Notes
    -----
    Both targets are solved with :func:`scipy.optimize.brentq` on a function
    that is strictly monotone in K_a over the bracket, so the root is unique:

    *Damping.* Let the roots of (I1) be σ ± jω and p, u = −σ, and
    s = c₂/c₃, q = c₁/c₃. Vieta gives 2σ + p = −s and σ² + ω² + 2σp = q, so

        ζ² = u² / (q − 2us + 4u²),   d(ζ²)/du ∝ u (q − u s).

    On [K_crit, K_max] the pair runs from the breakaway point u_b (the root
    of 3u² − 2su + q nearer zero) to u = 0, while the real root p moves
    monotonically left (no critical point of the locus lies left of it), so
    u = (s + p)/2 decreases with K_a. Since u_b < q/s (3u² − 2su + q is
    positive at 0 and q(3q/s² − 1) < 0 at q/s when s² > 3q, the condition
    for a breakaway point), ζ² increases with u there: ζ falls strictly
    from 1 at K_crit to 0 at K_max. The pair is dominant on this range
    (p = 2u − s < −s/3 < σ).

    *Bandwidth.* With P_k of :func:`_bandwidth_poly`, ∂P_k/∂k = −2 (c₂ x + k)
    < 0 for x, k > 0: raising the gain lowers P everywhere, so its smallest
    positive root — the bandwidth squared — strictly increases with K_a.
    The reachable set is (0, ω_b(K_max)) (open: K_max is marginally stable).
    A monotone function may still jump (a tangency of P_k); the result is
    checked against the target and a target inside a jump is refused.
    """
    if (damping is None) == (bandwidth is None):
        raise ParameterError(
            "damping/bandwidth",
            {"damping": damping, "bandwidth": bandwidth},
            "exactly one target: damping (0 < ζ <= 1) or bandwidth [rad/s]",
        )
    kmax = inner_gain_stability_limit(a)
    if damping is not None:
        damping = DAMPING.check("damping", damping)
        try:
            kc = inner_gain_critical(a)
        except ParameterError:
            raise ParameterError(
                "damping",
                damping,
                "unreachable for this motor: its inner-loop root locus has no real breakaway "
                "point ((L b + R J)^2 <= 3 L J (R b + K_t K_b)), so no gain places a dominant "
                "pair of a chosen damping; give a bandwidth or the inner gain instead",
            ) from None
        if damping == 1:
            return kc
        f = lambda k: inner_damping(a, k) - damping  # noqa: E731 - decreasing on [kc, kmax]
        if f(kc) <= 0:  # ζ within rounding of 1
            return kc
        return float(brentq(f, kc, kmax, xtol=1e-14 * kmax, rtol=4 * np.finfo(float).eps))
    wb = BANDWIDTH.check("bandwidth", bandwidth)
    wmax = _bandwidth_any(a, kmax)
    if wb >= wmax:  # beyond the -3 dB bandwidth the inner loop reaches while stable
        raise ParameterError(
            "bandwidth",
            wb,
            f"a finite number in (0, {wmax:.6g}) rad/s: the -3 dB bandwidth the inner loop "
            f"reaches while stable (K_a < {kmax:.6g} V/rad)",
        )
    g = lambda k: _bandwidth_any(a, k) - wb  # noqa: E731 - increasing in k
    # low-gain asymptote T ≈ k/(c₁ s + k): ω_b ≈ K_t K_a / c₁; start below it
    c1 = inner_characteristic_polynomial(a, 0.0)[2]
    lo = min(0.5 * wb * c1 / a.torque_constant, 0.5 * kmax)
    while g(lo) >= 0:
        lo *= 0.5
    k = float(brentq(g, lo, kmax, xtol=1e-14 * kmax, rtol=4 * np.finfo(float).eps))
    if not math.isclose(_bandwidth_any(a, k), wb, rel_tol=1e-8):
        raise ParameterError(
            "bandwidth",
            wb,
            f"a bandwidth the inner loop reaches: this motor's bandwidth jumps past "
            f"{wb:g} rad/s at K_a = {k:.6g} V/rad (reachable range (0, {wmax:.6g}) rad/s "
            "with a gap there)",
        )
    return k


@dataclass(frozen=True, slots=True, kw_only=True)
class InnerLoopReport:
    """Linear figures of the inner (motor-position) loop at one gain.

    Attributes
    ----------
    inner_gain : float [V/rad]
        K_a, volts per radian of motor-angle error.
    gain_per_wheel_angle : float [V/rad]
        K_a N, volts per radian of front-wheel-angle error.
    stable_range : tuple of float [V/rad]
        (0, K_a,max): the open interval of gains with a stable inner loop.
    stable : bool
    poles : tuple of complex [rad/s]
        Roots of (I1), sorted by real then imaginary part.
    damping : float [-]
        Of the dominant pole(s) (see :func:`inner_damping`).
    bandwidth : float [rad/s]
        −3 dB bandwidth of θ_m/θ_m,ref; ``nan`` when unstable.
    gain_margin : float [-]
        Factor by which K_a may grow before instability: K_a,max/K_a.
    gain_margin_db : float [dB]
    phase_margin : float [deg]
        180° + ∠L_in(jω_c) in (−180, 180]; at several gain crossovers the one
        of least magnitude (python-control's convention).
    gain_crossover : float [rad/s]
        ω_c, |L_in(jω_c)| = 1.
    phase_crossover : float [rad/s]
        ω_180 = √(c₁/c₃), where ∠L_in = −180°.
    """

    inner_gain: float
    gain_per_wheel_angle: float
    stable_range: tuple[float, float]
    stable: bool
    poles: tuple[complex, ...]
    damping: float
    bandwidth: float
    gain_margin: float
    gain_margin_db: float
    phase_margin: float
    gain_crossover: float
    phase_crossover: float


def inner_loop_report(a: Actuator, inner_gain: float) -> InnerLoopReport:
    """Poles, damping, bandwidth and margins of the inner loop broken at the motor voltage.

    Parameters
    ----------
    a : Actuator
    inner_gain : float [V/rad]

    Returns
    -------
    InnerLoopReport

    Notes
    -----
    With L_in(jω) = k / (−c₂ω² + jω (c₁ − c₃ω²)) from (I2):

    * the phase is −180° only where c₁ = c₃ω², so ω_180 = √(c₁/c₃) and
      |L_in(jω_180)| = k c₃/(c₂ c₁) = K_a/K_a,max: the gain margin is
      K_a,max/K_a exactly (the Routh–Hurwitz limit again);
    * |L_in| = 1 where c₃² x³ + (c₂² − 2c₁c₃) x² + c₁² x − k² = 0 (x = ω²),
      and there the phase margin is atan2(c₁ − c₃ω², c₂ ω).
    """
    k = ranges.INNER_GAIN.check("inner_gain", inner_gain)
    c3, c2, c1, kk = inner_characteristic_polynomial(a, k)
    kmax = inner_gain_stability_limit(a)
    roots = np.roots([c3, c2, c1, kk]).astype(complex)
    roots = roots[np.lexsort((roots.imag, roots.real))]
    stable = k < kmax
    gm = kmax / k
    r = np.roots([c3**2, c2**2 - 2 * c1 * c3, c1**2, -(kk**2)])
    x = np.sort(r[(np.abs(r.imag) <= 1e-9 * np.max(np.abs(r))) & (r.real > 0)].real)
    wc = np.sqrt(x)
    pm = np.degrees(np.arctan2(c1 - c3 * x, c2 * wc))
    i = int(np.argmin(np.abs(pm)))
    return InnerLoopReport(
        inner_gain=k,
        gain_per_wheel_angle=k * a.gear_ratio,
        stable_range=(0.0, float(kmax)),
        stable=bool(stable),
        poles=tuple(complex(z) for z in roots),
        damping=_dominant_damping(roots),
        bandwidth=_bandwidth_any(a, k) if stable else math.nan,
        gain_margin=float(gm),
        gain_margin_db=20 * math.log10(gm),
        phase_margin=float(pm[i]),
        gain_crossover=float(wc[i]),
        phase_crossover=math.sqrt(c1 / c3),
    )

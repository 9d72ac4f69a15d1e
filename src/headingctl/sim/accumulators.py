"""The step metrics, defined once: their accumulators and how they become figures.

A step metric is computed in two stages. An *accumulator* folds the samples of a run
into one number as they come (a peak, a count, the last sample outside the band …);
the *finalisation* turns a run's accumulators into its figures and its ``reason`` text.
:data:`ACCUMULATORS` describes every accumulator once — what it reads, over which
samples, and how it updates — and everything else is built from that description:

- :func:`evaluate` computes the accumulators of one recorded run with numpy (for
  :func:`~headingctl.analysis.metrics.step_metrics`);
- the batch engine's general kernel (:mod:`headingctl.sim.kernels`) and its generated
  fast path (:mod:`headingctl.sim.backends.fast`) compile their per-sample updates from it;
- :func:`finalise` turns accumulators, however computed, into the figures.

Signals
-------
An accumulator reads named signals of the output grid, sample by sample (k = 0 … n−1,
t_k = k h): ``fraction`` x = sign (θ − θ₀) / size, the heading as a fraction of the
reference's size in the step's direction (so a step ends at x_f = 1 in the ``target``
convention); ``error`` e = θ_ref − θ [rad]; ``heading`` θ [rad]; ``steering_angle``
δ [rad]; ``steering_rate`` [rad/s]; ``lateral_acceleration`` [m/s²]; ``motor_voltage``
[V]; ``motor_current`` [A]; ``friction_use_front_axle`` and ``friction_use_rear_axle``
|F_y| / (μ F_z) per axle [-] (1 is the grip limit); and the conditions ``outside_band``
(|x − x_f| > band), ``steering_limited`` and ``voltage_limited`` (the steering command,
the voltage at a limit) and ``grip_saturated`` (an axle at :data:`GRIP_SATURATED` of its
grip or more). The motor's signals exist only with the motor actuator
(:data:`MOTOR_SIGNALS`), the tires' only with a plant whose tires saturate, one with
``derivatives`` (:data:`GRIP_SIGNALS`; a linear tire's force has no limit); an
accumulator reading one of them keeps its initial value otherwise, and its figure is
NaN (None for one run).

Windows
-------
``all`` samples, the ``middle`` third [n // 3, 2 n // 3) or the ``tail`` [2 n // 3, n):
the instability and limit-cycle tests compare the last third of a run with the one
before it.

This module imports nothing of the rest of the package: it sits below the engines
(which compile it) and the analysis (which finalises with it).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Literal

import numpy as np

__all__ = [
    "ACCUMULATORS",
    "DIVERGED_TEXT",
    "DIVERGENCE_FACTOR",
    "GRIP_SATURATED",
    "GRIP_SIGNALS",
    "GROWING_TEXT",
    "GROWTH_FACTOR",
    "INDEX",
    "LIMIT_CYCLE_TEXT",
    "METRIC_NAMES",
    "MOTOR_SIGNALS",
    "NONFINITE_TEXT",
    "NOT_SETTLED_TEXT",
    "OSCILLATION_PREFIX",
    "RISE_LEVELS",
    "SIGNALS",
    "Accumulator",
    "evaluate",
    "finalise",
    "initial_row",
    "step_figures",
    "window",
]

#: A heading beyond this many step sizes counts as divergence.
DIVERGENCE_FACTOR = 10.0
#: Growth of the largest heading error from the middle to the last third of a run
#: (reference constant meanwhile) that counts as instability rather than a limit cycle.
GROWTH_FACTOR = 1.5

# The reason texts, formatted for one run by step_metrics and for many at once by the
# batch engine, through finalise below.
NONFINITE_TEXT = "diverged: a signal became non-finite"
DIVERGED_TEXT = f"diverged: the heading error exceeded {DIVERGENCE_FACTOR:g} × the reference's size"
GROWING_TEXT = (
    "unstable: the heading error grows over the last third of the run "
    "({:.3g} → {:.3g} of the step)"
)  # mid, last (of the step)
NOT_SETTLED_TEXT = (
    "not settled within the {:g} s horizon: final error {:.3g} % of the step "
    "(band {:g} %)"
)  # horizon [s], final error [%], band [%]
OSCILLATION_PREFIX = "sustained oscillation (limit cycle): "
LIMIT_CYCLE_TEXT = (
    "actuator limit cycle: the motor voltage keeps switching between its "
    "limits (at a limit {:.0%} of the last third of the run)"
)  # share

#: Signals an accumulator may read (see the module docstring), in the order the compiled
#: updates receive them.
SIGNALS = (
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
#: Signals only the motor actuator has.
MOTOR_SIGNALS = ("motor_voltage", "motor_current", "voltage_limited")
#: Signals only a plant with nonlinear ``derivatives`` (saturating tires) has.
GRIP_SIGNALS = ("friction_use_front_axle", "friction_use_rear_axle", "grip_saturated")
#: Friction use |F_y| / (μ F_z) from which an axle counts as at its grip (``grip_saturated``):
#: a saturating tire approaches its limit only asymptotically (the magic formula) or
#: reaches it at the slide angle (Fiala), so "at the limit" is a share of it.
GRIP_SATURATED = 0.99

Kind = Literal[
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
]
Window = Literal["all", "middle", "tail"]


@dataclass(frozen=True, slots=True)
class Accumulator:
    """One number folded from a run's samples.

    Attributes
    ----------
    name : str
        Its name (and column in the engines' accumulator rows, see :data:`INDEX`).
    kind : str
        How it updates, sample by sample (s: the signal, c: the condition ``where``):

        - ``peak``: the largest s (|s| if ``absolute``); NaN samples are skipped;
        - ``first_at_least``: the time the signal first reaches ``level`` × x_f,
          interpolated linearly between the samples either side (0 if the first sample
          does; −1 while it has not);
        - ``last_where``: the index of the last sample where c holds (−1: none);
        - ``value_at_last``: s at that sample;
        - ``value_after_last``: s at the sample after the last one (before the last
          sample) where c holds;
        - ``sign_changes``: how often the sign of s changes from one sample to the next
          (among the samples where c holds, if given);
        - ``count``: the samples where c holds (all samples if no condition);
        - ``trapezoid``: ∫ s dt (|s| if ``absolute``) by the trapezoid rule;
        - ``final``: s at the last sample;
        - ``nonfinite``: 1 if any of the signals in ``signal`` was ever NaN or infinite;
        - ``engine``: counted by the engine (the mode switches it resolved).
    signal : str or tuple of str, optional
    window : {"all", "middle", "tail"}
        The samples it reads.
    where : str, optional
        A condition signal: only the samples where it holds.
    level : {"low", "high"}, optional
        ``first_at_least``: which rise level to reach, a fraction of x_f given with the run
        (:data:`RISE_LEVELS` by default).
    absolute : bool
    step_only : bool
        Only for a reference that steps (its initial value otherwise).
    """

    name: str
    kind: Kind
    signal: str | tuple[str, ...] | None = None
    window: Window = "all"
    where: str | None = None
    level: Literal["low", "high"] | None = None
    absolute: bool = False
    step_only: bool = False

    @property
    def initial(self) -> float:
        """Its value before the first sample."""
        if self.kind == "peak" and not self.absolute:
            return -np.inf
        if self.kind in ("first_at_least", "last_where"):
            return -1.0
        return 0.0

    @property
    def signals(self) -> tuple[str, ...]:
        """Every signal it reads, its condition included."""
        s = (
            ()
            if self.signal is None
            else ((self.signal,) if isinstance(self.signal, str) else self.signal)
        )
        return s + ((self.where,) if self.where else ())


#: Rise levels: 10 % and 90 % of the step.
RISE_LEVELS: Mapping[str, float] = MappingProxyType({"low": 0.1, "high": 0.9})

#: Every accumulator of the step metrics, in the order of the engines' rows.
ACCUMULATORS: tuple[Accumulator, ...] = (
    Accumulator("rise_lo", "first_at_least", "fraction", level="low", step_only=True),
    Accumulator("rise_hi", "first_at_least", "fraction", level="high", step_only=True),
    Accumulator("peak_x", "peak", "fraction", step_only=True),
    Accumulator("last_out", "last_where", where="outside_band"),
    Accumulator("x_out", "value_at_last", "fraction", where="outside_band"),
    Accumulator("x_next", "value_after_last", "fraction", where="outside_band"),
    Accumulator("iae", "trapezoid", "error", absolute=True),
    Accumulator("max_e", "peak", "error", absolute=True),
    Accumulator("mid_max", "peak", "error", window="middle", absolute=True),
    Accumulator("last_max", "peak", "error", window="tail", absolute=True),
    Accumulator("crossings", "sign_changes", "error", window="tail"),
    Accumulator("peak_delta", "peak", "steering_angle", absolute=True),
    Accumulator("peak_rate", "peak", "steering_rate", absolute=True),
    Accumulator("peak_v", "peak", "motor_voltage", absolute=True),
    Accumulator("peak_i", "peak", "motor_current", absolute=True),
    Accumulator("peak_ay", "peak", "lateral_acceleration", absolute=True),
    Accumulator("peak_use_f", "peak", "friction_use_front_axle"),
    Accumulator("peak_use_r", "peak", "friction_use_rear_axle"),
    Accumulator("n_grip", "count", where="grip_saturated"),
    Accumulator("n_vlim", "count", where="voltage_limited"),
    Accumulator("n_slim", "count", where="steering_limited"),
    Accumulator("tail_lim", "count", window="tail", where="voltage_limited"),
    Accumulator("flips", "sign_changes", "motor_voltage", window="tail", where="voltage_limited"),
    Accumulator("e_final", "final", "error"),
    Accumulator("nonfinite", "nonfinite", ("heading", "steering_angle", "steering_rate")),
    Accumulator("switches", "engine"),
    Accumulator("tail_n", "count", window="tail"),
)

#: Column of each accumulator in an accumulator row.
INDEX = {a.name: k for k, a in enumerate(ACCUMULATORS)}


def _check(accs: tuple[Accumulator, ...]) -> None:
    """The description is well formed (checked once, at import)."""
    for a in accs:
        for s in a.signals:
            assert s in SIGNALS, (a.name, s)
        assert (a.level is not None) == (a.kind == "first_at_least"), a.name
        if a.kind in ("value_at_last", "value_after_last"):
            # they are read beside the index of the same condition's last sample
            assert any(b.kind == "last_where" and b.where == a.where for b in accs), a.name


_check(ACCUMULATORS)


def initial_row() -> np.ndarray:
    """An accumulator row before the first sample."""
    return np.array([a.initial for a in ACCUMULATORS])


def window(name: Window, npts: int) -> slice:
    """The samples of a window in a run of ``npts`` samples."""
    if name == "middle":
        return slice(npts // 3, 2 * npts // 3)
    if name == "tail":
        return slice(2 * npts // 3, npts)
    return slice(0, npts)


def _sign(x: np.ndarray) -> np.ndarray:
    """+1, −1 or 0 (NaN too: as the compiled updates' comparisons give)."""
    return np.where(x > 0, 1.0, np.where(x < 0, -1.0, 0.0))


def evaluate(
    signals: Mapping[str, np.ndarray],
    *,
    time: np.ndarray,
    xf: float,
    is_step: bool,
    switches: int = 0,
    names: tuple[str, ...] | None = None,
    levels: Mapping[str, float] = RISE_LEVELS,
) -> dict[str, float]:
    """The accumulators of one recorded run, from its signals (numpy).

    Parameters
    ----------
    signals : mapping of str to ndarray (n,)
        The signals the accumulators read (see the module docstring); the motor's may be
        missing, and then their accumulators keep their initial values.
    time : ndarray (n,) [s]
        The samples' times.
    xf : float
        Where the fraction ends for a step (the rise levels are fractions of it).
    is_step : bool
        The reference steps (else the step-only accumulators keep their initial values).
    switches : int
        The engine's count of mode switches.
    names : tuple of str, optional
        Only these accumulators (default: all).
    levels : mapping
        The rise levels as fractions of x_f (default :data:`RISE_LEVELS`).

    Returns
    -------
    dict of str to float
    """
    out: dict[str, float] = {}
    for a in ACCUMULATORS:
        if names is not None and a.name not in names:
            continue
        out[a.name] = a.initial
        if a.kind == "engine":
            out[a.name] = float(switches)
        if (
            a.kind == "engine"
            or (a.step_only and not is_step)
            or any(s not in signals for s in a.signals)
        ):
            continue
        n = time.size
        w = window(a.window, n)
        s = None
        if isinstance(a.signal, str):
            s = np.asarray(signals[a.signal], dtype=float)
            s = np.abs(s) if a.absolute else s
        c = None if a.where is None else np.asarray(signals[a.where], dtype=bool)
        if a.kind == "peak":
            out[a.name] = float(np.fmax.reduce(s[w], initial=a.initial))
        elif a.kind == "first_at_least":
            t = _first_at_least(time, s, levels[a.level] * xf)
            out[a.name] = a.initial if t is None else t
        elif a.kind == "last_where":
            idx = np.flatnonzero(c[w])
            out[a.name] = float(idx[-1] + w.start) if idx.size else a.initial
        elif a.kind == "value_at_last":
            idx = np.flatnonzero(c[w])
            out[a.name] = float(s[idx[-1] + w.start]) if idx.size else a.initial
        elif a.kind == "value_after_last":
            idx = np.flatnonzero(c[w][:-1])
            out[a.name] = float(s[idx[-1] + w.start + 1]) if idx.size else a.initial
        elif a.kind == "sign_changes":
            v = s[w] if c is None else s[w][c[w]]
            out[a.name] = float(np.count_nonzero(np.diff(_sign(v)) != 0))
        elif a.kind == "count":
            out[a.name] = float(w.stop - w.start if c is None else np.count_nonzero(c[w]))
        elif a.kind == "trapezoid":
            out[a.name] = float(np.trapezoid(s[w], time[w]))
        elif a.kind == "final":
            out[a.name] = float(s[-1])
        elif a.kind == "nonfinite":
            out[a.name] = float(not all(np.all(np.isfinite(signals[x])) for x in a.signal))
        else:  # pragma: no cover - _check
            raise AssertionError(a.kind)
    return out


def _first_at_least(t: np.ndarray, x: np.ndarray, level: float) -> float | None:
    """First instant x reaches ``level``, interpolated between samples (None: never)."""
    idx = np.flatnonzero(x >= level)
    if idx.size == 0:
        return None
    k = int(idx[0])
    if k == 0:
        return float(t[0])
    x0, x1 = x[k - 1], x[k]
    return float(t[k - 1] + (level - x0) / (x1 - x0) * (t[k] - t[k - 1]))


def step_figures(
    acc: Mapping[str, np.ndarray],
    *,
    h: float,
    xf: float,
    band: float,
    is_step: bool,
    time: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rise time, settling time and overshoot [%] per run.

    From the accumulators of the fraction x; NaN where a figure does not apply. The
    settling time is the instant the fraction last leaves the band, interpolated between
    the last sample outside and the next (0 if it never was outside). ``time``: the
    samples' times when they are not k h.
    """
    last_out = np.asarray(acc["last_out"]).astype(np.int64)
    never_out = last_out < 0
    e0 = np.abs(acc["x_out"] - xf) - band
    e1 = np.abs(acc["x_next"] - xf) - band
    with np.errstate(divide="ignore", invalid="ignore"):
        frac = e0 / (e0 - e1)
        if time is None:
            settling = np.where(never_out, 0.0, last_out * h + frac * h)
        else:
            k = np.clip(last_out, 0, time.size - 2)
            settling = np.where(never_out, time[0], time[k] + frac * (time[k + 1] - time[k]))
    n = np.shape(last_out)
    if is_step:
        lo, hi = np.asarray(acc["rise_lo"]), np.asarray(acc["rise_hi"])
        rise = np.where((lo >= 0) & (hi >= 0), hi - lo, np.nan)
        overshoot = np.maximum(0.0, acc["peak_x"] - xf) * 100.0
    else:
        rise = np.full(n, np.nan)
        overshoot = np.full(n, np.nan)
    return rise, settling, overshoot


def finalise(
    acc: Mapping[str, np.ndarray],
    *,
    npts: int,
    h: float,
    scale: float,
    band: float,
    xf: float,
    is_step: bool,
    ref_flat: bool,
    motor: bool,
    jumps: bool,
    grip: bool = False,
    time: np.ndarray | None = None,
    final_fraction: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """The step metrics of S runs from their accumulators.

    Parameters
    ----------
    acc : mapping of str to ndarray (S,)
        The accumulators (see :data:`ACCUMULATORS`).
    npts : int
        Samples per run (the grid's steps + 1).
    h : float [s]
        The grid's step.
    scale : float [rad]
        The reference's size: divergence and growth are judged against it.
    band : float
        Settling band as a fraction of the step.
    xf : float
        Where the fraction ends (see :func:`step_figures`).
    is_step, ref_flat : bool
        The reference steps; it is constant over the last two thirds (growth is judged
        only then).
    motor : bool
        The motor's signals exist (see :data:`MOTOR_SIGNALS`).
    jumps : bool
        The steering angle jumps, so its peak rate is not reported.
    grip : bool
        The tires' signals exist (see :data:`GRIP_SIGNALS`): a plant with ``derivatives``.
    time : ndarray, optional
        The samples' times when they are not k h.
    final_fraction : ndarray (S,), optional
        |x − x_f| at the last sample, for the not-settled text (default |e_final| / scale).

    Returns
    -------
    dict of str to ndarray (S,)
        Under the names of :class:`~headingctl.analysis.StepMetrics`' per-run fields, and
        ``switches``; NaN where a figure does not apply or the run is unstable.
    """
    A = {k: np.asarray(v) for k, v in acc.items()}
    S = A["max_e"].shape[0]
    nan = np.full(S, np.nan)
    unstable = A["nonfinite"] > 0
    diverged = ~unstable & (A["max_e"] > DIVERGENCE_FACTOR * scale)
    growing = np.zeros(S, bool)
    if npts >= 30 and ref_flat:
        growing = (A["last_max"] > GROWTH_FACTOR * A["mid_max"]) & (A["last_max"] > band * scale)
    growing &= ~unstable & ~diverged
    stable = ~(unstable | diverged | growing)
    rise, settling, overshoot = step_figures(A, h=h, xf=xf, band=band, is_step=is_step, time=time)
    nsteps = npts - 1
    out_at_end = A["last_out"].astype(np.int64) == nsteps
    settled = ~out_at_end
    oscillating = ~settled & (A["crossings"] >= 4) & (A["last_max"] > band * scale)
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = A["tail_lim"] / A["tail_n"]  # the share of the tail at a voltage limit
    chatter = (frac > 0.5) & (A["flips"] >= 4) if motor else np.zeros(S, bool)
    settled &= ~chatter
    final_pct = (np.abs(A["e_final"]) / scale if final_fraction is None else final_fraction) * 100
    horizon = nsteps * h if time is None else float(time[-1] - time[0])
    reason = _reasons(
        unstable,
        diverged,
        growing,
        out_at_end,
        oscillating,
        chatter,
        mid=A["mid_max"] / scale,
        last=A["last_max"] / scale,
        final=final_pct,
        frac=frac,
        horizon=horizon,
        band=band,
    )
    ok = stable
    good = ok & settled

    def when(mask: np.ndarray, x: np.ndarray) -> np.ndarray:
        return np.where(mask, x, np.nan)

    return {
        "rise_time": when(ok, rise),
        "settling_time": when(good, settling),
        "overshoot_percent": when(ok, overshoot),
        "steady_state_error": when(good, A["e_final"]),
        "peak_steering_angle": when(ok, A["peak_delta"]),
        "peak_steering_rate": nan.copy() if jumps else when(ok, A["peak_rate"]),
        "peak_voltage": when(ok, A["peak_v"]) if motor else nan.copy(),
        "voltage_saturated_fraction": when(ok, A["n_vlim"] / npts) if motor else nan.copy(),
        "steering_saturated_fraction": when(ok, A["n_slim"] / npts),
        "peak_current": when(ok, A["peak_i"]) if motor else nan.copy(),
        "peak_lateral_acceleration": when(ok, A["peak_ay"]),
        "peak_friction_use_front_axle": when(ok, A["peak_use_f"]) if grip else nan.copy(),
        "peak_friction_use_rear_axle": when(ok, A["peak_use_r"]) if grip else nan.copy(),
        "grip_saturated_fraction": when(ok, A["n_grip"] / npts) if grip else nan.copy(),
        "iae": when(ok, A["iae"]),
        "stable": stable,
        "settled": good,
        "reason": reason,
        "switches": A["switches"].astype(np.int64),
    }


#: The per-run figures :func:`finalise` returns, in order (the keys of
#: :class:`~headingctl.analysis.StepMetrics` that a batch computes, and ``switches``).
METRIC_NAMES = (
    "rise_time",
    "settling_time",
    "overshoot_percent",
    "steady_state_error",
    "peak_steering_angle",
    "peak_steering_rate",
    "peak_voltage",
    "voltage_saturated_fraction",
    "steering_saturated_fraction",
    "peak_current",
    "peak_lateral_acceleration",
    "peak_friction_use_front_axle",
    "peak_friction_use_rear_axle",
    "grip_saturated_fraction",
    "iae",
    "stable",
    "settled",
    "reason",
    "switches",
)
#: The figures of :data:`METRIC_NAMES` that are numbers (NaN where they do not apply).
FIGURE_NAMES = METRIC_NAMES[: METRIC_NAMES.index("iae") + 1]


def _reasons(
    unstable: np.ndarray,
    diverged: np.ndarray,
    growing: np.ndarray,
    out_at_end: np.ndarray,
    oscillating: np.ndarray,
    chatter: np.ndarray,
    *,
    mid: np.ndarray,
    last: np.ndarray,
    final: np.ndarray,
    frac: np.ndarray,
    horizon: float,
    band: float,
) -> np.ndarray:
    """The ``reason`` texts, per run.

    Built a kind at a time (a sweep may have tens of thousands of unsettled runs): the
    first of diverged, growing and not settled that holds, an oscillation or an actuator
    limit cycle said before it, "" for a run that settled.
    """
    out = np.full(unstable.shape, "", dtype=object)
    div = diverged & ~unstable
    grow = growing & ~unstable & ~diverged
    rest = ~(unstable | diverged | growing)
    out[unstable] = NONFINITE_TEXT
    out[div] = DIVERGED_TEXT
    out[grow] = [
        GROWING_TEXT.format(a, b)
        for a, b in zip(mid[grow].tolist(), last[grow].tolist(), strict=True)
    ]
    late = rest & out_at_end
    # the final error is the one field that differs between runs: the template's other
    # fields are formatted once, and each text is one f-string (a third of str.format's
    # time; the same characters, as format(x, ".3g") is what both call)
    pre, post = NOT_SETTLED_TEXT.split("{:.3g}")
    pre, post = pre.format(horizon), post.format(band * 100)
    out[late] = [f"{pre}{f:.3g}{post}" for f in final[late].tolist()]
    osc = late & oscillating
    out[osc] = OSCILLATION_PREFIX + out[osc]
    lc = rest & chatter
    out[lc] = [
        LIMIT_CYCLE_TEXT.format(f) + ("; " + t if t else "")
        for f, t in zip(frac[lc].tolist(), out[lc].tolist(), strict=True)
    ]
    return out

"""The fast backend: a kernel compiled for the family, for step references and the motor.

For a constant reference the augmented state reduces to u = (plant and actuator states,
1): the reference folds into the constant column. Within a mode a step is then
u⁺ = Φ u with Φ the top of the mode's ladder, and that product is the hot loop.

Layout: a thread advances :data:`GROUP` scenarios (lanes) together. Everything a lane
carries from step to step — its state, its step matrix, channel weights, output rows and
metric accumulators — is a row of one workspace ``X``, lane-minor (``X[row * G + lane]``),
so each step is a loop over the lanes whose body has no branch: LLVM's loop vectoriser
turns it into vector instructions, a group's lanes in one register. All rows live in the
one array at offsets that are constants of the compiled code, which is what lets LLVM
prove that the lanes' loads and stores do not overlap.

How it is compiled: :func:`_kernel` makes, for a family (state and channel counts, where
heading, motor angle, speed and current sit in u, which entries the lateral-acceleration
row has), a numba function whose closure holds those numbers; the helpers it calls are
compiled once for them (:func:`~headingctl.sim.kernels.specialised`), so every loop over
states, channels, lanes and rows has constant bounds and offsets, which LLVM unrolls and
folds. No source is written: what the kernel computes is the code below.

A step's update and its metrics are separate lane loops (one loop with both needs more
registers than the machine has). The state is kept in :data:`BLOCK` sets: a step reads
one set and writes the next, whatever the mode, so a lane that changes mode still has its
old state. In the bulk of a run a pass takes ``BLOCK`` steps and then updates the
metrics of its samples in one lane loop, so each accumulator is loaded and stored once
per pass.

Whenever a lane's mode changes during a step, that lane's step is redone by the engine's
:func:`~headingctl.sim.kernels._advance` (bisection of the switching instant on the
ladder), so the result is the general kernel's, to rounding.

The metrics: each accumulator of :data:`~headingctl.sim.accumulators.ACCUMULATORS` is
lowered by its kind (see :func:`_lowering`): peaks, the band's last exit, the error's sign
changes and the error integral are updated per sample in the lane loops (as selects);
the rise crossings are found after a pass, for the lanes whose peak crossed a level; the
counts that depend on the mode alone (samples at a limit, voltage flips) are added once
per mode a lane visits; non-finite values are read off the final state (they propagate
through the linear steps). An accumulator it cannot lower makes the backend decline the
family (:meth:`FastBackend.supports`), and the general kernel runs it. The tires'
accumulators (those reading :data:`~headingctl.sim.accumulators.GRIP_SIGNALS`) keep their
initial values: the piecewise-linear plants it runs have no grip limit.

A ladder costs a few microseconds, and every lane builds one for each mode it visits.
The modes in which the gains do not act (every channel that drives the loop at a limit:
the motor at full voltage) have the same mode matrix in every scenario of a gain sweep
with the same vehicle and motor; a call keeps their ladders in a table that every lane
with the same matrix reads (see :func:`_lad`).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import pickle
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import fields
from pathlib import Path
from typing import Any, NamedTuple

import numba as nb
import numpy as np
from numba.core import types
from numba.extending import overload

from ...control.loop import LoopModel
from ...params import LoopParams
from .. import kernels as bk
from ..accumulators import ACCUMULATORS, GRIP_SIGNALS, INDEX, Accumulator
from ..kernels import (
    _advance,
    ladder_into,
    ladder_slot,
    mode_code,
    specialised,
)
from ..stepping import LADDER_DEPTH, MAX_SWITCHES_PER_STEP
from . import (
    BackendPendingError,
    BackendUnavailableError,
    Family,
    Job,
    Piece,
    llvm,
    pipelined,
    tapered,
)
from .llvm import aligned_frame, select

__all__ = ["BLOCK", "GROUP", "TABLE", "FastBackend", "FastConfig", "call_args", "family_of"]

#: Scenarios advanced together (a group): one 256-bit register of float64 per quantity.
GROUP = 4
#: Steps per pass in the bulk of a run, and sets of the state.
BLOCK = 2
#: Entries of a call's table of shared ladders (an even power of two; about 8 kB each at
#: 7 states).
TABLE = 512

# the lane loops and their helpers: contract only, so products fuse into FMAs (each rounds
# once instead of twice) while NaN and inf semantics stay and a diverging run is still
# caught; error_model "numpy" because the selects evaluate both arms, and a discarded arm
# may divide by zero
_JIT_ALLOC = dict(nogil=True, fastmath={"contract"}, error_model="numpy")
# Only _run allocates (the call's work space); every helper below it allocates nothing and
# counts no references (see kernels._NO_RC). None of them may return an array to _run: it
# would release a reference that was never taken.
_JIT_NO_RC = dict(_JIT_ALLOC, _nrt=False)


class FastConfig(NamedTuple):
    """The fast kernel's settings for a call (besides the metrics' :class:`MetricRun`)."""

    J: int  #: ladder depth
    max_events: int  #: switches resolved per step
    r0: float  #: the constant reference [rad]
    share: bool  #: share the ladders of the modes the gains do not act in
    table: int  #: entries of the table of shared ladders (an even power of two)


# ---------------------------------------------------------------------------------------
# Lowering of the accumulators' description.
#
# The kernel's signals, per sample of a lane: 0 the fraction x, 1 the error e, 2 the motor
# angle, 3 the motor speed (the steering angle and rate are these times 1/N, N > 0: their
# peaks are taken on the motor's and scaled once at the end), 4 the lateral acceleration,
# 5 the voltage (the last channel), 6 the current.
_FSIG = {
    "fraction": 0,
    "error": 1,
    "steering_angle": 2,
    "steering_rate": 3,
    "lateral_acceleration": 4,
    "motor_voltage": 5,
    "motor_current": 6,
}
_NFSIG = 7
_SCALED = ("steering_angle", "steering_rate")
# what a non-finite check reads off the final state: heading, motor angle, motor speed
_STATE = {"heading": 0, "steering_angle": 1, "steering_rate": 2}
# the conditions fixed by the mode: rows SL (steering command at a limit), VL (voltage)
_MODE_FLAG = {"steering_limited": 0, "voltage_limited": 1}
_WINDOW = {"all": 0, "middle": 1, "tail": 2}
# The bulk of a run is three phases, A = [1, k1), B = [k1, k2), C = [k2 + 1, n - 1) (in
# samples k of n; k1 = n // 3, k2 = 2 n // 3); the samples between them (k = 0, k2, the
# last) and what is left over a phase's passes are taken one at a time with every
# condition evaluated (phase 0). Over a bulk phase every window is in or out whatever n:
# A is before the middle third, B is it, C is in the last third after its first sample.
_PHASES_IN = {"all": (1, 2, 3), "middle": (2,), "tail": (3,)}


def _lowering(accs: tuple[Accumulator, ...]) -> tuple[dict[str, Any], list[str]]:
    """The kernel's tables for the description, and what it cannot lower (why not)."""
    t: dict[str, list[tuple[int, ...]]] = {
        k: [] for k in ("PK", "FI", "LW", "VA", "VN", "SC", "TR", "FN", "MC", "NC", "MS", "NF")
    }
    merge: list[tuple[int, int]] = []
    missing: list[str] = []
    rows = len(accs)  # the accumulators' own rows come first, at their columns
    extra: dict[str, int] = {}

    def new_rows(key: str, count: int) -> int:
        nonlocal rows
        extra[key] = rows
        rows += count
        return extra[key]

    peak_x = [
        i
        for i, a in enumerate(accs)
        if a.kind == "peak" and a.signal == "fraction" and not a.absolute and a.window == "all"
    ]
    last_of = {a.where: i for i, a in enumerate(accs) if a.kind == "last_where"}
    for i, a in enumerate(accs):
        sig = _FSIG.get(a.signal) if isinstance(a.signal, str) else None
        win = _WINDOW[a.window]
        if any(s in GRIP_SIGNALS for s in a.signals):
            # the tires' figures: only a plant with derivatives has them, and the backend
            # runs piecewise-linear plants only (supports): they keep their initial values
            continue
        if a.kind == "peak" and sig is not None:
            t["PK"].append(
                (i, sig, int(a.absolute), win, int(a.step_only), int(a.signal in _SCALED))
            )
        elif a.kind == "first_at_least" and a.signal == "fraction" and peak_x and a.window == "all":
            # found after a pass from the peak of x (see _rise)
            t["FI"].append((i, {"low": 0, "high": 1}[a.level], new_rows(a.name, 2)))
        elif a.kind == "last_where" and a.where == "outside_band" and a.window == "all":
            t["LW"].append((i,))
        elif (
            a.kind == "value_at_last"
            and a.where == "outside_band"
            and sig is not None
            and a.signal not in _SCALED
            and a.window == "all"
        ):
            t["VA"].append((i, sig))
        elif (
            a.kind == "value_after_last"
            and a.where == "outside_band"
            and sig is not None
            and a.signal not in _SCALED
            and a.window == "all"
        ):
            t["VN"].append((i, sig, last_of[a.where]))
        elif (
            a.kind == "sign_changes"
            and a.where is None
            and sig is not None
            and a.signal not in _SCALED
            and a.window in ("all", "tail")
        ):
            t["SC"].append((i, sig, win))
        elif (
            a.kind == "sign_changes"
            and a.where == "voltage_limited"
            and a.signal == "motor_voltage"
        ):
            # at the limit the voltage's sign is the mode's: counted per visit (see _close)
            t["MS"].append((i, win, new_rows(a.name, 2)))
        elif (
            a.kind == "trapezoid"
            and sig is not None
            and a.signal not in _SCALED
            and a.window == "all"
        ):
            t["TR"].append((i, sig, int(a.absolute), new_rows(a.name, 2)))
        elif a.kind == "final" and sig is not None and a.signal not in _SCALED:
            t["FN"].append((i, sig))
        elif a.kind == "count" and a.where in _MODE_FLAG:
            t["MC"].append((i, _MODE_FLAG[a.where], win))
        elif a.kind == "count" and a.where is None:
            t["NC"].append((i, win))
        elif a.kind == "nonfinite" and all(s in _STATE for s in a.signal):
            t["NF"] += [(i, _STATE[s]) for s in a.signal]
        elif a.kind == "engine":
            pass
        else:
            missing.append(f"the accumulator {a.name!r} ({a.kind} of {a.signals})")
    # A peak of |s| over all samples need not be updated in a phase that a windowed peak of
    # the same |s| covers: it is their maximum at the end (a maximum is exact, and its
    # selects skip a NaN the same way in either order).
    pk_in = np.zeros((4, max(1, len(t["PK"]))), dtype=np.int64)
    for p, (i, sig, ab, win, _, _) in enumerate(t["PK"]):
        pk_in[0, p] = 1
        for ph in _PHASES_IN[accs[i].window]:
            covered = [
                j
                for j, s2, ab2, w2, _, _ in t["PK"]
                if (s2, ab2) == (sig, ab) and w2 != 0 and ph in _PHASES_IN[accs[j].window]
            ]
            if win == 0 and covered:
                merge += [(i, j) for j in covered if (i, j) not in merge]
            else:
                pk_in[ph, p] = 1
    # the previous sample's signal is kept where a sign change reads it: the fraction
    # always (the rise crossings read it); a signal whose changes are counted over the
    # tail only in phase C (the sample k2, taken alone, sets it for C's first)
    prev_in = np.zeros((4, _NFSIG), dtype=np.int64)
    prev_in[:, 0] = 1
    sc_in = np.zeros((4, max(1, len(t["SC"]))), dtype=np.int64)
    for q, (_, sig, win) in enumerate(t["SC"]):
        prev_in[0, sig] = sc_in[0, q] = 1
        for ph in (1, 2, 3) if win == 0 else (3,):
            prev_in[ph, sig] = sc_in[ph, q] = 1
    singles = {k: new_rows(k, 1) for k in ("KS", "XQ", "RT", "NR", "CH", "VL", "SL")}
    prev0 = new_rows("PREV", _NFSIG)
    tables = {
        k: np.array(v, dtype=np.int64).reshape(len(v), -1)
        if v
        else np.zeros((0, 4), dtype=np.int64)
        for k, v in t.items()
    }
    tables.update(
        PK_IN=pk_in,
        SC_IN=sc_in,
        MERGE=np.array(merge, dtype=np.int64).reshape(-1, 2),
        PREV_IN=prev_in,
        PX=peak_x[0] if peak_x else -1,
        PREV=prev0,
        FAMILY_ROW=rows,
        SWITCHES=INDEX.get("switches", -1),
        **singles,
    )
    return tables, missing


_T, _UNSUPPORTED = _lowering(ACCUMULATORS)
_PK, _PK_IN, _MERGE = _T["PK"], _T["PK_IN"], _T["MERGE"]
_FI, _LW, _VA, _VN, _SC, _TR, _FN = (_T[k] for k in ("FI", "LW", "VA", "VN", "SC", "TR", "FN"))
_MC, _NC, _MS, _NF, _PREV_IN, _SC_IN = (_T[k] for k in ("MC", "NC", "MS", "NF", "PREV_IN", "SC_IN"))
_PX, _R_PREV, _SW = _T["PX"], _T["PREV"], _T["SWITCHES"]
_R_KS, _R_XQ, _R_RT, _R_NR, _R_CH, _R_VL, _R_SL = (
    _T[k] for k in ("KS", "XQ", "RT", "NR", "CH", "VL", "SL")
)
_R_FAMILY = _T["FAMILY_ROW"]

_NACC = len(ACCUMULATORS)
_INITIAL = bk._INITIAL
_STEP_ONLY = np.array([i for i, a in enumerate(ACCUMULATORS) if a.step_only], dtype=np.int64)


class _Rows(NamedTuple):
    """The first rows of the family's quantities in X, after the metrics' (see _frows)."""

    P: int  #: the step matrix, NX x N
    WP: int  #: the channels one step ahead, K x N
    L: int  #: the channels' limits, K
    LO: int  #: the intervals in which each channel keeps the mode, K and K
    HI: int
    O: int  #: the lateral acceleration's output row over (u, q), N + K
    U: int  #: the state sets, BLOCK x NX
    QV: int  #: the channel sets, BLOCK x K
    DC: int  #: the mode's digits, K
    END: int  #: the row count


@specialised(**_JIT_NO_RC)
def _frows(NX, K):  # pragma: no cover - compiled
    """The rows of a family with NX states (N = NX + 1 with the constant) and K channels."""
    N = NX + 1
    P = _R_FAMILY
    WP = P + NX * N
    L = WP + K * N
    LO = L + K
    HI = LO + K
    O = HI + K
    U = O + N + K
    QV = U + NX * BLOCK
    DC = QV + K * BLOCK
    return _Rows(P=P, WP=WP, L=L, LO=LO, HI=HI, O=O, U=U, QV=QV, DC=DC, END=DC + K)


# ---- sums as balanced trees (the step's chain of dependent operations is log2(N) long)
def _tdot(X, prow, urow, g, G, NX, lo, hi):  # pragma: no cover - resolved by numba
    """Σ_{c in [lo, hi)} X[prow + c] u_c for lane g (u_NX = 1: the constant column)."""
    raise NotImplementedError("compiled only")


@overload(_tdot, prefer_literal=True, jit_options=_JIT_NO_RC)
def _ol_tdot(X, prow, urow, g, G, NX, lo, hi):  # type: ignore[no-untyped-def]
    LO, HI, NXV = lo.literal_value, hi.literal_value, NX.literal_value
    if HI - LO == 1:
        if LO == NXV:
            return lambda X, prow, urow, g, G, NX, lo, hi: X[(prow + LO) * G + g]
        return lambda X, prow, urow, g, G, NX, lo, hi: (
            X[(prow + LO) * G + g] * X[(urow + LO) * G + g]
        )
    half = 1
    while 2 * half < HI - LO:
        half *= 2
    MID = LO + half  # the left part is the largest power of two: pairs, then pairs of pairs

    def node(X, prow, urow, g, G, NX, lo, hi):
        return _tdot(X, prow, urow, g, G, NX, LO, MID) + _tdot(X, prow, urow, g, G, NX, MID, HI)

    return node


@specialised(**_JIT_NO_RC)
def _ay(X, g, t, NX, K, G, AYM):  # pragma: no cover - compiled
    """Lane g's lateral acceleration at state set t: the output row's entries in the mask
    AYM over (u, 1, q) (those zero in every scenario are left out: they add exactly 0)."""
    R = _frows(NX, K)
    N = NX + 1
    s = 0.0
    first = True
    for i in range(N + K):
        if (AYM >> i) & 1:
            if i < NX:
                term = X[(R.O + i) * G + g] * X[(R.U + t * NX + i) * G + g]
            elif i == NX:
                term = X[(R.O + i) * G + g]
            else:
                term = X[(R.O + i) * G + g] * X[(R.QV + t * K + i - N) * G + g]
            s = term if first else s + term
            first = False
    return s


@specialised(**_JIT_NO_RC)
def _signals(X, g, t, NX, K, G, TH, TM, OM, CU, AYM, xscale, r0):  # pragma: no cover
    """Lane g's signals at state set t (see _FSIG)."""
    R = _frows(NX, K)
    u = R.U + t * NX
    th = X[(u + TH) * G + g]
    return (
        th * xscale,
        r0 - th,
        X[(u + TM) * G + g],
        X[(u + OM) * G + g],
        _ay(X, g, t, NX, K, G, AYM),
        X[(R.QV + t * K + K - 1) * G + g],
        X[(u + CU) * G + g],
    )


@specialised(**_JIT_NO_RC)
def _on(window, step_only, f):  # pragma: no cover - compiled
    """A sample taken alone is in the window (f: its flags, see _step)."""
    if step_only and not f[0]:
        return False
    return True if window == 0 else (f[3] if window == 1 else f[4])


@specialised(**_JIT_NO_RC)
def _sgn(x):  # pragma: no cover - compiled
    return select(x > 0.0, 1.0, select(x < 0.0, -1.0, 0.0))


@specialised(**_JIT_NO_RC)
def _metrics(X, PH, M, NX, K, G, TH, TM, OM, CU, AYM, kf, run, r0, f):  # pragma: no cover
    """The metrics of samples kf … kf + M − 1 (state sets 0 … M − 1) of every lane.

    ``PH``: the phase (0: every condition evaluated from the flags ``f``; 1-3: the bulk
    phases, whose conditions are constants). Returns the lanes whose peak of x reached
    the next rise level (bulk phases).
    """
    xscale, xf, band = run.xscale, run.xf, run.band
    nev = 0
    for g in range(G):
        if PH != 0:
            X[_R_XQ * G + g] = X[_R_PREV * G + g]  # the sample before the pass's first
        for t in range(M):
            kt = kf + t
            km1 = kt - 1.0
            sg = _signals(X, g, t, NX, K, G, TH, TM, OM, CU, AYM, xscale, r0)
            x = sg[0]
            for p in range(_PK.shape[0]):
                if _PK_IN[PH, p]:
                    r = _PK[p, 0] * G + g
                    v = abs(sg[_PK[p, 1]]) if _PK[p, 2] else sg[_PK[p, 1]]
                    old = X[r]
                    new = select(v > old, v, old)
                    if PH == 0:
                        new = select(_on(_PK[p, 3], _PK[p, 4], f), new, old)
                    X[r] = new
            for q in range(_TR.shape[0]):
                v = abs(sg[_TR[q, 1]]) if _TR[q, 2] else sg[_TR[q, 1]]
                X[_TR[q, 0] * G + g] += v  # h (Σ − (first + last) / 2) at the end
                if PH == 0:
                    r = _TR[q, 3] * G + g
                    X[r] = select(f[1], v, X[r])
                    X[r + G] = select(f[6], v, X[r + G])
            if PH == 0:
                # the rise crossings, as the general kernel records them (the time's step
                # k − 1 and the samples either side; interpolated at the end)
                xp = X[_R_PREV * G + g]
                for q in range(_FI.shape[0]):
                    r = _FI[q, 0] * G + g
                    lev = (run.lo if _FI[q, 1] == 0 else run.hi) * xf
                    hit = (X[r] < 0.0) & (x >= lev)
                    on = f[0] & f[2]
                    rx = _FI[q, 2] * G + g
                    X[rx] = select(on, select(hit, x, X[rx]), X[rx])
                    X[rx + G] = select(on, select(hit, xp, X[rx + G]), X[rx + G])
                    X[r] = select(on, select(hit, km1, X[r]), X[r])
                    X[r] = select(f[0] & f[1], select((X[r] < 0.0) & (x >= lev), 0.0, X[r]), X[r])
            for q in range(_VN.shape[0]):  # before the last exit moves to this sample
                r = _VN[q, 0] * G + g
                new = select(X[_VN[q, 2] * G + g] == km1, sg[_VN[q, 1]], X[r])
                X[r] = select(f[2], new, X[r]) if PH == 0 else new
            out = abs(x - xf) > band
            for q in range(_LW.shape[0]):
                r = _LW[q, 0] * G + g
                X[r] = select(out, kt, X[r])
            for q in range(_VA.shape[0]):
                r = _VA[q, 0] * G + g
                X[r] = select(out, sg[_VA[q, 1]], X[r])
            for q in range(_SC.shape[0]):
                if _SC_IN[PH, q]:
                    s = _SC[q, 1]
                    ch = select(_sgn(sg[s]) != _sgn(X[(_R_PREV + s) * G + g]), 1.0, 0.0)
                    if PH == 0:  # a pair of samples in the window
                        ch = select(f[2] if _SC[q, 2] == 0 else f[5], ch, 0.0)
                    X[_SC[q, 0] * G + g] += ch
            if PH == 0:
                for q in range(_FN.shape[0]):
                    r = _FN[q, 0] * G + g
                    X[r] = select(f[6], sg[_FN[q, 1]], X[r])
            for s in range(_NFSIG):
                if _PREV_IN[PH, s]:
                    X[(_R_PREV + s) * G + g] = sg[s]
        if PH != 0 and _PX >= 0:
            nev += 1 if X[_PX * G + g] >= X[_R_RT * G + g] else 0
    return nev


@specialised(**_JIT_NO_RC)
def _next_level(X, l, G, lox, hix):  # pragma: no cover - compiled
    """The lowest rise level lane l has not recorded (inf once all are)."""
    lev = np.inf
    for q in range(_FI.shape[0]):
        if X[_FI[q, 0] * G + l] < 0.0:
            lev = min(lev, lox if _FI[q, 1] == 0 else hix)
    return lev


@specialised(**_JIT_NO_RC)
def _rise(X, l, km1, M, NX, K, G, TH, lox, hix, xscale):  # pragma: no cover - compiled
    """Record lane l's rise crossings at a pass's M samples (state sets 0 … M − 1).

    A lane first reaches a level at the sample where its peak of x first does: the pass
    counted the lanes whose peak reached the lowest level they had not recorded, and
    this finds the samples, as the per-sample update records them (step k − 1, and the
    samples either side).
    """
    R = _frows(NX, K)
    prev = X[_R_XQ * G + l]
    for t in range(M):
        x = X[(R.U + t * NX + TH) * G + l] * xscale  # the pass's x, as it computed it
        for q in range(_FI.shape[0]):
            r = _FI[q, 0] * G + l
            lev = lox if _FI[q, 1] == 0 else hix
            if X[r] < 0.0 and x >= lev:
                X[r] = km1 + t
                X[_FI[q, 2] * G + l] = x
                X[(_FI[q, 2] + 1) * G + l] = prev
        prev = x
    X[_R_RT * G + l] = _next_level(X, l, G, lox, hix)


@specialised(**_JIT_NO_RC)
def _close(X, l, k, k1, k2, NX, K, G):  # pragma: no cover - compiled
    """Add lane l's samples ks … k (floats), all in its current mode, to the counts that
    the mode decides: samples at a limit, and the voltage's sign changes at its limit
    (its sign is the mode's; it can change only at the visit's first sample)."""
    R = _frows(NX, K)
    ks = X[_R_KS * G + l]
    for q in range(_MC.shape[0]):
        flag = X[(_R_SL if _MC[q, 1] == 0 else _R_VL) * G + l]
        w = _MC[q, 2]
        lo = ks if w == 0 else max(ks, k1 if w == 1 else k2)
        hi = min(k, k2 - 1.0) if w == 1 else k
        n = hi - lo + 1.0
        if n > 0.0:
            X[_MC[q, 0] * G + l] += flag * n
    vl = X[_R_VL * G + l]
    for q in range(_MS.shape[0]):
        w = _MS[q, 1]
        lo = ks if w == 0 else max(ks, k1 if w == 1 else k2)
        hi = min(k, k2 - 1.0) if w == 1 else k
        if vl > 0.0 and hi - lo + 1.0 > 0.0:
            r = _MS[q, 2] * G + l
            vs = 1.0 if X[(R.DC + K - 1) * G + l] == 2.0 else -1.0
            if X[r + G] > 0.0 and vs != X[r]:
                X[_MS[q, 0] * G + l] += 1.0
            X[r] = vs
            X[r + G] = 1.0
    X[_R_KS * G + l] = k + 1.0


@specialised(**_JIT_NO_RC)
def _enter(X, l, c, pool, z, q, W, Cq, lim, ws, NX, N, K, G):  # pragma: no cover - compiled
    """Lane l enters mode c (its ladder ready) at state z, written to state set ws; return
    the mode of z."""
    R = _frows(NX, K)
    lad = pool.lad
    top = pool.lmap[c]
    for i in range(NX):
        for cc in range(N):
            X[(R.P + i * N + cc) * G + l] = lad[top, 0, i, cc]
    c = mode_code(z, W, Cq, lim, q, N, K)
    # The channels one step ahead straight from u, so that they need not wait for the new
    # state (a shorter chain of dependent operations per step): channel j is W_j P u +
    # Σ Cq[j, jj] q_jj over the earlier channels, and while those stay in the modes of c,
    # q_jj = a_jj p_jj + b_jj (a = 1, b = 0 when linear; a = 0, b = the limit at a limit).
    # Folded in, channel j is one row times u and waits for none of the others: row_j =
    # W_j P + Σ Cq[j, jj] (a_jj row_jj + b_jj e), e the unit row of the constant column.
    # A channel that leaves its mode is caught (see _update) whatever the later ones' values.
    for j in range(K):
        for cc in range(N):
            v = 0.0
            for i in range(NX):
                v += W[j, i] * lad[top, 0, i, cc]
            if cc == NX:
                v += W[j, NX]
            for jj in range(j):
                sj = (c // 3**jj) % 3
                if sj == 1:
                    v += Cq[j, jj] * X[(R.WP + jj * N + cc) * G + l]
                elif cc == NX:
                    v += Cq[j, jj] * (lim[jj] if sj == 2 else -lim[jj])
            X[(R.WP + j * N + cc) * G + l] = v
    # the mode holds while each channel stays in [LO, HI]: |p| <= lim when linear, p > lim
    # at the upper limit, p < -lim at the lower one (mode_code's comparisons); a NaN is in
    # no interval, and its step is redone by the engine's _advance
    for j in range(K):
        X[(R.QV + ws * K + j) * G + l] = q[j]
        sj = (c // 3**j) % 3
        X[(R.DC + j) * G + l] = float(sj)
        lk = lim[j]
        X[(R.LO + j) * G + l] = -lk if sj == 1 else np.nextafter(lk, np.inf) if sj == 2 else -np.inf
        X[(R.HI + j) * G + l] = lk if sj == 1 else np.inf if sj == 2 else np.nextafter(-lk, -np.inf)
    X[_R_VL * G + l] = 1.0 if X[(R.DC + K - 1) * G + l] != 1.0 else 0.0
    X[_R_SL * G + l] = 1.0 if X[R.DC * G + l] != 1.0 else 0.0
    for i in range(NX):
        X[(R.U + ws * NX + i) * G + l] = z[i]
    return c


@specialised(**_JIT_NO_RC, inline="always")
def _update(X, RS, WS, NX, N, K, G, RDM):  # pragma: no cover - compiled
    """Every lane's step u -> P u and its channels, from state set RS into set WS; return
    how many lanes left their mode (their CH row is then 1).

    The new state goes to set WS whatever the mode: a lane that changes mode keeps its old
    state in set RS, and _redo starts from it. Only the channels in the mask RDM (those
    the metrics read) are clamped and kept.
    """
    R = _frows(NX, K)
    nch = 0
    for g in range(G):
        for i in range(NX):
            X[(R.U + WS * NX + i) * G + g] = _tdot(X, R.P + i * N, R.U + RS * NX, g, G, NX, 0, N)
        ch = 0.0
        for j in range(K):
            pc = _tdot(X, R.WP + j * N, R.U + RS * NX, g, G, NX, 0, N)
            if (RDM >> j) & 1:
                lm = X[(R.L + j) * G + g]
                X[(R.QV + WS * K + j) * G + g] = select(pc > lm, lm, select(pc < -lm, -lm, pc))
            # 0.0 while every channel is in its interval, else 1.0: selects, as booleans
            # combined with & cost LLVM a round of packing and unpacking
            ch = select(
                pc >= X[(R.LO + j) * G + g], select(pc <= X[(R.HI + j) * G + g], ch, 1.0), 1.0
            )
        X[_R_CH * G + g] = ch
        nch += 0 if ch == 0.0 else 1
    return nch


# ---- ladders shared between the lanes of a call -----------------------------------------
# A mode in which every channel that drives the loop (a non-zero column of Bq) is at a limit
# has M = A + Bq Q with Q made of the limits only: the gains do not act in it, and a sweep
# over gains visits it with the same M in scenario after scenario (the motor at full
# voltage after a step, in every scenario that saturates). Its ladder is built once into a
# table of the call, found by a hash of M's bits, and read from there by every lane whose M
# has the same bits: the same input to the same compiled code, so the same ladder, bit for
# bit. The ladders live in one pool: lane l's own at l 3^K + mode, the table's after them;
# lmap says where each of a lane's modes is. A table entry counts the lanes that read it,
# and only an entry no lane reads is replaced.


class SharedLadders(NamedTuple):
    """One lane's view of the call's ladders (see :func:`_lad`)."""

    mall: np.ndarray  #: (3^K, n, n) the lane's mode matrices, built when first needed
    lad: np.ndarray  #: the pool of ladders
    ready: np.ndarray  #: (3^K,) which of the lane's modes have their ladder
    lmap: np.ndarray  #: (3^K,) where in the pool each mode's ladder is
    home: int  #: the lane's own first entry in the pool
    shr: np.ndarray  #: (3^K,) the modes whose ladders are shared
    TK: np.ndarray  #: the table's keys and counts
    scr: np.ndarray  #: the ladder's work space
    A: np.ndarray  #: the scenario's loop (for its mode matrices)
    Bq: np.ndarray
    W: np.ndarray
    Cq: np.ndarray
    lim: np.ndarray
    Q: np.ndarray  #: work space of _mode


@overload(ladder_slot, prefer_literal=True, jit_options=dict(_nrt=False))
def _ladder_slot_shared(pool, code, h, J, n):  # type: ignore[no-untyped-def]
    if not (isinstance(pool, types.NamedTuple) and pool.instance_class is SharedLadders):
        return None

    def impl(pool, code, h, J, n):  # pragma: no cover - compiled
        if not pool.ready[code]:
            _lad(pool, code, h, J, n)
            pool.ready[code] = True
        return pool.lmap[code]

    return impl


@specialised(**_JIT_NO_RC)
def _mode(A, Bq, W, Cq, lim, Q, out, code, N, K):  # pragma: no cover - compiled
    """out[code] = A + Bq Q(code): dz/dt = out[code] z in mode code (see mode_code).

    As LoopModel.mode_matrices computes it (the same sums, in the same order, but
    contracted into FMAs): built here, per lane, it costs a fraction of a microsecond of
    the kernel's threads instead of a call's assembly on the thread that feeds them.
    """
    for k in range(K):
        sgn = (code // 3**k) % 3 - 1
        if sgn != 0:
            for c in range(N):
                Q[k, c] = 0.0
            Q[k, N - 1] = sgn * lim[k]
        else:
            for c in range(N):
                v = W[k, c]
                for j in range(k):
                    v += Cq[k, j] * Q[j, c]
                Q[k, c] = v
    for i in range(N):
        for c in range(N):
            v = 0.0
            for k in range(K):
                v += Bq[i, k] * Q[k, c]
            out[code, i, c] = A[i, c] + v


@specialised(**_JIT_NO_RC)
def _lad(pool, c, h, J, n):  # pragma: no cover - compiled
    """Make lad[lmap[c]] the ladder of mode c (its matrix built first, from the lane's loop):
    from the table where shr[c] holds, else in the lane's own entry."""
    K = pool.lim.shape[0]
    _mode(pool.A, pool.Bq, pool.W, pool.Cq, pool.lim, pool.Q, pool.mall, c, n, K)
    TK = pool.TK
    nn = n * n
    ntab = TK.shape[0] - 1  # its last row holds the counts
    first = pool.lad.shape[0] - ntab  # the table's entries follow the lanes' own
    slot = -1  # the table entry the ladder is built into, if any
    if pool.shr[c]:
        key = pool.mall[c].reshape(nn).view(np.int64)
        # a multiplicative hash of the bits with a final mix (int64 arithmetic wraps
        # around); two ways per set. TK[t, nn]: 0 empty, else 1 + the lanes reading it
        hv = 0
        for e in range(nn):
            hv = (hv ^ key[e]) * -7046029254386353131
        hv = (hv ^ (hv >> 32)) * -2979553935599584877
        hv ^= hv >> 32
        base = 2 * (hv & (ntab // 2 - 1))
        for t in range(base, base + 2):
            if TK[t, nn] > 0:
                same = True
                for e in range(nn):
                    if TK[t, e] != key[e]:
                        same = False
                        break
                if same:
                    TK[t, nn] += 1
                    pool.lmap[c] = first + t
                    TK[ntab, 1] += 1
                    return
        # not there: into an empty way, or else one no lane reads (the hash's next bit
        # picks between two), or else (slot stays -1) into the lane's own entry
        for w in range(2):
            t = base + ((w + (hv >> 40)) & 1)
            if TK[t, nn] == 0 or (slot < 0 and TK[t, nn] == 1):
                slot = t
        if slot >= 0:
            for e in range(nn):
                TK[slot, e] = key[e]
            TK[slot, nn] = 2
    dst = pool.home + c if slot < 0 else first + slot
    ladder_into(pool.mall[c], h, J, pool.lad[dst], pool.scr, n)
    pool.lmap[c] = dst
    TK[ntab, 0] += 1


@specialised(**_JIT_NO_RC)
def _shared(Bq, share, out, N, K):  # pragma: no cover - compiled
    """out[code]: whether every channel that drives the loop (a non-zero column of Bq) is at
    a limit in mode code."""
    for code in range(3**K):
        ok = share
        for j in range(K):
            if (code // 3**j) % 3 == 1:
                for i in range(N):
                    if Bq[i, j] != 0.0:
                        ok = False
        out[code] = ok


class _Lanes(NamedTuple):
    """A call's work space beside X, by lane (see _run)."""

    cm: np.ndarray  #: (G,) each lane's mode
    sidx: np.ndarray  #: (G,) each lane's scenario
    zbuf: np.ndarray  #: (G, N) the state of a redone step
    ybuf: np.ndarray
    qbuf: np.ndarray  #: (G, K) its channels
    qtbuf: np.ndarray
    lad: np.ndarray  #: the pool of ladders: the lanes' own, then the table's
    lmap: np.ndarray  #: (G, 3^K) where each lane's modes' ladders are
    ready: np.ndarray  #: (G, 3^K)
    mall: np.ndarray  #: (G, 3^K, N, N) the lanes' mode matrices
    shr: np.ndarray  #: (G, 3^K)
    TK: np.ndarray  #: the table of shared ladders
    Qbuf: np.ndarray
    scr: np.ndarray


class _Call(NamedTuple):
    """What a call's helpers read besides the workspace X: its loops and outputs."""

    A: np.ndarray  #: (S, N, N) folded loops
    Bq: np.ndarray  #: (S, N, K)
    W: np.ndarray  #: (S, K, N)
    Cq: np.ndarray  #: (S, K, K)
    lim: np.ndarray  #: (S, K)
    oc: np.ndarray  #: (S, 4, N) output rows (see headingctl.sim.batch._outputs)
    od: np.ndarray  #: (S, 4, K)
    inv_n: np.ndarray  #: (S,) 1 / gear ratio
    acc: np.ndarray  #: (S, NACC) the accumulator rows filled
    ws: _Lanes
    cfg: FastConfig
    run: bk.MetricRun


@specialised(**_JIT_NO_RC)
def _pool(c, l, s, NM):  # pragma: no cover - compiled
    """Lane l's view of the call's ladders, for scenario s."""
    ws = c.ws
    return SharedLadders(
        mall=ws.mall[l],
        lad=ws.lad,
        ready=ws.ready[l],
        lmap=ws.lmap[l],
        home=l * NM,
        shr=ws.shr[l],
        TK=ws.TK,
        scr=ws.scr,
        A=c.A[s],
        Bq=c.Bq[s],
        W=c.W[s],
        Cq=c.Cq[s],
        lim=c.lim[s],
        Q=ws.Qbuf,
    )


@specialised(**_JIT_NO_RC)
def _redo(X, c, l, code, rs, wset, NX, N, K, G):  # pragma: no cover - compiled
    """Redo lane l's step from its state in set rs, with the switch bisected, into set wset;
    return (its mode, the switches resolved)."""
    R = _frows(NX, K)
    ws, s = c.ws, c.ws.sidx[l]
    pool = _pool(c, l, s, 3**K)
    h, J = c.run.h, c.cfg.J
    z = ws.zbuf[l]
    for i in range(NX):
        z[i] = X[(R.U + rs * NX + i) * G + l]
    z[NX] = 1.0
    code, ev = _advance(
        z,
        code,
        pool,
        c.W[s],
        c.Cq[s],
        c.lim[s],
        h,
        J,
        c.cfg.max_events,
        ws.ybuf[l],
        ws.qtbuf[l],
        N,
        K,
    )
    ladder_slot(pool, code, h, J, N)
    return _enter(X, l, code, pool, z, ws.qbuf[l], c.W[s], c.Cq[s], c.lim[s], wset, NX, N, K, G), ev


@specialised(**_JIT_NO_RC)
def _redo_changed(X, c, RS, WS, kf, gi, NX, N, K, G):  # pragma: no cover - compiled
    """Redo the step of sample kf (state set RS into WS) of the lanes that changed mode
    during it (their CH row is not 0).

    Taken only when a lane changed mode: the record ``c`` is passed by value, a few
    hundred bytes, which the step itself (:func:`_update`) does not pay. The sets are
    passed as ``np.int64``, not constants, so that one compiled version serves them all.
    """
    k1, k2 = float(c.run.k1), float(c.run.k2)
    S = c.W.shape[0]
    for l in range(G):
        if X[_R_CH * G + l] != 0.0:
            _close(X, l, kf, k1, k2, NX, K, G)  # samples up to kf were in the old mode
            c.ws.cm[l], ev = _redo(X, c, l, c.ws.cm[l], RS, WS, NX, N, K, G)
            if gi * G + l < S:
                c.acc[c.ws.sidx[l], _SW] += ev


@specialised(**_JIT_NO_RC)
def _step(X, c, k, gi, NX, N, K, G, TH, TM, OM, CU, AYM, RDM):  # pragma: no cover
    """Sample k taken alone, every condition evaluated: its metrics, then the step to k + 1.

    For the samples between the bulk phases and those left over from a phase's passes
    (a handful per run): one compiled version serves them all.
    """
    run = c.run
    f = (
        run.is_step,
        k == 0,
        k > 0,
        run.k1 <= k < run.k2,
        k >= run.k2,
        k > run.k2,
        k == run.npts - 1,
    )
    kf = float(k)
    lox, hix = run.lo * run.xf, run.hi * run.xf
    _metrics(X, 0, 1, NX, K, G, TH, TM, OM, CU, AYM, kf, run, c.cfg.r0, f)
    for l in range(G):
        X[_R_RT * G + l] = _next_level(X, l, G, lox, hix)
    if _update(X, 0, 1, NX, N, K, G, RDM) > 0:
        _redo_changed(X, c, np.int64(0), np.int64(1), kf, gi, NX, N, K, G)
    R = _frows(NX, K)
    for g in range(G):
        for i in range(NX):
            X[(R.U + i) * G + g] = X[(R.U + NX + i) * G + g]
        for j in range(K):
            if (RDM >> j) & 1:
                X[(R.QV + j) * G + g] = X[(R.QV + K + j) * G + g]


@specialised(**_JIT_NO_RC)
def _bulk(X, c, PH, ka, kz, gi, NX, N, K, G, TH, TM, OM, CU, AYM, RDM):  # pragma: no cover
    """Samples ka … kz − 1 of a bulk phase: passes of two steps, the rest one at a time.

    A pass advances set 0 -> 1 (the step followed by the redo of the lanes that changed
    mode), updates the metrics of its two samples in one lane loop, then advances set
    1 -> 0.
    """
    aligned_frame()  # this frame holds the lane loops' spills
    run = c.run
    lox, hix = run.lo * run.xf, run.hi * run.xf
    f = (False, False, False, False, False, False, False)  # constants in a bulk phase
    kend = ka + max(0, kz - ka) // BLOCK * BLOCK
    for kb in range(ka, kend, BLOCK):
        kf = float(kb)
        if _update(X, 0, 1, NX, N, K, G, RDM) > 0:
            _redo_changed(X, c, np.int64(0), np.int64(1), kf, gi, NX, N, K, G)
        nev = _metrics(X, PH, BLOCK, NX, K, G, TH, TM, OM, CU, AYM, kf, run, c.cfg.r0, f)
        if nev > 0:
            for l in range(G):
                _rise(X, l, kf - 1.0, BLOCK, NX, K, G, TH, lox, hix, run.xscale)
        if _update(X, 1, 0, NX, N, K, G, RDM) > 0:
            _redo_changed(X, c, np.int64(1), np.int64(0), kf + 1.0, gi, NX, N, K, G)
    for k in range(kend, kz):
        _step(X, c, k, gi, NX, N, K, G, TH, TM, OM, CU, AYM, RDM)


@specialised(**_JIT_NO_RC)
def _start(X, c, gi, NX, N, K, G):  # pragma: no cover - compiled
    """Set up group gi's lanes (scenarios gi G … gi G + G − 1; the last group's spare lanes
    repeat its last scenario, and write nothing)."""
    R = _frows(NX, K)
    NM = 3**K
    P0 = G * NM  # the table's first entry in the pool
    ws, run = c.ws, c.run
    S = c.W.shape[0]
    lox, hix = run.lo * run.xf, run.hi * run.xf
    for l in range(G):
        s = min(gi * G + l, S - 1)
        ws.sidx[l] = s
        # the metrics' rows first (the mode's flags below are among them)
        if gi * G + l < S:
            for j in range(_NACC):
                c.acc[s, j] = _INITIAL[j]
        for j in range(_NACC):
            X[j * G + l] = _INITIAL[j]
        for r in range(_NACC, _R_FAMILY):
            X[r * G + l] = 0.0
        for q in range(_FI.shape[0]):
            X[_FI[q, 2] * G + l] = np.nan
            X[(_FI[q, 2] + 1) * G + l] = np.nan
        X[_R_RT * G + l] = _next_level(X, l, G, lox, hix)
        z = ws.zbuf[l]
        for i in range(N):
            z[i] = 0.0
        z[NX] = 1.0
        X[_R_NR * G + l] = c.inv_n[s]
        for i in range(N + K):
            X[(R.O + i) * G + l] = c.oc[s, 2, i] if i < N else c.od[s, 2, i - N]
        for j in range(K):
            X[(R.L + j) * G + l] = c.lim[s, j]
        code = mode_code(z, c.W[s], c.Cq[s], c.lim[s], ws.qbuf[l], N, K)
        # the lane's previous scenario no longer reads the table; its modes start at home
        for cc in range(NM):
            ws.ready[l, cc] = False
            if ws.lmap[l, cc] >= P0:
                ws.TK[ws.lmap[l, cc] - P0, N * N] -= 1
            ws.lmap[l, cc] = l * NM + cc
        _shared(c.Bq[s], c.cfg.share, ws.shr[l], N, K)
        pool = _pool(c, l, s, NM)
        ladder_slot(pool, code, run.h, c.cfg.J, N)
        ws.cm[l] = _enter(
            X, l, code, pool, z, ws.qbuf[l], c.W[s], c.Cq[s], c.lim[s], np.int64(0), NX, N, K, G
        )


@specialised(**_JIT_NO_RC)
def _last(X, c, NX, K, G, TH, TM, OM, CU, AYM):  # pragma: no cover - compiled
    """The last sample of every lane: metrics only."""
    run = c.run
    nsteps = run.npts - 1
    f = (
        run.is_step,
        nsteps == 0,
        nsteps > 0,
        run.k1 <= nsteps < run.k2,
        nsteps >= run.k2,
        nsteps > run.k2,
        nsteps == run.npts - 1,
    )  # (no constant: the type of _step's)
    _metrics(X, 0, 1, NX, K, G, TH, TM, OM, CU, AYM, float(nsteps), run, c.cfg.r0, f)


@specialised(**_JIT_NO_RC)
def _finish(X, c, gi, NX, K, G, TH, TM, OM):  # pragma: no cover - compiled
    """The group's figures finished after its last sample, written to its scenarios' rows."""
    R = _frows(NX, K)
    run, acc = c.run, c.acc
    S = c.W.shape[0]
    h = run.h
    nsteps = run.npts - 1
    lox, hix = run.lo * run.xf, run.hi * run.xf
    for l in range(G):
        _close(X, l, float(nsteps), float(run.k1), float(run.k2), NX, K, G)
        for q in range(_NC.shape[0]):  # counts of samples in a window
            w = _NC[q, 1]
            X[_NC[q, 0] * G + l] = float(
                run.npts if w == 0 else (run.k2 - run.k1 if w == 1 else max(0, nsteps - run.k2 + 1))
            )
        for q in range(_MERGE.shape[0]):  # the peaks over all samples, from their parts
            a, b = _MERGE[q, 0] * G + l, _MERGE[q, 1] * G + l
            X[a] = select(X[b] > X[a], X[b], X[a])
        if not run.is_step:
            # the bulk phases kept the step-only figures regardless (a branch on is_step in
            # every sample costs more than the work); what the general kernel leaves
            for j in _STEP_ONLY:
                X[j * G + l] = _INITIAL[j]
            for q in range(_FI.shape[0]):
                X[_FI[q, 2] * G + l] = np.nan
        if gi * G + l < S:
            s = c.ws.sidx[l]
            for q in range(_FI.shape[0]):  # the crossing's interpolation (the time's step k − 1)
                r, rx = _FI[q, 0] * G + l, _FI[q, 2] * G + l
                if not np.isnan(X[rx]):
                    lev = lox if _FI[q, 1] == 0 else hix
                    X[r] = X[r] * h + ((lev - X[rx + G]) / (X[rx] - X[rx + G])) * h
            for p in range(_PK.shape[0]):
                if _PK[p, 5]:  # peaks of the motor's angle and speed: times 1/N
                    X[_PK[p, 0] * G + l] *= X[_R_NR * G + l]
            for q in range(_TR.shape[0]):
                r = _TR[q, 0] * G + l
                sae = X[r]
                if np.isfinite(sae):  # an inf or NaN sum is the trapezoid rule's too
                    rf = _TR[q, 3] * G + l
                    X[r] = h * (sae - 0.5 * (X[rf] + X[rf + G]))
            for j in range(_NACC):
                if j != _SW:
                    acc[s, j] = X[j * G + l]
            # a non-finite value propagates through the linear steps: the final state shows it
            bad = False
            for q in range(_NF.shape[0]):
                st = _NF[q, 1]
                i = TH if st == 0 else (TM if st == 1 else OM)
                bad |= not np.isfinite(X[(R.U + i) * G + l])
            for q in range(_NF.shape[0]):
                acc[s, _NF[q, 0]] = 1.0 if bad else 0.0


def _workspace(NX: int, K: int, G: int, table: int, J: int) -> _Lanes:
    """A call's work space beside X (see _Lanes)."""
    N, NM = NX + 1, 3**K
    return _Lanes(
        cm=np.zeros(G, dtype=np.int64),
        sidx=np.zeros(G, dtype=np.int64),
        zbuf=np.zeros((G, N)),
        ybuf=np.zeros((G, N)),
        qbuf=np.zeros((G, K)),
        qtbuf=np.zeros((G, K)),
        lad=np.empty((G * NM + table, J + 1, N, N)),
        lmap=np.arange(G * NM).reshape((G, NM)),
        ready=np.zeros((G, NM), dtype=np.bool_),
        mall=np.empty((G, NM, N, N)),
        shr=np.zeros((G, NM), dtype=np.bool_),
        TK=np.zeros((table + 1, N * N + 1), dtype=np.int64),
        Qbuf=np.empty((K, N)),
        scr=np.empty(N + (bk._TAYLOR_TERMS + 3) * N * N),
    )


_DIGEST = bk._source_digest(
    "kernels.py",
    "accumulators.py",
    "backends/fast.py",
    "backends/llvm.py",
    extra=",".join(sorted(llvm.TRICKS)),
)
_KERNELS: dict[tuple[int, ...], Any] = {}


def _kernel(family: tuple[int, ...]) -> Any:
    """The compiled kernel for a family (NX, N, K, G, TH, TM, OM, CU, AYM, RDM), made once.

    A numba function whose closure holds the family's numbers (which numba compiles in as
    constants, and keeps in the key of its on-disk cache).
    """
    if family in _KERNELS:
        return _KERNELS[family]
    NX, N, K, G, TH, TM, OM, CU, AYM, RDM = family
    digest = _DIGEST
    END = _frows(NX, K)[-1]

    @nb.njit(cache=True, nogil=True, fastmath={"contract"}, error_model="numpy")
    def run(A, Bq, W, Cq, lim, oc, od, inv_n, cfg, mrun, ws, acc):  # pragma: no cover
        """Every group of a call, on this thread; return (ladders built, ladders shared)."""
        _ = digest  # in the cache key (see kernels._source_digest)
        aligned_frame()
        S = W.shape[0]
        X = np.zeros(END * G)  # reused by every group
        c = _Call(
            A=A,
            Bq=Bq,
            W=W,
            Cq=Cq,
            lim=lim,
            oc=oc,
            od=od,
            inv_n=inv_n,
            acc=acc,
            ws=ws,
            cfg=cfg,
            run=mrun,
        )
        k1, k2, nsteps = mrun.k1, mrun.k2, mrun.npts - 1
        for gi in range((S + G - 1) // G):
            _start(X, c, gi, NX, N, K, G)
            # every k in 0 … nsteps − 1 exactly once, whatever npts: 0, A, B, k2, C
            for k in range(0, min(1, nsteps)):
                _step(X, c, k, gi, NX, N, K, G, TH, TM, OM, CU, AYM, RDM)
            _bulk(X, c, 1, 1, min(k1, nsteps), gi, NX, N, K, G, TH, TM, OM, CU, AYM, RDM)
            _bulk(X, c, 2, max(1, k1), min(k2, nsteps), gi, NX, N, K, G, TH, TM, OM, CU, AYM, RDM)
            if 1 <= k2 < nsteps:
                _step(X, c, k2, gi, NX, N, K, G, TH, TM, OM, CU, AYM, RDM)
            _bulk(X, c, 3, max(1, k2 + 1), nsteps, gi, NX, N, K, G, TH, TM, OM, CU, AYM, RDM)
            _last(X, c, NX, K, G, TH, TM, OM, CU, AYM)
            _finish(X, c, gi, NX, K, G, TH, TM, OM)
        ntab = ws.TK.shape[0] - 1
        return ws.TK[ntab, 0], ws.TK[ntab, 1]

    _KERNELS[family] = run
    return run


_FAILED: dict[tuple[int, ...], str] = {}
_PENDING: dict[tuple[int, ...], str] = {}
_CHILDREN: list[int] = []  # compiling processes started here, reaped once they end
_POLICY = "inline"
#: Called with one line when a background compilation starts (the CLI prints it on a
#: terminal); None: nothing is said.
on_background_compile: Callable[[str], None] | None = None


def set_compile_policy(policy: str) -> None:
    """How a fast kernel that is not in numba's cache yet is compiled.

    ``"inline"`` (the library's default): in this process, before the batch runs (tens of
    seconds on 2 cores, once per family; later runs load it from the cache).
    ``"background"`` (the command line's): in a separate low-priority process that fills
    the cache, while this process runs the family's batches on the general kernel (the
    same results to rounding). The next run finds the kernel cached.
    """
    global _POLICY
    if policy not in ("inline", "background"):
        raise ValueError(f"policy: {policy!r}, not 'inline' or 'background'")
    _POLICY = policy


@contextlib.contextmanager
def compile_policy(policy: str, announce: Callable[[str], None] | None = None) -> Iterator[None]:
    """:func:`set_compile_policy` within a block (and ``announce`` as
    :data:`on_background_compile`), restored after it."""
    global on_background_compile
    old, old_announce = _POLICY, on_background_compile
    set_compile_policy(policy)
    on_background_compile = announce
    try:
        yield
    finally:
        set_compile_policy(old)
        on_background_compile = old_announce


def _cache_folder() -> Path | None:
    """Where numba caches this module's kernels (None if it cannot write there)."""
    folder = (
        Path(nb.config.CACHE_DIR) if nb.config.CACHE_DIR else Path(__file__).parent / "__pycache__"
    )
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    return folder if os.access(folder, os.W_OK) else None


def compiled_marker(family: tuple[int, ...], args: tuple[Any, ...]) -> Path | None:
    """The file that says the family's kernel for these argument types is in numba's cache.

    Named by a digest of the family, the arguments' numba types, numba's version and the
    kernel's sources (:data:`_DIGEST`), so a change to any of them makes it absent. None
    where the cache folder is not writable (then every compilation is inline).
    """
    folder = _cache_folder()
    if folder is None:
        return None
    key = repr((family, tuple(str(nb.typeof(a)) for a in args), nb.__version__, _DIGEST))
    h = hashlib.blake2b(key.encode(), digest_size=10).hexdigest()
    return folder / f"headingctl-fast-{h}.ready"


def _background(family: tuple[int, ...], args: tuple[Any, ...], marker: Path) -> str:
    """Start the family's compilation in a separate process (one at a time per family)."""
    why = "the fast path's kernel for this family is being compiled in the background"
    lock = marker.with_suffix(".compiling")
    with contextlib.suppress(OSError):  # a lock older than an hour is left over from a crash
        if time.time() - lock.stat().st_mtime > 3600:
            lock.unlink()
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return why  # another process compiles it already
    except OSError:
        return why
    with os.fdopen(fd, "wb") as f:
        pickle.dump((family, args, str(marker)), f)
    argv = [sys.executable, "-m", "headingctl.sim.backends.compile_worker", str(lock)]
    quiet = [(os.POSIX_SPAWN_OPEN, fd, os.devnull, os.O_RDWR, 0) for fd in (0, 1, 2)]
    try:  # in a session of its own: it finishes even if this process ends first
        _CHILDREN.append(
            os.posix_spawn(sys.executable, argv, dict(os.environ), file_actions=quiet, setsid=True)
        )
    except OSError:
        with contextlib.suppress(OSError):
            lock.unlink()
        raise
    if on_background_compile is not None:
        on_background_compile(
            "compiling the fast batch kernel for this loop family in the background (once; "
            "about a minute on 2 cores); this run uses the general kernel"
        )
    return why


#: The actuator states the kernel reads: the motor's angle, speed and current.
MOTOR_STATES = ("motor_angle", "motor_speed", "motor_current")


def _compile(kernel: Any, args: tuple[Any, ...]) -> None:
    """Compile the kernel for these arguments' types now (or load it from numba's cache)."""
    with llvm.compiling():
        kernel.compile(tuple(nb.typeof(a) for a in args))


def family_of(red: LoopModel, outputs: tuple[np.ndarray, np.ndarray]) -> tuple[int, ...]:
    """The kernel's family numbers of a folded loop u = (states, 1) and its output rows.

    Raises ValueError where the rows are not those the kernel reads (the steering angle
    and rate as the motor's angle and speed over the gear ratio, the current as a state).
    """
    lay = red.layout
    NX, K = len(lay.states) - 1, red.W.shape[1]
    oc, od = outputs
    TH, TM, OM, CU = (lay.index(n) for n in ("heading", *MOTOR_STATES))
    for row, i in ((0, TM), (1, OM), (3, CU)):
        others = np.delete(oc[:, row], i, axis=1)
        if np.any(others != 0.0) or np.any(od[:, row] != 0.0) or np.any(oc[:, row, i] <= 0.0):
            raise ValueError(f"output row {row} is not a positive multiple of state {i}")
    if np.any(oc[:, 1, OM] != oc[:, 0, TM]) or np.any(oc[:, 3, CU] != 1.0):
        raise ValueError("the steering angle and rate rows differ in scale")
    # the lateral-acceleration row's entries that are zero in every scenario (structurally:
    # those of states a_y does not depend on) are left out of the kernel
    ay = np.flatnonzero(np.any(np.concatenate([oc[:, 2], od[:, 2]], axis=1) != 0.0, axis=0))
    AYM = int(sum(1 << int(i) for i in ay))
    # the channels the metrics read (the voltage, and any in a_y): only these are kept
    RDM = int(sum(1 << j for j in {K - 1} | {int(i) - NX - 1 for i in ay if i > NX}))
    return (NX, NX + 1, K, GROUP, TH, TM, OM, CU, AYM, RDM)


def call_args(
    job: Job, loop: LoopModel, acc: np.ndarray, *, share: bool = True, table: int = TABLE
) -> tuple[Any, tuple[Any, ...]]:
    """The compiled kernel for a chunk's loops, and its arguments (it fills ``acc``).

    On the reduced system u = (states, 1) of the constant reference. ``share``, ``table``:
    share the ladders of the modes the gains do not act in, through a table of this many
    entries (see :func:`_lad`).
    """
    r0 = float(job.r_grid[0])
    red = loop.fold_reference(r0)
    oc, od = job.outputs(red)
    family = family_of(red, (oc, od))
    cfg = FastConfig(
        J=LADDER_DEPTH, max_events=MAX_SWITCHES_PER_STEP, r0=r0, share=share, table=table
    )
    NX, K, G = family[0], family[2], family[3]
    args = (
        red.A,
        red.Bq,
        red.W,
        np.ascontiguousarray(red.Cq),
        np.ascontiguousarray(red.limits),
        oc,
        od,
        np.ascontiguousarray(oc[:, 0, family[5]]),
        cfg,
        job.metric,
        _workspace(NX, K, G, table, LADDER_DEPTH),
        acc,
    )
    return family, args


class FastBackend:
    """The fast path (see the module docstring)."""

    name = "fast"

    def supports(self, family: Family) -> str | None:
        """None for a continuous controller, the motor, a constant reference and no traces."""
        if family.digital:
            return "a digital controller"
        if not (family.voltage_driven and set(MOTOR_STATES) <= set(family.actuator_states)):
            return f"the {family.actuator} actuator (it reads a motor's {', '.join(MOTOR_STATES)})"
        if not family.piecewise_linear:
            return f"the {family.plant} plant (not piecewise linear)"
        if not family.constant_reference:
            return "a reference that changes"
        if family.traces:
            return "traces"
        if _UNSUPPORTED:
            return ", ".join(_UNSUPPORTED)
        return None

    def run(self, job: Job) -> Iterator[Piece]:
        """Run the job plant by plant, in calls on numba's threads; yield each call's rows.

        Raises :class:`~headingctl.sim.backends.BackendUnavailableError` (before the first
        piece) if the kernel cannot be built or compiled for the family.
        """
        S = len(job)
        order = _by_plant(job.params)
        params, gains = job.params, job.gains
        if order is not None:
            params = params.take(order)
            gains = {k: v[order] for k, v in gains.items()}
        workers = nb.get_num_threads()
        # kernel calls of a chunk at most, and enough of them to keep every thread busy to
        # the end (a sweep hands over one chunk at a time): some 4 per thread, of 256
        # scenarios at least (each call's assembly has a fixed cost)
        size = min(job.chunk_size, max(256, -(-S // (4 * workers))))

        def prepare(idx: slice) -> tuple[Any, np.ndarray]:
            loop = job.assemble(params.take(idx), {k: v[idx] for k, v in gains.items()})
            acc = np.empty((loop.A.shape[0], bk.NACC))
            family, args = call_args(job, loop, acc)
            kernel = _ready(family, args)
            return (lambda: kernel(*args)), acc

        for idx, acc in pipelined(tapered(S, size, workers), prepare, workers):
            yield (np.arange(idx.start, idx.stop) if order is None else order[idx]), acc, None


def _ready(family: tuple[int, ...], args: tuple[Any, ...]) -> Any:
    """The family's kernel, compiled for these arguments (BackendUnavailableError if not).

    Under the ``"background"`` policy (:func:`set_compile_policy`), a kernel that is not in
    numba's cache yet is compiled by a separate process and this process declines the
    family for good (:class:`~headingctl.sim.backends.BackendPendingError`): all its batches of
    the family run on the general kernel, so one run never mixes the two.
    """
    for pid in list(_CHILDREN):  # a long-lived process (a server) leaves no zombies
        with contextlib.suppress(ChildProcessError):
            if os.waitpid(pid, os.WNOHANG)[0] == 0:
                continue
        _CHILDREN.remove(pid)
    if family in _FAILED:
        raise BackendUnavailableError(_FAILED[family])
    if _POLICY == "background" and family in _PENDING:
        raise BackendPendingError(_PENDING[family])
    try:
        kernel = _kernel(family)
        if not kernel.signatures:
            marker = compiled_marker(family, args)
            if (
                _POLICY == "background"
                and marker is not None
                and not marker.exists()
                and hasattr(os, "posix_spawn")
            ):
                try:
                    _PENDING[family] = _background(family, args, marker)
                except OSError:  # no process to be had: compiled here instead
                    pass
                else:
                    raise BackendPendingError(_PENDING[family])
            _compile(kernel, args)
            if marker is not None:
                with contextlib.suppress(OSError):
                    marker.touch()
    except BackendPendingError:
        raise
    except Exception as e:  # whatever numba or LLVM raise: the general kernel runs instead
        _FAILED[family] = (
            f"the fast path could not be compiled for this family "
            f"({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''})"
        )
        raise BackendUnavailableError(_FAILED[family]) from e
    return kernel


def _by_plant(params: LoopParams) -> np.ndarray | None:
    """An order of the scenarios that puts those of one plant next to each other, or None.

    The modes the gains do not act in have one ladder per plant and actuator (every
    parameter but the gains), which a kernel call builds once and shares through its
    table. Run one after another, the scenarios of a plant read it while it is still in
    the core's caches; in a grid whose fastest axes are not the gains, a plant comes back
    only after many others, by which time its ladder has been evicted (and, from a table
    of limited size, is built again). Each scenario's run is its own, so the order changes
    no result. None when there is nothing to gain: one plant for all, or none shared by
    two scenarios.
    """
    # the parameters that differ between scenarios (most are one value for all)
    same = set(params.fields_with_one_value())
    varied = [getattr(params, f.name) for f in fields(params) if f.name not in same]
    if not varied:
        return None
    # equal plants give equal keys; a key shared by different plants only interleaves them
    key = np.stack(varied, axis=1) @ np.random.default_rng(0).uniform(0.5, 1.5, len(varied))
    order = np.argsort(key, kind="stable")
    if np.count_nonzero(np.diff(key[order])) + 1 == key.size:
        return None
    return order

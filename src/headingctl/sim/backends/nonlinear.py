"""The nonlinear backend: the batch engine on plants with nonlinear ``derivatives``.

The exact piecewise-linear stepping of the other backends does not apply to a plant
whose tires saturate. Each scenario here is integrated by the single-scenario nonlinear
engine's compiled integrator, :func:`headingctl.sim.nonlinear._run` (ETDRK4 over the
exact mode matrices, with the body's residual, an embedded error estimate and bisection of the
switching instants; see :mod:`headingctl.sim.nonlinear`), with its tolerances: so each
scenario of a batch is :func:`~headingctl.sim.simulate`'s run of it, and its metrics are
:func:`~headingctl.analysis.step_metrics`' to rounding.

The run is advanced in pieces of :data:`PIECE_STEPS` output steps (the integrator
carries its state, mode and step level from one piece to the next, so the pieces are
the whole run, bit for bit); after each piece the accumulators of
:mod:`headingctl.sim.accumulators` fold its samples through
:func:`headingctl.sim.kernels.update_metrics`, from the signals the single engine
records: heading, steering angle and rate, the lateral acceleration and the axle forces
of the nonlinear model (:func:`headingctl.sim.nonlinear._body`), motor voltage and
current. So memory stays bounded whatever the horizon. The tires' accumulators (peak
friction use per axle, share of samples at the grip limit) are filled here only.

The scenarios go in calls of up to ``chunk_size``, on numba's number of threads (the
kernel releases the GIL), while this thread assembles the next call, as the general
backend does. The integrator's matrices are built per scenario and mode as it visits
them (about 0.1 ms each); a scenario's cost is the integrator's steps (about 3 µs per
output step) and the metrics' evaluation of the tire model at each sample.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any, NamedTuple

import numba as nb
import numpy as np

from .. import kernels as bk
from .. import nonlinear as nl
from ..accumulators import GRIP_SATURATED
from . import DEPLOYED, Family, Job, Piece, run_in_calls

__all__ = ["PIECE_STEPS", "NonlinearBackend", "NonlinearConfig"]

#: Output steps per call of the integrator: its samples (states and channels) are kept
#: for the accumulators for one piece at a time.
PIECE_STEPS = 256


class NonlinearBackend:
    """Plants with nonlinear ``derivatives``: :mod:`headingctl.sim.nonlinear`'s integrator."""

    name = "nonlinear"

    def supports(self, family: Family) -> str | None:
        """None for a plant with nonlinear derivatives (every actuator, controller, reference,
        with or without traces), but a deployed controller (the deployed backend's)."""
        if family.piecewise_linear:
            return f"the {family.plant} plant (piecewise linear: the exact engines run it)"
        if family.deployed:
            return DEPLOYED
        return None

    def run(self, job: Job) -> Iterator[Piece]:
        """Run the job's scenarios in calls; yield each call's rows as it finishes."""
        return run_in_calls(job, _prepare, small=1)


class NonlinearConfig(NamedTuple):
    """The loop family's numbers for the nonlinear batch kernel."""

    nsub: int  #: steps per controller sample (digital)
    digital: bool
    motor: bool  #: the actuator is driven by a motor voltage
    i_ref: int  #: positions of the reference, its rate, the heading and 'one' in z
    i_rate: int
    i_head: int
    i_one: int
    i_volt: int  #: channel of the motor voltage (-1: none)
    steer_div: int  #: 3^(channel of the steering command): its digit of a mode code
    volt_div: int  #: 3^(channel of the motor voltage), 1 if none
    trace_every: int  #: steps between trace samples (0: none)
    piece: int  #: output steps per call of the integrator


def _prepare(job: Job, idx: slice) -> tuple[Any, tuple[np.ndarray, np.ndarray | None]]:
    """The kernel call on scenarios idx, and the rows (and traces) it fills.

    The arrays are those :func:`headingctl.sim.nonlinear.start` forms for one scenario,
    stacked over the call's scenarios.
    """
    plant = job.plant
    params = job.params.take(np.arange(idx.start, idx.stop))
    loop = job.loops(idx)
    s_n = loop.A.shape[0]
    lay = loop.layout
    digital = job.family.digital
    lin = plant.linear(params)
    ext = [nl._extended(loop, i, digital) for i in range(s_n)]
    L = np.stack([e[0] for e in ext])
    B = np.stack([e[1] for e in ext])
    Qm = np.ascontiguousarray(np.stack([nl._mode_outputs(loop, i) for i in range(s_n)]))
    args = plant.kernel_arguments(params)
    par = np.ascontiguousarray(
        np.stack([np.broadcast_to(np.asarray(a, dtype=float), (s_n,)) for a in args[:11]], axis=1)
    )
    sig = loop.signals["steering_angle"]
    oc, od = job.outputs(loop)
    steer = lay.channel("steering_command")
    assert steer is not None, "a heading controller's first channel is the steering command"
    volt = lay.channel("motor_voltage")
    cfg = NonlinearConfig(
        nsub=job.nsub,
        digital=digital,
        motor=job.family.voltage_driven,
        i_ref=lay.index("reference"),
        i_rate=lay.index("reference_rate"),
        i_head=lay.index("heading"),
        i_one=lay.index("one"),
        i_volt=-1 if volt is None else volt,
        steer_div=3**steer,
        volt_div=1 if volt is None else 3**volt,
        trace_every=job.trace_every,
        piece=PIECE_STEPS,
    )
    arrays = (
        np.ascontiguousarray(L),
        np.ascontiguousarray(B),
        Qm,
        np.ascontiguousarray(loop.Bq),
        np.ascontiguousarray(loop.A),
        np.ascontiguousarray(loop.W),
        np.ascontiguousarray(loop.Cq),
        np.ascontiguousarray(loop.limits),
        np.ascontiguousarray(lin.A[:, :2]),
        np.ascontiguousarray(lin.B[:, :2]),
        np.ascontiguousarray(sig.c),
        np.ascontiguousarray(sig.d),
        par,
        np.ascontiguousarray(np.asarray(params.speed, dtype=float)),
        np.ascontiguousarray(oc),
        np.ascontiguousarray(od),
        np.array(
            [lay.index(s) for s in ("lateral_velocity", "yaw_rate", "heading")], dtype=np.int64
        ),
        nl._tire_code(plant.tire),
        np.ascontiguousarray(job.r_grid, dtype=float),
    )
    te = job.trace_every
    ntr = job.traces_per_run
    acc = np.empty((s_n, bk.NACC))
    traces = np.full((s_n, ntr, 3), np.nan)
    tol = (nl.MAX_LEVEL, nl.RTOL, nl.ATOL, nl.MAX_SWITCHES_PER_STEP, nl.COARSEN_BELOW)
    assert te >= 0
    return (lambda: _run_chunk(*arrays, cfg, tol, job.metric, traces, acc)), (
        acc,
        traces if ntr else None,
    )


def _make(digest: int) -> Any:
    """The nonlinear batch kernel (the sources' digest is in its cache key)."""

    @nb.njit(cache=True, nogil=True)
    def run_chunk(
        L,
        Bres,
        Qm,
        Bq,
        A,
        W,
        Cq,
        lim,
        lin_a,
        lin_b,
        dc,
        dd,
        par,
        speed,
        oc,
        od,
        body,
        targs,
        r_grid,
        cfg,
        tol,
        run,
        traces,
        acc,
    ):  # pragma: no cover - compiled
        """Every scenario of a chunk, one after another (see the module docstring)."""
        _ = digest  # in the cache key (see kernels._source_digest)
        J, rtol, atol, max_switches, coarsen_below = tol
        S, K, n = W.shape
        m = n + 2
        nm = L.shape[1]
        nsteps = r_grid.shape[0] - 1
        h = run.h
        P = cfg.piece
        digital = cfg.digital
        tiny = np.finfo(np.float64).tiny
        # the integrator's work space, shared by the call's scenarios (built afresh for each)
        p = Bres.shape[2]
        sq = m + 3 * p
        E = np.zeros((nm, J + 2, m, m))
        F = np.zeros((nm, J + 2, 6, m, p))
        ready = np.zeros(nm, dtype=np.bool_)
        lad = np.empty((J + 2, sq, sq))
        scr = bk.ladder_scratch(sq)
        X = np.zeros((sq, sq))
        w = np.zeros((6, m))
        nw = np.zeros((5, p))
        qw = np.zeros(K)
        yw = np.zeros(m)
        Z = np.empty((P + 1, n))
        Q = np.empty((P + 1, K))
        XY = np.empty((P + 1, 2))
        codes = np.empty(P + 1, dtype=np.int64)
        pkind = 0  # constant speed: a batch has no speed profile
        pt = np.zeros(2)
        pv = np.zeros(2)
        slopes = np.zeros(1)
        ue = np.empty(m)
        zd = np.empty(n)
        qd = np.empty(K)
        vdiv = cfg.volt_div
        sdiv = cfg.steer_div
        for s in range(S):
            ready[:] = False
            c = (
                n,
                Qm[s],
                Bq[s],
                body,
                lin_a[s],
                lin_b[s],
                dc[s],
                dd[s],
                par[s],
                targs,
                speed[s],
                pkind,
                0.0,
                pt,
                pv,
                slopes,
            )
            Ws, Cqs, lims = W[s], Cq[s], lim[s]
            ws = (L[s], Bres[s], E, F, ready, lad, scr, X, w, nw, qw, yw)
            mu = par[s, 6]
            u = np.zeros(m)
            u[cfg.i_one] = 1.0
            q = np.zeros(K)
            code = 0
            level = 0
            a = acc[s]
            for j in range(bk.NACC):
                a[j] = bk._INITIAL[j]
            carry = np.zeros(bk.NCARRIED)
            prev = _NO_SIGNALS
            ntr = 0
            k0 = 0
            while k0 < nsteps:
                steps = min(P, nsteps - k0)
                rg = r_grid[k0 : k0 + steps + 1].copy()
                code, level, sw = nl._run(
                    u,
                    q,
                    code,
                    level,
                    k0,
                    rg,
                    h,
                    cfg.nsub,
                    digital,
                    cfg.i_ref,
                    cfg.i_rate,
                    c,
                    Ws,
                    Cqs,
                    lims,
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
                )
                a[bk._SWITCHES] += sw
                # the piece's samples; its last is the next piece's first (but the run's)
                last = steps + 1 if k0 + steps == nsteps else steps
                for k in range(last):
                    kg = k0 + k
                    z = Z[k]
                    qk = Q[k]
                    cd = codes[k]
                    theta = z[cfg.i_head]
                    delta = bk._dot(oc[s, 0], z, od[s, 0], qk)
                    out = nl._body(
                        z[body[0]], z[body[1]], z[body[2]], speed[s], delta, 0.0, par[s], targs
                    )
                    use_f = abs(out[5]) / max(mu * out[7], tiny)
                    use_r = abs(out[6]) / max(mu * out[8], tiny)
                    volt = 0.0
                    cur = 0.0
                    if cfg.motor:
                        rate = bk._dot(oc[s, 1], z, od[s, 1], qk)
                        volt = qk[cfg.i_volt]
                        cur = bk._dot(oc[s, 3], z, od[s, 3], qk)
                    elif digital:
                        rate = 0.0  # held between samples, jumps at them
                    else:
                        # the steering angle follows the channels: q̇_k = W_k ż + Σ_j C_kj q̇_j
                        # while channel k is linear, with ż = A z + B_q q + N(z) (as
                        # simulate() forms it)
                        for i in range(n):
                            ue[i] = z[i]
                        ue[n] = XY[k, 0]
                        ue[n + 1] = XY[k, 1]
                        g = nl._forcing(kg * h, ue, cd, qk, False, c)
                        for i in range(n):
                            v = g[i]
                            for j in range(n):
                                v += A[s, i, j] * z[j]
                            for j in range(K):
                                v += Bq[s, i, j] * qk[j]
                            zd[i] = v
                        cc = cd
                        rate = 0.0
                        for kk in range(K):
                            linear = (cc % 3) == 1
                            cc //= 3
                            v = 0.0
                            for i in range(n):
                                v += Ws[kk, i] * zd[i]
                            for j in range(kk):
                                v += Cqs[kk, j] * qd[j]
                            qd[kk] = v if linear else 0.0
                            rate += dd[s, kk] * qd[kk]
                    x = theta * run.xscale
                    sig = (
                        x,
                        z[cfg.i_ref] - theta,
                        theta,
                        delta,
                        rate,
                        out[4],
                        volt,
                        cur,
                        1.0 if abs(x - run.xf) > run.band else 0.0,
                        1.0 if ((cd // sdiv) % 3) != 1 else 0.0,
                        1.0 if cfg.i_volt >= 0 and ((cd // vdiv) % 3) != 1 else 0.0,
                        use_f,
                        use_r,
                        1.0 if max(use_f, use_r) >= _GRIP_SATURATED else 0.0,
                    )
                    bk.update_metrics(a, carry, kg, sig, prev, run)
                    prev = sig
                    te = cfg.trace_every
                    if te > 0 and kg % te == 0 and ntr < traces.shape[1]:
                        traces[s, ntr, 0] = theta
                        traces[s, ntr, 1] = delta
                        traces[s, ntr, 2] = volt if cfg.motor else np.nan
                        ntr += 1
                k0 += steps

    return run_chunk


_NO_SIGNALS = bk._NO_SIGNALS
_GRIP_SATURATED = GRIP_SATURATED
_DIGEST = bk._source_digest(
    "kernels.py",
    "accumulators.py",
    "nonlinear.py",
    "backends/nonlinear.py",
    "../models/tires.py",
    "../models/single_track.py",
)
_run_chunk = _make(_DIGEST)

"""The general backend: the reference kernel, for every piecewise-linear loop family.

Each scenario is stepped by :func:`headingctl.sim.kernels.batch_run` exactly as the
single-scenario engine steps it (the same mode codes, ladders and bisection of every
switch; the sampled-data step for a digital controller), while its accumulators fold the
samples. The scenarios go in calls of up to ``chunk_size``, run on numba's number of
threads (the kernel releases the GIL), while this thread assembles the next call.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
from scipy.linalg import expm

from .. import kernels as bk
from ..stepping import LADDER_DEPTH, MAX_SWITCHES_PER_STEP
from . import DEPLOYED, Family, Job, Piece, run_in_calls

__all__ = ["GeneralBackend"]


class GeneralBackend:
    """The reference: :func:`headingctl.sim.kernels.batch_run`, any piecewise-linear family,
    traces too."""

    name = "general"

    def supports(self, family: Family) -> str | None:
        """Every family of a piecewise-linear plant (it steps the loop as assembled: for a
        plant with ``derivatives`` that would be its linearisation), but a deployed
        controller (its kernel samples the exact signals and applies the command at once)."""
        if not family.piecewise_linear:
            return f"the {family.plant} plant (not piecewise linear)"
        if family.deployed:
            return DEPLOYED
        return None

    def run(self, job: Job) -> Iterator[Piece]:
        """Run the job's scenarios in calls; yield each call's rows as it finishes."""
        return run_in_calls(job, _prepare, small=1)


def _prepare(job: Job, idx: slice) -> tuple[Any, tuple[np.ndarray, np.ndarray | None]]:
    """The kernel call on scenarios idx, and the rows (and traces) it fills."""
    loop = job.loops(idx)
    s_n, n, _ = loop.A.shape
    K = loop.W.shape[1]
    lay = loop.layout
    digital = job.family.digital
    h = job.metric.h
    if digital:
        big = np.zeros((s_n, n + K, n + K))
        big[:, :n, :n], big[:, :n, n:] = loop.A, loop.Bq
        E = expm(big * h)
        Phi = np.ascontiguousarray(E[:, :n, :n])
        Gam = np.ascontiguousarray(E[:, :n, n:])
        Mall = np.zeros((s_n, 1, 1, 1))
    else:
        Mall = np.ascontiguousarray(loop.mode_matrices())
        Phi = Gam = np.zeros((s_n, 1, 1))
    oc, od = job.outputs(loop)
    z0 = np.zeros(n)
    z0[lay.index("one")] = 1.0
    arr = bk.BatchArrays(
        Mall=Mall,
        Phi=Phi,
        Gam=Gam,
        W=loop.W,
        Cq=loop.Cq,
        lim=loop.limits,
        WA=np.ascontiguousarray(loop.W @ loop.A),
        WB=np.ascontiguousarray(loop.W @ loop.Bq),
        out_c=oc,
        out_d=od,
        z0=z0,
        r_grid=job.r_grid,
    )
    te = job.trace_every
    ntr = (job.metric.npts - 1) // te + 1 if te > 0 else 0
    cfg = bk.BatchConfig(
        J=LADDER_DEPTH,
        nsub=job.nsub,
        digital=digital,
        motor=job.family.voltage_driven,
        i_ref=lay.index("reference"),
        i_rate=lay.index("reference_rate"),
        i_head=lay.index("heading"),
        max_events=MAX_SWITCHES_PER_STEP,
        trace_every=te,
    )
    acc = np.empty((s_n, bk.NACC))
    traces = np.full((s_n, ntr, 3), np.nan)
    return (lambda: bk.batch_run(arr, cfg, job.metric, traces, acc)), (acc, traces if ntr else None)

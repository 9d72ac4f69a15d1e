"""The deployed backend: the batch engine with the digital controller as deployed.

A batch with a :class:`~headingctl.control.deployment.Deployment` whose delay,
quantisation or noise is on (``simulate_batch(..., deployment=...)``; ``sweep`` and
``design --robust`` with ``--delay-samples`` …) is a *deployed* family
(:attr:`~headingctl.sim.backends.Family.deployed`). Its scenarios cannot be stepped by
the kernels, which sample the exact signals and apply each command at once; here each
scenario is run as :func:`~headingctl.sim.deployed.simulate_deployed` runs it — the
streaming controller closing the loop one sample at a time through the held-input loop,
with the deployment's sensors before it and its delay after it — and its accumulators
are those :func:`~headingctl.analysis.step_metrics` computes from that run
(:func:`~headingctl.analysis.metrics.run_accumulators`). So a batch's metrics are a loop
of single deployed runs', to the rounding of one interpolation of the settling time
(the engine finalises on the grid k h, ``step_metrics`` on the run's times).

Each scenario's noise is its own: scenario i draws from the deployment's seed and i
(:meth:`~headingctl.control.deployment.Deployment.for_scenario`; the job's ``scenario``
builds both).

The cost is the single deployed run's, one engine call per controller sample (500 for
a 5 s run at 100 Hz; ``benchmarks/bench_deployed.py`` measures it), in this thread (the
calls hold the GIL for most of their time, so threads would not help; ``sweep
--workers`` runs chunks in processes).
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator

import numpy as np

from ..accumulators import ACCUMULATORS
from . import Family, Job, Piece

__all__ = ["PIECE_SCENARIOS", "DeployedBackend"]

#: Scenarios per piece handed back to the engine (about 1 s of work at 100 Hz): the
#: progress a caller sees.
PIECE_SCENARIOS = 32


class DeployedBackend:
    """Deployed families only: each scenario through :func:`~headingctl.sim.simulate_deployed`."""

    name = "deployed"

    def supports(self, family: Family) -> str | None:
        """None for a deployed family (every plant, reference, with or without traces)."""
        if not family.deployed:
            return "an ideal controller (no delay, quantisation or noise): the kernels run it"
        return None

    def run(self, job: Job) -> Iterator[Piece]:
        """Run the scenarios one after another; yield their rows every
        :data:`PIECE_SCENARIOS`."""
        from ...analysis.metrics import run_accumulators  # above the engines: at run time
        from ..deployed import simulate_deployed

        scenario = job.scenario
        assert scenario is not None, "a deployed family's job builds its scenarios"
        S = len(job)
        te = job.trace_every
        ntr = job.traces_per_run
        for lo in range(0, S, PIECE_SCENARIOS):
            idx = np.arange(lo, min(S, lo + PIECE_SCENARIOS))
            acc = np.empty((idx.size, len(ACCUMULATORS)))
            traces = np.full((idx.size, ntr, 3), np.nan) if ntr else None
            for row, i in enumerate(idx):
                sc, deployment = scenario(int(i))
                with warnings.catch_warnings():
                    # the batch's inputs were the caller's to warn about (as plan's
                    # assembly does not warn either); an unstable run is flagged
                    warnings.simplefilter("ignore")
                    result = simulate_deployed(sc, deployment)
                a = run_accumulators(result, band=job.metric.band)
                acc[row] = [a[x.name] for x in ACCUMULATORS]
                if traces is not None:
                    traces[row, :, 0] = result.heading[::te]
                    traces[row, :, 1] = result.steering_angle[::te]
                    traces[row, :, 2] = result.motor_voltage[::te]
            yield idx, acc, traces

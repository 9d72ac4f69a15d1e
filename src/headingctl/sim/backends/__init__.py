"""Backends of the batch engine: what runs a batch's scenarios, chosen by capability.

The batch engine (:func:`~headingctl.sim.batch.simulate_batch`) describes a batch as a
:class:`Job` — its loop family, its scenarios and how to assemble them, its grid and the
constants of its metrics — and hands it to the first backend of :data:`BACKENDS` that
supports the family. A backend runs the scenarios and yields their accumulator rows
(:mod:`headingctl.sim.accumulators`) piece by piece; the engine finalises each piece
while the backend runs the next.

- :class:`~headingctl.sim.backends.general.GeneralBackend` is the reference for the
  piecewise-linear plants: the general kernel of :mod:`headingctl.sim.kernels`, for every
  such family (and traces).
- :class:`~headingctl.sim.backends.nonlinear.NonlinearBackend` runs the plants with
  nonlinear ``derivatives`` (the nonlinear single-track): each scenario integrated by the
  single-scenario nonlinear engine's compiled integrator (:mod:`headingctl.sim.nonlinear`),
  its accumulators folded per output sample as the general kernel folds them, the tires'
  (friction use, grip saturation) too; every actuator, continuous and digital controllers,
  traces.
- :class:`~headingctl.sim.backends.deployed.DeployedBackend` runs the batches whose digital
  controller is deployed with a computation delay, quantised or noisy measurements
  (:class:`~headingctl.control.deployment.Deployment`): each scenario as
  :func:`~headingctl.sim.deployed.simulate_deployed` runs it, one sample at a time. It is
  first in the registry and takes no other family; the others never see a deployed one.
- :class:`~headingctl.sim.backends.fast.FastBackend` is an optional accelerator for the
  families it supports (continuous controller, motor actuator, constant reference, no
  traces): a kernel compiled for the family's sizes that advances groups of scenarios
  together. If it cannot be built or compiled, the engine warns once
  (:class:`BackendUnavailableWarning`) and runs the next backend.

A backend is any object with ``name``, ``supports(family)`` (None, or the reason it does
not) and ``run(job)``; registering one is a line in :func:`_register` (the
registry :data:`BACKENDS` keeps them in order of preference).
"""

from __future__ import annotations

import warnings
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any, Protocol

import numba
import numpy as np

from ...control.loop import LoopModel
from ...params import LoopParams
from ...registry import Registry
from ..kernels import MetricRun

__all__ = [
    "BACKENDS",
    "Backend",
    "BackendPendingError",
    "BackendUnavailableError",
    "BackendUnavailableWarning",
    "Family",
    "Job",
    "Piece",
    "pipelined",
    "run",
    "tapered",
]


@dataclass(frozen=True, slots=True, kw_only=True)
class Family:
    """What a backend needs to know to say whether it can run a batch.

    A backend decides from the capabilities (``voltage_driven``, ``actuator_states``,
    ``piecewise_linear``, …), never from the names, which are for messages only.
    """

    plant: str  #: the plant's registry name
    actuator: str  #: the actuator's registry name
    voltage_driven: bool  #: the actuator is driven by a motor voltage (voltage, current exist)
    actuator_states: tuple[str, ...]  #: the actuator's states, in order
    piecewise_linear: bool  #: the plant is linear (the exact piecewise-linear engine applies)
    digital: bool  #: digital controller (zero-order hold)
    constant_reference: bool  #: the reference is the same at every grid point
    traces: bool  #: decimated traces are asked for
    #: the digital controller is deployed with a delay, quantised or noisy measurements
    #: (the job's ``deployment``): only a backend that simulates those may run it
    deployed: bool = False

    @classmethod
    def of(cls, plant: str, actuator: str, **flags: bool) -> Family:
        """The family of a plant and an actuator by registry name, with the run's ``flags``
        (``digital``, ``constant_reference``, ``traces``, ``deployed``)."""
        from ...models.actuators import ACTUATORS
        from ...models.plants import PLANTS

        a = ACTUATORS.resolve(actuator)
        p = PLANTS.resolve(plant)
        return cls(
            plant=p.name,
            actuator=a.name,
            voltage_driven=a.input == "motor_voltage",
            actuator_states=tuple(a.states),
            piecewise_linear=getattr(p, "derivatives", None) is None,
            **flags,
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class Job:
    """A batch, as the engine hands it to a backend.

    Attributes
    ----------
    family : Family
    params : LoopParams
        The S scenarios' parameters, in the caller's order.
    gains : mapping of str to ndarray (S,)
        The controller's gains per scenario (taken along with ``params``).
    assemble : callable
        ``assemble(params, gains) -> LoopModel``: the loops of some of the scenarios.
    outputs : callable
        ``outputs(loop) -> (c (S, 4, n), d (S, 4, K))``: the output rows (steering angle,
        steering rate, lateral acceleration, motor current) = c·z + d·q of a loop.
    r_grid : ndarray (npts,)
        The reference at the grid points [rad].
    nsub : int
        Steps per controller sample (digital).
    metric : MetricRun
        The constants of the metrics' accumulators (grid, step, normalisation, band).
    chunk_size : int
        Most scenarios assembled at once (bounds memory).
    trace_every : int
        Keep heading, steering angle and voltage every this many steps (0: none).
    plant : Plant
        The plant block (configured, e.g. with its tire model); the loops are its own.
    scenario : callable, optional
        ``scenario(i) -> (Scenario, Deployment)``: scenario i (caller's order) as the
        single-scenario engine runs it, and its deployment (noise seeded for it); for a
        deployed family (see :class:`Family`), None otherwise.
    """

    family: Family
    params: LoopParams
    gains: Mapping[str, np.ndarray]
    assemble: Callable[[LoopParams, Mapping[str, np.ndarray]], LoopModel]
    outputs: Callable[[LoopModel], tuple[np.ndarray, np.ndarray]]
    r_grid: np.ndarray
    nsub: int
    metric: MetricRun
    chunk_size: int
    trace_every: int
    plant: Any = None
    scenario: Callable[[int], tuple[Any, Any]] | None = None

    def __len__(self) -> int:
        return len(self.params)

    @property
    def traces_per_run(self) -> int:
        """Trace samples kept per scenario (0: none)."""
        te = self.trace_every
        return (self.metric.npts - 1) // te + 1 if te > 0 else 0

    def loops(self, index: slice | np.ndarray) -> LoopModel:
        """The assembled loops of the scenarios at ``index`` (caller's order)."""
        return self.assemble(self.params.take(index), {k: v[index] for k, v in self.gains.items()})


#: A finished piece of a batch: the positions of its scenarios in the caller's order, their
#: accumulator rows (m, NACC) and their traces (m, T, 3) or None.
Piece = tuple[np.ndarray, np.ndarray, np.ndarray | None]


class BackendUnavailableError(RuntimeError):
    """A backend that supports a family could not be built or compiled for it."""


class BackendPendingError(BackendUnavailableError):
    """A backend's code for a family is being prepared elsewhere: the next backend runs the
    batch, without a warning (see :func:`~headingctl.sim.backends.fast.set_compile_policy`)."""


class BackendUnavailableWarning(RuntimeWarning):
    """A backend could not run a batch; the next one did."""


class Backend(Protocol):
    """Runs the scenarios of a batch (see the module docstring)."""

    name: str

    def supports(self, family: Family) -> str | None:
        """None if it runs this family, else why not."""
        ...

    def run(self, job: Job) -> Iterator[Piece]:
        """The batch's pieces as they finish (each scenario once).

        Raises :class:`BackendUnavailableError` before the first piece if it cannot run.
        """
        ...


def run(job: Job, backends: Iterable[Backend] | None = None) -> Iterator[Piece]:
    """The job's pieces from the first backend that supports its family and can run it."""
    for b in BACKENDS if backends is None else backends:
        if b.supports(job.family) is not None:
            continue
        pieces = b.run(job)
        try:
            first = next(pieces, None)
        except BackendPendingError:
            continue
        except BackendUnavailableError as e:
            if (b.name, job.family) not in _WARNED:  # one line, once per family
                _WARNED.add((b.name, job.family))
                warnings.warn(
                    BackendUnavailableWarning(f"{e}; the batch runs on the next backend instead"),
                    stacklevel=3,
                )
            continue
        if first is not None:
            yield first
            yield from pieces
        return
    # the general backend runs every piecewise-linear family, the nonlinear one the others
    raise RuntimeError(f"no backend runs {job.family}")


def tapered(S: int, size: int, workers: int, small: int = 256) -> list[slice]:
    """0..S in slices of ``size``, the last 2 ``workers`` slices' worth (and the rest) in quarters.

    The threads take calls as they finish; at the end one may still run a whole call
    while the others have none left. Short calls at the end (a quarter of ``size``, at
    least ``small``) shorten that wait.
    """
    head = max(0, S - 2 * workers * size) // size * size  # whole slices only
    small = max(small, size // 4)
    return [slice(lo, min(S, lo + size)) for lo in range(0, head, size)] + [
        slice(lo, min(S, lo + small)) for lo in range(head, S, small)
    ]


#: Why a backend that samples the exact signals declines a deployed controller's family.
DEPLOYED = "a deployed controller (delay, quantised or noisy measurements)"


def run_in_calls(
    job: Job, prepare: Callable[[Job, slice], tuple[Callable[[], Any], Any]], small: int
) -> Iterator[Piece]:
    """A job's scenarios in calls of ``prepare`` on numba's threads, rows in order.

    Calls of ``job.chunk_size`` at most, and enough of them to keep every thread busy to the
    end (:func:`tapered`, its last calls no smaller than ``small``), prepared on this thread
    while the others run (:func:`pipelined`).
    """
    S = len(job)
    workers = numba.get_num_threads()
    size = min(job.chunk_size, max(1, -(-S // (4 * workers))))
    calls = tapered(S, size, workers, small=small)
    for idx, (acc, tr) in pipelined(calls, lambda idx: prepare(job, idx), workers):
        yield np.arange(idx.start, idx.stop), acc, tr


def pipelined(
    calls: list[Any], prepare: Callable[[Any], tuple[Callable[[], Any], Any]], workers: int
) -> Iterator[tuple[Any, Any]]:
    """Run ``prepare``d kernel calls on ``workers`` threads; yield (call, result) in order.

    ``prepare(call)`` returns a function of no arguments that runs the kernel (without
    the GIL) and what to yield with the call; this thread prepares the next call while
    the threads run (one ahead of them, so that a thread that finishes takes it at once).
    """
    pending: deque[tuple[Any, Any, Any]] = deque()
    with ThreadPoolExecutor(max_workers=workers) as pool:
        for call in calls:
            fn, out = prepare(call)
            pending.append((call, out, pool.submit(fn)))
            if len(pending) > workers:
                yield _done(pending)
        while pending:
            yield _done(pending)


def _done(pending: deque[tuple[Any, Any, Any]]) -> tuple[Any, Any]:
    call, out, f = pending.popleft()
    f.result()  # raises what the kernel raised
    return call, out


#: The backends, in order of preference (the first that supports a family runs it): the
#: deployed one first (it takes the deployed families only); the general kernel, which runs
#: every piecewise-linear family, last.
BACKENDS: Registry[Backend] = Registry("batch backend")


def _register() -> None:
    from .deployed import DeployedBackend
    from .fast import FastBackend
    from .general import GeneralBackend
    from .nonlinear import NonlinearBackend

    BACKENDS.add(DeployedBackend())
    BACKENDS.add(FastBackend())
    BACKENDS.add(NonlinearBackend())
    BACKENDS.add(GeneralBackend())


_register()
_WARNED: set[tuple[str, Family]] = set()

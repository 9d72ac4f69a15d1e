"""Batch engine: many scenarios of one loop family, in chunks, on all cores.

:func:`simulate_batch` runs S scenarios that share the loop structure (plant
kind, actuator kind, controller structure, time semantics, reference and
horizon) and differ in any parameter — speed, gains, vehicle, tires, actuator.
Each scenario is stepped exactly as :func:`~headingctl.sim.simulate` steps it (a
digital controller deployed with a delay, quantised or noisy measurements: as
:func:`~headingctl.sim.simulate_deployed` runs it, on the ``deployed`` backend),
and its step metrics are accumulated on the fly, so memory stays bounded:
scenarios go through in chunks, and traces are kept only when asked for,
decimated.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from ..control import CONTROLLERS, CascadedP
from ..control.deployment import Deployment
from ..control.loop import LoopModel, assemble
from ..errors import CriticalSpeedWarning, ParameterError
from ..models.actuators import ACTUATORS
from ..models.plants import PLANTS
from ..params import LoopParams
from . import backends
from . import kernels as bk
from .accumulators import INDEX, METRIC_NAMES, finalise
from .backends.deployed import DeployedBackend
from .backends.general import GeneralBackend
from .backends.nonlinear import NonlinearBackend
from .engine import Scenario, check_grid
from .reference import Reference
from .stepping import refuse_digital_states

#: The signals the kernels read through :func:`_outputs`, in its row order.
OUTPUT_ROWS = ("steering_angle", "steering_rate", "lateral_acceleration", "motor_current")

__all__ = ["METRIC_NAMES", "BatchMetrics", "BatchResult", "plan", "simulate_batch"]

#: The reference backends, without the fast one's accelerator (``use_fast_path=False``).
_REFERENCE = (DeployedBackend(), NonlinearBackend(), GeneralBackend())


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class BatchMetrics(Mapping[str, np.ndarray]):
    """The step metrics of S scenarios: a record of arrays (S,) with the field names of
    :class:`~headingctl.analysis.StepMetrics`, and ``switches``.

    NaN where a figure does not apply or the run is unstable / unsettled (see ``stable``,
    ``settled`` and ``reason``); the settling convention is always ``"target"``. As a
    mapping it holds the per-scenario arrays (:data:`METRIC_NAMES`, in order), so
    ``metrics["settling_time"]`` and ``dict(metrics)`` work as on a table's columns.
    """

    rise_time: np.ndarray
    settling_time: np.ndarray
    overshoot_percent: np.ndarray
    steady_state_error: np.ndarray
    peak_steering_angle: np.ndarray
    peak_steering_rate: np.ndarray
    peak_voltage: np.ndarray
    voltage_saturated_fraction: np.ndarray
    steering_saturated_fraction: np.ndarray
    peak_current: np.ndarray
    peak_lateral_acceleration: np.ndarray
    peak_friction_use_front_axle: np.ndarray
    peak_friction_use_rear_axle: np.ndarray
    grip_saturated_fraction: np.ndarray
    iae: np.ndarray
    stable: np.ndarray
    settled: np.ndarray
    reason: np.ndarray
    switches: np.ndarray  #: mode switches resolved by the engine, per scenario
    convention: str
    band: float

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in METRIC_NAMES:
            raise KeyError(name)
        return getattr(self, name)

    def __iter__(self) -> Iterator[str]:
        return iter(METRIC_NAMES)

    def __len__(self) -> int:
        return len(METRIC_NAMES)


assert tuple(f.name for f in fields(BatchMetrics))[:-2] == METRIC_NAMES


@dataclass(frozen=True, slots=True, kw_only=True)
class BatchResult:
    """Metrics (and optionally decimated traces) of S scenarios.

    Attributes
    ----------
    metrics : BatchMetrics
        One array of shape (S,) per metric.
    trace_time : ndarray or None [s]
    traces : ndarray or None, shape (S, T, 3)
        Heading [rad], steering angle [rad] and motor voltage [V] (NaN with
        the ideal actuator) every ``trace_every`` steps.
    params : LoopParams
    """

    metrics: BatchMetrics
    trace_time: np.ndarray | None
    traces: np.ndarray | None
    params: LoopParams

    def __len__(self) -> int:
        return len(self.params)


def _outputs(loop: Any) -> tuple[np.ndarray, np.ndarray]:
    """Linear output rows: steering angle, steering rate, lateral acceleration, current.

    From the loop's signal rows (:attr:`~headingctl.control.loop.LoopModel.signals`); a
    signal the loop does not have (the ideal actuator's rate and current) is a zero row.
    """
    S, n, _ = loop.A.shape
    K = loop.W.shape[1]
    c = np.zeros((S, 4, n))
    d = np.zeros((S, 4, K))
    for k, name in enumerate(OUTPUT_ROWS):
        r = loop.signals.get(name)
        if r is not None:
            c[:, k], d[:, k] = r.c, r.d
    return c, d


def _finalise(acc: np.ndarray, **run: Any) -> dict[str, np.ndarray]:
    """Accumulator rows (m, NACC) → the metrics (:func:`~headingctl.sim.accumulators.finalise`)."""
    return finalise({name: acc[:, k] for name, k in INDEX.items()}, **run)


def plan(
    params: LoopParams,
    *,
    kp: Any,
    inner_gain: Any,
    yaw_rate_gain: Any = 0.0,
    controller: str = "cascaded-p",
    gains: Mapping[str, Any] | None = None,
    plant: str = "dynamic",
    actuator: str = "motor",
    reference: Reference | None = None,
    duration: float = 5.0,
    step: float = 1e-3,
    sample_rate: float | None = None,
    band: float = 0.02,
    chunk_size: int = 2048,
    trace_every: int = 0,
    deployment: Deployment | None = None,
    scenario_index: Any = None,
) -> tuple[backends.Job, dict[str, Any]]:
    """The batch :func:`simulate_batch` runs, as a backend receives it, and the constants
    of its finalisation (see :func:`~headingctl.sim.accumulators.finalise`).

    The arguments are :func:`simulate_batch`'s; they are checked here.
    """
    from ..units import DEG

    ref = reference if reference is not None else Reference.step(20.0 * DEG)
    if not isinstance(chunk_size, int) or chunk_size < 1:
        raise ParameterError("chunk_size", chunk_size, "a whole number >= 1")
    h, nsteps, nsub = check_grid(duration, step, sample_rate)  # the ranges simulate() has
    S = len(params)
    kind = CONTROLLERS.resolve(controller)
    extra = dict(gains or {})
    common = {"kp": kp, "inner_gain": inner_gain, "yaw_rate_gain": yaw_rate_gain}
    if clash := sorted(set(extra) & set(common)):
        raise ParameterError("gains", clash[0], "given once: as a keyword or in gains, not both")
    per = {
        k: np.broadcast_to(np.asarray(v, float), (S,))
        for k, v in {**common, **extra}.items()
        if v is not None  # an optional gain left to the controller's default
    }
    kind(**per)  # validate all gains once (and refuse a gain the controller has not)
    t = np.arange(nsteps + 1) * h
    r_grid = ref.sample(t)
    scale = float(np.max(np.abs(r_grid)))
    step_size = float(r_grid[-1])
    is_step = abs(step_size) > 1e-9 * scale
    sign = 1.0 if step_size >= 0 else -1.0
    xf = sign * step_size / scale
    npts = nsteps + 1
    ref_flat = bool(np.ptp(r_grid[npts // 3 :]) == 0)
    digital = sample_rate is not None
    # the motor's figures (voltage, current) where the actuator is driven by a voltage
    motor = ACTUATORS.resolve(actuator).input == "motor_voltage"
    block = PLANTS.resolve(plant)
    # the tires' figures (friction use) where the plant's tires saturate
    grip = getattr(block, "derivatives", None) is not None
    metric_run = bk.metric_run(
        npts=npts,
        h=h,
        sign=sign,
        scale=scale,
        xf=xf,
        band=band,
        is_step=is_step,
        motor=motor,
        grip=grip,
    )
    ideal = not motor
    jumps = ideal and (digital or r_grid[0] != 0.0)
    ntr = (nsteps // trace_every + 1) if trace_every > 0 else 0
    scenario = _deployed_scenarios(
        params,
        deployment,
        scenario_index,
        kind=kind,
        gains=per,
        plant=block,
        actuator=actuator,
        reference=ref,
        duration=duration,
        step=step,
        sample_rate=sample_rate,
    )
    family = backends.Family.of(
        block,
        actuator,
        digital=digital,
        constant_reference=bool(np.all(r_grid == r_grid[0])),
        traces=ntr > 0,
        deployed=scenario is not None,
    )
    fin = dict(
        h=h,
        npts=npts,
        scale=scale,
        band=band,
        is_step=is_step,
        xf=xf,
        ref_flat=ref_flat,
        motor=motor,
        jumps=jumps,
        grip=grip,
    )

    def assembled(p: LoopParams, g: Mapping[str, np.ndarray]) -> LoopModel:
        # a plant with derivatives: the backend adds its residual to the linearisation's loop
        return assemble(
            p, controller=kind(**g), plant=block, actuator=actuator, warn=False, residual=grip
        )

    if digital:  # as simulate() does: a sampled controller with states is not simulated yet
        one = params.take(np.arange(min(S, 1)))
        refuse_digital_states(assembled(one, {k: v[: len(one)] for k, v in per.items()}))

    job = backends.Job(
        family=family,
        params=params,
        gains=per,
        assemble=assembled,
        outputs=_outputs,
        r_grid=r_grid,
        nsub=nsub,
        metric=metric_run,
        chunk_size=chunk_size,
        trace_every=trace_every,
        plant=block,
        scenario=scenario,
    )
    return job, fin


def _deployed_scenarios(
    params: LoopParams,
    deployment: Deployment | None,
    scenario_index: Any,
    *,
    kind: Any,
    gains: Mapping[str, np.ndarray],
    plant: Any,
    actuator: Any,
    reference: Reference,
    duration: float,
    step: float,
    sample_rate: float | None,
) -> Callable[[int], tuple[Scenario, Deployment]] | None:
    """``scenario(i) -> (Scenario, Deployment)`` for a batch deployed with an effect on
    (None without a deployment or with an ideal one: the batch runs as it always has).

    A deployment of any kind is checked as :func:`~headingctl.sim.simulate_deployed`
    checks a scenario's: a digital controller, the motor, the cascaded P.
    """
    if deployment is None:
        if scenario_index is not None:
            raise ParameterError(
                "scenario_index", "given", "omitted without a deployment (it numbers the noise)"
            )
        return None
    if not isinstance(deployment, Deployment):
        raise ParameterError("deployment", deployment, "a Deployment or None")
    if sample_rate is None:
        raise ParameterError(
            "sample_rate",
            None,
            "a digital controller's rate (Hz) with a deployment: a computation delay and "
            "quantised or noisy samples belong to a digital controller",
        )
    act = ACTUATORS.resolve(actuator)
    if act.name != "motor":
        raise ParameterError(
            "actuator",
            act.name,
            '"motor" with a deployment (the deployed controller drives '
            "its voltage and reads its angle)",
        )
    if kind is not CascadedP:
        raise ParameterError(
            "controller", kind.__name__, "the cascaded P (cascaded-p) with a deployment"
        )
    S = len(params)
    if scenario_index is None:
        numbers = np.arange(S)
    else:
        numbers = np.asarray(scenario_index)
        if (
            numbers.shape != (S,)
            or not np.issubdtype(numbers.dtype, np.integer)
            or (S and numbers.min() < 0)
        ):
            raise ParameterError(
                "scenario_index",
                f"shape {numbers.shape}, {numbers.dtype}",
                f"whole numbers >= 0, one per scenario ({S})",
            )
    if deployment.ideal:
        return None  # the ideal sampled controller: today's batch, bit for bit
    tire = getattr(plant, "tire", None)

    def scenario(i: int) -> tuple[Scenario, Deployment]:
        sc = Scenario(
            setup=params.setup_at(i, tire_model=tire),
            speed=float(params.speed[i]),
            controller=kind(**{k: float(v[i]) for k, v in gains.items()}),
            plant=plant,
            actuator=act.name,
            reference=reference,
            duration=duration,
            step=step,
            sample_rate=sample_rate,
        )
        return sc, deployment.for_scenario(int(numbers[i]))

    return scenario


def simulate_batch(
    params: LoopParams,
    *,
    kp: Any,
    inner_gain: Any,
    yaw_rate_gain: Any = 0.0,
    controller: str = "cascaded-p",
    gains: Mapping[str, Any] | None = None,
    plant: str = "dynamic",
    actuator: str = "motor",
    reference: Reference | None = None,
    duration: float = 5.0,
    step: float = 1e-3,
    sample_rate: float | None = None,
    band: float = 0.02,
    chunk_size: int = 2048,
    trace_every: int = 0,
    progress: Callable[[int], None] | None = None,
    use_fast_path: bool = True,
    deployment: Deployment | None = None,
    scenario_index: Any = None,
) -> BatchResult:
    """Simulate S scenarios of the double-loop controller and return their step metrics.

    Parameters
    ----------
    params : LoopParams
        S scenarios' physical parameters (see :meth:`LoopParams.from_setup`).
    kp, inner_gain, yaw_rate_gain : float or ndarray (S,)
        Controller gains (see :class:`~headingctl.control.CascadedP`).
    controller : str
        The controller kind, by its name in
        :data:`~headingctl.control.controllers.CONTROLLERS` (default the cascaded P).
    gains : mapping of str to float or ndarray (S,), optional
        The kind's other gains by field name, e.g. ``{"ki": 0.4}`` for ``"cascaded-pi"``
        (None values are left to the controller's defaults).
    plant, actuator : str or block
        The loop family: names in :data:`~headingctl.models.plants.PLANTS` and
        :data:`~headingctl.models.actuators.ACTUATORS`, or such blocks (e.g. the
        nonlinear plant with a tire model: ``PLANTS["nonlinear"].for_setup(setup)``). A
        plant with nonlinear ``derivatives`` runs on the nonlinear backend (each scenario
        as :func:`~headingctl.sim.simulate` integrates it), and its metrics include the
        tires' friction use.
    reference : Reference, optional
        Shared by all scenarios; default a 20° step.
    duration, step : float [s]
    sample_rate : float [Hz], optional
        Digital controller with zero-order hold; ``None``: continuous.
    band : float
        Settling band as a fraction of the step.
    chunk_size : int
        Scenarios assembled and run together; bounds memory.
    trace_every : int
        Keep heading, steering angle and voltage every this many steps (0: none).
    progress : callable, optional
        Called with the number of scenarios finished after each chunk.
    use_fast_path : bool
        Let the fast backend run the families it supports (see
        :mod:`headingctl.sim.backends`); the results are the same to rounding. False: the
        reference kernels run every family (the general one the piecewise-linear plants,
        the nonlinear one the others).
    deployment : Deployment, optional
        The digital controller as deployed: a computation delay, quantised and noisy
        measurements (:class:`~headingctl.control.deployment.Deployment`), for every
        scenario; it needs ``sample_rate``, the motor and the cascaded P. None or an ideal
        one: the ideal sampled controller (the same numbers as without it, bit for bit).
        With an effect on, each scenario runs as
        :func:`~headingctl.sim.simulate_deployed` runs it (the ``deployed`` backend, one
        engine call per controller sample, some 15-20 times the kernels' time at 100 Hz),
        and its metrics are
        that run's :func:`~headingctl.analysis.step_metrics` (to rounding of the settling
        time's last interpolation).
    scenario_index : array of int (S,), optional
        The number of each scenario in the noise rule: scenario i's noise is seeded by
        :func:`~headingctl.control.deployment.scenario_seed` (deployment.seed,
        scenario_index[i]) (default i). A sweep passes its rows' numbers, so that each
        row's noise is the same whichever chunk it runs in.

    Returns
    -------
    BatchResult
    """
    job, fin = plan(
        params,
        kp=kp,
        inner_gain=inner_gain,
        yaw_rate_gain=yaw_rate_gain,
        controller=controller,
        gains=gains,
        plant=plant,
        actuator=actuator,
        reference=reference,
        duration=duration,
        step=step,
        sample_rate=sample_rate,
        band=band,
        chunk_size=chunk_size,
        trace_every=trace_every,
        deployment=deployment,
        scenario_index=scenario_index,
    )
    S = len(job)
    ntr = job.traces_per_run
    columns = {
        k: np.empty(
            S,
            dtype=object
            if k == "reason"
            else bool
            if k in ("stable", "settled")
            else np.int64
            if k == "switches"
            else float,
        )
        for k in METRIC_NAMES
    }
    traces = np.full((S, ntr, 3), np.nan) if ntr else None
    done = 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CriticalSpeedWarning)  # unstable runs are flagged
        for where, acc, tr in backends.run(job, None if use_fast_path else _REFERENCE):
            # each piece is finalised while the backend runs the next
            for k, v in _finalise(acc, **fin).items():
                columns[k][where] = v
            if traces is not None and tr is not None:
                traces[where] = tr
            done += where.size
            if progress is not None:
                progress(done)
    for v in columns.values():
        v.setflags(write=False)
    metrics = BatchMetrics(**columns, convention="target", band=band)
    t = np.arange(job.metric.npts) * job.metric.h
    return BatchResult(
        metrics=metrics, trace_time=t[::trace_every] if ntr else None, traces=traces, params=params
    )

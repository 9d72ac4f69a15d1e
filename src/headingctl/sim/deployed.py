"""Simulation as deployed: the digital controller with its delay, quantisation and noise.

:func:`simulate_deployed` runs one scenario whose digital controller meets the vehicle
as a :class:`~headingctl.control.deployment.Deployment` says, and returns the same
:class:`~headingctl.sim.engine.SimulationResult` as :func:`~headingctl.sim.simulate`
(so its metrics, CSV and figures are the usual ones, taken from the true signals, not
the measured ones).

How: the scenario's controller is taken out of the loop as the streaming controller
(:class:`~headingctl.control.streaming.StreamingController`, the same law), and
:func:`~headingctl.export.inloop.run_in_loop` closes the loop with it one sample at a
time through the held-input loop, with the deployment's sensors before it and its
delay after it. This costs one engine call per sample: about 50 ms for a 5 s run at
100 Hz (500 samples), against a few ms for the whole run in the engine.

An ideal deployment (no delay, no quantisation, no noise) is the ideal sampled
controller: it runs :func:`~headingctl.sim.simulate` itself, so the result is that
run's, bit for bit. (Through the sample-by-sample path it would agree to rounding,
1e-9 rad, tested.)
"""

from __future__ import annotations

import warnings

import numpy as np

from ..control.controllers.cascaded import CascadedP
from ..control.deployment import Deployment
from ..errors import ParameterError
from .engine import Scenario, SimulationResult, _result, assemble_scenario, check_memory, simulate
from .stepping import Piece

__all__ = ["sample_by_sample", "simulate_deployed"]


def _check(scenario: Scenario) -> CascadedP:
    """The scenario's controller, if it can be deployed (else ParameterError)."""
    sc = scenario
    if sc.sample_rate is None:
        raise ParameterError(
            "sample_rate",
            None,
            "a digital controller's rate (Hz): a computation delay and quantised or noisy "
            "samples belong to a digital controller",
        )
    if sc.actuator != "motor":
        raise ParameterError(
            "actuator", sc.actuator, '"motor" (the deployed controller drives its voltage)'
        )
    c = sc.controller
    if not isinstance(c, CascadedP) or any(
        np.ndim(g) != 0 for g in (c.kp, c.yaw_rate_gain, c.inner_gain)
    ):
        raise ParameterError("controller", c, "a CascadedP with scalar gains")
    return c


def simulate_deployed(scenario: Scenario, deployment: Deployment | None) -> SimulationResult:
    """Simulate ``scenario`` with its digital controller deployed as ``deployment`` says.

    Parameters
    ----------
    scenario : Scenario
        With ``sample_rate`` (a digital controller), the motor actuator and a
        :class:`~headingctl.control.CascadedP` with scalar gains.
    deployment : Deployment or None
        ``None`` or an ideal one: exactly :func:`~headingctl.sim.simulate`.

    Returns
    -------
    SimulationResult
        The true signals. ``steering_command`` and ``motor_voltage`` are the command
        acting at each point (with a delay, the one computed that many samples
        before); ``steering_limited`` and ``voltage_limited`` say where it was at a
        limit.

    Raises
    ------
    ParameterError
        No sample rate, another actuator or controller.
    """
    _check(scenario)
    if deployment is None or deployment.ideal:
        return simulate(scenario)
    return sample_by_sample(scenario, deployment)


def sample_by_sample(scenario: Scenario, deployment: Deployment) -> SimulationResult:
    """:func:`simulate_deployed` through the sample-by-sample path, even when ideal."""
    from ..control.streaming import StreamingController
    from ..export.inloop import run_in_loop

    c = _check(scenario)
    sc = scenario
    own = assemble_scenario(sc)
    check_memory([sc])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the scenario's own checks warned about the rate
        ctrl = StreamingController.from_gains(
            sc.setup,
            kp=float(c.kp),
            yaw_rate_gain=float(c.yaw_rate_gain),
            inner_gain=float(c.inner_gain),
            sample_rate=sc.sample_rate,
        )
    run = run_in_loop(ctrl.update, sc, deployment)
    lay = own.layout
    if run.loop.layout.states != lay.states:  # pragma: no cover - both are plant + actuator
        raise ParameterError("controller", c, "a controller without states of its own")
    h, _n, nsub = sc.grid()
    Z = np.array(run.states)
    # the held-input loop carried the voltage in its reference entries: put the
    # scenario's reference back, as the engine records it (sampled at every grid
    # point, with its slope over the coming step)
    r = sc.reference.sample(run.time)
    Z[:, lay.index("reference")] = r
    rate = np.empty_like(r)
    rate[:-1] = np.diff(r) / h
    rate[-1] = rate[-2]
    Z[:, lay.index("reference_rate")] = rate
    steer, volt = lay.channel("steering_command"), lay.channel("motor_voltage")
    held = np.zeros((Z.shape[0], len(lay.channels)))
    held[:, steer] = run.steering_command
    held[:, volt] = run.motor_voltage
    lim = own.limits[0]
    # each channel's mode digit as the engine codes it: 0 at -limit, 1 linear, 2 at +limit
    digits = np.where(held >= lim, 2, np.where(held <= -lim, 0, 1))
    codes = digits @ (3 ** np.arange(len(lay.channels)))
    piece = Piece(
        time=run.time,
        Z=Z,
        Q=held,
        codes=codes.astype(np.int64),
        switches=0,
        loop=own,
        x_position=run.x_position,
        y_position=run.y_position,
        plant_outputs=run.plant_outputs,  # a plant with derivatives: its tires' signals
    )
    return _result(sc, piece, h, nsub)

"""The closed loop with an external controller in it: a sample at a time through the stepping API.

:func:`run_in_loop` puts any controller that maps :class:`Measurements` to a
:class:`Command` — the streaming controller, the compiled C code
(:mod:`headingctl.export.compiled`), a bridge to a rig — into the simulated loop. The
loop's own controller is :class:`~headingctl.control.controllers.HeldInput`, whose one
channel is the motor voltage held at a commanded value; each sample the runner

1. **measures** the signals at the sample instant from the engine's state (heading,
   yaw rate, motor angle; the speed and the reference of the scenario);
2. **asks** the controller for its command;
3. **applies** the command's voltage, held for one sample
   (``advance(state, reference=V, duration=1/f)``), and repeats.

This is the sampled-data loop ``simulate(Scenario(..., sample_rate=f))`` simulates with
the controller inside, so the two agree to rounding (tested to 1e-9 rad).

A deployment's departures from the ideal sampled controller
(:class:`~headingctl.control.deployment.Deployment`) each have one place here: sensor
effects (noise, encoder and heading quantisation) act in step 1 on the
:class:`Measurements` the controller is given, and a computation delay of N samples in
step 3 on its command (a first-in first-out queue of N commands), both through the
run's :class:`~headingctl.control.deployment.DeployedChannel`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from ..control.controllers.held import HeldInput
from ..control.deployment import Deployment
from ..control.streaming import Command, Measurements
from ..errors import ParameterError
from ..ranges import HEADING

__all__ = ["InLoopRun", "run_in_loop"]


@dataclass(frozen=True, slots=True, kw_only=True)
class InLoopRun:
    """A closed-loop run with an external controller, SI units.

    Attributes
    ----------
    time : ndarray [s]
        The output grid of ``simulate`` for the scenario.
    heading : ndarray [rad]
    yaw_rate : ndarray [rad/s]
    motor_angle : ndarray [rad]
    steering_angle : ndarray [rad]
    motor_voltage : ndarray [V]
        The held voltage at each grid point (the command acting there: with a
        delay, the one computed ``delay_samples`` samples before).
    steering_command : ndarray [rad]
        The steering command of the same command.
    sample_time : ndarray [s]
        The sample instants.
    measurements : tuple of Measurements
        What the controller was given at each sample (after the deployment's sensors).
    commands : tuple of Command
        What it returned.
    states : ndarray
        The loop's augmented state at each grid point (T, n); its reference entries
        hold the commanded voltage (the held-input loop's reference).
    loop : LoopModel
        The held-input loop the states belong to.
    x_position, y_position : ndarray [m]
        Where the vehicle is at each grid point (the engine's positions, as
        ``simulate`` records them).
    plant_outputs : dict of str to ndarray, or None
        A plant with nonlinear derivatives: its outputs at each grid point (lateral
        acceleration, slip angles, axle forces and loads, friction use, speed), as the
        engine gives them; ``None`` for a linear plant.
    """

    time: np.ndarray
    heading: np.ndarray
    yaw_rate: np.ndarray
    motor_angle: np.ndarray
    steering_angle: np.ndarray
    motor_voltage: np.ndarray
    steering_command: np.ndarray
    sample_time: np.ndarray
    measurements: tuple[Measurements, ...] = field(repr=False)
    commands: tuple[Command, ...] = field(repr=False)
    states: np.ndarray = field(repr=False)
    loop: object = field(repr=False)
    x_position: np.ndarray | None = field(default=None, repr=False)
    y_position: np.ndarray | None = field(default=None, repr=False)
    plant_outputs: dict[str, np.ndarray] | None = field(default=None, repr=False)

    @property
    def statuses(self) -> np.ndarray:
        """The status of each sample's command (int)."""
        return np.array([int(c.status) for c in self.commands], dtype=np.int64)


def _hold_scale(limit: float) -> float:
    """A power of two s with limit / s within the references the engine takes."""
    bound = HEADING.high or math.inf
    s = 1.0
    while limit / s >= bound:
        s *= 2.0
    return s


def run_in_loop(
    update: Callable[[Measurements], Command],
    scenario: object,
    deployment: Deployment | None = None,
) -> InLoopRun:
    """Run ``scenario`` with ``update`` as its digital controller, one sample at a time.

    Parameters
    ----------
    update : callable
        Measurements → Command, called once per sample (e.g. ``Controller.update``).
    scenario : Scenario
        With ``sample_rate`` set and the motor actuator; its ``controller`` is
        replaced by ``update``. The reference is sampled at each sample instant, as
        the simulated digital controller samples it.
    deployment : Deployment, optional
        The sensors between the loop and ``update`` and the delay between ``update``
        and the motor (default: none, the ideal sampled controller).

    Returns
    -------
    InLoopRun
    """
    from ..sim.stepping import advance, start

    sc = scenario
    rate = getattr(sc, "sample_rate", None)
    if rate is None:
        raise ParameterError("sample_rate", None, "a digital controller's rate (Hz)")
    if sc.actuator != "motor":
        raise ParameterError("actuator", sc.actuator, '"motor" (the controller drives a voltage)')
    limit = float(sc.setup.actuator.voltage_limit)
    held = replace(sc, controller=HeldInput(scale=_hold_scale(limit)))
    scale = held.controller.scale
    h, nsteps, nsub = held.grid()
    state = start(held)
    loop = state.loop
    rows = {}
    for name in ("heading", "yaw_rate", "motor_angle", "steering_angle"):
        r = loop.signals[name]
        if np.any(r.d != 0.0):  # pragma: no cover - an actuator whose angle follows u at once
            raise ParameterError("plant", name, "a signal that does not follow the input at once")
        rows[name] = r.c[0]

    channel = (Deployment() if deployment is None else deployment).channel()

    def _measure(z: np.ndarray, t: float) -> Measurements:
        # the signals at the sample instant, as the deployment's sensors read them
        return channel.measure(
            Measurements(
                heading=float(z @ rows["heading"]),
                yaw_rate=float(z @ rows["yaw_rate"]),
                motor_angle=float(z @ rows["motor_angle"]),
                speed=float(sc.speed),
                reference=float(sc.reference.sample(np.array([t]))[0]),
            )
        )

    def _apply(cmd: Command) -> Command:
        # the command acting from this sample on (after the deployment's delay)
        if not isinstance(cmd, Command):
            raise ParameterError("update", type(cmd).__name__, "a function returning a Command")
        return channel.apply(cmd)

    Z, meas, cmds, ts, volts, steers = [], [], [], [], [], []
    pieces = []  # the engine's pieces, for the signals it computes besides the state

    def sample(t: float) -> Command:
        m = _measure(np.asarray(state.z), t)
        c = update(m)
        meas.append(m)
        cmds.append(c)
        ts.append(t)
        return _apply(c)

    done = 0
    while done < nsteps:
        steps = min(nsub, nsteps - done)
        c = sample(done * h)  # at the engine's grid point (k0 + k) h
        v = float(c.motor_voltage)
        state, piece = advance(state, reference=v / scale, duration=steps * h)
        Z.append(piece.Z[:-1])  # the last point is the next piece's first
        pieces.append(piece)
        volts.append(np.full(steps, v))
        steers.append(np.full(steps, float(c.steering_command)))
        done += steps
    # the last grid point, with the command the controller gives there if it is a sample
    # instant (as the engine samples it), else the one still held
    Z.append(np.asarray(state.z)[None, :])
    if nsteps % nsub == 0:
        c = sample(nsteps * h)
    volts.append(np.array([float(c.motor_voltage)]))
    steers.append(np.array([float(c.steering_command)]))
    Zs = np.concatenate(Z)

    def joined(values: list[np.ndarray]) -> np.ndarray:
        # each piece's points but its last, which is the next piece's first; the run's last
        return np.concatenate([*(v[:-1] for v in values), values[-1][-1:]])

    extra = pieces[-1].plant_outputs
    plant_outputs = (
        None if extra is None else {k: joined([p.plant_outputs[k] for p in pieces]) for k in extra}
    )
    return InLoopRun(
        time=np.arange(nsteps + 1) * h,
        heading=Zs @ rows["heading"],
        yaw_rate=Zs @ rows["yaw_rate"],
        motor_angle=Zs @ rows["motor_angle"],
        steering_angle=Zs @ rows["steering_angle"],
        motor_voltage=np.concatenate(volts),
        steering_command=np.concatenate(steers),
        sample_time=np.array(ts),
        measurements=tuple(meas),
        commands=tuple(cmds),
        states=Zs,
        loop=loop,
        x_position=joined([p.x_position for p in pieces]),
        y_position=joined([p.y_position for p in pieces]),
        plant_outputs=plant_outputs,
    )

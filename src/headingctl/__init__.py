"""headingctl: from workshop measurements to a verified heading-angle controller.

The public API, in the order a user meets it:

- parameters and identification: :class:`Setup` (and its records), :func:`load_setup`,
  :func:`paper_setup`, :func:`identify`;
- the blocks of the loop: :data:`PLANTS`, :data:`ACTUATORS`, :data:`CONTROLLERS`,
  :class:`CascadedP`, :class:`CascadedPI`;
- simulation: :class:`Scenario`, :func:`simulate`, :class:`SimulationResult`,
  :class:`Reference`, the stepping API :func:`start` / :func:`advance`, and
  :func:`step_metrics` / :class:`StepMetrics`;
- many scenarios: :class:`LoopParams`, :func:`simulate_batch`, :class:`BatchResult`;
- design: :func:`design_at`, :class:`DesignSpec`, :class:`GainSchedule`,
  :func:`load_schedule`, :func:`setup_time_optimal_bound`;
- the controller on the vehicle: :class:`Controller` (the streaming controller, one
  :class:`Measurements` in and one :class:`Command` out per sample, with its
  :class:`ControllerStatus`), written as C by ``headingctl export``
  (:mod:`headingctl.export`); simulated as deployed (a computation delay, quantised and
  noisy sensors) by :func:`simulate_deployed` with a :class:`Deployment`. The protocol
  every controller of the loop follows is :class:`headingctl.control.law.Controller`.

The core (parameters, identification, models, registries) imports only numpy and scipy;
the simulation engine (numba), design and analysis load when first used, and plotting,
python-control, Dask and the web edge only where a function needs them.

Examples
--------
>>> import headingctl as hc
>>> s = hc.paper_setup()
>>> r = hc.simulate(hc.Scenario(setup=s, speed=4.0, controller=hc.CascadedP(
...     kp=0.8, inner_gain=hc.inner_gain_critical(s.actuator))))
>>> round(hc.step_metrics(r).settling_time, 3)
2.707
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import Any

from .errors import CriticalSpeedWarning, HeadingctlError, ParameterError, ParameterFileError
from .identify import Identification, identify
from .models.actuators import ACTUATORS
from .models.plants import PLANTS
from .paper import paper_corner_mass_setup, paper_setup
from .paramfile import load_setup, parse_setup
from .params import (
    Actuator,
    BicycleParams,
    CornerMasses,
    HewsonTire,
    LoopParams,
    Setup,
    Tires,
    Vehicle,
)

try:
    __version__ = version("headingctl")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0+unknown"

#: Names loaded on first use (module attribute lookup, PEP 562), so that ``import
#: headingctl`` stays light: name -> the module that defines it (``module:attribute``
#: where the module's name for it differs).
_LAZY = {
    "Controller": "headingctl.control.streaming:StreamingController",
    "Deployment": "headingctl.control.deployment",
    "simulate_deployed": "headingctl.sim.deployed",
    "Measurements": "headingctl.control.streaming",
    "Command": "headingctl.control.streaming",
    "ControllerStatus": "headingctl.control.streaming",
    "CONTROLLERS": "headingctl.control",
    "CascadedP": "headingctl.control",
    "CascadedPI": "headingctl.control",
    "inner_gain_critical": "headingctl.control",
    "Scenario": "headingctl.sim",
    "SimulationResult": "headingctl.sim",
    "Reference": "headingctl.sim",
    "simulate": "headingctl.sim",
    "start": "headingctl.sim.stepping",
    "advance": "headingctl.sim.stepping",
    "StepMetrics": "headingctl.analysis",
    "step_metrics": "headingctl.analysis",
    "simulate_batch": "headingctl.sim.batch",
    "BatchResult": "headingctl.sim.batch",
    "DesignSpec": "headingctl.design",
    "GainSchedule": "headingctl.design",
    "design_at": "headingctl.design",
    "load_schedule": "headingctl.design",
    "setup_time_optimal_bound": "headingctl.design",
}


def __getattr__(name: str) -> Any:
    where = _LAZY.get(name)
    if where is None:
        raise AttributeError(f"module 'headingctl' has no attribute {name!r}")
    module, _, attribute = where.partition(":")
    value = getattr(importlib.import_module(module), attribute or name)
    globals()[name] = value  # looked up once
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})


__all__ = [
    "ACTUATORS",
    "CONTROLLERS",
    "PLANTS",
    "Actuator",
    "BatchResult",
    "BicycleParams",
    "CascadedP",
    "CascadedPI",
    "Command",
    "Controller",
    "ControllerStatus",
    "CornerMasses",
    "CriticalSpeedWarning",
    "Deployment",
    "DesignSpec",
    "GainSchedule",
    "HeadingctlError",
    "HewsonTire",
    "Identification",
    "LoopParams",
    "Measurements",
    "ParameterError",
    "ParameterFileError",
    "Reference",
    "Scenario",
    "Setup",
    "SimulationResult",
    "StepMetrics",
    "Tires",
    "Vehicle",
    "__version__",
    "advance",
    "design_at",
    "identify",
    "inner_gain_critical",
    "load_schedule",
    "load_setup",
    "paper_corner_mass_setup",
    "paper_setup",
    "parse_setup",
    "setup_time_optimal_bound",
    "simulate",
    "simulate_batch",
    "simulate_deployed",
    "start",
    "step_metrics",
]

"""Simulation: references, the single-scenario engine and its results."""

from .engine import MAX_STEPS, Scenario, SimulationResult, simulate, zoh
from .reference import Reference, ReferenceFileError

__all__ = [
    "MAX_STEPS",
    "Reference",
    "ReferenceFileError",
    "Scenario",
    "SimulationResult",
    "simulate",
    "zoh",
]

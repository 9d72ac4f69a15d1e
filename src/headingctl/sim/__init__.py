"""Simulation: references, the single-scenario engine and its results."""

# first: numba's cache folder is chosen before any compiled function is defined
from . import compiled_cache  # noqa: F401
from .engine import MAX_STEPS, Scenario, SimulationResult, simulate, zoh
from .profile import SpeedProfile, SpeedProfileFileError
from .reference import Reference, ReferenceFileError

__all__ = [
    "MAX_STEPS",
    "Reference",
    "ReferenceFileError",
    "Scenario",
    "SimulationResult",
    "SpeedProfile",
    "SpeedProfileFileError",
    "simulate",
    "zoh",
]

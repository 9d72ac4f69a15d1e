"""Analysis: step metrics of simulation results, and the linearised heading loop."""

from .linear import (
    Margins,
    closed_loop_poles,
    frequency_grid,
    frequency_response,
    margins,
    outer_loop_margins,
    outer_loop_open,
    poles_vs_speed,
)
from .metrics import StepCharacteristics, StepMetrics, step_characteristics, step_metrics

__all__ = [
    "Margins",
    "StepCharacteristics",
    "StepMetrics",
    "closed_loop_poles",
    "frequency_grid",
    "frequency_response",
    "margins",
    "outer_loop_margins",
    "outer_loop_open",
    "poles_vs_speed",
    "step_characteristics",
    "step_metrics",
]

"""Analysis of simulation results: step metrics."""

from .metrics import StepCharacteristics, StepMetrics, step_characteristics, step_metrics

__all__ = ["StepCharacteristics", "StepMetrics", "step_characteristics", "step_metrics"]

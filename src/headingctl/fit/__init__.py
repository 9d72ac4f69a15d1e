"""Fitting the plant and the actuator to logged drives (``headingctl fit``).

:mod:`.logs` reads the logs, :mod:`.estimate` fits the grey-box parameters with their
intervals, :mod:`.validate` cross-validates, estimates the understeer gradient from steady
driving and draws the fits, and :mod:`.vehiclefile` writes the fitted vehicle.
"""

from .estimate import STAGES, Estimate, FitError, LogFit, StageResult, fit_stage, predict
from .logs import (
    SIGNALS,
    LogError,
    LogRecord,
    LogSegment,
    log_from_arrays,
    parse_columns,
    read_log,
)

__all__ = [
    "SIGNALS",
    "STAGES",
    "Estimate",
    "FitError",
    "LogError",
    "LogFit",
    "LogRecord",
    "LogSegment",
    "StageResult",
    "fit_stage",
    "log_from_arrays",
    "parse_columns",
    "predict",
    "read_log",
]

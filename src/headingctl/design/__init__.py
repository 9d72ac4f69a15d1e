"""Controller design: inner and outer loops to a spec, the time-optimal bound, gain
schedules and robustness to uncertain parameters."""

from .bound import TimeOptimalBound, setup_time_optimal_bound, time_optimal_bound
from .robust import Cases, default_cases, evaluate
from .schedule import GainSchedule, ScheduleWarning, build_schedule, load_schedule
from .search import (
    STRUCTURES,
    Design,
    DesignSpec,
    RobustSummary,
    Structure,
    design,
    design_at,
    resolve_inner_gain,
)

__all__ = [
    "STRUCTURES",
    "Cases",
    "Design",
    "DesignSpec",
    "GainSchedule",
    "RobustSummary",
    "ScheduleWarning",
    "Structure",
    "TimeOptimalBound",
    "build_schedule",
    "default_cases",
    "design",
    "design_at",
    "evaluate",
    "load_schedule",
    "resolve_inner_gain",
    "setup_time_optimal_bound",
    "time_optimal_bound",
]

"""Controllers, the inner (motor position) loop, and the closed-loop assembly."""

from .controllers import CONTROLLERS, CascadedP, CascadedPI
from .inner import (
    InnerLoopReport,
    inner_bandwidth,
    inner_characteristic_polynomial,
    inner_damping,
    inner_gain_critical,
    inner_gain_for,
    inner_gain_stability_limit,
    inner_loop_report,
    warn_inner_loop,
)
from .law import ControlContext, ControlLaw, Controller
from .loop import Layout, LoopModel, Row, assemble

__all__ = [
    "CONTROLLERS",
    "CascadedP",
    "CascadedPI",
    "ControlContext",
    "ControlLaw",
    "Controller",
    "InnerLoopReport",
    "Layout",
    "LoopModel",
    "Row",
    "assemble",
    "inner_bandwidth",
    "inner_characteristic_polynomial",
    "inner_damping",
    "inner_gain_critical",
    "inner_gain_for",
    "inner_gain_stability_limit",
    "inner_loop_report",
    "warn_inner_loop",
]

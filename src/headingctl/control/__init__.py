"""Controllers and closed-loop assembly."""

from .controllers import CascadedP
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
from .loop import Channel, Controller, Layout, LoopModel, assemble

__all__ = [
    "CascadedP",
    "Channel",
    "Controller",
    "InnerLoopReport",
    "Layout",
    "LoopModel",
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

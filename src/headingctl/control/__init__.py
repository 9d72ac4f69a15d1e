"""Controllers and closed-loop assembly."""

from .controllers import CascadedP
from .inner import (
    inner_characteristic_polynomial,
    inner_gain_critical,
    inner_gain_stability_limit,
    warn_inner_loop,
)
from .loop import Channel, Controller, Layout, LoopModel, assemble

__all__ = [
    "CascadedP",
    "Channel",
    "Controller",
    "Layout",
    "LoopModel",
    "assemble",
    "inner_characteristic_polynomial",
    "inner_gain_critical",
    "inner_gain_stability_limit",
    "warn_inner_loop",
]

"""The heading controllers, by name (see :mod:`headingctl.control.law` for the interface).

A controller is a record of gains with a ``law(context)`` that describes it over the
loop's measured signals; a new one is a file with its class plus one line here.
"""

from __future__ import annotations

from ...registry import Registry
from ..law import Controller
from .cascaded import CascadedP
from .held import HeldInput
from .pi import CascadedPI

__all__ = ["CONTROLLERS", "CascadedP", "CascadedPI", "HeldInput"]

#: The controller kinds, by name, with the class that makes one from its gains.
CONTROLLERS: Registry[type[Controller]] = Registry("controller")
CONTROLLERS.add(CascadedP)
CONTROLLERS.add(CascadedPI)
CONTROLLERS.add(HeldInput)

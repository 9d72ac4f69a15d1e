"""The vehicle plants, by name (see :mod:`headingctl.models.blocks` for the interface).

Examples
--------
>>> from headingctl.params import LoopParams
>>> from headingctl.paper import paper_setup
>>> lin = PLANTS["kinematic"].linear(LoopParams.from_setup(paper_setup(), [4.0]))
>>> round(float(lin.B[0, 0]), 4)  # V / l, paper eq. (26)
2.0725
"""

from __future__ import annotations

from ...registry import Registry
from ..blocks import Plant
from .dynamic import DynamicBicycle
from .kinematic import KinematicBicycle
from .nonlinear import NonlinearSingleTrack

__all__ = ["PLANTS", "DynamicBicycle", "KinematicBicycle", "NonlinearSingleTrack"]

#: The plants, by name; the first is the default.
PLANTS: Registry[Plant] = Registry("plant")
PLANTS.add(DynamicBicycle())
PLANTS.add(KinematicBicycle())
PLANTS.add(NonlinearSingleTrack())

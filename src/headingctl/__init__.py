"""headingctl: from workshop measurements to a verified heading-angle controller.

The core (parameters, identification, models) imports only numpy and scipy;
plotting, python-control and the compiled simulation engine load on demand.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

from .errors import CriticalSpeedWarning, HeadingctlError, ParameterError, ParameterFileError
from .identify import Identification, identify
from .paper import paper_corner_mass_setup, paper_setup
from .paramfile import load_setup, parse_setup
from .params import Actuator, BicycleParams, CornerMasses, HewsonTire, Setup, Tires, Vehicle

try:
    __version__ = version("headingctl")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0+unknown"

__all__ = [
    "Actuator",
    "BicycleParams",
    "CornerMasses",
    "CriticalSpeedWarning",
    "HeadingctlError",
    "HewsonTire",
    "Identification",
    "ParameterError",
    "ParameterFileError",
    "Setup",
    "Tires",
    "Vehicle",
    "__version__",
    "identify",
    "load_setup",
    "paper_corner_mass_setup",
    "paper_setup",
    "parse_setup",
]

"""Errors raised for bad user input.

Every error names the offending field, the value it was given and what is
allowed, so that the command-line edge can print it on one line and exit 2.
"""

from __future__ import annotations

__all__ = [
    "CriticalSpeedWarning",
    "GripWarning",
    "HeadingctlError",
    "ParameterError",
    "ParameterFileError",
]


class HeadingctlError(ValueError):
    """Base class of every input error the package raises on purpose."""


class ParameterError(HeadingctlError):
    """A parameter value outside its valid range.

    Parameters
    ----------
    field : str
        Qualified name of the field, e.g. ``"Vehicle.mass"``.
    value : object
        The value that was given.
    allowed : str
        What is allowed, e.g. ``"a finite number > 0 kg"``.
    """

    def __init__(self, field: str, value: object, allowed: str) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        super().__init__(f"{field} = {value!r}: must be {allowed}")


class ParameterFileError(HeadingctlError):
    """A problem in a parameter file, located by file and key (or line and column)."""

    def __init__(self, path: str, where: str, message: str) -> None:
        self.path = path
        self.where = where
        super().__init__(f"{path}: {where}: {message}" if where else f"{path}: {message}")


class CriticalSpeedWarning(UserWarning):
    """The speed is at or above the critical speed of an oversteering vehicle."""


class GripWarning(UserWarning):
    """A run on a linear plant needs more lateral force than the tires can give (μ F_z)."""

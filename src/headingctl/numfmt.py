"""How numbers are printed: one rule for controller gains, and no noise shown as a value.

Every place that prints a gain (the CLI's tables, figure titles and legends, the HTML
pages) uses :func:`gain`, so that one design reads the same everywhere (``K_r = 0.67 s``
in one place and ``0.670008 s`` in another was the alternative).
"""

from __future__ import annotations

import math

__all__ = ["GAIN_DIGITS", "ZERO_RTOL", "gain", "number", "quantity", "summary"]

#: Significant figures of a printed gain: the design search resolves K_p to 0.55 % (its
#: last grid's cell, 0.0024 decades), so a fourth digit is the last one that means anything.
GAIN_DIGITS = 4

#: A value smaller than this fraction of the scale it is printed against is rounding noise
#: of a zero and is printed as 0: the engine is accurate to about 1e-8 rad, 3e-8 of a 20°
#: step (a steady-state error of -3.8e-7°, an overshoot of 6e-11 %), and four significant
#: figures of a value of the scale's size show nothing below 1e-4 of it.
ZERO_RTOL = 1e-6


def gain(x: float) -> str:
    """A gain to :data:`GAIN_DIGITS` significant figures (``0.670008`` → ``"0.67"``)."""
    return f"{float(x):.{GAIN_DIGITS}g}"


def number(x: float, digits: int = 4, *, scale: float | None = None) -> str:
    """``x`` to ``digits`` significant figures; ``"0"`` if it is below ``ZERO_RTOL × scale``.

    Parameters
    ----------
    x : float
    digits : int
    scale : float, optional
        The magnitude the value is read against (a column's largest entry, the step,
        100 % …); default ``|x|`` itself (nothing is rounded to zero).
    """
    x = float(x)
    if not math.isfinite(x):
        return "—"
    if scale is not None and abs(x) < ZERO_RTOL * abs(scale):
        return "0"
    return f"{x:.{digits}g}"


def quantity(x: float | None, unit: str, digits: int = 4) -> str:
    """``x`` with its unit (``"1.654 s"``), ``"n/a"`` for ``None``; no space before ° or %."""
    if x is None:
        return "n/a"
    text = number(x, digits)
    return f"{text}{unit}" if unit in ("°", "%") or unit.startswith("°") else f"{text} {unit}"


def summary(kind: str, *parts: str) -> str:
    """A record's short, one-line ``repr``: its kind and what it says, with units."""
    return f"{kind}({'; '.join(p for p in parts if p)})"

"""Conversion of results to JSON-ready values (the CLI and the report share it)."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

__all__ = ["jsonable"]


def jsonable(x: Any) -> Any:
    """Records, arrays and numpy scalars as plain JSON values.

    Dataclasses become objects of their fields, complex numbers ``[re, im]``,
    and non-finite floats ``null`` (JSON has no NaN or infinity). A record of a
    registered kind (a tire model: its class's ``name``, no field) gets that name
    first, as ``name``: its fields alone may be none (``Fiala()``).
    """
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        out = {f.name: jsonable(getattr(x, f.name)) for f in dataclasses.fields(x)}
        kind = getattr(type(x), "name", None)
        return {"name": kind, **out} if isinstance(kind, str) and "name" not in out else out
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, complex | np.complexfloating):
        return [float(x.real), float(x.imag)]
    if isinstance(x, np.floating | np.integer | np.bool_):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x

"""The live tuner: a local web page and its JSON API (``headingctl serve``).

:func:`create_app` builds the FastAPI application for a set-up; :func:`bind` and
:func:`run` are what ``headingctl serve`` calls. The API's request checks live in
:mod:`headingctl.web.validation`, what each endpoint computes in
:mod:`headingctl.web.service`, the design worker process in :mod:`headingctl.web.worker`,
and the page in ``static/``.

FastAPI and uvicorn (``pip install "headingctl[web]"``) are imported when
:func:`create_app`, :func:`bind` or :func:`run` is first used, not by ``import
headingctl`` (nor by the design worker process, which imports only the library).
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["bind", "create_app", "run"]

_LAZY = {
    "create_app": "headingctl.web.app",
    "bind": "headingctl.web.server",
    "run": "headingctl.web.server",
}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'headingctl.web' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value

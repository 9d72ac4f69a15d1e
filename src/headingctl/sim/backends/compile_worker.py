"""Compile one fast-path kernel into numba's cache, in a process of its own.

Started by :func:`headingctl.sim.backends.fast._background` as
``python -m headingctl.sim.backends.compile_worker LOCK``: ``LOCK`` holds the pickled
family, kernel arguments and the marker to create once the kernel is cached. The process
runs at the lowest priority, says nothing, and removes ``LOCK`` when it ends (the marker is
written only on success, so a failed compilation is tried again by a later run).
"""

from __future__ import annotations

import contextlib
import os
import pickle
import sys
from pathlib import Path


def main(lock: str) -> int:
    with contextlib.suppress(OSError):
        os.nice(19)  # the foreground run has the cores first
    try:
        with open(lock, "rb") as f:
            family, args, marker = pickle.load(f)
        from headingctl.sim.backends import fast

        fast._compile(fast._kernel(family), args)
        Path(marker).touch()
        return 0
    except Exception:
        return 1
    finally:
        with contextlib.suppress(OSError):
            os.unlink(lock)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))

"""Where numba caches the package's compiled kernels: a folder per version of their sources.

numba's on-disk cache checks only the file a compiled function is defined in. The kernels
call one another across modules (the nonlinear engine calls the piecewise-linear engine's
mode code and ladders; the backends call both), so a change to a callee's file would leave
its callers' cached machine code in place — compiled against the old callee. Keying the
whole cache on a digest of every source compiled code is built from closes that hole at the
root: any change to any of them (an upgrade, an edit in a checkout) starts a fresh folder.

The base is ``NUMBA_CACHE_DIR`` when the user set it, else the package's own
``__pycache__`` (next to the sources, as numba's default), else, where that cannot be
written (a read-only install), ``$XDG_CACHE_HOME/headingctl`` (``~/.cache/headingctl``).
:func:`configure` runs when this module is imported, which :mod:`headingctl.sim` does
first, before any compiled function is defined.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

__all__ = ["SOURCES", "configure", "source_digest"]

_ROOT = Path(__file__).resolve().parents[1]  # the headingctl package

#: The sources compiled code is built from (relative to the package), globs included.
SOURCES = ("sim/*.py", "sim/backends/*.py", "models/single_track.py", "models/tires.py")


def source_digest(root: Path = _ROOT) -> str:
    """A short digest of the :data:`SOURCES` under ``root`` (names and contents), and numba's
    version."""
    import numba

    h = hashlib.blake2b(numba.__version__.encode(), digest_size=8)
    for pattern in SOURCES:
        for f in sorted(root.glob(pattern)):
            h.update(f.relative_to(root).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return False
    return os.access(folder, os.W_OK)


def configure() -> Path:
    """Point numba's cache at this version's folder (see the module docstring); return it."""
    import numba

    digest = source_digest()
    user = os.environ.get("NUMBA_CACHE_DIR")
    bases = (
        [Path(user)]
        if user
        else [
            _ROOT / "__pycache__",
            Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "headingctl",
        ]
    )
    for base in bases:
        folder = base / f"numba-{digest}"
        if _writable(folder):
            numba.config.CACHE_DIR = str(folder)
            return folder
    return Path(numba.config.CACHE_DIR or "")  # nowhere writable: numba's own fallbacks


#: This version's cache folder (configured on import).
FOLDER = configure()

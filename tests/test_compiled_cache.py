"""numba's cache is keyed on every source compiled code is built from."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from headingctl.sim import compiled_cache


def _copy_sources(dst: Path) -> None:
    for pattern in compiled_cache.SOURCES:
        for f in compiled_cache._ROOT.glob(pattern):
            target = dst / f.relative_to(compiled_cache._ROOT)
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(f, target)


def test_a_change_to_any_compiled_source_changes_the_cache_folder(tmp_path):
    # a callee's file changing (kernels.py, called by the nonlinear engine and the
    # backends) must move every caller's cached code aside, not only its own file's
    _copy_sources(tmp_path)
    before = compiled_cache.source_digest(tmp_path)
    assert before == compiled_cache.source_digest(compiled_cache._ROOT)
    for name in ("sim/kernels.py", "sim/backends/fast.py", "models/tires.py"):
        f = tmp_path / name
        text = f.read_text()
        f.write_text(text + "\n# edited\n")
        assert compiled_cache.source_digest(tmp_path) != before, name
        f.write_text(text)
    assert compiled_cache.source_digest(tmp_path) == before


def test_importing_the_simulation_points_numba_at_this_versions_folder(tmp_path):
    code = (
        "import numba, headingctl.sim.kernels\n"
        "from headingctl.sim import compiled_cache as c\n"
        "print(numba.config.CACHE_DIR)\nprint(c.source_digest())\n"
    )
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    ).stdout.split()
    assert out[0] == str(tmp_path / f"numba-{out[1]}")
    assert Path(out[0]).is_dir()

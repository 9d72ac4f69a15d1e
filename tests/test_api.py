"""The public records print as one-line summaries with units, and the README's Python runs."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from headingctl import identify, paper_setup
from headingctl.analysis import step_metrics
from headingctl.control import CascadedP, inner_gain_critical
from headingctl.design import load_schedule
from headingctl.design.bound import setup_time_optimal_bound
from headingctl.sim import Scenario, simulate

ROOT = Path(__file__).resolve().parents[1]
PAPER = paper_setup()


def _records():
    run = simulate(
        Scenario(
            setup=PAPER,
            speed=4.0,
            duration=2.0,
            controller=CascadedP(kp=0.8, inner_gain=inner_gain_critical(PAPER.actuator)),
        )
    )
    return {
        "Setup": PAPER,
        "Identification": identify(PAPER),
        "SimulationResult": run,
        "StepMetrics": step_metrics(run),
        "TimeOptimalBound": setup_time_optimal_bound(PAPER, 10.0),
        "GainSchedule": load_schedule(ROOT / "examples" / "paper-vehicle-schedule.toml"),
    }


@pytest.mark.parametrize(
    "kind",
    [
        "Setup",
        "Identification",
        "SimulationResult",
        "StepMetrics",
        "TimeOptimalBound",
        "GainSchedule",
    ],
)
def test_records_print_as_a_short_summary_with_units(kind):
    text = repr(_records()[kind])
    assert text.startswith(f"{kind}(") and text.endswith(")")
    assert "\n" not in text and len(text) < 300, text
    # no array dumps and no 17-digit floats
    assert "array(" not in text and not re.search(r"\d\.\d{8,}", text), text
    assert re.search(r"\d (s|m/s|kg|N/rad|V|m)\b|\d°", text), text


def _readme_python() -> str:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    section = readme.split("## Python API", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, re.S)
    assert blocks, "the README's Python API section has no example"
    return "\n".join(blocks)


def test_the_readmes_python_example_runs(capsys):
    pytest.importorskip("control")
    exec(compile(_readme_python(), "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert "Identification(" in out and "Design(10 m/s" in out


def test_import_headingctl_is_light_and_every_public_name_resolves():
    import subprocess
    import sys

    code = (
        "import sys, headingctl\n"
        "heavy = [m for m in ('numba', 'matplotlib', 'dask', 'distributed', 'control', "
        "'casadi', 'fastapi', 'pyarrow') if m in sys.modules]\n"
        "print(heavy)\n"
        "missing = [n for n in headingctl.__all__ if not hasattr(headingctl, n)]\n"
        "print(missing)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        env={**__import__("os").environ, "PYTHONPATH": str(ROOT / "src")},
        check=True,
    ).stdout.splitlines()
    assert out == ["[]", "[]"], out

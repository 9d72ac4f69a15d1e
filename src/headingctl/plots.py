"""Figures (matplotlib, an optional extra: ``pip install "headingctl[plot]"``).

Nothing here is imported by ``import headingctl``; matplotlib is loaded on
the first call, with the non-interactive Agg backend.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .errors import HeadingctlError
from .sim.engine import SimulationResult
from .units import DEG

__all__ = ["plot_responses", "pyplot", "save_figure"]


def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend, or a clear error if matplotlib is missing."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # pragma: no cover - depends on the environment
        raise HeadingctlError('plotting needs matplotlib: pip install "headingctl[plot]"') from None
    return plt


def _label(r: SimulationResult) -> str:
    s = r.scenario
    return f"{s.plant}, {'with' if s.actuator == 'motor' else 'without'} actuator"


def plot_responses(results: Sequence[SimulationResult], *, title: str = "",
                   labels: Sequence[str] | None = None) -> Any:
    """Heading and steering angle against time (degrees), and motor voltage where present.

    Parameters
    ----------
    results : sequence of SimulationResult
    title : str
    labels : sequence of str, optional
        One per result; default "<plant>, with/without actuator".

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    motor = any(r.motor_voltage is not None for r in results)
    nrows = 3 if motor else 2
    fig, axes = plt.subplots(nrows, 1, figsize=(8, 2.6 * nrows), sharex=True,
                             constrained_layout=True)
    labels = list(labels) if labels is not None else [_label(r) for r in results]
    styles = ["-", "--", "-.", ":"]
    ref = results[0]
    axes[0].plot(ref.time, ref.reference / DEG, color="0.6", lw=1, label="reference")
    for k, (r, lab) in enumerate(zip(results, labels, strict=True)):
        style = {"ls": styles[k % len(styles)], "color": f"C{k}", "label": lab}
        axes[0].plot(r.time, r.heading / DEG, **style)
        axes[1].plot(r.time, r.steering_angle / DEG, **style)
        if motor and r.motor_voltage is not None:
            axes[2].plot(r.time, r.motor_voltage, **style)
    axes[0].set_ylabel("heading [deg]")
    axes[1].set_ylabel("steering angle [deg]")
    if motor:
        axes[2].set_ylabel("motor voltage [V]")
    axes[-1].set_xlabel("time [s]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, loc="lower right")
    if title:
        axes[0].set_title(title)
    return fig


def save_figure(fig: Any, path: str | Path, *, overwrite: bool = False) -> Path:
    """Save a figure (format from the suffix), refusing to replace a file unless ``overwrite``."""
    p = Path(path)
    if p.exists() and not overwrite:
        raise HeadingctlError(f"{p}: exists; not overwritten (choose another name or "
                              "pass --overwrite)")
    fig.savefig(p, dpi=120)
    pyplot().close(fig)
    return p


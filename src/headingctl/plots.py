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

__all__ = ["figure_png", "plot_responses", "pyplot", "save_figure"]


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


_PANELS = {
    "heading": ("heading [deg]", lambda r: r.heading / DEG),
    "steering": ("steering angle [deg]", lambda r: r.steering_angle / DEG),
    "voltage": ("motor voltage [V]", lambda r: r.motor_voltage),
}


def plot_responses(results: Sequence[SimulationResult], *, title: str = "",
                   labels: Sequence[str] | None = None,
                   panels: Sequence[str] = ("heading", "steering", "voltage")) -> Any:
    """Heading and steering angle against time (degrees), and motor voltage where present.

    Parameters
    ----------
    results : sequence of SimulationResult
    title : str
    labels : sequence of str, optional
        One per result; default "<plant>, with/without actuator".
    panels : sequence of {"heading", "steering", "voltage"}
        Which panels, top to bottom; "voltage" is dropped when no run has a motor.

    Returns
    -------
    matplotlib.figure.Figure
    """
    plt = pyplot()
    motor = any(r.motor_voltage is not None for r in results)
    panels = [p for p in panels if p != "voltage" or motor]
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 2.6 * len(panels) + 0.4),
                             sharex=True, constrained_layout=True, squeeze=False)
    axes = axes[:, 0]
    labels = list(labels) if labels is not None else [_label(r) for r in results]
    styles = ["-", "--", "-.", ":"]
    for ax, panel in zip(axes, panels, strict=True):
        ylabel, signal = _PANELS[panel]
        if panel == "heading":
            ax.plot(results[0].time, results[0].reference / DEG, color="0.6", lw=1,
                    label="reference")
        for k, (r, lab) in enumerate(zip(results, labels, strict=True)):
            y = signal(r)
            if y is not None:
                ax.plot(r.time, y, ls=styles[k % len(styles)], color=f"C{k}", label=lab)
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    axes[0].legend(fontsize=8, loc="best")
    if title:
        axes[0].set_title(title)
    return fig


def figure_png(fig: Any) -> bytes:
    """The figure as PNG bytes (and closed)."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    pyplot().close(fig)
    return buf.getvalue()


def save_figure(fig: Any, path: str | Path, *, overwrite: bool = False) -> Path:
    """Save a figure (format from the suffix), refusing to replace a file unless ``overwrite``."""
    p = Path(path)
    if p.exists() and not overwrite:
        raise HeadingctlError(f"{p}: exists; not overwritten (choose another name or "
                              "pass --overwrite)")
    fig.savefig(p, dpi=120)
    pyplot().close(fig)
    return p


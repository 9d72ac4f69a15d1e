"""Figures (matplotlib, an optional extra: ``pip install "headingctl[plot]"``).

Nothing here is imported by ``import headingctl``; matplotlib is loaded on
the first call, with the non-interactive Agg backend.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .errors import HeadingctlError
from .sim.engine import SimulationResult
from .units import DEG

__all__ = ["figure_png", "plot_responses", "pyplot", "save_figure", "sweep_maps"]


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


def sweep_maps(table_path: str | Path, x: str, y: str) -> Any:
    """Settling-time and overshoot maps of a sweep over two of its grid axes.

    Where the table holds several scenarios per (x, y) cell (other axes,
    Monte Carlo draws), each cell shows the worst of them; cells with any
    unstable or unsettled scenario are hatched and labelled.

    Parameters
    ----------
    table_path : path
        A table written by ``headingctl sweep``.
    x, y : str
        Grid axes (column names; ``*_scale`` axes map to their field).
    """
    import pyarrow.parquet as pq

    plt = pyplot()
    t = pq.read_table(table_path).to_pydict()
    col = {k: np.asarray(v) for k, v in t.items()}

    def axis(name: str) -> np.ndarray:
        return col[name] if name in col else col[name.removesuffix("_scale")]

    xs, ys = axis(x), axis(y)
    ux, uy = np.unique(xs), np.unique(ys)
    ix, iy = np.searchsorted(ux, xs), np.searchsorted(uy, ys)
    bad = ~(col["stable"].astype(bool) & col["settled"].astype(bool))
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6), constrained_layout=True)
    for ax, key, label in ((axes[0], "settling_time", "worst settling time [s]"),
                           (axes[1], "overshoot_percent", "worst overshoot [%]")):
        grid = np.full((uy.size, ux.size), -np.inf)
        anybad = np.zeros((uy.size, ux.size), bool)
        v = np.where(bad, np.nan, col[key].astype(float))
        np.fmax.at(grid, (iy, ix), np.nan_to_num(v, nan=-np.inf))
        np.logical_or.at(anybad, (iy, ix), bad)
        grid[~np.isfinite(grid)] = np.nan
        m = ax.pcolormesh(ux, uy, np.ma.masked_invalid(grid), shading="nearest", cmap="viridis")
        fig.colorbar(m, ax=ax, label=label)
        yy, xx = np.nonzero(anybad)
        ax.scatter(ux[xx], uy[yy], marker="x", color="red", s=18,
                   label="unstable or unsettled")
        ax.set_xlabel(x)
        ax.set_ylabel(y)
        if y == "kp" or (np.all(uy > 0) and uy.max() / uy.min() > 20):
            ax.set_yscale("log")
        if np.any(anybad):
            ax.legend(loc="upper right", fontsize=8)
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


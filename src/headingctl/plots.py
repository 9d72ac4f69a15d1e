"""Figures (matplotlib, an optional extra: ``pip install "headingctl[plot]"``).

Nothing here is imported by ``import headingctl``; matplotlib is loaded on
the first call, with the non-interactive Agg backend.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .errors import HeadingctlError
from .models.actuators import run_label
from .models.blocks import PlantInputs
from .models.plants import PLANTS
from .numfmt import gain
from .sim.engine import SimulationResult
from .units import DEG

__all__ = [
    "bode_figure",
    "design_response_figure",
    "figure_png",
    "plot_responses",
    "poles_vs_speed_figure",
    "pyplot",
    "root_locus_figure",
    "save_figure",
    "schedule_figure",
    "sweep_maps",
    "write_sweep_maps",
]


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
    return run_label(s.plant, s.actuator)


_PANELS = {
    "heading": ("heading [deg]", lambda r: r.heading / DEG),
    "steering": ("steering angle [deg]", lambda r: r.steering_angle / DEG),
    "voltage": ("motor voltage [V]", lambda r: r.motor_voltage),
}


def plot_responses(
    results: Sequence[SimulationResult],
    *,
    title: str = "",
    labels: Sequence[str] | None = None,
    panels: Sequence[str] = ("heading", "steering", "voltage"),
) -> Any:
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
    fig, axes = plt.subplots(
        len(panels),
        1,
        figsize=(8, 2.6 * len(panels) + 0.4),
        sharex=True,
        constrained_layout=True,
        squeeze=False,
    )
    axes = axes[:, 0]
    labels = list(labels) if labels is not None else [_label(r) for r in results]
    styles = ["-", "--", "-.", ":"]
    for ax, panel in zip(axes, panels, strict=True):
        ylabel, signal = _PANELS[panel]
        if panel == "heading":
            ax.plot(
                results[0].time, results[0].reference / DEG, color="0.6", lw=1, label="reference"
            )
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


def _cell_edges(u: np.ndarray, log: bool) -> np.ndarray:
    """Edges of cells centred on the sorted values ``u`` (geometric midpoints on a log axis)."""
    v = np.log(u) if log else u.astype(float)
    if v.size == 1:
        mid = np.array([v[0] - 0.5, v[0] + 0.5]) if not log else v[0] + np.array([-0.2, 0.2])
    else:
        inner = 0.5 * (v[1:] + v[:-1])
        mid = np.concatenate([[v[0] - (inner[0] - v[0])], inner, [v[-1] + (v[-1] - inner[-1])]])
    return np.exp(mid) if log else mid


def _axis_label(name: str, units: dict[str, str]) -> str:
    if name.endswith("_scale"):
        return f"{name} [-]\n(factor on the vehicle's {name.removesuffix('_scale')})"
    unit = units.get(name, "")
    return f"{name} [{unit}]" if unit else name


def _meta(table: Any, key: str, default: Any) -> Any:
    import json

    raw = (table.schema.metadata or {}).get(f"headingctl.{key}".encode())
    return default if raw is None else json.loads(raw.decode())


def sweep_maps(table_path: str | Path, x: str, y: str) -> Any:
    """Settling-time and overshoot maps of a sweep over two of its grid axes.

    Where the table holds several scenarios per (x, y) cell (other grid axes,
    Monte Carlo draws), each cell shows the worst of them, and the title says
    over what. A cell where any scenario is unstable, or does not settle within
    the run, shows no value: it is grey and hatched (dark, crossed: unstable;
    light, striped: not settled), so that no colour stands for a case that did
    not settle.

    Parameters
    ----------
    table_path : path
        A table written by ``headingctl sweep``.
    x, y : str
        Grid axes as written in the config (columns of the table).

    Returns
    -------
    matplotlib.figure.Figure
    """
    import pyarrow.parquet as pq

    plt = pyplot()
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    table = pq.read_table(table_path)
    col = {k: np.asarray(v) for k, v in table.to_pydict().items()}
    units = _meta(table, "units", {})
    grid_axes = _meta(table, "grid_axes", [x, y])
    dists = _meta(table, "distributions", {})
    samples = int(_meta(table, "samples", 0))
    duration = _meta(table, "duration", None)

    def axis(name: str) -> np.ndarray:
        if name in col:
            return col[name].astype(float)
        raise HeadingctlError(f"{table_path}: has no column {name!r}")

    xs, ys = axis(x), axis(y)
    ux, uy = np.unique(xs), np.unique(ys)
    ix, iy = np.searchsorted(ux, xs), np.searchsorted(uy, ys)
    stable = col["stable"].astype(bool)
    settled = col["settled"].astype(bool)
    count = np.zeros((uy.size, ux.size), int)
    unstable = np.zeros((uy.size, ux.size), bool)
    unsettled = np.zeros((uy.size, ux.size), bool)
    np.add.at(count, (iy, ix), 1)
    np.logical_or.at(unstable, (iy, ix), ~stable)
    np.logical_or.at(unsettled, (iy, ix), stable & ~settled)
    unsettled &= ~unstable
    good = (count > 0) & ~unstable & ~unsettled

    def is_log(name: str, u: np.ndarray) -> bool:
        return bool(np.all(u > 0) and (name == "kp" or u.max() / u.min() > 20))

    logx, logy = is_log(x, ux), is_log(y, uy)
    xe, ye = _cell_edges(ux, logx), _cell_edges(uy, logy)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.2), constrained_layout=True)
    for ax, key, label in (
        (axes[0], "settling_time", "worst settling time [s]"),
        (axes[1], "overshoot_percent", "worst overshoot [%]"),
    ):
        worst = np.full((uy.size, ux.size), -np.inf)
        np.fmax.at(worst, (iy, ix), np.nan_to_num(col[key].astype(float), nan=-np.inf))
        worst = np.ma.masked_where(~good | ~np.isfinite(worst), worst)
        m = ax.pcolormesh(xe, ye, worst, cmap="viridis")
        if worst.count():
            fig.colorbar(m, ax=ax, label=label)
        else:  # a colour bar of no values would show a made-up range
            ax.set_title(f"{label}: no cell where every scenario settled", fontsize=9)
        for mask, face, hatch in ((unstable, "0.45", "xx"), (unsettled, "0.8", "//")):
            if mask.any():
                ax.pcolor(
                    xe,
                    ye,
                    np.ma.masked_where(~mask, np.ones(mask.shape)),
                    cmap=ListedColormap([face]),
                    hatch=hatch,
                    edgecolor="0.2",
                    linewidth=0.0,
                    antialiased=False,
                )
        ax.set_xlabel(_axis_label(x, units))
        ax.set_ylabel(_axis_label(y, units))
        if logx:
            ax.set_xscale("log")
        if logy:
            ax.set_yscale("log")
        ax.set_xlim(xe[0], xe[-1])
        ax.set_ylim(ye[0], ye[-1])
    within = f" within the {duration:g} s run" if duration else " within the run"
    handles = [
        Patch(
            facecolor="0.45",
            edgecolor="0.2",
            hatch="xx",
            label=f"unstable ({int(unstable.sum())} of {int((count > 0).sum())} cells)",
        ),
        Patch(
            facecolor="0.8",
            edgecolor="0.2",
            hatch="//",
            label=f"stable, not settled{within} ({int(unsettled.sum())} cells)",
        ),
    ]
    fig.legend(
        handles=handles,
        loc="outside lower center",
        ncol=2,
        fontsize=9,
        title="no value shown where at least one scenario of the cell is",
        title_fontsize=9,
    )
    others = [a for a in grid_axes if a not in (x, y)]
    over = [f"{a} ({np.unique(col[a]).size} values)" for a in others if a in col]
    if samples:
        over.append(f"{samples} Monte Carlo draws ({', '.join(dists) or 'distributions'})")
    per_cell = int(count.max()) if count.size else 0
    title = "each cell: one scenario"
    if per_cell > 1:
        title = f"each cell: the worst of its {per_cell} scenarios" + (
            ", over " + " and ".join(over) if over else ""
        )
    fig.suptitle(title, fontsize=10)
    return fig


def write_sweep_maps(table_path: str | Path, x: str, y: str, path: str | Path) -> Path:
    """Draw :func:`sweep_maps` and write it to ``path`` atomically (format from the suffix).

    The caller checks ``path`` before the work (:func:`headingctl.fileio.check_output_file`).
    """
    from .fileio import replacing

    p = Path(path)
    fig = sweep_maps(table_path, x, y)
    try:
        with replacing(p) as tmp:
            fig.savefig(tmp, format=p.suffix.lower().lstrip("."), dpi=120)
    finally:
        pyplot().close(fig)
    return p


def save_figure(fig: Any, path: str | Path, *, overwrite: bool = False) -> Path:
    """Save a figure (format from the suffix), refusing to replace a file unless ``overwrite``.

    The figure is written to a temporary file beside ``path`` and renamed into place
    (:func:`headingctl.fileio.replacing`): a failed save leaves no partial file, and an
    OS error is a :class:`~headingctl.fileio.FileAccessError`. The figure is closed.
    """
    from .fileio import FileAccessError, replacing

    p = Path(path)
    try:
        if (p.exists() or p.is_symlink()) and not overwrite:
            raise FileAccessError(
                p, "exists; not overwritten (choose another name or pass --overwrite)"
            )
        with replacing(p) as tmp:
            # the temporary name ends in .tmp: the format is given, not guessed from it
            fig.savefig(tmp, dpi=120, format=p.suffix.lstrip(".").lower() or "png")
    finally:
        pyplot().close(fig)
    return p


# --- linearised heading loop: root locus, poles against speed, Bode diagram ------------------


def _track_branches(poles: np.ndarray) -> np.ndarray:
    """Reorder each row of poles (K, n) so that column j follows one branch of the locus.

    Consecutive rows are matched by least total displacement (an assignment
    problem), so lines drawn down the columns do not jump between branches
    where the sorted order of the poles changes.
    """
    from scipy.optimize import linear_sum_assignment

    out = poles.copy()
    for k in range(1, out.shape[0]):
        cost = np.abs(out[k][:, None] - out[k - 1][None, :])
        rows, cols = linear_sum_assignment(cost)
        row = np.empty_like(out[k])
        row[cols] = out[k][rows]
        out[k] = row
    return out


def _plant_order(plant: str) -> int:
    """How many closed-loop poles belong to the vehicle (the slow ones)."""
    return len(PLANTS[plant].states)


def _zoom_radius(poles: np.ndarray, plant: str) -> float:
    """1.5 × the largest |λ| among the vehicle's share of slowest poles of each row."""
    m = np.sort(np.abs(poles.reshape(-1, poles.shape[-1])), axis=-1)
    r = float(np.max(m[:, min(_plant_order(plant), m.shape[1]) - 1]))
    return 1.5 * r if r > 0 else 1.0


def _pole_axes(plt: Any, title: str) -> tuple[Any, Any, Any]:
    fig, (ax_all, ax_dom) = plt.subplots(1, 2, figsize=(12, 5), constrained_layout=True)
    for ax, sub in ((ax_all, "all poles"), (ax_dom, "dominant poles")):
        ax.axvline(0.0, color="k", lw=0.8)  # the imaginary axis: the stability boundary
        ax.axhline(0.0, color="0.6", lw=0.5)
        ax.set_xlabel("real part [1/s]")
        ax.set_ylabel("imaginary part [rad/s]")
        ax.set_title(sub)
        ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    return fig, ax_all, ax_dom


def _set_zoom(ax: Any, radius: float) -> None:
    ax.set_xlim(-radius, 0.25 * radius)
    ax.set_ylim(-radius, radius)


def root_locus_figure(
    setup: Any,
    speed: float,
    *,
    kp_range: Any,
    yaw_rate_gain: float = 0.0,
    inner_gain: float | None = None,
    mark_kp: float | None = None,
    plant: str = "dynamic",
    actuator: str = "motor",
    points: int = 400,
    zoom: float | None = None,
) -> Any:
    """Root locus of the linearised heading loop in the outer gain K_p.

    Parameters
    ----------
    setup : Setup or (BicycleParams, Actuator)
    speed : float [m/s]
    kp_range : (float, float) or array_like [rad/rad]
        (K_p,min, K_p,max), spaced logarithmically when K_p,min > 0 and
        linearly otherwise; or the gains themselves (more than two values).
    yaw_rate_gain : float [rad/(rad/s)]
    inner_gain : float [V/rad], optional
        Default :func:`~headingctl.control.inner.inner_gain_critical`.
    mark_kp : float, optional
        A design gain whose closed-loop poles are marked.
    plant, actuator : str
    points : int
        Gains along the locus when ``kp_range`` is a pair.
    zoom : float [rad/s], optional
        Half-width of the right ("dominant poles") panel; by default 1.5 ×
        the largest magnitude reached by the vehicle's poles, so that the
        fast motor poles do not squeeze the slow ones into the origin.

    Returns
    -------
    matplotlib.figure.Figure
        Two axes (all poles; dominant poles), open-loop poles as ×, the
        marked gain's poles as squares, the imaginary axis drawn.
    """
    from .analysis.linear import closed_loop_poles

    plt = pyplot()
    kr = np.asarray(kp_range, dtype=float).ravel()
    if kr.size == 2:
        lo, hi = float(kr[0]), float(kr[1])
        if not 0 <= lo < hi:
            raise HeadingctlError(f"kp_range = {tuple(kr)}: must be (min, max) with 0 <= min < max")
        gains = np.geomspace(lo, hi, points) if lo > 0 else np.linspace(lo, hi, points)
    else:
        gains = np.sort(kr)
    kw = {
        "yaw_rate_gain": yaw_rate_gain,
        "inner_gain": inner_gain,
        "plant": plant,
        "actuator": actuator,
    }
    locus = _track_branches(closed_loop_poles(setup, speed, kp=gains, **kw))
    open_loop = closed_loop_poles(setup, speed, kp=0.0, **kw)
    fig, ax_all, ax_dom = _pole_axes(
        plt,
        f"root locus in K_p = {gain(gains[0])} … {gain(gains[-1])} rad/rad at "
        f"V = {speed:g} m/s" + (f", K_r = {gain(yaw_rate_gain)} s" if yaw_rate_gain else ""),
    )
    marked = None if mark_kp is None else closed_loop_poles(setup, speed, kp=mark_kp, **kw)
    for ax in (ax_all, ax_dom):
        for j in range(locus.shape[1]):
            ax.plot(locus[:, j].real, locus[:, j].imag, color=f"C{j % 10}", lw=1.2)
        start = (
            "open loop (K_p = 0)"
            if not yaw_rate_gain
            else f"K_p = 0 (K_r = {gain(yaw_rate_gain)} s held)"
        )
        ax.plot(open_loop.real, open_loop.imag, "x", color="k", ms=8, label=start)
        ax.plot(
            locus[-1].real,
            locus[-1].imag,
            "o",
            mfc="none",
            color="0.3",
            ms=6,
            label=f"K_p = {gain(gains[-1])}",
        )
        if marked is not None:
            ax.plot(
                marked.real,
                marked.imag,
                "s",
                color="red",
                ms=7,
                label=f"design K_p = {gain(mark_kp)}",
            )
    ref = locus if marked is None else marked[None]
    _set_zoom(
        ax_dom,
        zoom
        if zoom is not None
        else max(_zoom_radius(ref, plant), _zoom_radius(open_loop[None], plant)),
    )
    ax_dom.legend(fontsize=8, loc="best")
    return fig


def poles_vs_speed_figure(
    setup: Any,
    speeds: Any,
    *,
    kp: Any,
    yaw_rate_gain: Any = 0.0,
    inner_gain: float | None = None,
    plant: str = "dynamic",
    actuator: str = "motor",
    zoom: float | None = None,
) -> Any:
    """Closed-loop poles of the linearised heading loop with speed as the parameter.

    Parameters
    ----------
    setup : Setup or (BicycleParams, Actuator)
    speeds : array_like [m/s]
    kp, yaw_rate_gain : float or array_like
        Scalars, or one value per speed (a gain schedule).
    inner_gain : float [V/rad], optional
    plant, actuator : str
    zoom : float [rad/s], optional
        Half-width of the "dominant poles" panel (see :func:`root_locus_figure`).

    Returns
    -------
    matplotlib.figure.Figure
        Two pole-map axes coloured by speed, and a colour bar "speed [m/s]".
        An oversteering vehicle's critical speed is named in the title.
    """
    from .analysis.linear import poles_vs_speed
    from .params import Setup

    plt = pyplot()
    v = np.asarray(speeds, dtype=float).ravel()
    poles = poles_vs_speed(
        setup,
        v,
        kp=kp,
        yaw_rate_gain=yaw_rate_gain,
        inner_gain=inner_gain,
        plant=plant,
        actuator=actuator,
    )
    bicycle = setup.bicycle if isinstance(setup, Setup) else setup[0]
    vc = float(PLANTS[plant].critical_speed(PlantInputs.from_bicycle(bicycle, 1.0))[0])
    vc = vc if math.isfinite(vc) else None
    sched = "scheduled gains" if np.ndim(kp) or np.ndim(yaw_rate_gain) else f"K_p = {gain(kp)}"
    title = f"closed-loop poles for V = {v.min():g} … {v.max():g} m/s ({sched})"
    if vc is not None:
        title += f"; critical speed {vc:.1f} m/s"
    fig, ax_all, ax_dom = _pole_axes(plt, title)
    c = np.repeat(v, poles.shape[1])
    for ax in (ax_all, ax_dom):
        sc = ax.scatter(
            poles.real.ravel(),
            poles.imag.ravel(),
            c=c,
            cmap="viridis",
            s=14,
            vmin=v.min(),
            vmax=v.max(),
        )
    fig.colorbar(sc, ax=[ax_all, ax_dom], label="speed [m/s]")
    _set_zoom(ax_dom, zoom if zoom is not None else _zoom_radius(poles, plant))
    return fig


def bode_figure(
    setup: Any,
    speed: float,
    *,
    kp: float,
    yaw_rate_gain: float = 0.0,
    inner_gain: float | None = None,
    plant: str = "dynamic",
    actuator: str = "motor",
) -> Any:
    """Bode diagram of the heading loop broken at the steering command, margins annotated.

    Parameters
    ----------
    setup : Setup or (BicycleParams, Actuator)
    speed : float [m/s]
    kp : float [rad/rad]
    yaw_rate_gain : float [rad/(rad/s)]
    inner_gain : float [V/rad], optional
    plant, actuator : str

    Returns
    -------
    matplotlib.figure.Figure
        Magnitude [dB] and phase [deg] against frequency [rad/s], with the
        gain margin drawn at the phase crossover and the phase margin at the
        gain crossover (see :func:`~headingctl.analysis.linear.margins`).
    """
    from .analysis.linear import frequency_grid, frequency_response, margins, outer_loop_open

    plt = pyplot()
    loop = outer_loop_open(
        setup,
        speed,
        kp=kp,
        yaw_rate_gain=yaw_rate_gain,
        inner_gain=inner_gain,
        plant=plant,
        actuator=actuator,
    )
    m = margins(loop)
    w = frequency_grid(loop, 50)
    marks = [x for x in (m.gain_crossover, m.phase_crossover) if np.isfinite(x)]
    if marks:  # two decades either side of the crossovers; the rest is asymptote
        w = w[(w >= min(marks) / 100) & (w <= max(marks) * 100)]
    L = frequency_response(loop, w)
    mag = 20 * np.log10(np.abs(L))
    # unwrapped from the low-frequency end, where the heading integrator gives −90°
    phase = np.degrees(np.unwrap(np.angle(L)))
    fig, (ax_m, ax_p) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True, constrained_layout=True)
    ax_m.semilogx(w, mag, color="C0")
    ax_p.semilogx(w, phase, color="C0")
    ax_m.axhline(0.0, color="0.5", lw=0.8)
    for k in range(-3, 2):  # the −180° images the phase curve reaches
        if phase.min() - 30 <= -180.0 + 360.0 * k <= phase.max() + 30:
            ax_p.axhline(-180.0 + 360.0 * k, color="0.5", lw=0.8)
    ax_m.set_ylabel("magnitude [dB]")
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("frequency [rad/s]")
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    labels = []
    if np.isfinite(m.phase_crossover):
        w180 = m.phase_crossover
        ax_m.vlines(w180, -m.gain_margin_db, 0.0, color="C3", lw=2)
        labels.append(
            (
                ax_m,
                f"GM = {m.gain_margin_db:.1f} dB\nat {w180:.3g} rad/s",
                (w180, -m.gain_margin_db / 2),
                "C3",
                mag,
                0.0,
            )
        )
        gm_text = f"GM {m.gain_margin_db:.1f} dB"
    else:
        gm_text = "GM ∞"
    if np.isfinite(m.gain_crossover):
        wc = m.gain_crossover
        ph = float(np.interp(np.log(wc), np.log(w), phase))  # on the drawn (unwrapped) branch
        ax_p.vlines(wc, ph - m.phase_margin, ph, color="C2", lw=2)
        labels.append(
            (
                ax_p,
                f"PM = {m.phase_margin:.1f}°\nat {wc:.3g} rad/s",
                (wc, ph - m.phase_margin / 2),
                "C2",
                phase,
                -180.0,
            )
        )
        pm_text = f"PM {m.phase_margin:.1f}°"
    else:
        pm_text = "PM ∞"
    ax_m.set_title(
        f"loop broken at the steering command: V = {speed:g} m/s, K_p = {gain(kp)}"
        + (f", K_r = {gain(yaw_rate_gain)} s" if yaw_rate_gain else "")
        + f"\n{plant} plant, {actuator} actuator: {gm_text}, {pm_text}, "
        + f"delay margin {m.delay_margin:.3g} s",
        fontsize=10,
    )
    fig.draw_without_rendering()  # the layout first: the labels are placed in axes fractions
    for ax, text, xy, color, curve, level in labels:
        _label_clear_of(
            ax,
            text,
            xy,
            color,
            [
                (w, curve),
                (w, np.full_like(w, level)),
                (np.full(20, xy[0]), np.linspace(xy[1] * 2 - level, level, 20)),
            ],
        )
    return fig


def _label_clear_of(
    ax: Any,
    text: str,
    xy: tuple[float, float],
    color: str,
    curves: Sequence[tuple[np.ndarray, np.ndarray]],
) -> None:
    """Annotate ``xy`` with ``text`` placed where it covers none of ``curves``' points.

    The candidates are a 5 × 5 lattice over the axes (corners, edges, inside); the one
    whose text box, padded by 2 % of the axes, holds the fewest points of the curves (in
    axes fractions, sampled as drawn) wins, the nearest to ``xy`` among equals; an arrow
    joins the text to ``xy``.
    """
    to_axes = ax.transData + ax.transAxes.inverted()
    pts = np.vstack([to_axes.transform(np.column_stack([x, y])) for x, y in curves])
    target = to_axes.transform(np.array([xy]))[0]
    renderer = ax.figure.canvas.get_renderer()
    best = None
    for fy, va in (
        (0.95, "top"),
        (0.72, "center"),
        (0.5, "center"),
        (0.28, "center"),
        (0.05, "bottom"),
    ):
        for fx, ha in (
            (0.03, "left"),
            (0.26, "center"),
            (0.5, "center"),
            (0.74, "center"),
            (0.97, "right"),
        ):
            t = ax.text(fx, fy, text, transform=ax.transAxes, ha=ha, va=va, fontsize=9)
            bb = t.get_window_extent(renderer).transformed(ax.transAxes.inverted())
            t.remove()
            pad = 0.02
            inside = (
                (pts[:, 0] >= bb.x0 - pad)
                & (pts[:, 0] <= bb.x1 + pad)
                & (pts[:, 1] >= bb.y0 - pad)
                & (pts[:, 1] <= bb.y1 + pad)
            )
            centre = np.array([(bb.x0 + bb.x1) / 2, (bb.y0 + bb.y1) / 2])
            key = (int(inside.sum()), float(np.hypot(*(centre - target))))
            if best is None or key < best[0]:
                best = (key, fx, fy, ha, va)
    _, fx, fy, ha, va = best
    ax.annotate(
        text,
        xy,
        xytext=(fx, fy),
        textcoords="axes fraction",
        ha=ha,
        va=va,
        color=color,
        fontsize=9,
        arrowprops={"arrowstyle": "->", "color": color, "lw": 0.8, "shrinkA": 2, "shrinkB": 2},
    )


def design_response_figure(designs: Sequence[Any], *, title: str = "") -> Any:
    """Heading and steering of designed loops against their time-optimal trajectories.

    Parameters
    ----------
    designs : sequence of :class:`~headingctl.design.Design`
        Each contributes its verified run (solid) and the extremal trajectory of its
        time-optimal bound (dashed, same colour), with the 2 % band and the bound's
        settling instant marked.
    """
    plt = pyplot()
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for i, d in enumerate(designs):
        col = f"C{i}"
        r, b = d.result, d.bound
        lab = f"{d.speed:g} m/s: Kp {gain(d.kp)}, Kr {gain(d.yaw_rate_gain)} s"
        ax1.plot(r.time, r.heading / DEG, color=col, label=lab)
        ax2.plot(r.time, r.steering_angle / DEG, color=col)
        if b.feasible:
            ax1.plot(b.t, b.heading / DEG, color=col, ls="--", lw=1)
            ax2.plot(b.t, b.steering_angle / DEG, color=col, ls="--", lw=1)
            ax1.axvline(b.time, color=col, ls=":", lw=0.8)
        if d.settling_time is not None:
            ax1.plot(
                [d.settling_time],
                [r.heading[np.searchsorted(r.time, d.settling_time)] / DEG],
                "o",
                color=col,
                ms=4,
            )
    if designs:
        step = designs[0].spec.step / DEG
        band = designs[0].spec.band
        ax1.axhspan(
            step * (1 - band), step * (1 + band), color="0.85", zorder=0, label=f"±{band:.0%} band"
        )
    ax1.set_ylabel("heading [deg]")
    ax2.set_ylabel("steering angle [deg]")
    ax2.set_xlabel("time [s]")
    ax1.legend(fontsize=8, loc="lower right")
    ax1.set_title(
        title
        or "designs (solid) and time-optimal trajectories (dashed); dots: settling, dotted: bound",
        fontsize=9,
    )
    for ax in (ax1, ax2):
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    return fig


def schedule_figure(sched: Any, *, title: str = "") -> Any:
    """A gain schedule against speed: K_p, K_r, and the settling times it was verified at.

    Parameters
    ----------
    sched : :class:`~headingctl.design.GainSchedule`
    title : str, optional
        Default: the structure, the number of designs and the vehicle.

    Returns
    -------
    matplotlib.figure.Figure
        Three panels against speed [m/s]: K_p [rad/rad] (log scale) and K_r [s] at the
        design speeds (markers; red crosses where a design misses its spec) with the
        interpolation :meth:`~headingctl.design.GainSchedule.gains_at` uses between them
        (K_p log-linear, K_r linear); the designs' settling times against the
        time-optimal bound, and the interpolated gains' settling times halfway between
        design speeds (diamonds; red where they miss the spec). An oversteering
        vehicle's critical speed is drawn where it falls in the range.
    """
    plt = pyplot()
    v = np.asarray(sched.speeds, float)
    ok = np.asarray(sched.meets_spec, bool)
    fig, (ax_k, ax_r, ax_t) = plt.subplots(
        3, 1, figsize=(8, 8.2), sharex=True, constrained_layout=True
    )
    if v.size > 1:
        grid = np.linspace(v[0], v[-1], 400)
        g = np.array([sched.gains_at(float(x)) for x in grid])
        ax_k.plot(grid, g[:, 0], color="C0", lw=1.2, label="interpolated (log-linear)")
        ax_r.plot(grid, g[:, 1], color="C1", lw=1.2, label="interpolated (linear)")
    for ax, y, col in ((ax_k, sched.kp, "C0"), (ax_r, sched.yaw_rate_gain, "C1")):
        y = np.asarray(y, float)
        ax.plot(v[ok], y[ok], "o", color=col, ms=4, label="design speeds")
        if (~ok).any():
            ax.plot(v[~ok], y[~ok], "x", color="red", ms=7, mew=2, label="spec not met")
        ax.legend(fontsize=8, loc="best")
        ax.grid(True, which="both", alpha=0.3)
    ax_k.set_yscale("log")
    # plain numbers on the log axis (2, 3, 5 …), not 2 × 10^0: a schedule often spans less
    # than a decade, where the default leaves one or two labelled ticks
    from matplotlib.ticker import FuncFormatter, LogLocator

    plain = FuncFormatter(lambda y, _: f"{y:g}")
    ax_k.yaxis.set_major_formatter(plain)
    ax_k.yaxis.set_minor_locator(LogLocator(subs=(2.0, 3.0, 5.0)))
    ax_k.yaxis.set_minor_formatter(plain)
    ax_k.set_ylabel("K_p [rad/rad]")
    ax_r.set_ylabel("K_r [s]")
    ts = np.asarray(sched.settling_time, float)
    ax_t.plot(v, ts, "o-", color="C2", ms=4, lw=1, label="design: settling time")
    ax_t.plot(
        v,
        np.asarray(sched.time_optimal_bound, float),
        "--",
        color="0.4",
        lw=1,
        label="time-optimal bound",
    )
    check = sched.info.get("midpoint_check") if isinstance(sched.info, dict) else None
    if check and check.get("speed_m_s"):
        mv = np.asarray(check["speed_m_s"], float)
        mt = np.asarray(check["settling_time_s"], float)
        good = np.asarray(check["meets_spec"], bool) & np.isfinite(mt)
        ax_t.plot(
            mv[good],
            mt[good],
            "D",
            color="C4",
            ms=3.5,
            label="interpolated gains, halfway (spec met)",
        )
        miss = ~np.asarray(check["meets_spec"], bool)
        if miss.any():
            low = float(np.nanmin(np.r_[ts, mt[np.isfinite(mt)]]))
            ax_t.plot(
                mv[miss],
                np.where(np.isfinite(mt[miss]), mt[miss], low),
                "D",
                color="red",
                ms=5,
                label="interpolated gains, halfway (spec missed)",
            )
    ax_t.set_ylabel("settling time [s]")
    ax_t.set_xlabel("speed [m/s]")
    ax_t.grid(True, alpha=0.3)
    ax_t.legend(fontsize=8, loc="best")
    vc = sched.critical_speed
    if vc is not None and v[0] <= vc <= v[-1]:
        for ax in (ax_k, ax_r, ax_t):
            ax.axvline(vc, color="C3", ls=":", lw=1)
        ax_k.annotate(
            f"critical speed {vc:.1f} m/s",
            (vc, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(3, -12),
            textcoords="offset points",
            color="C3",
            fontsize=8,
        )
    vehicle = sched.info.get("vehicle", "") if isinstance(sched.info, dict) else ""
    fig.suptitle(
        title
        or f"gain schedule ({sched.structure}): {v.size} designs, {v[0]:g}-{v[-1]:g} m/s"
        + (f"; {vehicle}" if vehicle else ""),
        fontsize=10,
    )
    return fig


# --- path following: the course, the path driven, the signals -------------------------------


def _course_axes(ax: Any, course: Any) -> None:
    """Cones, lane limits and the reference path of a course on ``ax`` (x, y in m)."""
    plt = pyplot()
    p = course.path
    ax.plot(p.x, p.y, color="0.55", lw=1.0, ls="--", label="reference path")
    for sec in course.sections:
        if sec.gated:
            lo, hi = sec.limits
            for yv in (lo, hi):
                ax.plot([sec.start, sec.end], [yv, yv], color="tab:orange", lw=0.8)
    if course.cones:
        for c in course.cones:
            ax.add_patch(
                plt.Circle((c.x, c.y), max(course.cone_radius, 0.05), color="tab:orange", zorder=3)
            )
        ax.plot([], [], "o", color="tab:orange", ms=4, label="cones")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")


def follow_figure(
    results: Sequence[Any],
    *,
    title: str = "",
    snapshots: float = 0.5,
    labels: Sequence[str] | None = None,
) -> Any:
    """The course with the paths driven and footprint snapshots, and the signals under it.

    Parameters
    ----------
    results : sequence of FollowResult
        Runs over the same course (the first sets the course drawn).
    snapshots : float [s]
        Time between the footprint outlines drawn.
    labels : sequence of str, optional
        What tells the runs apart (default: their speeds); the verdict is added.
    """
    plt = pyplot()
    fig = plt.figure(figsize=(11, 10))
    grid = fig.add_gridspec(4, 2, height_ratios=[2.2, 1, 1, 1])
    ax0 = fig.add_subplot(grid[0, :])
    course = results[0].course
    _course_axes(ax0, course)
    colors = ["tab:blue", "tab:red", "tab:green", "tab:purple"]
    axes = [fig.add_subplot(grid[1 + i // 2, i % 2]) for i in range(6)]
    names = labels if labels is not None else [f"{r.inputs['speed']:.3g} m/s" for r in results]
    for r, col, name in zip(results, colors, names, strict=False):
        m = r.metrics
        verdict = "" if m.passed is None else (" passed" if m.passed else " failed")
        label = f"{name}{verdict}"
        ax0.plot(r.x, r.y, color=col, lw=1.4, label=f"driven, {label}")
        if r.footprint is not None:
            k = max(1, round(snapshots / (r.time[1] - r.time[0])))
            idx = np.arange(0, r.time.size, k)
            corners = r.footprint.corners(r.x[idx], r.y[idx], r.heading[idx])
            for c in corners:
                ax0.add_patch(plt.Polygon(c, closed=True, fill=False, ec=col, lw=0.6, alpha=0.6))
        hit = m.first_cone_hit
        if hit is not None:
            ax0.plot(hit["x"], hit["y"], "x", color=col, ms=10, mew=2.5)
        t = r.time
        axes[0].plot(t, r.cross_track_error, color=col, label=label)
        axes[1].plot(t, np.degrees(r.heading_error), color=col)
        axes[2].plot(t, np.degrees(r.steering_angle), color=col)
        axes[3].plot(t, r.lateral_acceleration, color=col)
        if r.motor_voltage is not None:
            axes[4].plot(t, r.motor_voltage, color=col)
        sim = r.simulation
        if sim.friction_use_front_axle is not None:
            axes[5].plot(t, sim.friction_use_front_axle, color=col, label="front")
            axes[5].plot(t, sim.friction_use_rear_axle, color=col, ls=":", label="rear")
    ax0.legend(loc="upper left", fontsize=8)
    for ax, lab in zip(
        axes,
        (
            "cross-track error [m]",
            "heading error [deg]",
            "steering angle [deg]",
            "lateral accel. [m/s²]",
            "motor voltage [V]",
            "friction use [-]",
        ),
        strict=True,
    ):
        ax.set_ylabel(lab, fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[-2:]:
        ax.set_xlabel("time [s]")
    if results[0].simulation.friction_use_front_axle is None:
        axes[5].text(
            0.5, 0.5, "linear plant: no tire forces", ha="center", transform=axes[5].transAxes
        )
        # an empty panel shows no scale that could be read as data
        axes[5].set_xticks([])
        axes[5].set_yticks([])
    else:
        axes[5].legend(fontsize=8, loc="lower right")
    axes[0].legend(fontsize=8)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return fig


def follow_animation(result: Any, path: str | Path, *, fps: float = 10.0) -> Path:
    """A GIF of the run: the course and the footprint moving over it (pillow's writer).

    Raises
    ------
    HeadingctlError
        pillow is not installed.
    """
    from .fileio import replacing

    try:
        import PIL  # noqa: F401
    except ImportError:
        raise HeadingctlError(
            "--animate needs pillow (python3 -m pip install pillow); nothing was written"
        ) from None
    plt = pyplot()
    from matplotlib.animation import FuncAnimation, PillowWriter

    fig, ax = plt.subplots(figsize=(10, 4))
    _course_axes(ax, result.course)
    (trail,) = ax.plot([], [], color="tab:blue", lw=1.4)
    box = plt.Polygon(np.zeros((4, 2)), closed=True, fill=True, fc="tab:blue", alpha=0.5)
    ax.add_patch(box)
    dt = result.time[1] - result.time[0]
    k = max(1, round(1.0 / (fps * dt)))
    frames = np.arange(0, result.time.size, k)
    fp = result.footprint

    def draw(i: int) -> Any:
        trail.set_data(result.x[: i + 1], result.y[: i + 1])
        if fp is not None:
            c = fp.corners(result.x[i : i + 1], result.y[i : i + 1], result.heading[i : i + 1])[0]
            box.set_xy(c)
        ax.set_title(f"t = {result.time[i]:.1f} s", fontsize=9)
        return trail, box

    anim = FuncAnimation(fig, draw, frames=frames, blit=False)
    p = Path(path)
    try:
        with replacing(p) as tmp:
            # pillow takes the format from the name: a temporary name ending in .gif
            gif = tmp.with_name(tmp.name + ".gif")
            try:
                anim.save(gif, writer=PillowWriter(fps=fps))
                os.replace(gif, tmp)
            finally:
                gif.unlink(missing_ok=True)
    finally:
        plt.close(fig)
    return p

"""Sweeps: a TOML config → a deterministic list of scenarios → a Parquet table of metrics.

The config states the loop family, a grid (cartesian or zipped) and/or seeded
Monte Carlo distributions over any parameter (see ``examples/sweep.toml``).
Scenarios are cut into chunks; each chunk is simulated by the batch engine
(in this process, on a local Dask cluster, or on an existing one) and written
to its own Parquet file atomically (temporary name, then rename), so an
interrupted sweep resumes by computing only the chunks that are missing, and
a chunk recomputed after a worker died replaces itself instead of adding rows.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from .control import inner_gain_critical
from .control.loop import LoopParams
from .errors import HeadingctlError, ParameterFileError
from .paper import paper_setup
from .paramfile import load_setup, read_toml
from .params import Setup
from .sim.batch import simulate_batch
from .sim.reference import Reference
from .units import DEG

__all__ = ["SweepConfig", "SweepPlan", "load_config", "plan", "run_sweep"]

PARAM_FIELDS = tuple(f.name for f in fields(LoopParams))
GAINS = ("kp", "inner_gain", "yaw_rate_gain")
#: Names a grid or distribution may use: gains, any LoopParams field, or <field>_scale.
SWEEPABLE = (*GAINS, *PARAM_FIELDS, *(f"{f}_scale" for f in PARAM_FIELDS), "steering_limit_deg")
_LOOP_KEYS = {"plant", "actuator", "sample_rate", "duration", "step", "target_deg", "vehicle",
              "kp", "inner_gain", "yaw_rate_gain", "chunk_size"}
_DISTRIBUTIONS = {"uniform", "normal", "lognormal", "choice"}


@dataclass(frozen=True, slots=True, kw_only=True)
class SweepConfig:
    """A parsed sweep configuration.

    Attributes
    ----------
    source : str
    plant, actuator : str
    sample_rate : float or None [Hz]
    duration, step : float [s]
    target : float [rad]
    setup : Setup
    fixed : dict
        Gains and parameters held fixed (SI).
    grid : dict of str to ndarray
    grid_mode : {"cartesian", "zip"}
    samples : int
        Monte Carlo draws (0: none).
    seed : int
    distributions : dict of str to (kind, args)
    chunk_size : int
    """

    source: str
    plant: str
    actuator: str
    sample_rate: float | None
    duration: float
    step: float
    target: float
    setup: Setup
    fixed: dict[str, float]
    grid: dict[str, np.ndarray]
    grid_mode: str
    samples: int
    seed: int
    distributions: dict[str, tuple[str, tuple[Any, ...]]]
    chunk_size: int
    text: str

    @property
    def digest(self) -> str:
        """Identity of the config's content (what a resumed run must match)."""
        return hashlib.blake2b(self.text.encode(), digest_size=8).hexdigest()


def _fail(path: str, where: str, msg: str) -> ParameterFileError:
    return ParameterFileError(path, where, msg)


def _values(path: str, key: str, spec: Any) -> np.ndarray:
    """A grid axis: a list, {start, stop, num} (linear) or {geomspace = [a, b], num}."""
    where = f"[grid] {key}"
    if isinstance(spec, list):
        if not spec or not all(isinstance(v, int | float) and not isinstance(v, bool)
                               for v in spec):
            raise _fail(path, where, "must be a non-empty list of numbers")
        return np.asarray(spec, dtype=float)
    if isinstance(spec, dict):
        num = spec.get("num")
        if not isinstance(num, int) or isinstance(num, bool) or num < 1:
            raise _fail(path, where, "needs num = a whole number >= 1")
        if "geomspace" in spec:
            a, b = spec["geomspace"]
            if not (a > 0 and b > 0):
                raise _fail(path, where, "geomspace needs two numbers > 0")
            return np.geomspace(float(a), float(b), num)
        if "start" in spec and "stop" in spec:
            return np.linspace(float(spec["start"]), float(spec["stop"]), num)
        raise _fail(path, where, "must be a list, {start, stop, num} or {geomspace = [a, b], num}")
    raise _fail(path, where, f"must be a list or a table, got {spec!r}")


def _check_name(path: str, section: str, key: str) -> None:
    if key not in SWEEPABLE:
        import difflib

        close = difflib.get_close_matches(key, SWEEPABLE, n=1, cutoff=0.6)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise _fail(path, f"[{section}] {key}", f"unknown parameter{hint} (sweepable: gains "
                    f"{', '.join(GAINS)}, any of {', '.join(PARAM_FIELDS)}, or <field>_scale)")


def load_config(path: str | Path) -> SweepConfig:
    """Read and validate a sweep config (errors name the file and key)."""
    p = Path(path)
    doc, text = read_toml(p)
    src = str(p)
    unknown = set(doc) - {"loop", "grid", "monte_carlo"}
    if unknown:
        raise _fail(src, f"[{sorted(unknown)[0]}]", "unknown section (valid: [loop], [grid], "
                    "[monte_carlo])")
    loop = doc.get("loop", {})
    bad = set(loop) - _LOOP_KEYS
    if bad:
        raise _fail(src, f"[loop] {sorted(bad)[0]}", f"unknown key (valid: "
                    f"{', '.join(sorted(_LOOP_KEYS))})")
    plant = loop.get("plant", "dynamic")
    actuator = loop.get("actuator", "motor")
    if plant not in ("dynamic", "kinematic"):
        raise _fail(src, f"[loop] plant = {plant!r}", 'must be "dynamic" or "kinematic"')
    if actuator not in ("motor", "ideal"):
        raise _fail(src, f"[loop] actuator = {actuator!r}", 'must be "motor" or "ideal"')
    num: dict[str, float] = {}
    for key, default in (("duration", 5.0), ("step", 1e-3), ("target_deg", 20.0)):
        v = loop.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or (
                v <= 0 if key != "target_deg" else v == 0):
            raise _fail(src, f"[loop] {key} = {v!r}", "must be a finite number "
                        + ("> 0" if key != "target_deg" else "other than 0"))
        num[key] = float(v)
    sr = loop.get("sample_rate")
    if sr is not None and (isinstance(sr, bool) or not isinstance(sr, int | float) or sr <= 0):
        raise _fail(src, f"[loop] sample_rate = {sr!r}", "must be a number > 0 Hz (or omitted)")
    vehicle = loop.get("vehicle", "paper")
    if vehicle == "paper":
        setup = paper_setup()
    else:
        vp = Path(vehicle)
        setup = load_setup(vp if vp.is_absolute() else p.parent / vp)
    fixed = {k: float(loop[k]) for k in GAINS if k in loop}
    fixed.setdefault("inner_gain", inner_gain_critical(setup.actuator))
    fixed.setdefault("yaw_rate_gain", 0.0)
    grid_doc = dict(doc.get("grid", {}))
    mode = grid_doc.pop("mode", "cartesian")
    if mode not in ("cartesian", "zip"):
        raise _fail(src, f"[grid] mode = {mode!r}", 'must be "cartesian" or "zip"')
    grid = {}
    for key, spec in grid_doc.items():
        _check_name(src, "grid", key)
        grid[key] = _values(src, key, spec)
    if mode == "zip" and len({v.size for v in grid.values()}) > 1:
        raise _fail(src, "[grid]", "zipped axes must have the same length: "
                    + ", ".join(f"{k} {v.size}" for k, v in grid.items()))
    mc = dict(doc.get("monte_carlo", {}))
    samples = mc.pop("samples", 0)
    seed = mc.pop("seed", 0)
    dists_doc = mc.pop("distributions", {})
    if mc:
        raise _fail(src, f"[monte_carlo] {sorted(mc)[0]}", "unknown key (valid: samples, seed, "
                    "[monte_carlo.distributions])")
    if not isinstance(samples, int) or isinstance(samples, bool) or samples < 0:
        raise _fail(src, f"[monte_carlo] samples = {samples!r}", "must be a whole number >= 0")
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise _fail(src, f"[monte_carlo] seed = {seed!r}", "must be a whole number")
    dists: dict[str, tuple[str, tuple[Any, ...]]] = {}
    for key, spec in dists_doc.items():
        _check_name(src, "monte_carlo.distributions", key)
        if not isinstance(spec, dict) or len(spec) != 1 or next(iter(spec)) not in _DISTRIBUTIONS:
            raise _fail(src, f"[monte_carlo.distributions] {key}",
                        "must be one of {uniform = [lo, hi]}, {normal = [mean, sd]}, "
                        "{lognormal = [mu, sigma]}, {choice = [values...]}")
        kind, args = next(iter(spec.items()))
        dists[key] = (kind, tuple(args))
    if samples and not dists:
        raise _fail(src, "[monte_carlo]", "samples given but no [monte_carlo.distributions]")
    if dists and not samples:
        raise _fail(src, "[monte_carlo] samples", "missing (distributions need a sample count)")
    chunk = loop.get("chunk_size", 1024)
    if not isinstance(chunk, int) or isinstance(chunk, bool) or chunk < 1:
        raise _fail(src, f"[loop] chunk_size = {chunk!r}", "must be a whole number >= 1")
    if "kp" not in fixed and "kp" not in grid and "kp" not in dists:
        raise _fail(src, "[loop] kp", "missing: give kp in [loop], [grid] or the distributions")
    return SweepConfig(source=src, plant=plant, actuator=actuator,
                       sample_rate=None if sr is None else float(sr), duration=num["duration"],
                       step=num["step"], target=num["target_deg"] * DEG, setup=setup,
                       fixed=fixed, grid=grid, grid_mode=mode, samples=samples, seed=seed,
                       distributions=dists, chunk_size=chunk, text=text)


@dataclass(frozen=True, slots=True)
class SweepPlan:
    """Every scenario's inputs, in a fixed order, with stable ids."""

    config: SweepConfig
    columns: dict[str, np.ndarray]  # gains and every LoopParams field, SI, shape (S,)
    ids: np.ndarray  # str, shape (S,)

    def __len__(self) -> int:
        return int(self.ids.size)

    def chunks(self) -> Iterator[tuple[int, slice]]:
        n = self.config.chunk_size
        for k, lo in enumerate(range(0, len(self), n)):
            yield k, slice(lo, min(len(self), lo + n))


def _draw(rng: np.random.Generator, kind: str, args: tuple[Any, ...], n: int) -> np.ndarray:
    if kind == "uniform":
        return rng.uniform(float(args[0]), float(args[1]), n)
    if kind == "normal":
        return rng.normal(float(args[0]), float(args[1]), n)
    if kind == "lognormal":
        return rng.lognormal(float(args[0]), float(args[1]), n)
    return rng.choice(np.asarray(args, dtype=float), n)


def plan(cfg: SweepConfig) -> SweepPlan:
    """Expand grid × Monte Carlo samples into the scenario list."""
    axes = list(cfg.grid)
    if not axes:
        grid_cols: dict[str, np.ndarray] = {}
        n_grid = 1
    elif cfg.grid_mode == "zip":
        grid_cols = dict(cfg.grid)
        n_grid = next(iter(cfg.grid.values())).size
    else:
        mesh = np.meshgrid(*(cfg.grid[a] for a in axes), indexing="ij")
        grid_cols = {a: m.ravel() for a, m in zip(axes, mesh, strict=True)}
        n_grid = mesh[0].size
    n_mc = max(cfg.samples, 1)
    rng = np.random.default_rng(cfg.seed)
    mc_cols = {k: _draw(rng, kind, args, cfg.samples) for k, (kind, args) in
               cfg.distributions.items()}
    # every grid point meets every Monte Carlo draw (the same draws at each grid point)
    cols: dict[str, np.ndarray] = {k: np.repeat(v, n_mc) for k, v in grid_cols.items()}
    cols.update({k: np.tile(v, n_grid) for k, v in mc_cols.items()})
    S = n_grid * n_mc
    base = LoopParams.from_setup(cfg.setup, 1.0)
    out: dict[str, np.ndarray] = {}
    for f in PARAM_FIELDS:
        v = np.full(S, float(getattr(base, f)[0]))
        if f in cfg.fixed:
            v[:] = cfg.fixed[f]
        if f in cols:
            v = cols[f].astype(float).copy()
        if f"{f}_scale" in cols:
            v = v * cols[f"{f}_scale"]
        out[f] = v
    if "steering_limit_deg" in cols:
        out["steering_limit"] = cols["steering_limit_deg"] * DEG
    for g in GAINS:
        out[g] = cols[g].astype(float) if g in cols else np.full(S, cfg.fixed.get(g, np.nan))
    out["mc_sample"] = np.tile(np.arange(n_mc), n_grid) if cfg.samples else np.zeros(S, int)
    keyed = np.column_stack([out[k] for k in (*GAINS, *PARAM_FIELDS)])
    family = f"{cfg.plant}|{cfg.actuator}|{cfg.sample_rate}|{cfg.duration}|{cfg.step}|" \
             f"{cfg.target!r}"
    ids = np.array([hashlib.blake2b((family + "|" + row.tobytes().hex()).encode(),
                                    digest_size=8).hexdigest() for row in keyed])
    return SweepPlan(config=cfg, columns=out, ids=ids)


def _family(cfg: SweepConfig) -> dict[str, Any]:
    return {"plant": cfg.plant, "actuator": cfg.actuator, "sample_rate": cfg.sample_rate,
            "duration": cfg.duration, "step": cfg.step, "target": cfg.target}


def compute_chunk(family: dict[str, Any], cols: dict[str, np.ndarray],
                  threads: int | None = None) -> dict[str, np.ndarray]:
    """Metrics of one chunk of scenarios (run here or on a Dask worker).

    Takes only numbers, so a remote worker needs none of the client's files.
    """
    if threads is not None:
        import numba

        numba.set_num_threads(threads)
    params = LoopParams(**{f: cols[f] for f in PARAM_FIELDS})
    res = simulate_batch(params, kp=cols["kp"], inner_gain=cols["inner_gain"],
                         yaw_rate_gain=cols["yaw_rate_gain"], plant=family["plant"],
                         actuator=family["actuator"],
                         reference=Reference.step(family["target"]),
                         duration=family["duration"], step=family["step"],
                         sample_rate=family["sample_rate"], chunk_size=len(params))
    return res.metrics


def _table(row: dict[str, Any], digest: str) -> Any:
    import pyarrow as pa

    cols = {}
    for k, v in row.items():
        a = np.asarray(v)
        cols[k] = pa.array(a.astype(str) if a.dtype == object else a)
    meta = {b"headingctl.config": digest.encode(), b"headingctl.version": __version__.encode()}
    return pa.table(cols).replace_schema_metadata(meta)


def _parts_dir(out: Path) -> Path:
    return out.with_name(out.name + ".parts")


def _write_atomic(table: Any, path: Path) -> None:
    import pyarrow.parquet as pq

    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)  # atomic on POSIX: a chunk file is whole or absent


def run_sweep(cfg: SweepConfig, out: str | Path, *, workers: int | None = None,
              scheduler: str | None = None, resume: bool = False, overwrite: bool = False,
              progress: Callable[[int, int], None] | None = None) -> Path:
    """Run a sweep and write ``out`` (Parquet): one row per scenario.

    Parameters
    ----------
    cfg : SweepConfig
    out : path
        The result table. Chunk files go to ``<out>.parts/`` while running.
    workers : int, optional
        Run on a local Dask cluster with this many worker processes.
    scheduler : str, optional
        Address of an existing Dask scheduler (``tcp://host:port``).
    resume : bool
        Keep the chunk files already written by this config; compute the rest.
    overwrite : bool
        Replace an existing ``out`` (otherwise refused).
    progress : callable, optional
        Called with (scenarios done, scenarios total).
    """
    import pyarrow.parquet as pq

    out = Path(out)
    if out.exists() and not (overwrite or resume):
        raise HeadingctlError(f"{out}: exists; not overwritten (pass --resume to complete it "
                              "or --overwrite to replace it)")
    if not out.parent.is_dir():
        raise HeadingctlError(f"{out}: folder {out.parent} does not exist")
    pl = plan(cfg)
    parts = _parts_dir(out)
    parts.mkdir(exist_ok=True)
    manifest = parts / "config.json"
    if manifest.exists():
        old = json.loads(manifest.read_text())
        if old.get("digest") != cfg.digest:
            if not overwrite:
                raise HeadingctlError(f"{parts}: holds chunks of a different config; pass "
                                      "--overwrite to start again")
            for f in parts.glob("chunk-*.parquet"):
                f.unlink()
        elif not resume and not overwrite:
            raise HeadingctlError(f"{parts}: an unfinished run of this config is there; pass "
                                  "--resume to complete it or --overwrite to start again")
        elif overwrite and not resume:
            for f in parts.glob("chunk-*.parquet"):
                f.unlink()
    manifest.write_text(json.dumps({"digest": cfg.digest, "source": cfg.source,
                                    "scenarios": len(pl)}))
    todo = []
    done = 0
    for k, sl in pl.chunks():
        f = parts / f"chunk-{k:05d}.parquet"
        if f.exists():
            done += sl.stop - sl.start
        else:
            todo.append((k, sl))
    total = len(pl)
    if progress is not None:
        progress(done, total)

    slices = dict(pl.chunks())

    def inputs(k: int) -> dict[str, np.ndarray]:
        return {name: v[slices[k]] for name, v in pl.columns.items()}

    def finish(k: int, metrics: dict[str, np.ndarray]) -> None:
        nonlocal done
        sl = slices[k]
        row: dict[str, Any] = {"scenario_id": pl.ids[sl], "chunk": np.full(sl.stop - sl.start, k)}
        row.update(inputs(k))
        row.update(metrics)
        _write_atomic(_table(row, cfg.digest), parts / f"chunk-{k:05d}.parquet")
        done += sl.stop - sl.start
        if progress is not None:
            progress(done, total)

    fam = _family(cfg)
    if workers is None and scheduler is None:
        for k, _sl in todo:
            finish(k, compute_chunk(fam, inputs(k)))
    else:
        _run_dask(fam, [(k, inputs(k)) for k, _ in todo], finish, workers=workers,
                  scheduler=scheduler, tag=cfg.digest)
    import pyarrow as pa

    tables = [pq.read_table(parts / f"chunk-{k:05d}.parquet") for k, _ in pl.chunks()]
    table = pa.concat_tables(tables).replace_schema_metadata(tables[0].schema.metadata)
    _write_atomic(table, out)
    for f in parts.glob("chunk-*.parquet"):
        f.unlink()
    manifest.unlink()
    parts.rmdir()
    return out


def _run_dask(family: dict[str, Any], todo: list[tuple[int, dict[str, np.ndarray]]],
              finish: Callable[[int, dict[str, np.ndarray]], None], *, workers: int | None,
              scheduler: str | None, tag: str) -> None:
    try:
        from dask.distributed import Client, LocalCluster, as_completed
    except ImportError:  # pragma: no cover - depends on the environment
        raise HeadingctlError('--workers/--scheduler need Dask: pip install '
                              '"headingctl[distributed]"') from None
    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        futures = {client.submit(compute_chunk, family, cols, 1, pure=False,
                                 key=f"headingctl-chunk-{tag}-{k}"): k
                   for k, cols in todo}
        for fut, result in as_completed(futures, with_results=True):
            finish(futures[fut], result)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()

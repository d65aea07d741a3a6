"""Parameter sweeps: grids and Monte-Carlo draws of any run setting, in parallel.

Each point of the sweep is the scenario run with the base overrides (``maglev run``'s
options) and the point's own overrides.  Points run on an executor with the
``concurrent.futures`` interface: local processes by default, or a Dask distributed cluster
(``Client.get_executor()``), through the same code.  Every run's seed derives from the sweep
seed and the point's index, ``SeedSequence([seed, index])``, so the rows do not depend on the
worker count or the order the points finish in.  A point that fails is recorded with its
error and never stops the sweep.
"""

from __future__ import annotations

import concurrent.futures
import itertools
import math
import os
import re
import traceback
from collections.abc import Iterable, Mapping
from dataclasses import fields

import numpy as np
from threadpoolctl import threadpool_limits

from scenarios.config import ALIASES, PLANT_FIELDS, RunConfig, parse_value

#: partial results are saved at most this often during a sweep [s]
SAVE_EVERY_S = 2.0

#: the metric the stability/performance map colours by, in order of preference
MAP_METRICS = ("tracking_rms_error_mm", "peak_deviation_mm", "max_abs_error_mm")


def _field(key: str):
    name = ALIASES.get(key, key)
    by_name = {f.name: f for f in fields(RunConfig)}
    if name not in by_name:
        raise ValueError(f"sweep key {key!r}: not a setting; allowed: {', '.join(sorted(set(by_name) | set(ALIASES)))}")
    return by_name[name]


def parse_grid(items: Iterable[str]) -> dict[str, list]:
    """``key=v1,v2,…`` items to {field: [typed values]}."""
    grid: dict[str, list] = {}
    for item in items:
        key, sep, values = item.partition("=")
        if not sep or not values.strip():
            raise ValueError(f"--grid {item!r}: must be key=v1,v2,...")
        f = _field(key.strip())
        grid[f.name] = [parse_value(f.name, f.type, v) for v in values.split(",")]
    return grid


def parse_vary(items: Iterable[str]) -> dict[str, float]:
    """``key=±20%`` items to {field: 0.2}."""
    vary = {}
    for item in items:
        key, sep, spec = item.partition("=")
        match = re.fullmatch(r"\s*(?:±|\+-|\+/-)?\s*([0-9.]+)\s*%\s*", spec)
        if not sep or not match:
            raise ValueError(f"--vary {item!r}: must be key=±P% (for example mass_kg=±20%)")
        f = _field(key.strip())
        if f.type not in ("float", "float | None"):
            raise ValueError(f"--vary {key!r}: only numeric settings can vary (it is {f.type})")
        fraction = float(match.group(1)) / 100
        if not 0 < fraction < 1:
            raise ValueError(f"--vary {item!r}: the spread must be in (0, 100) %")
        vary[f.name] = fraction
    return vary


def grid_points(grid: Mapping[str, list]) -> list[dict]:
    """Every combination of the grid's values, in a fixed order."""
    keys = list(grid)
    return [dict(zip(keys, combo)) for combo in itertools.product(*(grid[k] for k in keys))] if keys else [{}]


def monte_carlo_points(n: int, vary: Mapping[str, float], base: RunConfig, seed: int) -> list[dict]:
    """n draws, each key uniform in base·(1 ± spread); plant constants default to the model's."""
    from twin.plant import Plant

    nominal = Plant.nominal_params().__dict__
    centre = {}
    for key in vary:
        value = getattr(base, key)
        if value is None and key in PLANT_FIELDS:
            value = nominal[key]
        if value is None:
            raise ValueError(f"--vary {key}: it has no base value to vary around; set one with --set {key}=…")
        centre[key] = float(value)
    points = []
    for index in range(n):
        rng = np.random.default_rng(np.random.SeedSequence([seed, index, 1]))
        points.append({key: centre[key] * (1 + rng.uniform(-spread, spread)) for key, spread in vary.items()})
    return points


def run_seed(sweep_seed: int, index: int) -> int:
    """The seed of point ``index``: independent of the workers and the order."""
    return int(np.random.SeedSequence([sweep_seed, index]).generate_state(1)[0])


def run_point(scenario_name: str, base: Mapping, point: Mapping, index: int, sweep_seed: int) -> list[dict]:
    """One point of the sweep: a row per variant (parameters, metrics, status, or the error)."""
    import time

    from scenarios import registry
    from scenarios.scenario import run_scenario

    overrides = dict(base) | dict(point)
    if "seed" not in point:
        overrides["seed"] = run_seed(sweep_seed, index)
    row_base = {"index": index} | {k: _cell(v) for k, v in point.items()} | {"seed": overrides["seed"]}
    start = time.perf_counter()
    try:
        # one BLAS thread per run: the workers are the parallelism.  OpenBLAS's idle threads
        # spin, so two workers with two BLAS threads each ran no faster than one worker.
        with threadpool_limits(limits=1):
            outcome = run_scenario(registry.get(scenario_name), overrides, progress=False)
    except Exception as error:  # recorded, never raised: one bad point must not stop the sweep
        return [row_base | {"variant": "", "status": "error", "error": f"{type(error).__name__}: {error}",
                            "traceback": traceback.format_exc(limit=3), "wall_time_s": time.perf_counter() - start}]
    rows = []
    for variant, result, metrics in outcome.runs:
        rows.append(row_base | {"variant": variant.label, "controller": result.config.controller,
                                "status": result.outcome.status.value, "t_end_s": result.outcome.t_end_s,
                                "error": "", "wall_time_s": result.wall_time_s}
                    | {k: _cell(v) for k, v in metrics.items() if k not in ("status",)})
    return rows


def _cell(value):
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    return str(value)


def make_executor(workers: int | None = None, dask_address: str | None = None):
    """A concurrent.futures executor: local processes, or a Dask cluster's."""
    if dask_address:
        try:
            from distributed import Client
        except ImportError:
            raise ValueError("--dask needs dask.distributed: pip install 'dask[distributed]'") from None
        client = Client(dask_address)
        return client.get_executor(), client
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise ValueError(f"--workers = {workers}: must be ≥ 1")
    return concurrent.futures.ProcessPoolExecutor(max_workers=workers), None


def run_sweep(scenario_name: str, base: Mapping, points: list[dict], executor, sweep_seed: int = 0,
              progress: bool = True, on_rows=None) -> list[dict]:
    """Run every point on ``executor``; rows sorted by point index then variant.

    ``on_rows(rows_so_far)`` is called as points finish, at most every ``SAVE_EVERY_S``
    seconds (to save partial results).  On KeyboardInterrupt the pending points are
    cancelled and the finished rows returned.
    """
    import time

    from tqdm import tqdm

    futures = {executor.submit(run_point, scenario_name, dict(base), point, index, sweep_seed): index
               for index, point in enumerate(points)}
    rows: list[dict] = []
    saved_at = time.monotonic()
    try:
        with tqdm(total=len(futures), desc=f"sweep {scenario_name}", unit="run", disable=not progress) as bar:
            for future in concurrent.futures.as_completed(futures):
                index = futures[future]
                try:
                    rows.extend(future.result())
                except Exception as error:  # the worker itself died
                    rows.append({"index": index, "status": "error", "error": f"{type(error).__name__}: {error}"})
                bar.update(1)
                if on_rows is not None and time.monotonic() - saved_at > SAVE_EVERY_S:
                    on_rows(sorted_rows(rows))
                    saved_at = time.monotonic()
    except KeyboardInterrupt:
        for future in futures:
            future.cancel()
        raise SweepInterrupted(sorted_rows(rows)) from None
    return sorted_rows(rows)


class SweepInterrupted(Exception):
    def __init__(self, rows: list[dict]):
        super().__init__(f"interrupted after {len(rows)} rows")
        self.rows = rows


def sorted_rows(rows: list[dict]) -> list[dict]:
    return sorted(rows, key=lambda r: (r.get("index", -1), str(r.get("variant", ""))))


def write_rows(rows: list[dict], out_dir, stem: str = "sweep") -> None:
    """``sweep.csv`` and ``sweep.parquet``, atomically."""
    import io
    from pathlib import Path

    import pandas as pd

    from scenarios.io import write_bytes_atomic, write_text_atomic

    frame = pd.DataFrame(rows).drop(columns=["traceback"], errors="ignore")
    out_dir = Path(out_dir)
    write_text_atomic(out_dir / f"{stem}.csv", frame.to_csv(index=False))
    buffer = io.BytesIO()
    frame.to_parquet(buffer, index=False)
    write_bytes_atomic(out_dir / f"{stem}.parquet", buffer.getvalue())


def map_figure(rows: list[dict], swept: list[str], title: str):
    """The stability/performance map: the first two swept settings as axes, a panel per
    controller, colour = the RMS error, a cross where the ball was lost."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes_keys = [k for k in swept if k != "controller"][:2]
    metric = next((m for m in MAP_METRICS if any(isinstance(r.get(m), float) for r in rows)), None)
    controllers = sorted({r.get("controller") or "?" for r in rows})
    fig, axes = plt.subplots(1, len(controllers), figsize=(5.5 * len(controllers) + 1.5, 4.8), squeeze=False,
                             constrained_layout=True)
    values = [r[metric] for r in rows if metric and isinstance(r.get(metric), float) and r.get("status") == "ok"]
    vmin, vmax = (min(values), max(values)) if values else (0, 1)
    scatter = None
    for ax, controller in zip(axes[0], controllers):
        mine = [r for r in rows if (r.get("controller") or "?") == controller]
        x = [float(r.get(axes_keys[0], 0) or 0) if axes_keys else i for i, r in enumerate(mine)]
        y = [float(r.get(axes_keys[1], 0) or 0) if len(axes_keys) > 1 else 0.0 for r in mine]
        ok = [r.get("status") == "ok" for r in mine]
        c = [r.get(metric) if isinstance(r.get(metric), float) else math.nan for r in mine]
        scatter = ax.scatter([a for a, good in zip(x, ok) if good], [b for b, good in zip(y, ok) if good],
                             c=[v for v, good in zip(c, ok) if good], cmap="viridis", vmin=vmin, vmax=vmax,
                             s=120, marker="s", edgecolors="k")
        ax.scatter([a for a, good in zip(x, ok) if not good], [b for b, good in zip(y, ok) if not good],
                   marker="x", color="r", s=90)
        ax.set_title(f"{controller.upper()}")
        ax.set_xlabel(_label(axes_keys[0]) if axes_keys else "run")
        ax.set_ylabel(_label(axes_keys[1]) if len(axes_keys) > 1 else "")
        ax.grid(True, alpha=0.3)
        ax.margins(0.12)
    if scatter is not None and metric:
        fig.colorbar(scatter, ax=axes[0].tolist(), label=_label(metric) + " (squares: ball kept)")
    fig.suptitle(title + " — ✕: ball lost or run failed")
    return fig


def _label(key: str) -> str:
    """A field name with its unit as an axis label (gap_mm → "gap [mm]")."""
    units = {"_mm_s": "mm/s", "_mm2": "mm²", "_mm": "mm", "_ms": "ms", "_s": "s", "_hz": "Hz", "_kg": "kg",
             "_ohm": "Ω", "_H": "H", "_A": "A", "_V": "V", "_N": "N"}
    for suffix, unit in units.items():
        if key.endswith(suffix):
            return f"{key[: -len(suffix)].replace('_', ' ')} [{unit}]"
    return {"km": "K_m [N·m²/A²]"}.get(key, key.replace("_", " "))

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
import os
import re
import traceback
from collections.abc import Iterable, Mapping

import numpy as np
from threadpoolctl import threadpool_limits

from sim.config import ALIASES, PLANT_FIELDS, RunConfig
from sim.errors import ConfigError
from sim.fields import nominal_params

#: partial results are saved at most this often during a sweep [s]
SAVE_EVERY_S = 2.0


def _key(key: str) -> str:
    return ALIASES.get(key.strip(), key.strip())


def parse_grid(items: Iterable[str]) -> dict[str, list[str]]:
    """``key=v1,v2,…`` items to {setting: [its values as text]}; each point checks them."""
    grid: dict[str, list[str]] = {}
    for item in items:
        key, sep, values = item.partition("=")
        if not sep or not values.strip():
            raise ConfigError(f"--grid {item!r}: must be key=v1,v2,...")
        grid[_key(key)] = [v.strip() for v in values.split(",")]
    return grid


def parse_vary(items: Iterable[str]) -> dict[str, float]:
    """``key=±20%`` items to {setting: 0.2}."""
    vary = {}
    for item in items:
        key, sep, spec = item.partition("=")
        match = re.fullmatch(r"\s*(?:±|\+-|\+/-)?\s*([0-9.]+)\s*%\s*", spec)
        if not sep or not match:
            raise ConfigError(f"--vary {item!r}: must be key=±P% (for example mass_kg=±20%)")
        fraction = float(match.group(1)) / 100
        if not 0 < fraction < 1:
            raise ConfigError(f"--vary {item!r}: the spread must be in (0, 100) %")
        vary[_key(key)] = fraction
    return vary


def grid_points(grid: Mapping[str, list]) -> list[dict]:
    """Every combination of the grid's values, in a fixed order."""
    keys = list(grid)
    return [dict(zip(keys, combo)) for combo in itertools.product(*(grid[k] for k in keys))] if keys else [{}]


def monte_carlo_points(n: int, vary: Mapping[str, float], base: RunConfig, seed: int) -> list[dict]:
    """n draws, each setting uniform in base·(1 ± spread); plant constants default to the model's."""
    nominal = nominal_params().__dict__
    centre = {}
    for key in vary:
        value = base.get(key)
        if value is None and key in PLANT_FIELDS:
            value = nominal[key]
        if value is None:
            raise ConfigError(f"--vary {key}: it has no base value to vary around; set one with --set {key}=…")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"--vary {key}: only numeric settings can vary (it is {value!r})")
        centre[key] = float(value)
    points = []
    for index in range(n):
        rng = np.random.default_rng(np.random.SeedSequence([seed, index, 1]))
        points.append({key: centre[key] * (1 + rng.uniform(-spread, spread)) for key, spread in vary.items()})
    return points


def sweep_points(scenario, base: Mapping, points: Iterable[Mapping]) -> list[dict]:
    """The points a sweep runs, typed and checked before anything runs.

    A key that means nothing to a point's controller (λ for PIV) is dropped from that point,
    and points that become identical run once.  A bad value is a ConfigError naming it."""
    scenario.configs(base)
    start = scenario.base.with_overrides(scenario.base.applicable(base))
    out: list[dict] = []
    seen: list[RunConfig] = []
    for point in points:
        kept = start.applicable(point)
        config = start.with_overrides(kept)
        scenario.configs(dict(base) | dict(kept))  # every variant of the scenario accepts it
        if config in seen:
            continue
        seen.append(config)
        out.append({_key(key): config.get(key) for key in kept})
    return out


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
                                "controller_label": result.controller_label,
                                "status": result.outcome.status.value, "t_end_s": result.outcome.t_end_s,
                                "error": (result.outcome.error or {}).get("message", ""),
                                "wall_time_s": result.wall_time_s}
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
            raise ConfigError("--dask needs dask.distributed: pip install 'dask[distributed]'") from None
        client = Client(dask_address)
        return client.get_executor(), client
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise ConfigError(f"--workers = {workers}: must be ≥ 1")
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


def sweep_command(scenario_name: str, base: dict, grid: list[str], vary: list[str], monte_carlo: int | None = None,
                  workers: int | None = None, dask: str | None = None, sweep_seed: int = 0, out: str | None = None,
                  force: bool = False, progress: bool = True) -> int:
    """``maglev sweep``: every point checked, then run in parallel; rows written as they finish."""
    import sys

    from maglev.figures import map_figure
    from maglev.outputs import fresh_out_dir, mark_latest, save_figure_atomic, write_rows
    from scenarios import registry

    scenario = registry.get(scenario_name)
    grid_values = parse_grid(grid)
    spreads = parse_vary(vary)
    if monte_carlo and not spreads:
        raise ConfigError("--monte-carlo N needs at least one --vary key=±P%")
    if spreads and not monte_carlo:
        raise ConfigError("--vary needs --monte-carlo N")
    combos = grid_points(grid_values)
    if monte_carlo:
        start = scenario.base.with_overrides(scenario.base.applicable(base))
        draws = monte_carlo_points(monte_carlo, spreads, start, sweep_seed)
        combos = [g | d for g in combos for d in draws]
    points = sweep_points(scenario, base, combos)
    out_dir = fresh_out_dir(f"sweep-{scenario.name}", out, force)
    executor, client = make_executor(workers, dask)
    swept = list(grid_values) + list(spreads)
    try:
        with executor:
            rows = run_sweep(scenario.name, base, points, executor, sweep_seed, progress=progress,
                             on_rows=lambda r: write_rows(r, out_dir))
    except SweepInterrupted as stop:
        write_rows(stop.rows, out_dir)
        print(f"maglev sweep: interrupted; {len(stop.rows)} finished rows kept in {out_dir}/", file=sys.stderr)
        return 130
    finally:
        if client is not None:
            client.close()
    write_rows(rows, out_dir)
    save_figure_atomic(map_figure(rows, swept, f"{scenario.title}: sweep of {', '.join(swept) or 'nothing'}"),
                       out_dir / "map.png", dpi=110)
    mark_latest(out_dir)
    failed = sum(r.get("status") == "error" for r in rows)
    lost = sum(r.get("status") not in ("ok", "error") for r in rows)
    print(f"{len(points)} points, {len(rows)} runs: {len(rows) - failed - lost} ok, {lost} lost the ball, "
          f"{failed} failed; written to {out_dir}/ (sweep.csv, sweep.parquet, map.png)")
    return 0

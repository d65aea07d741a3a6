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
import json
import os
import re
import traceback
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from maglev.outputs import write_json_atomic, write_rows
from maglev.processes import signals_end_the_run, worker_init
from maglev.sim.config import ALIASES, PLANT_FIELDS, RunConfig
from maglev.sim.errors import ConfigError
from maglev.sim.fields import nominal_params

#: the tables are rewritten from the finished points at most this often during a sweep [s]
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
    start = scenario.base.with_applicable(base)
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

    from maglev.scenarios import registry
    from maglev.scenarios.scenario import run_scenario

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
        return [
            row_base
            | {
                "variant": "",
                "status": "error",
                "error": f"{type(error).__name__}: {error}",
                "traceback": traceback.format_exc(limit=3),
                "wall_time_s": time.perf_counter() - start,
            }
        ]
    rows = []
    for variant, result, metrics in outcome.runs:
        rows.append(
            row_base
            | {
                "variant": variant.label,
                "controller": result.config.controller,
                "controller_label": result.controller_label,
                "status": result.outcome.status.value,
                "t_end_s": result.outcome.t_end_s,
                "error": (result.outcome.error or {}).get("message", ""),
                "wall_time_s": result.wall_time_s,
            }
            | {k: _cell(v) for k, v in metrics.items() if k not in ("status",)}
        )
    return rows


def _cell(value):
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    return str(value)


def make_executor(workers: int | None = None, dask_address: str | None = None):
    """(executor, Dask client or None): local processes, or a Dask cluster (its tasks are
    submitted through the client, which also counts the retries of a lost worker's tasks)."""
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
    return _pool(workers), None


def _pool(workers: int) -> concurrent.futures.ProcessPoolExecutor:
    """Local worker processes that end with this one, however it ends (``worker_init``)."""
    return concurrent.futures.ProcessPoolExecutor(max_workers=workers, initializer=worker_init)


def run_sweep(
    scenario_name: str,
    base: Mapping,
    points: list[dict],
    executor,
    sweep_seed: int = 0,
    progress: bool = True,
    on_point=None,
    skip: Iterable[int] = (),
    client=None,
    stats: dict | None = None,
) -> list[dict]:
    """Run every point not in ``skip`` on ``executor`` (or through the Dask ``client``); the
    rows sorted by point index then variant.

    ``on_point(index, rows)`` is called as each point finishes (to write it).  A point whose
    worker was lost is retried (Dask reschedules it; a broken process pool is replaced and
    the point resubmitted), at most ``MAX_RETRIES`` times; ``stats["retries"]`` counts the
    retries.  On KeyboardInterrupt the pending points are cancelled and the finished rows
    returned in ``SweepInterrupted``.
    """
    from tqdm import tqdm

    skipped = set(skip)
    todo = {index: point for index, point in enumerate(points) if index not in skipped}
    stats = {} if stats is None else stats
    stats.setdefault("retries", 0)
    rows: list[dict] = []
    attempts = dict.fromkeys(todo, 0)
    try:
        with tqdm(total=len(todo), desc=f"sweep {scenario_name}", unit="run", disable=not progress) as bar:
            while todo:
                submit = client.submit if client is not None else executor.submit
                futures = {
                    submit(
                        run_point,
                        scenario_name,
                        dict(base),
                        point,
                        index,
                        sweep_seed,
                        **({"pure": False} if client is not None else {}),
                    ): index
                    for index, point in todo.items()
                }
                lost = []
                for future in _completed(futures, client):
                    index = futures[future]
                    try:
                        found = future.result()
                    except Exception as error:  # run_point records every error of its own: the worker was lost
                        attempts[index] += 1
                        if attempts[index] > MAX_RETRIES:
                            found = [{"index": index, "status": "error", "error": f"{type(error).__name__}: {error}"}]
                        else:
                            lost.append(index)
                            continue
                    rows.extend(found)
                    if on_point is not None:
                        on_point(index, found)
                    todo.pop(index)
                    bar.update(1)
                if client is not None:
                    stats["retries"] += _dask_retries(client, futures)
                if lost:
                    stats["retries"] += len(lost)
                    executor = _replace_broken(executor)
    except (KeyboardInterrupt, SystemExit) as stop:  # Ctrl-C, or SIGTERM/SIGHUP (signals_end_the_run)
        code = 130 if isinstance(stop, KeyboardInterrupt) else stop.code
        if not isinstance(code, int):  # sys.exit() or sys.exit(message): no signal, it goes on as raised
            raise
        raise SweepInterrupted(sorted_rows(rows), code) from None
    return sorted_rows(rows)


#: a point is retried at most this many times after its worker was lost
MAX_RETRIES = 3


def _completed(futures: dict, client):
    if client is None:
        return concurrent.futures.as_completed(futures)
    from distributed import as_completed

    return as_completed(list(futures))


def _dask_retries(client, futures: dict) -> int:
    """How often the scheduler rescheduled these tasks after their worker died (each task's
    ``suspicious`` count)."""
    keys = [future.key for future in futures]

    def suspicious(dask_scheduler, keys=keys):
        return sum(dask_scheduler.tasks[key].suspicious for key in keys if key in dask_scheduler.tasks)

    return int(client.run_on_scheduler(suspicious))


def _replace_broken(executor):
    """A new pool like ``executor`` if it is broken (a worker process died)."""
    if isinstance(executor, concurrent.futures.ProcessPoolExecutor) and executor._broken:
        # typeshed declares the pool's _broken but not its _max_workers (CPython sets both)
        workers = executor._max_workers  # type: ignore[attr-defined]
        executor.shutdown(wait=False, cancel_futures=True)
        return _pool(workers)
    return executor


class SweepInterrupted(Exception):
    """A sweep stopped by Ctrl-C or a signal: the rows that finished, and the exit code."""

    def __init__(self, rows: list[dict], code: int = 130):
        super().__init__(f"interrupted after {len(rows)} rows")
        self.rows, self.code = rows, code


# ---- a sweep on disk: its plan, its finished points, resuming ---------------------------------
@dataclass(frozen=True)
class SweepPlan:
    """What a sweep runs: the scenario, the base settings, every point and the sweep seed
    (``sweep.json``); two plans that differ cannot share a directory."""

    scenario: str
    base: dict
    points: list
    sweep_seed: int

    def as_json(self) -> dict:
        return {"scenario": self.scenario, "base": self.base, "points": self.points, "sweep_seed": self.sweep_seed}

    def differences(self, other: SweepPlan) -> list[str]:
        out = [
            f"{name}: {getattr(other, name)!r} there, {getattr(self, name)!r} here"
            for name in ("scenario", "base", "sweep_seed")
            if getattr(self, name) != getattr(other, name)
        ]
        if self.points != other.points:
            out.append(
                f"the points: {len(other.points)} there, {len(self.points)} here"
                + ("" if len(self.points) != len(other.points) else ", with other values")
            )
        return out


class SweepDirectory:
    """A sweep's directory: ``sweep.json`` (the plan), ``points/<index>.json`` (each finished
    point's rows, written atomically as it finishes, so a kill loses only the points in flight)
    and the tables ``sweep.csv`` and ``sweep.parquet`` of every finished row."""

    def __init__(self, path: Path):
        self.path = Path(path)

    def start(self, plan: SweepPlan) -> None:
        write_json_atomic(self.path / "sweep.json", plan.as_json())

    def plan(self) -> SweepPlan:
        try:
            data = json.loads((self.path / "sweep.json").read_text())
        except (OSError, ValueError) as error:
            raise ConfigError(f"--resume {str(self.path)!r}: not a sweep directory ({error})") from None
        return SweepPlan(data["scenario"], data["base"], data["points"], data["sweep_seed"])

    def save(self, index: int, rows: list[dict]) -> None:
        write_json_atomic(self.path / "points" / f"{index:06d}.json", rows)

    def finished(self) -> dict[int, list[dict]]:
        """The rows of every point written so far, by index."""
        out = {}
        for file in sorted((self.path / "points").glob("*.json")):
            out[int(file.stem)] = json.loads(file.read_text())
        return out

    def write_tables(self, rows: list[dict]) -> None:
        write_rows(rows, self.path)


def resume_plan(directory: SweepDirectory, plan: SweepPlan) -> tuple[dict[int, list[dict]], set[int]]:
    """(the rows kept from ``directory``, the indices that need no run): every point finished
    without an ``error`` row.  A directory made for another plan is refused, naming what differs."""
    differences = plan.differences(directory.plan())
    if differences:
        raise ConfigError(f"--resume {str(directory.path)!r}: made for another sweep; " + "; ".join(differences))
    kept = {
        index: rows
        for index, rows in directory.finished().items()
        if not any(row.get("status") == "error" for row in rows)
    }
    return kept, set(kept)


def sorted_rows(rows: list[dict]) -> list[dict]:
    return sorted(rows, key=lambda r: (r.get("index", -1), str(r.get("variant", ""))))


def sweep_command(
    scenario_name: str,
    base: dict,
    grid: list[str],
    vary: list[str],
    monte_carlo: int | None = None,
    workers: int | None = None,
    dask: str | None = None,
    sweep_seed: int = 0,
    out: str | None = None,
    force: bool = False,
    progress: bool = True,
    resume: str | None = None,
) -> int:
    """``maglev sweep``: every point checked, then run in parallel, each point's rows written as
    it finishes; ``resume`` (a directory of this very sweep) runs only what it lacks."""
    import sys
    import time

    from maglev.figures import map_figure
    from maglev.outputs import fresh_out_dir, mark_latest, save_figure_atomic
    from maglev.scenarios import registry

    scenario = registry.get(scenario_name)
    grid_values = parse_grid(grid)
    spreads = parse_vary(vary)
    if monte_carlo and not spreads:
        raise ConfigError("--monte-carlo N needs at least one --vary key=±P%")
    if spreads and not monte_carlo:
        raise ConfigError("--vary needs --monte-carlo N")
    combos = grid_points(grid_values)
    if monte_carlo:
        start = scenario.base.with_applicable(base)
        draws = monte_carlo_points(monte_carlo, spreads, start, sweep_seed)
        combos = [g | d for g in combos for d in draws]
    points = sweep_points(scenario, base, combos)
    plan = SweepPlan(
        scenario.name,
        json.loads(json.dumps(dict(base), default=str)),
        json.loads(json.dumps(points, default=str)),
        sweep_seed,
    )
    if resume is not None:
        directory = SweepDirectory(Path(resume))
        kept, skip = resume_plan(directory, plan)
    else:
        directory = SweepDirectory(fresh_out_dir(f"sweep-{scenario.name}", out, force))
        kept, skip = {}, set()
        directory.start(plan)
    finished = dict(kept.items())
    saved_at = [time.monotonic()]

    def on_point(index, rows):
        directory.save(index, rows)
        finished[index] = rows
        if time.monotonic() - saved_at[0] > SAVE_EVERY_S:
            directory.write_tables(sorted_rows([r for rs in finished.values() for r in rs]))
            saved_at[0] = time.monotonic()

    executor, client = make_executor(workers, dask)
    stats: dict = {}
    swept = list(grid_values) + list(spreads)
    try:
        with signals_end_the_run(), executor:
            run_sweep(
                scenario.name,
                base,
                points,
                executor,
                sweep_seed,
                progress=progress,
                on_point=on_point,
                skip=skip,
                client=client,
                stats=stats,
            )
    except SweepInterrupted as stop:
        directory.write_tables(sorted_rows([r for rs in finished.values() for r in rs]))
        print(
            f"maglev sweep: interrupted; {len(finished)} of {len(points)} points kept in {directory.path}/ "
            f"(go on with --resume {directory.path})",
            file=sys.stderr,
        )
        return stop.code
    finally:
        if client is not None:
            client.close()
    rows = sorted_rows([r for rs in finished.values() for r in rs])
    directory.write_tables(rows)
    save_figure_atomic(
        map_figure(rows, swept, f"{scenario.title}: sweep of {', '.join(swept) or 'nothing'}"),
        directory.path / "map.png",
        dpi=110,
    )
    mark_latest(directory.path)
    failed = sum(r.get("status") == "error" for r in rows)
    lost = sum(r.get("status") not in ("ok", "error") for r in rows)
    print(
        f"{len(points)} points ({len(skip)} kept from before), {len(rows)} runs: {len(rows) - failed - lost} ok, "
        f"{lost} lost the ball or failed their controller, {failed} failed; {stats.get('retries', 0)} retries "
        f"after a lost worker; written to {directory.path}/ (sweep.csv, sweep.parquet, map.png)"
    )
    return 0

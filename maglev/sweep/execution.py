"""A sweep's points run on an executor: local processes, or a Dask cluster, through one code path.

Points run on an executor with the ``concurrent.futures`` interface: local processes by default,
or a Dask distributed cluster (``Client.get_executor()``).  Each point's run takes its seed from
``seeds.run_seed(sweep_seed, index)``, so the rows do not depend on the worker count or the
order the points finish in.  A point that fails is recorded with its error and never stops the
sweep; a point whose worker was lost is retried at most ``MAX_RETRIES`` times.
"""

from __future__ import annotations

import concurrent.futures
import os
import traceback
from collections.abc import Iterable, Mapping

from threadpoolctl import threadpool_limits

from maglev.processes import worker_init
from maglev.sim.errors import ConfigError
from maglev.sweep.seeds import run_seed

#: a point is retried at most this many times after its worker was lost
MAX_RETRIES = 3


def run_point(scenario_name: str, base: Mapping, point: Mapping, index: int, sweep_seed: int) -> list[dict]:
    """One point of the sweep: a row per variant (parameters, metrics, status, or the error)."""
    import time

    from maglev.scenarios import registry
    from maglev.scenarios.scenario import run_scenario

    overrides = dict(base) | dict(point)
    if "seed" not in point:
        overrides["seed"] = run_seed(sweep_seed, index)
    row_base = {"index": index} | {k: cell(v) for k, v in point.items()} | {"seed": overrides["seed"]}
    start = time.perf_counter()
    try:
        # one BLAS thread per run: the workers are the parallelism.  OpenBLAS's idle threads
        # spin, so two workers with two BLAS threads each ran no faster than one worker.
        with threadpool_limits(limits=1):
            outcome = run_scenario(registry.get(scenario_name), overrides, progress=False)
    except Exception as error:  # recorded, never raised: one bad point must not stop the sweep
        return [row_base | error_row(error) | {"wall_time_s": time.perf_counter() - start}]
    return [row_base | run_row(variant, result, metrics) for variant, result, metrics in outcome.runs]


def run_row(variant, result, metrics: Mapping) -> dict:
    """One run's entries of a sweep row: how it ended, and its metrics as table cells."""
    return {
        "variant": variant.label,
        "controller": result.config.controller,
        "controller_label": result.controller_label,
        "status": result.outcome.status.value,
        "t_end_s": result.outcome.t_end_s,
        "error": (result.outcome.error or {}).get("message", ""),
        "wall_time_s": result.wall_time_s,
    } | {k: cell(v) for k, v in metrics.items() if k != "status"}


def error_row(error: Exception) -> dict:
    """The entries of a point that did not run (called inside the ``except`` that caught ``error``)."""
    return {
        "variant": "",
        "status": "error",
        "error": f"{type(error).__name__}: {error}",
        "traceback": traceback.format_exc(limit=3),
    }


def cell(value):
    """A table cell: a plain value, or its text."""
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


def sorted_rows(rows: list[dict]) -> list[dict]:
    """Rows in the sweep's order: by point index, then variant."""
    return sorted(rows, key=lambda r: (r.get("index", -1), str(r.get("variant", ""))))

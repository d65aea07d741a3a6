"""A sweep's points run on an executor: local processes, or a Dask cluster, through one code path.

Points run on an executor with the ``concurrent.futures`` interface: local processes by default,
or a Dask distributed cluster (``Client.get_executor()``).  A task is ``batch`` points run as
one batch (``batch.run_points``: their runs stepped in lock-step in one MuJoCo model) or, with
``batch=1``, one point (``point.run_point``); the rows are the same either way.  Each point's
run takes its seed from ``seeds.run_seed(sweep_seed, index)``, so the rows do not depend on the
worker count, the batch size or the order the points finish in.  A point that fails is recorded
with its error and never stops the sweep.  The points of a task whose worker died (a broken
process pool, a lost Dask worker: :func:`worker_died`) are retried at most ``MAX_RETRIES``
times; a task whose own code raised is not retried (it would raise again): its exception is
recorded on each of its points (status ``error``), and ``stats["task_errors"]`` counts them.
"""

from __future__ import annotations

import concurrent.futures
import importlib
import math
import os
from collections.abc import Iterable, Mapping

from maglev.processes import worker_init
from maglev.sim.errors import ConfigError
from maglev.sweep.batch import run_points
from maglev.sweep.point import failed_rows

#: a point is retried at most this many times after its worker was lost
MAX_RETRIES = 3
#: ``--batch auto``'s bounds, measured end to end (``docs/benchmarks.md``, "Many plants in one
#: step").  Below MIN_BATCH runs of one law a batch's fixed cost a tick (its NumPy calls)
#: outweighs the physics it saves, so a smaller group runs alone (``batch.run_points``), and a
#: task is not made for fewer points (a point is at least one run).  Tasks grow to MAX_BATCH
#: points: a point of the 1 000-plant Monte-Carlo cost 70 ms of a worker in a batch of 64 and
#: 46 ms in one of 256, whose traces (20 s at 1 kHz) stay under 1 GB
MIN_BATCH, MAX_BATCH = 16, 256


def batch_size(points: int, workers: int) -> int:
    """``--batch auto``: the points of one task.  As few tasks as keep every batch within
    ``MAX_BATCH`` and give each worker the same number of them, the points shared evenly
    among those tasks; 1 (a point a task) when that share is below ``MIN_BATCH``."""
    workers = max(workers, 1)
    tasks = workers * math.ceil(points / (workers * MAX_BATCH))
    share = math.ceil(points / max(tasks, 1))
    return share if share >= MIN_BATCH else 1


def worker_died(error: BaseException) -> bool:
    """Whether a task's exception says its worker died (a process pool broken by a lost
    process; Dask's worker killed or its connection closed), not that the task's code raised."""
    if isinstance(error, concurrent.futures.BrokenExecutor):
        return True
    return any(f"{kind.__module__.split('.')[0]}.{kind.__name__}" in _DASK_LOST for kind in type(error).__mro__)


#: Dask's exceptions for a task whose worker was lost (matched by name: dask is optional)
_DASK_LOST = frozenset({"distributed.KilledWorker", "distributed.CommClosedError"})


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


def worker_count(executor, client=None) -> int:
    """How many tasks run at once: the pool's processes, or the Dask cluster's threads."""
    if client is not None:
        return max(1, sum(client.nthreads().values()))
    return int(getattr(executor, "_max_workers", 1))  # CPython's pools set it; typeshed does not declare it


#: what every run imports on its first design, whatever its controller: python-control (and
#: through it scipy.signal, which imports scipy.stats and scipy.optimize) and the plant's
#: linearisation; some 1.5 s of CPU on an idle machine (``docs/benchmarks.md``)
PRELOAD = ("control", "maglev.twin.linearize")


def start_worker() -> None:
    """A local worker's initializer: ``worker_init``, and ``PRELOAD`` imported (already there
    in a forked worker; a worker started afresh imports it before its first task)."""
    worker_init()
    _preload()


def _preload() -> None:
    for name in PRELOAD:
        importlib.import_module(name)


def _pool(workers: int) -> concurrent.futures.ProcessPoolExecutor:
    """Local worker processes that end with this one, however it ends (``worker_init``).

    ``PRELOAD`` is imported here, once, before the pool forks its workers (on its first task),
    so each worker has it as it starts and shares its pages, rather than every worker importing
    it in its first task: one import's CPU where there were as many as workers (the wall time
    of a sweep on an idle machine is the same: the workers' imports ran side by side;
    ``docs/benchmarks.md``)."""
    _preload()
    return concurrent.futures.ProcessPoolExecutor(max_workers=workers, initializer=start_worker)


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
    batch: int | None = 1,
) -> list[dict]:
    """Run every point not in ``skip`` on ``executor`` (or through the Dask ``client``), ``batch``
    points a task, at most the points' even share among the workers (None: ``batch_size`` of
    the points and the workers, and within a task a group of fewer than ``MIN_BATCH`` runs of
    one law run alone; the size used is kept in ``stats["batch"]``); the rows sorted by point
    index then variant.

    ``on_point(index, rows)`` is called as each point finishes (to write it; a task's points
    finish together).  The points of a task whose worker was lost are retried (Dask
    reschedules the task; a broken process pool is replaced and the points resubmitted), each
    at most ``MAX_RETRIES`` times; ``stats["retries"]`` counts the points retried.  On
    KeyboardInterrupt the pending points are cancelled and the finished rows returned in
    ``SweepInterrupted``.  A task whose own code raised is recorded on its points, unretried,
    and counted in ``stats["task_errors"]``.
    """
    from tqdm import tqdm

    skipped = set(skip)
    todo = {index: point for index, point in enumerate(points) if index not in skipped}
    # the fewest runs of one law a task steps as one batch (run_points' own default when asked)
    min_batch = MIN_BATCH if batch is None else 2
    workers = worker_count(executor, client)
    if batch is None:
        batch = batch_size(len(todo), workers)
    if batch < 1:
        raise ConfigError(f"--batch = {batch}: must be ≥ 1 (points a task)")
    batch = min(batch, max(1, math.ceil(len(todo) / workers)))  # a bigger task would leave workers idle
    stats = {} if stats is None else stats
    stats.setdefault("retries", 0)
    stats.setdefault("task_errors", 0)
    stats["batch"], stats["min_batch"] = batch, min_batch
    rows: list[dict] = []
    attempts = dict.fromkeys(todo, 0)
    try:
        with tqdm(total=len(todo), desc=f"sweep {scenario_name}", unit="run", disable=not progress) as bar:
            while todo:
                submit = client.submit if client is not None else executor.submit
                items = list(todo.items())
                futures = {
                    submit(
                        run_points,
                        scenario_name,
                        dict(base),
                        chunk,
                        sweep_seed,
                        min_batch,
                        **({"pure": False} if client is not None else {}),
                    ): chunk
                    for chunk in (items[i : i + batch] for i in range(0, len(items), batch))
                }
                lost: list[int] = []
                for future in _completed(futures, client):
                    chunk = futures[future]
                    try:
                        found = future.result()
                    except Exception as error:
                        given_up: list[int] = []
                        died = worker_died(error)
                        for index, _ in chunk:
                            attempts[index] += 1
                            (given_up if not died or attempts[index] > MAX_RETRIES else lost).append(index)
                        if not died:  # the task's own code raised: it would again
                            stats["task_errors"] += len(given_up)
                        chunk = [(index, todo[index]) for index in given_up]
                        found = [
                            failed_rows(scenario_name, base, point, index, sweep_seed, error) for index, point in chunk
                        ]
                    for (index, _), point_rows in zip(chunk, found):
                        rows.extend(point_rows)
                        if on_point is not None:
                            on_point(index, point_rows)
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
    """How often the scheduler rescheduled these tasks' points after their worker died (each
    task's ``suspicious`` count, times its points)."""
    points = {future.key: len(chunk) for future, chunk in futures.items()}

    def suspicious(dask_scheduler, points=points):
        tasks = dask_scheduler.tasks
        return sum(tasks[key].suspicious * n for key, n in points.items() if key in tasks)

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

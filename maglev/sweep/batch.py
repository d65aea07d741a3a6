"""Sweep points that share a scenario, run as one batch (``sim.batch.simulate_batch``).

``run_points(scenario, base, items, sweep_seed)`` is ``[point.run_point(scenario, base,
point, index, sweep_seed) for index, point in items]`` with the runs of all the points stepped
in lock-step: the same rows (parameters, seeds ``seeds.run_seed``, status, metrics), a point
that fails recorded with its error and never stopping the others.  The runs batch by (rate,
duration, controller class: one vectorised law a batch); a run with fault schedules, which
the batch does not run, or in a group of fewer than ``min_batch`` runs, runs by itself
(``sim.runner.run``: below some 16 runs a batch's fixed cost a tick outweighs the physics it
saves, ``--batch auto`` passes ``execution.MIN_BATCH``); one point is ``run_point`` itself.  A
row's ``wall_time_s`` is the point's share of its batches' wall time.
"""

from __future__ import annotations

import ctypes
import time
from collections import defaultdict
from collections.abc import Mapping, Sequence

from threadpoolctl import threadpool_limits

from maglev.scenarios.scenario import Variant
from maglev.sim.batch import simulate_batch
from maglev.sim.runner import PreparedRun, RunResult, prepare, run
from maglev.sweep.point import error_row, point_overrides, row_head, run_point, run_row


def run_points(
    scenario_name: str, base: Mapping, items: Sequence[tuple[int, Mapping]], sweep_seed: int, min_batch: int = 2
) -> list[list[dict]]:
    """The rows of each (index, point), in the items' order (module docstring)."""
    if len(items) == 1:
        ((index, point),) = items
        return [run_point(scenario_name, base, point, index, sweep_seed)]
    rows = _run_points(scenario_name, base, items, sweep_seed, min_batch)
    _release_freed_memory()
    return rows


def _release_freed_memory() -> None:
    """Give the C heap's free pages back to the system (glibc's ``malloc_trim``; elsewhere
    nothing).  A batch frees its traces, hundreds of MB, which glibc would otherwise keep: a
    worker's next batch then peaked 1.4× higher (988 MB against 713 MB for 250 points of 20 s)."""
    try:
        trim = ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError):
        return
    trim(0)


def _run_points(
    scenario_name: str, base: Mapping, items: Sequence[tuple[int, Mapping]], sweep_seed: int, min_batch: int
) -> list[list[dict]]:
    from maglev.scenarios import registry

    scenario = registry.get(scenario_name)
    heads: list[dict] = []
    runs: list[list[tuple[Variant, PreparedRun]] | None] = []
    failures: dict[int, dict] = {}
    spent = [0.0] * len(items)
    # one BLAS thread per run, as run_point: the metrics too (a linearisation's eigenvalues
    # differ in their last digits with the threads)
    with threadpool_limits(limits=1):
        for n, (index, point) in enumerate(items):
            overrides = point_overrides(base, point, index, sweep_seed)
            heads.append(row_head(point, index, overrides))
            start = time.perf_counter()
            try:
                runs.append([(variant, prepare(config)) for variant, config in scenario.configs(overrides)])
            except Exception as error:  # recorded, never raised: one bad point must not stop the sweep
                runs.append(None)
                failures[n] = error_row(error)
            spent[n] += time.perf_counter() - start
        results = _simulate([r for r in runs if r is not None], spent, [n for n, r in enumerate(runs) if r], min_batch)
        return _rows(scenario, heads, runs, results, failures, spent)


def _rows(
    scenario, heads: list[dict], runs, results, failures: dict[int, dict], spent: list[float]
) -> list[list[dict]]:
    """Each point's rows: its head, and per run how it ended and its metrics (or its error)."""
    out = []
    for n, head in enumerate(heads):
        if n in failures:
            out.append([head | failures[n] | {"wall_time_s": spent[n]}])
            continue
        try:
            rows = []
            for (variant, _), result in zip(runs[n] or [], results[n]):
                metrics = scenario.metrics(result)
                rows.append(head | run_row(variant, result, metrics))
            if scenario.combine:
                scenario.combine([(v, r, scenario.metrics(r)) for (v, _), r in zip(runs[n] or [], results[n])])
        except Exception as error:
            rows = [head | error_row(error) | {"wall_time_s": spent[n]}]
        out.append(rows)
    return out


def _simulate(points: list[list[tuple[Variant, PreparedRun]]], spent: list[float], owners: list[int], min_batch: int):
    """Every point's results, the runs batched by (rate, samples, law), a group of fewer than
    ``min_batch`` run alone; each result's wall time its share."""
    groups: dict[tuple, list[tuple[int, int, PreparedRun]]] = defaultdict(list)
    alone: list[tuple[int, int, PreparedRun]] = []
    for owner, prepared in zip(owners, points):
        for slot, (_, ready) in enumerate(prepared):
            key = (ready.config.rate_hz, ready.config.samples, type(ready.controller))  # one law a batch
            (alone if ready.faults is not None else groups[key]).append((owner, slot, ready))
    for key in [key for key, members in groups.items() if len(members) < min_batch]:
        alone.extend(groups.pop(key))
    results: dict[int, list[RunResult | None]] = {o: [None] * len(p) for o, p in zip(owners, points)}
    for members in groups.values():
        for (owner, slot, _), result in zip(members, simulate_batch([m[2] for m in members])):
            results[owner][slot] = result
    for owner, slot, ready in alone:
        results[owner][slot] = run(ready, progress=False)
    done: dict[int, list[RunResult]] = {}
    for owner in owners:
        done[owner] = [r for r in results[owner] if r is not None]
        spent[owner] += sum(r.wall_time_s for r in done[owner])
    return done

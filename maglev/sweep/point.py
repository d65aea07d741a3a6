"""One point of a sweep: its scenario run with the base overrides and its own, as table rows.

A row per variant: the point's parameters, its seed (``seeds.run_seed(sweep_seed, index)``
unless the point sets one), how the run ended and its metrics, as plain cells.  A point that
cannot run is one row with status ``error`` and the error; it never raises.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Mapping

from threadpoolctl import threadpool_limits

from maglev.sweep.seeds import run_seed


def run_point(scenario_name: str, base: Mapping, point: Mapping, index: int, sweep_seed: int) -> list[dict]:
    """One point of the sweep: a row per variant (parameters, metrics, status, or the error)."""
    from maglev.scenarios import registry
    from maglev.scenarios.scenario import run_scenario

    overrides = point_overrides(base, point, index, sweep_seed)
    row_base = row_head(point, index, overrides)
    start = time.perf_counter()
    try:
        # one BLAS thread per run: the workers are the parallelism.  OpenBLAS's idle threads
        # spin, so two workers with two BLAS threads each ran no faster than one worker.
        with threadpool_limits(limits=1):
            outcome = run_scenario(registry.get(scenario_name), overrides, progress=False)
    except Exception as error:  # recorded, never raised: one bad point must not stop the sweep
        return [row_base | error_row(error) | {"wall_time_s": time.perf_counter() - start}]
    return [row_base | run_row(variant, result, metrics) for variant, result, metrics in outcome.runs]


def point_overrides(base: Mapping, point: Mapping, index: int, sweep_seed: int) -> dict:
    """The point's settings: the base's, the point's own, and its seed (``seeds.run_seed``
    unless the point sets one)."""
    overrides = dict(base) | dict(point)
    if "seed" not in point:
        overrides["seed"] = run_seed(sweep_seed, index)
    return overrides


def row_head(point: Mapping, index: int, overrides: Mapping) -> dict:
    """What every row of a point begins with: its index, its parameters and its seed."""
    return {"index": index} | {k: cell(v) for k, v in point.items()} | {"seed": overrides["seed"]}


def failed_rows(
    scenario_name: str, base: Mapping, point: Mapping, index: int, sweep_seed: int, error: BaseException
) -> list[dict]:
    """The row of a point whose task raised (or whose worker died once too often): its head
    and ``error_row`` (called, as that is, inside the ``except`` that caught ``error``)."""
    return [row_head(point, index, point_overrides(base, point, index, sweep_seed)) | error_row(error)]


def run_row(variant, result, metrics: Mapping) -> dict:
    """One run's entries of a sweep row: how it ended, and its metrics as table cells."""
    return {
        "variant": variant.label,
        "controller": result.config.controller,
        "controller_label": result.controller_label,
        "status": result.outcome.status.value,
        "t_end_s": result.outcome.t_end_s,
        "error": why_not_ok(result.outcome),
        "wall_time_s": result.wall_time_s,
    } | {k: cell(v) for k, v in metrics.items() if k != "status"}


def why_not_ok(outcome) -> str:
    """Why a run did not end ok: its outcome's message and, for a controller's failure, its
    exception's own words ("the controller raised RuntimeError: …"); "" for a run that did."""
    if outcome.status.ok:
        return ""
    detail = str((outcome.error or {}).get("message", ""))
    return f"{outcome.message}: {detail}" if detail and detail not in outcome.message else outcome.message


def error_row(error: BaseException) -> dict:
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

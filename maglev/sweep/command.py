"""``maglev sweep``: the plan checked whole, then run in parallel, each point's rows written as it
finishes; the tables, the figure (``map.png``) and the summary (``summary.md``, ``summary.json``)
written at the end.  ``resume`` (a directory of this very sweep) runs only what it lacks.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict
from pathlib import Path

from maglev.outputs import fresh_out_dir, mark_latest, save_figure_atomic, write_json_atomic, write_text_atomic
from maglev.processes import signals_end_the_run
from maglev.sim.errors import ConfigError
from maglev.sim.status import RunStatus
from maglev.sweep.directory import SweepDirectory, resume_plan
from maglev.sweep.execution import SweepInterrupted, make_executor, run_sweep, sorted_rows
from maglev.sweep.plan import (
    SweepPlan,
    check_size,
    grid_points,
    monte_carlo_points,
    parse_grid,
    parse_vary,
    sweep_points,
)
from maglev.sweep.summary import explain, lost_row, summarise, summary_markdown

#: the tables are rewritten from the finished points at most this often during a sweep [s]
SAVE_EVERY_S = 2.0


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
    batch: int | None = None,
) -> int:
    """``maglev sweep``; returns the exit code (a ConfigError for bad input, before any work).
    ``batch``: points a task (``execution.run_sweep``); None picks ``execution.batch_size``."""
    from maglev.scenarios import registry

    scenario = registry.get(scenario_name)
    grid_values = parse_grid(grid)
    spreads = parse_vary(vary)
    if monte_carlo is not None and not spreads:
        raise ConfigError("--monte-carlo N needs at least one --vary key=±P%")
    if spreads and monte_carlo is None:
        raise ConfigError("--vary needs --monte-carlo N")
    check_size(grid_values, monte_carlo)
    combos = grid_points(grid_values)
    if monte_carlo:
        start = scenario.base.with_applicable(base)
        draws = monte_carlo_points(monte_carlo, spreads, start, sweep_seed)
        combos = [g | d for g in combos for d in draws]
    points = sweep_points(scenario, base, combos, progress=progress)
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

    def all_rows() -> list[dict]:
        return sorted_rows([r for rs in finished.values() for r in rs])

    def on_point(index, rows):
        directory.save(index, rows)
        finished[index] = rows
        if time.monotonic() - saved_at[0] > SAVE_EVERY_S:
            directory.write_tables(all_rows())
            saved_at[0] = time.monotonic()

    executor, client = make_executor(workers, dask)
    # matplotlib, imported when the sweep has begun (a refusal of bad input does not wait for it)
    from maglev.sweep.figure import sweep_figure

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
                batch=batch,
            )
    except SweepInterrupted as stop:
        directory.write_tables(all_rows())
        print(
            f"maglev sweep: interrupted; {len(finished)} of {len(points)} points kept in {directory.path}/ "
            f"(go on with --resume {directory.path})",
            file=sys.stderr,
        )
        return stop.code
    finally:
        if client is not None:
            client.close()
    rows = all_rows()
    directory.write_tables(rows)
    if monte_carlo:
        what = f"{monte_carlo} draws of {', '.join(spreads)}" + (f" × {', '.join(grid_values)}" if grid_values else "")
    else:
        what = f"sweep of {', '.join(swept) or 'nothing'}"
    title = f"{scenario.title}: {what}"
    figure = sweep_figure(rows, swept, title, monte_carlo=bool(monte_carlo))
    save_figure_atomic(figure, directory.path / "map.png", dpi=110)
    summaries = summarise(rows, swept)
    controllers = sorted({str(r["controller"]) for r in rows if r.get("controller")})
    write_json_atomic(directory.path / "summary.json", {"title": title, "controllers": [asdict(s) for s in summaries]})
    write_text_atomic(directory.path / "summary.md", summary_markdown(title, summaries, controllers))
    mark_latest(directory.path)
    failed = sum(r.get("status") == RunStatus.ERROR for r in rows)
    lost = sum(lost_row(r) for r in rows)
    for summary in summaries:
        if summary.lost:
            print(explain(summary, controllers))
    print(
        f"{len(points)} points ({len(skip)} kept from before), {len(rows)} runs: {len(rows) - failed - lost} ok, "
        f"{lost} lost the ball or failed their controller, {failed} failed{_raised(stats)}; "
        f"{stats.get('retries', 0)} retries "
        f"after a lost worker; {_per_task(stats)}; "
        f"written to {directory.path}/ (sweep.csv, sweep.parquet, map.png, summary.md)"
    )
    return 0


def _raised(stats: dict) -> str:
    """How many of the failed points' tasks raised (their exception is on their rows)."""
    raised = stats.get("task_errors", 0)
    return f" ({raised} because their task raised: see the error column)" if raised else ""


def _per_task(stats: dict) -> str:
    batch, least = stats.get("batch", 1), stats.get("min_batch", 2)
    if batch == 1:
        return "1 point a task"
    return f"{batch} points a task, each controller's runs in a task one batch" + (
        f" where there are at least {least} (fewer run alone)" if least > 2 else ""
    )

"""``maglev sweep``: a :class:`~maglev.sweep.plan.SweepRequest`'s plan checked whole, then run in
parallel, each point's rows written as it finishes; the tables, the figure (``map.png``) and the
summary (``summary.md``, ``summary.json``) written at the end.  ``resume`` (a directory of this
very sweep) runs only what it lacks.
"""

from __future__ import annotations

import contextlib
import functools
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

from maglev.outputs import OutputDir, save_figure_atomic, write_json_atomic, write_text_atomic
from maglev.processes import signals_end_the_run
from maglev.request import FieldError
from maglev.sim.errors import ConfigError
from maglev.sim.status import RunStatus
from maglev.sweep.directory import SweepDirectory, resume_plan
from maglev.sweep.execution import SweepInterrupted, make_executor, run_sweep, sorted_rows
from maglev.sweep.plan import PlannedSweep, SweepRequest, plan_sweep
from maglev.sweep.summary import explain, lost_row, summarise, summary_markdown

#: the tables are rewritten from the finished points at most this often during a sweep [s]
SAVE_EVERY_S = 2.0


@dataclass
class SweepOutcome:
    """What a sweep did: its plan made into points, every row (sorted), the executor's
    statistics, the points kept from a resumed directory, and where it was written (or None)."""

    planned: PlannedSweep
    rows: list[dict]
    stats: dict
    kept: int
    path: Path | None

    @property
    def controllers(self) -> list[str]:
        return sorted({str(r["controller"]) for r in self.rows if r.get("controller")})

    @functools.cached_property
    def summaries(self) -> list:
        """Per controller and metric, over the finished rows (``summary.summarise``)."""
        return summarise(self.rows, self.planned.request.swept)


def execute(request: SweepRequest, write: bool = True) -> SweepOutcome:
    """Run ``request``'s sweep: the command's and the API's one path.  ``write``: into its
    directory (``request.out_dir``, ``request.resume`` or a fresh ``runs/sweep/<scenario>/<time>/``),
    each point's rows as it finishes (an :class:`~maglev.outputs.OutputDir` per file, so a kill
    keeps them for ``--resume``), the tables, the figure and the summary at the end.
    :class:`SweepInterrupted` (``.outcome`` set) when a signal ended it."""
    planned = plan_sweep(request)
    if not write:
        return _run(planned, None, {}, set())
    if request.resume is not None:
        directory = SweepDirectory(Path(request.resume))
        kept, skip = resume_plan(directory, planned.plan)
        return _run(planned, directory, kept, skip)
    output = OutputDir.claim(
        "sweep", request.out_dir, scenario=planned.scenario.name, force=request.force, per_file=True
    )
    executor = _executor(request)  # a scheduler that cannot be reached is refused before the directory is made
    with output as path:
        directory = SweepDirectory(path)
        directory.start(planned.plan)
        outcome = _run(planned, directory, {}, set(), executor)
    outcome.path = output.path
    return outcome


def _run(
    planned: PlannedSweep, directory: SweepDirectory | None, kept: dict, skip: set[int], executor: tuple | None = None
) -> SweepOutcome:
    request = planned.request
    finished = dict(kept.items())
    saved_at = [time.monotonic()]

    def all_rows() -> list[dict]:
        return sorted_rows([r for rs in finished.values() for r in rs])

    def on_point(index, rows):
        finished[index] = rows
        if directory is None:
            return
        directory.save(index, rows)
        if time.monotonic() - saved_at[0] > SAVE_EVERY_S:
            directory.write_tables(all_rows())
            saved_at[0] = time.monotonic()

    pool, client = executor or _executor(request)
    stats: dict = {}
    outcome = SweepOutcome(planned, [], stats, len(skip), directory.path if directory else None)
    try:
        with signals_end_the_run(), pool:
            run_sweep(
                planned.scenario.name,
                request.settings,
                planned.points,
                pool,
                request.sweep_seed,
                progress=request.progress,
                on_point=on_point,
                skip=skip,
                client=client,
                stats=stats,
                batch=request.batch,
            )
    except SweepInterrupted as stop:
        outcome.rows = all_rows()
        if directory is not None:
            directory.write_tables(outcome.rows)
        stop.outcome = outcome  # type: ignore[attr-defined]
        raise
    finally:
        if client is not None:
            client.close()
    outcome.rows = all_rows()
    if directory is not None:
        _write_results(outcome, directory)
    return outcome


#: how long a sweep waits to reach a Dask scheduler [s] (dask's own default is 30 s)
DASK_CONNECT_S = 10


def _executor(request: SweepRequest):
    """``make_executor``, an unreachable or malformed ``dask`` address one line naming it."""
    try:
        if request.dask is None:
            return make_executor(request.workers, None)
        import dask

        with contextlib.suppress(ImportError):  # make_executor says what to install
            # distributed's defaults into dask.config first: set()'s exit deletes a section it created,
            # and distributed imported inside it would lose all of its own (KeyError: 'distributed')
            import distributed  # noqa: F401
        with dask.config.set({"distributed.comm.timeouts.connect": f"{DASK_CONNECT_S}s"}):
            return make_executor(request.workers, request.dask)
    except (OSError, TimeoutError, ValueError, TypeError) as error:
        if request.dask is None or isinstance(error, ConfigError):
            raise
        reason = " ".join(str(error).split()) or type(error).__name__
        raise FieldError("dask", f"cannot reach a Dask scheduler there ({reason})", request.dask) from None


def title(planned: PlannedSweep) -> str:
    request = planned.request
    if request.monte_carlo:
        what = f"{request.monte_carlo} draws of {', '.join(request.vary)}"
        what += f" × {', '.join(request.grid)}" if request.grid else ""
    else:
        what = f"sweep of {', '.join(request.swept) or 'nothing'}"
    return f"{planned.scenario.title}: {what}"


def _write_results(outcome: SweepOutcome, directory: SweepDirectory) -> None:
    request, rows = outcome.planned.request, outcome.rows
    directory.write_tables(rows)
    heading = title(outcome.planned)
    from maglev.sweep.figure import sweep_figure  # matplotlib: imported once there is a figure to draw

    figure = sweep_figure(rows, request.swept, heading, monte_carlo=bool(request.monte_carlo))
    save_figure_atomic(figure, directory.path / "map.png", dpi=110)
    summaries, controllers = outcome.summaries, outcome.controllers
    write_json_atomic(
        directory.path / "summary.json", {"title": heading, "controllers": [asdict(s) for s in summaries]}
    )
    write_text_atomic(directory.path / "summary.md", summary_markdown(heading, summaries, controllers))


def sweep_command(request: SweepRequest) -> int:
    """``maglev sweep``: :func:`execute`, and what it did in a few lines; the exit code."""
    try:
        outcome = execute(request)
    except SweepInterrupted as stop:
        done: SweepOutcome = stop.outcome  # type: ignore[attr-defined]
        points = {row["index"] for row in done.rows}
        print(
            f"maglev sweep: interrupted; {len(points)} of {len(done.planned.points)} points kept in {done.path}/ "
            f"(go on with --resume {done.path})",
            file=sys.stderr,
        )
        return stop.code
    rows = outcome.rows
    failed = sum(r.get("status") == RunStatus.ERROR for r in rows)
    lost = sum(lost_row(r) for r in rows)
    for summary in outcome.summaries:
        if summary.lost:
            print(explain(summary, outcome.controllers))
    print(
        f"{len(outcome.planned.points)} points ({outcome.kept} kept from before), {len(rows)} runs: "
        f"{len(rows) - failed - lost} ok, {lost} lost the ball or failed their controller, "
        f"{failed} failed{_raised(outcome.stats)}; "
        f"{outcome.stats.get('retries', 0)} retries after a lost worker; {_per_task(outcome.stats)}; "
        f"written to {outcome.path}/ (sweep.csv, sweep.parquet, map.png, summary.md)"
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

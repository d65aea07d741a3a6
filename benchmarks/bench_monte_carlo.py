"""A Monte-Carlo of mismatched plants: today's sweep (a point a task) against the batched one.

N plants (default 1 000), each constant of the quantity table that a run may randomise drawn
uniformly within its declared spread (``twin.quantities``: mass and K_m ±10 %, R_c and L_c
±20 %), a 20 s EIMC servo from the post for each, on the same local worker processes: once
with ``batch=1`` (every point its own task and its own run loop, as ``maglev sweep`` ran
before) and once with the automatic batch (``maglev sweep --batch auto``: on 2 workers, 4
tasks of 250 points, each stepped in lock-step).  The ratio is of the two wall times measured
in this one process, and the rows must be identical but for their wall times.

The command line this times is
``maglev sweep servo --controller eimc --duration 20 --monte-carlo 1000 --vary mass_kg=±10%
--vary km=±10% --vary coil_resistance_ohm=±20% --vary inductance_H=±20% --workers 2 [--batch 1]``.

``--report`` times the report's two sweeps instead (``maglev.report.measure.delay_map`` and
``mismatch``, as ``maglev report`` runs them, full size), a point a task against the automatic
batch, with their rows compared the same way.

Run: ``python -m benchmarks.bench_monte_carlo [--points 1000] [--duration 20] [--workers 2] [--report]``.
"""

from __future__ import annotations

import argparse
import time

from benchmarks.common import machine
from maglev.scenarios import registry
from maglev.sweep import make_executor, monte_carlo_points, run_sweep, sweep_points
from maglev.twin.quantities import select

#: every randomisable constant, within its declared spread (the report's mismatch study)
SPREADS = {q.name: q.spread for q in select(randomisable=True)}


def points(n: int, duration_s: float) -> tuple[dict, list[dict]]:
    scenario = registry.get("servo")
    base = {"controller": "eimc", "duration_s": duration_s}
    draws = monte_carlo_points(n, SPREADS, scenario.base.with_applicable(base), seed=0)
    return base, sweep_points(scenario, base, draws)


def timed(base: dict, todo: list[dict], workers: int, batch: int | None) -> tuple[float, list[dict], int]:
    executor, _ = make_executor(workers)
    stats: dict = {}
    with executor:
        run_sweep("servo", base, todo[:workers], executor, progress=False, batch=1)  # start the workers
        start = time.perf_counter()
        rows = run_sweep("servo", base, todo, executor, progress=False, batch=batch, stats=stats)
        return time.perf_counter() - start, rows, stats["batch"]


def comparable(rows: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in ("wall_time_s", "traceback")} for r in rows]


def report_sweeps() -> dict:
    """The report's delay map and mismatch study, with ``batch=1`` and automatic: wall times [s]."""
    from maglev.report import measure

    out = {}
    for name, study in (("delay map", measure.delay_map), ("mismatch", measure.mismatch)):
        walls, rows = [], []
        for batch in (1, None):
            start = time.perf_counter()
            rows.append(study(False, measure.BEYOND, batch=batch)["rows"])  # as `maglev report` runs them
            walls.append(time.perf_counter() - start)
        same = comparable(rows[0]) == comparable(rows[1])
        print(
            f"  report's {name}: {len(rows[0])} runs; a point a task {walls[0]:.1f} s, batched {walls[1]:.1f} s "
            f"({walls[0] / walls[1]:.2f}×); rows identical: {same}"
        )
        out[name] = {"single_s": walls[0], "batched_s": walls[1], "identical": same}
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=1000)
    parser.add_argument("--duration", type=float, default=20.0, help="each run's length [s]")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--report", action="store_true", help="time the report's two sweeps instead")
    args = parser.parse_args(argv)
    if args.report:
        print(f"machine: {machine()}")
        return report_sweeps()
    base, todo = points(args.points, args.duration)
    single_s, single_rows, _ = timed(base, todo, args.workers, batch=1)
    batched_s, batched_rows, batch = timed(base, todo, args.workers, batch=None)
    identical = comparable(single_rows) == comparable(batched_rows)
    statuses: dict[str, int] = {}
    for row in batched_rows:
        statuses[row["status"]] = statuses.get(row["status"], 0) + 1
    print(f"machine: {machine()}")
    print(f"{len(todo)} plants × {args.duration:g} s EIMC servo, {args.workers} workers; outcomes {statuses}")
    print(f"  a point a task: {single_s:.1f} s ({len(todo) / single_s:.1f} runs/s)")
    print(f"  {batch} points a task, batched: {batched_s:.1f} s ({len(todo) / batched_s:.1f} runs/s)")
    print(f"  speed-up {single_s / batched_s:.2f}× (target ≥ 5×); rows identical: {identical}")
    return {"single_s": single_s, "batched_s": batched_s, "batch": batch, "identical": identical}


if __name__ == "__main__":
    main()

"""Sweep throughput with 1 and 2 local worker processes (target: ≥ 1.8× on 2 cores).

32 servo runs of 5 s each (PIV and EIMC, 16 delays), the same rows both times.
Run: ``python -m benchmarks.bench_sweep``.
"""

from __future__ import annotations

import time

from benchmarks.common import machine
from maglev.sweep import grid_points, make_executor, run_sweep

GRID = {"controller": ["eimc", "piv"], "delay_ms": [float(d) for d in range(16)]}
BASE = {"duration_s": 5.0}


def throughput(workers: int) -> float:
    points = grid_points(GRID)
    executor, _ = make_executor(workers)
    with executor:
        run_sweep("servo", BASE, points[:workers], executor, progress=False)  # start the workers
        start = time.perf_counter()
        run_sweep("servo", BASE, points, executor, progress=False)
        wall = time.perf_counter() - start
    return len(points) / wall


def main() -> dict:
    one, two = throughput(1), throughput(2)
    print(f"machine: {machine()}")
    print(
        f"sweep of {len(grid_points(GRID))} runs: {one:.2f} runs/s with 1 worker, {two:.2f} runs/s with 2; "
        f"speed-up {two / one:.2f}× (target ≥ 1.8×)"
    )
    return {"runs_per_s_1": one, "runs_per_s_2": two, "speedup": two / one}


if __name__ == "__main__":
    main()

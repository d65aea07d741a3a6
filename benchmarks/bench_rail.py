"""``python -m benchmarks.bench_rail``: the time one step of the rail-aware laws takes, in closed loop.

The built-in MPC (an OSQP solve a step) and the LQR with its voltage anti-windup, each stepped
by the run loop on the twin through the step test (12 s, the rail binding on every down edge)
and the servo reference (20 s, from the post).  Each step is timed around ``step`` itself:
wall time (``perf_counter``, what the 1 ms period at 1 kHz must hold, preemption by other
processes included) and the thread's CPU time (``thread_time``, the law's own work).  The
machine's load (``os.getloadavg``) is printed with the numbers.
"""

from __future__ import annotations

import os
import time

import numpy as np

import maglev
from benchmarks.common import machine
from maglev.controllers.base import measures_current
from maglev.sim.build import build_controller
from maglev.sim.config import RunConfig


class Timed:
    """A controller behind a stopwatch: each step's wall and CPU time."""

    def __init__(self, inner):
        self.inner, self.dt, self.label = inner, inner.dt, inner.label
        self.measures_current = measures_current(inner)
        self.wall_s: list[float] = []
        self.cpu_s: list[float] = []

    def reset(self, initial_gap_m=None):
        self.inner.reset(initial_gap_m)

    def step(self, *args):
        wall, cpu = time.perf_counter(), time.thread_time()
        command = self.inner.step(*args)
        self.cpu_s.append(time.thread_time() - cpu)
        self.wall_s.append(time.perf_counter() - wall)
        return command


def _ms(values: list[float]) -> str:
    x = np.asarray(values) * 1e3
    return f"median {np.median(x):.3f} ms, p99 {np.percentile(x, 99):.3f} ms, max {x.max():.2f} ms"


def main() -> None:
    print(f"rail-aware laws, one step in closed loop at 1 kHz · {machine()}")
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    for name in ("mpc", "lqr"):
        for scenario, duration in (("step", 12.0), ("servo", 20.0)):
            timed = Timed(build_controller(RunConfig(controller=name)))
            result = maglev.run(scenario, controller=timed, duration_s=duration)
            extra = f", unsolved {timed.inner.unsolved}" if hasattr(timed.inner, "unsolved") else ""
            print(f"{name:4s} {scenario:6s} {result.status:4s} {len(timed.wall_s)} steps{extra}")
            print(f"    wall {_ms(timed.wall_s)}")
            print(f"    cpu  {_ms(timed.cpu_s)}")
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()

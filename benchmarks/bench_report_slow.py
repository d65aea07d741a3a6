"""``python -m benchmarks.bench_report_slow``: ``maglev report --quick --controller X`` for a user's
law that takes 0.6 ms a step and offers no ``linear_system()`` (the issue's case: its loops are
identified), timed as a whole and step by step.

X is the built-in LQR behind ``step()`` alone, each step held to 0.6 ms by a busy wait (a law
that computes, not one that sleeps).  The report is written into a temporary directory; the
load average is printed with the time, the machine being shared.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

from benchmarks.common import machine

#: the user's law's step [s]
STEP_S = 0.6e-3


class SlowLQR:
    """The LQR behind dt, reset() and step(), each step taking ``STEP_S`` of busy work."""

    label = "slow LQR"

    def __init__(self, params, plant):
        from maglev.sim.builtin import LQRParams, lqr

        self._inner = lqr(LQRParams(), plant)
        self.dt = plant.dt

    def reset(self, initial_gap_m=None):
        self._inner.reset(initial_gap_m)

    def step(self, t_s, ref_m, gap_meas_m):
        until = time.perf_counter() + STEP_S
        command = self._inner.step(t_s, ref_m, gap_meas_m)
        while time.perf_counter() < until:
            pass
        return command


def main() -> None:
    from maglev.report import measure, write_report

    print(f"maglev report --quick --controller <0.6 ms a step> · {machine()}")
    print(f"load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    marks: list[tuple[str, float]] = []
    original = {
        name: getattr(measure, name)
        for name in (
            "experiments",
            "specifications",
            "analysis_rows",
            "k2_comparison",
            "delay_limits",
            "delay_map",
            "mismatch",
        )
    }

    def timed(name, fn):
        def wrapper(*args, **kwargs):
            start = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                marks.append((name, time.perf_counter() - start))

        return wrapper

    for name, fn in original.items():
        setattr(measure, name, timed(name, fn))
    try:
        with tempfile.TemporaryDirectory() as tmp:
            start = time.perf_counter()
            write_report(
                Path(tmp) / "report",
                quick_mode=True,
                progress=False,
                controllers=["benchmarks.bench_report_slow:SlowLQR"],
            )
            total = time.perf_counter() - start
    finally:
        for name, fn in original.items():
            setattr(measure, name, fn)
    for name, seconds in marks:
        print(f"  {name:16s} {seconds:7.1f} s")
    print(f"total {total / 60:.1f} min; load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()

"""``python -m benchmarks.bench_delay_search``: the report's delay-limit search, bisected, against
the scan it replaces, and the check that stability is monotone in the delay.

The scan (the report's search until 0.3.0) evaluates the linearised loop at every whole
sample from 0 to 40 ms and stops at the first unstable one; the bisection
(``scenarios.delay.max_stable_delay_ms``) evaluates about log₂(41) + 2.  Here the scan runs over
all 41 delays for every built-in (each loop from its ``linear_system()``): its verdicts must be
stable up to a limit and unstable beyond (monotone), and both searches must find the same limit.
Then the same for two built-ins hidden behind ``step()`` alone (``opaque_lqr``, ``opaque_eimc``),
whose loops are identified (two closed-loop records of 2¹⁵ steps each): the loops each search
identifies and the time it takes, and what that becomes for a law taking 0.6 ms a step.
"""

from __future__ import annotations

import os
import time

from benchmarks.common import machine
from maglev.scenarios import delay
from maglev.sim.analysis import identifications
from maglev.sim.config import RunConfig
from maglev.sim.identify import SAMPLES

#: what a step of the slow user law of the issue costs [s]
SLOW_STEP_S = 0.6e-3


class Opaque:
    """A built-in law behind dt, reset() and step() only: its loop must be identified."""

    def __init__(self, inner):
        self._inner, self.dt = inner, inner.dt

    def reset(self, initial_gap_m=None):
        self._inner.reset(initial_gap_m)

    def step(self, t_s, ref_m, gap_meas_m):
        return self._inner.step(t_s, ref_m, gap_meas_m)


def _opaque(name: str):
    from maglev.sim import registry

    spec = registry.resolve(name)

    def factory(params, plant):
        return Opaque(spec.factory(params, plant))

    factory.Params = spec.params  # type: ignore[attr-defined]
    return factory


opaque_lqr, opaque_eimc = _opaque("lqr"), _opaque("eimc")


def scan(config: RunConfig, limit_ms: float = delay.SEARCH_LIMIT_MS, stop: bool = True) -> tuple[float | None, list]:
    """The search as it was: every whole sample from 0, up to the first unstable one (``stop``)
    or all of them; (the largest stable delay before the first unstable one, the verdicts)."""
    step_ms = 1e3 / config.rate_hz
    best, verdicts = None, []
    for n in range(int(limit_ms / step_ms + 1e-9) + 1):
        stable = bool(delay.linear_stability(config.with_overrides({"delay_ms": n * step_ms}))["linear_stable"])
        verdicts.append(stable)
        if not stable and stop:
            break
        if stable and all(verdicts):
            best = n * step_ms
    return best, verdicts


def monotone(verdicts: list[bool]) -> bool:
    """Stable up to a point, unstable from there on."""
    return all(a or not b for a, b in zip(verdicts, verdicts[1:]))


def main() -> None:
    print(f"delay-limit search · {machine()} · load {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    base = RunConfig(reference="servo")  # the report's: the delay scenario's base at 0 ms
    print("built-ins, linear_system(): the full scan (41 delays) against the bisection")
    for name in ("eimc", "piv", "imc", "lqr", "mpc"):
        config = base.with_overrides({"controller": name})
        start = time.perf_counter()
        scanned, verdicts = scan(config, stop=False)
        scan_s = time.perf_counter() - start
        tried: list = []
        start = time.perf_counter()
        found = delay.max_stable_delay_ms(config, on_try=lambda d, s, tried=tried: tried.append(d))
        bisect_s = time.perf_counter() - start
        print(
            f"  {name:5s} limit scan {scanned!s:>5} ms, bisection {found!s:>5} ms, monotone {monotone(verdicts)}; "
            f"loops {len(verdicts)} vs {len(tried)}, {scan_s:.2f} s vs {bisect_s:.2f} s"
        )
    print(f"identified loops ({SAMPLES} samples a record, two records a loop): today's scan against the bisection")
    for name in ("opaque_lqr", "opaque_eimc"):
        config = base.with_overrides({"controller": f"benchmarks.bench_delay_search:{name}"})
        with identifications():
            start = time.perf_counter()
            scanned, verdicts = scan(config)
            scan_s = time.perf_counter() - start
        with identifications():
            tried = []
            start = time.perf_counter()
            found = delay.max_stable_delay_ms(config, on_try=lambda d, s, tried=tried: tried.append(d))
            bisect_s = time.perf_counter() - start
        slow = [2 * SAMPLES * SLOW_STEP_S * n / 60 for n in (len(verdicts), len(tried))]
        print(
            f"  {name:11s} limit scan {scanned!s:>5} ms, bisection {found!s:>5} ms; loops identified "
            f"{len(verdicts)} vs {len(tried)}; {scan_s:.1f} s vs {bisect_s:.1f} s "
            f"({scan_s / bisect_s:.1f}×); at 0.6 ms a step: {slow[0]:.1f} min vs {slow[1]:.1f} min"
        )


if __name__ == "__main__":
    main()

"""The delay-limit search: a bisection over whole samples, each loop evaluated once."""

import math
import sys
from pathlib import Path

import pytest

from maglev.scenarios import delay
from maglev.sim import analysis, identify
from maglev.sim.config import RunConfig

sys.path.insert(0, str(Path(__file__).parent))


def _monotone(limit_ms, calls):
    """A stability verdict that is monotone in the delay: stable up to ``limit_ms`` (None: never)."""

    def verdict(config):
        calls.append(config.delay_ms)
        return {"linear_stable": limit_ms is not None and config.delay_ms <= limit_ms + 1e-9}

    return verdict


@pytest.mark.parametrize("limit_ms", [None, 0.0, 1.0, 7.0, 9.0, 10.0, 23.0, 39.0, 40.0])
def test_the_bisection_finds_the_scan_s_limit_with_few_loops(monkeypatch, limit_ms):
    calls: list[float] = []
    monkeypatch.setattr(delay, "linear_stability", _monotone(limit_ms, calls))
    tried = []
    found = delay.max_stable_delay_ms(RunConfig(), on_try=lambda d, s: tried.append((d, s)))
    assert found == limit_ms  # the scan's answer: the largest stable delay before the first unstable one
    assert len(calls) == len(set(calls)) <= math.ceil(math.log2(41)) + 2  # 8 of the scan's 41
    assert [d for d, _ in tried] == calls and all(s == (limit_ms is not None and d <= limit_ms) for d, s in tried)


def test_the_search_runs_on_whole_samples_of_the_rate(monkeypatch):
    calls: list[float] = []
    monkeypatch.setattr(delay, "linear_stability", _monotone(13.0, calls))
    assert delay.max_stable_delay_ms(RunConfig(rate_hz=500.0)) == 12.0  # 2 ms samples: 12 ms, not 13
    assert all(d % 2.0 == 0 for d in calls)


def test_a_loop_is_identified_once_within_the_report_s_context(monkeypatch):
    calls = []
    real = identify.identify

    def counting(*args, **kwargs):
        calls.append(kwargs["samples"])
        return real(*args, **kwargs)

    monkeypatch.setattr(identify, "identify", counting)
    config = RunConfig(controller="controllers_for_tests:opaque_piv")
    with analysis.identifications(samples=2**11):
        first = analysis.closed_loop_stability(config)
        again = analysis.closed_loop_stability(config.with_overrides({"duration_s": 3.0, "reference": "servo"}))
        analysis.closed_loop_stability(config.with_overrides({"delay_ms": 2.0}))  # another loop
    assert calls == [2**11, 2**11] and first == again
    analysis.closed_loop_stability(config)  # outside it: nothing kept, the full record
    assert calls[-1] == identify.SAMPLES

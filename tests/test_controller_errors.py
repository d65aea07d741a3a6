"""A controller that fails ends its run with a status of its own; a sweep goes on with it."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).parent
sys.path.insert(0, str(HERE))


@pytest.mark.parametrize(
    "mode, message",
    [
        ("raise", "raised RuntimeError"),
        ("nan", "returned nan"),
        ("slow", "did not return within 0.02 s"),  # a 50 ms step, stopped at 20–35 ms
        ("spin", "did not return within 0.02 s"),
        ("block", "did not return within 0.02 s"),
    ],
)
def test_a_failing_controller_ends_the_run_with_controller_error(mode, message):
    from maglev.api import run

    outcome = run(
        "servo",
        "controllers_for_tests:Failing",
        controller_params={"mode": mode},
        duration_s=1.0,
        controller_time_limit_s=0.02,
    )
    (run_,) = outcome.runs
    assert run_.status == "controller_error" and message in run_.message
    assert run_.trace.samples == 99  # up to the last good sample, before the 100th step
    assert run_.t_end_s == pytest.approx(0.099)
    assert run_.error and run_.error["message"]
    json.dumps(dict(run_.metrics), allow_nan=False)  # no NaN reaches the metrics


def test_off_the_main_thread_a_slow_step_is_caught_when_it_returns():
    """Signals reach the main thread only: in another thread the watchdog is off and a step's
    time is checked when it returns."""
    import threading

    from maglev.api import run

    found = []
    thread = threading.Thread(
        target=lambda: found.append(
            run(
                "servo",
                "controllers_for_tests:Failing",
                controller_params={"mode": "slow"},
                duration_s=0.2,
                controller_time_limit_s=0.02,
            )
        )
    )
    thread.start()
    thread.join()
    (run_,) = found[0].runs
    assert run_.status == "controller_error" and "took" in run_.message and "limit 0.02 s" in run_.message


def test_the_error_is_in_metrics_json_and_the_traceback_with_it(tmp_path):
    env = dict(os.environ, PYTHONPATH=f"{HERE}{os.pathsep}{os.environ.get('PYTHONPATH', '')}")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "maglev",
            "run",
            "servo",
            "--controller",
            "controllers_for_tests:Failing",
            "--duration",
            "1",
            "--quiet",
            "--out",
            "o",
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0 and "controller_error" in proc.stdout, proc.stderr
    assert "RuntimeError: a bug on the 100th step" in proc.stdout  # the exception on the terminal, in one line
    payload = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert payload["status"] == "controller_error"
    assert payload["error"]["type"] == "RuntimeError" and payload["error"]["message"] == "a bug on the 100th step"
    assert "Traceback" in payload["error"]["traceback"] and "controllers_for_tests.py" in payload["error"]["traceback"]
    assert len((tmp_path / "o" / "trace.csv").read_text().splitlines()) == 1 + 99


def test_a_command_outside_the_limits_is_clamped_and_counted():
    from maglev.api import run

    outcome = run("servo", "controllers_for_tests:Failing", controller_params={"mode": "high"}, duration_s=0.2)
    (run_,) = outcome.runs
    assert run_.status in ("ok", "hit_magnet")  # 3 A, clamped: the ball flies up; nothing failed
    assert run_.result is not None and run_.result.summary()["clamped_command_samples"] == run_.trace.samples > 0
    assert max(run_.trace["current_A"]) <= 3.0 + 1e-6


def test_a_sweep_goes_on_with_a_failing_row():
    import concurrent.futures

    from maglev.sweep import run_sweep

    points = [{"controller": "piv"}, {"controller": "controllers_for_tests:Failing"}, {"controller": "eimc"}]
    with concurrent.futures.ProcessPoolExecutor(max_workers=2) as pool:
        rows = run_sweep("servo", {"duration_s": 0.5}, points, pool, progress=False)
    assert [r["status"] for r in rows] == ["ok", "controller_error", "ok"]
    assert "a bug on the 100th step" in rows[1]["error"]


def test_a_step_that_never_returns_is_stopped_in_a_batch_and_in_a_sweep():
    """controllers.watchdog: a never-returning step ends its member's run with controller_error
    within 1.25 × the limit plus the watchdog's 10 ms period, the other members unharmed; in a
    sweep's worker process too (the sweep ends, rather than waiting for ever)."""
    import concurrent.futures
    import time

    from maglev.sim.batch import simulate_batch
    from maglev.sim.config import RunConfig
    from maglev.sweep import run_sweep

    base = RunConfig(duration_s=0.3, controller_time_limit_s=0.2)
    configs = [
        base.with_overrides({"controller": "controllers_for_tests:Hanging"}),
        base.with_overrides({"controller": "controllers_for_tests:Failing", "controller_params": {"mode": "high"}}),
    ]
    start = time.perf_counter()
    hung, other = simulate_batch(configs)
    assert time.perf_counter() - start < 5.0
    assert hung.outcome.status == "controller_error" and "did not return within 0.2 s" in hung.outcome.message
    assert hung.outcome.t_end_s == pytest.approx(0.099)
    assert other.outcome.status != "controller_error" and len(other.trace["gap_m"]) > 100

    points = [{"controller": "controllers_for_tests:Hanging"}, {"controller": "piv"}]
    with concurrent.futures.ProcessPoolExecutor(max_workers=2) as pool:
        rows = run_sweep("servo", {"duration_s": 0.3, "controller_time_limit_s": 0.2}, points, pool, progress=False)
    assert [r["status"] for r in rows] == ["controller_error", "ok"]
    assert "did not return within 0.2 s" in rows[0]["error"]


class _OuterLimit(BaseException):
    """A caller's own time limit (a test harness's SIGALRM)."""


def test_the_watchdog_keeps_a_timer_its_caller_had_armed():
    """controllers.watchdog: the caller's SIGALRM handler runs when its timer is due, even while
    the watchdog's own timer runs; after a run that ends first, the caller's timer and handler
    are back, with what was left of its time."""
    import signal
    import time

    from maglev.api import run

    def outer(signum, frame):
        raise _OuterLimit

    previous = signal.signal(signal.SIGALRM, outer)
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.5)
        start = time.perf_counter()
        with pytest.raises(_OuterLimit):  # the controller spins; its own limit (10 s) is far off
            run("servo", "controllers_for_tests:Hanging", duration_s=1.0, controller_time_limit_s=10.0)
        assert time.perf_counter() - start < 3.0
        assert signal.getsignal(signal.SIGALRM) is outer

        signal.setitimer(signal.ITIMER_REAL, 30.0)
        run("servo", "piv", duration_s=0.2)
        left, _ = signal.getitimer(signal.ITIMER_REAL)
        assert 20.0 < left < 30.0 and signal.getsignal(signal.SIGALRM) is outer
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)

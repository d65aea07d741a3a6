"""Sweeps: per-run seeds independent of workers and order, Dask, failing points, parsing."""

import concurrent.futures
import json
import os
import signal
import subprocess
import sys
import threading
import time

import pandas as pd
import pytest

from maglev.scenarios import registry
from maglev.sim.config import RunConfig
from maglev.sim.errors import ConfigError
from maglev.sweep import (
    grid_points,
    make_executor,
    monte_carlo_points,
    parse_grid,
    parse_vary,
    run_seed,
    run_sweep,
    sweep_points,
)

BASE = {"duration_s": 0.4, "controller": "eimc"}
GRID = {"controller.lambda_s": [0.1, 0.2], "delay_ms": [0.0, 2.0], "noise_std_mm": [0.005, 0.01]}  # 8 points


def _comparable(rows):
    return [{k: v for k, v in r.items() if k not in ("wall_time_s",)} for r in rows]


@pytest.fixture(scope="module")
def serial_rows():
    with concurrent.futures.ProcessPoolExecutor(max_workers=1) as pool:
        return run_sweep("servo", BASE, grid_points(GRID), pool, sweep_seed=5, progress=False)


def test_sweep_of_8_gives_identical_rows_with_1_and_2_workers(serial_rows):
    assert len(serial_rows) == 8
    with concurrent.futures.ProcessPoolExecutor(max_workers=2) as pool:
        parallel = run_sweep("servo", BASE, grid_points(GRID), pool, sweep_seed=5, progress=False)
    assert _comparable(parallel) == _comparable(serial_rows)
    assert len({r["seed"] for r in serial_rows}) == 8  # every run has its own seed


def test_the_same_sweep_on_a_dask_local_cluster(serial_rows):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        executor, client = make_executor(dask_address=cluster.scheduler_address)
        try:
            rows = run_sweep("servo", BASE, grid_points(GRID), executor, sweep_seed=5, progress=False, client=client)
        finally:
            client.close()
    assert _comparable(rows) == _comparable(serial_rows)


def test_a_failing_point_is_a_row_with_its_error():
    points = [
        {"controller.lambda_s": 0.2},
        {"controller.k2_theta_ms": 30.0},  # θ/τ₁ = 1.7 fails eq. (24)
        {"controller.lambda_s": 0.1},
    ]
    with concurrent.futures.ProcessPoolExecutor(max_workers=2) as pool:
        rows = run_sweep("servo", {"duration_s": 0.3}, points, pool, progress=False)
    assert [r["index"] for r in rows] == [0, 1, 2]
    assert rows[1]["status"] == "error" and "θ/τ₁" in rows[1]["error"]
    assert rows[0]["status"] == "ok" and rows[2]["status"] == "ok"


def test_seeds_derive_from_the_sweep_seed_and_the_index():
    assert run_seed(0, 3) == run_seed(0, 3)
    assert run_seed(0, 3) != run_seed(0, 4) and run_seed(0, 3) != run_seed(1, 3)


def test_grid_and_vary_parsing():
    grid = parse_grid(["lambda=0.1,0.2", "controller=eimc,piv", "ideal_sensor=true"])
    assert grid == {"controller.lambda_s": ["0.1", "0.2"], "controller": ["eimc", "piv"], "ideal_sensor": ["true"]}
    assert len(grid_points(grid)) == 4
    # typed by each point's own controller; λ means nothing to PIV, so its two points are one
    points = sweep_points(registry.get("servo"), {}, grid_points(grid))
    assert points == [
        {"controller.lambda_s": 0.1, "controller": "eimc", "ideal_sensor": True},
        {"controller": "piv", "ideal_sensor": True},
        {"controller.lambda_s": 0.2, "controller": "eimc", "ideal_sensor": True},
    ]
    assert parse_vary(["mass_kg=±20%", "km=+-5%"]) == {"mass_kg": 0.2, "km": 0.05}
    for bad, field in ((["colour=1,2"], "colour"), (["lambda=abc"], "controller.lambda_s")):
        with pytest.raises(ConfigError, match=field):
            sweep_points(registry.get("servo"), {}, grid_points(parse_grid(bad)))
    with pytest.raises(ConfigError, match="key=v1"):
        parse_grid(["lambda"])
    with pytest.raises(ConfigError, match="±P%"):
        parse_vary(["mass_kg=20"])


def test_monte_carlo_draws_stay_in_the_band_and_are_reproducible():
    draws = monte_carlo_points(50, {"mass_kg": 0.2}, RunConfig(), seed=1)
    masses = [d["mass_kg"] for d in draws]
    assert all(0.068 * 0.8 <= m <= 0.068 * 1.2 for m in masses)
    assert max(masses) - min(masses) > 0.068 * 0.3  # they spread over the band
    assert draws == monte_carlo_points(50, {"mass_kg": 0.2}, RunConfig(), seed=1)


# ---- sweeps that survive: resume, lost workers ----------------------------------------------------
def _sweep(*args, cwd, wait=True):
    argv = [
        sys.executable,
        "-m",
        "maglev",
        "sweep",
        "servo",
        "--grid",
        "delay_ms=0,1,2,3,4,5,6,7",
        "--duration",
        "25",
        "--workers",
        "1",
        "--quiet",
        *args,
    ]
    if wait:
        return subprocess.run(argv, cwd=cwd, capture_output=True, text=True)
    return subprocess.Popen(argv, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _rows(path):
    frame = pd.read_csv(path / "sweep.csv")
    return frame.drop(columns=[c for c in ("wall_time_s", "realtime_factor") if c in frame])


def test_a_killed_sweep_resumes_to_the_rows_of_an_uninterrupted_one(tmp_path):
    whole = _sweep("--out", "whole", cwd=tmp_path)
    assert whole.returncode == 0, whole.stderr
    killed = _sweep("--out", "killed", cwd=tmp_path, wait=False)
    points = tmp_path / "killed" / "points"
    deadline = time.monotonic() + 60
    while (not points.exists() or len(list(points.glob("*.json"))) < 2) and time.monotonic() < deadline:
        time.sleep(0.05)
    killed.send_signal(signal.SIGKILL)
    killed.communicate(timeout=30)  # its worker ends with it: nothing holds the pipes open
    done = len(list(points.glob("*.json")))
    assert 2 <= done < 8, "the kill came too late to test a resume"
    for file in points.glob("*.json"):
        json.loads(file.read_text())  # every point file is whole
    resumed = _sweep("--out", "ignored", "--resume", "killed", cwd=tmp_path)
    assert resumed.returncode == 0, resumed.stderr
    assert f"({done} kept from before)" in resumed.stdout
    pd.testing.assert_frame_equal(_rows(tmp_path / "killed"), _rows(tmp_path / "whole"))


def test_resuming_another_sweeps_directory_is_refused_naming_what_differs(tmp_path):
    first = _sweep("--out", "s", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    other = subprocess.run(
        [
            sys.executable,
            "-m",
            "maglev",
            "sweep",
            "servo",
            "--grid",
            "delay_ms=0,1",
            "--duration",
            "25",
            "--workers",
            "1",
            "--quiet",
            "--resume",
            "s",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert other.returncode == 2 and "the points: 8 there, 2 here" in other.stderr
    seed = _sweep("--sweep-seed", "9", "--resume", "s", cwd=tmp_path)
    assert seed.returncode == 2 and "sweep_seed: 0 there, 9 here" in seed.stderr


def test_a_resume_reruns_the_failed_points_only(tmp_path):
    from maglev.sweep import SweepDirectory

    first = _sweep("--out", "s", cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    directory = SweepDirectory(tmp_path / "s")
    rows = directory.finished()
    directory.save(3, [{"index": 3, "status": "error", "error": "the worker died"}])
    again = _sweep("--resume", "s", cwd=tmp_path)
    assert again.returncode == 0 and "(7 kept from before)" in again.stdout
    assert directory.finished()[3][0]["status"] == rows[3][0]["status"] != "error"


def test_a_dask_worker_killed_mid_sweep_loses_no_row(tmp_path):
    distributed = pytest.importorskip("distributed")
    points = [{"delay_ms": float(d)} for d in range(8)]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        executor, client = make_executor(dask_address=cluster.scheduler_address)
        pids = list(client.run(os.getpid).values())
        stats: dict = {}
        killer = threading.Timer(1.5, lambda: os.kill(pids[0], signal.SIGKILL))
        killer.start()
        try:
            rows = run_sweep(
                "servo", {"duration_s": 20.0}, points, executor, progress=False, client=client, stats=stats
            )
        finally:
            killer.cancel()
            client.close()
    assert sorted(r["index"] for r in rows) == list(range(8)), "every point once"
    assert all(r["status"] in ("ok", "ball_dropped", "hit_magnet", "diverged") for r in rows)
    assert stats["retries"] >= 1

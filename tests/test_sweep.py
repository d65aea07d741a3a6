"""Sweeps: per-run seeds independent of workers and order, Dask, failing points, parsing, the
bounded size, resuming (and refusing a damaged directory), and outputs a person can read: the
figure, its labels with units, the summary's statistics and the lost runs explained."""

import concurrent.futures
import json
import os
import signal
import statistics
import subprocess
import sys
import threading
import time

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure
from pydantic import BaseModel, Field

from maglev.scenarios import registry
from maglev.sim import registry as controllers
from maglev.sim.config import RunConfig
from maglev.sim.errors import ConfigError
from maglev.sweep import (
    MAX_POINTS,
    SweepDirectory,
    SweepPlan,
    SweepRequest,
    check_size,
    grid_points,
    make_executor,
    monte_carlo_points,
    parse_grid,
    parse_vary,
    resume_plan,
    run_seed,
    run_sweep,
    summarise,
    sweep_figure,
    sweep_points,
)
from maglev.sweep.labels import axis_label
from maglev.sweep.summary import explain
from tests.support.cli import in_process

BASE = {"duration_s": 0.4, "controller": "eimc"}
GRID = {"controller.lambda_s": [0.1, 0.2], "delay_ms": [0.0, 2.0], "noise_std_mm": [0.005, 0.01]}  # 8 points


def _comparable(rows):
    return [{k: v for k, v in r.items() if k not in ("wall_time_s",)} for r in rows]


@pytest.fixture(scope="module")
def serial_rows():
    with concurrent.futures.ProcessPoolExecutor(max_workers=1) as pool:
        return run_sweep("servo", BASE, grid_points(GRID), pool, sweep_seed=5, progress=False)


@pytest.mark.parametrize("workers, batch", [(2, 1), (2, 3), (1, 8)])
def test_sweep_of_8_gives_identical_rows_with_any_workers_and_batch(serial_rows, workers, batch):
    """The rows do not depend on the worker count nor on how many points a task batches."""
    assert len(serial_rows) == 8
    with concurrent.futures.ProcessPoolExecutor(max_workers=workers) as pool:
        parallel = run_sweep("servo", BASE, grid_points(GRID), pool, sweep_seed=5, progress=False, batch=batch)
    assert _comparable(parallel) == _comparable(serial_rows)
    assert len({r["seed"] for r in serial_rows}) == 8  # every run has its own seed


@pytest.mark.slow  # a local Dask cluster of two processes starts in seconds to tens of seconds: run apart
def test_the_same_sweep_batched_on_a_dask_local_cluster(serial_rows):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        executor, client = make_executor(dask_address=cluster.scheduler_address)
        try:
            rows = run_sweep(
                "servo", BASE, grid_points(GRID), executor, sweep_seed=5, progress=False, client=client, batch=3
            )
        finally:
            client.close()
    assert _comparable(rows) == _comparable(serial_rows)


@pytest.mark.parametrize("batch", [1, 3])
def test_a_failing_point_is_a_row_with_its_error(batch):
    points = [
        {"controller.lambda_s": 0.2},
        {"controller.k2_theta_ms": 30.0},  # θ/τ₁ = 1.7 fails eq. (24)
        {"controller.lambda_s": 0.1},
        # 2 N towards the magnet, three times the ball's weight (0.68 N): the coil only pulls, so it is lost
        {"disturbance": "force", "disturbance_start_s": 0.1, "disturbance_force_N": -2.0},
    ]
    with concurrent.futures.ProcessPoolExecutor(max_workers=2) as pool:
        rows = run_sweep("servo", {"duration_s": 0.3}, points, pool, progress=False, batch=batch)
    assert [r["index"] for r in rows] == [0, 1, 2, 3]
    assert rows[1]["status"] == "error" and "θ/τ₁" in rows[1]["error"]
    assert rows[0]["status"] == "ok" and rows[2]["status"] == "ok" and rows[0]["error"] == rows[2]["error"] == ""
    # a run that did not end ok says why in the same column (the outcome's message)
    assert rows[3]["status"] == "hit_magnet" and rows[3]["error"] == "the ball struck the magnet face"


def test_seeds_derive_from_the_sweep_seed_and_the_index():
    assert run_seed(0, 3) == run_seed(0, 3)
    assert run_seed(0, 3) != run_seed(0, 4) and run_seed(0, 3) != run_seed(1, 3)


def test_grid_and_vary_parsing():
    grid = SweepRequest.of(
        scenario="servo", grid=parse_grid(["lambda=0.1,0.2", "controller=eimc,piv", "ideal_sensor=true"])
    ).grid
    assert grid == {"controller.lambda_s": ["0.1", "0.2"], "controller": ["eimc", "piv"], "ideal_sensor": ["true"]}
    assert len(grid_points(grid)) == 4
    # typed by each point's own controller; λ means nothing to PIV, so its two points are one
    points = sweep_points(registry.get("servo"), {}, grid_points(grid))
    assert points == [
        {"controller.lambda_s": 0.1, "controller": "eimc", "ideal_sensor": True},
        {"controller": "piv", "ideal_sensor": True},
        {"controller.lambda_s": 0.2, "controller": "eimc", "ideal_sensor": True},
    ]
    assert parse_vary(["mass_kg=±20%", "km=+-5%"]) == {"mass_kg": 20.0, "km": 5.0}
    spreads = SweepRequest.of(scenario="servo", vary=parse_vary(["mass_kg=±20%"]), monte_carlo=2).spreads
    assert spreads == {"mass_kg": 0.2}
    for bad, field in ((["colour=1,2"], "colour"), (["lambda=abc"], "controller.lambda_s")):
        with pytest.raises(ConfigError, match=field):
            sweep_points(registry.get("servo"), {}, grid_points(parse_grid(bad)))
    with pytest.raises(ConfigError, match="key=v1"):
        parse_grid(["lambda"])
    with pytest.raises(ConfigError, match="±P%"):
        parse_vary(["mass_kg=20"])
    # a setting swept or varied twice (by its name or an alias): the second would replace the first
    with pytest.raises(ConfigError, match=r"^grid='delay_ms=1': sweeps a setting a --grid before sweeps already"):
        parse_grid(["delay_ms=0,5", "delay_ms=1"])
    with pytest.raises(ConfigError, match=r"^grid='controller.lambda_s=0.3'"):
        parse_grid(["lambda=0.2", "controller.lambda_s=0.3"])
    with pytest.raises(ConfigError, match=r"^vary='km=±5%': varies a setting a --vary before"):
        parse_vary(["km=±20%", "km=±5%"])
    with pytest.raises(
        ConfigError, match=r"^grid\['controller.lambda_s'\]: names the setting controller.lambda_s twice"
    ):
        SweepRequest.of(scenario="servo", grid={"lambda": [0.2], "controller.lambda_s": [0.3]})
    with pytest.raises(ConfigError, match=r"^vary\['km'\]=200.0: the spread must be in \(0, 100\) %"):
        SweepRequest.of(scenario="servo", vary={"km": 200.0}, monte_carlo=2)


def test_a_resume_goes_on_in_its_own_directory_not_in_another_out(tmp_path):
    """``--resume DIR`` with the command's own ``--out DIR`` is the same command again; with
    another ``--out`` it would have written into DIR while the user named the other."""
    same = SweepRequest.of(scenario="servo", resume=tmp_path / "s", out_dir=tmp_path / "s")
    assert same.resume == same.out_dir
    with pytest.raises(ConfigError, match=r"^out_dir='.*other': a resumed sweep goes on in its own directory"):
        SweepRequest.of(scenario="servo", resume=tmp_path / "s", out_dir=tmp_path / "other")


def test_monte_carlo_draws_stay_in_the_band_and_are_reproducible():
    draws = monte_carlo_points(50, {"mass_kg": 0.2}, RunConfig(), seed=1)
    masses = [d["mass_kg"] for d in draws]
    assert all(0.068 * 0.8 <= m <= 0.068 * 1.2 for m in masses)
    assert max(masses) - min(masses) > 0.068 * 0.3  # they spread over the band
    assert draws == monte_carlo_points(50, {"mass_kg": 0.2}, RunConfig(), seed=1)


def test_varying_a_setting_whose_base_is_zero_is_refused_not_a_sweep_of_one_value(tmp_path):
    """±P % of 0 is 0: a ladder's term that is off would be drawn N times the same."""
    with pytest.raises(ConfigError, match=r"^vary='force_gap_offset_mm': its base value is 0.* or use grid$"):
        monte_carlo_points(5, {"force_gap_offset_mm": 0.5}, RunConfig(), seed=1)
    draws = monte_carlo_points(5, {"force_gap_offset_mm": 0.5}, RunConfig(force_gap_offset_mm=0.2), seed=1)
    offsets = [d["force_gap_offset_mm"] for d in draws]
    assert all(0.1 <= x <= 0.3 for x in offsets) and len(set(offsets)) == 5
    args = ("sweep", "servo", "--monte-carlo", "3", "--vary", "eddy_time_constant_ms=±10%", "--out", "o")
    done = in_process(*args, cwd=tmp_path)
    assert done.returncode == 2 and "--vary 'eddy_time_constant_ms': its base value is 0" in done.stderr, done.stderr
    assert "or use --grid" in done.stderr and list(tmp_path.iterdir()) == []


# ---- sweeps that survive: resume, lost workers ----------------------------------------------------
def _sweep(*args, cwd, wait=True, duration_s="25"):
    """The 8-point sweep, in a child process (``wait=False``: running, to be killed; the 25 s
    runs give the kill its time), or (``duration_s`` short) to its end in this process."""
    options = ["--grid", "delay_ms=0,1,2,3,4,5,6,7", "--duration", duration_s, "--workers", "1", "--quiet", *args]
    if wait and duration_s != "25":
        return in_process("sweep", "servo", *options, cwd=cwd)
    argv = [sys.executable, "-m", "maglev", "sweep", "servo", *options]
    if wait:
        return subprocess.run(argv, cwd=cwd, capture_output=True, text=True)
    return subprocess.Popen(argv, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _rows(path):
    frame = pd.read_csv(path / "sweep.csv")
    return frame.drop(columns=[c for c in ("wall_time_s", "realtime_factor") if c in frame])


@pytest.mark.slow  # end to end, tens of seconds: run apart (python -m pytest -m slow)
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
    resumed = _sweep("--out", "killed", "--resume", "killed", cwd=tmp_path)  # the same command, --resume added
    assert resumed.returncode == 0, resumed.stderr
    assert f"({done} kept from before)" in resumed.stdout
    pd.testing.assert_frame_equal(_rows(tmp_path / "killed"), _rows(tmp_path / "whole"))


@pytest.mark.slow  # end to end, tens of seconds: run apart (python -m pytest -m slow)
def test_resuming_another_sweeps_directory_is_refused_naming_what_differs(tmp_path):
    first = _sweep("--out", "s", cwd=tmp_path, duration_s="1")
    assert first.returncode == 0, first.stderr
    options = ("--grid", "delay_ms=0,1", "--duration", "1", "--workers", "1", "--quiet", "--resume", "s")
    other = in_process("sweep", "servo", *options, cwd=tmp_path)
    assert other.returncode == 2 and "the points: 8 there, 2 here" in other.stderr
    seed = _sweep("--sweep-seed", "9", "--resume", "s", cwd=tmp_path, duration_s="1")
    assert seed.returncode == 2 and "sweep_seed: 0 there, 9 here" in seed.stderr


@pytest.mark.slow  # end to end, tens of seconds: run apart (python -m pytest -m slow)
def test_a_resume_reruns_the_failed_points_only(tmp_path):
    from maglev.sweep import SweepDirectory

    first = _sweep("--out", "s", cwd=tmp_path, duration_s="1")
    assert first.returncode == 0, first.stderr
    directory = SweepDirectory(tmp_path / "s")
    rows = directory.finished()
    directory.save(3, [{"index": 3, "status": "error", "error": "the worker died"}])
    again = _sweep("--resume", "s", cwd=tmp_path, duration_s="1")
    assert again.returncode == 0 and "(7 kept from before)" in again.stdout
    assert directory.finished()[3][0]["status"] == rows[3][0]["status"] != "error"


@pytest.mark.slow  # end to end, tens of seconds: run apart (python -m pytest -m slow)
@pytest.mark.parametrize("batch", [1, 2])
def test_a_dask_worker_killed_mid_sweep_loses_no_row(tmp_path, batch):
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
                "servo", {"duration_s": 20.0}, points, executor, progress=False, client=client, stats=stats, batch=batch
            )
        finally:
            killer.cancel()
            client.close()
    assert sorted(r["index"] for r in rows) == list(range(8)), "every point once"
    assert all(r["status"] in ("ok", "ball_dropped", "hit_magnet", "diverged") for r in rows)
    assert stats["retries"] >= 1


# ---- outputs a person can read: the figure, its labels, the summary -----------------------------
class Sliding:
    """A stand-in for a user's sliding-mode controller: only its parameters' declaration matters here."""

    class Params(BaseModel):
        c_rad_s: float = Field(20.0, description="the sliding surface's slope c [rad/s]")
        boundary_mm: float = Field(0.1, description="the boundary layer [mm]")
        gain: float = Field(1.0, description="a gain without a unit")

    def __init__(self, params, plant):
        pass

    def reset(self, initial_gap_m=None):
        pass

    def step(self, t_s, ref_m, gap_meas_m):
        return 0.0


def test_axis_labels_take_their_unit_from_the_settings_declaration():
    sliding = controllers.register(Sliding, name="test-sliding")
    assert axis_label("controller.c_rad_s", [sliding]) == "c [rad/s]"  # not "c rad [s]"
    assert axis_label("controller.boundary_mm", [sliding]) == "boundary [mm]"
    assert axis_label("controller.gain", [sliding]) == "gain"
    assert axis_label("lambda", ["eimc"]) == "lambda [s]"  # an option's alias, the controller's schema
    assert axis_label("controller.p0_rad_s", ["eimc", "piv"]) == "p0 [rad/s]"  # PIV's, in a sweep of both
    assert axis_label("rate_hz") == "rate [Hz]"
    assert axis_label("sensor_gain_mm_per_V") == "sensor gain [mm/V]"
    assert axis_label("fault_resistance_drift_ohm_per_s") == "fault resistance drift [Ω/s]"
    assert axis_label("km") == "km [N·m²/A²]"  # no suffix to strip: the name stays whole
    assert axis_label("mass_kg") == "mass [kg]"
    # a metric has no declaration: it is read with the suffixes the declarations spell
    assert axis_label("tracking_rms_error_mm") == "tracking rms error [mm]"
    assert axis_label("velocity_mm_s") == "velocity [mm/s]"
    assert axis_label("realtime_factor") == "realtime factor"


def _row(index, controller, label, status, rms=None, **point):
    row = {"index": index, **point, "seed": index, "variant": "", "controller": controller}
    return row | {"controller_label": label, "status": status, "t_end_s": 1.0, "tracking_rms_error_mm": rms}


DELAYS = [0.0, 4.0, 8.0, 12.0]
LINE_ROWS = [
    _row(0, "eimc", "EIMC", "ok", 0.18, delay_ms=0.0),
    _row(1, "eimc", "EIMC", "ok", 0.19, delay_ms=4.0),
    _row(2, "eimc", "EIMC", "ok", 0.25, delay_ms=8.0),
    _row(3, "eimc", "EIMC", "ball_dropped", None, delay_ms=12.0),
    _row(4, "piv", "PIV", "ok", 0.05, delay_ms=0.0),
    _row(5, "piv", "PIV", "ok", 0.04, delay_ms=4.0),
    _row(6, "piv", "PIV", "hit_magnet", None, delay_ms=8.0),
    _row(7, "piv", "PIV", "hit_magnet", None, delay_ms=12.0),
]


def test_a_1d_sweep_is_a_line_of_the_metric_against_the_swept_value_per_controller():
    title = "Servo tracking of the eq. (37) multi-sine (paper Fig. 6): sweep of delay_ms, controller, and more words"
    fig = sweep_figure(LINE_ROWS, ["delay_ms", "controller"], title)
    assert isinstance(fig, Figure)
    (ax,) = fig.axes
    assert ax.get_xlabel() == "delay [ms]" and ax.get_ylabel() == "tracking rms error [mm]"
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert set(lines) == {"EIMC", "PIV"} and all(line.get_linestyle() == "-" for line in lines.values())
    assert list(lines["EIMC"].get_xdata()) == [0.0, 4.0, 8.0] and list(lines["EIMC"].get_ydata()) == [0.18, 0.19, 0.25]
    assert list(lines["PIV"].get_xdata()) == [0.0, 4.0]
    lost_x = sorted(x for c in ax.collections for x, _ in c.get_offsets())
    assert lost_x == [8.0, 12.0, 12.0]  # a ✕ per lost run, at its delay
    assert ax.get_xlim()[0] < 0.0 and ax.get_xlim()[1] > 12.0  # the lost runs' delays are on the axis
    fig.canvas.draw()
    box = fig._suptitle.get_window_extent()
    assert box.x0 >= 0 and box.x1 <= fig.bbox.width and box.y1 <= fig.bbox.height  # the title fits


def test_figures_leave_pyplot_untouched_and_a_map_shows_a_controller_without_the_setting():
    import matplotlib.pyplot as plt

    before = plt.get_fignums()
    rows = [
        _row(i, "eimc", "EIMC", "ok", 0.2, delay_ms=d, **{"controller.lambda_s": lam})
        for i, (d, lam) in enumerate([(0.0, 0.1), (0.0, 0.2), (4.0, 0.1), (4.0, 0.2)])
    ] + [_row(4 + i, "piv", "PIV", "ok", 0.05, delay_ms=d) for i, d in enumerate((0.0, 4.0))]
    fig = sweep_figure(rows, ["delay_ms", "controller.lambda_s", "controller"], "the delay map")
    eimc, piv = (ax for ax in fig.axes if ax.get_title())
    assert (eimc.get_xlabel(), eimc.get_ylabel()) == ("delay [ms]", "lambda [s]")
    assert len(eimc.collections[0].get_offsets()) == 4 and len(piv.collections[0].get_offsets()) == 2
    assert piv.get_ylabel() == "lambda [s] (not a setting of PIV)"
    assert plt.get_fignums() == before  # nothing global made or left open


def test_a_monte_carlo_figure_shows_every_varied_setting():
    rng = np.random.default_rng(3)
    rows = [
        _row(i, "eimc", "EIMC", "ok", float(rng.uniform(0.1, 0.3)), mass_kg=m, km=k, noise_std_mm=n)
        for i, (m, k, n) in enumerate(rng.uniform([0.05, 5e-5, 0.001], [0.08, 7e-5, 0.01], size=(20, 3)))
    ]
    fig = sweep_figure(rows, ["mass_kg", "km", "noise_std_mm"], "draws", monte_carlo=True)
    shown = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_xlabel() for ax in shown] == ["mass [kg]", "km [N·m²/A²]", "noise std [mm]"]


def test_the_monte_carlo_summary_against_numbers_computed_here():
    rng = np.random.default_rng(11)
    rows = []
    for i in range(60):
        mass, km = float(rng.uniform(0.054, 0.082)), float(rng.uniform(6e-5, 7e-5))
        lost = mass > 0.077  # the losses follow the mass, and not K_m
        rms = None if lost else float(rng.gamma(4.0, 0.05))
        rows.append(_row(i, "eimc", "EIMC", "ball_dropped" if lost else "ok", rms, mass_kg=mass, km=km))
    rows.append({"index": 60, "status": "error", "error": "a failed point", "controller_label": "EIMC"})
    (summary,) = summarise(rows, ["mass_kg", "km"])
    kept = [r["tracking_rms_error_mm"] for r in rows if r["status"] == "ok"]
    lost_mass = [r["mass_kg"] for r in rows if r["status"] == "ball_dropped"]
    kept_mass = [r["mass_kg"] for r in rows if r["status"] == "ok"]
    assert (summary.runs, summary.kept, summary.lost, summary.failed) == (61, len(kept), len(lost_mass), 1)
    assert 0 < len(lost_mass) < 30
    stats = summary.metrics["tracking_rms_error_mm"]
    cuts = statistics.quantiles(kept, n=20, method="inclusive")  # 5 %, 10 %, …, 95 %
    assert stats.runs == len(kept)
    assert stats.mean == pytest.approx(statistics.fmean(kept), rel=1e-12)
    assert stats.median == pytest.approx(statistics.median(kept), rel=1e-12)
    assert stats.p5 == pytest.approx(cuts[0], rel=1e-12) and stats.p95 == pytest.approx(cuts[-1], rel=1e-12)
    assert "mass_kg" not in summary.metrics and "index" not in summary.metrics  # the settings are no metrics
    best = summary.lost_by[0]
    assert best.key == "mass_kg" and best.lost_higher and best.separation == pytest.approx(1.0)
    assert (best.lost_min, best.lost_max) == (min(lost_mass), max(lost_mass))
    assert (best.kept_min, best.kept_max) == (min(kept_mass), max(kept_mass))
    assert summary.lost_by[1].key == "km" and summary.lost_by[1].separation < 0.5
    sentence = explain(summary)
    assert f"{len(lost_mass)} of 61 runs lost; mass_kg over the lost" in sentence and " kg" in sentence


# ---- bounded sizes ---------------------------------------------------------------------------------
def test_a_sweep_above_the_limit_is_refused_before_any_point_is_made():
    assert check_size({"delay_ms": ["0"] * 10}, MAX_POINTS // 10) == MAX_POINTS
    from maglev.cli import shown

    for size, on_the_command_line, in_python in (
        (({}, 1_000_000), "--monte-carlo 1000000: 1000000 points, more than the 10000", "monte_carlo=1000000: 1000000"),
        (({"a": ["0"] * 1000, "b": ["0"] * 1000}, None), "--grid: 1000 × 1000 = 1000000 points", "grid: 1000 × 1000"),
        (
            ({"controller": ["eimc", "piv"]}, 6000),
            "--monte-carlo 6000: × --grid's 2 = 12000",
            "monte_carlo=6000: × grid's",
        ),
        (({}, 0), "--monte-carlo 0: must be ≥ 1", "monte_carlo=0: must be ≥ 1"),
    ):
        with pytest.raises(ConfigError) as error:
            check_size(*size)
        assert shown(error.value, "sweep").startswith(on_the_command_line)
        assert str(error.value).startswith(in_python), str(error.value)


@pytest.mark.parametrize(
    "options",
    [
        ["--monte-carlo", "1000000", "--vary", "mass_kg=±10%"],
        ["--grid", "delay_ms=" + ",".join(map(str, range(1000))), "--grid", "seed=" + ",".join(map(str, range(1000)))],
    ],
    ids=["monte-carlo", "grid"],
)
def test_a_million_point_sweep_is_one_line_and_exit_2(tmp_path, maglev_cli, options):
    proc = maglev_cli.here("sweep", "servo", *options, "--quiet", "--out", "s", cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    assert "1000000 points" in line and f"more than the {MAX_POINTS}" in line
    assert not (tmp_path / "s").exists()  # refused before any output


# ---- resuming a damaged sweep: one line naming the file and what is wrong ----------------------------
PLAN = SweepPlan("servo", {"duration_s": 1.0}, [{"delay_ms": 0.0}, {"delay_ms": 1.0}, {"delay_ms": 2.0}], 0)


def _made(path) -> SweepDirectory:
    directory = SweepDirectory(path)
    directory.start(PLAN)
    for index, point in enumerate(PLAN.points):
        directory.save(index, [_row(index, "eimc", "EIMC", "ok", 0.2, **point)])
    return directory


DAMAGE = {
    "an empty row file": ("points/000001.json", "", "points/000001.json is empty"),
    "garbage JSON": ("points/000001.json", "{'index': 1,", "points/000001.json is not JSON"),
    "not UTF-8": ("points/000001.json", b"\xff\xfe\x00garbage", "points/000001.json is not UTF-8 text"),
    "a table, not a list of rows": ("points/000001.json", '{"index": 1}', "must hold a list of the point's rows"),
    "an empty list": ("points/000001.json", "[]", "must hold a list of the point's rows, found none"),
    "rows that are not tables": ("points/000001.json", "[[1, 2]]", "must hold rows that are tables, found a list"),
    "a row without an index": ("points/000001.json", '[{"status": "ok"}]', "holds a row of point None, not of point 1"),
    "a row without a status": ("points/000001.json", '[{"index": 1}]', "holds a row without a run's status"),
    "a row of no run's status": (
        "points/000001.json",
        '[{"index": 1, "status": "fine"}]',
        "holds a row without a run's status (found 'fine')",
    ),
    "a row of another point": (
        "points/000001.json",
        '[{"index": 1, "delay_ms": 5.0, "status": "ok"}]',
        "holds a row with delay_ms = 5.0, but the plan's point 1 has 1.0",
    ),
    "an index outside the plan": (
        "points/000007.json",
        '[{"index": 7, "delay_ms": 1.0, "status": "ok"}]',
        "points/000007.json is point 7, outside the plan's 3 points",
    ),
    "a file that is no point's": ("points/notes.json", "[]", "points/notes.json is not a point's file"),
    "sweep.json not JSON": ("sweep.json", "{", "sweep.json is not JSON"),
    "sweep.json without points": (
        "sweep.json",
        '{"scenario": "servo", "base": {}, "sweep_seed": 0}',
        "has no 'points'",
    ),
    "sweep.json's seed as text": (
        "sweep.json",
        '{"scenario": "servo", "base": {}, "points": [], "sweep_seed": "0"}',
        "'sweep_seed' must be a whole number ≥ 0, found text",
    ),
    "sweep.json's points holding a number": (
        "sweep.json",
        '{"scenario": "servo", "base": {}, "points": [{}, 3], "sweep_seed": 0}',
        "'points' must be a list of tables, found a number among them",
    ),
    "sweep.json's points of another type": (
        "sweep.json",
        '{"scenario": "servo", "base": {}, "points": 3, "sweep_seed": 0}',
        "'points' must be a list of tables, found a number",
    ),
}


@pytest.mark.parametrize("case", list(DAMAGE))
def test_a_damaged_sweep_directory_is_refused_naming_the_file(tmp_path, case):
    name, content, expected = DAMAGE[case]
    directory = _made(tmp_path / "s")
    file = tmp_path / "s" / name
    file.write_bytes(content if isinstance(content, bytes) else content.encode())
    with pytest.raises(ConfigError) as error:
        resume_plan(directory, PLAN)
    message = str(error.value)
    assert "\n" not in message and message.startswith(f"--resume {str(tmp_path / 's')!r}: ")
    assert expected in message


def test_an_undamaged_directory_resumes_and_a_failed_point_runs_again(tmp_path):
    directory = _made(tmp_path / "s")
    directory.save(2, [{"index": 2, "status": "error", "error": "the worker died"}])
    kept, skip = resume_plan(directory, PLAN)
    assert skip == {0, 1} and kept[1][0]["delay_ms"] == 1.0


def test_resuming_a_damaged_sweep_from_the_command_line_is_one_line_and_exit_2(tmp_path, maglev_cli):
    argv = ["sweep", "servo", "--grid", "delay_ms=0,1", "--duration", "2", "--workers", "1", "--quiet"]
    made = maglev_cli.here(*argv, "--out", "s", cwd=tmp_path)
    assert made.returncode == 0, made.stderr
    (tmp_path / "s" / "points" / "000001.json").write_text("")
    again = maglev_cli.here(*argv, "--resume", "s", cwd=tmp_path)
    assert again.returncode == 2 and "Traceback" not in again.stderr
    (line,) = again.stderr.strip().splitlines()
    assert "points/000001.json is empty" in line
    summary = (tmp_path / "s" / "summary.md").read_text()  # the first sweep's outputs are readable too
    assert "| tracking_rms_error_mm |" in summary and "mean" in summary


def test_the_automatic_batch_shares_the_points_among_the_workers_within_its_bounds():
    from maglev.sweep import MAX_BATCH, MIN_BATCH, batch_size

    assert batch_size(2 * MAX_BATCH, 2) == MAX_BATCH  # one full batch each
    assert batch_size(1000, 2) == 250  # 500 each, over MAX_BATCH: two tasks each, of equal size
    assert batch_size(600, 2) == 150  # not 256, 256 and 88: the workers' shares stay equal
    assert batch_size(80, 2) == 40  # an even share
    assert batch_size(2 * (MIN_BATCH - 1), 2) == 1  # a share below MIN_BATCH: a point a task
    assert batch_size(MIN_BATCH, 1) == MIN_BATCH
    import argparse

    from maglev.commands import sweep as command

    parser = argparse.ArgumentParser()
    command.add_arguments(parser)
    (option,) = [a for a in parser._actions if "--batch" in a.option_strings]
    assert f"up to {MAX_BATCH} a task" in option.help and f"at least {MIN_BATCH} of them" in option.help


def test_an_explicit_batch_is_capped_at_the_workers_even_share(tmp_path):
    """--batch 99999 for 10 points on 2 workers: 5 points a task, so neither worker idles."""
    from maglev.sweep import make_executor, run_sweep

    points = [{"delay_ms": d} for d in (0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 4.5)]
    executor, _ = make_executor(2)
    stats: dict = {}
    with executor:
        rows = run_sweep("servo", {"duration_s": 0.1}, points, executor, progress=False, batch=99999, stats=stats)
    assert stats["batch"] == 5 and len(rows) == 10


@pytest.mark.parametrize("value", ["0", "-3", "abc", "1.5", "AUTO"])
def test_a_bad_batch_is_one_line_and_exit_2(tmp_path, maglev_cli, value):
    done = maglev_cli.here("sweep", "servo", "--grid", "delay_ms=0,1", "--batch", value, "--quiet", cwd=tmp_path)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1
    assert "--batch" in done.stderr and "auto" in done.stderr  # it names what is allowed
    assert not any(tmp_path.iterdir())


def test_a_batched_sweep_from_the_command_line_says_so_and_writes_every_point(tmp_path, maglev_cli):
    done = maglev_cli.here(
        "sweep", "servo", "--monte-carlo", "6", "--vary", "mass_kg=±5%", "--duration", "0.3",
        "--workers", "1", "--batch", "3", "--quiet", "--out", "s", cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "3 points a task, each controller's runs in a task one batch" in done.stdout
    assert len(pd.read_csv(tmp_path / "s" / "sweep.csv")) == 6
    assert sorted(p.name for p in (tmp_path / "s" / "points").glob("*.json")) == [f"{i:06d}.json" for i in range(6)]

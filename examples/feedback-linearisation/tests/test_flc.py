"""The feedback-linearising controller on the twin, tested as a user tests their own law."""

import subprocess
import sys

import pytest
from maglev_flc import FeedbackLinearising


def test_it_holds_the_ball_on_the_servo_reference(maglev_scenario):
    result = maglev_scenario("servo", controller="flc", duration_s=10)
    assert result.status == "ok"
    # the linearised error dynamics have ω = 25 rad/s: eq. (37)'s 0.5 Hz content is tracked with
    # an error well below its 0.5 mm amplitude
    assert result.metrics["tracking_rms_error_mm"] < 0.25


def test_a_class_works_as_well_as_its_registered_name(maglev_scenario):
    by_class = maglev_scenario(
        "regulatory", controller=FeedbackLinearising, duration_s=12, disturbance_start_s=6, disturbance_end_s=8
    )
    assert by_class.status == "ok" and by_class.metrics["peak_deviation_mm"] < 1.0


def test_its_parameters_are_checked_by_its_own_schema(maglev_scenario):
    from maglev import ConfigError

    with pytest.raises(ConfigError, match="controller.omega_rad_s"):
        maglev_scenario("servo", controller="flc", controller_params={"omega_rad_s": 500}, duration_s=1)


def _maglev(*args, cwd):
    return subprocess.run([sys.executable, "-m", "maglev", *args], capture_output=True, text=True, cwd=cwd)


def test_the_command_line_knows_it(tmp_path):
    listed = _maglev("list", cwd=tmp_path)
    assert "flc" in listed.stdout
    run = _maglev(
        "run",
        "compare",
        "--controller",
        "flc",
        "--against",
        "piv",
        "--duration",
        "4",
        "--set",
        "controller.omega_rad_s=20",
        "--quiet",
        "--out",
        "cmp",
        cwd=tmp_path,
    )
    assert run.returncode == 0, run.stderr
    assert "FLC" in run.stdout and "PIV" in run.stdout
    analysed = _maglev("analyze", "--controller", "flc", "--json", "--out", "a", cwd=tmp_path)
    assert analysed.returncode == 0, analysed.stderr
    assert '"method": "identified"' in analysed.stdout


@pytest.mark.parametrize("where", ["processes", "dask"])
def test_it_sweeps_on_processes_and_on_dask(tmp_path, where):
    import pandas as pd

    args = [
        "sweep",
        "servo",
        "--controller",
        "flc",
        "--grid",
        "controller.omega_rad_s=15,25",
        "--duration",
        "2",
        "--quiet",
        "--out",
        "s",
    ]
    if where == "dask":
        distributed = pytest.importorskip("distributed")
        with distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
        ) as cluster:
            proc = _maglev(*args, "--dask", cluster.scheduler_address, cwd=tmp_path)
    else:
        proc = _maglev(*args, "--workers", "2", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    rows = pd.read_csv(tmp_path / "s" / "sweep.csv")
    assert list(rows["status"]) == ["ok", "ok"] and set(rows["controller_label"]) == {"FLC"}


def test_it_is_viewed_as_a_standalone_page(tmp_path):
    proc = _maglev(
        "view",
        "servo",
        "--controller",
        "flc",
        "--duration",
        "1",
        "--html",
        "flc.html",
        "--no-wait",
        "--quiet",
        "--out",
        "v",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert "FLC" in (tmp_path / "flc.html").read_text()

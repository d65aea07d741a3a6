import json

import pandas as pd

from tests.support.cli import in_process as maglev  # refusals and options: in this process (seconds each faster)


def test_analyze_json_and_figures(tmp_path):
    proc = maglev("analyze", "--controller", "eimc", "--lambda", "0.17", "--json", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    for key in (
        "internally_stable",
        "gain_margin",
        "phase_margin_deg",
        "delay_margin_ms",
        "s_yd_peak_db",
        "r_ud_peak_db",
        "hinf_cost",
        "closed_loop_poles",
        "weights",
        "six_db_bound",
    ):
        assert key in result
    assert result["internally_stable"] is True
    assert (tmp_path / "bode.png").exists() and (tmp_path / "sensitivity.png").exists()


def test_analyze_reports_an_unstable_delay_without_margins(tmp_path):
    """30 ms exceeds PIV's delay margin (about 9 ms at 9 mm), so its loop is unstable: a margin
    is a stable loop's distance from instability, so none is shown (a delay margin of some
    hundred ms would read as safe), nor a peak held to the 6 dB bound (an unstable loop never
    settles to its frequency response)."""
    proc = maglev("analyze", "--controller", "piv", "--delay-ms", "30", cwd=tmp_path)  # its runs/ goes there
    assert proc.returncode == 0 and "internally stable          NO" in proc.stdout
    assert "margins                    none: the closed loop is unstable" in proc.stdout
    assert "delay margin" not in proc.stdout and "6 dB bound" not in proc.stdout
    [written] = {path.resolve() for path in (tmp_path / "runs" / "analyze").glob("*/analysis.json")}  # and latest/
    summary = json.loads(written.read_text())
    assert summary["internally_stable"] is False and summary["six_db_bound"] is None
    assert all(summary[k] is None for k in ("gain_margin", "phase_margin_deg", "delay_margin_ms", "stability_margin"))


def test_sweep_writes_csv_parquet_and_a_map(tmp_path):
    out = tmp_path / "sweep"
    proc = maglev(
        "sweep",
        "servo",
        "--grid",
        "controller=eimc,piv",
        "--grid",
        "delay_ms=0,30",
        "--duration",
        "1",
        "--workers",
        "2",
        "--out",
        str(out),
        "--quiet",
    )
    assert proc.returncode == 0, proc.stderr
    frame = pd.read_parquet(out / "sweep.parquet")
    assert len(frame) == 4 and set(frame["controller"]) == {"eimc", "piv"}
    assert (frame[frame["delay_ms"] == 30.0]["status"] != "ok").all()  # 30 ms loses the ball, for both
    assert len(pd.read_csv(out / "sweep.csv")) == 4
    assert (out / "map.png").stat().st_size > 10000


def test_monte_carlo_sweep(tmp_path):
    proc = maglev(
        "sweep",
        "servo",
        "--monte-carlo",
        "3",
        "--vary",
        "mass_kg=±10%",
        "--duration",
        "0.5",
        "--workers",
        "1",
        "--out",
        str(tmp_path / "mc"),
        "--quiet",
    )
    assert proc.returncode == 0, proc.stderr
    frame = pd.read_csv(tmp_path / "mc" / "sweep.csv")
    assert len(frame) == 3 and frame["mass_kg"].between(0.068 * 0.9, 0.068 * 1.1).all()


def test_sweep_rejects_bad_keys_before_running(tmp_path):
    for args, field in (
        (["--grid", "colour=1,2"], "colour"),
        (["--vary", "mass_kg=20"], "±P%"),
        (["--grid", "lambda=0,0.1"], "lambda_s"),
        (["--monte-carlo", "3"], "--vary"),
    ):
        proc = maglev("sweep", "servo", *args, "--out", str(tmp_path / "x"), "--quiet")
        assert proc.returncode == 2 and field in proc.stderr and "Traceback" not in proc.stderr
        assert not (tmp_path / "x").exists()


def test_retune_is_for_the_eimc(tmp_path):
    proc = maglev("analyze", "--controller", "piv", "--retune", cwd=tmp_path)
    assert proc.returncode == 2 and "--retune" in proc.stderr
